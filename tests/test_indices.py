"""Mobility indices (docs/reference/model.md) against their defining identities."""
import numpy as np
import pytest

from hemob_mj import indices as ix


def test_wmi_vmi():
    w = ix.wmi(np.array([1000.0, -1000.0, 0.0, 3000.0]), 0.5, np.array([4000.0, 4000, 4000, 6000]),
               5900.0)
    assert w.tolist() == pytest.approx([0.5, 0.5, 1.0, 0.0])
    assert ix.vmi(w) == pytest.approx(0.5)
    # a wheel below 1 % of its static load has no margin
    assert ix.wmi(0.0, 0.5, 50.0, 5900.0) == 0.0


def test_generalized_radius_identities(rng):
    for _ in range(50):
        K = rng.uniform(1e4, 1e5, 2)
        r = rng.uniform(0.44, 0.48, 2)
        u_h = rng.uniform(0.95, 1.25)
        u = ix.axle_ratios(u_h, 5.0)
        ra0 = ix.rolling_radius_generalized(K, r, u)
        m_h = ix.kinematic_discrepancy(ra0, u, r)
        # Eq. 10 with Eq. 9: Σ K_ai·m_Hi·r_ai/u_i = 0 (no net torque at zero total force)
        assert np.sum(K * m_h * r / u) == pytest.approx(0.0, abs=1e-12 * np.sum(K))
        # Eq. 21 is Eq. 11 at u_HE-PTU = 1
        assert ix.rolling_radius_star(K, r, 5.0) == pytest.approx(
            ix.rolling_radius_generalized(K, r, ix.axle_ratios(1.0, 5.0)), rel=1e-14)
    # equal axles, matched ratios: r_a^0 = r/u_fd and no kinematic discrepancy
    ra0 = ix.rolling_radius_generalized(np.array([2.0, 2.0]), np.array([0.46, 0.46]),
                                        ix.axle_ratios(1.0, 5.0))
    assert ra0 == pytest.approx(0.092)


def test_eta_vmp_and_generalized_slip():
    out = ix.all_indices(np.array([500.0, 500, 600, 600]), np.full(4, 0.55), np.full(4, 5900.0),
                         np.full(4, 7.5), np.full(4, 0.46), 5900.0, 100.0, 8.5, 1.0, 5.0)
    assert out["v_a_star"] == pytest.approx(100 * 0.46 / 5)
    assert out["eta_vmp"] == pytest.approx(8.5 / 9.2)
    # at u = 1 with equal radii V_a = V_a*, so η_vmp = 1 − s_δa (Eq. 2, 3, 23)
    assert out["eta_vmp"] == pytest.approx(1 - out["s_delta_a"])
    # a faster-geared front (u < 1) raises V_a above V_a*
    fast = ix.all_indices(np.zeros(4), np.full(4, 0.55), np.full(4, 5900.0), np.full(4, 7.5),
                          np.full(4, 0.46), 5900.0, 100.0, 8.5, 0.95, 5.0)
    assert fast["v_a"] > fast["v_a_star"]
    assert fast["m_h"][0] > 0 > fast["m_h"][1]


def test_per_step_fast_path_equals_the_vectorized_equations(rng):
    for _ in range(200):
        args = (rng.normal(0, 2000, 4), rng.uniform(0.1, 1.0, 4), rng.uniform(0, 9000, 4),
                rng.uniform(3, 20, 4), rng.uniform(0.44, 0.48, 4), 5900.0, rng.uniform(-5, 120),
                rng.uniform(-2, 12), rng.uniform(0.95, 1.25), 5.0)
        a, b = ix.all_indices(*args), ix.indices_now(*args)
        for key in a:
            assert np.allclose(a[key], b[key], rtol=1e-12, atol=1e-12), key
