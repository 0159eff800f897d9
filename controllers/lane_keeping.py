"""Lane keeping on the course centre line y = 0: a Stanley law with yaw-rate damping.

δ = −(ψ + atan(k_e·e/(|V| + v_s))) − k_r·r, e the front axle's lateral offset.
Reversing, the rear axle leads and the steering acts with the opposite sign.

The law is written once, compiled (:func:`stanley_steer`): :meth:`LaneKeeping.update` calls
it, and so does the compiled kernel at its control instants (hemob_mj.engine.kernel).
"""
from __future__ import annotations

import math

import numba

from .base import Command, Measurement


@numba.njit(cache=True)
def stanley_steer(y, yaw, v_x, yaw_rate, lead_a, max_angle, k_e, k_r, v_soft):
    """The steering angle (rad) of the Stanley law on the line y = 0: the chassis' lateral
    position ``y``, yaw, forward speed and yaw rate; ``lead_a`` the distance from the chassis
    point to the front axle (the rear one leads when reversing), clipped to ±max_angle."""
    fwd = v_x >= -0.05
    lead = lead_a if fwd else -lead_a
    e = y + lead * math.sin(yaw)
    psi = math.atan2(math.sin(yaw), math.cos(yaw))
    d = psi + math.atan(k_e * e / (abs(v_x) + v_soft))
    delta = -d - k_r * yaw_rate if fwd else d
    return max(-max_angle, min(max_angle, delta))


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
        return Command(steer=stanley_steer(float(m.y), float(m.yaw), float(m.v_x), float(m.yaw_rate),
                                           self.a, self.max_angle, self.k_e, self.k_r, self.v_soft))
