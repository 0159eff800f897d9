"""The compiled step: every per-physics-step computation of :class:`hemob_mj.sim.Simulation`
in one numba kernel that also calls MuJoCo's ``mj_step1``/``mj_step2`` (C, through
function pointers), so that no Python runs between control and log instants.

The kernel is a twin of the reference path (``Simulation._step_reference``, the numpy
force law of :mod:`hemob_mj.tire`, :mod:`hemob_mj.driveline`, :mod:`hemob_mj.indices`),
in the same order and with the same formulas, and tests compare the two: the force law
on random states to 1e-12, whole runs to 0.1 %. It keeps no state of its own: everything
lives in the arrays a Simulation owns (``P`` parameters, ``S`` state, ``O`` outputs), so
several simulations share a process, and threads may step different ones (``nogil``).

Compiled code is cached (``cache=True``, in ``__pycache__`` beside this file or under
``NUMBA_CACHE_DIR``): only the first run after installing pays for the compilation.
"""
from __future__ import annotations

import ctypes
import glob
import math
import os

import numba
import numba.experimental.function_type
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

# ------------------------------------------------------------------ layout of P (parameters)
(P_DT, P_SIGMA, P_VEPS, P_KALPHA, P_ZETA, P_JSPIN, P_MCORNER, P_TIRE_R, P_TIRE_K, P_TIRE_C, P_DRAG,
 P_RZ_STATIC, P_UFD, P_K, P_ULOCK, P_URATE, P_BCAP, P_BMODEL, P_EDDY_WC, P_EDDY_TAU,
 P_SERVO_KP, P_SERVO_KI, P_GOV_KP, P_GOV_KI, P_TMAX, P_PMAX, P_RAMP, P_PROTO, P_POWER, P_MEAN_FROM,
 P_TX0, P_TDX, P_TNX, P_TY0, P_TDY, P_TNY, P_HEPTU, P_NSAMP, P_MID) = range(39)
P_RW = 40          # 4: rolling radii r_w^0
P_SHAFT_J = 44     # 3: shaft inertias (input, ring/prop, carrier/prop)
P_WCOEF = 47       # 4: tendon coefficient of each wheel in its gear equality
P_GATE = 51        # 1: test rims and chassis against the terrain only near it; 0: always
P_GATE_MARGIN = 52  # m, clearance below which a body's collisions are switched on
P_RIM_R = 53       # m, rim (bump stop) radius
P_BOX = 54         # 3: chassis collision box half sizes; 3 more: its centre in the chassis frame
P_CONTYPE = 60     # the collision bodies' contype, conaffinity when switched on
P_CONAFF = 61
P_GATE_EVERY = 62  # steps between gate evaluations
P_RIM_HW = 63      # m, rim half width
P_DSBL_CONTACT = 64  # the mjDSBL_CONTACT bit, set while no gated body is near the ground; 0: never
# the driver and lane keeping in the kernel (a run whose u controller is constant or absent)
(P_KDRIVE, P_CSTEPS, P_LSTEPS, P_SPEED, P_LK_A, P_LK_MAX, P_LK_KE, P_LK_KR, P_LK_VS, P_GOAL,
 P_END_X, P_IMMOBILE, P_ROW_BASE, P_POWER_DRIVES, P_WINDOW, P_WINDOW_DX) = range(65, 81)
# the optimized and adaptive u controllers in the kernel (P_KCTRL: KCTRL_*)
(P_KCTRL, P_CTRL_DT, P_MASS, P_QS_POWER, P_QS_BW, P_QS_MARGIN, P_QS_TAU, P_QS_ITER, P_UMAX,
 P_KA_LAM, P_KA_SMIN, P_KA_NOISE2, P_NCAND) = range(81, 94)
# the vehicle's sensors evaluated by the kernel (sensor_table) while MuJoCo's are off
P_OWN_SENSORS = 94  # 1: the kernel writes sensordata after each mj_step1; 0: MuJoCo does
P_DSBL_SENSOR = 95  # the mjDSBL_SENSOR bit, set for the duration of a kernel call; 0: never
P_SIZE = 96
P_CAND = P_SIZE    # P_NCAND candidate ratios u from here: P has P_SIZE + P_NCAND entries
KCTRL_NONE, KCTRL_OPTIMIZED, KCTRL_ADAPTIVE = 0, 1, 2

# ------------------------------------------------------------------ layout of S (state)
(S_SLIP, ) = (0, )              # 4
S_TANA = 4                      # 4
(S_GOV_I, S_GOV_T, S_BRK_I, S_BRK_T, S_BRK_F, S_BRK_TGT, S_UREF, S_UCMD, S_W0CMD, S_STEER, S_EIN,
 S_EBRK, S_EWHL, S_MINWMI, S_MINVMI, S_UMEAS, S_STEPS, S_ETASUM, S_GATED, S_GATE_ON,
 S_VXPREV, S_VSTAR, S_KSKIP, S_XSTART, S_RHEAD, S_RLEN, S_WARN0, S_NCTRL, S_STOP,
 S_FDEM, S_DEMAND, S_DSET, S_ULAST) = range(8, 41)
S_THETA = 41       # 8: the adaptive estimates μ̂, k̂ of each wheel (S_THETA + 2·i + j)
S_PCOV = 49        # 16: their covariances (S_PCOV + 4·i + 2·a + b)
S_SIZE = 65
STOP_GOAL, STOP_END, STOP_IMMOBILE, STOP_NONFINITE = 1, 2, 3, 4   # S_STOP: why the rows stopped

# ------------------------------------------------------------------ layout of O (outputs of the step)
O_FX, O_FY, O_RX, O_RZ, O_VX, O_OMEGA, O_MU, O_K, O_FR, O_TORQUE, O_WMI = (4 * i for i in range(11))
O_WPOS = 44                     # 12: wheel-centre positions (4 × 3)
(O_TBRK, O_TIN, O_W0, O_WRING, O_PIN, O_PBRK, O_PSHAFT, O_VMI, O_KA1, O_KA2, O_RA0, O_RAS, O_MH1,
 O_MH2, O_VA, O_VAS, O_SDA, O_ETA, O_CVX) = range(56, 75)
O_SIZE = 75

# ------------------------------------------------------------------ layout of IX (indices into MuJoCo arrays)
IX_SPOS = 0        # 12 sensordata addresses: wheel position (4 × 3)
IX_SVEL = 12       # 12: wheel linear velocity
IX_SAXIS = 24      # 12: spin axis
IX_SOMEGA = 36     # 4: spin rate
IX_SCVEL = 40      # 3: chassis linear velocity
IX_SCQUAT = 43     # 4: chassis orientation
IX_WBODY = 47      # 4: wheel bodies
IX_CBODY = 51
IX_SPIN = 52       # 4: spin dofs
IX_DOF_IN = 56
IX_DOF_RING = 57
IX_SHAFTS = 58     # 3
IX_WEQ = 61        # 4: gear equality of each wheel
IX_STEER = 65      # 2 actuators
IX_PU = 67
IX_NEQ = 68
IX_SCPOS = 69      # 3: chassis position sensor
IX_RIMGEOM = 72    # 4: rim geoms
IX_BOXGEOM = 76    # chassis collision box geom
IX_DSBL = 77       # byte offset of opt.disableflags in mjModel
IX_SCANG = 78      # 3: chassis angular velocity sensor
IX_WARN = 81       # byte offset of warning[0].number in mjData (mjWarningStat: 2 ints)
IX_NWARN = 82
IX_TIMECB = 83     # address of libmujoco's mjcb_time, cleared for a kernel call; 0: left alone
IX_SIZE = 84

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


@numba.njit(cache=True)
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


# ------------------------------------------------------------------ layout of a log row (rows buffer)
R_T, R_UCMD, R_W0CMD, R_STEER = 0, 1, 2, 3
R_ROLL, R_PITCH, R_YAW, R_VX = 4, 5, 6, 7      # the chassis angles and V_x, as Simulation.row_of
R_SD = 8


def row_layout(nsd: int, nb: int) -> dict:
    """Column offsets of a row: time, commands, sensordata, the /tf bodies' xpos, xquat,
    xmat, the kernel's O and S, then the /tf frames (7 each: translation, rotation x y z w;
    the first body in the world, the others in the first's frame), as :func:`advance`
    writes them."""
    xpos = R_SD + nsd
    xquat = xpos + 3 * nb
    xmat = xquat + 4 * nb
    o = xmat + 9 * nb
    s = o + O_SIZE
    tf = s + S_SIZE
    return {"sd": R_SD, "xpos": xpos, "xquat": xquat, "xmat": xmat, "O": o, "S": s, "tf": tf,
            "width": tf + 7 * nb}

STATUS_OK, STATUS_TIRE, STATUS_BADQACC, STATUS_STATE, STATUS_WARNING, STATUS_ROW = 0, 1, 2, 3, 4, 5
FRICTION_DOF = 1   # mjCNSTR_FRICTION_DOF
V_ROLL_REG = 0.1
OMEGA_MIN = 2.0


