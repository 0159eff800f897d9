"""Env steps/s of hemob/HEPTU-v0: one kernel env, one plugin env, and the vector env
(mujoco.Batch) at N worlds and T threads; its memory at the largest N; one run, printing
the ratios docs/performance.md gives.

    python scripts/vec_benchmark.py                   # N = 1, 16, 64; T = 1, 2
    python scripts/vec_benchmark.py --n 1 4 --steps 5 --duration 5

An env step is one world's action period (0.02 s, 20 physics steps). Each world runs its
own terrain realization (seeds 0..N-1). Each configuration times ``--steps`` steps of
every world after ``--warm`` (from t = 2 s to 4 s by default: driving, not launching);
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


def timed(step, steps: int, warm: int) -> float:
    for _ in range(warm):                   # past the launch: the timed steps drive at speed
        step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return time.perf_counter() - t0


MEMORY = r"""
import sys, gymnasium as gym, hemob_mj
from hemob_mj.apps.env import HeptuEnv
sys.path.insert(0, sys.argv[1])
from vec_benchmark import rss_mb
n, terrain, duration = int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
HeptuEnv(engine="plugin", terrain=terrain, duration=duration)     # imports, the plugin, a first scene
base = rss_mb()
vec = gym.make_vec("hemob/HEPTU-v0", num_envs=n, vectorization_mode="vector_entry_point", nthread=2,
                   terrain=terrain, duration=duration)
vec.reset(seed=0)
vec.step(vec.action_space.sample() * 0 + 1.05)
print(rss_mb() - base, rss_mb())
"""


def memory(n: int, terrain: str, duration: float) -> tuple[float, float]:
    """MB the vector env of n worlds (seeds 0..n-1) adds to a fresh process that has
    imported hemob and built one scene, and that process's whole RSS."""
    import subprocess
    import sys
    from pathlib import Path
    out = subprocess.run([sys.executable, "-c", MEMORY, str(Path(__file__).parent), str(n), terrain, str(duration)],
                         capture_output=True, text=True, check=True).stdout.split()
    return float(out[-2]), float(out[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 16, 64])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=100, help="env steps of each world timed per configuration")
    ap.add_argument("--warm", type=int, default=100, help="env steps before (2 s: past the launch)")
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
        dt = timed(lambda: env.step(act1), a.steps, a.warm)
        single[engine] = a.steps / dt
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
            steps = a.steps
            dt = timed(lambda: vec.step(act), steps, a.warm)
            rates[n, th] = n * steps / dt
            print(f"vector env N = {n:3d}, T = {th}: {rates[n, th]:8.1f} env steps/s "
                  f"({dt / steps * 1e3:7.1f} ms a step of all worlds); reset (building {n} scenes) "
                  f"{build:.1f} s; memory {mem:.0f} MB above the process before ({mem / n:.1f} MB a world)")
            vec.close()
            del vec
    n = max(a.n)
    add, whole = memory(n, a.terrain, a.duration)
    print(f"memory, N = {n} (a fresh process): {add:.0f} MB for the vector env ({add / n:.1f} MB a world), "
          f"the process {whole:.0f} MB in all")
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
