"""The terrain as a moving window (docs/terrain.md, issue 20 item 3): a block of the whole
grid's nodes around the vehicle, moved as it drives with no recompilation, so that memory
does not grow with the terrain's area."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

import hemob_mj.engine.runner as R
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics.terrain import sample_point
from hemob_mj.plugin import layout
from hemob_mj.inputs.dem import DemError, dem_heights, read_dem
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.terrain import ScenarioError, Terrain, scenario_from_dict
from conftest import stderr_tail

V = load_vehicle()


def _sc(window=None, **kw):
    d = {"name": "w", "base": "soil", "resolution": 0.2, "grade": 0.03, "side_slope": -0.02, "seed": 3,
         "route": {"waypoints": [[0, 0], [50, 0], [70, 25]]},
         "segment": [{"x0": 20.0, "x1": 30.0, "mu_px": 0.3, "k": 5.0}],
         "patch": [{"shape": "circle", "x": 62.0, "y": 12.0, "r": 3.0, "dz": -0.1, "mu_px": 0.4}], **kw}
    if window is not None:
        d["window"] = window
    return scenario_from_dict(d)


def _block(T, W):
    """The whole grid's (ny, nx) block under the window W."""
    i0, j0 = int(np.searchsorted(T.x, W.x[0])), int(np.searchsorted(T.y, W.y[0]))
    return (slice(j0, j0 + len(W.y)), slice(i0, i0 + len(W.x))), (i0, j0)


def _plugin_grid(sim):
    """The terrain grid the engine plugin reads, as its model holds it
    (hemob_mj.plugin.scene.place_window_maps): the maps, shaped as Terrain._maps, and the
    grid's first node, spacing and node counts (map_x0, map_dx, map_nx, map_y0, map_dy, map_ny)."""
    m = sim.model
    num = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    i, a = num("hemob_maps"), m.numeric_adr[num("hemob_params")]
    maps = m.numeric_data[m.numeric_adr[i]:m.numeric_adr[i] + m.numeric_size[i]]
    lay = layout("params")
    grid = tuple(float(m.numeric_data[a + lay[k][0]]) for k in ("map_x0", "map_dx", "map_nx", "map_y0", "map_dy", "map_ny"))
    return maps.reshape(sim.terrain._maps.shape), grid


def test_a_window_is_a_block_of_the_whole_grid_bit_for_bit():
    whole = Terrain(_sc(), track=V.geometry.track)
    Tw = Terrain(_sc(window=[20.0, 20.0]), track=V.geometry.track)
    assert whole.window is None and Tw.window == (101, 101)
    for cx, cy in ((0.0, 0.0), (33.3, -4.0), (62.0, 12.0), (90.0, 40.0)):
        W = Tw.window_maps(cx, cy)
        sl, (i0, j0) = _block(whole, W)
        assert np.array_equal(W.x, whole.x[sl[1]]) and np.array_equal(W.y, whole.y[sl[0]])
        for a, b in ((W.height, whole.height), (W.mu, whole.mu), (W.k, whole.k), (W.fr, whole.fr)):
            assert np.array_equal(a, b[sl])
    # the window's own queries read its maps: inside it, the whole grid's values (a point's
    # fraction across its cell is measured from another first node: rounding, 1e-15 m)
    Tw.recentre(62.0, 12.0)
    px, py = np.random.default_rng(0).uniform(55, 69, 200), np.random.default_rng(1).uniform(5, 19, 200)
    a, b = Tw.sample_stacked(px, py), whole.sample_stacked(px, py)
    assert np.abs(a - b).max() < 1e-12 * (1.0 + np.abs(b).max())


