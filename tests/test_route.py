"""Routes (docs/routes.md): the path made
of the waypoints, the lane keeping and the driver on it, the run's end and its stops, the
log's fields, and bad input. The vehicle checks are physics with tolerances derived from the
tire law; each run is a few seconds of wall time."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import hemob_mj.engine.runner as R
from hemob_mj.controllers.lane_keeping import path_steer
from hemob_mj.engine.runner import make_simulation
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics import route as RT
from hemob_mj.physics.terrain import Terrain, ScenarioError, scenario_from_dict
from oracle import stanley_line

V = load_vehicle()
G = 9.81
L, A = V.geometry.wheelbase, V.geometry.wheelbase / 2


def _scenario(route, **kw):
    return scenario_from_dict({"name": "route", "base": "asphalt", "length": 20.0, "roughness": False,
                               "variation": False, "resolution": 0.2, "route": route, **kw})


def _run(route, speed, duration, tmp_path=None, driveline="conventional", engine="auto", **kw):
    """The run on ``engine``: the product's default (the engine plugin)."""
    T = Terrain(_scenario(route), track=V.geometry.track)
    sim = make_simulation(engine, V, T, driveline, Protocol("speed", speed), **kw)
    res = R.run(V, T, driveline, Protocol("speed", speed), duration, sim=sim,
                out_dir=None if tmp_path is None else tmp_path / "run")
    return sim, res


def _arc(radius, degrees, step=2.0, x0=0.0):
    """Waypoints on a left-turning circle of ``radius`` from (x0, 0) heading +x."""
    n = max(2, math.ceil(radius * math.radians(degrees) / step))
    a = np.linspace(0.0, math.radians(degrees), n + 1)
    return np.column_stack([x0 + radius * np.sin(a), radius * (1 - np.cos(a))])


# ------------------------------------------------------------------ the path
def test_the_default_route_is_the_old_lane_keeping_bit_for_bit():
    """On the line y = 0 the path law is the lane keeping as it was (tests/oracle.py), bit for
    bit, on random states forward and reversing, near and beyond the steering limit."""
    rng = np.random.default_rng(7)
    line = RT.Route.line()
    st = np.zeros(1)
    for _ in range(5000):
        x, y = rng.uniform(0.0, 300.0), rng.normal(0.0, 1.0)
        yaw, vx, r = rng.normal(0.0, 0.5), rng.normal(3.0, 6.0), rng.normal(0.0, 0.3)
        got = path_steer(line.table, st, x, y, yaw, vx, r, A, 0.6, 1.0, 0.05, 1.0)
        assert got == stanley_line(y, yaw, vx, r, A, 0.6, 1.0, 0.05, 1.0)


def test_a_sampled_circle_keeps_its_radius_and_a_corner_is_rounded_drivably():
    """Waypoints 2 m apart on a circle of 25 m: the path's curvature is 1/R within the
    chords' sag (the arcs join the chords' midpoints: R·cos(π/n) of each); an L corner
    between long legs: an arc of TURN_FACTOR × the minimum turning radius L/tan δ_max,
    departing from the corner by r·(√2 − 1); heading continuous (G1) everywhere."""
    R0 = 25.0
    circ = RT.Route.from_points(_arc(R0, 180.0), 2.0, 6.0)
    k = circ.table[6:-6, RT.C_K]           # a 1 m line at each end: its 5 samples and the junction
    step = 2 * math.asin(1.0 / R0 * 0.5 * np.hypot(*np.diff(_arc(R0, 180.0), axis=0)[0]))
    assert np.allclose(1.0 / k, R0 * math.cos(step / 2), rtol=1e-6)
    r_turn = RT.TURN_FACTOR * L / math.tan(V.steering.max_angle)
    ell = RT.Route.of(_scenario({"waypoints": [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0]]}).route, L,
                      V.steering.max_angle)
    kk = ell.table[:, RT.C_K]
    assert np.isclose(kk.max(), 1.0 / r_turn)
    d = np.hypot(ell.table[:, 0] - 40.0, ell.table[:, 1])
    assert math.isclose(d.min(), r_turn * (math.sqrt(2) - 1), rel_tol=1e-3)
    assert math.isclose(ell.length, 80.0 - 2 * r_turn + r_turn * math.pi / 2, rel_tol=1e-9)
    for p in (circ, ell):
        dh = np.diff(p.table[:, RT.C_H])
        ds = np.diff(p.table[:, RT.C_S])
        assert np.all(np.abs(dh) <= ds * np.abs(p.table[:, RT.C_K]).max() * 1.001 + 1e-12)
        assert np.all(ds <= RT.ROUTE_DS + 1e-9) and np.all(ds > 0)


