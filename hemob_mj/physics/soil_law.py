"""The Bekker–Wong tire–terrain law (docs/soils.md), a wheel at a time: the Python form of the
plugin's (src/soil.c; tests hold them equal).

The law replaces Eq. 15's given μ_px, k and f_r by what follows from the soil's Bekker and
Mohr–Coulomb parameters (n, k_c, k_φ, c, φ, K) and the tire (width b, diameter D, inflation
plus carcass pressure p_t). References: J. Y. Wong, *Theory of Ground Vehicles*, 4th ed.
(Wiley 2008), ch. 2 (pressure–sinkage, shear) and ch. 4 (rigid wheels and pneumatic tires on
deformable terrain); M. Lyasko, "Slip sinkage effect in soil–vehicle mechanics",
J. Terramechanics 47 (2010) 21–31.

Normal direction (series of tire and soil). With k = k_c/b + k_φ, Bekker's pressure–sinkage
p = k·z^n gives for a rigid wheel under load W the sinkage and compaction resistance

    z_0 = [3W / ((3 − n)·b·k·√D)]^(2/(2n+1)),   R_c = b·k·z_0^(n+1)/(n+1)

(Wong ch. 4, rigid wheel, whose denominator is (k_c + b·k_φ)·√D = b·k·√D). Its inverse
W(z) = (3 − n)/3·b·k·√D·z^((2n+1)/2) is the soil's force at sinkage z. A pneumatic tire acts
as a rigid wheel while the rigid wheel's ground pressure p_gcr = k·z_0^n stays below p_t;
above, it flattens (Wong's elastic tire): a flat contact at pressure p_t, sinkage
z_e = (p_t/k)^(1/n), R_c = b·k·z_e^(n+1)/(n+1), contact length l = W/(b·p_t). p_gcr ≤ p_t is
z_0 ≤ z_e, so the soil's sinkage is min(z_0(W), z_e).

The tire is a radial spring-damper (stiffness K_t, damping C_t) with penetration d_0 (and its
rate) into the original surface, acting against the surface lowered by the sinkage, so the
load W and the sinkage z solve

    W = K_t·(d_0 − z) + C_t·ḋ_0 = W_soil(z / f_s),   z ∈ [z_rut, f_s·z_e] (:func:`contact`)

the unique root of a decreasing function between the rut's floor (compacted soil holds what
compacted it) and the elastic tire's cap; the ride height follows the sinkage.

Slip sinkage (Lyasko 2010): the sinkage grows with the slip i = min(|s|, 1) by the factor
f_s = (1 + i)/(1 − 0.5·i) over the static sinkage (1 at rest, 4 at i = 1).

Multi-pass: a rear wheel runs in its front wheel's rut of depth z_rut, on soil compacted to that
depth (Bekker's approximation, no rebound): it sinks only where its load needs more, with
R_c = b·k·(z^(n+1) − z_rut^(n+1))/(n+1). The ruts are carried along x on each track
(:func:`rut_write`, :func:`rut_read`); the sinkage reported is z − z_rut.

The ground's changes along x (:func:`ramp`). Where the ground under a wheel changes (onto soil
from hard ground, into a rut, onto another soil, off the soil) the equilibrium steps, but a
rolling wheel is wholly on the new ground only after travelling its contact length l, as on a
ramp of slope σ = z/l. So the total depth z deepens per step by at most
Δz ≤ max(|v_x|, |ω·r_w|)·dt·σ (the tread's travel: a spinning wheel digs in), σ the larger of
the new ground's z_eq/l_eq and the last soil step's; where that holds z, the tire's force at the
depth held is the load (never below the equilibrium's: the part of the contact still on the
shallower ground carries the rest). The front wheel's rut is written at that depth, so the rear
wheel meets a rut with an entry slope. Off the soil, the depth decays along the same slope on
hard ground (Eq. 15 on a surface lowered by it). A steady state is unchanged. Left out: a step
to a harder soil or a shallower rut floor stays a step; the load the old ground carries during a
transition is not resolved; a wheel at rest (v_x = ω = 0) does not sink further under a growing
load.

Shear (Janosi–Hanamoto) over the contact length l (the arc of a rigid wheel, r·acos(1 − z/r),
or the elastic tire's flat contact W/(b·p_t), whichever is longer): with the shear
displacement growing as s·x along the contact, the thrust is

    F = F_max·[1 − K/(s·l)·(1 − e^(−s·l/K))],   F_max = b·l·c + W·tan φ,

made odd in s for braking. Lateral force from the same shear strength: the lateral shear
displacement grows as x·tan α along the contact, F_y = −F_max·sign(α)·[1 − K/(|tan α|·l)·
(1 − e^(−|tan α|·l/K))], scaled into the friction circle |F| ≤ F_max with F_x kept (as Eq. 15's
combined slip in :mod:`hemob_mj.physics.tire`). μ_px for the indices is F(s→∞)/R_z = F_max/R_z,
and k the slope's equivalent, dF/ds(0)/F_max = l/(2K); f_r = R_c/R_z. The relaxed slip states,
the carcass damping and the rolling-resistance regularization are those of the Eq. 15 law.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hemob_mj.physics.tire import V_ROLL_REG, sign

NRUT = 64              # rut cells per track (a ring along x)
RUT_FIELDS = 3         # each cell: depth (m), cell index along x (tag), y of the write (m)
RUT_Y_HALF = 0.5       # a rear wheel is in the rut when within this share of b of its centre line
MAX_SOILS = 8          # different soils in one scenario (the course's and its segments')
MAX_SOIL_SEGMENTS = 32  # segments that set a soil


@dataclass(frozen=True)
class Soil:
    """A soil's Bekker and Mohr–Coulomb parameters: n, k_c (N/m^(n+1)), k_φ (N/m^(n+2)),
    c (Pa), φ (deg), K (m)."""
    n: float
    k_c: float
    k_phi: float
    c: float
    phi: float
    K: float
    source: str = ""

    def array(self) -> np.ndarray:
        """(n, k_c, k_φ, c, φ in rad, K), as the law takes them."""
        return np.array([self.n, self.k_c, self.k_phi, self.c, math.radians(self.phi), self.K])


# ------------------------------------------------------------------ closed forms
def rigid_sinkage(w, n, k, b, d):
    """z_0 of a rigid wheel (diameter d, width b) under load w: [3W/((3−n)·b·k·√D)]^(2/(2n+1))."""
    if w <= 0.0:
        return 0.0
    return (3.0 * w / ((3.0 - n) * b * k * math.sqrt(d))) ** (2.0 / (2.0 * n + 1.0))


def rigid_load(z, n, k, b, d):
    """The load under which a rigid wheel sinks z (the inverse of :func:`rigid_sinkage`)."""
    if z <= 0.0:
        return 0.0
    return (3.0 - n) / 3.0 * b * k * math.sqrt(d) * z ** ((2.0 * n + 1.0) / 2.0)


def compaction(z_from, z_to, n, k, b):
    """R_c of compacting a strip of width b from depth z_from to z_to: b·k·(z_to^(n+1) − z_from^(n+1))/(n+1)."""
    if z_to <= z_from:
        return 0.0
    return b * k * (z_to ** (n + 1.0) - z_from ** (n + 1.0)) / (n + 1.0)


def elastic_sinkage(p_t, n, k):
    """z_e = (p_t/k)^(1/n): the depth where the soil's pressure reaches the tire's."""
    return (p_t / k) ** (1.0 / n)


def slip_sinkage_factor(s):
    """Lyasko's (1 + i)/(1 − 0.5·i), i = min(|s|, 1)."""
    i = min(abs(s), 1.0)
    return (1.0 + i) / (1.0 - 0.5 * i)


