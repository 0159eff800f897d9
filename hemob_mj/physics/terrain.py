"""Terrain: a heightfield plus co-registered μ_px, k and f_r maps (physics.md §5).

The terrain answers queries (height, slope, μ_px, k, f_r at points) and knows
nothing of tires. Two tracks (left y = +track/2, right y = −track/2) carry
independently drawn profiles along x; between and beyond them the maps blend
smoothly to the track values. Everything is drawn from one seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numba
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hemob_mj.inputs.route import RouteSpec

PRESET_NAMES = ("soil", "meadow", "asphalt")


@dataclass(frozen=True)
class Preset:
    """Statistics of one terrain class (physics.md §5 table)."""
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


# ---------------------------------------------------------------- scenario file
class Segment(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    track: Literal["left", "right", "both"] = "both"
    x0: float
    x1: float
    mu_px: float | None = Field(default=None, gt=0.0, le=2.0)
    k: float | None = Field(default=None, gt=0.0)
    f_r: float | None = Field(default=None, ge=0.0, le=0.5)

    @model_validator(mode="after")
    def _order(self):
        if self.x1 <= self.x0:
            raise ValueError(f"x1 must be greater than x0 (got x0={self.x0}, x1={self.x1})")
        return self


class Scenario(BaseModel):
    """The scenario TOML of interfaces.md; also how presets are described."""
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
    route: RouteSpec | None = None       # [route]: drive a path instead of the line y = 0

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
            if seg.mu_px is None and seg.k is None and seg.f_r is None:
                raise ValueError(f"segment[{i}]: sets none of mu_px, k, f_r")
        cells = (self.length / self.resolution) * (self.width / self.resolution)
        if cells > 4e7:
            raise ValueError(f"resolution: length × width / resolution² = {cells:.3g} cells, limit 4e7")
        if self.route is not None:
            x0, x1, y0, y1 = self.route.extent()
            span_x = max(self.length, x1) - min(0.0, x0)
            span_y = 2 * max(self.width / 2, -y0, y1)
            cells = (span_x / self.resolution) * (span_y / self.resolution)
            if cells > 4e7:
                raise ValueError(f"route: the terrain covering it ({span_x:.0f} m × {span_y:.0f} m) has "
                                 f"{cells:.3g} cells at resolution {self.resolution:g} m, limit 4e7")
        return self


class ScenarioError(ValueError):
    """Bad scenario input; the message names the field (CLI: exit 2)."""


def _first_error(e: ValidationError, prefix: str = "") -> str:
    err = e.errors()[0]
    loc = ""
    for part in err["loc"]:
        loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    return f"{prefix}{loc or 'scenario'}: {msg}"


def scenario_from_dict(data: dict, where: str = "", base: str | Path | None = None) -> Scenario:
    """``base``: the folder a route file's relative path starts from (default: the working one)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}scenario: must be a table, got {type(data).__name__}")
    try:
        return Scenario.model_validate(data, context={"base": base})
    except ValidationError as e:
        raise ScenarioError(_first_error(e, where)) from None


def load_scenario(path: str | Path) -> Scenario:
    from hemob_mj.inputs.vehicle import read_toml
    p = Path(path)
    raw = read_toml(p, ScenarioError, "--terrain: scenario file")
    return scenario_from_dict(raw, f"{p.name}: ", base=p.parent)


def preset_scenario(name: str, seed: int = 0, length: float = 300.0) -> Scenario:
    return Scenario(name=name, base=name, seed=seed, length=length)


# ---------------------------------------------------------------- random profiles
def ou_profile(rng: np.random.Generator, n: int, dx: float, sigma: float,
               corr_length: float) -> np.ndarray:
    """Stationary Ornstein–Uhlenbeck process sampled every dx (exact discretization)."""
    a = np.exp(-dx / corr_length)
    xi = rng.standard_normal(n)
    xi[1:] *= np.sqrt(1.0 - a * a)
    from scipy.signal import lfilter  # lazy: scipy.signal takes ~0.5 s to import

    # x[i] = a·x[i-1] + sqrt(1 − a²)·ξ[i], x[0] = ξ[0]: a linear recurrence (IIR filter).
    return sigma * lfilter([1.0], [1.0, -a], xi)


