"""Step cost of hemob against bare MuJoCo, as ratios measured in one run.

Every run steps the engine plugin (hemob_mj.plugin.runs.PluginSimulation: MuJoCo's
``mj_step`` on the plugin scene, Python between its stretches). Prints µs per physics step for
  floor       bare ``mj_step`` of ``models/scene_<topology>.xml`` with contacts disabled
              (vehicle dynamics and gear constraints only), stepped in C (``nstep``) from its
              keyframe; and the same from the driving state (the plugin's tire, drag and steer
              forces of that state frozen in qfrc_applied, 100 steps at a time)
  same        the floor at the MuJoCo settings the simulation steps with (islands off,
              mjDSBL_ISLAND; the mujoco bindings' stage timers left on, as the runs have them),
              from the keyframe (×same) and from the driving state (×driving)
  bare model  the scene a simulation starts from without the plugin (binding.scene_model: its
              300 m heightfield), driving state, the plugin's forces frozen, contacts on (and
              off), stepped in C
  mj_step     the plugin scene's own ``mj_step(nstep)`` (the plugin's tire, terrain, power unit,
              driver and built-in controller in C), from the driving state: what the run loop
              cannot cost less than
  no log      hemob_mj.engine.runner.run of a prepared Simulation without a log (as a sweep runs)
  run loop    hemob_mj.engine.runner.run of a prepared Simulation with MCAP logging at 100 Hz (all
              topics), as ``hemob simulate`` steps: its cost per step, from runs of ``--seconds``
              and twice that (the difference of the two over the difference of their steps), and
              its cost once per run (opening the log, the terrain's Foxglove scene, closing:
              the rest of the shorter run), as a per-step figure depends on how long a run is;
              ×mj_step: the loop against its own scene's mj_step
  reference   the tests' numpy reference path's run loop (tests/reference_stepper.py, in a source
              tree; one driveline, for the speed-up)
for each driveline, with ratios to the floor and the real-time factor. Each figure is the
minimum of ``--repeat`` interleaved measurements (the machines are shared and noisy).

    python scripts/benchmark.py [--seconds 10] [--terrain soil] [--repeat 3] [--one-cpu]
                                [--drivelines conventional,part-time,torsen,...]
    python scripts/benchmark.py --terrain-suite [--seconds 3] [--repeat 2]
    python scripts/benchmark.py --soil [--seconds 3] [--repeat 2]
    python scripts/benchmark.py --cone [--seconds 3] [--repeat 3] [--drivelines conventional,non-optimized]
    python scripts/benchmark.py --plugin [--seconds 2] [--repeat 3]
    python scripts/benchmark.py --engine [--seconds 5] [--repeat 3]

``--terrain-suite``: the run loop's cost per step on grades 0.10, 0.25, 0.50, a 0.30 side
slope, 2D rough terrain and a DEM, for each driveline, as ratios to the flat course.

``--soil``: the same on the Bekker–Wong law (issue 23: it should cost ≤ 1.2x Eq. 15 per
step): the `soil` course (Eq. 15), the same course with ``[soil]`` LETE sand, and with LETE
sand set by a patch over the whole course (the soil map read at each wheel), as ratios to Eq. 15.

``--cone``: the run loop without a log on Eq. 15, on the cone-index law (issue 33: it should
cost ≤ 1.1x Eq. 15 per step) and on LETE sand (Bekker–Wong), as ratios to Eq. 15, and the
plugin scene's own mj_step from each run's end.

``--plugin``: the plugin scene's own ``mj_step(nstep)`` from a driving state (power protocol,
soil, past the ramp), with contacts on (as the runs step it) and off, and PluginSimulation's
run_rows blocks from the same state, each against the floor from that state: µs per step
and the ratios ×floor. (Before the kernel was removed this suite held the plugin's mj_step to
the kernel's step; the floor is now what it is held to.)

``--engine``: ``hemob simulate``'s run loop with MCAP (one run of ``--seconds`` each from a
prepared simulation, its once-a-run costs included, the speed protocol on ``--terrain``) against
its own scene's ``mj_step(nstep)`` from the run's end (what the loop cannot cost less than:
the rest is its Python, at the control instants and the log rows) and the floor from the
same state, for each of ``--drivelines`` (ENGINE_DRIVELINES: the built-in optimized and
adaptive controllers and the vectoring law run inside the plugin): µs per step and ratios,
min of ``--repeat``. (Before the kernel was removed, this compared ``--engine kernel`` with
``--engine plugin``; the flag keeps its name.)

``--one-cpu`` pins the process to one CPU first (as ``taskset -c N``; every suite): the log is
then written inline, not by a writer thread beside the stepping, as a run gets it where every
core steps a run of its own (``hemob compare``, a sweep with a worker a core).
"""
from __future__ import annotations

