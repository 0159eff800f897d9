"""The curves the field knows for the named soils, from the simulator beside the closed forms
(docs/soils.md): sinkage against wheel load, and drawbar pull against slip.

    python scripts/soil_curves.py [--docs docs]

Simulator: full-vehicle runs (hemob_mj, the Bekker–Wong law of physics/soil_law.py, conventional
driveline, 3 m/s from a rolling start) on level ground (the chassis mass varied: the load) or on
grades of 0 to 50 % (the drawbar load), every named soil; the front wheels' means over the last
2 s of 8 s, kept where the run is steady (speed, slip) and the tires carry the wheels' load (a
wheel sunk past tire − rim radius rests on its rim: not a point of the law). Closed forms:
Wong's rigid wheel z_0(W) = [3W/((3−n)(k_c + b·k_φ)√D)]^(2/(2n+1)) and the elastic tire's
z_e = (p_t/k)^(1/n), the smaller of the two; drawbar pull (F − R_c)/W with Janosi–Hanamoto's
F over the contact length and Bekker's R_c, with Lyasko's slip sinkage: drawn at rest (sinkage)
and at the runs' mean load (pull), and evaluated at each point's own load and slip in the CSV.
Rig (crosses): the simulator's wheel law (physics/soil.soil_wheel) held at the vehicle runs'
mean load and at imposed slips of 5 to 80 % (Wong's single-wheel tester), on every soil but the
snows (sunk past the rim). Writes soils.png and data/soils_points.csv into --docs.
"""
from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

MASSES = (1200.0, 2100.0, 3200.0)              # kg, the chassis: loads from ~4 to ~9 kN a wheel
GRADES = tuple(round(0.05 * j, 2) for j in range(11))   # 0 to 50 %
# the drawbar-pull panels: sands and sandy loams; clays, loams and snow
PULL_PANELS = (("dry-sand", "lete-sand", "sandy-loam", "upland-sandy-loam", "rubicon-sandy-loam", "grenville-loam"),
               ("clayey-soil", "north-gower-clayey-loam", "heavy-clay", "lean-clay", "snow-us", "snow-sweden"))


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


def slip_factor(slip):
    """Lyasko's slip sinkage (1 + i)/(1 − 0.5·i), i = min(|s|, 1) (numpy)."""
    i = np.minimum(np.abs(slip), 1.0)
    return (1 + i) / (1 - 0.5 * i)


def _run(name, mass=None, grade=0.0, speed=3.0, duration=8.0):
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle, replace
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    v = load_vehicle()
    if mass is not None:
        v = replace(v, chassis={"mass": mass})
    sc = scenario_from_dict({"name": name, "base": "soil", "roughness": False, "variation": False,
                             "length": 200.0, "grade": grade, "start_speed": speed,
                             "soil": {"law": "bekker-wong", "preset": name}})
    res = run(v, Terrain(sc, track=v.geometry.track), "conventional", Protocol("speed", speed), duration)
    h = res.history
    w = h["t"] >= duration - 2.0
    slip = h["w_slip"][w][:, :2]                   # the law's (relaxed) slip of the front wheels
    # on its tires: a wheel sunk past tire − rim radius rests on its rim (the collision surface
    # is not lowered): its tire then carries a fraction of the wheel's share of the weight
    on_tires = h["w_r_z"][w][:, :2].mean() > 0.5 * v.total_mass * 9.81 / 4
    steady = (res.diverged is None and np.std(h["v_x"][w]) < 0.05 and h["v_x"][w].mean() > 0.5 * speed
              and np.std(slip) < 0.01 and slip.mean() < 0.95 and on_tires)
    return v, steady, {"r_z": h["w_r_z"][w][:, :2].mean(), "sinkage": h["w_sinkage"][w][:, :2].mean(),
                       "slip": slip.mean(), "pull": ((h["w_f_x"][w] - h["w_f_rc"][w])[:, :2]
                                                     / h["w_r_z"][w][:, :2]).mean()}


RIG_SLIPS = tuple(round(0.05 * j, 2) for j in range(1, 17))   # 5 to 80 %
RIG_SKIP = ("snow-us", "snow-sweden")   # sunk past tire − rim radius: the rim would carry it


def rig(s, w, slips, v, speed=3.0, dt=1e-3):
    """A single-wheel tester: the simulator's wheel law (physics/soil.soil_wheel) held at load
    ``w`` (the tire's penetration found by bisection) and at each imposed slip (ω set against
    v_x = ``speed``, the relaxed slip run to its steady state): (F_x − R_c)/W for each slip."""
    from hemob_mj.physics.soil_law import soil_wheel
    from hemob_mj.physics.tire import TireParams
    tp = TireParams.from_vehicle(v)
    b, r, p_t = _tire(v)
    k_t, c_t = v.wheel.tire_stiffness, v.wheel.tire_damping
    soil = s.array()
    out = []
    for sl in slips:
        omega = speed / ((1.0 - sl) * r)

        def step(d0, slip):
            return soil_wheel(slip, 0.0, omega, r, speed, 0.0, d0, 0.0, 0.0, soil, b, r, p_t, k_t, c_t,
                              tp.sigma, tp.v_eps, tp.zeta, tp.spin_inertia, tp.corner_mass, dt)
        lo, hi = 0.0, 1.0
        for _ in range(80):                       # W rises with d0: bisection on the load
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if step(mid, sl)[5] < w else (lo, mid)
        q, slip = step(lo, sl), sl
        for _ in range(10000):                    # the relaxed slip's steady state
            q = step(lo, slip)
            if abs(q[0] - slip) < 1e-13:
                break
            slip = q[0]
        out.append((q[0], (q[2] - q[7]) / q[5], q[5]))
    return out


