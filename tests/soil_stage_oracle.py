"""The tests' reference of the engine plugin's soil stage (src/soil.c) on Bekker–Wong soil
(docs/soils.md): which soil is under a wheel, and the wheel's step of
:func:`hemob_mj.physics.soil_law.soil_wheel` on a run's named arrays (kstate: its ruts in S, its
sinkage and compaction resistance in O), in Python, as the numba kernel had it before the plugin
replaced it; tests/test_plugin_laws.py holds the C stage to it."""
from __future__ import annotations


from hemob_mj.engine.kstate import (O_FRC, O_SINKAGE, P_RUT_DX, P_SOIL_COURSE, P_SOIL_MAP, P_SOIL_NSEG,
                                    P_SOIL_PAT, P_SOIL_SEG, P_SOIL_TAB, P_TDX, P_TDY, P_TNX, P_TNY, P_TX0,
                                    P_TY0, P_JSPIN, P_MCORNER, P_SIGMA, P_TIRE_B, P_TIRE_C, P_TIRE_K,
                                    P_TIRE_P, P_TIRE_R, P_VEPS, P_ZETA, S_RUT, S_SLIP, S_TANA,
                                    S_ZGROUND, S_ZSLOPE)
from hemob_mj.physics.soil_law import (NRUT, RUT_FIELDS, RUT_Y_HALF, descent_slope, ramp, rut_read, rut_write,
                                   soil_contact, soil_shear)


def soil_row(P, maps, x, y):
    """The soil under a wheel centre (x, y): the row of P_SOIL_TAB of the patch or class setting
    one at the terrain's node nearest to it (the maps' 5th row, where P_SOIL_MAP), else of the last
    segment setting one that covers it (x0 ≤ x < x1, its side: y ≥ 0 left), else the
    course's; −1: Eq. 15."""
    if P[P_SOIL_MAP] != 0.0:
        nx = int(P[P_TNX])
        i = int(min(max((x - P[P_TX0]) / P[P_TDX] + 0.5, 0.0), nx - 1.0))
        j = int(min(max((y - P[P_TY0]) / P[P_TDY] + 0.5, 0.0), P[P_TNY] - 1.0))
        k = maps[4, j * nx + i]
        if k >= 0.0:
            return int(P[P_SOIL_PAT + int(k)])
    row = int(P[P_SOIL_COURSE])
    for j in range(int(P[P_SOIL_NSEG])):
        at = P_SOIL_SEG + 4 * j
        side = P[at + 2]
        if P[at] <= x < P[at + 1] and (side == 0.0 or (side == 1.0) == (y >= 0.0)):
            row = int(P[at + 3])
    return row


def soil_tire(P, S, O, i, row, px, py, defl, rate, omega, r_w, v_x, v_y, dt):
    """Wheel i on Bekker–Wong soil ``row`` (:func:`hemob_mj.physics.soil_law.soil_wheel`): a rear wheel in
    its front wheel's rut, a front wheel leaving one, the ground's depth under the wheel changing
    with its travel (:func:`hemob_mj.physics.soil_law.ramp`, state S_ZGROUND, S_ZSLOPE); sinkage and
    compaction resistance into O.
    Returns the tire law's (s', tan_a', F_x, F_y, R_x), R_z and the equivalent μ_px, k, f_r."""
    track = i % 2                                         # FL, RL: the left track; FR, RR: the right
    rut = S[S_RUT:S_RUT + 2 * NRUT * RUT_FIELDS]
    z_rut = rut_read(rut, track, px, py, P[P_RUT_DX], RUT_Y_HALF * P[P_TIRE_B]) if i >= 2 else 0.0
    soil = P[P_SOIL_TAB + 6 * row:P_SOIL_TAB + 6 * row + 6]
    w, z = soil_contact(S[S_SLIP + i], defl, rate, z_rut, soil, P[P_TIRE_B], P[P_TIRE_R], P[P_TIRE_P],
                        P[P_TIRE_K], P[P_TIRE_C])
    slope = descent_slope(w, z, P[P_TIRE_R], P[P_TIRE_B], P[P_TIRE_P])
    dz = travel(v_x, omega, r_w, dt) * max(slope, S[S_ZSLOPE + i])
    w, z = ramp(w, z, defl, rate, P[P_TIRE_K], P[P_TIRE_C], S[S_ZGROUND + i], dz)
    S[S_ZGROUND + i] = z
    if slope > 0.0:
        S[S_ZSLOPE + i] = slope
    s_new, a_new, f_x, f_y, r_x, r_z, z, r_c, mu, kk = soil_shear(
        S[S_SLIP + i], S[S_TANA + i], omega, r_w, v_x, v_y, w, z, z_rut, soil, P[P_TIRE_B], P[P_TIRE_R],
        P[P_TIRE_P], P[P_SIGMA], P[P_VEPS], P[P_ZETA], P[P_JSPIN], P[P_MCORNER], dt)
    if i < 2 and r_z > 0.0:
        rut_write(rut, track, px, py, z, P[P_RUT_DX])
    O[O_SINKAGE + i] = max(z - z_rut, 0.0)
    O[O_FRC + i] = r_c
    return s_new, a_new, f_x, f_y, r_x, r_z, mu, kk, (r_c / r_z if r_z > 0.0 else 0.0)


def travel(v_x, omega, r_w, dt):
    """m: the tread's travel over the ground in a step, max(|v_x|, |ω·r_w|)·dt (physics/soil.ramp)."""
    return max(abs(v_x), abs(omega * r_w)) * dt


def hard_ground(S, i, v_x, omega, r_w, dt):
    """m: the depth below the original surface of the hard ground under wheel i where a scenario
    sets a soil: the depth the wheel left the soil at, decaying along its last slope
    (physics/soil.ramp); 0 once climbed out (and always where no soil is set)."""
    g = max(S[S_ZGROUND + i] - travel(v_x, omega, r_w, dt) * S[S_ZSLOPE + i], 0.0)
    S[S_ZGROUND + i] = g
    return g