import argparse
import copy
import math
import os
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from hemob_mj.mjcf.model import compile_scene
from hemob_mj.engine.runner import run
from hemob_mj.engine.sim import Protocol, Simulation, scene_model
from hemob_mj.physics.terrain import Terrain, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle

DRIVELINES = ("conventional", "non-optimized", "optimized", "adaptive")
# the drivelines the plugin runs (the built-in controllers and the vectoring law in the plugin)
ENGINE_DRIVELINES = ("conventional", "non-optimized", "part-time", "locked", "torsen", "lsd",
                     "optimized", "adaptive", "vectoring")

CONTACT = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
SAME = int(mujoco.mjtDisableBit.mjDSBL_ISLAND)      # as the plugin scene steps (runs._plugin_init)


def _reference_simulation():
    """The tests' numpy reference Simulation (tests/reference_stepper.py) of a source tree,
    or None where the tests are not beside this script."""
    import sys
    tests = Path(__file__).resolve().parent.parent / "tests"
    if not (tests / "reference_stepper.py").is_file():
        return None
    sys.path.insert(0, str(tests))
    from reference_stepper import ReferenceSimulation
    return ReferenceSimulation


def cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def per_step(fn, n):
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) / n


def plugin_blocks(sim, n: int):
    """``n`` steps of ``sim`` as the run loop steps it, no log: PluginSimulation.run_rows in
    whole 0.5 s blocks, the control instants and the rows' fill included (a callable for
    :func:`per_step`)."""
    sim.begin_rows(None, float("inf"), False, 0)
    buf = np.empty((50, sim.row_cols["width"]))

    def blocks():
        done = 0
        while done < n:
            s0 = sim.step_count
            sim.run_rows(n - done, buf)
            done += sim.step_count - s0
    return blocks


def plugin_mj_step(sim, n: int, flags: int = 0):
    """``n`` steps of the plugin scene's own ``mj_step(nstep)`` from ``sim``'s state, on copies
    of its model (``flags`` disabled besides) and data, so that ``sim`` is left as it was (a
    callable for :func:`per_step`)."""
    m = copy.copy(sim.plugin_model)
    m.opt.disableflags |= flags
    d = copy.copy(sim.data)
    return lambda: mujoco.mj_step(m, d, nstep=n)


def frozen_steps(m, sim):
    """20 × 100 plain mj_steps of model ``m`` (a scene without the plugin) from ``sim``'s
    state, the forces of that state frozen: its controls copied by actuator name, and what
    the plugin adds (the tires', the drag, the power unit's and the steer servos' forces, in
    its passive stage) in qfrc_applied, so that ``m``'s passive, actuator and applied forces
    at that state sum to the plugin scene's passive and actuator forces. (Over a longer
    stretch the frozen forces lift the vehicle and real contacts appear.) 2000 steps."""
    pm, pd = sim.plugin_model, copy.copy(sim.data)
    assert m.nq == pm.nq and m.nv == pm.nv, "the scene has the plugin scene's joints"
    mujoco.mj_forward(pm, pd)
    names = {pm.actuator(i).name: i for i in range(pm.nu)}
    ctrl = np.zeros(m.nu)
    for i in range(m.nu):
        j = names.get(m.actuator(i).name)
        if j is not None:
            ctrl[i] = pd.ctrl[j]
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = pd.qpos, pd.qvel, ctrl
    mujoco.mj_forward(m, d)
    qfrc = (pd.qfrc_passive + pd.qfrc_actuator) - (d.qfrc_passive + d.qfrc_actuator)

    def steps():
        for _ in range(20):
            d.qpos[:], d.qvel[:], d.ctrl[:], d.qfrc_applied[:] = pd.qpos, pd.qvel, ctrl, qfrc
            d.time = pd.time
            mujoco.mj_step(m, d, nstep=100)
    return steps


