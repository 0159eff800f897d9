"""The numpy stepping path, kept as the tests' independent reference for the engine plugin:
each physics step in Python and numpy (the driver and controllers at their instants, the
power unit and ring servo, mj_step1, the terrain under the wheels and the tire forces,
mj_step2, the read-back, the indices and integrals), on the simulation's own model and data.

:class:`ReferenceSimulation` is a :class:`hemob_mj.engine.sim.SimulationBase` whose physics
steps are these (``compiled`` False: no run arrays are built, no plugin is in its scene), with
the controllers on their numpy path; the run loop steps it row by row. tests/test_reference_parity.py
and others compare the plugin's runs with it, with the tolerances of the physics.
"""
from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from hemob_mj.engine.rows import front_steer, quat_to_euler
from hemob_mj.engine.runner import Interrupted, _register_adaptive, row_messages
from hemob_mj.engine.sim import SimulationBase, SimulationDiverged
from hemob_mj.engine.task import Stops
from hemob_mj.physics import indices as ix
from hemob_mj.physics.tire import normal_force, tire_step
from hemob_mj.engine.task import MEAN_FROM


# ------------------------------------------------------------------ a row at a time
# The log row of the step just taken, from a snapshot of the state: what the row loop emits
# and the block loop's row buffers are compared with (tests/test_rows.py), value for value.

def snapshot(sim) -> dict:
    """Everything a log row and the Foxglove transforms read, copied, so that a writer
    thread can build them while the simulation steps on."""
    d = sim.data
    b = sim._tf_bodies
    snap = {"t": d.time - sim.dt, "sd": d.sensordata.copy(), "xpos": d.xpos[b], "xquat": d.xquat[b],
            "xmat": d.xmat[b], "u_cmd": sim.u_cmd, "omega0_cmd": sim.omega0_cmd,
            "steer": sim.steer_cmd,
            "diag": sim.controller.diagnostics() if hasattr(sim.controller, "diagnostics") else None}
    if sim.compiled and sim.__dict__.get("_dirty"):
        snap["kO"], snap["kS"] = sim._kO.copy(), sim._kS.copy()
    else:
        snap.update(out=dict(sim.out), slip=sim.slip.copy(), ind=sim._ind, u=sim._u_meas)
    return snap


def snapshot_checks(sim, snap) -> tuple[float, float, bool]:
    """(t, x, finite) of a snapshot: its time, the chassis x, and whether the chassis
    position and velocity, η_vmp and VMI are finite."""
    sd = snap["sd"]
    if "kO" in snap:
        K, O = sim._K, snap["kO"]
        eta, vmi = O[K.O_ETA], O[K.O_VMI]
    else:
        eta, vmi = snap["ind"]["eta_vmp"], snap["ind"]["vmi"]
    vals = (*sd[sim.s_cpos], *sd[sim.s_cvel], eta, vmi)
    return snap["t"], float(sd[sim.s_cpos[0]]), all(math.isfinite(v) for v in vals)


def route_point(sim, snap: dict) -> tuple[float, float]:
    """(s_route, e_y) of a snapshot: the chassis point's arc length along the route and its
    cross-track error (left +), as the plugin found them at that step; on the line y = 0,
    (x, y)."""
    sd = snap["sd"]
    if sim.route.default:
        return float(sd[sim.s_cpos[0]]), float(sd[sim.s_cpos[1]])
    if "kS" not in snap:
        raise RuntimeError("a route's progress is the engine plugin's (a PluginSimulation's run arrays)")
    K, S = sim._K, snap["kS"]
    return float(S[K.S_SROUTE]), float(S[K.S_EY])


def row(sim) -> dict:
    """The log row of the step just taken (state at its start time)."""
    return row_of(sim, snapshot(sim))


