"""Real elevation data (docs/terrain.md): a DEM read once into a regular grid of heights in
metres over the terrain's frame, x east, y north, its origin at the raster's south-west
corner (the outer corner of its south-west cell), node (j, i) at the centre of its cell.

- ``.npy`` (a 2D array) or ``.npz`` (the array ``dem_key``; by default the file's only
  array, else ``elevation``), with the cell size ``cell``; row 0 is the north edge, as in an
  image or a GeoTIFF (``rows = "north-first"``, the default) or the south edge
  (``rows = "south-first"``).
- An ``.npz`` with coordinate vectors of the cell centres beside its heights
  (``longitude``/``latitude`` or ``lon``/``lat`` in degrees, longitudes in 0–360 or −180–180;
  ``x``/``y`` in metres, or in the units of its ``crs`` string): they give the orientation
  (ascending latitudes: row 0 is the south edge), the cell size and the geographic frame, as a
  GeoTIFF's transform does (the same raster as a north-up GeoTIFF is the same :class:`Dem`).
  Uneven vectors (a Mercator grid's latitudes) are resampled to as many even cells by a cubic
  spline along them (:func:`_even`).
- A north-up GeoTIFF through rasterio: a projected CRS's cells are taken in metres; a
  geographic CRS's about the raster's centre with pyproj's geodesic (one cell's east and north
  lengths there: a local equirectangular grid, scale error below 0.3 % over ±15 km of
  latitude). The CRS and corner are kept (:attr:`Dem.crs`, :attr:`Dem.geo`), so that outputs
  can be written back in the CRS and a longitude and latitude placed in the frame.

Heights between the nodes come from bicubic splines (scipy's RectBivariateSpline: C2), over
the window a course needs (:func:`dem_heights`) or the whole raster (:meth:`Dem.heights`).
nodata and non-finite heights are refused, naming the file and field, where a course or a
query reads them (the 4 × 4 cells of each point's bicubic patch, :meth:`Dem.valid_at`);
elsewhere in a spline's window they take their nearest valid cell's height.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class DemError(ValueError):
    """A DEM that cannot be used; the message names the field and the file (CLI: exit 2)."""


@dataclass(eq=False)
class Dem:
    """Heights ``z`` (ny, nx) with row 0 the south edge and NaN where the raster has no data;
    node (j, i) at x = (i + ½)·cell_x, y = (j + ½)·cell_y m from the south-west corner.
    ``crs``: the raster's CRS (WKT; None for a bare array); ``geo`` = (west, south, sx, sy):
    the frame's point (x, y) is (west + sx·x, south + sy·y) in that CRS."""
    z: np.ndarray
    cell_x: float
    cell_y: float
    source: str
    crs: str | None = None
    geo: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)
    rows: str = "north-first"        # how the file's rows ran: "north-first" or "south-first"
    rows_from: str = "default"       # what said so: "default", "rows", "coordinates", "transform"
    geographic: bool = False         # the CRS is in degrees (geo's units: degrees per m)
    _spline: object = field(default=None, repr=False)

    @property
    def extent(self) -> tuple[float, float]:
        """(width east, height north) of the raster, m."""
        return self.z.shape[1] * self.cell_x, self.z.shape[0] * self.cell_y

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.z)

    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """The cell centres' x and y (m)."""
        return ((np.arange(self.z.shape[1]) + 0.5) * self.cell_x, (np.arange(self.z.shape[0]) + 0.5) * self.cell_y)

    def spline(self):
        """The bicubic spline through every cell centre (nodata cells at their nearest valid
        cell's height; :meth:`check_valid` refuses queries there)."""
        if self._spline is None:
            from scipy.interpolate import RectBivariateSpline
            z = self.z
            if not self.valid.all():
                from scipy.ndimage import distance_transform_edt
                _, (jj, ii) = distance_transform_edt(~self.valid, return_indices=True)
                z = z[jj, ii]
            gx, gy = self.nodes()
            self._spline = RectBivariateSpline(gy, gx, z, kx=3, ky=3, s=0)
        return self._spline

    def heights(self, xs, ys, z_scale: float = 1.0) -> np.ndarray:
        """Heights (len(ys), len(xs)) on the grid ``xs`` × ``ys`` (1-D, increasing)."""
        return z_scale * self.spline()(np.asarray(ys, float), np.asarray(xs, float), grid=True)

    def at(self, x, y, dx: int = 0, dy: int = 0) -> np.ndarray:
        """Heights (or their derivatives of order dx in x, dy in y) at points."""
        return self.spline()(np.asarray(y, float), np.asarray(x, float), dx=dy, dy=dx, grid=False)

    def inside(self, x, y) -> np.ndarray:
        """Whether points lie within the cell centres (where the splines interpolate)."""
        gx, gy = self.nodes()
        x, y = np.asarray(x, float), np.asarray(y, float)
        return (x >= gx[0]) & (x <= gx[-1]) & (y >= gy[0]) & (y <= gy[-1])

    def valid_at(self, x, y) -> np.ndarray:
        """Whether the cells around each point (a bicubic patch's 4 × 4) hold data."""
        x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        ny, nx = self.z.shape
        ok = self.inside(x, y)
        i = np.clip(np.floor(x / self.cell_x - 0.5).astype(int), 0, nx - 1)
        j = np.clip(np.floor(y / self.cell_y - 0.5).astype(int), 0, ny - 1)
        v = self.valid
        for dj in (-1, 0, 1, 2):
            for di in (-1, 0, 1, 2):
                ok &= v[np.clip(j + dj, 0, ny - 1), np.clip(i + di, 0, nx - 1)]
        return ok

    def check_valid(self, x, y, what: str) -> None:
        """DemError naming ``what`` and the file where a point lies off the raster's cell
        centres or over nodata."""
        x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        off = ~self.inside(x, y)
        if off.any():
            k = int(np.argmax(off))
            gx, gy = self.nodes()
            raise DemError(f"{what}: ({x[k]:.6g}, {y[k]:.6g}) m lies off the DEM {self.source} (its cell "
                           f"centres span [{gx[0]:.6g}, {gx[-1]:.6g}] × [{gy[0]:.6g}, {gy[-1]:.6g}] m)")
        bad = ~self.valid_at(x, y)
        if bad.any():
            k = int(np.argmax(bad))
            raise DemError(f"{what}: the DEM {self.source} holds nodata or non-finite heights at "
                           f"({x[k]:.6g}, {y[k]:.6g}) m")

    def to_crs(self, x, y):
        """The frame's points (x, y) in the DEM's CRS (its own units)."""
        w, s, sx, sy = self.geo
        return w + sx * np.asarray(x, float), s + sy * np.asarray(y, float)

    @property
    def centre(self) -> tuple[float, float]:
        """The raster's centre in the frame, m."""
        w, h = self.extent
        return 0.5 * w, 0.5 * h

    def lonlat_to_frame(self, lon: float, lat: float, what: str = "terrain.origin_lonlat") -> tuple[float, float]:
        """The frame's point (m) of a longitude and latitude (degrees, WGS 84): by ``geo`` for a
        geographic DEM (the longitude taken into the raster's own range), by pyproj for a
        projected CRS; DemError naming ``what`` for a DEM without a CRS."""
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0):
            raise DemError(f"{what}: [{lon:g}, {lat:g}] is not a longitude in [-180, 360] and a latitude in "
                           f"[-90, 90] (degrees)")
        if self.crs is None:
            raise DemError(f"{what}: the DEM {self.source} has no CRS nor longitude/latitude vectors to place "
                           f"a longitude and latitude on: give origin = [x, y] (m from its south-west corner)")
        w, s, sx, sy = self.geo
        if self.geographic:
            X, Y = w + (lon - w) % 360.0, lat
        else:
            from pyproj import CRS, Transformer
            tr = Transformer.from_crs(CRS.from_epsg(4326), CRS.from_wkt(self.crs), always_xy=True)
            X, Y = tr.transform(lon, lat)
        return float((X - w) / sx), float((Y - s) / sy)

    def lonlat_span(self) -> str | None:
        """The cell centres' longitudes and latitudes in words (WGS 84; the raster's own
        longitude range and, for one in 0-360, the same in -180-180), None without a CRS."""
        if self.crs is None:
            return None
        gx, gy = self.nodes()
        if self.geographic:
            (x0, x1), (y0, y1) = self.to_crs(np.array([gx[0], gx[-1]]), np.array([gy[0], gy[-1]]))
            lon = f"longitude {x0:.6g} to {x1:.6g}"
            if x1 > 180.0:
                lon += f" ({(x0 + 180.0) % 360.0 - 180.0:.6g} to {(x1 + 180.0) % 360.0 - 180.0:.6g})"
        else:
            from pyproj import CRS, Transformer
            X, Y = self.to_crs(np.array([gx[0], gx[-1], gx[0], gx[-1]]), np.array([gy[0], gy[0], gy[-1], gy[-1]]))
            tr = Transformer.from_crs(CRS.from_wkt(self.crs), CRS.from_epsg(4326), always_xy=True)
            lo, la = tr.transform(X, Y)
            x0, x1, y0, y1 = min(lo), max(lo), min(la), max(la)
            lon = f"longitude {x0:.6g} to {x1:.6g}"
        return f"{lon}, latitude {y0:.6g} to {y1:.6g}"

    def footprint_check(self, x_lo: float, x_hi: float, y_lo: float, y_hi: float, what: str,
                        origin=(0.0, 0.0)) -> None:
        """DemError naming ``what`` and the file where a cell the splines read for the box
        [x_lo, x_hi] × [y_lo, y_hi] (each point's 4 × 4 cells) holds nodata; the cell is named in
        the course's frame (less ``origin``)."""
        ny, nx = self.z.shape
        i0 = max(int(np.floor(x_lo / self.cell_x - 0.5)) - 1, 0)
        i1 = min(int(np.floor(x_hi / self.cell_x - 0.5)) + 3, nx)
        j0 = max(int(np.floor(y_lo / self.cell_y - 0.5)) - 1, 0)
        j1 = min(int(np.floor(y_hi / self.cell_y - 0.5)) + 3, ny)
        sub = self.z[j0:j1, i0:i1]
        if not np.all(np.isfinite(sub)):
            j, i = np.argwhere(~np.isfinite(sub))[0]
            gx, gy = self.nodes()
            raise DemError(f"{what}: {self.source}: nodata or a non-finite height at the cell x = "
                           f"{gx[i0 + i] - origin[0]:.1f}, y = {gy[j0 + j] - origin[1]:.1f} m (the course's frame), "
                           f"one of the 4 × 4 cells about each point that the bicubic splines read for the course "
                           f"[{x_lo - origin[0]:g}, {x_hi - origin[0]:g}] × [{y_lo - origin[1]:g}, "
                           f"{y_hi - origin[1]:g}] m")

    def lowest(self, x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> float:
        """The lowest valid height (m, before z_scale) of the cells over the box (the frame)."""
        ny, nx = self.z.shape
        i0 = min(max(int(np.floor(x_lo / self.cell_x)), 0), nx - 1)
        i1 = min(max(int(np.floor(x_hi / self.cell_x)) + 1, i0 + 1), nx)
        j0 = min(max(int(np.floor(y_lo / self.cell_y)), 0), ny - 1)
        j1 = min(max(int(np.floor(y_hi / self.cell_y)) + 1, j0 + 1), ny)
        sub = self.z[j0:j1, i0:i1]
        return float(np.nanmin(sub)) if np.isfinite(sub).any() else math.nan


ROWS = ("north-first", "south-first")
# the names of an .npz's coordinate vectors (east, north): degrees, then metres
LONLAT_NAMES = (("longitude", "latitude"), ("lon", "lat"))
XY_NAMES = (("x", "y"),)
SPACING_TOL = 1e-3    # coordinate vectors evenly spaced to this share of a cell (placement error)


def _pick_key(names: list[str], key: str | None, path: Path, f: str, skip=()) -> str:
    """The heights' array of an .npz: ``key``, or the file's only array (coordinate vectors
    and a ``crs`` aside), else ``elevation``, else DemError listing the arrays."""
    if key is None:
        cand = [n for n in names if n not in skip]
        if len(cand) == 1:
            return cand[0]
        if "elevation" in cand:
            return "elevation"
        raise DemError(f"{f}dem_key: {path.name} holds {len(cand)} arrays ({', '.join(cand[:8])}) and none is "
                       f"called elevation; name one")
    if key not in names:
        raise DemError(f"{f}dem_key: {path.name} has no array {key!r} (it has {', '.join(names[:8])})")
    return key


def _vector(npz, name: str, n: int, path: Path, f: str) -> tuple[float, float]:
    """(first, step) of an evenly spaced coordinate vector of n cell centres."""
    v = np.asarray(npz[name])
    if v.ndim != 1 or len(v) != n or not np.issubdtype(v.dtype, np.number) or not np.all(np.isfinite(v)):
        raise DemError(f"{f}dem: {path.name}: its coordinate vector {name!r} must be {n} finite numbers (one "
                       f"per cell of the heights along it), got {v.dtype} {v.shape}")
    eps = np.finfo(v.dtype).eps if np.issubdtype(v.dtype, np.floating) else 0.0
    v = v.astype(float)
    step = (v[-1] - v[0]) / (n - 1)
    # even: each centre within SPACING_TOL of a cell of the even grid, plus the file's float
    # rounding (a float32 longitude of 234° is rounded to 1.5e-5°)
    dev = np.abs(v - (v[0] + step * np.arange(n)))
    d = np.diff(v)
    if step == 0.0 or not (np.all(d > 0) or np.all(d < 0)):
        raise DemError(f"{f}dem: {path.name}: its coordinate vector {name!r} is not strictly increasing or "
                       f"decreasing")
    if dev.max() > SPACING_TOL * abs(step) + 4.0 * eps * np.abs(v).max():
        return float(v[0]), float(step), v         # uneven (a Mercator grid's latitudes): resampled
    return float(v[0]), float(step), None


def _even(z: np.ndarray, v: np.ndarray, axis: int) -> np.ndarray:
    """``z`` along ``axis`` taken from the uneven centres ``v`` to as many even ones from
    v[0] to v[-1], by a cubic spline along that axis (C2, as the DEM's splines are); a node
    holds nodata where its nearest source node does."""
    from scipy.interpolate import CubicSpline
    ok = np.isfinite(z)
    filled = _fill_nearest(z, ok)
    sgn = 1.0 if v[-1] > v[0] else -1.0
    u = np.linspace(v[0], v[-1], len(v))
    out = CubicSpline(sgn * v, filled, axis=axis)(sgn * u)
    nearest = np.clip(np.searchsorted(sgn * v, sgn * u), 1, len(v) - 1)
    nearest = np.where(np.abs(u - v[nearest - 1]) < np.abs(u - v[nearest]), nearest - 1, nearest)
    bad = ~np.take(ok, nearest, axis=axis)
    return np.where(bad, np.nan, out)


def _fill_nearest(z: np.ndarray, ok: np.ndarray) -> np.ndarray:
    if ok.all() or not ok.any():
        return np.where(ok, z, 0.0)
    from scipy.ndimage import distance_transform_edt
    _, (jj, ii) = distance_transform_edt(~ok, return_indices=True)
    return z[jj, ii]


def _array(path: Path, key: str | None, f: str):
    """(heights as in the file, coordinates or None): coordinates (x0, dx, y0, dy, geographic,
    crs WKT or None) from an .npz's coordinate vectors (the first cell centre and the step
    along the columns, then along the rows)."""
    coords = None
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                names = list(npz.files)
                pair = next(((e, n) for e, n in LONLAT_NAMES + XY_NAMES if e in names and n in names), None)
                skip = (pair or ()) + (("crs",) if pair and "crs" in names else ())
                key = _pick_key(names, key, path, f, skip)
                a = npz[key]
                if pair is not None and a.ndim == 2 and min(a.shape) >= 4:
                    a = a.astype(float)
                    ex, dx, ux = _vector(npz, pair[0], a.shape[1], path, f)
                    ey, dy, uy = _vector(npz, pair[1], a.shape[0], path, f)
                    if ux is not None:
                        a = _even(a, ux, 1)
                    if uy is not None:
                        a = _even(a, uy, 0)
                    geographic = pair in LONLAT_NAMES
                    crs = None
                    if geographic:
                        crs = "EPSG:4326"
                    elif "crs" in names:
                        c = npz["crs"]
                        if c.ndim != 0 or c.dtype.kind not in "US":
                            raise DemError(f"{f}dem: {path.name}: its 'crs' must be a string (e.g. 'EPSG:32633'), "
                                           f"got {c.dtype} {c.shape}")
                        crs = str(c)
                    coords = (ex, dx, ey, dy, geographic, crs, pair)
        else:
            if key is not None:
                raise DemError(f"{f}dem_key: {path.name} is a .npy file (one array): leave dem_key out")
            a = np.load(path, allow_pickle=False)
    except DemError:
        raise
    except (OSError, ValueError) as e:
        why = "not a numpy array file" if "pickled" in str(e) or "magic" in str(e) else str(e)
        raise DemError(f"{f}dem: {path.name}: cannot be read ({why})") from None
    if a.ndim != 2 or min(a.shape) < 4 or not np.issubdtype(a.dtype, np.number):
        raise DemError(f"{f}dem: {path.name}: must hold a 2D numeric array of at least 4 × 4 "
                       f"cells, got {a.dtype} {a.shape}")
    return a.astype(float), coords


def _frame(shape, west: float, north: float, a: float, e: float, crs, path: Path, f: str):
    """(cell_x, cell_y, geo) of a north-up raster of ``shape`` whose north-west corner is
    (west, north) and whose cells are a east by −e north in the units of ``crs`` (a pyproj
    or rasterio CRS; None: metres): a geographic CRS's cells are the geodesic east and north
    lengths of one cell at the raster's centre (WGS 84), a projected CRS's its linear unit."""
    if crs is not None and crs.is_geographic:
        from pyproj import Geod
        geod = Geod(ellps="WGS84")
        lon = west + a * shape[1] / 2
        lat = north + e * shape[0] / 2
        cx = geod.inv(lon - a / 2, lat, lon + a / 2, lat)[2]
        cy = geod.inv(lon, lat + e / 2, lon, lat - e / 2)[2]
    else:
        unit = 1.0
        if crs is not None:
            lu = getattr(crs, "linear_units_factor", None)
            if lu is None and hasattr(crs, "axis_info") and crs.axis_info:
                lu = (None, crs.axis_info[0].unit_conversion_factor)
            unit = lu[1] if lu else 1.0
        cx, cy = a * unit, -e * unit
    geo = (west, north + e * shape[0], a / cx, -e / cy)     # (west, south, CRS units per m)
    return float(cx), float(cy), geo


def _geotiff(path: Path, f: str):
    try:
        import rasterio
    except ImportError:          # a default dependency: say what is missing if it was left out
        raise DemError(f"{f}dem: {path.name}: reading a GeoTIFF needs rasterio and pyproj "
                       f"(pip install rasterio pyproj)") from None
    try:
        with rasterio.open(path) as src:
            z = src.read(1, masked=True).astype(float).filled(np.nan)
            t, crs = src.transform, src.crs
    except rasterio.errors.RasterioError as e:
        raise DemError(f"{f}dem: {path.name}: cannot be read ({e})") from None
    if crs is None:
        raise DemError(f"{f}dem: {path.name}: has no CRS (hemob needs one to take it to metres)")
    if t.b != 0.0 or t.d != 0.0 or t.a <= 0.0 or t.e >= 0.0:
        raise DemError(f"{f}dem: {path.name}: a rotated or flipped raster is not supported "
                       f"(transform {tuple(t)[:6]})")
    if z.ndim != 2 or min(z.shape) < 4:
        raise DemError(f"{f}dem: {path.name}: needs at least 4 × 4 cells, got {z.shape}")
    cx, cy, geo = _frame(z.shape, t.c, t.f, t.a, t.e, crs, path, f)
    return z, cx, cy, crs.to_wkt(), geo, bool(crs.is_geographic)


def _coords_frame(z: np.ndarray, coords, path: Path, f: str):
    """(heights north-first, west-first; cell_x, cell_y, crs WKT, geo, geographic, rows) of an
    .npz with coordinate vectors: the raster a GeoTIFF with the same cells would be."""
    ex, dx, ey, dy, geographic, crs_text, pair = coords
    rows = "south-first" if dy > 0 else "north-first"
    if dy > 0:
        z = z[::-1]
    if dx < 0:
        z = z[:, ::-1]
        ex = ex + dx * (z.shape[1] - 1)
    a, e = abs(dx), -abs(dy)
    north = (ey + dy * (z.shape[0] - 1) if dy > 0 else ey) - e / 2
    west = ex - a / 2
    crs = wkt = None
    if crs_text is not None:
        try:
            from pyproj import CRS
            from pyproj.exceptions import CRSError
        except ImportError:
            raise DemError(f"{f}dem: {path.name}: its coordinates need pyproj (pip install pyproj)") from None
        try:
            crs = CRS.from_user_input(crs_text)
        except CRSError as err:
            raise DemError(f"{f}dem: {path.name}: its crs {crs_text!r} is not a CRS ({err})") from None
        wkt = crs.to_wkt()
    if geographic and not (-90.0 <= north + e * z.shape[0] and north <= 90.0 + 1e-9):
        raise DemError(f"{f}dem: {path.name}: its {pair[1]!r} vector leaves [-90, 90] degrees")
    cx, cy, geo = _frame(z.shape, west, north, a, e, crs, path, f)
    return z, cx, cy, wkt, geo, geographic, rows


@functools.lru_cache(maxsize=8)
def _read(path: str, mtime: float, key: str | None, cell: float | None, f: str, rows: str | None = None) -> Dem:
    p = Path(path)
    crs, geo, geographic = None, None, False
    rows_from = "default" if rows is None else "rows"
    if p.suffix.lower() in (".tif", ".tiff"):
        if cell is not None:
            raise DemError(f"{f}cell: a GeoTIFF gives its cell size itself (its transform); leave cell out")
        if rows is not None:
            raise DemError(f"{f}rows: a GeoTIFF gives its orientation itself (its transform); leave rows out")
        z, cx, cy, crs, geo, geographic = _geotiff(p, f)
        order, rows_from = "north-first", "transform"
    elif p.suffix.lower() in (".npy", ".npz"):
        z, coords = _array(p, key, f)
        if coords is not None:
            names = "/".join(coords[6])
            if cell is not None:
                raise DemError(f"{f}cell: {p.name}'s coordinate vectors ({names}) give its cell size; leave cell out")
            if rows is not None:
                raise DemError(f"{f}rows: {p.name}'s coordinate vectors ({names}) give its orientation; "
                               f"leave rows out")
            z, cx, cy, crs, geo, geographic, order = _coords_frame(z, coords, p, f)
            rows_from = "coordinates"
        else:
            if cell is None:
                raise DemError(f"{f}cell: required for {p.suffix} without coordinate vectors (m per DEM cell)")
            cx = cy = cell
            order = rows or "north-first"
            if order == "south-first":
                z = z[::-1]
    else:
        raise DemError(f"{f}dem: {p.name}: not a .tif, .tiff, .npy or .npz file")
    z = np.where(np.isfinite(z), z, np.nan)[::-1].copy()        # row 0: the south edge
    if not np.isfinite(z).any():
        raise DemError(f"{f}dem: {p.name}: holds no finite height")
    z.flags.writeable = False
    return Dem(z, cx, cy, p.name, crs, geo or (0.0, 0.0, 1.0, 1.0), order, rows_from, geographic)


def read_dem(path: str | Path, key: str | None = None, cell: float | None = None, prefix: str = "terrain.",
             rows: str | None = None) -> Dem:
    """The DEM at ``path`` (read once while the file is unchanged). ``prefix`` names the
    table its keys are in, in errors (``terrain.`` for a scenario's, ``""`` for an area
    spec's top level). ``rows``: ``"north-first"`` (None: the default) or ``"south-first"``,
    the order of a bare array's rows (refused where coordinates or a transform say it)."""
    p = Path(path)
    if not p.is_file():
        raise DemError(f"{prefix}dem: {p}: no such file")
    if cell is not None and not (isinstance(cell, (int, float)) and not isinstance(cell, bool)
                                 and np.isfinite(cell) and cell > 0):
        raise DemError(f"{prefix}cell: must be a positive number of m, got {cell!r}")
    if rows is not None and rows not in ROWS:
        raise DemError(f"{prefix}rows: must be \"north-first\" or \"south-first\", got {rows!r}")
    return _read(str(p.resolve()), p.stat().st_mtime, key, None if cell is None else float(cell), prefix, rows)


def default_origin(dem: Dem, route=None, length: float = 0.0) -> tuple[list[float], str]:
    """([x, y], what it is) of the course's origin where a scenario gives neither ``origin``
    nor ``origin_lonlat``: a route file in the DEM's CRS (GeoJSON over a DEM with one) starts
    there (its first point); other routes (inline waypoints, CSV: the course's frame) have
    their (0, 0) at the DEM's centre; a straight course of ``length`` has its middle there
    (x = length/2, y = 0 at the centre), so that any course the DEM can hold fits."""
    cx, cy = dem.centre
    if route is not None:
        path = getattr(route, "_path", None)
        if path is not None and path.suffix.lower() in (".geojson", ".json") and dem.crs is not None:
            from hemob_mj.inputs.route import read_route_file
            w, s, sx, sy = dem.geo
            x, y = read_route_file(path)[0]
            return [float((x - w) / sx), float((y - s) / sy)], "the route's start"
        return [cx, cy], "the DEM's centre"
    return [cx - 0.5 * length, cy], "the course's middle at the DEM's centre"


WINDOW_MARGIN = 4     # cells of data beyond the course that its splines are fitted over


def course_window(dem: Dem, x_lo: float, x_hi: float, y_lo: float, y_hi: float, origin=(0.0, 0.0),
                  what: str = "terrain.origin"):
    """(cell centres' x, y, heights) of the DEM's window over [x_lo, x_hi] × [y_lo, y_hi]
    (the DEM's frame) and WINDOW_MARGIN cells beyond; DemError where the course reaches beyond
    the cell centres or reads nodata (:meth:`Dem.footprint_check`); other nodata cells take
    their nearest valid cell's height."""
    gx, gy = dem.nodes()
    if x_lo < gx[0] or x_hi > gx[-1] or y_lo < gy[0] or y_hi > gy[-1]:
        span = dem.lonlat_span()
        raise DemError(f"{what}: the course [{x_lo:g}, {x_hi:g}] × [{y_lo:g}, {y_hi:g}] m "
                       f"(DEM frame, from its south-west corner) reaches beyond {dem.source}'s cell "
                       f"centres [{gx[0]:g}, {gx[-1]:g}] × [{gy[0]:g}, {gy[-1]:g}] m"
                       + (f" ({span})" if span else ""))
    dem.footprint_check(x_lo, x_hi, y_lo, y_hi, "terrain.dem", origin)
    m = WINDOW_MARGIN
    i0, i1 = max(int(np.searchsorted(gx, x_lo)) - m, 0), int(np.searchsorted(gx, x_hi)) + m
    j0, j1 = max(int(np.searchsorted(gy, y_lo)) - m, 0), int(np.searchsorted(gy, y_hi)) + m
    return gx[i0:i1], gy[j0:j1], _filled(dem, dem.z[j0:j1, i0:i1])


def _filled(dem: Dem, sub: np.ndarray) -> np.ndarray:
    """``sub`` with each nodata cell at its nearest valid cell's height (all nodata: the
    DEM's mean), so that a spline through it stays finite."""
    ok = np.isfinite(sub)
    if ok.all():
        return sub
    if not ok.any():
        return np.full(sub.shape, float(np.nanmean(dem.z)))
    from scipy.ndimage import distance_transform_edt
    _, (jj, ii) = distance_transform_edt(~ok, return_indices=True)
    return sub[jj, ii]


def dem_heights(dem: Dem, xs: np.ndarray, ys: np.ndarray, origin=(0.0, 0.0), z_scale: float = 1.0) -> np.ndarray:
    """Heights (len(ys), len(xs)) of the DEM at the grid xs × ys of the terrain's frame (its
    origin at the DEM point ``origin``, m from the south-west corner): :func:`window_heights`
    with WINDOW_MARGIN. What a course reads is checked where the scenario is read
    (:meth:`Dem.footprint_check`, or the route's own check), not here."""
    return window_heights(dem, xs, ys, origin, z_scale, margin=WINDOW_MARGIN)


SPLINE_MARGIN = 16    # cells of data beyond a moving window that its splines are fitted over


def window_heights(dem: Dem, xs: np.ndarray, ys: np.ndarray, origin=(0.0, 0.0), z_scale: float = 1.0,
                   margin: int = SPLINE_MARGIN) -> np.ndarray:
    """Heights (len(ys), len(xs)) on the grid xs × ys (as :func:`dem_heights`; default margin:
    a window that moves with the vehicle), by a bicubic spline through the cell centres under it
    and ``margin`` cells beyond (an interpolating spline's dependence on data k cells away falls
    as 0.27^k: at 16 cells two windows agree at a point to ~1e-9 of the local relief). Nothing
    is refused: points beyond the cell centres take the edge's heights, nodata cells their
    nearest valid cell's."""
    from scipy.interpolate import RectBivariateSpline
    gx, gy = dem.nodes()
    px = np.clip(np.asarray(xs, float) + origin[0], gx[0], gx[-1])
    py = np.clip(np.asarray(ys, float) + origin[1], gy[0], gy[-1])
    ny, nx = dem.z.shape
    i0 = max(int(np.searchsorted(gx, px[0])) - margin, 0)
    i1 = min(int(np.searchsorted(gx, px[-1])) + margin, nx)
    j0 = max(int(np.searchsorted(gy, py[0])) - margin, 0)
    j1 = min(int(np.searchsorted(gy, py[-1])) + margin, ny)
    i0, j0 = min(i0, nx - 4), min(j0, ny - 4)
    i1, j1 = max(i1, i0 + 4), max(j1, j0 + 4)
    sub = _filled(dem, dem.z[j0:j1, i0:i1])
    spline = RectBivariateSpline(gy[j0:j1], gx[i0:i1], sub, kx=3, ky=3, s=0)
    return z_scale * spline(py, px)
