"""Env steps/s of hemob/HEPTU-v0: one plugin env (engine="plugin": the world's MjData loop), one
default env (engine="auto": a PluginSimulation), and the vector env (mujoco.Batch) at N worlds
and T threads; its memory at the largest N; one run, printing the ratios docs/performance.md
gives.

    python scripts/vec_benchmark.py                   # N = 1, 16, 64; T = 1, 2
    python scripts/vec_benchmark.py --n 1 4 --steps 5 --duration 5

An env step is one world's action period (0.02 s, 20 physics steps). Each world runs its
own terrain realization (seeds 0..N-1). Each configuration times ``--steps`` steps of
every world after ``--warm`` (from t = 2 s by default: driving, not launching), the
fastest of ``--repeat`` blocks;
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


def timed(step, steps: int, warm: int, repeat: int) -> float:
    """Seconds of ``steps`` calls: the fastest of ``repeat`` blocks, one after the other
    (on a shared machine the slower blocks are the other users' load)."""
    for _ in range(warm):                   # past the launch: the timed steps drive at speed
        step()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        best = min(best, time.perf_counter() - t0)
    return best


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
    ap.add_argument("--steps", type=int, default=40, help="env steps of each world in a timed block")
    ap.add_argument("--warm", type=int, default=100, help="env steps before (2 s: past the launch)")
    ap.add_argument("--repeat", type=int, default=3, help="timed blocks of --steps; the fastest counts")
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
    for engine in ("plugin", "auto"):        # plugin: the world's MjData loop; auto: the default, a PluginSimulation
        env = HeptuEnv(engine=engine, **kw)
        env.reset(seed=0)
        dt = timed(lambda: env.step(act1), a.steps, a.warm, a.repeat)
        single[engine] = a.steps / dt
        print(f"single env, engine={engine}: {single[engine]:8.1f} env steps/s")
        env.close()
        del env
    gc.collect()
    rates = {}
    for n in a.n:
        for th in a.threads:
            gc.collect()
            vec = gym.make_vec("hemob/HEPTU-v0", num_envs=n, vectorization_mode="vector_entry_point",
                               nthread=th, **kw)
            t0 = time.perf_counter()
            vec.reset(seed=0)
            build = time.perf_counter() - t0
            act = np.full((n, 1), 1.05, np.float32)
            b = vec.unwrapped.batch
            rollout, physics = b.rollout, [0.0, 0]

            def timed_rollout(*args, **kwargs):      # the batch's share: MuJoCo's threads
                t1 = time.perf_counter()
                out = rollout(*args, **kwargs)
                physics[0] += time.perf_counter() - t1
                physics[1] += 1
                return out
            for _ in range(a.warm):
                vec.step(act)
            b.rollout = timed_rollout
            dt = timed(lambda: vec.step(act), a.steps, 0, a.repeat)
            rates[n, th] = n * a.steps / dt
            print(f"vector env N = {n:3d}, T = {th}: {rates[n, th]:8.1f} env steps/s "
                  f"({dt / a.steps * 1e3:6.1f} ms a step of all worlds; Batch.rollout's mean "
                  f"{physics[0] / physics[1] * 1e3:6.1f} ms of it); reset (building {n} scenes) {build:.1f} s")
            vec.close()
            del vec, b
    n = max(a.n)
    add, whole = memory(n, a.terrain, a.duration)
    print(f"memory, N = {n} (a fresh process): {add:.0f} MB for the vector env ({add / n:.1f} MB a world), "
          f"the process {whole:.0f} MB in all")
    print("ratios:")
    for n in a.n:
        if len(a.threads) > 1:
            t1, t2 = a.threads[0], a.threads[-1]
            print(f"  N = {n}: T = {t2} / T = {t1}: {rates[n, t2] / rates[n, t1]:.2f}x; "
                  f"T = {t2} / one plugin env: {rates[n, t2] / single['plugin']:.2f}x; "
                  f"T = {t2} / one default (auto) env: {rates[n, t2] / single['auto']:.2f}x")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
