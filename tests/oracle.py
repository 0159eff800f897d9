"""The numpy formulas the compiled per-step functions replaced, kept as an independent
oracle: the tests compare hemob_mj's compiled tire law and terrain queries with them on
random and edge states (1e-12 of each quantity's scale)."""
from __future__ import annotations

import numpy as np

V_ROLL_REG = 0.1  # m/s, rolling-resistance regularization speed (hemob_mj.tire)


def traction(s, mu, r_z, k):
    """F_x of Eq. 15, odd in s: μ_px·R_z·sign(s)·(1 − exp(−k|s|))."""
    return mu * r_z * np.sign(s) * (1.0 - np.exp(-k * np.abs(s)))


def normal_force(deflection, deflection_rate, stiffness, damping):
    """R_z of the radial tire spring-damper; zero off the ground, never pulling."""
    r = stiffness * deflection + damping * deflection_rate
    return np.where(deflection > 0.0, np.maximum(r, 0.0), 0.0)


def tire_step(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r, p, dt):
    """hemob_mj.tire.tire_step in numpy: (s', tan_a', F_x, F_y, R_x)."""
    v_t = omega * r_w
    g = dt / p.sigma
    v_ref = np.hypot(np.maximum(np.abs(v_t), np.abs(v_x)), p.v_eps)
    s_new = (s + g * (v_t - v_x)) / (1.0 + g * v_ref)
    f_peak = mu * r_z
    c_x = f_peak * k * np.exp(-k * np.abs(s_new))
    d_x = 2.0 * p.zeta * np.sqrt(c_x * p.sigma * p.spin_inertia) / r_w
    f_x = traction(s_new, mu, r_z, k) + d_x * (s_new - s) / dt
    f_x = np.clip(f_x, -f_peak, f_peak)
    a_new = (tan_a + g * v_y) / (1.0 + g * np.hypot(v_x, p.v_eps))
    alpha = np.arctan(a_new)
    c_y = f_peak * p.k_alpha * np.exp(-p.k_alpha * np.abs(alpha))
    d_y = 2.0 * p.zeta * np.sqrt(c_y * p.sigma * p.corner_mass)
    f_y = -(f_peak * np.sign(alpha) * (1.0 - np.exp(-p.k_alpha * np.abs(alpha)))
            + d_y * (a_new - tan_a) / dt)
    room = np.sqrt(np.maximum(f_peak * f_peak - f_x * f_x, 0.0))
    f_y = np.clip(f_y, -room, room)
    r_x = -f_r * r_z * v_x / np.sqrt(v_x * v_x + V_ROLL_REG * V_ROLL_REG)
    return s_new, a_new, f_x, f_y, r_x


def _cells(p, origin, d, n):
    f = np.clip((p - origin) / d, 0.0, n - 1.000001)
    i = f.astype(np.intp)
    return i, f - i


def terrain_sample(T, px, py) -> np.ndarray:
    """hemob_mj.terrain.Terrain.sample_stacked in numpy: (6, N) of h, dh/dx, dh/dy, μ_px, k, f_r."""
    px, py = np.asarray(px, float), np.asarray(py, float)
    i, tx = _cells(px, T.x[0], T.dx, T.nx)
    j, ty = _cells(py, T.y[0], T.dy, T.ny)
    base = j * T.nx + i
    m = T._maps
    v00, v10 = m[:, base], m[:, base + 1]
    v01, v11 = m[:, base + T.nx], m[:, base + T.nx + 1]
    a = v00 + (v10 - v00) * tx
    b = v01 + (v11 - v01) * tx
    out = np.empty((6, px.shape[0]))
    out[0] = a[0] + (b[0] - a[0]) * ty
    out[1] = ((v10[0] - v00[0]) * (1 - ty) + (v11[0] - v01[0]) * ty) / T.dx
    out[2] = (b[0] - a[0]) / T.dy
    out[3:] = a[1:] + (b[1:] - a[1:]) * ty
    return out
