"""Foxglove-ready topics in run.mcap, JSON with Foxglove's official JSON Schemas
(``foxglove.FrameTransforms``, ``foxglove.SceneUpdate``: the ``@foxglove/schemas`` package's
own texts, shipped in hemob_mj/schemas/foxglove/; hemob_mj.io.log registers them).

* ``/tf`` — ``foxglove.FrameTransforms``: world → chassis, chassis → FL/FR/RL/RR (wheel
  frames spin with the wheels), at the log rate.
* ``/scene`` — ``foxglove.SceneUpdate``, once at t = 0: the terrain as a triangle mesh
  coloured by μ_px, the chassis box and the four tires, frame-locked to their frames, and
  on a route its path as a line on the ground.

Open run.mcap in Foxglove (or connect to ``hemob simulate --live``), add a 3D panel (fixed
frame ``world``, follow ``chassis``) and plot panels on ``/vehicle.v_x``, ``/wheels.slip[0]``,
``/driveline.u_hept`` and so on.
"""
from __future__ import annotations

import functools
from importlib import resources

import numpy as np
import orjson

from hemob_mj.mjcf.model import CORNERS
from hemob_mj.mjcf.texture import mu_color

FRAMES = (("world", "chassis"),) + tuple(("chassis", c) for c in CORNERS)   # /tf's, in order

# topic → (schema name, the file of its official JSON Schema in hemob_mj/schemas/foxglove/)
SCHEMAS = {"/tf": ("foxglove.FrameTransforms", "FrameTransforms.json"),
           "/scene": ("foxglove.SceneUpdate", "SceneUpdate.json")}


@functools.cache
def schema_text(topic: str) -> bytes:
    """The official JSON Schema of ``topic`` (/tf or /scene), the shipped file's bytes."""
    return (resources.files("hemob_mj") / "schemas" / "foxglove" / SCHEMAS[topic][1]).read_bytes()


