"""Mobility over a real region (NG-NRMM): ``hemob area SPEC.toml`` (docs/reference/commands.md).

The region's DEM (hemob_mj.inputs.dem) is cut into square terrain units of ``size`` m. Each
unit gets, from a least-squares plane through the DEM's smooth surface sampled inside it,
its slope vector; per heading (``headings`` directions of travel, 0 = east, counter-
clockwise) the grade along the heading (uphill positive) and the side slope across it; the
RMS of the surface about that plane (the DEM's roughness below the unit's scale); and the
majority class of a land-cover or soil raster, if one is given.

``method = "surface"``: full-body runs on a design grid over (grade along, side slope
across) for each class, with the seeds, as ``hemob sweep`` runs them (a go reaches ``goal``
m without being immobilized). P(go), the speed made good and the no-go causes at each
design point are interpolated (bilinear) to every unit and heading; a unit's P(go) is the
mean over its headings. The grid's steps (``grade_step``, ``side_step``) are finer than the
width of the go/no-go transition where traction binds (the quasi-static limits move by
about 0.03 in grade per 0.05 of μ_px across a preset's spread). The surface's error is
measured against ``direct`` runs on ``validate`` held-out units.

Runs are durable and resumable as sweeps are (hemob_mj.apps.sweep's store and Dask loop).
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hemob_mj import __version__
from hemob_mj.apps.area_report import (  # noqa: F401 — class_table, MAIN_LAW and class_runs re-exported
    CAUSES, GRADE_LIMIT, LAWS, MAIN_LAW, class_laws, class_runs, class_table)

TOP_KEYS = {"name", "drivelines", "dem", "dem_key", "rows", "cell", "z_scale", "base", "classes", "units", "runs",
            "region", "vehicle", "route", "ci_raster", "ci_step"}
UNIT_KEYS = {"size", "headings"}
RUN_KEYS = {"method", "seeds", "speed", "goal", "duration", "grade_step", "side_step", "validate"}
RUN_START_X = 5.0              # m, where a design run starts on its plane


class AreaSpecError(ValueError):
    """An area spec that cannot run; the message names the file and field (CLI: exit 2)."""


def _err(where: str, msg: str):
    raise AreaSpecError(f"{where}: {msg}")


@dataclass
class AreaSpec:
    name: str
    drivelines: list[str]
    dem: str
    dem_key: str | None
    cell: object
    z_scale: float
    base: str
    classes: dict | None           # {"raster": path, "map": {value: class dict}}
    size: float
    headings: int
    method: str
    seeds: list[int]
    speed: float
    goal: float
    duration: float
    grade_step: float
    side_step: float
    validate: int
    region: tuple | None           # (x0, y0, x1, y1) m in the DEM's frame
    vehicle: str | None
    route: object = None           # inputs.route.RouteSpec: a route across the DEM, in its frame
    rows: str | None = None        # a bare array's rows: "north-first" (None: the default) or "south-first"
    ci_raster: str | None = None   # a raster of the rating cone index (kPa): NRMM's verdict per unit
    ci_step: float = 50.0          # kPa, without [classes]: the raster's units binned to classes of this step
    source: str = ""
    _dem: object = field(default=None, repr=False)

    def load_dem(self):
        from hemob_mj.inputs.dem import read_dem
        if self._dem is None:
            self._dem = read_dem(self.dem, self.dem_key, self.cell, prefix="", rows=self.rows)
        return self._dem

    def fingerprint(self) -> str:
        """A hash of everything that decides the runs' results (files by their bytes)."""
        def h(p):
            return hashlib.sha256(Path(p).read_bytes()).hexdigest() if p else None
        doc = {"drivelines": self.drivelines, "dem": h(self.dem), "dem_key": self.dem_key, "cell": self.cell,
               **({"rows": self.rows} if self.rows is not None else {}),
               "z_scale": self.z_scale, "base": self.base, "size": self.size, "headings": self.headings,
               "method": self.method, "seeds": self.seeds, "speed": self.speed, "goal": self.goal,
               "duration": self.duration, "grade_step": self.grade_step, "side_step": self.side_step,
               "validate": self.validate, "region": self.region, "vehicle": h(self.vehicle),
               "route": None if self.route is None else [self.route.points.tolist(), self.route.a_lat],
               "classes": None if self.classes is None or self.classes.get("from_ci") else
               {"raster": h(self.classes["raster"]), "map": self.classes["map"]}, "version": __version__,
               **({"ci_raster": h(self.ci_raster), "ci_step": self.ci_step} if self.ci_raster else {})}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:24]


