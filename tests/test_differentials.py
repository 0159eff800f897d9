"""Locked, Torsen and clutch-pack differentials (docs/drivelines.md), simulated shaft by shaft.

Split friction on the flat (left track μ_px 0.1, right 0.8): the HE-PTU with its ring
brake released drives the rear axle alone (the front gets no torque, as in
test_driveline.test_wheels_without_drive_torque_roll_in_the_driven_mode), under the
torque protocol at T_in = 300 N·m, 1500 N·m at the rear wheels: more than the low-μ wheel
can take with any of the differentials (its traction ≈ 0.1·6.1 kN·0.46 m ≈ 280 N·m), so it
slips and each differential's law shows. The numbers asserted follow from the laws:
open T_L = T_R; Torsen T_high = TBR·T_low; clutch |ΔT| = T_pre + c·|T_L + T_R|.
"""
import functools
import json
import subprocess
import sys

import numpy as np
import pytest

from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle, replace
from hemob_mj.physics.terrain import Terrain, scenario_from_dict

T_IN = 300.0          # N·m at the input shaft (the rear prop: ×u_fd at the wheels)
MU_LOW, MU_HIGH = 0.1, 0.8
SPLIT = {"name": "split-flat", "base": "asphalt", "roughness": False, "variation": False, "length": 200.0,
         "segment": [{"track": "left", "x0": 0.0, "x1": 200.0, "mu_px": MU_LOW},
                     {"track": "right", "x0": 0.0, "x1": 200.0, "mu_px": MU_HIGH}]}


@functools.cache
def split_run(rear: str, duration: float = 3.0, extra: str = "{}"):
    """The rear axle alone driven on split friction, ``rear`` its differential."""
    v = replace(load_vehicle(), driveline={"rear_axle": rear, "brake_capacity": 0.0, **json.loads(extra)})
    T = Terrain(scenario_from_dict(SPLIT), track=v.geometry.track)
    prot = Protocol("torque", profile=lambda t: T_IN)
    sim = make_simulation("auto", v, T, "non-optimized", prot)
    assert sim.engine == "plugin"
    res = run(v, T, "non-optimized", prot, duration, sim=sim)
    assert res.diverged is None, res.diverged
    return sim, res


def steady(h, t0=1.5):
    return h["t"] >= t0


def test_open_rear_splits_torque_equally_while_the_low_wheel_spins():
    sim, res = split_run("open")
    h = res.history
    w = steady(h)
    tq = h["w_torque"][w]
    assert np.all(tq[:, 2] > 100.0)
    assert np.allclose(tq[:, 2], tq[:, 3], rtol=0.01)                 # 50/50
    assert np.all(h["w_slip"][w][:, 2] > 0.5)                        # RL (μ 0.1) spins
    assert sim.driveline == "non-optimized"


def test_torsen_rear_holds_the_bias_ratio_while_the_low_wheel_slips():
    sim, res = split_run("torsen")
    h = res.history
    w = steady(h)
    tq, slip = h["w_torque"][w], h["w_slip"][w]
    tbr = sim.v.driveline.torsen_bias
    assert tbr == 3.0
    assert np.all(slip[:, 2] > 0.3) and np.all(slip[:, 3] < 0.1)      # the low wheel slips, the high grips
    ratio = tq[:, 3] / tq[:, 2]
    assert np.allclose(ratio, tbr, rtol=0.05), (ratio.min(), ratio.max())
    assert sim.driveline == "non-optimized+torsen-rear"
    # the log's torque difference is the wheels' (T_RL − T_RR), its speed difference theirs
    assert np.allclose(h["diff_torque_delta"][w][:, 2], tq[:, 2] - tq[:, 3], rtol=1e-9)
    om = h["w_omega"][w]
    assert np.allclose(h["diff_speed_delta"][w][:, 2], om[:, 2] - om[:, 3], rtol=1e-6, atol=1e-6)


def test_torsen_below_its_bias_turns_as_one():
    # a torque the low wheel can carry at a third of the high one's: no slip, ratio below TBR
    # (at equal slips Eq. 15 gives the wheels' traction in the ratio of their μ_px, 8)
    sim, res = split_run("torsen", extra=json.dumps({"torsen_bias": 12.0}))
    h = res.history
    w = steady(h)
    tq = h["w_torque"][w]
    assert np.all(tq[:, 3] / tq[:, 2] < 12.0 * 0.95)
    assert np.all(np.abs(h["diff_speed_delta"][w][:, 2]) < 0.05)      # locked up by friction