def test_the_planned_speed_obeys_a_lat_and_the_braking_limit():
    p = RT.Route.from_points([[0.0, 0.0], [60.0, 0.0], [60.0, 60.0], [0.0, 60.0]], 1.5, 8.0)
    v, k, s = p.table[:, RT.C_V], np.abs(p.table[:, RT.C_K]), p.table[:, RT.C_S]
    assert np.all(v * v * k <= 1.5 * (1 + 1e-12))
    dv2 = np.diff(v * v)
    assert np.all(-dv2 <= 2 * RT.ROUTE_DECEL * np.diff(s) * (1 + 1e-9))
    assert np.all(dv2 <= 2 * RT.ROUTE_ACCEL * np.diff(s) * (1 + 1e-9))
    assert math.isclose(v.min(), math.sqrt(1.5 * 8.0))
    # at the start, braking at ROUTE_DECEL all the way to the first curve's full curvature
    s_curve = s[k >= 1 / 8.0 - 1e-12][0]
    assert math.isclose(v[0] ** 2, 1.5 * 8.0 + 2 * RT.ROUTE_DECEL * s_curve, rel_tol=1e-9)
    free = RT.Route.from_points([[0.0, 0.0], [60.0, 30.0]], 1.5, 8.0).table[:, RT.C_V]
    assert np.all(free == RT.V_FREE)            # a straight: the driver's V* alone


# ------------------------------------------------------------------ the vehicle on it
def test_low_speed_steady_turning_follows_ackermann():
    """On a circle of 25 m at 3 m/s (a_y = 0.36 m/s²), the steady steering angle is the
    kinematic one, atan(L/R_r) with R_r the rear axle's radius (√(R² − (L/2)²), R the driven
    radius V/r of the chassis point), within what the tires' slip angles allow: each axle
    carries m/2·a_y on a cornering stiffness 2·μ_px·R_z·k_α = μ_px·m·g·k_α/2, a slip angle of
    a_y/(μ_px·g·k_α), and δ − atan(L/R_r) = α_f − α_r lies within their sum; plus the scrub of
    the parallel (not Ackermann) steering, the front wheels' angles apart by T·L/R² whose
    loads' difference may leave half of it, T·L/(2R²)."""
    R0, speed = 25.0, 3.0
    sim, res = _run({"waypoints": _arc(R0, 300.0).tolist(), "a_lat": 2.0}, speed, 60.0)
    h = res.history
    t = h["t"]
    yaw = np.unwrap(h["yaw"])
    steady = (h["s_route"] > R0 * math.radians(90.0)) & (h["s_route"] < R0 * math.radians(270.0))
    r = np.gradient(yaw, t)[steady].mean()
    vx = h["v_x"][steady].mean()
    R_drive = vx / r
    assert abs(vx - speed) < 0.05 and abs(R_drive - R0) < 0.3
    a_y = vx * r
    mu = float(np.mean(h["w_mu_px"][steady]))
    tol = 2 * a_y / (mu * G * V.tire.k_alpha) + V.geometry.track * L / (2 * R_drive ** 2)
    delta = h["steer"][steady].mean()
    ack = math.atan(L / math.sqrt(R_drive ** 2 - A ** 2))
    assert abs(delta - ack) <= tol, (delta, ack, tol)
    assert np.max(np.abs(h["e_y"][steady])) < 0.15


def test_the_speed_is_planned_down_to_a_lat_in_a_curve():
    """A 90° curve of 12 m between straights, commanded 9 m/s with a_lat = 1.5 m/s²: the measured
    lateral acceleration V_x·r stays at a_lat within the governor's speed error (V² scales it:
    2·ΔV/V, ΔV the speed error it leaves, ≤ 0.2 m/s at these decelerations, ~10 %), and the plan is no
    stricter than it (the peak reaches 80 % of a_lat); the vehicle did brake for it."""
    a_lat = 1.5
    pts = np.vstack([[[-60.0, 0.0]], _arc(12.0, 90.0, 1.0), [[12.0, 60.0]]])
    sim, res = _run({"waypoints": pts.tolist(), "a_lat": a_lat}, 9.0, 60.0)
    h = res.history
    t, vx = h["t"], h["v_x"]
    r = np.gradient(np.unwrap(h["yaw"]), t)
    win = max(1, round(0.3 / (t[1] - t[0])))
    a_y = np.convolve(vx * r, np.ones(win) / win, mode="same")
    v_plan = math.sqrt(a_lat * 12.0)
    assert a_y.max() <= a_lat * (1 + 2 * 0.2 / v_plan)
    assert a_y.max() >= 0.8 * a_lat
    assert vx.max() > 8.5 and vx[np.argmax(a_y)] < v_plan + 0.2
    assert "end of the route" in res.note