@intrinsic
def _voidptr(typingctx, addr):
    """An integer address as a void pointer (for numba.carray)."""
    sig = types.voidptr(types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return sig, codegen


_STEP_SIG = types.void(types.intp, types.intp)


class _CFunction(types.WrapperAddressProtocol):
    """A C function of libmujoco, ``void f(const mjModel*, mjData*)``, passed to the kernel
    as an argument (a run-time address, so the compiled kernel stays cacheable)."""

    def __init__(self, lib, name):
        self.addr = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
        self.name = name

    def __wrapper_address__(self):
        return self.addr

    def signature(self):
        return _STEP_SIG


_LIB = None
_CDLL = None


def _libmujoco():
    """The libmujoco that the ``mujoco`` package loaded (dlopen hands back the same one)."""
    global _CDLL
    if _CDLL is None:
        import mujoco
        here = os.path.dirname(mujoco.__file__)
        cands = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) +
                       glob.glob(os.path.join(here, "libmujoco*.dylib")) +
                       glob.glob(os.path.join(here, "mujoco.dll")))
        if not cands:
            raise RuntimeError("hemob kernel: libmujoco not found beside the mujoco package")
        _CDLL = ctypes.CDLL(cands[0])
    return _CDLL


def mujoco_steps():
    """(mj_step1, mj_step2) of the libmujoco that the ``mujoco`` package loaded."""
    global _LIB
    if _LIB is None:
        lib = _libmujoco()
        _LIB = (_CFunction(lib, "mj_step1"), _CFunction(lib, "mj_step2"))
    return _LIB


def timer_callback_address() -> int:
    """Address of libmujoco's global ``mjcb_time``, or 0 where it cannot be found. The
    ``mujoco`` bindings install a clock there for the whole process, so that MuJoCo times
    each stage of every step (mjData.timer): about 20 clock reads, 0.6 µs of a 7.5 µs step."""
    try:
        return ctypes.addressof(ctypes.c_void_p.in_dll(_libmujoco(), "mjcb_time"))
    except (ValueError, OSError, RuntimeError):
        return 0


