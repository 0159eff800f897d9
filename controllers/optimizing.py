"""The `optimized` HE-PTU driveline: picks u_HE-PTU from the paper's quasi-static model.

Every control period it reads the wheel loads (measured) and the terrain values under
the wheels (the terrain oracle, declared with ``uses_terrain = True``), takes the
current circumferential-force demand (Σ F_x, low-pass filtered), evaluates a batch of
candidate ratios in [u_lock, u_max] (always including u = 1.0, the non-optimized
setting) and commands the best one:

* protocol ``speed`` (the paper's): the largest predicted η_vmp (Eq. 23);
* protocol ``power``: the least power lost to slip and brake per unit speed,
  Σ F_i·(V_t,i − V_x)/V_x + P_brake/V_x (``brake_weight`` scales the brake term;
  0 gives the pure slip loss, whose optimum on equal tires is Wong's equal slips).

Infeasible candidates (a wheel beyond μ_px·R_z, or a passive brake asked to drive the
ring) are never chosen. ``wmi_margin`` (default 0, the paper's unconstrained optimum) keeps
every predicted WMI above a margin. The command is rate-limited downstream, in the ring servo.
"""
from __future__ import annotations

import numpy as np

from hemob_mj.physics.quasistatic import ITERATIONS, QS_NEWTON, Gearing, WheelTerrain, choose_among, qs_heptu_batch, solve

from .base import Command, Measurement


def candidates(u_lock: float, u_max: float, n: int) -> np.ndarray:
    return np.unique(np.concatenate([np.linspace(u_lock, u_max, n), [1.0]]))


class QuasiStaticHEPTU:
    """What the quasi-static HE-PTU controllers share: the candidate ratios, the gearing, the
    low-pass filtered force demand (Eq. 1, ``Measurement.f_demand``) and the choice (module
    docstring); if no candidate keeps the margin, the one with the largest smallest WMI; if
    none is feasible, u = 1."""

    def __init__(self, vehicle, protocol: str, n_candidates: int, demand_tau: float,
                 wmi_margin: float = 0.0, brake_weight: float = 1.0):
        d = vehicle.driveline
        self.gear = Gearing.of(vehicle)
        self.u = candidates(d.u_lock, d.u_max, n_candidates)
        self.r_w = vehicle.rolling_radius
        self.protocol = protocol
        self.tau = demand_tau
        self.dt = vehicle.sim.control_period
        self.margin = wmi_margin
        self.brake_weight = brake_weight

    def reset(self) -> None:
        self.demand = None
        self.last = 1.0

    def _demand(self, m: Measurement) -> float:
        a = min(1.0, self.dt / self.tau)
        self.demand = m.f_demand if self.demand is None else self.demand + a * (m.f_demand - self.demand)
        return self.demand

    # True: the scalar solve (quasistatic.qs_heptu_batch; in C hm_qs_heptu_batch), and the
    # plugin runs the instants; False: the numpy model (quasistatic.solve), in Python
    compiled = True
    # the torque split: safeguarded Newton to the last digits (QS_NEWTON) in the scalar
    # solve; the numpy model bisects until the bracket is a few ulps wide
    reference_iterations = 2 * ITERATIONS

    def predict(self, w: WheelTerrain, f_demand: float) -> dict:
        """feasible, min_wmi, eta_vmp, p_slip_per_vx, p_brake_per_vx of every candidate."""
        if self.compiled:
            g = self.gear
            feas, wmin, eta, ps, pb = qs_heptu_batch(
                np.ascontiguousarray(w.r_z, float), np.ascontiguousarray(w.mu, float),
                np.ascontiguousarray(w.k, float), np.ascontiguousarray(w.r_w, float), float(f_demand),
                self.u, g.u_fd, g.K, g.u_lock, QS_NEWTON)
            return {"feasible": feas, "min_wmi": wmin, "eta_vmp": eta, "p_slip_per_vx": ps,
                    "p_brake_per_vx": pb, "p_loss_per_vx": ps + pb}
        out = solve(w, "heptu", f_demand, self.u, self.gear, iterations=self.reference_iterations)
        out["min_wmi"] = out["wmi"].min(axis=1)
        return out

    def choose(self, w: WheelTerrain, f_demand: float) -> tuple[float, dict]:
        """(the chosen u, :meth:`predict`'s candidates) by quasistatic.choose_among (in C
        hm_qs_choose)."""
        out = self.predict(w, f_demand)
        f = lambda k: np.ascontiguousarray(out[k], dtype=float)
        u = choose_among(self.u, np.ascontiguousarray(out["feasible"], dtype=np.bool_), f("min_wmi"),
                         f("eta_vmp"), f("p_slip_per_vx"), f("p_brake_per_vx"), self.protocol == "power",
                         float(self.brake_weight), float(self.margin))
        return float(u), out


class OptimizingHEPTU(QuasiStaticHEPTU):
    uses_terrain = True
    # the engine plugin runs this class's control instants in C (hm_ctrl_instant,
    # plugin/src/controllers.c); a subclass that changes what it does must not declare it
    runs_in_kernel = "optimized"

    def __init__(self, vehicle, protocol: str = "speed", n_candidates: int = 31,
                 demand_tau: float = 0.2, brake_weight: float = 1.0, wmi_margin: float = 0.0):
        super().__init__(vehicle, protocol, n_candidates, demand_tau, wmi_margin, brake_weight)
        self.reset()

    def update(self, m: Measurement, terrain) -> Command:
        mu, k, f_r = terrain(m.wheel_x, m.wheel_y)
        f = self._demand(m)
        if np.sum(m.r_z) <= 0:
            return Command(u_hept=1.0)
        w = WheelTerrain(np.maximum(m.r_z, 1.0), mu, k, f_r, self.r_w)
        u, _ = self.choose(w, f)
        self.last = u
        return Command(u_hept=u)
