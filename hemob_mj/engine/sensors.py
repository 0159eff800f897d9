"""The vehicle's sensors as the compiled step evaluates them itself (MuJoCo's sensor stages
off during a kernel call): :func:`sensor_table` lays out a model's sensors, :func:`eval_sensors`
writes ``sensordata`` from them in MuJoCo's own operations, bit for bit (tests/test_kernel.py)."""
from __future__ import annotations

from hemob_mj.jitcache import njit
import numpy as np

# ------------------------------------------------------------------ the sensors the kernel evaluates
# A row of sensor_table per sensor: (kind, sensordata address, object, body, root body).
SK_POS, SK_AXIS_X, SK_AXIS_Y, SK_AXIS_Z, SK_QUAT, SK_LINVEL, SK_ANGVEL, SK_JOINTVEL = range(8)


def sensor_table(model) -> np.ndarray | None:
    """The model's sensors as rows for :func:`eval_sensors`, or None where any of them is
    one the kernel does not evaluate (then MuJoCo's own sensor stages stay on). Evaluated:
    framepos, frame x/y/z axis, framequat, framelinvel, frameangvel of a site in the world
    frame, and jointvel of a hinge or slide, without cutoff: what hemob_4x4.xml declares."""
    import mujoco
    S, O = mujoco.mjtSensor, mujoco.mjtObj
    kinds = {int(k): v for k, v in (
        (S.mjSENS_FRAMEPOS, SK_POS), (S.mjSENS_FRAMEXAXIS, SK_AXIS_X), (S.mjSENS_FRAMEYAXIS, SK_AXIS_Y),
        (S.mjSENS_FRAMEZAXIS, SK_AXIS_Z), (S.mjSENS_FRAMEQUAT, SK_QUAT), (S.mjSENS_FRAMELINVEL, SK_LINVEL),
        (S.mjSENS_FRAMEANGVEL, SK_ANGVEL))}
    rows = []
    for i in range(model.nsensor):
        t, obj = int(model.sensor_type[i]), int(model.sensor_objid[i])
        if model.sensor_cutoff[i] != 0 or model.sensor_refid[i] != -1 or model.sensor_noise[i] != 0:
            return None
        if t in kinds and model.sensor_objtype[i] == int(O.mjOBJ_SITE):
            b = int(model.site_bodyid[obj])
            rows.append((kinds[t], int(model.sensor_adr[i]), obj, b, int(model.body_rootid[b])))
        elif (t == int(S.mjSENS_JOINTVEL) and model.sensor_objtype[i] == int(O.mjOBJ_JOINT)
              and model.jnt_type[obj] in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))):
            rows.append((SK_JOINTVEL, int(model.sensor_adr[i]), int(model.jnt_dofadr[obj]), 0, 0))
        else:
            return None
    return np.array(rows, dtype=np.int64).reshape(-1, 5)


@njit(cache=True)
def eval_sensors(table, sensordata, site_xpos, site_xmat, site_quat, xquat, cvel, subtree_com, qvel):
    """``sensordata`` as MuJoCo's mj_sensorPos and mj_sensorVel write it after mj_step1, in
    their operations (bit for bit, tests/test_kernel.py): a site's position and axes are
    copied from site_xpos/site_xmat, its orientation is the body's times the site's
    (mju_mulQuat), its angular velocity the body's cvel and its linear velocity cvel's
    shifted from the tree's centre of mass to the site (mj_objectVelocity)."""
    for r in range(table.shape[0]):
        kind, a, o, b = table[r, 0], table[r, 1], table[r, 2], table[r, 3]
        if kind == SK_POS:
            sensordata[a] = site_xpos[o, 0]
            sensordata[a + 1] = site_xpos[o, 1]
            sensordata[a + 2] = site_xpos[o, 2]
        elif kind <= SK_AXIS_Z:
            c = kind - SK_AXIS_X
            sensordata[a] = site_xmat[o, c]
            sensordata[a + 1] = site_xmat[o, c + 3]
            sensordata[a + 2] = site_xmat[o, c + 6]
        elif kind == SK_QUAT:
            q0, q1, q2, q3 = xquat[b, 0], xquat[b, 1], xquat[b, 2], xquat[b, 3]
            p0, p1, p2, p3 = site_quat[o, 0], site_quat[o, 1], site_quat[o, 2], site_quat[o, 3]
            sensordata[a] = q0 * p0 - q1 * p1 - q2 * p2 - q3 * p3
            sensordata[a + 1] = q0 * p1 + q1 * p0 + q2 * p3 - q3 * p2
            sensordata[a + 2] = q0 * p2 - q1 * p3 + q2 * p0 + q3 * p1
            sensordata[a + 3] = q0 * p3 + q1 * p2 - q2 * p1 + q3 * p0
        elif kind == SK_LINVEL:
            root = table[r, 4]
            d0 = site_xpos[o, 0] - subtree_com[root, 0]
            d1 = site_xpos[o, 1] - subtree_com[root, 1]
            d2 = site_xpos[o, 2] - subtree_com[root, 2]
            w0, w1, w2 = cvel[b, 0], cvel[b, 1], cvel[b, 2]
            sensordata[a] = cvel[b, 3] - (d1 * w2 - d2 * w1)
            sensordata[a + 1] = cvel[b, 4] - (d2 * w0 - d0 * w2)
            sensordata[a + 2] = cvel[b, 5] - (d0 * w1 - d1 * w0)
        elif kind == SK_ANGVEL:
            sensordata[a] = cvel[b, 0]
            sensordata[a + 1] = cvel[b, 1]
            sensordata[a + 2] = cvel[b, 2]
        else:
            sensordata[a] = qvel[o]
