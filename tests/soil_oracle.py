"""The Bekker–Wong law in plain numpy, written from the closed forms (Wong, Theory of Ground
Vehicles, ch. 2 and 4; Lyasko 2010) independently of hemob_mj.physics.soil_law: the tests compare
the compiled law with it on random and edge states. The load–sinkage root is found by
bisection on the sinkage formula z_0(W) (the compiled law runs Newton on its inverse)."""
from __future__ import annotations

import numpy as np

V_ROLL_REG = 0.1


def z0(w, n, k, b, d):
    """Rigid wheel's sinkage [3W/((3−n)(k_c + b·k_φ)√D)]^(2/(2n+1)), k_c + b·k_φ = b·k."""
    w = np.maximum(np.asarray(w, float), 0.0)
    return (3.0 * w / ((3.0 - n) * b * k * np.sqrt(d))) ** (2.0 / (2.0 * n + 1.0))


def rc(z_from, z_to, n, k, b):
    z_to = np.maximum(z_to, z_from)
    return b * k * (z_to ** (n + 1) - z_from ** (n + 1)) / (n + 1)


def jh(x):
    """1 − (1 − e^(−x))/x and its derivative; their Taylor polynomials (30 terms) below 0.5."""
    import math
    x = np.asarray(x, float)
    xs = np.where(x < 0.5, 1.0, x)
    big = 1.0 - (1.0 - np.exp(-xs)) / xs
    dbig = (1.0 - np.exp(-xs) - xs * np.exp(-xs)) / xs ** 2
    c = [(-1) ** (j + 1) / math.factorial(j + 1) for j in range(1, 31)]        # of x^j
    small = np.polyval(c[::-1] + [0.0], x)
    dsmall = np.polyval([j * cj for j, cj in zip(range(1, 31), c)][::-1], x)
    return np.where(x < 0.5, small, big), np.where(x < 0.5, dsmall, dbig)


def contact(d0, rate, k_t, c_t, z_rut, f_s, n, k, b, d, p_t):
    """(W, z) of the tire on the soil: bisection of z_0(tire(z))·f_s − z over the bracket."""
    d0, rate, z_rut, f_s = np.broadcast_arrays(*(np.asarray(a, float) for a in (d0, rate, z_rut, f_s)))
    tire = lambda z: k_t * (d0 - z) + c_t * rate
    z_e = (p_t / k) ** (1.0 / n)
    lo = z_rut.copy()
    hi = np.maximum(lo, f_s * z_e)
    hi = np.minimum(hi, np.maximum(d0 + c_t * rate / k_t, lo))
    a, bb = lo.copy(), hi.copy()
    for _ in range(200):
        m = 0.5 * (a + bb)
        pos = f_s * z0(tire(m), n, k, b, d) > m
        a = np.where(pos, m, a)
        bb = np.where(pos, bb, m)
    z = 0.5 * (a + bb)
    hold = f_s * z0(np.maximum(tire(lo), 0.0), n, k, b, d) <= lo      # the rut's floor holds it
    cap = f_s * z0(np.maximum(tire(hi), 0.0), n, k, b, d) >= hi       # elastic: flat contact
    z = np.where(hold, lo, np.where(cap, hi, z))
    w = np.maximum(tire(z), 0.0)
    off = (d0 <= z_rut) | (tire(z_rut) <= 0.0)
    return np.where(off, 0.0, w), np.where(off, z_rut, z)


def soil_step(s, tan_a, omega, r_w, v_x, v_y, d0, rate, z_rut, soil, b, r, p_t, k_t, c_t,
              sigma, v_eps, zeta, j_spin, m_corner, dt):
    """(s', tan_a', F_x, F_y, R_x, R_z, z, R_c, μ_px, k), as hemob_mj.physics.soil_law.soil_wheels."""
    n, k_c, k_phi, c, phi, kj = soil
    k = k_c / b + k_phi
    i = np.minimum(np.abs(s), 1.0)
    f_s = (1 + i) / (1 - i / 2)
    w, z = contact(d0, rate, k_t, c_t, z_rut, f_s, n, k, b, 2 * r, p_t)
    on = w > 0
    r_c = np.where(on, rc(z_rut, z, n, k, b), 0.0)
    arc = r * np.arccos(np.clip(1 - z / r, -1, 1))
    l = np.where(on, np.maximum(arc, w / (b * p_t)), 0.0)
    f_max = np.where(on, b * l * c + w * np.tan(phi), 0.0)
    v_t = omega * r_w
    g = dt / sigma
    s_new = (s + g * (v_t - v_x)) / (1 + g * np.hypot(np.maximum(abs(v_t), abs(v_x)), v_eps))
    sh, sl = jh(np.abs(s_new) * l / kj)
    d_x = 2 * zeta * np.sqrt(f_max * l / kj * sl * sigma * j_spin) / r_w
    f_x = np.clip(f_max * np.sign(s_new) * sh + d_x * (s_new - s) / dt, -f_max, f_max)
    a_new = (tan_a + g * v_y) / (1 + g * np.hypot(v_x, v_eps))
    shy, sly = jh(np.abs(a_new) * l / kj)
    d_y = 2 * zeta * np.sqrt(f_max * l / kj * sly * sigma * m_corner)
    f_y = -(f_max * np.sign(a_new) * shy + d_y * (a_new - tan_a) / dt)
    room = np.sqrt(np.maximum(f_max ** 2 - f_x ** 2, 0))
    f_y = np.clip(f_y, -room, room)
    r_x = -r_c * v_x / np.sqrt(v_x ** 2 + V_ROLL_REG ** 2)
    mu = np.divide(f_max, w, out=np.zeros_like(w), where=on)
    return s_new, a_new, f_x, f_y, r_x, w, z, r_c, mu, l / kj / 2
