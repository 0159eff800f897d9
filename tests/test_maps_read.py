"""The maps and plots read as a reviewer reads them: a value's colour is the colour map's,
whatever the relief under it; the units' borders are drawn; the go line follows the cells'
edges on a coarse grid; the sweep's axes are named in words and units; the route map marks
the runs that reached the end; route.toml names its DEM relative to itself; the quick-look
plot draws the path and e_y."""
from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("matplotlib")


@pytest.fixture
def figures(monkeypatch):
    """The figures the code under test saves, by file name (not written; kept open)."""
    import matplotlib.figure
    import matplotlib.pyplot as plt
    seen = {}

    def savefig(fig, path, **kw):
        seen[str(path).rsplit("/", 1)[-1].replace(".part", "")] = fig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    monkeypatch.setattr(plt, "close", lambda *a, **k: None)
    monkeypatch.setattr("pathlib.Path.replace", lambda self, target: None)
    return seen


def _relief_area(tmp_path, nx=80, ny=60, size=100.0):
    """A 10 m DEM of rolling hills (±20 m, grades under 0.15: within every quasi-static
    limit, so no unit is hatched) cut into units of ``size`` m, one heading."""
    from hemob_mj.apps.area import cut_units, load_area_spec
    x, y = np.meshgrid(np.arange(nx) * 10.0, np.arange(ny) * 10.0)
    z = 300.0 + 20.0 * np.sin(x / 160.0) * np.cos(y / 130.0)
    np.save(tmp_path / "dem.npy", z)
    p = tmp_path / "spec.toml"
    p.write_text('name = "hills"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["conventional"]\n'
                 f'[units]\nsize = {size}\nheadings = 1\n')
    sp = load_area_spec(p)
    dem = sp.load_dem()
    return sp, dem, cut_units(sp, dem)


def _maps(units, p):
    from hemob_mj.apps.area_report import CAUSES
    p = np.broadcast_to(np.asarray(p, float), units.shape).copy()
    return SimpleNamespace(p={"conventional": p}, se={"conventional": p * 0}, v={"conventional": p},
                           causes={"conventional": {c: np.zeros(units.shape) for c in CAUSES}})


def _pixels(fig):
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


def _centre_colours(fig, ax, units):
    """The most frequent colour (RGB) of the 7 × 7 pixels about each valid unit's centre
    (a thin line crossing the block is a minority of its pixels)."""
    img = _pixels(fig)
    xc, yc = units.centres()
    out = []
    for j, i in zip(*np.nonzero(units.valid)):
        px, py = ax.transData.transform((xc[i] * 1e-3, yc[j] * 1e-3))
        r, c = img.shape[0] - 1 - int(round(py)), int(round(px))
        block = img[r - 3:r + 4, c - 3:c + 4].reshape(-1, 3)
        colours, counts = np.unique(block, axis=0, return_counts=True)
        out.append(colours[np.argmax(counts)])
    return np.array(out)


def test_a_uniform_p_go_reads_as_one_colour_over_relief_and_the_units_borders_are_drawn(tmp_path, figures):
    """P(go) = 1 on every unit of a hilly DEM: every unit's centre shows the colour map's
    colour of 1 (the hillshade tints none), and the valid units' edges are drawn, each once."""
    import matplotlib
    from hemob_mj.apps.area_report import draw_maps
    sp, dem, units = _relief_area(tmp_path)
    assert units.valid.all()
    draw_maps(sp, dem, units, _maps(units, 1.0), tmp_path / "map_p_go.png")
    fig = figures["map_p_go.png"]
    ax = fig.axes[0]
    want = np.round(np.array(matplotlib.colormaps["RdYlGn"](1.0)[:3]) * 255).astype(int)
    got = _centre_colours(fig, ax, units)
    assert np.all(np.abs(got - want) <= 1), (got[np.any(np.abs(got - want) > 1, axis=1)][:5], want)
    borders = [c for c in ax.collections if c.get_gid() == "unit-borders"]
    ny, nx = units.shape
    assert len(borders) == 1 and len(borders[0].get_segments()) == nx * (ny + 1) + ny * (nx + 1)


def test_the_area_go_line_follows_the_units_edges(tmp_path, figures):
    """P(go) 1 on the units within 300 m of the region's west edge and beyond 400 m of its
    south edge, 0 elsewhere (a region of 7 × 5 units of 100 m): the 90 %
    line is the staircase of unit edges between them, nothing across a unit."""
    from hemob_mj.apps.area_report import draw_maps
    sp, dem, units = _relief_area(tmp_path)
    xc, yc = units.centres()
    x0, y0 = units.x0, units.y0
    p = ((xc[None, :] < x0 + 300.0) | (yc[:, None] > y0 + 400.0)).astype(float)
    draw_maps(sp, dem, units, _maps(units, p), tmp_path / "map_p_go.png")
    ax = figures["map_p_go.png"].axes[0]
    lines = [c for c in ax.collections if c.get_gid() == "go-line"]
    assert len(lines) == 1
    segs = {tuple(map(tuple, np.round(np.asarray(s) * 1e3 - (x0, y0), 6))) for s in lines[0].get_segments()}
    # from the region's corner: the vertical edge x = 300 m below y = 400 m, the horizontal
    # edge y = 400 m east of 300 m
    want = {((300.0, y), (300.0, y + 100.0)) for y in (0.0, 100.0, 200.0, 300.0)}
    want |= {((x, 400.0), (x + 100.0, 400.0)) for x in (300.0, 400.0, 500.0, 600.0)}
    assert segs == want