def smooth_profile(rng: np.random.Generator, n: int, dx: float, sigma: float,
                   corr_length: float) -> np.ndarray:
    """Second-order Gauss–Markov profile: an OU process filtered once more by the same
    first-order stage (time constant ℓ/2 each, so the integral scale stays ℓ), scaled to σ.

    Its covariance σ²·(1 + |Δx|/τ)·exp(−|Δx|/τ) is smooth at the origin (the slope has a
    finite variance), unlike a plain OU profile whose 1/k² spectrum keeps roughness down to
    the grid cell: at 0.03 m RMS that made the tire load swing by 55 % on a 'field'.
    """
    from scipy.signal import lfilter
    a = np.exp(-dx / (corr_length / 2))
    x1 = ou_profile(rng, n, dx, 1.0, corr_length / 2)
    x2 = lfilter([np.sqrt(1 - a * a)], [1.0, -a], x1)
    # exact stationary variance of the cascade: (1 − a²)·Σ_m (2m + 1)·a^2m = (1 + a²)/(1 − a²)
    return sigma * x2 / np.sqrt((1 + a * a) / (1 - a * a))


def drop_mask(rng: np.random.Generator, x: np.ndarray, per_100m: float,
              length_range: tuple[float, float]) -> np.ndarray:
    """Poisson process of patches: 1.0 inside a patch, 0.0 elsewhere."""
    span = x[-1] - x[0]
    n = rng.poisson(per_100m * span / 100.0)
    starts = rng.uniform(x[0], x[-1], n)
    lengths = rng.uniform(*length_range, n)
    m = np.zeros_like(x)
    for s, ln in zip(starts, lengths):
        m[(x >= s) & (x < s + ln)] = 1.0
    return m


def smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# ---------------------------------------------------------------- terrain
class Terrain:
    """Grid maps over x ∈ [0, length], y ∈ [−width/2, width/2].

    Arrays are (ny, nx): row j is y_j, column i is x_i (the MuJoCo hfield layout).
    """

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
        self.x = np.linspace(x_lo, x_hi, self.nx)
        self.y = np.linspace(-half_w, half_w, self.ny)
        self.dx = self.x[1] - self.x[0]
        self.dy = self.y[1] - self.y[0]
        # Independent streams per track and quantity, so changing one never shifts another.
        ss = np.random.SeedSequence(sc.seed).spawn(6)
        streams = [np.random.default_rng(s) for s in ss]

        tracks = {}
        for t, side in enumerate(("left", "right")):
            r_mu, r_drop, r_h = streams[3 * t: 3 * t + 3]
            if sc.variation:
                mu_s = pr.mu_mean + ou_profile(r_mu, self.nx, self.dx, pr.mu_sigma,
                                               pr.mu_corr_length)
                drops = drop_mask(r_drop, self.x, pr.drops_per_100m, pr.drop_length)
            else:
                mu_s = np.full(self.nx, pr.mu_mean)
                drops = np.zeros(self.nx)
            mu = np.clip(mu_s + pr.drop_depth * drops, *MU_CLIP)
            fr = pr.f_r * (1.0 - F_R_MU_SENSITIVITY * (np.clip(mu_s, *MU_CLIP) - pr.mu_mean)
                           / pr.mu_mean) * (1.0 + DROP_F_R_GAIN * drops)
            k = np.full(self.nx, pr.k)
            h = (smooth_profile(r_h, self.nx, self.dx, pr.height_rms, pr.height_corr_length)
                 if sc.roughness else np.zeros(self.nx))
            tracks[side] = {"mu": mu, "k": k, "fr": fr, "h": h, "drops": drops}

        for seg in sc.segment:
            sel = (self.x >= seg.x0) & (self.x < seg.x1)
            for side in (("left", "right") if seg.track == "both" else (seg.track,)):
                for key, val in (("mu", seg.mu_px), ("k", seg.k), ("fr", seg.f_r)):
                    if val is not None:
                        tracks[side][key][sel] = val
        self.tracks = tracks

        # Lateral blend: pure left track for y ≥ track/2 − half width, pure right for
        # y ≤ −(track/2 − half width), smoothstep in between.
        inner = track / 2 - TRACK_HALF_WIDTH
        w_left = smoothstep((self.y + inner) / (2 * inner))[:, None]   # (ny, 1)

        def blend(key):
            return w_left * tracks["left"][key][None, :] + (1 - w_left) * tracks["right"][key][None, :]

        self.mu = blend("mu")
        self.k = blend("k")
        self.fr = blend("fr")
        self.height = blend("h") + sc.grade * self.x[None, :]
        # One stacked array for a single gather per query: h, μ, k, f_r.
        self._maps = np.stack([self.height, self.mu, self.k, self.fr]).reshape(4, -1)

    # ------------------------------------------------------------ queries
    @property
    def length(self) -> float:
        return self.scenario.length

    def sample(self, px: np.ndarray, py: np.ndarray):
        """Bilinear values at points: returns (h, dh/dx, dh/dy, μ_px, k, f_r), each like px.

        Points outside the grid take the edge values.
        """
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
        """Bilinear values at the nodes of the grid ``xs`` × ``ys`` (1-D): for each of
        ``maps`` (0 h, 1 μ_px, 2 k, 3 f_r), a (len(ys), len(xs)) array, the bits
        :meth:`sample` gives at ``np.meshgrid(xs, ys)`` (the Foxglove scene's mesh)."""
        xs = np.ascontiguousarray(xs, dtype=float).ravel()
        ys = np.ascontiguousarray(ys, dtype=float).ravel()
        return sample_grid_points(self._maps, xs, ys, np.asarray(maps, dtype=np.int64), float(self.x[0]),
                                  float(self.dx), int(self.nx), float(self.y[0]), float(self.dy), int(self.ny))

    def height_at(self, px, py):
        return self.sample(np.atleast_1d(np.asarray(px, float)),
                           np.atleast_1d(np.asarray(py, float)))[0]

    def track_profile(self, side: str, key: str = "mu") -> tuple[np.ndarray, np.ndarray]:
        """(x, values) of one track's profile along x (key: mu, k, fr, h)."""
        return self.x, self.tracks[side][key]

    def hfield(self) -> tuple[np.ndarray, float, float]:
        """(normalized elevation rows in [0, 1], z offset, z range) for a MuJoCo hfield."""
        h = self.height
        lo, hi = float(h.min()), float(h.max())
        rng = max(hi - lo, 1e-3)
        return ((h - lo) / rng).astype(np.float32), lo, rng


