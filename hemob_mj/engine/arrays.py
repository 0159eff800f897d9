"""A run's named arrays (hemob_mj.engine.kstate: P parameters, IX indices, S state, O outputs),
built from a Simulation's model and inputs and filled by the plugin's run
(hemob_mj.plugin.runs) at each row, and the attributes read back from them on demand."""
from __future__ import annotations

import math

import numpy as np

from hemob_mj.engine.soil_params import soil_params
from hemob_mj.engine.task import IMMOBILE_DISTANCE, IMMOBILE_WINDOW, ring_rows
from hemob_mj.physics.quasistatic import QS_NEWTON
from hemob_mj.engine.window import WindowMixin


class _Synced:
    """An attribute kept in the run's arrays, brought up to date only when read (stepping
    costs no Python); the tests' numpy reference uses it as a plain attribute."""

    def __set_name__(self, owner, name):
        self.key = "_v_" + name

    def __get__(self, obj, typ=None):
        if obj is None:
            return self
        if obj.__dict__.get("_dirty"):
            obj._sync_from_arrays()
        return obj.__dict__[self.key]

    def __set__(self, obj, value):
        obj.__dict__[self.key] = value


def _runs_in_c(obj) -> str | None:
    """The law the plugin runs in place of a controller or steering: ``runs_in_kernel`` as
    its own class declares it ("lane_keeping", "fixed", "optimized", "adaptive", "slip_yaw";
    not inherited: a subclass may change what it does), or None."""
    return None if obj is None else type(obj).__dict__.get("runs_in_kernel")


