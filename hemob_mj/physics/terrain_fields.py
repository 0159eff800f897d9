"""Random profiles and fields of the terrain (docs/terrain.md): the tracks' profiles along x,
the drops, the isotropic 2D fields over x–y. Drawn from the generators they are given: same
seed, same field, bit for bit."""
from __future__ import annotations

import functools
import math
import threading

import numpy as np


def first_order_filter(b: float, a: float, x) -> np.ndarray:
    """y[i] = b·x[i] + a·y[i−1], y[−1] = 0: the first-order IIR filter that
    ``scipy.signal.lfilter([b], [1, −a], x)`` is, with the same floating-point operations in
    the same order (the same bits), without importing scipy.signal (about 1 s of start-up)."""
    bx = (b * np.asarray(x, dtype=float)).tolist()
    y = 0.0
    for i, v in enumerate(bx):
        y = v + a * y
        bx[i] = y
    return np.array(bx, dtype=float)


def ou_profile(rng: np.random.Generator, n: int, dx: float, sigma: float,
               corr_length: float) -> np.ndarray:
    """Stationary Ornstein–Uhlenbeck process sampled every dx (exact discretization)."""
    a = np.exp(-dx / corr_length)
    xi = rng.standard_normal(n)
    xi[1:] *= np.sqrt(1.0 - a * a)
    # x[i] = a·x[i-1] + sqrt(1 − a²)·ξ[i], x[0] = ξ[0]: a linear recurrence (IIR filter).
    return sigma * first_order_filter(1.0, float(a), xi)


def smooth_profile(rng: np.random.Generator, n: int, dx: float, sigma: float,
                   corr_length: float) -> np.ndarray:
    """Second-order Gauss–Markov profile: an OU process filtered once more by the same
    first-order stage (time constant ℓ/2 each, so the integral scale stays ℓ), scaled to σ.

    Its covariance σ²·(1 + |Δx|/τ)·exp(−|Δx|/τ) is smooth at the origin (the slope has a
    finite variance), unlike a plain OU profile whose 1/k² spectrum keeps roughness down to
    the grid cell: at 0.03 m RMS that made the tire load swing by 55 % on a 'field'.
    """
    a = np.exp(-dx / (corr_length / 2))
    x1 = ou_profile(rng, n, dx, 1.0, corr_length / 2)
    x2 = first_order_filter(float(np.sqrt(1 - a * a)), float(a), x1)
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


def random_field_2d(rng: np.random.Generator, shape: tuple[int, int], dx: float, dy: float, sigma: float,
                    corr_length: float, smooth: bool) -> np.ndarray:
    """A stationary isotropic Gaussian field on a (ny, nx) grid of spacing (dy, dx), of RMS σ
    and integral scale ℓ along any line: correlation exp(−r/ℓ) (the OU profile's, ``smooth``
    False) or (1 + 2r/ℓ)·exp(−2r/ℓ) (:func:`smooth_profile`'s). Circulant embedding: white
    noise filtered by the square root of the covariance's spectrum on a torus padded by 4ℓ
    on every side (so the wrapped correlation it leaves is below e^−8 of σ²)."""
    from scipy.fft import irfft2, next_fast_len, rfft2
    ny, nx = shape
    pad_x, pad_y = math.ceil(4 * corr_length / dx), math.ceil(4 * corr_length / dy)
    Nx, Ny = next_fast_len(nx + 2 * pad_x, real=True), next_fast_len(ny + 2 * pad_y, real=True)
    w = rng.standard_normal((Ny, Nx))
    f = irfft2(_spectrum_root(Nx, Ny, dx, dy, corr_length, smooth) * rfft2(w), s=(Ny, Nx))
    return sigma * f[:ny, :nx]


@functools.lru_cache(maxsize=4)
def _spectrum_root(Nx: int, Ny: int, dx: float, dy: float, corr_length: float, smooth: bool) -> np.ndarray:
    """√ of the covariance's spectrum on the torus: every realization of a grid shares it (a
    map's runs on one grid compute it once)."""
    from scipy.fft import rfft2
    ix, iy = np.arange(Nx), np.arange(Ny)
    rx = np.minimum(ix, Nx - ix) * dx
    ry = np.minimum(iy, Ny - iy) * dy
    r = np.hypot(ry[:, None], rx[None, :])
    cov = (1.0 + 2.0 * r / corr_length) * np.exp(-2.0 * r / corr_length) if smooth else np.exp(-r / corr_length)
    (out := np.sqrt(np.maximum(rfft2(cov).real, 0.0))).flags.writeable = False     # shared: read-only
    return out