def struct_offsets(model, data) -> tuple[int, int, int]:
    """Byte offsets in mjData of ``efc_force``, ``efc_type`` (pointers into the arena, which
    move as constraints come and go) and ``time``: found by matching addresses and a
    sentinel value, so nothing depends on a header's layout."""
    import mujoco
    mujoco.mj_forward(model, data)
    base = data._address
    want = {"qpos": data.qpos.ctypes.data}
    if data.nefc == 0:
        raise RuntimeError("hemob kernel: no constraint rows to locate efc_force")
    want["efc_force"] = data.efc_force.ctypes.data
    want["efc_type"] = data.efc_type.ctypes.data
    found: dict[str, int] = {}
    page = 4096
    off = 0
    while len(found) < 3 and off < 64 * 2**20:
        buf = np.frombuffer(ctypes.string_at(base + off, page), dtype=np.uint64)
        for name, addr in want.items():
            if name not in found:
                hit = np.flatnonzero(buf == np.uint64(addr))
                if hit.size:
                    found[name] = off + 8 * int(hit[0])
        off += page
    if len(found) < 3:
        raise RuntimeError("hemob kernel: cannot locate efc pointers in mjData")
    t0 = data.time
    sentinel = 8.765432101234567e5
    data.time = sentinel
    raw = np.frombuffer(ctypes.string_at(base, found["qpos"]), dtype=np.float64, count=found["qpos"] // 8)
    hit = np.flatnonzero(raw == sentinel)
    data.time = t0
    if hit.size != 1:
        raise RuntimeError("hemob kernel: cannot locate mjData.time")
    return found["efc_force"], found["efc_type"], 8 * int(hit[0])


def disableflags_offset(model) -> int:
    """Byte offset in mjModel of ``opt.disableflags``, found with a sentinel value (so that
    nothing depends on a header's layout): the collision gate sets mjDSBL_CONTACT there
    while no body can touch the terrain."""
    base = model._address
    old = model.opt.disableflags
    hits = None
    for sentinel in (0x2A5C3E71, 0x1B3D5F17):
        model.opt.disableflags = sentinel
        raw = np.frombuffer(ctypes.string_at(base, 1 << 16), dtype=np.int32)
        now = set(np.flatnonzero(raw == sentinel).tolist())
        hits = now if hits is None else hits & now
    model.opt.disableflags = old
    if hits is None or len(hits) != 1:
        raise RuntimeError("hemob kernel: cannot locate mjModel.opt.disableflags")
    return 4 * hits.pop()


# ================================================================== the force law, one wheel
@numba.njit(cache=True, inline="always")
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@numba.njit(cache=True)
def tire_wheel(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r,
               sigma, v_eps, k_alpha, zeta, j_spin, m_corner, dt):
    """One wheel of :func:`hemob_mj.tire.tire_step`, scalar: (s', tan_a', F_x, F_y, R_x)."""
    v_t = omega * r_w
    g = dt / sigma
    v_ref = math.hypot(max(abs(v_t), abs(v_x)), v_eps)
    s_new = (s + g * (v_t - v_x)) / (1.0 + g * v_ref)
    f_peak = mu * r_z
    c_x = f_peak * k * math.exp(-k * abs(s_new))
    d_x = 2.0 * zeta * math.sqrt(c_x * sigma * j_spin) / r_w
    f_x = mu * r_z * _sign(s_new) * (1.0 - math.exp(-k * abs(s_new))) + d_x * (s_new - s) / dt
    f_x = min(max(f_x, -f_peak), f_peak)
    a_new = (tan_a + g * v_y) / (1.0 + g * math.hypot(v_x, v_eps))
    alpha = math.atan(a_new)
    c_y = f_peak * k_alpha * math.exp(-k_alpha * abs(alpha))
    d_y = 2.0 * zeta * math.sqrt(c_y * sigma * m_corner)
    f_y = -(f_peak * _sign(alpha) * (1.0 - math.exp(-k_alpha * abs(alpha))) + d_y * (a_new - tan_a) / dt)
    room = math.sqrt(max(f_peak * f_peak - f_x * f_x, 0.0))
    f_y = min(max(f_y, -room), room)
    r_x = -f_r * r_z * v_x / math.sqrt(v_x * v_x + V_ROLL_REG * V_ROLL_REG)
    return s_new, a_new, f_x, f_y, r_x


@numba.njit(cache=True)
def tire_step_arrays(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r,
                     sigma, v_eps, k_alpha, zeta, j_spin, m_corner, dt):
    """The vectorized signature of :func:`hemob_mj.tire.tire_step` (for the tests)."""
    n = s.shape[0]
    out = np.empty((5, n))
    for i in range(n):
        a, b, c, d, e = tire_wheel(s[i], tan_a[i], omega[i], r_w[i], v_x[i], v_y[i], r_z[i], mu[i], k[i],
                                   f_r[i], sigma, v_eps, k_alpha, zeta, j_spin, m_corner, dt)
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = a, b, c, d, e
    return out


@numba.njit(cache=True)
def normal_force(defl, rate, stiffness, damping):
    if defl > 0.0:
        return max(stiffness * defl + damping * rate, 0.0)
    return 0.0


# ================================================================== terrain
@numba.njit(cache=True, inline="always")
def _cell(px, py, x0, dx, nx, y0, dy, ny):
    """The grid cell of a point (its first node's index, clamped as Terrain.sample_stacked
    clamps) and the point's fractions (tx, ty) across it."""
    fx = min(max((px - x0) / dx, 0.0), nx - 1.000001)
    fy = min(max((py - y0) / dy, 0.0), ny - 1.000001)
    i = int(fx)
    j = int(fy)
    return j * nx + i, fx - i, fy - j


@numba.njit(cache=True, inline="always")
def _height(maps, base, tx, ty, nx, dx, dy, out):
    """(h, dh/dx, dh/dy) of the bilinear height surface in a cell, into out[0:3]."""
    v00 = maps[0, base]
    v10 = maps[0, base + 1]
    v01 = maps[0, base + nx]
    v11 = maps[0, base + nx + 1]
    a = v00 + (v10 - v00) * tx
    b = v01 + (v11 - v01) * tx
    out[0] = a + (b - a) * ty
    out[1] = ((v10 - v00) * (1 - ty) + (v11 - v01) * ty) / dx
    out[2] = (b - a) / dy


@numba.njit(cache=True)
def terrain_sample(maps, px, py, x0, dx, nx, y0, dy, ny, out):
    """Bilinear (h, dh/dx, dh/dy, μ_px, k, f_r) at one point, as Terrain.sample_stacked."""
    base, tx, ty = _cell(px, py, x0, dx, nx, y0, dy, ny)
    _height(maps, base, tx, ty, nx, dx, dy, out)
    for q in range(1, 4):
        v00 = maps[q, base]
        a = v00 + (maps[q, base + 1] - v00) * tx
        v01 = maps[q, base + nx]
        b = v01 + (maps[q, base + nx + 1] - v01) * tx
        out[2 + q] = a + (b - a) * ty


@numba.njit(cache=True)
def terrain_height_sample(maps, px, py, x0, dx, nx, y0, dy, ny, out):
    """The (h, dh/dx, dh/dy) of :func:`terrain_sample`, in its operations (the tire's side
    samples, which need no μ_px, k or f_r)."""
    base, tx, ty = _cell(px, py, x0, dx, nx, y0, dy, ny)
    _height(maps, base, tx, ty, nx, dx, dy, out)


@numba.njit(cache=True)
def terrain_points(maps, px, py, x0, dx, nx, y0, dy, ny):
    """(μ_px, k, f_r) at points, as Terrain.sample: the controllers' terrain oracle."""
    n = px.shape[0]
    out = np.empty((3, n))
    smp = np.empty(6)
    for i in range(n):
        terrain_sample(maps, px[i], py[i], x0, dx, nx, y0, dy, ny, smp)
        out[0, i], out[1, i], out[2, i] = smp[3], smp[4], smp[5]
    return out


# ================================================================== driveline hardware
@numba.njit(cache=True)
def _limit(P, torque, omega0):
    tmax = P[P_TMAX]
    if abs(omega0) > 1e-6:
        tmax = min(tmax, P[P_PMAX] / abs(omega0))
    return max(-tmax, min(tmax, torque))


@numba.njit(cache=True)
def _governor(P, S, w_cmd, w0, dt):
    e = w_cmd - w0
    raw = P[P_GOV_KP] * e + P[P_GOV_KI] * (S[S_GOV_I] + e * dt)
    t = _limit(P, raw, w0)
    if t == raw or (raw > t and e < 0) or (raw < t and e > 0):
        S[S_GOV_I] += e * dt
    S[S_GOV_T] = _limit(P, P[P_GOV_KP] * e + P[P_GOV_KI] * S[S_GOV_I], w0)
    return S[S_GOV_T]


@numba.njit(cache=True)
def _kloss(x):
    return 2.0 * x / (1.0 + x * x)


@numba.njit(cache=True)
def _brake(P, S, u_cmd, w0, w_ring, dt):
    """RingBrake.update: returns (frictionloss, applied ring torque)."""
    S[S_BRK_TGT] = w0 * (P[P_ULOCK] / u_cmd - 1.0) / P[P_K]
    direction = 1.0 if w0 >= 0 else -1.0
    e = (S[S_BRK_TGT] - w_ring) * direction
    raw = P[P_SERVO_KP] * e + P[P_SERVO_KI] * (S[S_BRK_I] + e * dt)
    t = min(max(raw, 0.0), P[P_BCAP])
    if t == raw or (raw > t and e < 0) or (raw < t and e > 0):
        S[S_BRK_I] += e * dt
    S[S_BRK_T] = min(max(P[P_SERVO_KP] * e + P[P_SERVO_KI] * S[S_BRK_I], 0.0), P[P_BCAP])
    if P[P_BMODEL] == 0.0:
        return S[S_BRK_T], 0.0
    wc = P[P_EDDY_WC]
    x_t = max(abs(S[S_BRK_TGT]), 0.05 * wc) / wc
    f_cmd = min(1.0, S[S_BRK_T] / (P[P_BCAP] * _kloss(x_t)))
    S[S_BRK_F] += (f_cmd - S[S_BRK_F]) * min(1.0, dt / P[P_EDDY_TAU])
    return 0.0, -P[P_BCAP] * S[S_BRK_F] * _kloss(w_ring / wc)


# ================================================================== indices
@numba.njit(cache=True)
def indices_into(P, O, omega0, v_x, u_hept):
    """indices_now of hemob_mj.indices, written into O."""
    rz_min = 0.01 * P[P_RZ_STATIC]
    wsum = 0.0
    for i in range(4):
        r_z = O[O_RZ + i]
        if r_z > rz_min:
            w = 1.0 - abs(O[O_FX + i]) / (O[O_MU + i] * r_z)
        else:
            w = 0.0
        O[O_WMI + i] = w
        wsum += w
    O[O_VMI] = wsum / 4.0
    c0 = O[O_MU + 0] * O[O_RZ + 0] * O[O_K + 0]
    c1 = O[O_MU + 1] * O[O_RZ + 1] * O[O_K + 1]
    c2 = O[O_MU + 2] * O[O_RZ + 2] * O[O_K + 2]
    c3 = O[O_MU + 3] * O[O_RZ + 3] * O[O_K + 3]
    K1 = c0 + c1
    K2 = c2 + c3
    if not K1 + K2 > 0:
        K1 = 1.0
        K2 = 1.0
    r1 = 0.5 * (P[P_RW] + P[P_RW + 1])
    r2 = 0.5 * (P[P_RW + 2] + P[P_RW + 3])
    u_fd = P[P_UFD]
    u1 = u_hept * u_fd
    u2 = u_fd
    ra0 = (K1 * r1 / u1 + K2 * r2 / u2) / (K1 + K2)
    ras = (K1 * r1 + K2 * r2) / (u_fd * (K1 + K2))
    v_a = omega0 * ra0
    v_as = omega0 * ras
    O[O_KA1], O[O_KA2], O[O_RA0], O[O_RAS] = K1, K2, ra0, ras
    O[O_MH1] = 1 - ra0 * u1 / r1
    O[O_MH2] = 1 - ra0 * u2 / r2
    O[O_VA], O[O_VAS] = v_a, v_as
    O[O_SDA] = (v_a - v_x) / v_a if abs(v_a) > 1e-9 else 0.0
    O[O_ETA] = v_x / v_as if abs(v_as) > 1e-9 else 0.0


@numba.njit(cache=True)
def _u_hept(P, S, O):
    """Simulation.u_hept: measured ratio; the planetary kinematics near standstill."""
    wfa = 0.5 * (O[O_OMEGA] + O[O_OMEGA + 1])
    w0 = O[O_W0]
    if abs(wfa) > 0.5:
        return w0 / (wfa * P[P_UFD])
    den = w0 + P[P_K] * O[O_WRING]
    if abs(w0) > 0.5 and abs(den) > 1e-9:
        return P[P_ULOCK] * w0 / den
    return S[S_UREF]


# ================================================================== collision gating
@numba.njit(cache=True)
def _terrain_h(P, maps, x, y, smp):
    terrain_sample(maps, x, y, P[P_TX0], P[P_TDX], int(P[P_TNX]), P[P_TY0], P[P_TDY], int(P[P_TNY]), smp)
    return smp[0]


@numba.njit(cache=True)
def max_height(P, maps, xlo, xhi, ylo, yhi):
    """The highest terrain node over the rectangle [xlo, xhi] × [ylo, yhi] (and the nodes
    around it). The collision heightfield has the terrain's nodes, and both its triangles and
    the bilinear surface lie below the highest node of each cell, so this bounds the ground
    under the rectangle exactly, with no sampling to miss a spike between samples."""
    x0, dx, nx = P[P_TX0], P[P_TDX], int(P[P_TNX])
    y0, dy, ny = P[P_TY0], P[P_TDY], int(P[P_TNY])
    # the cells terrain_sample interpolates in at the corners (clamped as it clamps)
    i0 = int(min(max((xlo - x0) / dx, 0.0), nx - 1.000001))
    i1 = int(min(max((xhi - x0) / dx, 0.0), nx - 1.000001)) + 1
    j0 = int(min(max((ylo - y0) / dy, 0.0), ny - 1.000001))
    j1 = int(min(max((yhi - y0) / dy, 0.0), ny - 1.000001)) + 1
    h = -np.inf
    for j in range(j0, j1 + 1):
        row = j * nx
        for i in range(i0, i1 + 1):
            v = maps[0, row + i]
            if v > h:
                h = v
    return h


@numba.njit(cache=True)
def gate_collisions(P, IX, maps, sensordata, contype, conaffinity, horizon):
    """Switch the rims' and the chassis box's collisions with the terrain on only where the
    body can come within ``P_GATE_MARGIN`` of the ground in the next ``horizon`` seconds, so
    that MuJoCo's height-field collision runs only when it can find a contact. Each body's
    lowest point (exact for the rim's cylinder and the box's corners) is compared with the
    highest terrain node under its horizontal extent, widened by the margin and by how far
    it can travel meanwhile; the vertical test allows for its vertical speed. Far from the
    ground no contact exists either way, so the dynamics are those of the always-colliding
    model. Returns the number of bodies switched on."""
    margin = P[P_GATE_MARGIN]
    r = P[P_RIM_R]
    hw = P[P_RIM_HW]
    on = 0
    for i in range(4):
        a0 = sensordata[IX[IX_SAXIS + 3 * i]]
        a1 = sensordata[IX[IX_SAXIS + 3 * i + 1]]
        a2 = sensordata[IX[IX_SAXIS + 3 * i + 2]]
        p0 = sensordata[IX[IX_SPOS + 3 * i]]
        p1 = sensordata[IX[IX_SPOS + 3 * i + 1]]
        p2 = sensordata[IX[IX_SPOS + 3 * i + 2]]
        v0 = sensordata[IX[IX_SVEL + 3 * i]]
        v1 = sensordata[IX[IX_SVEL + 3 * i + 1]]
        v2 = sensordata[IX[IX_SVEL + 3 * i + 2]]
        # a cylinder of radius r, half length hw about the unit axis a: its half extents
        ex = r * math.sqrt(max(1.0 - a0 * a0, 0.0)) + hw * abs(a0)
        ey = r * math.sqrt(max(1.0 - a1 * a1, 0.0)) + hw * abs(a1)
        bottom = p2 - r * math.sqrt(max(1.0 - a2 * a2, 0.0)) - hw * abs(a2)
        wide = margin + math.sqrt(v0 * v0 + v1 * v1) * horizon
        h = max_height(P, maps, p0 - ex - wide, p0 + ex + wide, p1 - ey - wide, p1 + ey + wide)
        g = IX[IX_RIMGEOM + i]
        if bottom - h < margin + abs(v2) * horizon:
            contype[g], conaffinity[g] = int(P[P_CONTYPE]), int(P[P_CONAFF])
            on += 1
        else:
            contype[g], conaffinity[g] = 0, 0
    # chassis box: its eight corners
    c0, c1, c2 = (sensordata[IX[IX_SCPOS]], sensordata[IX[IX_SCPOS + 1]], sensordata[IX[IX_SCPOS + 2]])
    w, x, y, z = (sensordata[IX[IX_SCQUAT]], sensordata[IX[IX_SCQUAT + 1]],
                  sensordata[IX[IX_SCQUAT + 2]], sensordata[IX[IX_SCQUAT + 3]])
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    xlo, xhi, ylo, yhi, zlo = np.inf, -np.inf, np.inf, -np.inf, np.inf
    for u in (-1.0, 1.0):
        for v in (-1.0, 1.0):
            for s in (-1.0, 1.0):
                bx = P[P_BOX + 3] + u * P[P_BOX]
                by = P[P_BOX + 4] + v * P[P_BOX + 1]
                bz = P[P_BOX + 5] + s * P[P_BOX + 2]
                wx = c0 + r00 * bx + r01 * by + r02 * bz
                wy = c1 + r10 * bx + r11 * by + r12 * bz
                wz = c2 + r20 * bx + r21 * by + r22 * bz
                xlo, xhi, ylo, yhi, zlo = min(xlo, wx), max(xhi, wx), min(ylo, wy), max(yhi, wy), min(zlo, wz)
    # any point of the box moves at most |v| + |ω|·(its distance from the centre); the
    # spin rate is bounded by the corners' reach at 2 rad/s (beyond it the vehicle is
    # tumbling, and r22 below catches a tipped chassis)
    reach = math.sqrt(P[P_BOX] ** 2 + P[P_BOX + 1] ** 2 + P[P_BOX + 2] ** 2) + \
        math.sqrt(P[P_BOX + 3] ** 2 + P[P_BOX + 4] ** 2 + P[P_BOX + 5] ** 2)
    vel = math.sqrt(sensordata[IX[IX_SCVEL]] ** 2 + sensordata[IX[IX_SCVEL + 1]] ** 2 +
                    sensordata[IX[IX_SCVEL + 2]] ** 2) + 2.0 * reach
    wide = margin + vel * horizon
    h = max_height(P, maps, xlo - wide, xhi + wide, ylo - wide, yhi + wide)
    g = IX[IX_BOXGEOM]
    if zlo - h < wide or r22 < 0.5:
        contype[g], conaffinity[g] = int(P[P_CONTYPE]), int(P[P_CONAFF])
        on += 1
    else:
        contype[g], conaffinity[g] = 0, 0
    return on


# ================================================================== driver and lane keeping
@numba.njit(cache=True)
def drive_instant(P, IX, S, O, sensordata, t):
    """A control instant of Simulation._measure for the built-in driver and LaneKeeping:
    ω_0* = V*(t)/r_a*^0 (Eq. 21, the indices of the step just taken), the Stanley steering,
    and the Measurement's force demand (Eq. 1: Σ F_x + m·(a_desired − a_actual)), in the
    same operations. S_VSTAR and S_VXPREV hold V* and V_x of the instant before (NaN: none)."""
    v_star = P[P_SPEED] * min(1.0, t / P[P_RAMP])
    given = P[P_PROTO] == 0.0 or t < P[P_RAMP]          # the driver asks for an acceleration
    a_des = 0.0
    if given and not math.isnan(S[S_VSTAR]):
        a_des = (v_star - S[S_VSTAR]) / P[P_CTRL_DT]
    S[S_W0CMD] = v_star / O[O_RAS]
    S[S_VSTAR] = v_star
    q0, q1, q2, q3 = (sensordata[IX[IX_SCQUAT]], sensordata[IX[IX_SCQUAT + 1]],
                      sensordata[IX[IX_SCQUAT + 2]], sensordata[IX[IX_SCQUAT + 3]])
    yaw = math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    c, s = math.cos(yaw), math.sin(yaw)
    v_x = c * sensordata[IX[IX_SCVEL]] + s * sensordata[IX[IX_SCVEL + 1]]
    a_act = 0.0 if math.isnan(S[S_VXPREV]) else (v_x - S[S_VXPREV]) / P[P_CTRL_DT]
    S[S_VXPREV] = v_x                     # what Simulation.measurement keeps for a_actual
    if not given:
        a_des = a_act
    f_sum = 0.0
    for i in range(4):
        f_sum += O[O_FX + i]
    S[S_FDEM] = f_sum + P[P_MASS] * (a_des - a_act)
    y = sensordata[IX[IX_SCPOS + 1]]
    r = sensordata[IX[IX_SCANG + 2]]
    fwd = v_x >= -0.05
    lead = P[P_LK_A] if fwd else -P[P_LK_A]
    e = y + lead * math.sin(yaw)
    psi = math.atan2(math.sin(yaw), math.cos(yaw))
    d = psi + math.atan(P[P_LK_KE] * e / (abs(v_x) + P[P_LK_VS]))
    delta = -d - P[P_LK_KR] * r if fwd else d
    S[S_STEER] = max(-P[P_LK_MAX], min(P[P_LK_MAX], delta))
    S[S_NCTRL] += 1.0


@numba.njit(cache=True)
def ka_estimate(th, cov, slip, f_x, r_z, lam, s_min, noise2):
    """One EKF/RLS step per wheel on Eq. 15 (controllers.adaptive.AdaptiveHEPTU.estimate,
    scalar, in its operations), in place on the estimates ``th`` (8: μ̂, k̂ of each wheel, its
    θ raveled) and covariances ``cov`` (16: its P raveled), e.g. views of the kernel's S."""
    for n in range(4):
        s = slip[n]
        rz = r_z[n]
        mu = th[2 * n]
        k = th[2 * n + 1]
        a = abs(s)
        e = math.exp(-k * a)
        sg = _sign(s) if not math.isnan(s) else s
        pred = mu * rz * sg * (1 - e)
        h0 = rz * sg * (1 - e)
        h1 = mu * rz * a * e * sg
        if not (a >= s_min and rz > 500.0):
            continue
        c = 4 * n
        p00, p01, p10, p11 = cov[c] / lam, cov[c + 1] / lam, cov[c + 2] / lam, cov[c + 3] / lam
        ph0 = p00 * h0 + p01 * h1
        ph1 = p10 * h0 + p11 * h1
        sv = h0 * ph0 + h1 * ph1 + noise2
        g0 = ph0 / sv
        g1 = ph1 / sv
        err = f_x[n] - pred
        th[2 * n] = min(max(mu + g0 * err, 0.05), 1.5)
        th[2 * n + 1] = min(max(k + g1 * err, 1.0), 60.0)
        cov[c], cov[c + 1] = p00 - g0 * ph0, p01 - g0 * ph1
        cov[c + 2], cov[c + 3] = p10 - g1 * ph0, p11 - g1 * ph1


@numba.njit(cache=True)
def ctrl_instant(P, S, O, maps, wt, smp):
    """A control instant of the optimized (terrain oracle) or adaptive (estimates) HE-PTU
    controller, as their ``update``: the demand filter, the quasi-static choice among the
    candidate ratios (:func:`qs_choose`), u_cmd clipped to [u_lock, u_max]. ``wt`` (4, 3)
    and ``smp`` (6,) are scratch."""
    kc = P[P_KCTRL]
    if kc == KCTRL_ADAPTIVE:
        ka_estimate(S[S_THETA:S_THETA + 8], S[S_PCOV:S_PCOV + 16], S[S_SLIP:S_SLIP + 4],
                    O[O_FX:O_FX + 4], O[O_RZ:O_RZ + 4], P[P_KA_LAM], P[P_KA_SMIN], P[P_KA_NOISE2])
    for i in range(4):
        if kc == KCTRL_OPTIMIZED:
            terrain_sample(maps, O[O_WPOS + 3 * i], O[O_WPOS + 3 * i + 1], P[P_TX0], P[P_TDX],
                           int(P[P_TNX]), P[P_TY0], P[P_TDY], int(P[P_TNY]), smp)
            wt[i, 1], wt[i, 2] = smp[3], smp[4]
        else:
            wt[i, 1], wt[i, 2] = S[S_THETA + 2 * i], S[S_THETA + 2 * i + 1]
        rz = O[O_RZ + i]
        wt[i, 0] = rz if (rz >= 1.0 or math.isnan(rz)) else 1.0
    f = S[S_FDEM]
    a = min(1.0, P[P_CTRL_DT] / P[P_QS_TAU])
    S[S_DEMAND] = f if S[S_DSET] == 0.0 else S[S_DEMAND] + a * (f - S[S_DEMAND])
    S[S_DSET] = 1.0
    rz_sum = 0.0
    for i in range(4):
        rz_sum += O[O_RZ + i]
    if rz_sum <= 0:
        u = 1.0
    else:
        n = int(P[P_NCAND])
        u = qs_choose(wt[:, 0], wt[:, 1], wt[:, 2], P[P_RW:P_RW + 4], S[S_DEMAND],
                      P[P_CAND:P_CAND + n], P[P_UFD], P[P_K], P[P_ULOCK], int(P[P_QS_ITER]),
                      P[P_QS_POWER] != 0.0, P[P_QS_BW], P[P_QS_MARGIN])
        S[S_ULAST] = u
    S[S_UCMD] = min(max(u, P[P_ULOCK]), P[P_UMAX])


@numba.njit(cache=True)
def _row_stops(P, S, ring, t, x, w0cmd):
    """The run loop's stops at a row (runner.run): the goal, the course end, and the
    immobility rule of task.ImmobilityWatch on a ring of (t, x), in its operations."""
    if math.isnan(S[S_XSTART]):
        S[S_XSTART] = x
    goal = x - S[S_XSTART] >= P[P_GOAL]
    immobile = False
    driving = w0cmd > 0.05 or P[P_POWER_DRIVES] != 0.0      # 0.05: task.DRIVE_OMEGA0
    if P[P_IMMOBILE] != 0.0 and not goal and not driving:
        S[S_RLEN] = 0.0               # the window holds only rows with drive (task.ImmobilityWatch)
    elif P[P_IMMOBILE] != 0.0 and not goal:
        cap = ring.shape[0]
        head, n = int(S[S_RHEAD]), int(S[S_RLEN])
        tail = (head + n) % cap
        ring[tail, 0], ring[tail, 1] = t, x
        n += 1
        while n > 1 and ring[(head + 1) % cap, 0] <= t - P[P_WINDOW]:
            head = (head + 1) % cap
            n -= 1
        S[S_RHEAD], S[S_RLEN] = head, n
        t0, x0 = ring[head, 0], ring[head, 1]
        immobile = (t >= P[P_WINDOW] and t0 <= t - P[P_WINDOW] + 1e-9
                    and x - x0 < P[P_WINDOW_DX])
    # the run loop's order: the goal, then immobility, then the course end
    S[S_STOP] = STOP_GOAL if goal else (STOP_IMMOBILE if immobile else (STOP_END if x > P[P_END_X] else 0.0))
    return S[S_STOP] != 0.0


@numba.njit(cache=True, inline="always")
def _tf_frames(tfb, xpos, xquat, xmat, row, c):
    """The /tf frames of a row into ``row[c:]`` in foxglove.transforms_lists' operations
    (runner.block_messages_of_dicts' reference): the first body's pose in the world, each
    other's translation and rotation in the first's frame (R₀ᵀ·Δp, q₀*·q)."""
    b0 = tfb[0]
    cx, cy, cz = xpos[b0, 0], xpos[b0, 1], xpos[b0, 2]
    w0, a0, b0q, c0 = xquat[b0, 0], xquat[b0, 1], xquat[b0, 2], xquat[b0, 3]
    r00, r01, r02 = xmat[b0, 0], xmat[b0, 1], xmat[b0, 2]
    r10, r11, r12 = xmat[b0, 3], xmat[b0, 4], xmat[b0, 5]
    r20, r21, r22 = xmat[b0, 6], xmat[b0, 7], xmat[b0, 8]
    row[c], row[c + 1], row[c + 2] = cx, cy, cz
    row[c + 3], row[c + 4], row[c + 5], row[c + 6] = a0, b0q, c0, w0
    for i in range(1, tfb.shape[0]):
        b = tfb[i]
        dx, dy, dz = xpos[b, 0] - cx, xpos[b, 1] - cy, xpos[b, 2] - cz
        w, a, bb, cc = xquat[b, 0], xquat[b, 1], xquat[b, 2], xquat[b, 3]
        k = c + 7 * i
        row[k] = r00 * dx + r10 * dy + r20 * dz
        row[k + 1] = r01 * dx + r11 * dy + r21 * dz
        row[k + 2] = r02 * dx + r12 * dy + r22 * dz
        row[k + 3] = w0 * a - a0 * w - b0q * cc + c0 * bb
        row[k + 4] = w0 * bb + a0 * cc - b0q * w - c0 * a
        row[k + 5] = w0 * cc - a0 * bb + b0q * a - c0 * w
        row[k + 6] = w0 * w + a0 * a + b0q * bb + c0 * cc


# ================================================================== the step loop
@numba.njit(cache=True, nogil=True)
def advance(n, step1, step2, m_addr, d_addr, off_efc_force, off_efc_type, off_time,
            P, IX, S, O, maps, offs, sensordata, qpos, qvel, qacc, qfrc_applied, actuator_force,
            ctrl, xfrc, frictionloss, qvel_step, time, contype, conaffinity,
            rows, tfb, xpos, xquat, xmat, stab, site_xpos, site_xmat, site_quat, cvel, subtree_com,
            window):
    """``n`` physics steps. Returns (status, steps done, rows written); ``time[0]`` is the
    data's time before the last step on a failure (the time the caller reports).

    With ``P_KDRIVE`` the driver and lane keeping run at the control instants too, so one
    call spans many control periods. With a ``rows`` buffer (rows.shape[0] > 0) a log row
    is written after every ``P_LSTEPS``-th step (counted from ``P_ROW_BASE``); the call
    returns when the buffer is full, or with STATUS_ROW after a row at which the run loop
    stops (goal, course end, immobility, a non-finite vehicle state).

    With ``P_OWN_SENSORS`` MuJoCo's sensor stages are off for the call (``P_DSBL_SENSOR``
    in the model's flags, given back on return) and :func:`eval_sensors` writes the same
    ``sensordata`` after each ``mj_step1``: ~0.3 µs a step less.

    With ``IX_TIMECB`` MuJoCo's stage timers are off for the call: the process-wide
    ``mjcb_time`` is cleared and given back on return. Where another kernel call is in
    flight (another thread) it is found cleared and left to that call to give back, so it
    always ends as it was; only mjData.timer's durations miss the kernel's steps."""
    bit = int(P[P_DSBL_SENSOR])
    flags = numba.carray(_voidptr(m_addr + IX[IX_DSBL]), (1,), np.int32)
    had = flags[0] & bit            # the sensor flag as the call found it, given back so
    if bit != 0:
        flags[0] = flags[0] | bit
    saved = 0
    if IX[IX_TIMECB] != 0:
        tcb = numba.carray(_voidptr(IX[IX_TIMECB]), (1,), np.int64)
        saved = tcb[0]
        tcb[0] = 0
    res = _advance(n, step1, step2, m_addr, d_addr, off_efc_force, off_efc_type, off_time,
                   P, IX, S, O, maps, offs, sensordata, qpos, qvel, qacc, qfrc_applied, actuator_force,
                   ctrl, xfrc, frictionloss, qvel_step, time, contype, conaffinity,
                   rows, tfb, xpos, xquat, xmat, stab, site_xpos, site_xmat, site_quat, cvel, subtree_com,
                   window)
    if bit != 0 and had == 0:
        flags[0] = flags[0] & ~bit
    if saved != 0:
        tcb = numba.carray(_voidptr(IX[IX_TIMECB]), (1,), np.int64)
        tcb[0] = saved
    return res


@numba.njit(cache=True, nogil=True)
def _advance(n, step1, step2, m_addr, d_addr, off_efc_force, off_efc_type, off_time,
             P, IX, S, O, maps, offs, sensordata, qpos, qvel, qacc, qfrc_applied, actuator_force,
             ctrl, xfrc, frictionloss, qvel_step, time, contype, conaffinity,
             rows, tfb, xpos, xquat, xmat, stab, site_xpos, site_xmat, site_quat, cvel, subtree_com,
             window):
    """:func:`advance`'s steps."""
    own_sensors = P[P_OWN_SENSORS] != 0.0
    dt = P[P_DT]
    nsamp = int(P[P_NSAMP])
    mid = int(P[P_MID])
    neq = IX[IX_NEQ]
    heptu = P[P_HEPTU] != 0.0
    smp = np.empty(6)
    acc = np.empty(6)
    wt = np.empty((4, 3))
    tptr = numba.carray(_voidptr(d_addr + off_time), (1,), np.float64)
    nv = qvel.shape[0]
    kdrive = P[P_KDRIVE] != 0.0
    csteps = int(P[P_CSTEPS])
    lsteps = int(P[P_LSTEPS])
    nrows = 0
    nwarn = IX[IX_NWARN]
    warn = numba.carray(_voidptr(d_addr + IX[IX_WARN]), (2 * nwarn,), np.int32)
    nsd = sensordata.shape[0]
    nb = tfb.shape[0]
    c_xpos = R_SD + nsd
    c_xquat = c_xpos + 3 * nb
    c_xmat = c_xquat + 4 * nb
    c_o = c_xmat + 9 * nb
    c_s = c_o + O.shape[0]
    c_tf = c_s + S.shape[0]
    for it in range(n):
        if kdrive and int(S[S_STEPS]) % csteps == 0:
            if S[S_KSKIP] != 0.0:
                S[S_KSKIP] = 0.0          # this instant's control was done by the caller
            else:
                drive_instant(P, IX, S, O, sensordata, tptr[0])
                if P[P_KCTRL] != KCTRL_NONE:
                    ctrl_instant(P, S, O, maps, wt, smp)
        # ---- power unit and ring-brake servo, from this step's shaft speeds
        w0 = qvel[IX[IX_DOF_IN]]
        proto = P[P_PROTO]
        if proto == 0.0:
            T = _governor(P, S, S[S_W0CMD], w0, dt)
        elif tptr[0] < P[P_RAMP]:
            t = _governor(P, S, S[S_W0CMD], w0, dt)
            cap = P[P_POWER] / max(abs(w0), OMEGA_MIN)
            S[S_GOV_T] = max(-cap, min(cap, t))
            T = S[S_GOV_T]
        else:
            w = max(abs(w0), OMEGA_MIN)
            S[S_GOV_T] = _limit(P, P[P_POWER] / w, w0)
            T = S[S_GOV_T]
        ctrl[IX[IX_PU]] = T
        ctrl[IX[IX_STEER]] = S[S_STEER]
        ctrl[IX[IX_STEER + 1]] = S[S_STEER]
        ring = IX[IX_DOF_RING]
        if heptu:
            du = P[P_URATE] * dt
            S[S_UREF] += min(max(S[S_UCMD] - S[S_UREF], -du), du)
            fl, tq = _brake(P, S, S[S_UREF], w0, qvel[ring], dt)
            frictionloss[ring] = fl
            qfrc_applied[ring] = tq
        for j in range(nv):
            qvel_step[j] = qvel[j]
        if P[P_GATE] != 0.0 and int(S[S_STEPS]) % int(P[P_GATE_EVERY]) == 0:
            # held for P_GATE_EVERY steps: the test looks that far ahead
            S[S_GATED] = gate_collisions(P, IX, maps, sensordata, contype, conaffinity, dt * P[P_GATE_EVERY])
            bit = int(P[P_DSBL_CONTACT])
            if bit != 0:
                # nothing can touch the terrain: skip MuJoCo's collision pipeline altogether
                # (its broad phase alone costs ~1.5 µs a step with every pair filtered out)
                flags = numba.carray(_voidptr(m_addr + IX[IX_DSBL]), (1,), np.int32)
                flags[0] = (flags[0] | bit) if S[S_GATED] == 0.0 else (flags[0] & ~bit)
        S[S_GATE_ON] += S[S_GATED] if P[P_GATE] != 0.0 else 5.0    # body-steps colliding
        step1(m_addr, d_addr)
        if own_sensors:
            eval_sensors(stab, sensordata, site_xpos, site_xmat, site_quat, xquat, cvel, subtree_com, qvel)
        # ---- tire forces from the sensors of this state
        total = 0.0
        for i in range(4):
            a0 = sensordata[IX[IX_SAXIS + 3 * i]]
            a1 = sensordata[IX[IX_SAXIS + 3 * i + 1]]
            a2 = sensordata[IX[IX_SAXIS + 3 * i + 2]]
            p0 = sensordata[IX[IX_SPOS + 3 * i]]
            p1 = sensordata[IX[IX_SPOS + 3 * i + 1]]
            p2 = sensordata[IX[IX_SPOS + 3 * i + 2]]
            nrm = 1.0 / math.sqrt(a0 * a0 + a1 * a1)
            for q in range(3):
                acc[q] = 0.0
            for j in range(nsamp):
                o = offs[j]
                px = p0 + (a1 * nrm) * o
                py = p1 - (a0 * nrm) * o
                if j == mid:
                    terrain_sample(maps, px, py, P[P_TX0], P[P_TDX], int(P[P_TNX]), P[P_TY0], P[P_TDY],
                                   int(P[P_TNY]), smp)
                    mu, kk, fr = smp[3], smp[4], smp[5]
                else:
                    terrain_height_sample(maps, px, py, P[P_TX0], P[P_TDX], int(P[P_TNX]), P[P_TY0],
                                          P[P_TDY], int(P[P_TNY]), smp)
                for q in range(3):
                    acc[q] += smp[q]
            h = acc[0] / nsamp
            hx = acc[1] / nsamp
            hy = acc[2] / nsamp
            inv = 1.0 / math.sqrt(1.0 + hx * hx + hy * hy)
            nx_, ny_, nz_ = -hx * inv, -hy * inv, inv
            ex0 = a1 * nz_ - a2 * ny_
            ex1 = a2 * nx_ - a0 * nz_
            ex2 = a0 * ny_ - a1 * nx_
            inv_e = 1.0 / math.sqrt(ex0 * ex0 + ex1 * ex1 + ex2 * ex2)
            ex0, ex1, ex2 = ex0 * inv_e, ex1 * inv_e, ex2 * inv_e
            ey0 = ny_ * ex2 - nz_ * ex1
            ey1 = nz_ * ex0 - nx_ * ex2
            ey2 = nx_ * ex1 - ny_ * ex0
            vx_ = sensordata[IX[IX_SVEL + 3 * i]]
            vy_ = sensordata[IX[IX_SVEL + 3 * i + 1]]
            vz_ = sensordata[IX[IX_SVEL + 3 * i + 2]]
            defl = P[P_TIRE_R] - (p2 - h) * inv
            defl_rate = -(vx_ * nx_ + vy_ * ny_ + vz_ * nz_)
            r_z = normal_force(defl, defl_rate, P[P_TIRE_K], P[P_TIRE_C])
            v_x = vx_ * ex0 + vy_ * ex1 + vz_ * ex2
            v_y = vx_ * ey0 + vy_ * ey1 + vz_ * ey2
            omega = sensordata[IX[IX_SOMEGA + i]]
            r_w = P[P_RW + i]
            s_new, a_new, f_x, f_y, r_x = tire_wheel(
                S[S_SLIP + i], S[S_TANA + i], omega, r_w, v_x, v_y, r_z, mu, kk, fr,
                P[P_SIGMA], P[P_VEPS], P[P_KALPHA], P[P_ZETA], P[P_JSPIN], P[P_MCORNER], dt)
            S[S_SLIP + i] = s_new
            S[S_TANA + i] = a_new
            g0 = f_x * ex0 + f_y * ey0
            g1 = f_x * ex1 + f_y * ey1
            g2 = f_x * ex2 + f_y * ey2
            b = IX[IX_WBODY + i]
            x0 = g0 + r_x * ex0 + r_z * nx_
            x1 = g1 + r_x * ex1 + r_z * ny_
            x2 = g2 + r_x * ex2 + r_z * nz_
            rn = -r_w
            x3 = rn * (ny_ * g2 - nz_ * g1)
            x4 = rn * (nz_ * g0 - nx_ * g2)
            x5 = rn * (nx_ * g1 - ny_ * g0)
            xfrc[b, 0], xfrc[b, 1], xfrc[b, 2] = x0, x1, x2
            xfrc[b, 3], xfrc[b, 4], xfrc[b, 5] = x3, x4, x5
            total += x0 + x1 + x2 + x3 + x4 + x5
            O[O_FX + i], O[O_FY + i], O[O_RX + i], O[O_RZ + i] = f_x, f_y, r_x, r_z
            O[O_VX + i], O[O_OMEGA + i], O[O_MU + i], O[O_K + i], O[O_FR + i] = v_x, omega, mu, kk, fr
            O[O_WPOS + 3 * i], O[O_WPOS + 3 * i + 1], O[O_WPOS + 3 * i + 2] = p0, p1, p2
        c0 = sensordata[IX[IX_SCVEL]]
        c1 = sensordata[IX[IX_SCVEL + 1]]
        c2 = sensordata[IX[IX_SCVEL + 2]]
        sp = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        cb = IX[IX_CBODY]
        xfrc[cb, 0] = -P[P_DRAG] * sp * c0
        xfrc[cb, 1] = -P[P_DRAG] * sp * c1
        xfrc[cb, 2] = -P[P_DRAG] * sp * c2
        if not math.isfinite(total):
            time[0] = tptr[0]
            return STATUS_TIRE, it, nrows
        t_before = tptr[0]
        step2(m_addr, d_addr)
        if tptr[0] < t_before:
            time[0] = t_before
            return STATUS_BADQACC, it, nrows
        # ---- read back the driveline torques of the state just solved
        efc_force = numba.carray(_voidptr(numba.carray(_voidptr(d_addr + off_efc_force), (1,), np.int64)[0]),
                                 (neq + 1,), np.float64)
        for i in range(4):
            O[O_TORQUE + i] = P[P_WCOEF + i] * efc_force[IX[IX_WEQ + i]]
        w0 = qvel_step[IX[IX_DOF_IN]]
        O[O_W0] = w0
        O[O_TIN] = actuator_force[IX[IX_PU]]
        O[O_PIN] = O[O_TIN] * w0
        if heptu:
            wr = qvel_step[ring]
            O[O_WRING] = wr
            if P[P_BMODEL] == 0.0:
                tb = 0.0
                if frictionloss[ring] > 0.0:
                    efc_type = numba.carray(
                        _voidptr(numba.carray(_voidptr(d_addr + off_efc_type), (1,), np.int64)[0]),
                        (neq + 1,), np.int32)
                    if efc_type[neq] == FRICTION_DOF:
                        tb = -efc_force[neq]
            else:
                tb = qfrc_applied[ring]
            O[O_TBRK] = abs(tb)
            O[O_PBRK] = abs(tb * wr)
        ps = 0.0
        for j in range(3):
            dof = IX[IX_SHAFTS + j]
            ps += P[P_SHAFT_J + j] * qvel_step[dof] * qacc[dof]
        O[O_PSHAFT] = ps
        # ---- indices of this state
        q0, q1, q2, q3 = (sensordata[IX[IX_SCQUAT]], sensordata[IX[IX_SCQUAT + 1]],
                          sensordata[IX[IX_SCQUAT + 2]], sensordata[IX[IX_SCQUAT + 3]])
        yaw = math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
        cvx = math.cos(yaw) * c0 + math.sin(yaw) * c1
        O[O_CVX] = cvx
        if heptu:
            S[S_UMEAS] = _u_hept(P, S, O)
            u = S[S_UMEAS]
        else:
            u = 1.0
        indices_into(P, O, w0, cvx, u)
        if math.isfinite(O[O_ETA]):
            S[S_ETASUM] += O[O_ETA]
        if tptr[0] >= P[P_MEAN_FROM]:
            wmin = min(min(O[O_WMI], O[O_WMI + 1]), min(O[O_WMI + 2], O[O_WMI + 3]))
            S[S_MINWMI] = min(S[S_MINWMI], wmin)
            S[S_MINVMI] = min(S[S_MINVMI], O[O_VMI])
        # ---- work of the step with midpoint speeds
        S[S_EIN] += O[O_TIN] * (0.5 * (qvel_step[IX[IX_DOF_IN]] + qvel[IX[IX_DOF_IN]])) * dt
        if heptu:
            S[S_EBRK] += abs(O[O_TBRK] * (0.5 * (qvel_step[ring] + qvel[ring]))) * dt
        ew = 0.0
        for i in range(4):
            dof = IX[IX_SPIN + i]
            ew += O[O_TORQUE + i] * (0.5 * (qvel_step[dof] + qvel[dof]))
        S[S_EWHL] += ew * dt
        S[S_STEPS] += 1.0
        for j in range(nv):
            if not math.isfinite(qvel[j]):
                time[0] = tptr[0]
                return STATUS_STATE, it + 1, nrows
        for j in range(qpos.shape[0]):
            if not math.isfinite(qpos[j]):
                time[0] = tptr[0]
                return STATUS_STATE, it + 1, nrows
        if nwarn > 0 and rows.shape[0] > 0:
            # MuJoCo's warnings are the run loop's to report (rows mode; elsewhere it polls)
            wsum = 0
            for j in range(nwarn):
                wsum += warn[2 * j]
            if wsum > S[S_WARN0]:
                time[0] = tptr[0] - dt
                return STATUS_WARNING, it + 1, nrows
        if rows.shape[0] > 0 and (int(S[S_STEPS]) - int(P[P_ROW_BASE]) - 1) % lsteps == 0:
            # ---- a log row: the state of the step just taken, as Simulation.snapshot copies it
            row = rows[nrows]
            t_row = tptr[0] - dt
            row[R_T] = t_row
            row[R_UCMD] = S[S_UCMD]
            row[R_W0CMD] = S[S_W0CMD]
            row[R_STEER] = S[S_STEER]
            # sim.quat_to_euler of the chassis quaternion (q0..q3 and the yaw of the indices
            # above), and V_x = cos ψ·v_x + sin ψ·v_y (the indices' too)
            row[R_ROLL] = math.atan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
            row[R_PITCH] = math.asin(max(-1.0, min(1.0, 2 * (q0 * q2 - q3 * q1))))
            row[R_YAW] = yaw
            row[R_VX] = cvx
            for j in range(nsd):
                row[R_SD + j] = sensordata[j]
            for bi in range(nb):
                b = tfb[bi]
                for q in range(3):
                    row[c_xpos + 3 * bi + q] = xpos[b, q]
                for q in range(4):
                    row[c_xquat + 4 * bi + q] = xquat[b, q]
                for q in range(9):
                    row[c_xmat + 9 * bi + q] = xmat[b, q]
            for j in range(O.shape[0]):
                row[c_o + j] = O[j]
            for j in range(S.shape[0]):
                row[c_s + j] = S[j]
            _tf_frames(tfb, xpos, xquat, xmat, row, c_tf)
            nrows += 1
            finite = math.isfinite(O[O_ETA]) and math.isfinite(O[O_VMI])
            for q in range(3):
                finite = finite and math.isfinite(sensordata[IX[IX_SCPOS + q]]) and \
                    math.isfinite(sensordata[IX[IX_SCVEL + q]])
            x_row = sensordata[IX[IX_SCPOS]]
            if not finite:
                S[S_STOP] = STOP_NONFINITE
                return STATUS_ROW, it + 1, nrows
            if _row_stops(P, S, window, t_row, x_row, S[S_W0CMD]):
                return STATUS_ROW, it + 1, nrows
            if nrows == rows.shape[0]:
                return STATUS_OK, it + 1, nrows
    return STATUS_OK, n, nrows


_ENTRY = None


def entry_point():
    """The compiled ``advance`` called without numba's per-call type dispatch (which costs
    ~15 µs for its 30 arguments): its single compiled signature's entry point."""
    global _ENTRY
    if _ENTRY is None:
        if not advance.overloads:
            raise RuntimeError("hemob kernel: advance is not compiled yet")
        (_ENTRY,) = [c.entry_point for c in advance.overloads.values()]
    return _ENTRY


# ================================================================== the quasi-static HE-PTU solve
QS_EDGE = 1.0 - 1e-9


@numba.njit(cache=True, inline="always")
def _qs_slip(f, mu, r_z, k):
    fmax = mu * r_z * QS_EDGE
    f = min(max(f, -fmax), fmax)
    ratio = min(abs(f) / (mu * r_z), 1.0)
    return _sign(f) * -math.log1p(-ratio) / k


@numba.njit(cache=True, inline="always")
def _qs_g(s, r):
    if s >= 0:
        return 1.0 / (r * (1.0 - min(s, QS_EDGE)))
    return (1.0 + s) / r


@numba.njit(cache=True)
def _qs_axle_g(T, r_z, mu, k, r_w, i0):
    s0 = _qs_slip(T / (2.0 * r_w[i0]), mu[i0], r_z[i0], k[i0])
    s1 = _qs_slip(T / (2.0 * r_w[i0 + 1]), mu[i0 + 1], r_z[i0 + 1], k[i0 + 1])
    return (_qs_g(s0, r_w[i0]) + _qs_g(s1, r_w[i0 + 1])) / 2.0


@numba.njit(cache=True)
def _qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock):
    """What every candidate of a solve shares: Σ F per unit axle torque (front, rear), the
    axle torque limits, r_a*^0 and the planetary's g_f."""
    a_f = 1.0 / (2.0 * r_w[0]) + 1.0 / (2.0 * r_w[1])
    a_r = 1.0 / (2.0 * r_w[2]) + 1.0 / (2.0 * r_w[3])
    Tf_max = 2.0 * min(mu[0] * r_z[0] * r_w[0], mu[1] * r_z[1] * r_w[1])
    Tr_max = 2.0 * min(mu[2] * r_z[2] * r_w[2], mu[3] * r_z[3] * r_w[3])
    K1 = mu[0] * r_z[0] * k[0] + mu[1] * r_z[1] * k[1]
    K2 = mu[2] * r_z[2] * k[2] + mu[3] * r_z[3] * k[3]
    r1 = (r_w[0] + r_w[1]) / 2.0
    r2 = (r_w[2] + r_w[3]) / 2.0
    ras = (K1 * r1 + K2 * r2) / (u_fd * (K1 + K2))
    g_f = u_lock * u_fd / (1.0 + K)
    return a_f, a_r, Tf_max, Tr_max, ras, g_f


