"""The kernel's stages of the locked, Torsen and clutch-pack differentials (physics.md §3.4),
compiled into :func:`hemob_mj.engine.kernel.advance`'s step: their friction limits before the
step, the torques, speeds and losses read back after it, and their work.

Each differential (center, front, rear) has outputs a, b; the MJCF (hemob_mj.build.model.diff_elements)
gives a locked one an equality on its relative tendon ½(q_a − q_b), a Torsen or clutch one a
friction on that tendon, whose force F is the torque difference between the outputs, ΔT = F.
"""
from __future__ import annotations

import numba

from hemob_mj.engine import mjabi
from hemob_mj.engine.kstate import (IX_DIFF_DOF, IX_DIFF_GEQ, IX_DIFF_LEQ, IX_DIFF_TEN, IX_DOF_RING, IX_NEQ,
                                    O_DIFF_DT, O_DIFF_DW, O_DIFF_P, O_DIFF_TIN, O_TORQUE, P_DIFF_BIAS,
                                    P_DIFF_CODE, P_DIFF_COEF, P_DIFF_PRE, P_DIFF_RAMP, S_EDIFF)
from hemob_mj.physics.driveline import DIFF_CLUTCH, DIFF_LOCKED, DIFF_TORSEN, diff_friction


@numba.njit(cache=True, inline="always")
def stage_diff_friction(P, IX, O, ten_fl):
    """The Torsen and clutch differentials' friction limits (driveline.diff_friction) from
    their input torques of the step before, into their relative tendons' frictionloss."""
    for k in range(3):
        code = P[P_DIFF_CODE + k]
        if code == DIFF_TORSEN or code == DIFF_CLUTCH:
            ten_fl[IX[IX_DIFF_TEN + k]] = diff_friction(code, O[O_DIFF_TIN + k], P[P_DIFF_BIAS],
                                                        P[P_DIFF_PRE], P[P_DIFF_RAMP])


@numba.njit(cache=True, inline="always")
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
            if k > 0 and f != 0.0:
                O[O_TORQUE + 2 * k - 2] += 0.5 * f
                O[O_TORQUE + 2 * k - 1] -= 0.5 * f
        O[O_DIFF_TIN + k] = 2.0 * P[P_DIFF_COEF + k] * efc_force[IX[IX_DIFF_GEQ + k]]
        O[O_DIFF_DT + k] = f
        O[O_DIFF_DW + k] = dw
        O[O_DIFF_P + k] = abs(0.5 * f * dw)


@numba.njit(cache=True, inline="always")
def stage_diff_work(IX, S, O, qvel, qvel_step, dt):
    """The differentials' friction work of the step, with midpoint speeds (as the other works)."""
    for k in range(3):
        a, b = IX[IX_DIFF_DOF + 2 * k], IX[IX_DIFF_DOF + 2 * k + 1]
        if a >= 0:
            dw = 0.5 * (qvel_step[a] + qvel[a]) - 0.5 * (qvel_step[b] + qvel[b])
            S[S_EDIFF] += abs(0.5 * O[O_DIFF_DT + k] * dw) * dt
