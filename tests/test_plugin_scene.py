"""The vehicle as a MuJoCo model: the engine plugin's scene, stepped by mj_step alone, against
the physics' Python laws and hemob's own runs, through mujoco.rollout and mujoco.Batch, from a
written scene.xml in an interpreter that imports only mujoco, and with mj_forward free of side
effects."""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from hemob_mj.controllers.fixed import FixedRatio
from hemob_mj.engine.runner import make_simulation
from hemob_mj.engine.sim import Protocol, Simulation
from hemob_mj.inputs.vehicle import load_vehicle, replace
from hemob_mj.physics.terrain import Terrain, scenario_from_dict
from hemob_mj.physics.driveline_names import HEPTU_DRIVELINES
from hemob_mj.plugin import layout
from hemob_mj.plugin.scene import compile_plugin_scene, write_scene

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _sim(driveline, brake="ideal", length=60.0, power_share=0.5, **scenario):
    v = load_vehicle()
    # the power protocol from the first steps (a ramp this short ends at 10 ms), as the plugin's throttle
    v = replace(v, power_unit={"ramp_time": 0.01}, driveline={"brake_model": brake})
    sc = scenario_from_dict({"name": "soil", "base": "soil", "length": length, **scenario})
    T = Terrain(sc, track=v.geometry.track)
    ctrl = FixedRatio(1.1) if driveline.split("+")[0] in HEPTU_DRIVELINES else None
    return Simulation(v, T, driveline, Protocol("power", power=power_share * v.power_unit.power_max),
                      controller=ctrl), power_share


def _actuators(m):
    return {m.actuator(i).name: i for i in range(m.nu)}


LETE = {"law": "bekker-wong", "preset": "lete-sand"}
# Eq. 15 ground striped with soils: a left-track segment of LETE sand and a right-track patch
# of sandy loam (the maps' 5th plane) every metre, half a metre long each
STRIPES = {"segment": [{"x0": float(x), "x1": x + 0.5, "track": "left", "soil": "lete-sand"} for x in range(24)],
           "patch": [{"shape": "rectangle", "x0": x + 0.25, "x1": x + 0.75, "y0": -3.0, "y1": 0.0, "soil": "sandy-loam"}
                     for x in range(24)]}


@pytest.mark.parametrize("driveline,case", [("conventional", "course"), ("non-optimized", "course"),
                                            ("conventional", "stripes"), ("lsd", "stripes")])
def test_the_wheels_sink_and_leave_ruts_on_bekker_wong_soil(driveline, case):
    """The Bekker-Wong law (docs/soils.md) as the plugin's tire law in hemob's own run, 300 steps
    read one by one (the outputs' sinkage, plugin_state's ground depths): ``course``: the whole
    rough course LETE sand, far enough in that the rear wheels run in the front wheels' ruts
    (the ground under them deeper than their sinkage below it); ``stripes``: Eq. 15 ground with
    soil segments on the left track and soil patches (the maps' 5th plane) on the right, every
    wheel driving onto the soils and off them onto hard ground (the depth they leave decaying
    along its slope: a wheel climbing out of its sinkage)."""
    scenario = {"soil": LETE} if case == "course" else STRIPES
    sim, _ = _sim(driveline, power_share=0.8, **scenario)
    assert sim.engine == "plugin"
    sim.run_steps(6000 if case == "course" else 2000)      # course: more than a wheelbase on the soil
    d, st, out = sim.data, layout("state"), layout("outputs")
    hem = sim.model.sensor("hemob").adr[0]
    sink, zg = [], []
    for _ in range(300):
        sim.run_steps(1)
        sink.append(d.sensordata[hem + out["sinkage"][0]:][:4].copy())
        zg.append(d.plugin_state[st["zground"][0]:][:4].copy())
    sink, zg = np.array(sink), np.array(zg)
    assert sink.max() > 0.01, "the wheels sink"
    if case == "course":
        # the rear wheels' ruts: the ground under them deeper than their sinkage below it
        assert np.all(zg[:, 2:] - sink[:, 2:] > 1e-3), "the rear wheels run in the front wheels' ruts"
    else:
        # every wheel on soil and off it within the window (hard ground below the surface: climbing out)
        assert np.all((sink > 0).any(axis=0)) and np.all((sink == 0).any(axis=0)), sink
        assert np.any((sink == 0) & (zg > 0)), "a wheel climbs out of its sinkage on hard ground"
    assert d.qvel[0] > 0.3, "the run is under way"


def _rolled(m, steps=1500, throttle=0.6, u=1.0, speed=6.0):
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    a = _actuators(m)
    d.ctrl[a["throttle" if "throttle" in a else "speed"]] = throttle if "throttle" in a else speed
    if "u_hept" in a:
        d.ctrl[a["u_hept"]] = u
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return d


@pytest.mark.parametrize("drive,scenario", [("throttle", {}), ("throttle", {"soil": LETE}), ("speed", {})],
                         ids=["eq15", "bekker-wong", "speed"])
def test_mj_forward_changes_no_state(drive, scenario):
    """compute writes scratch and MuJoCo's force arrays only: mj_forward repeated on a moving
    vehicle gives the same accelerations and leaves plugin_state as it was (on soil, its ruts
    and ground depths too); with the speed drive at a control instant too (800 steps: a
    multiple of the control period), whose driver and lane keeping run in each mj_forward and
    are committed by the step alone."""
    sim, _ = _sim("non-optimized", **scenario)
    m = compile_plugin_scene(sim, drive=drive)
    d = _rolled(m, 800)
    st = layout("state")
    if drive == "speed":
        assert d.plugin_state[st["steps"][0]] % sim.control_steps == 0 and d.plugin_state[st["instants"][0]] == 40
    ps0 = d.plugin_state.copy()
    mujoco.mj_forward(m, d)
    qacc, sens = d.qacc.copy(), d.sensordata.copy()
    for _ in range(3):
        mujoco.mj_forward(m, d)
    assert np.array_equal(d.plugin_state, ps0) and np.array_equal(d.qacc, qacc)
    assert np.array_equal(d.sensordata, sens)
    assert np.any(ps0 != 0.0), "the state moved"
    if scenario:
        o, n = layout("state")["rut"]
        assert np.any(ps0[o:o + n] != 0.0), "the front wheels left ruts"
    if drive == "speed":        # the instant's results are the step's: mj_step commits them
        f0 = d.plugin_state[st["f_demand"][0]]
        mujoco.mj_step(m, d)
        assert d.plugin_state[st["instants"][0]] == 41 and d.plugin_state[st["f_demand"][0]] != f0


