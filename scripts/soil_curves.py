"""The curves the field knows for the named soils, from the simulator beside the closed forms
(docs/soils.md): sinkage against wheel load, and drawbar pull against slip.

    python scripts/soil_curves.py [--docs docs]

Simulator: full-vehicle runs (hemob_mj, the Bekker–Wong law of physics/soil.py) on level or
graded uniform soil, the front wheels' means over the steady part of each run. Closed forms:
Wong's rigid wheel z_0(W) = [3W/((3−n)(k_c + b·k_φ)√D)]^(2/(2n+1)) and the elastic tire's
z_e = (p_t/k)^(1/n), the smaller of the two; drawbar pull (F − R_c)/W with Janosi–Hanamoto's
F over the contact length and Bekker's R_c, at the runs' mean load, with Lyasko's slip sinkage.
Writes soils.png and data/soils_points.csv into --docs.
"""
from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

SINKAGE_SOILS = ("lete-sand", "dry-sand", "sandy-loam", "upland-sandy-loam", "snow-us", "heavy-clay")
PULL_SOILS = ("lete-sand", "upland-sandy-loam", "heavy-clay", "snow-us")
MASSES = (1200.0, 2100.0, 3200.0)              # kg, the chassis: loads from ~4 to ~9 kN a wheel
GRADES = (0.0, 0.04, 0.08, 0.12, 0.16, 0.20)


def closed_sinkage(w, s, b, d, p_t):
    k = s.k_c / b + s.k_phi
    z0 = (3 * w / ((3 - s.n) * (s.k_c + b * s.k_phi) * math.sqrt(d))) ** (2 / (2 * s.n + 1))
    return np.minimum(z0, (p_t / k) ** (1 / s.n))


def closed_pull(slip, w, s, b, r, p_t):
    """(F − R_c)/W at slip ``slip`` (array) and load w (closed forms, numpy)."""
    k = s.k_c / b + s.k_phi
    i = np.minimum(np.abs(slip), 1.0)
    z = closed_sinkage(w, s, b, 2 * r, p_t) * (1 + i) / (1 - 0.5 * i)
    l = np.maximum(r * np.arccos(np.clip(1 - z / r, -1.0, 1.0)), w / (b * p_t))
    x = np.maximum(slip * l / s.K, 1e-12)
    f = (b * l * s.c + w * math.tan(math.radians(s.phi))) * (1 - (1 - np.exp(-x)) / x)
    r_c = (s.k_c + b * s.k_phi) * z ** (s.n + 1) / (s.n + 1)
    return (f - r_c) / w


def _run(name, mass=None, grade=0.0, speed=3.0, duration=8.0):
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle, replace
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    v = load_vehicle()
    if mass is not None:
        v = replace(v, chassis={"mass": mass})
    sc = scenario_from_dict({"name": name, "base": "soil", "roughness": False, "variation": False,
                             "length": 200.0, "grade": grade, "soil": {"law": "bekker-wong", "preset": name}})
    res = run(v, Terrain(sc, track=v.geometry.track), "conventional", Protocol("speed", speed), duration)
    h = res.history
    w = h["t"] >= duration - 2.0
    steady = res.diverged is None and np.std(h["v_x"][w]) < 0.05 and h["v_x"][w].mean() > 0.5 * speed
    om, vx = h["w_omega"][w][:, :2], h["w_v_x"][w][:, :2]
    slip = 1 - vx / (om * np.asarray(v.rolling_radius)[:2])
    return v, steady, {"r_z": h["w_r_z"][w][:, :2].mean(), "sinkage": h["w_sinkage"][w][:, :2].mean(),
                       "slip": slip.mean(), "pull": ((h["w_f_x"][w] - h["w_f_rc"][w])[:, :2]
                                                     / h["w_r_z"][w][:, :2]).mean()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs")
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from hemob_mj.physics.soils import SOILS
    out = Path(args.docs)
    (out / "data").mkdir(parents=True, exist_ok=True)
    rows = []
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.8))
    colour = {n: f"C{j}" for j, n in enumerate(dict.fromkeys(SINKAGE_SOILS + PULL_SOILS))}
    for name in SINKAGE_SOILS:
        s, col = SOILS[name], colour[name]
        pts = []
        for m in MASSES:
            v, steady, p = _run(name, mass=m)
            if steady:
                pts.append((p["r_z"], p["sinkage"]))
                rows.append({"curve": "sinkage", "soil": name, "mass": m, "grade": 0.0, **p})
        b, r = v.wheel.tire_width, v.wheel.tire_radius
        p_t = v.wheel.inflation_pressure + v.wheel.carcass_pressure
        wl = np.linspace(500.0, 10000.0, 200)
        a1.plot(wl / 1e3, closed_sinkage(wl, s, b, 2 * r, p_t) * 100, color=col, label=name)
        if pts:
            a1.plot([q[0] / 1e3 for q in pts], [q[1] * 100 for q in pts], "o", color=col)
    a1.set(xlabel="wheel load W (kN)", ylabel="sinkage z (cm)",
           title="Sinkage against load: lines Wong's closed forms, dots the simulator")
    a1.legend(fontsize=8)
    for name in PULL_SOILS:
        s, col = SOILS[name], colour[name]
        pts, loads = [], []
        for g in GRADES:
            v, steady, p = _run(name, grade=g)
            if steady:
                pts.append((p["slip"], p["pull"]))
                loads.append(p["r_z"])
                rows.append({"curve": "pull", "soil": name, "mass": v.chassis.mass, "grade": g, **p})
        b, r = v.wheel.tire_width, v.wheel.tire_radius
        p_t = v.wheel.inflation_pressure + v.wheel.carcass_pressure
        sl = np.linspace(0.002, 0.6, 300)
        w_mean = float(np.mean(loads)) if loads else 5800.0
        a2.plot(sl, closed_pull(sl, w_mean, s, b, r, p_t), color=col, label=name)
        if pts:
            a2.plot([q[0] for q in pts], [q[1] for q in pts], "o", color=col)
    a2.axhline(0.0, color="k", lw=0.5)
    a2.set_ylim(-0.6, 1.1)
    a2.set(xlabel="slip s", ylabel="drawbar pull (F − R_c)/W",
           title="Drawbar pull against slip (front wheels, grades 0–20 %)")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "soils.png", dpi=110)
    with open(out / "data" / "soils_points.csv", "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=["curve", "soil", "mass", "grade", "r_z", "sinkage", "slip", "pull"])
        wr.writeheader()
        wr.writerows(rows)
    print(f"wrote {out / 'soils.png'} and {out / 'data' / 'soils_points.csv'} ({len(rows)} steady runs)")


if __name__ == "__main__":
    main()