@numba.njit(cache=True, inline="always")
def _qs_wheel_dg(T, r_z, mu, k, r):
    """d(ω/V_x)/dT of one wheel at axle torque T (the derivative of _qs_g∘_qs_slip; zero
    where the force or the slip is clipped)."""
    F = T / (2.0 * r)
    murz = mu * r_z
    if abs(F) >= murz * QS_EDGE:
        return 0.0
    s = _sign(F) * -math.log1p(-min(abs(F) / murz, 1.0)) / k
    ds_dF = 1.0 / (k * (murz - abs(F)))
    if s >= 0:
        if s >= QS_EDGE:
            return 0.0
        return ds_dF / (2.0 * r) / (r * (1.0 - s) * (1.0 - s))
    return ds_dF / (2.0 * r) / r


@numba.njit(cache=True, inline="always")
def _qs_wheel_gdg(T, r_z, mu, k, r):
    """(_qs_g(_qs_slip(F), r), _qs_wheel_dg) of one wheel at axle torque T from one slip, in
    their operations (the same bits: below the clip the clipped force is F itself)."""
    F = T / (2.0 * r)
    murz = mu * r_z
    fmax = murz * QS_EDGE
    f = min(max(F, -fmax), fmax)
    s = _sign(f) * -math.log1p(-min(abs(f) / murz, 1.0)) / k
    g = _qs_g(s, r)
    if abs(F) >= fmax:
        return g, 0.0
    ds_dF = 1.0 / (k * (murz - abs(F)))
    if s >= 0:
        if s >= QS_EDGE:
            return g, 0.0
        return g, ds_dF / (2.0 * r) / (r * (1.0 - s) * (1.0 - s))
    return g, ds_dF / (2.0 * r) / r


