"""The full-body simulation: MuJoCo model + tire forces + driveline control + indices.

One physics step, in the engine plugin's order (hemob_mj/plugin/src, run by mj_step; Chrono's
synchronize-then-advance):
  1. driver and controllers (every control period): ω_0* or P*, steering, u_HE-PTU cmd
  2. power unit (governor) and ring-brake servo, from the step's shaft speeds
  3. mj_step1 (kinematics, velocities, sensors of this state)
  4. terrain queries under the wheels, tire forces (hemob_mj.physics.tire), applied as xfrc
  5. mj_step2 (actuation, constraint solve incl. gear constraints, integration)
  6. read back the driveline torques of this state; mobility indices; log row

:class:`SimulationBase` is what the public Simulation (hemob_mj.plugin.runs.PluginSimulation)
shares with the tests' numpy reference (tests/reference_stepper.py): the vehicle, its scene,
start, controllers and measurement, with the model binding (engine.binding), the run's
named arrays (engine.arrays) and the log rows (engine.rows) as mixins.
"""
from __future__ import annotations

import math
import os
import sys

import mujoco
import numpy as np

from hemob_mj.controllers.base import Command, Measurement
from hemob_mj.controllers.fixed import FixedRatio
from hemob_mj.controllers.lane_keeping import LaneKeeping

from hemob_mj.physics import indices as ix
from hemob_mj.physics.driver import driver_command, force_demand, target_speed
from hemob_mj.physics.route import OFF_ROUTE, Route, planned_speed  # noqa: F401 — OFF_ROUTE a module setting
from hemob_mj.physics.driveline import DRIVELINES, PowerUnit, RingBrake, resolve_layout, topology_of, u_hept_from_speeds  # noqa: F401
from hemob_mj.engine.binding import TEX_RESOLUTION, VIS_RESOLUTION, BindingMixin, scene_model  # noqa: F401 — re-exported
from hemob_mj.engine.arrays import RunArrays, _runs_in_c, _Synced  # noqa: F401 — re-exported
from hemob_mj.engine.errors import ControllerFailed, SimulationDiverged  # noqa: F401 — re-exported
from hemob_mj.engine.rows import DiagBlock, History, RowsMixin, has_diag, quat_to_euler  # noqa: F401 — re-exported
from hemob_mj.engine.task import DRIVE_OMEGA0, IMMOBILE_DISTANCE, IMMOBILE_WINDOW, MEAN_FROM, Protocol  # noqa: F401 — Protocol re-exported
from hemob_mj.engine.task import launch_end
from hemob_mj.physics.terrain import Terrain
from hemob_mj.physics.tire import TireParams
from hemob_mj.inputs.vehicle import G, Vehicle


def default_controller(driveline: str, vehicle: Vehicle, protocol: str = "speed"):
    """The HE-PTU controller that defines each driveline of the study (docs/reference/model.md)."""
    if driveline == "non-optimized":
        return FixedRatio(1.0)
    if driveline == "optimized":
        from hemob_mj.controllers.optimizing import OptimizingHEPTU
        return OptimizingHEPTU(vehicle, protocol="power" if protocol == "power" else "speed")
    if driveline == "adaptive":
        from hemob_mj.controllers.adaptive import AdaptiveHEPTU
        return AdaptiveHEPTU(vehicle, protocol="power" if protocol == "power" else "speed")
    raise ValueError(f"driveline: no HE-PTU controller for {driveline!r}")


# MuJoCo's constraint islands off (mjDSBL_ISLAND): the gear equalities tie every shaft to its
# wheels, so the vehicle is always one island and the solve is the same bit for bit, while
# finding the islands cost 0.6-0.8 µs of an 8.7 µs step.
ISLANDS = False


def _warn_to_python(msg: str) -> None:
    import warnings
    warnings.warn(f"MuJoCo: {msg}", RuntimeWarning, stacklevel=2)


# MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the working directory.
# hemob writes nothing there: outside a run (which logs into its own folder), MuJoCo's
# warnings become Python warnings, unless the user installed a handler of their own.
if mujoco.get_mju_user_warning() is None:
    mujoco.set_mju_user_warning(_warn_to_python)


