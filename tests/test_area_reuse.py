"""A map's runs share the worker's compiled scenes (hemob_mj.engine.models): the model a
run gets equals the one compiled afresh, and every run is the same bit for bit, in any
order of the runs before it."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hemob_mj.engine.binding import scene_model
from hemob_mj.engine.models import ModelCache
from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.driveline import resolve_layout
from hemob_mj.physics.terrain import Terrain, scenario_from_dict

V = load_vehicle(None)
#: the compiler's bounding box of the whole scene: read by the viewer's default camera only
VIEW_ONLY = {"stat.center", "stat.extent"}
TIMING = ("wall_time", "steps_per_second")


def _plane(seed, grade, side, base="soil", **kw):
    return {"name": "p", "base": base, "grade": grade, "length": 50.0, "start_x": 5.0, "side_slope": side,
            "field": "2d", "start_speed": 4.0, "seed": seed, **kw}


def _fields(m) -> dict:
    out = {k: np.array(getattr(m, k)) for k in dir(m)
           if not k.startswith("_") and isinstance(getattr(m, k, None), np.ndarray)}
    for sub in ("opt", "stat"):
        o = getattr(m, sub)
        for k in dir(o):
            if not k.startswith("_") and isinstance(getattr(o, k), (int, float, np.ndarray)):
                out[f"{sub}.{k}"] = np.array(getattr(o, k))
    return out


def _differ(a, b) -> set:
    fa, fb = _fields(a), _fields(b)
    assert fa.keys() == fb.keys()
    return {k for k in fa if fa[k].shape != fb[k].shape or not np.array_equal(fa[k], fb[k], equal_nan=True)}


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "torsen"])
def test_a_shared_scene_with_another_terrain_equals_the_scene_compiled_for_it(driveline):
    """After scenes of other terrains on the same grid (other heights, heights' ranges and
    lowest points), the copy with this terrain written in equals this terrain's own
    compile in every field the simulation reads; a 1-D course is another grid, another scene."""
    layout, _ = resolve_layout(driveline, V.driveline)
    cache = ModelCache()
    terrains = [Terrain(scenario_from_dict(_plane(s, g, side)), track=V.geometry.track)
                for s, g, side in ((1, 0.1, 0.0), (2, 0.45, 0.3), (3, -0.3, 0.1))]
    terrains.append(Terrain(scenario_from_dict({"name": "c", "base": "meadow", "length": 60.0, "grade": 0.2,
                                                "seed": 4}), track=V.geometry.track))
    for T in terrains + terrains[:2]:
        fresh = scene_model(V, T, layout.topology, layout=layout)
        shared = cache.model(V, T, layout.topology, layout)
        assert _differ(shared, fresh) <= VIEW_ONLY, (driveline, _differ(shared, fresh) - VIEW_ONLY)
    assert (cache.misses, cache.hits) == (2, 4)         # one scene per grid: the planes' and the course's
    # not vacuous: the planes' scenes differ where their terrains do (the heights' ranges,
    # and what MuJoCo derives from them: the geoms' bounds, the world's bounding volumes)
    a, b = (cache.model(V, T, layout.topology, layout) for T in terrains[:2])
    assert {"hfield_size", "hfield_data", "geom_pos", "geom_size", "geom_aabb", "geom_rbound",
            "bvh_aabb"} <= _differ(a, b)


def _result(sim_args, models, engine="auto"):
    sc, d, dur = sim_args
    T = Terrain(scenario_from_dict(sc), track=V.geometry.track)
    prot = Protocol("speed", 4.0)
    sim = make_simulation(engine, V, T, d, prot, models=models)
    res = run(V, T, d, prot, dur, sim=sim, goal=30.0, stop_when_immobilized=True, seed=sc["seed"])
    assert res.diverged is None and res.failed is None
    return res, sim


@pytest.mark.slow
def test_runs_on_shared_scenes_are_the_runs_on_fresh_ones_bit_for_bit_in_any_order():
    """Four runs (two drivelines, grades, side slopes, seeds, one beyond the traction limit
    that stops immobilized) on fresh scenes, then on one shared cache in two orders: every
    summary field (but the wall time's) and every logged column identical."""
    runs = [(_plane(1, 0.1, 0.0), "conventional", 4.0), (_plane(2, 0.2, 0.2), "non-optimized", 4.0),
            (_plane(3, 0.55, 0.0), "conventional", 8.0), (_plane(1, -0.2, 0.1), "non-optimized", 3.0)]
    fresh = [_result(r, None)[0] for r in runs]
    assert any(f.stopped_immobilized for f in fresh) and not all(f.stopped_immobilized for f in fresh)
    for order in ([2, 0, 3, 1], [1, 3, 1, 0, 2]):
        cache = ModelCache()
        for i in order:
            res, sim = _result(runs[i], cache)
            a, b = dict(res.summary), dict(fresh[i].summary)
            for k in TIMING:
                a.pop(k), b.pop(k)
            assert a == b, (i, {k: (a[k], b.get(k)) for k in a if a[k] != b.get(k)})
            assert res.time_to_goal == fresh[i].time_to_goal and len(res.history) == len(fresh[i].history)
            ra, rb = res.history.rows, fresh[i].history.rows
            assert ra.keys() == rb.keys()
            for k in ra:
                if k == "diag":
                    assert ra[k] == rb[k]
                    continue
                ha, hb = (np.array([np.nan if x is None else x for x in r[k]], float) for r in (ra, rb))
                assert np.array_equal(ha, hb, equal_nan=True), (i, k)
        assert cache.misses == 2 and sim.model is not None       # a scene per topology of the two drivelines


def test_a_sweep_task_shares_its_workers_scenes_and_gives_the_fresh_runs_result():
    from hemob_mj.apps import sweep
    sc = _plane(5, 0.15, 0.1)
    task = {"key": "k", "scenario": {k: v for k, v in sc.items() if k != "seed"}, "driveline": "non-optimized",
            "seed": 5, "protocol": "speed", "speed": 4.0, "power": 0.0, "duration": 4.0, "goal": 30.0,
            "vehicle": None, "controller": None, "log_dir": None}
    first, again = sweep.run_task(task), sweep.run_task(task)
    assert sweep._MODELS.hits >= 1
    res, _ = _result((sc, "non-optimized", 4.0), None)      # as a sweep's runs (auto: the plugin)
    assert first["summary"]["engine"] == "plugin"
    for r in (first, again):
        s = dict(r["summary"])
        want = dict(res.summary)
        want.pop("time_to_goal", None)
        for k in TIMING:
            s.pop(k), want.pop(k)
        assert r["status"] == "ok" and s == want


def test_direct_runs_over_a_dem_share_scenes_per_heading_and_equal_fresh_ones(tmp_path):
    """hemob area's direct runs (the DEM under a unit, a route across it): units of the same
    heading share a scene; the copy equals the unit's own compile."""
    from hemob_mj.apps.area import load_area_spec
    from hemob_mj.apps.area_direct import direct_scenario
    x = np.arange(40) * 10.0
    X, Y = np.meshgrid(x, x[::-1])
    np.save(tmp_path / "dem.npy", 100.0 + 0.1 * X + 0.05 * Y + 3.0 * np.sin(X / 37.0) * np.cos(Y / 23.0))
    (tmp_path / "a.toml").write_text('name = "d"\ndem = "dem.npy"\ncell = 10.0\n[units]\nsize = 50.0\n')
    spec = load_area_spec(tmp_path / "a.toml")
    cache = ModelCache()
    for centre, heading in (((150.0, 150.0), 0.0), ((250.0, 200.0), 0.0), ((200.0, 150.0), 2.0)):
        T = Terrain(scenario_from_dict({**direct_scenario(spec, {"base": "soil"}, centre, heading), "seed": 1}),
                    track=V.geometry.track)
        fresh = scene_model(V, T, "heptu")
        assert _differ(cache.model(V, T, "heptu"), fresh) <= VIEW_ONLY
    assert (cache.misses, cache.hits) == (2, 1)
