"""The compiled step: every per-physics-step computation of :class:`hemob_mj.engine.sim.Simulation`
in one numba kernel that also calls MuJoCo's ``mj_step1``/``mj_step2`` (C, through
function pointers), so that no Python runs between control and log instants.

The kernel is a twin of the numpy reference path (tests/reference_stepper.py, the numpy
force law of :mod:`hemob_mj.physics.tire`, :mod:`hemob_mj.physics.driveline`, :mod:`hemob_mj.physics.indices`),
in the same order and with the same formulas, and tests compare the two: the force law
on random states to 1e-12, whole runs to 0.1 %. It keeps no state of its own: everything
lives in the arrays a Simulation owns (``P`` parameters, ``S`` state, ``O`` outputs), so
several simulations share a process, and threads may step different ones (``nogil``).

Compiled code is cached (``cache=True``, in ``__pycache__`` beside this file or under
``NUMBA_CACHE_DIR``): only the first run after installing pays for the compilation.
"""
from __future__ import annotations

import math

import numpy as np

from hemob_mj.jitcache import njit, numba_module
if numba_module() is not None:
    import numba.experimental.function_type  # noqa: F401 (the step halves' function type)

if numba_module() is not None:        # MuJoCo's structs by address (compiled: the kernel extra)
    from hemob_mj.engine import mjabi
from hemob_mj.physics.driveline import brake_step, governor_step, power_capped, power_torque, torque_limit
from hemob_mj.controllers.adaptive import estimate_step as ka_estimate
from hemob_mj.controllers.lane_keeping import path_steer
from hemob_mj.physics.driver import driver_command, force_demand, target_speed
from hemob_mj.physics.route import planned_speed, project
from hemob_mj.physics.indices import state_indices
from hemob_mj.physics.quasistatic import QS_NEWTON, qs_choose, qs_heptu_batch  # noqa: F401
from hemob_mj.physics.terrain import min_clearance_grid, sample_height_point as terrain_height_sample  # noqa: F401
from hemob_mj.physics.terrain import sample_point as terrain_sample  # noqa: F401
from hemob_mj.physics.tire import sign as _sign, normal_force_one as normal_force, wheel_step as tire_wheel, wheel_steps as tire_step_arrays  # noqa: F401
from hemob_mj.engine.ksoil import hard_ground, soil_row, soil_tire
from hemob_mj.engine.kgate import _terrain_h, clearance, gate_collisions, ground_slope  # noqa: F401
from hemob_mj.engine.task import (CODE_END, CODE_GOAL, CODE_IMMOBILE, CODE_NONFINITE, CODE_OFF_ROUTE,
                                  CODE_ROUTE_END, stop_row)
if numba_module() is not None:
    from hemob_mj.engine.mjabi import FRICTION_DOF, disableflags_offset, mujoco_steps, struct_offsets, timer_callback_address  # noqa: F401

# ------------------------------------------------------------------ the layouts of P, S, O and IX
# Their offsets (P_DT, P_RW, …, S_SLIP, …, O_FX, …, IX_SPOS, …, P_SIZE, S_SIZE, O_SIZE, IX_SIZE)
# come from the field lists of hemob_mj.engine.kstate, which also read the arrays by name from Python.
from hemob_mj.engine.kstate import *  # noqa: E402, F403

P_CAND = P_SIZE    # noqa: F405  P_NCAND candidate ratios u from here: P has P_SIZE + P_NCAND entries
KCTRL_NONE, KCTRL_OPTIMIZED, KCTRL_ADAPTIVE = 0, 1, 2
# S_STOP: why the rows stopped (task's codes)
STOP_GOAL, STOP_END, STOP_IMMOBILE, STOP_NONFINITE = CODE_GOAL, CODE_END, CODE_IMMOBILE, CODE_NONFINITE
STOP_ROUTE_END, STOP_OFF_ROUTE = CODE_ROUTE_END, CODE_OFF_ROUTE

assert S_RLEN == S_RHEAD + 1, "the immobility ring's head and length are one slice of S"  # noqa: F405

# the differentials' stages (their friction, readback and work)
from hemob_mj.engine.diffstages import stage_diff_friction, stage_diff_readback, stage_diff_work, tv_instant  # noqa: E402

