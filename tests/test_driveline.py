"""The simulated driveline and the tire forces in the full-body model (docs/reference/model.md).

Steady state is taken after the start ramp, on flat uniform ground; every number
asserted follows from the mechanics (massless gears, open differentials, Eq. 15).
"""
import numpy as np
import pytest
from conftest import flat, simulate, window

from hemob_mj.physics.tire import traction
from hemob_mj.inputs.vehicle import G

GRADE = flat("soil", grade=0.05)
SPLIT_MU = flat("soil", grade=0.05, segment=[{"track": "left", "x0": 0.0, "x1": 200.0, "mu_px": 0.35}])


@pytest.mark.parametrize("scenario", [GRADE, SPLIT_MU], ids=["uniform", "split-mu"])
def test_open_differentials_split_equally(scenario):
    _sim, res = simulate("conventional", scenario)
    h = res.history
    tq = h["w_torque"][window(h, 7.0)]
    assert np.all(tq > 100.0)                                    # really driving
    assert np.allclose(tq[:, 0], tq[:, 1], rtol=0.01)            # front diff
    assert np.allclose(tq[:, 2], tq[:, 3], rtol=0.01)            # rear diff
    # interaxle diff: 50/50 between the props, so front and rear axle torques are equal
    assert np.allclose(tq[:, :2].sum(1), tq[:, 2:].sum(1), rtol=0.01)
    if scenario is SPLIT_MU:   # equal torques on unequal μ: the low-μ wheels slip more
        s = h["w_slip"][window(h, 7.0)].mean(0)
        assert s[0] > 1.5 * s[1] and s[2] > 1.5 * s[3]


def test_planetary_torque_ratio_and_gear_residuals():
    sim, res = simulate("non-optimized", GRADE)
    h = res.history
    w = window(h, 7.0)
    K = sim.v.driveline.K
    g_f = sim.v.driveline.g_f
    assert np.all(np.abs(h["omega_ring"][w]) > 0.5)             # the ring brake is slipping
    # front prop (carrier) torque from the front wheel torques: ω_c = g_f·ω_axle ⇒ T_c = ΣT/g_f
    front_prop = h["w_torque"][w][:, :2].sum(1) / g_f
    assert np.allclose(front_prop, (1 + K) / K * h["t_brake"][w], rtol=0.01)
    # held at the commanded ratio
    assert np.allclose(h["u_hept"][w], 1.0, atol=0.005)
    # gear constraints: velocity residual of each fixed tendon (Σ coef·q̇) < 1e-3 rad/s
    _m, d = sim.model, sim.data
    assert np.all(np.abs(d.ten_velocity) < 1e-3), d.ten_velocity


def test_wheels_without_drive_torque_roll_in_the_driven_mode():
    # ring brake released (no capacity): the front axle receives no torque
    _sim, res = simulate("non-optimized", flat("soil"), vehicle={"driveline": {"brake_capacity": 0.0}})
    h = res.history
    w = window(h, 7.0)
    assert np.all(np.abs(h["w_torque"][w][:, :2]) < 1.0)
    assert np.all(np.abs(h["w_slip"][w][:, :2]) < 0.005)
    assert np.all(h["w_slip"][w][:, 2:] > 0.02)                  # the rear does all the work


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
def test_steady_driving_force_balance_and_eq15(driveline):
    sim, res = simulate(driveline, GRADE)
    h = res.history
    w = window(h, 7.0)
    tq, fx, s = h["w_torque"][w], h["w_f_x"][w], h["w_slip"][w]
    rz, mu, k, fr = h["w_r_z"][w], h["w_mu_px"][w], h["w_k"][w], h["w_f_r"][w]
    r_w = sim.v.rolling_radius
    # spin balance: T_wheel = F_x·r_w^0 (the paper's circumferential force)
    assert np.allclose(tq / r_w, fx, rtol=0.02)
    # Eq. 1: Σ F_x − Σ f_r·R_z = D_a + m·a + W·sin θ
    v = h["v_x"][w]
    a = np.gradient(h["v_x"], h["t"])[w]
    m = sim.v.total_mass
    drag = 0.5 * sim.v.aero.rho * sim.v.aero.cda * v * v
    rhs = drag + m * a + m * G * 0.05 / np.sqrt(1 + 0.05 ** 2)
    lhs = fx.sum(1) - (fr * rz).sum(1)
    assert np.mean(lhs) == pytest.approx(np.mean(rhs), rel=0.03)
    # F_x, s and R_z agree with Eq. 15 (steady: the carcass-damping term is zero)
    assert np.allclose(fx, traction(s, mu, rz, k), rtol=0.01, atol=2.0)
    # R_z from the radial tire model is steady on flat ground (±3 %)
    assert np.all(np.abs(rz / rz.mean(0) - 1) < 0.03)
    # and carries the vehicle's weight
    assert rz.sum(1).mean() == pytest.approx(m * G / np.sqrt(1 + 0.05 ** 2), rel=0.01)


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
def test_power_balance(driveline):
    # input power = wheel drive power + brake power + the driveline's inertial power
    _sim, res = simulate(driveline, GRADE)
    h = res.history
    for t0, t1 in ((0.3, 3.0), (6.0, 10.0)):               # accelerating, then steady
        w = window(h, t0, t1)
        p_in = h["p_in"][w].sum()
        p_out = ((h["w_torque"][w] * h["w_omega"][w]).sum() + h["p_brake"][w].sum()
                 + h["p_shafts"][w].sum())
        assert p_out == pytest.approx(p_in, rel=0.02)
    if driveline == "non-optimized":
        assert h["p_brake"][window(h, 6.0)].mean() > 100.0    # the brake really dissipates


def test_eddy_brake_holds_the_ratio_and_closes_the_energy_balance():
    vehicle = {"driveline": {"brake_model": "eddy"}}
    sim, res = simulate("non-optimized", GRADE, vehicle=vehicle)
    h = res.history
    w = window(h, 7.0)
    d = sim.v.driveline
    assert np.allclose(h["u_hept"][w], 1.0, atol=0.005)
    # torque on the Kloss curve at the field the servo settled on
    from hemob_mj.physics.driveline import kloss
    wr = h["omega_ring"][-1]
    assert h["t_brake"][-1] == pytest.approx(d.brake_capacity * sim.brake.field * kloss(abs(wr) / d.eddy_omega_c), rel=0.01)
    K = d.K
    front_prop = h["w_torque"][w][:, :2].sum(1) / d.g_f
    assert np.allclose(front_prop, (1 + K) / K * h["t_brake"][w], rtol=0.01)
    # energy, integrated every physics step over the whole run (start transient included):
    # E_in = E_wheels + E_brake + ΔKE of the shafts (they start at rest)
    e_out = sim.energy_wheels + sim.energy_brake + sim.shaft_kinetic_energy()
    assert e_out == pytest.approx(sim.energy_in, rel=0.02)
