"""The task's rules (hemob_mj.engine.task) and the rough edges of issue 24: the immobility rule
and the stop agree, per-distance figures where the distance is too small, labelled
minima, ties in the claims, compare's folders and colours, silent acceptance."""
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hemob_mj import runner as R
from hemob_mj import task
from hemob_mj.apps.cli import main
from hemob_mj.engine.runner import run
from hemob_mj.engine.task import ImmobilityWatch, Protocol, Stops, immobilized
from hemob_mj.physics.terrain import Terrain, scenario_from_dict
from hemob_mj.inputs.vehicle import load_vehicle

V = load_vehicle()
REPO = Path(__file__).resolve().parents[1]


def _grade(mu, grade=0.3, length=80.0):
    sc = scenario_from_dict({"name": "slippery-grade", "base": "soil", "length": length, "grade": grade,
                             "roughness": False, "variation": False,
                             "segment": [{"track": "both", "x0": 0.0, "x1": length, "mu_px": mu}]})
    return Terrain(sc, track=V.geometry.track)


# ------------------------------------------------------------------ the immobility rule
def test_the_rule_online_and_over_the_rows_is_the_oracles():
    """The immobility rule (task.immobile_row, a plugin run's too) against the plain Python
    oracle, row by row: ImmobilityWatch online and immobilized() over a run's columns, on
    random creeping runs with drive switching off and on (the window holds drive only), a
    launch, and rows 10 ms apart (the log's), 1 ms (more than the ring's first room) and 20 ms
    (the environment's actions)."""
    import oracle
    rng = np.random.default_rng(4)
    for trial in range(300):
        n = int(rng.integers(1, 700))
        dt = (0.01, 0.001, 0.02)[trial % 3]
        if dt == 0.001:
            n = 4 * n + 3000
        t = 0.001 + dt * np.arange(n)
        x = np.cumsum(rng.uniform(-0.002, 0.006, n) * dt / 0.01)
        driving = rng.uniform(size=n) > (0.002 if rng.uniform() < 0.5 else 0.0)
        driving[: int(rng.integers(0, 4))] = False            # the ramp's first rows
        launch = float(rng.choice([0.0, 1.5]))
        want = oracle.immobile_rows(t, x, driving, launch)
        w = ImmobilityWatch(launch)
        got = [w.update(t[i], x[i], bool(driving[i])) for i in range(n)]
        assert got == want
        for i in (n - 1, n // 2):
            assert immobilized(t[: i + 1], x[: i + 1], driving[: i + 1], launch) == want[i]
    assert any(want) and not all(want)


def test_the_stops_in_their_order_are_the_oracles():
    """task.Stops (task.stop_row, which a plugin run's rows call through kstate.row_stops)
    against the plain Python oracle up to the first stop, on random runs with a goal or none,
    immobility or none, on a route (leaving it, reaching its end) or along x (the course end)."""
    import oracle
    rng = np.random.default_rng(11)
    seen = set()
    for trial in range(400):
        n = int(rng.integers(2, 900))
        t = 0.001 + 0.01 * np.arange(n)
        x = np.cumsum(rng.uniform(-0.002, 0.012 if trial % 5 else 0.003, n))      # some creep
        driving = rng.uniform(size=n) > 0.001
        goal = None if trial % 3 == 0 else float(rng.uniform(0.5, 6.0))
        end, immobile, launch = float(rng.uniform(1.0, 8.0)), bool(trial % 2), float(rng.choice([0.0, 1.0]))
        route = {}
        if trial % 4 == 1:
            route = {"s_route": x * 0.9, "e_y": np.cumsum(rng.normal(0.0, 0.02, n)),
                     "route_length": float(rng.uniform(1.0, 6.0)), "off_route": float(rng.uniform(0.2, 2.0))}
        want = oracle.stop_rows(t, x, driving, goal, end, immobile, launch, **route)
        stops = Stops(goal, end, immobile, route.get("route_length"), route.get("off_route", math.inf), launch)
        for j in range(n):
            got = stops.check(t[j], x[j], bool(driving[j]), *((route["s_route"][j], route["e_y"][j]) if route else ()))
            assert got == want[j], (trial, j)
            if got is not None:
                seen.add(got)
                break
    assert seen == {"goal", "immobilized", "off route", "route end", "course end"}
    # where two stops fall on one row, the earlier in the order: goal, then off the route,
    # then its end, then the course end
    for goal, e_y, want in ((1.0, 3.0, "goal"), (None, 3.0, "off route"), (None, 0.0, "route end")):
        stops = Stops(goal, 1.5, True, route_length=2.0, off_route=1.0)
        assert stops.check(0.001, 0.0, True, 0.0, 0.0) is None
        assert stops.check(0.011, 2.5, True, 2.5, e_y) == want
        assert oracle.stop_rows([0.001, 0.011], np.array([0.0, 2.5]), [True, True], goal, 1.5, True,
                                s_route=np.array([0.0, 2.5]), e_y=np.array([0.0, e_y]), route_length=2.0,
                                off_route=1.0)[1] == want


def test_the_launch_is_outside_the_window():
    """docs/terrain.md: a launch is not an immobilization. A vehicle creeping through its launch
    (0.1 m/s, 0.3 m in 3 s) is immobilized by the rule without a launch, and not with it
    until a whole window after the launch ends; the online rule and the rule over the rows
    agree, and a run started rolling at its commanded speed has no launch."""
    t = 0.001 + 0.01 * np.arange(1000)
    x = 0.1 * t
    driving = np.ones_like(t, bool)
    launch = task.launch_end(3.0, 0.0, 1.0)
    assert launch == 3.0 and task.launch_end(3.0, 1.0, 1.0) == 0.0 and task.launch_end(3.0, 0.5, 1.0) == 3.0
    w0, w = ImmobilityWatch(), ImmobilityWatch(launch)
    for i in range(len(t)):
        a, b = w0.update(t[i], x[i], True), w.update(t[i], x[i], True)
        assert a == (t[i] >= task.IMMOBILE_WINDOW - 1e-9)
        assert b == (t[i] >= launch + task.IMMOBILE_WINDOW - 1e-9), t[i]
        assert immobilized(t[: i + 1], x[: i + 1], driving[: i + 1], launch) == b
    from hemob_mj.physics.driver import target_speed
    assert target_speed(0.0, 4.0, 3.0, 1.5) == 1.5 and target_speed(3.0, 4.0, 3.0, 1.5) == 4.0
    assert target_speed(1.0, 4.0, 3.0) == 4.0 / 3.0


def test_the_issue_20_launch_on_a_038_grade_is_no_immobilization():
    """Issue 20: on a 0.38 grade at μ_px 0.5 (non-optimized, 1 m/s), the run from rest was
    stopped as immobilized at t = 3.01 s having advanced 0.48 m, while it climbs. From rest
    (it slides back in its launch) and started rolling at 1 m/s (start_speed), it is not
    stopped and climbs at least the immobility distance in every window after the launch."""
    for v0 in (0.0, 1.0):
        sc = scenario_from_dict({"name": "g", "base": "soil", "length": 40.0, "grade": 0.38, "roughness": False,
                                 "variation": False, "start_speed": v0,
                                 "segment": [{"x0": 0.0, "x1": 40.0, "mu_px": 0.5}]})
        res = run(V, Terrain(sc, track=V.geometry.track), "non-optimized", Protocol("speed", 1.0), 9.0,
                  goal=25.0, stop_when_immobilized=True)
        assert not res.stopped_immobilized and not res.summary["immobilized"]
        h = res.history
        if v0 > 0:
            assert h["v_x"][0] == pytest.approx(v0, rel=0.1)        # rolling from the first row
        launch = task.launch_end(V.power_unit.ramp_time, v0, 1.0)
        t, x = h["t"], h["x"]
        for t1 in np.arange(launch + task.IMMOBILE_WINDOW, t[-1], 0.5):
            i, j = np.searchsorted(t, t1 - task.IMMOBILE_WINDOW), np.searchsorted(t, t1)
            assert x[j] - x[i] > task.IMMOBILE_DISTANCE


def test_the_window_leaves_out_the_rows_before_drive():
    """A vehicle that never moves: not immobilized until it has been commanded to drive for
    the whole window, whatever the rows before drive began."""
    t = 0.001 + 0.01 * np.arange(400)
    x = np.zeros_like(t)
    driving = t > 0.015                     # the first two rows: the ramp has not begun
    t_drive = t[driving][0]
    for i in range(len(t)):
        expect = t[i] >= t_drive + task.IMMOBILE_WINDOW - 1e-9
        assert immobilized(t[: i + 1], x[: i + 1], driving[: i + 1]) == expect, t[i]


@pytest.mark.parametrize("rows_mode", [False, True])
def test_a_run_stopped_as_immobilized_reports_immobilized(monkeypatch, rows_mode):
    """Issue 24: run(goal=…, stop_when_immobilized=True) on a grade it cannot climb stopped
    immobilized, yet its summary said immobilized False (the rows before drive were in the
    summary's window). Both run loops: the stop and the summary are one rule."""
    from hemob_mj.engine.runner import make_simulation
    from reference_stepper import row_by_row_loop
    T = _grade(0.2)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 8.0))     # the default engine
    if not rows_mode:
        sim.run_loop = row_by_row_loop          # the row loop the block loop replaced
    res = run(V, T, "conventional", Protocol("speed", 8.0), 10.0, goal=25.0,
              stop_when_immobilized=True, sim=sim)
    assert res.stopped_immobilized and res.summary["immobilized"] is True
    assert res.summary["no_go_cause"] == "traction"          # spinning on μ 0.2, nothing touching
    h = res.history
    t, drv = h["t"], h["driving"] > 0.5
    first = t[drv & (t >= sim.launch)][0]                      # the window: drive, after the launch
    assert sim.launch == V.power_unit.ramp_time                # from rest the launch is the ramp
    assert t[-1] >= first + task.IMMOBILE_WINDOW - 1e-9      # the whole window under drive
    assert t[-1] < first + task.IMMOBILE_WINDOW + 0.02


