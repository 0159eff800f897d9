"""hemob's own runs driven by the engine plugin (`hemob simulate --engine plugin`): MuJoCo's
mj_step alone carries the physics, Python orchestrates (the u controller once a control
period, the lane keeping's steer onto the servos, the log rows), and the run's summary.json
and run.mcap are the kernel's run's (`--engine kernel`) to the rounding that the two steps'
1e-14 differences grow into over the run."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hemob_mj.apps.cli import main
from hemob_mj.controllers.base import Command
from hemob_mj.controllers.vectoring import SlipYawVectoring
from hemob_mj.io.log import read_log

pytestmark = pytest.mark.slow       # whole runs through the command line and the log, against the kernel's

# the summary's fields that time the run or name its engine, not the physics: the two engines differ there
TIMING = {"wall_time", "steps_per_second", "engine"}
TOL = 1e-9


def _simulate(tmp_path, engine, driveline, terrain, duration, *extra):
    out = tmp_path / engine
    dl = ["--driveline", driveline] if driveline is not None else []
    code = main(["simulate", *dl, "--terrain", str(terrain), "--duration", str(duration),
                 "--out", str(out), "--quiet", "--engine", engine, *extra])
    assert code == 0
    return json.loads((out / "summary.json").read_text()), read_log(out / "run.mcap")


def _numbers(x):
    return np.asarray([math.nan if v is None else v for v in np.ravel(np.asarray(x, dtype=object))], float)


def _output_torques(wheels: dict) -> np.ndarray:
    """N*m, |T_a| + |T_b| of each differential's outputs (center, front, rear) in a /wheels
    message: the axles' torques (through the final drive) and each axle's wheels'."""
    from hemob_mj.inputs.vehicle import load_vehicle
    t = np.asarray(wheels["torque"], float)
    u_fd = load_vehicle().driveline.u_fd
    return np.array([(abs(t[0] + t[1]) + abs(t[2] + t[3])) / u_fd, abs(t[0]) + abs(t[1]), abs(t[2]) + abs(t[3])])


def _worst(a: list, b: list, wheels: list | None = None, scaled: bool = False) -> dict:
    """Each numeric field's largest |a - b| / max(|a|, 1) over the messages (NaN where both
    are: None in JSON); a differential's torque difference T_a - T_b of max(|T_a| + |T_b|, 1)
    (``wheels``, the /wheels messages): a small difference of the solve's large torques,
    whose rounding scales with them (as tests/test_plugin_scene.py measures it, of the
    differential's input torque); its friction power T*dw of |T|*max(|dw|, 1 rad/s): dw is a
    small difference of shaft speeds (~70 rad/s), its rounding theirs, measured as dw itself;
    the brake's power |T_brake*omega_ring| likewise of |T_brake|*max(|omega_ring|, 1 rad/s):
    a nearly held ring (omega_ring ~0.02 rad/s under ~660 N*m, the optimized controller's
    power-protocol run from t = 3.64 s) is a small difference of shaft speeds, off by 2e-11
    rad/s (within 1e-9 as omega_ring's own measure has it), which the brake's torque carries
    into its power as 1.3e-8 W of 12 W.

    ``scaled`` (/wheels, a vehicle rolling at its command speed: an axle or a wheel nearly
    idle beside one that carries the drive): a wheel's torque, a constraint force of the
    solve, of the message's largest wheel torque (the solve's rounding scales with its
    largest torques: 1.66 N*m on the limited-slip front axle beside 594 N*m on the rear, off
    by 5.7e-9 N*m, 1e-11 of the solve's torques); a traction force F_x of its slip stiffness
    times its slip, k*R_z*|s| (a small net force, 1.17 N at s = 0.0063, of a slip whose
    rounding is its own ~1e-14 times R_z*k: off by 1.2e-9 N, 4e-12 of k*R_z*|s|)."""
    worst = {}
    for j, (ma, mb) in enumerate(zip(a, b, strict=True)):
        assert ma.keys() == mb.keys()
        for k, x in ma.items():
            if isinstance(x, str):
                assert mb[k] == x, k
                continue
            x, y = _numbers(x), _numbers(mb[k])
            assert np.array_equal(np.isnan(x), np.isnan(y)), k
            ref = np.maximum(np.abs(x), 1.0)
            if k == "diff_torque_delta":
                ref = np.maximum(ref, _output_torques(wheels[j]))
            elif k == "diff_power_loss":        # T*dw: dw's rounding as dw's own measure has it
                ref = np.maximum(ref, np.abs(_numbers(ma["diff_torque_delta"]))
                                 * np.maximum(np.abs(_numbers(ma["diff_speed_delta"])), 1.0))
            elif k == "p_brake":        # |T_brake*omega_ring|: omega_ring's rounding as its own measure has it
                ref = np.maximum(ref, np.abs(_numbers(ma["t_brake"])) * np.maximum(np.abs(_numbers(ma["omega_ring"])), 1.0))
            elif scaled and k == "torque":          # of the solve's largest wheel torque
                ref = np.maximum(ref, np.abs(x).max())
            elif scaled and k == "f_x":             # of the slip stiffness times the slip
                ref = np.maximum(ref, np.abs(_numbers(ma["k"]) * _numbers(ma["r_z"]) * _numbers(ma["slip"])))
            d = np.where(np.isnan(x), 0.0, np.abs(x - y) / ref)
            worst[k] = max(worst.get(k, 0.0), float(d.max(initial=0.0)))
    return worst


def _compare(tmp_path, driveline, terrain, duration, *extra, topics=("/vehicle", "/wheels", "/driveline"),
             scaled=()):
    """The kernel's run and the plugin's of the same command: every shared numeric field of
    summary.json within 1e-9 relative, run.mcap's channels and message counts the same, every
    /vehicle, /wheels and /driveline value within 1e-9 (of its magnitude, at least 1: the
    scene tests' measure; a differential's torque difference and friction power of its input
    torque and of T_in*dw/2, the rounding of the solve's large torques they are differences
    of), /tf's frames within 1e-9. ``scaled``: the topics held to :func:`_worst`'s ``scaled``
    measure."""
    sk, lk = _simulate(tmp_path, "kernel", driveline, terrain, duration, *extra)
    sp, lp = _simulate(tmp_path, "plugin", driveline, terrain, duration, *extra)
    _held(driveline, sk, lk, sp, lp, topics, scaled)
    return sk, lk


def _compare_runs(tmp_path, make, driveline, duration, topics=("/vehicle", "/wheels", "/driveline"),
                  scaled=()):
    """As :func:`_compare`, of runs that the command line does not make (a torque protocol, a
    V*(t) profile): hemob_mj.engine.runner.run of ``make(cls)``, a Simulation and a
    PluginSimulation of the same inputs (its arguments: the class). ``scaled``: the topics
    held to :func:`_worst`'s ``scaled`` measure."""
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Simulation
    from hemob_mj.plugin.runs import PluginSimulation
    out = {}
    for engine, cls in (("kernel", Simulation), ("plugin", PluginSimulation)):
        sim = make(cls)
        run(sim.v, sim.terrain, sim.driveline, sim.protocol, duration, out_dir=tmp_path / engine, sim=sim)
        out[engine] = (json.loads((tmp_path / engine / "summary.json").read_text()),
                       read_log(tmp_path / engine / "run.mcap"))
    (sk, lk), (sp, lp) = out["kernel"], out["plugin"]
    _held(driveline, sk, lk, sp, lp, topics, scaled)
    return sk, lk


