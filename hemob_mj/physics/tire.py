"""Tire–terrain force law (docs/reference/model.md, tire forces), Eq. 15: state in, forces out, no
MuJoCo; the Python form of the plugin's (src/tire.c; tests hold them equal). Arrays are in
wheel order FL, FR, RL, RR.

Longitudinal: the slip s (the paper's s_δ, driving-positive) is a relaxed state,

    σ·ds/dt + V_ε·s = V_t − V_x,    V_t = ω·r_w^0,   V_ε = sqrt(max(|V_t|, |V_x|)² + v_ε²),

whose steady state is s = (V_t − V_x)/max(|V_t|, |V_x|) to a relative error (v_ε/V)²/2
(5e-5 at 1 m/s; max(...) + v_ε would err by v_ε/V, past 1e-3 at large slip near 1 m/s).
An implicit Euler step keeps it stable near standstill, where the unrelaxed slip is stiff.
The force is Eq. 15 made odd,

    F_x = μ_px·R_z·sign(s)·(1 − exp(−k·|s|)),

plus a carcass damping D·ds/dt, zero in steady state: without it the wheel and the relaxed
slip are a lightly damped oscillator (ω_n² = r²C/(σJ), C = ∂F_x/∂s, damping ratio
V/(2σω_n) → 0 at low speed; Pacejka, Tire and Vehicle Dynamics, §7.2, adds such damping for
this reason). D = 2ζ·sqrt(C·σ·J)/r gives the wheel–slip mode damping ratio ζ at standstill.
|F_x| never exceeds μ_px·R_z.

Lateral: the same relaxed form for tan α (steady state V_y/|V_x|),
F_y = −μ_py·R_z·sign(α)(1 − exp(−k_α|α|)), μ_py = μ_px, with damping on the corner mass; if
|F| > μ_px·R_z, F_y alone is scaled.

Rolling resistance R_x = f_r·R_z opposes the wheel's travel (regularized below V_ROLL_REG,
continuous through standstill).

The law is written a wheel at a time (:func:`wheel_step`, :func:`normal_force_one`); the
broadcasting functions (:func:`tire_step`, :func:`normal_force`, :func:`traction`) loop over it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

V_ROLL_REG = 0.1  # m/s, rolling-resistance regularization speed


@dataclass(frozen=True)
class TireParams:
    sigma: float            # m, relaxation length (longitudinal and lateral)
    v_eps: float            # m/s
    k_alpha: float          # 1/rad
    zeta: float             # damping ratio of the slip modes at standstill
    spin_inertia: float     # kg·m², J of one wheel
    corner_mass: float      # kg, vehicle mass per wheel (lateral mode)

    @classmethod
    def from_vehicle(cls, v) -> TireParams:
        return cls(v.tire.relaxation_length, v.tire.v_eps, v.tire.k_alpha,
                   v.tire.carcass_damping_ratio, v.wheel.spin_inertia, v.total_mass / 4.0)


def sign(x):
    """sign(x) as a float, 0 at 0 (and at NaN)."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def traction_one(s, mu, r_z, k):
    """F_x of Eq. 15, odd in s: μ_px·R_z·sign(s)·(1 − exp(−k|s|))."""
    return mu * r_z * sign(s) * (1.0 - math.exp(-k * abs(s)))


def wheel_step(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r,
               sigma, v_eps, k_alpha, zeta, j_spin, m_corner, dt):
    """One wheel's step of the law: (s', tan_a', F_x, F_y, R_x) (see :func:`tire_step`)."""
    v_t = omega * r_w
    # --- longitudinal relaxed slip, implicit Euler
    g = dt / sigma
    v_ref = math.hypot(max(abs(v_t), abs(v_x)), v_eps)
    s_new = (s + g * (v_t - v_x)) / (1.0 + g * v_ref)
    f_peak = mu * r_z
    c_x = f_peak * k * math.exp(-k * abs(s_new))               # ∂F_x/∂s
    d_x = 2.0 * zeta * math.sqrt(c_x * sigma * j_spin) / r_w
    f_x = traction_one(s_new, mu, r_z, k) + d_x * (s_new - s) / dt
    f_x = min(max(f_x, -f_peak), f_peak)
    # --- lateral relaxed slip angle (tan α), implicit Euler
    a_new = (tan_a + g * v_y) / (1.0 + g * math.hypot(v_x, v_eps))
    alpha = math.atan(a_new)
    c_y = f_peak * k_alpha * math.exp(-k_alpha * abs(alpha))
    d_y = 2.0 * zeta * math.sqrt(c_y * sigma * m_corner)
    f_y = -(f_peak * sign(alpha) * (1.0 - math.exp(-k_alpha * abs(alpha))) + d_y * (a_new - tan_a) / dt)
    # --- combined: keep F_x exactly, scale F_y into the friction circle
    room = math.sqrt(max(f_peak * f_peak - f_x * f_x, 0.0))
    f_y = min(max(f_y, -room), room)
    # --- rolling resistance, opposing travel
    r_x = -f_r * r_z * v_x / math.sqrt(v_x * v_x + V_ROLL_REG * V_ROLL_REG)
    return s_new, a_new, f_x, f_y, r_x