def floor_driving(v, sim) -> float:
    """The floor from ``sim``'s driving state (seconds a step): :func:`frozen_steps` of the
    topology's scene file, contacts disabled."""
    m = compile_scene(v, sim.topology, layout=sim.layout)
    m.opt.disableflags |= CONTACT
    return per_step(frozen_steps(m, sim), 2000)


def terrain_cases(tmp: Path) -> dict:
    """The terrain suite (issue 20): scenario tables of each case, every one a 300 m soil
    course with its roughness, drops and μ field; a DEM case reads a synthetic smooth relief
    (0.5 m hills every ~120 m, 5 m cells) written into ``tmp``."""
    xc = (np.arange(80) + 0.5) * 5.0
    yc = (np.arange(12) + 0.5) * 5.0
    np.save(tmp / "hills.npy", (0.5 * np.sin(xc[None, :] / 20.0) * np.cos(yc[:, None] / 15.0))[::-1])
    base = {"name": "suite", "base": "soil", "length": 300.0}
    return {"flat": base, "grade 0.10": {**base, "grade": 0.10}, "grade 0.25": {**base, "grade": 0.25},
            "grade 0.50": {**base, "grade": 0.50}, "side 0.30": {**base, "side_slope": 0.30},
            "2d rough": {**base, "field": "2d"},
            "dem": {**base, "width": 12.0, "terrain": {"dem": str(tmp / "hills.npy"), "cell": 5.0,
                                                        "origin": [50.0, 30.0]}}}


def soil_cases() -> dict:
    """The soil cases (issue 23): the 300 m `soil` course on Eq. 15, on ``[soil]`` LETE sand,
    and with LETE sand set by a patch covering it (the law read from the terrain's soil map)."""
    base = {"name": "soil-suite", "base": "soil", "length": 300.0}
    whole = {"shape": "rectangle", "x0": -1.0, "x1": 301.0, "y0": -7.0, "y1": 7.0, "soil": "lete-sand"}
    return {"eq15": base, "lete-sand": {**base, "soil": {"law": "bekker-wong", "preset": "lete-sand"}},
            "lete patch": {**base, "patch": [whole]}}


def terrain_suite(seconds: float, repeat: int, drivelines, soil: bool = False) -> None:
    """µs per step of the run loop without a log (as a sweep steps it) on each terrain of
    :func:`terrain_cases` (``soil``: of :func:`soil_cases`), each of ``drivelines``, as ratios
    to the first case's, measured interleaved in one run (the minimum of ``repeat``)."""
    from hemob_mj.physics.terrain import scenario_from_dict
    v = load_vehicle()
    with tempfile.TemporaryDirectory() as tmp:
        cases = {k: Terrain(scenario_from_dict(c), track=v.geometry.track)
                 for k, c in (soil_cases() if soil else terrain_cases(Path(tmp))).items()}
    first = next(iter(cases))
    best: dict = {}
    for _ in range(repeat):
        for dl in drivelines:
            for name, T in cases.items():
                sim = Simulation(v, T, dl, Protocol("speed", 5.0))
                t0 = time.perf_counter()
                run(v, T, dl, Protocol("speed", 5.0), seconds, sim=sim)
                us = (time.perf_counter() - t0) / sim.step_count * 1e6
                best[dl, name] = min(best.get((dl, name), math.inf), us)
    print(f"{'soil' if soil else 'terrain'} suite: run loop without a log, µs/step (×{first}), {seconds:g} s "
          f"at V* = 5 m/s, min of {repeat}, {cpus()} CPU(s)")
    print("  " + f"{'driveline':14s}" + "".join(f"{n:>18s}" for n in cases))
    for dl in drivelines:
        flat = best[dl, first]
        print("  " + f"{dl:14s}" + "".join(f"{best[dl, n]:9.2f} ({best[dl, n] / flat:4.2f}x)" for n in cases))