def _fake_sweep(out, p_go):
    """A sweep's results.csv and spec (grade × segment.0.mu_px, 3 × 2 cells, one driveline,
    one seed a cell) whose cell (grade g, μ m) goes where ``p_go[(g, m)]``."""
    from hemob_mj.apps.sweep import SUMMARY_FIELDS, Store
    out.mkdir()
    grades, mus = [0.0, 0.1, 0.2], [0.1, 0.6]
    doc = {"name": "fake", "drivelines": ["conventional"],
           "scenario": {"segment": [{"track": "both", "x0": 10.0, "x1": 30.0, "mu_px": 0.3}]},
           "axes": [["grade", grades], ["segment.0.mu_px", mus]]}
    st = Store(out / "results.sqlite")
    st.set_meta("spec", json.dumps(doc))
    st.close()
    keys = ["key", "driveline", "seed", "go", "time_to_goal", "speed_made_good", "status", *SUMMARY_FIELDS,
            "grade", "segment.0.mu_px"]
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for g in grades:
            for m in mus:
                go = p_go[(g, m)]
                w.writerow({"key": f"{g}-{m}", "driveline": "conventional", "seed": 0, "go": go,
                            "time_to_goal": 10.0 if go else "", "speed_made_good": 3.0 if go else 0.0,
                            "status": "ok", "energy_in": 1e5, "distance": 30.0, "min_wmi": 0.5,
                            "grade": g, "segment.0.mu_px": m})


def test_the_sweeps_go_line_follows_the_cells_edges_and_its_axes_are_words_and_units(tmp_path, figures):
    """A 3 × 2 map going at grades 0 and 0.1 on μ_px 0.6 and at grade 0 on μ_px 0.1: the
    go line is the staircase of cell edges between (an interpolated contour would cut the
    cells diagonally), and the axes say what grade and the segment's μ_px are."""
    from hemob_mj.apps.sweep import draw
    go = {(0.0, 0.1): True, (0.1, 0.1): False, (0.2, 0.1): False,
          (0.0, 0.6): True, (0.1, 0.6): True, (0.2, 0.6): False}
    _fake_sweep(tmp_path / "s", go)
    draw(tmp_path / "s")
    ax = figures["map_p_go.png"].axes[0]
    lines = [c for c in ax.collections if c.get_gid() == "go-line"]
    assert len(lines) == 1
    segs = {tuple(map(tuple, np.round(np.asarray(s), 6))) for s in lines[0].get_segments()}
    # cell edges: grades at ±0.05 about each grade, μ_px at 0.35 between the two rows
    assert segs == {((0.05, -0.15), (0.05, 0.35)), ((0.15, 0.35), (0.15, 0.85)), ((0.05, 0.35), (0.15, 0.35))}
    for fname in ("map_p_go.png", "map_speed.png", "map_gain.png"):
        if fname not in figures:
            continue
        for a in figures[fname].axes:
            assert "segment.0" not in a.get_xlabel() + a.get_ylabel()
    assert ax.get_xlabel().replace("\n", " ") == "grade, rise over run along x (–)"
    assert ax.get_ylabel().replace("\n", " ") == "peak friction μ_px of segment 0 (both tracks, x 10–30 m) (–)"


def test_go_boundary_bounds_only_measured_neighbours():
    """A cell without a value (NaN) and the map's outer edge bound nothing."""
    from hemob_mj.apps.mapdraw import go_boundary
    Z = np.array([[1.0, np.nan, 0.0], [1.0, 0.5, 0.95]])
    segs = set(go_boundary([0, 1, 2, 3], [0, 1, 2], Z, 0.9))
    assert segs == {((1.0, 1.0), (1.0, 2.0)), ((2.0, 1.0), (2.0, 2.0)), ((2.0, 1.0), (3.0, 1.0))}


def _route_area(tmp_path):
    from hemob_mj.apps.area import load_area_spec
    _relief_area(tmp_path)
    p = tmp_path / "spec.toml"
    p.write_text(p.read_text() + "[route]\nwaypoints = [[100.0, 100.0], [400.0, 150.0], [650.0, 450.0]]\n")
    sp = load_area_spec(p)
    return sp, sp.load_dem()


