"""``hemob/HEPTU-v0`` on the engine plugin's own world: an episode that ``mj_step`` alone steps.

A world's physics is the plugin scene of its terrain realization
(:func:`hemob_mj.plugin.scene.compile_plugin_scene`, ``drive="speed"`` or ``"power"``,
``steer="wheels"``): ``mj_step`` runs the tires, soil, driveline, power unit, the driver's
governor and its omega_0* at the control instants, the ring servo and brake; the agent's
action is the scene's ``u_hept`` actuator. At each control instant Python does what
:class:`~hemob_mj.engine.sim.Simulation` does for a Python controller (the agent): it measures
the state (:class:`~hemob_mj.controllers.base.Measurement`, from the plugin's outputs and
MuJoCo's sensors), runs the driver's laws for the force demand (Eq. 1,
``physics.driver.force_demand`` with ``driver_command``) and the immobility rule's "driving",
and lane keeping (``controllers.lane_keeping``) for the period's steer, set on both front
wheels alike as the Simulation sets it (no Ackermann correction). The reward's eta_vmp is the
plugin's ``eta_vmp`` output of each step; the wheel positions are the ``<corner>_pos`` sensors.

``HeptuEnv(engine="plugin")`` steps one world with an ``MjData`` loop,
:class:`hemob_mj.apps.vec_env.HeptuVectorEnv` many on ``mujoco.batch.Batch``; both take their
observations, rewards and infos from :class:`PluginWorld`, so that they agree bit for bit. A
built-in ``driveline=`` is the plugin scene of that driveline (its differentials, vectoring law
and optimized or adaptive controller run in the plugin; the non-optimized HE-PTU's u is its
fixed ratio), and the action is ignored.
"""
from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from hemob_mj.controllers.base import Measurement
from hemob_mj.engine.binding import chassis_state
from hemob_mj.engine.errors import SimulationDiverged
from hemob_mj.engine.task import DRIVE_OMEGA0, STOP_END, STOP_IMMOBILE, Stops, end_x
from hemob_mj.physics.driver import driver_command, force_demand, target_speed
from hemob_mj.physics.route import planned_speed

INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION
CORNERS = ("FL", "FR", "RL", "RR")


def refuse_drivelines(driveline, what: str, rear_axle=None) -> None:
    """Refuse what the plugin's own world does not run yet: the agent over a torque-vectoring
    rear axle (the plugin has the axle's law, but the Python instants do not run it beside the
    agent: untested). A built-in ``driveline=``, vectoring included, runs."""
    if rear_axle == "vectoring" and driveline is None:
        raise ValueError(f"rear_axle: {what} does not run a torque-vectoring rear axle beside the agent on the "
                         "engine plugin's own world yet: use engine='auto' (gymnasium.make)")


class SceneLayout:
    """Where a plugin scene keeps what the environment reads and writes: sensor indices, the
    plugin's outputs and state fields, the actuators (the same for every terrain realization
    of one environment)."""

    def __init__(self, m: mujoco.MjModel):
        from hemob_mj.plugin import layout

        def sens(n):
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, n)
            return np.arange(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i])
        self.s_cpos, self.s_cquat = sens("chassis_pos"), sens("chassis_quat")
        self.s_cvel, self.s_cang = sens("chassis_linvel"), sens("chassis_angvel")
        self.s_pos = np.stack([sens(f"{c}_pos") for c in CORNERS])
        hem = int(m.sensor("hemob").adr[0])
        self.out = {k: (hem + o, n) for k, (o, n) in layout("outputs").items()}
        self.eta = self.out["eta_vmp"][0]
        self.st = layout("state")
        # the state fields finite in a sound state: all but the running minima (inf before MEAN_FROM)
        self.finite = np.ones(sum(n for _, n in self.st.values()), bool)
        for k in ("min_wmi", "min_vmi"):
            self.finite[self.st[k][0]:self.st[k][0] + self.st[k][1]] = False
        act = {m.actuator(i).name: i for i in range(m.nu)}
        self.a_drive = act["speed"] if "speed" in act else act["power"]
        # the HE-PTU's u command (None without an HE-PTU; ignored under the plugin's own controllers)
        self.a_u, self.a_steer = act.get("u_hept"), (act["FL_steer"], act["FR_steer"])
        self.nu = m.nu
        self.nstate = mujoco.mj_stateSize(m, INTEGRATION)

    def o(self, sd, name):
        a, n = self.out[name]
        return float(sd[a]) if n == 1 else sd[a:a + n].copy()

    def s(self, ps, name):
        a, n = self.st[name]
        return float(ps[a]) if n == 1 else ps[a:a + n].copy()


