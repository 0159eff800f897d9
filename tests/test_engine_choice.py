"""What steps a run (hemob_mj.engine.runner.make_simulation): ``auto``, the default, gives it
to the engine plugin, on any ground, and to the kernel only what only the kernel runs (the
tests' reference path), with a note that says why; ``plugin`` and ``kernel`` take it as
asked."""
from __future__ import annotations

import pytest

from hemob_mj.engine.runner import make_simulation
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
    assert isinstance(sim, PluginSimulation) and sim.engine == "plugin" and sim.engine_note is None


@pytest.mark.kernel
def test_auto_gives_the_kernel_the_reference_path_with_a_note(monkeypatch):
    """The tests' reference path (HEMOB_REFERENCE=1) runs on the kernel only: auto gives it the
    run and says why; --engine plugin refuses it naming --engine."""
    monkeypatch.setenv("HEMOB_REFERENCE", "1")
    sim = make_simulation("auto", V, _soil(), "conventional", P)
    assert type(sim) is Simulation and sim.engine == "kernel"
    assert sim.engine_note.startswith("the kernel steps this run: ") and "HEMOB_REFERENCE=1" in sim.engine_note
    with pytest.raises(EngineUnsupported, match="--engine"):
        make_simulation("plugin", V, _soil(), "conventional", P)


def test_plugin_is_taken_as_asked_and_another_name_is_refused():
    """``plugin`` steps the run; another name is a ValueError naming engine."""
    assert make_simulation("plugin", V, _plane(0.3), "conventional", P).engine == "plugin"
    with pytest.raises(ValueError, match="engine"):
        make_simulation("gpu", V, _soil(), "conventional", P)


@pytest.mark.kernel
def test_kernel_is_taken_as_asked():
    """``kernel`` steps the preset without a note."""
    k = make_simulation("kernel", V, _soil(), "conventional", P)
    assert type(k) is Simulation and k.engine == "kernel" and k.engine_note is None


def _refuse_mjabi(monkeypatch):
    """Every function of engine.mjabi raising where called."""
    import inspect

    from hemob_mj.engine import mjabi

    def refuse(*a, **k):
        raise AssertionError("engine.mjabi called")
    for name, fn in inspect.getmembers(mjabi, inspect.isfunction):
        if fn.__module__ == mjabi.__name__:
            monkeypatch.setattr(mjabi, name, refuse)


def test_a_plugin_run_reads_no_mujoco_struct_by_address(monkeypatch, tmp_path):
    """A plugin run, start to summary, calls nothing of engine.mjabi (no ctypes into
    libmujoco, no offsets found by scanning mjModel/mjData): every one of its functions
    raising, the run completes. Where numba is not installed, mjabi (numba code) cannot even
    be imported: the run completes without it."""
    import sys

    from hemob_mj.engine.runner import run
    from hemob_mj.jitcache import numba_module
    if numba_module() is not None:
        _refuse_mjabi(monkeypatch)
    res = run(V, _soil(), "optimized", P, 0.5, out_dir=tmp_path / "p", engine="plugin")
    assert res.summary["engine"] == "plugin" and (tmp_path / "p" / "summary.json").is_file()
    if numba_module() is None:
        assert sys.modules.get("hemob_mj.engine.mjabi") is None


@pytest.mark.kernel
def test_the_kernel_cannot_start_without_mjabi(monkeypatch):
    """The kernel, under the same patch as the plugin run above, cannot start: the patch
    does reach what reads MuJoCo's structs by address."""
    _refuse_mjabi(monkeypatch)
    with pytest.raises(AssertionError, match="mjabi"):
        make_simulation("kernel", V, _soil(), "optimized", P)