# ------------------------------------------------------------------ loading and validation
def _number(where, x, lo, hi, lo_open=True):
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        _err(where, f"must be a number, got {x!r}")
    if (x <= lo if lo_open else x < lo) or x > hi:
        _err(where, f"{x!r} is outside {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    return float(x)


def _table(raw, key, allowed, w) -> dict:
    t = raw.get(key, {})
    if not isinstance(t, dict):
        _err(f"{w}: {key}", "must be a table")
    extra = set(t) - allowed
    if extra:
        from hemob_mj.inputs.keys import unknown_key
        _err(f"{w}: {key}.{min(extra)}", unknown_key(min(extra), allowed))
    return t


def _class_of(where, v, base) -> dict:
    """A [classes] map entry, checked as a scenario's class is
    (:func:`hemob_mj.inputs.classes.class_entry`): a preset name, a named Bekker–Wong soil, or a
    table of a soil (``soil`` and/or the six Bekker values, docs/reference/files.md [soil]; the
    cone-index law's ci/rci and soil_type; or both: :func:`_law_halves`) or of any of mu_px, k,
    f_r, the base preset giving the rest (an error of a half says DUAL_NOTE). Returns
    ``{"base": preset, and the values given}``."""
    from hemob_mj.inputs.classes import EQ15_KEYS, class_entry
    from hemob_mj.inputs.soil_keys import CONE_KEYS, SOIL_KEYS
    from hemob_mj.physics.soil_scenario import place_soil
    from hemob_mj.physics.soil_catalog import SOILS
    from hemob_mj.physics.terrain import PRESET_NAMES
    if not isinstance(v, (str, dict)) or not v:
        _err(where, "must be a preset name, a named soil or a table of mu_px, k, f_r (or of a soil)")
    given = {"soil": v} if isinstance(v, str) else {k: x for k, x in v.items() if k != "base"}
    try:
        row = class_entry(v if isinstance(v, str) else given, where, PRESET_NAMES, SOILS, partial=True)
        if isinstance(row, str):
            return {"base": row}
        halves = _law_halves(row)
        for half in halves:
            try:
                place_soil(half, f"{where}.", None, "an area class")
            except ValueError as e:
                raise ValueError(f"{e} ({DUAL_NOTE})" if len(halves) == 2 else str(e)) from None
    except ValueError as e:
        raise AreaSpecError(str(e)) from None
    out = {"base": base if isinstance(v, str) else v.get("base", base)}
    if out["base"] not in PRESET_NAMES:
        _err(f"{where}.base", f"{out['base']!r} is not a terrain preset")
    if row.sets_soil():         # the values as given (the spec's fingerprint and the runs' keys hold them)
        return out | {k: given[k] for k in ("soil", *SOIL_KEYS, *CONE_KEYS) if k in given}
    return out | {k: getattr(row, k) for k in EQ15_KEYS if getattr(row, k) is not None}


DUAL_NOTE = "a class with ci/rci beside a Bekker–Wong soil runs under each law, so each must be whole"


def _law_halves(row) -> list:
    """The soils a class's values set, each to be checked as a class of that soil alone: none
    (Eq. 15), its one soil, or both halves where it gives a Bekker–Wong soil and a cone index
    (an area class only: its units run under each law, docs/area-maps.md)."""
    from hemob_mj.inputs.classes import ClassValues
    from hemob_mj.inputs.soil_keys import SOIL_KEYS
    if not row.sets_soil():
        return []
    cone = row.cone_given()
    bekker = {k: getattr(row, k) for k in ("soil", *SOIL_KEYS) if getattr(row, k) is not None}
    if not (cone and bekker):
        return [row]
    return [ClassValues.model_validate(cone), ClassValues.model_validate(bekker)]


def _seeds(where, seeds) -> list[int]:
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if not 1 <= seeds <= 1000:
            _err(where, f"count {seeds} is outside [1, 1000]")
        return list(range(seeds))
    if (isinstance(seeds, list) and seeds and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)
            and len(set(seeds)) == len(seeds) and all(0 <= s < 2**63 for s in seeds)):
        return list(seeds)
    _err(where, "must be a count or a list of distinct non-negative integers")