# ------------------------------------------------------------------ the queries, compiled
@numba.njit(cache=True, inline="always")
def _cell(px, py, x0, dx, nx, y0, dy, ny):
    """The grid cell of a point (its first node's index, clamped to the grid: the edge
    values beyond it) and the point's fractions (tx, ty) across it."""
    fx = min(max((px - x0) / dx, 0.0), nx - 1.000001)
    fy = min(max((py - y0) / dy, 0.0), ny - 1.000001)
    i = int(fx)
    j = int(fy)
    return j * nx + i, fx - i, fy - j


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def sample_height_point(maps, px, py, x0, dx, nx, y0, dy, ny, out):
    """The (h, dh/dx, dh/dy) of :func:`sample_point`, in its operations (the tire's side
    samples, which need no μ_px, k or f_r)."""
    base, tx, ty = _cell(px, py, x0, dx, nx, y0, dy, ny)
    _height(maps, base, tx, ty, nx, dx, dy, out)


@numba.njit(cache=True)
def sample_points(maps, px, py, x0, dx, nx, y0, dy, ny):
    """:func:`sample_point` at points: a (6, N) array."""
    n = px.shape[0]
    out = np.empty((6, n))
    smp = np.empty(6)
    for i in range(n):
        sample_point(maps, px[i], py[i], x0, dx, nx, y0, dy, ny, smp)
        for q in range(6):
            out[q, i] = smp[q]
    return out


@numba.njit(cache=True)
def sample_grid_points(maps, xs, ys, which, x0, dx, nx, y0, dy, ny):
    """Maps ``which`` (0 h, 1 μ_px, 2 k, 3 f_r) of :func:`sample_point` at the nodes of the
    grid xs × ys: a (len(which), len(ys), len(xs)) array."""
    out = np.empty((which.shape[0], ys.shape[0], xs.shape[0]))
    smp = np.empty(6)
    for r in range(ys.shape[0]):
        for c in range(xs.shape[0]):
            sample_point(maps, xs[c], ys[r], x0, dx, nx, y0, dy, ny, smp)
            for q in range(which.shape[0]):
                w = which[q]
                out[q, r, c] = smp[0] if w == 0 else smp[2 + w]
    return out


@numba.njit(cache=True)
def max_height_grid(maps, x0, dx, nx, y0, dy, ny, xlo, xhi, ylo, yhi):
    """The highest terrain node over the rectangle [xlo, xhi] × [ylo, yhi] (and the nodes
    around it). The collision heightfield has the terrain's nodes, and both its triangles and
    the bilinear surface lie below the highest node of each cell, so this bounds the ground
    under the rectangle exactly, with no sampling to miss a spike between samples."""
    # the cells sample_point interpolates in at the corners (clamped as it clamps)
    i0 = int(min(max((xlo - x0) / dx, 0.0), nx - 1.000001))
    i1 = int(min(max((xhi - x0) / dx, 0.0), nx - 1.000001)) + 1
    j0 = int(min(max((ylo - y0) / dy, 0.0), ny - 1.000001))
    j1 = int(min(max((yhi - y0) / dy, 0.0), ny - 1.000001)) + 1
    h = -np.inf
    for j in range(j0, j1 + 1):
        row = j * nx
        for i in range(i0, i1 + 1):
            v = maps[0, row + i]
            if v > h:
                h = v
    return h
