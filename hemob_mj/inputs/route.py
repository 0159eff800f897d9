"""A scenario's ``[route]`` table (docs/routes.md): the waypoints the vehicle drives through,
inline or in a file (CSV of x,y per line, or a GeoJSON LineString), and the lateral acceleration
its speed is planned down to in curves. The path itself is made in :mod:`hemob_mj.physics.route`.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
from pydantic import (BaseModel, ConfigDict, Field, PrivateAttr, ValidationInfo, field_serializer, field_validator,
                      model_validator)

# m: two waypoints closer than this are one (a repeated point, as GPS tracks hold)
SAME_POINT = 1e-6
# m around the route's bounding box that the terrain covers: the vehicle's length, what it may
# stray before it is stopped off its route, and room to stop
TERRAIN_MARGIN = 12.0


class RouteFileError(ValueError):
    """A route file that cannot be read or holds no route."""


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RouteFileError(f"{where}: not a number ({v!r})")
    x = float(v)
    if not math.isfinite(x):
        raise RouteFileError(f"{where}: not a finite number ({v!r})")
    return x


def read_csv(path: Path) -> np.ndarray:
    """x,y per line (a header line naming the columns may come first; blank lines and lines
    starting with # are skipped)."""
    pts = []
    with open(path, newline="", encoding="utf-8") as fh:
        for n, row in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in row]
            if not cells or not any(cells) or cells[0].startswith("#"):
                continue
            if len(cells) != 2:
                raise RouteFileError(f"line {n}: expected two values x,y, got {len(cells)}")
            try:
                x, y = float(cells[0]), float(cells[1])
            except ValueError:
                if not pts and not any(_is_number(c) for c in cells):
                    continue                    # the header
                raise RouteFileError(f"line {n}: x,y must be numbers, got {','.join(cells)!r}") from None
            if not (math.isfinite(x) and math.isfinite(y)):
                raise RouteFileError(f"line {n}: x,y must be finite, got {','.join(cells)!r}")
            pts.append((x, y))
    return np.asarray(pts, dtype=float).reshape(-1, 2)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_geojson(path: Path) -> np.ndarray:
    """The coordinates of a GeoJSON LineString: the geometry itself, a Feature holding it,
    or a FeatureCollection holding exactly one (a third coordinate, the elevation, is not
    used: the terrain gives the heights)."""
    with open(path, encoding="utf-8") as fh:
        try:
            obj = json.load(fh)
        except json.JSONDecodeError as e:
            raise RouteFileError(f"not JSON: {e.msg} (line {e.lineno})") from None
    if not isinstance(obj, dict):
        raise RouteFileError("not a GeoJSON object")
    if obj.get("type") == "FeatureCollection":
        lines = [f for f in obj.get("features") or [] if isinstance(f, dict)
                 and isinstance(f.get("geometry"), dict) and f["geometry"].get("type") == "LineString"]
        if len(lines) != 1:
            raise RouteFileError(f"a FeatureCollection must hold one LineString feature, found {len(lines)}")
        obj = lines[0]
    if obj.get("type") == "Feature":
        obj = obj.get("geometry")
        if not isinstance(obj, dict):
            raise RouteFileError("the Feature has no geometry")
    if obj.get("type") != "LineString":
        raise RouteFileError(f"expected a LineString, got {obj.get('type')!r}")
    coords = obj.get("coordinates")
    if not isinstance(coords, list):
        raise RouteFileError("the LineString has no coordinates list")
    pts = []
    for i, c in enumerate(coords):
        if not isinstance(c, list) or len(c) not in (2, 3):
            raise RouteFileError(f"coordinates[{i}]: expected [x, y] or [x, y, z]")
        pts.append((_number(c[0], f"coordinates[{i}][0]"), _number(c[1], f"coordinates[{i}][1]")))
    return np.asarray(pts, dtype=float).reshape(-1, 2)


def read_route_file(path: Path) -> np.ndarray:
    """The waypoints of a route file: GeoJSON by its suffix (.geojson, .json), else CSV."""
    if not path.is_file():
        raise RouteFileError("no such file" if not path.exists() else "not a file")
    try:
        if path.suffix.lower() in (".geojson", ".json"):
            return read_geojson(path)
        return read_csv(path)
    except UnicodeDecodeError:
        raise RouteFileError("not a text file") from None
    except OSError as e:
        raise RouteFileError(f"cannot be read: {e.strerror or e}") from None


def distinct(points: np.ndarray) -> np.ndarray:
    """The points without consecutive repeats (closer than SAME_POINT)."""
    if len(points) == 0:
        return points
    keep = [0]
    for i in range(1, len(points)):
        if math.hypot(*(points[i] - points[keep[-1]])) > SAME_POINT:
            keep.append(i)
    return points[keep]


