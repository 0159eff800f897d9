"""hemob's own runs driven by the engine plugin (`hemob simulate`, hemob_mj.engine.runner.run):
MuJoCo's mj_step alone carries the physics, Python orchestrates (a user's controllers once a
control period, the log rows, the moving window), and the run writes summary.json and
run.mcap. Held here: what a run's log and summary hold (one row a log period on every
channel, the stops and their rows, the summary's fields), the closed forms a run keeps (the
power protocol's P*, the power unit's limit), the controllers at work, and reruns bit for bit
however the plugin's stretches of steps are cut. (The plugin's laws are held to the Python
laws in test_plugin_laws.py and test_plugin_controllers.py.)"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hemob_mj.apps.cli import main
from hemob_mj.controllers.base import Command
from hemob_mj.controllers.vectoring import SlipYawVectoring
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.io.log import read_log

pytestmark = pytest.mark.slow       # whole runs through the command line and the log

# the summary's fields that time the run, not the physics
TIMING = {"wall_time", "steps_per_second"}
# the channels with one message a log row
ROWS = ("/vehicle", "/wheels", "/driveline", "/tf")
P_STAR = 30000.0          # W, the power protocol's P* of these runs (--power 30000)


def _simulate(tmp_path, driveline, terrain, duration, *extra, stopped=False):
    """``hemob simulate --engine plugin``: its summary.json and run.mcap, checked (_checked)."""
    out = tmp_path / "plugin"
    dl = ["--driveline", driveline] if driveline is not None else []
    code = main(["simulate", *dl, "--terrain", str(terrain), "--duration", str(duration),
                 "--out", str(out), "--quiet", "--engine", "plugin", *extra])
    assert code == 0
    return _checked(out, duration, stopped)


def _run(tmp_path, sim, duration):
    """hemob_mj.engine.runner.run of a Simulation (the plugin's) the command line does not make
    (a torque protocol, a V*(t) profile, a user's steering or vectoring): its folder, checked."""
    from hemob_mj.engine.runner import run
    assert sim.engine == "plugin"
    run(sim.v, sim.terrain, sim.driveline, sim.protocol, duration, out_dir=tmp_path / "plugin", sim=sim)
    return _checked(tmp_path / "plugin", duration)


def _checked(out, duration, stopped=False):
    """A finished plugin run's folder: summary.json names the plugin, its duration, distance,
    means and energy in finite; run.mcap complete (its index) with one /vehicle, /wheels,
    /driveline and /tf message a log row, at the log period's times from t = 0, the last
    within a log period before the summary's duration: the run's whole duration (as many
    rows as log periods in it) unless ``stopped`` early."""
    s = json.loads((out / "summary.json").read_text())
    log, complete = read_log(out / "run.mcap", with_status=True)
    assert complete and s["engine"] == "plugin"
    for k in ("duration", "distance", "mean_v_x", "mean_eta_vmp", "mean_vmi", "energy_in"):
        assert isinstance(s[k], float) and math.isfinite(s[k]), (k, s[k])
    period = load_vehicle().sim.log_period
    n = len(log["/vehicle"])
    assert {t: len(log[t]) for t in ROWS} == dict.fromkeys(ROWS, n)
    t = np.array([m["t"] for m in log["/vehicle"]])
    assert np.allclose(t, period * np.arange(n), rtol=0.0, atol=1e-9)
    assert 0.0 <= s["duration"] - t[-1] <= period + 1e-9, (s["duration"], t[-1])
    if not stopped:
        assert abs(s["duration"] - duration) < 1e-9 and n == round(duration / period), (s["duration"], n)
    return s, log


def _numbers(x):
    return np.asarray([math.nan if v is None else v for v in np.ravel(np.asarray(x, dtype=object))], float)


def _holds_p_star(log, p_star=P_STAR):
    """The power protocol: the launch's governor within P* until the ramp time, then the power
    unit at P* itself, T_in*omega_0 = P* (/vehicle's p_in) to rounding."""
    ramp = load_vehicle().power_unit.ramp_time
    t = np.array([m["t"] for m in log["/vehicle"]])
    p = np.array([m["p_in"] for m in log["/vehicle"]])
    assert np.all(np.abs(p[t < ramp]) <= p_star * (1 + 1e-12)), np.abs(p[t < ramp]).max()
    late = t > ramp + 0.01
    assert late.sum() > 100 and np.allclose(p[late], p_star, rtol=1e-12, atol=0.0), np.abs(p[late] - p_star).max()


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "lsd", "part-time", "locked", "torsen"])
def test_a_plugin_run_on_soil(tmp_path, driveline):
    """The soil preset, the speed protocol, 3 s from rest (the driver's ramp, the governor,
    lane keeping; the HE-PTU at its fixed ratio; the clutch-pack differentials slipping): a
    whole run's log and summary, the driveline named on both, the vehicle under way."""
    s, log = _simulate(tmp_path, driveline, "soil", 3.0)
    assert s["driveline"] == driveline and {m["driveline"] for m in log["/driveline"]} == {driveline}
    assert s["distance"] > 5.0


