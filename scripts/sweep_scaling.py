"""Sweep throughput on Dask: runs per minute and simulated seconds per wall second for 1 and
2 local workers, and the overhead per run (start-up included) against the cost of
the same 20 s run in-process, from one run of this script.

    python scripts/sweep_scaling.py [--runs 16] [--duration 20]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hemob_mj.engine.runner import run
from hemob_mj.engine.sim import Protocol
from hemob_mj.apps.sweep import load_spec, sweep
from hemob_mj.physics.terrain import Terrain, scenario_from_dict
from hemob_mj.inputs.vehicle import load_vehicle

SPEC = '''
name = "scaling"
drivelines = ["non-optimized"]
seeds = {runs}
duration = {duration}
goal = 250.0
speed = 8.0
[scenario]
base = "meadow"
length = 300.0
[axes]
grade = [0.0]
'''


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args()
    v = load_vehicle()
    sc = {"name": "scaling", "base": "meadow", "length": 300.0, "seed": 0}
    run(v, Terrain(scenario_from_dict(sc)), "non-optimized", Protocol("speed", 8.0), 0.1)   # warm: the plugin library, the first scene
    t0 = time.perf_counter()
    T = Terrain(scenario_from_dict(sc), track=v.geometry.track)
    run(v, T, "non-optimized", Protocol("speed", 8.0), a.duration, goal=250.0, stop_when_immobilized=True)
    single = time.perf_counter() - t0
    print(f"one {a.duration:g} s run in-process (terrain, model, run): {single:.2f} s")
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "scaling.toml"
        f.write_text(SPEC.format(runs=a.runs, duration=a.duration))
        spec = load_spec(f)
        import json
        import sqlite3
        for n in (1, 2):
            t0 = time.time()
            res = sweep(spec, Path(tmp) / f"w{n}", workers=n, progress=False, say=lambda m: None)
            wall = time.time() - t0
            with sqlite3.connect(Path(tmp) / f"w{n}" / "results.sqlite") as c:
                rows = c.execute("SELECT finished, result FROM runs ORDER BY finished").fetchall()
            fin = [r[0] for r in rows]
            task = [json.loads(r[1])["task_wall"] for r in rows]
            steady = (len(fin) - 1) / (fin[-1] - fin[0]) if len(fin) > 1 else float("nan")
            warm = sorted(task)[len(task) // 2]
            print(f"{n} worker(s): {res['runs']} runs in {wall:.1f} s: {60 * res['runs'] / wall:.1f} runs/min "
                  f"overall, {60 * steady:.1f} runs/min steady ({steady * a.duration:.1f} simulated s per wall "
                  f"s); first result after {fin[0] - t0:.1f} s (cluster start, imports, the plugin library); "
                  f"median run on a worker {warm:.2f} s ({100 * (warm - single) / single:+.1f} % vs in-process); "
                  f"overhead per run, start-up included: {100 * (wall * n / res['runs'] - single) / single:+.1f} %")


if __name__ == "__main__":
    main()
