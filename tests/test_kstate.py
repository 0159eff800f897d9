"""A run's named arrays (hemob_mj.engine.kstate): one field list per array, offsets and
structured views from it, and controllers that declare that the compiled control instant
(the engine plugin's) runs them."""
from __future__ import annotations

import numpy as np
import pytest

from hemob_mj import kstate
from hemob_mj.engine import kstate as K
from hemob_mj.controllers.adaptive import AdaptiveHEPTU
from hemob_mj.controllers.optimizing import OptimizingHEPTU
from hemob_mj.engine.runner import make_simulation
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics.terrain import Terrain, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle

V = load_vehicle()
T = Terrain(preset_scenario("soil", seed=0))


@pytest.mark.parametrize("layout", kstate.LAYOUTS, ids=lambda L: L.prefix)
def test_fields_tile_the_array_and_the_dtype_has_their_offsets(layout):
    covered = np.zeros(layout.size, dtype=int)
    for name, n, _doc in layout.fields:
        o = layout.offsets[name]
        covered[o:o + n] += 1
        assert getattr(K, f"{layout.prefix}{name.upper()}") == o      # the module's constant
        assert layout.dtype.fields[name][1] == o * layout.base.itemsize
    assert np.all(covered == 1)
    assert getattr(K, f"{layout.prefix}SIZE") == layout.size == layout.dtype.itemsize // layout.base.itemsize


def test_a_view_reads_and_writes_the_flat_array_by_name():
    P = kstate.PARAMS.zeros(3)
    p = kstate.PARAMS.view(P)
    p.dt, p.rw = 1e-3, [0.1, 0.2, 0.3, 0.4]
    p.soil_seg[4:8] = 7.0
    assert P[K.P_DT] == 1e-3 and list(P[K.P_RW:K.P_RW + 4]) == [0.1, 0.2, 0.3, 0.4]
    assert np.all(P[K.P_SOIL_SEG + 4:K.P_SOIL_SEG + 8] == 7.0) and P[K.P_SOIL_SEG + 3] == 0.0
    assert kstate.PARAMS.names(K.P_RW + 2) == "rw[2]"
    with pytest.raises(ValueError, match="P_"):
        kstate.PARAMS.view(np.zeros(3))


def test_a_plugin_runs_arrays_read_by_name():
    sim = make_simulation("auto", V, T, "adaptive", Protocol("speed", 8.0))
    assert sim.engine == "plugin"
    sim.run_steps(200)
    p, s, o = (L.view(a) for L, a in ((kstate.PARAMS, sim._kP), (kstate.STATE, sim._kS), (kstate.OUTPUTS, sim._kO)))
    assert p.dt == sim.dt and list(p.rw) == list(sim.r_w) and p.kctrl == K.KCTRL_ADAPTIVE
    assert s.steps == sim.step_count == 200
    assert np.array_equal(s.slip, sim.slip) and o.eta == sim.indices()["eta_vmp"]


def test_only_a_class_that_declares_it_runs_in_the_compiled_control_instant():
    """A subclass inherits the class's code, not its declaration: the compiled control
    instant, which runs the declared class's operations, leaves it to Python."""
    class Tuned(OptimizingHEPTU):
        def choose(self, w, f_demand):
            return 1.0, {}

    class Declared(AdaptiveHEPTU):
        runs_in_kernel = "adaptive"

    for cls, compiled in ((OptimizingHEPTU, True), (Tuned, False), (Declared, True)):
        sim = make_simulation("auto", V, T, "optimized", Protocol("speed", 8.0), controller=cls(V))
        assert sim.engine == "plugin"
        sim.run_steps(1)
        assert bool(sim.instants_compiled) is compiled, cls
