"""A moving-window terrain (physics.terrain.Terrain.window) under a simulation: runs are cut
into stretches in which the chassis cannot leave the window's margin, and the window moves
between them, with no recompilation."""
from __future__ import annotations

import math

import numpy as np

from hemob_mj.physics.terrain import WINDOW_MARGIN


class WindowMixin:
    """The moving window's part of RunArrays."""

    def _follow_window(self) -> bool:
        """Where the chassis has left the box it may roam in (Terrain.recentre), the window
        moved to it: the maps, the MuJoCo heightfield (binding.place_window) and P's grid
        origin. Returns whether it moved."""
        T = self.terrain
        x, y = (float(v) for v in self.data.sensordata[self.s_cpos[:2]])
        if T.inside_window(x, y):
            return False
        from hemob_mj.engine.binding import place_window
        vx, vy = (float(v) for v in self.data.sensordata[self.s_cvel[:2]])
        sp = math.hypot(vx, vy)
        T.recentre(x, y, (vx / sp, vy / sp) if sp > 0.1 else (0.0, 0.0))     # ahead of the vehicle
        place_window(self.model, T)
        if hasattr(self, "_kP"):
            K, P = self._K, self._kP
            P[K.P_TX0], P[K.P_TY0] = T.x[0], T.y[0]
        self.window_moves.append(float(self.data.time))
        return True

    def _window_home(self) -> None:
        """The window back at the start (a reset); ``window_moves`` (the simulation times,
        s, it has moved at) emptied."""
        from hemob_mj.engine.binding import place_window
        self.window_moves = []
        self.terrain.recentre(*self.terrain.home, self.terrain.home_lead)
        place_window(self.model, self.terrain)

    def _window_steps(self) -> int:
        """Steps in which the chassis cannot leave the window's margin: its distance to the
        roaming box's edge plus half the margin, at its speed + 10 m/s (at least one)."""
        T, sd = self.terrain, self.data.sensordata
        x, y = (float(v) for v in sd[self.s_cpos[:2]])
        b = T.bounds
        room = min(x - b[0], b[1] - x, y - b[2], b[3] - y) + 0.5 * WINDOW_MARGIN
        speed = float(np.linalg.norm(sd[self.s_cvel])) + 10.0
        return max(1, int(min(room / speed / self.dt, 1e9)))

