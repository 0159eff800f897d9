"""An HE-PTU controller without a terrain oracle: equalize the front and rear slip.

Wong's classic result for equal tires (and the quasi-static model with Eq. 15): the
least slip loss at a given traction force comes with equal slips on every axle. The HE-PTU
ratio u_HE-PTU = (ω_0/ω_front)/u_fd sets how fast the front axle turns against the rear:
a larger u slows the front wheels, so their slip falls and the rear's rises. This rule
integrates the measured slip difference into u:

    du/dt = gain · (s_front − s_rear)         (s: the mean slip of each axle)

with the ratio clamped to [u_lock, u_max] and a dead band on small slips (at a few
thousandths of slip the difference is noise from rough ground). It sees only the
``Measurement`` (no ``TerrainQuery``), as a real vehicle would.

Run it against the study's drivelines:

    hemob compare --controller examples/slip_equalizer.py:SlipEqualizer --adaptive
"""
from __future__ import annotations

import numpy as np
from hemob_mj.controllers.base import Command, Measurement


class SlipEqualizer:
    name = "slip-equalizer"      # the label in logs, summaries, tables and figures
    uses_terrain = False         # no oracle: update() receives terrain=None

    def __init__(self, vehicle, gain: float = 4.0, dead_band: float = 0.002):
        d = vehicle.driveline
        self.u_lock, self.u_max = d.u_lock, d.u_max
        self.dt = vehicle.sim.control_period
        self.gain = gain
        self.dead_band = dead_band
        self.reset()

    def reset(self) -> None:
        self.u = 1.0

    def update(self, m: Measurement, terrain=None) -> Command:
        s_front = 0.5 * (m.slip[0] + m.slip[1])
        s_rear = 0.5 * (m.slip[2] + m.slip[3])
        err = s_front - s_rear
        if abs(err) > self.dead_band and np.all(m.r_z > 0):
            self.u = float(np.clip(self.u + self.gain * err * self.dt, self.u_lock, self.u_max))
        return Command(u_hept=self.u)
