"""What steps a run (hemob_mj.engine.runner.make_simulation): ``auto``, the default, and
``plugin`` give it to the engine plugin, on any ground; ``kernel``, the numba kernel that the
plugin replaced, is refused in one line wherever it can be asked for (the CLI's --engine,
make_simulation, the Gymnasium environment's ``engine``), before anything is written."""
from __future__ import annotations

import pytest

from hemob_mj.engine.runner import KERNEL_GONE, make_simulation
from hemob_mj.engine.sim import Protocol, Simulation
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.terrain import Terrain, preset_scenario, scenario_from_dict
from hemob_mj.plugin.runs import EngineUnsupported, PluginSimulation

V = load_vehicle()
P = Protocol("speed", 4.0)


def _plane(grade: float) -> Terrain:
    """A smooth plane (no roughness, no μ variation) of ``grade`` along x."""
    sc = {"name": "p", "base": "soil", "grade": grade, "length": 60.0, "start_x": 5.0, "field": "2d",
          "roughness": False, "variation": False, "seed": 1}
    return Terrain(scenario_from_dict(sc), track=V.geometry.track)


def _soil() -> Terrain:
    return Terrain(preset_scenario("soil", seed=0, length=120.0), track=V.geometry.track)


@pytest.mark.parametrize("terrain", [_soil, lambda: _plane(0.6)], ids=["soil", "grade 60 %"])
def test_auto_gives_the_plugin_every_ground(terrain):
    sim = make_simulation("auto", V, terrain(), "optimized", P)
    assert isinstance(sim, PluginSimulation) and sim.engine == "plugin"


def test_the_public_simulation_is_the_plugins():
    assert Simulation is PluginSimulation


def test_plugin_is_taken_as_asked_and_another_name_is_refused():
    """``plugin`` steps the run; another name is a ValueError naming engine."""
    sim = make_simulation("plugin", V, _plane(0.3), "conventional", P)
    assert isinstance(sim, PluginSimulation) and sim.engine == "plugin"
    with pytest.raises(ValueError, match="engine"):
        make_simulation("gpu", V, _soil(), "conventional", P)


@pytest.mark.parametrize("engine", ["auto", "plugin"])
def test_the_tests_reference_path_is_no_run(engine, monkeypatch):
    """The Python control path (HEMOB_REFERENCE=1) is the tests' numpy reference's: no engine
    of a run steps it, and the refusal names --engine and the variable to unset."""
    monkeypatch.setenv("HEMOB_REFERENCE", "1")
    with pytest.raises(EngineUnsupported, match="--engine") as e:
        make_simulation(engine, V, _soil(), "conventional", P)
    assert "HEMOB_REFERENCE" in str(e.value) and len(str(e.value).splitlines()) == 1


def test_make_simulation_refuses_the_kernel_in_one_line():
    with pytest.raises(EngineUnsupported) as e:
        make_simulation("kernel", V, _soil(), "conventional", P)
    msg = str(e.value)
    assert msg.startswith("--engine kernel: ") and KERNEL_GONE in msg and len(msg.splitlines()) == 1
    assert "--engine plugin or auto" in msg


def test_the_environment_refuses_the_kernel_in_one_line():
    from hemob_mj.apps.env import HeptuEnv
    with pytest.raises(ValueError) as e:
        HeptuEnv(engine="kernel")
    msg = str(e.value)
    assert msg.startswith("engine: 'kernel'") and KERNEL_GONE in msg and len(msg.splitlines()) == 1


@pytest.mark.parametrize("command", [["simulate", "--terrain", "soil", "--driveline", "optimized", "--duration", "1"],
                                     ["compare", "--duration", "1"]], ids=["simulate", "compare"])
def test_the_cli_refuses_the_kernel_with_exit_2_and_writes_nothing(command, tmp_path, capsys):
    from hemob_mj.apps.cli import main
    out = tmp_path / "run"
    rc = main([*command, "--engine", "kernel", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"hemob {command[0]}: argument --engine: kernel: ") and KERNEL_GONE in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []
