"""The numpy formulas the compiled per-step functions replaced, kept as an independent
oracle: the tests compare hemob_mj's compiled tire law and terrain queries with them on
random and edge states (1e-12 of each quantity's scale)."""
from __future__ import annotations

import numpy as np

V_ROLL_REG = 0.1  # m/s, rolling-resistance regularization speed (hemob_mj.physics.tire)


def traction(s, mu, r_z, k):
    """F_x of Eq. 15, odd in s: μ_px·R_z·sign(s)·(1 − exp(−k|s|))."""
    return mu * r_z * np.sign(s) * (1.0 - np.exp(-k * np.abs(s)))


def normal_force(deflection, deflection_rate, stiffness, damping):
    """R_z of the radial tire spring-damper; zero off the ground, never pulling."""
    r = stiffness * deflection + damping * deflection_rate
    return np.where(deflection > 0.0, np.maximum(r, 0.0), 0.0)


def tire_step(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r, p, dt):
    """hemob_mj.physics.tire.tire_step in numpy: (s', tan_a', F_x, F_y, R_x)."""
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
    """hemob_mj.physics.terrain.Terrain.sample_stacked in numpy: (6, N) of h, dh/dx, dh/dy, μ_px, k, f_r."""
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


def indices_now(f_x, mu_px, r_z, k, r_w0, r_z_static, omega0, v_x, u_hept, u_fd) -> dict:
    """hemob_mj.physics.indices.indices_now in numpy and plain floats (Eqs. 18, 19, 9, 11, 21, 8, 4, 22, 2, 23)."""
    f_x, mu_px, r_z = (np.asarray(a, float) for a in (f_x, mu_px, r_z))
    loaded = r_z > 0.01 * np.asarray(r_z_static)
    out = np.zeros(4)
    np.divide(np.abs(f_x), mu_px * r_z, out=out, where=loaded)
    w = np.where(loaded, 1.0 - out, 0.0)
    c = (mu_px * r_z * np.asarray(k, float)).tolist()
    K1, K2 = c[0] + c[1], c[2] + c[3]
    if not K1 + K2 > 0:
        K1 = K2 = 1.0
    r = np.asarray(r_w0, float).tolist()
    r1, r2 = 0.5 * (r[0] + r[1]), 0.5 * (r[2] + r[3])
    u1, u2 = u_hept * u_fd, u_fd
    ra0 = (K1 * r1 / u1 + K2 * r2 / u2) / (K1 + K2)
    ras = (K1 * r1 + K2 * r2) / (u_fd * (K1 + K2))
    v_a, v_as = omega0 * ra0, omega0 * ras
    return {"wmi": w, "vmi": float(w.mean()), "K_a": np.array([K1, K2]), "r_a0": ra0,
            "r_a_star0": ras, "m_h": np.array([1 - ra0 * u1 / r1, 1 - ra0 * u2 / r2]),
            "v_a": v_a, "v_a_star": v_as,
            "s_delta_a": (v_a - v_x) / v_a if abs(v_a) > 1e-9 else 0.0,
            "eta_vmp": v_x / v_as if abs(v_as) > 1e-9 else 0.0}


def _kloss(x):
    return 2.0 * x / (1.0 + x * x)


class PowerUnit:
    """hemob_mj.physics.driveline.PowerUnit's governor in plain Python (conditional-integration anti-windup)."""

    def __init__(self, v):
        self.p = v.power_unit
        self.integral = 0.0
        self.torque = 0.0

    def limit(self, torque, omega0):
        tmax = self.p.torque_max
        if abs(omega0) > 1e-6:
            tmax = min(tmax, self.p.power_max / abs(omega0))
        return max(-tmax, min(tmax, torque))

    def speed(self, omega0_cmd, omega0, dt):
        e = omega0_cmd - omega0
        raw = self.p.governor_kp * e + self.p.governor_ki * (self.integral + e * dt)
        t = self.limit(raw, omega0)
        if t == raw or (raw > t and e < 0) or (raw < t and e > 0):
            self.integral += e * dt
        self.torque = self.limit(self.p.governor_kp * e + self.p.governor_ki * self.integral, omega0)
        return self.torque

    def power(self, power_cmd, omega0):
        self.torque = self.limit(power_cmd / max(abs(omega0), 2.0), omega0)
        return self.torque


class RingBrake:
    """hemob_mj.physics.driveline.RingBrake's servo and brake in plain Python."""

    def __init__(self, v):
        self.d = v.driveline
        self.model = self.d.brake_model
        self.integral = 0.0
        self.t_cmd = 0.0
        self.field = 0.0
        self.omega_target = 0.0

    def update(self, u_cmd, omega0, omega_ring, dt):
        d = self.d
        self.omega_target = omega0 * (d.u_lock / u_cmd - 1.0) / d.K
        direction = 1.0 if omega0 >= 0 else -1.0
        e = (self.omega_target - omega_ring) * direction
        raw = d.ring_servo_kp * e + d.ring_servo_ki * (self.integral + e * dt)
        t = min(max(raw, 0.0), d.brake_capacity)
        if t == raw or (raw > t and e < 0) or (raw < t and e > 0):
            self.integral += e * dt
        self.t_cmd = min(max(d.ring_servo_kp * e + d.ring_servo_ki * self.integral, 0.0), d.brake_capacity)
        if self.model == "ideal":
            return self.t_cmd, 0.0
        x_t = max(abs(self.omega_target), 0.05 * d.eddy_omega_c) / d.eddy_omega_c
        f_cmd = min(1.0, self.t_cmd / (d.brake_capacity * _kloss(x_t)))
        self.field += (f_cmd - self.field) * min(1.0, dt / d.eddy_tau)
        return 0.0, -d.brake_capacity * self.field * _kloss(omega_ring / d.eddy_omega_c)


