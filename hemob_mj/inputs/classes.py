"""A land-cover or soil raster and its class table (docs/reference/files.md, ``[terrain.classes]``):
each terrain node takes its class's μ_px, k and f_r, a terrain preset's means or explicit
values, or its class's soil (a named soil or Bekker parameters: the Bekker–Wong law there).
The raster is any grid and CRS: a GeoTIFF is sampled at the nodes through the DEM's CRS
(pyproj), a ``.npy`` must lie on the DEM's own grid (row 0 north, as the DEM)."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hemob_mj.inputs.soil_keys import SoilKeys

NODATA = -1          # a node the raster gives no class: it keeps the scenario's own maps


EQ15_KEYS = ("mu_px", "k", "f_r")


class ClassValues(SoilKeys):
    """A class given by its values: Eq. 15's μ_px, k and f_r, or a soil's keys (:class:`SoilKeys`)."""
    mu_px: float | None = Field(default=None, gt=0.0, le=2.0)
    k: float | None = Field(default=None, gt=0.0)
    f_r: float | None = Field(default=None, ge=0.0, le=0.5)


class ClassesTable(BaseModel):
    """``[terrain.classes]``: ``raster`` and ``map`` (class value → a preset name, a named
    soil or values; each row is checked by :meth:`rows`, naming its key)."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    raster: str = Field(min_length=1, max_length=4096)
    map: dict[str, str | dict] = Field(min_length=1, max_length=1000)

    def rows(self, presets: dict, soils=None) -> dict[int, tuple[float, float, float] | ClassValues]:
        """Class value → (μ_px, k, f_r) of an Eq. 15 class (a preset's name: its mean μ_px, k and
        f_r) or the :class:`ClassValues` of a class that sets a soil (checked by :func:`class_entry`)."""
        out = {}
        for key, val in self.map.items():
            c = class_value(key, "terrain.classes.map")
            row = class_entry(val, f"terrain.classes.map.{key}", presets, soils)
            if isinstance(row, str):
                p = presets[row]
                row = (p.mu_mean, p.k, p.f_r)
            elif not row.sets_soil():
                row = (row.mu_px, row.k, row.f_r)
            out[c] = row
        return out


def class_value(key: str, where: str) -> int:
    """A ``map`` key's class value: ValueError naming ``where.KEY`` where it is not an integer."""
    try:
        return int(key)
    except ValueError:
        raise ValueError(f"{where}.{key}: class values are integers") from None


def class_entry(val, where: str, presets, soils=None, partial: bool = False) -> str | ClassValues:
    """One ``map`` entry, checked: a name of ``presets`` (returned as it is), a named soil of
    ``soils`` (its :class:`ClassValues`) or a table of values (its :class:`ClassValues`: Eq.
    15's mu_px, k and f_r, or a soil, not both; ``partial``: any of mu_px, k, f_r, the others
    a base preset's). ValueError naming ``where[.field]``. ``soils`` None: a name that is not
    a preset is a soil (the scenario was checked)."""
    if isinstance(val, str):
        if val in presets:
            return val
        if soils is None or val in soils:
            return ClassValues(soil=val)
        raise ValueError(f"{where}: unknown terrain {val!r}: it is not a terrain preset "
                         f"({', '.join(presets)}) nor a named soil ({', '.join(soils)})"[:400])
    row = _values(val, where)
    if row.sets_soil():
        if soils is not None and row.soil is not None and row.soil not in soils:
            raise ValueError(f"{where}.soil: unknown soil {row.soil!r}; known: {', '.join(soils)}"[:400])
        both = [q for q in EQ15_KEYS if getattr(row, q) is not None]
        if both:
            raise ValueError(f"{where}.{both[0]}: a class sets a soil or Eq. 15's mu_px, k, f_r, not both")
        return row
    for q in EQ15_KEYS:
        if getattr(row, q) is None and not partial:
            raise ValueError(f"{where}.{q}: required (a class's values are mu_px, k and f_r, or a soil)")
    return row


def _values(val: dict, where: str) -> ClassValues:
    """A class's table of values, checked: ValueError naming ``where.field``."""
    try:
        return ClassValues.model_validate(val)
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(q) for q in err["loc"])
        if err["type"] == "extra_forbidden":
            from hemob_mj.inputs.keys import pydantic_unknown
            msg = pydantic_unknown(ClassValues, err["loc"])
        else:
            msg = err["msg"].removeprefix("Value error, ")
        raise ValueError(f"{where}{'.' + loc if loc else ''}: {msg}") from None