# the sensors the kernel evaluates itself (their table, and their evaluation)
from hemob_mj.engine.sensors import SK_ANGVEL, SK_AXIS_X, SK_AXIS_Y, SK_AXIS_Z, SK_JOINTVEL, SK_LINVEL, SK_POS, SK_QUAT, eval_sensors, sensor_table  # noqa: E402, F401


# ------------------------------------------------------------------ layout of a log row (rows buffer)
R_T, R_UCMD, R_W0CMD, R_STEER = 0, 1, 2, 3
R_ROLL, R_PITCH, R_YAW, R_VX = 4, 5, 6, 7      # the chassis angles and V_x, as the tests' row_of
R_SD = 8


def row_layout(nsd: int, nb: int, nq: int = 0) -> dict:
    """Column offsets of a row: time, commands, sensordata, the /tf bodies' xpos, xquat,
    xmat, the kernel's O and S, the /tf frames (7 each: translation, rotation x y z w;
    the first body in the world, the others in the first's frame), then the ``nq`` of qpos
    after the row's step (what a renderer poses the model with), as :func:`advance` writes them."""
    xpos = R_SD + nsd
    xquat = xpos + 3 * nb
    xmat = xquat + 4 * nb
    o = xmat + 9 * nb
    s = o + O_SIZE
    tf = s + S_SIZE
    qpos = tf + 7 * nb
    return {"sd": R_SD, "xpos": xpos, "xquat": xquat, "xmat": xmat, "O": o, "S": s, "tf": tf,
            "qpos": qpos, "width": qpos + nq}

STATUS_OK, STATUS_TIRE, STATUS_BADQACC, STATUS_STATE, STATUS_WARNING, STATUS_ROW = 0, 1, 2, 3, 4, 5


# ================================================================== driveline hardware
@njit(cache=True)
def _limit(P, torque, omega0):
    return torque_limit(torque, omega0, P[P_TMAX], P[P_PMAX])


@njit(cache=True)
def _governor(P, S, w_cmd, w0, dt):
    """PowerUnit.speed on the kernel's state."""
    S[S_GOV_I], S[S_GOV_T] = governor_step(S[S_GOV_I], w_cmd, w0, dt, P[P_GOV_KP], P[P_GOV_KI],
                                           P[P_TMAX], P[P_PMAX])
    return S[S_GOV_T]


@njit(cache=True)
def _brake(P, S, u_cmd, w0, w_ring, dt):
    """RingBrake.update on the kernel's state: returns (frictionloss, applied ring torque)."""
    S[S_BRK_I], S[S_BRK_F], S[S_BRK_TGT], S[S_BRK_T], fl, tq = brake_step(
        S[S_BRK_I], S[S_BRK_F], u_cmd, w0, w_ring, dt, P[P_K], P[P_ULOCK], P[P_SERVO_KP], P[P_SERVO_KI],
        P[P_BCAP], P[P_BMODEL] != 0.0, P[P_EDDY_WC], P[P_EDDY_TAU])
    return fl, tq


# ================================================================== indices
@njit(cache=True)
def indices_into(P, O, omega0, v_x, u_hept):
    """:func:`hemob_mj.physics.indices.state_indices` of the step's wheels, written into O."""
    (O[O_VMI], O[O_KA1], O[O_KA2], O[O_RA0], O[O_RAS], O[O_MH1], O[O_MH2], O[O_VA], O[O_VAS], O[O_SDA],
     O[O_ETA]) = state_indices(O[O_FX:O_FX + 4], O[O_MU:O_MU + 4], O[O_RZ:O_RZ + 4], O[O_K:O_K + 4],
                               P[P_RW:P_RW + 4], P[P_RZ_STATIC], omega0, v_x, u_hept, P[P_UFD],
                               O[O_WMI:O_WMI + 4])


@njit(cache=True)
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


# ================================================================== collision gating: engine/kgate.py