def test_a_plugin_run_of_the_power_protocol_holds_p_star(tmp_path):
    """The power protocol past its launch (6 s: the governor within P* until the ramp time,
    then P* itself) and past the summary's window start (5 s: its minima over every physics
    step from there)."""
    s, log = _simulate(tmp_path, "non-optimized", "soil", 6.0, "--power", "30000")
    assert s["window_from"] == 5.0 and math.isfinite(s["min_wmi"]) and math.isfinite(s["min_vmi"])
    _holds_p_star(log)


def test_a_python_controller_drives_a_plugin_run(tmp_path):
    """A user's HE-PTU controller (--controller FILE.py:Class) once a control period, on the
    Measurement built from the plugin's sensors, outputs and the instant's force demand: its
    u commands move the ratio through the run (6 s: past the window start)."""
    from pathlib import Path
    spec = str(Path(__file__).resolve().parents[1] / "examples" / "slip_equalizer.py") + ":SlipEqualizer"
    s, log = _simulate(tmp_path, None, "soil", 6.0, "--controller", spec)
    cmds = {m["u_hept_cmd"] for m in log["/driveline"]}
    assert len(cmds) > 10, "the controller moves u"
    assert s["window_from"] == 5.0


@pytest.mark.parametrize("driveline", ["conventional", "optimized"])
def test_a_plugin_run_on_bekker_wong_soil(tmp_path, driveline):
    """A course of LETE sand (the Bekker-Wong law, its ruts), 3 s: the wheels sink (/wheels'
    sinkage); the optimized controller (its oracle: the law's mu_px and k at each wheel)
    moves u."""
    toml = tmp_path / "lete.toml"
    toml.write_text('name = "lete"\nbase = "soil"\nlength = 60.0\n[soil]\nlaw = "bekker-wong"\n'
                    'preset = "lete-sand"\n')
    s, log = _simulate(tmp_path, driveline, toml, 3.0)
    assert max(max(m["sinkage"]) for m in log["/wheels"]) > 0.01, "the wheels sink"
    if driveline == "optimized":
        assert len({m["u_hept_cmd"] for m in log["/driveline"]}) > 1, "the controller moves u"


def test_a_plugin_run_on_a_route(tmp_path):
    """A scenario's [route] (examples/route_s_bend.toml): lane keeping along its bends, V*
    capped by its planned speed, the arc length and cross-track error each row (8 s)."""
    from pathlib import Path
    toml = Path(__file__).resolve().parents[1] / "examples" / "route_s_bend.toml"
    s, log = _simulate(tmp_path, "conventional", toml, 8.0)
    assert s["s_route"] > 20.0 and max(abs(m["e_y"]) for m in log["/vehicle"]) > 0.01
    s_route = np.array([m["s_route"] for m in log["/vehicle"]])
    assert np.all(np.diff(s_route[100:]) > 0.0), "the arc length grows along the route"


def test_the_course_end_stops_a_plugin_run(tmp_path):
    """A course too short for the run: the course end's stop rule ends it early, the summary's
    note naming the course's end at its duration, the log complete up to the stop (the rows
    before it on every channel)."""
    toml = tmp_path / "short.toml"
    toml.write_text('name = "short"\nbase = "soil"\nlength = 24.0\n')
    s, log = _simulate(tmp_path, "conventional", toml, 10.0, stopped=True)
    assert s["duration"] < 9.0 and len(log["/vehicle"]) < 900, s["duration"]
    assert "end of the course" in s["note"] and f"t = {s['duration']:.2f} s" in s["note"], s["note"]


@pytest.mark.parametrize("driveline", ["optimized", "adaptive", "vectoring"])
def test_the_plugins_own_controllers_at_work(tmp_path, driveline):
    """The built-in optimized and adaptive HE-PTU controllers and the torque-vectoring rear
    axle's slip-yaw law run inside the plugin (at the driver's instants; the Python ones not
    called), 3 s on soil: the controllers move u within [u_lock, u_max], the clutches engage;
    /adaptive's estimates and choice a row each."""
    s, log = _simulate(tmp_path, driveline, "soil", 3.0)
    dl = load_vehicle().driveline
    if driveline == "vectoring":
        assert max(abs(m["diff_torque_delta"][2]) for m in log["/driveline"]) > 1.0, "the clutches engage"
    else:
        cmds = {m["u_hept_cmd"] for m in log["/driveline"]}
        assert len(cmds) > 1 and all(dl.u_lock <= u <= dl.u_max for u in cmds), cmds
    if driveline == "adaptive":
        assert len(log["/adaptive"]) == len(log["/vehicle"])