@pytest.mark.slow
def test_a_route_run_ends_at_the_routes_end_keeping_to_it(tmp_path):
    """An L route: the run stops at the row where the chassis point reaches the route's end
    (s_route ≥ its length, by less than a log period's travel), summary distance along the
    route; e_y nil on the first straight, within CORNER_TOLERANCE where the curvature steps
    at the corner, settled within 2 cm over the last 5 m; /vehicle carries steer, s_route and e_y; /scene draws the route."""
    from hemob_mj.io.log import read_log
    sim, res = _run({"waypoints": [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0]]}, 6.0, 40.0, tmp_path)
    h, s = res.history, res.summary
    length = sim.route.length
    assert "end of the route" in res.note and s["no_go_cause"] is None
    v_end = h["v_x"][-1]
    assert 0.0 <= h["s_route"][-1] - length <= v_end * V.sim.log_period + 1e-9
    assert math.isclose(s["distance"], h["s_route"][-1] - h["s_route"][0]) and s["route_length"] == length
    ey, sr = np.abs(h["e_y"]), h["s_route"]
    arc0 = 40.0 - RT.TURN_FACTOR * L / math.tan(V.steering.max_angle)     # where the corner's arc begins
    assert ey[sr < arc0 - A].max() < 1e-3               # the straight, until the front axle meets the arc
    assert ey.max() < RT.CORNER_TOLERANCE and ey[sr > length - 5.0].max() < 0.02
    log = read_log(tmp_path / "run" / "run.mcap", topics=["/vehicle", "/scene"])
    last = log["/vehicle"][-1]
    assert last["s_route"] == h["s_route"][-1] and last["e_y"] == h["e_y"][-1] and last["steer"] == h["steer"][-1]
    import jsonschema

    from hemob_mj.io import foxglove as fg
    jsonschema.validate(log["/scene"][0], json.loads(fg.schema_text("/scene")))    # Foxglove's official schema
    (route,) = [e for e in log["/scene"][0]["entities"] if e["id"] == "route"]
    pts = route["lines"][0]["points"]
    assert (pts[0]["x"], pts[0]["y"]) == (0.0, 0.0) and math.isclose(pts[-1]["y"], 40.0)


def test_a_straight_route_at_an_angle_is_followed_from_its_start():
    """The vehicle starts on the first waypoint facing the second (here 30° from +x) and keeps
    within 2 cm of the line."""
    sim, res = _run({"waypoints": [[10.0, 5.0], [10.0 + 60 * math.cos(0.5236), 5.0 + 60 * math.sin(0.5236)]]},
                    6.0, 15.0)
    h = res.history
    assert math.isclose(h["x"][0], 10.0, abs_tol=0.01) and math.isclose(h["y"][0], 5.0, abs_tol=0.01)
    assert np.max(np.abs(h["yaw"] - 0.5236)) < 0.01 and np.max(np.abs(h["e_y"])) < 0.02
    assert "end of the route" in res.note


def test_a_figure_8_is_followed_through_its_crossing():
    """Two circles of 15 m tangent at the start, driven one after the other (left, then
    right): the path passes its start again half way, heading the same way, where the nearest
    point is ambiguous; the projection walks on along the path, so the run goes on to the
    end. Tracking: within the chassis' steady offset on a circle, a²/(2R) with a the front
    axle's lead, plus the transient where the curvature reverses (CORNER_TOLERANCE). (The
    progress may fall back by a fraction of a millimetre while the suspension settles at rest.)"""
    R0 = 15.0
    left = _arc(R0, 360.0, 1.5)
    right = left * [1.0, -1.0]
    pts = np.vstack([left, right[1:]])
    sim, res = _run({"waypoints": pts.tolist()}, 5.0, 60.0)
    h = res.history
    assert "end of the route" in res.note and math.isclose(sim.route.length, 4 * math.pi * R0, rel_tol=2e-3)
    ds = np.diff(h["s_route"])        # progress never jumps at the crossing (back, or ahead to the other lap)
    assert ds.min() > -1e-3 and ds.max() < 1.5 * h["v_x"].max() * V.sim.log_period
    assert np.max(np.abs(h["e_y"])) < A ** 2 / (2 * R0) + RT.CORNER_TOLERANCE