def jh_shape(x):
    """1 − (1 − e^(−x))/x for x ≥ 0 (Janosi–Hanamoto over a contact: x = s·l/K), and its
    derivative in x; below x = 0.5, where the closed forms cancel, their Taylor series
    Σ_j (−1)^(j+1)·x^j/(j+1)! (24 terms: the remainder is below 1e-30)."""
    if x < 0.5:
        t, u = 0.5 * x, 0.5
        h, dh = t, u
        for j in range(1, 24):
            t *= -x / (j + 2)
            u *= -x * (j + 1) / (j * (j + 2))
            h += t
            dh += u
        return h, dh
    e = math.exp(-x)
    return 1.0 + math.expm1(-x) / x, (1.0 - e * (1.0 + x)) / (x * x)


def contact_length(z, r, w, b, p_t):
    """l = max(r·acos(1 − z/r), W/(b·p_t)): the rigid arc or the elastic tire's flat contact."""
    arc = r * math.acos(max(1.0 - z / r, -1.0)) if z > 0.0 else 0.0
    flat = w / (b * p_t) if w > 0.0 else 0.0
    return max(arc, flat)


# ------------------------------------------------------------------ the normal direction
def contact(d0, rate, k_t, c_t, z_rut, f_s, n, k, b, d, p_t):
    """(W, z): the tire's load and total depth below the original surface (penetration d0, rate
    ḋ0, stiffness k_t, damping c_t; rut z_rut, slip-sinkage factor f_s): the root in z of
    K_t·(d0 − z) + C_t·ḋ0 = W_soil(z/f_s) on [z_rut, max(z_rut, f_s·z_e)]."""
    lo = z_rut
    if d0 <= lo:
        return 0.0, lo                    # off the ground (or above the rut's floor)
    f_lo = k_t * (d0 - lo) + c_t * rate
    if f_lo <= 0.0:
        return 0.0, lo                    # the tire is leaving the ground: it does not pull
    if f_lo <= rigid_load(lo / f_s, n, k, b, d):
        return f_lo, lo                   # the compacted floor holds it
    hi = max(lo, f_s * elastic_sinkage(p_t, n, k))
    f_hi = k_t * (d0 - hi) + c_t * rate
    if f_hi >= rigid_load(hi / f_s, n, k, b, d):
        return max(f_hi, 0.0), hi         # elastic tire: flat contact at p_t
    # the root of g(z) = tire(z) − soil(z), decreasing: safeguarded Newton in a bracket
    hi = min(hi, d0 + c_t * rate / k_t)   # the tire's force is zero there, the soil's not
    e = 0.5 * (n + 0.5)                   # W_soil ∝ z^e
    z = 0.5 * (lo + hi)
    for _ in range(100):
        ws = rigid_load(z / f_s, n, k, b, d)
        g = k_t * (d0 - z) + c_t * rate - ws
        if g > 0.0:
            lo = z
        else:
            hi = z
        dg = -k_t - (e * ws / z if z > 0.0 else 0.0)
        zn = z - g / dg
        if not (lo < zn < hi):
            zn = 0.5 * (lo + hi)
        done = abs(zn - z) <= 1e-15 * z or hi - lo <= 1e-15 * hi
        z = zn
        if done:
            break
    return max(k_t * (d0 - z) + c_t * rate, 0.0), z


