"""Real elevation data (docs/terrain.md): a DEM read once into a regular grid of heights in
metres over the terrain's frame, x east, y north, its origin at the raster's south-west
corner (the outer corner of its south-west cell), node (j, i) at the centre of its cell.

- ``.npy`` (a 2D array) or ``.npz`` (the array ``dem_key``, or its only one), with the cell
  size ``cell``; row 0 is the north edge, as in an image or a GeoTIFF.
- A GeoTIFF through rasterio, with its transform and CRS (a north-up raster): a projected
  CRS's cells are taken in metres; a geographic CRS (degrees) is taken to metres about the
  raster's centre with pyproj's geodesic (the east and north lengths of one cell there: a
  local equirectangular grid, whose scale error over ±15 km of latitude is below 0.3 %).
  The CRS and the raster's corner are kept (:attr:`Dem.crs`, :attr:`Dem.geo`), so that
  outputs on the DEM's grid can be written back in its CRS.

Heights between the nodes come from bicubic splines (scipy's RectBivariateSpline: C2):
over the window a course needs (:func:`dem_heights`, so that a large DEM costs the window),
or over the whole raster (:meth:`Dem.heights`, a region's units). nodata and non-finite
heights are refused where a course or a query needs them, naming the file and field.
"""
from __future__ import annotations

import functools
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
        """The bicubic spline through every cell centre (nodata cells take their nearest
        valid cell's height, so that it stays finite near them: :meth:`check_valid` refuses
        queries there)."""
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


def _array(path: Path, key: str | None, f: str) -> np.ndarray:
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                names = list(npz.files)
                if key is None:
                    if len(names) != 1:
                        raise DemError(f"{f}dem_key: {path.name} holds {len(names)} arrays "
                                       f"({', '.join(names[:8])}); name one")
                    key = names[0]
                if key not in names:
                    raise DemError(f"{f}dem_key: {path.name} has no array {key!r} "
                                   f"(it has {', '.join(names[:8])})")
                a = npz[key]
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
    return a.astype(float)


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
    if crs.is_geographic:
        from pyproj import Geod
        geod = Geod(ellps="WGS84")
        lon = t.c + t.a * z.shape[1] / 2
        lat = t.f + t.e * z.shape[0] / 2
        cx = geod.inv(lon - t.a / 2, lat, lon + t.a / 2, lat)[2]
        cy = geod.inv(lon, lat + t.e / 2, lon, lat - t.e / 2)[2]
    else:
        unit = crs.linear_units_factor[1] if crs.linear_units_factor else 1.0
        cx, cy = t.a * unit, -t.e * unit
    geo = (t.c, t.f + t.e * z.shape[0], t.a / cx, -t.e / cy)     # (west, south, CRS units per m)
    return z, float(cx), float(cy), crs.to_wkt(), geo


@functools.lru_cache(maxsize=8)
def _read(path: str, mtime: float, key: str | None, cell: float | None, f: str) -> Dem:
    p = Path(path)
    crs, geo = None, None
    if p.suffix.lower() in (".tif", ".tiff"):
        if cell is not None:
            raise DemError(f"{f}cell: a GeoTIFF gives its cell size itself (its transform); leave cell out")
        z, cx, cy, crs, geo = _geotiff(p, f)
    elif p.suffix.lower() in (".npy", ".npz"):
        if cell is None:
            raise DemError(f"{f}cell: required for {p.suffix} (m per DEM cell)")
        z, cx, cy = _array(p, key, f), cell, cell
    else:
        raise DemError(f"{f}dem: {p.name}: not a .tif, .tiff, .npy or .npz file")
    z = np.where(np.isfinite(z), z, np.nan)[::-1].copy()        # row 0: the south edge
    if not np.isfinite(z).any():
        raise DemError(f"{f}dem: {p.name}: holds no finite height")
    z.flags.writeable = False
    return Dem(z, cx, cy, p.name, crs, geo or (0.0, 0.0, 1.0, 1.0))


def read_dem(path: str | Path, key: str | None = None, cell: float | None = None, prefix: str = "terrain.") -> Dem:
    """The DEM at ``path`` (read once while the file is unchanged). ``prefix`` names the
    table its keys are in, in errors (``terrain.`` for a scenario's, ``""`` for an area
    spec's top level)."""
    p = Path(path)
    if not p.is_file():
        raise DemError(f"{prefix}dem: {p}: no such file")
    if cell is not None and not (isinstance(cell, (int, float)) and not isinstance(cell, bool)
                                 and np.isfinite(cell) and cell > 0):
        raise DemError(f"{prefix}cell: must be a positive number of m, got {cell!r}")
    return _read(str(p.resolve()), p.stat().st_mtime, key, None if cell is None else float(cell), prefix)


