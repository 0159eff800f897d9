"""Random profiles and fields of the terrain (physics.md §5, §5b): the tracks' profiles along x,
the drops, the isotropic 2D fields over x–y. Drawn from the generators they are given: same
seed, same field, bit for bit."""
from __future__ import annotations

import math

import numpy as np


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
    ix, iy = np.arange(Nx), np.arange(Ny)
    rx = np.minimum(ix, Nx - ix) * dx
    ry = np.minimum(iy, Ny - iy) * dy
    r = np.hypot(ry[:, None], rx[None, :])
    cov = (1.0 + 2.0 * r / corr_length) * np.exp(-2.0 * r / corr_length) if smooth else np.exp(-r / corr_length)
    lam = np.maximum(rfft2(cov).real, 0.0)
    w = rng.standard_normal((Ny, Nx))
    f = irfft2(np.sqrt(lam) * rfft2(w), s=(Ny, Nx))
    return sigma * f[:ny, :nx]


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