def _route_rows(sp, go: dict):
    from hemob_mj.apps.area_direct import point_along, route_length
    pts = sp.route.points
    rows = []
    for d, gos in go.items():
        for seed, g in enumerate(gos):
            s = route_length(pts) if g else 0.4 * route_length(pts)
            x, y = point_along(pts, s)
            rows.append({"driveline": d, "seed": seed, "status": "ok", "go": g, "s_reached": s,
                         "route_length": route_length(pts), "stop_x": x, "stop_y": y, "time": 30.0,
                         "no_go_cause": None if g else "traction"})
    return rows


def test_the_route_map_marks_the_runs_that_reached_the_end(tmp_path, figures):
    """Two drivelines, one reaching the end in both runs, the other in one of two: each has a
    visible marker (a point inside the map, near the route's end) for its runs that reached
    it, the stopped run its x."""
    from hemob_mj.apps.area_report import draw_route
    sp, dem = _route_area(tmp_path)
    sp.drivelines = ["conventional", "optimized"]
    rows = _route_rows(sp, {"conventional": [True, True], "optimized": [True, False]})
    draw_route(sp, dem, rows, tmp_path / "route_map.png")
    ax = figures["route_map.png"].axes[0]
    end = sp.route.points[-1, :2] * 1e-3
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    marks = {}
    for ln in ax.get_lines():
        xs, ys = ln.get_xdata(), ln.get_ydata()
        if ln.get_marker() == "*" and len(xs) == 1:
            marks[ln.get_color()] = (xs[0], ys[0], ln.get_markersize())
    assert len(marks) == 2, marks
    for x, y, ms in marks.values():
        assert x0 <= x <= x1 and y0 <= y <= y1 and ms >= 10
        assert np.hypot(x - end[0], y - end[1]) < 0.05 * max(x1 - x0, y1 - y0)
    stopped = [ln for ln in ax.get_lines() if ln.get_marker() == "x" and len(ln.get_xdata()) == 1]
    assert len(stopped) == 1


def test_route_toml_names_the_dem_relative_to_itself(tmp_path, monkeypatch):
    """route.toml's `dem` is the path from its own folder: the folder moved with its DEM (or
    read from another working folder) still runs."""
    import tomllib

    from hemob_mj.apps.area_direct import route_scenario
    from hemob_mj.apps.area_report import write_route
    from hemob_mj.physics.terrain import load_scenario
    sp, dem = _route_area(tmp_path)
    out = tmp_path / "out" / "area-hills"
    out.mkdir(parents=True)
    rows = _route_rows(sp, {"conventional": [True]})
    monkeypatch.setattr("hemob_mj.apps.area_report.draw_route", lambda *a: "route_map.png")
    write_route(sp, dem, rows, route_scenario(sp), out)
    text = (out / "route.toml").read_text()
    assert tomllib.loads(text)["terrain"]["dem"] == "../../dem.npy"
    assert str(tmp_path) not in text
    # moved together, read from elsewhere: the same DEM
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    (tmp_path / "out").rename(moved / "out")
    (tmp_path / "dem.npy").rename(moved / "dem.npy")
    monkeypatch.chdir(tmp_path)
    sc = load_scenario(moved / "out" / "area-hills" / "route.toml")
    assert np.array_equal(sc.terrain.read().z, dem.z)


def test_hemob_plot_draws_a_route_runs_path_and_lateral_error(tmp_path, figures):
    """A run on the s-bend example: the quick-look has the route (the /scene's line) and the
    chassis path in x–y, and e_y against time, each the log's own numbers."""
    from pathlib import Path

    from hemob_mj.apps.cli import main
    from hemob_mj.apps.plot import plot_run
    from hemob_mj.io.log import read_log
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "run"
    assert main(["simulate", "--quiet", "--driveline", "conventional", "--terrain",
                 str(root / "examples" / "route_s_bend.toml"), "--duration", "3", "--out", str(out)]) == 0
    plot_run(out)
    log = read_log(out / "run.mcap", topics=["/vehicle", "/scene"])
    ent = [e for m in log["/scene"] for e in m["entities"] if e["id"] == "route"][0]
    route = np.array([[p["x"], p["y"]] for p in ent["lines"][0]["points"]])
    assert np.ptp(route[:, 1]) > 15.0        # the bend's 20 m offset
    veh = log["/vehicle"]
    fig = figures["quicklook.png"]
    top = fig.axes[0]
    xy = [(ln.get_xdata(), ln.get_ydata()) for ln in top.get_lines()]
    assert any(np.array_equal(x, route[:, 0]) and np.array_equal(y, route[:, 1]) for x, y in xy)
    assert any(np.array_equal(x, [m["x"] for m in veh]) and np.array_equal(y, [m["y"] for m in veh])
               for x, y in xy)
    ey = [a for a in fig.axes if "e_y" in a.get_ylabel()]
    assert len(ey) == 1
    assert any(np.array_equal(ln.get_ydata(), [m["e_y"] for m in veh]) for ln in ey[0].get_lines())
