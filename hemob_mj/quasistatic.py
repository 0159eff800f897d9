"""The paper's quasi-static model of the 4x4 driveline (Eqs. 1–23), vectorized over u.

Given per-wheel R_z, μ_px, k, f_r, r_w^0 and a driveline state, solve the steady wheel
forces and slips that satisfy at once:

* Eq. 15 per wheel (inverted: s = −ln(1 − F/(μ_px·R_z))/k), with the paper's slip
  definition turned into wheel speed per unit V_x:  ω/V_x = 1/(r·(1 − s)) driving,
  (1 + s)/r braking;
* open differentials: equal torques on the two wheels of an axle, F_i = T_axle/(2·r_i)
  (so the weaker wheel limits its partner: an axle carries at most 2·min(μ·R_z·r));
* the driveline: conventional — the interaxle open diff splits torque 50/50, so the
  axles carry equal torques; HE-PTU at u — the kinematic link ω_front = ω_0/(u·u_fd),
  ω_rear = ω_0/u_fd (rear rigid to the input), the ring brake supplying whatever
  torque split that needs (Eqs. 16, 17, 20);
* the force balance Eq. 1: Σ F_x = F_xΣ (the demand).

Outputs then give V_x per ω_0, r_a^0, m_Hi, s_δa and η_vmp (Eqs. 2–23), and the power
lost to slip and brake (the `power` protocol's objective). A wheel whose demand exceeds
μ_px·R_z cannot be held: that candidate is marked infeasible.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import indices as ix
from .tire import slip_from_force

_EDGE = 1.0 - 1e-9
ITERATIONS = 32        # bisection halvings of the HE-PTU torque split (the compiled twin's too)


@dataclass(frozen=True)
class WheelTerrain:
    """Per-wheel inputs, arrays of 4 (FL, FR, RL, RR)."""
    r_z: np.ndarray
    mu: np.ndarray
    k: np.ndarray
    f_r: np.ndarray
    r_w: np.ndarray

    @classmethod
    def uniform(cls, r_z=5886.0, mu=0.55, k=7.5, f_r=0.12, r_w=0.46):
        f = lambda x: np.broadcast_to(np.asarray(x, float), (4,)).copy()
        return cls(f(r_z), f(mu), f(k), f(f_r), f(r_w))

    @property
    def rolling_resistance(self) -> float:
        return float(np.sum(self.f_r * self.r_z))


@dataclass(frozen=True)
class Gearing:
    u_fd: float = 5.0
    K: float = 2.0
    u_lock: float = 0.95

    @property
    def g_f(self) -> float:
        return self.u_lock * self.u_fd / (1.0 + self.K)

    @classmethod
    def of(cls, v) -> Gearing:
        d = v.driveline
        return cls(d.u_fd, d.K, d.u_lock)


def slip_of(f, mu, r_z, k):
    """Eq. 15 inverted (tire.slip_from_force); a saturated demand gives a finite, very large slip."""
    fmax = mu * r_z * _EDGE
    return slip_from_force(np.clip(f, -fmax, fmax), mu, r_z, k)


def omega_per_vx(s, r):
    """Wheel speed per unit V_x from the slip definition (driving / braking branch)."""
    return np.where(s >= 0, 1.0 / (r * (1.0 - np.minimum(s, _EDGE))), (1.0 + s) / r)


def _axle(T, w: WheelTerrain, idx):
    """Forces, slips and mean ω/V_x of one axle carrying wheel torque T (batch)."""
    r = w.r_w[idx]
    F = T[..., None] / (2.0 * r)
    s = slip_of(F, w.mu[idx], w.r_z[idx], w.k[idx])
    g = omega_per_vx(s, r).mean(axis=-1)
    return F, s, g


def axle_torque_limit(w: WheelTerrain, idx) -> float:
    """Largest axle torque an open diff passes: both wheels get the weaker one's limit."""
    return float(2.0 * np.min(w.mu[idx] * w.r_z[idx] * w.r_w[idx]))


def max_total_force(w: WheelTerrain, driveline: str):
    """Largest Σ F_x the driveline can transmit (all-open: axles equal ⇒ bounded by the
    weaker axle; equal radii reduce it to 4·min μ·R_z; HE-PTU: each axle to its own limit)."""
    Tf, Tr = _limits(w)
    if driveline == "conventional":
        T = min(Tf, Tr)
        return T * (np.sum(1 / (2 * w.r_w[:2])) + np.sum(1 / (2 * w.r_w[2:])))
    return Tf * np.sum(1 / (2 * w.r_w[:2])) + Tr * np.sum(1 / (2 * w.r_w[2:]))


def _limits(w):
    return axle_torque_limit(w, slice(0, 2)), axle_torque_limit(w, slice(2, 4))