def test_a_windowed_run_is_the_whole_grids_run_bit_for_bit():
    """The terrain reads and stops follow the window as it moves (four times here): the
    default engine's (the plugin's maps and grid origin in its model); with no rim or chassis
    contact the run is the whole grid's, but for the rounding of a point's fraction across its
    cell (measured from the window's first node): within 1e-9 of each signal's range. No
    contact: MuJoCo tests every step, and finds none at any log row."""
    out, contacts = [], []
    for window in (None, [20.0, 20.0]):
        sc = _sc(window=window, base="asphalt",   # a mud patch, no ditch: nothing for a rim to touch
                 patch=[{"shape": "circle", "x": 62.0, "y": 12.0, "r": 3.0, "mu_px": 0.4}])
        T = Terrain(sc, track=V.geometry.track)
        sim = R.make_simulation("auto", V, T, "conventional", Protocol("speed", 6.0))
        assert sim.engine == "plugin"
        x0 = sim.terrain.x[0]
        res = R.run(V, T, "conventional", Protocol("speed", 6.0), 14.0, sim=sim,
                    on_step=lambda s: contacts.append(s.data.ncon))
        out.append((res, sim))
        if window is not None:
            assert sim.terrain is not T and T.x[0] == x0           # the simulation's own window moved
            assert sim.terrain.x[0] != x0
            maps, (tx0, _, _, ty0, _, _) = _plugin_grid(sim)
            assert np.array_equal(maps, sim.terrain._maps)
            assert tx0 == sim.terrain.x[0] and ty0 == sim.terrain.y[0]
    (a, sa), (b, sb) = out
    assert a.summary["s_route"] > 60.0 and sb.terrain.x[0] > 30.0 and sb.terrain.y[0] > -10.0
    # no contact: the heightfields' scaling does not matter (on_step: after each log row's
    # step and once at the end of each run)
    assert len(contacts) == len(a.history["t"]) + len(b.history["t"]) + 2 and max(contacts) == 0
    assert len(a.history["t"]) == len(b.history["t"])
    for key in ("x", "y", "v_x", "s_route", "e_y", "w_r_z"):
        ha, hb = np.asarray(a.history[key]), np.asarray(b.history[key])
        assert np.abs(ha - hb).max() <= 1e-9 * (np.ptp(ha) + 1e-3), key
    assert a.summary["distance"] == pytest.approx(b.summary["distance"], rel=1e-9)


SAND = {"shape": "rectangle", "x0": 30.0, "x1": 38.0, "y0": -3.0, "y1": 3.0, "soil": "lete-sand"}


def test_a_window_carries_the_soil_patches_and_its_run_is_the_whole_grids():
    """A soil patch on a windowed terrain: the window's 5th map is the whole grid's block of
    Terrain.soil_patch wherever the window is, and a run through the sand (the window moved
    before and after it) is the whole grid's within 1e-9 of each signal's range (the
    rounding of a point's fraction across its cell, as above), its sinkage included."""
    patch = [{"shape": "circle", "x": 62.0, "y": 12.0, "r": 3.0, "mu_px": 0.4}, SAND]
    whole = Terrain(_sc(base="asphalt", patch=patch), track=V.geometry.track)
    Tw = Terrain(_sc(window=[20.0, 20.0], base="asphalt", patch=patch), track=V.geometry.track)
    assert Tw._maps.shape[0] == 5 and whole._maps.shape[0] == 5
    for cx, cy in ((0.0, 0.0), (34.0, 0.0), (45.0, 2.0)):
        W = Tw.window_maps(cx, cy)
        sl, _ = _block(whole, W)
        assert np.array_equal(W.soil_patch, whole.soil_patch[sl])
    Tw.recentre(34.0, 0.0)
    sl, _ = _block(whole, Tw)
    assert np.array_equal(Tw.soil_patch, whole.soil_patch[sl]) and (Tw.soil_patch == 0.0).sum() > 1000
    own = Tw.own_window()
    assert np.shares_memory(Tw.soil_patch, Tw._maps) and np.shares_memory(own.soil_patch, own._maps)
    assert not np.shares_memory(own._maps, Tw._maps)
    out = []
    for T in (whole, Terrain(_sc(window=[20.0, 20.0], base="asphalt", patch=patch), track=V.geometry.track)):
        sim = R.make_simulation("auto", V, T, "conventional", Protocol("speed", 6.0))
        x0 = sim.terrain.x[0]
        out.append(R.run(V, T, "conventional", Protocol("speed", 6.0), 9.0, sim=sim))
        assert T.window is None or sim.terrain.x[0] > x0 + 20.0        # moved past the sand
    a, b = out
    h = a.history
    in_sand = h["w_sinkage"][:, 0] > 0.0
    assert in_sand.sum() > 50 and np.all(h["x"][in_sand] > SAND["x0"] - 4.0)    # it drove through the sand
    assert np.all(h["w_sinkage"][h["x"] < SAND["x0"] - 4.0] == 0.0)
    assert len(a.history["t"]) == len(b.history["t"])
    for key in ("x", "y", "v_x", "s_route", "w_r_z", "w_sinkage", "w_f_rc"):
        ha, hb = np.asarray(a.history[key]), np.asarray(b.history[key])
        assert np.abs(ha - hb).max() <= 1e-9 * (np.ptp(ha) + 1e-3), key


