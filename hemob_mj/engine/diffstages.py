"""The kernel's stages of the locked, Torsen and clutch-pack differentials (docs/drivelines.md),
compiled into :func:`hemob_mj.engine.kernel.advance`'s step: their friction limits before the
step, the torques, speeds and losses read back after it, and their work.

Each differential (center, front, rear) has outputs a, b; the MJCF (hemob_mj.mjcf.model.diff_elements)
gives a locked one an equality on its relative tendon ½(q_a − q_b), a Torsen or clutch one a
friction on that tendon, whose force F is the torque difference between the outputs, ΔT = F.
A torque-vectoring rear axle keeps its open differential and has two clutch tendons
c·q_prop − q_wheel (c = (1 + overdrive)/u_fd), their frictionloss the clutch torques its
controller commands (S_TV_CMD): each drives its wheel with −F and brakes the prop.
"""
from __future__ import annotations

import math

from hemob_mj.jitcache import njit

from hemob_mj.jitcache import numba_module
if numba_module() is not None:        # MuJoCo's structs by address (compiled: the kernel extra)
    from hemob_mj.engine import mjabi
from hemob_mj.engine.kstate import (IX_SCANG, P_TV_BAND, P_TV_CAP, P_TV_KSLIP, P_TV_KYAW, P_TV_WB, S_STEER,
                                    S_VXPREV, O_OMEGA)
from hemob_mj.engine.kstate import (IX_DIFF_DOF, IX_DIFF_GEQ, IX_DIFF_LEQ, IX_DIFF_TEN, IX_DOF_RING, IX_NEQ,
                                    IX_TV_PROP, O_DIFF_DT, O_DIFF_DW, O_DIFF_P, O_DIFF_TIN, O_TORQUE, O_TV_F,
                                    P_DIFF_BIAS, P_DIFF_CODE, P_DIFF_COEF, P_DIFF_PRE, P_DIFF_RAMP, P_TV_OD,
                                    S_EDIFF, S_TV_CMD)
from hemob_mj.physics.driveline import DIFF_CLUTCH, DIFF_LOCKED, DIFF_TORSEN, DIFF_VECTORING, diff_friction


@njit(cache=True, inline="always")
def stage_diff_friction(P, IX, S, O, ten_fl):
    """The Torsen and clutch differentials' friction limits (driveline.diff_friction) from
    their input torques of the step before, into their relative tendons' frictionloss; the
    torque-vectoring clutches' commanded torques into theirs."""
    for k in range(3):
        code = P[P_DIFF_CODE + k]
        if code == DIFF_VECTORING:
            t = IX[IX_DIFF_TEN + k]
            ten_fl[t], ten_fl[t + 1] = S[S_TV_CMD], S[S_TV_CMD + 1]
        elif code == DIFF_TORSEN or code == DIFF_CLUTCH:
            ten_fl[IX[IX_DIFF_TEN + k]] = diff_friction(code, O[O_DIFF_TIN + k], P[P_DIFF_BIAS],
                                                        P[P_DIFF_PRE], P[P_DIFF_RAMP])


@njit(cache=True, inline="always")
def stage_diff_readback(P, IX, O, d_addr, off_efc_force, qvel_step, frictionloss, ten_fl, heptu, diffs):
    """Each differential's input torque (its gear equality's force on its two outputs), the
    torque difference between its outputs (the force of its lock equality or friction row on
    the relative tendon ½(q_a − q_b): ΔT = F), added to the wheels' torques on an axle, its
    speed difference and the power its friction dissipates, |F·½Δω|, into O. The friction
    rows follow the equalities in MuJoCo's order: the ring's (a dof) first, then the tendons'
    in their order (center, front, rear), each only while its frictionloss is positive."""
    neq = IX[IX_NEQ]
    efc_force = mjabi.efc_force(d_addr, off_efc_force, neq + 4)
    row = neq
    if heptu and frictionloss[IX[IX_DOF_RING]] > 0.0:
        row += 1
    for k in range(3):
        a, b = IX[IX_DIFF_DOF + 2 * k], IX[IX_DIFF_DOF + 2 * k + 1]
        if a < 0:
            O[O_DIFF_DT + k], O[O_DIFF_DW + k], O[O_DIFF_P + k], O[O_DIFF_TIN + k] = 0.0, 0.0, 0.0, 0.0
            continue
        dw = qvel_step[a] - qvel_step[b]
        f = 0.0
        if diffs:
            code = P[P_DIFF_CODE + k]
            if code == DIFF_LOCKED:
                f = efc_force[IX[IX_DIFF_LEQ + k]]
            elif (code == DIFF_TORSEN or code == DIFF_CLUTCH) and ten_fl[IX[IX_DIFF_TEN + k]] > 0.0:
                f = efc_force[row]
                row += 1
            elif code == DIFF_VECTORING:
                row = _vectoring_readback(P, IX, O, efc_force, qvel_step, ten_fl, row, k)
                continue
            if k > 0 and f != 0.0:
                O[O_TORQUE + 2 * k - 2] += 0.5 * f
                O[O_TORQUE + 2 * k - 1] -= 0.5 * f
        O[O_DIFF_TIN + k] = 2.0 * P[P_DIFF_COEF + k] * efc_force[IX[IX_DIFF_GEQ + k]]
        O[O_DIFF_DT + k] = f
        O[O_DIFF_DW + k] = dw
        O[O_DIFF_P + k] = abs(0.5 * f * dw)