def solve(w: WheelTerrain, driveline: str, f_total, u=1.0, gear: Gearing = Gearing(),
          iterations: int = ITERATIONS) -> dict:
    """Steady state at total circumferential force ``f_total`` (Eq. 1), batch over ``u``.

    Returns arrays with a leading batch dimension: F (B, 4), s (B, 4), T_axle (B, 2),
    omega_per_vx (B, 4), eta_vmp (B,), omega0_per_vx (B,), r_a0 (B,), r_a_star0,
    m_h (B, 2), s_delta_a (B,), p_loss_per_vx (B,) (slip + brake power / V_x, in N),
    p_brake_per_vx (B,), feasible (B,).
    """
    u = np.atleast_1d(np.asarray(u, float))
    B = u.shape[0]
    f_total = np.broadcast_to(np.asarray(f_total, float), (B,))
    a_f = np.sum(1.0 / (2.0 * w.r_w[:2]))   # Σ F per unit axle torque
    a_r = np.sum(1.0 / (2.0 * w.r_w[2:]))
    Tf_max, Tr_max = _limits(w)
    front, rear = slice(0, 2), slice(2, 4)
    if driveline == "conventional":
        T = f_total / (a_f + a_r)
        Tf, Tr = T, T.copy()
    else:
        # g_front(T_f) − g_rear(T_r(T_f))/u is increasing in T_f: bisection, batch-wise
        lo = np.full(B, -Tf_max * _EDGE)
        hi = np.full(B, Tf_max * _EDGE)
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            Tr_mid = np.clip((f_total - mid * a_f) / a_r, -Tr_max * _EDGE, Tr_max * _EDGE)
            h = _axle(mid, w, front)[2] - _axle(Tr_mid, w, rear)[2] / u
            up = h > 0
            hi = np.where(up, mid, hi)
            lo = np.where(up, lo, mid)
        Tf = 0.5 * (lo + hi)
        Tr = (f_total - Tf * a_f) / a_r
    Ff, sf, gf = _axle(Tf, w, front)
    Fr, sr, gr = _axle(Tr, w, rear)
    F = np.concatenate([Ff, Fr], axis=-1)
    s = np.concatenate([sf, sr], axis=-1)
    g = np.concatenate([omega_per_vx(sf, w.r_w[front]), omega_per_vx(sr, w.r_w[rear])], axis=-1)
    feasible = (np.abs(Tf) < Tf_max) & (np.abs(Tr) < Tr_max)
    K_a = ix.axle_stiffness(w.mu, w.r_z, w.k)
    r_a = ix.axle_radius(w.r_w)
    ras = ix.rolling_radius_star(K_a, r_a, gear.u_fd)
    if driveline == "conventional":
        u_eff = np.ones(B)
        w0 = gear.u_fd * 0.5 * (gf + gr)          # ω_0 per V_x through the interaxle diff
        p_brake = np.zeros(B)
    else:
        u_eff = u
        w0 = gear.u_fd * gr                        # rear rigid to the input
        feasible &= np.isclose(gf * u, gr, rtol=1e-6)       # the bisection found the link
        # ring brake: T_B = K/(1+K)·T_carrier, T_carrier = T_f/g_f; ω_r = ω_0·(u_lock/u − 1)/K
        t_b = gear.K / (1.0 + gear.K) * Tf / gear.g_f
        w_r = w0 * (gear.u_lock / u - 1.0) / gear.K
        p_brake = -t_b * w_r                       # ≥ 0 when the brake dissipates
        # a passive brake cannot drive the ring: above u_lock it needs T_f ≥ 0
        feasible &= (u <= gear.u_lock + 1e-12) | (Tf >= -1e-9)
        p_brake = np.maximum(p_brake, 0.0)
    ra0 = ix.rolling_radius_generalized(K_a, r_a, ix.axle_ratios(u_eff, gear.u_fd))
    eta = 1.0 / (w0 * ras)                         # V_x / (ω_0·r_a*^0), Eq. 23
    v_a_per_vx = w0 * ra0
    p_slip = np.sum(F * (g * w.r_w - 1.0), axis=-1)   # Σ F_i·(V_t,i − V_x)/V_x
    return {"F": F, "s": s, "T_axle": np.stack([Tf, Tr], axis=-1), "omega_per_vx": g,
            "eta_vmp": np.where(feasible, eta, 0.0), "omega0_per_vx": w0, "r_a0": ra0,
            "r_a_star0": ras, "m_h": ix.kinematic_discrepancy(ra0, ix.axle_ratios(u_eff, gear.u_fd), r_a),
            "s_delta_a": 1.0 - 1.0 / v_a_per_vx, "p_loss_per_vx": p_slip + p_brake,
            "p_slip_per_vx": p_slip, "p_brake_per_vx": p_brake, "feasible": feasible,
            "wmi": ix.wmi(F, w.mu, w.r_z, 1.0)}


def solve_speed(w: WheelTerrain, driveline: str, omega0: float, u=1.0, gear: Gearing = Gearing(),
                drag_coeff: float = 0.0, grade_force: float = 0.0, iterations: int = 8) -> dict:
    """Steady state at input speed ω_0 with the resistance to motion of Eq. 1
    (Σ f_r·R_z + ½ρC_dA·V_x² + W·sin θ): a fixed point on V_x."""
    u = np.atleast_1d(np.asarray(u, float))
    v_x = np.full(u.shape, omega0 * float(np.mean(w.r_w)) / gear.u_fd)
    for _ in range(iterations):
        f = w.rolling_resistance + drag_coeff * v_x * np.abs(v_x) + grade_force
        out = solve(w, driveline, f, u, gear)
        v_x = omega0 / out["omega0_per_vx"]
    out["v_x"] = v_x
    out["f_total"] = f
    return out