def row_of(sim, snap: dict) -> dict:
    """The log row of a :meth:`snapshot` (reads no mutable state of the Simulation)."""
    if "kO" in snap:
        u_ = sim.unpack(snap["kO"], snap["kS"])
        o, slip, ind, u = u_["out"], u_["slip"], u_["ind"], u_["u_meas"]
    else:
        o, slip, ind, u = snap["out"], snap["slip"], snap["ind"], snap["u"]
    t = snap["t"]
    sd = snap["sd"]
    pos = sd[sim.s_cpos]
    roll, pitch, yaw = quat_to_euler(sd[sim.s_cquat])
    vel = sd[sim.s_cvel]
    v_x = math.cos(yaw) * vel[0] + math.sin(yaw) * vel[1]
    diag = snap["diag"]
    return {
        "t": t, "x": float(pos[0]), "y": float(pos[1]), "z": float(pos[2]),
        "roll": roll, "pitch": pitch, "yaw": yaw, "v_x": v_x, "omega0": o["omega0"],
        "t_in": o["t_in"], "p_in": o["p_in"], "v_a": float(ind["v_a"]),
        "v_a_star": ind["v_a_star"], "s_delta_a": ind["s_delta_a"],
        "eta_vmp": ind["eta_vmp"], "vmi": ind["vmi"],
        "w_omega": o["omega"].tolist(), "w_v_x": o["v_x"].tolist(), "w_slip": slip.tolist(),
        "w_f_x": o["f_x"].tolist(), "w_f_y": o["f_y"].tolist(), "w_r_z": o["r_z"].tolist(),
        "w_mu_px": o["mu"].tolist(), "w_k": o["k"].tolist(), "w_f_r": o["f_r"].tolist(),
        "w_torque": o["torque"].tolist(), "w_wmi": ind["wmi"].tolist(),
        "w_sinkage": o["sinkage"].tolist() if "sinkage" in o else [0.0] * 4,
        "w_f_rc": o["f_rc"].tolist() if "f_rc" in o else [0.0] * 4,
        "u_hept": u, "u_hept_cmd": snap["u_cmd"], "t_brake": o["t_brake"],
        "omega_ring": o["omega_ring"], "p_brake": o["p_brake"], "m_h": ind["m_h"].tolist(),
        "omega0_cmd": snap["omega0_cmd"], "steer_cmd": snap["steer"], "p_shafts": o["p_shafts"],
        "steer": float(front_steer(np.ascontiguousarray(sd)[None, :], sim.s_axis[0], sim.s_axis[1],
                                   sim.s_cquat)[0]),
        **dict(zip(("s_route", "e_y"), route_point(sim, snap))),
        **{k: o[k].tolist() if k in o else [0.0] * 3
           for k in ("diff_torque_delta", "diff_speed_delta", "diff_power_loss")},
        "diag": (diag | {"mu_true": o["mu"].tolist(), "k_true": o["k"].tolist()})
        if diag is not None else None,
        "driving": sim.driving(snap["omega0_cmd"]),
    }



def emit_row(sim, snap, history, log, driveline) -> None:
    """A snapshot's log row into the history, and its messages into the MCAP log."""
    from hemob_mj.io import foxglove as fg
    r = row_of(sim, snap)
    history.add(r)
    if log is not None:
        if r.get("diag") is not None:
            _register_adaptive(log)
        P, Q = np.asarray(snap["xpos"]).tolist(), np.asarray(snap["xquat"]).tolist()
        M = np.asarray(snap["xmat"][0]).ravel().tolist()
        tf = fg.transforms_lists(P, Q, M, r["t"])
        log.write_many([*row_messages(r, driveline), ("/tf", r["t"], tf)])


def row_by_row_loop(sim, n_steps, stop, sink, h, log, driveline, bar, stops_args, warn0, on_step=None,
                    on_rows=None):
    """The row loop the block loop replaced (hemob_mj.engine.runner._rows_loop's signature),
    kept as its reference: rows after steps 1, 1 + log_steps, …, each a snapshot of the
    simulation's state; the divergence checks and :class:`hemob_mj.engine.task.Stops` at
    each row. ``run(..., sim=s)`` steps with it where ``s.run_loop = row_by_row_loop`` (a
    ReferenceSimulation has it). Returns (the stop's reason or None, its time)."""
    if on_rows is not None:
        raise ValueError("on_rows: the row loop writes no row buffers")
    stops = Stops(*stops_args, launch=sim.launch)
    done = 0
    while done < n_steps:
        if stop.signum is not None:
            raise Interrupted(stop.signum, sim.data.time)
        k = 1 if (on_step is not None or done == 0) else min(sim.log_steps, n_steps - done)
        sim.run_steps(k)
        done += k
        if on_step is not None:
            on_step(sim)
        if (done - 1) % sim.log_steps:
            continue
        snap = snapshot(sim)
        t, x, finite = snapshot_checks(sim, snap)
        if not finite:
            raise SimulationDiverged(t, "non-finite vehicle state")
        if sim.data.warning.number.sum() > warn0:
            bad = [mujoco.mjtWarning(j).name for j, w in enumerate(sim.data.warning) if w.number]
            raise SimulationDiverged(t, f"MuJoCo warning {', '.join(bad)}")
        if sink is not None:
            sink.put(functools.partial(emit_row, sim, snap, h, log, driveline))
        else:
            emit_row(sim, snap, h, log, driveline)
        if bar is not None and (done - 1) % (sim.log_steps * 10) == 0:
            bar.n = round(t, 2)
            bar.refresh()
        why = stops.check(t, x, sim.driving(snap["omega0_cmd"]), *route_point(sim, snap))
        if why is not None:
            return why, t
    return None, None


