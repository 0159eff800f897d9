"""The cone-index soil law (docs/cone-index.md; Brixius, ASAE paper 87-1622, 1987) in the engine
plugin: the C law against the numpy oracle (tests/cone_oracle.py) through ctypes, its limit
Eq. 15 as Bn grows, steady runs on level and graded uniform soil against Brixius's closed forms
(net traction at the logged slip and load, motion resistance at zero drive), the power balance,
and the keys' bad input."""
from __future__ import annotations

import ctypes
import math

import cone_oracle as bx
import numpy as np
import pytest
from conftest import flat, window

from hemob_mj import plugin
from hemob_mj.apps.cli import main
from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics import tire
from hemob_mj.physics.terrain import Terrain, scenario_from_dict

D = ctypes.c_double
V = load_vehicle()
W_ = V.wheel
B, R, H, KT = W_.tire_width, W_.tire_radius, W_.tire_radius - W_.rim_radius, W_.tire_stiffness
V_REG = 0.1          # m/s, the rolling resistance's regularization speed (tire.c)


class Cone(ctypes.Structure):
    _fields_ = [(n, D) for n in ("s", "tan_a", "f_x", "f_y", "r_x", "t_hyst", "bn", "mu", "k", "f_r")]


@pytest.fixture(scope="module")
def lib():
    L = plugin.library()
    L.hm_mobility_number.restype = D
    L.hm_mobility_number.argtypes = [D] * 6
    L.hm_cone_step.argtypes = [D] * 19 + [ctypes.POINTER(Cone)]
    return L


def test_the_mobility_number_is_brixius(lib):
    rng = np.random.default_rng(7)
    for _ in range(2000):
        ci, b, r, w = rng.uniform(5e4, 5e6), rng.uniform(0.1, 0.8), rng.uniform(0.2, 1.0), rng.uniform(100, 5e4)
        h, delta = rng.uniform(0.05, 0.4), rng.uniform(-0.05, 0.5)
        got = lib.hm_mobility_number(ci, b, 2 * r, w, delta, h)
        assert got == pytest.approx(float(bx.bn(ci, b, 2 * r, w, delta, h)), rel=1e-13)
    # the default vehicle at its static load on 500 kPa: (CI·b·d/W)·(1 + 5δ/h)/(1 + 3b/d)
    w = V.static_wheel_load
    assert lib.hm_mobility_number(5e5, B, 2 * R, w, w / KT, H) == pytest.approx(
        5e5 * B * 2 * R / w * (1 + 5 * w / KT / H) / (1 + 3 * B / (2 * R)), rel=1e-14)


def test_the_cone_step_is_eq15s_slip_with_brixius_peak_and_resistances(lib):
    """hm_cone_step on random states: the relaxed slips, F_x and F_y of Eq. 15's step (its C
    port is held to tire.py by test_plugin_laws) with μ = 0.88·(1 − e^(−0.1·Bn)) and k = 7.5; the
    soil's resistance W·(1/Bn + 0.5·|s'|/√Bn) at the centre against travel; 0.04·W·r_w against the spin."""
    rng = np.random.default_rng(8)
    out = Cone()
    for _ in range(3000):
        s, ta = rng.uniform(-1.2, 1.2, 2)
        omega, v_x, v_y = rng.uniform(-40, 40), rng.uniform(-15, 15), rng.uniform(-3, 3)
        r_z, delta = rng.uniform(0, 2e4), rng.uniform(-0.02, 0.3)
        ci, h, r_w = rng.uniform(1e5, 3e6), 0.17, 0.45
        args = (s, ta, omega, r_w, v_x, v_y, r_z, delta, ci, B, 2 * R, h, 0.3, 0.5, 8.0, 0.7, 2.5, 550.0, 0.002)
        lib.hm_cone_step(*args, ctypes.byref(out))
        if r_z == 0:
            continue
        bn = float(bx.bn(ci, B, 2 * R, r_z, delta, h))
        mu = 0.88 * (1 - math.exp(-0.1 * bn))
        ref = tire.wheel_step(s, ta, omega, r_w, v_x, v_y, r_z, mu, 7.5, 0.0, 0.3, 0.5, 8.0, 0.7, 2.5, 550.0, 0.002)
        np.testing.assert_allclose([out.s, out.tan_a, out.f_x, out.f_y], ref[:4], rtol=1e-12, atol=1e-9)
        mr_soil = r_z * (1 / bn + 0.5 * abs(ref[0]) / math.sqrt(bn))
        assert out.r_x == pytest.approx(-mr_soil * v_x / math.hypot(v_x, V_REG), rel=1e-12, abs=1e-9)
        v_t = omega * r_w
        assert out.t_hyst == pytest.approx(-0.04 * r_z * r_w * v_t / math.hypot(v_t, V_REG), rel=1e-12, abs=1e-9)
        assert (out.bn, out.mu, out.k) == (pytest.approx(bn, rel=1e-13), pytest.approx(mu, rel=1e-13), 7.5)
        assert out.f_r == pytest.approx(mr_soil / r_z + 0.04, rel=1e-12)
    lib.hm_cone_step(0.1, 0.0, 10.0, 0.45, 4.0, 0.0, 0.0, 0.0, 5e5, B, 2 * R, 0.17, 0.3, 0.5, 8.0, 0.7, 2.5, 550.0,
                     0.002, ctypes.byref(out))
    assert (out.f_x, out.r_x, out.t_hyst, out.bn) == (0.0, 0.0, 0.0, 0.0)        # off the ground: no force