@pytest.mark.parametrize("driveline", ["optimized", "adaptive", "vectoring"])
def test_the_plugins_own_controllers_under_the_power_protocol(tmp_path, driveline):
    """The same under the power protocol (the controllers' power rule: the least slip and
    brake loss; 6 s, past the summary's window start): P* held past the launch, the
    controllers at work."""
    s, log = _simulate(tmp_path, driveline, "soil", 6.0, "--power", "30000")
    assert s["window_from"] == 5.0
    _holds_p_star(log)
    if driveline == "vectoring":
        assert max(abs(m["diff_torque_delta"][2]) for m in log["/driveline"]) > 1.0, "the clutches engage"
    else:
        assert len({m["u_hept_cmd"] for m in log["/driveline"]}) > 1, "the controller moves u"


def _rolling(tmp_path, v0: float):
    toml = tmp_path / "rolling.toml"
    toml.write_text(f'name = "rolling"\nbase = "soil"\nlength = 80.0\nstart_speed = {v0!r}\n')
    return toml


@pytest.mark.parametrize("driveline,extra", [("non-optimized", ()), ("lsd", ()), ("optimized", ()),
                                             ("vectoring", ()), ("non-optimized", ("--power", "30000"))])
def test_a_rolling_start_on_the_plugin(tmp_path, driveline, extra):
    """A scenario's start_speed (4 m/s): the scene's rolling state (the chassis and the
    wheels' speeds, the shafts' of the gear equalities), the governor's integral at the
    holding torque (Simulation.reset, into the plugin's plugin_state at the start), V*
    ramping from 4 m/s to the command's 8 m/s (3 s; the power protocol 6 s, P* past its
    launch). The vehicle is driven from the first row."""
    duration = 6.0 if extra else 3.0
    s, log = _simulate(tmp_path, driveline, _rolling(tmp_path, 4.0), duration, *extra)
    first = log["/vehicle"][0]
    assert abs(first["v_x"] - 4.0) < 0.05 and first["t_in"] > 50.0, first
    assert s["distance"] > 4.0 * duration
    if extra:
        _holds_p_star(log)


@pytest.mark.parametrize("driveline", ["non-optimized", "lsd", "optimized"])
def test_a_rolling_start_at_the_command_speed_on_the_plugin(tmp_path, driveline):
    """A sweep's and an area map's start: rolling at the command speed (8 m/s, V* constant
    from t = 0), 3 s: at it from the first row, and held (the distance)."""
    s, log = _simulate(tmp_path, driveline, _rolling(tmp_path, 8.0), 3.0)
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
def test_a_windowed_course_on_the_plugin(tmp_path, driveline, duration, extra):
    """A course on soil held as a moving window (20 m x 20 m): the plugin's steps cut where the
    window is looked at (WindowMixin._entry, _window_steps) and the window moved between them
    (Terrain.recentre, the heightfields, the plugin's maps and grid origin): summary.json's
    ``window_moves``, the run's rows on every channel across them."""
    s, log = _simulate(tmp_path, driveline, _windowed(tmp_path), duration, *extra)
    assert len(s["window_moves"]) >= (2 if duration > 6.0 else 1) and s["distance"] > 20.0, s["window_moves"]
    assert s["window_moves"] == sorted(s["window_moves"]) and 0.0 < s["window_moves"][0] < duration
    if extra:
        _holds_p_star(log)


def test_a_windowed_route_on_the_plugin(tmp_path):
    """A route on a windowed terrain (the window moved along x and y, six times in 12 s)."""
    s, log = _simulate(tmp_path, "conventional", _windowed(tmp_path, route=True), 12.0)
    moves = s["window_moves"]
    assert len(moves) >= 5 and s["s_route"] > 55.0, moves
    assert max(m["y"] for m in log["/vehicle"]) > 5.0, "the route turns: the window moves along y"


_SAND = ('[[patch]]\nshape = "rectangle"\nx0 = 30.0\nx1 = 38.0\ny0 = -3.0\ny1 = 3.0\n'
         'soil = "lete-sand"\n')


