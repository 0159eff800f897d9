"""Many worlds at once: hemob/HEPTU-v0 on the engine plugin, one world (HeptuEnv(engine=
"plugin"), an MjData loop) and many (make_vec's vector_entry_point, mujoco.Batch), against
each other and against the default engine's single environment (HeptuEnv(), a
PluginSimulation stepped from Python) bit for bit (docs/environment.md)."""
from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

import hemob_mj  # noqa: F401 — registers the environment
from hemob_mj.apps.env import INFO_KEYS, OBS_FIELDS, HeptuEnv

pytestmark = pytest.mark.slow       # whole episodes of the environments


def _vec(n, **kw):
    return gym.make_vec("hemob/HEPTU-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)


def test_the_vector_env_is_n_single_plugin_envs_bit_for_bit():
    """Three worlds on two threads, each its own terrain realization, through two autoresets
    (duration 0.4 s: 20 action periods; the next episodes draw their seeds from each world's
    generator): observations, rewards, terminations, truncations and every info array equal
    gymnasium's SyncVectorEnv of HeptuEnv(engine="plugin") with the same seeds, bit for bit."""
    kw = dict(terrain="soil", duration=0.4)
    n = 3
    vec = _vec(n, nthread=2, **kw)
    ref = gym.make_vec("hemob/HEPTU-v0", num_envs=n, vectorization_mode="sync", engine="plugin", **kw)
    assert vec.unwrapped.batch.nthread == 2
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    (oa, ia), (ob, ib) = vec.reset(seed=11), ref.reset(seed=11)
    assert np.array_equal(oa, ob) and oa.shape == (n, len(OBS_FIELDS)) and oa.dtype == np.float32
    assert set(INFO_KEYS) <= set(ia) and ia.keys() == ib.keys()
    assert all(np.array_equal(ia[k], ib[k]) for k in ia)
    assert list(ia["terrain_seed"]) == [11, 12, 13]
    # each world its own terrain: its own model's maps
    models = vec.unwrapped.batch.models
    assert len({id(m) for m in models}) == n
    assert not np.array_equal(models[0].numeric("hemob_maps").data, models[1].numeric("hemob_maps").data)
    rng = np.random.default_rng(1)
    ends, seen = 0, []
    for t in range(45):
        act = rng.uniform(0.9, 1.3, (n, 1)).astype(np.float32)      # beyond the box too: clipped alike
        ra, rb = vec.step(act), ref.step(act)
        for x, y in zip(ra[:4], rb[:4]):
            assert np.array_equal(x, y), t
        assert ra[4].keys() == rb[4].keys()
        for k in ra[4]:
            assert np.array_equal(ra[4][k], rb[4][k]), (t, k)
        ends += int(ra[3].all())
        seen.append(ra[0])
    assert ends == 2, "both episodes truncated at duration, then reset"
    seen = np.array(seen)
    assert np.isfinite(seen).all() and not np.array_equal(seen[:, 0], seen[:, 1])
    iv = OBS_FIELDS.index("v_x")
    assert seen[18, :, iv].min() > 0.2, "the worlds drive off (the driver ramps V* over 3 s)"
    vec.close()
    ref.close()


@pytest.mark.parametrize("terrain,protocol,axle", [("soil", "speed", None), ("meadow", "power", "torsen")])
def test_the_plugin_env_is_the_default_engines_env_bit_for_bit(terrain, protocol, axle):
    """300 action periods (6000 physics steps) of HeptuEnv(engine="plugin") (its own MjData
    loop) against the default engine's env (a PluginSimulation stepped from Python) under the
    same seed and actions: the same plugin scene under MuJoCo's step, so the same run,
    observations, rewards, terminations, truncations and infos bit for bit."""
    kw = dict(terrain=terrain, duration=10.0, protocol=protocol, rear_axle=axle)
    ea, ep = HeptuEnv(engine="auto", **kw), HeptuEnv(engine="plugin", **kw)
    (oa, ia), (op, ip) = ea.reset(seed=3), ep.reset(seed=3)       # the first instant: the same code
    assert np.array_equal(oa, op) and ia == ip and ea.sim.engine == "plugin"
    assert ip["driveline"] == ("agent" if axle is None else "agent+torsen-rear")
    rng = np.random.default_rng(0)
    for t in range(300):
        a = np.array([rng.uniform(0.95, 1.25)], np.float32)
        ra, rp = ea.step(a), ep.step(a)
        assert np.array_equal(ra[0], rp[0]) and ra[1:4] == rp[1:4], t
        keys = ("t", "x", "v_x", "u_hept", "eta_vmp", "vmi", "min_wmi", "energy_in", "terrain_seed", "driveline",
                "immobilized", "course_end", "diverged")
        assert {k: ra[4][k] for k in keys} == {k: rp[4][k] for k in keys}, t
    assert rp[4]["x"] > 30.0, "the run is under way"


def test_the_default_threads_are_the_cpus_the_process_may_use():
    vec = _vec(4, terrain="asphalt", duration=0.1)
    cpus = len(os.sched_getaffinity(0))
    assert vec.unwrapped.nthread == cpus
    assert vec.unwrapped.batch.nthread == min(cpus, 4)        # (the batch runs no more threads than worlds)
    vec.close()


def test_what_the_plugin_engine_refuses():
    """The agent over a torque-vectoring rear axle is not in the plugin's environments yet,
    nor an action period other than the control period: ValueError naming the keyword, from
    the vector env and from engine="plugin"; an unknown engine names engine."""
    for make in (lambda **kw: _vec(2, **kw), lambda **kw: HeptuEnv(engine="plugin", **kw)):
        with pytest.raises(ValueError, match="vectoring"):
            make(terrain="asphalt", rear_axle="vectoring")
        with pytest.raises(ValueError, match="action_period"):
            make(terrain="asphalt", action_period=0.04)
    with pytest.raises(ValueError, match="engine"):
        HeptuEnv(engine="numpy")
    with pytest.raises(ValueError, match="num_envs"):
        _vec(0, terrain="asphalt")
    # the vector env is the plugin's (a new user's kernel was once dropped silently); the removed
    # kernel is named so, as by the single environment
    with pytest.raises(ValueError, match="^engine: 'kernel' is refused: the numba kernel was removed"):
        _vec(2, terrain="asphalt", engine="kernel")
    with pytest.raises(ValueError, match="^engine: the vector environment steps its worlds on the engine plugin"):
        _vec(2, terrain="asphalt", engine="bogus")


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "optimized", "adaptive", "lsd",
                                       "vectoring", "part-time"])