def _dem(tmp_path, km):
    n = int(km * 1000 / 30)
    yy, xx = np.mgrid[0:n, 0:n] * 30.0
    z = 20.0 * np.sin(xx / 700.0) * np.cos(yy / 900.0) + 0.002 * xx
    p = tmp_path / f"dem_{km:g}km.npy"
    np.save(p, z)
    return p


def _dem_scenario(path, km, **kw):
    return scenario_from_dict({"name": "dem-route", "base": "meadow", "roughness": False, "variation": False,
                               "terrain": {"dem": str(path), "cell": 30.0, "origin": [150.0, 150.0]},
                               "route": {"waypoints": [[0, 0], [km * 1000 - 400, km * 1000 - 400]]}, **kw})


def test_the_tires_see_the_dems_heights_after_the_window_moved(tmp_path):
    """A 2 km route (its whole grid 2.2e8 cells: a window): after the window moved, the
    maps the tires read (the plugin's, in its model, on the default engine) are the DEM's
    splines at the window's nodes (within the splines' window error), the heights the tires
    read there (the bilinear sample of those maps about that grid's first node,
    hemob_mj.physics.terrain.sample_point) are the DEM's within the bilinear interpolation's
    error, and the MuJoCo heightfield holds the same heights where the window is."""
    path = _dem(tmp_path, 2.0)
    sc = _dem_scenario(path, 2.0)
    assert sc.windowed and sc.window is None
    T = Terrain(sc, track=V.geometry.track)
    sim = R.make_simulation("auto", V, T, "conventional", Protocol("speed", 12.0))
    assert sim.engine == "plugin"
    R.run(V, T, "conventional", Protocol("speed", 12.0), 8.0, sim=sim)
    W = sim.terrain
    maps, (x0, dx, nx, y0, dy, ny) = _plugin_grid(sim)
    grid = (x0, dx, int(nx), y0, dy, int(ny))
    assert W.x[0] > 20.0 and W.y[0] > 20.0                # it moved along the diagonal (from -14 m)
    assert grid[0] == W.x[0] and grid[3] == W.y[0] and grid[2] == W.nx and grid[5] == W.ny
    dem = read_dem(path, cell=30.0)
    exact = dem_heights(dem, W.x, W.y, (150.0, 150.0))
    # the DEM's curvature is at most 20/700² 1/m and its relief 40 m: the splines of two
    # windows agree to far below a micrometre
    assert np.abs(maps[0].reshape(W.ny, W.nx) - exact).max() < 1e-6
    wp = sim.out["wheel_pos"]
    smp = np.empty(6)
    for x, y in wp[:, :2]:
        sample_point(maps, x, y, *grid, smp)
        # bilinear error ≤ (dx² + dy²)/8 · max|h''| = 0.08/8 · 4.1e-5 m
        assert smp[0] == pytest.approx(float(dem.at(x + 150.0, y + 150.0)), abs=1e-6)
    m = sim.model
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, "terrain")
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "terrain")
    elev = m.hfield_data[m.hfield_adr[i]:m.hfield_adr[i] + W.nx * W.ny].reshape(W.ny, W.nx)
    assert np.allclose(m.geom_pos[g, 2] + elev * m.hfield_size[i, 2], W.height, atol=1e-6 * 40.0)
    assert m.geom_pos[g, :2] == pytest.approx([(W.x[0] + W.x[-1]) / 2, (W.y[0] + W.y[-1]) / 2], abs=1e-9)
    assert sim.data.geom_xpos[g] == pytest.approx(m.geom_pos[g], abs=1e-9)     # MuJoCo placed it there