def cone_suite(seconds: float, repeat: int, drivelines) -> None:
    """µs per step of the run loop without a log (``--cone``, issue 33: the cone-index law
    should cost ≤ 1.1x an Eq. 15 step): the flat 300 m `soil` course on Eq. 15, on ``[soil]``
    cone-index CI 500 kPa, and on LETE sand (Bekker–Wong), as ratios to Eq. 15, and the plugin
    scene's own mj_step from each run's end, measured interleaved in one run (the minimum of
    ``repeat``)."""
    from hemob_mj.physics.terrain import scenario_from_dict
    v = load_vehicle()
    base = {"name": "cone-suite", "base": "soil", "length": 300.0}
    cases = {"eq15": base, "cone-index": {**base, "soil": {"law": "cone-index", "ci": 500.0}},
             "lete-sand": {**base, "soil": {"law": "bekker-wong", "preset": "lete-sand"}}}
    cases = {k: Terrain(scenario_from_dict(c), track=v.geometry.track) for k, c in cases.items()}
    p = Protocol("speed", 5.0)
    n = int(round(seconds / v.sim.timestep))
    best: dict = {}
    for _ in range(repeat):
        for dl in drivelines:
            for name, T in cases.items():
                sim = Simulation(v, T, dl, p)
                t0 = time.perf_counter()
                run(v, T, dl, p, seconds, sim=sim)
                us = (time.perf_counter() - t0) / sim.step_count * 1e6
                best[dl, name] = min(best.get((dl, name), math.inf), us)
                # then mj_step alone on the plugin scene, under way (its built-in driver drives)
                us = per_step(plugin_mj_step(sim, n), n) * 1e6
                best[dl, name, "mj"] = min(best.get((dl, name, "mj"), math.inf), us)
    print(f"cone-index suite: µs/step (×eq15), {seconds:g} s at V* = 5 m/s, min of {repeat}, {cpus()} CPU(s); "
          f"the run loop without a log, and the plugin scene's mj_step(nstep) alone from the run's end")
    print("  " + f"{'driveline':14s} {'':8s}" + "".join(f"{n:>18s}" for n in cases))
    for dl in drivelines:
        for key, what in ((), "run loop"), (("mj",), "mj_step"):
            ref = best[(dl, "eq15", *key)]
            print("  " + f"{dl:14s} {what:8s}" + "".join(f"{best[(dl, n, *key)]:9.2f} ({best[(dl, n, *key)] / ref:4.2f}x)"
                                                       for n in cases))


def plugin_suite(seconds: float, repeat: int, drivelines) -> None:
    """µs per step from one driving state (``--plugin``): the plugin scene's own mj_step with
    contacts on and off, PluginSimulation's run_rows blocks, and the floor."""
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=0))
    dt = v.sim.timestep
    n = int(round(seconds / dt))
    res: dict[str, list[float]] = {}
    add = lambda k, x: res.setdefault(k, []).append(x)
    for _ in range(repeat):
        for dl in drivelines:
            sim = Simulation(v, T, dl, Protocol("power", power=0.5 * v.power_unit.power_max))
            sim.run_steps(int(round(4.0 / dt)))                         # under way, past the ramp
            add(f"floor/{dl}", floor_driving(v, sim))
            add(f"plugin/{dl}", per_step(plugin_mj_step(sim, n), n))
            add(f"plugin-nocontact/{dl}", per_step(plugin_mj_step(sim, n, CONTACT), n))
            add(f"blocks/{dl}", per_step(plugin_blocks(sim, n), n))     # last: it moves sim on
    best = {k: min(x) * 1e6 for k, x in res.items()}
    print(f"hemob plugin benchmark: soil, power protocol, from 4 s under way, {n} steps of {dt * 1e3:g} ms "
          f"per case, min of {repeat}, {cpus()} CPU(s); the floor: bare mj_step of the scene, no contacts, "
          f"the plugin's forces frozen")
    print(f"  {'driveline':14s} {'floor µs':>8s} {'mj_step µs':>10s} {'×floor':>7s} "
          f"{'no-contact µs':>13s} {'×floor':>7s} {'run_rows µs':>11s} {'×floor':>7s} {'×mj_step':>8s}")
    for dl in drivelines:
        f, p, q, b = (best[f"{x}/{dl}"] for x in ("floor", "plugin", "plugin-nocontact", "blocks"))
        print(f"  {dl:14s} {f:8.2f} {p:10.2f} {p / f:7.2f} {q:13.2f} {q / f:7.2f} {b:11.2f} {b / f:7.2f} {b / p:8.2f}")