QS_NEWTON = 0         # iterations = 0: the torque split by safeguarded Newton, to full precision
QS_NEWTON_MAX = 80    # its iterations at most (each halves the bracket at least when Newton fails)
QS_SLOPE_CHANGE = 0.01  # a step below tolerance converges where dh moved less than this since the last iterate


@numba.njit(cache=True, inline="always")
def _qs_h(tf, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max):
    """h = g_front(T_f) − g_rear(T_r)/u at front axle torque ``tf``, T_r the rest of the
    demand clipped to its limit (quasistatic.solve's residual, in its operations)."""
    tr = min(max((f_total - tf * a_f) / a_r, -Tr_max * QS_EDGE), Tr_max * QS_EDGE)
    return _qs_axle_g(tf, r_z, mu, k, r_w, 0) - _qs_axle_g(tr, r_z, mu, k, r_w, 2) / ub


@numba.njit(cache=True)
def _qs_split(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0):
    """The front axle torque T_f at which g_front(T_f) = g_rear(T_r(T_f))/u (Eqs. 16, 17, 20;
    h = g_front − g_rear/u increases with T_f). ``iterations`` > 0: quasistatic.solve's
    bisection, in its operations (2^-iterations of the bracket); QS_NEWTON: Newton's method
    from ``x0`` on the same bracket, falling back to halving it whenever a step leaves it,
    until the step is below 1e-14 of the bracket (quadratic convergence: T_f to the last
    digits, where 32 halvings leave 2e-10 of it) where dh held since the last iterate, and
    where it did not (or at the first) until h changes sign just past the step."""
    return _qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0)[0]