def test_a_windowed_course_carries_its_sand_patch_on_the_plugin(tmp_path):
    """A Bekker-Wong sand patch on a windowed terrain (the window's 5th map, the soil patches'
    index, moved with it; the ruts in world coordinates): the wheels sink in the sand, and
    the window moves before and after it (9 s; the course's soil ground Eq. 15 elsewhere)."""
    s, log = _simulate(tmp_path, "conventional", _windowed(tmp_path, "soil", _SAND), 9.0)
    sink = [max(m["sinkage"]) for m in log["/wheels"]]
    assert max(sink) > 0.01, "the wheels sink in the sand"
    t_sand = [m["t"] for m, z in zip(log["/vehicle"], sink) if z > 0.0]
    moves = s["window_moves"]
    assert any(t < t_sand[0] for t in moves) and any(t > t_sand[-1] for t in moves), (moves, t_sand[0])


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
def test_the_torque_protocol_on_the_plugin(tmp_path, driveline):
    """Protocol("torque", profile=T_in(t)): T_in(t) at each physics step's time onto the
    plugin's torque actuator, limited by the power unit; lane keeping and the force demand at
    the instants (no driver); the optimized controller (Python's instants: its u command onto
    u_hept) and the slip-yaw law (the plugin's) with it (3 s): T_in follows its ripple, within
    the power unit's T_max."""
    from hemob_mj.engine.sim import Protocol, Simulation
    p = Protocol("torque", profile=_t_in)
    s, log = _run(tmp_path, _soil_sim(Simulation, driveline, p), 3.0)
    assert s["distance"] > 3.0
    t_in = np.array([m["t_in"] for m in log["/vehicle"]])
    assert np.ptp(t_in[100:]) > 100.0, "T_in follows its ripple"
    assert np.all(np.abs(t_in) <= load_vehicle().power_unit.torque_max)


@pytest.mark.parametrize("driveline,kind", [("conventional", "speed"), ("lsd", "speed"),
                                            ("optimized", "speed"), ("adaptive", "speed"), ("vectoring", "speed"),
                                            ("non-optimized", "power"), ("optimized", "power")])
def test_a_v_star_profile_on_the_plugin(tmp_path, driveline, kind):
    """Protocol(kind, profile=V*(t)): V*(t) at each control instant onto the plugin's v_star
    actuator, which the driver takes in the stead of its ramp (omega_0* = V*/r_a*^0, its
    acceleration in the force demand; the power protocol's launch under the governor until
    the ramp time, then P*); the built-in controllers with a profile (the plugin's, /adaptive
    its diagnostics): 3 s, V_a* following the profile's ripple; the power protocol 6 s, past
    its launch (P* held) and the summary's window start."""
    from hemob_mj.engine.sim import Protocol, Simulation
    p = Protocol(kind, speed=8.0, power=P_STAR, profile=_v_star)
    duration = 6.0 if kind == "power" else 3.0
    s, log = _run(tmp_path, _soil_sim(Simulation, driveline, p), duration)
    if kind == "speed":          # V_a* follows the profile's ripple
        v = np.array([m["v_a_star"] for m in log["/vehicle"]])
        assert np.ptp(np.diff(v[50:])) > 0.01 and s["distance"] > 8.0
    else:
        assert s["window_from"] == 5.0
        _holds_p_star(log)
    if driveline == "adaptive":
        assert len(log["/adaptive"]) == len(log["/vehicle"])


def _windowed_sim(cls, driveline, protocol, route=False):
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    import tomllib
    v = load_vehicle()
    sc = scenario_from_dict(tomllib.loads((_WINDOWED_ROUTE if route else _WINDOWED).format(base="soil")))
    return cls(v, Terrain(sc, track=v.geometry.track), driveline, protocol)


@pytest.mark.parametrize("driveline,kind", [("conventional", "torque"), ("non-optimized", "speed"),
                                            ("optimized", "speed"), ("lsd", "speed")])
def test_a_windowed_course_under_python_instants_on_the_plugin(tmp_path, driveline, kind):
    """A windowed course where the plugin's steps are cut otherwise: the torque protocol
    (T_in(t), a stretch a step: the window looked at every step) and a V*(t) profile (its
    Python side's instants: a stretch a control period; the optimized controller then
    Python's): the window moves (6 s), the rows on every channel across it."""
    from hemob_mj.engine.sim import Protocol, Simulation
    p = (Protocol("torque", profile=_t_in) if kind == "torque"
         else Protocol(kind, speed=8.0, profile=_v_star_ramp))
    s, log = _run(tmp_path, _windowed_sim(Simulation, driveline, p), 6.0)
    assert len(s["window_moves"]) >= 1, s


def _v_star_ramp(t: float) -> float:
    """m/s, a V*(t) profile on a windowed course: from 2 m/s at 1.2 m/s^2."""
    return 2.0 + 1.2 * t


def test_a_python_controller_on_a_windowed_course(tmp_path):
    """A user's HE-PTU controller (examples/slip_equalizer.py) on a windowed course: the
    plugin's stretches a control period each (its instants Python's), the window looked at
    at each: it moves, and the controller moves u (6 s)."""
    from pathlib import Path
    spec = str(Path(__file__).resolve().parents[1] / "examples" / "slip_equalizer.py") + ":SlipEqualizer"
    s, log = _simulate(tmp_path, None, _windowed(tmp_path), 6.0, "--controller", spec)
    assert len(s["window_moves"]) >= 2 and len({m["u_hept_cmd"] for m in log["/driveline"]}) > 10