class ReferenceSimulation(SimulationBase):
    """A simulation stepped by the numpy reference path (every physics step in Python)."""

    builds_arrays = False
    engine = "reference"         # the summary's ``engine``: not the plugin's run
    run_loop = staticmethod(row_by_row_loop)

    def __init__(self, *args, compiled=None, **kw):
        super().__init__(*args, compiled=False, **kw)
        if not self.layout.all_open:
            raise NotImplementedError("the numpy reference steps open differentials (and the HE-PTU) only; "
                                      "the locked, Torsen, clutch and vectoring ones are the engine plugin's only")

    def reset(self):
        self._xfrc = np.zeros((4, 6))
        super().reset()

    def _advance(self, n: int):
        for _ in range(n):
            self._physics_step()

    def _drive(self):
        m, d, dt = self.model, self.data, self.dt
        w0 = float(d.qvel[self.dof_in])
        p = self.protocol
        pu = self.power_unit
        if p.kind == "speed":
            T = pu.speed(self.omega0_cmd, w0, dt)
        elif p.kind == "power" and d.time < self.v.power_unit.ramp_time:
            T = pu.speed_within_power(self.omega0_cmd, w0, dt, p.power)
        elif p.kind == "power":
            T = pu.power(p.power, w0)
        else:
            T = pu.set_torque(p.profile(d.time) if p.profile else 0.0, w0)
        d.ctrl[self.a_pu] = T
        d.ctrl[self.a_steer] = self.steer_cmd
        if self.brake is not None:
            # rate-limited reference into the ring-speed servo
            du = self.v.driveline.u_rate_max * dt
            self.u_ref += min(max(self.u_cmd - self.u_ref, -du), du)
            fl, tq = self.brake.update(self.u_ref, w0, float(d.qvel[self.dof_ring]), dt)
            m.dof_frictionloss[self.dof_ring] = fl
            d.qfrc_applied[self.dof_ring] = tq

    def _tire_forces(self):
        d, v = self.data, self.v
        sd = d.sensordata
        pos = sd[self.s_pos]
        vel = sd[self.s_vel]
        axis = sd[self.s_axis]
        omega = sd[self.s_omega]
        ax, ay, az = axis[:, 0], axis[:, 1], axis[:, 2]
        # heading in the ground plane from the spin axis; height samples along it
        nrm = 1.0 / np.sqrt(ax * ax + ay * ay)
        px = (pos[:, 0:1] + (ay * nrm)[:, None] * self._offs).ravel()
        py = (pos[:, 1:2] - (ax * nrm)[:, None] * self._offs).ravel()
        sm = self.terrain.sample_stacked(px, py).reshape(6, 4, self._nsamp)
        h, hx, hy = sm[:3].mean(axis=2)
        mu, k, fr = sm[3:, :, self._mid]
        inv = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
        nx_, ny_, nz_ = -hx * inv, -hy * inv, inv
        # e_x = axis × n (normalized), e_y = n × e_x
        ex0 = ay * nz_ - az * ny_
        ex1 = az * nx_ - ax * nz_
        ex2 = ax * ny_ - ay * nx_
        inv_e = 1.0 / np.sqrt(ex0 * ex0 + ex1 * ex1 + ex2 * ex2)
        ex0, ex1, ex2 = ex0 * inv_e, ex1 * inv_e, ex2 * inv_e
        ey0 = ny_ * ex2 - nz_ * ex1
        ey1 = nz_ * ex0 - nx_ * ex2
        ey2 = nx_ * ex1 - ny_ * ex0
        vx_, vy_, vz_ = vel[:, 0], vel[:, 1], vel[:, 2]
        defl = v.wheel.tire_radius - (pos[:, 2] - h) * inv
        defl_rate = -(vx_ * nx_ + vy_ * ny_ + vz_ * nz_)
        r_z = normal_force(defl, defl_rate, v.wheel.tire_stiffness, v.wheel.tire_damping)
        v_x = vx_ * ex0 + vy_ * ex1 + vz_ * ex2
        v_y = vx_ * ey0 + vy_ * ey1 + vz_ * ey2
        self.slip, self.tan_a, f_x, f_y, r_x = tire_step(
            self.slip, self.tan_a, omega, self.r_w, v_x, v_y, r_z, mu, k, fr,
            self.tire_params, self.dt)
        # ground force F_x·e_x + F_y·e_y at r_w^0 below the centre along −n; R_x, R_z at the centre
        g0 = f_x * ex0 + f_y * ey0
        g1 = f_x * ex1 + f_y * ey1
        g2 = f_x * ex2 + f_y * ey2
        xfrc = self._xfrc
        fxr = r_x
        xfrc[:, 0] = g0 + fxr * ex0 + r_z * nx_
        xfrc[:, 1] = g1 + fxr * ex1 + r_z * ny_
        xfrc[:, 2] = g2 + fxr * ex2 + r_z * nz_
        rn = -self.r_w
        xfrc[:, 3] = rn * (ny_ * g2 - nz_ * g1)
        xfrc[:, 4] = rn * (nz_ * g0 - nx_ * g2)
        xfrc[:, 5] = rn * (nx_ * g1 - ny_ * g0)
        d.xfrc_applied[self.wheel_body] = xfrc
        # aerodynamic drag D_a = ½·ρ·C_dA·|V|·V at the chassis CG, opposing its velocity
        cv = sd[self.s_cvel]
        d.xfrc_applied[self.chassis_body, :3] = -self._drag * math.sqrt(cv @ cv) * cv
        o = self.out
        o["f_x"], o["f_y"], o["r_x"], o["r_z"] = f_x, f_y, r_x, r_z
        o["v_x"], o["omega"], o["mu"], o["k"], o["f_r"] = v_x, omega, mu, k, fr
        o["wheel_pos"] = pos
        return xfrc

    def _readback(self):
        """Driveline torques of the state just solved (valid after mj_step2)."""
        d, o = self.data, self.out
        neq = self.neq
        # The gear equalities are the first efc rows (MuJoCo orders equality rows first); a
        # tendon equality acts on joint j with the tendon's coefficient: τ_j = coef_j·λ.
        o["torque"] = self._wheel_coef * d.efc_force[self._wheel_eq]
        w0 = o["omega0"] = float(self._qvel_step[self.dof_in])
        o["t_in"] = float(d.actuator_force[self.a_pu])
        o["p_in"] = o["t_in"] * w0
        if self.brake is not None:
            wr = o["omega_ring"] = float(self._qvel_step[self.dof_ring])
            if self.brake.model == "ideal":
                # the ring's frictionloss row (the only dof friction in the model), if active
                rows = np.flatnonzero(d.efc_type[neq:d.nefc] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF)
                t_b_signed = -float(d.efc_force[neq + rows[0]]) if rows.size else 0.0
            else:
                t_b_signed = float(d.qfrc_applied[self.dof_ring])
            o["t_brake"] = abs(t_b_signed)
            o["p_brake"] = abs(t_b_signed * wr)
        # rate of the shafts' kinetic energy Σ J·ω·dω/dt (driveline inertial power)
        w = self._qvel_step[self.shaft_dofs]
        o["p_shafts"] = float(np.sum(self.shaft_inertia * w * d.qacc[self.shaft_dofs]))

    def _physics_step(self):
        """The reference path: one physics step in Python and numpy."""
        m, d = self.model, self.data
        self._drive()
        self._qvel_step = d.qvel.copy()
        mujoco.mj_step1(m, d)
        xfrc = self._tire_forces()
        if not math.isfinite(float(xfrc.sum())):
            raise SimulationDiverged(d.time, "non-finite tire force (wheel state)")
        t_before = d.time
        mujoco.mj_step2(m, d)
        if d.time < t_before:   # MuJoCo resets the data on a bad (NaN/huge) acceleration
            raise SimulationDiverged(t_before, "MuJoCo found a NaN or huge acceleration (mjWARN_BADQACC)")
        self._readback()
        self._update_indices()
        o = self.out
        # Work of the step with midpoint speeds (ω_n + ω_n+1)/2: with MuJoCo's semi-implicit
        # Euler that is the discrete work–energy identity, so the energy balance closes exactly.
        q0, q1 = self._qvel_step, d.qvel
        mid = lambda i: 0.5 * (q0[i] + q1[i])
        self.energy_in += o["t_in"] * mid(self.dof_in) * self.dt
        if self.brake is not None:
            self.energy_brake += abs(o["t_brake"] * mid(self.dof_ring)) * self.dt
        self.energy_wheels += float(np.dot(o["torque"], mid(self.spin_dof))) * self.dt
        self.step_count += 1
        if not np.isfinite(d.qvel).all() or not np.isfinite(d.qpos).all():
            raise SimulationDiverged(d.time, "non-finite MuJoCo state")

    def _update_indices(self):
        o = self.out
        _, _, v_x, _, _ = self.chassis_state()
        self._u_meas = self.u_hept()
        u = self._u_meas if self._u_meas is not None else 1.0
        self._ind = ind = ix.indices_now(o["f_x"], o["mu"], o["r_z"], o["k"], self.r_w,
                                         self.r_z_static, o["omega0"], v_x, u, self.v.driveline.u_fd)
        if self.data.time >= MEAN_FROM:
            self.min_wmi = min(self.min_wmi, float(ind["wmi"].min()))
            self.min_vmi = min(self.min_vmi, ind["vmi"])
        if math.isfinite(ind["eta_vmp"]):
            self.eta_sum += ind["eta_vmp"]