@numba.njit(cache=True)
def _qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0):
    """:func:`_qs_split` as (T_f, the four wheels' ω/V_x at T_f, whether they are known):
    Newton's last step below half an ulp leaves T_f at the iterate whose ω/V_x it has just
    computed, in _qs_candidate's operations (the rear torque unclipped), so the candidate need
    not compute them again (37 % of the candidates on states of `optimized` runs on soil,
    meadow and asphalt, 29 % on `adaptive`'s)."""
    lo = -Tf_max * QS_EDGE
    hi = Tf_max * QS_EDGE
    if iterations > 0:
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if _qs_h(mid, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max) > 0:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi), 0.0, 0.0, 0.0, 0.0, False
    tol = 1e-14 * (hi - lo)
    x = min(max(x0, lo), hi) if math.isfinite(x0) else 0.0
    ratio = a_f / a_r
    dh_last = math.nan
    for _ in range(QS_NEWTON_MAX):
        tr_raw = (f_total - x * a_f) / a_r
        tr = min(max(tr_raw, -Tr_max * QS_EDGE), Tr_max * QS_EDGE)
        # h as _qs_axle_g's front minus rear / u, and its derivative, one slip a wheel
        g0, d0 = _qs_wheel_gdg(x, r_z[0], mu[0], k[0], r_w[0])
        g1, d1 = _qs_wheel_gdg(x, r_z[1], mu[1], k[1], r_w[1])
        g2, d2 = _qs_wheel_gdg(tr, r_z[2], mu[2], k[2], r_w[2])
        g3, d3 = _qs_wheel_gdg(tr, r_z[3], mu[3], k[3], r_w[3])
        h = (g0 + g1) / 2.0 - (g2 + g3) / 2.0 / ub
        dh = 0.5 * (d0 + d1)
        if tr == tr_raw:
            dh += ratio * 0.5 * (d2 + d3) / ub
        if h > 0:
            hi = x
        else:
            lo = x
        step = h / dh if dh > 0.0 else math.nan
        if abs(step) <= tol:             # converged (h = 0 included) …
            xc = x - step
            if h == 0.0 or abs(dh - dh_last) <= QS_SLOPE_CHANGE * dh:
                return xc, g0, g1, g2, g3, xc == x and tr == tr_raw
            # … where the slope held since the last iterate. A first iterate, or one where
            # the slope jumped (a wheel a hair from its friction or slip limit: there h
            # climbs by orders of magnitude within a step), must show the root: h of the
            # other sign just past xc. Where it does not, that point bounds the root and the
            # bracket is halved.
            xv = xc - tol if step > 0 else xc + tol
            hv = _qs_h(xv, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max)
            if hv == 0.0 or (hv > 0) != (h > 0):
                return xc, g0, g1, g2, g3, xc == x and tr == tr_raw
            if hv > 0:
                hi = min(hi, xv)
            else:
                lo = max(lo, xv)
            step = math.nan
        dh_last = dh
        xn = x - step
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if hi - lo <= tol:
            return xn, 0.0, 0.0, 0.0, 0.0, False
        x = xn
    return x, 0.0, 0.0, 0.0, 0.0, False


