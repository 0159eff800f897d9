"""Foxglove-ready topics in run.mcap, as Foxglove's own messages (the SDK's ``foxglove.messages``,
protobuf encoding with the official ``foxglove.*`` schemas; hemob_mj.log writes them).

* ``/tf`` — ``foxglove.FrameTransforms``: world → chassis, chassis → FL/FR/RL/RR (wheel
  frames spin with the wheels), at the log rate.
* ``/scene`` — ``foxglove.SceneUpdate``, once at t = 0: the terrain as a triangle mesh
  coloured by μ_px, the chassis box and the four tires, frame-locked to their frames.

Open run.mcap in Foxglove (or connect to ``hemob simulate --live``), add a 3D panel (fixed
frame ``world``, follow ``chassis``) and plot panels on ``/vehicle.v_x``, ``/wheels.slip[0]``,
``/driveline.u_hept`` and so on.
"""
from __future__ import annotations

import numpy as np
from foxglove.messages import (Color, CubePrimitive, CylinderPrimitive, Duration, FrameTransform,
                               FrameTransforms, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
                               Timestamp, TriangleListPrimitive, Vector3)

from .model import CORNERS
from .texture import mu_color

FRAMES = (("world", "chassis"),) + tuple(("chassis", c) for c in CORNERS)   # /tf's, in order


def stamp(t: float) -> dict:
    """Simulation time ``t`` (s) as Foxglove's time: whole seconds and nanoseconds."""
    ns = round(t * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def timestamp(t: float) -> Timestamp:
    return Timestamp(**stamp(t))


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
    kernel's operations (kernel._tf_frames writes the same numbers into each log row)."""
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
    """/tf as a dict of Foxglove's field names (what hemob_mj.log.read_log gives back)."""
    v, ts = tf_values(P, Q, M), stamp(t)
    return {"transforms": [
        {"timestamp": ts, "parent_frame_id": parent, "child_frame_id": child,
         "translation": dict(zip("xyz", v[7 * k:7 * k + 3])),
         "rotation": dict(zip("xyzw", v[7 * k + 3:7 * k + 7]))}
        for k, (parent, child) in enumerate(FRAMES)]}


_SLOTS = tuple((7 * k, parent, child) for k, (parent, child) in enumerate(FRAMES))


def frame_transforms(v, t: float) -> FrameTransforms:
    """/tf's message from its 35 numbers (:func:`tf_values`) at time ``t``."""
    ns = round(t * 1e9)
    ts = Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
    V3, Q, F = Vector3, Quaternion, FrameTransform
    return FrameTransforms(transforms=[
        F(timestamp=ts, parent_frame_id=parent, child_frame_id=child,
          translation=V3(x=v[k], y=v[k + 1], z=v[k + 2]),
          rotation=Q(x=v[k + 3], y=v[k + 4], z=v[k + 5], w=v[k + 6]))
        for k, parent, child in _SLOTS])


def _terrain_mesh(sim, x_max, dx, dy):
    """The terrain mesh's numbers: point coordinates, their RGB and the triangles' indices,
    two a cell, (a, a+1, a+nx) and (a+1, a+nx+1, a+nx), cells row by row."""
    T = sim.terrain
    x1 = min(T.x[-1], x_max if x_max is not None else T.x[-1])
    xs = np.arange(T.x[0], x1 + 1e-9, dx)
    ys = np.arange(T.y[0], T.y[-1] + 1e-9, dy)
    X, Y = np.meshgrid(xs, ys)
    h, mu = T.sample_grid(xs, ys, (0, 1))       # T.sample's bits at the grid's nodes
    xyz = np.column_stack([X.ravel(), Y.ravel(), h.ravel()])
    rgb = mu_color(mu.ravel())[:, :3]
    nx = len(xs)
    a = (np.arange(len(ys) - 1)[:, None] * nx + np.arange(nx - 1)[None, :]).ravel()
    idx = np.stack([a, a + 1, a + nx, a + 1, a + nx + 1, a + nx], axis=1).ravel()
    return xyz, rgb, idx


def _rgba(r, g, b, a=1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def _pose(x=0.0, y=0.0, z=0.0, q=(0.0, 0.0, 0.0, 1.0)) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def scene(sim, x_max: float | None = None, dx: float = 0.5, dy: float = 0.5) -> SceneUpdate:
    """Terrain mesh (μ-coloured, decimated to dx × dy, up to ``x_max``) and the vehicle's shapes."""
    xyz, rgb, idx = _terrain_mesh(sim, x_max, dx, dy)
    v = sim.v
    ts, forever = timestamp(0.0), Duration(sec=0, nsec=0)
    ch = v.chassis
    box_z = ch.box_bottom_clearance + ch.size[2] / 2 - ch.cg_height
    terrain = TriangleListPrimitive(
        pose=_pose(), points=[Point3(x=a, y=b, z=c) for a, b, c in xyz.tolist()],
        color=_rgba(0.5, 0.5, 0.5), colors=[_rgba(r, g, b) for r, g, b in rgb.tolist()], indices=idx.tolist())
    box = CubePrimitive(pose=_pose(z=box_z), size=Vector3(**dict(zip("xyz", map(float, ch.size)))),
                        color=_rgba(0.42, 0.45, 0.32, 0.9))
    ents = [SceneEntity(timestamp=ts, frame_id="world", id="terrain", lifetime=forever, triangles=[terrain]),
            SceneEntity(timestamp=ts, frame_id="chassis", id="chassis", lifetime=forever, frame_locked=True,
                        cubes=[box])]
    s2 = float(np.sqrt(0.5))
    d, w = 2 * v.wheel.tire_radius, v.wheel.tire_width
    for name in CORNERS:
        ents.append(SceneEntity(
            timestamp=ts, frame_id=name, id=f"tire_{name}", lifetime=forever, frame_locked=True,
            cubes=[CubePrimitive(pose=_pose(), size=Vector3(x=0.08, y=w + 0.02, z=d * 0.9),
                                 color=_rgba(0.9, 0.6, 0.1))],
            cylinders=[CylinderPrimitive(pose=_pose(q=(s2, 0.0, 0.0, s2)), size=Vector3(x=d, y=d, z=w),
                                         bottom_scale=1.0, top_scale=1.0, color=_rgba(0.1, 0.1, 0.1))]))
    return SceneUpdate(deletions=[], entities=ents)