def choose(c, out) -> float:
    """controllers.optimizing.QuasiStaticHEPTU.choose's rule in numpy, over predicted
    candidates ``out`` of controller ``c``."""
    feas = out["feasible"]
    if not np.any(feas):
        return 1.0
    min_wmi = np.where(feas, out["min_wmi"], -np.inf)
    ok = feas & (min_wmi >= c.margin)
    if not np.any(ok):
        return float(c.u[int(np.argmax(min_wmi))])
    if c.protocol == "power":
        cost = out["p_slip_per_vx"] + c.brake_weight * out["p_brake_per_vx"]
        return float(c.u[int(np.argmin(np.where(ok, cost, np.inf)))])
    return float(c.u[int(np.argmax(np.where(ok, out["eta_vmp"], -np.inf)))])


def adaptive_estimate(theta, P, s, f, r_z, lam, s_min, noise2):
    """controllers.adaptive.AdaptiveHEPTU.estimate in numpy, vectorized over the 4 wheels:
    the new (θ (4, 2), P (4, 2, 2))."""
    mu, k = theta[:, 0], theta[:, 1]
    a = np.abs(s)
    e = np.exp(-k * a)
    sg = np.sign(s)
    pred = mu * r_z * sg * (1 - e)
    H = np.stack([r_z * sg * (1 - e), mu * r_z * a * e * sg], axis=1)
    use = (a >= s_min) & (r_z > 500.0)
    Pl = P / lam
    PH = np.einsum("nij,nj->ni", Pl, H)
    S = np.einsum("ni,ni->n", H, PH) + noise2
    G = PH / S[:, None]
    th = theta + G * (f - pred)[:, None]
    P_new = Pl - np.einsum("ni,nj->nij", G, PH)
    th[:, 0] = np.clip(th[:, 0], 0.05, 1.5)
    th[:, 1] = np.clip(th[:, 1], 1.0, 60.0)
    return np.where(use[:, None], th, theta), np.where(use[:, None, None], P_new, P)


def stanley_line(y, yaw, v_x, yaw_rate, a, max_angle, k_e, k_r, v_soft):
    """The lane keeping on the line y = 0 as it was written before routes (plain Python):
    the Stanley law with yaw-rate damping on the front axle's lateral offset."""
    import math
    fwd = v_x >= -0.05
    lead = a if fwd else -a
    e = y + lead * math.sin(yaw)
    psi = math.atan2(math.sin(yaw), math.cos(yaw))
    d = psi + math.atan(k_e * e / (abs(v_x) + v_soft))
    delta = -d - k_r * yaw_rate if fwd else d
    return max(-max_angle, min(max_angle, delta))


def immobile_rows(t, x, driving, launch=0.0, window=3.0, distance=0.5) -> list[bool]:
    """The immobility rule at each row, as plain Python (the rule of docs/reference/summary.md):
    immobilized when every row of the last ``window`` s drove (after the launch) and the
    vehicle advanced less than ``distance`` over it, the window starting at the last row at
    or before t − window among the rows since drive last began."""
    import bisect
    out, ts, xs = [], [], []          # the rows since drive last began
    for tj, xj, dj in zip(t, x, driving):
        if not dj or tj < launch:
            ts, xs = [], []
            out.append(False)
            continue
        ts.append(tj)
        xs.append(xj)
        k = max(bisect.bisect_right(ts, tj - window) - 1, 0)      # the window's first row
        out.append(tj >= window and ts[k] <= tj - window + 1e-9 and xj - xs[k] < distance)
    return out


def stop_rows(t, x, driving, goal, end, immobile, launch=0.0, s_route=None, e_y=None, route_length=None,
              off_route=float("inf")) -> list[str | None]:
    """The stops at each row, in their order, as plain Python (docs/reference/commands.md and
    summary.md): the goal (``goal`` m of advance of the progress, x or on a route s_route,
    from the first row), immobility (:func:`immobile_rows` of the progress), off the route,
    the route's end, the course end (the chassis x past ``end``); None for none. Only rows
    up to the first stop mean anything (a run ends there)."""
    on_route = route_length is not None
    p = s_route if on_route else x
    imm = immobile_rows(t, p, driving, launch) if immobile else [False] * len(t)
    out = []
    for j in range(len(t)):
        if goal is not None and p[j] - p[0] >= goal:
            out.append("goal")
        elif imm[j]:
            out.append("immobilized")
        elif on_route and abs(e_y[j]) > off_route:
            out.append("off route")
        elif on_route and s_route[j] >= route_length:
            out.append("route end")
        else:
            out.append("course end" if x[j] > end else None)
    return out
