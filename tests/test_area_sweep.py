"""What must hold of hemob area (issue 21): a region of uniform soil and a single slope
gives the same P(go) as the grade × friction map (hemob sweep) at that grade and μ, within
one grid step. The sweep and the areas run on one real local Dask cluster."""
from __future__ import annotations

import csv

import numpy as np
import pytest

pytestmark = pytest.mark.slow      # a Dask LocalCluster of two worker processes

pytest.importorskip("rasterio")
distributed = pytest.importorskip("dask.distributed")

MU, F_R = 0.5, 0.12           # the soil: μ_px everywhere (a class of the land-cover raster), the preset's f_r
SPEED, GOAL, DURATION = 4.0, 20.0, 23.0
LENGTH = 50.0                 # the design runs' plane (hemob_mj.apps.area.design_scenario: 5 + goal + 25)
GRADES = [-0.35, 0.2, 0.25, 0.3, 0.35]     # the map's grades (step 0.05 from 0.2)
STEP = 0.05
DRIVELINES = ["conventional", "non-optimized"]


def _plane_dem(grade, nx=30, ny=24, cell=10.0):
    """Heights rising ``grade`` eastwards, row 0 north."""
    x = np.arange(nx) * cell
    return np.tile(100.0 + grade * x, (ny, 1))


def _sweep_spec(path):
    """The grade × friction map on the area's own ground: the soil preset's 2D field (as
    the area's design runs carry) with μ_px = MU over the whole plane, started rolling."""
    path.write_text(
        f'name = "plane map"\ndrivelines = {DRIVELINES!r}\nseeds = 3\nprotocol = "speed"\n'
        f"speed = {SPEED}\ngoal = {GOAL}\nduration = {DURATION}\n"
        f'[scenario]\nbase = "soil"\nfield = "2d"\nlength = {LENGTH}\nstart_x = 5.0\nside_slope = 0.0\n'
        f"start_speed = {SPEED}\n[[scenario.segment]]\nx0 = 0.0\nx1 = {LENGTH}\nmu_px = {MU}\n"
        f'[axes]\ngrade = {GRADES!r}\n"segment.0.mu_px" = [{MU}]\n'.replace("'", '"'))
    return path


def _area_spec(folder, grade, headings, grade_step):
    folder.mkdir()
    z = _plane_dem(grade)
    np.save(folder / "dem.npy", z)
    np.save(folder / "soil.npy", np.ones(z.shape, dtype=np.int16))      # one class: uniform soil
    p = folder / "area.toml"
    p.write_text(f'name = "plane {grade}"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = {DRIVELINES!r}\n'
                 f'base = "soil"\n[classes]\nraster = "soil.npy"\nmap = {{ 1 = {{ mu_px = {MU} }} }}\n'
                 f"[units]\nsize = 80.0\nheadings = {headings}\n"
                 f"[runs]\nseeds = 3\nspeed = {SPEED}\ngoal = {GOAL}\nduration = {DURATION}\n"
                 f"grade_step = {grade_step}\nvalidate = 0\n".replace("'", '"'))
    return p


def _line(p: dict, grades) -> float:
    """The map's 90 % go line: the steepest grade (≥ 0) up to which every grade goes at 90 %."""
    top = -np.inf
    for g in sorted(x for x in grades if x >= 0):
        if p[g] < 0.9:
            break
        top = g
    return top


