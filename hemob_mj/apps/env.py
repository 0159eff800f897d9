"""The Gymnasium environment ``hemob/HEPTU-v0``: an agent commands u_HE-PTU.

    import gymnasium, hemob_mj
    env = gymnasium.make("hemob/HEPTU-v0", terrain="soil", duration=30.0, protocol="speed",
                         speed=8.0, reward="eta_vmp", action_period=0.02)

Everything but the HE-PTU ratio is as in ``hemob simulate``: the lane keeping steers, the
driver runs the ``speed`` or ``power`` protocol, the ring-speed servo follows the command
with the rate limit of the vehicle description. The agent is the HE-PTU controller of the
run: what it sees is the :class:`~hemob_mj.controllers.base.Measurement` that a controller
without the terrain oracle is handed, as a float vector (``OBS_FIELDS``).

Observation (``float32``, shape (27,)), in this order:

    v_x, v_y            m/s    chassis speed, body frame (forward, left)
    yaw_rate            rad/s
    y, yaw              m, rad lateral offset from the course line, heading
    omega0              rad/s  transfer-case input shaft
    t_in                N·m    power-unit torque
    u_hept              –      measured u_HE-PTU
    omega_ring          rad/s  HE-PTU ring gear
    t_brake             N·m    ring-brake torque
    f_demand            kN     force demand estimate, Eq. 1
    omega[4]            rad/s  wheel spin, FL FR RL RR
    slip[4]             –      wheel slip s_δ
    f_x[4]              kN     circumferential force (wheel torque balance)
    r_z[4]              kN     normal reaction

Action: ``Box([u_lock], [u_max])`` (0.95, 1.25 for the default vehicle), held for one
``action_period`` (a multiple of the 1 ms physics step; at 0.02 s, one control period).

Reward (``reward=``): ``"eta_vmp"``, the mean η_vmp (Eq. 23) over the period's physics
steps (0 where it is not finite, e.g. at standstill; far from 1 while V_a* is small at the
launch, which the summary's means leave out); ``"progress"``, the metres advanced
along +x in the period; ``"efficiency"``, metres advanced per kJ of input energy.

Episode: ``reset(seed=N)`` builds the terrain realization N (``hemob simulate --seed N``
drives the same course); the same seed and actions give the same episode bit for bit.
``terminated`` when the vehicle is immobilized (advanced < 0.5 m over the last 3 s, all of
them with the power unit commanding drive: the summary's rule, ``hemob_mj.engine.task``),
reaches the course end, or the simulation diverges (``info["diverged"]``); ``truncated`` at
``duration``.

Drivelines (docs/drivelines.md), to set an agent beside the differentials real 4x4s carry:

* ``front_axle=``, ``rear_axle=``: the agent's axle differentials, with the values and meaning
  of the vehicle file's ``[driveline]`` keys (``open``, ``locked``, ``torsen``, ``clutch``; the
  rear also ``vectoring``); ``None`` (default): as the vehicle file says (open where it names
  none). A file that names the part otherwise: ``DrivelineConflict`` (a ValueError) naming
  ``driveline.<part>``.
* ``driveline=`` a built-in ``--driveline`` name (``conventional``, ``part-time``, ``locked``,
  ``torsen``, ``lsd``, ``vectoring``, ``non-optimized``, ``optimized``, ``adaptive``): the
  episode is that driveline's run, as ``hemob simulate --driveline NAME --vehicle FILE`` drives
  it (the same ``driveline.<part>`` error where the file contradicts it), and the action is
  ignored: a baseline scored by the same reward, stops and seeds as the agent (without an
  HE-PTU ``u_hept`` reads 1, ``omega_ring`` and ``t_brake`` 0). ``None`` (default): the agent.
  The axle keywords compose with the agent or an HE-PTU name only.

Physics (``engine=``): ``"auto"`` (default), the environment's Simulation on the MuJoCo engine
plugin (hemob_mj.engine.runner.make_simulation; every keyword, rendering included);
``"plugin"``, the plugin's own world, which ``mj_step`` alone drives (hemob_mj.apps.plugin_env):
the same episode to rounding (rewards and infos within 1e-9 over hundreds of periods, a test),
the agent (not over a torque-vectoring rear axle: ValueError) or a built-in ``driveline=``, no
rendering; ``"kernel"`` is refused (ValueError). Many worlds at once on ``mujoco.Batch``:
``gymnasium.make_vec("hemob/HEPTU-v0", num_envs=N, vectorization_mode="vector_entry_point",
nthread=T)`` (hemob_mj.apps.vec_env), world i bit for bit ``engine="plugin"`` with its seed.

``info`` (reset and every step, the same keys, :data:`INFO_KEYS`): ``t`` (s), ``x`` (m),
``v_x`` (m/s), ``u_hept`` (the measured ratio), ``eta_vmp``, ``vmi``, ``min_wmi`` (the
indices now), ``energy_in`` (J since reset), ``terrain_seed``, ``driveline`` (the run's
label, as in summaries: ``agent``, ``agent+locked-rear``, ``torsen``, ``optimized+clutch-rear``
…), ``immobilized`` and ``course_end`` (which stop ended the episode, both False until one
does) and ``diverged`` (None, or the divergence's message when the simulation diverged: the
step that ends so has reward 0 and the observation's non-finite values as 0).
"""
from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np