def load_area_spec(path: str | Path) -> AreaSpec:
    """Read and validate an area spec; every error names ``FILE: field``. Paths in it are
    relative to the spec's folder."""
    from hemob_mj.apps.sweep import spec_header
    from hemob_mj.inputs.classes import class_value
    from hemob_mj.physics.terrain import PRESET_NAMES
    p = Path(path)
    raw, w, name, dl = spec_header(p, AreaSpecError, TOP_KEYS, ["conventional", "non-optimized", "optimized"])

    def file_of(key, v):
        if not isinstance(v, str) or not v:
            _err(f"{w}: {key}", "must be a file name")
        f = (p.parent / v) if not Path(v).is_absolute() else Path(v)
        if not f.is_file():
            _err(f"{w}: {key}", f"{v}: no such file")
        return str(f)

    if "dem" not in raw:
        _err(f"{w}: dem", "required: a GeoTIFF, .npy or .npz of heights")
    dem = file_of("dem", raw["dem"])
    key = raw.get("dem_key")
    if key is not None and not isinstance(key, str):
        _err(f"{w}: dem_key", "must be a string")
    rows = raw.get("rows")
    if rows is not None and rows not in ("north-first", "south-first"):
        _err(f"{w}: rows", f"must be \"north-first\" or \"south-first\", got {rows!r}")
    z_scale = _number(f"{w}: z_scale", raw.get("z_scale", 1.0), 0.0, 100.0)
    base = raw.get("base", "soil")
    if base not in PRESET_NAMES:
        _err(f"{w}: base", f"{base!r} is not one of {', '.join(PRESET_NAMES)}")
    classes = None
    if "classes" in raw:
        ct = _table(raw, "classes", {"raster", "map"}, w)
        if "raster" not in ct or "map" not in ct:
            _err(f"{w}: classes", "needs raster and map")
        if not isinstance(ct["map"], dict) or not ct["map"]:
            _err(f"{w}: classes.map", "must be a table of class value = preset or values")
        cmap = {}
        for k, v in ct["map"].items():
            try:
                kv = class_value(k, f"{w}: classes.map")
            except ValueError as e:
                raise AreaSpecError(str(e)) from None
            cmap[kv] = _class_of(f"{w}: classes.map.{k}", v, base)
        classes = {"raster": file_of("classes.raster", ct["raster"]), "map": cmap}
    ut = _table(raw, "units", UNIT_KEYS, w)
    size = _number(f"{w}: units.size", ut.get("size", 50.0), 5.0, 10000.0)
    headings = ut.get("headings", 8)
    if isinstance(headings, bool) or not isinstance(headings, int) or not 1 <= headings <= 72:
        _err(f"{w}: units.headings", f"must be an integer in [1, 72], got {headings!r}")
    rt = _table(raw, "runs", RUN_KEYS, w)
    method = rt.get("method", "surface")
    if method not in ("surface", "direct"):
        _err(f"{w}: runs.method", f"{method!r} is not surface or direct")
    if "validate" in rt and method == "direct":
        _err(f"{w}: runs.validate", "held-out units measure the surface method's error; direct runs every unit")
    speed = _number(f"{w}: runs.speed", rt.get("speed", 6.0), 0.0, 30.0)
    goal = _number(f"{w}: runs.goal", rt.get("goal", 30.0), 0.0, 2000.0)
    duration = _number(f"{w}: runs.duration", rt.get("duration", round(3.0 * goal / speed + 8.0, 1)), 0.0, 3600.0)
    region = raw.get("region")
    if region is not None:
        if (not isinstance(region, list) or len(region) != 4
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in region)):
            _err(f"{w}: region", "must be [x0, y0, x1, y1] in m of the DEM's frame")
        if region[2] <= region[0] or region[3] <= region[1]:
            _err(f"{w}: region", "needs x1 > x0 and y1 > y0")
        region = tuple(float(v) for v in region)
    vehicle = file_of("vehicle", raw["vehicle"]) if "vehicle" in raw else None
    route = _route_of(raw.get("route"), p, w) if "route" in raw else None
    ci_raster = file_of("ci_raster", raw["ci_raster"]) if "ci_raster" in raw else None
    ci_step = _number(f"{w}: ci_step", raw.get("ci_step", 50.0), 0.0, 1000.0)
    if "ci_step" in raw and (ci_raster is None or classes is not None):
        _err(f"{w}: ci_step", "bins a ci_raster into the runs' classes: it needs ci_raster and no [classes]")
    return AreaSpec(route=route, rows=rows, ci_raster=ci_raster, ci_step=ci_step, name=name, drivelines=list(dl), dem=dem, dem_key=key, cell=raw.get("cell"), z_scale=z_scale,
                    base=base, classes=classes, size=size, headings=headings, method=method,
                    seeds=_seeds(f"{w}: runs.seeds", rt.get("seeds", 3)), speed=speed, goal=goal,
                    duration=duration,
                    grade_step=_number(f"{w}: runs.grade_step", rt.get("grade_step", 0.05), 0.0, 0.5),
                    side_step=_number(f"{w}: runs.side_step", rt.get("side_step", 0.1), 0.0, 0.6),
                    validate=int(_number(f"{w}: runs.validate", rt.get("validate", 6), -1, 10000)),
                    region=region, vehicle=vehicle, source=str(p))


