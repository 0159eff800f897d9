"""The optimizing and adaptive HE-PTU controllers (docs/reference/model.md, drivelines and controllers)."""
import numpy as np
import pytest
from conftest import flat
from hemob_mj.controllers.adaptive import AdaptiveHEPTU
from hemob_mj.controllers.optimizing import OptimizingHEPTU

from hemob_mj.physics.quasistatic import WheelTerrain, solve
from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics.terrain import Terrain, scenario_from_dict
from hemob_mj.inputs.vehicle import load_vehicle

V = load_vehicle()


def wheels(mu_front, mu_rear):
    return WheelTerrain(np.full(4, 5886.0), np.array([mu_front] * 2 + [mu_rear] * 2),
                        np.full(4, 7.5), np.full(4, 0.12), np.full(4, 0.46))


def test_choice_never_predicts_worse_than_u_1():
    for protocol in ("speed", "power"):
        c = OptimizingHEPTU(V, protocol)
        for mf, mr, f in ((0.55, 0.55, 3000.0), (0.3, 0.8, 3000.0), (0.8, 0.3, 5000.0)):
            u, out = c.choose(wheels(mf, mr), f)
            i1 = int(np.flatnonzero(c.u == 1.0)[0])
            i = int(np.flatnonzero(c.u == u)[0])
            if protocol == "speed":
                assert out["eta_vmp"][i] >= out["eta_vmp"][i1]
            else:
                assert out["p_loss_per_vx"][i] <= out["p_loss_per_vx"][i1]


def test_slip_optimum_is_equal_slips_and_compensates_unequal_radii():
    """Wong: with Eq. 15 and equal k the slip loss Σ F·s is least at equal slips, whatever the
    μ split (d(F·s)/dF is then the same function of s for every wheel). Unequal rolling
    radii break the kinematic match; the optimum moves to u* = r_front/r_rear (m_H = 0, Eq. 8)."""
    c = OptimizingHEPTU(V, "power", brake_weight=0.0)
    for mf, mr in ((0.55, 0.55), (0.3, 0.8), (0.8, 0.3)):
        u, out = c.choose(wheels(mf, mr), 4000.0)
        assert u == pytest.approx(1.0, abs=0.011)
    for r_f, r_r in ((0.47, 0.45), (0.45, 0.47)):
        w = WheelTerrain(np.full(4, 5886.0), np.full(4, 0.55), np.full(4, 7.5), np.full(4, 0.12),
                         np.array([r_f, r_f, r_r, r_r]))
        u, out = c.choose(w, 4000.0)
        assert u == pytest.approx(r_f / r_r, abs=0.011)
        s = solve(w, "heptu", 4000.0, u, c.gear)["s"][0]     # the slips at the chosen ratio
        assert s[0] == pytest.approx(s[2], rel=0.15)


def run_with(controller_name, scenario, protocol, duration, controller=None, power=0.0, speed=8.0):
    T = Terrain(scenario_from_dict(scenario))
    prot = Protocol(protocol, speed=speed, power=power)
    sim = make_simulation("auto", V, T, controller_name, prot, controller=controller)
    assert sim.engine == "plugin"
    res = run(V, T, controller_name, prot, duration, sim=sim)
    assert res.diverged is None
    return sim, res.history