def _held(driveline, sk, lk, sp, lp, topics, scaled=()):
    """The kernel's run (summary ``sk``, log ``lk``) and the plugin's within TOL (_compare)."""
    assert sk.keys() == sp.keys()
    s_worst = 0.0
    for k, x in sk.items():
        y = sp[k]
        if k in TIMING:
            continue
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            assert isinstance(y, (int, float)) and abs(x - y) <= TOL * abs(x), (k, x, y)
            s_worst = max(s_worst, abs(x - y) / abs(x) if x != y else 0.0)
        else:
            assert x == y, (k, x, y)
    assert {t: len(m) for t, m in lk.items()} == {t: len(m) for t, m in lp.items()}
    worst = {}
    for topic in topics:
        for k, v in _worst(lk[topic], lp[topic], lk["/wheels"], topic in scaled).items():
            worst[f"{topic} {k}"] = v
    frames = [[f["translation"][q] for f in m["transforms"] for q in ("x", "y", "z")]
              + [f["rotation"][q] for f in m["transforms"] for q in ("x", "y", "z", "w")] for m in lk["/tf"]]
    frames_p = [[f["translation"][q] for f in m["transforms"] for q in ("x", "y", "z")]
                + [f["rotation"][q] for f in m["transforms"] for q in ("x", "y", "z", "w")] for m in lp["/tf"]]
    fk, fp = np.array(frames), np.array(frames_p)
    worst["/tf"] = float(np.max(np.abs(fk - fp) / np.maximum(np.abs(fk), 1.0)))
    bad = {k: v for k, v in worst.items() if v > TOL}
    print(driveline, f"summary {s_worst:.1e}", {k: f"{v:.1e}" for k, v in sorted(worst.items(), key=lambda kv: -kv[1])[:6]})
    assert not bad, bad


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "lsd", "part-time", "locked", "torsen"])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_plugin_run_is_the_kernels_run_on_soil(tmp_path, driveline):
    """The soil preset, the speed protocol, 3 s from rest (the driver's ramp, the governor,
    lane keeping; the HE-PTU at its fixed ratio; the clutch-pack differentials slipping)."""
    s, log = _compare(tmp_path, driveline, "soil", 3.0)
    assert s["distance"] > 5.0


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_plugin_run_of_the_power_protocol_is_the_kernels(tmp_path):
    """The power protocol past its launch (6 s: the governor within P* until the ramp time,
    then P* itself) and past the summary's window start (5 s: its minima over every physics
    step from there, the plugin's each step's outputs)."""
    s, log = _compare(tmp_path, "non-optimized", "soil", 6.0, "--power", "30000")
    assert s["window_from"] == 5.0


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_python_controller_on_the_plugin_is_the_kernels_run(tmp_path):
    """A user's HE-PTU controller (--controller FILE.py:Class) once a control period, on the
    Measurement built from the plugin's sensors, outputs and the instant's force demand: its
    u commands and the run are the kernel's Python path's (6 s: past the window start)."""
    from pathlib import Path
    spec = str(Path(__file__).resolve().parents[1] / "examples" / "slip_equalizer.py") + ":SlipEqualizer"
    s, log = _compare(tmp_path, None, "soil", 6.0, "--controller", spec)
    cmds = {m["u_hept_cmd"] for m in log["/driveline"]}
    assert len(cmds) > 10, "the controller moves u"


@pytest.mark.parametrize("driveline,duration", [("conventional", 3.0), ("optimized", 1.4)])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_plugin_run_is_the_kernels_run_on_bekker_wong_soil(tmp_path, driveline, duration):
    """A course of LETE sand (the Bekker-Wong law, its ruts): the same runs (the optimized
    controller's oracle: the law's mu_px and k at each wheel, the plugin's). The optimized run
    is held for 1.4 s: at t = 1.46 s the driver's demand (10.53 kN) reaches what the sand can
    give, every candidate ratio's predicted solve sits at the traction limit (eta_vmp ~2e-9,
    the smallest WMI 0.0501569793 to 1e-11 for all), and whether u = 0.95 or 0.96 is feasible
    there turns on the inputs' 1e-15 rounding (the kernel: 0.95 not, 0.96 yes; the plugin
    the reverse), so the two choose different ratios and the runs part by 3e-4 m at 3 s: a
    tie of the choice, not a difference of the laws."""
    toml = tmp_path / "lete.toml"
    toml.write_text('name = "lete"\nbase = "soil"\nlength = 60.0\n[soil]\nlaw = "bekker-wong"\n'
                    'preset = "lete-sand"\n')
    s, log = _compare(tmp_path, driveline, toml, duration)
    assert max(max(m["sinkage"]) for m in log["/wheels"]) > 0.01, "the wheels sink"
    if driveline == "optimized":
        assert len({m["u_hept_cmd"] for m in log["/driveline"]}) > 1, "the controller moves u"


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_plugin_run_on_a_route_is_the_kernels(tmp_path):
    """A scenario's [route] (examples/route_s_bend.toml): lane keeping along its bends, V*
    capped by its planned speed, the arc length and cross-track error each step (8 s): the
    summary, the channels and counts, /vehicle and /tf within 1e-9. (/wheels is not held to
    1e-9 here: a wheel's torque differs by 3.8e-9 N*m of 0.46 N*m at t = 3.19 s, as V*'s
    ramp ends and the governor's torque T_in = kp*(w0* - w0) + ki*I, ~1 N*m, is a
    difference of ~1e4 N*m terms, its rounding kp times w0's 3e-13; and F_x = 1.08 N by
    1.8e-9 N at 7.26 s, a small force of a large slip stiffness R_z*k ~ 6e4 N times the
    slip's 3e-14 rounding: the runs are the same, x within 6e-15.)"""
    from pathlib import Path
    toml = Path(__file__).resolve().parents[1] / "examples" / "route_s_bend.toml"
    s, log = _compare(tmp_path, "conventional", toml, 8.0, topics=("/vehicle",))
    assert s["s_route"] > 20.0 and max(abs(m["e_y"]) for m in log["/vehicle"]) > 0.01


@pytest.mark.kernel       # the plugin held to the kernel
def test_the_course_end_stops_both_at_the_same_row(tmp_path):
    """A course too short for the run: the course end's stop rule ends both runs at the same
    log row (the summary's note and duration, the logs' message counts)."""
    toml = tmp_path / "short.toml"
    toml.write_text('name = "short"\nbase = "soil"\nlength = 24.0\n')
    s, log = _compare(tmp_path, "conventional", toml, 10.0)
    assert s["duration"] < 9.0 and len(log["/vehicle"]) < 900, s["duration"]