def _route_of(t, p: Path, w: str):
    """The spec's ``[route]`` (as a scenario's: waypoints or a file beside the spec, a_lat),
    in the DEM's frame."""
    from pydantic import ValidationError

    from hemob_mj.inputs.route import RouteSpec
    if not isinstance(t, dict):
        _err(f"{w}: route", "must be a table of waypoints or file, and a_lat")
    try:
        return RouteSpec.model_validate(t, context={"base": p.parent})
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        if err["type"] == "extra_forbidden":
            from hemob_mj.inputs.keys import pydantic_unknown
            msg = pydantic_unknown(RouteSpec, err["loc"])
        else:
            msg = err["msg"].removeprefix("Value error, ")
        _err(f"{w}: route" + (f".{loc}" if loc else ""), msg)


# ------------------------------------------------------------------ terrain units
@dataclass
class Units:
    """The region's terrain units: a (ny, nx) grid of squares of ``size`` m whose south-west
    corner is (x0, y0) in the DEM's frame. Per unit: ``gx``, ``gy`` the plane's slope (dz/dx,
    dz/dy), ``rough`` the RMS about it (m), ``cls`` the class value (-1: none), ``valid``."""
    x0: float
    y0: float
    size: float
    gx: np.ndarray
    gy: np.ndarray
    rough: np.ndarray
    cls: np.ndarray
    valid: np.ndarray
    rci: np.ndarray | None = None      # kPa, the ci_raster's rating cone index per unit (NaN: none)

    @property
    def shape(self):
        return self.gx.shape

    def centres(self):
        ny, nx = self.shape
        return (self.x0 + (np.arange(nx) + 0.5) * self.size, self.y0 + (np.arange(ny) + 0.5) * self.size)

    def slope(self):
        return np.hypot(self.gx, self.gy)

    def along_across(self, headings: int):
        """(grade along, |side slope| across) of each unit and heading: (H, ny, nx) each."""
        th = 2 * np.pi * np.arange(headings) / headings
        c, s = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
        return c * self.gx + s * self.gy, np.abs(-s * self.gx + c * self.gy)