def wheel_steps(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r,
                sigma, v_eps, k_alpha, zeta, j_spin, m_corner, dt):
    """:func:`wheel_step` over 1-D arrays: a (5, n) array of (s', tan_a', F_x, F_y, R_x)."""
    n = s.shape[0]
    out = np.empty((5, n))
    for i in range(n):
        a, b, c, d, e = wheel_step(s[i], tan_a[i], omega[i], r_w[i], v_x[i], v_y[i], r_z[i], mu[i], k[i],
                                   f_r[i], sigma, v_eps, k_alpha, zeta, j_spin, m_corner, dt)
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = a, b, c, d, e
    return out


def normal_force_one(defl, rate, stiffness, damping):
    """R_z of the radial tire spring-damper; zero off the ground, never pulling."""
    if defl > 0.0:
        return max(stiffness * defl + damping * rate, 0.0)
    return 0.0


def _normal_forces(defl, rate, stiffness, damping):
    out = np.empty(defl.shape[0])
    for i in range(defl.shape[0]):
        out[i] = normal_force_one(defl[i], rate[i], stiffness[i], damping[i])
    return out


def _tractions(s, mu, r_z, k):
    out = np.empty(s.shape[0])
    for i in range(s.shape[0]):
        out[i] = traction_one(s[i], mu[i], r_z[i], k[i])
    return out


def _flat(*xs):
    """The arguments broadcast together, as contiguous 1-D float arrays, and their shape."""
    b = np.broadcast_arrays(*[np.asarray(x, dtype=float) for x in xs])
    return [np.ascontiguousarray(x).ravel() for x in b], b[0].shape


def _shaped(x, shape):
    return x.reshape(shape) if shape else float(x[0])


def traction(s, mu, r_z, k):
    """F_x of Eq. 15, odd in s: μ_px·R_z·sign(s)·(1 − exp(−k|s|)) (broadcast)."""
    (s, mu, r_z, k), shape = _flat(s, mu, r_z, k)
    return _shaped(_tractions(s, mu, r_z, k), shape)


def slip_from_force(f_x, mu, r_z, k):
    """Inverse of Eq. 15: s = −ln(1 − |F_x|/(μ_px·R_z))/k·sign(F_x) (inf at saturation)."""
    ratio = np.abs(f_x) / (mu * r_z)
    with np.errstate(divide="ignore"):
        return np.sign(f_x) * -np.log1p(-np.minimum(ratio, 1.0)) / k


def slip_definition(v_t, v_x):
    """The paper's slip: (V_t − V_x)/max(|V_t|, |V_x|); 0 where both are 0."""
    den = np.maximum(np.abs(v_t), np.abs(v_x))
    return np.divide(v_t - v_x, den, out=np.zeros_like(den, dtype=float), where=den > 0)


def normal_force(deflection, deflection_rate, stiffness, damping):
    """R_z of the radial tire spring-damper; zero off the ground, never pulling (broadcast)."""
    xs, shape = _flat(deflection, deflection_rate, stiffness, damping)
    return _shaped(_normal_forces(*xs), shape)


def tire_step(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r, p: TireParams, dt):
    """Advance the slip states by dt: inputs (arrays of 4, or shapes that broadcast) s, tan_a
    (relaxed slip states), ω (rad/s), r_w^0 (m), V_x, V_y (m/s, wheel centre in the contact
    frame), R_z (N), μ_px, k, f_r; returns (s', tan_a', F_x, F_y, R_x), R_x signed along +e_x."""
    xs, shape = _flat(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r)
    out = wheel_steps(*xs, float(p.sigma), float(p.v_eps), float(p.k_alpha), float(p.zeta),
                      float(p.spin_inertia), float(p.corner_mass), float(dt))
    return tuple(_shaped(out[q], shape) for q in range(5))
