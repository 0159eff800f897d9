"""The paper's quasi-static model: closed forms, and agreement with the simulator."""
import numpy as np
import pytest
from conftest import flat, simulate, window

from hemob_mj.physics.quasistatic import Gearing, WheelTerrain, max_total_force, solve, solve_speed
from hemob_mj.physics.tire import traction

W = WheelTerrain.uniform(r_z=5886.0, mu=0.55, k=7.5, f_r=0.12, r_w=0.46)


def test_equal_wheels_closed_form_slip():
    for f in (500.0, 4000.0, 10000.0):
        out = solve(W, "conventional", f)
        s_exact = -np.log(1 - (f / 4) / (0.55 * 5886.0)) / 7.5
        assert np.allclose(out["s"], s_exact, rtol=1e-12)
        # HE-PTU at u = 1 on equal wheels is kinematically matched: the same state
        he = solve(W, "heptu", f, 1.0)
        assert np.allclose(he["s"], s_exact, rtol=1e-9)
        assert he["eta_vmp"][0] == pytest.approx(out["eta_vmp"][0], rel=1e-9)


def test_open_driveline_force_limit_is_four_times_the_weakest_wheel():
    w = WheelTerrain(np.array([5000.0, 6000, 5500, 6500]), np.array([0.6, 0.3, 0.5, 0.7]),
                     np.full(4, 10.0), np.full(4, 0.05), np.full(4, 0.46))
    fmax = max_total_force(w, "conventional")
    assert fmax == pytest.approx(4 * np.min(w.mu * w.r_z), rel=1e-12)
    assert solve(w, "conventional", 0.999 * fmax)["feasible"][0]
    assert not solve(w, "conventional", 1.001 * fmax)["feasible"][0]
    # the saturating wheel limits its partner: both carry the same force
    out = solve(w, "conventional", 0.99 * fmax)
    assert out["F"][0, 0] == pytest.approx(out["F"][0, 1])


def test_heptu_batch_kinematics_and_torque_balance():
    u = np.linspace(0.95, 1.12, 18)
    out = solve(W, "heptu", 4000.0, u)
    g = out["omega_per_vx"]
    # ω_front/ω_rear = 1/u, Σ F = demand, Eq. 15 per wheel
    assert np.allclose(g[:, :2].mean(1) * u, g[:, 2:].mean(1), rtol=1e-9)
    assert np.allclose(out["F"].sum(1), 4000.0, rtol=1e-9)
    assert np.allclose(out["F"], traction(out["s"], 0.55, 5886.0, 7.5), rtol=1e-8)
    # lower u: front over-driven, more front force, higher η_vmp under a fixed ω_0
    assert np.all(np.diff(out["F"][:, 0]) < 0) and np.all(np.diff(out["eta_vmp"]) < 0)
    # slip loss alone is least at equal slips, u = 1 (Wong); the brake loss vanishes at u_lock
    i = np.argmin(out["p_slip_per_vx"])
    assert u[i] == pytest.approx(1.0, abs=0.01)
    assert out["p_brake_per_vx"][0] == pytest.approx(0.0, abs=1e-9)


def test_speed_mode_fixed_point_balances_resistance():
    out = solve_speed(W, "conventional", 87.0, drag_coeff=1.08)
    v = out["v_x"][0]
    assert out["f_total"][0] == pytest.approx(W.rolling_resistance + 1.08 * v * v, rel=1e-6)
    assert v == pytest.approx(87.0 / out["omega0_per_vx"][0], rel=1e-12)


@pytest.mark.parametrize("driveline,u", [("conventional", 1.0), ("non-optimized", 0.95),
                                         ("non-optimized", 1.0), ("non-optimized", 1.1)])
def test_theory_matches_the_simulator(driveline, u):
    sim, res = simulate(driveline, flat("soil", grade=0.05), u=u)
    h = res.history
    w = window(h, 7.0)
    m = lambda k: h[k][w].mean(0)
    wt = WheelTerrain(m("w_r_z"), m("w_mu_px"), m("w_k"), m("w_f_r"), sim.v.rolling_radius)
    out = solve(wt, "conventional" if driveline == "conventional" else "heptu",
                m("w_f_x").sum(), u, Gearing.of(sim.v))
    assert np.allclose(out["s"][0], m("w_slip"), rtol=0.03)
    assert np.allclose(out["F"][0], m("w_f_x"), rtol=0.03)
    assert out["eta_vmp"][0] == pytest.approx(m("eta_vmp"), rel=0.03)
