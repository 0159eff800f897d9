"""Soil classes (``[terrain.classes]`` classes that set a soil) on a terrain held as a moving
window (docs/terrain.md): the window's soil map is the whole grid's at the same nodes,
with the same soils in the same order (the patches', then the classes'), so that a
windowed run's wheels meet the same soil at the same place as the whole grid's run."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import flat

from hemob_mj.apps.cli import main
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.io.log import read_log
from hemob_mj.physics.soil_catalog import SOILS
from hemob_mj.physics.terrain import Terrain, load_scenario, patch_soils_of, scenario_from_dict

V = load_vehicle()
B = V.wheel.tire_width
CELL, ORIGIN = 5.0, [5.0, 25.0]       # the DEM's cell, the course's origin on it
EDGE, EAST = 20.0, 45.0               # m along the course: class 2 (lete-sand) from EDGE, 3 and 4 from EAST
CLAY = {"soil": "heavy-clay", "phi": 30.0}
MAP = {"1": "meadow", "2": "lete-sand", "3": CLAY, "4": {"mu_px": 0.4, "k": 6.0, "f_r": 0.1}}
SAND = {"shape": "circle", "x": EAST, "y": 3.0, "r": 4.0, "soil": "dry-sand"}


@pytest.fixture(scope="module")
def rasters(tmp_path_factory):
    """A rough DEM (16 × 10 cells of 5 m) and a class raster on its grid (row 0 north): class 1
    west of the course's x = 20 m, class 2 from there to x = 45 m, east of it class 3 north of
    the course's y = 5 m and class 4 (Eq. 15 values) south of it."""
    d = tmp_path_factory.mktemp("winsoil")
    np.save(d / "dem.npy", np.random.default_rng(7).normal(0.0, 0.2, (10, 16)))
    cls = np.ones((10, 16), np.int64)
    cls[:, round((EDGE + ORIGIN[0]) / CELL):] = 2
    east = round((EAST + ORIGIN[0]) / CELL)
    north = 10 - round((5.0 + ORIGIN[1]) / CELL)       # rows above the course's y = 5 m
    cls[:north, east:], cls[north:, east:] = 3, 4
    np.save(d / "cls.npy", cls)
    return d


def _course(rasters, **kw):
    return flat("meadow", length=70.0, width=30.0,
                terrain={"dem": str(rasters / "dem.npy"), "cell": CELL, "origin": ORIGIN,
                         "classes": {"raster": str(rasters / "cls.npy"), "map": MAP}}, **kw)


def test_a_windows_soil_map_is_the_whole_grids_wherever_the_window_is(rasters):
    """With a soil patch over two soil classes: the patch's soil first (0), then the classes'
    by class value (1 lete-sand, 2 the clay), the patch over the classes where it covers;
    every window's soil map is the whole grid's block, bit for bit, as is the window
    recentred and a simulation's own window."""
    sc, scw = (scenario_from_dict(_course(rasters, patch=[SAND], **kw))
               for kw in ({}, {"window": [20.0, 20.0]}))
    assert not sc.windowed and scw.windowed
    got = patch_soils_of(scw, B)
    assert got[:2] == [SOILS["dry-sand"], SOILS["lete-sand"]] and got == patch_soils_of(sc, B)
    assert got[2] == dataclasses.replace(SOILS["heavy-clay"], phi=30.0, source=got[2].source)
    whole, Tw = Terrain(sc, track=V.geometry.track), Terrain(scw, track=V.geometry.track)
    assert Tw.window == (201, 201) and Tw._maps.shape[0] == 5 and whole._maps.shape[0] == 5
    X, Y = np.meshgrid(whole.x, whole.y)
    sand = (X - SAND["x"]) ** 2 + (Y - SAND["y"]) ** 2 <= SAND["r"] ** 2
    expect = np.select([sand, (X >= EAST) & (Y >= 5.0), (X >= EDGE) & (X < EAST)], [0.0, 2.0, 1.0], -1.0)
    assert np.array_equal(whole.soil_patch, expect)
    seen = set()
    for cx, cy in ((0.0, 0.0), (19.0, -9.0), (30.0, 4.0), (44.0, 8.0), (52.0, -6.0), (70.0, 15.0)):
        W = Tw.window_maps(cx, cy)
        i0, j0 = int(np.searchsorted(whole.x, W.x[0])), int(np.searchsorted(whole.y, W.y[0]))
        block = (slice(j0, j0 + len(W.y)), slice(i0, i0 + len(W.x)))
        assert np.array_equal(W.x, whole.x[block[1]]) and np.array_equal(W.y, whole.y[block[0]])
        assert np.array_equal(W.soil_patch, whole.soil_patch[block]), (cx, cy)
        assert np.array_equal(W.mu, whole.mu[block]) and np.array_equal(W.fr, whole.fr[block])
        seen |= set(np.unique(W.soil_patch).tolist())
    assert seen == {-1.0, 0.0, 1.0, 2.0}
    own = Tw.own_window()
    own.recentre(44.0, 8.0)
    i0, j0 = int(np.searchsorted(whole.x, own.x[0])), int(np.searchsorted(whole.y, own.y[0]))
    assert np.array_equal(own.soil_patch, whole.soil_patch[j0:j0 + 201, i0:i0 + 201])
    assert np.shares_memory(own.soil_patch, own._maps) and not np.shares_memory(own._maps, Tw._maps)