def test_front_rear_friction_split_in_the_simulator():
    """Both tracks turn slippery (μ = 0.12) for 4 m on a 10 % grade: for ≈ 1 s the front axle
    is on the patch while the rear is still on μ = 0.55. The η_vmp optimizer with a WMI margin
    of 0.3 must then move u up from u_lock (the front takes less force), to the quasi-static
    model's constrained optimum for the logged loads, terrain and demand."""
    sc = flat("soil", grade=0.1, length=200.0,
              segment=[{"track": "both", "x0": 30.0, "x1": 34.0, "mu_px": 0.12}])
    ctrl = OptimizingHEPTU(V, "speed", wmi_margin=0.3)
    _, h = run_with("optimized", sc, "speed", 14.0, controller=ctrl, speed=3.0)
    xf = h["x"] + V.geometry.wheelbase / 2
    xr = h["x"] - V.geometry.wheelbase / 2
    split = np.flatnonzero((xf > 30.5) & (xf < 33.5) & (xr < 29.8))
    before = (xf < 29.5) & (h["t"] > 5.0)
    assert split.size > 40
    assert np.all(h["u_hept_cmd"][before] == pytest.approx(V.driveline.u_lock))
    assert np.mean(h["u_hept_cmd"][split]) > V.driveline.u_lock + 0.01
    theory = OptimizingHEPTU(V, "speed", wmi_margin=0.3)
    m = V.total_mass
    for i in split[5::10]:
        w = WheelTerrain(h["w_r_z"][i], h["w_mu_px"][i], h["w_k"][i], h["w_f_r"][i], V.rolling_radius)
        # the demand the controller sees: Σ F_x less the inertial force actually spent (Eq. 1)
        a = (h["v_x"][i] - h["v_x"][i - 2]) / 0.02
        best, _ = theory.choose(w, h["w_f_x"][i].sum() - m * a)
        assert h["u_hept_cmd"][i + 2] == pytest.approx(best, abs=0.021)
    # the η_vmp-optimizing driveline (unconstrained, the paper's) beats holding u = 1
    _, ho = run_with("optimized", sc, "speed", 14.0, speed=3.0)
    _, hn = run_with("non-optimized", sc, "speed", 14.0, speed=3.0)
    sel = ho["t"] > 5.0
    assert np.mean(ho["eta_vmp"][sel]) >= np.mean(hn["eta_vmp"][sel])


def test_power_protocol_slip_optimum_lands_on_equal_slips():
    # Wong's result, equal tires and (nearly) equal loads on flat uniform ground
    ctrl = OptimizingHEPTU(V, "power", brake_weight=0.0)
    _sim, h = run_with("optimized", flat("soil", grade=0.05, length=400.0), "power", 14.0,
                      controller=ctrl, power=30e3)
    sel = h["t"] > 8.0
    s = h["w_slip"][sel].mean(0)
    assert np.mean(h["p_in"][sel]) == pytest.approx(30e3, rel=0.01)    # constant power held
    assert s[0] == pytest.approx(s[2], rel=0.10)
    assert np.mean(h["u_hept_cmd"][sel]) == pytest.approx(1.0, abs=0.02)


def test_power_protocol_slip_optimum_compensates_unequal_radii_in_the_simulator():
    from hemob_mj.inputs.vehicle import replace
    v = replace(V, wheel={"rolling_radius": (0.47, 0.47, 0.45, 0.45)})
    ctrl = OptimizingHEPTU(v, "power", brake_weight=0.0)
    T = Terrain(scenario_from_dict(flat("soil", grade=0.05, length=400.0)))
    prot = Protocol("power", power=30e3)
    sim = make_simulation("auto", v, T, "optimized", prot, controller=ctrl)
    assert sim.engine == "plugin"
    res = run(v, T, "optimized", prot, 14.0, sim=sim)
    h = res.history
    sel = h["t"] > 8.0
    assert np.mean(h["u_hept"][sel]) == pytest.approx(0.47 / 0.45, abs=0.012)
    s = h["w_slip"][sel].mean(0)
    assert s[0] == pytest.approx(s[2], rel=0.15)


def test_adaptive_estimator_converges_to_the_true_friction():
    # uniform soil on a 15 % grade: slips ≈ 0.07–0.12, in the curved part of Eq. 15
    ctrl = AdaptiveHEPTU(V)
    _sim, h = run_with("adaptive", flat("soil", grade=0.15, length=300.0), "speed", 15.0,
                      controller=ctrl, speed=6.0)
    assert np.all(np.abs(h["w_slip"][-100:]).mean(0) > 0.03)
    assert np.allclose(ctrl.theta[:, 0], 0.55, rtol=0.10)
    assert np.allclose(ctrl.theta[:, 1], 7.5, rtol=0.25)