def test_clutch_rear_holds_preload_plus_ramp():
    sim, res = split_run("clutch")
    h = res.history
    w = steady(h)
    tq = h["w_torque"][w]
    d = sim.v.driveline
    dt = tq[:, 3] - tq[:, 2]
    law = d.clutch_preload + d.clutch_ramp * (tq[:, 2] + tq[:, 3])
    assert np.all(h["w_slip"][w][:, 2] > 0.3)
    assert np.allclose(dt, law, rtol=0.05), (dt.mean(), law.mean())
    # it dissipates |ΔT·½Δω| (the friction on the relative turn ½(q_RL − q_RR))
    p = h["diff_power_loss"][w][:, 2]
    dw = h["diff_speed_delta"][w][:, 2]
    assert np.allclose(p, 0.5 * np.abs(dt * dw), rtol=0.02)
    assert p.mean() > 1e3


def test_locked_rear_uses_the_high_wheel_and_holds_equal_speeds():
    sim, res = split_run("locked")
    _osim, ores = split_run("open")
    h = res.history
    w = steady(h)
    fx_rear = h["w_f_x"][w][:, 2:].sum(1)
    rz_low = h["w_r_z"][w][:, 2]
    assert np.all(fx_rear > 2 * MU_LOW * rz_low * 1.5)                # beyond what an open axle can give
    assert res.summary["distance"] > 1.5 * ores.summary["distance"]
    om = h["w_omega"][w]
    assert np.all(np.abs(om[:, 2] - om[:, 3]) < 1e-3)
    # the weld's velocity residual (its tendon ½(ω_RL − ω_RR)) in the final state
    import mujoco
    t = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_TENDON, "rear_rel")
    assert abs(sim.data.ten_velocity[t]) < 1e-3


def test_vectoring_rear_drives_the_high_wheel_from_its_clutch():
    sim, res = split_run("vectoring")
    _osim, ores = split_run("open")
    h = res.history
    w = steady(h)
    tq = h["w_torque"][w]
    assert sim.driveline == "non-optimized+vectoring-rear"
    assert np.all(h["w_slip"][w][:, 2] < 0.5)                         # the slip law holds the low wheel
    assert np.mean(tq[:, 3]) > 2.0 * np.mean(tq[:, 2])                 # the high-μ wheel gets the torque
    assert res.summary["distance"] > 1.5 * ores.summary["distance"]
    assert np.allclose(h["diff_torque_delta"][w][:, 2], tq[:, 2] - tq[:, 3], rtol=1e-6, atol=1e-6)


class FixedClutches:
    """A vectoring plug-in: the left clutch at a fixed torque, the right one open."""

    def __init__(self, t_left):
        self.t_left = t_left
        self.calls = 0

    def update(self, m, steer):
        self.calls += 1
        return self.t_left, 0.0


def test_vectoring_plug_in_sets_the_clutch_torque():
    # uniform asphalt, speed protocol: the over-driven shaft (10 %) turns faster than either
    # wheel, so the left clutch slips and puts exactly its torque between the rear wheels
    v = load_vehicle()
    sc = dict(SPLIT, segment=[])
    T = Terrain(scenario_from_dict(sc), track=v.geometry.track)
    p = Protocol("speed", 6.0)
    ctl = FixedClutches(400.0)
    sim = make_simulation("auto", v, T, "vectoring", p, vectoring=ctl)
    assert sim.engine == "plugin"
    res = run(v, T, "vectoring", p, 6.0, sim=sim)
    assert res.diverged is None and sim.driveline == "vectoring"
    assert ctl.calls == pytest.approx(6.0 / v.sim.control_period, abs=2)
    h = res.history
    w = steady(h, 4.0)
    dt = h["diff_torque_delta"][w][:, 2]
    assert np.allclose(dt, 400.0, rtol=0.02), (dt.min(), dt.max())
    tq = h["w_torque"][w]
    assert np.allclose(tq[:, 2] - tq[:, 3], dt, rtol=1e-6)
    assert np.all(h["diff_power_loss"][w][:, 2] > 0.0)