@pytest.mark.parametrize("driveline", ["optimized", "adaptive", "vectoring"])
@pytest.mark.kernel       # the plugin held to the kernel
def test_the_plugins_own_controllers_run_as_the_kernels(tmp_path, driveline):
    """The built-in optimized and adaptive HE-PTU controllers and the torque-vectoring rear
    axle's slip-yaw law run inside the plugin (at the driver's instants; the Python ones not
    called): 3 s on soil, the summary and every channel of run.mcap (/adaptive's estimates
    and choice included) the kernel's within 1e-9; the controllers move u, the clutches
    engage."""
    topics = ("/vehicle", "/wheels", "/driveline") + (("/adaptive",) if driveline == "adaptive" else ())
    s, log = _compare(tmp_path, driveline, "soil", 3.0, topics=topics)
    if driveline == "vectoring":
        assert max(abs(m["diff_torque_delta"][2]) for m in log["/driveline"]) > 1.0, "the clutches engage"
    else:
        assert len({m["u_hept_cmd"] for m in log["/driveline"]}) > 1, "the controller moves u"
    if driveline == "adaptive":
        assert len(log["/adaptive"]) == len(log["/vehicle"])


@pytest.mark.parametrize("driveline", ["optimized", "adaptive", "vectoring"])
@pytest.mark.kernel       # the plugin held to the kernel
def test_the_plugins_own_controllers_under_the_power_protocol(tmp_path, driveline):
    """The same under the power protocol (the controllers' power rule: the least slip and
    brake loss; 6 s, past the summary's window start): the kernel's runs within 1e-9."""
    topics = ("/vehicle", "/wheels", "/driveline") + (("/adaptive",) if driveline == "adaptive" else ())
    s, log = _compare(tmp_path, driveline, "soil", 6.0, "--power", "30000", topics=topics)
    assert s["window_from"] == 5.0


def _rolling(tmp_path, v0: float):
    toml = tmp_path / "rolling.toml"
    toml.write_text(f'name = "rolling"\nbase = "soil"\nlength = 80.0\nstart_speed = {v0!r}\n')
    return toml


@pytest.mark.parametrize("driveline,extra", [("non-optimized", ()), ("lsd", ()), ("optimized", ()),
                                             ("vectoring", ()), ("non-optimized", ("--power", "30000"))])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_rolling_start_on_the_plugin_is_the_kernels(tmp_path, driveline, extra):
    """A scenario's start_speed (4 m/s): the kernel scene's rolling state (the chassis and the
    wheels' speeds, the shafts' of the gear equalities), the governor's integral at the
    holding torque (Simulation.reset, into the plugin's plugin_state at the start), V*
    ramping from 4 m/s to the command's 8 m/s, the launch's end (the stops): the kernel's
    run within 1e-9, every channel (3 s; the power protocol 6 s, past its launch and the
    summary's window start). The vehicle is driven from the first row."""
    duration = 6.0 if extra else 3.0
    s, log = _compare(tmp_path, driveline, _rolling(tmp_path, 4.0), duration, *extra)
    first = log["/vehicle"][0]
    assert abs(first["v_x"] - 4.0) < 0.05 and first["t_in"] > 50.0, first
    assert s["distance"] > 4.0 * duration


@pytest.mark.parametrize("driveline", ["non-optimized", "lsd", "optimized"])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_rolling_start_at_the_command_speed_on_the_plugin_is_the_kernels(tmp_path, driveline):
    """A sweep's and an area map's start: rolling at the command speed (8 m/s, V* constant
    from t = 0), 3 s: the summary, /vehicle, /driveline and /tf within 1e-9 of the kernel's
    run, /wheels too with a wheel's torque of the solve's largest and F_x of k*R_z*|s|
    (_worst's ``scaled``: an axle nearly idle beside the one carrying the drive, the
    limited-slip front's 1.66 N*m beside the rear's 594 N*m, its measure of max(|T|, 1)
    would hold the solve's 1e-11 rounding of its large torques to 3.5e-9)."""
    s, log = _compare(tmp_path, driveline, _rolling(tmp_path, 8.0), 3.0, scaled=("/wheels",))
    assert abs(log["/vehicle"][0]["v_x"] - 8.0) < 0.05 and s["distance"] > 22.0


# a course held as a moving window of 20 m x 20 m (the window moves every ~10 m)
_WINDOWED = 'name = "w"\nbase = "{base}"\nlength = 100.0\nseed = 3\nwindow = [20.0, 20.0]\n'
# a route on such a terrain (tests/test_window.py's): the window moves along x and y
_WINDOWED_ROUTE = ('name = "w"\nbase = "{base}"\nresolution = 0.2\nseed = 3\nwindow = [20.0, 20.0]\n'
                   '[route]\nwaypoints = [[0, 0], [50, 0], [70, 25]]\n')


def _windowed(tmp_path, base="soil", extra="", route=False):
    toml = tmp_path / "windowed.toml"
    toml.write_text((_WINDOWED_ROUTE if route else _WINDOWED).format(base=base) + extra)
    return toml


@pytest.mark.parametrize("driveline,duration,extra", [("conventional", 8.0, ()), ("optimized", 5.0, ()),
                                                      ("non-optimized", 8.0, ("--power", "30000"))])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_windowed_course_on_the_plugin_is_the_kernels(tmp_path, driveline, duration, extra):
    """A course on soil held as a moving window (20 m x 20 m): the plugin's steps cut where
    the kernel's calls are (WindowMixin._entry, _window_steps) and the window moved between
    them where the kernel moves it (Terrain.recentre, the heightfields, the plugin's maps and
    grid origin): the same moves at the same times (summary.json's ``window_moves``,
    exactly), the summary and every channel the kernel's within 1e-9 (8 s, past the window
    start; the optimized controller's instants in the plugin, 5 s: at t = 5.23 s a wheel's
    torque of 3.4 N*m is off by 6.1e-9 N*m, by 2.9e-8 N*m on the course held whole, the
    solve's rounding of its large torques, and at 5.33 s the ring is nearly held, omega_ring
    0.003 rad/s under 660 N*m, off by 1e-9 rad/s, 1.9e-9 held whole)."""
    s, log = _compare(tmp_path, driveline, _windowed(tmp_path), duration, *extra)
    assert len(s["window_moves"]) >= (2 if duration > 6.0 else 1) and s["distance"] > 20.0, s["window_moves"]


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_windowed_route_on_the_plugin_is_the_kernels(tmp_path):
    """A route on a windowed terrain (the window moved along x and y, six times in 12 s): the
    same moves at the same times, the summary, the channels and counts, /vehicle, /driveline
    and /tf within 1e-9. (/wheels is not held to 1e-9 here, as on a route held whole,
    test_a_plugin_run_on_a_route_is_the_kernels: the rear left wheel's F_y, 12 N at
    t = 3.06 s as it unloads on the rough soil, is 1.8e-8 N off, 1.5e-9 of it,
    the rounding of the runs' 1e-11 N forces before it carried through the wheel's unloading;
    the same event of the route held whole, with another terrain rounding, is 2.8e-9 N off.)"""
    s, log = _compare(tmp_path, "conventional", _windowed(tmp_path, route=True), 12.0,
                      topics=("/vehicle", "/driveline"))
    moves = s["window_moves"]
    assert len(moves) >= 5 and s["s_route"] > 55.0, moves
    assert max(m["y"] for m in log["/vehicle"]) > 5.0, "the route turns: the window moves along y"