@njit(cache=True, inline="always")
def _vectoring_readback(P, IX, O, efc_force, qvel_step, ten_fl, row, k):
    """The torque-vectoring axle k's clutches: their forces (rows while engaged), the wheels'
    torques (−F each), ΔT, Δω and Σ|F·slip|, into O. Returns the next friction row."""
    a, b = IX[IX_DIFF_DOF + 2 * k], IX[IX_DIFF_DOF + 2 * k + 1]
    t = IX[IX_DIFF_TEN + k]
    w_od = P[P_TV_OD] * qvel_step[IX[IX_TV_PROP]]
    p = 0.0
    for j in range(2):
        f = 0.0
        if ten_fl[t + j] > 0.0:
            f = efc_force[row]
            row += 1
        O[O_TV_F + j] = f
        O[O_TORQUE + 2 * k - 2 + j] -= f
        p += abs(f * (w_od - qvel_step[a if j == 0 else b]))
    O[O_DIFF_TIN + k] = 2.0 * P[P_DIFF_COEF + k] * efc_force[IX[IX_DIFF_GEQ + k]]
    O[O_DIFF_DT + k] = O[O_TV_F + 1] - O[O_TV_F]
    O[O_DIFF_DW + k] = qvel_step[a] - qvel_step[b]
    O[O_DIFF_P + k] = p
    return row


@njit(cache=True, inline="always")
def stage_diff_work(P, IX, S, O, qvel, qvel_step, dt):
    """The differentials' friction work of the step, with midpoint speeds (as the other works)."""
    for k in range(3):
        a, b = IX[IX_DIFF_DOF + 2 * k], IX[IX_DIFF_DOF + 2 * k + 1]
        if P[P_DIFF_CODE + k] == DIFF_VECTORING:
            pr = IX[IX_TV_PROP]
            w_od = P[P_TV_OD] * 0.5 * (qvel_step[pr] + qvel[pr])
            wa, wb = 0.5 * (qvel_step[a] + qvel[a]), 0.5 * (qvel_step[b] + qvel[b])
            S[S_EDIFF] += (abs(O[O_TV_F] * (w_od - wa)) + abs(O[O_TV_F + 1] * (w_od - wb))) * dt
        elif a >= 0:
            dw = 0.5 * (qvel_step[a] + qvel[a]) - 0.5 * (qvel_step[b] + qvel[b])
            S[S_EDIFF] += abs(0.5 * O[O_DIFF_DT + k] * dw) * dt


@njit(cache=True)
def tv_instant(P, IX, S, O, sensordata):
    """A control instant of controllers.vectoring.SlipYawVectoring in its operations (after the
    driver's, whose V_x and steering it reads), the clutch torques into S_TV_CMD as
    Simulation._apply_vectoring clips them."""
    dw = O[O_OMEGA + 2] - O[O_OMEGA + 3]
    t_l = P[P_TV_KSLIP] * max(0.0, -dw - P[P_TV_BAND])
    t_r = P[P_TV_KSLIP] * max(0.0, dw - P[P_TV_BAND])
    v_x = S[S_VXPREV]
    if abs(v_x) > 1.0:
        e = v_x * math.tan(S[S_STEER]) / P[P_TV_WB] - sensordata[IX[IX_SCANG + 2]]
        if e > 0:
            t_r += P[P_TV_KYAW] * e
        else:
            t_l -= P[P_TV_KYAW] * e
    cap = P[P_TV_CAP]
    S[S_TV_CMD] = min(max(min(t_l, cap), 0.0), cap)
    S[S_TV_CMD + 1] = min(max(min(t_r, cap), 0.0), cap)