def test_a_route_off_the_dem_is_named(tmp_path):
    path = _dem(tmp_path, 2.0)
    with pytest.raises(ScenarioError, match=r"^s\.toml: route\.waypoints \(the route or 12 m about it.*lies off "
                                            r"the DEM dem_2km\.npy"):
        scenario_from_dict({"name": "off", "terrain": {"dem": str(path), "cell": 30.0, "origin": [150.0, 150.0]},
                            "route": {"waypoints": [[0, 0], [2500, 100]]}}, "s.toml: ")


def _utm_tif(tmp_path, nodata_at=None):
    """A 3 km × 3 km GeoTIFF in UTM 33N (30 m cells, its south-west corner at E 500000,
    N 5000000), a tilted plane; ``nodata_at``: (row, col) of a nodata cell."""
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin
    n = 100
    z = (np.add.outer(np.arange(n)[::-1], np.arange(n)) * 0.3).astype("float32")
    if nodata_at is not None:
        z[nodata_at] = -9999.0
    p = tmp_path / "utm.tif"
    with rasterio.open(p, "w", driver="GTiff", height=n, width=n, count=1, dtype="float32", crs="EPSG:32633",
                       transform=from_origin(500000.0, 5000000.0 + 30.0 * n, 30.0, 30.0), nodata=-9999.0) as dst:
        dst.write(z, 1)
    return p


def _geojson(tmp_path, coords, name="route.geojson"):
    p = tmp_path / name
    p.write_text(json.dumps({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords}}))
    return p


@pytest.mark.slow
def test_a_geojson_route_is_in_the_dems_crs(tmp_path):
    """GeoJSON coordinates in the DEM's CRS are taken to the terrain's frame (its origin at
    the raster's south-west corner, less ``[terrain] origin``): the same route as the CSV
    of those frame points; one off the DEM, or over nodata, is named."""
    tif = _utm_tif(tmp_path)
    utm = [[500000.0 + 600.0, 5000000.0 + 400.0], [500000.0 + 900.0, 5000000.0 + 400.0],
           [500000.0 + 1100.0, 5000000.0 + 650.0, 123.0]]
    gj = _geojson(tmp_path, utm)
    (tmp_path / "route.csv").write_text("x,y\n100,50\n400,50\n600,300\n")
    base = {"name": "crs", "roughness": False, "variation": False,
            "terrain": {"dem": str(tif), "origin": [500.0, 350.0]}}
    sc = scenario_from_dict({**base, "route": {"file": str(gj)}})
    ref = scenario_from_dict({**base, "route": {"file": str(tmp_path / "route.csv")}})
    assert np.allclose(sc.route.points, ref.route.points, rtol=0, atol=1e-9)
    assert np.allclose(sc.route.points[0], [100.0, 50.0], atol=1e-9)
    # the terrain under it is the DEM's there: the plane rises 0.3 m a cell east and north
    T = Terrain(sc)
    assert T.height_at(100.0, 50.0)[0] == pytest.approx(0.3 * (600.0 + 400.0) / 30.0 - 0.3, abs=1e-6)
    off = _geojson(tmp_path, [[500000.0 + 600.0, 5000000.0 + 400.0], [500000.0 + 3500.0, 5000000.0 + 400.0]],
                   "off.geojson")
    with pytest.raises(ScenarioError, match=r"route\.file: .*off\.geojson .*lies off the DEM utm\.tif"):
        scenario_from_dict({**base, "route": {"file": str(off)}})
    holed = _utm_tif(tmp_path, nodata_at=(100 - 1 - 17, 33))       # the cell at E +1005, N +525 m
    with pytest.raises(ScenarioError, match=r"route\.file: .*holds nodata"):
        scenario_from_dict({**base, "terrain": {"dem": str(holed), "origin": [500.0, 350.0]},
                            "route": {"file": str(gj)}})