# ================================================================== driver and lane keeping
@njit(cache=True)
def drive_instant(P, IX, S, O, sensordata, t, route):
    """A control instant of Simulation._measure for the built-in driver and LaneKeeping, by
    the same compiled functions: ω_0* = V*(t)/r_a*^0 (:mod:`hemob_mj.physics.driver`, Eq. 21,
    the indices of the step just taken), V* on a route no more than its planned speed at the
    front axle (:func:`planned_speed`), the Measurement's force demand (Eq. 1) and the
    Stanley steering on the route (:func:`hemob_mj.controllers.lane_keeping.path_steer`).
    S_VSTAR and S_VXPREV hold V* and V_x of the instant before (NaN: none)."""
    v_star = target_speed(t, P[P_SPEED], P[P_RAMP], P[P_V0])
    if P[P_ROUTE] != 0.0:
        v_star = min(v_star, planned_speed(route, int(S[S_RIDX]), S[S_SROUTE] + P[P_LK_A]))
    asks = P[P_PROTO] == 0.0 or t < P[P_RAMP]          # the driver asks for an acceleration
    S[S_W0CMD], a_des = driver_command(v_star, S[S_VSTAR], asks, O[O_RAS], P[P_CTRL_DT])
    S[S_VSTAR] = v_star
    _, _, _, _, yaw = _chassis_yaw(IX, sensordata)
    v_x = math.cos(yaw) * sensordata[IX[IX_SCVEL]] + math.sin(yaw) * sensordata[IX[IX_SCVEL + 1]]
    S[S_FDEM] = force_demand(O[O_FX:O_FX + 4], P[P_MASS], a_des, v_x, S[S_VXPREV], P[P_CTRL_DT])
    S[S_VXPREV] = v_x                     # what Simulation.measurement keeps for a_actual
    S[S_STEER] = path_steer(route, S[S_LKIDX:S_LKIDX + 1], sensordata[IX[IX_SCPOS]], sensordata[IX[IX_SCPOS + 1]],
                            yaw, v_x, sensordata[IX[IX_SCANG + 2]], P[P_LK_A], P[P_LK_MAX], P[P_LK_KE],
                            P[P_LK_KR], P[P_LK_VS])
    S[S_NCTRL] += 1.0


@njit(cache=True, inline="always")
def stage_route(P, IX, S, sensordata, route):
    """On a route, the chassis point's progress along it and its cross-track error (S_SROUTE,
    S_EY) in the state of this step (:func:`project`, walking on from its last segment)."""
    if P[P_ROUTE] != 0.0:
        i, s, e, _, _ = project(route, int(S[S_RIDX]), sensordata[IX[IX_SCPOS]], sensordata[IX[IX_SCPOS + 1]])
        S[S_RIDX], S[S_SROUTE], S[S_EY] = i, s, e


@njit(cache=True)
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
        if kc == KCTRL_OPTIMIZED and P[P_SOIL] != 0.0:
            # on soil the oracle is the law at the wheel: peak thrust over R_z and its slope
            wt[i, 1] = O[O_MU + i] if O[O_MU + i] > 0.0 else 0.5      # (an unloaded wheel: weight 1 N)
            wt[i, 2] = O[O_K + i] if O[O_K + i] > 0.0 else 1.0
        elif kc == KCTRL_OPTIMIZED:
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


@njit(cache=True)
def _row_stops(P, S, ring, t, x, w0cmd, x_chassis):
    """The run loop's stops at a row (runner.run): task.stop_row with the run's parameters
    (P) and state (S: the first row's progress, the immobility ring's head and length);
    ``x`` the progress (the chassis x, or on a route its arc length along it), ``x_chassis``
    the chassis x (the course end)."""
    # 0.05: task.DRIVE_OMEGA0; rows of the launch are outside the window (task.launch_end)
    driving = (w0cmd > 0.05 or P[P_POWER_DRIVES] != 0.0) and t >= P[P_LAUNCH]
    S[S_STOP] = stop_row(ring, S[S_RHEAD:S_RHEAD + 2], S[S_XSTART:S_XSTART + 1], t, x, x_chassis, S[S_EY],
                         driving, P[P_GOAL], P[P_END_X], P[P_IMMOBILE] != 0.0, P[P_WINDOW], P[P_WINDOW_DX],
                         P[P_ROUTE_LEN] if P[P_ROUTE] != 0.0 else -1.0, P[P_OFF_ROUTE])
    return S[S_STOP] != 0.0