class PluginScene:
    """One terrain realization's plugin scene and start state (``mjSTATE_INTEGRATION``: the
    Simulation's reset state, the plugin's state fresh but for the ratio ``u_ref``), and the
    first control instant as the Simulation takes it (its Measurement, indices, and the driver's
    and lane keeping's state after it). The Simulation that builds it is not kept (its scene
    and maps would double a world's memory)."""

    def __init__(self, env, terrain_seed: int):
        from hemob_mj.plugin.scene import compile_plugin_scene
        sim = env._new_sim(terrain_seed)
        self.terrain_seed = terrain_seed
        m = compile_plugin_scene(sim, steer="wheels", drive=env.protocol_args[0])
        if sim.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ISLAND):
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self.model = m
        self.layout = lay = SceneLayout(m)
        d, sd = mujoco.MjData(m), sim.data
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.time = sd.qpos, sd.qvel, sd.qacc_warmstart, sd.time
        if lay.a_u is not None:          # the HE-PTU's ratio, as the Simulation starts it
            d.plugin_state[lay.st["u_ref"][0]] = sim.u_ref
        self.heptu = sim.topology == "heptu"
        # a built-in driveline's u where Python gives it: non-optimized's FixedRatio (None where the
        # plugin's controller gives it)
        from hemob_mj.plugin.scene import plugin_controller
        self.fixed_u = None
        if env.driveline is not None and lay.a_u is not None and not plugin_controller(sim):
            from hemob_mj.controllers.fixed import FixedRatio
            if not isinstance(sim.controller, FixedRatio):
                raise ValueError(f"driveline: {env.driveline!r} on the engine plugin needs its controller in the "
                                 "plugin (the vehicle's controller does not fit it): use engine='auto'")
            self.fixed_u = float(sim.controller.u)
        self.x0 = np.empty(lay.nstate)
        mujoco.mj_getState(m, d, self.x0, INTEGRATION)
        # the first instant, as HeptuEnv(engine="auto").reset observes it
        self.meas0 = sim.begin_control()
        self.ind0 = {k: float(v) if np.ndim(v) == 0 else np.array(v) for k, v in sim.indices().items()}
        self.energy0 = float(sim.energy_in)
        self.driver0 = (sim.omega0_cmd, sim.steer_cmd, sim._vx_prev, sim._vstar_prev)
        self.steering = copy.deepcopy(sim.steering)          # its state after the first instant
        self.route = sim.route
        self.end = end_x(sim.terrain.length, env.vehicle.geometry.wheelbase)
        self.launch = sim.launch
        self.start_speed = sim.start_speed