def engine_suite(seconds: float, terrain: str, repeat: int, drivelines) -> None:
    """µs per step of the run loop with MCAP against its own scene's mj_step and the floor
    (``--engine``)."""
    v = load_vehicle()
    T = Terrain(preset_scenario(terrain, seed=0))
    p = Protocol("speed", 8.0)
    n = int(round(seconds / v.sim.timestep))
    with tempfile.TemporaryDirectory() as tmp:      # first-call costs (the plugin library, the log)
        run(v, T, "non-optimized", p, 0.3, out_dir=Path(tmp), sim=Simulation(v, T, "non-optimized", p))
    res: dict[str, list[float]] = {}
    add = lambda k, x: res.setdefault(k, []).append(x)
    for _ in range(repeat):
        for dl in drivelines:
            ready = Simulation(v, T, dl, p)
            with tempfile.TemporaryDirectory() as tmp:
                add(f"loop/{dl}", per_step(lambda: run(v, T, dl, p, seconds, out_dir=Path(tmp), sim=ready), n))
            # from the run's end: the floor, and the plugin scene's own mj_step (the loop's least)
            add(f"floor/{dl}", floor_driving(v, ready))
            add(f"mj/{dl}", per_step(plugin_mj_step(ready, n), n))
    best = {k: min(x) * 1e6 for k, x in res.items()}
    print(f"hemob engine benchmark: simulate's run loop with MCAP, {terrain}, speed protocol, one run of "
          f"{n} steps each, min of {repeat}, {cpus()} CPU(s); the floor: bare mj_step of the scene, no contacts, "
          f"from the run's end; 'mj_step': the plugin scene's own, nstep from the run's end")
    print(f"  {'driveline':14s} {'floor µs':>8s} {'mj_step µs':>10s} {'×floor':>7s} {'loop µs':>8s} {'×floor':>7s} "
          f"{'×mj_step':>8s} {'real time':>10s}")
    for dl in drivelines:
        f, mj, lp = best[f"floor/{dl}"], best[f"mj/{dl}"], best[f"loop/{dl}"]
        print(f"  {dl:14s} {f:8.2f} {mj:10.2f} {mj / f:7.2f} {lp:8.2f} {lp / f:7.2f} {lp / mj:8.2f} "
              f"{v.sim.timestep * 1e6 / lp:9.0f}x")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per case")
    ap.add_argument("--terrain", default="soil")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--one-cpu", action="store_true", help="pin the process to one CPU (the last it may use)")
    ap.add_argument("--drivelines", default=",".join(DRIVELINES),
                    help="comma-separated --driveline names (the composed ones too: part-time, locked, "
                         "torsen, lsd, vectoring, optimized+locked-rear, ...)")
    ap.add_argument("--terrain-suite", action="store_true",
                    help="only the terrain suite: grades, a side slope, 2D rough terrain, a DEM, as ×flat")
    ap.add_argument("--soil", action="store_true",
                    help="only the soil suite: the Bekker–Wong law (course, patch) as ×Eq. 15")
    ap.add_argument("--cone", action="store_true",
                    help="only the cone-index suite: the cone-index law as ×Eq. 15")
    ap.add_argument("--plugin", action="store_true",
                    help="only the plugin scene's mj_step (contacts on, off) and run_rows against the floor")
    ap.add_argument("--engine", action="store_true",
                    help="only the run loop with MCAP against its own mj_step and the floor")
    a = ap.parse_args()
    drivelines = tuple(d.strip() for d in a.drivelines.split(",") if d.strip())
    if a.one_cpu:
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    if a.cone:
        cone_suite(a.seconds, a.repeat, [d for d in drivelines if d in ENGINE_DRIVELINES])
        return
    if a.engine:
        engine_suite(a.seconds, a.terrain, a.repeat, [d for d in drivelines if d in ENGINE_DRIVELINES])
        return
    if a.plugin:
        plugin_suite(a.seconds, a.repeat, [d for d in drivelines if d in ENGINE_DRIVELINES])
        return
    if a.terrain_suite or a.soil:
        terrain_suite(a.seconds, a.repeat, drivelines, soil=a.soil)
        return
    v = load_vehicle()
    T = Terrain(preset_scenario(a.terrain, seed=0))
    dt = v.sim.timestep
    n = int(round(a.seconds / dt))
    t_start = time.perf_counter()
    Simulation(v, T, "optimized", Protocol("speed", 8.0)).run_steps(10)    # the plugin library, a scene
    warm = time.perf_counter() - t_start
    with tempfile.TemporaryDirectory() as tmp:     # the run loop's and the log's first-call costs
        run(v, T, "adaptive", Protocol("speed", 8.0), 0.6, out_dir=Path(tmp))

    res: dict[str, list[float]] = {}
    topo_of: dict[str, str] = {}          # each driveline's model topology (its floor's scene)
    measured: set[str] = set()            # the topologies whose bare models were measured
    ref_note = None                       # why the reference line is missing, where it is

    def add(key, x):
        res.setdefault(key, []).append(x)

    for _ in range(a.repeat):
        for topo in ("conventional", "heptu"):
            m = compile_scene(v, topo)
            m.opt.disableflags |= CONTACT
            d = mujoco.MjData(m)
            mujoco.mj_resetDataKeyframe(m, d, 0)
            add(f"floor/{topo}", per_step(lambda: mujoco.mj_step(m, d, nstep=n), n))
            m.opt.disableflags |= SAME
            mujoco.mj_resetDataKeyframe(m, d, 0)
            add(f"same/{topo}", per_step(lambda: mujoco.mj_step(m, d, nstep=n), n))
        for dl in drivelines:
            sim = Simulation(v, T, dl, Protocol("speed", 8.0))
            topo_of[dl] = sim.topology
            sim.run_steps(n)                       # under way (the plugin's stepping, untimed)
            # the plugin scene's own mj_step from that driving state
            add(f"mj/{dl}", per_step(plugin_mj_step(sim, n), n))
            if sim.topology not in measured:      # once a topology: conventional, heptu
                measured.add(sim.topology)
                # the floor's own scene file in the driving state the plugin left (its forces
                # frozen, contacts disabled), 100 steps at a time: MuJoCo's cost of the same
                # model driving (the constraint solver iterates; from the keyframe, at rest
                # in free fall, it converges in 0 iterations)
                m = compile_scene(v, sim.topology)
                m.opt.disableflags |= CONTACT
                add(f"floor-driving/{sim.topology}", per_step(frozen_steps(m, sim), 2000))
                m.opt.disableflags |= SAME
                add(f"same-driving/{sim.topology}", per_step(frozen_steps(m, sim), 2000))
                # a freshly compiled twin (every collision as compiled) in the driving state
                for flag, key in ((0, f"bare/{sim.topology}"), (CONTACT, f"bare-nocontact/{sim.topology}")):
                    m = scene_model(v, T, sim.topology)
                    m.opt.disableflags |= flag
                    add(key, per_step(frozen_steps(m, sim), 2000))
            # the run loop of a prepared simulation (the model compiled, as a sweep worker or a
            # study process has it); the one-off /scene message is counted with the logging
            # (of ``seconds`` and of twice that: the per-step cost and the once-a-run cost apart)
            for key, secs in (("loop", a.seconds), ("loop2", 2 * a.seconds)):
                ready = Simulation(v, T, dl, Protocol("speed", 8.0))
                with tempfile.TemporaryDirectory() as tmp:
                    add(f"{key}/{dl}", per_step(lambda: run(v, T, dl, Protocol("speed", 8.0), secs,
                                                            out_dir=Path(tmp), sim=ready), 1))
            ready = Simulation(v, T, dl, Protocol("speed", 8.0))      # as a sweep runs it: no log
            add(f"nolog/{dl}", per_step(lambda: run(v, T, dl, Protocol("speed", 8.0), a.seconds, sim=ready), n))
        nr = n // 10
        try:
            ref_cls = _reference_simulation()
            if ref_cls is not None:
                ref = ref_cls(v, T, "non-optimized", Protocol("speed", 8.0))
                with tempfile.TemporaryDirectory() as tmp:
                    add("reference/non-optimized", per_step(
                        lambda: run(v, T, "non-optimized", Protocol("speed", 8.0), nr * dt, out_dir=Path(tmp),
                                    sim=ref), nr))
            else:
                ref_note = "no tests/reference_stepper.py beside this script"
        except Exception as e:          # the tests' helper, not the product: say so and go on
            ref_note = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"

    best = {k: min(x) * 1e6 for k, x in res.items()}
    floor = {"conventional": best["floor/conventional"], "heptu": best["floor/heptu"]}
    fl = lambda dl: floor[topo_of[dl]]
    n2 = 2 * n
    per_step_loop = {dl: (best[f"loop2/{dl}"] - best[f"loop/{dl}"]) / (n2 - n) for dl in drivelines}
    once = {dl: (best[f"loop/{dl}"] - per_step_loop[dl] * n) / 1e3 for dl in drivelines}    # ms
    print(f"hemob benchmark: {a.terrain}, {n} steps of {dt * 1e3:g} ms per case, min of {a.repeat}; "
          f"first Simulation and 10 steps {warm:.2f} s (the plugin library, a scene); {cpus()} CPU(s)")
    print(f"  floor: bare mj_step, scene_conventional.xml, no contacts  {floor['conventional']:7.2f} µs/step")
    print(f"  floor: bare mj_step, scene_heptu.xml, no contacts         {floor['heptu']:7.2f} µs/step")
    # (from the driving state of a driveline of each topology; nan where none was run)
    drv = {t: best.get(f"floor-driving/{t}", math.nan) for t in ("conventional", "heptu")}
    print(f"  the same, from the driving state (solver iterating): {drv['conventional']:6.2f} and "
          f"{drv['heptu']:6.2f} µs/step")
    same = {t: best[f"same/{t}"] for t in ("conventional", "heptu")}
    sdrv = {t: best.get(f"same-driving/{t}", math.nan) for t in ("conventional", "heptu")}
    print(f"  the floor at the simulation's MuJoCo settings (islands off): "
          f"{same['conventional']:.2f} and {same['heptu']:.2f} µs/step; from the driving state "
          f"{sdrv['conventional']:.2f} and {sdrv['heptu']:.2f}")
    for t in sorted(measured):
        print(f"  bare model ({t}): contacts on {best[f'bare/{t}']:6.2f}, off "
              f"{best[f'bare-nocontact/{t}']:6.2f} µs/step")
    print(f"  'mj_step': the plugin scene's own, nstep from {a.seconds:g} s under way; "
          f"run loop with MCAP: µs per step from runs of {a.seconds:g} s and {2 * a.seconds:g} s; "
          f"'once ms': its cost once a run (log, scene, close)")
    print(f"  {'driveline':14s} {'mj_step µs':>10s} {'×floor':>7s} "
          f"{'no log µs':>9s} {'×floor':>7s} {'loop µs':>8s} {'×floor':>7s} {'×same':>6s} {'×driving':>8s} "
          f"{'×mj_step':>8s} {'once ms':>8s} {'real time':>10s}")
    for dl in drivelines:
        mj, nl, lp, tp = best[f"mj/{dl}"], best[f"nolog/{dl}"], per_step_loop[dl], topo_of[dl]
        print(f"  {dl:14s} {mj:10.2f} {mj / fl(dl):7.2f} {nl:9.2f} {nl / fl(dl):7.2f} "
              f"{lp:8.2f} {lp / fl(dl):7.2f} {lp / same[tp]:6.2f} {lp / sdrv[tp]:8.2f} {lp / mj:8.2f} "
              f"{once[dl]:8.1f} {dt * 1e6 / lp:9.0f}x")
    r = best.get("reference/non-optimized")
    if r is not None and "non-optimized" in per_step_loop:
        print(f"  reference run loop (numpy), non-optimized: {r:.1f} µs/step; the plugin's loop is "
              f"{r / per_step_loop['non-optimized']:.1f}x faster")
    elif ref_note:
        print(f"  reference run loop (numpy): not measured ({ref_note})")


if __name__ == "__main__":
    main()
