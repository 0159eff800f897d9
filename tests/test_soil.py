"""The Bekker–Wong law (hemob_mj.physics.soil_law, docs/soils.md): the compiled law against the
numpy oracle (tests/soil_oracle.py) on random and edge states, and its closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import soil_oracle as O
from hemob_mj.physics import soil_law as S
from hemob_mj.physics.soil_catalog import SOILS

REL = 1e-12
B, R, PT, KT, CT = 0.32, 0.47, 180e3, 4.1e5, 3.0e3
TIRE = dict(sigma=0.3, v_eps=0.01, zeta=0.7, j_spin=4.0, m_corner=600.0)


def close(a, b, rel=REL, scale=0.0):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.all(np.abs(a - b) <= rel * np.maximum(np.maximum(np.abs(a), np.abs(b)), scale))


def both(a, soil, k_t=KT, c_t=CT, p_t=PT, dt=1e-3):
    args = (a["s"], a["tan_a"], a["omega"], a["r_w"], a["v_x"], a["v_y"], a["d0"], a["rate"], a["z_rut"])
    got = S.soil_wheels(*args, soil, B, R, p_t, k_t, c_t, *TIRE.values(), dt)
    ref = O.soil_step(*args, tuple(soil), B, R, p_t, k_t, c_t, *TIRE.values(), dt)
    return got, ref


def check(got, ref, k_t, d0, rate=0.0, c_t=CT):
    # R_z = k_t·(d0 − z) + c_t·ż is a sum of terms of k_t·d0 and c_t·ż, the root z known to a
    # few ulps of its size: its scale is those terms (a stiff tire's load, or one its damping
    # nearly cancels, has no 12 digits beyond them)
    w = np.maximum(np.maximum(ref[5], 1.0), 1e-2 * (k_t * np.abs(d0) + c_t * np.abs(rate)))
    fmax = np.maximum(ref[8] * ref[5], w)
    # slips on their unit scale; forces on the wheel's shear strength and load; depths on 1 mm
    scales = (1.0, 1.0, fmax, fmax, np.maximum(ref[7], 1.0), w, 1e-3, np.maximum(ref[7], 1.0),
              ref[8] * w / np.maximum(ref[5], 1e-300), 1.0)   # μ = F_max/R_z: R_z's own scale
    # F_y clipped into the friction circle is sqrt(F_max² − F_x²): an ulp of F_x near F_max
    # moves it by sqrt(2·ulp·F_max); there the law's statement is |F| = F_max
    fmax_ref = ref[8] * ref[5]
    room = np.sqrt(np.maximum(fmax_ref ** 2 - ref[2] ** 2, 0.0))
    clipped = np.abs(ref[3]) >= room * (1 - 1e-6)
    assert close(np.hypot(got[2], got[3])[clipped], np.hypot(ref[2], ref[3])[clipped], scale=fmax[clipped])
    for q, (g, r, sc) in enumerate(zip(got, ref, scales)):
        sel = ~clipped if q == 3 else slice(None)
        assert close(g[sel], r[sel], scale=sc[sel] if np.ndim(sc) else sc), (q, g, r)


wheel_states = st.fixed_dictionaries({
    "s": st.one_of(st.floats(-1, 1), st.just(0.0)), "tan_a": st.floats(-2, 2),
    "omega": st.one_of(st.floats(-80, 80), st.just(0.0)), "v_x": st.floats(-30, 30),
    "v_y": st.floats(-5, 5), "r_w": st.floats(0.3, 0.6),
    "d0": st.one_of(st.floats(-0.05, 0.4).filter(lambda x: abs(x) > 1e-12), st.just(0.0)), "rate": st.floats(-2, 2),
    "z_rut": st.one_of(st.just(0.0), st.floats(0.0, 0.3))})


@settings(max_examples=300, deadline=None, derandomize=True)
@given(ws=st.lists(wheel_states, min_size=4, max_size=4), name=st.sampled_from(sorted(SOILS)),
       k_t=st.sampled_from([4.1e5, 1e8]), p_t=st.sampled_from([50e3, 180e3, 1e7]))
def test_the_compiled_law_matches_the_numpy_oracle(ws, name, k_t, p_t):
    a = {k: np.array([w[k] for w in ws]) for k in ws[0]}
    got, ref = both(a, SOILS[name].array(), k_t=k_t, p_t=p_t)
    assert np.all(np.isfinite(got))
    check(got, ref, k_t, a["d0"], a["rate"])


def test_edge_states():
    z = np.zeros(4)
    soil = SOILS["lete-sand"].array()
    base = dict(s=z, tan_a=z, omega=z, r_w=np.full(4, 0.46), v_x=z, v_y=z, rate=z, z_rut=z)
    cases = [dict(d0=z),                                           # just touching: nothing
             dict(d0=np.full(4, -0.1)),                             # lifted
             dict(d0=np.full(4, 0.1), rate=np.full(4, -1e3)),       # leaving the ground fast
             dict(d0=np.full(4, 0.1), z_rut=np.full(4, 0.2)),       # above the rut's floor
             dict(d0=np.full(4, 0.1), s=np.full(4, 1.0), omega=np.full(4, 30.0), v_x=np.full(4, 1e-9)),
             dict(d0=np.full(4, 0.1), s=np.full(4, -1.0), omega=np.full(4, -30.0), v_x=np.full(4, -1.0))]
    for c in cases:
        got, ref = both(base | c, soil)
        assert np.all(np.isfinite(got)), c
        check(got, ref, KT, (base | c)["d0"], (base | c)["rate"])
    got, _ = both(base | cases[1], soil)
    assert np.all(got[2:8] == 0.0)              # a lifted wheel: no force, no sinkage below the surface


def test_closed_forms_and_the_root():
    # the rigid wheel's sinkage and its inverse; the series root carries the tire's force
    n, kc, kphi = 0.79, 102e3, 5301e3
    k = kc / B + kphi
    for w in (500.0, 6000.0, 20000.0):
        z = S.rigid_sinkage(w, n, k, B, 2 * R)
        assert S.rigid_load(z, n, k, B, 2 * R) == pytest.approx(w, rel=1e-13)
        # Wong's form with (k_c + b·k_φ)
        assert z == pytest.approx((3 * w / ((3 - n) * (kc + B * kphi) * math.sqrt(2 * R))) ** (2 / (2 * n + 1)), rel=1e-13)
    # a stiff tire pressed 0.1 m into the original surface: soil and tire carry the same load
    w, z = S.contact(0.1, 0.0, 1e6, 0.0, 0.0, 1.0, n, k, B, 2 * R, 1e9)
    assert w == pytest.approx(1e6 * (0.1 - z), rel=1e-13)
    assert z == pytest.approx(S.rigid_sinkage(w, n, k, B, 2 * R), rel=1e-12)
    # a soft tire (p_t below the rigid wheel's ground pressure) sinks to z_e = (p_t/k)^(1/n)
    w, z = S.contact(0.1, 0.0, 1e6, 0.0, 0.0, 1.0, n, k, B, 2 * R, 60e3)
    assert z == pytest.approx((60e3 / k) ** (1 / n), rel=1e-13) and w == pytest.approx(1e6 * (0.1 - z))
    # Janosi–Hanamoto: the shape at large and small arguments
    assert S.jh_shape(50.0)[0] == pytest.approx(1 - 1 / 50.0, rel=1e-12)
    assert S.jh_shape(1e-7)[0] == pytest.approx(0.5e-7, rel=1e-6)
    # slip sinkage: 1 at rest, rising with slip, 4 at full slip
    assert S.slip_sinkage_factor(0.0) == 1.0 and S.slip_sinkage_factor(-1.0) == 4.0


def test_the_rut_ring_keeps_what_the_front_left_where_it_left_it():
    rut = np.zeros(2 * S.NRUT * S.RUT_FIELDS)
    dx = 0.1
    S.rut_write(rut, 0, 12.34, 0.9, 0.05, dx)
    S.rut_write(rut, 0, 12.44, 0.9, 0.05, dx)
    assert S.rut_read(rut, 0, 12.39, 0.9, dx, 0.16) == 0.05          # between the two cells' centres
    # linear between the cells' centres: the rut ends over a cell (no step of its depth)
    assert S.rut_read(rut, 0, 12.50, 0.9, dx, 0.16) == pytest.approx(0.025, rel=1e-9)
    assert S.rut_read(rut, 0, 12.56, 0.9, dx, 0.16) == 0.0
    assert S.rut_read(rut, 1, 12.36, -0.9, dx, 0.16) == 0.0           # the other track
    assert S.rut_read(rut, 0, 12.34 + S.NRUT * dx, 0.9, dx, 0.16) == 0.0   # a lap of the ring on
    assert S.rut_read(rut, 0, 12.34, 0.5, dx, 0.16) == 0.0            # beside the rut
