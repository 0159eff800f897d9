"""Every example in examples/ runs (shortened) and gives sane, physical output."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from conftest import stderr_tail

pytestmark = pytest.mark.slow      # the examples and scripts end to end, most in subprocesses

EX = Path(__file__).resolve().parents[1] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EX / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_api_tour(tmp_path, capsys):
    res = load("api_tour").main(tmp_path, 2.0)
    text = capsys.readouterr().out
    assert res["rows"] == 200 and 2.0 < res["distance"] < 20.0 and 2.0 < res["mine"] < 20.0
    assert "quasi-static at 4 kN" in text and (tmp_path / "adaptive-ice" / "summary.json").exists()


def test_cem_policy_search_runs_and_evaluates_on_held_out_seeds(capsys):
    out = load("cem_policy").main(["--iterations", "1", "--population", "2", "--duration", "1.5",
                                   "--train-seeds", "0", "--test-seeds", "100"])
    assert np.all(np.isfinite(out["theta"])) and out["steps_per_second"] > 0
    ev = out["held_out"]
    assert set(ev) == {"non-optimized", "adaptive", "cem-linear"}
    for r in ev.values():
        assert 0.5 < r["distance"] < 10.0 and np.isfinite(r["mean_eta_vmp"])


def test_the_slip_equalizer_loads_as_a_plugin():
    from hemob_mj.apps.controller_plugins import resolve
    from hemob_mj.inputs.vehicle import load_vehicle
    cs = resolve(f"{EX / 'slip_equalizer.py'}:SlipEqualizer")
    assert cs.label == "slip-equalizer"
    ctrl = cs.make(load_vehicle())
    assert ctrl.uses_terrain is False


def test_the_benchmark_script_runs_and_prints_every_ratio(tmp_path):
    """scripts/benchmark.py, shortened (no timing is asserted): it runs every case, pinned to
    one CPU too, and prints the floors and each driveline's ratios and real-time factor."""
    import subprocess
    import sys
    script = Path(__file__).resolve().parents[1] / "scripts" / "benchmark.py"
    out = subprocess.run([sys.executable, str(script), "--seconds", "0.2", "--repeat", "1", "--one-cpu"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, stderr_tail(out.stderr)
    text = out.stdout
    assert "1 CPU(s)" in text and "the floor at the simulation's MuJoCo settings" in text
    for dl in ("conventional", "non-optimized", "optimized", "adaptive"):
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(dl + " "))
        assert line.rstrip().endswith("x") and len(line.split()) == 12, line      # name and 11 figures
    assert list(tmp_path.iterdir()) == []               # writes nothing where it runs


def test_the_benchmark_takes_the_composed_drivelines(tmp_path):
    """scripts/benchmark.py --drivelines with the new differentials (shortened, no timing
    asserted): a row for each, and the run loop's per-step and once-a-run costs apart."""
    import subprocess
    import sys
    script = Path(__file__).resolve().parents[1] / "scripts" / "benchmark.py"
    names = ("part-time", "torsen", "vectoring")
    out = subprocess.run([sys.executable, str(script), "--seconds", "0.2", "--repeat", "1", "--one-cpu",
                          "--drivelines", ",".join(names)], capture_output=True, text=True, timeout=600,
                         cwd=tmp_path)
    assert out.returncode == 0, stderr_tail(out.stderr)
    lines = out.stdout.splitlines()
    assert any("once a run" in ln for ln in lines)
    for dl in names:
        line = next(ln for ln in lines if ln.strip().startswith(dl + " "))
        assert line.rstrip().endswith("x") and len(line.split()) == 12, line      # name and 11 figures
    assert not any(ln.strip().startswith("conventional ") for ln in lines)
    assert list(tmp_path.iterdir()) == []


def test_the_benchmarks_terrain_suite_prints_every_case_as_a_ratio(tmp_path):
    """scripts/benchmark.py --terrain-suite, shortened (no timing is asserted): every driveline
    on every terrain of the suite, as µs/step and ×flat, writing nothing where it runs."""
    import subprocess
    import sys
    script = Path(__file__).resolve().parents[1] / "scripts" / "benchmark.py"
    out = subprocess.run([sys.executable, str(script), "--terrain-suite", "--seconds", "0.2", "--repeat", "1"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, stderr_tail(out.stderr)
    lines = out.stdout.splitlines()
    assert all(c in lines[1] for c in ("flat", "grade 0.50", "side 0.30", "2d rough", "dem"))
    for dl in ("conventional", "non-optimized", "optimized", "adaptive"):
        line = next(ln for ln in lines if ln.strip().startswith(dl + " "))
        assert line.count("x)") == 7 and "(1.00x)" in line, line
    assert list(tmp_path.iterdir()) == []


def test_the_route_example_drives_to_its_end(tmp_path, capsys):
    """examples/route_s_bend.toml (its waypoints in route_s_bend.csv beside it): the run ends
    at the route's end, its distance the route's length, within 0.5 m of the path."""
    import json

    from hemob_mj.apps.cli import main
    from hemob_mj.io.log import read_log
    out = tmp_path / "s-bend"
    rc = main(["simulate", "--quiet", "--driveline", "conventional", "--terrain", str(EX / "route_s_bend.toml"),
               "--speed", "8", "--duration", "30", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert "end of the route" in s["note"] and s["no_go_cause"] is None
    assert 0.0 <= s["s_route"] - s["route_length"] < 0.1 and s["distance"] > 100.0
    veh = read_log(out / "run.mcap", topics=["/vehicle"])["/vehicle"]
    assert max(abs(m["e_y"]) for m in veh) < 0.5


def _doc_commands():
    """Every `hemob simulate` / `hemob render` command that the docs, the README and the
    examples' own comments give on a scenario of examples/ (continued lines joined)."""
    import re
    root = EX.parent
    files = [root / "README.md", *sorted((root / "docs").rglob("*.md")), *sorted(EX.glob("*.toml"))]
    for f in files:
        text = re.sub(r"\\\n\s*(#\s*)?", " ", f.read_text())
        for line in text.splitlines():
            m = re.search(r"hemob (simulate|render) .*--terrain (examples/[\w.-]+\.toml)", line)
            if m:
                yield f.relative_to(root), line.strip().lstrip("#").strip(), root / m.group(2)


def test_the_docs_examples_ask_for_no_more_time_than_their_course_holds():
    """A straight course's example runs at most as long as the course lasts at the commanded
    speed (V*, an upper bound of V_x: a run started below it, or climbing, covers less):
    start_x + V*·duration within the course end (END_MARGIN before the end, for the front
    axle). A route's example ends at the route's end, as its page says, and is left out."""
    import re

    from hemob_mj.engine.task import Protocol, end_x
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import load_scenario
    wheelbase = load_vehicle(None).geometry.wheelbase
    seen = 0
    for where, cmd, path in _doc_commands():
        sc = load_scenario(path)
        if sc.route is not None:
            continue
        dur = re.search(r"--duration ([\d.]+)", cmd)
        speed = re.search(r"--speed ([\d.]+)", cmd)
        duration = float(dur.group(1)) if dur else 30.0               # the command's default
        v = float(speed.group(1)) if speed else Protocol().speed
        reach = sc.start_x + v * duration
        assert reach <= end_x(sc.length, wheelbase), (
            f"{where}: `{cmd}` runs {duration:g} s at {v:g} m/s to x = {reach:.0f} m, past the course end "
            f"x = {end_x(sc.length, wheelbase):.0f} m of {path.name}")
        seen += 1
    assert seen >= 2


def test_the_area_cone_example_is_its_script_s_output_and_a_valley_nrmm_splits(tmp_path):
    """examples/area-cone (docs/cone-index.md, "An area beside NRMM"): make_area.py writes
    dem.npy and ci.npy bit for bit as committed (a fixed seed); area.toml reads them as 8 × 6
    units of 100 m whose RCI follows the relief (rank correlation with the height above the
    valley's falling floor over 0.9, where the raster upside down gives 0.81: its rows are the
    DEM's), NRMM's verdict splits them, and every unit NRMM calls no-go lies below every firm
    ridge unit (RCI ≥ 400 kPa)."""
    from hemob_mj.apps.area import cut_units, load_area_spec
    from hemob_mj.apps.area_nrmm import nrmm_units
    folder = EX / "area-cone"
    load("area-cone/make_area").main(tmp_path)
    for name in ("dem.npy", "ci.npy"):
        assert np.array_equal(np.load(tmp_path / name), np.load(folder / name)), name
    sp = load_area_spec(folder / "area.toml")
    dem = sp.load_dem()
    units = cut_units(sp, dem)
    assert units.shape == (6, 8) and units.valid.all()
    xc, yc = units.centres()
    above_floor = dem.heights(xc, yc, 1.0) - 0.015 * xc[None, :]     # the floor falls 1.5 % westwards

    def ranks(a):
        return np.argsort(np.argsort(a.ravel()))
    assert np.corrcoef(ranks(above_floor), ranks(units.rci))[0, 1] > 0.9
    go = nrmm_units(sp, units).go.astype(bool)
    assert 0 < go.sum() < go.size
    assert above_floor[~go].max() < above_floor[units.rci >= 400.0].min()


def test_the_area_dual_example_is_its_script_s_output_and_each_class_runs_under_both_laws(tmp_path):
    """examples/area-dual (docs/area-maps.md, "A class under both laws"): make_area.py writes dem.npy
    and lc.npy bit for bit as committed; area.toml's two classes each give a Bekker–Wong soil and a
    cone index, so each has a design under each law, keyed apart."""
    from hemob_mj.apps.area import class_laws, class_table, cut_units, load_area_spec, surface_tasks
    folder = EX / "area-dual"
    load("area-dual/make_area").main(tmp_path)
    for name in ("dem.npy", "lc.npy"):
        assert np.array_equal(np.load(tmp_path / name), np.load(folder / name)), name
    sp = load_area_spec(folder / "area.toml")
    units = cut_units(sp, sp.load_dem())
    assert units.shape == (5, 7) and units.valid.all() and set(np.unique(units.cls)) == {1, 7}
    classes = class_table(sp, units)
    assert all(class_laws(c) == ("cone-index", "bekker-wong") for c in classes.values())
    tasks = surface_tasks(sp, units, sp.fingerprint())
    assert len(tasks) == 432 and len({t["key"] for t in tasks}) == 432       # the report's 432 design runs
    assert {(t["class"], t["law"]) for t in tasks} == {(c, law) for c in (1, 7) for law in ("cone-index", "bekker-wong")}
