"""Foxglove-ready topics in run.mcap: transforms and a 3D scene (well-known schema names).

* ``/tf`` — ``foxglove.FrameTransforms``: world → chassis, chassis → FL/FR/RL/RR (wheel
  frames spin with the wheels), at the log rate.
* ``/scene`` — ``foxglove.SceneUpdate``, once at t = 0: the terrain as a triangle mesh
  coloured by μ_px, the chassis box and the four tires, frame-locked to their frames.

Open run.mcap in Foxglove, add a 3D panel (fixed frame ``world``, follow ``chassis``) and
plot panels on ``/vehicle.v_x``, ``/wheels.slip[0]``, ``/driveline.u_hept`` and so on.
"""
from __future__ import annotations

import numpy as np
import orjson

from .model import CORNERS

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0,
                                                   "maximum": 999999999}}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}

FRAME_TRANSFORM = {"title": "foxglove.FrameTransform", "type": "object", "properties": {
    "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
    "translation": _VEC3, "rotation": _QUAT}}
FRAME_TRANSFORMS = {"title": "foxglove.FrameTransforms", "type": "object", "properties": {
    "transforms": {"type": "array", "items": FRAME_TRANSFORM}}}
_PRIMS = {
    "cubes": {"pose": _POSE, "size": _VEC3, "color": _COLOR},
    "cylinders": {"pose": _POSE, "size": _VEC3, "bottom_scale": {"type": "number"},
                  "top_scale": {"type": "number"}, "color": _COLOR},
    "triangles": {"pose": _POSE, "points": {"type": "array", "items": _VEC3}, "color": _COLOR,
                  "colors": {"type": "array", "items": _COLOR},
                  "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}},
}
SCENE_UPDATE = {"title": "foxglove.SceneUpdate", "type": "object", "properties": {
    "deletions": {"type": "array", "items": {"type": "object"}},
    "entities": {"type": "array", "items": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": _TIME, "frame_locked": {"type": "boolean"},
        **{k: {"type": "array", "items": {"type": "object", "properties": v}}
           for k, v in _PRIMS.items()}}}}}}


