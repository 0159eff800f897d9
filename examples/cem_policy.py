"""Policy search on hemob/HEPTU-v0 with the cross-entropy method, numpy only.

A linear policy over four features of the observation,

    u = clip(1 + θ · [1, s_front − s_rear, (s_front + s_rear)/2, V_x/10], u_lock, u_max),

is trained on fixed terrain seeds under the ``power`` protocol (equal input power, where a
longer distance is a real mobility gain, docs/controllers.md) with ``reward="progress"`` (metres
advanced per step), then evaluated on held-out seeds against ``non-optimized`` (u = 1) and
``adaptive``, through the same run loop as ``hemob simulate`` (the policy is wrapped as a
controller), so the numbers are the summaries' distance and mean η_vmp.

    python examples/cem_policy.py [--iterations 5] [--population 8] [--duration 10]
"""
from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
from hemob_mj.controllers.base import Command

import hemob_mj  # noqa: F401 — registers hemob/HEPTU-v0
from hemob_mj.apps.env import OBS_FIELDS, observation

I_SLIP = OBS_FIELDS.index("slip_FL")
I_VX = OBS_FIELDS.index("v_x")


def features(obs: np.ndarray) -> np.ndarray:
    s = obs[I_SLIP:I_SLIP + 4]
    sf, sr = 0.5 * (s[0] + s[1]), 0.5 * (s[2] + s[3])
    return np.array([1.0, sf - sr, 0.5 * (sf + sr), obs[I_VX] / 10.0])


def act(theta, obs, lo, hi) -> float:
    return float(np.clip(1.0 + theta @ features(obs), lo, hi))


def episode_return(env, theta, seed) -> float:
    obs, _ = env.reset(seed=seed)
    lo, hi = float(env.action_space.low[0]), float(env.action_space.high[0])
    total = 0.0
    while True:
        obs, r, term, trunc, _ = env.step(np.array([act(theta, obs, lo, hi)], np.float32))
        total += r
        if term or trunc:
            return total


class LinearPolicy:
    """The trained policy as a hemob controller (no terrain oracle)."""
    name = "cem-linear"
    uses_terrain = False

    def __init__(self, vehicle, theta=None):
        self.theta = np.zeros(4) if theta is None else np.asarray(theta, float)
        self.lo, self.hi = vehicle.driveline.u_lock, vehicle.driveline.u_max

    def reset(self):
        pass

    def update(self, m, terrain=None):
        return Command(u_hept=act(self.theta, observation(m), self.lo, self.hi))


def evaluate(theta, seeds, terrain, duration, power):
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.apps.study import terrain_length
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    v = load_vehicle()
    out = {}
    for label in ("non-optimized", "adaptive", LinearPolicy.name):
        d, e = [], []
        for s in seeds:
            T = Terrain(preset_scenario(terrain, s, terrain_length(duration, 25.0)), track=v.geometry.track)
            ctrl = LinearPolicy(v, theta) if label == LinearPolicy.name else None
            res = run(v, T, label, Protocol("power", power=power), duration, controller=ctrl)
            d.append(res.summary["distance"])
            e.append(res.summary["mean_eta_vmp"])
        out[label] = {"distance": float(np.mean(d)), "mean_eta_vmp": float(np.mean(e))}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--population", type=int, default=8)
    ap.add_argument("--elite", type=int, default=2)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--terrain", default="soil")
    ap.add_argument("--power", type=float, default=30e3)
    ap.add_argument("--train-seeds", default="0,1")
    ap.add_argument("--test-seeds", default="100,101,102")
    ap.add_argument("--seed", type=int, default=0, help="the search's own random stream")
    a = ap.parse_args(argv)
    train = [int(s) for s in a.train_seeds.split(",")]
    test = [int(s) for s in a.test_seeds.split(",")]
    env = gym.make("hemob/HEPTU-v0", terrain=a.terrain, duration=a.duration, protocol="power",
                   power=a.power, reward="progress")
    rng = np.random.default_rng(a.seed)
    mean, std = np.zeros(4), np.array([0.05, 1.0, 1.0, 0.05])
    t0, steps = time.perf_counter(), 0
    history = []
    for it in range(a.iterations):
        pop = mean + std * rng.standard_normal((a.population, 4))
        scores = np.array([np.mean([episode_return(env, th, s) for s in train]) for th in pop])
        steps += a.population * len(train) * round(a.duration / 0.02)
        elite = pop[np.argsort(scores)[-a.elite:]]
        mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.01
        history.append(float(scores.max()))
        print(f"iteration {it}: best training progress {scores.max():.2f} m, mean {scores.mean():.2f} m, "
              f"θ = {np.round(mean, 3)}")
    rate = steps / (time.perf_counter() - t0)
    ev = evaluate(mean, test, a.terrain, a.duration, a.power)
    print(f"environment steps per second: {rate:.0f}")
    print(json.dumps({"theta": mean.round(4).tolist(), "train_best": history, "held_out": ev}, indent=2))
    return {"theta": mean, "held_out": ev, "steps_per_second": rate}


if __name__ == "__main__":
    main()