_SAND = ('[[patch]]\nshape = "rectangle"\nx0 = 30.0\nx1 = 38.0\ny0 = -3.0\ny1 = 3.0\n'
         'soil = "lete-sand"\n')


def test_a_windowed_course_carries_its_sand_patch_on_the_plugin(tmp_path):
    """A Bekker-Wong sand patch on a windowed terrain (the window's 5th map, the soil patches'
    index, moved with it; the ruts in world coordinates): the wheels sink in the sand, and
    the window moves before and after it (9 s; the course's soil ground Eq. 15 elsewhere)."""
    s, log = _simulate(tmp_path, "plugin", "conventional", _windowed(tmp_path, "soil", _SAND), 9.0)
    sink = [max(m["sinkage"]) for m in log["/wheels"]]
    assert max(sink) > 0.01, "the wheels sink in the sand"
    t_sand = [m["t"] for m, z in zip(log["/vehicle"], sink) if z > 0.0]
    moves = s["window_moves"]
    assert any(t < t_sand[0] for t in moves) and any(t > t_sand[-1] for t in moves), (moves, t_sand[0])


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_windowed_course_with_a_sand_patch_on_the_plugin_is_the_kernels(tmp_path):
    """The run above is the kernel's within 1e-9, every channel."""
    _compare(tmp_path, "conventional", _windowed(tmp_path, "soil", _SAND), 9.0)


def _soil_sim(cls, driveline, protocol, length=120.0):
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    v = load_vehicle()
    return cls(v, Terrain(preset_scenario("soil", seed=0, length=length), track=v.geometry.track), driveline,
               protocol)


def _t_in(t: float) -> float:
    """N*m, a torque protocol's T_in(t): up to 900 N*m over 1 s, a 5 rad/s ripple on it."""
    return 900.0 * min(t, 1.0) + 150.0 * math.sin(5.0 * t)


def _v_star(t: float) -> float:
    """m/s, a V*(t) profile: from 2 m/s at 2 m/s^2, a 1.5 m/s ripple on it."""
    return 2.0 + 2.0 * t + 1.5 * math.sin(3.0 * t)


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "optimized", "vectoring"])
@pytest.mark.kernel       # the plugin held to the kernel
def test_the_torque_protocol_on_the_plugin_is_the_kernels(tmp_path, driveline):
    """Protocol("torque", profile=T_in(t)): T_in(t) at each physics step's time onto the
    plugin's torque actuator (the kernel's S_TCMD, one step a call), limited by the power
    unit; lane keeping and the force demand at the instants (no driver); the optimized
    controller and the vectoring law as the kernel runs them with a profile (its Python
    side's instants: the Python controller's u command onto u_hept; the slip-yaw law the
    plugin's): the kernel's run within 1e-9, every channel (3 s)."""
    from hemob_mj.engine.sim import Protocol
    p = Protocol("torque", profile=_t_in)
    s, log = _compare_runs(tmp_path, lambda cls: _soil_sim(cls, driveline, p), driveline, 3.0)
    assert s["distance"] > 3.0
    t_in = np.array([m["t_in"] for m in log["/vehicle"]])
    assert np.ptp(t_in[100:]) > 100.0, "T_in follows its ripple"


@pytest.mark.parametrize("driveline,kind", [("conventional", "speed"), ("lsd", "speed"),
                                            ("optimized", "speed"), ("adaptive", "speed"), ("vectoring", "speed"),
                                            ("non-optimized", "power"), ("optimized", "power")])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_v_star_profile_on_the_plugin_is_the_kernels(tmp_path, driveline, kind):
    """Protocol(kind, profile=V*(t)): V*(t) at each control instant onto the plugin's v_star
    actuator, which the driver takes in the stead of its ramp (omega_0* = V*/r_a*^0, its
    acceleration in the force demand; the power protocol's launch under the governor until
    the ramp time, then P*); the built-in controllers as the kernel runs them with a profile
    (Python's, /adaptive its diagnostics): the kernel's run within 1e-9, every channel (3 s;
    the power protocol 6 s, past its launch and the summary's window start)."""
    from hemob_mj.engine.sim import Protocol
    p = Protocol(kind, speed=8.0, power=30000.0, profile=_v_star)
    duration = 6.0 if kind == "power" else 3.0
    topics = ("/vehicle", "/wheels", "/driveline") + (("/adaptive",) if driveline == "adaptive" else ())
    s, log = _compare_runs(tmp_path, lambda cls: _soil_sim(cls, driveline, p), driveline, duration,
                           topics=topics)
    if kind == "speed":          # V_a* follows the profile's ripple
        v = np.array([m["v_a_star"] for m in log["/vehicle"]])
        assert np.ptp(np.diff(v[50:])) > 0.01 and s["distance"] > 8.0


def _windowed_sim(cls, driveline, protocol, route=False):
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    import tomllib
    v = load_vehicle()
    sc = scenario_from_dict(tomllib.loads((_WINDOWED_ROUTE if route else _WINDOWED).format(base="soil")))
    return cls(v, Terrain(sc, track=v.geometry.track), driveline, protocol)


@pytest.mark.parametrize("driveline,kind", [("conventional", "torque"), ("non-optimized", "speed"),
                                            ("optimized", "speed"), ("lsd", "speed")])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_windowed_course_under_python_instants_on_the_plugin(tmp_path, driveline, kind):
    """A windowed course where the kernel's calls are cut otherwise: the torque protocol
    (T_in(t), a call a step: the window looked at every step) and a V*(t) profile (its Python
    side's instants: a call a control period; the optimized controller then Python's): the
    same window moves at the same times, the kernel's run within 1e-9, every channel (6 s),
    /wheels with a wheel's torque of the message's largest and F_x of k*R_z*|s| (_worst's
    ``scaled``: a wheel's torque of 2.3 N*m at t = 5.66 s is off by 1.1e-8 N*m, on the course
    held whole by 1.5e-8 N*m, the solve's rounding of its large torques)."""
    from hemob_mj.engine.sim import Protocol
    p = (Protocol("torque", profile=_t_in) if kind == "torque"
         else Protocol(kind, speed=8.0, profile=_v_star_ramp))
    s, log = _compare_runs(tmp_path, lambda cls: _windowed_sim(cls, driveline, p), driveline, 6.0,
                           scaled=("/wheels",))
    assert len(s["window_moves"]) >= 1, s


