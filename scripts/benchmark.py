"""Step cost of the full hemob model against a bare mj_step of the same MJCF.

Prints µs per physics step for (a) bare mj_step of the compiled scene from, the same state, tire forces frozen, (b) the full simulator step (terrain
queries, tire forces, governor, ring servo, controllers, read-back, mobility indices)
and (c) the full run loop with log rows and MCAP logging (Foxglove topics included), all in one process, with their ratios and
the real-time factor. Run: python scripts/benchmark.py [--seconds 5]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco

from hemob_mj.runner import run
from hemob_mj.sim import Protocol, Simulation
from hemob_mj.terrain import Terrain, preset_scenario
from hemob_mj.vehicle import load_vehicle


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per case")
    ap.add_argument("--driveline", default="non-optimized")
    ap.add_argument("--terrain", default="soil")
    a = ap.parse_args()
    v = load_vehicle()
    T = Terrain(preset_scenario(a.terrain, seed=0))
    n = int(a.seconds / v.sim.timestep)

    sim = Simulation(v, T, a.driveline, Protocol("speed", 8.0))
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step()
    full = (time.perf_counter() - t0) / n

    # bare: the same model and driving state, with the last tire forces frozen in
    # xfrc_applied (so the vehicle stays on its tires, no rim contacts), plain mj_step
    m = sim.model
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, sim.data)
    nb = min(n, 2000)
    t0 = time.perf_counter()
    for _ in range(nb):
        mujoco.mj_step(m, d)
    bare = (time.perf_counter() - t0) / nb

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run(v, T, a.driveline, Protocol("speed", 8.0), a.seconds, out_dir=Path(tmp))
        loop = (time.perf_counter() - t0) / n

    dt = v.sim.timestep
    print(f"hemob benchmark: {a.driveline} on {a.terrain}, {n} steps of {dt * 1e3:g} ms, nv = {m.nv}")
    print(f"  bare mj_step (same MJCF)             {bare * 1e6:8.1f} µs/step")
    print(f"  full step (tires, control, indices)  {full * 1e6:8.1f} µs/step   ratio {full / bare:6.1f}")
    print(f"  run loop (+ log rows, MCAP 100 Hz)   {loop * 1e6:8.1f} µs/step   ratio {loop / bare:6.1f}")
    print(f"  real-time factor of the run loop     {dt / loop:8.1f} x")


if __name__ == "__main__":
    main()