def test_braking_and_reverse_mirror_driving(lib):
    """The law is odd: a mirrored state (s, ω, V_x → −s, −ω, −V_x) mirrors F_x, the soil's
    resistance (against travel) and the hysteresis torque (against the spin); braking forward
    (s < 0, V_x > 0) keeps the resistance against travel and the torque against the spin."""
    a, b = Cone(), Cone()
    for s, omega, v_x in ((0.2, 11.0, 4.0), (0.05, 2.0, 0.9), (-0.3, 6.0, 4.0)):
        args = lambda q, w, v: (q, 0.0, w, 0.46, v, 0.0, 5500.0, 0.013, 5e5, B, 2 * R, H, 0.3, 0.5, 8.0, 0.7,
                                2.5, 550.0, 0.002)
        lib.hm_cone_step(*args(s, omega, v_x), ctypes.byref(a))
        lib.hm_cone_step(*args(-s, -omega, -v_x), ctypes.byref(b))
        assert (b.s, b.f_x, b.r_x, b.t_hyst) == (-a.s, -a.f_x, -a.r_x, -a.t_hyst) and b.bn == a.bn
        assert a.r_x < 0 < v_x and a.t_hyst < 0 < omega and math.copysign(1, a.f_x) == math.copysign(1, a.s)


def test_as_bn_grows_brixius_tends_to_eq15_with_088_75_and_004():
    """NT/W → 0.88·(1 − e^(−7.5·s)) (Eq. 15 with μ_px 0.88, k 7.5) and MR/W → 0.04 (f_r): the
    gaps are e^(−0.1·Bn)·0.88 and 1/Bn + 0.5·s/√Bn, which vanish."""
    s = np.linspace(0.0, 1.0, 101)
    eq15 = 0.88 * (1 - np.exp(-7.5 * s))
    gaps = []
    for bn in (10.0, 100.0, 1e4, 1e6):
        gap = np.abs(bx.nt(bn, s) - eq15).max()
        assert gap <= 0.88 * math.exp(-0.1 * bn) + 1 / bn + 0.5 / math.sqrt(bn) + 1e-15
        assert abs(bx.mr(bn, 0.0) - 0.04) == pytest.approx(1 / bn, rel=1e-9)
        gaps.append(gap)
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 1e-3


# ---------------------------------------------------------------- runs (the engine plugin)
def cone_run(driveline, ci=500.0, grade=0.0, duration=8.0, speed=4.0, soil=None, vehicle=None, **kw):
    from dataclasses import replace
    from hemob_mj.controllers.fixed import FixedRatio
    sc = scenario_from_dict(flat("soil", grade=grade, soil=soil or {"law": "cone-index", "ci": ci}, **kw))
    v = V if vehicle is None else vehicle(V)
    T = Terrain(sc, track=v.geometry.track)
    ctrl = FixedRatio(1.0) if driveline != "conventional" else None
    sim = make_simulation("auto", v, T, driveline, Protocol("speed", speed), ctrl)
    res = run(v, T, driveline, Protocol("speed", speed), duration, sim=sim)
    assert res.diverged is None and sim.engine == "plugin"
    return sim, res


def outputs(sim):
    """The plugin's outputs of the last step, by name."""
    adr = int(sim.plugin_model.sensor("hemob").adr[0])
    sd = sim.data.sensordata
    return {k: sd[adr + o:adr + o + n].copy() for k, (o, n) in plugin.layout("outputs").items()}