@numba.njit(cache=True)
def _qs_candidate(r_z, mu, k, r_w, f_total, ub, u_fd, K, u_lock, iterations,
                  a_f, a_r, Tf_max, Tr_max, ras, g_f, x0):
    """One candidate u of quasistatic.solve(w, "heptu", f_total, u), in its operations once
    the split is found (:func:`_qs_split`): (feasible, min WMI, η_vmp, slip loss / V_x,
    brake loss / V_x, T_f)."""
    Tf, q0, q1, q2, q3, known = _qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0)
    Tr = (f_total - Tf * a_f) / a_r
    # each wheel's slip and ω/V_x once, for the axles' (as _qs_axle_g) and the slip loss
    F0, F1, F2, F3 = Tf / (2.0 * r_w[0]), Tf / (2.0 * r_w[1]), Tr / (2.0 * r_w[2]), Tr / (2.0 * r_w[3])
    if not known:
        q0 = _qs_g(_qs_slip(F0, mu[0], r_z[0], k[0]), r_w[0])
        q1 = _qs_g(_qs_slip(F1, mu[1], r_z[1], k[1]), r_w[1])
        q2 = _qs_g(_qs_slip(F2, mu[2], r_z[2], k[2]), r_w[2])
        q3 = _qs_g(_qs_slip(F3, mu[3], r_z[3], k[3]), r_w[3])
    gf = (q0 + q1) / 2.0
    gr = (q2 + q3) / 2.0
    ok = abs(Tf) < Tf_max and abs(Tr) < Tr_max
    w0 = u_fd * gr
    ok = ok and abs(gf * ub - gr) <= 1e-8 + 1e-6 * abs(gr)
    t_b = K / (1.0 + K) * Tf / g_f
    w_r = w0 * (u_lock / ub - 1.0) / K
    pb = -t_b * w_r
    ok = ok and (ub <= u_lock + 1e-12 or Tf >= -1e-9)
    ps = 0.0
    wmin = np.inf
    for i in range(4):
        F, q = (F0, q0) if i == 0 else ((F1, q1) if i == 1 else ((F2, q2) if i == 2 else (F3, q3)))
        ps += F * (q * r_w[i] - 1.0)
        wm = 1.0 - abs(F) / (mu[i] * r_z[i]) if r_z[i] > 0.01 else 0.0
        wmin = min(wmin, wm)
    return ok, wmin, (1.0 / (w0 * ras) if ok else 0.0), ps, max(pb, 0.0), Tf


