"""Mobility indices of the paper (docs/reference/model.md, mobility indices), each with its equation.

Arrays of four are in wheel order FL, FR, RL, RR; axle i = 0 is the front (the paper's i = 1),
i = 1 the rear. The array functions take leading batch dimensions (e.g. u_HE-PTU candidates);
:func:`state_indices` is one state in plain floats, the Python form of the plugin's
hm_state_indices (tests hold them equal).
"""
from __future__ import annotations

import numpy as np


RZ_MIN_FRACTION = 0.01  # a wheel below 1 % of its static load has no traction margin


def wmi(f_x, mu_px, r_z, r_z_static):
    """Wheel mobility index, Eq. 18: WMI = 1 − |F_x|/(μ_px·R_z); 0 for an unloaded wheel."""
    f_x, mu_px, r_z = np.broadcast_arrays(*(np.asarray(a, float) for a in (f_x, mu_px, r_z)))
    fmax = mu_px * r_z
    loaded = r_z > RZ_MIN_FRACTION * np.asarray(r_z_static)
    out = np.zeros(f_x.shape)
    np.divide(np.abs(f_x), fmax, out=out, where=loaded)
    return np.where(loaded, 1.0 - out, 0.0)


def vmi(wmi_values):
    """Vehicle mobility index, Eq. 19: VMI = (1/2n)·Σ WMI_i (mean over the 2n wheels)."""
    return np.mean(wmi_values, axis=-1)


def axle_stiffness(mu_px, r_z, k):
    """K_ai, Eq. 9/15: Σ over the axle's wheels of dF_x/ds at s = 0 = μ_px·R_z·k. Shape (..., 2)."""
    c = np.asarray(mu_px) * np.asarray(r_z) * np.asarray(k)
    return np.stack([c[..., 0] + c[..., 1], c[..., 2] + c[..., 3]], axis=-1)


def axle_radius(r_w0):
    """r_ai^0, the axle's generalized rolling radius in the driven mode (mean of its wheels)."""
    r = np.asarray(r_w0, float)
    return np.stack([(r[..., 0] + r[..., 1]) / 2, (r[..., 2] + r[..., 3]) / 2], axis=-1)


def axle_ratios(u_hept, u_fd):
    """u_i, Eq. 20: u_1 = u_HE-PTU·u_fd (front), u_2 = u_fd (rear). Shape (..., 2)."""
    u = np.asarray(u_hept, float)
    return np.stack([u * u_fd, np.full_like(u, u_fd)], axis=-1)


def rolling_radius_generalized(K_a, r_a, u):
    """r_a^0, Eq. 11: (Σ K_ai·r_ai^0/u_i) / Σ K_ai, reduced to the transfer-case input."""
    return np.sum(K_a * r_a / u, axis=-1) / np.sum(K_a, axis=-1)


def rolling_radius_star(K_a, r_a, u_fd):
    """r_a*^0, Eq. 21: (Σ K_ai·r_ai^0) / (u_fd·Σ K_ai), the radius at u_i = u_fd (Σ over axles)."""
    return np.sum(K_a * r_a, axis=-1) / (u_fd * np.sum(K_a, axis=-1))


def kinematic_discrepancy(r_a0, u, r_a):
    """m_Hi, Eq. 8/12: 1 − r_a^0·u_i/r_ai^0. Shape (..., 2)."""
    return 1.0 - np.asarray(r_a0)[..., None] * u / r_a


def theoretical_velocity(omega0, r_a0):
    """V_a, Eq. 4 (or V_a*, Eq. 22, with r_a*^0): ω_0·r_a^0."""
    return omega0 * r_a0


def generalized_slip(v_a, v_x):
    """s_δa, Eq. 2: (V_a − V_x)/V_a; 0 where V_a = 0."""
    v_a = np.asarray(v_a, float)
    return np.divide(v_a - v_x, v_a, out=np.zeros_like(v_a), where=np.abs(v_a) > 1e-9)


def eta_vmp(v_x, v_a_star):
    """η_vmp, Eq. 23: V_x / V_a* (the paper's "V_xy" is V_a*); 0 where V_a* = 0."""
    v = np.asarray(v_a_star, float)
    return np.divide(v_x, v, out=np.zeros_like(v), where=np.abs(v) > 1e-9)