def test_a_dem_route_on_the_plugin(tmp_path):
    """A route across a DEM (2 km x 2 km, 30 m cells: tests/test_window.py's, its whole grid
    2.2e8 cells, held as a 40 m x 40 m window; the splines' heights at the window's nodes):
    12 m/s along the diagonal, the window moved twice in 8 s."""
    from test_window import _dem, _dem_scenario

    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.physics.terrain import Terrain
    path = _dem(tmp_path, 2.0)
    v = load_vehicle()
    sim = Simulation(v, Terrain(_dem_scenario(path, 2.0), track=v.geometry.track), "conventional",
                     Protocol("speed", 12.0))
    s, log = _run(tmp_path, sim, 8.0)
    assert len(s["window_moves"]) >= 2 and s["s_route"] > 60.0, s["window_moves"]


def test_run_steps_on_a_windowed_course_moves_the_window(tmp_path):
    """run_steps (the Gymnasium environment's stepping) on a windowed route, in blocks of
    0.5 s or in one call of 6 s: the window is looked at every control period either way, so
    it moves at the same times and the state is the same, bit for bit; the plugin's maps are
    the window's, the heightfield the terrain's (Terrain.hfield) at its moved origin; a reset
    takes it home, the plugin's maps and grid origin with it."""
    import mujoco

    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.plugin import layout
    sims = [_windowed_sim(Simulation, "conventional", Protocol("speed", 6.0), route=True) for _ in range(2)]
    n = round(0.5 / sims[0].dt)
    for _ in range(12):
        sims[0].run_steps(n)
    sims[1].run_steps(12 * n)
    a, b = sims
    assert b.engine == "plugin" and b.step_count == a.step_count == 12 * n
    assert len(a.window_moves) >= 2 and b.window_moves == a.window_moves, (a.window_moves, b.window_moves)
    assert np.array_equal(a.data.qpos, b.data.qpos) and np.array_equal(a.data.plugin_state, b.data.plugin_state)
    m = b.model
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "hemob_maps")
    maps = m.numeric_data[m.numeric_adr[i]:m.numeric_adr[i] + m.numeric_size[i]]
    assert np.array_equal(maps, b.terrain._maps.ravel()) and b.terrain.x[0] > b.terrain.home[0]
    h, lo, _ = b.terrain.hfield()
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "terrain")
    hf = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, "terrain")
    assert np.array_equal(m.hfield_data[m.hfield_adr[hf]:m.hfield_adr[hf] + h.size], h.ravel())
    size = m.hfield_size[hf]
    assert np.allclose(m.geom_pos[g], [b.terrain.x[0] + size[0], b.terrain.y[0] + size[1], lo], rtol=0.0, atol=1e-12)
    for name in ("terrain", "terrain_vis"):      # both plugins' models moved alike
        gi = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        hi = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, name)
        sl = slice(m.hfield_adr[hi], m.hfield_adr[hi] + m.hfield_nrow[hi] * m.hfield_ncol[hi])
        assert np.array_equal(m.geom_pos[gi], a.model.geom_pos[gi]), name
        assert np.array_equal(m.hfield_data[sl], a.model.hfield_data[sl]), name
    # a reset takes the window home, the plugin's maps and grid origin with it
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
def test_a_steering_of_the_users_on_the_plugin(tmp_path, driveline):
    """A Simulation given a steering of the user's (``steering=``): at each control instant
    its angle from the Measurement (after the driver, before the vectoring and u
    controllers) onto the two steer servos in the stead of the plugin's lane keeping, once
    an instant (3 s: 150 calls); the built-in controllers and the vectoring law then
    Python's, on that steer angle: the wheels follow the weave, the clutches engage."""
    from hemob_mj.engine.sim import Protocol, Simulation
    sim = _user_sim(Simulation, driveline, Protocol("speed", speed=8.0), steering=Weave)
    assert not sim.instants_compiled
    s, log = _run(tmp_path, sim, 3.0)
    steer = np.array([m["steer"] for m in log["/vehicle"]])
    assert np.ptp(steer) > 0.05, "the wheels follow the weave"
    assert sim.steering.calls == round(3.0 / sim.v.sim.control_period), sim.steering.calls
    if driveline == "vectoring":
        assert max(abs(m["diff_torque_delta"][2]) for m in log["/driveline"]) > 1.0, "the clutches engage"


