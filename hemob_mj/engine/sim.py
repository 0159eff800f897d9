"""The full-body simulation: MuJoCo model + tire forces + driveline control + indices.

One physics step, in a fixed order (Chrono's synchronize-then-advance):
  1. driver and controllers (every control period): ω_0* or P*, steering, u_HE-PTU cmd
  2. power unit (governor) and ring-brake servo, from the step's shaft speeds
  3. mj_step1 (kinematics, velocities, sensors of this state)
  4. terrain queries under the wheels, tire forces (hemob_mj.physics.tire), applied as xfrc
  5. mj_step2 (actuation, constraint solve incl. gear constraints, integration)
  6. read back the driveline torques of this state; mobility indices; log row
"""
from __future__ import annotations

import math
import os

import mujoco
import numpy as np

from hemob_mj.controllers.base import Command, Measurement
from hemob_mj.controllers.fixed import FixedRatio
from hemob_mj.controllers.lane_keeping import LaneKeeping

from hemob_mj.physics import indices as ix
from hemob_mj.physics.driveline import DRIVELINES, PowerUnit, RingBrake, topology_of, u_hept_from_speeds
from hemob_mj.build.model import CORNERS, compile_scene
from hemob_mj.engine.task import DRIVE_OMEGA0, IMMOBILE_DISTANCE, IMMOBILE_WINDOW, MEAN_FROM, Protocol  # noqa: F401 — Protocol re-exported
from hemob_mj.physics.terrain import Terrain
from hemob_mj.physics.tire import TireParams, normal_force, tire_step
from hemob_mj.inputs.vehicle import Vehicle


def default_controller(driveline: str, vehicle: Vehicle, protocol: str = "speed"):
    """The HE-PTU controller that defines each driveline of the study (physics.md §7)."""
    if driveline == "non-optimized":
        return FixedRatio(1.0)
    if driveline == "optimized":
        from hemob_mj.controllers.optimizing import OptimizingHEPTU
        return OptimizingHEPTU(vehicle, protocol="power" if protocol == "power" else "speed")
    if driveline == "adaptive":
        from hemob_mj.controllers.adaptive import AdaptiveHEPTU
        return AdaptiveHEPTU(vehicle, protocol="power" if protocol == "power" else "speed")
    raise ValueError(f"driveline: no HE-PTU controller for {driveline!r}")


VIS_RESOLUTION = 0.5   # m, cell size of the visual-only heightfield (drawn geometry)
TEX_RESOLUTION = 0.2   # m, texel size of its texture
GATE_MARGIN = 0.10     # m, rims and chassis collide with the terrain only this close to it
GATE_EVERY = 10        # physics steps between evaluations of that test
# MuJoCo's constraint islands are off (mjDSBL_ISLAND): the vehicle is one kinematic tree and
# the gear equalities tie every shaft to its wheels, so whatever touches the ground the whole
# system is one island and the solve is the same, bit for bit (tests/test_kernel.py), while
# finding the islands again each step cost 0.6-0.8 µs of an 8.7 µs step.
ISLANDS = False
# The compiled step evaluates the vehicle's sensors itself (kernel.eval_sensors, the same
# bits) with MuJoCo's sensor stages off during its calls: 0.3 µs of an 8 µs step.
OWN_SENSORS = True
# MuJoCo's stage timers (the clock that the mujoco bindings install process-wide as
# mjcb_time, read ~20 times a step for mjData.timer) are off while the kernel steps:
# 0.6 µs of a 7.5 µs step. True keeps them (profiling MuJoCo's stages in a hemob run).
MUJOCO_TIMERS = False


def _warn_to_python(msg: str) -> None:
    import warnings
    warnings.warn(f"MuJoCo: {msg}", RuntimeWarning, stacklevel=2)


# MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the working directory.
# hemob writes nothing there: outside a run (which logs into its own folder), MuJoCo's
# warnings become Python warnings, unless the user installed a handler of their own.
if mujoco.get_mju_user_warning() is None:
    mujoco.set_mju_user_warning(_warn_to_python)


class ControllerFailed(RuntimeError):
    """An exception raised inside a controller's ``update`` (CLI: exit 1 with the label,
    the time and the message; the log so far stays readable)."""

    def __init__(self, label: str, t: float, error: BaseException):
        self.label, self.t, self.error = label, t, error
        super().__init__(f"controller {label!r} raised {type(error).__name__} at t = {t:.3f} s: "
                         f"{error}")


class SimulationDiverged(RuntimeError):
    def __init__(self, t: float, reason: str):
        super().__init__(f"simulation diverged at t = {t:.3f} s: {reason}")
        self.t = t
        self.reason = reason