def stamp(t: float) -> dict:
    ns = round(t * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _q(wxyz) -> dict:
    w, x, y, z = (float(a) for a in wxyz)
    return {"x": x, "y": y, "z": z, "w": w}


def _v(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def transforms(sim, t: float) -> dict:
    """world → chassis → wheel frames from the simulator state."""
    d, b = sim.data, sim._tf_bodies
    return transforms_of(d.xpos[b], d.xquat[b], d.xmat[b], t)


def transforms_of(xpos, xquat, xmat, t: float) -> dict:
    """The same from the poses of (chassis, FL, FR, RL, RR): positions, quaternions (w, x, y,
    z), matrices. Wheels relative to the chassis: R_cᵀ·(p_i − p_c) and q_c* ⊗ q_i, in plain
    floats (arrays of four cost more in numpy's call overhead than in arithmetic)."""
    P, Q = np.asarray(xpos).tolist(), np.asarray(xquat).tolist()
    return transforms_lists(P, Q, np.asarray(xmat[0]).ravel().tolist(), t)


def transforms_lists(P, Q, M, t: float) -> dict:
    """:func:`transforms_of` from lists: P the 5 positions, Q the 5 quaternions, M the
    chassis's 9 matrix entries (a log block's rows are turned into lists once)."""
    ts = stamp(t)
    (cx, cy, cz), (w0, a0, b0, c0) = P[0], Q[0]
    out = [{"timestamp": ts, "parent_frame_id": "world", "child_frame_id": "chassis",
            "translation": {"x": cx, "y": cy, "z": cz}, "rotation": {"x": a0, "y": b0, "z": c0, "w": w0}}]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = M
    for name, (px, py, pz), (w, a, b, c) in zip(CORNERS, P[1:], Q[1:]):
        dx, dy, dz = px - cx, py - cy, pz - cz
        out.append({"timestamp": ts, "parent_frame_id": "chassis", "child_frame_id": name,
                    "translation": {"x": r00 * dx + r10 * dy + r20 * dz, "y": r01 * dx + r11 * dy + r21 * dz,
                                    "z": r02 * dx + r12 * dy + r22 * dz},
                    "rotation": {"x": w0 * a - a0 * w - b0 * c + c0 * b, "y": w0 * b + a0 * c - b0 * w - c0 * a,
                                 "z": w0 * c - a0 * b + b0 * a - c0 * w, "w": w0 * w + a0 * a + b0 * b + c0 * c}})
    return {"transforms": out}


def mu_color(mu, lo=0.05, hi=1.2):
    """The μ_px colour scale shared by the video and the Foxglove scene (RGB in [0, 1])."""
    import matplotlib
    cmap = matplotlib.colormaps["RdYlGn"]
    return cmap(np.clip((np.asarray(mu) - lo) / (hi - lo), 0, 1))[..., :3]


def terrain_texture(T, step: int, exaggeration: float = 6.0, grid: float = 5.0) -> np.ndarray:
    """RGB texture (uint8, rows from the +y edge) of the visual terrain: μ_px colours, shaded
    by the relief (a hillshade of the detrended heights, exaggerated so that a few
    centimetres of roughness and the drops read on a clip) with a grid every ``grid``
    metres along x and every metre across, so grades and speed can be read."""
    h = T.height[::step, ::step]
    dx, dy = T.dx * step, T.dy * step
    x = T.x[::step]
    plane = T.scenario.grade * x[None, :]
    z = (h - plane) * exaggeration
    gy, gx = np.gradient(z, dy, dx)
    # light from the front left, 40° high: Lambert on the surface normal (−gx, −gy, 1)
    az, alt = np.radians(135.0), np.radians(40.0)
    lx, ly, lz = np.cos(alt) * np.cos(az), np.cos(alt) * np.sin(az), np.sin(alt)
    shade = (-gx * lx - gy * ly + lz) / np.sqrt(gx * gx + gy * gy + 1.0)
    shade = 0.55 + 0.36 * np.clip(shade / lz, 0.0, 1.6)      # flat ground 0.91
    rgb = mu_color(T.mu[::step, ::step]) * np.clip(shade, 0.35, 1.15)[..., None]
    ys = T.y[::step]
    on_x = np.abs(((x + grid / 2) % grid) - grid / 2) < 0.51 * dx
    on_y = np.abs(((ys + 0.5) % 1.0) - 0.5) < 0.51 * dy
    rgb[:, on_x] *= 0.55
    rgb[on_y, :] *= 0.8
    return (np.clip(rgb, 0, 1)[::-1] * 255).astype(np.uint8)


MESH_DECIMALS = ((3, 3, 4), (3, 3, 3))    # of the mesh's points (x, y, z) and colours (r, g, b)


def _terrain_mesh(sim, x_max, dx, dy):
    """The terrain mesh's numbers: point coordinates (rounded to mm, heights to 0.1 mm),
    their RGB (to 1e-3) and the triangles' indices, two a cell, (a, a+1, a+nx) and
    (a+1, a+nx+1, a+nx), cells row by row (MESH_DECIMALS)."""
    T = sim.terrain
    x1 = min(T.x[-1], x_max if x_max is not None else T.x[-1])
    xs = np.arange(T.x[0], x1 + 1e-9, dx)
    ys = np.arange(T.y[0], T.y[-1] + 1e-9, dy)
    X, Y = np.meshgrid(xs, ys)
    h, mu = T.sample_grid(xs, ys, (0, 1))       # T.sample's bits at the grid's nodes
    (dx_, dy_, dz_), (dc, _, _) = MESH_DECIMALS
    xyz = np.column_stack([np.round(X.ravel(), dx_), np.round(Y.ravel(), dy_), np.round(h.ravel(), dz_)])
    rgb = np.round(mu_color(mu.ravel())[:, :3], dc)
    nx = len(xs)
    a = (np.arange(len(ys) - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel()
    idx = np.stack([a, a + 1, a + nx, a + 1, a + nx + 1, a + nx], axis=1).ravel()
    return xyz, rgb, idx


_MESH = "\x00mesh"      # where scene_json splices the mesh's points, colours and indices


def scene(sim, x_max: float | None = None, dx: float = 0.5, dy: float = 0.5) -> dict:
    """Terrain mesh (μ-coloured, decimated to dx × dy) and the vehicle's shapes."""
    xyz, rgb, idx = _terrain_mesh(sim, x_max, dx, dy)
    out = _scene(sim)
    tri = out["entities"][0]["triangles"][0]
    tri["points"] = [{"x": a, "y": b, "z": c} for a, b, c in xyz.tolist()]
    tri["colors"] = [{"r": r, "g": g, "b": b, "a": 1.0} for r, g, b in rgb.tolist()]
    tri["indices"] = idx.tolist()
    return out


def scene_json(sim, x_max: float | None = None, dx: float = 0.5, dy: float = 0.5) -> bytes:
    """orjson's bytes of :func:`scene`, without its ~10⁴ dicts: the mesh's numbers, rounded
    to fixed decimals, are written from their digits into a template of a point and of a
    colour (hemob_mj.records.splice_fixed; where one is not, through one orjson pass and
    records.splice), its indices by one orjson pass, and the three go into the rest of the
    scene's text in one join."""
    from .records import splice, splice_fixed
    xyz, rgb, idx = _terrain_mesh(sim, x_max, dx, dy)
    text = orjson.dumps(_scene(sim), option=orjson.OPT_SERIALIZE_NUMPY)
    opt = orjson.OPT_SERIALIZE_NUMPY

    def items(template, a, decimals):       # compiled: hemob_mj.records
        body = splice_fixed(template, a, decimals)
        if body is None:
            body = splice(template, orjson.dumps(np.ascontiguousarray(a), option=opt), *a.shape)
        return b"[" + body + b"]"
    parts = {b"points": items(b'{"x":%b,"y":%b,"z":%b}', xyz, MESH_DECIMALS[0]),
             b"colors": items(b'{"r":%b,"g":%b,"b":%b,"a":1.0}', rgb, MESH_DECIMALS[1]),
             b"indices": orjson.dumps(idx, option=opt)}
    marks = {k: orjson.dumps(_MESH + k.decode()) for k in parts}      # the markers' JSON strings
    out, at = [], 0
    for pos, k in sorted((text.index(m), k) for k, m in marks.items()):
        out += [text[at:pos], parts[k]]
        at = pos + len(marks[k])
    out.append(text[at:])
    return b"".join(out)


def _scene(sim) -> dict:
    """The scene's dict, the terrain mesh's lists held by markers."""
    v = sim.v
    pts, cols, idx = _MESH + "points", _MESH + "colors", _MESH + "indices"
    ts = stamp(0.0)
    ch = v.chassis
    box_z = ch.box_bottom_clearance + ch.size[2] / 2 - ch.cg_height
    ents = [{"timestamp": ts, "frame_id": "world", "id": "terrain", "frame_locked": False,
             "lifetime": {"sec": 0, "nsec": 0},
             "triangles": [{"pose": IDENTITY, "points": pts, "color": {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0},
                            "colors": cols, "indices": idx}], "cubes": [], "cylinders": []},
            {"timestamp": ts, "frame_id": "chassis", "id": "chassis", "frame_locked": True,
             "lifetime": {"sec": 0, "nsec": 0}, "triangles": [], "cylinders": [],
             "cubes": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": box_z},
                                 "orientation": IDENTITY["orientation"]},
                        "size": _v(ch.size), "color": {"r": 0.42, "g": 0.45, "b": 0.32, "a": 0.9}}]}]
    s2 = float(np.sqrt(0.5))
    for name in CORNERS:
        d = 2 * v.wheel.tire_radius
        ents.append({"timestamp": ts, "frame_id": name, "id": f"tire_{name}", "frame_locked": True,
                     "lifetime": {"sec": 0, "nsec": 0}, "triangles": [], "cubes": [{
                         "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                  "orientation": IDENTITY["orientation"]},
                         "size": {"x": 0.08, "y": v.wheel.tire_width + 0.02, "z": d * 0.9},
                         "color": {"r": 0.9, "g": 0.6, "b": 0.1, "a": 1.0}}],
                     "cylinders": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                             "orientation": {"x": s2, "y": 0.0, "z": 0.0, "w": s2}},
                                    "size": {"x": d, "y": d, "z": v.wheel.tire_width},
                                    "bottom_scale": 1.0, "top_scale": 1.0,
                                    "color": {"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0}}]})
    return {"deletions": [], "entities": ents}