class RouteSpec(BaseModel):
    """``[route]``: ``waypoints`` or ``file`` (one of them), and ``a_lat``."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    waypoints: list[list[float]] | None = None
    file: str | None = None
    a_lat: float = Field(default=2.0, gt=0.0, le=50.0)
    _points: np.ndarray = PrivateAttr(default=None)
    _path: Path | None = PrivateAttr(default=None)

    @field_validator("waypoints")
    @classmethod
    def _pairs(cls, v):
        for i, p in enumerate(v or []):
            if len(p) != 2:
                raise ValueError(f"waypoint {i}: expected [x, y], got {len(p)} numbers")
        return v

    @staticmethod
    def _file_path(name: str, info: ValidationInfo) -> Path:
        base = (info.context or {}).get("base") if info is not None else None
        p = Path(name).expanduser()
        return p if p.is_absolute() or base is None else Path(base) / p

    @field_validator("file")
    @classmethod
    def _readable(cls, v, info: ValidationInfo):
        if v is not None:
            try:
                read_route_file(cls._file_path(v, info))
            except RouteFileError as e:
                raise ValueError(f"{v}: {e}") from None
        return v

    @field_serializer("file")
    def _dump_file(self, v):
        """A dumped scenario (a sweep's cells) names the file it was read from, absolute, so
        that it validates again from any working folder."""
        return str(self._path.resolve()) if v is not None and self._path is not None else v

    @model_validator(mode="after")
    def _one_route(self, info: ValidationInfo):
        if (self.waypoints is None) == (self.file is None):
            raise ValueError("give either waypoints or file")
        if self.file is not None:
            self._path = self._file_path(self.file, info)
            pts, what = read_route_file(self._path), f"file: {self.file}"
        else:
            pts, what = np.asarray(self.waypoints, dtype=float).reshape(-1, 2), "waypoints"
        self._points = distinct(pts)
        if len(self._points) < 2:
            raise ValueError(f"{what}: a route needs at least 2 distinct waypoints, got {len(self._points)}")
        return self

    def in_dem_frame(self, dem, origin=(0.0, 0.0)) -> None:
        """A GeoJSON file's coordinates, in the CRS of a DEM that has one (docs/routes.md), taken
        to the terrain's frame (by Dem.geo), less ``origin``. CSV files, inline waypoints and a
        GeoJSON over a DEM without a CRS are in the frame already."""
        if self._path is None or self._path.suffix.lower() not in (".geojson", ".json") or dem.crs is None:
            return
        w, s, sx, sy = dem.geo
        pts = read_route_file(self._path)
        self._points = distinct(np.column_stack([(pts[:, 0] - w) / sx - origin[0], (pts[:, 1] - s) / sy - origin[1]]))
        if len(self._points) < 2:
            raise ValueError(f"route.file: {self.file}: a route needs at least 2 distinct waypoints in the DEM's "
                             f"frame, got {len(self._points)}")

    def check_on_dem(self, dem, origin=(0.0, 0.0)) -> None:
        """hemob_mj.inputs.dem.DemError, naming the route's key and file and the DEM, where the
        route or the ground within TERRAIN_MARGIN of it lies off the DEM's cell centres or
        over nodata (sampled along each leg and across it at half a DEM cell)."""
        step = 0.5 * min(dem.cell_x, dem.cell_y, TERRAIN_MARGIN)
        pts = self._points
        side = np.arange(-TERRAIN_MARGIN, TERRAIN_MARGIN + 1e-9, step)
        xs, ys = [], []
        for a, b in zip(pts[:-1], pts[1:]):
            d = b - a
            ln = float(np.hypot(*d))
            s = np.append(np.arange(0.0, ln, step), ln)
            nrm = np.array([-d[1], d[0]]) / ln
            p = a[None, None, :] + (s[:, None, None] / ln) * d[None, None, :] + side[None, :, None] * nrm
            xs.append(p[..., 0].ravel())
            ys.append(p[..., 1].ravel())
        field = f"route.file: {self.file}" if self.file is not None else "route.waypoints"
        dem.check_valid(np.concatenate(xs) + origin[0], np.concatenate(ys) + origin[1],
                        f"{field} (the route or {TERRAIN_MARGIN:g} m about it, in the DEM's frame)")

    @property
    def points(self) -> np.ndarray:
        """(N, 2) waypoints, m, the terrain's frame, consecutive repeats dropped (a copy)."""
        return self._points.copy()

    def extent(self, margin: float = TERRAIN_MARGIN) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) the terrain must cover: the waypoints' bounding box
        and ``margin`` around it (the path's rounded corners lie inside the waypoints' hull)."""
        p = self._points
        return (float(p[:, 0].min()) - margin, float(p[:, 0].max()) + margin,
                float(p[:, 1].min()) - margin, float(p[:, 1].max()) + margin)