# ------------------------------------------------------------------ the ground's changes along x
def descent_slope(w, z, r, b, p_t):
    """σ = z/l: the slope over the contact length l (:func:`contact_length`) of a descent by the
    total depth z under load W (off the ground, W = 0: the rigid arc of a rut's floor z)."""
    l = contact_length(z, r, w, b, p_t)
    return z / l if l > 0.0 else 0.0


def ramp(w, z, d0, rate, k_t, c_t, zeta, dz):
    """(W, z): :func:`contact`'s equilibrium with the depth deepened by at most ``dz`` (travel
    times :func:`descent_slope`) from the last step's ``zeta``; where that holds it, the load is
    K_t·(d0 − z) + C_t·ḋ0 at the depth held (0 only above that ground and off the soil)."""
    if z <= zeta + dz:
        return w, z
    z = zeta + dz
    if w <= 0.0 and d0 <= z:
        return 0.0, z
    return max(k_t * (d0 - z) + c_t * rate, 0.0), z


# ------------------------------------------------------------------ the ruts
def rut_write(rut, track, x, y, z, dx):
    """The front wheel of ``track`` (0 left, 1 right) leaves a rut of depth z at (x, y):
    into the ring ``rut`` (2·NRUT·RUT_FIELDS) at x's cell."""
    cell = math.floor(x / dx)
    at = (track * NRUT + int(cell % NRUT)) * RUT_FIELDS
    rut[at], rut[at + 1], rut[at + 2] = z, cell, y


def rut_cell(rut, track, cell, y, half_width):
    """The depth of the rut ``cell`` of ``track``: 0 where the front wheel left none there (a
    cell written for another x, or a rut further than ``half_width`` across)."""
    at = (track * NRUT + int(cell % NRUT)) * RUT_FIELDS
    if rut[at + 1] == cell and abs(rut[at + 2] - y) <= half_width and rut[at] > 0.0:
        return rut[at]
    return 0.0


def rut_read(rut, track, x, y, dx, half_width):
    """The rut depth the front wheel of ``track`` left at (x, y), linear between the cells'
    centres (no steps of a cell), 0 where it left none."""
    u = x / dx - 0.5
    cell = math.floor(u)
    f = u - cell
    z0 = rut_cell(rut, track, cell, y, half_width)
    z1 = rut_cell(rut, track, cell + 1.0, y, half_width)
    return z0 + f * (z1 - z0)


