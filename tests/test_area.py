"""hemob area: DEMs read in the terrain's frame, terrain units and their slopes, the design
grid and its surface, the outputs, and bad input (exit 2 naming the field)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hemob_mj.apps.cli import main
from hemob_mj.inputs.dem import DemError, read_dem

rasterio = pytest.importorskip("rasterio")


def _plane(nx=80, ny=60, cell=10.0, gx=0.12, gy=-0.05, wave=0.0):
    """Heights rising gx eastwards and gy northwards, row 0 north (as an image)."""
    x = np.arange(nx) * cell
    y = np.arange(ny)[::-1] * cell
    X, Y = np.meshgrid(x, y)
    return 100.0 + gx * X + gy * Y + wave * np.sin(X / 37.0)


def _spec(tmp_path, body: str, dem=None, name="spec.toml"):
    if dem is not None:
        np.save(tmp_path / "dem.npy", dem)
    p = tmp_path / name
    p.write_text(body)
    return p


BASIC = 'name = "t"\ndem = "dem.npy"\ncell = 10.0\n[units]\nsize = 100.0\nheadings = 4\n'


# ------------------------------------------------------------------ the DEM as a region's
def test_a_dems_spline_is_exact_on_a_plane_and_its_frame_is_x_east_y_north(tmp_path):
    np.save(tmp_path / "d.npy", _plane())
    d = read_dem(tmp_path / "d.npy", cell=10.0, prefix="")
    assert d.extent == (800.0, 600.0)
    # a bicubic spline reproduces a plane: slope and height anywhere between the cell centres
    assert d.at([123.4], [321.0], dx=1)[0] == pytest.approx(0.12, abs=1e-10)
    assert d.at([123.4], [321.0], dy=1)[0] == pytest.approx(-0.05, abs=1e-10)
    # row 0 of the array is the north edge: the south-west cell's centre (5, 5) m holds the
    # array's last row, the north-west one (5, 595) m its first
    assert d.at([5.0], [5.0])[0] == pytest.approx(100.0, abs=1e-9)
    assert d.at([5.0], [595.0])[0] == pytest.approx(100.0 - 0.05 * 590.0, abs=1e-9)


def test_a_geotiffs_frame_maps_back_to_its_crs(tmp_path):
    from rasterio.transform import from_origin
    z = _plane(40, 30, 30.0)
    p = tmp_path / "utm.tif"
    west, north = 500000.0, 4000000.0
    with rasterio.open(p, "w", driver="GTiff", height=30, width=40, count=1, dtype="float64", crs="EPSG:32616",
                       transform=from_origin(west, north, 30.0, 30.0)) as dst:
        dst.write(z, 1)
    d = read_dem(p, prefix="")
    assert "UTM zone 16N" in d.crs and (d.cell_x, d.cell_y) == (30.0, 30.0)
    assert d.to_crs(0.0, 0.0) == (west, north - 30 * 30.0)       # the south-west corner
    assert d.to_crs(15.0, 15.0) == (west + 15.0, north - 900.0 + 15.0)
    g = tmp_path / "geo.tif"
    with rasterio.open(g, "w", driver="GTiff", height=30, width=40, count=1, dtype="float64", crs="EPSG:4326",
                       transform=from_origin(-84.2, 36.6, 1 / 1200, 1 / 1200)) as dst:
        dst.write(z, 1)
    d = read_dem(g, prefix="")
    lon, lat = d.to_crs(*d.extent)                                   # the north-east corner
    assert lon == pytest.approx(-84.2 + 40 / 1200, abs=1e-12) and lat == pytest.approx(36.6, abs=1e-12)


def test_nodata_under_a_query_is_an_error_naming_the_file_and_field(tmp_path):
    from rasterio.transform import from_origin
    z = _plane(20, 20, 10.0)
    z[5, 5] = -9999.0
    p = tmp_path / "holes.tif"
    with rasterio.open(p, "w", driver="GTiff", height=20, width=20, count=1, dtype="float64", crs="EPSG:32616",
                       transform=from_origin(0.0, 200.0, 10.0, 10.0), nodata=-9999.0) as dst:
        dst.write(z, 1)
    d = read_dem(p, prefix="")
    assert not d.valid.all()
    with pytest.raises(DemError, match=r"route\[0\]: the DEM holes.tif holds nodata"):
        d.check_valid([55.0], [145.0], "route[0]")            # row 5 from the north: y ≈ 145 m
    d.check_valid([150.0], [30.0], "route[0]")
    with pytest.raises(DemError, match="lies off the DEM"):
        d.check_valid([1.0], [30.0], "start")


# ------------------------------------------------------------------ units and headings
def test_units_recover_the_plane_and_headings_split_it_into_grade_along_and_side_slope(tmp_path):
    from hemob_mj.apps.area import cut_units, load_area_spec
    sp = load_area_spec(_spec(tmp_path, BASIC, _plane()))
    u = cut_units(sp, sp.load_dem())
    assert u.shape == (5, 7) and u.valid.all()
    np.testing.assert_allclose(u.gx, 0.12, atol=1e-9)
    np.testing.assert_allclose(u.gy, -0.05, atol=1e-9)
    np.testing.assert_allclose(u.rough, 0.0, atol=1e-7)
    along, across = u.along_across(4)            # east, north, west, south
    np.testing.assert_allclose(along[:, 0, 0], [0.12, -0.05, -0.12, 0.05], atol=1e-9)
    np.testing.assert_allclose(across[:, 0, 0], [0.05, 0.12, 0.05, 0.12], atol=1e-9)
    # a wave below the unit's scale is its roughness: the RMS about the plane
    sp2 = load_area_spec(_spec(tmp_path, BASIC, _plane(wave=2.0)))
    u2 = cut_units(sp2, sp2.load_dem())
    assert 0.3 < float(np.median(u2.rough)) < 2.0 / math.sqrt(2) + 1e-9


def test_the_design_covers_every_units_heading_on_its_steps(tmp_path):
    from hemob_mj.apps.area import cut_units, design_levels, load_area_spec
    sp = load_area_spec(_spec(tmp_path, BASIC, _plane()))
    u = cut_units(sp, sp.load_dem())
    grades, sides = design_levels(sp, u)
    along, across = u.along_across(4)
    assert grades[0] <= along.min() and grades[-1] >= along.max()
    assert sides[0] == 0.0 and sides[-1] >= across.max()
    assert np.allclose(np.diff(grades), sp.grade_step) and np.allclose(np.diff(sides), sp.side_step)
    assert not np.signbit(grades).any() or grades[0] < 0      # no −0.0 level


def test_the_surface_interpolates_design_points_bilinearly_and_averages_headings(tmp_path):
    from hemob_mj.apps.area import Surface, unit_maps, cut_units, load_area_spec
    from hemob_mj.apps.area_report import CAUSES
    sp = load_area_spec(_spec(tmp_path, 'drivelines = ["conventional"]\n' + BASIC, _plane()))
    u = cut_units(sp, sp.load_dem())
    grades, sides = np.array([-0.2, 0.0, 0.2]), np.array([0.0, 0.2])
    G, Sd = np.meshgrid(grades, sides, indexing="ij")
    lin = 0.5 - 2.0 * G + 0.3 * Sd                     # bilinear interpolation is exact on it
    S = Surface(grades, sides, p={(-1, "conventional"): lin}, se={(-1, "conventional"): 0 * lin},
                v={(-1, "conventional"): 3 + G}, causes={(-1, "conventional"): {c: 0 * lin for c in CAUSES}})
    m = unit_maps(sp, u, S)
    along, across = u.along_across(4)
    want = (0.5 - 2.0 * along + 0.3 * across).mean(axis=0)
    np.testing.assert_allclose(m.p["conventional"], want, atol=1e-12)
    np.testing.assert_allclose(m.v["conventional"], (3 + along).mean(axis=0), atol=1e-12)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("body, field", [
    ('name = "t"\ndem = "dem.npy"\ncell = 10.0\nbogus = 1\n', "spec.toml: bogus: unknown key"),
    ('dem = "dem.npy"\ncell = 10.0\n', "spec.toml: name: required"),
    ('name = "t"\n', "spec.toml: dem: required"),
    ('name = "t"\ndem = "nope.npy"\n', "spec.toml: dem: nope.npy: no such file"),
    ('name = "t"\ndem = "dem.npy"\n', "cell: required for .npy"),
    (BASIC.replace("size = 100.0", "size = -1.0"), "spec.toml: units.size"),
    (BASIC.replace("headings = 4", "headings = 0"), "spec.toml: units.headings"),
    (BASIC + '[runs]\nmethod = "guess"\n', "spec.toml: runs.method"),
    (BASIC.replace("size = 100.0", "size = 5000.0"), "spec.toml: units.size: 5000 m is larger than the region"),
    ('name = "t"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["tank"]\n',
     "spec.toml: drivelines: 'tank' is not one of"),
    ('name = "t"\ndem = "dem.npy"\ncell = 10.0\nregion = [0.0, 0.0, 9000.0, 100.0]\n',
     "spec.toml: region: [0, 0, 9000, 100] m reaches off the DEM's cell centres"),
])
def test_bad_area_specs_exit_2_naming_the_field(tmp_path, capsys, body, field):
    p = _spec(tmp_path, body, _plane())
    assert main(["area", str(p), "--check", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0], err


def test_a_class_value_without_a_mapping_exits_2(tmp_path, capsys):
    z = _plane()
    cls = np.ones(z.shape, dtype=np.int16)
    cls[:, 40:] = 7
    np.save(tmp_path / "lc.npy", cls)
    p = _spec(tmp_path, BASIC + '[classes]\nraster = "lc.npy"\nmap = { 1 = "meadow" }\n', z)
    assert main(["area", str(p), "--check", "--out", str(tmp_path / "o")]) == 2
    assert "classes.map: class value 7 of lc.npy has no mapping" in capsys.readouterr().err
    p.write_text(BASIC + '[classes]\nraster = "lc.npy"\nmap = { 1 = "meadow", 7 = { mu_px = 0.2, f_r = 0.25 } }\n')
    from hemob_mj.apps.area import class_table, cut_units, load_area_spec
    sp = load_area_spec(p)
    u = cut_units(sp, sp.load_dem())
    assert set(np.unique(u.cls)) == {1, 7}
    assert class_table(sp, u) == {1: {"base": "meadow"}, 7: {"base": "soil", "mu_px": 0.2, "f_r": 0.25}}


# ------------------------------------------------------------------ a real area run
@pytest.mark.slow
def test_a_grade_beyond_the_traction_limit_is_a_no_go_uphill_and_a_go_downhill(tmp_path, capsys):
    """A plane rising 0.5 eastwards: tan θ = 0.5 is beyond what μ_px − f_r = 0.55 − 0.12 of the
    soil preset lets any driveline climb (docs/mobility-maps.md), and downhill every run goes; with
    headings east and west, P(go) is ½ in every unit, by the surface and by the direct runs
    of the held-out unit alike. The outputs are on the units' grid, a rerun runs nothing,
    and another spec against the same --out is refused."""
    from hemob_mj.apps.area import load_area_spec
    from hemob_mj.apps.area_run import area
    z = _plane(nx=30, ny=24, cell=10.0, gx=0.5, gy=0.0)
    body = ('name = "ramp"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["non-optimized"]\n'
            "[units]\nsize = 80.0\nheadings = 2\n[runs]\nseeds = 1\ngrade_step = 0.25\nspeed = 4.0\n"
            "goal = 20.0\nvalidate = 1\n")
    sp = load_area_spec(_spec(tmp_path, body, z))
    out = tmp_path / "out"
    res = area(sp, out, workers=1, progress=False, say=lambda m: None)
    assert res["failed"] == 0 and res["units"] == 6
    rows = list(__import__("csv").DictReader(open(out / "units.csv")))
    assert len(rows) == 6 and {r["driveline"] for r in rows} == {"non-optimized"}
    assert all(float(r["p_go"]) == 0.5 for r in rows), [r["p_go"] for r in rows]
    report = (out / "report.md").read_text()
    assert "| non-optimized | 1 | 0.000 |" in report                     # direct agrees
    # the quasi-static limit (μ − f_r ≈ 0.43 coupled) puts no unit at 90 % either: they agree
    assert "| non-optimized | 0.4" in report and "| 0 | 0 | 100.0% | 0 / 0 |" in report
    with rasterio.open(out / "p_go_non-optimized.tif") as src:
        assert (src.width, src.height) == (3, 2) and src.transform.a == 80.0
        assert np.allclose(src.read(1), 0.5)
    assert area(sp, out, workers=1, progress=False, say=lambda m: None)["ran"] == 0
    p2 = _spec(tmp_path, body.replace("seeds = 1", "seeds = 2"), name="other.toml")
    assert main(["area", str(p2), "--out", str(out), "--quiet"]) == 2
    assert "holds a different area run" in capsys.readouterr().err
    assert main(["area", str(p2), "--out", str(out), "--check"]) == 2       # --check says so too
    assert "holds a different area run" in capsys.readouterr().err


def test_nodata_over_the_region_exits_2_naming_the_file_and_where(tmp_path, capsys):
    z = _plane()
    z[30, 40] = np.nan                                   # a void in the middle of the DEM
    p = _spec(tmp_path, BASIC, z)
    assert main(["area", str(p), "--check", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "spec.toml: dem: dem.npy holds nodata over the region" in err[0], err
    assert not (tmp_path / "o" / "results.sqlite").exists()


def test_a_class_npy_of_whole_floats_is_its_integers_and_other_floats_exit_2(tmp_path, capsys):
    """A `.npy` class raster of floats holding whole numbers gives the units the classes of the
    same integers; a fraction (no class value) exits 2 naming classes.raster."""
    from hemob_mj.apps.area import cut_units, load_area_spec
    z = _plane()
    cls = np.ones(z.shape, dtype=np.int16)
    cls[:, 40:] = 7
    got = {}
    for name, arr in (("int", cls), ("float", cls.astype(float))):
        np.save(tmp_path / f"{name}.npy", arr)
        body = BASIC + f'[classes]\nraster = "{name}.npy"\nmap = {{ 1 = "meadow", 7 = "soil" }}\n'
        sp = load_area_spec(_spec(tmp_path, body, z))
        got[name] = cut_units(sp, sp.load_dem()).cls
    assert np.array_equal(got["int"], got["float"]) and set(np.unique(got["int"])) == {1, 7}
    np.save(tmp_path / "half.npy", cls + 0.5)
    p = _spec(tmp_path, BASIC + '[classes]\nraster = "half.npy"\nmap = { 1 = "meadow", 7 = "soil" }\n', z)
    assert main(["area", str(p), "--check", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "spec.toml: classes.raster: half.npy: must hold a 2D array of integers" in err[0]