def _v_star_ramp(t: float) -> float:
    """m/s, a V*(t) profile on a windowed course: from 2 m/s at 1.2 m/s^2."""
    return 2.0 + 1.2 * t


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_python_controller_on_a_windowed_course_is_the_kernels(tmp_path):
    """A user's HE-PTU controller (examples/slip_equalizer.py) on a windowed course: the
    kernel's calls a control period each (its Python path), the window looked at at each;
    the same moves, the run within 1e-9, every channel (6 s; /wheels ``scaled``: a wheel's
    torque of 1.2 N*m at t = 5.27 s off by 5e-9 N*m, by 4.7e-9 N*m on the course held whole)."""
    from pathlib import Path
    spec = str(Path(__file__).resolve().parents[1] / "examples" / "slip_equalizer.py") + ":SlipEqualizer"
    s, log = _compare(tmp_path, None, _windowed(tmp_path), 6.0, "--controller", spec, scaled=("/wheels",))
    assert len(s["window_moves"]) >= 2 and len({m["u_hept_cmd"] for m in log["/driveline"]}) > 10


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_dem_route_on_the_plugin_is_the_kernels(tmp_path):
    """A route across a DEM (2 km x 2 km, 30 m cells: tests/test_window.py's, its whole grid
    2.2e8 cells, held as a 40 m x 40 m window; the splines' heights at the window's nodes):
    12 m/s along the diagonal, the window moved twice in 8 s at the same times, the kernel's
    run within 1e-9, every channel."""
    from test_window import _dem, _dem_scenario

    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain
    path = _dem(tmp_path, 2.0)
    v = load_vehicle()
    p = Protocol("speed", 12.0)
    s, log = _compare_runs(tmp_path, lambda cls: cls(v, Terrain(_dem_scenario(path, 2.0),
                                                                track=v.geometry.track), "conventional", p),
                           "conventional", 8.0)
    assert len(s["window_moves"]) >= 2 and s["s_route"] > 60.0, s["window_moves"]


@pytest.mark.kernel       # the plugin held to the kernel
def test_run_steps_on_a_windowed_course_moves_the_window_as_the_kernel(tmp_path):
    """run_steps (the Gymnasium environment's stepping) on a windowed course: the kernel's
    calls a control period each, the window looked at after each (Simulation.run_steps,
    _advance); the plugin's window moves at the same times and its state is the kernel's
    (qpos within 1e-9 of max(|q|, 1)), its maps the window's (6 s, in blocks of 0.5 s); a
    reset takes it home, the plugin's maps and grid origin with it."""
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.plugin.runs import PluginSimulation
    sims = [_windowed_sim(cls, "conventional", Protocol("speed", 6.0), route=True)
            for cls in (Simulation, PluginSimulation)]
    n = round(0.5 / sims[0].dt)
    for _ in range(12):
        for sim in sims:
            sim.run_steps(n)
    a, b = sims
    assert len(a.window_moves) >= 2 and b.window_moves == a.window_moves, (a.window_moves, b.window_moves)
    assert np.abs(a.data.qpos - b.data.qpos).max() <= TOL * max(np.abs(a.data.qpos).max(), 1.0)
    import mujoco
    m = b.model
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "hemob_maps")
    maps = m.numeric_data[m.numeric_adr[i]:m.numeric_adr[i] + m.numeric_size[i]]
    assert np.array_equal(maps, b.terrain._maps.ravel()) and b.terrain.x[0] > a.terrain.home[0]
    for name in ("terrain", "terrain_vis"):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert np.array_equal(m.geom_pos[g], a.model.geom_pos[g]), name
        h = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, name)
        sl = slice(m.hfield_adr[h], m.hfield_adr[h] + m.hfield_nrow[h] * m.hfield_ncol[h])
        assert np.array_equal(m.hfield_data[sl], a.model.hfield_data[sl]), name
    # a reset takes the window home, the plugin's maps and grid origin with it
    from hemob_mj.plugin import layout
    b.reset()
    p = m.numeric_data[m.numeric_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "hemob_params")]:]
    x0 = b.terrain.x[0]
    assert b.window_moves == [] and x0 < a.terrain.x[0] and np.array_equal(maps, b.terrain._maps.ravel())
    assert p[layout("params")["map_x0"][0]] == x0 and p[layout("params")["map_y0"][0]] == b.terrain.y[0]


class Weave:
    """A steering of the user's: a slow weave about the line y = 0, proportional to the
    chassis' offset from it (rad)."""

    uses_terrain = False

    def __init__(self):
        self.calls = 0

    def reset(self):
        self.calls = 0

    def update(self, meas, terrain):
        self.calls += 1
        return Command(steer=0.1 * math.sin(0.8 * meas.t) - 0.05 * meas.y)


class Clutches:
    """A torque-vectoring controller of the user's: the slower rear wheel's clutch against
    the speed difference beyond 0.3 rad/s, the left one also with the steer angle."""

    def __init__(self):
        self.calls = 0

    def reset(self):
        self.calls = 0

    def update(self, meas, steer):
        self.calls += 1
        dw = float(meas.omega[2] - meas.omega[3])
        return 200.0 * max(0.0, -dw - 0.3) + 3000.0 * abs(steer), 200.0 * max(0.0, dw - 0.3)


def _user_sim(cls, driveline, protocol, **kw):
    """A Simulation of class ``cls`` on the soil preset, with fresh objects of the factories
    ``kw`` (``steering=``, ``vectoring=``)."""
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=0, length=120.0), track=v.geometry.track)
    return cls(v, T, driveline, protocol, **{k: f() for k, f in kw.items()})


@pytest.mark.parametrize("driveline", ["conventional", "optimized", "adaptive", "vectoring"])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_steering_of_the_users_on_the_plugin_is_the_kernels(tmp_path, driveline):
    """A Simulation given a steering of the user's (``steering=``): at each control instant
    its angle from the Measurement the kernel's Python path hands it (after the driver, before
    the vectoring and u controllers) onto the two steer servos in the stead of the plugin's
    lane keeping; the built-in controllers and the vectoring law then as the kernel runs them
    (Python's, on that steer angle): the kernel's run within 1e-9, every channel (3 s)."""
    from hemob_mj.engine.sim import Protocol
    p = Protocol("speed", speed=8.0)
    sims = []

    def make(cls):
        sims.append(_user_sim(cls, driveline, p, steering=Weave))
        return sims[-1]

    topics = ("/vehicle", "/wheels", "/driveline") + (("/adaptive",) if driveline == "adaptive" else ())
    s, log = _compare_runs(tmp_path, make, driveline, 3.0, topics=topics)
    steer = np.array([m["steer"] for m in log["/vehicle"]])
    assert np.ptp(steer) > 0.05, "the wheels follow the weave"
    assert sims[0].steering.calls == sims[1].steering.calls > 100
    if driveline == "vectoring":
        assert max(abs(m["diff_torque_delta"][2]) for m in log["/driveline"]) > 1.0, "the clutches engage"


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_steering_of_the_users_on_a_route_is_the_kernels(tmp_path):
    """A steering of the user's on a scenario's [route] (examples/route_s_bend.toml): a
    LaneKeeping of other gains (a subclass: the kernel calls it in Python) along the bends,
    the driver's V* no more than the route's planned speed at the steering's own lead ``a``
    (8 s): the summary, the channels and counts, /vehicle and /tf within 1e-9 (/wheels as
    test_a_plugin_run_on_a_route_is_the_kernels says)."""
    from pathlib import Path

    from hemob_mj.controllers.lane_keeping import LaneKeeping
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.route import Route
    from hemob_mj.physics.terrain import Terrain, load_scenario

    class Mine(LaneKeeping):
        pass

    v = load_vehicle()
    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "route_s_bend.toml")
    p = Protocol("speed", speed=8.0)

    def make(cls):
        T = Terrain(sc, track=v.geometry.track)
        route = Route.of(sc.route, v.geometry.wheelbase, v.steering.max_angle)
        lk = Mine(v.geometry.wheelbase, v.steering.max_angle, k_e=1.6, k_r=0.08, route=route)
        lk.a = 0.8 * v.geometry.wheelbase
        return cls(v, T, "conventional", p, steering=lk)

    s, log = _compare_runs(tmp_path, make, "conventional", 8.0, topics=("/vehicle",))
    assert s["s_route"] > 20.0 and max(abs(m["e_y"]) for m in log["/vehicle"]) > 0.01


