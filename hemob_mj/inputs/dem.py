"""Real elevation data: a DEM read from a GeoTIFF (rasterio, with its CRS) or from a numpy
array (.npy, or .npz with a key), in the terrain's frame: x east, y north, z up, metres, the
origin at the raster's south-west corner.

A geographic raster (degrees) is projected to metres about its centre (pyproj: an azimuthal
equidistant projection, whose distances from the centre are true; over a few tens of km the
scale error elsewhere is below 1e-4) and resampled to square cells of the raster's own
metric size at its centre. Heights between the nodes come from a bicubic spline
(:meth:`Dem.spline`, C2), so that the terrain the vehicle drives is smooth at any
resolution. nodata and non-finite heights are kept as a mask (:attr:`Dem.valid`): a query
that needs them names the file and field.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class DemError(ValueError):
    """A DEM that cannot be used; the message names the file and field (CLI: exit 2)."""


@dataclass
class Dem:
    """Heights on a regular grid in the terrain's frame.

    ``z[j, i]`` is the height (m) at x = i·dx, y = j·dy (row 0 the south edge). ``crs`` is the
    projected CRS (WKT) the frame lies in, with the frame's origin at ``origin_crs`` (its
    easting and northing), or None for a bare array. ``valid`` marks finite data nodes."""
    z: np.ndarray
    dx: float
    dy: float
    path: str
    field_name: str = "dem"
    crs: str | None = None
    origin_crs: tuple[float, float] = (0.0, 0.0)
    valid: np.ndarray = field(default=None)
    _spline: object = field(default=None, repr=False)

    def __post_init__(self):
        self.z = np.asarray(self.z, dtype=float)
        if self.valid is None:
            self.valid = np.isfinite(self.z)

    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape

    @property
    def extent(self) -> tuple[float, float]:
        """(width along x, height along y) in m, node to node."""
        ny, nx = self.z.shape
        return (nx - 1) * self.dx, (ny - 1) * self.dy

    def name(self) -> str:
        return Path(self.path).name

    def spline(self):
        """The bicubic spline of the heights (scipy RectBivariateSpline over y, x); nodata
        nodes take their nearest valid node's height, so that the spline stays finite near
        them (queries there are refused by :meth:`check_valid`)."""
        if self._spline is None:
            from scipy.interpolate import RectBivariateSpline
            z = self.z
            if not self.valid.all():
                from scipy.ndimage import distance_transform_edt
                _, (jj, ii) = distance_transform_edt(~self.valid, return_indices=True)
                z = z[jj, ii]
            ny, nx = z.shape
            self._spline = RectBivariateSpline(np.arange(ny) * self.dy, np.arange(nx) * self.dx, z,
                                               kx=3, ky=3, s=0)
        return self._spline

    def heights(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Heights on the grid ``xs`` × ``ys`` (1-D, increasing): a (len(ys), len(xs)) array."""
        return self.spline()(np.asarray(ys, float), np.asarray(xs, float), grid=True)

    def at(self, x, y, dx: int = 0, dy: int = 0) -> np.ndarray:
        """Heights (or their derivatives of order dx in x and dy in y) at points."""
        return self.spline()(np.asarray(y, float), np.asarray(x, float), dx=dy, dy=dx, grid=False)

    def inside(self, x, y, margin: float = 0.0) -> np.ndarray:
        w, h = self.extent
        x, y = np.asarray(x, float), np.asarray(y, float)
        return (x >= margin) & (x <= w - margin) & (y >= margin) & (y <= h - margin)

    def valid_at(self, x, y) -> np.ndarray:
        """Whether the data nodes around each point (the spline's 4 × 4 support) are valid."""
        x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        ny, nx = self.z.shape
        ok = self.inside(x, y)
        i = np.clip(np.floor(x / self.dx).astype(int), 0, nx - 1)
        j = np.clip(np.floor(y / self.dy).astype(int), 0, ny - 1)
        for dj in (-1, 0, 1, 2):
            for di in (-1, 0, 1, 2):
                ok &= self.valid[np.clip(j + dj, 0, ny - 1), np.clip(i + di, 0, nx - 1)]
        return ok

    def check_valid(self, x, y, what: str) -> None:
        """DemError naming the file and ``what`` where a point lies off the raster or on nodata."""
        x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        off = ~self.inside(x, y)
        if off.any():
            k = int(np.argmax(off))
            w, h = self.extent
            raise DemError(f"{what}: ({x[k]:.6g}, {y[k]:.6g}) m lies off the DEM {self.name()} "
                           f"(0..{w:.6g} m east, 0..{h:.6g} m north)")
        bad = ~self.valid_at(x, y)
        if bad.any():
            k = int(np.argmax(bad))
            raise DemError(f"{what}: the DEM {self.name()} holds nodata or non-finite heights at "
                           f"({x[k]:.6g}, {y[k]:.6g}) m")


