"""A land-cover or soil raster and its class table (interfaces.md ``[terrain.classes]``):
each terrain node takes its class's μ_px, k and f_r, a terrain preset's means or explicit
values. The raster is any grid and CRS: a GeoTIFF is sampled at the nodes through the
DEM's CRS (pyproj), a ``.npy`` must lie on the DEM's own grid (row 0 north, as the DEM)."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

NODATA = -1          # a node the raster gives no class: it keeps the scenario's own maps


class ClassValues(BaseModel):
    """A class given by its values."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    mu_px: float = Field(gt=0.0, le=2.0)
    k: float = Field(gt=0.0)
    f_r: float = Field(ge=0.0, le=0.5)


class ClassesTable(BaseModel):
    """``[terrain.classes]``: ``raster`` and ``map`` (class value → a preset name or values)."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    raster: str = Field(min_length=1, max_length=4096)
    map: dict[str, str | ClassValues] = Field(min_length=1, max_length=1000)

    def table(self, presets: dict) -> dict[int, tuple[float, float, float]]:
        """Class value → (μ_px, k, f_r) (a name: the preset's mean μ_px, its k and f_r, of
        ``presets``); ValueError naming ``terrain.classes.map`` where a key is not an
        integer or a name is not a preset."""
        out = {}
        for key, val in self.map.items():
            try:
                c = int(key)
            except ValueError:
                raise ValueError(f"terrain.classes.map: {key!r} is not an integer class value") from None
            if isinstance(val, str):
                if val not in presets:
                    raise ValueError(f"terrain.classes.map.{key}: unknown terrain {val!r}; known: "
                                     f"{', '.join(presets)}")
                p = presets[val]
                out[c] = (p.mu_mean, p.k, p.f_r)
            else:
                out[c] = (val.mu_px, val.k, val.f_r)
        return out


@functools.lru_cache(maxsize=4)
def _raster(path: str, mtime: float):
    p = Path(path)
    if p.suffix.lower() == ".npy":
        try:
            a = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ValueError(f"terrain.classes.raster: {p.name}: cannot be read ({e})") from None
        if a.ndim != 2 or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"terrain.classes.raster: {p.name}: must hold a 2D integer array, got {a.dtype} {a.shape}")
        return np.flipud(a).astype(np.int64), None, None
    try:
        import rasterio
        with rasterio.open(p) as src:
            band, tr, crs = src.read(1, masked=True), src.transform, src.crs
    except ImportError:
        raise ValueError(f"terrain.classes.raster: {p.name}: a GeoTIFF needs rasterio and pyproj") from None
    except Exception as e:  # noqa: BLE001 — rasterio's errors are many
        raise ValueError(f"terrain.classes.raster: {p.name}: cannot be read ({type(e).__name__}: {e})") from None
    if crs is None:
        raise ValueError(f"terrain.classes.raster: {p.name}: has no CRS (hemob needs one to place it on the DEM)")
    return np.ma.filled(band.astype(np.int64), NODATA), tr, crs.to_wkt()


def classes_at(t, dem, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """The class value (NODATA where none) at the DEM-frame points (px, py), nearest cell."""
    p = Path(t.raster)
    if not p.is_file():
        raise ValueError(f"terrain.classes.raster: {p}: no such file")
    arr, tr, crs = _raster(str(p.resolve()), p.stat().st_mtime)
    if tr is None:
        if arr.shape != dem.z.shape:
            raise ValueError(f"terrain.classes.raster: {p.name}: a .npy raster must have the DEM's shape "
                             f"{dem.z.shape}, got {arr.shape}")
        i = np.floor(px / dem.cell_x).astype(np.int64)
        j = np.floor(py / dem.cell_y).astype(np.int64)
    else:
        if dem.crs is None:
            raise ValueError(f"terrain.classes.raster: {p.name}: a GeoTIFF needs a DEM with a CRS")
        import rasterio.transform
        from pyproj import Transformer
        E, N = dem.to_crs(px, py)
        E, N = Transformer.from_crs(dem.crs, crs, always_xy=True).transform(E, N)
        row, col = rasterio.transform.rowcol(tr, np.ravel(E), np.ravel(N))
        j, i = np.asarray(row).reshape(np.shape(px)), np.asarray(col).reshape(np.shape(px))
    ok = (i >= 0) & (j >= 0) & (i < arr.shape[1]) & (j < arr.shape[0])
    out = np.full(np.shape(px), NODATA, np.int64)
    out[ok] = arr[j[ok], i[ok]]
    return out


def apply_classes(t, dem, origin, x, y, mu, k, fr, presets: dict):
    """(μ_px, k, f_r) over the nodes x × y with each node's class's values (a node without a
    class keeps its own); ValueError naming ``terrain.classes.map`` for a class value of the
    raster under the nodes that has no mapping."""
    X, Y = np.meshgrid(np.asarray(x, float) + origin[0], np.asarray(y, float) + origin[1])
    cls = classes_at(t, dem, X, Y)
    table = t.table(presets)
    mu, k, fr = mu.copy(), k.copy(), fr.copy()
    for c in np.unique(cls):
        if c == NODATA:
            continue
        if int(c) not in table:
            raise ValueError(f"terrain.classes.map: class value {int(c)} of {Path(t.raster).name} has no mapping")
        sel = cls == c
        mu[sel], k[sel], fr[sel] = table[int(c)]
    return mu, k, fr