def _tire(v):
    return v.wheel.tire_width, v.wheel.tire_radius, v.wheel.inflation_pressure + v.wheel.carcass_pressure


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default="docs")
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from hemob_mj.physics.soil_catalog import SOILS
    out = Path(args.docs)
    (out / "data").mkdir(parents=True, exist_ok=True)
    rows, dug = [], {}
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.0))
    colour = {n: (f"C{j % 10}", "-" if j < 10 else "--") for j, n in enumerate(SOILS)}
    a1 = axes[0]
    for name, s in SOILS.items():
        col, ls = colour[name]
        pts = []
        for m in MASSES:
            v, steady, p = _run(name, mass=m)
            b, r, p_t = _tire(v)
            if steady:
                z_cf = float(closed_sinkage(p["r_z"], s, b, 2 * r, p_t) * slip_factor(p["slip"]))
                pts.append((p["r_z"], p["sinkage"]))
                rows.append({"curve": "sinkage", "soil": name, "mass": m, "grade": 0.0, **p,
                             "closed_sinkage": z_cf, "closed_pull": float(closed_pull(p["slip"], p["r_z"], s, b, r, p_t))})
            else:
                dug.setdefault(name, []).append(f"mass {m:g}")
        wl = np.linspace(500.0, 10000.0, 200)
        a1.plot(wl / 1e3, closed_sinkage(wl, s, b, 2 * r, p_t) * 100, color=col, ls=ls, label=name)
        if pts:
            a1.plot([q[0] / 1e3 for q in pts], [q[1] * 100 for q in pts], "o", color=col, ms=4)
    a1.set_yscale("log")
    a1.set_ylim(1e-6, 200)
    a1.set(xlabel="wheel load W (kN)", ylabel="sinkage z (cm, log)",
           title="Sinkage against load\nlines: closed forms (at rest), dots: simulator")
    a1.legend(fontsize=7, ncol=2)
    for ax, names in zip(axes[1:], PULL_PANELS):
        for name in names:
            s, (col, ls) = SOILS[name], colour[name]
            pts, loads = [], []
            for g in GRADES:
                v, steady, p = _run(name, grade=g)
                b, r, p_t = _tire(v)
                if steady:
                    pts.append((p["slip"], p["pull"]))
                    loads.append(p["r_z"])
                    rows.append({"curve": "pull", "soil": name, "mass": v.chassis.mass, "grade": g, **p,
                                 "closed_sinkage": float(closed_sinkage(p["r_z"], s, b, 2 * r, p_t) * slip_factor(p["slip"])),
                                 "closed_pull": float(closed_pull(p["slip"], p["r_z"], s, b, r, p_t))})
                else:
                    dug.setdefault(name, []).append(f"grade {g:g}")
            sl = np.linspace(0.002, 0.8, 300)
            w_mean = float(np.mean(loads)) if loads else 5800.0
            if name not in RIG_SKIP:
                got = rig(s, w_mean, RIG_SLIPS, v)
                for q in got:
                    rows.append({"curve": "rig", "soil": name, "mass": v.chassis.mass, "grade": "", "r_z": q[2],
                                 "sinkage": "", "slip": q[0], "pull": q[1], "closed_sinkage": "",
                                 "closed_pull": float(closed_pull(q[0], q[2], s, b, r, p_t))})
                ax.plot([q[0] for q in got], [q[1] for q in got], "x", color=col, ms=5)
            ax.plot(sl, closed_pull(sl, w_mean, s, b, r, p_t), color=col, ls=ls, label=name)
            if pts:
                ax.plot([q[0] for q in pts], [q[1] for q in pts], "o", color=col, ms=4)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylim(-1.0, 1.0)
        ax.set(xlabel="slip s", ylabel="drawbar pull (F − R_c)/W")
        ax.set_title("Drawbar pull against slip\nlines: closed forms; dots: vehicle (grades 0–50 %); ×: wheel rig",
                     fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "soils.png", dpi=80)
    keys = ["curve", "soil", "mass", "grade", "r_z", "sinkage", "slip", "pull", "closed_sinkage", "closed_pull"]
    with open(out / "data" / "soils_points.csv", "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=keys)
        wr.writeheader()
        wr.writerows(rows)
    for name in SOILS:
        mine = [q for q in rows if q["soil"] == name]
        if [q for q in mine if q["curve"] != "rig"]:
            dz = max((abs(q["sinkage"] / q["closed_sinkage"] - 1) for q in mine
                      if q["curve"] != "rig" and q["closed_sinkage"] > 0), default=math.nan)
            dp = max(abs(q["pull"] - q["closed_pull"]) for q in mine)
            smax = max((q["slip"] for q in mine if q["curve"] == "pull"), default=0.0)
            rig_d = max((abs(q["pull"] - q["closed_pull"]) for q in mine if q["curve"] == "rig"), default=math.nan)
            nv = sum(q["curve"] != "rig" for q in mine)
            print(f"{name}: {nv} steady vehicle points and {len(mine) - nv} rig points, sinkage within {dz:.2%} of the closed form, "
                  f"pull within {dp:.2e} (of W), slips up to {smax:.3f}, rig within {rig_d:.2e}; "
                  f"not steady: {dug.get(name, [])}")
        else:
            print(f"{name}: no steady point ({dug.get(name, [])})")
    print(f"wrote {out / 'soils.png'} and {out / 'data' / 'soils_points.csv'} ({len(rows)} points)")


if __name__ == "__main__":
    main()
