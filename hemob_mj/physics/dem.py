"""Real elevation data for a terrain (physics.md §5b, interfaces.md ``[terrain] dem``).

A DEM is read once into a regular grid of heights in metres over x east, y north, its
origin at the south-west corner of the raster (the outer corner of its south-west cell):
``.npy`` (a 2D array) or ``.npz`` (the array ``dem_key``, or its only array), with the
cell size ``cell``; row 0 is the north edge, as in an image or a GeoTIFF. A GeoTIFF is
read through rasterio (an optional dependency: ``pip install 'hemob[dem]'``) with its
transform; a geographic CRS (degrees) is taken to metres about the raster's centre with
pyproj's geodesic (the east and north lengths of one cell there: a local equirectangular
grid, good to the earth's curvature over a few km). Heights are interpolated to the
simulation's grid by bicubic splines (C2), nodata and non-finite cells refused where the
course lies over them.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class DemError(ValueError):
    """A DEM that cannot be used; the message names the file (and the scenario's field)."""


@dataclass(frozen=True)
class Dem:
    """Heights (ny, nx) with row 0 the south edge, node (j, i) at the centre of its cell:
    x = (i + ½)·cell_x, y = (j + ½)·cell_y from the raster's south-west corner; NaN where
    the raster has no data."""
    z: np.ndarray
    cell_x: float
    cell_y: float
    source: str

    @property
    def extent(self) -> tuple[float, float]:
        """(width east, height north) of the raster, m."""
        return self.z.shape[1] * self.cell_x, self.z.shape[0] * self.cell_y


def _array(path: Path, key: str | None) -> np.ndarray:
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as f:
                names = list(f.files)
                if key is None:
                    if len(names) != 1:
                        raise DemError(f"terrain.dem_key: {path.name} holds {len(names)} arrays "
                                       f"({', '.join(names[:8])}); name one")
                    key = names[0]
                if key not in names:
                    raise DemError(f"terrain.dem_key: {path.name} has no array {key!r} "
                                   f"(it has {', '.join(names[:8])})")
                a = f[key]
        else:
            a = np.load(path, allow_pickle=False)
    except DemError:
        raise
    except (OSError, ValueError) as e:
        raise DemError(f"terrain.dem: {path.name}: cannot be read ({e})") from None
    if a.ndim != 2 or min(a.shape) < 4 or not np.issubdtype(a.dtype, np.number):
        raise DemError(f"terrain.dem: {path.name}: must hold a 2D numeric array of at least 4 × 4 "
                       f"cells, got {a.dtype} {a.shape}")
    return a.astype(float)


def _geotiff(path: Path) -> tuple[np.ndarray, float, float]:
    try:
        import rasterio
    except ImportError:
        raise DemError(f"terrain.dem: {path.name}: reading a GeoTIFF needs rasterio and pyproj "
                       f"(pip install 'hemob[dem]')") from None
    try:
        with rasterio.open(path) as src:
            z = src.read(1, masked=True).astype(float).filled(np.nan)
            t, crs = src.transform, src.crs
    except rasterio.errors.RasterioError as e:
        raise DemError(f"terrain.dem: {path.name}: cannot be read ({e})") from None
    if crs is None:
        raise DemError(f"terrain.dem: {path.name}: has no CRS (hemob needs one to take it to metres)")
    if t.b != 0.0 or t.d != 0.0 or t.a <= 0.0 or t.e >= 0.0:
        raise DemError(f"terrain.dem: {path.name}: a rotated or flipped raster is not supported "
                       f"(transform {tuple(t)[:6]})")
    if z.ndim != 2 or min(z.shape) < 4:
        raise DemError(f"terrain.dem: {path.name}: needs at least 4 × 4 cells, got {z.shape}")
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
    return z, float(cx), float(cy)


@functools.lru_cache(maxsize=8)
def _read(path: str, mtime: float, key: str | None, cell: float | None) -> Dem:
    p = Path(path)
    if p.suffix.lower() in (".tif", ".tiff"):
        if cell is not None:
            raise DemError("terrain.cell: a GeoTIFF gives its cell size itself (its transform); leave cell out")
        z, cx, cy = _geotiff(p)
    elif p.suffix.lower() in (".npy", ".npz"):
        if cell is None:
            raise DemError(f"terrain.cell: required for {p.suffix} (m per DEM cell)")
        z, cx, cy = _array(p, key), cell, cell
    else:
        raise DemError(f"terrain.dem: {p.name}: not a .tif, .tiff, .npy or .npz file")
    z = np.where(np.isfinite(z), z, np.nan)[::-1].copy()        # row 0: the south edge
    z.flags.writeable = False
    return Dem(z, cx, cy, p.name)


def read_dem(path: str | Path, key: str | None = None, cell: float | None = None) -> Dem:
    """The DEM at ``path`` (read once while the file is unchanged)."""
    p = Path(path)
    if not p.is_file():
        raise DemError(f"terrain.dem: {p}: no such file")
    return _read(str(p.resolve()), p.stat().st_mtime, key, cell)


WINDOW_MARGIN = 4     # cells of data beyond the course that its splines are fitted over


def course_window(dem: Dem, x_lo: float, x_hi: float, y_lo: float, y_hi: float, origin=(0.0, 0.0)):
    """(cell centres' x, y, heights) of the DEM's window over [x_lo, x_hi] × [y_lo, y_hi]
    (the DEM's frame) with WINDOW_MARGIN cells beyond; raises DemError where the course
    reaches beyond the cell centres or over a cell without data."""
    gx = (np.arange(dem.z.shape[1]) + 0.5) * dem.cell_x
    gy = (np.arange(dem.z.shape[0]) + 0.5) * dem.cell_y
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
    bicubic splines through the cell centres (scipy's RectBivariateSpline: C2). Raises
    DemError where the grid reaches beyond the cell centres or over nodata."""
    from scipy.interpolate import RectBivariateSpline
    px, py = np.asarray(xs, float) + origin[0], np.asarray(ys, float) + origin[1]
    gx, gy, sub = course_window(dem, px[0], px[-1], py[0], py[-1], origin)
    spline = RectBivariateSpline(gy, gx, sub, kx=3, ky=3, s=0)
    return z_scale * spline(py, px)