def cut_units(spec: AreaSpec, dem, samples: int = 9) -> Units:
    """The units of the spec's region (the whole DEM by default), each analysed on a
    ``samples`` × ``samples`` grid of the DEM's spline inside it."""
    gx, gy = dem.nodes()            # the splines interpolate between the cell centres
    x0, y0, x1, y1 = spec.region if spec.region is not None else (gx[0], gy[0], gx[-1], gy[-1])
    if x0 < gx[0] or y0 < gy[0] or x1 > gx[-1] + 1e-6 or y1 > gy[-1] + 1e-6:
        _err(f"{Path(spec.source).name}: region", f"[{x0:g}, {y0:g}, {x1:g}, {y1:g}] m reaches off the DEM's "
             f"cell centres ({gx[0]:.6g}..{gx[-1]:.6g} × {gy[0]:.6g}..{gy[-1]:.6g} m)")
    nx, ny = int((x1 - x0) // spec.size), int((y1 - y0) // spec.size)
    if nx < 1 or ny < 1:
        _err(f"{Path(spec.source).name}: units.size", f"{spec.size:g} m is larger than the region ({x1 - x0:.6g} × {y1 - y0:.6g} m)")
    u = (np.arange(samples) + 0.5) / samples * spec.size           # sample offsets inside a unit
    du = u - spec.size / 2
    X, Y = np.meshgrid(du, du)
    A = np.column_stack([np.ones(X.size), X.ravel(), Y.ravel()])
    pinv = np.linalg.pinv(A)
    xs = (x0 + np.arange(nx)[:, None] * spec.size + u[None, :]).ravel()
    ys = (y0 + np.arange(ny)[:, None] * spec.size + u[None, :]).ravel()
    Z = dem.heights(xs, ys, spec.z_scale).reshape(ny, samples, nx, samples).transpose(0, 2, 1, 3)   # (ny, nx, s, s)
    coef = np.einsum("kp,jip->jik", pinv, Z.reshape(ny, nx, -1))
    resid = Z.reshape(ny, nx, -1) - np.einsum("pk,jik->jip", A, coef)
    gx, gy, rough = coef[..., 1], coef[..., 2], np.sqrt(np.mean(resid ** 2, axis=-1))
    gxs, gys = np.meshgrid(xs, ys)
    ok = dem.valid_at(gxs.ravel(), gys.ravel()).reshape(ny, samples, nx, samples).all(axis=(1, 3))
    if not ok.all():            # nodata over the region: refused, naming where (choose another region)
        j, i = np.argwhere(~ok)[0]
        _err(f"{Path(spec.source).name}: dem", f"{Path(spec.dem).name} holds nodata over the region, in the unit at "
             f"({x0 + (i + 0.5) * spec.size:.6g}, {y0 + (j + 0.5) * spec.size:.6g}) m: give a `region` without it")
    from_raster = bool(spec.classes) and spec.classes.get("raster") is not None
    cls = classes_of(spec, dem, x0, y0, nx, ny) if from_raster else np.full((ny, nx), -1)
    rci = cone_index_of(spec, dem, x0, y0, nx, ny) if spec.ci_raster else None
    if rci is not None and not from_raster:
        cls = ci_classes(spec, rci)
    return Units(x0, y0, spec.size, gx, gy, rough, cls, ok & np.isfinite(gx) & np.isfinite(gy), rci)


def ci_classes(spec: AreaSpec, rci: np.ndarray) -> np.ndarray:
    """Without a ``[classes]`` raster, the ``ci_raster`` decides the runs' ground too: each unit's
    RCI rounded to a whole number k of ``ci_step`` (k ≥ 1) makes its class k, a cone-index soil of
    CI k·ci_step on the ``base`` preset (``spec.classes`` is set to that table); a unit without an
    RCI keeps the base preset (class -1)."""
    k = np.where(np.isfinite(rci), np.maximum(np.round(np.nan_to_num(rci) / spec.ci_step), 1.0), -1).astype(np.int64)
    spec.classes = {"raster": None, "from_ci": True,
                    "map": {int(c): {"base": spec.base, "ci": float(c) * spec.ci_step} for c in np.unique(k) if c != -1}}
    return k


def cone_index_of(spec: AreaSpec, dem, x0, y0, nx, ny, samples: int = 5) -> np.ndarray:
    """The rating cone index (kPa) of each unit from the spec's ``ci_raster``: the median of the
    raster's values sampled on a grid inside the unit (as :func:`classes_of` samples; NaN where the
    raster has no data there). A raster that does not cover the region, a GeoTIFF without a CRS
    (or over a DEM without one) and negative or infinite values anywhere in it are refused, naming
    ``ci_raster``."""
    from hemob_mj.inputs.classes import check_values, values_at
    where = f"{Path(spec.source).name}: ci_raster"
    u = (np.arange(samples) + 0.5) / samples * spec.size
    px = (x0 + np.arange(nx)[:, None] * spec.size + u[None, :]).ravel()
    py = (y0 + np.arange(ny)[:, None] * spec.size + u[None, :]).ravel()
    PX, PY = np.meshgrid(px, py)
    try:
        vals = values_at(spec.ci_raster, dem, PX, PY, where, whole=True)
        check_values(spec.ci_raster, where, "cone index (kPa)")
    except ValueError as e:
        raise AreaSpecError(str(e)) from None
    vals = vals.reshape(ny, samples, nx, samples).transpose(0, 2, 1, 3).reshape(ny, nx, -1)
    out = np.full((ny, nx), np.nan)
    has = np.isfinite(vals).any(axis=-1)
    if not has.any():         # all nodata under the region: nothing for NRMM or the runs to take
        raise AreaSpecError(f"{where}: {Path(spec.ci_raster).name} holds no cone index (only nodata) under "
                            f"the region's units")
    out[has] = np.nanmedian(vals[has], axis=-1)
    return out


def classes_of(spec: AreaSpec, dem, x0, y0, nx, ny, samples: int = 5) -> np.ndarray:
    """The majority class of the raster over each unit (sampled on a grid inside it, as a
    scenario's nodes are: :func:`hemob_mj.inputs.classes.classes_at`); a raster that does not
    cover the region is refused."""
    from hemob_mj.inputs.classes import classes_at
    path = Path(spec.classes["raster"])
    u = (np.arange(samples) + 0.5) / samples * spec.size
    px = (x0 + np.arange(nx)[:, None] * spec.size + u[None, :]).ravel()
    py = (y0 + np.arange(ny)[:, None] * spec.size + u[None, :]).ravel()
    PX, PY = np.meshgrid(px, py)
    try:
        vals = classes_at(path, dem, PX, PY, f"{Path(spec.source).name}: classes.raster", whole=True)
    except ValueError as e:
        raise AreaSpecError(str(e)) from None
    vals = vals.reshape(ny, samples, nx, samples).transpose(0, 2, 1, 3).reshape(ny, nx, -1)
    out = np.empty((ny, nx), np.int64)
    for j in range(ny):
        for i in range(nx):
            v, n = np.unique(vals[j, i], return_counts=True)
            out[j, i] = v[np.argmax(n)]
    missing = sorted(set(np.unique(out).tolist()) - set(spec.classes["map"]) - {-1})
    if missing:
        _err(f"{Path(spec.source).name}: classes.map", f"class value {missing[0]} of {path.name} has no mapping")
    return out


# ------------------------------------------------------------------ the design and its runs
def design_levels(spec: AreaSpec, units: Units) -> tuple[np.ndarray, np.ndarray]:
    """The grade and side-slope levels that cover the valid units' headings on the grid
    steps (grades clipped to the scenario's ±0.6)."""
    along, across = units.along_across(spec.headings)
    ok = np.broadcast_to(units.valid, along.shape)
    # to 1e-9 (the DEM's spline fits a plane to about 1e-10): a unit on a level needs no
    # neighbouring level, nor its runs
    a = np.round(np.clip(along[ok], -GRADE_LIMIT, GRADE_LIMIT), 9) if ok.any() else np.zeros(1)
    c = np.round(np.clip(across[ok], 0.0, GRADE_LIMIT), 9) if ok.any() else np.zeros(1)
    g0 = math.floor(a.min() / spec.grade_step) * spec.grade_step
    g1 = math.ceil(a.max() / spec.grade_step) * spec.grade_step
    grades = np.clip(np.round(np.arange(g0, g1 + spec.grade_step / 2, spec.grade_step), 6), -GRADE_LIMIT, GRADE_LIMIT)
    s1 = math.ceil(c.max() / spec.side_step) * spec.side_step
    sides = np.clip(np.round(np.arange(0.0, s1 + spec.side_step / 2, spec.side_step), 6), 0.0, GRADE_LIMIT)
    return np.unique(grades) + 0.0, np.unique(sides) + 0.0     # (+ 0.0: no -0.0 level)


def design_scenario(spec: AreaSpec, cls: dict, grade: float, side: float) -> dict:
    """The scenario of one design point: a plane of the class's terrain with this grade and
    side slope (the preset's isotropic 2D field, as the direct runs have), long enough for the
    goal, driven along a straight route up its grade: a vehicle that slides down the side slope
    leaves its line (``off_route``, a no-go) instead of advancing along x while it slides."""
    length = math.ceil(RUN_START_X + spec.goal + 25.0)
    sc = {"name": f"area-{cls['base']}-g{grade:+.3f}-s{side:.3f}", "base": cls["base"], "grade": float(grade),
          "length": float(length), "start_x": RUN_START_X, "side_slope": float(side), "field": "2d",
          "start_speed": float(spec.speed),
          "route": {"waypoints": [[RUN_START_X, 0.0], [float(length), 0.0]]}}
    vals = {k: v for k, v in cls.items() if k != "base"}      # mu_px, k, f_r, or a soil
    if vals:
        sc["segment"] = [{"x0": 0.0, "x1": float(length), **vals}]
    return sc


def surface_tasks(spec: AreaSpec, units: Units, fp: str) -> list[dict]:
    grades, sides = design_levels(spec, units)
    tasks = []
    for c, cls in class_table(spec, units).items():
        for law, ground in class_runs(cls):           # a class of both laws: each law's runs (its own keys)
            for g in grades:
                for s in sides:
                    sc = design_scenario(spec, ground, g, s)
                    for d in spec.drivelines:
                        for seed in spec.seeds:
                            doc = [fp, "surface", c, float(g), float(s), d, seed, sc] + ([law] if law else [])
                            key = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]
                            tasks.append({"key": key, "kind": "surface", "class": c, "law": law, "grade": float(g),
                                          "side": float(s), "driveline": d, "seed": seed, "scenario": sc,
                                          "protocol": "speed", "speed": spec.speed, "power": 0.0,
                                          "duration": spec.duration, "goal": spec.goal, "vehicle": spec.vehicle,
                                          "controller": None, "log_dir": None})
    return tasks


