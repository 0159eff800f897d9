"""The two standard mobility maps of docs/mobility-maps.md, with each driveline's
quasi-static go/no-go boundary drawn over the simulated map.

    python scripts/mobility_maps.py [--seeds 5] [--workers 2] [--out runs/maps] [--docs docs]

(a) ``band``:  grade × μ_px of a full-width low-friction band (x = 10…30 m) that the vehicle
    must cross on a rough meadow course; (b) ``split``: grade × μ_px of a low-friction
    left track (split friction), the right track on meadow (μ_px 0.65). All four drivelines,
    ``--seeds`` terrain realizations a cell, the speed protocol at V* = 4 m/s, goal 30 m.

The quasi-static boundary of a driveline: for each grade, the least μ_px of the band (or
left track) at which the paper's quasi-static model (hemob_mj.physics.quasistatic.solve) finds a
feasible steady state for the force that the grade, rolling resistance and drag demand,
with the axle loads shifted by the grade (load transfer h·sin θ / L). HE-PTU drivelines
are feasible when some u in [u_lock, u_max] is (non-optimized: at u = 1).
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from pathlib import Path

import numpy as np

from hemob_mj.physics.driveline import BUILTIN_LAYOUTS, DiffLayout
from hemob_mj.physics.quasistatic import Gearing, WheelTerrain, grade_demand_and_loads, solve, traction_limit
from hemob_mj.apps.maps import MAPS, STUDY_DRIVELINES, map_spec_text
from hemob_mj.apps.sweep import SweepSpecError, draw, load_spec, sweep
from hemob_mj.physics.terrain import PRESETS
from hemob_mj.inputs.vehicle import load_vehicle

DRIVELINES = STUDY_DRIVELINES


def demand_and_loads(v, grade: float, speed: float, f_r: float):
    """(force demand, per-wheel loads) on a grade: W·sin θ + f_r·W·cos θ + drag, and the
    axle loads with the load transfer of the CG height (quasistatic.grade_demand_and_loads)."""
    return grade_demand_and_loads(v, grade, f_r, speed)


def qs_feasible(v, driveline, mu4, k, f_r, grade, speed) -> bool:
    f, rz = demand_and_loads(v, grade, speed, f_r)
    w = WheelTerrain(rz, np.asarray(mu4, float), np.full(4, k), np.full(4, f_r), v.rolling_radius)
    gear = Gearing.of(v)
    if driveline == "conventional":
        return bool(solve(w, "conventional", f, 1.0, gear)["feasible"][0])
    if driveline in BUILTIN_LAYOUTS:              # locked, Torsen, clutch: their traction limit
        return traction_limit(w, DiffLayout(*BUILTIN_LAYOUTS[driveline]), gear) > f
    u = np.array([1.0]) if driveline == "non-optimized" else np.linspace(v.driveline.u_lock, v.driveline.u_max, 61)
    return bool(solve(w, "heptu", f, u, gear)["feasible"].any())


def qs_boundary(v, kind: str, grades, speed=4.0):
    """For each driveline: (grades, least feasible μ) on the map's axes."""
    pre = PRESETS["meadow"]
    mus = np.linspace(0.02, 1.2, 1181)
    out = {}
    for d in DRIVELINES:
        ys = []
        for g in grades:
            least = math.nan
            for mu in mus:
                mu4 = [mu] * 4 if kind == "band" else [mu, pre.mu_mean, mu, pre.mu_mean]
                if qs_feasible(v, d, mu4, pre.k, pre.f_r, g, speed):
                    least = mu
                    break
            ys.append(least)
        out[d] = (np.asarray(grades, float), np.asarray(ys))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", default="runs/maps")
    ap.add_argument("--docs", default=None, help="copy the maps here (docs/)")
    ap.add_argument("--only", default=None, choices=list(MAPS))
    a = ap.parse_args()
    v = load_vehicle()
    root = Path(a.out)
    root.mkdir(parents=True, exist_ok=True)
    summary = {}
    for kind, (title, track, x0, x1) in MAPS.items():
        if a.only and kind != a.only:
            continue
        f = root / f"{kind}.toml"
        f.write_text(map_spec_text(kind, DRIVELINES, a.seeds))
        try:
            spec = load_spec(f)
        except SweepSpecError as e:
            raise SystemExit(str(e)) from None
        out = root / kind
        t0 = time.perf_counter()
        res = sweep(spec, out, workers=a.workers, progress=True)
        wall = time.perf_counter() - t0
        grades = spec.axes[0][1]
        bnd = qs_boundary(v, kind, grades)
        draw(out, qs_boundary=bnd)
        summary[kind] = {"runs": res["runs"], "ran": res["ran"], "failed": res["failed"], "wall_s": wall,
                         "qs_boundary": {d: [None if math.isnan(y) else round(float(y), 3) for y in b[1]]
                                         for d, b in bnd.items()}, "grades": grades}
        if a.docs:
            for m in ("map_p_go.png", "map_speed.png", "map_gain.png"):
                shutil.copyfile(out / m, Path(a.docs) / f"map_{kind}_{m.removeprefix('map_')}")
            shutil.copyfile(out / "cells.csv", Path(a.docs) / f"map_{kind}_cells.csv")
    (root / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
