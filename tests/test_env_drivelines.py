"""The Gymnasium environment beside the differentials real 4x4s carry (docs/drivelines.md):
the agent's HE-PTU with locked, Torsen or clutch axles (``front_axle=``, ``rear_axle=``), a
built-in driveline's run as a baseline (``driveline=``), their labels, and bad input.

Split friction on the flat (left track μ_px 0.1, right 0.8), as tests/test_differentials.py:
with open axles each axle is bound to its low-μ wheel (the low wheel spins, the high one is
left with the low one's torque); a locked rear axle turns both rear wheels at one speed and
puts the high-μ wheel's grip to use, so over the same actions the vehicle gets further.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import hemob_mj  # noqa: F401 — registers the environment
from hemob_mj.apps.env import OBS_FIELDS
from hemob_mj.physics.driveline import DrivelineConflict
from conftest import rollout

SPLIT = """name = "split-flat"
base = "asphalt"
roughness = false
variation = false
length = 200.0
[[segment]]
track = "left"
x0 = 0.0
x1 = 200.0
mu_px = 0.1
[[segment]]
track = "right"
x0 = 0.0
x1 = 200.0
mu_px = 0.8
"""
ACTIONS = list(np.linspace(0.95, 1.25, 50)) * 3          # 3 s of 20 ms periods, the same for every run


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    p = tmp_path_factory.mktemp("split") / "split.toml"
    p.write_text(SPLIT)
    return str(p)


def episode(terrain, seed=0, actions=ACTIONS, **kw):
    return rollout(gym.make("hemob/HEPTU-v0", terrain=terrain, duration=3.0, reward="progress", **kw),
                   seed, actions)


def vehicle_file(tmp_path, body: str, name: str = "v") -> str:
    f = tmp_path / f"{name}.toml"
    f.write_text(f'name = "v"\nbase = "hemob-4x4"\n[driveline]\n{body}\n')
    return str(f)


def test_a_locked_rear_gets_the_agent_further_on_split_friction(split):
    o_open, r_open, i_open = episode(split)
    o_lock, r_lock, i_lock = episode(split, rear_axle="locked")
    assert i_open["driveline"] == "agent" and i_lock["driveline"] == "agent+locked-rear"
    assert i_open["t"] == pytest.approx(3.0) and i_lock["t"] == pytest.approx(3.0)
    rl, rr = OBS_FIELDS.index("omega_RL"), OBS_FIELDS.index("omega_RR")
    late = slice(len(o_lock) // 2, None)
    # open: the μ 0.1 rear wheel runs away from its partner; locked: one speed (the weld's residual)
    assert np.all(o_open[late, rl] - o_open[late, rr] > 5.0)
    assert np.all(np.abs(o_lock[late, rl] - o_lock[late, rr]) < 1e-3)
    # the high wheel's grip put to use: beyond what the open rear gives (as test_differentials' runs)
    assert r_lock.sum() > 1.5 * r_open.sum() > 0
    assert i_lock["min_wmi"] > i_open["min_wmi"]


def test_the_vehicle_files_axles_are_the_keywords_axles(split, tmp_path):
    """rear_axle= is the vehicle file's key: the same run, state for state."""
    a = episode(split, rear_axle="torsen", actions=ACTIONS[:25])
    b = episode(split, vehicle=vehicle_file(tmp_path, 'rear_axle = "torsen"'), actions=ACTIONS[:25])
    c = episode(split, vehicle=vehicle_file(tmp_path, 'rear_axle = "torsen"'), rear_axle="torsen",
                actions=ACTIONS[:25])
    assert a[2]["driveline"] == b[2]["driveline"] == c[2]["driveline"] == "agent+torsen-rear"
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[0], c[0])


def test_a_builtin_driveline_is_a_baseline_that_ignores_the_action():
    # held at u = 1 the agent is the non-optimized run (test_env): so is driveline="non-optimized",
    # whatever the action
    agent = episode("soil", seed=5, actions=[1.0] * 25)
    base = episode("soil", seed=5, actions=list(np.linspace(0.95, 1.25, 25)), driveline="non-optimized")
    assert base[2]["driveline"] == "non-optimized"
    assert np.array_equal(agent[0], base[0]) and np.array_equal(agent[1], base[1])
    lsd = episode("soil", seed=5, actions=[1.0] * 5, driveline="lsd")
    assert lsd[2]["driveline"] == "lsd"
    env = gym.make("hemob/HEPTU-v0", driveline="optimized", rear_axle="clutch", duration=1.0)
    assert env.reset(seed=0)[1]["driveline"] == "optimized+clutch-rear"


@pytest.mark.parametrize("kw, field", [
    ({"driveline": "spool"}, "driveline"),
    ({"driveline": "agent+locked-rear"}, "driveline"),
    ({"rear_axle": "spool"}, "rear_axle"),
    ({"front_axle": "vectoring"}, "front_axle"),
    ({"front_axle": "heptu"}, "front_axle"),
    ({"rear_axle": 1}, "rear_axle"),
    ({"driveline": "torsen", "rear_axle": "locked"}, "rear_axle")])
def test_bad_names_raise_a_value_error_naming_the_argument(kw, field):
    with pytest.raises(ValueError, match=rf"^{field}: "):
        gym.make("hemob/HEPTU-v0", **kw)


def test_a_contradiction_with_the_vehicle_file_is_the_clis_error(tmp_path, capsys):
    from hemob_mj.apps.cli import main
    locked = vehicle_file(tmp_path, 'center = "locked"\nrear_axle = "locked"')
    with pytest.raises(DrivelineConflict) as e:          # part-time: a locked center, open axles
        gym.make("hemob/HEPTU-v0", driveline="part-time", vehicle=locked)
    assert main(["simulate", "--driveline", "part-time", "--terrain", "asphalt", "--vehicle", locked,
                 "--check", "--out", str(tmp_path / "o")]) == 2
    cli = capsys.readouterr().err.strip()
    assert str(e.value).startswith("driveline.rear_axle: ") and cli.endswith(str(e.value)), cli
    rear = vehicle_file(tmp_path, 'rear_axle = "locked"', "rear")
    with pytest.raises(DrivelineConflict, match=r"^driveline\.rear_axle: .*'locked'.*'torsen'"):
        gym.make("hemob/HEPTU-v0", vehicle=rear, rear_axle="torsen")
    with pytest.raises(DrivelineConflict, match=r"^driveline\.center: "):     # the agent is the HE-PTU
        gym.make("hemob/HEPTU-v0", vehicle=locked)