def cause_of(result: dict) -> str | None:
    """A run's no-go cause (None for a go): the summary's ``no_go_cause`` where it gives one."""
    if result.get("go"):
        return None
    if not str(result.get("status", "")).startswith("ok"):
        return "error"
    c = (result.get("summary") or {}).get("no_go_cause")
    if c in CAUSES:
        return c
    return "traction" if (result.get("summary") or {}).get("immobilized") else "timeout"


@dataclass
class Surface:
    """P(go), its standard error, the speed made good and the no-go causes' shares on the
    design grid, per class and driveline: arrays (len(grades), len(sides))."""
    grades: np.ndarray
    sides: np.ndarray
    p: dict = field(default_factory=dict)        # (class, driveline) → array
    se: dict = field(default_factory=dict)
    v: dict = field(default_factory=dict)
    causes: dict = field(default_factory=dict)   # (class, driveline) → {cause: array}

    def at(self, what: str, c: int, d: str, grade, side):
        """Bilinear interpolation of ``what`` (p, se, v) at points (clipped to the grid)."""
        from scipy.interpolate import RegularGridInterpolator
        tab = getattr(self, what)[(c, d)]
        g = np.clip(grade, self.grades[0], self.grades[-1])
        s = np.clip(side, self.sides[0], self.sides[-1])
        if len(self.grades) == 1 or len(self.sides) == 1:     # a line or a point of design
            if len(self.grades) == 1 and len(self.sides) == 1:
                return np.full(np.shape(g), tab[0, 0])
            if len(self.sides) == 1:
                return np.interp(g, self.grades, tab[:, 0])
            return np.interp(s, self.sides, tab[0, :])
        f = RegularGridInterpolator((self.grades, self.sides), tab)
        return f(np.stack([np.ravel(g), np.ravel(s)], axis=-1)).reshape(np.shape(g))


