"""The bridge between a Simulation and the compiled kernel (hemob_mj.engine.kernel): the
kernel's arrays built from the simulation's model and inputs, its calls between control
instants (:meth:`KernelBridge.run_rows`, as the run loop steps), and the attributes it keeps
brought back to Python only when read (:class:`_Synced`)."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from hemob_mj.engine.ksoil import soil_params
from hemob_mj.engine.task import IMMOBILE_DISTANCE, IMMOBILE_WINDOW, MEAN_FROM, ring_rows
from hemob_mj.engine.window import WindowMixin


from hemob_mj.engine.errors import ControllerFailed, SimulationDiverged


class _Synced:
    """An attribute that the compiled path keeps in the kernel's arrays: read, it is brought
    up to date first (only then, so that stepping between control and log instants costs
    no Python); the reference path sets and reads it as a plain attribute."""

    def __set_name__(self, owner, name):
        self.key = "_v_" + name

    def __get__(self, obj, typ=None):
        if obj is None:
            return self
        if obj.__dict__.get("_dirty"):
            obj._sync_from_kernel()
        return obj.__dict__[self.key]

    def __set__(self, obj, value):
        obj.__dict__[self.key] = value


def _in_kernel(obj) -> str | None:
    """What the compiled kernel runs in the stead of a controller or steering: the
    ``runs_in_kernel`` its class declares itself ("lane_keeping", "fixed", "optimized",
    "adaptive"; not inherited, since a subclass may change what it does), or None."""
    return None if obj is None else type(obj).__dict__.get("runs_in_kernel")


def _struct_reader(sim):
    """hemob_mj.engine.mjabi where ``sim``'s kernel reads MuJoCo's structs by address, else
    None (whether it does kept as ``sim._kreads``): the kernel's own Simulation does, where
    numba (the optional kernel extra) is installed; without it the kernel never steps
    (_require_kernel), and a Simulation that only builds a scene (hemob model's) reads nothing."""
    from hemob_mj.jitcache import numba_module
    sim._kreads = sim.reaches_mujoco_structs and numba_module() is not None
    if not sim._kreads:
        return None
    from hemob_mj.engine import mjabi
    return mjabi


def _require_kernel() -> None:
    """Refuse the kernel's steps where numba, the optional kernel extra, is not installed
    (a ValueError in one line: what to install, or the engine plugin to use)."""
    from hemob_mj.jitcache import kernel_missing
    why = kernel_missing("the kernel's steps")
    if why is not None:
        raise ValueError(f"{why}; or step it on the engine plugin: "
                         "hemob_mj.engine.runner.make_simulation('auto', ...)")


class KernelBridge(WindowMixin):
    """The kernel side of a :class:`hemob_mj.engine.sim.Simulation`: its parameters, state
    and outputs as arrays, the kernel's calls, and the state brought back from them."""

    def _kernel_init(self):
        from hemob_mj.engine import kernel as K
        mjabi = _struct_reader(self)
        m, d = self.model, self.data
        kctrl = self._kernel_controller() if (self.protocol.profile is None and self._kernel_steers()) else 0
        cand = self.controller.u if kctrl else np.zeros(0)
        self._kctrl_of = self.controller if kctrl else None
        P = K.PARAMS.zeros(len(cand))
        IX = K.INDEX.zeros()
        self._kernel_params(K, K.PARAMS.view(P), kctrl)
        P[K.P_CAND:] = cand
        self._kernel_index(K, K.INDEX.view(IX))
        S = K.STATE.zeros()
        s = K.STATE.view(S)
        s.uref = self.u_ref if self.u_ref is not None else 1.0
        s.ucmd = self.u_cmd if self.u_cmd is not None else 1.0
        s.minwmi = s.minvmi = math.inf
        s.gov_i = self.power_unit.integral          # 0 from rest; a rolling start's holding torque
        s.umeas = self._u_meas if self._u_meas is not None else 1.0
        if not self._kreads:      # the plugin's run (or no numba): nothing is read by address
            self._koffsets = None
        elif not hasattr(self, "_koffsets"):
            # one more forward pass at the reset state (idempotent), to find the efc pointers;
            # the layout is MuJoCo's, the same for every mjData: where the simulation shares a
            # worker's compiled scenes (engine.models), found once, the forward pass kept
            models = getattr(self, "_models", None)
            if models is not None and models.offsets is not None:
                mujoco.mj_forward(m, d)
                self._koffsets = models.offsets
            else:
                self._koffsets = mjabi.struct_offsets(m, d)
                if models is not None:
                    models.offsets = self._koffsets
        if self._kreads:
            mjabi.check(m, d, self._koffsets, self._kflagoff, (int(IX[K.IX_WARN]), int(IX[K.IX_NWARN])))
        self._K = K
        self._kP, self._kIX, self._kS, self._kO = P, IX, S, K.OUTPUTS.zeros()
        K.OUTPUTS.view(self._kO).ras = self._ind["r_a_star0"]          # the driver's first ω_0* reads it
        self._knorows, self._kring = np.zeros((0, 1)), np.zeros((1, 2))
        self._kqvel_step = np.zeros(m.nv)
        self._ktime = np.zeros(1)
        self._kmaps = np.ascontiguousarray(self.terrain._maps)
        self._koffs = np.asarray(self._offs[0], dtype=float).copy()
        self._kfn = mjabi.mujoco_steps() if self._kreads else None
        self._kroute = self.route.table
        if not self.route.default:
            # the chassis point's place on the route at the start (as stage_route finds it)
            from hemob_mj.physics.route import project
            x, y = (float(v) for v in d.sensordata[self.s_cpos[:2]])
            _, s.sroute, s.ey, _, _ = project(self._kroute, 0, x, y)
        self._kargs = None
        self._dirty = False

    def _kernel_params(self, K, p, kctrl: int) -> None:
        """The kernel's parameters (kstate.PARAMS) into the record ``p``."""
        m, v = self.model, self.v
        dl, pu, tp, T = v.driveline, v.power_unit, self.tire_params, self.terrain
        p.dt, p.sigma, p.veps, p.kalpha, p.zeta = self.dt, tp.sigma, tp.v_eps, tp.k_alpha, tp.zeta
        p.jspin, p.mcorner = tp.spin_inertia, tp.corner_mass
        p.tire_r, p.tire_k, p.tire_c = v.wheel.tire_radius, v.wheel.tire_stiffness, v.wheel.tire_damping
        p.drag, p.rz_static = self._drag, self.r_z_static
        p.ufd, p.k, p.ulock, p.urate, p.bcap = dl.u_fd, dl.K, dl.u_lock, dl.u_rate_max, dl.brake_capacity
        p.bmodel = 0.0 if dl.brake_model == "ideal" else 1.0
        p.eddy_wc, p.eddy_tau, p.servo_kp, p.servo_ki = dl.eddy_omega_c, dl.eddy_tau, dl.ring_servo_kp, dl.ring_servo_ki
        p.gov_kp, p.gov_ki, p.tmax, p.pmax, p.ramp = (pu.governor_kp, pu.governor_ki, pu.torque_max, pu.power_max,
                                                      pu.ramp_time)
        p.proto, p.power = {"speed": 0.0, "power": 1.0, "torque": 2.0}[self.protocol.kind], self.protocol.power
        p.mean_from = MEAN_FROM
        p.tx0, p.tdx, p.tnx, p.ty0, p.tdy, p.tny = T.x[0], T.dx, T.nx, T.y[0], T.dy, T.ny
        p.heptu = 1.0 if self.topology == "heptu" else 0.0
        p.nsamp, p.mid = self._nsamp, self._mid
        p.rw, p.shaft_j, p.wcoef = self.r_w, self.shaft_inertia, self._wheel_coef
        rims, box = self._gated_geoms()
        p.gate = 1.0 if self.collision_gating else 0.0
        p.gate_margin, p.gate_every = self._setting("GATE_MARGIN"), self._setting("GATE_EVERY")
        p.rim_r, p.rim_hw = float(m.geom_size[rims[0], 0]), float(m.geom_size[rims[0], 1])
        if not hasattr(self, "_user_flags"):
            self._user_flags = int(m.opt.disableflags)
        m.opt.disableflags = self._user_flags      # as given (the gate may have set a bit)
        bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        p.dsbl_contact = bit if (self.collision_gating and not self._user_flags & bit) else 0.0
        lo, hi = m.geom_pos[box[0]][0] - m.geom_size[box[0]][0], m.geom_pos[box[-1]][0] + m.geom_size[box[-1]][0]
        p.box[:] = (0.5 * (hi - lo), *m.geom_size[box[0]][1:], 0.5 * (lo + hi), *m.geom_pos[box[0]][1:])  # the tiles' union
        if not hasattr(self, "_collide_bits"):       # as compiled (the gate may have switched them off)
            self._collide_bits = (float(m.geom_contype[box[0]]), float(m.geom_conaffinity[box[0]]))
        p.contype, p.conaff = self._collide_bits
        # the kernel evaluates the vehicle's sensors itself where it can (kernel.eval_sensors)
        table = K.sensor_table(m) if self._setting("OWN_SENSORS") else None
        self._kstab = table if table is not None else np.zeros((0, 5), dtype=np.int64)
        # (also where the model's own flags have MuJoCo's sensors off: the kernel needs them)
        p.own_sensors = 1.0 if table is not None else 0.0
        p.dsbl_sensor = float(int(mujoco.mjtDisableBit.mjDSBL_SENSOR)) if table is not None else 0.0
        p.csteps, p.lsteps, p.speed = self.control_steps, self.log_steps, self.protocol.speed
        p.v0, p.launch = self.start_speed, self.launch
        if _in_kernel(self.steering) == "lane_keeping":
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
            p.qs_iter, p.umax = K.QS_NEWTON, dl.u_max
            if not controller_fits(self):
                p.kctrl = 0.0            # built for another vehicle: the Python path
            if kctrl == K.KCTRL_ADAPTIVE:
                p.ka_lam, p.ka_smin, p.ka_noise2 = c.lam, c.s_min, c.noise2
            p.ncand = len(c.u)
        # the differentials (binding._bind_diffs)
        p.diffs = 1.0 if np.any(self.diff_code != 0) else 0.0
        p.diff_code, p.diff_coef = self.diff_code, self.diff_coef
        lay = self.layout
        p.diff_bias, p.diff_pre, p.diff_ramp = lay.torsen_bias, lay.clutch_preload, lay.clutch_ramp
        p.tv_od = self.tv_od
        tv = getattr(self, "vectoring", None)
        if self._vectoring_compiled():
            p.tv_kernel = 1.0
            p.tv_kslip, p.tv_band, p.tv_kyaw, p.tv_cap, p.tv_wb = (tv.k_slip, tv.band, tv.k_yaw, tv.capacity,
                                                                   tv.wheelbase)

    def _kernel_index(self, K, ix) -> None:
        """The kernel's indices into MuJoCo's arrays (kstate.INDEX) into the record ``ix``."""
        m, d = self.model, self.data
        ix.spos, ix.svel, ix.saxis = self.s_pos.ravel(), self.s_vel.ravel(), self.s_axis.ravel()
        ix.somega, ix.scvel, ix.scquat, ix.scpos, ix.scang = (self.s_omega, self.s_cvel, self.s_cquat,
                                                              self.s_cpos, self.s_cang)
        ix.wbody, ix.cbody, ix.spin = self.wheel_body, self.chassis_body, self.spin_dof
        ix.dof_in = self.dof_in
        ix.dof_ring = self.dof_ring if self.dof_ring is not None else 0
        ix.shafts, ix.weq, ix.steer, ix.pu, ix.neq = self.shaft_dofs, self._wheel_eq, self.a_steer, self.a_pu, self.neq
        ix.rimgeom, ix.boxgeom = self._gated_geoms()
        if self._kreads:       # the kernel's: MuJoCo's structs by address
            from hemob_mj.engine import mjabi
            ix.dsbl = self._kflagoff = getattr(self, "_kflagoff", None) or mjabi.disableflags_offset(m)
            ix.timecb = 0 if self._setting("MUJOCO_TIMERS") else mjabi.timer_callback_address()
            ix.warn, ix.nwarn = mjabi.warning_offset(d)
        ix.diff_geq, ix.diff_ten, ix.diff_leq = self.diff_geq, self.diff_ten, self.diff_leq
        ix.diff_dof = self.diff_dof.ravel()
        ix.tv_prop = self.tv_prop

    def _advance(self, n: int):
        K = self._K
        S = self._kS
        if self._kargs is None:
            _require_kernel()
            from hemob_mj.engine import mjabi
            m, d = self.model, self.data
            f1, f2 = self._kfn
            self._kargs = (f1, f2, mjabi.address(m), mjabi.address(d), *self._koffsets, self._kP, self._kIX, S,
                           self._kO, self._kmaps, self._koffs, d.sensordata, d.qpos, d.qvel, d.qacc,
                           d.qfrc_applied, d.actuator_force, d.ctrl, d.xfrc_applied, m.dof_frictionloss,
                           self._kqvel_step, self._ktime, m.geom_contype, m.geom_conaffinity)
            self._ktail = (self._tf_bodies.astype(np.int64), d.xpos, d.xquat, d.xmat, self._kstab,
                           d.site_xpos, d.site_xmat, m.site_quat, d.cvel, d.subtree_com)
            if not K.advance.overloads:
                K.advance(0, *self._kargs, self._knorows, *self._ktail, self._kring, self._kroute,
                          self.model.tendon_frictionloss)   # compile or load once
        self._kP[K.P_KDRIVE] = 0.0
        status, _, _ = self._kernel_call(n, self._knorows)
        self._kernel_status(status)
        if self.terrain.window is not None:
            self._follow_window()

    def _kernel_call(self, n: int, rows: np.ndarray):
        """The kernel for ``n`` steps with this instant's commands: (status, steps, rows)."""
        K, S = self._K, self._kS
        S[K.S_W0CMD] = self.omega0_cmd
        S[K.S_STEER] = self.steer_cmd
        if self.u_cmd is not None:
            S[K.S_UCMD] = self.u_cmd
        if self.protocol.kind == "torque":
            status, done, got = self._kernel_call_torque(n, rows)
        else:
            status, done, got = self._entry(K.entry_point(), n, rows)
        self.step_count += done
        self._dirty = True
        return status, done, got

    def _kernel_call_torque(self, n: int, rows: np.ndarray):
        """The ``torque`` protocol's steps: T_in(t), a Python callable, evaluated at each step's
        time into the kernel's S_TCMD, one step a call (the power unit limits it there)."""
        K, S, d = self._K, self._kS, self.data
        fn, prof = K.entry_point(), self.protocol.profile
        status, done, got = K.STATUS_OK, 0, 0
        while done < n:
            S[K.S_TCMD] = prof(d.time) if prof is not None else 0.0
            status, k, g = self._entry(fn, 1, rows[got:])
            done, got = done + k, got + g
            if status != K.STATUS_OK or k == 0 or (rows.shape[0] > 0 and got == rows.shape[0]):
                break
        return status, done, got

    def _kernel_status(self, status):
        K = self._K
        if status not in (K.STATUS_OK, K.STATUS_ROW):
            t = float(self._ktime[0])
            if status == K.STATUS_WARNING:
                bad = [mujoco.mjtWarning(j).name for j, w in enumerate(self.data.warning) if w.number]
                raise SimulationDiverged(t, f"MuJoCo warning {', '.join(bad)}")
            reason = {K.STATUS_TIRE: "non-finite tire force (wheel state)",
                      K.STATUS_BADQACC: "MuJoCo found a NaN or huge acceleration (mjWARN_BADQACC)",
                      K.STATUS_STATE: "non-finite MuJoCo state"}[status]
            raise SimulationDiverged(t, reason)

    @property
    def kernel_drives(self) -> bool:
        """Whether the kernel can run the control instants itself: the compiled control (not
        ``compiled=False``), the built-in driver (no V*(t) profile), a steering that runs in the kernel (LaneKeeping),
        and no u controller, or one that runs in the kernel (FixedRatio, the optimized or
        adaptive one on its compiled path, built for this vehicle: :meth:`_kernel_controller`)."""
        return (self.compiled and not self.python_control and self.protocol.profile is None
                and (getattr(self, "vectoring", None) is None         # or its controller in the kernel
                     or self._kP[self._K.P_TV_KERNEL] != 0)
                and self._kernel_steers()
                and (self.controller is None or _in_kernel(self.controller) == "fixed"
                     or (self._kernel_controller() != 0 and self.controller is self._kctrl_of
                         and self._kP[self._K.P_KCTRL] != 0)))

    def _kernel_steers(self) -> bool:
        """Whether the kernel runs the steering: a LaneKeeping (its class's own declaration)
        on the simulation's route, whose table the kernel follows."""
        return (_in_kernel(self.steering) == "lane_keeping"
                and getattr(self.steering, "route", None) is not None
                and (self.steering.route is self.route or (self.steering.route.default and self.route.default)))

    def _kernel_controller(self) -> int:
        """kernel.KCTRL_OPTIMIZED or KCTRL_ADAPTIVE where the u controller declares that the
        kernel runs it (``runs_in_kernel``, its class's own) and is on its compiled path; else 0."""
        from hemob_mj.engine import kernel as K
        kind = _in_kernel(self.controller)
        if kind == "optimized" and self.controller.compiled:
            return K.KCTRL_OPTIMIZED
        if kind == "adaptive" and self.controller.compiled:
            return K.KCTRL_ADAPTIVE
        return 0

    def _vectoring_compiled(self) -> bool:
        """Whether the torque-vectoring rear axle's controller is the law the compiled control
        instant runs (SlipYawVectoring's own declaration, at the driveline's clutch capacity)."""
        tv = getattr(self, "vectoring", None)
        return _in_kernel(tv) == "slip_yaw" and tv.capacity == self.layout.vectoring_capacity

    def _kctrl_load(self):
        """The u controller's state into the kernel's S (before a kernel call)."""
        K, S, c = self._K, self._kS, self.controller
        S[K.S_DSET] = 0.0 if c.demand is None else 1.0
        S[K.S_DEMAND] = 0.0 if c.demand is None else c.demand
        S[K.S_ULAST] = c.last
        if self._kP[K.P_KCTRL] == K.KCTRL_ADAPTIVE:
            S[K.S_THETA:K.S_THETA + 8] = c.theta.ravel()
            S[K.S_PCOV:K.S_PCOV + 16] = c.P.ravel()

    def _kctrl_store(self):
        """The kernel's controller state back into the u controller (after a kernel call)."""
        K, S, c = self._K, self._kS, self.controller
        c.demand = float(S[K.S_DEMAND]) if S[K.S_DSET] != 0.0 else None
        c.last = float(S[K.S_ULAST])
        if self._kP[K.P_KCTRL] == K.KCTRL_ADAPTIVE:
            c.theta = S[K.S_THETA:K.S_THETA + 8].reshape(4, 2).copy()
            c.P = S[K.S_PCOV:K.S_PCOV + 16].reshape(4, 2, 2).copy()
        self.u_cmd = float(S[K.S_UCMD])

    def begin_rows(self, goal: float | None, end_x: float, immobile: bool, warn0: int) -> None:
        """Prepare :meth:`run_rows` for a run loop starting now: rows after this run's
        steps 1, 1 + log_steps, …; its stops (goal metres from the first row's x, the
        course end, the immobility rule) and MuJoCo's warning count so far."""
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

    def run_rows(self, n: int, rows: np.ndarray):
        """Up to ``n`` physics steps in one kernel call, the control instants included
        (:attr:`kernel_drives`), the log rows written into the preallocated ``rows``.
        Returns (rows written, stopped, divergence): it returns early when ``rows`` is full,
        or stopped after a row at which the run loop must stop, or at a divergence (the
        SimulationDiverged, not raised, so that the rows before it are logged first)."""
        K, S = self._K, self._kS
        if self._kargs is None:
            self._advance(0)
        self._row_diag = []
        if not self.kernel_drives:
            return self._run_rows_python_control(n, rows)
        if self.step_count == 0:
            self._control()                       # the first instant applies the u controller
            S[K.S_KSKIP] = 1.0
        S[K.S_VSTAR] = math.nan if self._vstar_prev is None else self._vstar_prev
        S[K.S_VXPREV] = math.nan if self._vx_prev is None else self._vx_prev
        S[K.S_LKIDX] = self.steering.state[0]
        n0 = S[K.S_NCTRL]
        kctrl = self._kP[K.P_KCTRL] != 0
        if kctrl:
            self._kctrl_load()
        self._kP[K.P_KDRIVE] = 1.0
        try:
            status, _, nrows = self._kernel_call(n, rows)
        finally:
            self._kP[K.P_KDRIVE] = 0.0
            S[K.S_KSKIP] = 0.0
            if kctrl:
                self._kctrl_store()
        if S[K.S_NCTRL] != n0:                  # the kernel's control instants, as _measure keeps them
            self.omega0_cmd, self.steer_cmd = float(S[K.S_W0CMD]), float(S[K.S_STEER])
            self._vstar_prev, self._vx_prev = float(S[K.S_VSTAR]), float(S[K.S_VXPREV])
            self.steering.state[0] = S[K.S_LKIDX]
        try:
            self._kernel_status(status)
        except SimulationDiverged as e:
            return nrows, True, e
        return nrows, status == K.STATUS_ROW, None

    def _run_rows_python_control(self, n: int, rows: np.ndarray):
        """run_rows for a Python controller (or steering, or V*(t) profile): it runs at each
        control instant as in run_steps, the kernel steps between instants into the rows."""
        K = self._K
        done = nrows = 0
        diag = getattr(self.controller, "diagnostics", None)
        while done < n and nrows < rows.shape[0]:
            phase = self.step_count % self.control_steps
            if phase == 0:
                try:
                    self._control()
                except ControllerFailed as e:
                    return nrows, True, e
            if diag is not None:
                self._row_diag.append((nrows, diag()))     # (first row, diagnostics) of the instant
            k = min(n - done, self.control_steps - phase)
            status, steps, got = self._kernel_call(k, rows[nrows:])
            done += steps
            nrows += got
            try:
                self._kernel_status(status)
            except SimulationDiverged as e:
                return nrows, True, e
            if status == K.STATUS_ROW:
                return nrows, True, None
        return nrows, False, None

    def _sync_from_kernel(self):
        """The kernel's outputs as the reference path keeps them (out, slip, indices, energies)."""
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
        """``out``, ``slip``, ``tan_a``, indices and measured u of the kernel arrays O, S
        (fresh objects; no attribute of the Simulation is read or written)."""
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
    """Whether ``sim``'s optimized or adaptive u controller was built for its vehicle (its
    control period, gearing and rolling radii): what the compiled control instant (the
    kernel's, the plugin's) takes of the vehicle in its stead."""
    c, v, dl = sim.controller, sim.v, sim.v.driveline
    return not (c.dt != v.sim.control_period or c.gear.u_fd != dl.u_fd or c.gear.K != dl.K
                or c.gear.u_lock != dl.u_lock or np.any(c.r_w != sim.r_w))