class RunArrays(WindowMixin):
    """A Simulation's parameters, state and outputs as arrays, and its state read back."""

    def _arrays_init(self):
        from hemob_mj.engine import kstate as K
        d = self.data
        kctrl = self._builtin_controller() if self._controller_instants() else 0
        cand = self.controller.u if kctrl else np.zeros(0)
        self._kctrl_of = self.controller if kctrl else None
        P = K.PARAMS.zeros(len(cand))
        IX = K.INDEX.zeros()
        self._arrays_params(K, K.PARAMS.view(P), kctrl)
        P[K.P_CAND:] = cand
        self._arrays_index(K, K.INDEX.view(IX))
        S = K.STATE.zeros()
        s = K.STATE.view(S)
        s.uref = self.u_ref if self.u_ref is not None else 1.0
        s.ucmd = self.u_cmd if self.u_cmd is not None else 1.0
        s.minwmi = s.minvmi = math.inf
        s.gov_i = self.power_unit.integral          # 0 from rest; a rolling start's holding torque
        s.umeas = self._u_meas if self._u_meas is not None else 1.0
        self._K = K
        self._kP, self._kIX, self._kS, self._kO = P, IX, S, K.OUTPUTS.zeros()
        K.OUTPUTS.view(self._kO).ras = self._ind["r_a_star0"]          # the driver's first ω_0* reads it
        self._knorows, self._kring = np.zeros((0, 1)), np.zeros((1, 2))
        if not self.route.default:
            # the chassis point's place on the route at the start
            from hemob_mj.physics.route import project
            x, y = (float(v) for v in d.sensordata[self.s_cpos[:2]])
            _, s.sroute, s.ey, _, _ = project(self.route.table, 0, x, y)
        self._dirty = False

    def _arrays_params(self, K, p, kctrl: int) -> None:
        """The run's parameters (kstate.PARAMS) into the record ``p``."""
        v = self.v
        dl, pu, tp, T = v.driveline, v.power_unit, self.tire_params, self.terrain
        p.dt, p.sigma, p.veps, p.zeta = self.dt, tp.sigma, tp.v_eps, tp.zeta
        p.jspin, p.mcorner = tp.spin_inertia, tp.corner_mass
        p.tire_r, p.tire_k, p.tire_c = v.wheel.tire_radius, v.wheel.tire_stiffness, v.wheel.tire_damping
        p.ufd, p.k, p.ulock = dl.u_fd, dl.K, dl.u_lock
        p.ramp = pu.ramp_time
        p.proto = {"speed": 0.0, "power": 1.0, "torque": 2.0}[self.protocol.kind]
        p.tx0, p.tdx, p.tnx, p.ty0, p.tdy, p.tny = T.x[0], T.dx, T.nx, T.y[0], T.dy, T.ny
        p.rw = self.r_w
        p.speed = self.protocol.speed
        p.v0, p.launch = self.start_speed, self.launch
        if _runs_in_c(self.steering) == "lane_keeping":
            lk = self.steering
            p.lk_a, p.lk_max, p.lk_ke, p.lk_kr, p.lk_vs = lk.a, lk.max_angle, lk.k_e, lk.k_r, lk.v_soft
            p.power_drives = 1.0 if (self.protocol.kind == "power" and self.protocol.power > 0) else 0.0
        p.route = 0.0 if self.route.default else 1.0
        p.route_len = self.route.length if not self.route.default else math.inf
        p.off_route = self._setting("OFF_ROUTE")
        p.ctrl_dt, p.mass = v.sim.control_period, v.total_mass
        soil_params(p, self.terrain.scenario, self.v)
        p.kctrl = kctrl
        if kctrl:
            c = self.controller
            p.qs_power = 1.0 if c.protocol == "power" else 0.0
            p.qs_bw, p.qs_margin, p.qs_tau = c.brake_weight, c.margin, c.tau
            p.qs_iter, p.umax = QS_NEWTON, dl.u_max
            if not controller_fits(self):
                p.kctrl = 0.0            # built for another vehicle: Python runs it
            if kctrl == K.KCTRL_ADAPTIVE:
                p.ka_lam, p.ka_smin, p.ka_noise2 = c.lam, c.s_min, c.noise2
            p.ncand = len(c.u)
        if self._vectoring_compiled():
            p.tv_kernel = 1.0

    def _arrays_index(self, K, ix) -> None:
        """The run's indices into MuJoCo's arrays (kstate.INDEX) into the record ``ix``."""
        ix.scvel, ix.scpos = self.s_cvel, self.s_cpos

    @property
    def instants_compiled(self) -> bool:
        """Whether the plugin runs the control instants without Python: not ``compiled=False``,
        the built-in driver (no V*(t) profile), the plugin's steering and (if any) vectoring law,
        and no u controller or one the plugin runs (FixedRatio, or the optimized or adaptive one with
        ``compiled`` set, built for this vehicle)."""
        return (self.compiled and not self.python_control and self.protocol.profile is None
                and (getattr(self, "vectoring", None) is None
                     or self._kP[self._K.P_TV_KERNEL] != 0)
                and self._builtin_steers()
                and (self.controller is None or _runs_in_c(self.controller) == "fixed"
                     or (self._builtin_controller() != 0 and self.controller is self._kctrl_of
                         and self._kP[self._K.P_KCTRL] != 0)))

    def _controller_instants(self) -> bool:
        """Whether the plugin's control instants can run a built-in u controller: any but the
        torque protocol's with a T_in(t) profile. (A V*(t) profile is set on the ``v_star``
        actuator before the instant's step, whose driver's force demand the controller takes; a
        steering of the user's is applied after the plugin's instant, and the controller does not
        read the steer.)"""
        p = self.protocol
        return p.profile is None or p.kind != "torque"

    def _builtin_steers(self) -> bool:
        """Whether the plugin runs the steering: a declared LaneKeeping on the simulation's route."""
        return (_runs_in_c(self.steering) == "lane_keeping"
                and getattr(self.steering, "route", None) is not None
                and (self.steering.route is self.route or (self.steering.route.default and self.route.default)))

    def _builtin_controller(self) -> int:
        """kstate.KCTRL_OPTIMIZED or KCTRL_ADAPTIVE where the u controller declares that the
        plugin runs it and has ``compiled`` set; else 0."""
        from hemob_mj.engine import kstate as K
        kind = _runs_in_c(self.controller)
        if kind == "optimized" and self.controller.compiled:
            return K.KCTRL_OPTIMIZED
        if kind == "adaptive" and self.controller.compiled:
            return K.KCTRL_ADAPTIVE
        return 0

    def _vectoring_compiled(self) -> bool:
        """Whether the plugin runs the vectoring law: a declared SlipYawVectoring at the
        driveline's clutch capacity."""
        tv = getattr(self, "vectoring", None)
        return _runs_in_c(tv) == "slip_yaw" and tv.capacity == self.layout.vectoring_capacity

    def _kctrl_store(self):
        """The controller state of S back into the u controller (after the plugin's instants)."""
        K, S, c = self._K, self._kS, self.controller
        c.demand = float(S[K.S_DEMAND]) if S[K.S_DSET] != 0.0 else None
        c.last = float(S[K.S_ULAST])
        if self._kP[K.P_KCTRL] == K.KCTRL_ADAPTIVE:
            c.theta = S[K.S_THETA:K.S_THETA + 8].reshape(4, 2).copy()
            c.P = S[K.S_PCOV:K.S_PCOV + 16].reshape(4, 2, 2).copy()
        self.u_cmd = float(S[K.S_UCMD])

    def begin_rows(self, goal: float | None, end_x: float, immobile: bool, warn0: int) -> None:
        """Set up :meth:`run_rows` for a run loop starting now (rows after steps 1, 1 + log_steps,
        …): its stops (goal metres from the first row's progress, the course end, the
        immobility rule) and MuJoCo's warning count so far."""
        K, P, S = self._K, self._kP, self._kS
        P[K.P_ROW_BASE] = self.step_count
        P[K.P_GOAL] = math.inf if goal is None else goal
        P[K.P_END_X] = end_x
        P[K.P_IMMOBILE] = 1.0 if immobile else 0.0
        P[K.P_WINDOW], P[K.P_WINDOW_DX] = IMMOBILE_WINDOW, IMMOBILE_DISTANCE
        P[K.P_LAUNCH] = self.launch
        S[K.S_XSTART], S[K.S_RHEAD], S[K.S_RLEN] = math.nan, 0.0, 0.0
        S[K.S_WARN0] = warn0
        self._kring = np.zeros((ring_rows(self.v.sim.log_period), 2))
        self.row_cols = K.row_layout(self.data.sensordata.shape[0], len(self._tf_bodies), self.model.nq)

    def _sync_from_arrays(self):
        """The attributes kept in the arrays (out, slip, indices, energies, ...) from O and S."""
        self._dirty = False
        K, S = self._K, self._kS
        u = self.unpack(self._kO, S)
        self.out = u["out"]
        self.slip, self.tan_a, self._ind = u["slip"], u["tan_a"], u["ind"]
        self.energy_in, self.energy_wheels = float(S[K.S_EIN]), float(S[K.S_EWHL])
        self.energy_diff = float(S[K.S_EDIFF])
        self.min_wmi, self.min_vmi = float(S[K.S_MINWMI]), float(S[K.S_MINVMI])
        self.eta_sum = float(S[K.S_ETASUM])
        pu = self.__dict__["_v_power_unit"]
        pu.integral, pu.torque = float(S[K.S_GOV_I]), float(S[K.S_GOV_T])
        b = self.__dict__["_v_brake"]
        if b is not None:
            self.energy_brake = float(S[K.S_EBRK])
            b.integral, b.t_cmd, b.field, b.omega_target = (float(S[K.S_BRK_I]), float(S[K.S_BRK_T]),
                                                            float(S[K.S_BRK_F]), float(S[K.S_BRK_TGT]))
            self.u_ref = float(S[K.S_UREF])
            self._u_meas = u["u_meas"]

    def unpack(self, O: np.ndarray, S: np.ndarray) -> dict:
        """``out``, ``slip``, ``tan_a``, indices and measured u of arrays O, S (fresh objects;
        the Simulation's attributes are neither read nor written)."""
        K = self._K
        o = {key: O[at:at + 4].copy() for key, at in (
            ("f_x", K.O_FX), ("f_y", K.O_FY), ("r_x", K.O_RX), ("r_z", K.O_RZ), ("v_x", K.O_VX),
            ("omega", K.O_OMEGA), ("mu", K.O_MU), ("k", K.O_K), ("f_r", K.O_FR), ("torque", K.O_TORQUE),
            ("sinkage", K.O_SINKAGE), ("f_rc", K.O_FRC))}
        o["wheel_pos"] = O[K.O_WPOS:K.O_WPOS + 12].reshape(4, 3).copy()
        o["t_in"], o["omega0"], o["p_in"] = float(O[K.O_TIN]), float(O[K.O_W0]), float(O[K.O_PIN])
        o["p_shafts"] = float(O[K.O_PSHAFT])
        for key, at in (("diff_torque_delta", K.O_DIFF_DT), ("diff_speed_delta", K.O_DIFF_DW),
                        ("diff_power_loss", K.O_DIFF_P)):
            o[key] = O[at:at + 3].copy()
        heptu = self.topology == "heptu"
        o["t_brake"], o["omega_ring"], o["p_brake"] = ((float(O[K.O_TBRK]), float(O[K.O_WRING]),
                                                        float(O[K.O_PBRK])) if heptu else (0.0, 0.0, 0.0))
        ind = {"wmi": O[K.O_WMI:K.O_WMI + 4].copy(), "vmi": float(O[K.O_VMI]),
               "K_a": O[K.O_KA1:K.O_KA2 + 1].copy(), "r_a0": float(O[K.O_RA0]),
               "r_a_star0": float(O[K.O_RAS]), "m_h": O[K.O_MH1:K.O_MH2 + 1].copy(),
               "v_a": float(O[K.O_VA]), "v_a_star": float(O[K.O_VAS]),
               "s_delta_a": float(O[K.O_SDA]), "eta_vmp": float(O[K.O_ETA])}
        return {"out": o, "slip": S[K.S_SLIP:K.S_SLIP + 4].copy(), "tan_a": S[K.S_TANA:K.S_TANA + 4].copy(),
                "ind": ind, "u_meas": float(S[K.S_UMEAS]) if heptu else None}


def controller_fits(sim) -> bool:
    """Whether ``sim``'s optimized or adaptive u controller was built for its vehicle (control
    period, gearing, rolling radii): the plugin runs it with the vehicle's values."""
    c, v, dl = sim.controller, sim.v, sim.v.driveline
    return not (c.dt != v.sim.control_period or c.gear.u_fd != dl.u_fd or c.gear.K != dl.K
                or c.gear.u_lock != dl.u_lock or np.any(c.r_w != sim.r_w))
