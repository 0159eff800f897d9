"""Many worlds of ``hemob/HEPTU-v0`` at once, stepped by ``mujoco.batch.Batch``.

    import gymnasium, hemob_mj
    envs = gymnasium.make_vec("hemob/HEPTU-v0", num_envs=64, vectorization_mode="vector_entry_point",
                              nthread=2, terrain="soil", duration=30.0)
    obs, infos = envs.reset(seed=0)                 # world i: terrain realization 0 + i
    obs, rewards, terminations, truncations, infos = envs.step(actions)     # actions (64, 1)

World i is ``HeptuEnv(engine="plugin", ...)`` (the engine plugin's scene, which
``mj_step`` alone drives; hemob_mj.apps.plugin_env) with the same keywords, reset with world
i's seed, bit for bit: the same observations, actions, rewards, terminations, truncations
and info keys (gymnasium's vector info dicts, as ``SyncVectorEnv`` of such envs gives them),
and the same autoreset (gymnasium's default, the next step: a world that ended is reset by
the step after, its action ignored, its reward 0). ``reset(seed=s)`` seeds world i with
``s + i`` (a list: one each); ``reset()`` draws each world's terrain seed from its own
generator, as the single environment does.

``nthread``: the batch's threads (default: the CPUs this process may use,
``os.sched_getaffinity``). Each world has its own terrain realization (its seed): the
batch runs world i on its scene's model (``Batch.set_models``); worlds of one seed share
one model, and a scene no world runs any more is dropped. Memory: docs/performance.md.

Drivelines as ``engine="plugin"`` runs them: the agent over open, locked, Torsen or
clutch-pack axles (``front_axle``, ``rear_axle``), or a built-in ``driveline=`` (the action
ignored). The agent over a torque-vectoring rear axle, a rolling start and a moving-window
terrain raise ValueError.
"""
from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from hemob_mj.apps.env import OBS_FIELDS, HeptuEnv
from hemob_mj.apps.plugin_env import PluginScene, PluginWorld, diverged_message, refuse_drivelines


