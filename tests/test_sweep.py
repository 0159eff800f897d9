"""Mobility maps on Dask (docs/mobility-maps.md, hemob sweep / hemob map)."""
from __future__ import annotations

import csv
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hemob_mj.apps.cli import main
from hemob_mj.apps.sweep import TIMING

SPEC = '''
name = "tiny"
drivelines = ["conventional", "non-optimized"]
seeds = {seeds}
duration = 8.0
goal = 10.0
speed = 4.0

[scenario]
base = "meadow"
length = 40.0
roughness = false
variation = false
[[scenario.segment]]
track = "both"
x0 = 8.0
x1 = 40.0
mu_px = 0.5

[axes]
grade = [0.0, 0.25]
"segment.0.mu_px" = [0.1, 0.6]
'''

BOOM = '''
from hemob_mj.controllers.base import Command
class Boom:
    name = "boom"
    uses_terrain = False
    def reset(self):
        pass
    def update(self, m, terrain):
        if m.t > 0.3:
            raise RuntimeError("rule broke")
        return Command(u_hept=1.0)
'''


def spec(tmp_path, seeds=1, name="tiny.toml", text=SPEC):
    f = tmp_path / name
    f.write_text(text.replace("{seeds}", str(seeds)) if "{seeds}" in text else text)
    return f