def test_a_steering_of_the_users_on_a_route(tmp_path):
    """A steering of the user's on a scenario's [route] (examples/route_s_bend.toml): a
    LaneKeeping of other gains (a subclass: called in Python) along the bends, the driver's
    V* no more than the route's planned speed at the steering's own lead ``a`` (8 s): the arc
    length and cross-track error along it."""
    from pathlib import Path

    from hemob_mj.controllers.lane_keeping import LaneKeeping
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.physics.route import Route
    from hemob_mj.physics.terrain import Terrain, load_scenario

    class Mine(LaneKeeping):
        pass

    v = load_vehicle()
    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "route_s_bend.toml")
    T = Terrain(sc, track=v.geometry.track)
    route = Route.of(sc.route, v.geometry.wheelbase, v.steering.max_angle)
    lk = Mine(v.geometry.wheelbase, v.steering.max_angle, k_e=1.6, k_r=0.08, route=route)
    lk.a = 0.8 * v.geometry.wheelbase
    s, log = _run(tmp_path, Simulation(v, T, "conventional", Protocol("speed", speed=8.0), steering=lk), 8.0)
    assert s["s_route"] > 20.0 and max(abs(m["e_y"]) for m in log["/vehicle"]) > 0.01


class _SlowerSlipYaw(SlipYawVectoring):
    """SlipYawVectoring of other gains as a class of the user's (its own class: its update
    called in Python)."""

    def __init__(self, vehicle):
        super().__init__(vehicle, k_slip=500.0, k_yaw=1500.0, band=0.2)


@pytest.mark.parametrize("ctl,kind", [("slip-yaw", "speed"), ("clutches", "speed"), ("clutches", "power"),
                                      ("clutches", "torque")])
def test_a_vectoring_controller_of_the_users_on_the_plugin(tmp_path, ctl, kind):
    """A torque-vectoring controller of the user's (``vectoring=``): at each control instant
    (once an instant) its two clutch torques, from the Measurement and steer angle, clipped
    to the clutch capacity (Simulation._apply_vectoring), onto the plugin's ``tv_left`` and
    ``tv_right`` actuators in the stead of its slip-yaw law: the clutches engage (3 s; the
    power protocol 6 s, past its launch and the summary's window start; the torque
    protocol's T_in(t))."""
    from hemob_mj.engine.sim import Protocol, Simulation
    p = {"speed": Protocol("speed", speed=8.0), "power": Protocol("power", speed=8.0, power=P_STAR),
         "torque": Protocol("torque", profile=_t_in)}[kind]
    tv = _SlowerSlipYaw(load_vehicle()) if ctl == "slip-yaw" else Clutches()
    sim = _user_sim(Simulation, "vectoring", p, vectoring=lambda: tv)
    duration = 6.0 if kind == "power" else 3.0
    s, log = _run(tmp_path, sim, duration)
    assert max(abs(m["diff_torque_delta"][2]) for m in log["/driveline"]) > 1.0, "the clutches engage"
    if ctl == "clutches":
        assert sim.vectoring.calls == round(duration / sim.v.sim.control_period), sim.vectoring.calls
    if kind == "power":
        _holds_p_star(log)


class _FailsLate(Clutches):
    """Clutches whose torques go NaN from t = 1.2 s: a controller that fails mid-run."""

    def update(self, meas, steer):
        t_l, t_r = super().update(meas, steer)
        return (math.nan, t_r) if meas.t >= 1.2 else (t_l, t_r)


def _failing_run(tmp_path):
    """A plugin run whose vectoring controller of the user's turns non-finite at t = 1.2 s: it
    stops with ControllerFailed (Simulation._apply_vectoring's), no summary.json. Returns
    (the failure's time, the /vehicle rows logged)."""
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol, Simulation
    p = Protocol("speed", speed=8.0)
    sim = _user_sim(Simulation, "vectoring", p, vectoring=_FailsLate)
    res = run(sim.v, sim.terrain, sim.driveline, p, 3.0, out_dir=tmp_path / "plugin", sim=sim)
    assert res.failed is not None and "not finite" in str(res.failed), res.failed
    assert not (tmp_path / "plugin" / "summary.json").exists()
    return res.failed.t, len(read_log(tmp_path / "plugin" / "run.mcap")["/vehicle"])


def test_a_failing_vectoring_controller_stops_the_plugins_run(tmp_path):
    """A vectoring controller of the user's whose torques turn non-finite: the plugin's run
    stops at the control instant it does (t = 1.2 s, within a control period), no
    summary.json, the rows before it logged: the last within a control period of it."""
    from hemob_mj.inputs.vehicle import load_vehicle
    t, rows = _failing_run(tmp_path)
    ts = [m["t"] for m in read_log(tmp_path / "plugin" / "run.mcap")["/vehicle"]]
    period = load_vehicle().sim.control_period
    print("failed at", t, rows, ts[-1], period)
    assert abs(t - 1.2) < 0.05 and len(ts) == rows and ts[-1] <= t and t - ts[-1] <= period, (t, ts[-1])