WINDOW_MARGIN = 4     # cells of data beyond the course that its splines are fitted over


def course_window(dem: Dem, x_lo: float, x_hi: float, y_lo: float, y_hi: float, origin=(0.0, 0.0)):
    """(cell centres' x, y, heights) of the DEM's window over [x_lo, x_hi] × [y_lo, y_hi]
    (the DEM's frame) with WINDOW_MARGIN cells beyond; raises DemError where the course
    reaches beyond the cell centres or over a cell without data."""
    gx, gy = dem.nodes()
    if x_lo < gx[0] or x_hi > gx[-1] or y_lo < gy[0] or y_hi > gy[-1]:
        raise DemError(f"terrain.origin: the course [{x_lo:g}, {x_hi:g}] × [{y_lo:g}, {y_hi:g}] m "
                       f"(DEM frame, from its south-west corner) reaches beyond {dem.source}'s cell "
                       f"centres [{gx[0]:g}, {gx[-1]:g}] × [{gy[0]:g}, {gy[-1]:g}] m")
    m = WINDOW_MARGIN
    i0, i1 = max(int(np.searchsorted(gx, x_lo)) - m, 0), int(np.searchsorted(gx, x_hi)) + m
    j0, j1 = max(int(np.searchsorted(gy, y_lo)) - m, 0), int(np.searchsorted(gy, y_hi)) + m
    sub = dem.z[j0:j1, i0:i1]
    if not np.all(np.isfinite(sub)):
        j, i = np.argwhere(~np.isfinite(sub))[0]
        raise DemError(f"terrain.dem: {dem.source}: nodata or a non-finite height under the course "
                       f"(cell at x = {gx[i0 + i] - origin[0]:.1f}, y = {gy[j0 + j] - origin[1]:.1f} m)")
    return gx[i0:i1], gy[j0:j1], sub


def dem_heights(dem: Dem, xs: np.ndarray, ys: np.ndarray, origin=(0.0, 0.0), z_scale: float = 1.0) -> np.ndarray:
    """Heights (len(ys), len(xs)) of the DEM at the grid xs × ys of the terrain's frame (the
    frame's origin at the DEM point ``origin``, metres from its south-west corner), by
    bicubic splines through the cell centres of the window the grid needs. Raises DemError
    where the grid reaches beyond the cell centres or over nodata."""
    from scipy.interpolate import RectBivariateSpline
    px, py = np.asarray(xs, float) + origin[0], np.asarray(ys, float) + origin[1]
    gx, gy, sub = course_window(dem, px[0], px[-1], py[0], py[-1], origin)
    spline = RectBivariateSpline(gy, gx, sub, kx=3, ky=3, s=0)
    return z_scale * spline(py, px)


SPLINE_MARGIN = 16    # cells of data beyond a moving window that its splines are fitted over


def window_heights(dem: Dem, xs: np.ndarray, ys: np.ndarray, origin=(0.0, 0.0), z_scale: float = 1.0,
                   margin: int = SPLINE_MARGIN) -> np.ndarray:
    """Heights (len(ys), len(xs)) for a terrain window that moves with the vehicle: as
    :func:`dem_heights`, by a bicubic spline through the cell centres under the window and
    ``margin`` cells beyond it (an interpolating spline's dependence on data k cells away
    falls as 0.27^k: at 16 cells, two windows' heights at a point agree to ~1e-9 of the
    DEM's local relief). Nothing is refused here: points beyond the cell centres take the
    edge's heights, and nodata cells their nearest valid cell's (the route and the area
    around it are checked once, :meth:`Dem.check_valid`)."""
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
    sub = dem.z[j0:j1, i0:i1]
    ok = np.isfinite(sub)
    if not ok.all():
        if not ok.any():
            sub = np.full(sub.shape, float(np.nanmean(dem.z)))
        else:
            from scipy.ndimage import distance_transform_edt
            _, (jj, ii) = distance_transform_edt(~ok, return_indices=True)
            sub = sub[jj, ii]
    spline = RectBivariateSpline(gy[j0:j1], gx[i0:i1], sub, kx=3, ky=3, s=0)
    return z_scale * spline(py, px)