def test_a_built_in_driveline_on_the_plugin_env_is_the_default_engines_run(driveline):
    """driveline= a built-in name: the plugin scene runs that driveline (its differentials,
    vectoring law, built-in controller; the non-optimized HE-PTU at its fixed ratio) and the
    action is ignored. 150 action periods of HeptuEnv(engine="plugin") against the default
    engine's environment: the same reset, terminations, rewards and infos, bit for bit; a
    driveline without an HE-PTU has no u_hept in either."""
    kw = dict(terrain="soil", duration=10.0, driveline=driveline)
    ea, ep = HeptuEnv(engine="auto", **kw), HeptuEnv(engine="plugin", **kw)
    (oa, ia), (op, ip) = ea.reset(seed=3), ep.reset(seed=3)
    assert np.array_equal(oa, op) and ia == ip
    assert ip["driveline"] == driveline
    for i in range(150):
        a = np.array([0.95 + 0.002 * i], np.float32)      # ignored by both
        ra, rp = ea.step(a), ep.step(a)
        assert np.array_equal(ra[0], rp[0]) and ra[1:4] == rp[1:4], i
        for k in ("t", "x", "v_x", "u_hept", "eta_vmp", "vmi", "min_wmi", "energy_in"):
            x, y = ra[4][k], rp[4][k]
            assert x == y, (i, k)
            if k == "u_hept":
                assert (x is None) == (driveline not in ("non-optimized", "optimized", "adaptive")), x
    assert rp[4]["x"] > 10.0, "the run is under way"


