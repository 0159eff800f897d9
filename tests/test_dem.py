"""Real elevation data under a course: ``[terrain] dem`` (hemob_mj.inputs.dem)."""
import math
from pathlib import Path

import numpy as np
import pytest

from hemob_mj.physics.terrain import ScenarioError, Terrain, scenario_from_dict

CELL = 5.0
NY, NX = 80, 120
XC = (np.arange(NX) + 0.5) * CELL
YC = (np.arange(NY) + 0.5) * CELL
A, LX, LY = 0.5, 20.0, 15.0          # m, m, m: the test surface's amplitude and length scales


def surface(x, y):
    return 0.02 * x + A * np.sin(x / LX) * np.cos(y / LY)


def _dem(tmp_path, z=None, name="dem.npy"):
    z = surface(XC[None, :], YC[:, None])[::-1] if z is None else z      # row 0: the north edge
    p = tmp_path / name
    np.save(p, z)
    return p


def _scenario(terrain, **kw):
    base = {"name": "d", "base": "asphalt", "roughness": False, "variation": False, "length": 200.0,
            "width": 20.0, "terrain": terrain}
    return scenario_from_dict({**base, **kw}, "s.toml: ")


def test_a_dem_is_the_surface_it_samples_to_the_bicubic_splines_error(tmp_path):
    """Heights of a smooth surface sampled every 5 m, read back at the 0.1 m grid: a cubic
    spline's error is at most (5/384)·h⁴·max|f⁗| per direction, 8·10⁻⁵ m here (twice that
    for the bound, the splines' ends aside), against 0.5 m of relief."""
    T = Terrain(_scenario({"dem": str(_dem(tmp_path)), "cell": CELL, "origin": [50.0, 150.0]}))
    X, Y = np.meshgrid(T.x + 50.0, T.y + 150.0)
    bound = 5 / 384 * CELL ** 4 * (A / LX ** 4 + A / LY ** 4)
    assert np.abs(T.height - surface(X, Y)).max() < 2 * bound
    # the tires' queries read the same surface: its slope too
    _, dhdx, dhdy, *_ = T.sample(np.array([100.0]), np.array([0.0]))
    x, y = 150.0, 150.0
    assert dhdx[0] == pytest.approx(0.02 + A / LX * math.cos(x / LX) * math.cos(y / LY), abs=2e-3)
    assert dhdy[0] == pytest.approx(-A / LY * math.sin(x / LX) * math.sin(y / LY), abs=2e-3)


def test_the_presets_roughness_is_added_to_the_dem(tmp_path):
    dem = {"dem": str(_dem(tmp_path)), "cell": CELL, "origin": [50.0, 150.0]}
    smooth, rough = Terrain(_scenario(dem)), Terrain(_scenario(dem, roughness=True, base="soil"))
    from hemob_mj.physics.terrain import PRESETS
    assert np.std(rough.height - smooth.height) == pytest.approx(PRESETS["soil"].height_rms, rel=0.3)


def test_npz_dem_key_and_z_scale(tmp_path):
    z = surface(XC[None, :], YC[:, None])[::-1]
    np.savez(tmp_path / "two.npz", elevation=z, other=z * 0)
    T1 = Terrain(_scenario({"dem": str(_dem(tmp_path)), "cell": CELL, "origin": [50.0, 150.0]}))
    T2 = Terrain(_scenario({"dem": str(tmp_path / "two.npz"), "dem_key": "elevation", "cell": CELL,
                            "origin": [50.0, 150.0], "z_scale": 2.0}))
    assert np.allclose(T2.height, 2 * T1.height, rtol=0, atol=1e-12)