class _SlowerSlipYaw(SlipYawVectoring):
    """SlipYawVectoring of other gains as a class of the user's (its own class: the kernel
    calls its update in Python)."""

    def __init__(self, vehicle):
        super().__init__(vehicle, k_slip=500.0, k_yaw=1500.0, band=0.2)


@pytest.mark.parametrize("ctl,kind", [("slip-yaw", "speed"), ("clutches", "speed"), ("clutches", "power"),
                                      ("clutches", "torque")])
@pytest.mark.kernel       # the plugin held to the kernel
def test_a_vectoring_controller_of_the_users_on_the_plugin_is_the_kernels(tmp_path, ctl, kind):
    """A torque-vectoring controller of the user's (``vectoring=``): at each control instant
    its two clutch torques, from the Measurement and steer angle the kernel's Python path
    hands it, clipped to the clutch capacity (Simulation._apply_vectoring), onto the plugin's
    ``tv_left`` and ``tv_right`` actuators in the stead of its slip-yaw law: the kernel's run
    within 1e-9, every channel (3 s; the power protocol 6 s, past its launch and the
    summary's window start; the torque protocol's T_in(t))."""
    from hemob_mj.engine.sim import Protocol
    p = {"speed": Protocol("speed", speed=8.0), "power": Protocol("power", speed=8.0, power=30000.0),
         "torque": Protocol("torque", profile=_t_in)}[kind]
    sims = []

    def make(cls):
        from hemob_mj.inputs.vehicle import load_vehicle
        tv = _SlowerSlipYaw(load_vehicle()) if ctl == "slip-yaw" else Clutches()
        sims.append(_user_sim(cls, "vectoring", p, vectoring=lambda: tv))
        return sims[-1]

    duration = 6.0 if kind == "power" else 3.0
    s, log = _compare_runs(tmp_path, make, "vectoring", duration)
    assert max(abs(m["diff_torque_delta"][2]) for m in log["/driveline"]) > 1.0, "the clutches engage"
    if ctl == "clutches":
        assert sims[0].vectoring.calls == sims[1].vectoring.calls > 100


class _FailsLate(Clutches):
    """Clutches whose torques go NaN from t = 1.2 s: a controller that fails mid-run."""

    def update(self, meas, steer):
        t_l, t_r = super().update(meas, steer)
        return (math.nan, t_r) if meas.t >= 1.2 else (t_l, t_r)


def _failing_run(tmp_path, engine):
    """A run of ``engine`` (kernel or plugin) whose vectoring controller of the user's turns
    non-finite at t = 1.2 s: it stops with ControllerFailed (Simulation._apply_vectoring's),
    no summary.json. Returns (the failure's time, the /vehicle rows logged)."""
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.plugin.runs import PluginSimulation
    p = Protocol("speed", speed=8.0)
    cls = {"kernel": Simulation, "plugin": PluginSimulation}[engine]
    sim = _user_sim(cls, "vectoring", p, vectoring=_FailsLate)
    res = run(sim.v, sim.terrain, sim.driveline, p, 3.0, out_dir=tmp_path / engine, sim=sim)
    assert res.failed is not None and "not finite" in str(res.failed), res.failed
    assert not (tmp_path / engine / "summary.json").exists()
    return res.failed.t, len(read_log(tmp_path / engine / "run.mcap")["/vehicle"])


def test_a_failing_vectoring_controller_stops_the_plugins_run(tmp_path):
    """A vectoring controller of the user's whose torques turn non-finite: the plugin's run
    stops at the control instant it does (t = 1.2 s, within a control period), no
    summary.json, the rows before it logged: the last within a control period of it."""
    from hemob_mj.inputs.vehicle import load_vehicle
    t, rows = _failing_run(tmp_path, "plugin")
    ts = [m["t"] for m in read_log(tmp_path / "plugin" / "run.mcap")["/vehicle"]]
    period = load_vehicle().sim.control_period
    print("failed at", t, rows, ts[-1], period)
    assert abs(t - 1.2) < 0.05 and len(ts) == rows and ts[-1] <= t and t - ts[-1] <= period, (t, ts[-1])


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_failing_vectoring_controller_stops_the_plugins_run_as_the_kernels(tmp_path):
    """Both runs stop at the same instant with ControllerFailed, the same rows logged."""
    got = {engine: _failing_run(tmp_path, engine) for engine in ("kernel", "plugin")}
    print("failed at", got)
    assert got["kernel"] == got["plugin"] and abs(got["plugin"][0] - 1.2) < 0.05, got


def test_what_the_plugin_engine_still_refuses():
    """check_supported: the torque protocol without its T_in(t) raises EngineUnsupported
    naming --engine (as does the reference path: the command line's test below); the torque
    protocol and V*(t) profiles of the speed and power protocols, a moving window, a steering
    and a torque-vectoring controller of the user's do not (their runs above)."""
    from hemob_mj.controllers.lane_keeping import LaneKeeping
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.plugin.runs import EngineUnsupported, check_supported

    class Mine(LaneKeeping):
        pass

    sim = _soil_sim(Simulation, "conventional", Protocol("speed"), length=80.0)
    check_supported(sim)
    for p in (Protocol("torque", profile=_t_in), Protocol("speed", profile=_v_star),
              Protocol("power", power=3e4, profile=_v_star)):
        sim.protocol = p
        check_supported(sim)
    check_supported(_windowed_sim(Simulation, "conventional", Protocol("speed")))
    sim.protocol = Protocol("torque")
    with pytest.raises(EngineUnsupported, match="--engine.*torque protocol"):
        check_supported(sim)
    sim.protocol = Protocol("speed")
    sim.steering = Mine(sim.v.geometry.wheelbase, sim.v.steering.max_angle)
    check_supported(sim)
    tv = _soil_sim(Simulation, "vectoring", Protocol("speed"), length=80.0)
    tv.vectoring, tv.steering = Clutches(), Weave()
    check_supported(tv)


@pytest.mark.parametrize("args,env", [
    (["--driveline", "conventional", "--engine", "gpu"], None),
    (["--driveline", "optimized", "--engine", "plugin"], "1")])
