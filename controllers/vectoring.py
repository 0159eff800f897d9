"""The torque-vectoring rear axle's controller (docs/drivelines.md): the plug-in point and a
simple slip-and-yaw law of its own.

A vectoring controller is any object with ``update(Measurement, steer) -> (T_left, T_right)``
(the two clutch torques, N·m, each clipped to [0, driveline.vectoring_capacity]) and,
optionally, ``reset()``; hand it to :class:`hemob_mj.engine.sim.Simulation` as
``vectoring=``. It runs at every control instant, in Python (the plugin runs
:class:`SlipYawVectoring` itself in C, hm_tv_law).
"""
from __future__ import annotations

import math

from hemob_mj.controllers.base import Measurement


class SlipYawVectoring:
    """Each clutch drives its wheel from the over-driven shaft. Slip: the wheel that turns
    slower than its partner (beyond ``band``) gets ``k_slip`` N·m per rad/s of the
    difference, which is what a locker would give it, without the lock; yaw: the yaw rate the
    steering asks for, r* = V_x·tan δ / L, against the measured one: too little yaw drives the
    outer wheel (right in a left turn) with ``k_yaw`` N·m per rad/s, too much the inner."""

    name = "slip-yaw"
    runs_in_kernel = "slip_yaw"     # the engine plugin runs this law in C (hm_tv_law, controllers.c)

    def __init__(self, vehicle, k_slip: float = 300.0, k_yaw: float = 3000.0, band: float = 0.5):
        self.wheelbase = vehicle.geometry.wheelbase
        self.capacity = vehicle.driveline.vectoring_capacity
        self.k_slip, self.k_yaw, self.band = k_slip, k_yaw, band

    def reset(self) -> None:
        pass

    def update(self, m: Measurement, steer: float) -> tuple[float, float]:
        dw = float(m.omega[2] - m.omega[3])            # RL − RR
        t_l = self.k_slip * max(0.0, -dw - self.band)  # RR spins: drive RL
        t_r = self.k_slip * max(0.0, dw - self.band)   # RL spins: drive RR
        if abs(m.v_x) > 1.0:
            e = m.v_x * math.tan(steer) / self.wheelbase - m.yaw_rate
            if e > 0:
                t_r += self.k_yaw * e
            else:
                t_l -= self.k_yaw * e
        return min(t_l, self.capacity), min(t_r, self.capacity)
