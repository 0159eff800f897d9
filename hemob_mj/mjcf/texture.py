"""The μ_px colour scale and the visual terrain's texture, shared by the MuJoCo scene, the
rendered clips and the Foxglove scene."""
from __future__ import annotations

import functools

import numpy as np


# ColorBrewer's RdYlGn (11 classes; the table of matplotlib's "RdYlGn"), red → yellow → green
RDYLGN = ((0.6470588235294118, 0.0, 0.14901960784313725), (0.8431372549019608, 0.18823529411764706, 0.15294117647058825),
          (0.9568627450980393, 0.42745098039215684, 0.2627450980392157), (0.9921568627450981, 0.6823529411764706, 0.3803921568627451),
          (0.996078431372549, 0.8784313725490196, 0.5450980392156862), (1.0, 1.0, 0.7490196078431373),
          (0.8509803921568627, 0.9372549019607843, 0.5450980392156862), (0.6509803921568628, 0.8509803921568627, 0.41568627450980394),
          (0.4, 0.7411764705882353, 0.38823529411764707), (0.10196078431372549, 0.596078431372549, 0.3137254901960784),
          (0.0, 0.40784313725490196, 0.21568627450980393))
LUT_SIZE = 256


@functools.cache
def _lut() -> np.ndarray:
    """The colour scale's table, (LUT_SIZE, 3): RDYLGN linearly interpolated at LUT_SIZE points
    of [0, 1], as matplotlib's ``LinearSegmentedColormap.from_list("RdYlGn", RDYLGN, 256)``
    computes it (the same values; matplotlib itself takes 0.3 s to import)."""
    c = np.array(RDYLGN)
    x = np.linspace(0, 1, len(RDYLGN)) * (LUT_SIZE - 1)
    xi = (LUT_SIZE - 1) * np.linspace(0, 1, LUT_SIZE)
    ind = np.searchsorted(x, xi)[1:-1]
    dist = ((xi[1:-1] - x[ind - 1]) / (x[ind] - x[ind - 1]))[:, None]
    lut = np.concatenate([c[:1], dist * (c[ind] - c[ind - 1]) + c[ind - 1], c[-1:]])
    lut = np.clip(lut, 0.0, 1.0)
    lut.flags.writeable = False
    return lut


def mu_color(mu, lo=0.05, hi=1.2):
    """The μ_px colour scale shared by the video and the Foxglove scene (RGB in [0, 1]):
    μ_px in [lo, hi] along RdYlGn, a table of LUT_SIZE colours (μ_px outside: the end's)."""
    u = np.clip((np.asarray(mu, dtype=float) - lo) / (hi - lo), 0, 1) * LUT_SIZE
    u[u == LUT_SIZE] = LUT_SIZE - 1          # u = 1 is the last colour, not past it
    return _lut()[u.astype(int)]


def terrain_texture(T, step: int, exaggeration: float = 6.0, grid: float = 5.0) -> np.ndarray:
    """RGB texture (uint8, rows from the +y edge) of the visual terrain: μ_px colours, shaded
    by the relief (a hillshade of the detrended heights, exaggerated so that a few
    centimetres of roughness and the drops read on a clip) with a grid every ``grid``
    metres along x and every metre across, so grades and speed can be read."""
    h = T.height[::step, ::step]
    dx, dy = T.dx * step, T.dy * step
    x = T.x[::step]
    plane = T.scenario.grade * x[None, :]
    z = (h - plane) * exaggeration
    gy, gx = np.gradient(z, dy, dx)
    # light from the front left, 40° high: Lambert on the surface normal (−gx, −gy, 1)
    az, alt = np.radians(135.0), np.radians(40.0)
    lx, ly, lz = np.cos(alt) * np.cos(az), np.cos(alt) * np.sin(az), np.sin(alt)
    shade = (-gx * lx - gy * ly + lz) / np.sqrt(gx * gx + gy * gy + 1.0)
    shade = 0.55 + 0.36 * np.clip(shade / lz, 0.0, 1.6)      # flat ground 0.91
    rgb = mu_color(T.mu[::step, ::step]) * np.clip(shade, 0.35, 1.15)[..., None]
    ys = T.y[::step]
    on_x = np.abs(((x + grid / 2) % grid) - grid / 2) < 0.51 * dx
    on_y = np.abs(((ys + 0.5) % 1.0) - 0.5) < 0.51 * dy
    rgb[:, on_x] *= 0.55
    rgb[on_y, :] *= 0.8
    return (np.clip(rgb, 0, 1)[::-1] * 255).astype(np.uint8)