def quat_to_euler(q):
    """(roll, pitch, yaw) of a unit quaternion w, x, y, z (ZYX convention)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class DiagBlock:
    """The kernel adaptive controller's diagnostics of a block of log rows, as arrays: each
    row's dict (AdaptiveHEPTU.diagnostics of the instant before it, and the true μ_px and k
    under the wheels, as row_of adds them) made only when it is read (``tolist``, iterating,
    indexing), so that a block costs no Python per row where only the log needs them."""

    KEYS = ("mu_hat", "k_hat", "u_choice", "mu_true", "k_true")

    def __init__(self, mu_hat, k_hat, u_choice, mu_true, k_true):
        self.arrays = (mu_hat, k_hat, u_choice, mu_true, k_true)

    def __len__(self) -> int:
        return len(self.arrays[2])

    def tolist(self) -> list[dict]:
        keys = self.KEYS
        return [dict(zip(keys, vals)) for vals in zip(*(a.tolist() for a in self.arrays))]

    def __iter__(self):
        return iter(self.tolist())

    def __getitem__(self, j):
        return self.tolist()[j]


def has_diag(diag) -> bool:
    """Whether a block's ``diag`` column (a list, or a DiagBlock) holds any diagnostics."""
    return isinstance(diag, DiagBlock) or any(d is not None for d in diag)


class History:
    """Logged rows (every log period) as columns; filled by the run loop. ``rows``: each key's
    list of values, row by row (as the row dicts have them); ``h[key]``: a float array.
    Rows come one at a time (:meth:`add`) or as blocks of columns (:meth:`extend`), which are
    kept as given (arrays) and turned into lists only when ``rows`` is read."""

    def __init__(self):
        self._cols: dict[str, list] = {}      # key → chunks: lists of values, or arrays

    def add(self, row: dict):
        for k, v in row.items():
            ch = self._cols.get(k)
            if ch is None:
                self._cols[k] = [[v]]
            elif type(ch[-1]) is list:
                ch[-1].append(v)
            else:
                ch.append([v])

    def extend(self, cols: dict):
        """Rows given as columns (arrays or lists of equal length), as ``add`` of each row."""
        for k, v in cols.items():
            self._cols.setdefault(k, []).append(v)

    @property
    def rows(self) -> dict:
        for k, ch in self._cols.items():
            if len(ch) != 1 or type(ch[0]) is not list:
                out = []
                for c in ch:
                    out.extend(c.tolist() if isinstance(c, (np.ndarray, DiagBlock)) else c)
                self._cols[k] = [out]
        return {k: ch[0] for k, ch in self._cols.items()}

    def __len__(self) -> int:
        ch = self._cols.get("t", [])
        return sum(len(c) for c in ch)

    def __getitem__(self, k) -> np.ndarray:
        ch = self._cols[k]
        if all(isinstance(c, np.ndarray) for c in ch):
            return np.concatenate(ch).astype(float, copy=False) if len(ch) != 1 else ch[0].astype(float)
        return np.asarray(self.rows[k], dtype=float)

    def __contains__(self, k):
        return k in self._cols


def scene_model(v: Vehicle, T: Terrain, topology: str, decor: bool = False) -> mujoco.MjModel:
    """The compiled scene of a vehicle on a terrain: the collision heightfield at the terrain's
    resolution, the visual one decimated, its texture (μ_px, relief, grid). ``decor``: the
    renderer's twin with the vehicle's full visual dress (same bodies, joints and state)."""
    elev, z0, zr = T.hfield()
    hx = (T.x[-1] - T.x[0]) / 2
    hy = (T.y[-1] - T.y[0]) / 2
    # visual decimation: steps that divide both grids, so the spans stay exact; the
    # texture (μ_px, relief shading, grid) is finer than the drawn geometry
    def step(res):
        return next(k for k in range(max(1, round(res / T.scenario.resolution)), 0, -1)
                    if (T.nx - 1) % k == 0 and (T.ny - 1) % k == 0)
    f, ft = step(VIS_RESOLUTION), step(TEX_RESOLUTION)
    vis = elev[::f, ::f]
    m = compile_scene(
        v, topology, decor=decor, nrow=T.ny, ncol=T.nx, size=(hx, hy, zr, 1.0),
        center_x=(T.x[0] + T.x[-1]) / 2, z_offset=z0, vis_nrow=vis.shape[0],
        vis_ncol=vis.shape[1], tex_nrow=len(T.y[::ft]), tex_ncol=len(T.x[::ft]))
    for name, data in (("terrain", elev), ("terrain_vis", vis)):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, name)
        a = m.hfield_adr[i]
        m.hfield_data[a: a + data.size] = data.ravel()
    # the μ_px map as the visual terrain's texture (texture row 0 is the +y edge)
    from hemob_mj.build.texture import terrain_texture
    tex = terrain_texture(T, ft)
    t_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "terrain_mu")
    m.tex_data[m.tex_adr[t_id]: m.tex_adr[t_id] + tex.size] = tex.ravel()
    return m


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