def rows_of(out: Path, drop=TIMING):
    with open(out / "results.csv", newline="") as fh:
        rows = [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(fh)]
    return sorted(rows, key=lambda r: r["key"])


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted sweep on a real LocalCluster of 2 worker processes."""
    tmp = tmp_path_factory.mktemp("sweep")
    out = tmp / "ref"
    assert main(["sweep", str(spec(tmp, seeds=2)), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_a_sweep_on_a_local_cluster_writes_results_cells_maps(reference):
    rows = rows_of(reference, drop=())
    assert len(rows) == 4 * 2 * 2 and {r["status"] for r in rows} == {"ok"}
    assert {"key", "grade", "segment.0.mu_px", "driveline", "seed", "go", "time_to_goal", "speed_made_good",
            "mean_eta_vmp", "energy_in", "status"} <= set(rows[0])
    for r in rows:                                    # the go rule: speed made good = goal / time
        if r["go"] == "True":
            assert float(r["speed_made_good"]) == pytest.approx(10.0 / float(r["time_to_goal"]))
            assert float(r["duration"]) <= float(r["time_to_goal"]) + 0.02   # the run stopped at the goal
        else:
            assert float(r["speed_made_good"]) == 0.0
    with open(reference / "cells.csv", newline="") as fh:
        cells = list(csv.DictReader(fh))
    assert len(cells) == 4 * 2 and {int(c["n"]) for c in cells} == {2}
    p_go = {float(c["p_go"]) for c in cells}
    assert 0.0 in p_go and 1.0 in p_go                # both go and no-go cells
    import matplotlib.image as mpimg
    for f in ("map_p_go.png", "map_speed.png", "map_gain.png"):
        img = mpimg.imread(reference / f)
        assert img.ndim == 3 and img.shape[0] > 100 and img.std() > 0.05, f
    rep = (reference / "report.md").read_text()
    assert "16 runs (16 ok, 0 failed)" in rep and "map_p_go.png" in rep
    # hemob map redraws from results.csv alone
    (reference / "map_p_go.png").unlink()
    assert main(["map", str(reference), "--quiet"]) == 0 and (reference / "map_p_go.png").exists()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_the_same_sweep_on_a_separate_scheduler_and_workers(tmp_path, reference):
    dask = str(Path(sys.executable).parent / "dask")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--dashboard-address", "127.0.0.1:0"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=env, cwd=tmp_path)]
    try:
        time.sleep(2.0)
        for _ in range(2):
            procs.append(subprocess.Popen([dask, "worker", addr, "--nthreads", "1", "--host", "127.0.0.1",
                                           "--dashboard-address", "127.0.0.1:0"], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL, env=env, cwd=tmp_path))
        time.sleep(3.0)
        out = tmp_path / "remote"
        assert main(["sweep", str(spec(tmp_path, seeds=2)), "--out", str(out), "--scheduler", addr,
                     "--quiet"]) == 0
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    assert rows_of(out) == rows_of(reference)


@pytest.mark.slow
def test_a_killed_sweep_resumes_and_ends_as_an_uninterrupted_one(tmp_path, reference):
    out = tmp_path / "killed"
    f = spec(tmp_path, seeds=2)
    cmd = [sys.executable, "-m", "hemob_mj", "sweep", str(f), "--out", str(out), "--workers", "2", "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    db = out / "results.sqlite"
    deadline = time.monotonic() + 300          # a cold start on a loaded 2-core host: workers compile first
    n = 0
    while time.monotonic() < deadline and p.poll() is None:
        if db.exists():
            try:
                with sqlite3.connect(db) as c:
                    n = c.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            except sqlite3.OperationalError:
                n = 0
            if n >= 3:
                break
        time.sleep(0.05)
    assert p.poll() is None, f"the sweep ended before it could be killed: {p.stderr.read()}"
    assert n >= 3, f"only {n} runs finished in 300 s: the host is too slow for this test"
    os.killpg(p.pid, signal.SIGKILL)                   # client and its worker processes
    p.wait(timeout=30)
    with sqlite3.connect(db) as c:
        kept = c.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        killed_wall = float(c.execute("SELECT v FROM meta WHERE k = 'wall_time'").fetchone()[0])
    assert 3 <= kept < 16                             # finished runs survived, some were missing
    assert killed_wall > 0.0                          # and the killed session's time counts in the total
    r = subprocess.run(cmd[:-1], check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{16 - kept} this time" in r.stdout
    assert rows_of(out) == rows_of(reference)


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_the_sweep_goes_on(tmp_path):
    (tmp_path / "boom.py").write_text(BOOM)
    out = tmp_path / "fail"
    rc = main(["sweep", str(spec(tmp_path)), "--out", str(out), "--workers", "1", "--quiet",
               "--controller", f"{tmp_path / 'boom.py'}:Boom"])
    assert rc == 0
    rows = rows_of(out)
    bad = [r for r in rows if r["driveline"] == "boom"]
    good = [r for r in rows if r["driveline"] != "boom"]
    assert len(bad) == 4 and all(r["status"].startswith("error: controller 'boom' raised RuntimeError")
                                 and "rule broke" in r["status"] and r["go"] == "False" for r in bad)
    assert len(good) == 8 and all(r["status"] == "ok" for r in good)
    assert "4 failed" in (out / "report.md").read_text()


@pytest.mark.slow
def test_a_different_spec_against_an_existing_out_exits_2(tmp_path, capsys, reference):
    other = SPEC.replace("goal = 10.0", "goal = 12.0")
    rc = main(["sweep", str(spec(tmp_path, text=other)), "--out", str(reference), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--out" in err and "different sweep" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("edit,field", [
    (("name = \"tiny\"", ""), "name"),
    (("drivelines = [\"conventional\", \"non-optimized\"]", "drivelines = []"), "drivelines"),
    (("drivelines = [\"conventional\", \"non-optimized\"]", "drivelines = [\"hybrid\"]"), "drivelines"),
    (("seeds = {seeds}", "seeds = 0"), "seeds"),
    (("seeds = {seeds}", "seeds = [1, 1]"), "seeds"),
    (("goal = 10.0", "goal = -1.0"), "goal"),
    (("goal = 10.0", "goal = 500.0"), "goal"),
    (("speed = 4.0", "speed = nan"), "speed"),
    (("duration = 8.0", "duration = \"long\""), "duration"),
    (("grade = [0.0, 0.25]", "grade = []"), "axes.grade"),
    (("grade = [0.0, 0.25]", "grade = [0.0, 0.9]"), "axes.grade"),
    (("grade = [0.0, 0.25]", "wind = [1.0]"), "axes.wind"),
    (("\"segment.0.mu_px\" = [0.1, 0.6]", "\"segment.3.mu_px\" = [0.1]"), "axes.segment.3.mu_px"),
    (("\"segment.0.mu_px\" = [0.1, 0.6]", "\"segment.0.mu_px\" = [0.1, 3.0]"), "axes.segment.0.mu_px"),
    (("\"segment.0.mu_px\" = [0.1, 0.6]", "\"segment.0.mu_px\" = {start = 0.1, stop = 0.6}"),
     "axes.segment.0.mu_px"),
    (("[axes]", "colour = 1\n[axes]"), "colour"),
    (("length = 40.0", "length = 40.0\nwobble = 1"), "scenario"),
])
def test_every_spec_error_exits_2_naming_the_field(tmp_path, capsys, edit, field):
    text = SPEC.replace(*edit)
    assert text != SPEC
    out = tmp_path / "o"
    rc = main(["sweep", str(spec(tmp_path, text=text)), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "tiny.toml" in err and field in err, err
    assert not (out / "results.csv").exists()


def test_random_bytes_as_a_sweep_spec(tmp_path, capsys):
    from hypothesis import given, settings
    from hypothesis import strategies as st

    @settings(max_examples=40, deadline=None, derandomize=True)
    @given(data=st.binary(max_size=200))
    def prop(data):
        f = tmp_path / "fuzz.toml"
        f.write_bytes(data)
        rc = main(["sweep", str(f), "--out", str(tmp_path / "o"), "--check", "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and "fuzz.toml" in err
    prop()


def test_sweep_runs_start_rolling_at_their_speed_unless_the_scenario_says(tmp_path):
    """docs/mobility-maps.md, issue 20: a launch is not an immobilization. A sweep's runs start rolling
    at their commanded speed (a speed axis included), 1 m/s under the power protocol, and a
    scenario's own start_speed (0: from rest) is kept."""
    from hemob_mj.apps.sweep import POWER_START_SPEED, load_spec
    base = ('name = "s"\ndrivelines = ["conventional"]\nduration = 5.0\ngoal = 10.0\n{extra}\n'
            '[scenario]\nbase = "meadow"\nlength = 40.0\n{sc}\n[axes]\nspeed = [1.0, 3.0]\n')
    cases = (("", "", [1.0, 3.0]), ("", "start_speed = 0.0", [0.0, 0.0]),
             ('protocol = "power"', "", [POWER_START_SPEED] * 2))
    for extra, sc, want in cases:
        p = tmp_path / "spec.toml"
        p.write_text(base.format(extra=extra, sc=sc))
        spec = load_spec(p)
        assert [spec.scenario_of(c)["start_speed"] for c in spec.cells()] == want


def test_a_segments_grade_is_a_sweep_axis(tmp_path):
    """axes."segment.0.grade": a grade approached from the flat, swept; each task's scenario
    carries its value, and the terrain rises at that grade on the segment only."""
    from hemob_mj.apps.sweep import load_spec
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    text = SPEC.replace('[axes]\ngrade = [0.0, 0.25]\n"segment.0.mu_px" = [0.1, 0.6]',
                        '[axes]\n"segment.0.grade" = [0.1, 0.2]')
    tasks = load_spec(spec(tmp_path, text=text)).tasks(None, False)
    assert sorted({t["scenario"]["segment"][0]["grade"] for t in tasks}) == [0.1, 0.2]
    for t in tasks:
        T = Terrain(scenario_from_dict(t["scenario"]))
        g = t["scenario"]["segment"][0]["grade"]
        # flat before x0 = 8 m, the segment's grade on it (heights integrate the grade along x)
        h = lambda x: float(np.asarray(T.height_at(x, 0.0)).ravel()[0])
        assert h(2.0) == pytest.approx(h(6.0), abs=1e-9)
        assert h(30.0) - h(20.0) == pytest.approx(10.0 * g, rel=1e-6)


def test_results_csv_gains_the_present_only_fields_where_a_run_has_them(tmp_path):
    """A scalar summary field "present only" in some runs (a cone-index run's vci_1, vci_50,
    nrmm_go; a route's s_route) is a results.csv column where any run has it, empty in the
    others; one no run has is not a column; the lists (bn) are left to results.sqlite."""
    from types import SimpleNamespace
    from hemob_mj.apps.sweep import SUMMARY_FIELDS, result_rows, write_results
    spec = SimpleNamespace(axes=[("grade", [0.0, 0.1])])
    tasks = [{"key": f"k{i}", "cell": (g,), "driveline": "conventional", "seed": 0}
             for i, g in enumerate((0.0, 0.1))]
    base = {k: 1.0 for k in SUMMARY_FIELDS}
    cone = {**base, "vci_1": 126.7, "vci_50": 258.6, "nrmm_go": True, "bn": [30.0, 30.0, 31.0, 31.0]}
    results = {"k0": {"go": True, "time_to_goal": 5.0, "speed_made_good": 2.0, "summary": cone, "status": "ok"},
               "k1": {"go": False, "time_to_goal": None, "speed_made_good": 0.1, "summary": base, "status": "ok"}}
    write_results(result_rows(spec, tasks, results), spec, tmp_path / "results.csv")
    with open(tmp_path / "results.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    cols = list(got[0])
    assert cols[-4:] == ["status", "vci_1", "vci_50", "nrmm_go"], cols
    assert "bn" not in cols and "s_route" not in cols and "note" not in cols
    assert (got[0]["vci_1"], got[0]["vci_50"], got[0]["nrmm_go"]) == ("126.7", "258.6", "True")
    assert (got[1]["vci_1"], got[1]["vci_50"], got[1]["nrmm_go"]) == ("", "", "")
    # a results.csv read back without its results.sqlite: the present-only columns are no axes
    from hemob_mj.apps.sweep import draw
    draw(tmp_path)
    with open(tmp_path / "cells.csv", newline="") as fh:
        cells = list(csv.DictReader(fh))
    assert [c["grade"] for c in cells] == ["0.0", "0.1"] and "vci_1" not in cells[0], cells
