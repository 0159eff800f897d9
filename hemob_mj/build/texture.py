"""The μ_px colour scale and the visual terrain's texture, shared by the MuJoCo scene, the
rendered clips and the Foxglove scene."""
from __future__ import annotations

import numpy as np


def mu_color(mu, lo=0.05, hi=1.2):
    """The μ_px colour scale shared by the video and the Foxglove scene (RGB in [0, 1])."""
    import matplotlib
    cmap = matplotlib.colormaps["RdYlGn"]
    return cmap(np.clip((np.asarray(mu) - lo) / (hi - lo), 0, 1))[..., :3]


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