# ------------------------------------------------------------------ energy per km
def test_energy_per_km_is_null_with_its_reason_where_the_vehicle_does_not_advance():
    """Issue 24: 25,500,808,888 MJ/km for a vehicle that slid back. Below 1 m of advance
    the figure is None, and the summary says why."""
    res = run(V, _grade(0.1, grade=0.4), "conventional", Protocol("speed", 8.0), 4.0)
    s = res.summary
    assert s["distance"] < task.PER_KM_MIN_DISTANCE
    assert s["energy_per_km"] is None and "undefined" in s["energy_per_km_note"]
    assert task.per_km_text(s["energy_per_km"]).startswith("—")
    ok = task.energy_per_km(2e6, 100.0)
    assert ok == pytest.approx(2e7) and task.energy_per_km(2e6, -2.8) is None


def test_cells_and_sweep_report_leave_out_energy_per_km_of_runs_that_did_not_advance():
    from hemob_mj.apps.sweep import cell_table
    rows = [{"grade": "0.3", "driveline": "conventional", "go": "False", "status": "ok", "speed_made_good": "0",
             "energy_in": "5e5", "distance": str(d), "min_wmi": "0.0"} for d in (-2.8, 1e-6)]
    rows.append({**rows[0], "driveline": "adaptive", "distance": "50.0"})
    cells = {c["driveline"]: c for c in cell_table(rows, ["grade"], ["conventional", "adaptive"])}
    assert cells["conventional"]["energy_per_km"] is None
    assert cells["adaptive"]["energy_per_km"] == pytest.approx(5e5 / 50.0 * 1000)


