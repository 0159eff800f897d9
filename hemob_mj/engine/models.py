"""Compiled scenes shared by a map's runs on a worker (issue 21): one per vehicle, driveline
and terrain grid, only the terrain replaced.

A scene's MJCF (mjcf.model.scene_xml) depends on the terrain only through its grid (rows,
columns, extent, visual and texture decimation) and two numbers, the heights' range and
lowest point (the heightfields' vertical size and their geoms' height). :class:`ModelCache`
compiles the scene once per (MJCF without those two numbers, assets) and gives each run a
copy (mj_copyModel) with its terrain written in as the compiler would: the two numbers to 6
significant digits, the normalized heights, the μ_px texture, then mj_setConst for what
follows (the heightfield geoms' size and bounding volumes, the world body's). The copy
equals a fresh compile in every field but ``stat.center`` and ``stat.extent``, which
MuJoCo reads only to draw (hemob's renderer compiles its own scene), so a run on it is the
same bit for bit (tests/test_area_reuse.py). A moving-window terrain compiles afresh.
"""
from __future__ import annotations

import copy
import hashlib
from collections import OrderedDict

import mujoco

#: the terrain's vertical size and height in a cached scene's MJCF (any values: copies get the run's)
_Z_RANGE, _Z_OFFSET = 1.0, 0.0


class ModelCache:
    """A worker's compiled scenes; ``size``: how many are kept (least recently used dropped)."""

    def __init__(self, size: int = 8):
        self.size = size
        self._scenes: OrderedDict = OrderedDict()
        self.hits = self.misses = 0

    def model(self, v, T, topology: str, layout=None) -> mujoco.MjModel:
        """The scene of vehicle ``v`` on terrain ``T`` (binding.scene_model's model)."""
        from hemob_mj.engine.binding import place_terrain, scene_args, scene_model
        if T.window is not None:
            return scene_model(v, T, topology, layout=layout)
        from hemob_mj.mjcf.model import assets, scene_xml
        kw = scene_args(T)
        kw["size"] = (*kw["size"][:2], _Z_RANGE, kw["size"][3])
        kw["z_offset"] = _Z_OFFSET
        xml = scene_xml(v, topology, **kw)
        files = assets(v, False, layout)
        h = hashlib.sha256(xml.encode())
        for name in sorted(files):
            h.update(name.encode() + b"\0" + files[name] + b"\0")
        key = h.hexdigest()
        base = self._scenes.get(key)
        if base is None:
            self.misses += 1
            base = mujoco.MjModel.from_xml_string(xml, files)
            self._scenes[key] = base
            while len(self._scenes) > self.size:
                self._scenes.popitem(last=False)
        else:
            self.hits += 1
            self._scenes.move_to_end(key)
        m = copy.copy(base)               # mj_copyModel: the cached scene stays untouched
        place_terrain(m, T)
        mujoco.mj_setConst(m, mujoco.MjData(m))
        return m