def test_a_uniform_slope_gives_the_grade_friction_maps_p_go_within_one_step(tmp_path):
    """The map (5 grades × 2 drivelines × 3 seeds) and two planes of the same soil: at 0.20
    (within both drivelines' quasi-static limits, tan θ ≤ (μ − f_r)/(1 + 2μh/L) ≈ 0.30 all
    open, μ − f_r = 0.38 coupled) with one heading, straight uphill, and at 0.35 (beyond the
    all-open limit) with two, up and down. The uphill heading's P(go) is the map's at that
    grade and μ; two headings average the map's cells at the grades they see (± the slope,
    no side slope); and the area's 90 % verdict sits on the map's 90 % line within a step."""
    from hemob_mj.apps.area import load_area_spec
    from hemob_mj.apps.area_run import area
    from hemob_mj.apps.sweep import load_spec, sweep
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.driveline import resolve_layout
    from hemob_mj.physics.quasistatic import grade_limit
    quiet = dict(progress=False, say=lambda m: None)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address="127.0.0.1:0", silence_logs=50) as cluster:
        addr = cluster.scheduler_address
        res = sweep(load_spec(_sweep_spec(tmp_path / "map.toml")), tmp_path / "map", scheduler=addr, **quiet)
        assert res["failed"] == 0
        lo = area(load_area_spec(_area_spec(tmp_path / "lo", 0.2, 1, STEP)), tmp_path / "lo" / "out",
                  scheduler=addr, **quiet)
        hi = area(load_area_spec(_area_spec(tmp_path / "hi", 0.35, 2, 0.35)), tmp_path / "hi" / "out",
                  scheduler=addr, **quiet)
    assert lo["failed"] == hi["failed"] == 0 and lo["units"] == hi["units"] == 6
    assert lo["runs"] == 1 * 2 * 3          # one design point (0.20, no side slope) × drivelines × seeds
    assert hi["runs"] == 3 * 2 * 3          # −0.35, 0 and 0.35 of grade
    cells = list(csv.DictReader(open(tmp_path / "map" / "cells.csv")))
    P = {d: {float(c["grade"]): float(c["p_go"]) for c in cells if c["driveline"] == d} for d in DRIVELINES}

    def area_p(out):
        rows = list(csv.DictReader(open(out / "units.csv")))
        p = {d: {float(r["p_go"]) for r in rows if r["driveline"] == d} for d in DRIVELINES}
        assert all(len(v) == 1 for v in p.values()), p          # one slope: every unit alike
        return {d: v.pop() for d, v in p.items()}
    p_lo, p_hi = area_p(tmp_path / "lo" / "out"), area_p(tmp_path / "hi" / "out")
    v = load_vehicle(None)
    for d in DRIVELINES:
        # straight uphill: the map's cell at that grade and μ
        assert p_lo[d] == P[d][0.2], (d, p_lo[d], P[d])
        # up and down the 0.35 slope: the mean of the map's cells at +0.35 and −0.35
        assert p_hi[d] == pytest.approx((P[d][0.35] + P[d][-0.35]) / 2, abs=1e-12), (d, p_hi[d], P[d])
        assert P[d][-0.35] == 1.0                     # downhill every run goes
        # the area's verdict at 90 % against the map's line, within one grade step
        line = _line(P[d], GRADES)
        for g, p in ((0.2, p_lo[d]), (0.35, 2 * p_hi[d] - P[d][-0.35])):
            if g <= line - STEP + 1e-9:
                assert p >= 0.9, (d, g, line, P[d])
            if g >= line + 2 * STEP - 1e-9:
                assert p < 0.9, (d, g, line, P[d])
        # the physics: below the quasi-static limit it goes; the all-open driveline stops
        # beyond its limit, which the runs put no higher than one step above it
        layout, _ = resolve_layout(d, v.driveline)
        lim = grade_limit(v, layout, MU, F_R)
        assert P[d][0.2] >= 0.9 and lim > 0.2, (d, lim, P[d])
        assert line <= lim + STEP, (d, line, lim, P[d])
    lim_open = grade_limit(v, resolve_layout("conventional", v.driveline)[0], MU, F_R)
    assert lim_open < 0.35 and P["conventional"][0.35] < 0.9, (lim_open, P["conventional"])
    # the quasi-static limits drawn and reported (on the class's ground, μ_px 0.5: 0.30 all
    # open, 0.38 coupled): every unit of the 0.20 plane within both, and of the 0.35 plane
    # within the coupled one's only (beyond the all-open one: half its headings)
    from hemob_mj.apps.area import cut_units
    from hemob_mj.apps.area_report import quasi_static
    for folder, g in (("lo", 0.2), ("hi", 0.35)):
        sp = load_area_spec(tmp_path / folder / "area.toml")
        qs = quasi_static(sp, cut_units(sp, sp.load_dem()))
        report = (tmp_path / folder / "out" / "report.md").read_text()
        assert "hatches the units it puts below 90 %" in report and "Where they disagree:" in report
        for d, (lims, below) in qs.items():
            lim = lims[1]
            assert lim == pytest.approx(grade_limit(v, resolve_layout(d, v.driveline)[0], MU, F_R), abs=1e-12)
            beyond = lim < g
            assert bool(below.all()) == beyond and bool(below.any()) == beyond, (folder, d, lim, below)
            assert f"| {d} | {lim:.3f} | {0 if beyond else 6} |" in report, (d, report)
        assert [lims[1] < g for lims, _ in qs.values()] == [g > 0.3, False], qs