def test_what_the_plugin_engine_cannot_run_is_bad_input(tmp_path, capsys, monkeypatch, args, env):
    """A bad --engine, and what the plugin does not drive (the reference path,
    HEMOB_REFERENCE=1): exit 2, one line naming --engine."""
    word = "--engine"
    if env is not None:
        monkeypatch.setenv("HEMOB_REFERENCE", env)
    code = main(["simulate", *args, "--terrain", "soil", "--duration", "1", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and word in err, err
    assert not (tmp_path / "r" / "run.mcap").exists()


def test_sigterm_finishes_a_plugin_runs_log(tmp_path):
    """SIGTERM stops a plugin run as a kernel run: exit 143, one line with the time, run.mcap
    finished (its index) and logged up to the stop, no summary.json."""
    import os
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "hemob_mj", "simulate", "--driveline", "non-optimized",
                          "--terrain", "soil", "--duration", "40", "--quiet", "--engine", "plugin",
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=tmp_path, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if (out / "run.mcap").exists():
            msgs, _ = read_log(out / "run.mcap", topics=["/vehicle"], with_status=True)
            if len(msgs.get("/vehicle", [])) >= 150:
                break
        time.sleep(0.2)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    line = err.strip().splitlines()
    assert len(line) == 1 and "stopped by SIGTERM at t = " in line[0], err
    t_stop = float(line[0].split("t = ")[1].split(" s")[0])
    log, complete = read_log(out / "run.mcap", with_status=True)
    assert complete and abs(log["/vehicle"][-1]["t"] - t_stop) <= 0.011
    assert not (out / "summary.json").exists()


def test_a_diverging_plugin_run_stops_as_the_kernels(tmp_path):
    """A state gone bad (a NaN velocity: MuJoCo warns and resets its data) stops the plugin's
    run as the kernel's: the result carries SimulationDiverged naming MuJoCo's warning at the
    step it reset after, the log is finished and readable, no summary.json is written."""
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.plugin.runs import PluginSimulation
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=0, length=80.0), track=v.geometry.track)
    p = Protocol("speed", speed=8.0)
    sim = PluginSimulation(v, T, "non-optimized", p)
    sim.run_steps(505)
    sim.data.qvel[0] = math.nan
    res = run(v, T, "non-optimized", p, 2.0, out_dir=tmp_path, sim=sim)
    assert res.diverged is not None and "mjWARN_BADQACC" in str(res.diverged), res.diverged
    # MuJoCo reset the data after the step from 5.05 s (its time fell back): reported there
    assert abs(res.diverged.t - 505 * sim.dt) < 1e-9, res.diverged.t
    log, complete = read_log(tmp_path / "run.mcap", with_status=True)
    assert complete and not (tmp_path / "summary.json").exists()


def _engine_inputs():
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=0, length=80.0), track=v.geometry.track)
    return v, T, Protocol("speed", speed=8.0)


def test_run_takes_the_engine_by_name():
    """hemob_mj.engine.runner.run(engine=...): ``plugin`` builds the PluginSimulation, another
    name is a ValueError naming engine."""
    from hemob_mj.engine.runner import run
    v, T, p = _engine_inputs()
    b = run(v, T, "conventional", p, 1.0, engine="plugin")
    assert b.summary["engine"] == "plugin" and b.diverged is None and b.summary["distance"] > 0.0
    with pytest.raises(ValueError, match="engine"):
        run(v, T, "conventional", p, 1.0, engine="gpu")


@pytest.mark.kernel       # the plugin held to the kernel
def test_run_by_engine_name_gives_the_kernels_run_on_the_plugin():
    """``plugin``'s run has the kernel's summary keys and history type, its run the kernel's."""
    from hemob_mj.engine.runner import run
    v, T, p = _engine_inputs()
    a, b = (run(v, T, "conventional", p, 1.0, engine=e) for e in ("kernel", "plugin"))
    assert type(b.history) is type(a.history) and a.summary.keys() == b.summary.keys()
    assert abs(a.summary["distance"] - b.summary["distance"]) <= TOL * a.summary["distance"]


@pytest.mark.kernel       # the plugin held to the kernel
def test_a_compare_on_the_plugin_is_the_kernels_compare(tmp_path):
    """``hemob compare --engine plugin``: the study's runs (the optimized, conventional and
    non-optimized drivelines, the adaptive one and torque vectoring beside them) each on the
    plugin; summary.csv has the kernel's rows and columns, every numeric column within 1e-9
    (of its magnitude; the wall time and step rate time the run, not the physics), the text
    columns the same; compare.json records the engine given, the default folder names it, and
    each row its run's engine."""
    import csv

    from hemob_mj.apps.cli import compare_out
    csvs = {}
    for engine in ("kernel", "plugin"):
        out = tmp_path / engine
        code = main(["compare", "--terrains", "soil", "--duration", "3", "--adaptive", "--jobs", "1",
                     "--drivelines", "optimized,conventional,non-optimized,vectoring", "--quiet",
                     "--out", str(out), "--engine", engine])
        assert code == 0
        with open(out / "summary.csv", newline="") as fh:
            csvs[engine] = list(csv.DictReader(fh))
        params = json.loads((out / "compare.json").read_text())
        assert params.get("engine") == engine and compare_out(params, []).endswith(f"-{engine}")
        assert {r["engine"] for r in csvs[engine]} == {engine}
    a, b = csvs["kernel"], csvs["plugin"]
    assert len(a) == 5 and [r["driveline"] for r in a] == [r["driveline"] for r in b]
    assert a[0].keys() == b[0].keys()
    worst = 0.0
    for ra, rb in zip(a, b):
        for k, x in ra.items():
            y = rb[k]
            if k in TIMING:
                continue
            try:
                fx, fy = float(x), float(y)
            except ValueError:
                assert x == y, (ra["driveline"], k, x, y)
                continue
            assert math.isnan(fx) == math.isnan(fy), (ra["driveline"], k, x, y)
            if not math.isnan(fx):
                d = abs(fx - fy) / max(abs(fx), 1e-300) if fx != fy else 0.0
                assert d <= TOL, (ra["driveline"], k, x, y)
                worst = max(worst, d)
    print(f"compare summary.csv: worst {worst:.1e}")