class SimulationBase(BindingMixin, RunArrays, RowsMixin):
    """A vehicle on a terrain with its driveline, protocol, controllers and steering: its scene,
    start, measurement and control instants; a subclass steps it (:meth:`_advance`)."""

    builds_arrays = True     # the run's named arrays are built (the tests' numpy reference: False)
    run_loop = None          # runner.run's loop for it; None: runner._rows_loop
    engine = "plugin"        # what steps it (the summary's ``engine``)
    out = _Synced()
    slip = _Synced()
    tan_a = _Synced()
    _ind = _Synced()
    _u_meas = _Synced()
    u_ref = _Synced()
    energy_in = _Synced()
    energy_brake = _Synced()
    energy_wheels = _Synced()
    energy_diff = _Synced()
    min_wmi = _Synced()
    min_vmi = _Synced()
    eta_sum = _Synced()
    power_unit = _Synced()
    brake = _Synced()

    def __init__(self, vehicle: Vehicle, terrain: Terrain, driveline: str | None = None,
                 protocol: Protocol | None = None, controller=None, steering=None,
                 compiled: bool | None = None, vectoring=None, models=None):
        """``compiled`` (default True, unless HEMOB_REFERENCE=1 in the environment): the
        plugin runs the driver, lane keeping and u controller where they declare it; False
        runs them in Python at the control instants, the optimized and adaptive controllers
        on their numpy model (``controller.compiled = False``): the tests' numpy reference,
        which the plugin's run refuses. The ``torque`` protocol's T_in(t), a Python callable,
        is evaluated at each step's time. ``vectoring``: the vectoring rear axle's controller
        (default SlipYawVectoring), where the driveline has one.
        ``models``: an engine.models.ModelCache whose scenes it shares (same result bit for bit)."""
        if driveline is not None and driveline not in DRIVELINES and controller is None:
            raise ValueError(f"driveline: unknown {driveline!r}")
        self.v = vehicle
        self._models = models
        # a terrain held as a moving window: this simulation's own window
        self.terrain = terrain.own_window() if getattr(terrain, "window", None) is not None else terrain
        # the differentials (docs/drivelines.md): --driveline's or the vehicle file's; the
        # label names the combination (DrivelineConflict where the two disagree)
        self.layout, self.driveline = resolve_layout(driveline, vehicle.driveline, controller is not None)
        self.topology = self.layout.topology
        self.vectoring = None
        if self.layout.rear_axle == "vectoring":
            from hemob_mj.controllers.vectoring import SlipYawVectoring
            self.vectoring = vectoring if vectoring is not None else SlipYawVectoring(vehicle)
        self.protocol = protocol or Protocol()
        self.dt = vehicle.sim.timestep
        self.control_steps = vehicle.sim.steps(vehicle.sim.control_period, "control_period")
        self.log_steps = vehicle.sim.steps(vehicle.sim.log_period, "log_period")
        if self.topology == "heptu":
            self.controller = controller or default_controller(driveline or "non-optimized", vehicle,
                                                               self.protocol.kind)
        else:
            self.controller = None
        # the path the vehicle follows: the scenario's [route], or the line y = 0
        self.route = Route.of(getattr(terrain.scenario, "route", None), vehicle.geometry.wheelbase,
                              vehicle.steering.max_angle)
        self.steering = steering or LaneKeeping(vehicle.geometry.wheelbase,
                                                vehicle.steering.max_angle, route=self.route)
        self.tire_params = TireParams.from_vehicle(vehicle)
        if compiled is None:
            compiled = os.environ.get("HEMOB_REFERENCE", "") in ("", "0")
        self.python_control = not compiled
        self.compiled = self.builds_arrays
        if self.python_control and controller is None and hasattr(self.controller, "compiled"):
            self.controller.compiled = False      # the numpy model
        self._build()
        self.reset()

    @property
    def start_speed(self) -> float:
        """m/s, the speed the vehicle starts rolling at (the scenario's ``start_speed``)."""
        return float(getattr(self.terrain.scenario, "start_speed", 0.0))

    @property
    def launch(self) -> float:
        """s, when the launch ends (task.launch_end): immobility is judged on the rows after it."""
        return launch_end(self.v.power_unit.ramp_time, self.start_speed, self.protocol.speed)

    def _holding_torque(self, grade: float) -> float:
        """N·m, the input torque that holds the start speed on the start grade (T_in·ω_0 = F·V,
        F from grade, rolling resistance and drag): a rolling start's governor integral, so
        the vehicle is driven from the first step rather than coasting while it winds up."""
        v, d, V = self.v, self.data, self.start_speed
        wxy = v.wheel_xy
        f_r = float(np.mean(self.terrain.sample(self.terrain.scenario.start_x + wxy[:, 0], wxy[:, 1])[5]))
        th = math.atan(grade)
        force = v.total_mass * G * (math.sin(th) + f_r * math.cos(th)) + self._drag * V * V
        w0 = float(d.qvel[self.dof_in])
        return force * V / w0 if w0 > 0.0 else 0.0

    def _setting(self, name: str):
        """A module setting (ISLANDS, OFF_ROUTE) as set in hemob_mj.engine.sim (this module's
        default before that one is loaded)."""
        public = sys.modules.get("hemob_mj.engine.sim")
        return getattr(public, name) if public is not None and hasattr(public, name) else globals()[name]

    def reset(self):
        m, d, v = self.model, self.data, self.v
        mujoco.mj_resetDataKeyframe(m, d, 0)
        if getattr(self.terrain, "window", None) is not None:
            self._window_home()
        if self.route.default:
            x0 = self.terrain.scenario.start_x
            wxy = v.wheel_xy
            hw = self.terrain.height_at(x0 + wxy[:, 0], wxy[:, 1])
            d.qpos[0] = x0
            yaw = 0.0
        else:
            # on the route's first waypoint, facing the second
            x0, y0, yaw = self.route.start
            c, sn = math.cos(yaw), math.sin(yaw)
            wxy = v.wheel_xy
            hw = self.terrain.height_at(x0 + c * wxy[:, 0] - sn * wxy[:, 1], y0 + sn * wxy[:, 0] + c * wxy[:, 1])
            d.qpos[0], d.qpos[1] = x0, y0
        # Sit the chassis so each tire carries about its static load on the local ground.
        d.qpos[2] = float(np.mean(hw)) + v.chassis.cg_height
        grade = (np.mean(hw[:2]) - np.mean(hw[2:])) / v.geometry.wheelbase
        pitch = -math.atan(grade)
        sc = self.terrain.scenario
        roll = 0.0
        if sc.side_slope != 0.0 or sc.field == "2d" or sc.terrain is not None:
            # rolled with the ground across the track too (left wheels FL, RL at +y)
            side = (np.mean(hw[[0, 2]]) - np.mean(hw[[1, 3]])) / v.geometry.track
            roll = math.atan(side)
            # the CG at cg_height along the ground's normal: higher than that along z
            d.qpos[2] = float(np.mean(hw)) + v.chassis.cg_height * math.sqrt(1.0 + grade * grade + side * side)
            # the ground's twist, ±(FL − FR − RL + RR)/4 off the plane through the contacts, is
            # split between each corner's suspension and tire by their stiffnesses (static
            # loads ±k_eff·twist, k_eff in series), so no wheel starts light; a plane's heights
            # carry only rounding (< 1 nm) and its start is left as placed.
            twist = float(hw[0] - hw[1] - hw[2] + hw[3]) / 4.0
            if abs(twist) > 1e-9:
                k_t, k_s = v.wheel.tire_stiffness, v.suspension.stiffness
                d.qpos[self.susp_qpos] = k_t / (k_t + k_s) * twist * np.array([1.0, -1.0, -1.0, 1.0])
        if yaw == 0.0 and roll == 0.0:
            d.qpos[3:7] = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
        else:      # yaw about z, then pitch about the chassis' y, then roll about its x
            q, qyx = np.zeros(4), np.zeros(4)
            mujoco.mju_mulQuat(qyx, np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]),
                               np.array([math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]))
            mujoco.mju_mulQuat(q, np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]), qyx)
            d.qpos[3:7] = q
        mujoco.mj_forward(m, d)
        rolling = self.start_speed > 0.0
        if rolling:
            self._rolling_start(self.start_speed)      # the scenario's start_speed (docs/terrain.md)
        self.slip = np.zeros(4)
        self.tan_a = np.zeros(4)
        self.power_unit = PowerUnit(v)
        if rolling:
            self.power_unit.integral = self._holding_torque(grade) / v.power_unit.governor_ki
        self.brake = RingBrake(v) if self.topology == "heptu" else None
        if self.brake is not None:
            m.dof_frictionloss[self.dof_ring] = 0.0
        for t, fl in self.diff_friction0:       # the torsen and clutch differentials at rest
            m.tendon_frictionloss[t] = fl
        if callable(getattr(self.controller, "reset", None)):      # reset() is optional
            self.controller.reset()
        if callable(getattr(self.vectoring, "reset", None)):
            self.vectoring.reset()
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
        self.energy_diff = 0.0      # J, the differentials' friction work (clutch, Torsen)
        self.min_wmi = math.inf     # over every physics step after MEAN_FROM
        self.min_vmi = math.inf
        # the step just taken, arrays of 4 in wheel order
        z4 = np.zeros(4)
        self.out = {"f_x": z4.copy(), "f_y": z4.copy(), "r_x": z4.copy(), "r_z": z4.copy(),
                        "v_x": z4.copy(), "omega": z4.copy(), "mu": z4.copy(), "k": z4.copy(), "f_r": z4.copy(),
                        "torque": z4.copy(), "wheel_pos": np.zeros((4, 3)), "t_brake": 0.0, "t_in": 0.0,
                        "omega0": 0.0, "omega_ring": 0.0, "p_in": 0.0, "p_brake": 0.0, "p_shafts": 0.0,
                        "diff_torque_delta": np.zeros(3), "diff_speed_delta": np.zeros(3),
                        "diff_power_loss": np.zeros(3)}
        self._vx_prev = None
        self._vstar_prev = None
        self._u_meas = self.u_hept()
        self._ind = ix.indices_now(z4, np.ones(4), z4, np.ones(4), self.r_w, self.r_z_static,
                                   0.0, 0.0, 1.0, v.driveline.u_fd)
        self.eta_sum = 0.0          # Σ η_vmp over physics steps (finite values), e.g. for rewards
        if self.compiled:
            self._arrays_init()

    # ------------------------------------------------------------------ measurement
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
        """What the controllers see. The force demand is Eq. 1's right side: the measured Σ F_x
        less the inertial force spent, m·a (chassis speed over the last control period), plus
        the driver's m·a_desired (none: the acceleration that happened), so a wheel spinning
        on a low-μ patch does not lower the demand."""
        pos, (_roll, _pitch, yaw), v_x, v_y, r = self.chassis_state()
        o = self.out
        nan = math.nan
        f_demand = force_demand(o["f_x"], self.v.total_mass, nan if a_desired is None else a_desired, v_x,
                                nan if self._vx_prev is None else self._vx_prev, self.v.sim.control_period)
        self._vx_prev = v_x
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
        if getattr(self, "_kP", None) is not None and self._kP[self._K.P_SOIL] != 0.0:
            # on Bekker–Wong soil the oracle is the law at the wheels (docs/soils.md): the
            # nearest wheel's peak thrust over R_z, its slope's k and f_rc/R_z
            o = self.out
            wp = o["wheel_pos"]
            near = np.argmin((px.ravel()[:, None] - wp[None, :, 0]) ** 2
                             + (py.ravel()[:, None] - wp[None, :, 1]) ** 2, axis=1)
            mu, k, fr = o["mu"][near], o["k"][near], o["f_r"][near]
        else:
            mu, k, fr = self.terrain.sample_properties(px.ravel(), py.ravel())
        return mu.reshape(px.shape), k.reshape(px.shape), fr.reshape(px.shape)

    # ------------------------------------------------------------------ control instants
    def _control(self):
        meas = self._pending if self._pending is not None else self._measure()
        self._pending = None
        self._apply_controller(meas)

    def begin_control(self) -> Measurement:
        """The Measurement the controllers get at the coming control instant (computed once:
        the Gymnasium environment sees exactly what they get, and the run is unchanged bit for
        bit). Only at a control instant."""
        if self.step_count % self.control_steps != 0:
            raise RuntimeError("begin_control: not at a control instant")
        if self._pending is None:
            self._pending = self._measure()
        return self._pending

    def _measure(self) -> Measurement:
        """Driver and steering of this control instant, and the controllers' Measurement."""
        t = self.data.time
        # driver (hemob_mj.physics.driver): the target theoretical speed V*(t), ω_0* = V*/r_a*^0 (Eq. 21)
        p = self.protocol
        a_des = None
        if p.kind in ("speed", "power"):
            ramp = self.v.power_unit.ramp_time
            v_star = float(p.profile(t)) if p.profile is not None else target_speed(t, p.speed, ramp, self.start_speed)
            if not self.route.default and self.compiled:
                # no faster than the route's planned speed at the front axle (as the plugin's driver)
                K, S = self._K, self._kS
                v_star = min(v_star, planned_speed(self.route.table, int(S[K.S_RIDX]),
                                                   S[K.S_SROUTE] + getattr(self.steering, "a", self.v.geometry.wheelbase / 2)))
            self.omega0_cmd, a = driver_command(v_star, math.nan if self._vstar_prev is None else self._vstar_prev,
                                                p.kind == "speed" or t < ramp, self._ind["r_a_star0"],
                                                self.v.sim.control_period)
            a_des = None if math.isnan(a) else a
            self._vstar_prev = v_star
        meas = self.measurement(a_des)
        self._apply_steering(meas)
        return meas

    def _apply_steering(self, meas: Measurement):
        """The steering's angle of this instant into steer_cmd (held where it gives none)."""
        cmd = self.steering.update(meas, None)
        if cmd.steer is not None:
            self.steer_cmd = cmd.steer

    def _apply_vectoring(self, meas: Measurement):
        """The vectoring clutches' torques of this instant into tv_cmd and S."""
        try:
            t_l, t_r = (float(x) for x in self.vectoring.update(meas, self.steer_cmd))
        except Exception as e:
            raise ControllerFailed(self.driveline, meas.t, e) from e
        if not (math.isfinite(t_l) and math.isfinite(t_r)):
            raise ControllerFailed(self.driveline, meas.t, ValueError(f"clutch torques {t_l}, {t_r} are not finite"))
        cap = self.layout.vectoring_capacity
        self.tv_cmd = (min(max(t_l, 0.0), cap), min(max(t_r, 0.0), cap))
        K = self._K
        self._kS[K.S_TV_CMD], self._kS[K.S_TV_CMD + 1] = self.tv_cmd

    def _apply_controller(self, meas: Measurement):
        if self.vectoring is not None:
            self._apply_vectoring(meas)
        self._apply_u_controller(meas)

    def _apply_u_controller(self, meas: Measurement):
        """The u controller's command of this instant into u_cmd (clipped to [u_lock, u_max])."""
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

    # ------------------------------------------------------------------ stepping
    def step(self):
        """One physics step (controllers first, at a control instant)."""
        self.run_steps(1)

    def run_steps(self, n: int):
        """``n`` physics steps, the controllers called at their instants (the subclass's
        :meth:`_advance` steps between them)."""
        while n > 0:
            phase = self.step_count % self.control_steps
            if phase == 0:
                self._control()
            k = min(n, self.control_steps - phase)
            self._advance(k)
            n -= k

    # ------------------------------------------------------------------ indices
    def indices(self) -> dict:
        """Mobility indices (docs/reference/model.md) of the step just taken."""
        return self._ind