def _simulate(tmp_path, rasters, name, window=None, run=True):
    """``hemob simulate`` (6 s at V* = 4 m/s from 4 m/s) on :func:`_course` written as a
    scenario file: (exit status, output folder); ``run`` False: the file only."""
    f = tmp_path / f"{name}.toml"
    f.write_text(f"""name = "flat-meadow"
base = "meadow"
roughness = false
variation = false
length = 70.0
width = 30.0
start_speed = 4.0
{"" if window is None else f"window = {window}"}
[terrain]
dem = "{rasters / "dem.npy"}"
cell = {CELL}
origin = {ORIGIN}
[terrain.classes]
raster = "{rasters / "cls.npy"}"
[terrain.classes.map]
1 = "meadow"
2 = "lete-sand"
3 = {{ soil = "heavy-clay", phi = 30.0 }}
4 = {{ mu_px = 0.4, k = 6.0, f_r = 0.1 }}
""")
    kw = {} if window is None else {"window": window}
    assert load_scenario(f) == scenario_from_dict(_course(rasters, start_speed=4.0, **kw))
    if not run:
        return None, None
    out = tmp_path / name
    rc = main(["simulate", "--quiet", "--out", str(out), "--driveline", "conventional",
               "--terrain", str(f), "--duration", "6", "--speed", "4"])
    return rc, out


def test_a_windowed_run_meets_the_soil_class_where_the_whole_grids_run_does(tmp_path, rasters):
    """The CLI runs a windowed scenario with a soil class (it exited 2 before) through its
    window moving onto the lete-sand class: the front wheels sink there (Bekker–Wong), no
    wheel sinks on the meadow class (Eq. 15), and the log's wheels are the run's over the
    whole grid within 1e-9 of each signal's range (docs/terrain.md: a point's fraction
    across its cell is measured from the window's first node)."""
    import json
    logs, moves = [], []
    for name, window in (("whole", None), ("window", [20.0, 20.0])):
        rc, out = _simulate(tmp_path, rasters, name, window)
        assert rc == 0 and (out / "summary.json").exists()
        logs.append(read_log(out / "run.mcap"))
        moves.append(json.loads((out / "summary.json").read_text()).get("window_moves"))
    # the summary says when the window moved (a grid held whole has no window_moves)
    assert moves[0] is None and len(moves[1]) >= 1 and moves[1] == sorted(moves[1])
    assert 0.0 < moves[1][0] < 6.0
    whole, win = logs
    veh = {k: np.array([m[k] for m in win["/vehicle"]]) for k in ("x", "pitch")}
    z = np.array([m["sinkage"] for m in win["/wheels"]])
    half = np.array([1, 1, -1, -1]) * V.geometry.wheelbase / 2
    x_w = veh["x"][:, None] + half * np.cos(veh["pitch"])[:, None]
    assert veh["x"][-1] > 25.0           # past the first window's roaming box (x < 15 m): the window moved
    l = 0.3          # m: beyond a contact length (and half a terrain cell) of the class's edge
    on, off = x_w > EDGE + l, x_w < EDGE - l
    for i in range(4):
        assert off[:, i].sum() > 100 and np.all(z[off[:, i], i] == 0.0)
    for i in range(2):
        assert on[:, i].sum() > 100 and np.all(z[on[:, i], i] > 0.003)
    for topic, keys in (("/wheels", ("sinkage", "f_rc", "f_x", "r_z", "mu_px")),
                        ("/vehicle", ("x", "y", "v_x"))):
        assert len(whole[topic]) == len(win[topic])
        for k in keys:
            a, b = (np.array([m[k] for m in log[topic]]) for log in (whole, win))
            assert np.abs(a - b).max() <= 1e-9 * (np.ptp(a) + 1e-3), (topic, k)


def test_an_unmapped_class_ahead_of_the_window_is_refused_before_the_run(tmp_path, rasters, capsys):
    """A class value without a mapping east of the first window (x ≥ 45 m) is bad input at
    the start, by --check and by the run (exit 2 naming the file and terrain.classes.map,
    no log written), windowed as held whole; it passed --check before, and a windowed run
    met it only when its window got there. A class value off the course (north of it) needs
    no mapping."""
    cls = np.load(rasters / "cls.npy")
    late = cls.copy()
    late[:, round((EAST + ORIGIN[0]) / CELL):] = 9
    np.save(rasters / "late.npy", late)
    off = cls.copy()
    off[0, :] = 9                                  # the DEM's north row: y ≥ 20 m, off the 30 m wide course
    np.save(rasters / "off.npy", off)
    for raster, bad in (("late.npy", True), ("off.npy", False)):
        for window in (None, [20.0, 20.0]):
            f = tmp_path / "s.toml"
            _simulate(tmp_path, rasters, "s", window, run=False)
            f.write_text(f.read_text().replace(str(rasters / "cls.npy"), str(rasters / raster)))
            for check in (["--check"], []) if bad else (["--check"],):     # (the runs of the good one: above)
                out = tmp_path / f"out-{raster}-{window is None}-{bool(check)}"
                rc = main(["simulate", "--quiet", *check, "--out", str(out), "--driveline", "conventional",
                           "--terrain", str(f), "--duration", "6", "--speed", "4"])
                err = capsys.readouterr().err.strip()
                if bad:
                    assert rc == 2 and err == f"s.toml: terrain.classes.map: class value 9 of {raster} has no mapping"
                    assert not (out / "run.mcap").exists()
                else:
                    assert rc == 0 and err == "", err
