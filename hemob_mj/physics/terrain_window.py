"""A terrain held as a moving window around the vehicle (docs/terrain.md): a block of the
whole grid's nodes, its maps computed from fields defined at every node, moved as the
vehicle drives, so that memory does not grow with the terrain's area. A mixin of
:class:`hemob_mj.physics.terrain.Terrain`."""
from __future__ import annotations

import math

import numpy as np

WINDOW = (40.0, 40.0)         # m, the moving window's default length and width (a route turns any way)
WINDOW_MARGIN = 6.0           # m, the window is moved when the chassis comes this close to its edge
# (the vehicle's reach from its chassis point, the gate's look-ahead and a log period's travel)


class WindowMixin:
    """The moving window of a :class:`hemob_mj.physics.terrain.Terrain`."""

    def _init_window(self, track: float, size, class_soils: dict[int, int]) -> None:
        """Maps over a window of ``size`` (m) around the vehicle, a block of the whole grid's
        nodes, computed from fields defined at every node (the tracks' profiles or the pointwise
        2D fields, the DEM's splines, the planes, classes and patches): the whole grid's values,
        whatever window holds them (the DEM's within its splines' window error,
        :func:`hemob_mj.inputs.dem.window_heights`); ``class_soils``: the soil map's index of
        each class that sets a soil (Terrain._class_soils)."""
        sc = self.scenario
        res = sc.resolution
        x_lo, x_hi, y_lo, y_hi = self.extent
        # the whole grid's nodes (1-D): a window is a block of them, the whole grid's values
        self._tx, self._ty = np.linspace(x_lo, x_hi, self.nx), np.linspace(y_lo, y_hi, self.ny)
        self.dx, self.dy = self._tx[1] - self._tx[0], self._ty[1] - self._ty[0]
        self.tracks, self._fields, self._soils = None, None, class_soils
        if sc.field == "2d":
            self._fields = self._pointwise_2d()
        else:
            self.tracks = self._track_profiles(track, self._tx)
        nwx, nwy = min(round(size[0] / res) + 1, self.nx), min(round(size[1] / res) + 1, self.ny)
        self.window = (nwx, nwy)
        self.nx, self.ny = nwx, nwy
        # h, μ_px, k, f_r, and the soil map where a patch or class sets a soil (Terrain.soil_patch)
        self._maps = np.empty((5 if class_soils or any(pt.sets_soil() for pt in sc.patch) else 4, nwy * nwx))
        self._views()
        self.home, self.home_lead = (sc.start_x, 0.0), (1.0, 0.0)     # where the vehicle starts, its heading
        if sc.route is not None:
            p = sc.route.points
            d = p[1] - p[0]
            self.home, self.home_lead = (float(p[0, 0]), float(p[0, 1])), tuple(d / np.hypot(*d))
        self.recentre(*self.home, self.home_lead)

    def _pointwise_2d(self) -> dict:
        """``field = "2d"`` on a window: the 2D fields defined node by node over the plane's
        lattice (hemob_mj.physics.terrain_fields.PointwiseField, drop_discs_pointwise), with
        the preset's statistics, so that any window draws its own block and windows agree
        where they overlap."""
        from hemob_mj.physics.terrain_fields import PointwiseField
        sc, pr = self.scenario, self.preset
        ss_mu, ss_drop, ss_h = np.random.SeedSequence(sc.seed).spawn(12)[9:]
        return {"mu": PointwiseField(ss_mu, self.dx, self.dy, pr.mu_sigma, pr.mu_corr_length, smooth=False)
                if sc.variation else None, "drops": ss_drop,
                "h": PointwiseField(ss_h, self.dx, self.dy, pr.height_rms, pr.height_corr_length, smooth=True)
                if sc.roughness else None}

    def _window_2d(self, i0: int, j0: int, x, y):
        """(μ_px, k, f_r, h) of the pointwise 2D fields (:meth:`_pointwise_2d`) over the
        window's nodes x × y, the whole grid's i0 …, j0 …, indexed on the plane's lattice
        from the grid's first node (its x, y over the cell, rounded), so that the field does
        not depend on how far the grid reaches."""
        from hemob_mj.physics.terrain_fields import drop_discs_pointwise
        sc, pr, f = self.scenario, self.preset, self._fields
        shape = (len(y), len(x))
        ia, ja = i0 + round(self._tx[0] / self.dx), j0 + round(self._ty[0] / self.dy)
        if sc.variation:
            mu_s = pr.mu_mean + f["mu"].block(ia, ja, *shape[::-1])
            drops = drop_discs_pointwise(f["drops"], x, y, pr.drops_per_100m, pr.drop_length)
        else:
            mu_s, drops = np.full(shape, pr.mu_mean), np.zeros(shape)
        h = f["h"].block(ia, ja, *shape[::-1]) if sc.roughness else np.zeros(shape)
        mu, k, fr, h = self._maps_2d(mu_s, drops, h, x, y)
        return mu, k, fr, self._plane(h, x)

    def _views(self) -> None:
        """The window's maps as (ny, nx) views of its stacked ``_maps``."""
        nwx, nwy = self.window
        self.height, self.mu, self.k, self.fr = (self._maps[q].reshape(nwy, nwx) for q in range(4))
        self.soil_patch = self._maps[4].reshape(nwy, nwx) if self._maps.shape[0] == 5 else None

    def _with_classes(self, x, y, mu, k, fr):
        """(μ_px, k, f_r) over the nodes x × y with ``[terrain.classes]`` applied
        (hemob_mj.inputs.classes.apply_classes; ScenarioError naming its key)."""
        from hemob_mj.inputs.classes import apply_classes
        t = self.scenario.terrain
        try:
            return apply_classes(t.classes, t.read(), t.origin, x, y, mu, k, fr, self._presets)
        except ValueError as e:
            raise self._bad_input(str(e)) from None

    def own_window(self):
        """A windowed terrain's copy with a window of its own, for a simulation to move (the
        fields are shared); a terrain held whole is itself."""
        if self.window is None:
            return self
        import copy
        t = copy.copy(self)
        t._maps = self._maps.copy()
        t._views()
        return t

    def window_maps(self, cx: float, cy: float, lead=(0.0, 0.0)):
        """The window about the node nearest (cx, cy) (a block of the whole grid's nodes, held
        within it), its centre ``lead`` (a unit vector: the direction of travel) ahead, so that
        the chassis starts near the window's trailing edge and drives across it: an object with
        its nodes ``x``, ``y``, ``dx``, ``dy``, maps ``height``, ``mu``, ``k``, ``fr`` (ny, nx),
        ``soil_patch`` (the patches' and classes' soils, as a whole grid's :attr:`soil_patch`;
        None where neither sets one), ``bounds`` (the box the chassis may roam before the window
        moves) and ``scenario``. The terrain itself is left as it is."""
        from types import SimpleNamespace
        sc = self.scenario
        nwx, nwy = self.window
        m = min(WINDOW_MARGIN, 0.25 * (nwx - 1) * self.dx, 0.25 * (nwy - 1) * self.dy)
        cx += lead[0] * (0.5 * (nwx - 1) * self.dx - m - 1.0)
        cy += lead[1] * (0.5 * (nwy - 1) * self.dy - m - 1.0)
        i0 = min(max(round((cx - self._tx[0]) / self.dx) - (nwx - 1) // 2, 0), len(self._tx) - nwx)
        j0 = min(max(round((cy - self._ty[0]) / self.dy) - (nwy - 1) // 2, 0), len(self._ty) - nwy)
        x, y = self._tx[i0:i0 + nwx], self._ty[j0:j0 + nwy]
        if self.tracks is None:
            mu, k, fr, h = self._window_2d(i0, j0, x, y)
        else:
            mu, k, fr, h = self._blend(slice(i0, i0 + nwx), x, y)
        if sc.side_slope != 0.0:
            h = h + sc.side_slope * y[:, None]
        if sc.terrain is not None:
            from hemob_mj.inputs.dem import window_heights
            h = h + window_heights(sc.terrain.read(), x, y, sc.terrain.origin, sc.terrain.z_scale)
            if sc.terrain.classes is not None:
                mu, k, fr = self._with_classes(x, y, mu, k, fr)
        if sc.patch:
            mu, k, fr, h = self._patched(x, y, mu, k, fr, h)
        soil = self._soil_map(x, y, self._soils)
        # at the whole grid's edge the window stays: no bound there
        ex, ey = len(self._tx) - nwx, len(self._ty) - nwy
        bounds = (x[0] + m if i0 > 0 else -math.inf, x[-1] - m if i0 < ex else math.inf,
                  y[0] + m if j0 > 0 else -math.inf, y[-1] - m if j0 < ey else math.inf)
        return SimpleNamespace(x=x, y=y, dx=self.dx, dy=self.dy, nx=nwx, ny=nwy, height=h, mu=mu, k=k, fr=fr,
                               soil_patch=soil, scenario=sc, bounds=bounds)

    def recentre(self, cx: float, cy: float, lead=(0.0, 0.0)):
        """Move the window to (cx, cy) (:meth:`window_maps`): its maps replaced in place (``height``,
        ``mu``, ``k``, ``fr`` are views of them; the plugin's copy is hemob_mj.plugin.scene's
        place_window_maps). Returns the window."""
        w = self.window_maps(cx, cy, lead)
        for q, a in enumerate((w.height, w.mu, w.k, w.fr, w.soil_patch)[:self._maps.shape[0]]):
            self._maps[q] = a.ravel()
        self.x, self.y, self.bounds = w.x, w.y, w.bounds
        return w

    def inside_window(self, x: float, y: float) -> bool:
        """Whether the point lies where the window need not move (always, for a whole grid)."""
        if self.window is None:
            return True
        b = self.bounds
        return b[0] <= x <= b[1] and b[2] <= y <= b[3]