@pytest.mark.parametrize("rear", ["torsen", "clutch", "vectoring"])
def test_energy_balance_with_the_differentials_losses(rear):
    # E_in = E_wheels + E_diff + E_brake + ΔKE of the shafts, integrated every physics step
    sim, _res = split_run(rear)
    assert sim.energy_diff > 0.1 * sim.energy_in                     # the friction really dissipates
    e_out = sim.energy_wheels + sim.energy_diff + sim.energy_brake + sim.shaft_kinetic_energy()
    assert e_out == pytest.approx(sim.energy_in, rel=1e-3)           # the soft gear constraints: ~1e-6


def test_open_layouts_keep_todays_mjcf():
    from hemob_mj.mjcf.model import driveline_xml
    from hemob_mj.physics.driveline import DiffLayout
    v = load_vehicle()
    for topo, center in (("conventional", "open"), ("heptu", "heptu")):
        assert driveline_xml(v, topo, DiffLayout(center)) == driveline_xml(v, topo)
        assert "_rel" not in driveline_xml(v, topo)
    xml = driveline_xml(v, "conventional", DiffLayout("locked", "torsen", "clutch"))
    assert 'name="center_lock"' in xml and 'name="front_rel" frictionloss="0"' in xml
    assert 'name="rear_rel" frictionloss="150"' in xml


@pytest.mark.parametrize("name, types, label", [
    ("conventional", ("open", "open", "open"), "conventional"),
    ("part-time", ("locked", "open", "open"), "part-time"),
    ("locked", ("locked", "locked", "locked"), "locked"),
    ("torsen", ("torsen", "open", "torsen"), "torsen"),
    ("lsd", ("clutch", "open", "clutch"), "lsd"),
    ("vectoring", ("open", "open", "vectoring"), "vectoring"),
    ("optimized", ("heptu", "open", "open"), "optimized")])
def test_builtin_names(name, types, label):
    from hemob_mj.physics.driveline import resolve_layout
    lay, got = resolve_layout(name, load_vehicle().driveline)
    assert lay.types == types and got == label


def test_vehicle_file_defines_and_must_agree():
    from hemob_mj.physics.driveline import DrivelineConflict, resolve_layout
    d = replace(load_vehicle(), driveline={"center": "locked", "rear_axle": "torsen"}).driveline
    lay, label = resolve_layout(None, d)
    assert lay.types == ("locked", "open", "torsen") and label == "locked-center+torsen-rear"
    with pytest.raises(DrivelineConflict, match=r"^driveline\.rear_axle"):
        resolve_layout("part-time", d)
    d2 = replace(load_vehicle(), driveline={"rear_axle": "locked"}).driveline
    assert resolve_layout("optimized", d2)[1] == "optimized+locked-rear"
    with pytest.raises(DrivelineConflict, match=r"^driveline\.center"):
        resolve_layout(None, replace(load_vehicle(), driveline={"center": "heptu"}).driveline)


@pytest.mark.slow
@pytest.mark.parametrize("body, key", [
    ('center = "torsen"\ntorsen_bias = 1.0', "driveline.torsen_bias"),
    ('rear_axle = "clutch"\nclutch_preload = -5.0', "driveline.clutch_preload"),
    ('front_axle = "spool"', "driveline.front_axle"),
    ('front_axle = "heptu"', "driveline.front_axle"),
    ('clutch_ramp = 1.5', "driveline.clutch_ramp"),
    ('front_axle = "vectoring"', "driveline.front_axle"),
    ('vectoring_capacity = -1.0', "driveline.vectoring_capacity"),
    ('rear_axle = "locked"', "driveline.rear_axle")])      # contradicts --driveline conventional