# ------------------------------------------------------------------ minima and ties
README_ICE = {"name": "ice-band-on-grade", "base": "asphalt", "length": 120.0, "grade": 0.10,
              "roughness": False, "variation": False,
              "segment": [{"track": "left", "x0": 12.0, "x1": 14.0, "mu_px": 0.08}]}


def test_whole_run_minima_see_the_ice_band_the_after_ramp_minima_skip(capsys, tmp_path):
    """Issue 24: the README's ice band is crossed before t = 5 s; the console printed the
    after-ramp 'min WMI 0.850' alone. The summary adds the run's minimum, and the console
    labels both."""
    sc = tmp_path / "ice.toml"
    seg = README_ICE["segment"][0]
    sc.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in README_ICE.items() if k != "segment")
                  + "\n[[segment]]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in seg.items()) + "\n")
    out = tmp_path / "o"
    rc = main(["simulate", "--driveline", "conventional", "--terrain", str(sc), "--duration", "10",
               "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["min_wmi_run"] < 0.3 < s["min_wmi"]
    line = capsys.readouterr().out
    assert f"min WMI {s['min_wmi']:.3f} (t ≥ 5 s), {s['min_wmi_run']:.3f} over the run" in line


def test_a_tie_of_zeros_is_not_a_claim_that_holds():
    from hemob_mj.apps.study import claims
    base = {"mean_eta_vmp": 0.9, "mean_v_x": 5.0, "min_wmi": 0.0, "min_vmi": 0.2, "time_wmi_below_0.3": 0.1}
    rows = [{**base, "terrain": "soil", "driveline": d, "wmi_p01": 0.0} for d in
            ("optimized", "conventional", "non-optimized")]
    verdicts = {text: ok for text, ok, _ in claims(rows, [], ["soil"], "speed")}
    assert verdicts["soil: optimized never falls below the conventional's margin"] is None
    rows[0]["wmi_p01"], rows[0]["min_vmi"] = 0.05, 0.3
    verdicts = {text: ok for text, ok, _ in claims(rows, [], ["soil"], "speed")}
    assert verdicts["soil: optimized never falls below the conventional's margin"] is True


# ------------------------------------------------------------------ compare
def test_compare_with_a_plugin_or_another_duration_keeps_off_the_studys_folder(tmp_path, capsys, monkeypatch):
    """Issue 24: a 15 s compare with a plug-in silently replaced runs/compare-speed-0."""
    from hemob_mj import cli
    study = {"terrains": "soil,meadow,asphalt", "protocol": "speed", "seed": None, "duration": 30.0,
             "adaptive": False, "power": None, "vehicle": None, "controllers": []}
    assert cli.compare_out(study, []) == "runs/compare-speed-0"
    other = {**study, "duration": 15.0, "controllers": ["mine.py:Mine"]}
    assert cli.compare_out(other, ["mine"]) == "runs/compare-speed-0-15s-mine"
    out = tmp_path / "c"
    out.mkdir()
    (out / "compare.json").write_text(json.dumps(study))
    with pytest.raises(cli.BadInput, match="--out"):
        cli.check_compare_out(out, other, force=False)
    cli.check_compare_out(out, other, force=True)
    cli.check_compare_out(out, study, force=False)          # the same compare again: fine
    monkeypatch.chdir(tmp_path)
    assert main(["compare", "--check", "--duration", "15"]) == 0
    assert "→ runs/compare-speed-0-15s" in capsys.readouterr().out
    rc = main(["compare", "--quiet", "--check", "--duration", "15", "--out", str(out)])
    assert rc == 2 and "--force" in capsys.readouterr().err
    assert main(["compare", "--quiet", "--check", "--duration", "15", "--out", str(out), "--force"]) == 0
    # results without a compare.json: its runs' folders count, not only summary.csv (a new
    # user's run folder was overwritten without --force)
    bare = tmp_path / "bare"
    (bare / "optimized-asphalt-0").mkdir(parents=True)
    (bare / "optimized-asphalt-0" / "summary.json").write_text("{}")
    with pytest.raises(cli.BadInput, match="holds results of another run"):
        cli.check_compare_out(bare, study, force=False)
    cli.check_compare_out(bare, study, force=True)
    cli.check_compare_out(tmp_path / "empty", study, force=False)


def test_a_plugin_controller_gets_a_colour_of_its_own():
    from hemob_mj.apps.study import colors_for
    c = colors_for(["optimized", "conventional", "non-optimized", "adaptive", "mine", "yours"])
    assert len(set(c.values())) == 6 and None not in c.values()


def test_compare_takes_scenario_files_as_simulate_does(tmp_path, capsys):
    sc = tmp_path / "ice.toml"
    sc.write_text('name = "ice"\nbase = "asphalt"\nlength = 300\n[[segment]]\nx0 = 20.0\nx1 = 30.0\nmu_px = 0.1\n')
    rc = main(["compare", "--check", "--terrains", f"soil,{sc}", "--out", str(tmp_path / "c")])
    assert rc == 0, capsys.readouterr().err
    from hemob_mj.apps.study import resolve_terrains
    assert resolve_terrains(["soil", str(sc)], None) == [("soil", None, 0), ("ice", str(sc), 0)]


# ------------------------------------------------------------------ silent acceptance
def test_a_segment_past_the_course_end_is_refused_by_check(tmp_path, capsys):
    sc = tmp_path / "long.toml"
    sc.write_text('name = "past-end"\nbase = "asphalt"\nlength = 120\n[[segment]]\nx0 = 100.0\nx1 = 150.0\n'
                  'mu_px = 0.2\n')
    rc = main(["simulate", "--driveline", "conventional", "--terrain", str(sc), "--check"])
    err = capsys.readouterr().err
    assert rc == 2 and "segment[0].x1" in err and "course end" in err


def test_driveline_and_controller_together_are_refused(tmp_path, capsys):
    rc = main(["simulate", "--driveline", "optimized", "--controller", "examples/slip_equalizer.py:SlipEqualizer",
               "--terrain", "soil", "--check"])
    err = capsys.readouterr().err
    assert rc == 2 and "--driveline" in err and "--controller" in err


def test_a_bad_number_names_its_flag_once(capsys):
    rc = main(["simulate", "--driveline", "conventional", "--terrain", "soil", "--duration", "-5", "--check"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("--duration") == 1 and "outside the accepted range" in err


# ------------------------------------------------------------------ clips and docs
def test_clips_are_in_the_default_install():
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert any(d.startswith("imageio-ffmpeg") for d in deps)


def test_render_check_checks_the_encoder(monkeypatch, capsys):
    import sys
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)         # not installed
    rc = main(["render", "--driveline", "conventional", "--terrain", "soil", "--check"])
    err = capsys.readouterr().err
    assert rc == 1 and "imageio-ffmpeg" in err


def test_a_controller_without_reset_runs(tmp_path):
    src = tmp_path / "noreset.py"
    src.write_text("from hemob_mj.controllers.base import Command\n"
                   "class NoReset:\n    name = 'no-reset'\n    uses_terrain = False\n"
                   "    def update(self, m, terrain):\n        return Command(u_hept=1.0)\n")
    out = tmp_path / "o"
    assert main(["simulate", "--quiet", "--controller", f"{src}:NoReset", "--terrain", "asphalt",
                 "--duration", "0.5", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["driveline"] == "no-reset"


def test_the_measured_u_is_reported_where_the_vehicle_moves():
    """At a launch on ice the measured u (a ratio of speeds) runs far past u_max before the
    vehicle moves; where V_x ≥ 1 m/s it is the gearing the servo holds."""
    sc = scenario_from_dict({"name": "ice-patch", "base": "asphalt", "length": 80.0, "grade": 0.05,
                             "roughness": False, "variation": False,       # examples/api_tour.py's
                             "segment": [{"track": "left", "x0": 15.0, "x1": 25.0, "mu_px": 0.1}]})
    res = run(V, Terrain(sc, track=V.geometry.track), "adaptive", Protocol("speed", 6.0), 6.0)
    u, vx = res.history["u_hept"], res.history["v_x"]
    keep = task.u_measured_mask(vx)
    d = V.driveline
    assert u.max() > d.u_max + 0.5                       # the launch: a ratio of small speeds
    assert keep.any() and (~keep).any()
    assert u[keep].max() <= d.u_max and u[keep].min() >= d.u_lock - 0.01


def test_a_map_of_zero_differences_has_a_readable_colour_scale():
    from hemob_mj.apps.sweep import _scale_top
    assert _scale_top([0.0, 0.0]) == 1.0 and _scale_top([math.nan]) == 1.0 and _scale_top([0.0, 0.3]) == 0.3


def test_the_strip_charts_time_label_is_off_the_traces():
    """Issue 24: 'last 10 s' sat on the u trace; it goes below the panels."""
    from PIL import ImageFont

    from hemob_mj.apps.render import StripChart
    chart = StripChart(640, 144, ImageFont.truetype(str(_dejavu()), 13))
    img = chart.draw()                       # no data: a panel's inside is background only
    bg = np.array([22, 24, 28])
    border = (img == np.array([90, 90, 90])).all(axis=2)
    cols = np.flatnonzero(border.sum(axis=0) > 20)            # the panels' left and right edges
    x0, x1 = cols[0], cols[-1]
    rows = np.flatnonzero(border[:, (x0 + x1) // 2])          # their top and bottom edges
    assert len(rows) == 4
    top, bottom = rows[2], rows[3]                            # the u panel
    assert (img[top + 1: bottom, x0 + 1: x1] == bg).all()
    assert (img[bottom + 1:, x0: x1 + 1] != bg).any()         # the label, below it


def _dejavu():
    import matplotlib
    return Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"


def test_render_check_checks_the_renderer(monkeypatch, capsys):
    import mujoco

    from hemob_mj import render

    def no_gl(*a):
        raise RuntimeError("no EGL device")
    monkeypatch.setattr(mujoco, "GLContext", no_gl)
    assert render.check_ready() and "MUJOCO_GL" in render.check_ready()[0]
    rc = main(["render", "--driveline", "conventional", "--terrain", "soil", "--check"])
    assert rc == 1 and "no EGL device" in capsys.readouterr().err


def test_the_wmi_gauges_leave_room_for_the_right_columns_labels():
    """Issue 24: the FL bar ran into the 'FR' label. Between the bar's right edge and the
    label's first pixel there is now a gap of a quarter of the font size at least."""
    from hemob_mj.apps.render import Overlay
    ov = Overlay(640, 480)
    img = ov.draw(np.zeros((480, 640, 3), np.uint8), [], "", wmi=np.ones(4), u=1.0)
    edge = (img == np.array([200, 200, 200])).all(axis=2)
    band_rows = np.flatnonzero(edge.sum(axis=1) > 40)         # the first row of bars: top outline
    r = band_rows[0] + 3                                      # a row through the FL and FR bars
    cols = np.flatnonzero(edge[r])                            # the bars' left and right outlines
    runs = np.split(cols, np.flatnonzero(np.diff(cols) > 1) + 1)
    fl_right, fr_left = runs[1][-1], runs[2][0]
    between = np.flatnonzero(img[band_rows[0]: band_rows[0] + ov.size, fl_right + 1: fr_left].any(axis=(0, 2)))
    assert len(between)                                       # the label is there
    assert between[0] >= ov.size // 4


# ------------------------------------------------------------------ a new user's findings
def test_a_run_whose_rows_end_before_the_ramp_is_over_has_one_window():
    """A 5.0 s run logs its last row at t = 4.991 s: its means, its minima and their label
    all take the whole run (the minima over the same rows as the means: mean ≥ min)."""
    T = Terrain(scenario_from_dict({"name": "flat", "base": "meadow", "length": 120.0}), track=V.geometry.track)
    res = run(V, T, "optimized", Protocol("speed", speed=8.0), 5.0)
    s, h = res.summary, res.history
    assert h["t"][-1] < task.MEAN_FROM <= s["duration"]
    assert s["window_from"] == 0.0
    assert s["min_wmi"] == float(np.min(h["w_wmi"]))
    assert s["min_vmi"] == float(np.min(h["vmi"])) <= s["mean_vmi"]
    assert task.window_label(s["window_from"]) == "whole run"
    assert "(whole run)" in task.minima_text(s)


def test_the_mean_eta_vmp_of_a_short_run_leaves_out_the_launch():
    """η_vmp = V_x/V_a* is a ratio of small speeds at the launch (-298 at t = 0.01 s): a 3 s
    run's mean takes the rows with V_a* ≥ 1 m/s, and is an efficiency (0 < η ≤ 1.1)."""
    T = Terrain(scenario_from_dict({"name": "flat", "base": "soil", "length": 120.0}), track=V.geometry.track)
    res = run(V, T, "non-optimized", Protocol("speed", speed=8.0), 3.0)
    h = res.history
    keep = np.abs(h["v_a_star"]) >= task.ETA_MIN_SPEED
    assert not keep.all()                              # the launch's first rows are left out
    assert res.summary["mean_eta_vmp"] == float(np.mean(h["eta_vmp"][keep]))
    assert 0.0 < res.summary["mean_eta_vmp"] <= 1.1


def test_an_output_folder_that_cannot_be_made_is_bad_input_also_under_check(capsys):
    """/proc refuses new folders even to root, whose access bits say yes: exit 2 naming --out."""
    if not Path("/proc/self").exists():
        pytest.skip("no /proc")
    for extra in (["--check"], ["--duration", "0.1"]):
        assert main(["simulate", "--driveline", "optimized", "--terrain", "soil", "--out",
                     "/proc/hemob-out", *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("--out: /proc/hemob-out"), err


def test_a_directory_given_as_a_scenario_file_is_named_once(tmp_path, capsys):
    assert main(["simulate", "--driveline", "optimized", "--terrain", str(tmp_path), "--check"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("--terrain") == 1 and "is a directory" in err, err


def test_too_many_sweep_axes_say_how_many(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('name = "four"\ndrivelines = ["conventional"]\nscenario = "soil"\n[axes]\n'
                    'grade = [0.0]\nspeed = [2.0]\nduration = [5.0]\nstart_x = [5.0]\n')
    assert main(["sweep", str(spec), "--check", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "4 axes given" in err and "axes" in err.split(":")[1], err


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
def test_a_rolling_start_is_consistent(driveline):
    """start_speed: the chassis moves along its heading up the grade, every wheel rolls
    without slip and the shafts turn as the gear equalities require (their tendons' velocity
    is zero), and the vehicle is driven from the first step (the governor starts at the
    torque that carries the grade, the rolling resistance and the drag): over its first 2 s
    on a 0.1 grade of asphalt it stays within 2.5 % of that speed, the tires' steady slip
    under that force (F/(μ_px·k·W) ≈ 0.7 %) and the governor's settling; coasting until the
    governor wound up, it lost 3.6 %."""
    from hemob_mj.engine.runner import make_simulation
    sc = scenario_from_dict({"name": "roll", "base": "asphalt", "length": 80.0, "grade": 0.1, "roughness": False,
                             "variation": False, "start_speed": 4.0})
    sim = make_simulation("auto", V, Terrain(sc, track=V.geometry.track), driveline, Protocol("speed", 4.0))
    m, d = sim.model, sim.data
    theta = math.atan(0.1)
    assert d.qvel[:3] == pytest.approx([4.0 * math.cos(theta), 0.0, 4.0 * math.sin(theta)], abs=1e-12)
    assert d.qvel[sim.spin_dof] == pytest.approx(4.0 / np.asarray(V.rolling_radius), rel=1e-12)
    assert np.abs(d.ten_velocity[m.eq_obj1id]).max() < 1e-9
    assert sim.launch == 0.0
    speeds = []
    for _ in range(200):
        sim.run_steps(10)
        speeds.append(sim.chassis_state()[2])
    assert min(speeds) > 4.0 * (1 - 0.025) and max(speeds) < 4.0 * (1 + 0.025)


def test_no_go_cause_names_the_first_cause_in_its_order():
    """summary.json's no_go_cause: rollover (|roll| past atan(T/(2h)), 0.81 rad for the
    hemob-4x4) before contact and traction (immobilized, held or not), then timeout (a goal
    not reached), else null; and a run reaching its goal has none."""
    stab = task.rollover_roll(V.geometry.track, V.chassis.cg_height)
    assert stab == pytest.approx(math.atan(1.80 / (2 * 0.85)))
    calm, tipped = np.array([0.0, 0.1, -0.2]), np.array([0.0, 0.5, -stab - 0.01])
    assert task.no_go_cause(tipped, True, True, stab, False) == "rollover"
    assert task.no_go_cause(calm, True, True, stab, False) == "contact"
    assert task.no_go_cause(calm, True, False, stab, None) == "traction"
    assert task.no_go_cause(calm, False, False, stab, False) == "timeout"
    assert task.no_go_cause(calm, False, False, stab, True) is None
    assert task.no_go_cause(calm, False, False, stab, None) is None
    res = run(V, _grade(0.8, grade=0.0), "conventional", Protocol("speed", 8.0), 3.0, goal=5.0)
    assert res.time_to_goal is not None and res.summary["no_go_cause"] is None
    res = run(V, _grade(0.8, grade=0.0), "conventional", Protocol("speed", 8.0), 1.0, goal=30.0)
    assert res.time_to_goal is None and res.summary["no_go_cause"] == "timeout"