# ------------------------------------------------------------------ one wheel's step
def soil_wheel(s, tan_a, omega, r_w, v_x, v_y, d0, rate, z_rut, soil, b, r, p_t, k_t, c_t,
               sigma, v_eps, zeta, j_spin, m_corner, dt):
    """One wheel's step: (s', tan_a', F_x, F_y, R_x (signed, along +e_x), R_z, z (total depth),
    R_c, μ_px (F_max/R_z), k (l/(2K))). ``soil``: (n, k_c, k_φ, c, φ (rad), K); b, r the tire's
    width and radius, p_t its inflation plus carcass pressure, k_t, c_t its radial spring-damper."""
    w, z = soil_contact(s, d0, rate, z_rut, soil, b, r, p_t, k_t, c_t)
    return soil_shear(s, tan_a, omega, r_w, v_x, v_y, w, z, z_rut, soil, b, r, p_t,
                      sigma, v_eps, zeta, j_spin, m_corner, dt)


def soil_contact(s, d0, rate, z_rut, soil, b, r, p_t, k_t, c_t):
    """(W, z) of :func:`contact` for slip s on ``soil``."""
    k = soil[1] / b + soil[2]
    return contact(d0, rate, k_t, c_t, z_rut, slip_sinkage_factor(s), soil[0], k, b, 2.0 * r, p_t)


def soil_shear(s, tan_a, omega, r_w, v_x, v_y, w, z, z_rut, soil, b, r, p_t,
               sigma, v_eps, zeta, j_spin, m_corner, dt):
    """The rest of :func:`soil_wheel`'s step at the W, z of :func:`soil_contact` (or :func:`ramp`)."""
    n, k_c, k_phi, c, phi, kj = soil[0], soil[1], soil[2], soil[3], soil[4], soil[5]
    k = k_c / b + k_phi
    r_c = compaction(z_rut, z, n, k, b) if w > 0.0 else 0.0
    l = contact_length(z, r, w, b, p_t) if w > 0.0 else 0.0
    f_peak = b * l * c + w * math.tan(phi) if w > 0.0 else 0.0
    # --- longitudinal relaxed slip, implicit Euler (tire.wheel_step's)
    v_t = omega * r_w
    g = dt / sigma
    v_ref = math.hypot(max(abs(v_t), abs(v_x)), v_eps)
    s_new = (s + g * (v_t - v_x)) / (1.0 + g * v_ref)
    lk = l / kj
    shape, slope = jh_shape(abs(s_new) * lk)
    c_x = f_peak * lk * slope                                   # ∂F_x/∂s
    d_x = 2.0 * zeta * math.sqrt(c_x * sigma * j_spin) / r_w
    f_x = f_peak * sign(s_new) * shape + d_x * (s_new - s) / dt
    f_x = min(max(f_x, -f_peak), f_peak)
    # --- lateral relaxed tan α, implicit Euler; Janosi–Hanamoto in the lateral shear
    a_new = (tan_a + g * v_y) / (1.0 + g * math.hypot(v_x, v_eps))
    shape_y, slope_y = jh_shape(abs(a_new) * lk)
    c_y = f_peak * lk * slope_y
    d_y = 2.0 * zeta * math.sqrt(c_y * sigma * m_corner)
    f_y = -(f_peak * sign(a_new) * shape_y + d_y * (a_new - tan_a) / dt)
    room = math.sqrt(max(f_peak * f_peak - f_x * f_x, 0.0))
    f_y = min(max(f_y, -room), room)
    # --- compaction resistance, opposing travel
    r_x = -r_c * v_x / math.sqrt(v_x * v_x + V_ROLL_REG * V_ROLL_REG)
    return s_new, a_new, f_x, f_y, r_x, w, z, r_c, (f_peak / w if w > 0.0 else 0.0), 0.5 * lk


def soil_wheels(s, tan_a, omega, r_w, v_x, v_y, d0, rate, z_rut, soil, b, r, p_t, k_t, c_t,
                sigma, v_eps, zeta, j_spin, m_corner, dt):
    """:func:`soil_wheel` over 1-D arrays: a (10, N) array."""
    m = s.shape[0]
    res = np.empty((10, m))
    for i in range(m):
        one = soil_wheel(s[i], tan_a[i], omega[i], r_w[i], v_x[i], v_y[i], d0[i], rate[i], z_rut[i], soil, b,
                         r, p_t, k_t, c_t, sigma, v_eps, zeta, j_spin, m_corner, dt)
        for q in range(10):
            res[q, i] = one[q]
    return res