@pytest.mark.parametrize("terrain, field", [
    ({"dem": "missing.npy", "cell": 5.0}, "terrain.dem"),
    ({"dem": "DEM"}, "terrain.cell"),
    ({"dem": "DEM", "cell": 5.0, "origin": [0.0, 0.0]}, "terrain.origin"),   # y < 0 lies south of the DEM
    ({"dem": "DEM", "cell": 5.0, "origin": [50.0, 150.0], "origin_lonlat": [10.0, 45.0]}, "terrain.origin_lonlat"),
    ({"dem": "DEM", "cell": 5.0, "origin_lonlat": [10.0, 45.0]}, "terrain.origin_lonlat"),   # no CRS
    ({"dem": "DEM", "cell": 5.0, "rows": "east-first"}, "terrain.rows"),
    ({"dem": "DEM", "cell": 5.0, "origin": [500.0, 150.0]}, "terrain.origin"),
    ({"dem": "DEM", "cell": 0.0}, "terrain.cell"),
    ({"dem": "DEM", "cell": 5.0, "origin": [50.0]}, "terrain.origin"),
    ({"dem": "TWO", "cell": 5.0, "origin": [50.0, 150.0]}, "terrain.dem_key"),
    ({"dem": "NAN", "cell": 5.0, "origin": [50.0, 150.0]}, "terrain.dem"),
    ({"dem": "TXT", "cell": 5.0, "origin": [50.0, 150.0]}, "terrain.dem"),
    ({"dem": "DEM", "cell": 5.0, "origin": [50.0, 150.0], "crs": "x"}, "terrain.crs"),
])
def test_bad_dems_are_refused_naming_the_field_and_the_file(tmp_path, terrain, field):
    z = surface(XC[None, :], YC[:, None])[::-1]
    paths = {"DEM": _dem(tmp_path), "TWO": tmp_path / "two.npz", "NAN": tmp_path / "nan.npy",
             "TXT": tmp_path / "dem.txt"}
    np.savez(paths["TWO"], a=z, b=z)
    zn = z.copy()
    zn[NY - 31, 25] = np.nan                                          # under the course
    np.save(paths["NAN"], zn)
    paths["TXT"].write_text("1 2 3\n")
    t = {k: (str(paths[v]) if k == "dem" and v in paths else (str(tmp_path / v) if k == "dem" else v))
         for k, v in terrain.items()}
    with pytest.raises(ScenarioError) as e:
        _scenario(t)
    msg = str(e.value)
    assert msg.startswith(f"s.toml: {field}"), msg
    assert "\n" not in msg
    if field == "terrain.dem":
        assert Path(t["dem"]).name in msg


