"""Lane keeping on the course centre line y = 0: a Stanley law with yaw-rate damping.

δ = −(ψ + atan(k_e·e/(|V| + v_s))) − k_r·r, e the front axle's lateral offset.
Reversing, the rear axle leads and the steering acts with the opposite sign.
"""
from __future__ import annotations

import math

from .base import Command, Measurement


class LaneKeeping:
    uses_terrain = False
    # the compiled kernel runs this class in its operations (hemob_mj.engine.kernel); a subclass
    # that changes what it does must not declare it
    runs_in_kernel = "lane_keeping"

    def __init__(self, wheelbase: float, max_angle: float, k_e: float = 1.0,
                 k_r: float = 0.05, v_soft: float = 1.0):
        self.a = wheelbase / 2
        self.max_angle = max_angle
        self.k_e, self.k_r, self.v_soft = k_e, k_r, v_soft

    def reset(self) -> None:
        pass

    def update(self, m: Measurement, terrain=None) -> Command:
        fwd = m.v_x >= -0.05
        lead = self.a if fwd else -self.a
        e = m.y + lead * math.sin(m.yaw)
        psi = math.atan2(math.sin(m.yaw), math.cos(m.yaw))
        d = psi + math.atan(self.k_e * e / (abs(m.v_x) + self.v_soft))
        delta = -d - self.k_r * m.yaw_rate if fwd else d
        return Command(steer=max(-self.max_angle, min(self.max_angle, delta)))