def test_bad_driveline_values_exit_2_naming_the_key(tmp_path, body, key):
    f = tmp_path / "v.toml"
    f.write_text(f'name = "v"\nbase = "hemob-4x4"\n[driveline]\n{body}\n')
    p = subprocess.run([sys.executable, "-m", "hemob_mj", "simulate", "--driveline", "conventional",
                        "--terrain", "asphalt", "--vehicle", str(f), "--check", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert key in p.stderr and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------ the quasi-static twins
def test_quasi_static_capacities_follow_each_law():
    from hemob_mj.physics.quasistatic import diff_capacity
    a, b = 300.0, 2400.0              # the outputs' limits (N·m): a weak and a strong wheel
    assert diff_capacity("open", a, b) == (300.0, 300.0)
    assert diff_capacity("locked", a, b) == (300.0, 2400.0)
    assert diff_capacity("torsen", a, b, bias=3.0) == (300.0, 900.0)
    assert diff_capacity("torsen", b, a, bias=20.0) == (2400.0, 300.0)          # capped by the strong wheel
    t_lo, t_hi = diff_capacity("clutch", a, b, preload=150.0, ramp=0.3)
    assert t_hi - t_lo == pytest.approx(150.0 + 0.3 * (t_lo + t_hi), rel=1e-12)
    assert t_lo == a


def test_all_open_traction_limit_is_the_open_model():
    from hemob_mj.physics.driveline import DiffLayout
    from hemob_mj.physics.quasistatic import WheelTerrain, max_total_force, traction_limit
    w = WheelTerrain(np.array([5000.0, 6000, 5500, 6500]), np.array([0.6, 0.3, 0.5, 0.7]),
                     np.full(4, 10.0), np.full(4, 0.05), np.array([0.46, 0.45, 0.47, 0.46]))
    assert traction_limit(w, DiffLayout()) == pytest.approx(max_total_force(w, "conventional"), rel=1e-12)
    assert traction_limit(w, DiffLayout("heptu")) == pytest.approx(max_total_force(w, "heptu"), rel=1e-12)
    # every lock or limited slip raises it, everything locked gives every wheel its own limit
    base = traction_limit(w, DiffLayout())
    for lay in (DiffLayout("locked"), DiffLayout("torsen", "open", "torsen"), DiffLayout("clutch", "clutch", "clutch")):
        assert traction_limit(w, lay) > base
    assert traction_limit(w, DiffLayout("locked", "locked", "locked")) == pytest.approx(
        float(np.sum(w.mu * w.r_z)), rel=1e-12)


def test_quasi_static_grade_limits_are_physics_md_8s():
    from hemob_mj.physics.driveline import DiffLayout
    from hemob_mj.physics.quasistatic import grade_limit
    v = load_vehicle()
    h, L = v.chassis.cg_height, v.geometry.wheelbase
    mu, fr = 0.5, 0.015
    assert grade_limit(v, DiffLayout(), mu, fr) == pytest.approx((mu - fr) / (1 + 2 * mu * h / L), rel=1e-9)
    for lay in (DiffLayout("locked"), DiffLayout("heptu"), DiffLayout("locked", "locked", "locked")):
        assert grade_limit(v, lay, mu, fr) == pytest.approx(mu - fr, rel=1e-9)


@functools.cache
def grade_run(driveline: str, grade: float):
    v = load_vehicle()
    sc = {"name": "grade", "base": "asphalt", "roughness": False, "variation": False, "length": 120.0,
          "grade": grade, "segment": [{"track": "both", "x0": 0.0, "x1": 120.0, "mu_px": 0.5}]}
    T = Terrain(scenario_from_dict(sc), track=v.geometry.track)
    p = Protocol("speed", 3.0)
    sim = make_simulation("auto", v, T, driveline, p)
    assert sim.engine == "plugin"
    res = run(v, T, driveline, p, 8.0, sim=sim)
    assert res.diverged is None
    h = res.history
    last = h["t"] >= h["t"][-1] - 3.0
    return h["x"][last][-1] - h["x"][last][0]          # m advanced over the last 3 s


@pytest.mark.parametrize("driveline, where, climbs", [
    ("conventional", 0.93, True),     # just below the all-open limit
    ("conventional", "between", False),
    ("part-time", "between", True),   # a locked center: the whole weight, μ − f_r
    ("part-time", 1.07, False)])      # just above μ − f_r
def test_full_body_climbs_where_the_quasi_static_limit_says(driveline, where, climbs):
    from hemob_mj.physics.driveline import DiffLayout, builtin_layout
    from hemob_mj.physics.quasistatic import grade_limit
    v = load_vehicle()
    mu, fr = 0.5, 0.015                                # the scenario's μ_px and asphalt's f_r
    g_open, g_locked = grade_limit(v, DiffLayout(), mu, fr), grade_limit(v, DiffLayout("locked"), mu, fr)
    assert g_open < g_locked
    lim = grade_limit(v, DiffLayout(*builtin_layout(driveline)), mu, fr)
    grade = 0.5 * (g_open + g_locked) if where == "between" else where * lim
    dx = grade_run(driveline, round(grade, 4))
    assert (dx > 1.5) == climbs, (driveline, grade, dx)


def test_the_plugins_vectoring_law_is_the_python_one():
    # SlipYawVectoring runs in the plugin (its runs_in_kernel: the C law at the control
    # instants); the same law undeclared is a user's controller, whose Python update the plugin
    # calls at each control instant: the same clutch torques, the same run
    from hemob_mj.controllers.vectoring import SlipYawVectoring

    class PythonSlipYaw(SlipYawVectoring):
        runs_in_kernel = None
        calls = 0

        def update(self, m, steer):
            self.calls += 1
            return super().update(m, steer)

    v = load_vehicle()
    T = Terrain(scenario_from_dict(SPLIT), track=v.geometry.track)
    p = Protocol("speed", 6.0)
    out = []
    py = PythonSlipYaw(v)
    for tv in (None, py):
        sim = make_simulation("auto", v, T, "vectoring", p, vectoring=tv)
        assert sim.engine == "plugin" and sim.instants_compiled == (tv is None)
        res = run(v, T, "vectoring", p, 4.0, sim=sim)
        out.append(res.history)
    a, b = out
    assert py.calls == pytest.approx(4.0 / v.sim.control_period, abs=2)   # the Python law ran
    assert np.abs(a["diff_torque_delta"][:, 2]).max() > 10.0           # the law is at work
    for key in ("w_torque", "w_omega", "x", "diff_power_loss"):
        assert np.array_equal(a[key], b[key]), key                      # bit for bit


@pytest.mark.parametrize("driveline", ["part-time", "torsen"])
def test_center_differential_readback_is_the_props_torques(driveline):
    # steady on a 10 % grade (the rear carries more): the center's ΔT is the front prop's
    # torque less the rear's, each its axle's wheel torques over u_fd (light props, steady)
    v = load_vehicle()
    sc = {"name": "grade", "base": "asphalt", "roughness": False, "variation": False, "length": 200.0,
          "grade": 0.10}
    T = Terrain(scenario_from_dict(sc), track=v.geometry.track)
    p = Protocol("speed", 6.0)
    sim = make_simulation("auto", v, T, driveline, p)
    assert sim.engine == "plugin"
    res = run(v, T, driveline, p, 8.0, sim=sim)
    h = res.history
    w = steady(h, 6.0)
    tq = h["w_torque"][w]
    props = (tq[:, :2].sum(1) - tq[:, 2:].sum(1)) / v.driveline.u_fd
    dt = h["diff_torque_delta"][w][:, 0]
    assert np.all(dt < -5.0)                                        # the loaded rear takes more
    assert np.allclose(dt, props, rtol=0.02), (dt.mean(), props.mean())
    if driveline == "part-time":
        assert np.all(np.abs(h["diff_speed_delta"][w][:, 0]) < 1e-3)
    else:   # Torsen below its bias on uniform ground: locked up, ratio within TBR
        ratio = tq[:, 2:].sum(1) / tq[:, :2].sum(1)
        assert np.all(ratio < 3.0)


def test_a_vehicle_files_built_in_combination_is_labelled_by_its_name():
    """A file giving a Torsen center and rear (the built-in `torsen`'s differentials) labels
    its runs `torsen`, as --driveline torsen does; a combination no built-in has keeps its
    parts' names."""
    from types import SimpleNamespace

    from hemob_mj.physics.driveline import resolve_layout
    d = lambda **kw: SimpleNamespace(**{"center": None, "front_axle": None, "rear_axle": None, "torsen_bias": 3.0,
                                         "clutch_preload": 0.0, "clutch_ramp": 0.0, "vectoring_overdrive": 0.1,
                                         "vectoring_capacity": 1000.0, **kw})
    assert resolve_layout(None, d(center="torsen", rear_axle="torsen"))[1] == "torsen"
    assert resolve_layout(None, d(center="locked", front_axle="locked", rear_axle="locked"))[1] == "locked"
    assert resolve_layout(None, d(center="locked", rear_axle="torsen"))[1] == "locked-center+torsen-rear"
