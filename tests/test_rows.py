"""The run loop, the block loop (runner._rows_loop): the engine (the engine plugin) runs the
control instants of the built-in driver, lane keeping and u controllers and writes the log
rows into preallocated buffers, many log periods per call. It must be the row-by-row loop it
replaced (tests/reference_stepper.py's row_by_row_loop, here stepping the same Simulation),
value for value: rows, summary, every MCAP message, and where a run stops; and the plugin's
built-in controllers and lane keeping must be their Python classes run at each instant."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

import hemob_mj.engine.runner as R
from hemob_mj.io.log import read_log
from hemob_mj.engine.sim import Protocol, SimulationDiverged, default_controller
from hemob_mj.physics.terrain import Terrain, preset_scenario, scenario_from_dict
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.plugin import layout
from reference_stepper import row_by_row_loop

V = load_vehicle()
SOIL = Terrain(preset_scenario("soil", seed=3))
def _plugin_param(sim, name: str) -> float:
    """A parameter of the engine plugin's scene (its ``hemob_params`` numeric: what the plugin
    reads, e.g. ``kctrl``, the built-in u controller it runs, 0 for none)."""
    m = sim.model
    a = m.numeric_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "hemob_params")]
    return float(m.numeric_data[a + layout("params")[name][0]])


def _engine_runs_controller(sim) -> bool:
    """Whether the engine runs the control instants' u controller itself: the plugin's
    built-in controller (its kctrl)."""
    return _plugin_param(sim, "kctrl") != 0


def _run(monkeypatch, rows_mode, driveline="conventional", terrain=SOIL, protocol=None, duration=4.0,
         out=None, writer=True, python_controller=False, **kw):
    monkeypatch.setattr(R, "WRITER_THREAD", writer)
    p = protocol or Protocol("speed", 8.0)
    ctrl = None
    if python_controller:
        # the numpy solve: the controller runs in Python (the plugin takes its built-in
        # controller when it is made, so it is handed one on its Python path)
        ctrl = default_controller(driveline, V, p.kind)
        ctrl.compiled = False
    sim = R.make_simulation("auto", V, terrain, driveline, p, controller=ctrl)
    if not rows_mode:
        sim.run_loop = row_by_row_loop
    assert sim.engine == "plugin"
    assert _engine_runs_controller(sim) == (driveline in ("optimized", "adaptive") and not python_controller)
    res = R.run(V, terrain, driveline, p, duration, out_dir=out, sim=sim, **kw)
    return sim, res


def _same_rows(a, b):
    assert list(a.rows) == list(b.rows)
    for key in a.rows:
        assert a.rows[key] == b.rows[key], key          # lists: every value, bit for bit


def _strip(summary):
    return {k: v for k, v in summary.items() if k not in ("wall_time", "steps_per_second")}


@pytest.mark.slow
@pytest.mark.parametrize("driveline,python_controller", [
    ("conventional", False), ("non-optimized", False), ("optimized", False), ("adaptive", False),
    ("optimized", True), ("adaptive", True)])
def test_rows_mode_is_the_row_by_row_loop_value_for_value(monkeypatch, tmp_path, driveline, python_controller):
    """The engine runs every control instant (driver, lane keeping, and the optimized and
    adaptive controllers in their operations: the plugin's), or a Python controller (here the
    numpy solve) runs at each instant between engine calls into the rows; the adaptive one's
    estimates on /adaptive, row for row, either way."""
    got = {}
    for mode, writer in ((False, True), (True, True), (True, False)):
        out = tmp_path / f"{mode}-{writer}"
        sim, res = _run(monkeypatch, mode, driveline, out=out, writer=writer,
                        python_controller=python_controller)
        got[mode, writer] = (sim, res, read_log(out / "run.mcap"))
    ref_sim, ref, ref_log = got[False, True]
    assert len(ref.history.rows["t"]) == 400
    for key in ((True, True), (True, False)):
        sim, res, log = got[key]
        _same_rows(ref.history, res.history)
        assert _strip(res.summary) == _strip(ref.summary)
        assert np.array_equal(sim.data.qpos, ref_sim.data.qpos) and sim.step_count == ref_sim.step_count
        assert sim.omega0_cmd == ref_sim.omega0_cmd and sim.steer_cmd == ref_sim.steer_cmd
        assert list(log) == list(ref_log)
        assert ("/adaptive" in log) == (driveline == "adaptive")
        for topic in ref_log:
            assert log[topic] == ref_log[topic], topic   # every message of every topic


@pytest.mark.slow         # the numpy solve at every instant: 5-7 s a run
@pytest.mark.parametrize("driveline", ["optimized", "adaptive"])
def test_the_plugins_controllers_under_the_power_protocol_are_the_python_ones(monkeypatch, driveline):
    """Constant input power after the ramp: the force demand then takes the acceleration that
    happened (no a_desired), and the controllers pick by least slip + brake loss (protocol
    ``power``); on soil, whose μ_px varies, u moves. The same controller on its numpy path in
    Python at each instant of the row loop, and built in, in the plugin's block loop: row for
    row, bit for bit."""
    p = Protocol("power", 8.0, power=60e3)
    T = Terrain(preset_scenario("soil", seed=5))
    (sa, a), (sb, b) = (_run(monkeypatch, m, driveline, terrain=T, protocol=p, duration=8.0, python_controller=not m)
                        for m in (False, True))
    assert sa.controller.protocol == sb.controller.protocol == "power" and not sa.controller.compiled
    _same_rows(a.history, b.history)
    assert _strip(a.summary) == _strip(b.summary)
    u = np.asarray(b.history.rows["u_hept_cmd"])
    assert len(np.unique(u)) > 2                      # the choice moved
    assert sb.controller.demand == sa.controller.demand and sb.controller.last == sa.controller.last


def test_rows_mode_stops_at_the_goal_and_at_the_course_end_as_the_row_loop(monkeypatch):
    for kw in ({"goal": 12.5}, {}):
        T = SOIL if kw else Terrain(scenario_from_dict({"name": "short", "base": "asphalt", "length": 40.0}),
                                    track=V.geometry.track)
        (_, a), (_, b) = (_run(monkeypatch, m, "non-optimized", terrain=T, duration=20.0, **kw)
                          for m in (False, True))
        _same_rows(a.history, b.history)
        assert a.time_to_goal == b.time_to_goal and a.note == b.note
        assert _strip(a.summary) == _strip(b.summary)
        if kw:
            assert b.time_to_goal is not None and 1.0 < b.time_to_goal < 5.0
        else:
            assert "end of the course" in b.note and b.history.rows["t"][-1] < 19.0


def test_rows_mode_stops_when_immobilized_as_the_row_loop(monkeypatch):
    """Driving with 1 W: the vehicle creeps (less than 0.5 m in 3 s), the rule fires 3 s
    after the launch (the 3 s ramp of a run from rest: docs/terrain.md), at 6 s."""
    p = Protocol("power", 8.0, power=1.0)
    (_, a), (_, b) = (_run(monkeypatch, m, "conventional", protocol=p, duration=10.0,
                           stop_when_immobilized=True) for m in (False, True))
    assert a.stopped_immobilized and b.stopped_immobilized
    _same_rows(a.history, b.history)
    assert 6.0 <= b.history.rows["t"][-1] < 6.1
    assert _strip(a.summary) == _strip(b.summary) and b.summary["immobilized"]


def test_a_mujoco_warning_in_rows_mode_stops_the_run_with_its_time(monkeypatch):
    """The engine reads MuJoCo's warning counters through mjData (the plugin's run_rows): one
    raised before the first step (as MuJoCo would raise it inside mj_step) stops the run at
    once, named."""
    sim = R.make_simulation("auto", V, SOIL, "conventional", Protocol("speed", 8.0))     # fresh: never stepped
    sim.begin_rows(None, math.inf, False, 0)
    sim.data.warning[3].number += 1
    buf = np.empty((50, sim.row_cols["width"]))
    count, stopped, err = sim.run_rows(500, buf)
    assert stopped and count == 0 and isinstance(err, SimulationDiverged)
    assert err.t == 0.0 and "MuJoCo warning" in str(err) and sim.step_count == 1


def test_the_plugins_lane_keeping_is_the_python_one_at_every_instant(monkeypatch):
    """Control instants in the plugin (driver V*(t)/r_a*^0, Stanley lane keeping, its run_rows)
    against the same LaneKeeping undeclared (a user's steering: its Python update at each
    instant of run_steps): the same commands at every instant of a run across the course."""
    from hemob_mj.controllers.lane_keeping import LaneKeeping

    class PythonLaneKeeping(LaneKeeping):
        runs_in_kernel = None

    T = Terrain(preset_scenario("meadow", seed=1), track=V.geometry.track)
    lk = PythonLaneKeeping(V.geometry.wheelbase, V.steering.max_angle)
    a = R.make_simulation("auto", V, T, "non-optimized", Protocol("speed", 8.0), steering=lk)
    b = R.make_simulation("auto", V, T, "non-optimized", Protocol("speed", 8.0))
    assert not a.instants_compiled and b.instants_compiled
    b.begin_rows(None, math.inf, False, 0)
    buf = np.empty((1, b.row_cols["width"]))
    for _ in range(150):                      # 3 s: the ramp and the steering at speed
        a.run_steps(20)
        done = 0
        while done < 20:
            s0 = b.step_count
            b.run_rows(20 - done, buf)
            done += b.step_count - s0
        assert (a.omega0_cmd, a.steer_cmd) == (b.omega0_cmd, b.steer_cmd)
    assert a.steer_cmd != 0.0 and np.array_equal(a.data.qpos, b.data.qpos)


def test_a_builtin_controller_built_for_another_vehicle_runs_in_python(monkeypatch):
    """The engine (the plugin) runs OptimizingHEPTU only with the gearing, control
    period and radii of the simulated vehicle (its parameters are copied into the engine); one
    built for another vehicle keeps its own and runs in Python, as the row loop runs it."""
    from hemob_mj.controllers.optimizing import OptimizingHEPTU
    from hemob_mj.inputs.vehicle import replace
    other = replace(V, driveline={"u_fd": 4.5})
    p = Protocol("speed", 8.0)
    runs = []
    for mode in (False, True):
        sim = R.make_simulation("auto", V, SOIL, "optimized", p, controller=OptimizingHEPTU(other))
        if not mode:
            sim.run_loop = row_by_row_loop
        assert not _engine_runs_controller(sim)
        runs.append(R.run(V, SOIL, "optimized", p, 2.0, sim=sim))
    _same_rows(runs[0].history, runs[1].history)
    native = R.make_simulation("auto", V, SOIL, "optimized", p, controller=OptimizingHEPTU(V))
    assert _engine_runs_controller(native)


def test_the_plugin_runs_a_builtin_controller_only_for_its_vehicle():
    """The default engine (the plugin) takes OptimizingHEPTU into its scene only with the
    gearing, control period and radii of the simulated vehicle: one built for another vehicle
    is left to Python (the plugin's kctrl 0), one built for it the plugin runs (its kctrl)."""
    from hemob_mj.controllers.optimizing import OptimizingHEPTU
    from hemob_mj.engine import kstate as K
    from hemob_mj.inputs.vehicle import replace
    p = Protocol("speed", 8.0)
    other = R.make_simulation("auto", V, SOIL, "optimized", p,
                              controller=OptimizingHEPTU(replace(V, driveline={"u_fd": 4.5})))
    native = R.make_simulation("auto", V, SOIL, "optimized", p, controller=OptimizingHEPTU(V))
    assert other.engine == native.engine == "plugin"
    assert _plugin_param(other, "kctrl") == 0 and _plugin_param(native, "kctrl") == K.KCTRL_OPTIMIZED