from hemob_mj.apps.env_obs import OBS_FIELDS, observation  # noqa: F401 (their home: env_obs)
from hemob_mj.controllers.base import Command, Measurement
from hemob_mj.engine.task import STOP_END, STOP_IMMOBILE, Protocol, Stops, course_length, end_x, speed_estimate
from hemob_mj.physics.driveline import BUILTIN_LAYOUTS, DRIVELINES, DrivelineConflict, resolve_layout

INFO_KEYS = ("t", "x", "v_x", "u_hept", "eta_vmp", "vmi", "min_wmi", "energy_in", "terrain_seed",
             "driveline", "immobilized", "course_end", "diverged")
REWARDS = ("eta_vmp", "progress", "efficiency")
ENGINES = ("auto", "kernel", "plugin")  # auto: a Simulation; plugin: the plugin's own world; kernel: refused
AGENT = "agent"                 # the agent's label, as a --controller's


def with_axles(vehicle, driveline: str | None, **axles):
    """``vehicle`` with the axle differentials given (``front_axle=``, ``rear_axle=``; None:
    not given) in its ``[driveline]`` table, as a vehicle file names them; ValueError naming
    the argument for a bad value or beside a built-in driveline without an HE-PTU, and
    DrivelineConflict naming ``driveline.<part>`` where the vehicle file names it otherwise."""
    from hemob_mj.inputs.vehicle import choices, replace
    given = {p: x for p, x in axles.items() if x is not None}
    for part, x in given.items():
        ok = choices(f"driveline.{part}")
        if not isinstance(x, str) or x not in ok:
            raise ValueError(f"{part}: must be one of {', '.join(map(repr, ok))}, got {x!r}")
        if driveline in BUILTIN_LAYOUTS:
            raise ValueError(f"{part}: composes the HE-PTU (the agent, or driveline= non-optimized, "
                             f"optimized, adaptive) with an axle; driveline={driveline!r} has its own")
        mine = getattr(vehicle.driveline, part)
        if mine is not None and mine != x:
            raise DrivelineConflict(f"driveline.{part}: the vehicle file gives {mine!r}, {part}= has {x!r} "
                                    f"(leave {part} out, or make them agree)")
    return replace(vehicle, driveline=given) if given else vehicle


class _Agent:
    """The run's HE-PTU controller: hands back the agent's held action."""
    uses_terrain = False
    name = AGENT

    def __init__(self):
        self.u = 1.0

    def reset(self):
        pass

    def update(self, m, terrain=None):
        return Command(u_hept=self.u)


class HeptuEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, terrain: str = "soil", duration: float = 30.0, protocol: str = "speed",
                 speed: float = 8.0, power: float = 30e3, reward: str = "eta_vmp",
                 action_period: float = 0.02, vehicle: str | None = None, render_mode: str | None = None,
                 width: int = 640, height: int = 480, driveline: str | None = None,
                 front_axle: str | None = None, rear_axle: str | None = None, engine: str = "auto"):
        from hemob_mj.physics.terrain import PRESET_NAMES, load_scenario, preset_scenario
        from hemob_mj.inputs.vehicle import load_vehicle
        if reward not in REWARDS:
            raise ValueError(f"reward: {reward!r} is not one of {', '.join(REWARDS)}")
        if protocol not in ("speed", "power"):
            raise ValueError(f"protocol: {protocol!r} is not 'speed' or 'power'")
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration: must be a positive number of seconds, got {duration}")
        if not (math.isfinite(speed) and 0 < speed <= 30):
            raise ValueError(f"speed: {speed} is outside (0, 30] m/s")
        if protocol == "power" and not (math.isfinite(power) and 0 < power <= 150e3):
            raise ValueError(f"power: {power} is outside (0, 150000] W")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: {render_mode!r} is not None or 'rgb_array'")
        if engine not in ENGINES:
            raise ValueError(f"engine: {engine!r} is not one of {', '.join(map(repr, ENGINES))}")
        if engine == "kernel":
            from hemob_mj.engine.runner import KERNEL_GONE
            raise ValueError(f"engine: 'kernel' is refused: {KERNEL_GONE}; use engine='auto' or 'plugin'")
        if engine == "plugin":
            from hemob_mj.apps.plugin_env import refuse_drivelines
            refuse_drivelines(driveline, "engine='plugin'", rear_axle)
            if render_mode is not None:
                raise ValueError("render_mode: engine='plugin' does not render yet (use engine='auto')")
        self.engine = engine
        if driveline is not None and driveline not in DRIVELINES:
            raise ValueError(f"driveline: {driveline!r} is not one of {', '.join(DRIVELINES)} "
                             "(or None: the agent)")
        self.vehicle = with_axles(load_vehicle(vehicle), driveline, front_axle=front_axle,
                                  rear_axle=rear_axle)
        # the differentials and label as the run will have them (DrivelineConflict before anything runs)
        self.driveline = driveline
        self.label = resolve_layout(driveline or AGENT, self.vehicle.driveline, driveline is None)[1]
        dt = self.vehicle.sim.timestep
        n = round(action_period / dt)
        if n < 1 or abs(n * dt - action_period) > 1e-9:
            raise ValueError(f"action_period: must be a multiple of the physics step {dt:g} s, "
                             f"got {action_period}")
        self.steps_per_action = n
        if engine == "plugin" and n != self.vehicle.sim.steps(self.vehicle.sim.control_period, "control_period"):
            # (the instants inside a longer period would need Python's side between them)
            raise ValueError(f"action_period: engine='plugin' holds an action for one control period "
                             f"({self.vehicle.sim.control_period:g} s) so far, got {action_period}")
        self.duration, self.reward_kind, self.render_mode = float(duration), reward, render_mode
        self.size = (width, height)
        self.protocol_args = (protocol, speed, power)
        if terrain in PRESET_NAMES:
            length = course_length(duration, speed_estimate(protocol, speed))
            self._scenario = preset_scenario(terrain, 0, length)
        elif Path(terrain).suffix == ".toml" or Path(terrain).exists():
            self._scenario = load_scenario(terrain)
        else:
            raise ValueError(f"terrain: {terrain!r} is neither a preset ({', '.join(PRESET_NAMES)}) "
                             "nor a scenario .toml file")
        d = self.vehicle.driveline
        self.action_space = gym.spaces.Box(np.float32(d.u_lock), np.float32(d.u_max), (1,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (len(OBS_FIELDS),), np.float32)
        self.sim = None
        self._sim_seed = None
        self._renderer = None
        self._world = None          # engine="plugin": the world (apps.plugin_env) and its MjData
        if engine == "plugin":
            self._build(0)          # the scene's refusals (a rolling start, a moving window) now

    # ---------------------------------------------------------------- episode
    def _new_sim(self, terrain_seed: int):
        """The Simulation of terrain realization ``terrain_seed`` (its controller the agent,
        ``self.agent``, or the built-in driveline's)."""
        from hemob_mj.physics.terrain import Terrain
        kind, speed, power = self.protocol_args
        sc = self._scenario.model_copy(update={"seed": terrain_seed})
        T = Terrain(sc, track=self.vehicle.geometry.track)
        self.agent = _Agent()
        from hemob_mj.engine.runner import make_simulation         # auto: a PluginSimulation
        return make_simulation("auto", self.vehicle, T, self.driveline or AGENT,
                               Protocol(kind, speed=speed, power=power),
                               controller=self.agent if self.driveline is None else None)

    def _build(self, terrain_seed: int):
        if self.engine == "plugin":
            if self._world is None or self._world[0].scene.terrain_seed != terrain_seed:
                from hemob_mj.apps.plugin_env import PluginScene, PluginWorld
                scene = PluginScene(self, terrain_seed)
                world = PluginWorld(self)
                world.scene = scene
                self._world = (world, mujoco_data(scene.model), np.zeros(scene.model.nu))
            return
        if self.sim is None or self._sim_seed != terrain_seed:
            self.sim = self._new_sim(terrain_seed)
            self._sim_seed = terrain_seed
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None
        else:
            self.sim.reset()
        self.agent.u = 1.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        terrain_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self._build(terrain_seed)
        if self.engine == "plugin":
            return self._plugin_reset()
        sim = self.sim
        self._stops = Stops(None, end_x(sim.terrain.length, self.vehicle.geometry.wheelbase), immobile=True,
                            launch=sim.launch)
        self._diverged = None
        m = sim.begin_control()
        self._x_last = m.x
        self._stops.check(m.t, m.x, sim.driving())
        return observation(m), self._info(m)

    def _info(self, m: Measurement, immobilized: bool = False, course_end: bool = False) -> dict:
        """The info dict of reset() and step(): every key always there (INFO_KEYS)."""
        ind = self.sim.indices()
        return {"t": float(m.t), "x": float(m.x), "v_x": float(m.v_x), "u_hept": None if m.u_hept is None else float(m.u_hept),
                "eta_vmp": float(ind["eta_vmp"]), "vmi": float(ind["vmi"]),
                "min_wmi": float(np.min(ind["wmi"])), "energy_in": float(self.sim.energy_in),
                "terrain_seed": self._sim_seed, "driveline": self.label,
                "immobilized": bool(immobilized), "course_end": bool(course_end), "diverged": self._diverged}

    def step(self, action):
        from hemob_mj.engine.sim import SimulationDiverged
        if self.engine == "plugin":
            return self._plugin_step(action)
        if self.sim is None:
            raise RuntimeError("step() before reset()")
        a = float(np.asarray(action, dtype=float).reshape(-1)[0])
        d = self.vehicle.driveline
        self.agent.u = min(max(a, d.u_lock), d.u_max) if math.isfinite(a) else 1.0
        sim = self.sim
        x0 = self._x_last
        e0 = sim.energy_in
        eta0 = sim.eta_sum
        try:
            sim.run_steps(self.steps_per_action)
            eta_sum = sim.eta_sum - eta0
            if int(sim.data.warning.number.sum()):
                raise SimulationDiverged(sim.data.time, "MuJoCo warning")
            m = sim.begin_control()
        except SimulationDiverged as e:
            self._diverged = str(e)
            m = sim.measurement()
            obs = np.nan_to_num(observation(m), nan=0.0, posinf=0.0, neginf=0.0)
            return obs, 0.0, True, False, self._info(m)
        self._x_last = m.x
        dx = m.x - x0
        if self.reward_kind == "eta_vmp":
            reward = eta_sum / self.steps_per_action
        elif self.reward_kind == "progress":
            reward = dx
        else:
            de = sim.energy_in - e0
            reward = dx / max(de / 1e3, 1e-3)
        why = self._stops.check(m.t, m.x, sim.driving())     # the run loop's stops (hemob_mj.engine.task)
        immobile, at_end = why == STOP_IMMOBILE, why == STOP_END
        terminated = bool(immobile or at_end)
        truncated = bool(not terminated and m.t >= self.duration - 1e-9)
        return observation(m), float(reward), terminated, truncated, self._info(m, immobile, at_end)

    # ---------------------------------------------------------------- engine="plugin"
    def _plugin_reset(self):
        """The world's start state into its MjData; the first observation and info."""
        import mujoco
        from hemob_mj.apps.plugin_env import INTEGRATION
        world, d, _ = self._world
        scene = world.scene
        mujoco.mj_resetData(scene.model, d)
        mujoco.mj_setState(scene.model, d, scene.x0, INTEGRATION)
        self._plugin_started = True
        return world.reset(scene)

    def _plugin_step(self, action):
        """One action period: MuJoCo alone steps the plugin scene (mj_step), as
        mujoco.batch.Batch steps a world of the vector environment (apps.vec_env)."""
        import mujoco
        from hemob_mj.apps.plugin_env import diverged_message, warning_count
        if not getattr(self, "_plugin_started", False):
            raise RuntimeError("step() before reset()")
        world, d, ctrl = self._world
        m = world.scene.model
        world.controls(action, ctrl)
        d.ctrl[:] = ctrl
        n = self.steps_per_action
        etas = np.empty(n)
        eta_at = world.lay.eta
        w0 = warning_count(d.warning)
        diverged = None
        for k in range(n):
            mujoco.mj_step(m, d)
            etas[k] = d.sensordata[eta_at]
            if warning_count(d.warning) > w0:       # as mujoco.batch's rollout: it stops stepping
                diverged = diverged_message(d.time, d.warning)
                etas = ()                             # (reward 0: the episode ends)
                break
        return world.finish(d.time, d.sensordata, d.plugin_state, etas, diverged)

    # ---------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array" or self.sim is None:
            return None
        if self._renderer is None:
            from hemob_mj.apps.render import ClipRenderer
            self._renderer = ClipRenderer(self.sim, *self.size, fps=self.metadata["render_fps"],
                                          label=self.label)
        return self._renderer.frame()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def mujoco_data(model):
    import mujoco
    return mujoco.MjData(model)