def test_a_compare_the_plugin_cannot_run_is_bad_input(tmp_path, capsys, monkeypatch):
    """``compare --engine plugin`` of what the plugin does not drive (the reference path,
    HEMOB_REFERENCE=1): exit 2, one line naming --engine, no summary.csv."""
    monkeypatch.setenv("HEMOB_REFERENCE", "1")
    code = main(["compare", "--terrains", "soil", "--duration", "1", "--jobs", "1", "--quiet",
                 "--drivelines", "conventional", "--out", str(tmp_path / "c"), "--engine", "plugin"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--engine" in err, err
    assert not (tmp_path / "c" / "summary.csv").exists()


def _history_equal(a, b) -> list:
    """The History columns of two runs that differ (bit for bit, NaN equal to NaN)."""
    ra, rb = a.rows, b.rows
    assert ra.keys() == rb.keys()
    bad = []
    for k in ra:
        try:
            x, y = _numbers(ra[k]), _numbers(rb[k])
        except (TypeError, ValueError):           # a column of diagnostics or names
            if ra[k] != rb[k]:
                bad.append(k)
            continue
        if x.shape != y.shape or not np.array_equal(x, y, equal_nan=True):
            bad.append(k)
    return bad


@pytest.mark.parametrize("driveline,windowed", [("optimized", False), ("conventional", True)])
def test_the_plugins_stretches_cut_differently_give_the_same_run_bit_for_bit(tmp_path, driveline, windowed):
    """PluginSimulation.run_rows steps stretches of mj_step(nstep) between the events that need
    Python (instants, rows, the window's looks, checks): cut at every step (stretch_max 1,
    today's loop of one mj_step a step), at 7 steps or not at all, a run's summary (its
    running minima from 5 s and the sum of eta_vmp among it) and every log row are the same,
    bit for bit (6 s: past the minima's start; the built-in optimized controller in the plugin
    on the course held whole, and a moving window)."""
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.plugin.runs import PluginSimulation
    v = load_vehicle()
    if windowed:
        from hemob_mj.physics.terrain import load_scenario
        T = Terrain(load_scenario(_windowed(tmp_path)), track=v.geometry.track)
    else:
        T = Terrain(preset_scenario("soil", seed=0, length=80.0), track=v.geometry.track)
    p = Protocol("speed", speed=8.0)
    runs = []
    for cut in (1, 7, None):
        sim = PluginSimulation(v, T, driveline, p)
        sim.stretch_max = cut
        runs.append(run(v, T, driveline, p, 6.0, sim=sim))
    (a, *others) = runs
    s = {k: x for k, x in a.summary.items() if k not in TIMING}
    assert math.isfinite(s["min_wmi"]) and math.isfinite(s["min_vmi"]) and s["window_from"] == 5.0
    assert len(a.history) == 600 and (not windowed or len(s["window_moves"]) >= 1)
    for b in others:
        assert {k: x for k, x in b.summary.items() if k not in TIMING} == s
        assert _history_equal(a.history, b.history) == []


def test_the_plugins_running_minima_and_eta_sum_are_the_kernels_operations_on_each_step():
    """The plugin's state min_wmi, min_vmi and eta_sum (the kernel's S_MINWMI, S_MINVMI,
    S_ETASUM, committed in advance) over 6000 steps of one mj_step each: exactly the kernel's
    operations (kernel.stage_indices_and_integrals) on each step's outputs, in order: the sum
    of the finite eta_vmp, and from the steps ending at t >= MEAN_FROM (the time after the
    step) the minima of min(min(a, b), min(c, d)) of the 4 wheels' WMI and of the VMI, with
    Python's (and numba's) min; inf before."""
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.engine.task import MEAN_FROM
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.plugin import layout
    from hemob_mj.plugin.runs import PluginSimulation
    import mujoco
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=0, length=80.0), track=v.geometry.track)
    sim = PluginSimulation(v, T, "non-optimized", Protocol("speed", speed=8.0))
    sim.run_steps(20)                  # the driver's first instant set the controls
    m, d = sim.model, sim.data
    st, out = layout("state"), layout("outputs")
    hem = int(m.sensor("hemob").adr[0])
    at = lambda name: d.plugin_state[st[name][0]]
    assert at("min_wmi") == at("min_vmi") == math.inf
    wmin, vmin, eta = math.inf, math.inf, float(at("eta_sum"))
    late = 0
    for _ in range(6000):
        mujoco.mj_step(m, d)
        w = d.sensordata[hem + out["wmi"][0]:][:4].tolist()
        vmi, e = float(d.sensordata[hem + out["vmi"][0]]), float(d.sensordata[hem + out["eta_vmp"][0]])
        if math.isfinite(e):
            eta += e
        if d.time >= MEAN_FROM:
            late += 1
            wmin = min(wmin, min(min(w[0], w[1]), min(w[2], w[3])))
            vmin = min(vmin, vmi)
        assert (at("min_wmi"), at("min_vmi"), at("eta_sum")) == (wmin, vmin, eta), d.time
    assert late > 500 and math.isfinite(wmin) and math.isfinite(vmin)


def _unstable_inputs(tmp_path):
    """A 0.1 s timestep with control and log periods of 0.4 s, on the soil preset."""
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import default_path, load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    text = default_path().read_text()
    for key, val in (("timestep", "0.1"), ("control_period", "0.4"), ("log_period", "0.4")):
        text = "\n".join(f"{key} = {val}" if ln.startswith(f"{key} =") else ln for ln in text.splitlines())
    (tmp_path / "unstable.toml").write_text(text)
    v = load_vehicle(tmp_path / "unstable.toml")
    T = Terrain(preset_scenario("soil", seed=0, length=80.0), track=v.geometry.track)
    return v, T, Protocol("speed", speed=8.0)


def _unstable_plugin_runs(tmp_path):
    """The plugin's runs of _unstable_inputs, one mj_step a step (stretch_max 1) and in
    stretches of mj_step(nstep)."""
    from hemob_mj.engine.runner import run
    from hemob_mj.plugin.runs import PluginSimulation
    v, T, p = _unstable_inputs(tmp_path)
    res = []
    for cut in (1, None):
        sim = PluginSimulation(v, T, "conventional", p)
        sim.stretch_max = cut
        res.append(run(v, T, "conventional", p, 5.0, sim=sim))
    return res


@pytest.mark.filterwarnings("ignore:MuJoCo:RuntimeWarning")
def test_a_bad_step_inside_a_stretch_is_reported_at_its_time(tmp_path):
    """A 0.1 s timestep diverges (MuJoCo resets its data after the step from t = 1.1 s: its
    time falls back); with control and log periods of 0.4 s that step lies inside a stretch
    of mj_step(nstep) (steps 9 to 11, its third): the plugin's run finds it there (stepping
    the stretch again one step at a time) and reports the time it reports with one mj_step a
    step, the same rows before it and none from a state after the reset."""
    one, cut = _unstable_plugin_runs(tmp_path)
    assert one.diverged is not None, one
    bad = round(one.diverged.t / 0.1)             # the step MuJoCo reset after
    assert bad % 4 not in (0, 1), "inside a stretch, not its first step"
    for r in (one, cut):
        assert r.diverged is not None and "mjWARN_BADQACC" in str(r.diverged), r.diverged
        assert r.diverged.t == one.diverged.t
        assert len(r.history) == 3 and r.history["t"][-1] < r.diverged.t
    assert _history_equal(one.history, cut.history) == []


@pytest.mark.kernel       # the plugin held to the kernel
@pytest.mark.filterwarnings("ignore:MuJoCo:RuntimeWarning")
def test_a_bad_step_inside_a_stretch_is_reported_at_its_time_as_the_kernels(tmp_path):
    """The kernel's run of the same inputs diverges at the same time, after as many rows."""
    from hemob_mj.engine.runner import run
    v, T, p = _unstable_inputs(tmp_path)
    k = run(v, T, "conventional", p, 5.0, engine="kernel")
    assert k.diverged is not None, k
    for r in _unstable_plugin_runs(tmp_path):
        assert r.diverged is not None and r.diverged.t == k.diverged.t
        assert len(r.history) == len(k.history) == 3
