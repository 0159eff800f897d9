"""The MJCF: generated files are current; the menagerie model test; MuJoCo warnings."""
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hemob_mj.mjcf.model import TOPOLOGIES, assets, scene_xml
from hemob_mj.engine.runner import make_simulation
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics.terrain import Terrain, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle

MODELS = Path(__file__).resolve().parents[1] / "models"


def test_committed_mjcf_is_generated_from_the_description():
    v = load_vehicle()
    files = dict(assets(v))
    for t in TOPOLOGIES:
        files[f"scene_{t}.xml"] = scene_xml(v, t).encode()
    for name, data in files.items():
        assert (MODELS / name).read_bytes() == data, f"models/{name} is stale: run " \
            "python -m hemob_mj.mjcf.model --write models"


@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_scene_steps_5s_under_random_commands_without_warnings(topology):
    m = mujoco.MjModel.from_xml_path(str(MODELS / f"scene_{topology}.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    rng = np.random.default_rng(0)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for i in range(int(5.0 / m.opt.timestep)):
        if i % 100 == 0:
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)
    assert np.all(d.warning.number == 0), d.warning.number
    assert np.isfinite(d.qpos).all()


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
def test_full_model_random_torque_and_steering(driveline):
    """The full simulator (tire forces included) under seeded random T_in and u commands."""
    v = load_vehicle()
    rng = np.random.default_rng(1)
    knots = rng.uniform(-1500, 2000, 11)
    sim = make_simulation("auto", v, Terrain(preset_scenario("soil", seed=2)), driveline,
                          Protocol("torque", profile=lambda t: float(np.interp(t, np.arange(11) * 0.5, knots))))
    assert sim.engine == "plugin"
    for i in range(5000):
        if driveline != "conventional" and i % 200 == 0:
            sim.u_cmd = float(rng.uniform(v.driveline.u_lock, v.driveline.u_max))
        sim.step()
    assert np.all(sim.data.warning.number == 0)
    assert np.isfinite(sim.data.qvel).all()


def _belly_tiles(sim):
    """The chassis box's BELLY_TILES geoms (mjcf.model.belly) in ``sim``'s scene."""
    from hemob_mj.mjcf.model import BELLY_TILES
    geom = lambda n: mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, n)
    return [geom("chassis_box" if i == 0 else f"chassis_box_{i}") for i in range(BELLY_TILES)]


def test_the_chassis_collision_box_is_tiles_whose_union_is_the_box():
    """mjcf.model.belly: BELLY_TILES boxes, BELLY_ROWS rows across of BELLY_TILES / BELLY_ROWS
    along x, edge to edge, of the chassis' height, tiling its length and width about the same
    centre, in the scene the default engine (the plugin) steps: their volumes add up to the
    box's and no two overlap."""
    from hemob_mj.mjcf.model import BELLY_ROWS, BELLY_TILES
    v = load_vehicle()
    sim = make_simulation("auto", v, Terrain(preset_scenario("soil", seed=0, length=80.0), track=v.geometry.track),
                          "conventional", Protocol())
    assert sim.engine == "plugin"
    m = sim.model
    tiles = _belly_tiles(sim)
    assert len(tiles) == BELLY_TILES and len(set(tiles)) == BELLY_TILES and min(tiles) >= 0
    L, W, H = v.chassis.size
    size, pos = m.geom_size[tiles], m.geom_pos[tiles]
    assert np.allclose(size[:, 2], H / 2) and np.allclose(pos[:, 2], pos[0, 2])
    assert np.isclose(np.sum(np.prod(2 * size, axis=1)), L * W * H, rtol=1e-12)       # volumes add up
    lo, hi = pos - size, pos + size
    centre = 0.5 * (lo[:, :2].min(axis=0) + hi[:, :2].max(axis=0))
    assert np.allclose(hi[:, :2].max(axis=0) - lo[:, :2].min(axis=0), [L, W], atol=1e-12)
    assert np.allclose(centre, 0.0, atol=1e-12)              # about the chassis' centre line
    nx = BELLY_TILES // BELLY_ROWS
    assert len(np.unique(np.round(pos[:, 0], 12))) == nx and len(np.unique(np.round(pos[:, 1], 12))) == BELLY_ROWS
    for a in range(len(tiles)):              # edge to edge: no two overlap in x and y at once
        for b in range(a + 1, len(tiles)):
            overlap = np.minimum(hi[a, :2], hi[b, :2]) - np.maximum(lo[a, :2], lo[b, :2])
            assert np.any(overlap <= 1e-12), (a, b, overlap)
