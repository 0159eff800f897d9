"""What a map's runs share on a worker (issue 21): the vehicle's compiled MuJoCo scene per
vehicle, driveline and terrain grid, only the terrain replaced in it.

A scene's MJCF (hemob_mj.mjcf.model.scene_xml) depends on the terrain only through its
grid (rows, columns, extent, the visual decimation and texture sizes) and two numbers, the
heights' range and lowest point, which set the heightfields' vertical size and their geoms'
height. :class:`ModelCache` compiles the scene once per (MJCF with those two numbers left
out, assets) and gives each run a copy (mj_copyModel) with the run's terrain written in as
the compiler would have it from the full MJCF: the two numbers as the MJCF writes them
(6 significant digits), the normalized heights and the μ_px texture, then MuJoCo's own
mj_setConst for what follows from them (the heightfield geoms' size, bounding box and
sphere, the world body's bounding volumes). The copy equals the model compiled afresh in
every field but ``stat.center`` and ``stat.extent``, the compiler's bounding box of the
scene, which MuJoCo's physics never reads (its engine writes them in mj_setConst and reads
them only to draw; hemob's renderer compiles a scene of its own): tests/test_area_reuse.py.
A run on the copy is the run on a fresh model, bit for bit.

A terrain held as a moving window compiles afresh (its window is placed after compiling).
"""
from __future__ import annotations

import copy
import hashlib
from collections import OrderedDict

import mujoco

#: the MJCF's vertical size and height of the terrain while compiling a cached scene (any
#: values: the copies get the run's)
_Z_RANGE, _Z_OFFSET = 1.0, 0.0


class ModelCache:
    """Compiled scenes shared between runs (a worker's); ``size``: the scenes kept (least
    recently used dropped)."""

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
        m = copy.copy(base)               # mj_copyModel: the compiled scene, untouched by any run
        place_terrain(m, T)
        mujoco.mj_setConst(m, mujoco.MjData(m))
        return m