def steady(sim, res, t0=6.0):
    h = res.history
    w = window(h, t0)
    r_w = np.asarray(sim.v.rolling_radius)
    rz = h["w_r_z"][w].mean(0)
    omega, vx = h["w_omega"][w].mean(0), h["w_v_x"][w].mean(0)
    return h, w, rz, 1 - vx / (omega * r_w)


@pytest.mark.parametrize("ci", [300.0, 500.0, 1500.0])
def test_each_driven_wheels_net_traction_is_brixius_at_its_slip_and_load(ci):
    # 5 % up: each wheel pulls its share of the climb; steady at 4 m/s
    sim, res = cone_run("conventional", ci=ci, grade=0.05)
    h, w, rz, slip = steady(sim, res)
    assert np.all(np.abs(h["w_r_z"][w] / rz - 1) < 0.005)              # a steady load
    o = outputs(sim)
    net = o["f_x"] + o["r_x"]                                          # the wheel's pull on the vehicle
    bn = bx.bn(ci * 1e3, B, 2 * R, o["r_z"], o["r_z"] / KT, H)         # δ of the radial spring at rest
    ref = o["r_z"] * bx.nt(bn, slip)
    err = np.abs(net / ref - 1)
    print(f"CI {ci}: Bn {bn}, slip {slip}, net {net} vs Brixius NT {ref}: errors {err}")
    assert np.all(slip > 0.01) and np.all(net > 100.0)                 # really pulling
    assert np.all(err < 0.03)
    # the axle's torque over r_w is GT (the hysteresis 0.04·W booked on the spin)
    gt = o["r_z"] * bx.gt(bn, slip)
    assert np.allclose(h["w_torque"][w].mean(0) / np.asarray(sim.v.rolling_radius), gt, rtol=0.03)
    # the indices' μ_px, k and f_r: μ_B, 7.5 and MR/W
    assert np.allclose(o["mu"], 0.88 * (1 - np.exp(-0.1 * o["bn"])), rtol=1e-12) and np.all(o["k"] == 7.5)
    assert np.allclose(o["bn"], bn, rtol=0.01)
    assert np.allclose(o["f_r"], bx.mr(o["bn"], np.abs(h["w_slip"][-1])), rtol=1e-9)
    # the summary's Bn: each wheel's mean over the run (its start's settling included)
    assert all(b is not None and 0.95 * x < b < 1.05 * x for b, x in zip(res.summary["bn"], bn))


def test_a_rolling_undriven_wheel_meets_brixius_motion_resistance():
    # the HE-PTU with no ring brake drives the rear axle only: the front wheels roll free
    sim, res = cone_run("non-optimized", ci=500.0, vehicle=lambda v: _no_brake(v))
    h, w, rz, slip = steady(sim, res)
    o = outputs(sim)
    assert np.all(np.abs(h["w_torque"][w][:, :2]) < 1.0)              # no drive on the front axle
    bn = bx.bn(5e5, B, 2 * R, o["r_z"][:2], o["r_z"][:2] / KT, H)
    ref = -o["r_z"][:2] * bx.mr(bn, np.abs(slip[:2]))
    net = (o["f_x"] + o["r_x"])[:2]
    print(f"towed: slip {slip[:2]}, net {net} vs −MR {ref}")
    # the wheel brakes slightly: its traction holds the tire's hysteresis torque, F_x·r_w = −0.04·W·r_w
    assert np.all((-0.02 < slip[:2]) & (slip[:2] < 0.0))
    assert np.allclose(o["f_x"][:2], -0.04 * o["r_z"][:2], rtol=0.01)
    assert np.all(np.abs(net / ref - 1) < 0.01)


def _no_brake(v):
    from dataclasses import replace
    return replace(v, driveline=replace(v.driveline, brake_model="eddy", brake_capacity=0.0))   # the ring free


def test_large_cone_index_runs_as_eq15_with_088_75_and_004():
    """On CI 10⁵ kPa (Bn ≈ 3·10³) the traction is Eq. 15's with μ_px 0.88, k 7.5 at each wheel's
    slip, and the wheels' torques are those of an Eq. 15 run with f_r 0.04 (within 1/Bn)."""
    sim, res = cone_run("conventional", ci=1e5, grade=0.05)
    h, w, rz, slip = steady(sim, res)
    o = outputs(sim)
    assert np.all(o["bn"] > 2000)
    assert np.allclose(o["f_x"], o["r_z"] * 0.88 * (1 - np.exp(-7.5 * slip)), rtol=0.01)
    eq15 = {"name": "flat-eq15", "segment": [{"x0": 0.0, "x1": 200.0, "mu_px": 0.88, "k": 7.5, "f_r": 0.04}]}
    sim2, res2 = cone_run("conventional", soil={"law": "eq15"}, grade=0.05, **eq15)
    h2, w2, _, _ = steady(sim2, res2)
    tq, tq2 = h["w_torque"][w].mean(0), h2["w_torque"][w2].mean(0)
    print(f"torques: cone-index {tq} vs Eq. 15 {tq2}")
    assert np.allclose(tq, tq2, rtol=0.01)
    assert "bn" not in res2.summary


