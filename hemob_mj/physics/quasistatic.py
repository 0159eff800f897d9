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

:func:`solve` is the batch model with every output. The controllers' per-instant solve and
choice (:func:`qs_heptu_batch`, :func:`qs_choose`, :func:`choose_among`) are scalar loops, the
Python form of the plugin's (src/controllers.c, hm_qs_*; tests hold them equal).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hemob_mj.physics import indices as ix
from hemob_mj.physics.tire import sign as _sign
from hemob_mj.physics.tire import slip_from_force

_EDGE = 1.0 - 1e-9
ITERATIONS = 32        # bisection halvings of the HE-PTU torque split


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


# ------------------------------------------------------------------ the differentials (docs/drivelines.md)
def diff_capacity(kind: str, a: float, b: float, bias: float = 3.0, preload: float = 0.0,
                  ramp: float = 0.0, capacity: float = 0.0) -> tuple[float, float]:
    """The two output torques at the largest input torque a differential passes with each
    output within its limit (``a``, ``b`` ≥ 0, in the outputs' units), its quasi-static law
    in place of the open differential's torque equality:

    * open: T_a = T_b, so both stop at the weaker output's limit, 2·min(a, b);
    * locked: a speed equality, any split: each output to its own limit, a + b;
    * Torsen: T_high ≤ TBR·T_low: min(a + b, (1 + TBR)·min(a, b));
    * clutch: |T_a − T_b| ≤ T_pre + c·|T_a + T_b|: the weaker at its limit m, the other at
      m + T_pre + c·T, so T = (2m + T_pre)/(1 − c), at most a + b;
    * vectoring (an open differential and a clutch of ``capacity`` to either output): the
      stronger output up to the weaker's limit plus the clutch's, |ΔT| ≤ capacity.
    """
    lo, hi = min(a, b), max(a, b)
    if kind == "open":
        t_lo, t_hi = lo, lo
    elif kind == "locked":
        t_lo, t_hi = lo, hi
    elif kind == "torsen":
        t_lo, t_hi = lo, min(hi, bias * lo)
    elif kind == "vectoring":
        t_lo, t_hi = lo, min(hi, lo + capacity)
    elif kind == "clutch":
        total = (2.0 * lo + preload) / (1.0 - ramp) if ramp < 1.0 else math.inf
        t_lo, t_hi = lo, min(hi, total - lo)
    else:
        raise ValueError(f"differential: unknown {kind!r}")
    return (t_lo, t_hi) if a <= b else (t_hi, t_lo)


def traction_limit(w: WheelTerrain, layout, gear: Gearing = Gearing()) -> float:
    """The largest Σ F_x a driveline of differentials (a driveline.DiffLayout) transmits on the
    wheels ``w``: each wheel to at most μ_px·R_z·r_w^0 of torque, each axle's differential to
    :func:`diff_capacity` of its wheels, the center's to that of its axles (prop torques,
    ÷u_fd); an axle held below its capacity by the center scales its wheels' torques alike.
    The HE-PTU's center sets the split itself (its brake): each axle to its own capacity.
    All open, this is :func:`max_total_force`'s ``conventional`` (the weaker axle's limit)."""
    lim = w.mu * w.r_z * w.r_w
    kw = dict(bias=layout.torsen_bias, preload=layout.clutch_preload, ramp=layout.clutch_ramp,
              capacity=layout.vectoring_capacity)
    axles = []
    for idx, kind in ((slice(0, 2), layout.front_axle), (slice(2, 4), layout.rear_axle)):
        tl, tr = diff_capacity(kind, *lim[idx], **kw)
        force = tl / w.r_w[idx][0] + tr / w.r_w[idx][1]
        axles.append((tl + tr, force))
    (tf, ff), (tr_, fr) = axles
    if layout.center == "heptu":
        return float(ff + fr)
    # the center's outputs are the props: axle torque / u_fd (the clutch preload in prop units)
    pf, pr = diff_capacity(layout.center, tf / gear.u_fd, tr_ / gear.u_fd, **kw)
    share_f = pf * gear.u_fd / tf if tf > 0 else 0.0
    share_r = pr * gear.u_fd / tr_ if tr_ > 0 else 0.0
    return float(share_f * ff + share_r * fr)