def test_without_a_route_the_vehicle_starts_at_start_x():
    """The course's start_x is where the midpoint between the axles stands at t = 0 (on the
    line y = 0, facing +x)."""
    sc = scenario_from_dict({"name": "x", "base": "asphalt", "length": 60.0, "start_x": 20.0, "roughness": False,
                             "variation": False, "resolution": 0.2})
    T = Terrain(sc, track=V.geometry.track)
    res = R.run(V, T, "conventional", Protocol("speed", 2.0), 1.0)
    h = res.history
    assert abs(h["x"][0] - 20.0) < 0.01 and abs(h["y"][0]) < 1e-9 and h["s_route"][0] == h["x"][0]


def test_a_turn_the_vehicle_cannot_make_stops_it_off_route():
    """A hairpin 1 m wide: the path's turn is far tighter than the vehicle's turning circle,
    so the chassis leaves the path by more than OFF_ROUTE: the run stops there, no_go_cause
    off_route."""
    sim, res = _run({"waypoints": [[0.0, 0.0], [25.0, 0.0], [25.0, 1.0], [0.0, 1.0]]}, 5.0, 30.0)
    h = res.history
    assert res.summary["no_go_cause"] == "off_route" and "left its route" in res.note
    assert abs(h["e_y"][-1]) > RT.OFF_ROUTE and np.all(np.abs(h["e_y"][:-1]) <= RT.OFF_ROUTE)


def test_the_plugins_route_steering_is_the_python_lane_keeping():
    """The plugin's control instants on a route (the driver with the planned speed, path_steer
    in C) against the same LaneKeeping undeclared (a user's steering: its Python update, on
    the run's route, at each control instant): the same rows, bit for bit."""
    from hemob_mj.controllers.lane_keeping import LaneKeeping

    class PythonLaneKeeping(LaneKeeping):
        runs_in_kernel = None
        calls = 0

        def update(self, m, terrain=None):
            self.calls += 1
            return super().update(m, terrain)

    route = {"waypoints": [[0.0, 0.0], [20.0, 0.0], [30.0, 12.0]], "a_lat": 1.5}
    on = RT.Route.of(_scenario(route).route, V.geometry.wheelbase, V.steering.max_angle)
    lk = PythonLaneKeeping(V.geometry.wheelbase, V.steering.max_angle, route=on)
    (a, ra), (b, rb) = _run(route, 6.0, 12.0), _run(route, 6.0, 12.0, steering=lk)
    assert a.engine == b.engine == "plugin" and a.instants_compiled and not b.instants_compiled
    assert lk.calls > 100 and ra.history["x"][-1] > 25.0 and ra.history["y"][-1] > 8.0   # it made the turn
    for key in ("x", "y", "steer", "omega0_cmd", "s_route", "e_y"):
        assert ra.history.rows[key] == rb.history.rows[key], key


# ------------------------------------------------------------------ files and bad input
def test_csv_and_geojson_files_give_the_inline_route(tmp_path):
    pts = [[0.0, 0.0], [30.0, 0.0], [45.0, 20.0]]
    (tmp_path / "r.csv").write_text("x,y\n# a comment\n" + "\n".join(f"{x},{y}" for x, y in pts) + "\n")
    (tmp_path / "r.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "LineString",
                                                           "coordinates": [p + [100.0] for p in pts]}}]}))
    ref = _scenario({"waypoints": pts}).route.points
    for name in ("r.csv", "r.geojson"):
        sc = scenario_from_dict({"name": "f", "route": {"file": name}}, base=tmp_path)
        assert np.array_equal(sc.route.points, ref)
        # dumped (as a sweep's cells are) it names the file absolute: it loads again from anywhere
        again = scenario_from_dict(json.loads(sc.model_dump_json()))
        assert np.array_equal(again.route.points, ref) and again.route.file == str((tmp_path / name).resolve())