MEASURE = textwrap.dedent("""
    import json, sys, tracemalloc
    from hemob_mj.engine.runner import make_simulation, run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    km = float(sys.argv[2])

    def peak_mb():
        # this process's own resident peak since it started (VmHWM: ru_maxrss keeps, across
        # the fork and exec that started it, the peak of the process that forked it)
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:")) / 1024

    V = load_vehicle()
    # a warm-up (the engine's library and scene code loaded outside what is measured)
    warm = Terrain(scenario_from_dict({"name": "warm", "length": 30.0}), track=V.geometry.track)
    run(V, warm, "conventional", Protocol("speed", 5.0), 0.05)
    rss_warm = peak_mb()
    tracemalloc.start()
    sc = scenario_from_dict({"name": "m", "base": "meadow", "terrain": {"dem": sys.argv[1], "cell": 30.0,
                             "origin": [150.0, 150.0]}, "route": {"waypoints": [[0, 0], [km * 1000 - 400, km * 1000 - 400]]}})
    T = Terrain(sc, track=V.geometry.track)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 15.0))     # the default engine's
    res = run(V, T, "conventional", Protocol("speed", 15.0), 6.0, sim=sim)
    print(json.dumps({"engine": sim.engine, "rss_mb": peak_mb(), "rss_warm_mb": rss_warm,
                      "traced_mb": tracemalloc.get_traced_memory()[1] / 2**20,
                      "s_route": res.summary["s_route"], "moved": float(sim.terrain.x[0])}))
""")