def test_rollout_and_batch_on_two_threads_reproduce_a_plain_loop_bit_for_bit():
    sim, _ = _sim("non-optimized")
    m = compile_plugin_scene(sim)
    nstate, nb, nstep = mujoco.mj_stateSize(m, FULL), 4, 300
    rng = np.random.default_rng(0)
    d = mujoco.MjData(m)
    x0 = np.empty((nb, nstate))
    for i in range(nb):
        dd = _rolled(m, 200 + 100 * i, throttle=rng.uniform(0.2, 1.0))
        mujoco.mj_getState(m, dd, x0[i], FULL)
    a = _actuators(m)
    ctrl = np.zeros((nb, nstep, m.nu))
    ctrl[:, :, a["throttle"]] = rng.uniform(0, 1, (nb, 1))
    ctrl[:, :, a["u_hept"]] = rng.uniform(0.95, 1.2, (nb, 1))
    ctrl[:, :, a["steer"]] = rng.uniform(-0.1, 0.1, (nb, 1))
    ref = np.empty((nb, nstep, nstate))
    for i in range(nb):
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, x0[i], FULL)
        for t in range(nstep):
            d.ctrl[:] = ctrl[i, t]
            mujoco.mj_step(m, d)
            mujoco.mj_getState(m, d, ref[i, t], FULL)
    end = ref[:, -1, :]        # the end states differ (the running minima, inf before MEAN_FROM, aside)
    assert np.ptp(end[:, np.isfinite(end).all(axis=0)], axis=0).max() > 0.0
    from mujoco import rollout
    with rollout.Rollout(nthread=2) as ro:
        got, _ = ro.rollout(m, [mujoco.MjData(m) for _ in range(2)], x0, ctrl)
    assert np.array_equal(got, ref)
    from mujoco import batch
    b = batch.Batch(m, nsim=nb, nthread=2)
    qpos, qvel, pst, tt = b.bind("qpos"), b.bind("qvel"), b.bind("plugin_state"), b.bind("time")
    for i in range(nb):
        mujoco.mj_setState(m, d, x0[i], FULL)
        qpos[i], qvel[i], pst[i], tt[i] = d.qpos, d.qvel, d.plugin_state, d.time
    rec = b.rollout(nstep, ctrl, record=["qpos", "plugin_state"])
    qp = rec["qpos"] if isinstance(rec, dict) else rec[0]
    assert np.array_equal(qp, ref[:, :, 1:1 + m.nq])


FRESH = r"""
import json, sys
import mujoco                                    # hemob's plugin comes with it (entry point)
m = mujoco.MjModel.from_xml_path(sys.argv[1])
d = mujoco.MjData(m)
mujoco.mj_resetDataKeyframe(m, d, 0)
a = {m.actuator(i).name: i for i in range(m.nu)}
d.ctrl[a["throttle"]] = 0.6
d.ctrl[a["u_hept"]] = 1.0
z0 = float(d.qpos[2])
for _ in range(1500):
    mujoco.mj_step(m, d)
mods = sorted(k for k, v in sys.modules.items()
              if v is not None and k.split(".")[0] in ("hemob_mj", "numba", "scipy"))   # loaded, not blocked
print(json.dumps({"qpos": list(d.qpos), "z0": z0, "modules": mods}))
"""


