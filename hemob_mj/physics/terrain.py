"""Terrain: a heightfield plus co-registered μ_px, k and f_r maps (docs/reference/model.md, terrain),
and the scenario file that describes it. It answers queries (height, slope, μ_px, k, f_r at
points) and knows nothing of tires. Two tracks (left y = +track/2, right y = −track/2) carry
independently drawn profiles along x, blended smoothly across y. Everything is drawn from one seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from hemob_mj.inputs.keys import pydantic_unknown
from hemob_mj.inputs.classes import ClassesTable
from hemob_mj.inputs.route import RouteSpec
from hemob_mj.inputs.soil_keys import BekkerValues, SoilKeys
from hemob_mj.physics.terrain_fields import (drop_discs, drop_mask, grade_heights,  # noqa: F401
                                            ou_profile, random_field_2d, smooth_profile, smoothstep)
from hemob_mj.physics.terrain_window import WINDOW, WINDOW_MARGIN, WindowMixin  # noqa: F401

PRESET_NAMES = ("soil", "meadow", "asphalt")


@dataclass(frozen=True)
class Preset:
    """Statistics of one terrain class (docs/reference/model.md, terrain)."""
    mu_mean: float
    mu_sigma: float
    mu_corr_length: float     # m
    drops_per_100m: float
    drop_depth: float         # added to μ_px inside a drop patch
    drop_length: tuple[float, float]  # m, uniform range
    k: float
    f_r: float
    height_rms: float         # m
    height_corr_length: float  # m


PRESETS: dict[str, Preset] = {
    "soil": Preset(0.55, 0.07, 4.0, 6.0, -0.30, (0.5, 3.0), 7.5, 0.12, 0.03, 1.5),
    "meadow": Preset(0.65, 0.05, 6.0, 3.0, -0.20, (0.5, 3.0), 10.0, 0.06, 0.02, 2.0),
    "asphalt": Preset(0.85, 0.03, 10.0, 1.0, -0.10, (0.5, 2.0), 20.0, 0.015, 0.003, 3.0),
}

MU_CLIP = (0.05, 1.2)
DROP_F_R_GAIN = 0.30          # drops in μ come with +30 % f_r
F_R_MU_SENSITIVITY = 0.5      # f_r·(1 − 0.5·(μ_smooth − μ̄)/μ̄): softer where grip is lower
TRACK_HALF_WIDTH = 0.30       # m, each track ≈ 0.6 m wide
MAX_CELLS = 4e7               # a terrain grid held whole; beyond it a route's terrain is a moving window
COURSE_CELLS = 2e6            # a straight course's grid held whole; beyond it a moving window (bounded memory)


# ---------------------------------------------------------------- scenario file
class Segment(SoilKeys):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    soil_place: ClassVar[str] = "segment"
    track: Literal["left", "right", "both"] = "both"
    x0: float
    x1: float
    mu_px: float | None = Field(default=None, gt=0.0, le=2.0)
    k: float | None = Field(default=None, gt=0.0)
    f_r: float | None = Field(default=None, ge=0.0, le=0.5)
    # soil, n, k_c, k_phi, c, phi, K (SoilKeys): a soil on the segment (Bekker–Wong)
    grade: float | None = Field(default=None, ge=-0.6, le=0.6)   # rise over run along +x here (a ramp)

    @model_validator(mode="after")
    def _order(self):
        if self.x1 <= self.x0:
            raise ValueError(f"x1 must be greater than x0 (got x0={self.x0}, x1={self.x1})")
        return self


SHAPE_KEYS = {"rectangle": ("x0", "x1", "y0", "y1"), "circle": ("x", "y", "r"), "polygon": ("points",)}
PATCH_VALUES = ("mu_px", "k", "f_r", "dz", "soil")


class Patch(SoilKeys):
    """A ``[[patch]]`` table: a shape over x–y and the values it sets there (docs/reference/files.md);
    a soil by ``soil`` and/or n, k_c, k_phi, c, phi, K (:class:`SoilKeys`)."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    soil_place: ClassVar[str] = "patch"
    shape: Literal["rectangle", "circle", "polygon"]
    x0: float | None = None
    x1: float | None = None
    y0: float | None = None
    y1: float | None = None
    x: float | None = None
    y: float | None = None
    r: float | None = Field(default=None, gt=0.0)
    points: list[list[float]] | None = Field(default=None, min_length=3, max_length=10000)
    mu_px: float | None = Field(default=None, gt=0.0, le=2.0)
    k: float | None = Field(default=None, gt=0.0)
    f_r: float | None = Field(default=None, ge=0.0, le=0.5)
    dz: float | None = Field(default=None, ge=-10.0, le=10.0)     # m, a height offset

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the shape."""
        if self.shape == "rectangle":
            return self.x0, self.x1, self.y0, self.y1
        if self.shape == "circle":
            return self.x - self.r, self.x + self.r, self.y - self.r, self.y + self.r
        pts = np.asarray(self.points, float)
        return pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max()

    def check(self, i: int) -> None:
        """The checks a field's range cannot say; raises ValueError naming ``patch[i].key``."""
        w = f"patch[{i}]"
        need = SHAPE_KEYS[self.shape]
        for key in need:
            if getattr(self, key) is None:
                raise ValueError(f"{w}.{key}: required for a {self.shape} ({', '.join(need)})")
        for key in sum(SHAPE_KEYS.values(), ()):
            if key not in need and getattr(self, key) is not None:
                raise ValueError(f"{w}.{key}: not a key of a {self.shape} (it takes {', '.join(need)})")
        if self.shape == "rectangle":
            for lo, hi in (("x0", "x1"), ("y0", "y1")):
                if getattr(self, hi) <= getattr(self, lo):
                    raise ValueError(f"{w}.{hi}: must be greater than {lo} (got {lo}={getattr(self, lo):g}, "
                                     f"{hi}={getattr(self, hi):g})")
        if self.shape == "polygon":
            for j, pt in enumerate(self.points):
                if len(pt) != 2:
                    raise ValueError(f"{w}.points[{j}]: a point is [x, y], got {len(pt)} numbers")
            pts = np.asarray(self.points, float)
            area = 0.5 * abs(np.dot(pts[:, 0], np.roll(pts[:, 1], -1)) - np.dot(pts[:, 1], np.roll(pts[:, 0], -1)))
            if area <= 0.0:
                raise ValueError(f"{w}.points: the polygon encloses no area (fewer than 3 distinct, "
                                 f"non-collinear points)")
        if all(getattr(self, key) is None for key in PATCH_VALUES) and not self.sets_soil():
            raise ValueError(f"{w}: sets none of {', '.join(PATCH_VALUES)} (or a soil's values)")

    def inside(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Whether each point (X, Y) lies in the shape (a polygon: the even–odd rule)."""
        if self.shape == "rectangle":
            return (X >= self.x0) & (X <= self.x1) & (Y >= self.y0) & (Y <= self.y1)
        if self.shape == "circle":
            return (X - self.x) ** 2 + (Y - self.y) ** 2 <= self.r * self.r
        pts = np.asarray(self.points, float)
        out = np.zeros(X.shape, bool)
        for (xa, ya), (xb, yb) in zip(pts, np.roll(pts, -1, axis=0)):
            crosses = (ya > Y) != (yb > Y)
            with np.errstate(divide="ignore", invalid="ignore"):
                xi = xa + (Y - ya) * (xb - xa) / (yb - ya)
            out ^= crosses & (X < xi)
        return out


class DemTable(BaseModel):
    """The ``[terrain]`` table: real elevation data (hemob_mj.inputs.dem). ``origin`` is the
    course's (0, 0) in the DEM's frame (m from its south-west corner); after the scenario is
    read it holds the place chosen (from ``origin_lonlat``, or the default:
    :func:`hemob_mj.inputs.dem.default_origin`), and ``origin_from`` says how it was chosen."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    dem: str = Field(min_length=1, max_length=4096)
    dem_key: str | None = Field(default=None, min_length=1)
    cell: float | None = Field(default=None, gt=0.0, le=10000.0)
    z_scale: float = Field(default=1.0, gt=0.0, le=100.0)
    origin: list[float] | None = Field(default=None, min_length=2, max_length=2)
    origin_lonlat: list[float] | None = Field(default=None, min_length=2, max_length=2)
    rows: Literal["north-first", "south-first"] | None = None
    classes: ClassesTable | None = None     # [terrain.classes]: a land-cover or soil raster
    _origin_from: str = PrivateAttr(default="origin")
    _read: tuple | None = PrivateAttr(default=None)

    def read(self):
        """The DEM, read once per table (a run does not go back to the file, which may be gone by
        its end)."""
        from hemob_mj.inputs.dem import read_dem
        key = (str(self.dem), self.dem_key, self.cell, self.rows)
        if self._read is None or self._read[0] != key:
            self._read = (key, read_dem(self.dem, self.dem_key, self.cell, rows=self.rows))
        return self._read[1]

    @property
    def origin_from(self) -> str:
        """How ``origin`` was chosen: ``origin``, ``origin_lonlat = [lon, lat]``, ``the DEM's
        centre``, ``the course's middle at the DEM's centre`` or ``the route's start``."""
        return self._origin_from

    def place(self, route, length: float):
        """``origin`` resolved on the DEM (from ``origin_lonlat``, or the default); ``origin_lonlat``
        then None, so that the table dumped reads back to the same place. ValueError naming the key."""
        from hemob_mj.inputs.dem import default_origin
        if self.origin is not None and self.origin_lonlat is not None:
            raise ValueError("terrain.origin_lonlat: give either origin (m) or origin_lonlat (degrees), not both")
        dem = self.read()
        if self.origin_lonlat is not None:
            lon, lat = self.origin_lonlat
            self._origin_from = f"origin_lonlat = [{lon:g}, {lat:g}]"
            self.origin = list(dem.lonlat_to_frame(lon, lat))
            if not dem.inside(*self.origin):
                raise ValueError(f"terrain.origin_lonlat: [{lon:g}, {lat:g}] lies off the DEM {dem.source}, "
                                 f"whose cell centres span {dem.lonlat_span()}")
            self.origin_lonlat = None
        elif self.origin is None:
            self.origin, self._origin_from = default_origin(dem, route, length)
        return dem


class SoilTable(BekkerValues):
    """The scenario's ``[soil]`` table (docs/reference/files.md, [soil]): the tire–terrain law and, for
    ``bekker-wong`` its soil, a named one (:data:`hemob_mj.physics.soil_catalog.SOILS`) or values n,
    k_c, k_phi, c, phi, K (which override a preset's); for ``cone-index`` its ci or rci, soil_type."""
    law: Literal["eq15", "bekker-wong", "cone-index"] = "eq15"
    preset: str | None = None


class Scenario(BaseModel):
    """The scenario TOML of docs/reference/files.md; also how presets are described."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    name: str = Field(min_length=1, max_length=200)
    base: Literal["soil", "meadow", "asphalt"] = "soil"
    length: float = Field(default=300.0, ge=20.0, le=20000.0)
    width: float = Field(default=12.0, ge=4.0, le=200.0)
    resolution: float = Field(default=0.1, ge=0.02, le=1.0)
    grade: float = Field(default=0.0, ge=-0.6, le=0.6)
    roughness: bool = True
    variation: bool = True
    start_x: float = Field(default=5.0, ge=3.0)
    seed: int = Field(default=0, ge=0, lt=2**63)
    segment: list[Segment] = Field(default_factory=list)
    start_speed: float = Field(default=0.0, ge=0.0, le=40.0)   # m/s, the vehicle starts rolling at this speed
    side_slope: float = Field(default=0.0, ge=-0.6, le=0.6)    # rise over run along +y
    field: Literal["tracks", "2d"] = "tracks"
    patch: list[Patch] = Field(default_factory=list)
    terrain: DemTable | None = None
    soil: SoilTable = Field(default_factory=SoilTable)
    route: RouteSpec | None = None       # [route]: drive a path instead of the line y = 0
    # m, [length, width]: the heightfield is a window of this size moved with the vehicle
    window: list[float] | None = Field(default=None, min_length=2, max_length=2)

    @model_validator(mode="after")
    def _fits(self):
        if not self.name.strip() or not self.name.isprintable():
            raise ValueError("name: must be printable text, not blank")
        if self.start_x > self.length - 10.0:
            raise ValueError(f"start_x: must leave 10 m of course (length {self.length:g} m)")
        for i, seg in enumerate(self.segment):
            if seg.x1 <= 0.0 or seg.x0 >= self.length:
                raise ValueError(f"segment[{i}].x0/x1: [{seg.x0:g}, {seg.x1:g}) m lies outside the "
                                 f"course [0, {self.length:g}] m")
            if seg.x1 > self.length:
                raise ValueError(f"segment[{i}].x1: {seg.x1:g} m runs past the course end (length "
                                 f"{self.length:g} m)")
            if seg.x0 < 0.0:
                raise ValueError(f"segment[{i}].x0: {seg.x0:g} m starts before the course (x = 0)")
            if all(v is None for v in (seg.mu_px, seg.k, seg.f_r, seg.grade)) and not seg.sets_soil():
                raise ValueError(f"segment[{i}]: sets none of mu_px, k, f_r, soil (or a soil's values), grade")
            if seg.grade is not None and seg.track != "both":
                raise ValueError(f"segment[{i}].grade: a grade is the whole width's (track = \"both\"), "
                                 f"got track = \"{seg.track}\"")
        self._patches_fit()
        if self.terrain is not None:
            from hemob_mj.inputs.dem import course_window
            dem = self.terrain.place(self.route, self.length)
            ox, oy = self.terrain.origin
            if self.route is None:             # the straight course: its box on the DEM
                course_window(dem, ox, ox + self.length, oy - self.width / 2, oy + self.width / 2, (ox, oy),
                              "terrain.origin_lonlat" if self.terrain.origin_from.startswith("origin_lonlat")
                              else "terrain.origin")
            if self.terrain.classes is not None:
                from hemob_mj.physics.soil_catalog import SOILS
                self.terrain.classes.rows(PRESETS, SOILS)
            if self.route is not None:         # a GeoJSON route in the DEM's CRS; on the DEM
                self.route.in_dem_frame(dem, (ox, oy))
                self.route.check_on_dem(dem, (ox, oy))
        if self.window is not None and not all(20.0 <= w <= 1000.0 for w in self.window):
            raise ValueError(f"window: [length, width] must each be within [20, 1000] m, got {self.window}")
        return self


    def _route_grid(self) -> tuple[float, float, float]:
        """(x span, y span, cells) of the grid that would cover the route whole."""
        x0, x1, y0, y1 = self.route.extent()
        span_x = max(self.length, x1) - min(0.0, x0)
        span_y = 2 * max(self.width / 2, -y0, y1)
        return span_x, span_y, (span_x / self.resolution) * (span_y / self.resolution)

    @property
    def windowed(self) -> bool:
        """Whether the terrain is held as a moving window: ``window`` given, a route whose grid
        would exceed MAX_CELLS, or a straight course whose grid would exceed COURSE_CELLS."""
        if self.window is not None:
            return True
        if self.route is not None:
            return self._route_grid()[2] > MAX_CELLS
        return (self.length / self.resolution + 1) * (self.width / self.resolution + 1) > COURSE_CELLS

    def _patches_fit(self):
        """Each patch's checks; the default width grows to hold every patch (at most 200 m); a
        patch with no part on the course is refused."""
        for i, pt in enumerate(self.patch):
            pt.check(i)
        if self.patch and "width" not in self.model_fields_set:
            reach = max(max(abs(pt.extent()[2]), abs(pt.extent()[3])) for pt in self.patch)
            self.width = min(200.0, max(self.width, math.ceil(2.0 * reach + 1.0)))
        for i, pt in enumerate(self.patch):
            x_lo, x_hi, y_lo, y_hi = pt.extent()
            if x_hi < 0.0 or x_lo > self.length or y_hi < -self.width / 2 or y_lo > self.width / 2:
                raise ValueError(f"patch[{i}]: [{x_lo:g}, {x_hi:g}] × [{y_lo:g}, {y_hi:g}] m lies outside the "
                                 f"course [0, {self.length:g}] × [{-self.width / 2:g}, {self.width / 2:g}] m")


class ScenarioError(ValueError):
    """Bad scenario input; the message names the field (CLI: exit 2)."""


def _first_error(e: ValidationError, prefix: str = "") -> str:
    err = e.errors()[0]
    loc = ""
    for part in err["loc"]:
        loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
    msg = (pydantic_unknown(Scenario, err["loc"]) if err["type"] == "extra_forbidden"
           else err["msg"].removeprefix("Value error, "))
    if not loc and msg.startswith(("patch[", "segment[", "terrain.", "route.")):
        return f"{prefix}{msg}"              # the message names its patch's field itself
    return f"{prefix}{loc or 'scenario'}: {msg}"


def scenario_from_dict(data: dict, where: str = "", base: str | Path | None = None) -> Scenario:
    """``base``: the folder a route file's relative path starts from (default: the working one)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}scenario: must be a table, got {type(data).__name__}")
    try:
        sc = Scenario.model_validate(data, context={"base": base})
    except ValidationError as e:
        raise ScenarioError(_first_error(e, where)) from None
    soils_of(sc, None, where)
    return sc


def soils_of(sc: Scenario, tire_width: float | None, where: str = ""):
    """(the course's soil or None, [(x0, x1, track, soil) of each segment that sets one]),
    every soil of the scenario checked (:mod:`hemob_mj.physics.soil_scenario`; ScenarioError
    naming the key, with ``tire_width`` b also k_c/b + k_φ ≤ 0)."""
    course, segs, _, _ = _soil_call("soils", sc, PRESETS, tire_width, where)
    return course, segs


def patch_soils_of(sc: Scenario, tire_width: float | None, where: str = ""):
    """The soils of the terrain's soil map, in order (the patches', then the classes'): the
    j-th is the soil where :attr:`Terrain.soil_patch` holds j (checked as :func:`soils_of`)."""
    _, _, pats, classes = _soil_call("soils", sc, PRESETS, tire_width, where)
    return pats + [soil for _, soil in classes]


def _soil_call(fn: str, *args):
    from hemob_mj.physics import soil_scenario
    try:
        return getattr(soil_scenario, fn)(*args)
    except ValueError as e:
        raise ScenarioError(str(e)) from None


def load_scenario(path: str | Path) -> Scenario:
    from hemob_mj.inputs.vehicle import read_toml
    p = Path(path)
    raw = read_toml(p, ScenarioError, "--terrain: scenario file")
    t = raw.get("terrain") if isinstance(raw, dict) else None
    if isinstance(t, dict) and isinstance(t.get("dem"), str) and t["dem"] and not Path(t["dem"]).is_absolute():
        raw["terrain"] = {**t, "dem": str(p.parent / t["dem"])}     # relative to the scenario file
    c = raw["terrain"].get("classes") if isinstance(raw.get("terrain"), dict) else None
    if isinstance(c, dict) and isinstance(c.get("raster"), str) and c["raster"] and not Path(c["raster"]).is_absolute():
        raw["terrain"]["classes"] = {**c, "raster": str(p.parent / c["raster"])}
    return scenario_from_dict(raw, f"{p.name}: ", base=p.parent)


def preset_scenario(name: str, seed: int = 0, length: float = 300.0) -> Scenario:
    return Scenario(name=name, base=name, seed=seed, length=length)


ROWS_WHY = {"default": ("the default for an array without coordinate vectors: row 0 is its north edge; "
                        "[terrain] rows = \"south-first\" if it is the south edge"),
            "rows": "as [terrain] rows says", "coordinates": "from its coordinate vectors",
            "transform": "from its GeoTIFF transform"}


def dem_notes(terrain) -> list[str]:
    """What a run's console says of its DEM (a :class:`Terrain` over a ``[terrain] dem``; none
    without one): how its rows were read, where the course's origin is and how it was chosen,
    and, where the heights under the terrain go below sea level, that they are taken as ground."""
    t = terrain.scenario.terrain
    if t is None:
        return []
    dem = t.read()
    ox, oy = t.origin
    where = f"({ox:.1f}, {oy:.1f}) m from its south-west corner"
    if dem.crs is not None:
        X, Y = dem.to_crs(ox, oy)
        where += f", lon {X:.6f}, lat {Y:.6f}" if dem.geographic else f", ({X:.1f}, {Y:.1f}) in its CRS"
    out = [f"DEM {dem.source}: rows {dem.rows} ({ROWS_WHY[dem.rows_from]}); the course's origin {where} "
           f"({t.origin_from})"]
    x0, x1, y0, y1 = terrain.extent
    low = dem.lowest(x0 + ox, x1 + ox, y0 + oy, y1 + oy)
    if low < 0.0:
        out.append(f"note: the DEM's heights under the terrain go below sea level (down to {low:.1f} m): they are "
                   f"taken as ground like any other (a sea floor is driven as dry land; no water is modelled)")
    return out


def dem_summary(terrain) -> dict:
    """``summary.json``'s DEM fields (none without a ``[terrain] dem``): ``dem_rows`` (how
    its rows ran: ``north-first`` or ``south-first``) and ``dem_origin`` (the course's (0, 0),
    m from its south-west corner)."""
    t = terrain.scenario.terrain
    if t is None:
        return {}
    return {"dem_rows": t.read().rows, "dem_origin": [float(v) for v in t.origin]}


# ---------------------------------------------------------------- terrain
class Terrain(WindowMixin):
    """Grid maps over x ∈ [0, length], y ∈ [−width/2, width/2] (a route's box where it has one);
    arrays are (ny, nx): row j is y_j, column i is x_i (the MuJoCo hfield layout)."""
    _presets, _bad_input = PRESETS, ScenarioError      # for the window's and classes' code (terrain_window)

    def __init__(self, scenario: Scenario, track: float = 1.8):
        self.scenario = sc = scenario
        self.preset = pr = PRESETS[sc.base]
        self.track = track
        res = sc.resolution
        x_lo, x_hi, half_w = 0.0, sc.length, sc.width / 2
        if sc.route is not None:
            # the grid covers the route's bounding box and a margin (whole cells, y symmetric)
            rx0, rx1, ry0, ry1 = sc.route.extent()
            x_lo = min(0.0, res * math.floor(rx0 / res))
            x_hi = x_lo + res * math.ceil((max(sc.length, rx1) - x_lo) / res)
            half_w = res * math.ceil(max(half_w, -ry0, ry1) / res)
        self.nx = round((x_hi - x_lo) / res) + 1
        self.ny = round(2 * half_w / res) + 1
        # what the terrain covers (the grid's, or a moving window's range)
        self.extent = (float(x_lo), float(x_hi), float(-half_w), float(half_w))
        self.window = None
        if sc.terrain is not None and sc.terrain.classes is not None:
            self._check_classes()
        if sc.windowed:
            self._init_window(track, sc.window or WINDOW, self._class_soils())
            return
        self.x = np.linspace(x_lo, x_hi, self.nx)
        self.y = np.linspace(-half_w, half_w, self.ny)
        self.dx = self.x[1] - self.x[0]
        self.dy = self.y[1] - self.y[0]
        if sc.field == "2d":
            self.tracks = None
            self.mu, self.k, self.fr, h = self._field_2d()
            self.height = self._plane(h, self.x)
        else:
            self.tracks = self._track_profiles(track, self.x)
            self.mu, self.k, self.fr, self.height = self._blend(slice(None), self.x, self.y)
        if sc.side_slope != 0.0:
            self.height = self.height + sc.side_slope * self.y[:, None]
        if sc.terrain is not None:
            from hemob_mj.inputs.dem import dem_heights
            self.height = self.height + dem_heights(sc.terrain.read(), self.x, self.y, sc.terrain.origin,
                                                    sc.terrain.z_scale)
        if sc.terrain is not None and sc.terrain.classes is not None:
            self.mu, self.k, self.fr = self._with_classes(self.x, self.y, self.mu, self.k, self.fr)
        if sc.patch:
            self.mu, self.k, self.fr, self.height = self._patched(self.x, self.y, self.mu, self.k, self.fr,
                                                                  self.height)
        # (ny, nx): the soil map's index at each node (patch_soils_of), −1 none; None without one
        self.soil_patch = self._soil_map(self.x, self.y, self._class_soils())
        # h, μ, k, f_r (and the soil map) stacked: one gather per query
        maps = [self.height, self.mu, self.k, self.fr] + ([] if self.soil_patch is None else [self.soil_patch])
        self._maps = np.stack(maps).reshape(len(maps), -1)

    def _track_profiles(self, track: float, x: np.ndarray) -> dict:
        """The preset course (docs/reference/model.md, terrain): two tracks' profiles along the nodes ``x``."""
        sc, pr = self.scenario, self.preset
        nx, dx = len(x), x[1] - x[0]
        # a stream per track and quantity: changing one never shifts another
        ss = np.random.SeedSequence(sc.seed).spawn(6)
        streams = [np.random.default_rng(s) for s in ss]

        tracks = {}
        for t, side in enumerate(("left", "right")):
            r_mu, r_drop, r_h = streams[3 * t: 3 * t + 3]
            if sc.variation:
                mu_s = pr.mu_mean + ou_profile(r_mu, nx, dx, pr.mu_sigma,
                                               pr.mu_corr_length)
                drops = drop_mask(r_drop, x, pr.drops_per_100m, pr.drop_length)
            else:
                mu_s = np.full(nx, pr.mu_mean)
                drops = np.zeros(nx)
            mu = np.clip(mu_s + pr.drop_depth * drops, *MU_CLIP)
            fr = pr.f_r * (1.0 - F_R_MU_SENSITIVITY * (np.clip(mu_s, *MU_CLIP) - pr.mu_mean)
                           / pr.mu_mean) * (1.0 + DROP_F_R_GAIN * drops)
            k = np.full(nx, pr.k)
            h = (smooth_profile(r_h, nx, dx, pr.height_rms, pr.height_corr_length)
                 if sc.roughness else np.zeros(nx))
            tracks[side] = {"mu": mu, "k": k, "fr": fr, "h": h, "drops": drops}

        for seg in sc.segment:
            sel = (x >= seg.x0) & (x < seg.x1)
            for side in (("left", "right") if seg.track == "both" else (seg.track,)):
                for key, val in (("mu", seg.mu_px), ("k", seg.k), ("fr", seg.f_r)):
                    if val is not None:
                        tracks[side][key][sel] = val
        return tracks

    def _blend(self, cols, x: np.ndarray, y: np.ndarray):
        """(μ_px, k, f_r, h) over the nodes x × y (``cols`` of the tracks' profiles: x's) of
        the tracks blended across y: pure left track for y ≥ track/2 − half width, pure
        right for y ≤ −(track/2 − half width), smoothstep in between; h with the grade."""
        tracks, inner = self.tracks, self.track / 2 - TRACK_HALF_WIDTH
        w_left = smoothstep((y + inner) / (2 * inner))[:, None]   # (ny, 1)

        def blend(key):
            return w_left * tracks["left"][key][None, cols] + (1 - w_left) * tracks["right"][key][None, cols]
        return blend("mu"), blend("k"), blend("fr"), self._plane(blend("h"), x)

    def _plane(self, h, x):
        """Heights ``h`` over the nodes x (columns) with the grade: the scenario's, and the
        segments' own where they set one (:func:`grade_heights`)."""
        sc = self.scenario
        h = h + sc.grade * x[None, :]
        spans = [(seg.x0, seg.x1, seg.grade) for seg in sc.segment if seg.grade is not None]
        return h + grade_heights(spans, sc.grade, x)[None, :] if spans else h

    def _field_2d(self):
        """``field = "2d"`` over a grid held whole (docs/terrain.md): the preset's statistics as
        isotropic fields (:func:`random_field_2d`), μ_px of the OU profile's correlation, h of the
        smooth profile's, drops a Poisson process of discs. (μ_px, k, f_r, h), each (ny, nx)."""
        sc, pr = self.scenario, self.preset
        r_mu, r_drop, r_h = (np.random.default_rng(s) for s in np.random.SeedSequence(sc.seed).spawn(9)[6:])
        shape = (self.ny, self.nx)
        if sc.variation:
            mu_s = pr.mu_mean + random_field_2d(r_mu, shape, self.dx, self.dy, pr.mu_sigma, pr.mu_corr_length,
                                                smooth=False)
            drops = drop_discs(r_drop, self.x, self.y, pr.drops_per_100m, pr.drop_length)
        else:
            mu_s = np.full(shape, pr.mu_mean)
            drops = np.zeros(shape)
        h = (random_field_2d(r_h, shape, self.dx, self.dy, pr.height_rms, pr.height_corr_length, smooth=True)
             if sc.roughness else np.zeros(shape))
        self.drops = drops
        return self._maps_2d(mu_s, drops, h, self.x, self.y)

    def _maps_2d(self, mu_s, drops, h, x, y):
        """(μ_px, k, f_r, h) over the nodes x × y from a 2D field's smooth μ_px ``mu_s``, drops (1
        inside) and heights ``h``, as on the tracks; segments set their values over their x range
        (left: y ≥ 0, right: y < 0)."""
        sc, pr = self.scenario, self.preset
        mu = np.clip(mu_s + pr.drop_depth * drops, *MU_CLIP)
        fr = pr.f_r * (1.0 - F_R_MU_SENSITIVITY * (np.clip(mu_s, *MU_CLIP) - pr.mu_mean)
                       / pr.mu_mean) * (1.0 + DROP_F_R_GAIN * drops)
        k = np.full(mu.shape, pr.k)
        for seg in sc.segment:
            rows = {"both": slice(None), "left": y >= 0.0, "right": y < 0.0}[seg.track]
            cols = (x >= seg.x0) & (x < seg.x1)
            for arr, val in ((mu, seg.mu_px), (k, seg.k), (fr, seg.f_r)):
                if val is not None:
                    arr[np.ix_(np.arange(len(y))[rows], np.flatnonzero(cols))] = val
        return mu, k, fr, h

    def _patched(self, x, y, mu, k, fr, height):
        """The ``[[patch]]`` tables in order over the nodes x × y: each sets μ_px, k, f_r inside
        its shape and adds dz to the heights. Returns new (μ_px, k, f_r, h)."""
        X, Y = np.meshgrid(x, y)
        mu, k, fr, height = (a.copy() for a in (mu, k, fr, height))
        for pt in self.scenario.patch:
            sel = pt.inside(X, Y)
            for arr, val in ((mu, pt.mu_px), (k, pt.k), (fr, pt.f_r)):
                if val is not None:
                    arr[sel] = val
            if pt.dz is not None:
                height[sel] += pt.dz
        return mu, k, fr, height

    def _check_classes(self) -> None:
        """Every class of the raster under the terrain's extent mapped, before the grid or the
        window is made (a moving window would otherwise meet an unmapped class on its way)."""
        from hemob_mj.inputs.classes import check_classes_over
        from hemob_mj.physics.soil_catalog import SOILS
        t = self.scenario.terrain
        x0, x1, y0, y1 = self.extent
        box = (x0 + t.origin[0], x1 + t.origin[0], y0 + t.origin[1], y1 + t.origin[1])
        try:
            check_classes_over(t.classes, t.read(), box, PRESETS, SOILS)
        except ValueError as e:
            raise ScenarioError(str(e)) from None

    def _class_soils(self) -> dict[int, int]:
        """Class value → its index on the soil map, for each ``[terrain.classes]`` class that
        sets a soil (after the patches' indices; :func:`patch_soils_of`'s order)."""
        t = self.scenario.terrain
        return {} if t is None or t.classes is None else _soil_call("class_soils_index", self.scenario, PRESETS)

    def _soil_map(self, x, y, class_soils: dict[int, int]):
        """The soil map over the nodes x × y, (ny, nx): each node's index (the j-th soil of
        :func:`patch_soils_of`), the classes' (``class_soils``) and over them the patches'
        (:meth:`_patch_soils`), −1 where none; None where neither a class nor a patch sets a soil."""
        out = None
        if class_soils:
            from hemob_mj.inputs.classes import soil_classes_map
            t = self.scenario.terrain
            out = soil_classes_map(t.classes, t.read(), t.origin, x, y, class_soils)
        return self._patch_soils(x, y, out)

    def _patch_soils(self, x, y, out=None):
        """The soil patches over the nodes x × y on the soil map ``out`` (the classes', or None):
        the j-th patch setting a soil writes j where it covers (the last wins), −1 elsewhere."""
        X, Y = np.meshgrid(x, y)
        j = 0
        for pt in self.scenario.patch:
            if pt.sets_soil():
                if out is None:
                    out = np.full(X.shape, -1.0)
                out[pt.inside(X, Y)] = j
                j += 1
        return out

    # ------------------------------------------------------------ queries
    @property
    def length(self) -> float:
        return self.scenario.length

    def sample(self, px: np.ndarray, py: np.ndarray):
        """Bilinear (h, dh/dx, dh/dy, μ_px, k, f_r) at points, each like px; beyond the grid, the
        edge values."""
        px, py = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float))
        return tuple(self.sample_stacked(px.ravel(), py.ravel()).reshape((6,) + px.shape))

    def sample_stacked(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """As :meth:`sample`, stacked in one (6, N) array (:func:`sample_point` at each)."""
        px = np.ascontiguousarray(px, dtype=float).ravel()
        py = np.ascontiguousarray(py, dtype=float).ravel()
        return sample_points(self._maps, px, py, float(self.x[0]), float(self.dx), int(self.nx),
                             float(self.y[0]), float(self.dy), int(self.ny))

    def sample_properties(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """(μ_px, k, f_r) at points, (3, N): the controllers' terrain oracle."""
        return self.sample_stacked(px, py)[3:6]

    def sample_grid(self, xs: np.ndarray, ys: np.ndarray, maps=(0, 1)) -> np.ndarray:
        """For each of ``maps`` (0 h, 1 μ_px, 2 k, 3 f_r) a (len(ys), len(xs)) array over the grid
        xs × ys, the bits :meth:`sample` gives at ``np.meshgrid(xs, ys)`` (the Foxglove mesh)."""
        xs = np.ascontiguousarray(xs, dtype=float).ravel()
        ys = np.ascontiguousarray(ys, dtype=float).ravel()
        return sample_grid_points(self._maps, xs, ys, np.asarray(maps, dtype=np.int64), float(self.x[0]),
                                  float(self.dx), int(self.nx), float(self.y[0]), float(self.dy), int(self.ny))

    def height_at(self, px, py):
        return self.sample(np.atleast_1d(np.asarray(px, float)),
                           np.atleast_1d(np.asarray(py, float)))[0]

    def hfield(self) -> tuple[np.ndarray, float, float]:
        """(normalized elevation rows in [0, 1], z offset, z range) for a MuJoCo hfield."""
        h = self.height
        lo, hi = float(h.min()), float(h.max())
        rng = max(hi - lo, 1e-3)
        return ((h - lo) / rng).astype(np.float32), lo, rng


# ------------------------------------------------------------ the queries (src/terrain.c: hm_sample_point)
def _cell(px, py, x0, dx, nx, y0, dy, ny):
    """The grid cell of a point (its first node's index, clamped to the grid) and the point's
    fractions (tx, ty) across it."""
    fx = min(max((px - x0) / dx, 0.0), nx - 1.000001)
    fy = min(max((py - y0) / dy, 0.0), ny - 1.000001)
    i = int(fx)
    j = int(fy)
    return j * nx + i, fx - i, fy - j


def _height(maps, base, tx, ty, nx, dx, dy, out):
    """(h, dh/dx, dh/dy) of the bilinear height surface in a cell, into out[0:3]."""
    v00 = maps[0, base]
    v10 = maps[0, base + 1]
    v01 = maps[0, base + nx]
    v11 = maps[0, base + nx + 1]
    a = v00 + (v10 - v00) * tx
    b = v01 + (v11 - v01) * tx
    out[0] = a + (b - a) * ty
    out[1] = ((v10 - v00) * (1 - ty) + (v11 - v01) * ty) / dx
    out[2] = (b - a) / dy


def sample_point(maps, px, py, x0, dx, nx, y0, dy, ny, out):
    """Bilinear (h, dh/dx, dh/dy, μ_px, k, f_r) at one point into ``out`` (6): the maps
    (4, ny·nx: h, μ_px, k, f_r) of a grid with nodes x0 + i·dx, y0 + j·dy."""
    base, tx, ty = _cell(px, py, x0, dx, nx, y0, dy, ny)
    _height(maps, base, tx, ty, nx, dx, dy, out)
    for q in range(1, 4):
        v00 = maps[q, base]
        a = v00 + (maps[q, base + 1] - v00) * tx
        v01 = maps[q, base + nx]
        b = v01 + (maps[q, base + nx + 1] - v01) * tx
        out[2 + q] = a + (b - a) * ty


def _cells(px, py, x0, dx, nx, y0, dy, ny):
    """:func:`_cell` at points (arrays): the cells' first nodes and the fractions, in its operations."""
    fx = np.minimum(np.maximum((px - x0) / dx, 0.0), nx - 1.000001)
    fy = np.minimum(np.maximum((py - y0) / dy, 0.0), ny - 1.000001)
    i = fx.astype(np.int64)
    j = fy.astype(np.int64)
    return j * nx + i, fx - i, fy - j


def _corners(maps, q, base, nx):
    return maps[q, base], maps[q, base + 1], maps[q, base + nx], maps[q, base + nx + 1]


def sample_points(maps, px, py, x0, dx, nx, y0, dy, ny):
    """:func:`sample_point` at points, in its operations elementwise (the same bits): (6, N)."""
    base, tx, ty = _cells(px, py, x0, dx, nx, y0, dy, ny)
    out = np.empty((6, px.shape[0]))
    for q in range(4):
        v00, v10, v01, v11 = _corners(maps, q, base, nx)
        a = v00 + (v10 - v00) * tx
        b = v01 + (v11 - v01) * tx
        out[0 if q == 0 else 2 + q] = a + (b - a) * ty
        if q == 0:           # _height's slopes
            out[1] = ((v10 - v00) * (1 - ty) + (v11 - v01) * ty) / dx
            out[2] = (b - a) / dy
    return out


GRID_CHUNK = 1 << 18      # nodes sampled at once by sample_grid_points (bounds its temporaries)


def sample_grid_points(maps, xs, ys, which, x0, dx, nx, y0, dy, ny):
    """Maps ``which`` (0 h, 1 μ_px, 2 k, 3 f_r) of :func:`sample_point` at the nodes of the
    grid xs × ys, in its operations: a (len(which), len(ys), len(xs)) array."""
    out = np.empty((len(which), ys.shape[0] * xs.shape[0]))
    rows = max(1, GRID_CHUNK // max(xs.shape[0], 1))
    for r0 in range(0, ys.shape[0], rows):
        yc = ys[r0:r0 + rows]
        at = slice(r0 * xs.shape[0], (r0 + len(yc)) * xs.shape[0])
        base, tx, ty = _cells(np.tile(xs, len(yc)), np.repeat(yc, xs.shape[0]), x0, dx, nx, y0, dy, ny)
        for k, w in enumerate(which):
            v00, v10, v01, v11 = _corners(maps, int(w), base, nx)
            a = v00 + (v10 - v00) * tx
            b = v01 + (v11 - v01) * tx
            out[k, at] = a + (b - a) * ty
    return out.reshape(len(which), ys.shape[0], xs.shape[0])