def default_threads() -> int:
    """The CPUs this process may use (its affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:          # no affinity on this platform
        return max(1, os.cpu_count() or 1)


class HeptuVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` worlds of ``hemob/HEPTU-v0`` on one ``mujoco.batch.Batch`` of
    ``nthread`` threads; every other keyword is HeptuEnv's (module docstring)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, nthread: int | None = None, driveline: str | None = None,
                 render_mode: str | None = None, max_episode_steps: int | None = None, **kwargs):
        from mujoco import batch
        refuse_drivelines(driveline, "the vector environment", kwargs.get("rear_axle"))
        if render_mode is not None:
            raise ValueError("render_mode: the vector environment does not render (render one world with "
                             "HeptuEnv(engine='auto'))")
        if max_episode_steps is not None:
            raise ValueError("max_episode_steps: the episode ends at duration= (the single environment's rule)")
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise ValueError(f"num_envs: a positive integer, got {num_envs!r}")
        nthread = default_threads() if nthread is None else nthread
        if not (isinstance(nthread, (int, np.integer)) and nthread >= 1):
            raise ValueError(f"nthread: a positive integer (or None: the CPUs this process may use), got {nthread!r}")
        engine = kwargs.pop("engine", "plugin")
        if engine == "kernel":
            from hemob_mj.engine.runner import KERNEL_GONE
            raise ValueError(f"engine: 'kernel' is refused: {KERNEL_GONE}; use engine='plugin' or 'auto'")
        if engine not in ("plugin", "auto"):
            raise ValueError(f"engine: the vector environment steps its worlds on the engine plugin (mujoco.Batch); "
                             f"engine={engine!r} is not one of 'plugin', 'auto'")
        # the single environment's checks and settings; its scene of seed 0 gives the layout
        self.env = HeptuEnv(engine="plugin", driveline=driveline, **kwargs)
        self.num_envs, self.nthread = int(num_envs), int(nthread)
        self.single_observation_space = self.env.observation_space
        self.single_action_space = self.env.action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self.spec = None
        self.closed = False
        scene0 = self.env._world[0].scene
        self._scenes = {scene0.terrain_seed: scene0}
        self.batch = batch.Batch(scene0.model, nsim=self.num_envs, nthread=self.nthread)
        self.env._world = None          # its scene is kept here while a world runs it
        self._worlds = [PluginWorld(self.env) for _ in range(self.num_envs)]
        self._rngs = [None] * self.num_envs
        self._state = self.batch.state          # (num_envs, mjSTATE_INTEGRATION) rows
        self._ctrl = self.batch.bind("ctrl")
        # (an output bound between calls is zero until the next: bound before the first)
        self._sd, self._ps, self._time = self.batch.bind("sensordata"), self.batch.bind("plugin_state"), \
            self.batch.bind("time")
        self._obs = np.zeros((self.num_envs, len(OBS_FIELDS)), np.float32)
        self._autoreset = np.zeros(self.num_envs, bool)
        self._started = False

    # ---------------------------------------------------------------- worlds
    def _terrain_seed(self, i: int, seed: int | None) -> int:
        """World i's terrain seed as HeptuEnv.reset(seed=seed) takes it: its generator
        seeded by ``seed``, or (None) the next draw of its generator."""
        if seed is not None:
            self._rngs[i], _ = seeding.np_random(int(seed))
        elif self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return int(seed) if seed is not None else int(self._rngs[i].integers(0, 2**31 - 1))

    def _reset_worlds(self, ids, seeds) -> list:
        """Reset worlds ``ids`` to ``seeds`` (None: drawn), their observations into self._obs;
        their (world, info) pairs. The scenes no world will run are dropped before new ones are
        built (a reset of every world to new seeds holds one set of maps, not two)."""
        ids = [int(i) for i in ids]
        terrain = [self._terrain_seed(i, s) for i, s in zip(ids, seeds)]
        going = set(ids)
        keep = set(terrain) | {w.scene.terrain_seed for j, w in enumerate(self._worlds)
                               if j not in going and w.scene is not None}
        if any(k not in keep for k in self._scenes):
            self.batch.set_models(None)             # (it holds the models it runs)
            for j in going:
                self._worlds[j].scene = None
            for k in [k for k in self._scenes if k not in keep]:
                del self._scenes[k]
        rows = []
        for i, ts in zip(ids, terrain):
            scene = self._scenes.get(ts)
            if scene is None:
                scene = self._scenes[ts] = PluginScene(self.env, ts)
            self._state[i] = scene.x0
            self._obs[i], info = self._worlds[i].reset(scene)
            rows.append((i, info))
        if all(w.scene is not None for w in self._worlds):
            self.batch.set_models([w.scene.model for w in self._worlds])
        return rows

    # ---------------------------------------------------------------- the vector env's API
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: a list of num_envs={self.num_envs} seeds, got {len(seeds)}")
        mask = np.ones(self.num_envs, bool)
        if options is not None and "reset_mask" in options:
            options = dict(options)
            mask = np.asarray(options.pop("reset_mask"), bool)
            if mask.shape != (self.num_envs,) or not mask.any():
                raise ValueError(f"options['reset_mask']: a boolean array of shape ({self.num_envs},) "
                                 "with a True value")
        if not self._started and not mask.all():
            raise RuntimeError("reset: the first reset resets every world (no reset_mask)")
        ids = np.flatnonzero(mask)
        infos = self._infos(self._reset_worlds(ids, [seeds[i] for i in ids]))
        self._autoreset[mask] = False
        self._started = True
        return self._obs.copy(), infos

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() before reset()")
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"actions: ({self.num_envs}, 1) for num_envs={self.num_envs}, got {actions.shape}")
        n = self.env.steps_per_action
        rewards = np.zeros(self.num_envs)
        terms = np.zeros(self.num_envs, bool)
        truncs = np.zeros(self.num_envs, bool)
        # the worlds that ended on the step before start their next episode (the action ignored)
        again = np.flatnonzero(self._autoreset)
        rows = self._reset_worlds(again, [None] * len(again)) if len(again) else []
        run = np.flatnonzero(~self._autoreset).astype(np.int32)
        if len(run):
            ctrl = np.zeros(self.batch.model.nu)
            for i in run:
                ctrl[:] = self._ctrl[i]
                self._worlds[i].controls(actions[i], ctrl)
                self._ctrl[i] = ctrl
            w0 = self.batch.warning[run, :, 1].sum(axis=1)        # (lastinfo, number) of each warning
            rec = self.batch.rollout(n, None, record=["sensordata"], ids=run)["sensordata"]
            warned = self.batch.warning[run, :, 1].sum(axis=1) > w0
            sd_now, ps_now, t_now = self._sd, self._ps, self._time
            for j, i in enumerate(run):
                w = self._worlds[i]
                # a world whose warnings rose: the batch stopped stepping it there (its records
                # repeat the last); the episode ends with reward 0, so its etas are not summed
                diverged = diverged_message(float(t_now[i]), None) if warned[j] else None
                etas = rec[j, :, w.lay.eta] if diverged is None else ()
                obs, rewards[i], terms[i], truncs[i], info = w.finish(float(t_now[i]), sd_now[i], ps_now[i],
                                                                         etas, diverged)
                self._obs[i] = obs
                rows.append((int(i), info))
        infos = self._infos(rows)
        self._autoreset = np.zeros(self.num_envs, bool)
        self._autoreset[run] = terms[run] | truncs[run]
        return self._obs.copy(), rewards, terms, truncs, infos

    def _infos(self, rows) -> dict:
        """The worlds' info dicts ((world, info) pairs, each of HeptuEnv's INFO_KEYS) as one
        vector info dict: what gymnasium's VectorEnv._add_info gives world by world (each
        key an array of the type of its first value, an object array for None and str, and
        its mask ``_key``), built a key at a time."""
        out = {}
        if not rows:
            return out
        idx = np.array([i for i, _ in rows])
        for key in rows[0][1]:
            vals = [info[key] for _, info in rows]
            first = vals[0]
            if type(first) in (int, float, bool) or issubclass(type(first), np.number):
                arr = np.zeros(self.num_envs, dtype=type(first))
                arr[idx] = vals
            else:
                arr = np.full(self.num_envs, None, dtype=object)
                for i, v in zip(idx, vals):
                    arr[i] = v
            mask = np.zeros(self.num_envs, dtype=np.bool_)
            mask[idx] = True
            out[key], out[f"_{key}"] = arr, mask
        return out

    def close_extras(self, **kwargs):
        self._scenes.clear()
        self.batch = None