@njit(cache=True, inline="always")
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
@njit(cache=True, nogil=True)
def advance(n, step1, step2, m_addr, d_addr, off_efc_force, off_efc_type, off_time,
            P, IX, S, O, maps, offs, sensordata, qpos, qvel, qacc, qfrc_applied, actuator_force,
            ctrl, xfrc, frictionloss, qvel_step, time, contype, conaffinity,
            rows, tfb, xpos, xquat, xmat, stab, site_xpos, site_xmat, site_quat, cvel, subtree_com,
            window, route, ten_fl):
    """``n`` physics steps. Returns (status, steps done, rows written); ``time[0]`` is the
    data's time before the last step on a failure (the time the caller reports).

    With ``P_KDRIVE`` the driver and lane keeping run at the control instants too, so one
    call spans many control periods. ``route`` is the path's table (hemob_mj.physics.route:
    the line y = 0, or with ``P_ROUTE`` a scenario's route, whose progress and cross-track
    error each step follows, :func:`stage_route`). With a ``rows`` buffer (rows.shape[0] > 0) a log row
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
    flags = mjabi.int32_at(m_addr + IX[IX_DSBL], 1)
    had = flags[0] & bit            # the sensor flag as the call found it, given back so
    if bit != 0:
        flags[0] = flags[0] | bit
    saved = 0
    if IX[IX_TIMECB] != 0:
        tcb = mjabi.int64_at(IX[IX_TIMECB])
        saved = tcb[0]
        tcb[0] = 0
    res = _advance(n, step1, step2, m_addr, d_addr, off_efc_force, off_efc_type, off_time,
                   P, IX, S, O, maps, offs, sensordata, qpos, qvel, qacc, qfrc_applied, actuator_force,
                   ctrl, xfrc, frictionloss, qvel_step, time, contype, conaffinity,
                   rows, tfb, xpos, xquat, xmat, stab, site_xpos, site_xmat, site_quat, cvel, subtree_com,
                   window, route, ten_fl)
    if bit != 0 and had == 0:
        flags[0] = flags[0] & ~bit
    if saved != 0:
        tcb = mjabi.int64_at(IX[IX_TIMECB])
        tcb[0] = saved
    return res


# ------------------------------------------------------------------ the stages of a step
@njit(cache=True, inline="always")
def stage_drive(P, IX, S, qvel, ctrl, frictionloss, qfrc_applied, t, dt, heptu):
    """The power unit (governor, or the power protocol) and the ring-brake servo, from this
    step's shaft speeds, into MuJoCo's ctrl, frictionloss and qfrc_applied."""
    w0 = qvel[IX[IX_DOF_IN]]
    proto = P[P_PROTO]
    if proto == 0.0:
        T = _governor(P, S, S[S_W0CMD], w0, dt)
    elif proto == 2.0:
        S[S_GOV_T] = _limit(P, S[S_TCMD], w0)       # the torque protocol: T_in(t), limited
        T = S[S_GOV_T]
    elif t < P[P_RAMP]:
        S[S_GOV_T] = power_capped(_governor(P, S, S[S_W0CMD], w0, dt), P[P_POWER], w0)
        T = S[S_GOV_T]
    else:
        S[S_GOV_T] = power_torque(P[P_POWER], w0, P[P_TMAX], P[P_PMAX])
        T = S[S_GOV_T]
    ctrl[IX[IX_PU]] = T
    ctrl[IX[IX_STEER]] = S[S_STEER]
    ctrl[IX[IX_STEER + 1]] = S[S_STEER]
    if heptu:
        ring = IX[IX_DOF_RING]
        du = P[P_URATE] * dt
        S[S_UREF] += min(max(S[S_UCMD] - S[S_UREF], -du), du)
        fl, tq = _brake(P, S, S[S_UREF], w0, qvel[ring], dt)
        frictionloss[ring] = fl
        qfrc_applied[ring] = tq


@njit(cache=True, inline="always")
def stage_collision_gate(P, IX, S, maps, sensordata, contype, conaffinity, m_addr, dt):
    """Every P_GATE_EVERY steps, the bodies that can touch the terrain in that time collide
    (:func:`gate_collisions`); with none, MuJoCo's collision pipeline is skipped."""
    if P[P_GATE] != 0.0 and int(S[S_STEPS]) % int(P[P_GATE_EVERY]) == 0:
        # held for P_GATE_EVERY steps: the test looks that far ahead
        S[S_GATED] = gate_collisions(P, IX, maps, sensordata, contype, conaffinity, dt * P[P_GATE_EVERY])
        bit = int(P[P_DSBL_CONTACT])
        if bit != 0:
            # nothing can touch the terrain: skip MuJoCo's collision pipeline altogether
            # (its broad phase alone costs ~1.5 µs a step with every pair filtered out)
            flags = mjabi.int32_at(m_addr + IX[IX_DSBL], 1)
            flags[0] = (flags[0] | bit) if S[S_GATED] == 0.0 else (flags[0] & ~bit)
    S[S_GATE_ON] += S[S_GATED] if P[P_GATE] != 0.0 else 5.0    # body-steps colliding