def grade_demand_and_loads(v, grade: float, f_r: float, speed: float = 0.0):
    """(Σ F_x demand, per-wheel R_z) of steady climbing: W·sin θ + f_r·W·cos θ + drag, the axle
    loads with the load transfer of the CG height (docs/mobility-maps.md)."""
    from hemob_mj.inputs.vehicle import G
    th = math.atan(grade)
    W = v.total_mass * G
    L, h = v.geometry.wheelbase, v.chassis.cg_height
    n_f = W * (math.cos(th) * L / 2 - math.sin(th) * h) / L
    n_r = W * (math.cos(th) * L / 2 + math.sin(th) * h) / L
    drag = 0.5 * v.aero.rho * v.aero.cda * speed ** 2
    return W * math.sin(th) + f_r * W * math.cos(th) + drag, np.array([n_f / 2, n_f / 2, n_r / 2, n_r / 2])


def grade_limit(v, layout, mu: float, f_r: float, k: float = 10.0, speed: float = 0.0) -> float:
    """The steepest uniform grade (tan θ) a driveline climbs steadily on ground of μ_px, f_r:
    where :func:`traction_limit` meets the demand (bisection on tan θ). All open it is
    (μ − f_r)/(1 + 2μh/L), the unloaded front axle's limit; axles coupled kinematically by
    the whole weight (a locked center, the HE-PTU) μ − f_r (docs/mobility-maps.md)."""
    gear = Gearing.of(v)

    def margin(g):
        f, rz = grade_demand_and_loads(v, g, f_r, speed)
        w = WheelTerrain(rz, np.full(4, mu), np.full(4, k), np.full(4, f_r), v.rolling_radius)
        return traction_limit(w, layout, gear) - f
    lo, hi = 0.0, 5.0
    if margin(lo) < 0:
        return 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if margin(mid) >= 0 else (lo, mid)
    return lo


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


# ------------------------------------------------------------------ the HE-PTU solve and the choice, scalar
QS_EDGE = 1.0 - 1e-9


def _qs_slip(f, mu, r_z, k):
    fmax = mu * r_z * QS_EDGE
    f = min(max(f, -fmax), fmax)
    ratio = min(abs(f) / (mu * r_z), 1.0)
    return _sign(f) * -math.log1p(-ratio) / k


def _qs_g(s, r):
    if s >= 0:
        return 1.0 / (r * (1.0 - min(s, QS_EDGE)))
    return (1.0 + s) / r


def _qs_axle_g(T, r_z, mu, k, r_w, i0):
    s0 = _qs_slip(T / (2.0 * r_w[i0]), mu[i0], r_z[i0], k[i0])
    s1 = _qs_slip(T / (2.0 * r_w[i0 + 1]), mu[i0 + 1], r_z[i0 + 1], k[i0 + 1])
    return (_qs_g(s0, r_w[i0]) + _qs_g(s1, r_w[i0 + 1])) / 2.0


def _qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock):
    """What every candidate of a solve shares: Σ F per unit axle torque (front, rear), the
    axle torque limits, r_a*^0 and the planetary's g_f."""
    a_f = 1.0 / (2.0 * r_w[0]) + 1.0 / (2.0 * r_w[1])
    a_r = 1.0 / (2.0 * r_w[2]) + 1.0 / (2.0 * r_w[3])
    Tf_max = 2.0 * min(mu[0] * r_z[0] * r_w[0], mu[1] * r_z[1] * r_w[1])
    Tr_max = 2.0 * min(mu[2] * r_z[2] * r_w[2], mu[3] * r_z[3] * r_w[3])
    K1 = mu[0] * r_z[0] * k[0] + mu[1] * r_z[1] * k[1]
    K2 = mu[2] * r_z[2] * k[2] + mu[3] * r_z[3] * k[3]
    r1 = (r_w[0] + r_w[1]) / 2.0
    r2 = (r_w[2] + r_w[3]) / 2.0
    ras = (K1 * r1 + K2 * r2) / (u_fd * (K1 + K2))
    g_f = u_lock * u_fd / (1.0 + K)
    return a_f, a_r, Tf_max, Tr_max, ras, g_f