@pytest.mark.slow
def test_a_written_scene_drives_in_an_interpreter_that_imports_only_mujoco(tmp_path):
    sim, _ = _sim("non-optimized", length=40.0)
    path = write_scene(sim, tmp_path / "model")
    res = subprocess.run([sys.executable, "-c", FRESH, str(path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    # MuJoCo alone: it drives off (1.5 s at 60 % power) on its tires, not its rims
    qpos = np.array(got["qpos"])
    assert qpos[0] - 5.0 > 2.0, qpos[0]
    assert abs(qpos[2] - got["z0"]) < 0.05, (qpos[2], got["z0"])
    # nothing of hemob's Python beyond the plugin's registration ran
    assert not [k for k in got["modules"] if k.split(".")[0] in ("numba", "scipy")], got["modules"]
    # and the same as hemob's own compiled plugin scene under the same commands
    ref = _rolled(compile_plugin_scene(sim), 1500, throttle=0.6, u=1.0)
    assert np.allclose(qpos, ref.qpos, rtol=1e-9, atol=1e-9), np.abs(qpos - ref.qpos).max()


@pytest.mark.slow
def test_a_written_scene_on_soil_patches_drives_as_hemobs_own(tmp_path):
    """A written scene carries the soils: the parameters, and the maps' 5th plane as numeric
    data; MuJoCo alone drives it onto and off the soil stripes, as hemob's compiled scene."""
    sim, _ = _sim("non-optimized", length=40.0, **STRIPES)
    path = write_scene(sim, tmp_path / "model")
    res = subprocess.run([sys.executable, "-c", FRESH, str(path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    qpos = np.array(json.loads(res.stdout.strip().splitlines()[-1])["qpos"])
    assert qpos[0] - 5.0 > 0.5, qpos[0]                 # from rest, 1.5 s: across several stripes
    ref = _rolled(compile_plugin_scene(sim), 1500, throttle=0.6, u=1.0)
    assert np.allclose(qpos, ref.qpos, rtol=1e-9, atol=1e-9), np.abs(qpos - ref.qpos).max()
    o, n = layout("state")["rut"]
    assert np.any(ref.plugin_state[o:o + n] != 0.0), "the front wheels left ruts in the soil"
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.numeric("hemob_maps").size[0] == 5 * sim.terrain.nx * sim.terrain.ny


def test_steer_is_ackermann_to_the_two_front_wheels():
    """At rest the steer servos settle at the Ackermann angles of the command:
    tan(delta_L,R) = L*tan(delta)/(L -+ t/2*tan(delta)), the inner wheel steered more."""
    sim, _ = _sim("conventional")
    m = compile_plugin_scene(sim)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    a = _actuators(m)
    assert set(a) == {"throttle", "steer"}
    v = sim.v
    L, h = v.geometry.wheelbase, v.geometry.track / 2
    for delta in (0.3, -0.15):
        d.ctrl[a["steer"]] = delta
        for _ in range(3000):
            mujoco.mj_step(m, d)
        got = [d.qpos[m.joint(f"{c}_steer").qposadr[0]] for c in ("FL", "FR")]
        tn = np.tan(delta)
        want = [np.arctan(L * tn / (L - h * tn)), np.arctan(L * tn / (L + h * tn))]
        o, n = layout("outputs")["steer"]
        adr = m.sensor("hemob").adr[0] + o
        assert np.allclose(d.sensordata[adr:adr + n], want, rtol=1e-14, atol=0)
        # the servos hold them within their compliance: 1 N*m of residual torque / kp
        assert np.allclose(got, want, atol=1.0 / v.steering.kp), (got, want)
        assert abs(got[0 if delta > 0 else 1]) > abs(got[1 if delta > 0 else 0])     # the inner wheel


@pytest.mark.slow
def test_hemob_model_writes_a_limited_slip_driveline_whose_clutches_hold_their_bound(tmp_path, capsys):
    """`hemob model --driveline lsd`: MuJoCo alone steps the clutch-pack center and rear
    differentials, and every step each one's torque difference stays within its bound
    T_pre + c*|T_in| of the step before's input torque (the friction row's), reaching it while
    the outputs slip; the written model holds the rows' existence only (frictionloss 1)."""
    from hemob_mj.apps.cli import main
    assert main(["model", "--driveline", "lsd", "--terrain", "soil", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    xml = (tmp_path / "driveline_conventional.xml").read_text()
    assert xml.count('frictionloss="1"') == 2 and "center_rel" in xml and "rear_rel" in xml
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[m.actuator("throttle").id] = 1.0
    out, st, hem = layout("outputs"), layout("state"), m.sensor("hemob").adr[0]
    par = layout("params")
    pa = m.numeric_adr[m.numeric("hemob_params").id]
    pre, ramp = (m.numeric_data[pa + par[k][0]] for k in ("diff_pre", "diff_ramp"))
    sat = 0
    for _ in range(1500):
        tin_prev = d.plugin_state[st["diff_tin"][0]:st["diff_tin"][0] + 3].copy()
        mujoco.mj_step(m, d)
        dt = d.sensordata[hem + out["diff_dt"][0]:][:3]
        dw = d.sensordata[hem + out["diff_dw"][0]:][:3]
        bound = pre + ramp * np.abs(tin_prev)
        for k in (0, 2):                                   # center and rear; the front is open
            assert abs(dt[k]) <= bound[k] * (1 + 1e-9), (k, dt[k], bound[k])
            sat += abs(dw[k]) > 1e-3 and abs(dt[k]) > bound[k] * (1 - 1e-6)
        assert dt[1] == 0.0
    assert d.qpos[0] > 5.0 + 2.0, "it drives off"
    assert d.plugin_state[st["e_diff"][0]] >= 0.0
    assert sat > 0, "a clutch slipped at its bound"


def test_the_keyframe_resets_plugin_state_to_the_static_start():
    """Keyframes hold no plugin_state: the plugin's reset sets it (slips, servo, works, steps
    zero; u_ref at u_lock, the ring held; the running minima inf), so mj_resetDataKeyframe
    after a run starts over, and the run from there repeats the first bit for bit."""
    sim, _ = _sim("non-optimized")
    m = compile_plugin_scene(sim)
    st = layout("state")
    first = _rolled(m, 300)
    d = _rolled(m, 500)
    assert np.any(d.plugin_state != 0.0)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    want = np.zeros(d.plugin_state.size)
    want[st["u_ref"][0]] = sim.v.driveline.u_lock
    want[st["min_wmi"][0]] = want[st["min_vmi"][0]] = math.inf     # no step yet
    assert np.array_equal(d.plugin_state, want)
    a = _actuators(m)
    d.ctrl[a["throttle"]], d.ctrl[a["u_hept"]] = 0.6, 1.0
    for _ in range(300):
        mujoco.mj_step(m, d)
    assert np.array_equal(d.qpos, first.qpos) and np.array_equal(d.plugin_state, first.plugin_state)


def _bend():
    """A route: 10 m straight along +x, then a left bend of radius 20 m through 90 degrees
    (its planned speed sqrt(a_lat*R) = 6.3 m/s at a_lat 2, lowered ahead of it)."""
    a = np.linspace(0.0, np.pi / 2, 17)
    arc = np.column_stack([10.0 + 20.0 * np.sin(a), 20.0 * (1 - np.cos(a))])
    return {"waypoints": [[0.0, 0.0]] + arc.tolist(), "a_lat": 2.0}


def _speed_sim(driveline, speed=6.0, length=60.0, base="soil", route=None, power=None):
    """hemob's speed protocol: the built-in driver (V*(t) ramped over the power unit's ramp
    time, omega_0* = V*/r_a*^0, the governor) and lane keeping on the line y = 0 (or on
    ``route``, a scenario's [route])."""
    v = load_vehicle()
    sc = scenario_from_dict({"name": base, "base": base, "length": length}
                            | ({"route": route, "width": 60.0} if route else {}))
    T = Terrain(sc, track=v.geometry.track)
    ctrl = FixedRatio(1.1) if driveline.split("+")[0] in HEPTU_DRIVELINES else None
    protocol = Protocol("speed", speed=speed) if power is None else Protocol("power", speed=speed, power=power)
    return Simulation(v, T, driveline, protocol, controller=ctrl)


def _state(ps, name):
    o, n = layout("state")[name]
    return ps[o:o + n].copy()


def _drive_instant(P, ps, t, route) -> dict:
    """A control instant of the built-in driver and lane keeping composed of the Python laws as
    Simulation._measure composes them, from what the plugin's instant reads (``ps``: its
    plugin_state before the step, the measurements of the step before; ``P`` the run's
    parameters, engine/kstate): V*(t) (physics.driver.target_speed; on a route no more than its
    planned speed at the steering's lead, physics.route.planned_speed), omega_0* = V*/r_a*^0
    and its acceleration (driver_command), Eq. 1's force demand (force_demand), the Stanley
    steer (controllers.lane_keeping.path_steer on ``route``'s table). Returns the driver's
    state after it, by plugin_state's names."""
    from hemob_mj.controllers.lane_keeping import path_steer
    from hemob_mj.engine import kstate as K
    from hemob_mj.physics.driver import driver_command, force_demand, target_speed
    from hemob_mj.physics.route import planned_speed
    v_star = target_speed(t, P[K.P_SPEED], P[K.P_RAMP], P[K.P_V0])
    if P[K.P_ROUTE] != 0.0:
        v_star = min(v_star, planned_speed(route, int(_state(ps, "route_idx")[0]),
                                           _state(ps, "s_route")[0] + P[K.P_LK_A]))
    asks = P[K.P_PROTO] == 0.0 or t < P[K.P_RAMP]          # the driver asks for an acceleration
    w0, a_des = driver_command(v_star, _state(ps, "v_star")[0], asks, _state(ps, "m_ras")[0], P[K.P_CTRL_DT])
    v_x = _state(ps, "m_vx")[0]
    f_demand = force_demand(_state(ps, "m_fx"), P[K.P_MASS], a_des, v_x, _state(ps, "vx_prev")[0], P[K.P_CTRL_DT])
    lk, (x, y) = _state(ps, "lk_idx"), _state(ps, "m_xy")
    steer = path_steer(route, lk, x, y, _state(ps, "m_yaw")[0], v_x, _state(ps, "m_yaw_rate")[0], P[K.P_LK_A],
                       P[K.P_LK_MAX], P[K.P_LK_KE], P[K.P_LK_KR], P[K.P_LK_VS])
    return {"w0_cmd": w0, "v_star": v_star, "f_demand": f_demand, "vx_prev": v_x, "steer_cmd": steer,
            "lk_idx": lk[0], "instants": _state(ps, "instants")[0] + 1.0}


@pytest.mark.parametrize("driveline,route,proto,warm", [
    ("conventional", False, "speed", 400), ("non-optimized", False, "speed", 400), ("conventional", True, "speed", 4500),
    ("conventional", False, "power", 400), ("non-optimized", False, "power", 2900)])
def test_the_drivers_instants_in_a_plugin_run_are_the_python_laws(driveline, route, proto, warm):
    """Protocol("speed") and Protocol("power"), the plugin running its driver and lane
    keeping at its control instants: over 300 steps of hemob's own run (15 instants, V*
    still ramping), at each instant the driver's state it leaves (omega_0*, V*, the force
    demand, V_x kept, the Stanley steer and its segment, the instants' count) is the Python
    laws' (_drive_instant) on what it read, bit for bit, and held between instants. The
    driver at work: V* ramping (on a route, a bend: capped ahead of it by its planned speed,
    the arc length growing, steering into it), the governor driving, lane keeping steering;
    the power protocol's launch within P* (0.05*P_max: the cap binds), and across the ramp's
    end (3 s, at step 3000) the power mode's torque at P* (0.5*P_max)."""
    V = 8.0 if route else 6.0
    sim = _speed_sim(driveline, V, route=_bend() if route else None)
    p_cmd = (0.05 if warm < 2000 else 0.5) * sim.v.power_unit.power_max     # the launch's cap binding
    if proto == "power":
        sim = _speed_sim(driveline, V, power=p_cmd)
    assert sim.engine == "plugin" and sim.instants_compiled and sim.route.default != route
    sim.run_steps(warm)
    d, P, table = sim.data, sim._kP.copy(), np.ascontiguousarray(sim.route.table)
    out, hem = layout("outputs"), sim.model.sensor("hemob").adr[0]
    g = lambda k: d.sensordata[hem + out[k][0]]              # noqa: E731
    instants, capped, ramp_steps = 0, 0, 0
    for _ in range(300):
        instant = sim.step_count % sim.control_steps == 0
        ps0, t = d.plugin_state.copy(), d.time
        ramp_steps += t < sim.v.power_unit.ramp_time
        sim.run_steps(1)
        want = _drive_instant(P, ps0, t, table) if instant else {k: _state(ps0, k)[0] for k in
                                                                 ("w0_cmd", "v_star", "f_demand", "steer_cmd")}
        for k, x in want.items():
            assert _state(d.plugin_state, k)[0] == x, (k, t, _state(d.plugin_state, k)[0], x)
        instants += instant
        capped += instant and want["v_star"] < V
    assert instants == 15
    v_star = _state(d.plugin_state, "v_star")[0]
    if proto == "power" and warm > 2000:
        assert v_star == V and 0 < ramp_steps < 300 and np.isclose(g("t_in") * g("omega0"), p_cmd, rtol=1e-9)
    else:
        assert 0.0 < v_star < V and capped == instants
        if proto == "power":           # the governor's torque held at P*
            assert ramp_steps == 300 and np.isclose(g("t_in") * g("omega0"), p_cmd, rtol=1e-9)
    assert g("t_in") > 0.0 and _state(d.plugin_state, "steer_cmd")[0] != 0.0
    assert d.qvel[0] > 0.5, "the run is under way"
    if route:
        s_route, idx, steer = (_state(d.plugin_state, k)[0] for k in ("s_route", "route_idx", "steer_cmd"))
        assert s_route > 10.0 and idx > 0 and steer > 0.05, (s_route, steer)


@pytest.mark.parametrize("base", ["asphalt", "soil"])
def test_the_speed_actuator_holds_its_speed_as_hemobs_own_run(base):
    """MuJoCo alone, from rest at the speed actuator's V = 8 m/s: the driver ramps V* over the
    power unit's ramp time (3 s), the governor's integral then holds the theoretical speed
    V_a* = omega_0*r_a*^0 at V (its mean over the last 4 s within 0.1 %, its excursions on the
    road's roughness within 0.1 % on asphalt, 1 % on rough soil), the chassis runs slower
    by the tires' slip (V_x <= V_a*, the slip under 0.5 % on asphalt), lane keeping holds
    the line y = 0, and the speed held is hemob's own run's (Protocol("speed") on the default
    engine) within 0.2 % (the scene steers by Ackermann, hemob's run both wheels alike)."""
    V, n, every = 8.0, 100, 100
    sim = _speed_sim("conventional", V, length=150.0, base=base)
    m = compile_plugin_scene(sim, drive="speed")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    a = _actuators(m)
    assert set(a) == {"speed"}                                    # lane keeping steers
    d.ctrl[a["speed"]] = V
    out, hem = layout("outputs"), m.sensor("hemob").adr[0]
    rec = []
    for _ in range(n):
        mujoco.mj_step(m, d, nstep=every)
        rec.append([d.time] + [d.sensordata[hem + out[k][0]] for k in ("v_x_chassis", "v_a_star", "v_star")]
                   + [d.qpos[1]])
    t, vx, vas, vstar, y = np.array(rec).T
    late = t > 6.0
    assert np.all(vstar[late] == V) and vstar[t < 2.9].max() < V
    assert abs(vas[late].mean() - V) < 1e-3 * V, vas[late].mean()
    assert np.abs(vas[late] - V).max() < (1e-3 if base == "asphalt" else 1e-2) * V, np.abs(vas[late] - V).max()
    assert np.all(vx[late] <= vas[late])
    if base == "asphalt":
        assert vx[late].mean() > 0.995 * V, vx[late].mean()
    assert np.abs(y).max() < 0.05, np.abs(y).max()
    # hemob's own run of the same scene and protocol: the chassis' V_x in its heading's frame
    own = make_simulation("auto", sim.v, sim.terrain, sim.driveline, sim.protocol, controller=sim.controller)
    kvx = []
    for _ in range(n):
        own.run_steps(every)
        kvx.append(own.chassis_state()[2])
    kvx = np.array(kvx)
    assert abs(vx[late].mean() - kvx[late].mean()) < 2e-3 * V, (vx[late].mean(), kvx[late].mean())


def test_the_speed_actuator_follows_a_route_at_its_planned_speed():
    """A scenario's [route] in the scene (hemob_route): MuJoCo alone, from the keyframe on the
    route's straight at rest, the speed actuator's V = 8 m/s: lane keeping takes the bend
    of radius 20 m through 90 degrees within 0.15 m of it (the Stanley law's cross-track
    error, e_y), and V* no faster than its planned speed sqrt(a_lat*R) = 6.3 m/s, which the
    chassis holds within 1 % in the bend."""
    V, R, a_lat = 8.0, 20.0, 2.0
    sim = _speed_sim("conventional", V, base="asphalt", route=_bend())
    m = compile_plugin_scene(sim, drive="speed")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    assert abs(d.qpos[1]) < 1e-12 and 0.0 <= d.qpos[0] < 10.0         # on the route's straight:
    assert np.array_equal(d.qpos, sim.start_data.qpos)                # the run's start (its first waypoint)
    d.ctrl[_actuators(m)["speed"]] = V
    out, hem = layout("outputs"), m.sensor("hemob").adr[0]
    rec = []
    for _ in range(170):          # 8.5 s: from the route's start through the bend
        mujoco.mj_step(m, d, nstep=50)
        rec.append([d.sensordata[hem + out[k][0]] for k in ("s_route", "e_y", "v_star", "v_x_chassis")])
    s, e_y, v_star, v_x = np.array(rec).T
    assert s[-1] > sim.route.length - 3.0, s[-1]                       # through the bend
    assert np.abs(e_y).max() < 0.15, np.abs(e_y).max()
    v_plan = np.sqrt(a_lat * R)
    bend = (s > 14.0) & (s < sim.route.length - 3.0)
    assert v_star[bend].max() <= v_plan * (1 + 1e-9) and v_star.max() < V    # (out of it: ROUTE_ACCEL)
    assert np.all(np.abs(v_star[bend] - v_plan) < 0.01 * v_plan)
    # once the governor has it (the driver has no brake: entering the bend the chassis coasts
    # down from the straight's speed), the chassis at V* less the cornering tires' slip
    held = bend & (s > 20.0)
    assert held.sum() > 10
    assert np.all(np.abs(v_x[held] - v_star[held]) < 0.01 * v_star[held]), np.abs(v_x[held] - v_star[held]).max()


@pytest.mark.slow
def test_hemob_model_writes_a_speed_driven_scene(tmp_path, capsys):
    """`hemob model --drive speed`: the scene's actuators are speed (and u_hept), no throttle
    nor steer (lane keeping steers); loaded from its folder, MuJoCo alone holds the speed
    set on it; a rolling start's keyframe rolls at its start speed; a terrain held as a moving
    window has no such scene (the scene cannot move it; a PluginSimulation does): exit 2
    naming terrain."""
    from hemob_mj.apps.cli import main
    assert main(["model", "--drive", "speed", "--driveline", "non-optimized", "--terrain", "asphalt",
                 "--duration", "8", "--out", str(tmp_path)]) == 0
    assert "actuators speed, u_hept (lane keeping steers)" in capsys.readouterr().out
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    assert set(_actuators(m)) == {"speed", "u_hept"}
    d.ctrl[m.actuator("speed").id], d.ctrl[m.actuator("u_hept").id] = 5.0, 1.0
    mujoco.mj_step(m, d, nstep=6000)
    out, hem = layout("outputs"), m.sensor("hemob").adr[0]
    assert abs(d.sensordata[hem + out["v_a_star"][0]] - 5.0) < 0.01 and abs(d.qpos[1]) < 0.05
    toml = tmp_path / "rolling.toml"
    toml.write_text('name = "rolling"\nbase = "asphalt"\nlength = 60.0\nstart_speed = 4.0\n')
    assert main(["model", "--drive", "speed", "--terrain", str(toml), "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "r" / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    assert abs(np.hypot(d.qvel[0], d.qvel[2]) - 4.0) < 1e-9          # the chassis along its heading, at 4 m/s
    d.ctrl[m.actuator("speed").id] = 4.0
    mujoco.mj_step(m, d, nstep=1000)
    assert abs(d.qvel[0] - 4.0) < 0.2, d.qvel[0]                      # held from the first step, no launch
    toml.write_text('name = "windowed"\nbase = "asphalt"\nlength = 100.0\nwindow = [20.0, 20.0]\n')
    assert main(["model", "--drive", "speed", "--terrain", str(toml), "--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("terrain: a moving-window terrain") and "cannot move its window" in err, err
    assert not (tmp_path / "w" / "scene.xml").exists()


def test_the_v_star_actuator_carries_v_star_itself():
    """plugin_scene(v_star=True) (a V*(t) profile): the driver's instants take V* from the
    v_star actuator in the stead of their ramp and of the speed command (omega_0* = V*/r_a*^0,
    at the first instant the reset's r_a*^0), it exerts no force (the run with it at the
    ramp's own V* is the run without it, bit for bit); with the torque drive it is refused
    (ValueError naming drive)."""
    sim = _speed_sim("conventional", 8.0)
    out, st = layout("outputs"), layout("state")
    runs = {}
    for with_v in (False, True):
        m = compile_plugin_scene(sim, drive="speed", v_star=with_v)
        a = _actuators(m)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.ctrl[a["speed"]] = 8.0
        hem = m.sensor("hemob").adr[0]
        if with_v:
            d.ctrl[a["v_star"]] = 5.0                     # not the speed command's ramp
            mujoco.mj_step(m, d)
            assert d.plugin_state[st["v_star"][0]] == 5.0
            w0 = d.sensordata[hem + out["omega0_cmd"][0]]
            assert w0 == 5.0 / sim.indices()["r_a_star0"], w0
            mujoco.mj_resetDataKeyframe(m, d, 0)
        qs = []
        for k in range(400):            # 20 instants, V* the ramp's own: 8*min(1, t/ramp)
            if with_v and k % sim.control_steps == 0:
                d.ctrl[a["v_star"]] = 8.0 * min(1.0, d.time / sim.v.power_unit.ramp_time)
            mujoco.mj_step(m, d)
            qs.append(np.concatenate([d.qpos, d.qvel]))
        runs[with_v] = np.array(qs)
    assert np.array_equal(runs[False], runs[True]) and d.qvel[0] > 0.1, "driven off"
    with pytest.raises(ValueError, match="drive"):
        compile_plugin_scene(sim, drive="torque", v_star=True)


def test_rollout_of_the_speed_drive_reproduces_a_plain_loop_bit_for_bit():
    """The driver's whole state (its held commands, the measurements its instants read) is
    in plugin_state: mujoco.rollout on two threads from mid-run states, across instants,
    gives a plain mj_step loop's states bit for bit."""
    sim, _ = _sim("non-optimized")
    m = compile_plugin_scene(sim, drive="speed")
    nstate, nb, nstep = mujoco.mj_stateSize(m, FULL), 3, 250
    x0 = np.empty((nb, nstate))
    for i in range(nb):
        dd = _rolled(m, 310 + 170 * i, speed=4.0 + i)       # between instants, not at one
        mujoco.mj_getState(m, dd, x0[i], FULL)
    a = _actuators(m)
    ctrl = np.zeros((nb, nstep, m.nu))
    ctrl[:, :, a["speed"]] = np.array([7.0, 5.0, 9.0])[:, None]
    ctrl[:, :, a["u_hept"]] = 1.05
    d = mujoco.MjData(m)
    ref = np.empty((nb, nstep, nstate))
    for i in range(nb):
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, x0[i], FULL)
        for t in range(nstep):
            d.ctrl[:] = ctrl[i, t]
            mujoco.mj_step(m, d)
            mujoco.mj_getState(m, d, ref[i, t], FULL)
    from mujoco import rollout
    with rollout.Rollout(nthread=2) as ro:
        got, _ = ro.rollout(m, [mujoco.MjData(m) for _ in range(2)], x0, ctrl)
    assert np.array_equal(got, ref)
    end = ref[:, -1, :]        # the end states differ (the running minima, inf before MEAN_FROM, aside)
    assert np.ptp(end[:, np.isfinite(end).all(axis=0)], axis=0).max() > 0.0


def test_the_power_actuator_launches_then_holds_its_power():
    """MuJoCo alone, the power actuator at P* = 30 % of P_max from rest: during the launch
    (the ramp time, 3 s) the governor drives toward the launch's V* within P*, then the
    power unit delivers P* itself (T_in*omega_0 = P*) and the vehicle speeds up past the
    launch speed, lane keeping on the line y = 0."""
    sim = _speed_sim("conventional", 8.0, length=200.0, base="asphalt", power=1.0)
    m = compile_plugin_scene(sim, drive="power")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    p_cmd = 0.3 * sim.v.power_unit.power_max
    d.ctrl[m.actuator("power").id] = p_cmd
    out, hem = layout("outputs"), m.sensor("hemob").adr[0]
    g = lambda k: d.sensordata[hem + out[k][0]]
    rec = []
    for _ in range(80):
        mujoco.mj_step(m, d, nstep=100)
        rec.append((d.time - m.opt.timestep, g("t_in") * g("omega0"), g("v_x_chassis"), g("v_star"), d.qpos[1]))
    t, p_in, v_x, v_star, y = np.array(rec).T
    ramp = sim.v.power_unit.ramp_time
    assert np.all(np.abs(p_in[t < ramp]) <= p_cmd * (1 + 1e-12))
    assert np.allclose(p_in[t > ramp], p_cmd, rtol=1e-12)
    assert np.all(v_star[t > ramp] == 8.0) and v_x[-1] > 8.5 and np.all(np.diff(v_x[t > ramp]) > 0)
    assert np.abs(y).max() < 0.05


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
def test_the_torque_actuator_is_limited_by_the_power_unit_every_step(driveline):
    """plugin_scene(drive="torque") (Protocol("torque") with T_in(t) given): MuJoCo alone, the
    torque actuator at T_in(t) within and beyond T_max from rest; every step the plugin's T_in
    is the power unit's limit of it at the step's omega_0 (physics.driveline.torque_limit: |T|
    <= T_max and |T*omega_0| <= P_max), bit for bit; lane keeping steers at the instants (one a
    control period), holding the line y = 0."""
    from hemob_mj.physics.driveline import torque_limit
    v = load_vehicle()
    sc = scenario_from_dict({"name": "soil", "base": "soil", "length": 60.0})
    T = Terrain(sc, track=v.geometry.track)
    ctrl = FixedRatio(1.1) if driveline in HEPTU_DRIVELINES else None
    tmax, pmax = v.power_unit.torque_max, v.power_unit.power_max

    def t_in(t):            # within and beyond T_max
        return tmax * min(1.0, t / 0.3) * (0.85 + 0.3 * math.sin(25.0 * t))

    sim = Simulation(v, T, driveline, Protocol("torque", profile=t_in), controller=ctrl)
    assert sim.engine == "plugin" and not sim.instants_compiled      # its T_in(t) is Python's
    m = compile_plugin_scene(sim, drive="torque")
    a, st, out = _actuators(m), layout("state"), layout("outputs")
    assert "torque" in a and "throttle" not in a and "steer" not in a
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    if "u_hept" in a:
        d.ctrl[a["u_hept"]] = 1.1
    hem = m.sensor("hemob").adr[0]
    n, limited, steer = 3000, 0, []
    for _ in range(n):
        cmd = t_in(d.time)
        d.ctrl[a["torque"]] = cmd
        w0 = float(d.qvel[sim.dof_in])                 # omega_0 at the step's start
        mujoco.mj_step(m, d)
        got = d.sensordata[hem + out["t_in"][0]]
        assert got == torque_limit(cmd, w0, tmax, pmax), (d.time, got, cmd, w0)
        limited += got != cmd
        steer.append(d.sensordata[hem + out["steer_cmd"][0]])
    assert 0 < limited < n, "T_in(t) within and beyond the power unit's limits"
    assert d.plugin_state[st["instants"][0]] == n // sim.control_steps
    assert np.any(np.array(steer) != 0.0) and abs(d.qpos[1]) < 0.05 and d.qvel[0] > 5.0, (d.qpos[1], d.qvel[0])


# ---------------------------------------------------------------- the built-in HE-PTU controllers
CTRL_TERRAIN = {"rough": {}, "lete-sand": {"soil": LETE}}


def _ctrl_sim(driveline, terrain, speed=8.0, length=120.0):
    """hemob's speed protocol with the built-in HE-PTU controller of the driveline (optimized:
    the terrain oracle, from the maps or on soil the law at the wheel; adaptive: the
    estimator), run by the plugin at its control instants."""
    from hemob_mj.engine import kstate as K
    v = load_vehicle()
    sc = scenario_from_dict({"name": "soil", "base": "soil", "length": length, **CTRL_TERRAIN[terrain]})
    sim = Simulation(v, Terrain(sc, track=v.geometry.track), driveline, Protocol("speed", speed=speed))
    assert sim.engine == "plugin" and sim.instants_compiled
    assert sim._kP[K.P_KCTRL] == (K.KCTRL_OPTIMIZED if driveline == "optimized" else K.KCTRL_ADAPTIVE)
    assert (sim._kP[K.P_SOIL] != 0.0) == (terrain == "lete-sand")
    return sim


@pytest.mark.parametrize("terrain", list(CTRL_TERRAIN))
@pytest.mark.parametrize("driveline", ["optimized", "adaptive"])
def test_the_built_in_heptu_controller_chooses_u_in_the_plugin(driveline, terrain):
    """The optimized (terrain oracle: the maps' mu_px and k at the wheels, on Bekker-Wong soil
    the law at the wheel) and adaptive (the EKF/RLS estimates) HE-PTU controllers in the
    plugin (hm_ctrl_instant after the driver at each control instant): 2 s in, over 300 more
    steps, one instant a control period, its commands within [u_lock, u_max] and a choice
    other than u = 1; the adaptive estimates moved from their reset values (mu_px 0.6, k 10)."""
    sim = _ctrl_sim(driveline, terrain)
    sim.run_steps(2000)                     # 2 s in: V* ramping, the controller choosing
    d, st, out = sim.data, layout("state"), layout("outputs")
    hem = sim.model.sensor("hemob").adr[0]
    cmds = set()
    for _ in range(300):
        sim.run_steps(1)
        cmds.add(float(d.sensordata[hem + out["u_cmd"][0]]))
    assert d.plugin_state[st["instants"][0]] == 2300 // sim.control_steps
    dl = sim.v.driveline
    assert all(dl.u_lock <= u <= dl.u_max for u in cmds) and any(u != 1.0 for u in cmds), cmds
    theta = d.plugin_state[st["theta"][0]:][:8]
    if driveline == "adaptive":            # the estimator moved from its reset values
        assert np.any(theta != np.tile([0.6, 10.0], 4)), theta
    assert d.qvel[0] > 1.0, "the run is under way"


@pytest.mark.slow
def test_hemob_model_writes_a_scene_that_runs_the_adaptive_controller(tmp_path, capsys):
    """`hemob model --driveline adaptive --drive speed`: the written scene carries the adaptive
    controller (its parameters in hemob_params); loaded from its folder, MuJoCo alone holds the
    speed while the controller estimates mu_px and k and commands u within [u_lock, u_max], the
    u_hept actuator's control ignored (two runs with it at its two ends agree bit for bit);
    a throttle drive has no control instants for it (exit 2 naming drive)."""
    from hemob_mj.apps.cli import main
    assert main(["model", "--drive", "speed", "--driveline", "adaptive", "--terrain", "soil",
                 "--duration", "8", "--out", str(tmp_path)]) == 0
    assert "u_hept ignored: the adaptive controller drives u" in capsys.readouterr().out
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    lo, hi = m.actuator("u_hept").ctrlrange
    out, hem = layout("outputs"), m.sensor("hemob").adr[0]
    runs = []
    for u in (lo, hi):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.ctrl[m.actuator("speed").id], d.ctrl[m.actuator("u_hept").id] = 5.0, u
        cmds = set()
        for _ in range(60):
            mujoco.mj_step(m, d, nstep=100)
            cmds.add(float(d.sensordata[hem + out["u_cmd"][0]]))
        runs.append((d.qpos.copy(), d.plugin_state.copy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert len(cmds) > 1 and all(lo <= c <= hi for c in cmds), cmds
    mu_hat = d.sensordata[hem + out["mu_hat"][0]:][:4]
    assert np.any(mu_hat != 0.6) and np.all((mu_hat >= 0.05) & (mu_hat <= 1.5)), mu_hat
    assert abs(d.sensordata[hem + out["v_a_star"][0]] - 5.0) < 0.05 and abs(d.qpos[1]) < 0.05
    assert main(["model", "--driveline", "optimized", "--terrain", "soil", "--out", str(tmp_path / "t")]) == 2
    assert "drive" in capsys.readouterr().err


# ---------------------------------------------------------------- the torque-vectoring rear axle
def _tv_sim(route=False, speed=8.0):
    """hemob's speed protocol on the vectoring driveline (an open rear differential and two
    clutches from an over-driven shaft, SlipYawVectoring's law commanding their torques at the
    control instants in the plugin: hm_tv_law), on rough soil, or on a route's bend."""
    v = load_vehicle()
    sc = scenario_from_dict({"name": "soil", "base": "soil", "length": 120.0}
                            | ({"route": _bend(), "width": 60.0} if route else {}))
    sim = Simulation(v, Terrain(sc, track=v.geometry.track), "vectoring", Protocol("speed", speed=speed))
    assert sim.engine == "plugin" and sim.instants_compiled and sim._kP[sim._K.P_TV_KERNEL] == 1.0
    return sim


@pytest.mark.parametrize("route", [False, True], ids=["rough", "bend"])
def test_the_slip_yaw_law_drives_the_clutches_in_the_plugin(route):
    """The torque-vectoring rear axle in hemob's own run: at each of the driver's instants the
    clutch commands (plugin_state's tv_cmd) are SlipYawVectoring.update's (the Python law) on
    what the instant read (the rear wheels' spins and the yaw rate the step before measured,
    the V_x and steer of the driver's instant before it) clipped to [0, capacity] as
    Simulation._apply_vectoring clips them, bit for bit, and held between instants; the two
    clutch tendons' friction rows bounded every step by them. Over 300 steps (15 instants, 2 s
    into the rough course, or on the bend): each clutch's friction force within its command,
    the clutches engaged on most steps, their work positive."""
    from types import SimpleNamespace

    from hemob_mj.controllers.vectoring import SlipYawVectoring
    sim = _tv_sim(route)
    sim.run_steps(4500 if route else 2000)          # on the bend, or 2 s into the rough course
    d, st, out = sim.data, layout("state"), layout("outputs")
    hem = sim.model.sensor("hemob").adr[0]
    law, cap = SlipYawVectoring(sim.v), sim.layout.vectoring_capacity

    def get(ps, name):
        o, n = st[name]
        return ps[o:o + n].copy()
    engaged, instants = 0, 0
    for _ in range(300):
        instant = sim.step_count % sim.control_steps == 0
        ps0 = d.plugin_state.copy()
        sim.run_steps(1)
        cmd_state = get(d.plugin_state, "tv_cmd")
        if instant:
            instants += 1
            m = SimpleNamespace(omega=get(ps0, "m_omega"), v_x=get(d.plugin_state, "vx_prev")[0],
                                yaw_rate=get(ps0, "m_yaw_rate")[0])
            t_l, t_r = law.update(m, get(d.plugin_state, "steer_cmd")[0])
            assert list(cmd_state) == [min(max(t_l, 0.0), cap), min(max(t_r, 0.0), cap)], (d.time, cmd_state)
        else:
            assert np.array_equal(cmd_state, get(ps0, "tv_cmd"))
        f, cmd = d.sensordata[hem + out["tv_f"][0]:][:2], d.sensordata[hem + out["tv_cmd"][0]:][:2]
        assert np.array_equal(cmd, cmd_state)
        assert np.all(np.abs(f) <= cmd * (1 + 1e-9) + 1e-9), (f, cmd)
        engaged += bool(np.any(f != 0.0))
    assert instants == 15
    assert engaged > 100, "the clutches drive the rear wheels"
    assert d.plugin_state[st["e_diff"][0]] > 0.0 and d.qvel[0] > 1.0


def test_the_tv_actuators_carry_a_users_vectoring_controllers_clutch_torques():
    """A vectoring controller other than the slip-yaw law (here one of the user's class): the
    scene has the command actuators tv_left and tv_right (gear 0, no force) in the stead of
    the law; the plugin takes their controls at the driver's instants only, clipped to [0,
    the clutch capacity] (Simulation._apply_vectoring's clip), into tv_cmd, held between
    instants; the built-in law's scene has none, and a scene with only one of them is
    refused at compile (the plugin's init fails: its MuJoCo warning names the two)."""
    from hemob_mj.plugin.scene import plugin_scene, vectoring_commanded

    class Mine:
        def update(self, m, steer):
            return 0.0, 0.0

    v = load_vehicle()
    sc = scenario_from_dict({"name": "soil", "base": "soil", "length": 60.0})
    law = Simulation(v, Terrain(sc, track=v.geometry.track), "vectoring", Protocol("speed", speed=6.0))
    assert not vectoring_commanded(law)
    assert "tv_left" not in _actuators(compile_plugin_scene(law, drive="speed"))
    sim = Simulation(v, Terrain(sc, track=v.geometry.track), "vectoring", Protocol("speed", speed=6.0),
                     vectoring=Mine())
    assert vectoring_commanded(sim)
    m = compile_plugin_scene(sim, drive="speed")
    a, st, out = _actuators(m), layout("state"), layout("outputs")
    cap = sim.layout.vectoring_capacity
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[a["speed"]] = 6.0
    hem, tv = m.sensor("hemob").adr[0], st["tv_cmd"][0]
    for k, (left, right) in enumerate([(120.0, 2 * cap), (-5.0, 40.0), (cap, 0.0)]):
        d.ctrl[a["tv_left"]], d.ctrl[a["tv_right"]] = left, right
        mujoco.mj_step(m, d)                       # the instant: the commands, clipped
        want = [min(max(left, 0.0), cap), min(max(right, 0.0), cap)]
        assert list(d.plugin_state[tv:tv + 2]) == want
        assert list(d.sensordata[hem + out["tv_cmd"][0]:][:2]) == want
        assert np.all(d.actuator_force[[a["tv_left"], a["tv_right"]]] == 0.0)
        d.ctrl[a["tv_left"]] = d.ctrl[a["tv_right"]] = 7.0     # between instants: held
        for _ in range(sim.control_steps - 1):
            mujoco.mj_step(m, d)
            assert list(d.plugin_state[tv:tv + 2]) == want
    xml, files = plugin_scene(sim, drive="speed")
    one = None
    for key, text in files.items():
        if b'name="tv_right"' in text:
            one = dict(files, **{key: re.sub(rb'\s*<plugin name="tv_right"[^>]*/>', b"", text)})
    assert one is not None
    with pytest.raises(ValueError, match="init failed"):
        mujoco.MjModel.from_xml_string(xml, one)


@pytest.mark.slow
def test_hemob_model_writes_a_torque_vectoring_scene_whose_clutches_hold_their_bounds(tmp_path, capsys):
    """`hemob model --driveline vectoring --drive speed`: MuJoCo alone steps the written scene,
    lane keeping and the slip-yaw law at the driver's instants; every step each clutch's
    friction force stays within the torque commanded (its row's bound), the clutch slipping
    at its bound drives its wheel (-F > 0, the over-driven shaft faster than the wheel), and the
    speed is held; the written model holds the clutch rows' existence only (frictionloss 1).
    A throttle drive has no instants for the law (exit 2 naming drive)."""
    from hemob_mj.apps.cli import main
    assert main(["model", "--driveline", "vectoring", "--drive", "speed", "--terrain", "soil", "--duration", "8",
                 "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    xml = (tmp_path / "driveline_conventional.xml").read_text()
    assert 'name="rear_tvl" frictionloss="1"' in xml and 'name="rear_tvr" frictionloss="1"' in xml
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[m.actuator("speed").id] = 6.0
    out, hem = layout("outputs"), m.sensor("hemob").adr[0]
    sat = 0
    for _ in range(5000):
        mujoco.mj_step(m, d)
        f, cmd = d.sensordata[hem + out["tv_f"][0]:][:2], d.sensordata[hem + out["tv_cmd"][0]:][:2]
        assert np.all(np.abs(f) <= cmd * (1 + 1e-9) + 1e-9), (f, cmd)
        at = (cmd > 1.0) & (np.abs(f) > cmd * (1 - 1e-6))
        assert np.all(f[at] < 0.0), (f, cmd)
        sat += int(at.sum())
    assert sat > 100, "the clutches slip at their bounds, driving the wheels"
    assert abs(d.sensordata[hem + out["v_a_star"][0]] - 6.0) < 0.06 and abs(d.qpos[1]) < 0.05
    assert d.plugin_state[layout("state")["e_diff"][0]] > 0.0
    assert main(["model", "--driveline", "vectoring", "--terrain", "soil", "--out", str(tmp_path / "t")]) == 2
    assert "drive" in capsys.readouterr().err


def _instant_sim(driveline):
    v = load_vehicle()
    sc = scenario_from_dict({"name": "soil", "base": "soil", "length": 60.0})
    return Simulation(v, Terrain(sc, track=v.geometry.track), driveline, Protocol("speed", speed=6.0))


@pytest.mark.parametrize("driveline", ["adaptive", "vectoring"])
def test_the_instants_laws_change_no_state_in_mj_forward_and_roll_out_bit_for_bit(driveline):
    """The adaptive controller's and the vectoring law's state is all in plugin_state, written
    by the step alone: at a control instant (1200 steps in, the law running: the estimates
    moving, or the clutches commanded) repeated mj_forward leaves plugin_state, the
    accelerations and the outputs as they were and mj_step commits the instant; and
    mujoco.rollout on two threads from mid-run states, across instants, gives a plain
    mj_step loop's states bit for bit."""
    sim = _instant_sim(driveline)
    m = compile_plugin_scene(sim, drive="speed")
    st = layout("state")
    d = _rolled(m, 1200, speed=6.0)
    assert d.plugin_state[st["steps"][0]] % sim.control_steps == 0
    ps0 = d.plugin_state.copy()
    mujoco.mj_forward(m, d)
    qacc, sens = d.qacc.copy(), d.sensordata.copy()
    for _ in range(3):
        mujoco.mj_forward(m, d)
    assert np.array_equal(d.plugin_state, ps0) and np.array_equal(d.qacc, qacc) and np.array_equal(d.sensordata, sens)
    field = "theta" if driveline == "adaptive" else "tv_cmd"
    o, n = st[field]
    mujoco.mj_step(m, d)
    assert not np.array_equal(d.plugin_state[o:o + n], ps0[o:o + n]), f"the instant's {field} committed"
    nstate, nb, nstep = mujoco.mj_stateSize(m, FULL), 3, 250
    x0 = np.empty((nb, nstate))
    for i in range(nb):
        mujoco.mj_getState(m, _rolled(m, 1010 + 170 * i, speed=5.0 + i), x0[i], FULL)
    a = _actuators(m)
    ctrl = np.zeros((nb, nstep, m.nu))
    ctrl[:, :, a["speed"]] = np.array([7.0, 5.0, 9.0])[:, None]
    if "u_hept" in a:
        ctrl[:, :, a["u_hept"]] = 1.05
    ref = np.empty((nb, nstep, nstate))
    for i in range(nb):
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, x0[i], FULL)
        for t in range(nstep):
            d.ctrl[:] = ctrl[i, t]
            mujoco.mj_step(m, d)
            mujoco.mj_getState(m, d, ref[i, t], FULL)
    from mujoco import rollout
    with rollout.Rollout(nthread=2) as ro:
        got, _ = ro.rollout(m, [mujoco.MjData(m) for _ in range(2)], x0, ctrl)
    assert np.array_equal(got, ref)
    end = ref[:, -1, :]        # the end states differ (the running minima, inf before MEAN_FROM, aside)
    assert np.ptp(end[:, np.isfinite(end).all(axis=0)], axis=0).max() > 0.0


def test_only_the_built_in_controllers_for_this_vehicle_run_in_the_plugin():
    """plugin_params carries the optimized or adaptive controller (kctrl) as the plugin takes it:
    one built for another vehicle (another final drive) or on its numpy path is not the
    compiled law, so the scene leaves u to its u_hept actuator (kctrl 0, a throttle scene
    allowed); more candidates than the plugin holds are refused naming the controller (a
    Simulation, the plugin's, at its construction)."""
    from hemob_mj.controllers.optimizing import OptimizingHEPTU
    from hemob_mj.plugin.scene import plugin_params, plugin_scene
    v = load_vehicle()
    T = Terrain(scenario_from_dict({"name": "soil", "base": "soil", "length": 60.0}), track=v.geometry.track)
    par = layout("params")
    kctrl = lambda sim: plugin_params(sim, "speed")[par["kctrl"][0]]
    p = Protocol("speed", speed=6.0)
    assert kctrl(Simulation(v, T, "optimized", p, controller=OptimizingHEPTU(v))) == 1
    other = Simulation(v, T, "optimized", p, controller=OptimizingHEPTU(replace(v, driveline={"u_fd": 4.5})))
    numpy_path = OptimizingHEPTU(v)
    numpy_path.compiled = False
    for sim in (other, Simulation(v, T, "optimized", p, controller=numpy_path)):
        assert kctrl(sim) == 0
        plugin_scene(sim, maps=False)                                        # the throttle drive: u_hept's
    with pytest.raises(ValueError, match="controller"):      # the run's own plugin scene refuses it
        Simulation(v, T, "optimized", p, controller=OptimizingHEPTU(v, n_candidates=par["cand"][1] + 1))
