"""The `adaptive` HE-PTU driveline: the paper's stated next step, without a terrain oracle.

Per wheel it estimates μ_px and k of Eq. 15 online from the measured slip s, circumferential
force F_x and load R_z, with a recursive least-squares (extended Kalman) update on the
nonlinear model F = μ·R_z·sign(s)·(1 − exp(−k|s|)) and exponential forgetting. It then picks
u_HE-PTU maximizing the predicted η_vmp (protocol ``power``: minimizing the predicted
slip + brake loss) subject to every predicted WMI ≥ ``margin``
(default 0.3); if no candidate meets the margin, the one with the largest smallest WMI.

Only the product μ·k (the slope at s = 0) is observable at small slip; μ alone becomes
identifiable once a wheel works in the curved part of Eq. 15 (|s| ≳ 1/k). Updates use only
samples with |s| ≥ ``s_min``.
"""
from __future__ import annotations

import numpy as np

from hemob_mj.quasistatic import WheelTerrain

from .base import Command, Measurement
from .optimizing import QuasiStaticHEPTU


class AdaptiveHEPTU(QuasiStaticHEPTU):
    uses_terrain = False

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

    compiled = True      # estimate through the numba twin (hemob_mj.kernel.ka_estimate)

    def estimate(self, s, f, r_z):
        """One EKF/RLS step per wheel on Eq. 15 (vectorized over the 4 wheels; ``compiled``:
        the kernel's scalar twin, which the compiled run loop also runs)."""
        if self.compiled:
            from hemob_mj.kernel import ka_estimate
            self.theta = np.array(self.theta, float)          # fresh arrays, as the numpy update
            self.P = np.array(self.P, float)
            ka_estimate(self.theta.reshape(8), self.P.reshape(16), np.asarray(s, float),
                        np.asarray(f, float), np.asarray(r_z, float), self.lam, self.s_min, self.noise2)
            return
        mu, k = self.theta[:, 0], self.theta[:, 1]
        a = np.abs(s)
        e = np.exp(-k * a)
        sg = np.sign(s)
        pred = mu * r_z * sg * (1 - e)
        H = np.stack([r_z * sg * (1 - e), mu * r_z * a * e * sg], axis=1)   # (4, 2)
        use = (a >= self.s_min) & (r_z > 500.0)
        P = self.P / self.lam
        PH = np.einsum("nij,nj->ni", P, H)
        S = np.einsum("ni,ni->n", H, PH) + self.noise2
        G = PH / S[:, None]
        theta = self.theta + G * (f - pred)[:, None]
        P_new = P - np.einsum("ni,nj->nij", G, PH)
        theta[:, 0] = np.clip(theta[:, 0], 0.05, 1.5)
        theta[:, 1] = np.clip(theta[:, 1], 1.0, 60.0)
        self.theta = np.where(use[:, None], theta, self.theta)
        self.P = np.where(use[:, None, None], P_new, self.P)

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
