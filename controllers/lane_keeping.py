"""Lane keeping: a Stanley law with yaw-rate damping on the route's path (the course centre
line y = 0 by default, hemob_mj.physics.route).

δ = −(ψ + atan(k_e·e/(|V| + v_s))) − k_r·(r − V·κ), with e the front axle's lateral offset
from the path (left +), ψ the heading less the path's tangent at the front axle's
projection, and κ the path's curvature there: the yaw rate is damped about the one the path
asks for (on a straight, κ = 0, about none). On a curve of radius R followed at the front
axle, ψ is about −asin(L/R) for a vehicle of wheelbase L: the law steers the Ackermann angle
with no feed-forward. Reversing, the rear axle leads and the steering acts with the
opposite sign.

:func:`path_steer` is the Python law; the engine plugin's, operation for operation, is
``hm_path_steer`` (hemob_mj/plugin/src/driver.c).
"""
from __future__ import annotations

import math

import numpy as np

from hemob_mj.physics.route import Route, project

from .base import Command, Measurement


def path_steer(path, state, x, y, yaw, v_x, yaw_rate, lead_a, max_angle, k_e, k_r, v_soft):
    """The steering angle (rad) of the Stanley law on ``path`` (a route table): the chassis
    point (x, y), yaw, forward speed and yaw rate; ``lead_a`` the distance from the chassis
    point to the front axle (the rear one leads when reversing), clipped to ±max_angle.
    ``state[0]``: the path segment where the last projection ended (updated)."""
    fwd = v_x >= -0.05
    lead = lead_a if fwd else -lead_a
    px = x + lead * math.cos(yaw)
    py = y + lead * math.sin(yaw)
    i, _, e, h, kappa = project(path, int(state[0]), px, py)
    state[0] = i
    psi = yaw - h
    psi = math.atan2(math.sin(psi), math.cos(psi))
    d = psi + math.atan(k_e * e / (abs(v_x) + v_soft))
    if kappa != 0.0:
        delta = -d - k_r * (yaw_rate - v_x * kappa) if fwd else d
    else:
        delta = -d - k_r * yaw_rate if fwd else d
    return max(-max_angle, min(max_angle, delta))


class LaneKeeping:
    uses_terrain = False
    # the engine plugin runs this class in C (hm_path_steer); a subclass that changes what it
    # does must not declare it
    runs_in_kernel = "lane_keeping"

    def __init__(self, wheelbase: float, max_angle: float, k_e: float = 1.0,
                 k_r: float = 0.05, v_soft: float = 1.0, route: Route | None = None):
        """``route``: the path to follow (hemob_mj.physics.route.Route); None: the line y = 0."""
        self.a = wheelbase / 2
        self.wheelbase = wheelbase
        self.max_angle = max_angle
        self.k_e, self.k_r, self.v_soft = k_e, k_r, v_soft
        self.route = route if route is not None else Route.line()
        self.state = np.zeros(1)          # the path segment of the last projection

    def reset(self) -> None:
        self.state[0] = 0.0

    def update(self, m: Measurement, terrain=None) -> Command:
        return Command(steer=path_steer(self.route.table, self.state, float(m.x), float(m.y), float(m.yaw),
                                        float(m.v_x), float(m.yaw_rate), self.a, self.max_angle, self.k_e,
                                        self.k_r, self.v_soft))