@njit(cache=True, inline="always")
def stage_tires(P, IX, S, O, maps, offs, sensordata, xfrc, smp, acc, dt):
    """Each wheel's contact frame from the terrain under it (P_NSAMP height samples across
    the tire, μ_px, k, f_r from the middle one), its normal force and the tire law, the
    forces into xfrc_applied and O; then the chassis' drag. Returns the sum of the wheel
    forces' components (finite, or the step fails)."""
    nsamp = int(P[P_NSAMP])
    mid = int(P[P_MID])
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
        v_x = vx_ * ex0 + vy_ * ex1 + vz_ * ex2
        v_y = vx_ * ey0 + vy_ * ey1 + vz_ * ey2
        omega = sensordata[IX[IX_SOMEGA + i]]
        r_w = P[P_RW + i]
        row = soil_row(P, maps, p0, p1) if P[P_SOIL] != 0.0 else -1
        if row < 0:
            if P[P_SOIL] != 0.0:
                defl -= hard_ground(S, i, v_x, omega, r_w, dt)   # climbing out of a soil's sinkage
            r_z = normal_force(defl, defl_rate, P[P_TIRE_K], P[P_TIRE_C])
            s_new, a_new, f_x, f_y, r_x = tire_wheel(
                S[S_SLIP + i], S[S_TANA + i], omega, r_w, v_x, v_y, r_z, mu, kk, fr,
                P[P_SIGMA], P[P_VEPS], P[P_KALPHA], P[P_ZETA], P[P_JSPIN], P[P_MCORNER], dt)
            if P[P_SOIL] != 0.0:
                O[O_SINKAGE + i], O[O_FRC + i] = 0.0, 0.0
        else:
            s_new, a_new, f_x, f_y, r_x, r_z, mu, kk, fr = soil_tire(P, S, O, i, row, p0, p1, defl, defl_rate,
                                                                     omega, r_w, v_x, v_y, dt)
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
    return total


@njit(cache=True, inline="always")
def stage_readback(P, IX, O, d_addr, off_efc_force, off_efc_type, qvel_step, qacc, qfrc_applied,
                   actuator_force, frictionloss, heptu):
    """The driveline torques of the state just solved: the wheels' from their gear
    equalities' constraint forces, the input's, the brake's (the ring's frictionloss row, or
    the eddy brake's applied torque), and the shafts' power, into O."""
    neq = IX[IX_NEQ]
    efc_force = mjabi.efc_force(d_addr, off_efc_force, neq + 1)
    for i in range(4):
        O[O_TORQUE + i] = P[P_WCOEF + i] * efc_force[IX[IX_WEQ + i]]
    w0 = qvel_step[IX[IX_DOF_IN]]
    O[O_W0] = w0
    O[O_TIN] = actuator_force[IX[IX_PU]]
    O[O_PIN] = O[O_TIN] * w0
    if heptu:
        ring = IX[IX_DOF_RING]
        wr = qvel_step[ring]
        O[O_WRING] = wr
        if P[P_BMODEL] == 0.0:
            tb = 0.0
            if frictionloss[ring] > 0.0:
                efc_type = mjabi.efc_type(d_addr, off_efc_type, neq + 1)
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


@njit(cache=True, inline="always")
def _chassis_yaw(IX, sensordata):
    """The chassis quaternion (w, x, y, z) and its yaw, as sim.quat_to_euler."""
    q0, q1, q2, q3 = (sensordata[IX[IX_SCQUAT]], sensordata[IX[IX_SCQUAT + 1]],
                      sensordata[IX[IX_SCQUAT + 2]], sensordata[IX[IX_SCQUAT + 3]])
    return q0, q1, q2, q3, math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))