def load_dem(path: str | Path, key: str | None = None, cell=None, z_scale: float = 1.0,
             field_name: str = "dem") -> Dem:
    """A DEM from a GeoTIFF (.tif/.tiff), .npy or .npz (``key``, default ``elevation`` or the
    only array; ``cell`` m per cell, one number or [dx, dy], for arrays). An array's row 0 is
    its north edge, as in a GeoTIFF or an image. ``field_name`` names the input in errors
    (e.g. ``terrain.dem``)."""
    p = Path(path)
    f = field_name
    if not p.is_file():
        raise DemError(f"{f}: {p}: no such file")
    if not (isinstance(z_scale, (int, float)) and np.isfinite(z_scale) and z_scale > 0):
        raise DemError(f"{f}: z_scale must be a positive number, got {z_scale!r}")
    suffix = p.suffix.lower()
    if suffix in (".tif", ".tiff"):
        if cell is not None:
            raise DemError(f"{f}: {p.name}: cell is given by the GeoTIFF's transform; leave it out")
        d = _read_geotiff(p, f)
    elif suffix in (".npy", ".npz"):
        d = _read_array(p, key, cell, f)
    else:
        raise DemError(f"{f}: {p.name}: not a GeoTIFF (.tif), .npy or .npz file")
    d.z = d.z * float(z_scale)
    if not d.valid.any():
        raise DemError(f"{f}: {p.name} holds no finite height")
    return d


def _cells(cell, f: str, name: str) -> tuple[float, float]:
    if cell is None:
        raise DemError(f"{f}.cell: {name} is a bare array: give its cell size in m")
    vals = [cell, cell] if isinstance(cell, (int, float)) and not isinstance(cell, bool) else cell
    try:
        dx, dy = (float(v) for v in vals)
    except (TypeError, ValueError):
        raise DemError(f"{f}.cell: must be a number or [dx, dy] in m, got {cell!r}") from None
    if not (np.isfinite(dx) and np.isfinite(dy) and dx > 0 and dy > 0):
        raise DemError(f"{f}.cell: must be positive, got {cell!r}")
    return dx, dy


def _read_array(p: Path, key, cell, f: str) -> Dem:
    try:
        if p.suffix.lower() == ".npz":
            with np.load(p, allow_pickle=False) as npz:
                names = list(npz.files)
                k = key or ("elevation" if "elevation" in names else (names[0] if len(names) == 1 else None))
                if k is None or k not in names:
                    raise DemError(f"{f}_key: {p.name} holds {names}; name the heights' array "
                                   f"(dem_key)" if key is None else f"{f}_key: {p.name} has no array {key!r} ({names})")
                z = np.array(npz[k])
        else:
            if key is not None:
                raise DemError(f"{f}_key: {p.name} is a .npy file (one array): leave dem_key out")
            z = np.load(p, allow_pickle=False)
    except DemError:
        raise
    except Exception as e:  # noqa: BLE001 — any reader failure is bad input
        raise DemError(f"{f}: {p.name} cannot be read: {type(e).__name__}: {e}") from None
    if z.ndim != 2 or min(z.shape) < 4 or not np.issubdtype(z.dtype, np.number):
        raise DemError(f"{f}: {p.name}: heights must be a 2-D numeric array of at least 4 × 4, "
                       f"got shape {z.shape} of {z.dtype}")
    dx, dy = _cells(cell, f, p.name)
    return Dem(np.flipud(z.astype(float)), dx, dy, str(p), f)