def _qs_wheel_dg(T, r_z, mu, k, r):
    """d(ω/V_x)/dT of one wheel at axle torque T (the derivative of _qs_g∘_qs_slip; zero
    where the force or the slip is clipped)."""
    F = T / (2.0 * r)
    murz = mu * r_z
    if abs(F) >= murz * QS_EDGE:
        return 0.0
    s = _sign(F) * -math.log1p(-min(abs(F) / murz, 1.0)) / k
    ds_dF = 1.0 / (k * (murz - abs(F)))
    if s >= 0:
        if s >= QS_EDGE:
            return 0.0
        return ds_dF / (2.0 * r) / (r * (1.0 - s) * (1.0 - s))
    return ds_dF / (2.0 * r) / r


def _qs_wheel_gdg(T, r_z, mu, k, r):
    """(_qs_g(_qs_slip(F), r), _qs_wheel_dg) of one wheel at axle torque T from one slip, the
    same bits as the two apart (below the clip the clipped force is F itself)."""
    F = T / (2.0 * r)
    murz = mu * r_z
    fmax = murz * QS_EDGE
    f = min(max(F, -fmax), fmax)
    s = _sign(f) * -math.log1p(-min(abs(f) / murz, 1.0)) / k
    g = _qs_g(s, r)
    if abs(F) >= fmax:
        return g, 0.0
    ds_dF = 1.0 / (k * (murz - abs(F)))
    if s >= 0:
        if s >= QS_EDGE:
            return g, 0.0
        return g, ds_dF / (2.0 * r) / (r * (1.0 - s) * (1.0 - s))
    return g, ds_dF / (2.0 * r) / r


QS_NEWTON = 0         # iterations = 0: the torque split by safeguarded Newton, to full precision
QS_NEWTON_MAX = 80    # its iterations at most (each halves the bracket at least when Newton fails)
QS_SLOPE_CHANGE = 0.01  # a step below tolerance converges where dh moved less than this since the last


def _qs_h(tf, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max):
    """h = g_front(T_f) − g_rear(T_r)/u at front axle torque ``tf``, T_r the rest of the
    demand clipped to its limit (:func:`solve`'s residual, in its operations)."""
    tr = min(max((f_total - tf * a_f) / a_r, -Tr_max * QS_EDGE), Tr_max * QS_EDGE)
    return _qs_axle_g(tf, r_z, mu, k, r_w, 0) - _qs_axle_g(tr, r_z, mu, k, r_w, 2) / ub


def _qs_split(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0):
    """The front axle torque T_f at which g_front(T_f) = g_rear(T_r(T_f))/u (Eqs. 16, 17, 20;
    h = g_front − g_rear/u increases with T_f). ``iterations`` > 0: :func:`solve`'s bisection,
    in its operations (2^-iterations of the bracket); QS_NEWTON: Newton's method from ``x0`` on
    the same bracket, halving it whenever a step leaves it, until the step is below 1e-14 of the
    bracket (32 halvings leave 2e-10 of it) where dh held since the last iterate, and where it
    did not (or at the first) until h changes sign just past the step."""
    return _qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0)[0]


def _qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0):
    """:func:`_qs_split` as (T_f, the four wheels' ω/V_x at T_f, whether they are known): where
    Newton's last step is below half an ulp, T_f is the iterate whose ω/V_x it has just computed
    in _qs_candidate's operations (the rear torque unclipped), so the candidate reuses them."""
    lo = -Tf_max * QS_EDGE
    hi = Tf_max * QS_EDGE
    if iterations > 0:
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if _qs_h(mid, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max) > 0:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi), 0.0, 0.0, 0.0, 0.0, False
    tol = 1e-14 * (hi - lo)
    x = min(max(x0, lo), hi) if math.isfinite(x0) else 0.0
    ratio = a_f / a_r
    dh_last = math.nan
    for _ in range(QS_NEWTON_MAX):
        tr_raw = (f_total - x * a_f) / a_r
        tr = min(max(tr_raw, -Tr_max * QS_EDGE), Tr_max * QS_EDGE)
        # h as _qs_axle_g's front minus rear / u, and its derivative, one slip a wheel
        g0, d0 = _qs_wheel_gdg(x, r_z[0], mu[0], k[0], r_w[0])
        g1, d1 = _qs_wheel_gdg(x, r_z[1], mu[1], k[1], r_w[1])
        g2, d2 = _qs_wheel_gdg(tr, r_z[2], mu[2], k[2], r_w[2])
        g3, d3 = _qs_wheel_gdg(tr, r_z[3], mu[3], k[3], r_w[3])
        h = (g0 + g1) / 2.0 - (g2 + g3) / 2.0 / ub
        dh = 0.5 * (d0 + d1)
        if tr == tr_raw:
            dh += ratio * 0.5 * (d2 + d3) / ub
        if h > 0:
            hi = x
        else:
            lo = x
        step = h / dh if dh > 0.0 else math.nan
        if abs(step) <= tol:             # converged (h = 0 included) …
            xc = x - step
            if h == 0.0 or abs(dh - dh_last) <= QS_SLOPE_CHANGE * dh:
                return xc, g0, g1, g2, g3, xc == x and tr == tr_raw
            # … where the slope held since the last iterate. Else (a first iterate, or a wheel a
            # hair from its friction or slip limit, where h jumps within a step) h must change
            # sign just past xc; where it does not, that point bounds the root.
            xv = xc - tol if step > 0 else xc + tol
            hv = _qs_h(xv, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max)
            if hv == 0.0 or (hv > 0) != (h > 0):
                return xc, g0, g1, g2, g3, xc == x and tr == tr_raw
            if hv > 0:
                hi = min(hi, xv)
            else:
                lo = max(lo, xv)
            step = math.nan
        dh_last = dh
        xn = x - step
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if hi - lo <= tol:
            return xn, 0.0, 0.0, 0.0, 0.0, False
        x = xn
    return x, 0.0, 0.0, 0.0, 0.0, False