def stamp(t: float) -> dict:
    """Simulation time ``t`` (s) as Foxglove's time: whole seconds and nanoseconds."""
    ns = round(t * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def transforms(sim, t: float) -> dict:
    """world → chassis → wheel frames from the simulator state (as a dict, see transforms_lists)."""
    d, b = sim.data, sim.tf_bodies
    return transforms_of(d.xpos[b], d.xquat[b], d.xmat[b], t)


def transforms_of(xpos, xquat, xmat, t: float) -> dict:
    """The same from the poses of (chassis, FL, FR, RL, RR): positions, quaternions (w, x, y,
    z), matrices."""
    P, Q = np.asarray(xpos).tolist(), np.asarray(xquat).tolist()
    return transforms_lists(P, Q, np.asarray(xmat[0]).ravel().tolist(), t)


def tf_values(P, Q, M) -> list:
    """The 35 numbers of /tf, frame by frame (FRAMES): translation x, y, z and rotation x, y, z,
    w; P the 5 positions, Q the 5 quaternions (w, x, y, z), M the chassis's 9 matrix entries.
    Wheels relative to the chassis: R_cᵀ·(p_i − p_c) and q_c* ⊗ q_i, in plain floats, in the
    same operations as kstate.tf_frames (which writes them into each log row), bit for bit."""
    (cx, cy, cz), (w0, a0, b0, c0) = P[0], Q[0]
    out = [cx, cy, cz, a0, b0, c0, w0]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = M
    for (px, py, pz), (w, a, b, c) in zip(P[1:], Q[1:]):
        dx, dy, dz = px - cx, py - cy, pz - cz
        out += [r00 * dx + r10 * dy + r20 * dz, r01 * dx + r11 * dy + r21 * dz,
                r02 * dx + r12 * dy + r22 * dz,
                w0 * a - a0 * w - b0 * c + c0 * b, w0 * b + a0 * c - b0 * w - c0 * a,
                w0 * c - a0 * b + b0 * a - c0 * w, w0 * w + a0 * a + b0 * b + c0 * c]
    return out


def transforms_lists(P, Q, M, t: float) -> dict:
    """/tf as a dict of Foxglove's field names (what hemob_mj.io.log.read_log gives back)."""
    return frame_transforms(tf_values(P, Q, M), t)


_MARK = "\x00"        # a placeholder string for a number in a template (no message holds it)


def template(msg) -> bytes:
    """orjson's text of ``msg`` (a dict of Foxglove's field names) with %b where it holds
    ``_MARK``: the layout that ``template % numbers`` fills with numbers' JSON text."""
    return orjson.dumps(msg).replace(b"%", b"%%").replace(orjson.dumps(_MARK), b"%b")


def frame_transforms(v, t: float) -> dict:
    """/tf's message (:func:`transforms_lists`' dict) from its 35 numbers (:func:`tf_values`)."""
    ts = stamp(t)
    return {"transforms": [
        {"timestamp": ts, "parent_frame_id": parent, "child_frame_id": child,
         "translation": dict(zip("xyz", v[7 * k:7 * k + 3])),
         "rotation": dict(zip("xyzw", v[7 * k + 3:7 * k + 7]))}
        for k, (parent, child) in enumerate(FRAMES)]}


@functools.cache
def tf_template() -> bytes:
    """/tf's text with %b for each value, frame by frame: its time stamp's text
    (:func:`stamp_texts`), then its 7 numbers (:func:`tf_values`' order)."""
    msg = frame_transforms([_MARK] * 35, 0.0)
    for f in msg["transforms"]:
        f["timestamp"] = _MARK
    return template(msg)


def stamp_texts(t) -> list[bytes]:
    """The JSON text of :func:`stamp` of each time of the array ``t`` (orjson's of the dict)."""
    ns = np.round(t * 1e9).astype(np.int64).tolist()          # round(t·1e9), as the log time
    return [b'{"sec":%d,"nsec":%d}' % divmod(x, 1_000_000_000) for x in ns]


def _terrain_grid(sim, x_max, dx, dy):
    """The terrain mesh's nodes, a (ny, nx) grid row by row: their coordinates (ny, nx, 3) and
    RGB (ny, nx, 3)."""
    T = sim.terrain
    x1 = min(T.x[-1], x_max if x_max is not None else T.x[-1])
    xs = np.arange(T.x[0], x1 + 1e-9, dx)
    ys = np.arange(T.y[0], T.y[-1] + 1e-9, dy)
    X, Y = np.meshgrid(xs, ys)
    h, mu = T.sample_grid(xs, ys, (0, 1))       # T.sample's bits at the grid's nodes
    xyz = np.stack([X, Y, h], axis=-1)
    rgb = mu_color(mu.ravel())[:, :3].reshape(len(ys), len(xs), 3)
    return xyz, rgb


def _cells(ny, nx):
    """The triangles' indices of a (ny, nx) grid of nodes, two a cell, (a, a+1, a+nx) and
    (a+1, a+nx+1, a+nx), cells row by row."""
    a = (np.arange(ny - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel()
    return np.stack([a, a + 1, a + nx, a + 1, a + nx + 1, a + nx], axis=1).ravel()


def _terrain_mesh(sim, x_max, dx, dy):
    """The terrain mesh's point coordinates, their RGB and the triangles' indices."""
    xyz, rgb = _terrain_grid(sim, x_max, dx, dy)
    ny, nx = xyz.shape[:2]
    return xyz.reshape(-1, 3), rgb.reshape(-1, 3), _cells(ny, nx)


def _color(r, g, b, a=1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _pose(x=0.0, y=0.0, z=0.0, q=(0.0, 0.0, 0.0, 1.0)) -> dict:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": dict(zip("xyzw", q))}


_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _entity(frame_id, id, frame_locked=False, **primitives) -> dict:
    """A SceneEntity at t = 0, for ever, every field of the schema present (those it does
    not use empty)."""
    return {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": frame_id, "id": id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked, "metadata": [],
            **{k: primitives.get(k, []) for k in _PRIMITIVES}}


def _objects(keys, n) -> bytes:
    """The text of a JSON list of ``n`` objects of the number fields ``keys``, %b for each."""
    one = b"{" + b",".join(b'"%b":%%b' % k.encode() for k in keys) + b"}"
    return b"[" + b",".join([one] * n) + b"]"


ROUTE_LIFT = 0.05     # m, the route's line drawn this far above the ground


def route_line(sim, step: float = 0.5) -> dict:
    """The route as a LinePrimitive (a LINE_STRIP on the ground, every ``step`` m of its
    path and at its ends), in the world frame."""
    t = sim.route.table
    s = t[:, 2]
    n = max(2, int(np.ceil(s[-1] / step)) + 1)
    at = np.linspace(0.0, s[-1], n)
    x, y = np.interp(at, s, t[:, 0]), np.interp(at, s, t[:, 1])
    z = sim.terrain.height_at(x, y) + ROUTE_LIFT
    return {"type": 0, "pose": _pose(), "thickness": 0.15, "scale_invariant": False,
            "points": [{"x": float(a), "y": float(b), "z": float(c)} for a, b, c in zip(x, y, z)],
            "color": _color(0.1, 0.45, 0.95), "colors": [], "indices": []}


def _vehicle_entities(sim) -> tuple[list, list]:
    """The chassis's entity and the tires' (frame-locked to their frames)."""
    v = sim.v
    ch = v.chassis
    box_z = ch.box_bottom_clearance + ch.size[2] / 2 - ch.cg_height
    box = {"pose": _pose(z=box_z), "size": dict(zip("xyz", map(float, ch.size))),
           "color": _color(0.42, 0.45, 0.32, 0.9)}
    s2 = float(np.sqrt(0.5))
    d, w = 2 * v.wheel.tire_radius, v.wheel.tire_width
    tires = [_entity(
        name, f"tire_{name}", True,
        cubes=[{"pose": _pose(), "size": {"x": 0.08, "y": w + 0.02, "z": d * 0.9},
                "color": _color(0.9, 0.6, 0.1)}],
        cylinders=[{"pose": _pose(q=(s2, 0.0, 0.0, s2)), "size": {"x": d, "y": d, "z": w},
                    "bottom_scale": 1.0, "top_scale": 1.0, "color": _color(0.1, 0.1, 0.1)}])
        for name in CORNERS]
    return [_entity("chassis", "chassis", True, cubes=[box])], tires


def _has_route(sim) -> bool:
    route = getattr(sim, "route", None)
    return route is not None and not route.default


# the terrain's triangle list, its numbers' texts in place of _MARK (the template's %b)
_TERRAIN = {"pose": _pose(), "points": _MARK, "color": _color(0.5, 0.5, 0.5), "colors": _MARK,
            "indices": _MARK}


def scene(sim, x_max: float | None = None, dx: float = 0.5, dy: float = 0.5) -> bytes:
    """/scene's message for run.mcap, JSON: the terrain mesh (μ-coloured, decimated to dx × dy,
    up to ``x_max``), the route and the vehicle's shapes (a live view streams :func:`live_scene`)."""
    xyz, rgb, idx = _terrain_mesh(sim, x_max, dx, dy)
    chassis, tires = _vehicle_entities(sim)
    ents = [_entity("world", "terrain", triangles=[_TERRAIN]), *chassis]
    if _has_route(sim):
        ents.append(_entity("world", "route", lines=[route_line(sim)]))
    ents += tires
    return template({"deletions": [], "entities": ents}) % _mesh_texts(xyz, rgb, idx)


# the most bytes of a live view's message (a /scene is cut up): half the 1 MiB that WebSocket
# clients take by default (Python's websockets)
LIVE_MESSAGE_BYTES = 512 * 1024
# a first, high guess at a terrain node's bytes in a tile (about 140); a tile too large is halved
_NODE_BYTES = 256


def live_scene(sim, x_max: float | None = None, dx: float = 0.5, dy: float = 0.5,
               max_bytes: int = LIVE_MESSAGE_BYTES) -> list[bytes]:
    """/scene for the live view: :func:`scene`'s entities in SceneUpdate messages of at most
    ``max_bytes`` each. The mesh is cut into tiles (``terrain/0`` …: blocks of cells sharing
    their edge nodes) and a long route into pieces (``route/0`` …, sharing end points), then
    the entities are packed in :func:`scene`'s order into as few messages as hold them. A
    terrain or route that fits whole keeps its id."""
    xyz, rgb = _terrain_grid(sim, x_max, dx, dy)
    tiles = []
    ny, nx = xyz.shape[:2]
    nodes = max(4, (max_bytes - 1024) // _NODE_BYTES)      # a tile's nodes, first guess
    tr = max(1, min(ny - 1, int(np.sqrt(nodes)) - 1))           # its cells, rows × columns
    tc = max(1, min(nx - 1, nodes // (tr + 1) - 1))
    for r0 in range(0, max(ny - 1, 1), tr):
        for c0 in range(0, max(nx - 1, 1), tc):
            _tiles(xyz, rgb, r0, min(r0 + tr, ny - 1), c0, min(c0 + tc, nx - 1), max_bytes, tiles)
    chassis, tires = _vehicle_entities(sim)
    ents = [t % orjson.dumps("terrain" if len(tiles) == 1 else f"terrain/{k}")
            for k, t in enumerate(tiles)]
    ents += [orjson.dumps(e) for e in chassis]
    if _has_route(sim):
        line = route_line(sim)
        pieces = []
        _route_pieces(line, 0, len(line["points"]) - 1, max_bytes, pieces)
        ents += [orjson.dumps(_entity("world", "route" if len(pieces) == 1 else f"route/{k}",
                                      lines=[p])) for k, p in enumerate(pieces)]
    ents += [orjson.dumps(e) for e in tires]
    head, tail = b'{"deletions":[],"entities":[', b"]}"
    out, group, size = [], [], len(head) + len(tail)
    for e in ents:
        if group and size + len(e) + 1 > max_bytes:
            out.append(head + b",".join(group) + tail)
            group, size = [], len(head) + len(tail)
        group.append(e)
        size += len(e) + 1
    out.append(head + b",".join(group) + tail)
    return out


def _tiles(xyz, rgb, r0, r1, c0, c1, max_bytes, out) -> None:
    """The text of the terrain entity over nodes r0..r1 × c0..c1 (inclusive) into ``out``, %b
    where its id goes (its only %), halved along its longer side until it fits ``max_bytes``."""
    p, c = xyz[r0:r1 + 1, c0:c1 + 1], rgb[r0:r1 + 1, c0:c1 + 1]
    ny, nx = p.shape[:2]
    ent = template(_entity("world", _MARK, triangles=[_TERRAIN]))
    text = ent % ((b"%b",) + _mesh_texts(p.reshape(-1, 3), c.reshape(-1, 3), _cells(ny, nx)))
    if len(text) + 64 <= max_bytes or (r1 - r0 <= 1 and c1 - c0 <= 1):
        out.append(text)
        return
    if r1 - r0 >= c1 - c0:
        m = (r0 + r1) // 2
        _tiles(xyz, rgb, r0, m, c0, c1, max_bytes, out)
        _tiles(xyz, rgb, m, r1, c0, c1, max_bytes, out)
    else:
        m = (c0 + c1) // 2
        _tiles(xyz, rgb, r0, r1, c0, m, max_bytes, out)
        _tiles(xyz, rgb, r0, r1, m, c1, max_bytes, out)


def _route_pieces(line, a, b, max_bytes, out) -> None:
    """``line`` (a LinePrimitive) from its point a to b (inclusive) into ``out``, halved
    until its entity fits in a message of ``max_bytes``."""
    piece = dict(line, points=line["points"][a:b + 1])
    if len(orjson.dumps(_entity("world", "route/0000", lines=[piece]))) + 64 <= max_bytes or b - a <= 1:
        out.append(piece)
        return
    m = (a + b) // 2
    _route_pieces(line, a, m, max_bytes, out)
    _route_pieces(line, m, b, max_bytes, out)


def _mesh_texts(xyz, rgb, idx) -> tuple[bytes, bytes, bytes]:
    """The JSON texts of a triangle list's points, colours and indices (``xyz`` and ``rgb``
    (n, 3), opaque), the numbers of all three in one orjson pass, no Python object a point."""
    rgba = np.column_stack([rgb, np.ones(len(rgb))])
    nums = orjson.dumps([xyz.ravel(), rgba.ravel(), idx], option=orjson.OPT_SERIALIZE_NUMPY)
    pts, cols, ind = nums[2:-2].split(b"],[")
    return (_objects("xyz", len(xyz)) % tuple(pts.split(b",")),
            _objects("rgba", len(rgba)) % tuple(cols.split(b",")), b"[" + ind + b"]")
