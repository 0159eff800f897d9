"""hemob model's keyframe is the run's start (docs/reference/commands.md, hemob model): the
vehicle placed on the terrain, and under a scenario's start_speed rolling at it, as the
Simulation's reset sets it, with the plugin's reset setting the governor's integral to the
rolling start's holding torque."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hemob_mj.engine.sim import Protocol, SimulationBase
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.terrain import Terrain, scenario_from_dict
from hemob_mj.plugin import layout
from hemob_mj.plugin.scene import write_scene


def _base(start_speed: float, drive="speed", driveline="optimized", **kw):
    v = load_vehicle(None)
    sc = scenario_from_dict({"name": "rolling", "base": "soil", "length": 80.0, "start_speed": start_speed, **kw})
    proto = Protocol("speed") if drive == "speed" else Protocol("power", power=0.0)
    return SimulationBase(v, Terrain(sc, track=v.geometry.track), driveline, proto)


def _load(tmp_path, sim, drive="speed"):
    m = mujoco.MjModel.from_xml_path(str(write_scene(sim, tmp_path / "model", drive=drive)))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    return m, d


@pytest.mark.parametrize("v0", [0.0, 5.0])
def test_the_keyframe_is_the_simulations_start_state_bit_for_bit(tmp_path, v0):
    sim = _base(v0)
    m, d = _load(tmp_path, sim)
    assert np.array_equal(d.qpos, sim.data.qpos)
    assert np.array_equal(d.qvel, sim.data.qvel)
    # rolling: the chassis at the start speed along its heading (its x axis), the wheels without slip
    fwd = sim.data.xmat[sim.chassis_body].reshape(3, 3)[:, 0]
    assert np.allclose(d.qvel[0:3], v0 * fwd, rtol=0, atol=1e-12)
    assert np.allclose(d.qvel[sim.spin_dof], v0 / np.asarray(sim.r_w, float), rtol=0, atol=1e-12)


def test_a_rolling_keyframe_starts_the_governor_at_the_holding_torque(tmp_path):
    V = 5.0
    sim = _base(V, roughness=False, variation=False)          # level ground: no grade
    m, d = _load(tmp_path, sim)
    gov = float(d.plugin_state[layout("state")["gov_i"][0]])
    # the holding torque: T_in·ω_0 = F·V, F the rolling resistance m·g·f_r and the drag ½ρ·c_dA·V²
    v = sim.v
    f_r = float(np.mean(sim.terrain.sample(sim.terrain.scenario.start_x + v.wheel_xy[:, 0], v.wheel_xy[:, 1])[5]))
    force = v.total_mass * 9.81 * f_r + 0.5 * v.aero.rho * v.aero.cda * V * V
    w0 = float(d.qvel[sim.dof_in])
    assert gov > 0.0 and math.isclose(gov * v.power_unit.governor_ki, force * V / w0, rel_tol=1e-12)


def test_a_rolling_scene_holds_its_start_speed_where_the_rest_start_launches(tmp_path):
    """Driven at its start speed, the rolling scene holds it from the first step (the driver's
    V* starts at v0, the governor at the holding torque); the same scene from rest crawls."""
    v0 = 5.0
    out = {}
    for start, folder in ((v0, "rolling"), (0.0, "rest")):
        m, d = _load(tmp_path / folder, _base(start))
        d.ctrl[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "speed")] = v0
        speeds = []
        for _ in range(1000):            # 1 s
            mujoco.mj_step(m, d)
            speeds.append(float(d.qvel[0]))
        out[folder] = np.array(speeds)
    assert np.all(np.abs(out["rolling"] - v0) < 0.1 * v0), (out["rolling"].min(), out["rolling"].max())
    assert out["rest"][-1] < 0.5 * v0