def _read_geotiff(p: Path, f: str) -> Dem:
    try:
        import rasterio
    except ImportError:     # a default dependency; say what is missing if it was left out
        raise DemError(f"{f}: reading {p.name} needs rasterio (pip install rasterio pyproj)") from None
    try:
        with rasterio.open(p) as src:
            band = src.read(1, masked=True)
            crs, tr = src.crs, src.transform
    except Exception as e:  # noqa: BLE001
        raise DemError(f"{f}: {p.name} cannot be read: {type(e).__name__}: {e}") from None
    if crs is None:
        raise DemError(f"{f}: {p.name} has no CRS: its cells cannot be put in metres")
    if tr.b != 0 or tr.d != 0 or tr.a <= 0 or tr.e >= 0:
        raise DemError(f"{f}: {p.name}: only north-up rasters are read (its transform is {tuple(tr)[:6]})")
    z = np.ma.filled(band.astype(float), np.nan)
    if min(z.shape) < 4:
        raise DemError(f"{f}: {p.name}: at least 4 × 4 cells are needed, got {z.shape}")
    z = np.flipud(z)                          # row 0 south
    west, south = tr.c, tr.f + tr.e * z.shape[0]
    if crs.is_geographic:
        return _project(z, tr.a, -tr.e, west, south, crs, p, f)
    unit = crs.linear_units_factor[1] if crs.linear_units_factor else 1.0
    # node (0, 0) at the centre of the south-west cell
    return Dem(z, tr.a * unit, -tr.e * unit, str(p), f, crs=crs.to_wkt(),
               origin_crs=(west + tr.a / 2, south - tr.e / 2))


def _project(z, dlon, dlat, west, south, crs, p: Path, f: str) -> Dem:
    """A geographic raster resampled onto square metric cells of an azimuthal equidistant
    projection about its centre (bicubic on the degrees grid)."""
    from pyproj import CRS, Transformer
    from scipy.interpolate import RectBivariateSpline
    ny, nx = z.shape
    lon = west + dlon * (np.arange(nx) + 0.5)
    lat = south + dlat * (np.arange(ny) + 0.5)
    lon0, lat0 = float(lon.mean()), float(lat.mean())
    aeqd = CRS.from_proj4(f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m")
    fwd = Transformer.from_crs(crs, aeqd, always_xy=True)
    inv = Transformer.from_crs(aeqd, crs, always_xy=True)
    ex, ey = fwd.transform(*np.meshgrid(lon[[0, -1]], lat[[0, -1]]))
    x_lo, x_hi = float(np.max(ex[:, 0])), float(np.min(ex[:, 1]))   # the inscribed rectangle
    y_lo, y_hi = float(np.max(ey[0, :])), float(np.min(ey[1, :]))
    mx, my = fwd.transform([lon0, lon0 + dlon, lon0], [lat0, lat0, lat0 + dlat])
    cell = float(min(np.hypot(mx[1] - mx[0], my[1] - my[0]), np.hypot(mx[2] - mx[0], my[2] - my[0])))
    xs = np.arange(x_lo, x_hi + 1e-9, cell)
    ys = np.arange(y_lo, y_hi + 1e-9, cell)
    gx, gy = np.meshgrid(xs, ys)
    glon, glat = inv.transform(gx, gy)
    valid = np.isfinite(z)
    filled = z
    if not valid.all():
        from scipy.ndimage import distance_transform_edt
        _, (jj, ii) = distance_transform_edt(~valid, return_indices=True)
        filled = z[jj, ii]
    fi = (glon - lon[0]) / dlon                # fractional indices on the degrees grid
    fj = (glat - lat[0]) / dlat
    spl = RectBivariateSpline(np.arange(ny), np.arange(nx), filled, kx=3, ky=3, s=0)
    zz = spl(fj.ravel(), fi.ravel(), grid=False).reshape(gx.shape)
    near_bad = np.zeros_like(zz, dtype=bool)
    if not valid.all():
        j0 = np.clip(np.floor(fj).astype(int), 0, ny - 1)
        i0 = np.clip(np.floor(fi).astype(int), 0, nx - 1)
        for dj in (0, 1):
            for di in (0, 1):
                near_bad |= ~valid[np.clip(j0 + dj, 0, ny - 1), np.clip(i0 + di, 0, nx - 1)]
    zz[near_bad] = np.nan
    return Dem(zz, cell, cell, str(p), f, crs=aeqd.to_wkt(), origin_crs=(x_lo, y_lo))