def drop_discs(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, per_100m: float,
               length_range: tuple[float, float]) -> np.ndarray:
    """A Poisson process of disc patches over the grid x × y: 1.0 inside one, 0.0 elsewhere,
    (ny, nx). Diameters are uniform over ``length_range``, and the density is such that a
    straight line meets ``per_100m`` of them per 100 m on average, as a track meets its
    drops (a line meets a disc of diameter D when its centre lies within D/2 of it)."""
    mean_d = 0.5 * (length_range[0] + length_range[1])
    area = (x[-1] - x[0]) * (y[-1] - y[0])
    n = rng.poisson(per_100m / 100.0 / mean_d * area)
    cx = rng.uniform(x[0], x[-1], n)
    cy = rng.uniform(y[0], y[-1], n)
    rad = 0.5 * rng.uniform(*length_range, n)
    m = np.zeros((len(y), len(x)))
    for a, b, rr in zip(cx, cy, rad):
        i0, i1 = np.searchsorted(x, a - rr), np.searchsorted(x, a + rr, side="right")
        j0, j1 = np.searchsorted(y, b - rr), np.searchsorted(y, b + rr, side="right")
        sub = (x[None, i0:i1] - a) ** 2 + (y[j0:j1, None] - b) ** 2 <= rr * rr
        m[j0:j1, i0:i1][sub] = 1.0
    return m


def smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def grade_heights(spans, grade: float, x: np.ndarray) -> np.ndarray:
    """The heights segments' own grades add along x to the plane ``grade``·x: ∫₀ˣ (g(s) − grade) ds,
    g(s) the grade of the last span (x0, x1, g) covering s (x0 ≤ s < x1), else ``grade``. The
    course stays continuous (a grade break, not a step): beyond a span it rises from where the
    span ended. Exact (piecewise linear between the spans' ends) at any x, so a window's nodes
    get the whole grid's values."""
    knots = np.unique(np.concatenate([[0.0], np.asarray([(a, b) for a, b, _ in spans], float).ravel()]))
    mid = 0.5 * (knots[:-1] + knots[1:])
    excess = np.zeros(len(mid))
    for a, b, g in spans:
        excess[(mid >= a) & (mid < b)] = g - grade
    cum = np.concatenate([[0.0], np.cumsum(excess * np.diff(knots))])
    return np.interp(x, knots, cum)


# ---------------------------------------------------------------- 2D fields defined pointwise
NOISE_TILE = 256              # nodes per side of a tile of the pointwise fields' white noise
DROP_TILE = 50.0              # m, side of a tile of the pointwise drops' Poisson process
_TILE_OFFSET = 2 ** 40        # tile indices may be negative; a SeedSequence's spawn key may not


def _tile_rng(ss: np.random.SeedSequence, a: int, b: int) -> np.random.Generator:
    """The generator of tile (a, b) of the stream ``ss``: its own seed, whatever else is drawn."""
    key = tuple(ss.spawn_key) + (a + _TILE_OFFSET, b + _TILE_OFFSET)
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=key))


