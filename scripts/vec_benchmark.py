"""Env steps/s of hemob/HEPTU-v0: one kernel env, one plugin env, and the vector env
(mujoco.Batch) at N worlds and T threads; its memory at the largest N; one run, printing
the ratios docs/performance.md gives.

    python scripts/vec_benchmark.py                   # N = 1, 16, 64; T = 1, 2
    python scripts/vec_benchmark.py --n 1 4 --steps 5 --duration 5

An env step is one world's action period (0.02 s, 20 physics steps). Each world runs its
own terrain realization (seeds 0..N-1). Timing starts after reset and a warm-up step;
the load average before and after is printed (on a shared machine, say it with the numbers).
"""
from __future__ import annotations

import argparse
import gc
import os
import time

import numpy as np


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def timed(step, steps: int) -> float:
    step()                                  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 16, 64])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=25, help="env steps timed per configuration")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--terrain", default="soil")
    a = ap.parse_args(argv)
    import gymnasium as gym
    import hemob_mj  # noqa: F401
    from hemob_mj.apps.env import HeptuEnv
    print(f"cpus this process may use: {len(os.sched_getaffinity(0))}; load average before: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    kw = dict(terrain=a.terrain, duration=a.duration)
    act1 = np.array([1.05], np.float32)
    single = {}
    for engine in ("kernel", "plugin"):
        env = HeptuEnv(engine=engine, **kw)
        env.reset(seed=0)
        dt = timed(lambda: env.step(act1), a.steps * 4)
        single[engine] = a.steps * 4 / dt
        print(f"single env, engine={engine}: {single[engine]:8.1f} env steps/s")
        env.close()
        del env
    gc.collect()
    rates = {}
    base_mb = rss_mb()
    for n in a.n:
        for th in a.threads:
            gc.collect()
            base_mb = rss_mb()
            vec = gym.make_vec("hemob/HEPTU-v0", num_envs=n, vectorization_mode="vector_entry_point",
                               nthread=th, **kw)
            t0 = time.perf_counter()
            vec.reset(seed=0)
            build = time.perf_counter() - t0
            mem = rss_mb() - base_mb
            act = np.full((n, 1), 1.05, np.float32)
            steps = max(3, a.steps * 16 // max(n, 16))
            dt = timed(lambda: vec.step(act), steps)
            rates[n, th] = n * steps / dt
            print(f"vector env N = {n:3d}, T = {th}: {rates[n, th]:8.1f} env steps/s "
                  f"({dt / steps * 1e3:7.1f} ms a step of all worlds); reset (building {n} scenes) "
                  f"{build:.1f} s; memory {mem:.0f} MB above the process before ({mem / n:.1f} MB a world)")
            vec.close()
            del vec
    print("ratios:")
    for n in a.n:
        if len(a.threads) > 1:
            t1, t2 = a.threads[0], a.threads[-1]
            print(f"  N = {n}: T = {t2} / T = {t1}: {rates[n, t2] / rates[n, t1]:.2f}x; "
                  f"T = {t2} / one kernel env: {rates[n, t2] / single['kernel']:.2f}x; "
                  f"/ one plugin env: {rates[n, t2] / single['plugin']:.2f}x")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
