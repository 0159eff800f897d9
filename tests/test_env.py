"""The Gymnasium environment hemob/HEPTU-v0 (docs/controllers.md)."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import hemob_mj  # noqa: F401 — registers the environment
from hemob_mj.apps.env import OBS_FIELDS
from conftest import rollout


def make(**kw):
    kw.setdefault("duration", 2.0)
    return gym.make("hemob/HEPTU-v0", **kw)


@pytest.mark.slow
def test_passes_gymnasiums_env_checker():
    from gymnasium.utils.env_checker import check_env
    env = make(terrain="asphalt", duration=1.0)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (len(OBS_FIELDS),) == (27,)
    assert env.action_space.low[0] == pytest.approx(0.95) and env.action_space.high[0] == pytest.approx(1.25)


def test_same_seed_same_episode_bit_for_bit_and_other_seed_differs():
    acts = list(np.linspace(0.95, 1.25, 60))
    a = rollout(make(), 3, acts)
    b = rollout(make(), 3, acts)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = rollout(make(), 4, acts)
    assert not np.array_equal(a[0], c[0])
    # reset with the same seed on the same instance replays the episode too
    env = make()
    first = rollout(env, 3, acts)
    again = rollout(env, 3, acts)
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], a[1])


def test_the_action_drives_the_measured_ratio():
    res = {}
    for u in (0.95, 1.0, 1.25):
        obs, rew, info = rollout(make(terrain="meadow", duration=3.0), 0, [u] * 150)
        res[u] = (obs, info)
    iu = OBS_FIELDS.index("u_hept")
    u_end = {u: res[u][0][-1, iu] for u in res}
    # u_lock is the locked ring and u = 1 the servo's kinematic match; above it the passive
    # brake holds the ring back only as far as the front's drive torque allows, so the
    # measured ratio rises with the command but need not reach it
    assert u_end[0.95] == pytest.approx(0.95, abs=0.005)
    assert u_end[1.0] == pytest.approx(1.0, abs=0.005)
    assert 1.0 + 0.05 < u_end[1.25] <= 1.25 + 0.005
    # at a fixed ω_0 schedule the over-driven front (u < 1) moves the vehicle further
    assert res[0.95][1]["x"] > res[1.0][1]["x"] > res[1.25][1]["x"]


def test_a_constant_action_of_one_is_the_non_optimized_run():
    """The env is a run with the agent as its HE-PTU controller: held at u = 1 it must be
    the `non-optimized` driveline's run on the same engine (the default, auto: the plugin's),
    state for state."""
    from hemob_mj.engine.runner import make_simulation
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    env = make(terrain="soil", duration=1.0, engine="auto")
    obs, _, info = rollout(env, 7, [1.0] * 50)
    assert env.unwrapped.sim.engine == "plugin"
    v = load_vehicle()
    sim = make_simulation("auto", v, Terrain(preset_scenario("soil", 7, env.unwrapped.sim.terrain.length)),
                          "non-optimized", Protocol("speed", 8.0))
    for _ in range(1000):
        sim.step()
    assert np.array_equal(sim.data.qpos, env.unwrapped.sim.data.qpos)
    assert info["x"] == sim.chassis_state()[0][0]


def test_rewards_terminated_and_truncated():
    env = make(terrain="asphalt", duration=1.0, reward="progress")
    obs, rew, info = rollout(env, 0, [1.0] * 100)
    assert len(rew) == 50 and info["t"] == pytest.approx(1.0)         # truncated at duration
    ix = info["x"] - env.unwrapped.sim.terrain.scenario.start_x
    assert rew.sum() == pytest.approx(ix, rel=1e-3, abs=1e-3)        # progress sums to the distance
    eta = rollout(make(terrain="asphalt", duration=4.0), 0, [1.0] * 200)[1]
    assert 0.8 < eta[-1] < 1.1                                        # η_vmp at cruise
    with pytest.raises(ValueError, match="reward"):
        make(reward="speed")


def test_terminated_when_immobilized(tmp_path):
    sc = tmp_path / "ice.toml"
    sc.write_text('name = "ice-grade"\nbase = "soil"\nlength = 100\ngrade = 0.25\nroughness = false\n'
                  'variation = false\n[[segment]]\ntrack = "both"\nx0 = 9.0\nx1 = 100.0\nmu_px = 0.1\n')
    env = make(terrain=str(sc), duration=20.0)
    obs, rew, info = rollout(env, 0, [1.0] * 1000)
    assert info["immobilized"] and info["t"] < 19.0


@pytest.mark.slow
def test_inside_an_async_vector_env():
    envs = gym.vector.AsyncVectorEnv([lambda: make(duration=0.5) for _ in range(2)])
    try:
        obs, _ = envs.reset(seed=[1, 2])
        assert obs.shape == (2, len(OBS_FIELDS))
        for _ in range(5):
            obs, rew, term, trunc, _ = envs.step(np.full((2, 1), 1.1, np.float32))
        assert np.isfinite(obs).all() and not np.array_equal(obs[0], obs[1])
    finally:
        envs.close()
    single = rollout(make(duration=0.5), 1, [1.1] * 5)[0]
    assert np.array_equal(single[-1], obs[0])


def test_info_has_the_documented_keys_at_reset_every_step_and_on_divergence():
    """INFO_KEYS from reset, each step and the step a divergence ends (docs/controllers.md):
    a policy may read info["diverged"] or info["course_end"] on any step."""
    from hemob_mj.apps.env import INFO_KEYS
    from hemob_mj.engine.sim import SimulationDiverged
    env = make(terrain="asphalt", duration=0.2)
    _, info = env.reset(seed=0)
    assert tuple(info) == INFO_KEYS
    assert info["diverged"] is None and info["immobilized"] is False and info["course_end"] is False
    for _ in range(3):
        _, _, terminated, _, info = env.step(np.array([1.0], np.float32))
        assert tuple(info) == INFO_KEYS and not terminated and info["diverged"] is None
        assert all(type(info[k]) is float for k in ("t", "x", "v_x", "u_hept", "eta_vmp", "energy_in"))
    sim = env.unwrapped.sim

    def diverge(n):
        raise SimulationDiverged(sim.data.time, "qacc is not finite")
    sim.run_steps = diverge
    obs, reward, terminated, truncated, info = env.step(np.array([1.0], np.float32))
    assert terminated and not truncated and reward == 0.0 and np.isfinite(obs).all()
    assert tuple(info) == INFO_KEYS and "qacc is not finite" in info["diverged"]