def test_what_the_plugin_engine_runs_and_refuses(monkeypatch):
    """check_supported (at every Simulation's construction, the plugin's): the torque protocol
    with or without its T_in(t) (without: T_in = 0, the vehicle left at rest), V*(t) profiles
    of the speed and power protocols, a moving window, a steering and a torque-vectoring
    controller of the user's run; the Python control path (the tests' numpy reference,
    HEMOB_REFERENCE=1) is refused, EngineUnsupported naming --engine (the command line's
    test below)."""
    from hemob_mj.controllers.lane_keeping import LaneKeeping
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.plugin.runs import EngineUnsupported, check_supported

    class Mine(LaneKeeping):
        pass

    sim = _soil_sim(Simulation, "conventional", Protocol("speed"), length=80.0)
    check_supported(sim)
    for p in (Protocol("torque", profile=_t_in), Protocol("speed", profile=_v_star),
              Protocol("power", power=3e4, profile=_v_star), Protocol("torque")):
        sim.protocol = p
        check_supported(sim)
    check_supported(_windowed_sim(Simulation, "conventional", Protocol("speed")))
    sim.protocol = Protocol("speed")
    sim.steering = Mine(sim.v.geometry.wheelbase, sim.v.steering.max_angle)
    check_supported(sim)
    tv = _soil_sim(Simulation, "vectoring", Protocol("speed"), length=80.0)
    tv.vectoring, tv.steering = Clutches(), Weave()
    check_supported(tv)
    idle = _soil_sim(Simulation, "conventional", Protocol("torque"), length=80.0)
    x0 = float(idle.data.qpos[0])
    idle.run_steps(500)
    assert idle.out["t_in"] == 0.0 and abs(idle.data.qpos[0] - x0) < 0.1
    monkeypatch.setenv("HEMOB_REFERENCE", "1")
    with pytest.raises(EngineUnsupported, match="--engine"):
        _soil_sim(Simulation, "conventional", Protocol("speed"), length=80.0)


@pytest.mark.parametrize("args,env", [
    (["--driveline", "conventional", "--engine", "gpu"], None),
    (["--driveline", "conventional", "--engine", "kernel"], None),
    (["--driveline", "optimized", "--engine", "plugin"], "1")])
def test_what_the_plugin_engine_cannot_run_is_bad_input(tmp_path, capsys, monkeypatch, args, env):
    """A bad --engine (the numba kernel's, removed, among them), and what the plugin does not
    drive (the reference path, HEMOB_REFERENCE=1): exit 2, one line naming --engine."""
    word = "--engine"
    if env is not None:
        monkeypatch.setenv("HEMOB_REFERENCE", env)
    code = main(["simulate", *args, "--terrain", "soil", "--duration", "1", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and word in err, err
    assert not (tmp_path / "r" / "run.mcap").exists()


def test_sigterm_finishes_a_plugin_runs_log(tmp_path):
    """SIGTERM stops a plugin run: exit 143, one line with the time, run.mcap finished (its
    index) and logged up to the stop, no summary.json."""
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


def test_a_diverging_plugin_run_stops_with_its_log_finished(tmp_path):
    """A state gone bad (a NaN velocity: MuJoCo warns and resets its data) stops the plugin's
    run: the result carries SimulationDiverged naming MuJoCo's warning at the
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


def test_a_compare_on_the_plugin(tmp_path):
    """``hemob compare --engine plugin``: the study's runs (the optimized, conventional and
    non-optimized drivelines, the adaptive one and torque vectoring beside them) each on the
    plugin, 3 s: summary.csv a row each in the study's order, a row's numeric columns those
    of `hemob simulate`'s run of its driveline (the same run, bit for bit: every field but the
    wall time and step rate, which time the run); compare.json records the engine given, the
    default folder names it, and each row its run's engine."""
    import csv

    from hemob_mj.apps.cli import compare_out
    out = tmp_path / "plugin"
    code = main(["compare", "--terrains", "soil", "--duration", "3", "--adaptive", "--jobs", "1",
                 "--drivelines", "optimized,conventional,non-optimized,vectoring", "--quiet",
                 "--out", str(out), "--engine", "plugin"])
    assert code == 0
    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    params = json.loads((out / "compare.json").read_text())
    assert params.get("engine") == "plugin" and compare_out(params, []).endswith("-plugin")
    assert {r["engine"] for r in rows} == {"plugin"}
    assert [r["driveline"] for r in rows] == ["optimized", "conventional", "non-optimized", "vectoring", "adaptive"]
    # each row is its run's: `hemob simulate` of the same driveline on the same terrain, 3 s
    sim, _ = _simulate(tmp_path / "simulate", "conventional", "soil", 3.0)
    row = rows[1]
    for k, x in sim.items():
        if k in TIMING or k not in row or not isinstance(x, float):
            continue
        assert float(row[k]) == x, (k, row[k], x)
    assert all(float(r["distance"]) > 5.0 and float(r["energy_in"]) > 0.0 for r in rows)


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