@functools.lru_cache(maxsize=4)
def _raster(path: str, mtime: float, where: str, integers: bool = True):
    """(array, transform, CRS WKT) of a raster file: class values (``integers``; NODATA where it has
    none) or values (floats, NaN where it has none: a cone-index raster's)."""
    p = Path(path)
    if p.suffix.lower() == ".npy":
        try:
            a = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"{where}: {p.name}: cannot be read ({e})") from None
        if not integers:
            if a.ndim != 2 or not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
                raise ValueError(f"{where}: {p.name}: must hold a 2D array of numbers, got "
                                 f"{f'a {a.ndim}D array' if a.ndim != 2 else f'{a.dtype} values'}")
            return np.flipud(a).astype(float), None, None
        integral = np.issubdtype(a.dtype, np.integer) or (
            np.issubdtype(a.dtype, np.floating) and bool(np.all(np.isfinite(a) & (a == np.round(a)))))
        if a.ndim != 2 or not integral:
            got = (f"a {a.ndim}D array" if a.ndim != 2 else "floats with fractions, NaN or inf"
                   if np.issubdtype(a.dtype, np.floating) else f"{a.dtype} values")
            raise ValueError(f"{where}: {p.name}: must hold a 2D array of integers (of an integer type, or "
                             f"whole floats), got {got}")
        return np.flipud(a).astype(np.int64), None, None
    try:
        import rasterio
        with rasterio.open(p) as src:
            band, tr, crs = src.read(1, masked=True), src.transform, src.crs
    except ImportError:
        raise ValueError(f"{where}: {p.name}: a GeoTIFF needs rasterio and pyproj") from None
    except Exception as e:  # noqa: BLE001 — rasterio's errors are many
        raise ValueError(f"{where}: {p.name}: cannot be read ({type(e).__name__}: {e})") from None
    if crs is None:
        raise ValueError(f"{where}: {p.name}: has no CRS (hemob needs one to place it on the DEM)")
    if not integers:
        return np.ma.filled(band.astype(float), np.nan), tr, crs.to_wkt()
    return np.ma.filled(band.astype(np.int64), NODATA), tr, crs.to_wkt()


def _cells(raster, dem, px, py, where: str, integers: bool = True):
    """(array, rows, columns, file name): the raster of the file ``raster`` and the (row, column)
    of its nearest cell at each DEM-frame point (px, py), out of range off the raster. ValueError
    naming ``where`` unless it exists, a ``.npy`` has the DEM's shape, a GeoTIFF's DEM a CRS."""
    p = Path(raster)
    if not p.is_file():
        raise ValueError(f"{where}: {p}: no such file")
    arr, tr, crs = _raster(str(p.resolve()), p.stat().st_mtime, where, integers)
    if tr is None:
        if arr.shape != dem.z.shape:
            raise ValueError(f"{where}: {p.name}: a .npy raster must have the DEM's shape "
                             f"{dem.z.shape}, got {arr.shape}")
        return (arr, np.floor(py / dem.cell_y).astype(np.int64), np.floor(px / dem.cell_x).astype(np.int64),
                p.name)
    if dem.crs is None:
        raise ValueError(f"{where}: {p.name}: a GeoTIFF needs a DEM with a CRS")
    import rasterio.transform
    from pyproj import Transformer
    E, N = dem.to_crs(px, py)
    E, N = Transformer.from_crs(dem.crs, crs, always_xy=True).transform(E, N)
    row, col = rasterio.transform.rowcol(tr, np.ravel(E), np.ravel(N))
    return arr, np.asarray(row).reshape(np.shape(px)), np.asarray(col).reshape(np.shape(px)), p.name


def classes_at(raster, dem, px: np.ndarray, py: np.ndarray, where: str = "terrain.classes.raster",
               whole: bool = False) -> np.ndarray:
    """The class value of the file ``raster`` at the DEM-frame points (px, py), nearest cell:
    NODATA where the raster has none or off the raster (``whole``: a point off it is refused).
    ValueError naming ``where``."""
    arr, j, i, name = _cells(raster, dem, np.asarray(px, float), np.asarray(py, float), where)
    ok = (i >= 0) & (j >= 0) & (i < arr.shape[1]) & (j < arr.shape[0])
    if whole and not ok.all():
        raise ValueError(f"{where}: {name} does not cover the region")
    out = np.full(np.shape(px), NODATA, np.int64)
    out[ok] = arr[j[ok], i[ok]]
    return out


