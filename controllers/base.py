"""The declared interface between the simulator and its controllers.

A controller sees a :class:`Measurement` (what on-board sensors and the driveline
report) and, only if it declares ``uses_terrain = True``, a :class:`TerrainQuery`
(the oracle: terrain values under given points). It returns a :class:`Command`.
Controllers are called every control period (an integer multiple of the physics
step); what they return holds until the next call.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class Measurement:
    t: float                    # s
    x: float                    # m, chassis CG, world frame
    y: float
    yaw: float                  # rad
    v_x: float                  # m/s, chassis forward speed
    v_y: float                  # m/s, chassis lateral speed (body frame)
    yaw_rate: float             # rad/s
    omega0: float               # rad/s, transfer-case input shaft
    t_in: float                 # N·m, power unit torque
    omega: np.ndarray           # (4,) rad/s, wheel spin
    slip: np.ndarray            # (4,) wheel slip s_δ
    f_x: np.ndarray             # (4,) N, circumferential force (from the wheel torque balance)
    r_z: np.ndarray             # (4,) N, normal reaction
    wheel_x: np.ndarray         # (4,) m, wheel-centre positions
    wheel_y: np.ndarray
    u_hept: float | None        # measured HE-PTU ratio; None for the conventional driveline
    omega_ring: float           # rad/s
    t_brake: float              # N·m
    f_demand: float             # N, total circumferential force demand estimate, Eq. 1


@dataclass
class Command:
    steer: float | None = None      # rad, front road-wheel angle
    u_hept: float | None = None     # commanded u_HE-PTU (HE-PTU drivelines)


TerrainQuery = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""(x, y) → (μ_px, k, f_r) at those points."""


class Controller(Protocol):
    uses_terrain: bool

    def reset(self) -> None: ...

    def update(self, m: Measurement, terrain: TerrainQuery | None) -> Command: ...