@numba.njit(cache=True, inline="always")
def _qs_guess(u, b, x1, x2):
    """Newton's first guess of candidate b's front axle torque from the roots of the two
    candidates before it (x1 of b-1, x2 of b-2): the equal split for the first (x1 = x2 =
    it), the last root for the second, then the line through the last two in u (the root
    moves smoothly with u: about one Newton iteration less a candidate than the last root
    alone; the root is the same to the solve's tolerance, 1e-14 of the bracket)."""
    if b < 2 or u[b - 1] == u[b - 2]:
        return x1
    return x1 + (x1 - x2) * (u[b] - u[b - 1]) / (u[b - 1] - u[b - 2])


@numba.njit(cache=True)
def qs_heptu_batch(r_z, mu, k, r_w, f_total, u, u_fd, K, u_lock, iterations):
    """hemob_mj.quasistatic.solve(w, "heptu", f_total, u) for a batch of u, reduced to what
    the controllers choose on: (feasible, min WMI, η_vmp, slip loss / V_x, brake loss / V_x)."""
    B = u.shape[0]
    feas = np.zeros(B, dtype=np.bool_)
    min_wmi = np.empty(B)
    eta = np.empty(B)
    p_slip = np.empty(B)
    p_brake = np.empty(B)
    a_f, a_r, Tf_max, Tr_max, ras, g_f = _qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock)
    x1 = x2 = f_total / (a_f + a_r)
    for b in range(B):
        feas[b], min_wmi[b], eta[b], p_slip[b], p_brake[b], x = _qs_candidate(
            r_z, mu, k, r_w, f_total, u[b], u_fd, K, u_lock, iterations, a_f, a_r, Tf_max, Tr_max,
            ras, g_f, _qs_guess(u, b, x1, x2))
        x1, x2 = x, x1
    return feas, min_wmi, eta, p_slip, p_brake


@numba.njit(cache=True)
def qs_choose(r_z, mu, k, r_w, f_total, u, u_fd, K, u_lock, iterations, power, brake_weight, margin):
    """controllers.optimizing.QuasiStaticHEPTU.choose on :func:`qs_heptu_batch`, without its
    arrays: among the feasible candidates whose predicted WMI are all ≥ ``margin``, the
    largest η_vmp (``power`` False) or the least slip + brake_weight·brake loss; if none keeps
    the margin, the one with the largest smallest WMI; if none is feasible, u = 1. Ties and
    NaN go as numpy's argmax/argmin take them (the first)."""
    a_f, a_r, Tf_max, Tr_max, ras, g_f = _qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock)
    any_feas = False
    i_wmi, best_wmi = -1, 0.0          # argmax over feasible of min WMI (−inf elsewhere)
    i_ok, best = -1, 0.0               # argmax η / argmin cost over those keeping the margin
    x1 = x2 = f_total / (a_f + a_r)
    for b in range(u.shape[0]):
        ok, wmin, eta, ps, pb, x = _qs_candidate(r_z, mu, k, r_w, f_total, u[b], u_fd, K, u_lock, iterations,
                                                 a_f, a_r, Tf_max, Tr_max, ras, g_f, _qs_guess(u, b, x1, x2))
        x1, x2 = x, x1
        if not ok:
            continue
        any_feas = True
        if i_wmi < 0 or (not math.isnan(best_wmi) and (wmin > best_wmi or math.isnan(wmin))):
            i_wmi, best_wmi = b, wmin
        if wmin >= margin:
            v = ps + brake_weight * pb if power else eta
            if i_ok < 0 or (not math.isnan(best) and (math.isnan(v) or (v < best if power else v > best))):
                i_ok, best = b, v
    if not any_feas:
        return 1.0
    if i_ok < 0:
        return u[i_wmi]
    return u[i_ok]