def all_indices(f_x, mu_px, r_z, k, r_w0, r_z_static, omega0, v_x, u_hept, u_fd) -> dict:
    """Every index of §6 from one state; u_hept = 1 for the conventional driveline."""
    w = wmi(f_x, mu_px, r_z, r_z_static)
    K_a = axle_stiffness(mu_px, r_z, k)
    if not np.all(np.sum(K_a, axis=-1) > 0):   # airborne: fall back to equal weights
        K_a = np.ones_like(K_a)
    r_a = axle_radius(r_w0)
    u = axle_ratios(u_hept, u_fd)
    ra0 = rolling_radius_generalized(K_a, r_a, u)
    ras = rolling_radius_star(K_a, r_a, u_fd)
    v_a = theoretical_velocity(omega0, ra0)
    v_as = theoretical_velocity(omega0, ras)
    return {"wmi": w, "vmi": vmi(w), "K_a": K_a, "r_a0": ra0, "r_a_star0": ras,
            "m_h": kinematic_discrepancy(ra0, u, r_a), "v_a": v_a, "v_a_star": v_as,
            "s_delta_a": generalized_slip(v_a, v_x), "eta_vmp": eta_vmp(v_x, v_as)}


def state_indices(f_x, mu_px, r_z, k, r_w0, r_z_static, omega0, v_x, u_hept, u_fd, wmi_out):
    """Every index of one state (arrays of 4: F_x, μ_px, R_z, k, r_w^0): the WMI into
    ``wmi_out`` (Eq. 18), and (VMI, K_a1, K_a2, r_a^0, r_a*^0, m_H1, m_H2, V_a, V_a*, s_δa,
    η_vmp) (Eqs. 19, 9, 11, 21, 8, 4, 22, 2, 23), the two-axle sums in plain floats."""
    rz_min = RZ_MIN_FRACTION * r_z_static
    wsum = 0.0
    for i in range(4):
        if r_z[i] > rz_min:
            w = 1.0 - abs(f_x[i]) / (mu_px[i] * r_z[i])
        else:
            w = 0.0
        wmi_out[i] = w
        wsum += w
    K1 = mu_px[0] * r_z[0] * k[0] + mu_px[1] * r_z[1] * k[1]
    K2 = mu_px[2] * r_z[2] * k[2] + mu_px[3] * r_z[3] * k[3]
    if not K1 + K2 > 0:                  # airborne: equal weights
        K1 = 1.0
        K2 = 1.0
    r1 = 0.5 * (r_w0[0] + r_w0[1])
    r2 = 0.5 * (r_w0[2] + r_w0[3])
    u1 = u_hept * u_fd
    u2 = u_fd
    ra0 = (K1 * r1 / u1 + K2 * r2 / u2) / (K1 + K2)                 # Eq. 11
    ras = (K1 * r1 + K2 * r2) / (u_fd * (K1 + K2))                   # Eq. 21
    v_a = omega0 * ra0                                               # Eq. 4
    v_as = omega0 * ras                                              # Eq. 22
    s_da = (v_a - v_x) / v_a if abs(v_a) > 1e-9 else 0.0             # Eq. 2
    eta = v_x / v_as if abs(v_as) > 1e-9 else 0.0                    # Eq. 23
    return (wsum / 4.0, K1, K2, ra0, ras, 1 - ra0 * u1 / r1, 1 - ra0 * u2 / r2,   # Eq. 8
            v_a, v_as, s_da, eta)


def indices_now(f_x, mu_px, r_z, k, r_w0, r_z_static, omega0, v_x, u_hept, u_fd) -> dict:
    """:func:`all_indices` of one state (arrays of 4, scalars otherwise), by :func:`state_indices`."""
    a4 = lambda x: np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), (4,)))
    w = np.empty(4)
    vmi_, K1, K2, ra0, ras, mh1, mh2, v_a, v_as, s_da, eta = state_indices(
        a4(f_x), a4(mu_px), a4(r_z), a4(k), a4(r_w0), float(r_z_static), float(omega0), float(v_x),
        float(u_hept), float(u_fd), w)
    return {"wmi": w, "vmi": vmi_, "K_a": np.array([K1, K2]), "r_a0": ra0, "r_a_star0": ras,
            "m_h": np.array([mh1, mh2]), "v_a": v_a, "v_a_star": v_as, "s_delta_a": s_da, "eta_vmp": eta}