@njit(cache=True, inline="always")
def stage_indices_and_integrals(P, IX, S, O, sensordata, qvel, qvel_step, t, dt, heptu):
    """The chassis V_x, the measured u, the indices of this state (O), their running sums
    and minima, and the work of the step with midpoint speeds (S)."""
    _, _, _, _, yaw = _chassis_yaw(IX, sensordata)
    cvx = math.cos(yaw) * sensordata[IX[IX_SCVEL]] + math.sin(yaw) * sensordata[IX[IX_SCVEL + 1]]
    O[O_CVX] = cvx
    w0 = O[O_W0]
    if heptu:
        S[S_UMEAS] = _u_hept(P, S, O)
        u = S[S_UMEAS]
    else:
        u = 1.0
    indices_into(P, O, w0, cvx, u)
    if math.isfinite(O[O_ETA]):
        S[S_ETASUM] += O[O_ETA]
    if t >= P[P_MEAN_FROM]:
        wmin = min(min(O[O_WMI], O[O_WMI + 1]), min(O[O_WMI + 2], O[O_WMI + 3]))
        S[S_MINWMI] = min(S[S_MINWMI], wmin)
        S[S_MINVMI] = min(S[S_MINVMI], O[O_VMI])
    # ---- work of the step with midpoint speeds
    S[S_EIN] += O[O_TIN] * (0.5 * (qvel_step[IX[IX_DOF_IN]] + qvel[IX[IX_DOF_IN]])) * dt
    if heptu:
        ring = IX[IX_DOF_RING]
        S[S_EBRK] += abs(O[O_TBRK] * (0.5 * (qvel_step[ring] + qvel[ring]))) * dt
    ew = 0.0
    for i in range(4):
        dof = IX[IX_SPIN + i]
        ew += O[O_TORQUE + i] * (0.5 * (qvel_step[dof] + qvel[dof]))
    S[S_EWHL] += ew * dt
    S[S_STEPS] += 1.0


@njit(cache=True, inline="always")
def stage_state_finite(qpos, qvel):
    """Whether MuJoCo's state is finite."""
    for j in range(qvel.shape[0]):
        if not math.isfinite(qvel[j]):
            return False
    for j in range(qpos.shape[0]):
        if not math.isfinite(qpos[j]):
            return False
    return True


@njit(cache=True, inline="always")
def stage_row(P, IX, S, O, sensordata, row, t_row, tfb, xpos, xquat, xmat, qpos):
    """A log row: the state of the step just taken, as the tests' reference snapshot copies it, and
    qpos after it where the row has room (:func:`row_layout`'s columns)."""
    nsd = sensordata.shape[0]
    nb = tfb.shape[0]
    c_xpos = R_SD + nsd
    c_xquat = c_xpos + 3 * nb
    c_xmat = c_xquat + 4 * nb
    c_o = c_xmat + 9 * nb
    c_s = c_o + O.shape[0]
    c_tf = c_s + S.shape[0]
    row[R_T] = t_row
    row[R_UCMD] = S[S_UCMD]
    row[R_W0CMD] = S[S_W0CMD]
    row[R_STEER] = S[S_STEER]
    # sim.quat_to_euler of the chassis quaternion, and V_x = cos ψ·v_x + sin ψ·v_y (the indices')
    q0, q1, q2, q3, yaw = _chassis_yaw(IX, sensordata)
    row[R_ROLL] = math.atan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    row[R_PITCH] = math.asin(max(-1.0, min(1.0, 2 * (q0 * q2 - q3 * q1))))
    row[R_YAW] = yaw
    row[R_VX] = O[O_CVX]
    # copies as slices: the kernel's loop compiles them, the plugin's run loop runs them as
    # numpy (jitcache.plain)
    row[R_SD:R_SD + nsd] = sensordata
    for bi in range(nb):
        b = tfb[bi]
        row[c_xpos + 3 * bi:c_xpos + 3 * bi + 3] = xpos[b]
        row[c_xquat + 4 * bi:c_xquat + 4 * bi + 4] = xquat[b]
        row[c_xmat + 9 * bi:c_xmat + 9 * bi + 9] = xmat[b]
    row[c_o:c_o + O.shape[0]] = O
    row[c_s:c_s + S.shape[0]] = S
    _tf_frames(tfb, xpos, xquat, xmat, row, c_tf)
    c_q = c_tf + 7 * nb
    if row.shape[0] >= c_q + qpos.shape[0]:
        row[c_q:c_q + qpos.shape[0]] = qpos