class PointwiseField:
    """A stationary isotropic Gaussian field over the whole plane's lattice of nodes
    (i·dx, j·dy), of RMS σ and the correlation of :func:`random_field_2d` (exp(−r/ℓ), or
    (1 + 2r/ℓ)·exp(−2r/ℓ) when ``smooth``), defined node by node so that any block of nodes
    (a moving window) can be drawn on its own and overlapping blocks agree: white noise fixed
    at each node (tiles of NOISE_TILE² nodes, each drawn from its own seed) convolved with the
    covariance's square-root kernel (the moving-average, or kernel-convolution, construction of
    a Gaussian field: D. Higdon, "Space and space-time modeling using process convolutions",
    2002; the kernel is the circulant embedding's square root of the covariance, as in
    :func:`random_field_2d` (Dietrich & Newsam 1997), on a torus of 16ℓ, cut at 4ℓ about its
    centre and scaled so that the variance is σ² exactly; what the cut leaves out of the
    covariance is below e^−8 of σ²).

    Not the field :func:`random_field_2d` draws over a grid held whole (that one's noise lives
    on its own torus): the same statistics, another realization."""

    def __init__(self, ss: np.random.SeedSequence, dx: float, dy: float, sigma: float, corr_length: float,
                 smooth: bool):
        from scipy.fft import irfft2, next_fast_len, rfft2
        self.ss, self.sigma = ss, sigma
        self.rx, self.ry = math.ceil(4 * corr_length / dx), math.ceil(4 * corr_length / dy)
        Nx = next_fast_len(max(4 * self.rx, math.ceil(16 * corr_length / dx)), real=True)
        Ny = next_fast_len(max(4 * self.ry, math.ceil(16 * corr_length / dy)), real=True)
        ix, iy = np.arange(Nx), np.arange(Ny)
        r = np.hypot((np.minimum(iy, Ny - iy) * dy)[:, None], (np.minimum(ix, Nx - ix) * dx)[None, :])
        cov = (1.0 + 2.0 * r / corr_length) * np.exp(-2.0 * r / corr_length) if smooth else np.exp(-r / corr_length)
        g = irfft2(np.sqrt(np.maximum(rfft2(cov).real, 0.0)), s=(Ny, Nx))
        g = np.roll(g, (self.ry, self.rx), axis=(0, 1))[:2 * self.ry + 1, :2 * self.rx + 1]
        self.kernel = g / math.sqrt(float(np.sum(g * g)))
        self._tiles: dict = {}
        self._spectra: dict = {}           # the kernel's spectrum by the size of the blocks' FFTs
        self._lock = threading.Lock()      # windows of one terrain's copies share the tiles

    def _noise(self, i0: int, j0: int, nx: int, ny: int) -> np.ndarray:
        """The white noise at the nodes i0 … i0+nx−1 × j0 … j0+ny−1, (ny, nx)."""
        out = np.empty((ny, nx))
        T = NOISE_TILE
        for b in range(j0 // T, (j0 + ny - 1) // T + 1):
            for a in range(i0 // T, (i0 + nx - 1) // T + 1):
                with self._lock:
                    tile = self._tiles.get((a, b))
                    if tile is None:
                        if len(self._tiles) >= 64:                  # bounded: 64 tiles of 0.5 MB
                            self._tiles.pop(next(iter(self._tiles)))
                        tile = self._tiles[(a, b)] = _tile_rng(self.ss, a, b).standard_normal((T, T))
                xa, xb = max(i0, a * T), min(i0 + nx, (a + 1) * T)
                ya, yb = max(j0, b * T), min(j0 + ny, (b + 1) * T)
                out[ya - j0:yb - j0, xa - i0:xb - i0] = tile[ya - b * T:yb - b * T, xa - a * T:xb - a * T]
        return out

    def block(self, i0: int, j0: int, nx: int, ny: int) -> np.ndarray:
        """The field at the nodes i0 … i0+nx−1 × j0 … j0+ny−1 (the plane's lattice), (ny, nx):
        the noise over the block and the kernel's reach about it, convolved (a circular
        convolution of the noise's size, whose outputs past the kernel's length are the
        linear convolution's, the kernel's spectrum kept for the next block of that size)."""
        from scipy.fft import irfft2, next_fast_len, rfft2
        w = self._noise(i0 - self.rx, j0 - self.ry, nx + 2 * self.rx, ny + 2 * self.ry)
        M = (next_fast_len(w.shape[0], real=True), next_fast_len(w.shape[1], real=True))
        with self._lock:
            spec = self._spectra.get(M)
            if spec is None:
                if len(self._spectra) >= 4:
                    self._spectra.pop(next(iter(self._spectra)))
                spec = self._spectra[M] = rfft2(self.kernel, s=M)
        y = irfft2(rfft2(w, s=M) * spec, s=M)
        return self.sigma * y[2 * self.ry:2 * self.ry + ny, 2 * self.rx:2 * self.rx + nx]


def drop_discs_pointwise(ss: np.random.SeedSequence, x: np.ndarray, y: np.ndarray, per_100m: float,
                         length_range: tuple[float, float]) -> np.ndarray:
    """:func:`drop_discs`' Poisson process of discs (its density and diameters) over the whole
    plane, drawn tile by tile (DROP_TILE square, each from its own seed), so that any grid
    x × y (a moving window) gets the discs that reach it, the same whatever grid: 1.0 inside
    one, 0.0 elsewhere, (len(y), len(x))."""
    density = per_100m / 100.0 / (0.5 * (length_range[0] + length_range[1]))
    r_max = 0.5 * length_range[1]
    S = DROP_TILE
    m = np.zeros((len(y), len(x)))
    for b in range(math.floor((y[0] - r_max) / S), math.floor((y[-1] + r_max) / S) + 1):
        for a in range(math.floor((x[0] - r_max) / S), math.floor((x[-1] + r_max) / S) + 1):
            rng = _tile_rng(ss, a, b)
            n = rng.poisson(density * S * S)
            cx, cy = a * S + S * rng.random(n), b * S + S * rng.random(n)
            rad = 0.5 * rng.uniform(*length_range, n)
            for c, d, rr in zip(cx, cy, rad):
                i0, i1 = np.searchsorted(x, c - rr), np.searchsorted(x, c + rr, side="right")
                j0, j1 = np.searchsorted(y, d - rr), np.searchsorted(y, d + rr, side="right")
                if i1 > i0 and j1 > j0:
                    sub = (x[None, i0:i1] - c) ** 2 + (y[j0:j1, None] - d) ** 2 <= rr * rr
                    m[j0:j1, i0:i1][sub] = 1.0
    return m