def build_surface(spec: AreaSpec, tasks: list[dict], results: dict, law: str = MAIN_LAW) -> Surface:
    """The design runs' surface; a class of both laws by its runs under ``law``."""
    grades = np.unique([t["grade"] for t in tasks])
    sides = np.unique([t["side"] for t in tasks])
    S = Surface(grades, sides)
    gi = {g: i for i, g in enumerate(grades)}
    si = {s: i for i, s in enumerate(sides)}
    acc = {}
    for t in tasks:
        if t.get("law") not in (None, law):
            continue
        r = results.get(t["key"])
        if r is None:
            continue
        k = (t["class"], t["driveline"])
        a = acc.setdefault(k, {"n": np.zeros((len(grades), len(sides))), "go": np.zeros((len(grades), len(sides))),
                               "v": np.zeros((len(grades), len(sides))),
                               "c": {c: np.zeros((len(grades), len(sides))) for c in CAUSES}})
        j = (gi[t["grade"]], si[t["side"]])
        a["n"][j] += 1
        a["go"][j] += bool(r.get("go"))
        a["v"][j] += float(r.get("speed_made_good") or 0.0)
        c = cause_of(r)
        if c is not None:
            a["c"][c][j] += 1
    for k, a in acc.items():
        n = np.maximum(a["n"], 1)
        p = a["go"] / n
        S.p[k], S.v[k] = p, a["v"] / n
        # binomial standard error of each point's P(go), Agresti–Coull: two goes and two no-goes
        # added, so that 0 of n and n of n do not read as certain
        pa = (a["go"] + 2) / (n + 4)
        S.se[k] = np.sqrt(pa * (1 - pa) / (n + 4))
        S.causes[k] = {c: v / n for c, v in a["c"].items()}
    return S


@dataclass
class UnitMaps:
    """Per driveline, the units' P(go), its standard error, the speed made good and the share of
    each no-go cause: (ny, nx) arrays (NaN where a unit is not valid). ``laws``: per soil law,
    :func:`law_maps` (units.csv's per-law columns)."""
    p: dict
    se: dict
    v: dict
    causes: dict
    laws: dict = field(default_factory=dict)


def dual_classes(spec: AreaSpec, units: Units) -> list[int]:
    """The classes present whose units run under both laws."""
    return [c for c, cls in class_table(spec, units).items() if len(class_laws(cls)) == 2]


def law_maps(spec: AreaSpec, units: Units, by_law: dict) -> dict:
    """Per law of LAWS, ``by_law[law]`` (the units' maps, a class of both laws by its runs under
    ``law``) with P(go) kept only on the units whose class's ground has that law."""
    out = {}
    for law in LAWS:
        has = np.zeros(units.shape, bool)
        for c, cls in class_table(spec, units).items():
            if law in class_laws(cls):
                has |= units.cls == c
        m = by_law[law]
        out[law] = UnitMaps({d: np.where(has, m.p[d], np.nan) for d in spec.drivelines}, m.se, m.v, m.causes)
    return out