class PluginWorld:
    """One world's episode on a :class:`PluginScene`: ``reset`` (the first observation and
    info), ``controls`` (the period's MuJoCo controls for an action), ``finish`` (the period's
    step results from the state its steps left)."""

    def __init__(self, env):
        self.env = env
        self.scene = None

    # ------------------------------------------------------------------ episode
    def reset(self, scene: PluginScene):
        self.scene = scene
        self.lay = scene.layout
        self.steering = copy.deepcopy(scene.steering)
        self.omega0_cmd, self.steer_cmd, self.vx_prev, self.vstar_prev = scene.driver0
        self.stops = Stops(None, scene.end, immobile=True, launch=scene.launch)
        self.diverged = None
        self.eta_sum = 0.0
        self.energy_in = scene.energy0
        self.u = 1.0
        m = scene.meas0
        self.x_last = m.x
        self.stops.check(m.t, m.x, self.driving())
        ind = scene.ind0
        return env_observation(m), self._info(m, ind["eta_vmp"], ind["vmi"], float(np.min(ind["wmi"])))

    def driving(self) -> bool:
        """Whether the power unit is commanded to drive (Simulation.driving's rule)."""
        kind, _, power = self.env.protocol_args
        return self.omega0_cmd > DRIVE_OMEGA0 or (kind == "power" and power > 0)

    def controls(self, action, ctrl: np.ndarray) -> None:
        """The period's controls into ``ctrl`` (the model's nu): the protocol's drive command,
        the agent's ratio (clipped to [u_lock, u_max]; 1 where not finite, as HeptuEnv.step)
        and lane keeping's steer on both front wheels."""
        env = self.env
        kind, speed, power = env.protocol_args
        lay = self.lay
        ctrl[lay.a_drive] = speed if kind == "speed" else power
        if env.driveline is None:          # the agent's ratio
            a = float(np.asarray(action, dtype=float).reshape(-1)[0])
            d = env.vehicle.driveline
            self.u = min(max(a, d.u_lock), d.u_max) if math.isfinite(a) else 1.0
            ctrl[lay.a_u] = self.u
        elif self.scene.fixed_u is not None:   # a built-in driveline's (the action ignored)
            ctrl[lay.a_u] = self.scene.fixed_u
        ctrl[lay.a_steer[0]] = ctrl[lay.a_steer[1]] = self.steer_cmd

    def finish(self, t: float, sd: np.ndarray, ps: np.ndarray, etas: np.ndarray, diverged: str | None):
        """(observation, reward, terminated, truncated, info) of the period just stepped: ``t``,
        ``sd``, ``ps`` the time, sensordata and plugin_state its steps left, ``etas`` the
        eta_vmp output of each step, ``diverged`` the divergence's message or None."""
        env, lay = self.env, self.lay
        x0, e0, eta0 = self.x_last, self.energy_in, self.eta_sum
        for e in np.asarray(etas, float).tolist():    # as the plugin sums them: the finite values, in order
            if math.isfinite(e):
                self.eta_sum += e
        self.energy_in = lay.s(ps, "e_in")
        if diverged is None and not (np.all(np.isfinite(sd)) and np.all(np.isfinite(ps[lay.finite]))):
            diverged = str(SimulationDiverged(t, "non-finite MuJoCo or plugin state"))
        if diverged is not None:
            self.diverged = diverged
            m = self._measurement(t, sd, ps, None)
            obs = np.nan_to_num(env_observation(m), nan=0.0, posinf=0.0, neginf=0.0)
            return obs, 0.0, True, False, self._info_of(m, sd)
        m = self._instant(t, sd, ps)
        self.x_last = m.x
        dx = m.x - x0
        if env.reward_kind == "eta_vmp":
            reward = (self.eta_sum - eta0) / env.steps_per_action
        elif env.reward_kind == "progress":
            reward = dx
        else:
            reward = dx / max((self.energy_in - e0) / 1e3, 1e-3)
        why = self.stops.check(m.t, m.x, self.driving())
        immobile, at_end = why == STOP_IMMOBILE, why == STOP_END
        terminated = bool(immobile or at_end)
        truncated = bool(not terminated and m.t >= env.duration - 1e-9)
        return env_observation(m), float(reward), terminated, truncated, self._info_of(m, sd, immobile, at_end)

    # ------------------------------------------------------------------ the control instant
    def _instant(self, t, sd, ps) -> Measurement:
        """Python's side of the coming control instant, as the Simulation takes it: the
        driver's omega_0* (the stops' "driving") and acceleration (the force demand), the
        Measurement, lane keeping's steer."""
        env, lay, scene = self.env, self.lay, self.scene
        kind, speed, _ = env.protocol_args
        a_des = None
        if kind in ("speed", "power"):
            ramp = env.vehicle.power_unit.ramp_time
            v_star = target_speed(t, speed, ramp, scene.start_speed)
            if not scene.route.default:
                v_star = min(v_star, planned_speed(scene.route.table, int(lay.s(ps, "route_idx")),
                                                   lay.s(ps, "s_route") + self.steering.a))
            self.omega0_cmd, a = driver_command(v_star, math.nan if self.vstar_prev is None else self.vstar_prev,
                                                kind == "speed" or t < ramp, lay.o(sd, "r_a_star0"),
                                                env.vehicle.sim.control_period)
            a_des = None if math.isnan(a) else a
            self.vstar_prev = v_star
        m = self._measurement(t, sd, ps, a_des)
        cmd = self.steering.update(m, None)
        if cmd.steer is not None:
            self.steer_cmd = cmd.steer
        return m

    def _measurement(self, t, sd, ps, a_des) -> Measurement:
        """Simulation.measurement of the plugin's state: what the agent is handed."""
        env, lay = self.env, self.lay
        pos, (_roll, _pitch, yaw), v_x, v_y, r = chassis_state(sd, lay.s_cpos, lay.s_cquat, lay.s_cvel, lay.s_cang)
        f_x = lay.o(sd, "f_x")
        nan = math.nan
        f_demand = force_demand(f_x, env.vehicle.total_mass, nan if a_des is None else a_des, v_x,
                                nan if self.vx_prev is None else self.vx_prev, env.vehicle.sim.control_period)
        self.vx_prev = v_x
        wp = sd[lay.s_pos]
        return Measurement(
            t=float(t), x=float(pos[0]), y=float(pos[1]), yaw=yaw, v_x=v_x, v_y=v_y, yaw_rate=r,
            omega0=lay.o(sd, "omega0"), t_in=lay.o(sd, "t_in"), omega=lay.o(sd, "omega"), slip=lay.s(ps, "slip"),
            f_x=f_x, r_z=lay.o(sd, "r_z"), wheel_x=wp[:, 0].copy(), wheel_y=wp[:, 1].copy(),
            u_hept=lay.o(sd, "u_meas") if self.scene.heptu else None, omega_ring=lay.o(sd, "omega_ring"), t_brake=lay.o(sd, "t_brake"),
            f_demand=f_demand)

    # ------------------------------------------------------------------ info
    def _info_of(self, m, sd, immobilized=False, course_end=False):
        lay = self.lay
        return self._info(m, lay.o(sd, "eta_vmp"), lay.o(sd, "vmi"), float(np.min(lay.o(sd, "wmi"))),
                          immobilized, course_end)

    def _info(self, m, eta, vmi, min_wmi, immobilized=False, course_end=False) -> dict:
        """HeptuEnv's info dict (INFO_KEYS), of the plugin's state."""
        return {"t": float(m.t), "x": float(m.x), "v_x": float(m.v_x),
                "u_hept": None if m.u_hept is None else float(m.u_hept),
                "eta_vmp": float(eta), "vmi": float(vmi), "min_wmi": float(min_wmi),
                "energy_in": float(self.energy_in), "terrain_seed": self.scene.terrain_seed,
                "driveline": self.env.label, "immobilized": bool(immobilized), "course_end": bool(course_end),
                "diverged": self.diverged}


def env_observation(m: Measurement) -> np.ndarray:
    from hemob_mj.apps.env_obs import observation
    return observation(m)


def warning_count(warning) -> int:
    """The sum of MuJoCo's warning counters (an MjData's ``warning``, or a batch's rows)."""
    if isinstance(warning, np.ndarray):          # a batch's rows: (lastinfo, number) of each warning
        return int(warning[..., 1].sum())
    return int(warning.number.sum())


def diverged_message(t: float, warning) -> str:
    return str(SimulationDiverged(t, "MuJoCo warning"))