def _qs_candidate(r_z, mu, k, r_w, f_total, ub, u_fd, K, u_lock, iterations,
                  a_f, a_r, Tf_max, Tr_max, ras, g_f, x0):
    """One candidate u of solve(w, "heptu", f_total, u), in its operations once the split is
    found (:func:`_qs_split`): (feasible, min WMI, η_vmp, slip loss / V_x, brake loss / V_x, T_f)."""
    Tf, q0, q1, q2, q3, known = _qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0)
    Tr = (f_total - Tf * a_f) / a_r
    # each wheel's ω/V_x once, for the axles' (as _qs_axle_g) and the slip loss
    F0, F1, F2, F3 = Tf / (2.0 * r_w[0]), Tf / (2.0 * r_w[1]), Tr / (2.0 * r_w[2]), Tr / (2.0 * r_w[3])
    if not known:
        q0 = _qs_g(_qs_slip(F0, mu[0], r_z[0], k[0]), r_w[0])
        q1 = _qs_g(_qs_slip(F1, mu[1], r_z[1], k[1]), r_w[1])
        q2 = _qs_g(_qs_slip(F2, mu[2], r_z[2], k[2]), r_w[2])
        q3 = _qs_g(_qs_slip(F3, mu[3], r_z[3], k[3]), r_w[3])
    gf = (q0 + q1) / 2.0
    gr = (q2 + q3) / 2.0
    ok = abs(Tf) < Tf_max and abs(Tr) < Tr_max
    w0 = u_fd * gr
    ok = ok and abs(gf * ub - gr) <= 1e-8 + 1e-6 * abs(gr)
    t_b = K / (1.0 + K) * Tf / g_f
    w_r = w0 * (u_lock / ub - 1.0) / K
    pb = -t_b * w_r
    ok = ok and (ub <= u_lock + 1e-12 or Tf >= -1e-9)
    ps = 0.0
    wmin = np.inf
    for i in range(4):
        F, q = (F0, q0) if i == 0 else ((F1, q1) if i == 1 else ((F2, q2) if i == 2 else (F3, q3)))
        ps += F * (q * r_w[i] - 1.0)
        wm = 1.0 - abs(F) / (mu[i] * r_z[i]) if r_z[i] > 0.01 else 0.0
        wmin = min(wmin, wm)
    return ok, wmin, (1.0 / (w0 * ras) if ok else 0.0), ps, max(pb, 0.0), Tf


def _qs_guess(u, b, x1, x2):
    """Newton's first guess of candidate b's front axle torque from the roots of the two before
    it (x1 of b-1, x2 of b-2): the equal split for the first (x1 = x2 = it), the last root for
    the second, then the line through the last two in u (the root moves smoothly with u)."""
    if b < 2 or u[b - 1] == u[b - 2]:
        return x1
    return x1 + (x1 - x2) * (u[b] - u[b - 1]) / (u[b - 1] - u[b - 2])