@njit(cache=True, inline="always")
def stage_stops(P, IX, S, O, sensordata, window, t_row):
    """The run loop's stops after a row: a non-finite vehicle state, the goal, immobility,
    the course end (S_STOP says which). Returns whether the rows stop."""
    finite = math.isfinite(O[O_ETA]) and math.isfinite(O[O_VMI])
    for q in range(3):
        finite = finite and math.isfinite(sensordata[IX[IX_SCPOS + q]]) and \
            math.isfinite(sensordata[IX[IX_SCVEL + q]])
    if not finite:
        S[S_STOP] = STOP_NONFINITE
        return True
    x = sensordata[IX[IX_SCPOS]]
    return _row_stops(P, S, window, t_row, S[S_SROUTE] if P[P_ROUTE] != 0.0 else x, S[S_W0CMD], x)


@njit(cache=True, nogil=True)
def _advance(n, step1, step2, m_addr, d_addr, off_efc_force, off_efc_type, off_time,
             P, IX, S, O, maps, offs, sensordata, qpos, qvel, qacc, qfrc_applied, actuator_force,
             ctrl, xfrc, frictionloss, qvel_step, time, contype, conaffinity,
             rows, tfb, xpos, xquat, xmat, stab, site_xpos, site_xmat, site_quat, cvel, subtree_com,
             window, route, ten_fl):
    """:func:`advance`'s steps: the stages of a step, in their order."""
    own_sensors = P[P_OWN_SENSORS] != 0.0
    dt = P[P_DT]
    heptu = P[P_HEPTU] != 0.0
    diffs = P[P_DIFFS] != 0.0
    smp = np.empty(6)
    acc = np.empty(6)
    wt = np.empty((4, 3))
    tptr = mjabi.float64_at(d_addr + off_time)
    kdrive = P[P_KDRIVE] != 0.0
    csteps = int(P[P_CSTEPS])
    lsteps = int(P[P_LSTEPS])
    nrows = 0
    nwarn = IX[IX_NWARN]
    warn = mjabi.int32_at(d_addr + IX[IX_WARN], 2 * nwarn)
    for it in range(n):
        # ---- control instant: the driver, lane keeping and the u controller
        if kdrive and int(S[S_STEPS]) % csteps == 0:
            if S[S_KSKIP] != 0.0:
                S[S_KSKIP] = 0.0          # this instant's control was done by the caller
            else:
                drive_instant(P, IX, S, O, sensordata, tptr[0], route)
                if P[P_TV_KERNEL] != 0.0:
                    tv_instant(P, IX, S, O, sensordata)
                if P[P_KCTRL] != KCTRL_NONE:
                    ctrl_instant(P, S, O, maps, wt, smp)
        stage_drive(P, IX, S, qvel, ctrl, frictionloss, qfrc_applied, tptr[0], dt, heptu)
        if diffs:
            stage_diff_friction(P, IX, S, O, ten_fl)
        for j in range(qvel.shape[0]):
            qvel_step[j] = qvel[j]
        stage_collision_gate(P, IX, S, maps, sensordata, contype, conaffinity, m_addr, dt)
        # ---- MuJoCo's first half step: positions, velocities, sensors
        step1(m_addr, d_addr)
        if own_sensors:
            eval_sensors(stab, sensordata, site_xpos, site_xmat, site_quat, xquat, cvel, subtree_com, qvel)
        total = stage_tires(P, IX, S, O, maps, offs, sensordata, xfrc, smp, acc, dt)
        if not math.isfinite(total):
            time[0] = tptr[0]
            return STATUS_TIRE, it, nrows
        # ---- MuJoCo's second half step: accelerations, constraint forces, integration
        t_before = tptr[0]
        step2(m_addr, d_addr)
        if tptr[0] < t_before:
            time[0] = t_before
            return STATUS_BADQACC, it, nrows
        stage_readback(P, IX, O, d_addr, off_efc_force, off_efc_type, qvel_step, qacc, qfrc_applied,
                       actuator_force, frictionloss, heptu)
        stage_diff_readback(P, IX, O, d_addr, off_efc_force, qvel_step, frictionloss, ten_fl, heptu, diffs)
        stage_indices_and_integrals(P, IX, S, O, sensordata, qvel, qvel_step, tptr[0], dt, heptu)
        stage_route(P, IX, S, sensordata, route)
        if diffs:
            stage_diff_work(P, IX, S, O, qvel, qvel_step, dt)
        if not stage_state_finite(qpos, qvel):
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
            t_row = tptr[0] - dt
            stage_row(P, IX, S, O, sensordata, rows[nrows], t_row, tfb, xpos, xquat, xmat, qpos)
            nrows += 1
            if stage_stops(P, IX, S, O, sensordata, window, t_row):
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