class Simulation:
    out = _Synced()
    slip = _Synced()
    tan_a = _Synced()
    _ind = _Synced()
    _u_meas = _Synced()
    u_ref = _Synced()
    energy_in = _Synced()
    energy_brake = _Synced()
    energy_wheels = _Synced()
    min_wmi = _Synced()
    min_vmi = _Synced()
    eta_sum = _Synced()
    power_unit = _Synced()
    brake = _Synced()

    def __init__(self, vehicle: Vehicle, terrain: Terrain, driveline: str = "conventional",
                 protocol: Protocol | None = None, controller=None, steering=None,
                 compiled: bool | None = None, collision_gating: bool = True):
        """``compiled``: step through the numba kernel (hemob_mj.engine.kernel), the default; False
        steps the numpy reference path (also with HEMOB_REFERENCE=1 in the environment). The
        ``torque`` protocol, whose T_in(t) is a Python callable, always takes the reference.
        ``collision_gating`` (compiled path): rims and chassis are tested against the terrain
        only within GATE_MARGIN of it (hemob_mj.engine.kernel.gate_collisions)."""
        if driveline not in DRIVELINES and controller is None:
            raise ValueError(f"driveline: unknown {driveline!r}")
        self.v = vehicle
        self.terrain = terrain
        self.driveline = driveline
        self.topology = topology_of(driveline)
        self.protocol = protocol or Protocol()
        self.dt = vehicle.sim.timestep
        self.control_steps = vehicle.sim.steps(vehicle.sim.control_period, "control_period")
        self.log_steps = vehicle.sim.steps(vehicle.sim.log_period, "log_period")
        if self.topology == "heptu":
            self.controller = controller or default_controller(driveline, vehicle, self.protocol.kind)
        else:
            self.controller = None
        self.steering = steering or LaneKeeping(vehicle.geometry.wheelbase,
                                                vehicle.steering.max_angle)
        self.tire_params = TireParams.from_vehicle(vehicle)
        self.collision_gating = collision_gating
        if compiled is None:
            compiled = os.environ.get("HEMOB_REFERENCE", "") in ("", "0")
        self.compiled = bool(compiled) and self.protocol.kind in ("speed", "power")
        if not self.compiled and controller is None and hasattr(self.controller, "compiled"):
            self.controller.compiled = False      # the reference path all through: numpy solve, EKF
        self._build()
        self.reset()

    # ------------------------------------------------------------------ model
    def _build(self):
        v, T = self.v, self.terrain
        self.model = m = scene_model(v, T, self.topology)
        if not ISLANDS:
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self.data = mujoco.MjData(m)
        name = lambda t, n: mujoco.mj_name2id(m, t, n)
        J, B, S, A = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY,
                      mujoco.mjtObj.mjOBJ_SENSOR, mujoco.mjtObj.mjOBJ_ACTUATOR)
        self.chassis_body = name(B, "chassis")
        self._drag = 0.5 * v.aero.rho * v.aero.cda
        self.wheel_body = np.array([name(B, f"{c}_wheel") for c in CORNERS])
        self._tf_bodies = np.concatenate([[self.chassis_body], self.wheel_body])
        self.spin_dof = np.array([m.jnt_dofadr[name(J, f"{c}_spin")] for c in CORNERS])

        def sens(n):
            i = name(S, n)
            return np.arange(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i])
        self.s_pos = np.stack([sens(f"{c}_pos") for c in CORNERS])
        self.s_vel = np.stack([sens(f"{c}_linvel") for c in CORNERS])
        self.s_axis = np.stack([sens(f"{c}_axis") for c in CORNERS])
        self.s_omega = np.concatenate([sens(f"{c}_omega") for c in CORNERS])
        self.s_cpos, self.s_cquat = sens("chassis_pos"), sens("chassis_quat")
        self.s_cvel, self.s_cang = sens("chassis_linvel"), sens("chassis_angvel")
        self.a_steer = np.array([name(A, "FL_steer"), name(A, "FR_steer")])
        self.a_pu = name(A, "power_unit")
        self.dof_in = m.jnt_dofadr[name(J, "input")]
        if self.topology == "heptu":
            self.dof_ring = m.jnt_dofadr[name(J, "ring")]
            self.dof_carrier = m.jnt_dofadr[name(J, "carrier")]
            self.shaft_dofs = np.array([self.dof_in, self.dof_ring, self.dof_carrier])
        else:
            self.dof_ring = None
            self.shaft_dofs = np.array([self.dof_in, m.jnt_dofadr[name(J, "prop_front")],
                                        m.jnt_dofadr[name(J, "prop_rear")]])
        self.shaft_inertia = m.dof_armature[self.shaft_dofs].copy()
        # which gear equality drives each wheel, and with which tendon coefficient
        self._wheel_eq = np.zeros(4, dtype=int)
        self._wheel_coef = np.zeros(4)
        spin_jnt = [m.dof_jntid[dof] for dof in self.spin_dof]
        for e in range(m.neq):
            ten = m.eq_obj1id[e]
            for w in range(m.tendon_adr[ten], m.tendon_adr[ten] + m.tendon_num[ten]):
                if m.wrap_objid[w] in spin_jnt:
                    i = spin_jnt.index(m.wrap_objid[w])
                    self._wheel_eq[i], self._wheel_coef[i] = e, m.wrap_prm[w]
        assert np.all(self._wheel_coef != 0), "each wheel must sit in a gear constraint"
        self.neq = m.neq
        self.r_w = v.rolling_radius
        self.r_z_static = v.static_wheel_load
        offs = np.asarray(v.tire.sample_offsets, float)
        self._offs = offs[None, :]
        self._nsamp = len(offs)
        self._mid = int(np.argmin(np.abs(offs)))
        self._xfrc = np.zeros((4, 6))

    def reset(self):
        m, d, v = self.model, self.data, self.v
        if hasattr(self, "_user_flags"):
            # the collision gate's changes undone: the model as compiled
            m.opt.disableflags = self._user_flags
            ct, ca = self._collide_bits
            for g in self._kIX[self._K.IX_RIMGEOM:self._K.IX_BOXGEOM + 1]:
                m.geom_contype[g], m.geom_conaffinity[g] = int(ct), int(ca)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        x0 = self.terrain.scenario.start_x
        wxy = v.wheel_xy
        hw = self.terrain.height_at(x0 + wxy[:, 0], wxy[:, 1])
        # Sit the chassis so each tire carries about its static load on the local ground.
        d.qpos[2] = float(np.mean(hw)) + v.chassis.cg_height
        grade = (np.mean(hw[:2]) - np.mean(hw[2:])) / v.geometry.wheelbase
        pitch = -math.atan(grade)
        d.qpos[3:7] = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
        mujoco.mj_forward(m, d)
        self.slip = np.zeros(4)
        self.tan_a = np.zeros(4)
        self.power_unit = PowerUnit(v)
        self.brake = RingBrake(v) if self.topology == "heptu" else None
        if self.brake is not None:
            m.dof_frictionloss[self.dof_ring] = 0.0
        if callable(getattr(self.controller, "reset", None)):      # reset() is optional
            self.controller.reset()
        self.steering.reset()
        self.step_count = 0
        self._pending = None
        self.u_cmd = 1.0 if self.topology == "heptu" else None
        self.u_ref = self.u_cmd
        self.steer_cmd = 0.0
        self.omega0_cmd = 0.0
        self.energy_in = 0.0
        self.energy_brake = 0.0
        self.energy_wheels = 0.0
        self.min_wmi = math.inf     # over every physics step after MEAN_FROM
        self.min_vmi = math.inf
        # Per-step results (state of the step just taken), arrays of 4 in wheel order.
        z4 = np.zeros(4)
        self.out = {"f_x": z4.copy(), "f_y": z4.copy(), "r_x": z4.copy(), "r_z": z4.copy(),
                        "v_x": z4.copy(), "omega": z4.copy(), "mu": z4.copy(), "k": z4.copy(), "f_r": z4.copy(),
                        "torque": z4.copy(), "wheel_pos": np.zeros((4, 3)), "t_brake": 0.0, "t_in": 0.0,
                        "omega0": 0.0, "omega_ring": 0.0, "p_in": 0.0, "p_brake": 0.0, "p_shafts": 0.0}
        self._vx_prev = None
        self._vstar_prev = None
        self._u_meas = self.u_hept()
        self._ind = ix.indices_now(z4, np.ones(4), z4, np.ones(4), self.r_w, self.r_z_static,
                                   0.0, 0.0, 1.0, v.driveline.u_fd)
        self.eta_sum = 0.0          # Σ η_vmp over physics steps (finite values), e.g. for rewards
        if self.compiled:
            self._kernel_init()

    # ------------------------------------------------------------------ measurement
    def chassis_state(self):
        sd = self.data.sensordata
        q = sd[self.s_cquat]
        roll, pitch, yaw = quat_to_euler(q)
        vel = sd[self.s_cvel]
        c, s = math.cos(yaw), math.sin(yaw)
        v_x = c * vel[0] + s * vel[1]
        v_y = -s * vel[0] + c * vel[1]
        return sd[self.s_cpos].copy(), (roll, pitch, yaw), v_x, v_y, float(sd[self.s_cang][2])

    def u_hept(self):
        """Measured u_HE-PTU = (ω_0/ω_front_axle)/u_fd; the planetary kinematics near standstill."""
        if self.topology != "heptu":
            return None
        o = self.out
        wfa = 0.5 * (o["omega"][0] + o["omega"][1])
        if abs(wfa) > 0.5:
            return u_hept_from_speeds(o["omega0"], wfa, self.v.driveline.u_fd)
        w0 = o["omega0"]
        d = self.v.driveline
        den = w0 + d.K * o["omega_ring"]
        return d.u_lock * w0 / den if abs(w0) > 0.5 and abs(den) > 1e-9 else self.u_ref

    def measurement(self, a_desired: float | None = None) -> Measurement:
        """What the controllers see. The force demand is Eq. 1's right side: the measured
        Σ F_x less the inertial force actually spent, m·a (from the chassis speed over the
        last control period), plus the one the driver asks for, m·a_desired (none given:
        the acceleration that happened). A wheel spinning on a low-μ patch thus does not
        lower the demand the driveline must meet."""
        pos, (_roll, _pitch, yaw), v_x, v_y, r = self.chassis_state()
        o = self.out
        a_act = (v_x - self._vx_prev) / self.v.sim.control_period if self._vx_prev is not None else 0.0
        self._vx_prev = v_x
        a_des = a_act if a_desired is None else a_desired
        f_demand = float(np.sum(o["f_x"])) + self.v.total_mass * (a_des - a_act)
        return Measurement(
            t=self.data.time, x=float(pos[0]), y=float(pos[1]), yaw=yaw, v_x=v_x, v_y=v_y,
            yaw_rate=r, omega0=o["omega0"], t_in=o["t_in"], omega=o["omega"].copy(),
            slip=self.slip.copy(), f_x=o["f_x"].copy(), r_z=o["r_z"].copy(),
            wheel_x=o["wheel_pos"][:, 0].copy(), wheel_y=o["wheel_pos"][:, 1].copy(),
            u_hept=self._u_meas, omega_ring=o["omega_ring"], t_brake=o["t_brake"],
            f_demand=f_demand)

    def terrain_query(self, px, py):
        """The terrain oracle handed to controllers: (μ_px, k, f_r) at points."""
        px, py = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float))
        mu, k, fr = self.terrain.sample_properties(px.ravel(), py.ravel())
        return mu.reshape(px.shape), k.reshape(px.shape), fr.reshape(px.shape)

    # ------------------------------------------------------------------ stepping
    def _control(self):
        meas = self._pending if self._pending is not None else self._measure()
        self._pending = None
        self._apply_controller(meas)

    def begin_control(self) -> Measurement:
        """The Measurement of the control instant about to come (the state now), as the
        controllers will see it on the next step; computed once, so a caller (the Gymnasium
        environment) observes exactly what the controller is handed, and a run with it
        stays bit for bit the run without it. Only at a control instant."""
        if self.step_count % self.control_steps != 0:
            raise RuntimeError("begin_control: not at a control instant")
        if self._pending is None:
            self._pending = self._measure()
        return self._pending

    def _measure(self) -> Measurement:
        """Driver and steering of this control instant, and the controllers' Measurement."""
        t = self.data.time
        # driver: the target theoretical speed V*(t), ω_0* = V*/r_a*^0 (Eq. 21)
        p = self.protocol
        a_des = None
        if p.kind in ("speed", "power"):
            v_star = p.profile(t) if p.profile is not None else \
                p.speed * min(1.0, t / self.v.power_unit.ramp_time)
            self.omega0_cmd = v_star / self._ind["r_a_star0"]
            if p.kind == "speed" or t < self.v.power_unit.ramp_time:
                a_des = (v_star - self._vstar_prev) / self.v.sim.control_period \
                    if self._vstar_prev is not None else 0.0
            self._vstar_prev = v_star
        meas = self.measurement(a_des)
        cmd = self.steering.update(meas, None)
        if cmd.steer is not None:
            self.steer_cmd = cmd.steer
        return meas

    def _apply_controller(self, meas: Measurement):
        t = meas.t
        if self.controller is not None:
            tq = self.terrain_query if getattr(self.controller, "uses_terrain", False) else None
            try:
                c: Command = self.controller.update(meas, tq)
                u = None if c is None or c.u_hept is None else float(c.u_hept)
            except Exception as e:
                raise ControllerFailed(self.driveline, t, e) from e
            if u is not None:
                if not math.isfinite(u):
                    raise ControllerFailed(self.driveline, t, ValueError(f"u_hept = {u} is not finite"))
                d = self.v.driveline
                self.u_cmd = min(max(u, d.u_lock), d.u_max)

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

    def step(self):
        """One physics step (controllers first, at a control instant)."""
        self.run_steps(1)

    def run_steps(self, n: int):
        """``n`` physics steps, the controllers called at their instants in between; on the
        compiled path MuJoCo and the force law step in C between those instants."""
        while n > 0:
            phase = self.step_count % self.control_steps
            if phase == 0:
                self._control()
            k = min(n, self.control_steps - phase)
            if self.compiled:
                self._advance(k)
            else:
                for _ in range(k):
                    self._physics_step()
            n -= k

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

    # ------------------------------------------------------------------ compiled path
    def _kernel_init(self):
        from hemob_mj.engine import kernel as K
        from hemob_mj.engine import mjabi
        m, d = self.model, self.data
        kctrl = self._kernel_controller() if (self.protocol.profile is None
                                              and _in_kernel(self.steering) == "lane_keeping") else 0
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
        s.umeas = self._u_meas if self._u_meas is not None else 1.0
        if not hasattr(self, "_koffsets"):
            # one more forward pass at the reset state (idempotent), to find the efc pointers
            self._koffsets = mjabi.struct_offsets(m, d)
        mjabi.check(m, d, self._koffsets, self._kflagoff, (int(IX[K.IX_WARN]), int(IX[K.IX_NWARN])))
        self._K = K
        self._kP, self._kIX, self._kS, self._kO = P, IX, S, K.OUTPUTS.zeros()
        K.OUTPUTS.view(self._kO).ras = self._ind["r_a_star0"]          # the driver's first ω_0* reads it
        self._knorows, self._kring = np.zeros((0, 1)), np.zeros((1, 2))
        self._kqvel_step = np.zeros(m.nv)
        self._ktime = np.zeros(1)
        self._kmaps = np.ascontiguousarray(self.terrain._maps)
        self._koffs = np.asarray(self._offs[0], dtype=float).copy()
        self._kfn = mjabi.mujoco_steps()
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
        p.proto, p.power = (0.0 if self.protocol.kind == "speed" else 1.0), self.protocol.power
        p.mean_from = MEAN_FROM
        p.tx0, p.tdx, p.tnx, p.ty0, p.tdy, p.tny = T.x[0], T.dx, T.nx, T.y[0], T.dy, T.ny
        p.heptu = 1.0 if self.topology == "heptu" else 0.0
        p.nsamp, p.mid = self._nsamp, self._mid
        p.rw, p.shaft_j, p.wcoef = self.r_w, self.shaft_inertia, self._wheel_coef
        rims, box = self._gated_geoms()
        p.gate = 1.0 if self.collision_gating else 0.0
        p.gate_margin, p.gate_every = GATE_MARGIN, GATE_EVERY
        p.rim_r, p.rim_hw = float(m.geom_size[rims[0], 0]), float(m.geom_size[rims[0], 1])
        if not hasattr(self, "_user_flags"):
            self._user_flags = int(m.opt.disableflags)
        m.opt.disableflags = self._user_flags      # as given (the gate may have set a bit)
        bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        p.dsbl_contact = bit if (self.collision_gating and not self._user_flags & bit) else 0.0
        p.box[:3], p.box[3:] = m.geom_size[box], m.geom_pos[box]
        if not hasattr(self, "_collide_bits"):       # as compiled (the gate may have switched them off)
            self._collide_bits = (float(m.geom_contype[box]), float(m.geom_conaffinity[box]))
        p.contype, p.conaff = self._collide_bits
        # the kernel evaluates the vehicle's sensors itself where it can (kernel.eval_sensors)
        table = K.sensor_table(m) if OWN_SENSORS else None
        self._kstab = table if table is not None else np.zeros((0, 5), dtype=np.int64)
        # (also where the model's own flags have MuJoCo's sensors off: the kernel needs them)
        p.own_sensors = 1.0 if table is not None else 0.0
        p.dsbl_sensor = float(int(mujoco.mjtDisableBit.mjDSBL_SENSOR)) if table is not None else 0.0
        p.csteps, p.lsteps, p.speed = self.control_steps, self.log_steps, self.protocol.speed
        if _in_kernel(self.steering) == "lane_keeping":
            lk = self.steering
            p.lk_a, p.lk_max, p.lk_ke, p.lk_kr, p.lk_vs = lk.a, lk.max_angle, lk.k_e, lk.k_r, lk.v_soft
            p.power_drives = 1.0 if (self.protocol.kind == "power" and self.protocol.power > 0) else 0.0
        p.ctrl_dt, p.mass = v.sim.control_period, v.total_mass
        p.kctrl = kctrl
        if kctrl:
            c = self.controller
            p.qs_power = 1.0 if c.protocol == "power" else 0.0
            p.qs_bw, p.qs_margin, p.qs_tau = c.brake_weight, c.margin, c.tau
            p.qs_iter, p.umax = K.QS_NEWTON, dl.u_max
            if c.dt != v.sim.control_period or c.gear.u_fd != dl.u_fd or c.gear.K != dl.K \
                    or c.gear.u_lock != dl.u_lock or np.any(c.r_w != self.r_w):
                p.kctrl = 0.0            # built for another vehicle: the Python path
            if kctrl == K.KCTRL_ADAPTIVE:
                p.ka_lam, p.ka_smin, p.ka_noise2 = c.lam, c.s_min, c.noise2
            p.ncand = len(c.u)

    def _gated_geoms(self):
        """The rims' geoms and the chassis box's: the bodies the collision gate switches."""
        geom = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n)
        return [geom(f"{c}_rim") for c in CORNERS], geom("chassis_box")

    def _kernel_index(self, K, ix) -> None:
        """The kernel's indices into MuJoCo's arrays (kstate.INDEX) into the record ``ix``."""
        from hemob_mj.engine import mjabi
        m, d = self.model, self.data
        ix.spos, ix.svel, ix.saxis = self.s_pos.ravel(), self.s_vel.ravel(), self.s_axis.ravel()
        ix.somega, ix.scvel, ix.scquat, ix.scpos, ix.scang = (self.s_omega, self.s_cvel, self.s_cquat,
                                                              self.s_cpos, self.s_cang)
        ix.wbody, ix.cbody, ix.spin = self.wheel_body, self.chassis_body, self.spin_dof
        ix.dof_in = self.dof_in
        ix.dof_ring = self.dof_ring if self.dof_ring is not None else 0
        ix.shafts, ix.weq, ix.steer, ix.pu, ix.neq = self.shaft_dofs, self._wheel_eq, self.a_steer, self.a_pu, self.neq
        ix.rimgeom, ix.boxgeom = self._gated_geoms()
        if not hasattr(self, "_kflagoff"):
            self._kflagoff = mjabi.disableflags_offset(m)
        ix.dsbl = self._kflagoff
        ix.timecb = 0 if MUJOCO_TIMERS else mjabi.timer_callback_address()
        ix.warn, ix.nwarn = mjabi.warning_offset(d)

    def _advance(self, n: int):
        K = self._K
        S = self._kS
        if self._kargs is None:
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
                K.advance(0, *self._kargs, self._knorows, *self._ktail, self._kring)   # compile or load once
        self._kP[K.P_KDRIVE] = 0.0
        status, _, _ = self._kernel_call(n, self._knorows)
        self._kernel_status(status)

    def _kernel_call(self, n: int, rows: np.ndarray):
        """The kernel for ``n`` steps with this instant's commands: (status, steps, rows)."""
        K, S = self._K, self._kS
        S[K.S_W0CMD] = self.omega0_cmd
        S[K.S_STEER] = self.steer_cmd
        if self.u_cmd is not None:
            S[K.S_UCMD] = self.u_cmd
        status, done, got = K.entry_point()(n, *self._kargs, rows, *self._ktail, self._kring)
        self.step_count += done
        self._dirty = True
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
    def tf_bodies(self) -> np.ndarray:
        """Body ids of the /tf frames, in their order: the chassis, then the wheels FL, FR,
        RL, RR (a read-only view)."""
        b = self._tf_bodies.view()
        b.flags.writeable = False
        return b

    # ------------------------------------------------------------------ rows mode
    @property
    def kernel_drives(self) -> bool:
        """Whether the kernel can run the control instants itself: the compiled path, the
        built-in driver (no V*(t) profile), a steering that runs in the kernel (LaneKeeping),
        and no u controller, or one that runs in the kernel (FixedRatio, the optimized or
        adaptive one on its compiled path, built for this vehicle: :meth:`_kernel_controller`)."""
        return (self.compiled and self.protocol.profile is None
                and _in_kernel(self.steering) == "lane_keeping"
                and (self.controller is None or _in_kernel(self.controller) == "fixed"
                     or (self._kernel_controller() != 0 and self.controller is self._kctrl_of
                         and self._kP[self._K.P_KCTRL] != 0)))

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
        S[K.S_XSTART], S[K.S_RHEAD], S[K.S_RLEN] = math.nan, 0.0, 0.0
        S[K.S_WARN0] = warn0
        self._kring = np.zeros((int(IMMOBILE_WINDOW / self.v.sim.log_period) + 16, 2))
        self.row_cols = K.row_layout(self.data.sensordata.shape[0], len(self._tf_bodies))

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

    def rows_columns(self, buf: np.ndarray, count: int, marks=None) -> dict:
        """The log rows of the first ``count`` rows of a :meth:`run_rows` buffer, as columns:
        for each key an array (or a list, for None and the diagnostics) whose values are those
        :meth:`row_of` of each row's snapshot would give, value for value (the arrays sliced,
        the angles from the kernel in the same scalar operations). ``marks``: the
        (first row, diagnostics) of a Python controller's instants (default: the last
        run_rows call's). The arrays are copies: ``buf`` may be refilled."""
        K, c = self._K, self.row_cols
        b = buf[:count]
        O, S = b[:, c["O"]:c["S"]], b[:, c["S"]:c["S"] + K.S_SIZE]
        sd = b[:, c["sd"]:c["xpos"]]
        col = lambda a, i: a[:, i].copy()
        blk = lambda a, i, w=4: a[:, i:i + w].copy()
        w0cmd = col(b, K.R_W0CMD)
        heptu = self.topology == "heptu"
        n = count
        cols = {
            "t": col(b, K.R_T), "x": col(sd, self.s_cpos[0]), "y": col(sd, self.s_cpos[1]),
            "z": col(sd, self.s_cpos[2]), "roll": col(b, K.R_ROLL), "pitch": col(b, K.R_PITCH),
            "yaw": col(b, K.R_YAW), "v_x": col(b, K.R_VX),
            "omega0": col(O, K.O_W0), "t_in": col(O, K.O_TIN), "p_in": col(O, K.O_PIN),
            "v_a": col(O, K.O_VA), "v_a_star": col(O, K.O_VAS), "s_delta_a": col(O, K.O_SDA),
            "eta_vmp": col(O, K.O_ETA), "vmi": col(O, K.O_VMI)}
        for key, at in (("w_omega", K.O_OMEGA), ("w_v_x", K.O_VX)):
            cols[key] = blk(O, at)
        cols["w_slip"] = blk(S, K.S_SLIP)
        for key, at in (("w_f_x", K.O_FX), ("w_f_y", K.O_FY), ("w_r_z", K.O_RZ), ("w_mu_px", K.O_MU),
                        ("w_k", K.O_K), ("w_f_r", K.O_FR), ("w_torque", K.O_TORQUE), ("w_wmi", K.O_WMI)):
            cols[key] = blk(O, at)
        cols["u_hept"] = col(S, K.S_UMEAS) if heptu else [None] * n
        cols["u_hept_cmd"] = col(b, K.R_UCMD) if self.u_cmd is not None else [None] * n
        for key, at in (("t_brake", K.O_TBRK), ("omega_ring", K.O_WRING), ("p_brake", K.O_PBRK)):
            cols[key] = col(O, at) if heptu else np.zeros(n)
        cols["m_h"] = blk(O, K.O_MH1, 2)
        cols["omega0_cmd"], cols["steer"], cols["p_shafts"] = w0cmd, col(b, K.R_STEER), col(O, K.O_PSHAFT)
        diag = [None] * n
        marks = self._row_diag if marks is None else marks
        if self._kP[K.P_KCTRL] == K.KCTRL_ADAPTIVE and self.kernel_drives:
            # the kernel's adaptive controller: its estimates and choice as each row copied them
            # (AdaptiveHEPTU.diagnostics of the instant before the row)
            # and the true μ_px and k under the wheels, as row_of adds them (dicts when read)
            th = S[:, K.S_THETA:K.S_THETA + 8]
            diag = DiagBlock(th[:, 0::2].copy(), th[:, 1::2].copy(), col(S, K.S_ULAST), cols["w_mu_px"],
                             cols["w_k"])
        elif marks:
            # each row carries the controller's diagnostics of the instant before it, and the
            # true μ_px and k under the wheels, as row_of adds them
            mu, k = cols["w_mu_px"].tolist(), cols["w_k"].tolist()
            bounds = [a for a, _ in marks[1:]] + [n]
            for (a, dg), b_ in zip(marks, bounds):
                for j in range(a, min(b_, n)):
                    diag[j] = dg | {"mu_true": mu[j], "k_true": k[j]}
        cols["diag"] = diag
        p = self.protocol
        cols["driving"] = (w0cmd > DRIVE_OMEGA0) | (p.kind == "power" and p.power > 0)
        return cols

    def _sync_from_kernel(self):
        """The kernel's outputs as the reference path keeps them (out, slip, indices, energies)."""
        self._dirty = False
        K, S = self._K, self._kS
        u = self.unpack(self._kO, S)
        self.out = u["out"]
        self.slip, self.tan_a, self._ind = u["slip"], u["tan_a"], u["ind"]
        self.energy_in, self.energy_wheels = float(S[K.S_EIN]), float(S[K.S_EWHL])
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
            ("omega", K.O_OMEGA), ("mu", K.O_MU), ("k", K.O_K), ("f_r", K.O_FR), ("torque", K.O_TORQUE))}
        o["wheel_pos"] = O[K.O_WPOS:K.O_WPOS + 12].reshape(4, 3).copy()
        o["t_in"], o["omega0"], o["p_in"] = float(O[K.O_TIN]), float(O[K.O_W0]), float(O[K.O_PIN])
        o["p_shafts"] = float(O[K.O_PSHAFT])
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

    def shaft_kinetic_energy(self) -> float:
        """J, Σ ½·J·ω² of the driveline shafts (input, props or ring and carrier)."""
        w = self.data.qvel[self.shaft_dofs]
        return float(0.5 * np.sum(self.shaft_inertia * w * w))

    # ------------------------------------------------------------------ indices and rows
    def indices(self) -> dict:
        """Mobility indices (physics.md §6) of the step just taken, from simulator state."""
        return self._ind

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

    def snapshot(self) -> dict:
        """Everything a log row and the Foxglove transforms read, copied, so that a writer
        thread can build them while the simulation steps on (runner, compiled path)."""
        d = self.data
        b = self._tf_bodies
        snap = {"t": d.time - self.dt, "sd": d.sensordata.copy(), "xpos": d.xpos[b], "xquat": d.xquat[b],
                "xmat": d.xmat[b], "u_cmd": self.u_cmd, "omega0_cmd": self.omega0_cmd,
                "steer": self.steer_cmd,
                "diag": self.controller.diagnostics() if hasattr(self.controller, "diagnostics") else None}
        if self.compiled and self.__dict__.get("_dirty"):
            snap["kO"], snap["kS"] = self._kO.copy(), self._kS.copy()
        else:
            snap.update(out=dict(self.out), slip=self.slip.copy(), ind=self._ind, u=self._u_meas)
        return snap

    def snapshot_checks(self, snap) -> tuple[float, float, bool]:
        """(t, x, finite) of a snapshot: its time, the chassis x, and whether the chassis
        position and velocity, η_vmp and VMI are finite."""
        sd = snap["sd"]
        if "kO" in snap:
            K, O = self._K, snap["kO"]
            eta, vmi = O[K.O_ETA], O[K.O_VMI]
        else:
            eta, vmi = snap["ind"]["eta_vmp"], snap["ind"]["vmi"]
        vals = (*sd[self.s_cpos], *sd[self.s_cvel], eta, vmi)
        return snap["t"], float(sd[self.s_cpos[0]]), all(math.isfinite(v) for v in vals)

    def driving(self, omega0_cmd: float | None = None) -> bool:
        """Whether the power unit is commanded to drive (the immobility rule's condition)."""
        w = self.omega0_cmd if omega0_cmd is None else omega0_cmd
        return w > DRIVE_OMEGA0 or (self.protocol.kind == "power" and self.protocol.power > 0)

    def row(self) -> dict:
        """The log row of the step just taken (state at its start time)."""
        return self.row_of(self.snapshot())

    def row_of(self, snap: dict) -> dict:
        """The log row of a :meth:`snapshot` (reads no mutable state of the Simulation)."""
        if "kO" in snap:
            u_ = self.unpack(snap["kO"], snap["kS"])
            o, slip, ind, u = u_["out"], u_["slip"], u_["ind"], u_["u_meas"]
        else:
            o, slip, ind, u = snap["out"], snap["slip"], snap["ind"], snap["u"]
        t = snap["t"]
        sd = snap["sd"]
        pos = sd[self.s_cpos]
        roll, pitch, yaw = quat_to_euler(sd[self.s_cquat])
        vel = sd[self.s_cvel]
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
            "u_hept": u, "u_hept_cmd": snap["u_cmd"], "t_brake": o["t_brake"],
            "omega_ring": o["omega_ring"], "p_brake": o["p_brake"], "m_h": ind["m_h"].tolist(),
            "omega0_cmd": snap["omega0_cmd"], "steer": snap["steer"], "p_shafts": o["p_shafts"],
            "diag": (diag | {"mu_true": o["mu"].tolist(), "k_true": o["k"].tolist()})
            if diag is not None else None,
            "driving": self.driving(snap["omega0_cmd"]),
        }
