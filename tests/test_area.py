"""hemob area: DEMs read in the terrain's frame, terrain units and their slopes, the design
grid and its surface, the outputs, and bad input (exit 2 naming the field)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hemob_mj.apps.cli import main
from hemob_mj.inputs.dem import DemError, load_dem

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


# ------------------------------------------------------------------ the DEM
def test_an_array_dem_is_in_the_frame_x_east_y_north_and_its_spline_is_exact_on_a_plane(tmp_path):
    np.save(tmp_path / "d.npy", _plane())
    d = load_dem(tmp_path / "d.npy", cell=10.0)
    assert d.extent == (790.0, 590.0)
    # a bicubic spline reproduces a plane: slope and height anywhere inside, to rounding
    assert d.at([123.4], [321.0], dx=1)[0] == pytest.approx(0.12, abs=1e-10)
    assert d.at([123.4], [321.0], dy=1)[0] == pytest.approx(-0.05, abs=1e-10)
    assert d.at([0.0], [0.0])[0] == pytest.approx(100.0 + (-0.05) * 0.0, abs=1e-9)
    assert d.at([0.0], [590.0])[0] == pytest.approx(100.0 - 0.05 * 590.0, abs=1e-9)


def test_a_projected_geotiff_keeps_its_cells_origin_and_crs(tmp_path):
    from rasterio.transform import from_origin
    z = _plane(40, 30, 30.0)
    p = tmp_path / "utm.tif"
    west, north = 500000.0, 4000000.0
    with rasterio.open(p, "w", driver="GTiff", height=30, width=40, count=1, dtype="float64", crs="EPSG:32616",
                       transform=from_origin(west, north, 30.0, 30.0)) as dst:
        dst.write(z, 1)
    d = load_dem(p)
    assert (d.dx, d.dy) == (30.0, 30.0)
    assert d.origin_crs == (west + 15.0, north - 30 * 30.0 + 15.0)    # the south-west cell's centre
    assert "UTM zone 16N" in d.crs
    assert d.at([200.0], [300.0], dx=1)[0] == pytest.approx(0.12 * 30.0 / 30.0, abs=1e-9)


def test_a_geographic_geotiff_is_projected_to_metres_about_its_centre(tmp_path):
    from rasterio.transform import from_origin
    lat0, dlon = 36.6, 1.0 / 1200            # 3 arc-seconds, as SRTM
    nx = ny = 60
    lon = -84.2 + dlon * (np.arange(nx) + 0.5)
    lat = lat0 + 0.025 - dlon * (np.arange(ny) + 0.5)       # row 0 north
    LON, LAT = np.meshgrid(lon, lat)
    # a plane in metres: 0.1 rise per metre east (metres from lon/lat at the centre's scale)
    m_per_deg_lon = math.pi / 180 * 6378137.0 * math.cos(math.radians(lat.mean())) / math.sqrt(
        1 - 0.00669438 * math.sin(math.radians(lat.mean())) ** 2)
    z = 300.0 + 0.1 * (LON - lon.mean()) * m_per_deg_lon
    p = tmp_path / "geo.tif"
    with rasterio.open(p, "w", driver="GTiff", height=ny, width=nx, count=1, dtype="float64", crs="EPSG:4326",
                       transform=from_origin(-84.2, lat0 + 0.025, dlon, dlon)) as dst:
        dst.write(z, 1)
    d = load_dem(p)
    # cells of the raster's own metric size at its centre (the shorter side, east–west here)
    assert d.dx == pytest.approx(dlon * m_per_deg_lon, rel=2e-3)
    w, h = d.extent
    assert w == pytest.approx((nx - 1) * dlon * m_per_deg_lon, rel=0.02)
    # the slope east is 0.1 where the projection is true to scale (the centre)
    assert d.at([w / 2], [h / 2], dx=1)[0] == pytest.approx(0.1, rel=2e-3)
    assert abs(d.at([w / 2], [h / 2], dy=1)[0]) < 2e-3


def test_nodata_a_missing_crs_and_a_bad_file_are_errors_naming_the_file_and_field(tmp_path):
    from rasterio.transform import from_origin
    z = _plane(20, 20, 10.0)
    z[5, 5] = -9999.0
    p = tmp_path / "holes.tif"
    with rasterio.open(p, "w", driver="GTiff", height=20, width=20, count=1, dtype="float64", crs="EPSG:32616",
                       transform=from_origin(0.0, 200.0, 10.0, 10.0), nodata=-9999.0) as dst:
        dst.write(z, 1)
    d = load_dem(p)
    assert not d.valid.all()
    with pytest.raises(DemError, match=r"route\[0\]: the DEM holes.tif holds nodata"):
        d.check_valid([50.0], [140.0], "route[0]")            # row 5 from the north: y ≈ 140 m
    d.check_valid([150.0], [30.0], "route[0]")
    with pytest.raises(DemError, match="lies off the DEM"):
        d.check_valid([-1.0], [30.0], "start")
    q = tmp_path / "nocrs.tif"
    with rasterio.open(q, "w", driver="GTiff", height=20, width=20, count=1, dtype="float64",
                       transform=from_origin(0.0, 200.0, 10.0, 10.0)) as dst:
        dst.write(z, 1)
    with pytest.raises(DemError, match="terrain.dem: nocrs.tif has no CRS"):
        load_dem(q, field_name="terrain.dem")
    (tmp_path / "bad.tif").write_bytes(b"not a tiff")
    with pytest.raises(DemError, match="terrain.dem: bad.tif cannot be read"):
        load_dem(tmp_path / "bad.tif", field_name="terrain.dem")
    np.save(tmp_path / "a.npy", z)
    with pytest.raises(DemError, match=r"dem.cell: a.npy is a bare array"):
        load_dem(tmp_path / "a.npy")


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
    ('name = "t"\ndem = "dem.npy"\n', "dem.cell: dem.npy is a bare array"),
    (BASIC.replace("size = 100.0", "size = -1.0"), "spec.toml: units.size"),
    (BASIC.replace("headings = 4", "headings = 0"), "spec.toml: units.headings"),
    (BASIC + '[runs]\nmethod = "guess"\n', "spec.toml: runs.method"),
    (BASIC.replace("size = 100.0", "size = 5000.0"), "spec.toml: units.size: 5000 m is larger than the region"),
    ('name = "t"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["tank"]\n',
     "spec.toml: drivelines: 'tank' is not one of"),
    ('name = "t"\ndem = "dem.npy"\ncell = 10.0\nregion = [0.0, 0.0, 9000.0, 100.0]\n',
     "spec.toml: region: [0, 0, 9000, 100] m reaches off the DEM"),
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
