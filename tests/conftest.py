"""Shared, cached simulation runs: each scenario is simulated once per test session."""
from __future__ import annotations

import functools
import json
import os
import re

import numpy as np
import pytest

# every subprocess the tests start (commands, scripts, Dask workers) prints Python's
# traceback of each thread if it dies of a signal (SIGSEGV, SIGABRT), so that a crash in
# CI says where it happened; pytest does so for its own process
os.environ.setdefault("PYTHONFAULTHANDLER", "1")

from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics.terrain import Terrain, scenario_from_dict
from hemob_mj.inputs.vehicle import load_vehicle, replace


def stderr_tail(text: str, n: int = 3000) -> str:
    """The end of a subprocess's stderr for an assertion's message, without faulthandler's
    list of extension modules (so that a crash's traceback is what shows)."""
    return re.sub(r"\n\s*Extension modules:.*", "", text)[-n:]


def flat(base="soil", **kw):
    d = {"name": f"flat-{base}", "base": base, "roughness": False, "variation": False,
         "length": 200.0}
    d.update(kw)
    return d


@functools.cache
def _cached(driveline, scenario_json, duration, speed, vehicle_json, u):
    sc = scenario_from_dict(json.loads(scenario_json))
    v = load_vehicle()
    changes = json.loads(vehicle_json)
    if changes:
        v = replace(v, **changes)
    T = Terrain(sc, track=v.geometry.track)
    from hemob_mj.controllers.fixed import FixedRatio
    ctrl = FixedRatio(u) if driveline != "conventional" else None
    # the default engine (the plugin: nothing compiles; the tests' numpy reference path,
    # tests/reference_stepper.py, is what whole runs are held to)
    sim = make_simulation("auto", v, T, driveline, Protocol("speed", speed), controller=ctrl)
    res = run(v, T, driveline, Protocol("speed", speed), duration, sim=sim)
    assert res.diverged is None, res.diverged
    return sim, res


def simulate(driveline, scenario: dict, duration=10.0, speed=8.0, vehicle=None, u=1.0):
    return _cached(driveline, json.dumps(scenario, sort_keys=True), duration, speed,
                   json.dumps(vehicle or {}, sort_keys=True), u)


def window(h, t0, t1=None):
    t = h["t"]
    return (t >= t0) & (t <= (t1 if t1 is not None else t[-1]))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def rollout(env, seed, actions):
    """An episode of a Gymnasium env from ``reset(seed=seed)`` over ``actions`` (scalars),
    stopped at termination or truncation: (observations, rewards, the last info)."""
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    info = {}
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], np.float32))
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), info