def values_at(raster, dem, px: np.ndarray, py: np.ndarray, where: str, whole: bool = False) -> np.ndarray:
    """As :func:`classes_at`, for a raster of values: NaN where it has no data or off it."""
    arr, j, i, name = _cells(raster, dem, np.asarray(px, float), np.asarray(py, float), where, integers=False)
    ok = (i >= 0) & (j >= 0) & (i < arr.shape[1]) & (j < arr.shape[0])
    if whole and not ok.all():
        raise ValueError(f"{where}: {name} does not cover the region")
    out = np.full(np.shape(px), np.nan)
    out[ok] = arr[j[ok], i[ok]]
    return out


def check_values(raster, where: str, what: str = "value", lo: float = 0.0) -> None:
    """Every value of the file ``raster`` (a values raster, as :func:`values_at` reads it; its cells
    without data aside) is finite and ≥ ``lo``: ValueError naming ``where`` otherwise."""
    p = Path(raster)
    if not p.is_file():
        raise ValueError(f"{where}: {p}: no such file")
    arr = _raster(str(p.resolve()), p.stat().st_mtime, where, False)[0]
    if np.isinf(arr).any():
        raise ValueError(f"{where}: {p.name} holds an infinite {what}")
    if (arr < lo).any():
        raise ValueError(f"{where}: {p.name} holds a {what} below {lo:g} (down to {np.nanmin(arr):g}), "
                         f"where each must be ≥ {lo:g}")


def classes_over(raster, dem, box, where: str = "terrain.classes.raster") -> np.ndarray:
    """The class values of the file ``raster`` over the DEM-frame box (x0, x1, y0, y1), each
    once (NODATA left out): every cell in the bounding box of the raster's cells under the
    box's edges (traced 64 points a side; for a ``.npy``, on the DEM's grid, exactly the cells
    the box touches). ValueError naming ``where``."""
    x0, x1, y0, y1 = box
    u = np.linspace(0.0, 1.0, 64)
    px = np.concatenate([x0 + (x1 - x0) * u, np.full(64, x1), x1 - (x1 - x0) * u, np.full(64, x0)])
    py = np.concatenate([np.full(64, y0), y0 + (y1 - y0) * u, np.full(64, y1), y1 - (y1 - y0) * u])
    arr, r, c, _ = _cells(raster, dem, px, py, where)
    r0, r1 = max(int(r.min()), 0), min(int(r.max()), arr.shape[0] - 1)
    c0, c1 = max(int(c.min()), 0), min(int(c.max()), arr.shape[1] - 1)
    if r0 > r1 or c0 > c1:
        return np.empty(0, np.int64)
    vals = np.unique(arr[r0:r1 + 1, c0:c1 + 1])
    return vals[vals != NODATA]


def check_classes_over(t, dem, box, presets: dict, soils=None) -> None:
    """Every class value of the raster under the DEM-frame ``box`` has a mapping: ValueError
    naming ``terrain.classes.map`` for the first that has none (checked before a run, so that
    a moving window does not meet it on the way)."""
    table = t.rows(presets, soils)
    missing = [int(c) for c in classes_over(t.raster, dem, box) if int(c) not in table]
    if missing:
        raise ValueError(f"terrain.classes.map: class value {missing[0]} of {Path(t.raster).name} has no mapping")


def apply_classes(t, dem, origin, x, y, mu, k, fr, presets: dict):
    """(μ_px, k, f_r) over the nodes x × y with each node's class's values (a node without a
    class keeps its own); ValueError naming ``terrain.classes.map`` for a class value of the
    raster under the nodes that has no mapping."""
    X, Y = np.meshgrid(np.asarray(x, float) + origin[0], np.asarray(y, float) + origin[1])
    cls = classes_at(t.raster, dem, X, Y)
    table = t.rows(presets)
    mu, k, fr = mu.copy(), k.copy(), fr.copy()
    for c in np.unique(cls):
        if c == NODATA:
            continue
        if int(c) not in table:
            raise ValueError(f"terrain.classes.map: class value {int(c)} of {Path(t.raster).name} has no mapping")
        if isinstance(table[int(c)], tuple):      # a soil class keeps the node's own (the law is the soil's)
            sel = cls == c
            mu[sel], k[sel], fr[sel] = table[int(c)]
    return mu, k, fr


def soil_classes_map(t, dem, origin, x, y, index: dict[int, int]) -> np.ndarray:
    """Over the nodes x × y, (ny, nx): ``index[c]`` where the node's class c sets a soil, −1
    elsewhere (the terrain's soil map, :attr:`hemob_mj.physics.terrain.Terrain.soil_patch`)."""
    X, Y = np.meshgrid(np.asarray(x, float) + origin[0], np.asarray(y, float) + origin[1])
    cls = classes_at(t.raster, dem, X, Y)
    out = np.full(cls.shape, -1.0)
    for c, j in index.items():
        out[cls == c] = j
    return out
