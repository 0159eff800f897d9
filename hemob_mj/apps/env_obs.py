"""The observation of ``hemob/HEPTU-v0``: a controller's Measurement as a float vector, the
same for both engines (fields and units: hemob_mj.apps.env's docstring)."""
from __future__ import annotations

import numpy as np

from hemob_mj.controllers.base import Measurement

OBS_FIELDS = (("v_x", "v_y", "yaw_rate", "y", "yaw", "omega0", "t_in", "u_hept", "omega_ring",
               "t_brake", "f_demand")
              + tuple(f"{q}_{w}" for q in ("omega", "slip", "f_x", "r_z") for w in ("FL", "FR", "RL", "RR")))


def observation(m: Measurement) -> np.ndarray:
    """The documented float vector of a Measurement (forces in kN, so entries are O(1-100))."""
    u = m.u_hept if m.u_hept is not None else 1.0
    head = [m.v_x, m.v_y, m.yaw_rate, m.y, m.yaw, m.omega0, m.t_in, u, m.omega_ring, m.t_brake,
            m.f_demand / 1e3]
    return np.concatenate([np.asarray(head, float), m.omega, m.slip, m.f_x / 1e3, m.r_z / 1e3]
                          ).astype(np.float32)
