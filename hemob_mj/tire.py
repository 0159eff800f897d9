"""Tire–terrain force law (physics.md §4): pure, vectorized over the four wheels.

State in, forces out; no MuJoCo here, so the law can be checked against closed
forms and replaced by a compiled twin. Arrays are in wheel order FL, FR, RL, RR.

Longitudinal: the slip s (the paper's s_δ, driving-positive) is a relaxed state,

    σ·ds/dt + V_ε·s = V_t − V_x,    V_t = ω·r_w^0,   V_ε = sqrt(max(|V_t|, |V_x|)² + v_ε²),

whose steady state is s = (V_t − V_x)/max(|V_t|, |V_x|) to a relative error
(v_ε/V)²/2 (5e-5 at 1 m/s; physics.md writes max(...) + v_ε, whose error v_ε/V
would exceed its own 1e-3 bound at large slip near 1 m/s). It is advanced
with an implicit Euler step, so it stays stable where the unrelaxed slip would be
stiff (near standstill). The force is Eq. 15 made odd,

    F_x = μ_px·R_z·sign(s)·(1 − exp(−k·|s|)),

plus a carcass damping term D·ds/dt that vanishes in steady state. Without it the
wheel and the relaxed slip form a lightly damped oscillator (ω_n² = r²C/(σJ),
C = ∂F_x/∂s, damping ratio V/(2σω_n) → 0 at low speed): Pacejka (Tire and Vehicle
Dynamics, §7.2) adds such low-speed damping for the same reason. D is chosen so
the wheel–slip mode has damping ratio ζ at standstill: D = 2ζ·sqrt(C·σ·J)/r.
|F_x| never exceeds μ_px·R_z.

Lateral: the same relaxed form for tan α (steady state V_y/|V_x|), F_y = −μ_py·R_z·sign(α)(1 − exp(−k_α|α|)),
μ_py = μ_px, with damping on the corner mass; if |F| > μ_px·R_z, F_y alone is scaled.

Rolling resistance R_x = f_r·R_z opposes the wheel's travel (regularized below
V_ROLL_REG so that it is continuous through standstill).
"""
from __future__ import annotations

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


def traction(s, mu, r_z, k):
    """F_x of Eq. 15, odd in s: μ_px·R_z·sign(s)·(1 − exp(−k|s|))."""
    return mu * r_z * np.sign(s) * (1.0 - np.exp(-k * np.abs(s)))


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
    """R_z of the radial tire spring-damper; zero off the ground, never pulling."""
    r = stiffness * deflection + damping * deflection_rate
    return np.where(deflection > 0.0, np.maximum(r, 0.0), 0.0)


def tire_step(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r, p: TireParams, dt):
    """Advance the slip states by dt and return the forces on the wheel.

    Inputs (arrays of 4): s, tan_a (relaxed slip states), ω (rad/s), r_w^0 (m),
    V_x, V_y (m/s, wheel centre in the contact frame), R_z (N), μ_px, k, f_r.
    Returns (s', tan_a', F_x, F_y, R_x): R_x is signed, acting along +e_x.
    """
    v_t = omega * r_w
    # --- longitudinal relaxed slip, implicit Euler
    g = dt / p.sigma
    v_ref = np.hypot(np.maximum(np.abs(v_t), np.abs(v_x)), p.v_eps)
    s_new = (s + g * (v_t - v_x)) / (1.0 + g * v_ref)
    f_peak = mu * r_z
    c_x = f_peak * k * np.exp(-k * np.abs(s_new))               # ∂F_x/∂s
    d_x = 2.0 * p.zeta * np.sqrt(c_x * p.sigma * p.spin_inertia) / r_w
    f_x = traction(s_new, mu, r_z, k) + d_x * (s_new - s) / dt
    f_x = np.clip(f_x, -f_peak, f_peak)
    # --- lateral relaxed slip angle (tan α), implicit Euler
    a_new = (tan_a + g * v_y) / (1.0 + g * np.hypot(v_x, p.v_eps))
    alpha = np.arctan(a_new)
    c_y = f_peak * p.k_alpha * np.exp(-p.k_alpha * np.abs(alpha))
    d_y = 2.0 * p.zeta * np.sqrt(c_y * p.sigma * p.corner_mass)
    f_y = -(f_peak * np.sign(alpha) * (1.0 - np.exp(-p.k_alpha * np.abs(alpha)))
            + d_y * (a_new - tan_a) / dt)
    # --- combined: keep F_x exactly, scale F_y into the friction circle
    room = np.sqrt(np.maximum(f_peak * f_peak - f_x * f_x, 0.0))
    f_y = np.clip(f_y, -room, room)
    # --- rolling resistance, opposing travel
    r_x = -f_r * r_z * v_x / np.sqrt(v_x * v_x + V_ROLL_REG * V_ROLL_REG)
    return s_new, a_new, f_x, f_y, r_x
