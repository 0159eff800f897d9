"""A terrain held as a moving window (hemob_mj.physics.terrain.Terrain.window) under a
simulation: the stretches of steps cut so that the chassis never leaves its window's margin
within one, and the window moved between them (its maps in place, the MuJoCo heightfield's
data and place, the run's grid origin; no recompilation). A mixin of
:class:`hemob_mj.engine.arrays.RunArrays`."""
from __future__ import annotations

import math

import numpy as np

from hemob_mj.physics.terrain import WINDOW_MARGIN


class WindowMixin:
    """The moving window's part of a run's arrays."""

    def _follow_window(self) -> bool:
        """On a windowed terrain, the window moved to the chassis where it has left the box
        it may roam in (Terrain.recentre): the maps in place, the MuJoCo
        heightfield's data and place (binding.place_window, no recompilation) and the
        run's grid origin (P). Returns whether it moved."""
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
        """A windowed terrain's window back at the start (a reset); ``window_moves``, the
        simulation times (s) it has moved at since, emptied."""
        from hemob_mj.engine.binding import place_window
        self.window_moves = []
        self.terrain.recentre(*self.terrain.home, self.terrain.home_lead)
        place_window(self.model, self.terrain)

    def _window_steps(self) -> int:
        """Steps the chassis cannot leave its window's margin in: its distance to the roaming
        box's edge, plus half the margin, at its speed and 10 m/s more (at least a step)."""
        T, sd = self.terrain, self.data.sensordata
        x, y = (float(v) for v in sd[self.s_cpos[:2]])
        b = T.bounds
        room = min(x - b[0], b[1] - x, y - b[2], b[3] - y) + 0.5 * WINDOW_MARGIN
        speed = float(np.linalg.norm(sd[self.s_cvel])) + 10.0
        return max(1, int(min(room / speed / self.dt, 1e9)))

