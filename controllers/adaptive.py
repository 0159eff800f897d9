"""The `adaptive` HE-PTU driveline: the paper's stated next step, without a terrain oracle.

Per wheel it estimates μ_px and k of Eq. 15 online from the measured slip s, circumferential
force F_x and load R_z, with a recursive least-squares (extended Kalman) update on the
nonlinear model F = μ·R_z·sign(s)·(1 − exp(−k|s|)) and exponential forgetting. It then
chooses u_HE-PTU on those estimates as the optimized driveline does (QuasiStaticHEPTU.choose),
every predicted WMI ≥ ``margin`` (default 0.3).

Only the product μ·k (the slope at s = 0) is observable at small slip; μ alone becomes
identifiable once a wheel works in the curved part of Eq. 15 (|s| ≳ 1/k). Updates use only
samples with |s| ≥ ``s_min``.
"""
from __future__ import annotations

import math

import numpy as np

from hemob_mj.physics.quasistatic import WheelTerrain
from hemob_mj.physics.tire import sign as _sign

from .base import Command, Measurement
from .optimizing import QuasiStaticHEPTU


def estimate_step(th, cov, slip, f_x, r_z, lam, s_min, noise2):
    """One EKF/RLS step per wheel on Eq. 15, in place on the estimates ``th`` (8: μ̂, k̂ per
    wheel) and covariances ``cov`` (16: each wheel's 2×2), e.g. views of S (S_THETA, S_PCOV).
    The plugin's C law is hm_ka_estimate (hemob_mj/plugin/src/controllers.c)."""
    for n in range(4):
        s = slip[n]
        rz = r_z[n]
        mu = th[2 * n]
        k = th[2 * n + 1]
        a = abs(s)
        e = math.exp(-k * a)
        sg = _sign(s) if not math.isnan(s) else s
        pred = mu * rz * sg * (1 - e)
        h0 = rz * sg * (1 - e)
        h1 = mu * rz * a * e * sg
        if not (a >= s_min and rz > 500.0):
            continue
        c = 4 * n
        p00, p01, p10, p11 = cov[c] / lam, cov[c + 1] / lam, cov[c + 2] / lam, cov[c + 3] / lam
        ph0 = p00 * h0 + p01 * h1
        ph1 = p10 * h0 + p11 * h1
        sv = h0 * ph0 + h1 * ph1 + noise2
        g0 = ph0 / sv
        g1 = ph1 / sv
        err = f_x[n] - pred
        th[2 * n] = min(max(mu + g0 * err, 0.05), 1.5)
        th[2 * n + 1] = min(max(k + g1 * err, 1.0), 60.0)
        cov[c], cov[c + 1] = p00 - g0 * ph0, p01 - g0 * ph1
        cov[c + 2], cov[c + 3] = p10 - g1 * ph0, p11 - g1 * ph1


class AdaptiveHEPTU(QuasiStaticHEPTU):
    uses_terrain = False
    # the engine plugin runs this class's control instants in C (hm_ctrl_instant,
    # plugin/src/controllers.c); a subclass that changes what it does must not declare it
    runs_in_kernel = "adaptive"

    def __init__(self, vehicle, protocol: str = "speed", margin: float = 0.3, n_candidates: int = 31, mu0: float = 0.6,
                 k0: float = 10.0, forgetting: float = 0.995, s_min: float = 0.01,
                 noise: float = 50.0, demand_tau: float = 0.2, f_r0: float = 0.05):
        super().__init__(vehicle, protocol, n_candidates, demand_tau, wmi_margin=margin)
        self.theta0 = np.array([mu0, k0])
        self.lam = forgetting
        self.s_min = s_min
        self.noise2 = noise * noise
        self.f_r0 = f_r0
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.theta = np.tile(self.theta0, (4, 1))            # (4, 2): μ, k per wheel
        self.P = np.tile(np.diag([0.1, 25.0]), (4, 1, 1))

    def estimate(self, s, f, r_z):
        """One EKF/RLS step per wheel on Eq. 15 (:func:`estimate_step`)."""
        self.theta = np.array(self.theta, float)          # fresh arrays each step
        self.P = np.array(self.P, float)
        estimate_step(self.theta.reshape(8), self.P.reshape(16), np.asarray(s, float),
                      np.asarray(f, float), np.asarray(r_z, float), self.lam, self.s_min, self.noise2)

    def update(self, m: Measurement, terrain=None) -> Command:
        self.estimate(m.slip, m.f_x, m.r_z)
        self._demand(m)
        if np.sum(m.r_z) <= 0:
            return Command(u_hept=1.0)
        w = WheelTerrain(np.maximum(m.r_z, 1.0), self.theta[:, 0], self.theta[:, 1],
                         np.full(4, self.f_r0), self.r_w)
        self.last, _ = self.choose(w, self.demand)
        return Command(u_hept=self.last)

    def diagnostics(self) -> dict:
        return {"mu_hat": self.theta[:, 0].tolist(), "k_hat": self.theta[:, 1].tolist(),
                "u_choice": self.last}