def unit_maps(spec: AreaSpec, units: Units, S: Surface) -> UnitMaps:
    along, across = units.along_across(spec.headings)
    along = np.clip(along, -GRADE_LIMIT, GRADE_LIMIT)
    across = np.clip(across, 0.0, GRADE_LIMIT)
    out = UnitMaps({}, {}, {}, {})
    for d in spec.drivelines:
        P = np.full(units.shape, np.nan)
        SE, V = P.copy(), P.copy()
        C = {c: P.copy() for c in CAUSES}
        for c in class_table(spec, units):
            sel = units.valid & ((units.cls == c) if c != -1 else True)
            if not sel.any() or (c, d) not in S.p:
                continue
            a, s = along[:, sel], across[:, sel]
            P[sel] = S.at("p", c, d, a, s).mean(axis=0)
            SE[sel] = S.at("se", c, d, a, s).mean(axis=0)
            V[sel] = S.at("v", c, d, a, s).mean(axis=0)
            gi = np.abs(S.grades[:, None] - a.ravel()[None, :]).argmin(axis=0)     # nearest point's causes
            si = np.abs(S.sides[:, None] - s.ravel()[None, :]).argmin(axis=0)
            for cause in CAUSES:
                C[cause][sel] = S.causes[(c, d)][cause][gi, si].reshape(a.shape).mean(axis=0)
        out.p[d], out.se[d], out.v[d], out.causes[d] = P, SE, V, C
    return out


EXAMPLE_SPEC = """# hemob area: a 5 km x 5 km part of a real DEM (written by `hemob area --example DIR`)
name = "jacksboro"
drivelines = ["conventional", "non-optimized", "optimized"]
dem = "jacksboro.tif"       # 3 arc-second heights in WGS 84, taken to metres about the centre
base = "soil"
region = [12000.0, 14000.0, 17000.0, 19000.0]   # m east and north of the DEM's south-west corner

[route]                     # a route across it, driven by each driveline and seed: where each stops
waypoints = [[13000.0, 15000.0], [13300.0, 15250.0], [13500.0, 15600.0]]

[units]
size = 50.0
headings = 8

[runs]
method = "surface"
seeds = 3
speed = 6.0
goal = 30.0
"""


def area_dem_notes(spec: AreaSpec) -> list[str]:
    """What ``hemob area``'s console says of the spec's DEM: how its rows were read and,
    where the region's heights go below sea level, that they are taken as ground (as a
    scenario's, hemob_mj.physics.terrain.dem_notes)."""
    from hemob_mj.inputs.dem import DemError
    from hemob_mj.physics.terrain import ROWS_WHY
    try:
        dem = spec.load_dem()
    except DemError:
        return []              # the run's own checks say what is wrong with it
    why = ROWS_WHY[dem.rows_from].replace("[terrain] rows", "rows")
    out = [f"DEM {dem.source}: rows {dem.rows} ({why})"]
    w, h = dem.extent
    x0, y0, x1, y1 = spec.region or (0.0, 0.0, w, h)
    low = dem.lowest(x0, x1, y0, y1)
    if low < 0.0:
        out.append(f"note: the DEM's heights over the region go below sea level (down to {low:.1f} m): they are "
                   f"taken as ground like any other (a sea floor is driven as dry land; no water is modelled)")
    return out


def write_example(folder: str | Path) -> Path:
    """A real DEM and an area spec to try ``hemob area`` on: matplotlib's sample
    ``jacksboro_fault_dem.npz`` (3 arc-second elevations around the Jacksboro fault, Cumberland
    Mountains, Tennessee) as a GeoTIFF in WGS 84, and ``area.toml`` over 5 km x 5 km of it with
    a route across it. Returns the spec's path."""
    import rasterio
    from matplotlib.cbook import get_sample_data
    from rasterio.transform import from_origin
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    d = get_sample_data("jacksboro_fault_dem.npz")
    z = np.asarray(d["elevation"])
    north = max(float(d["ymin"]), float(d["ymax"]))       # row 0 is the north edge
    with rasterio.open(folder / "jacksboro.tif", "w", driver="GTiff", height=z.shape[0], width=z.shape[1],
                       count=1, dtype=str(z.dtype), crs="EPSG:4326",
                       transform=from_origin(float(d["xmin"]), north, float(d["dx"]), float(d["dy"]))) as dst:
        dst.write(z, 1)
        dst.update_tags(source="matplotlib sample data jacksboro_fault_dem.npz")
    (folder / "area.toml").write_text(EXAMPLE_SPEC)
    return folder / "area.toml"