def test_the_power_balance_closes_with_the_soils_and_the_tires_dissipation():
    # steady on level soil: the wheels' drive power = the soil's motion resistance
    # ((f_r − 0.04)·R_z·|V_x|) + the tire's hysteresis (0.04·R_z·r_w·|ω|) + slip + the air's drag
    sim, res = cone_run("conventional", ci=400.0)
    h = res.history
    w = window(h, 6.0)
    r_w = np.asarray(sim.v.rolling_radius)
    om, vx, rz = h["w_omega"][w], h["w_v_x"][w], h["w_r_z"][w]
    p_wheels = (h["w_torque"][w] * om).sum(1).mean()
    p_soil = ((h["w_f_r"][w] - 0.04) * rz * np.abs(vx)).sum(1).mean()
    p_hyst = (0.04 * rz * r_w * np.abs(om)).sum(1).mean()
    p_slip = (h["w_f_x"][w] * (om * r_w - vx)).sum(1).mean()
    p_drag = (0.5 * sim.v.aero.rho * sim.v.aero.cda * h["v_x"][w] ** 3).mean()
    print(f"power: wheels {p_wheels:.1f} W = soil {p_soil:.1f} + tire {p_hyst:.1f} + slip {p_slip:.1f} "
          f"+ drag {p_drag:.1f}")
    assert p_soil > 0.3 * p_wheels
    assert p_soil + p_hyst + p_slip + p_drag == pytest.approx(p_wheels, rel=0.02)


