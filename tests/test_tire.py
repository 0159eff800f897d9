"""The tire law against closed forms (docs/reference/model.md, tire forces, Eq. 15)."""
import numpy as np
import pytest

from hemob_mj.physics.tire import TireParams, normal_force, slip_definition, slip_from_force, tire_step, traction

P = TireParams(sigma=0.3, v_eps=0.01, k_alpha=10.0, zeta=0.7, spin_inertia=4.0, corner_mass=600.0)
R = np.full(4, 0.46)


def settle(omega, v_x, v_y=0.0, mu=0.55, k=7.5, r_z=5900.0, n=4000, dt=1e-3):
    s = np.zeros(4)
    a = np.zeros(4)
    z = np.full(4, 1.0)
    for _ in range(n):
        s, a, fx, fy, rx = tire_step(s, a, np.asarray(omega) * z, R, v_x * z, v_y * z, r_z * z,
                                     mu * z, k * z, 0.1 * z, P, dt)
    return s, a, fx, fy, rx


def test_eq15_odd_and_saturating():
    s = np.linspace(-1, 1, 201)
    f = traction(s, 0.6, 5000.0, 8.0)
    assert np.allclose(f, -traction(-s, 0.6, 5000.0, 8.0))
    assert np.all(np.abs(f) < 0.6 * 5000.0)
    assert np.all(np.diff(f) > 0)                       # monotone
    # slope at s = 0 is μ·R_z·k (the K_ai of Eq. 9)
    assert traction(1e-7, 0.6, 5000.0, 8.0) / 1e-7 == pytest.approx(0.6 * 5000 * 8, rel=1e-5)


def test_slip_from_force_inverts_eq15():
    s = np.array([-0.5, -0.05, 0.0, 0.01, 0.2, 0.9])
    f = traction(s, 0.55, 5900.0, 7.5)
    assert np.allclose(slip_from_force(f, 0.55, 5900.0, 7.5), s, atol=1e-12)


@pytest.mark.parametrize("v_x,slip", [(1.0, 0.05), (3.0, 0.12), (8.0, 0.02), (8.0, -0.04),
                                      (2.0, -0.3)])
def test_relaxed_slip_steady_state_is_the_definition(v_x, slip):
    # driving: V_t = V_x/(1 − s); braking: V_t = V_x·(1 + s)
    v_t = v_x / (1 - slip) if slip >= 0 else v_x * (1 + slip)
    s, _, fx, _, _ = settle(v_t / R[0], v_x)
    exact = slip_definition(np.full(4, v_t), np.full(4, v_x))
    assert exact[0] == pytest.approx(slip, rel=1e-12)
    assert np.all(np.abs(s - exact) < 1e-3)             # the model's bound: |error| < 1e-3 above 1 m/s
    # in steady state the carcass damping vanishes: F_x is Eq. 15 of the state
    assert np.allclose(fx, traction(s, 0.55, 5900.0, 7.5), rtol=1e-6)


def test_free_rolling_wheel_has_no_force():
    s, _a, fx, _fy, rx = settle(8.0 / R[0], 8.0)
    assert np.all(np.abs(s) < 1e-9) and np.all(np.abs(fx) < 1e-6)
    assert np.allclose(rx, -0.1 * 5900.0 * 8.0 / np.hypot(8.0, 0.1))


def test_combined_slip_keeps_fx_and_scales_fy():
    # strong driving slip and slip angle: |F| would exceed μ·R_z, F_y alone is reduced
    s, _a, fx, fy, _ = settle(8.0 / (1 - 0.4) / R[0], 8.0, v_y=2.0)
    fmax = 0.55 * 5900.0
    assert np.allclose(fx, traction(s, 0.55, 5900.0, 7.5), rtol=1e-6)
    assert np.all(np.hypot(fx, fy) <= fmax * (1 + 1e-9))
    assert np.all(fy < 0)                               # opposes the lateral sliding


def test_standstill_is_finite_and_quiet():
    s, a, fx, fy, rx = settle(0.0, 0.0)
    assert np.all(np.isfinite([s, a, fx, fy, rx])) and np.all(fx == 0) and np.all(rx == 0)


def test_normal_force_never_pulls():
    d = np.array([-0.01, 0.0, 0.01, 0.01])
    rate = np.array([0.0, 1.0, 0.0, -10.0])
    rz = normal_force(d, rate, 4.1e5, 3e3)
    assert rz[0] == 0 and rz[1] == 0 and rz[2] == pytest.approx(4100.0) and rz[3] == 0.0


def test_the_compiled_closed_forms_match_the_numpy_oracle():
    """traction and normal_force (compiled, a wheel at a time) against the numpy formulas
    they replaced, on random and edge values, broadcast as numpy broadcasts."""
    import oracle
    rng = np.random.default_rng(3)
    s = np.concatenate([rng.uniform(-1, 1, 500), [0.0, -0.0, 1e-300, -1e-300, 1.0, -1.0]])
    mu, rz, k = rng.uniform(0.05, 1.2, s.size), rng.uniform(0, 3e4, s.size), rng.uniform(1, 40, s.size)
    got, ref = traction(s, mu, rz, k), oracle.traction(s, mu, rz, k)
    assert np.all(np.abs(got - ref) <= 1e-12 * mu * rz)
    assert traction(s[:, None], 0.6, 5000.0, np.array([7.5, 8.0])).shape == (s.size, 2)
    d = np.concatenate([rng.uniform(-0.05, 0.05, 500), [0.0, -0.0, 1e-12]])
    rate = rng.uniform(-3, 3, d.size)
    got, ref = normal_force(d, rate, 4.1e5, 3e3), oracle.normal_force(d, rate, 4.1e5, 3e3)
    assert np.all(np.abs(got - ref) <= 1e-12 * 4.1e5 * 0.05)