def test_a_geotiff_in_a_projected_crs_is_the_npy_and_one_in_degrees_is_taken_to_metres(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    pytest.importorskip("pyproj")
    from rasterio.transform import from_origin

    from hemob_mj.inputs.dem import read_dem
    z = surface(XC[None, :], YC[:, None])[::-1].astype(np.float32)
    utm = tmp_path / "utm.tif"
    with rasterio.open(utm, "w", driver="GTiff", height=NY, width=NX, count=1, dtype="float32",
                       crs="EPSG:32633", transform=from_origin(500000.0, 4.0e6 + NY * CELL, CELL, CELL),
                       nodata=-9999.0) as d:
        d.write(z, 1)
    a = Terrain(_scenario({"dem": str(utm), "origin": [50.0, 150.0]}))
    np.save(tmp_path / "f32.npy", z)
    b = Terrain(_scenario({"dem": str(tmp_path / "f32.npy"), "cell": CELL, "origin": [50.0, 150.0]}))
    assert np.array_equal(a.height, b.height)
    geo = tmp_path / "geo.tif"
    with rasterio.open(geo, "w", driver="GTiff", height=NY, width=NX, count=1, dtype="float32",
                       crs="EPSG:4326", transform=from_origin(10.0, 45.0 + NY * 1e-4, 1e-4, 1e-4)) as d:
        d.write(z, 1)
    D = read_dem(geo)
    lat = math.radians(45.0 + NY * 1e-4 / 2)
    # 1e-4 degree on WGS84 at that latitude: the prime vertical's and the meridian's radii
    e2 = 0.00669437999014
    n_rad = 6378137.0 / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    m_rad = 6378137.0 * (1 - e2) / (1 - e2 * math.sin(lat) ** 2) ** 1.5
    assert D.cell_x == pytest.approx(math.radians(1e-4) * n_rad * math.cos(lat), rel=1e-6)
    assert D.cell_y == pytest.approx(math.radians(1e-4) * m_rad, rel=1e-6)
    nocrs = tmp_path / "nocrs.tif"
    with rasterio.open(nocrs, "w", driver="GTiff", height=NY, width=NX, count=1, dtype="float32",
                       transform=from_origin(0.0, NY * CELL, CELL, CELL)) as d:
        d.write(z, 1)
    with pytest.raises(ScenarioError, match="terrain.dem: nocrs.tif: has no CRS"):
        _scenario({"dem": str(nocrs), "origin": [50.0, 150.0]})
    with pytest.raises(ScenarioError, match="terrain.cell"):
        _scenario({"dem": str(utm), "cell": 5.0, "origin": [50.0, 150.0]})


def test_a_scenario_files_dem_is_found_beside_it_and_a_vehicle_drives_on_it(tmp_path):
    from hemob_mj.apps.cli import main
    _dem(tmp_path, name="valley.npy")
    sc = tmp_path / "valley.toml"
    sc.write_text('name = "valley"\nbase = "meadow"\nlength = 200.0\n[terrain]\ndem = "valley.npy"\ncell = 5.0\n'
                  'origin = [50.0, 150.0]\n')
    out = tmp_path / "o"
    assert main(["simulate", "--driveline", "conventional", "--terrain", str(sc), "--duration", "1",
                 "--out", str(out)]) == 0
    assert (out / "summary.json").exists()



def test_a_sweep_specs_dem_is_found_beside_the_spec(tmp_path):
    from hemob_mj.apps.sweep import load_spec
    _dem(tmp_path, name="valley.npy")
    spec = tmp_path / "spec.toml"
    spec.write_text('name = "s"\ndrivelines = ["conventional"]\nduration = 5.0\ngoal = 10.0\n'
                    '[scenario]\nbase = "meadow"\nlength = 40.0\n[scenario.terrain]\ndem = "valley.npy"\n'
                    'cell = 5.0\norigin = [50.0, 150.0]\n[axes]\ngrade = [0.0, 0.1]\n')
    s = load_spec(spec)
    assert Path(s.scenario["terrain"]["dem"]) == tmp_path / "valley.npy"
    fp = s.fingerprint()
    _dem(tmp_path, z=surface(XC[None, :], YC[:, None])[::-1] + 1.0, name="valley.npy")   # new heights
    assert load_spec(spec).fingerprint() != fp


@pytest.mark.parametrize("c", [0.005, -0.008])
def test_on_twisted_ground_the_start_carries_the_static_warp_loads(tmp_path, c):
    """A saddle z = c·(x − x_cg)(y − y_cg) under the start: no plane holds the four contacts
    (each corner ±c·L·T/4 off the flat one), so the static loads are W_s ± k_eff·c·L·T/4 on
    the diagonals, k_eff the tire and suspension in series. The start shares the twist so
    (each to within 5 % of k_eff·twist); putting it all in the tires would leave a diagonal
    at W_s − k_t·c·L·T/4 (48 % of W_s at c = 0.005) and the loads swinging by as much. At rest
    the loads then stay within 0.5 % of W_s of their start over 0.3 s."""
    from hemob_mj.engine.runner import make_simulation
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    v = load_vehicle()
    cell, x0, y0 = 1.0, 20.0, 30.0
    xc, yc = (np.arange(120) + 0.5) * cell, (np.arange(60) + 0.5) * cell
    start = 5.0
    z = c * (xc[None, :] - x0 - start) * (yc[:, None] - y0)
    np.save(tmp_path / "saddle.npy", z[::-1])
    sc = _scenario({"dem": str(tmp_path / "saddle.npy"), "cell": cell, "origin": [x0, y0]}, length=60.0)
    assert sc.start_x == start
    sim = make_simulation("auto", v, Terrain(sc, track=v.geometry.track), "conventional", Protocol("speed", speed=0.0))
    assert sim.engine == "plugin"
    wxy = v.wheel_xy                                     # FL, FR, RL, RR about the CG
    twist = c * (wxy[0, 0] * wxy[0, 1] - wxy[1, 0] * wxy[1, 1] - wxy[2, 0] * wxy[2, 1] + wxy[3, 0] * wxy[3, 1]) / 4
    k_t, k_s = v.wheel.tire_stiffness, v.suspension.stiffness
    warp = k_t * k_s / (k_t + k_s) * twist * np.array([1.0, -1.0, -1.0, 1.0])
    rz = []
    for _ in range(300):
        sim.step()
        rz.append(sim.out["r_z"].copy())
    rz = np.array(rz)
    W = v.static_wheel_load
    assert np.all(np.abs(rz[0] - W - warp) < 0.05 * abs(warp).max()), (rz[0], W + warp)
    assert np.all(np.abs(rz - rz[0]).max(axis=0) < 0.005 * W)