def test_the_vector_env_runs_a_built_in_driveline_as_its_single_envs():
    """Two worlds of the adaptive HE-PTU (its controller in the plugin) and of the locked
    driveline (no HE-PTU): the vector env equals SyncVectorEnv of HeptuEnv(engine="plugin")
    bit for bit, whatever the actions (ignored)."""
    for driveline in ("adaptive", "locked"):
        kw = dict(terrain="meadow", duration=0.6, driveline=driveline)
        vec = _vec(2, nthread=2, **kw)
        ref = gym.make_vec("hemob/HEPTU-v0", num_envs=2, vectorization_mode="sync", engine="plugin", **kw)
        (oa, ia), (ob, ib) = vec.reset(seed=5), ref.reset(seed=5)
        assert np.array_equal(oa, ob) and all(np.array_equal(ia[k], ib[k]) for k in ia)
        rng = np.random.default_rng(2)
        for t in range(35):
            act = rng.uniform(0.9, 1.3, (2, 1)).astype(np.float32)
            ra, rb = vec.step(act), ref.step(act)
            for x, y in zip(ra[:4], rb[:4]):
                assert np.array_equal(x, y), (driveline, t)
            for k in ra[4]:
                assert np.array_equal(ra[4][k], rb[4][k]), (driveline, t, k)
        assert list(ra[4]["driveline"]) == [driveline] * 2
        vec.close()


def test_a_diverging_world_ends_alone_as_its_single_env_does():
    """A world whose state goes non-finite (a NaN written into its velocity): MuJoCo warns,
    the batch stops stepping it, and its step ends the episode (terminated, reward 0,
    info["diverged"] the message) as HeptuEnv(engine="plugin")'s does, bit for bit; the
    other world drives on, and the step after resets the diverged one."""
    kw = dict(terrain="asphalt", duration=1.0)
    vec = _vec(2, nthread=2, **kw)
    ref = gym.make_vec("hemob/HEPTU-v0", num_envs=2, vectorization_mode="sync", engine="plugin", **kw)
    vec.reset(seed=0)
    ref.reset(seed=0)
    act = np.ones((2, 1), np.float32)
    for _ in range(3):
        vec.step(act)
        ref.step(act)
    vec.unwrapped.batch.bind("qvel")[1, 0] = np.nan
    ref.envs[1].unwrapped._world[1].qvel[0] = np.nan
    with pytest.warns(RuntimeWarning, match="QVEL"):
        ra, rb = vec.step(act), ref.step(act)
    assert list(ra[2]) == [False, True] and ra[1][1] == 0.0 and ra[1][0] > 0.0
    assert ra[4]["diverged"][0] is None and "MuJoCo warning" in ra[4]["diverged"][1]
    for x, y in zip(ra[:4], rb[:4]):
        assert np.array_equal(x, y)
    assert all(np.array_equal(ra[4][k], rb[4][k]) for k in ra[4]) and ra[4].keys() == rb[4].keys()
    ra, rb = vec.step(act), ref.step(act)
    assert np.array_equal(ra[0], rb[0]) and not ra[2].any() and ra[4]["t"][1] == 0.0   # reset


def test_reset_mask_resets_only_the_worlds_it_names_and_the_plugin_env_passes_the_checker():
    """options={"reset_mask": ...} resets the worlds it names (gymnasium's vector API), as
    SyncVectorEnv of plugin envs does; HeptuEnv(engine="plugin") passes gymnasium's checker."""
    from gymnasium.utils.env_checker import check_env
    kw = dict(terrain="asphalt", duration=1.0)
    vec = _vec(2, nthread=1, **kw)
    ref = gym.make_vec("hemob/HEPTU-v0", num_envs=2, vectorization_mode="sync", engine="plugin", **kw)
    vec.reset(seed=[4, 9])
    ref.reset(seed=[4, 9])
    act = np.full((2, 1), 1.1, np.float32)
    for _ in range(5):
        ra, rb = vec.step(act), ref.step(act)
    mask = np.array([False, True])
    (oa, ia), (ob, ib) = (e.reset(seed=[None, 7], options={"reset_mask": mask}) for e in (vec, ref))
    assert np.array_equal(oa, ob) and np.array_equal(oa[0], ra[0][0]) and not np.array_equal(oa[1], ra[0][1])
    assert list(ia["_terrain_seed"]) == [False, True] and ia["terrain_seed"][1] == 7
    assert all(np.array_equal(ia[k], ib[k]) for k in ia)
    ra, rb = vec.step(act), ref.step(act)
    assert np.array_equal(ra[0], rb[0]) and np.array_equal(ra[1], rb[1])
    check_env(HeptuEnv(engine="plugin", **kw), skip_render_check=True)