@pytest.mark.slow
def test_memory_does_not_grow_with_the_dems_size(tmp_path):
    """A route across a 10 km × 10 km DEM (30 m cells; its whole grid at 0.1 m would be
    ~1e10 cells) runs in the memory of one across a 2 km × 2 km DEM: each run's process's
    peak resident memory under 1 GB, and the peak of what the scenario, terrain,
    simulation and run allocate (tracemalloc, after a warm-up) about the same."""
    got = {}
    for km in (2.0, 10.0):
        p = _dem(tmp_path, km)
        r = subprocess.run([sys.executable, "-c", MEASURE, str(p), str(km)], capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, stderr_tail(r.stderr)
        got[km] = json.loads(r.stdout.strip().splitlines()[-1])
        assert got[km]["s_route"] > 40.0 and got[km]["moved"] > 0.0       # it drove, and the window moved
        assert got[km]["engine"] == "plugin"
    # under 1 GB resident: the process's whole peak (nothing compiles at its warm-up)
    for km in (2.0, 10.0):
        assert got[km]["rss_mb"] < 1024.0, got
    small, big = got[2.0]["traced_mb"], got[10.0]["traced_mb"]
    # what grows is 1-D, with the route's length (8 km more): the tracks' profiles along x
    # (~20 arrays of 8e4 more nodes: 13 MB), the route's table (3 MB), the DEM (2 MB); a grid
    # over the route would grow by ~6e9 cells
    assert big - small < 25.0, got


def test_a_route_too_large_to_hold_whole_gets_a_window_whatever_its_field():
    """A route whose grid would exceed 4e7 cells was refused; it is held as a window now, a
    2D random field too (drawn node by node there: tests/test_terrain_window2d.py)."""
    big = {"name": "big", "route": {"waypoints": [[0.0, 0.0], [3000.0, 3000.0]]}}
    sc = scenario_from_dict(big)
    assert sc.windowed and Terrain(sc).window == (401, 401)
    T = Terrain(scenario_from_dict({**big, "field": "2d"}))
    assert T.window == (401, 401) and T.tracks is None
    # soil's 0.03 m RMS over a 40 m × 40 m window (700 independent areas of ∫C²dA = (9/16)·πℓ²:
    # the RMS's standard error 3.5 %; four of them)
    assert float(np.std(T.height)) == pytest.approx(0.03, rel=0.14)
    W = Terrain(scenario_from_dict({"name": "w", "field": "2d", "window": [40.0, 40.0]}))
    assert W.window == (401, 121)


def test_land_cover_classes_set_each_nodes_mu_k_f_r(tmp_path):
    """[terrain.classes]: a class raster on its own grid (60 m cells) and CRS (the DEM's
    UTM, or WGS 84) sets μ_px, k, f_r at each node to its class's (a preset's means, or the
    values); a class value without a mapping is named."""
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin
    from hemob_mj.physics.terrain import PRESETS
    tif = _utm_tif(tmp_path)
    cls = np.ones((50, 50), np.int16)             # 3 km × 3 km at 60 m; class 7 east of E +1200 m
    cls[:, 20:] = 7
    path = tmp_path / "cover.tif"
    with rasterio.open(path, "w", driver="GTiff", height=50, width=50, count=1, dtype="int16", crs="EPSG:32633",
                       transform=from_origin(500000.0, 5003000.0, 60.0, 60.0)) as dst:
        dst.write(cls, 1)
    mapping = {"1": "asphalt", "7": {"mu_px": 0.2, "k": 4.0, "f_r": 0.25}}
    base = {"name": "cover", "length": 40.0, "resolution": 0.5,
            "terrain": {"dem": str(tif), "origin": [1180.0, 1500.0], "classes": {"raster": str(path), "map": mapping}}}
    T = Terrain(scenario_from_dict(base))
    west = T.x + 1180.0 < 1200.0 - 1e-9
    a = PRESETS["asphalt"]
    assert np.all(T.mu[:, west] == a.mu_mean) and np.all(T.k[:, west] == a.k) and np.all(T.fr[:, west] == a.f_r)
    assert np.all(T.mu[:, ~west] == 0.2) and np.all(T.k[:, ~west] == 4.0) and np.all(T.fr[:, ~west] == 0.25)
    # a windowed terrain reads the same classes
    W = Terrain(scenario_from_dict({**base, "window": [20.0, 20.0]})).window_maps(20.0, 0.0)
    sl, _ = _block(T, W)
    assert np.array_equal(W.mu, T.mu[sl]) and np.array_equal(W.fr, T.fr[sl])
    with pytest.raises(ScenarioError, match=r"terrain\.classes\.map: class value 7 of cover\.tif has no mapping"):
        Terrain(scenario_from_dict({**base, "terrain": {**base["terrain"],
                                                         "classes": {"raster": str(path), "map": {"1": "soil"}}}}))
    with pytest.raises(ScenarioError, match=r"terrain\.classes\.map\.1: unknown terrain 'mud'"):
        scenario_from_dict({**base, "terrain": {**base["terrain"], "classes": {"raster": str(path), "map": {"1": "mud"}}}})


def test_the_terrain_is_the_world_bodys_one_collision_volume():
    """place_window moves the terrain geom and its own bounds (geom_pos, geom_aabb,
    geom_rbound), not the world body's bounding-volume tree (bvh_aabb, which mj_setConst
    would recompute). MuJoCo's midphase (mj_collideTree) reads a body's tree nodes only above
    its leaves: a pair of leaves is tested on the geoms' own bounds. Every body here holds one
    volume (a leaf) but the chassis, whose collision tiles are fixed in its own frame, so a
    moved window is collided with at its new place; this fails if a collidable geom is added
    beside the terrain."""
    from hemob_mj.physics.terrain import preset_scenario
    sim = R.make_simulation("auto", V, Terrain(preset_scenario("soil", seed=0)), "conventional",
                            Protocol("speed", 8.0))
    m = sim.model              # the default engine's (the plugin's scene)
    terrain = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "terrain")
    world = m.geom_bodyid[terrain]
    assert world == 0 and m.body_bvhnum[world] == 1
    # the chassis' collision box is BELLY_TILES boxes (mjcf.model.belly): its body's tree is
    # built in its own frame from geoms fixed in it, so it stays right as the chassis moves;
    # every other body holds one volume
    from hemob_mj.mjcf.model import BELLY_TILES
    chassis = m.geom_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "chassis_box")]
    assert m.body_bvhnum[chassis] == 2 * BELLY_TILES - 1
    assert all(m.body_bvhnum[b] <= 1 for b in range(m.nbody) if b != chassis)