def qs_heptu_batch(r_z, mu, k, r_w, f_total, u, u_fd, K, u_lock, iterations):
    """solve(w, "heptu", f_total, u) for a batch of u, reduced to what the controllers choose
    on: (feasible, min WMI, η_vmp, slip loss / V_x, brake loss / V_x)."""
    B = u.shape[0]
    feas = np.zeros(B, dtype=np.bool_)
    min_wmi = np.empty(B)
    eta = np.empty(B)
    p_slip = np.empty(B)
    p_brake = np.empty(B)
    a_f, a_r, Tf_max, Tr_max, ras, g_f = _qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock)
    x1 = x2 = f_total / (a_f + a_r)
    for b in range(B):
        feas[b], min_wmi[b], eta[b], p_slip[b], p_brake[b], x = _qs_candidate(
            r_z, mu, k, r_w, f_total, u[b], u_fd, K, u_lock, iterations, a_f, a_r, Tf_max, Tr_max,
            ras, g_f, _qs_guess(u, b, x1, x2))
        x1, x2 = x, x1
    return feas, min_wmi, eta, p_slip, p_brake


def choice_step(b, ok, wmin, eta, ps, pb, power, brake_weight, margin, any_feas, i_wmi, best_wmi, i_ok, best):
    """Candidate ``b`` (feasible ``ok``, smallest predicted WMI, η_vmp, slip and brake loss /
    V_x) into the running choice (any feasible, argmax of the smallest WMI, the best keeping
    the margin and its value), as QuasiStaticHEPTU.choose's rule: among the feasible
    candidates whose predicted WMI are all ≥ ``margin``, the largest η_vmp (``power`` False)
    or the least slip + brake_weight·brake loss. Ties and NaN go as numpy's argmax/argmin
    take them (the first)."""
    if not ok:
        return any_feas, i_wmi, best_wmi, i_ok, best
    any_feas = True
    if i_wmi < 0 or (not math.isnan(best_wmi) and (wmin > best_wmi or math.isnan(wmin))):
        i_wmi, best_wmi = b, wmin
    if wmin >= margin:
        v = ps + brake_weight * pb if power else eta
        if i_ok < 0 or (not math.isnan(best) and (math.isnan(v) or (v < best if power else v > best))):
            i_ok, best = b, v
    return any_feas, i_wmi, best_wmi, i_ok, best


def choice_of(u, any_feas, i_wmi, i_ok):
    """The chosen ratio of a finished choice: if none keeps the margin, the one with the
    largest smallest WMI; if none is feasible, u = 1."""
    if not any_feas:
        return 1.0
    if i_ok < 0:
        return u[i_wmi]
    return u[i_ok]


def choose_among(u, feasible, min_wmi, eta, p_slip, p_brake, power, brake_weight, margin):
    """The choice (:func:`choice_step`) over a batch of predicted candidates."""
    any_feas, i_wmi, best_wmi, i_ok, best = False, -1, 0.0, -1, 0.0
    for b in range(u.shape[0]):
        any_feas, i_wmi, best_wmi, i_ok, best = choice_step(
            b, feasible[b], min_wmi[b], eta[b], p_slip[b], p_brake[b], power, brake_weight, margin,
            any_feas, i_wmi, best_wmi, i_ok, best)
    return choice_of(u, any_feas, i_wmi, i_ok)


def qs_choose(r_z, mu, k, r_w, f_total, u, u_fd, K, u_lock, iterations, power, brake_weight, margin):
    """:func:`choose_among` on :func:`qs_heptu_batch`'s candidates as they are solved, without
    their arrays (the plugin's control instant, hm_qs_choose)."""
    a_f, a_r, Tf_max, Tr_max, ras, g_f = _qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock)
    any_feas, i_wmi, best_wmi, i_ok, best = False, -1, 0.0, -1, 0.0
    x1 = x2 = f_total / (a_f + a_r)
    for b in range(u.shape[0]):
        ok, wmin, eta, ps, pb, x = _qs_candidate(r_z, mu, k, r_w, f_total, u[b], u_fd, K, u_lock, iterations,
                                                 a_f, a_r, Tf_max, Tr_max, ras, g_f, _qs_guess(u, b, x1, x2))
        x1, x2 = x, x1
        any_feas, i_wmi, best_wmi, i_ok, best = choice_step(
            b, ok, wmin, eta, ps, pb, power, brake_weight, margin, any_feas, i_wmi, best_wmi, i_ok, best)
    return choice_of(u, any_feas, i_wmi, i_ok)