def test_the_plugins_running_minima_and_eta_sum_are_their_operations_on_each_step():
    """The plugin's state min_wmi, min_vmi and eta_sum (the summary's running minima and the
    sum among them, committed in advance) over 6000 steps of one mj_step each: exactly these
    operations on each step's outputs, in order: the sum of the finite eta_vmp, and from the
    steps ending at t >= MEAN_FROM (the time after the step) the minima of
    min(min(a, b), min(c, d)) of the 4 wheels' WMI and of the VMI, with Python's min; inf
    before."""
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


def test_the_plugins_shaft_power_is_sum_j_omega_alpha_of_each_step():
    """The plugin's output p_shaft at each of 400 steps of one mj_step each (HE-PTU and
    conventional shafts, soil): sum J*omega*alpha over the input shaft, then the ring and the
    carrier or the two props, with omega the qvel before the step and alpha its qacc, J each
    dof's armature: exactly these operations, in this order (the rows' p_shafts)."""
    import mujoco
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=0, length=60.0), track=v.geometry.track)
    for driveline, names in (("non-optimized", ("input", "ring", "carrier")),
                             ("conventional", ("input", "prop_front", "prop_rear"))):
        sim = Simulation(v, T, driveline, Protocol("speed", speed=8.0))
        m, d = sim.model, sim.data
        dofs = [int(m.jnt_dofadr[m.joint(n).id]) for n in names]
        at = int(m.sensor("hemob").adr[0]) + sim._out["p_shaft"][0]
        moving = 0
        for _ in range(400):
            qv = d.qvel.copy()
            mujoco.mj_step(m, d)
            expect = 0.0
            for dof in dofs:
                expect += float(m.dof_armature[dof]) * float(qv[dof]) * float(d.qacc[dof])
            assert d.sensordata[at] == expect
            moving += expect != 0.0
        assert moving > 300          # the shafts accelerate: the sum is not trivially 0


@pytest.mark.parametrize("driveline,kind,own_steering", [("optimized", "speed", False), ("adaptive", "power", False),
                                                         ("adaptive", "speed", True)])
def test_the_plugin_runs_the_built_in_controllers_with_a_profile_or_a_steering_of_the_users(
        tmp_path, driveline, kind, own_steering):
    """With a V*(t) profile, or a steering of the user's, the plugin runs the built-in optimized
    and adaptive controllers in its instants (plugin_controller), and the run is bit for bit
    the run of the same controller's Python law called at each instant (a subclass of it, which
    the plugin does not run: OptimizingHEPTU.predict's scalar solve, AdaptiveHEPTU's estimator):
    every message of the log and every value of the summary but the timing ones (4 s on soil)."""
    from mcap.reader import make_reader
    from hemob_mj.controllers.adaptive import AdaptiveHEPTU
    from hemob_mj.controllers.lane_keeping import LaneKeeping
    from hemob_mj.controllers.optimizing import OptimizingHEPTU
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.plugin.scene import plugin_controller

    class PythonLaw(OptimizingHEPTU if driveline == "optimized" else AdaptiveHEPTU):
        pass                       # runs_in_kernel is not inherited: called in Python

    class OwnSteering(LaneKeeping):
        pass

    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=0, length=120.0), track=v.geometry.track)
    p = Protocol(kind, speed=8.0, power=P_STAR, profile=None if own_steering else _v_star)
    runs = {}
    for name in ("plugin", "python"):
        kw = {"steering": OwnSteering(v.geometry.wheelbase, v.steering.max_angle)} if own_steering else {}
        if name == "python":
            kw["controller"] = PythonLaw(v, protocol=kind)
        sim = Simulation(v, T, driveline, p, **kw)
        assert bool(plugin_controller(sim)) == (name == "plugin") and not sim.instants_compiled
        out = tmp_path / name
        summary = run(v, T, driveline, p, 4.0, out_dir=out, sim=sim).summary
        with open(out / "run.mcap", "rb") as f:
            msgs = [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages()]
        runs[name] = ({k: x for k, x in summary.items() if k not in TIMING}, msgs)
    (s_c, m_c), (s_py, m_py) = runs["plugin"], runs["python"]
    assert s_c == s_py and s_c["distance"] > 10.0
    assert len(m_c) == len(m_py) and m_c == m_py
    assert driveline != "adaptive" or any(t == "/adaptive" for t, _, _ in m_c)