BAD = [
    ({"waypoints": [[1.0, 2.0], [1.0, 2.0]]}, None, "route: waypoints: a route needs at least 2 distinct"),
    ({"waypoints": [[1.0, 2.0]]}, None, "route: waypoints: a route needs at least 2"),
    ({"waypoints": [[1.0, 2.0, 3.0], [4.0, 5.0]]}, None, "route.waypoints: waypoint 0: expected [x, y]"),
    ({"waypoints": [[0.0, 0.0], [5.0, 0.0]], "a_lat": 0.0}, None, "route.a_lat: Input should be greater than 0"),
    ({"waypoints": [[0.0, 0.0], [5.0, 0.0]], "a_lat": -1.0}, None, "route.a_lat"),
    ({"waypoints": [[0.0, 0.0], [5.0, 0.0]], "file": "r.csv"}, "0,0\n5,0\n", "route: give either waypoints or file"),
    ({}, None, "route: give either waypoints or file"),
    ({"file": "missing.csv"}, None, "route.file: missing.csv: no such file"),
    ({"file": "r.csv"}, "0,0\n5,x\n", "route.file: r.csv: line 2: x,y must be numbers"),
    ({"file": "r.csv"}, "0,0\n5,nan\n", "route.file: r.csv: line 2: x,y must be finite"),
    ({"file": "r.csv"}, "0,0,1\n5,1\n", "route.file: r.csv: line 1: expected two values"),
    ({"file": "r.csv"}, "0,0\n0,0\n", "route: file: r.csv: a route needs at least 2 distinct waypoints, got 1"),
    ({"file": "r.geojson"}, '{"type": "Point", "coordinates": [0, 0]}', "route.file: r.geojson: expected a LineString"),
    ({"file": "r.geojson"}, '{"type": "LineString", "coordinates": [[0, 0], [1, "a"]]}',
     "route.file: r.geojson: coordinates[1][1]: not a number"),
    ({"file": "r.geojson"}, '{"type": "LineString", "coordinates": [[0, 0], [1e400, 1]]}',
     "route.file: r.geojson: coordinates[1][0]: not a finite number"),
    ({"file": "r.geojson"}, '{"type": ', "route.file: r.geojson: not JSON"),
]


@pytest.mark.parametrize("route,text,message", BAD)
def test_bad_routes_are_named(tmp_path, route, text, message):
    if text is not None:
        (tmp_path / route["file"]).write_text(text)
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict({"name": "bad", "route": route}, "s.toml: ", base=tmp_path)
    msg = str(e.value)
    assert msg.startswith("s.toml: " + message) and "\n" not in msg, msg


def test_bad_route_file_is_exit_2_on_one_line(tmp_path, capsys):
    """Through the CLI: a scenario whose route file holds a non-finite number, exit 2, one
    line naming the scenario, the field and the route file's line."""
    from hemob_mj.apps.cli import main
    (tmp_path / "r.csv").write_text("0,0\n10,inf\n")
    (tmp_path / "s.toml").write_text('name = "s"\n[route]\nfile = "r.csv"\n')
    rc = main(["simulate", "--driveline", "conventional", "--terrain", str(tmp_path / "s.toml"), "--duration", "1",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "s.toml: route.file: r.csv: line 2" in err, err


def test_a_sweep_over_a_route_scenario_loads_and_checks_its_goal_along_the_route(tmp_path, monkeypatch):
    """A sweep spec's [scenario.route] file is found beside the spec (its cells carry it
    absolute), and a goal longer than the route is bad input naming goal."""
    from hemob_mj.apps.sweep import SweepSpecError, load_spec
    (tmp_path / "r.csv").write_text("0,0\n60,0\n60,60\n")
    spec = ('name = "rs"\ndrivelines = ["conventional"]\ngoal = GOAL\nduration = 20.0\n[scenario]\nbase = "asphalt"\n'
            'length = 20.0\nresolution = 0.25\nroughness = false\n[scenario.route]\nfile = "r.csv"\n'
            '[axes]\ngrade = [0.0, 0.05]\n')
    (tmp_path / "ok.toml").write_text(spec.replace("GOAL", "50.0"))
    (tmp_path / "far.toml").write_text(spec.replace("GOAL", "500.0"))
    monkeypatch.chdir(tmp_path.parent)
    s = load_spec(tmp_path / "ok.toml")
    assert s.scenario["route"]["file"] == str((tmp_path / "r.csv").resolve())
    with pytest.raises(SweepSpecError, match=r"far.toml: goal: 500 m is longer than the route \(120 m\)"):
        load_spec(tmp_path / "far.toml")