def test_the_same_run_is_the_same_bit_for_bit():
    a, ra = cone_run("conventional", ci=700.0, duration=2.0)
    b, rb = cone_run("conventional", ci=700.0, duration=2.0)
    assert np.array_equal(ra.history["w_f_x"], rb.history["w_f_x"]) and ra.summary["bn"] == rb.summary["bn"]


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("body,key", [
    ('[soil]\nlaw = "cone-index"\nci = -5.0\n', "soil.ci"),
    ('[soil]\nlaw = "cone-index"\nci = 0.0\n', "soil.ci"),
    ('[soil]\nlaw = "cone-index"\nci = inf\n', "soil.ci"),
    ('[soil]\nlaw = "cone-index"\nrci = nan\n', "soil.rci"),
    ('[soil]\nlaw = "cone-index"\nci = 500.0\nrci = 400.0\n', "soil.rci"),
    ('[soil]\nlaw = "cone-index"\n', "soil.ci"),
    ('[soil]\nlaw = "cone-index"\nci = 500.0\nsoil_type = "clay"\n', "soil.soil_type"),
    ('[soil]\nlaw = "cone-index"\nci = 500.0\nsoil_type = "coarse"\n', "soil.soil_type"),
    ('[soil]\nlaw = "cone-index"\nci = 500.0\nn = 0.8\n', "soil.n"),
    ('[soil]\nlaw = "cone-index"\nci = 500.0\npreset = "lete-sand"\n', "soil.preset"),
    ('[soil]\nci = 500.0\n', "soil.ci"),
    ('[soil]\nlaw = "bekker-wong"\npreset = "lete-sand"\nrci = 500.0\n', "soil.rci"),
    ('[[segment]]\nx0 = 10.0\nx1 = 20.0\nci = 300.0\nk_c = 3.0\n', "segment[0].k_c"),
    ('[[segment]]\nx0 = 10.0\nx1 = 20.0\nsoil_type = "fine"\n', "segment[0].ci"),
    ('[[patch]]\nshape = "circle"\nx = 10.0\ny = 0.0\nr = 3.0\nrci = 300.0\nsoil = "lete-sand"\n', "patch[0].soil"),
    ('[[patch]]\nshape = "circle"\nx = 10.0\ny = 0.0\nr = 3.0\nci = -3.0\n', "patch[0].ci"),
])
def test_bad_cone_index_keys_exit_2_naming_the_key(tmp_path, capsys, body, key):
    f = tmp_path / "bad.toml"
    f.write_text('name = "bad-cone"\n' + body)
    rc = main(["simulate", "--quiet", "--out", str(tmp_path / "o"), "--driveline", "conventional",
               "--terrain", str(f), "--duration", "1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and key in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_a_class_sets_a_cone_index_soil_and_refuses_bekker_keys_beside_it():
    from hemob_mj.inputs.classes import class_entry
    from hemob_mj.physics.soil_scenario import place_soil
    from hemob_mj.physics.cone_index import ConeSoil
    row = class_entry({"rci": 350.0}, "terrain.classes.map.3", ("soil",), {})
    soil = place_soil(row, "terrain.classes.map.3.", None, "")
    assert isinstance(soil, ConeSoil) and (soil.ci, soil.soil_type, soil.given) == (350.0, "fine", "rci")
    with pytest.raises(ValueError, match=r"terrain.classes.map.3.mu_px"):
        class_entry({"ci": 350.0, "mu_px": 0.5}, "terrain.classes.map.3", ("soil",), {})
    with pytest.raises(ValueError, match=r"terrain.classes.map.3.phi"):
        place_soil(class_entry({"ci": 350.0, "phi": 30.0}, "terrain.classes.map.3", ("soil",), {}),
                   "terrain.classes.map.3.", None, "")


@pytest.mark.parametrize("h,ok", [(None, True), (0.12, True), (0.0, False), (-0.1, False), (0.47, False)])
def test_the_section_height_defaults_to_tire_less_rim_radius_and_is_checked(tmp_path, h, ok):
    from hemob_mj.inputs.vehicle import VehicleError, load_vehicle as lv
    f = tmp_path / "v.toml"
    f.write_text('base = "hemob-4x4"\n' + ("" if h is None else f"[wheel]\nsection_height = {h}\n"))
    if not ok:
        with pytest.raises(VehicleError, match="wheel.section_height"):
            lv(f)
        return
    assert lv(f).wheel.section_h == pytest.approx(0.17 if h is None else h)


def test_the_summarys_bn_is_each_wheels_load_weighted_mean_over_its_steps_on_the_soil():
    """The summary's Bn, step by step: the sum of each wheel's Bn times its load over the
    steps it is loaded on cone-index soil, over the sum of its load (Bn grows without bound
    as the load falls, so a plain mean is a wheel's nearly unloaded steps over the rough
    course's bumps). Stepped one physics step at a time on the preset's rough soil course
    (its heights; CI 500 kPa), the plugin's running sums against the outputs of every step."""
    sc = scenario_from_dict({"name": "rough-ci", "base": "soil", "seed": 1, "length": 60.0,
                             "soil": {"law": "cone-index", "ci": 500.0}})
    T = Terrain(sc, track=V.geometry.track)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 8.0))
    sim.reset()
    wsum, load, plain, n = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
    for _ in range(3000):
        sim.run_steps(1)
        o = outputs(sim)
        on = o["bn"] > 0.0
        wsum[on] += (o["bn"] * o["r_z"])[on]
        load[on] += o["r_z"][on]
        plain[on] += o["bn"][on]
        n[on] += 1
    got = np.array(sim.cone_bn(), float)
    assert np.allclose(got, wsum / load, rtol=1e-12), (got, wsum / load)
    # the nearly unloaded steps lift the plain mean above the weighted one on this course
    print("load-weighted", got, "plain mean", plain / n)
    assert np.all(got < plain / n)


def test_hemob_model_writes_a_cone_index_scene_that_mujoco_alone_drives_on_the_law(tmp_path):
    """hemob model on a cone-index course (it builds the scene from a Simulation that never steps):
    the scene, loaded and stepped by MuJoCo alone, drives, and its wheels run the law (the plugin's
    Bn output near the static wheel's: CI 500 kPa, Bn 18.0 from the docs' table)."""
    import mujoco
    f = tmp_path / "c.toml"
    f.write_text('name = "c"\nroughness = false\nvariation = false\nlength = 100.0\n'
                 '[soil]\nlaw = "cone-index"\nci = 500.0\n')
    assert main(["model", "--quiet", "--terrain", str(f), "--drive", "speed", "--out", str(tmp_path / "m")]) == 0
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "m" / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "speed")] = 4.0
    mujoco.mj_step(m, d, 4000)
    adr = int(m.sensor("hemob").adr[0])
    o, n = plugin.layout("outputs")["bn"]
    bn = d.sensordata[adr + o:adr + o + n]
    assert d.qpos[0] > 5.0 and int(d.warning.number.sum()) == 0
    assert np.all((bn > 14.0) & (bn < 23.0)), bn
