"""The split-friction table of docs/drivelines.md: each rear-axle differential on split
friction (left track μ_px 0.1, right 0.8, flat asphalt), the rear axle alone driven (the
HE-PTU with its ring brake released) at T_in = 300 N·m for 3 s; then each built-in driveline
under the speed protocol on the same split ground on a 5 % grade; and the quasi-static grade
limits on uniform ground.

    python scripts/split_friction.py            # prints the markdown tables
"""
from __future__ import annotations

import numpy as np

from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle, replace
from hemob_mj.physics.driveline import BUILTIN_LAYOUTS, DiffLayout, builtin_layout
from hemob_mj.physics.quasistatic import grade_limit
from hemob_mj.physics.terrain import Terrain, scenario_from_dict


def split(grade=0.0, length=200.0):
    return {"name": "split", "base": "asphalt", "roughness": False, "variation": False, "length": length,
            "grade": grade, "segment": [{"track": "left", "x0": 0.0, "x1": length, "mu_px": 0.1},
                                        {"track": "right", "x0": 0.0, "x1": length, "mu_px": 0.8}]}


def rear_axle_table():
    print("| rear differential | T_RL (μ 0.1) N·m | T_RR (μ 0.8) N·m | T_RR/T_RL | ΔT N·m | RL slip | "
          "advanced in 3 s m | friction loss kJ |")
    print("|---|---|---|---|---|---|---|---|")
    for rear in ("open", "torsen", "clutch", "locked", "vectoring"):
        v = replace(load_vehicle(), driveline={"rear_axle": rear, "brake_capacity": 0.0})
        T = Terrain(scenario_from_dict(split()), track=v.geometry.track)
        p = Protocol("torque", profile=lambda t: 300.0)
        sim = make_simulation("auto", v, T, "non-optimized", p)
        res = run(v, T, "non-optimized", p, 3.0, sim=sim)
        h = res.history
        w = h["t"] >= 1.5
        tq = h["w_torque"][w]
        print(f"| {rear} | {tq[:, 2].mean():.0f} | {tq[:, 3].mean():.0f} | {np.mean(tq[:, 3] / tq[:, 2]):.3f} | "
              f"{np.mean(tq[:, 3] - tq[:, 2]):.0f} | {h['w_slip'][w][:, 2].mean():.2f} | "
              f"{res.summary['distance']:.2f} | {sim.energy_diff / 1e3:.1f} |")


def vehicle_table():
    print("| driveline | distance in 20 s m | mean V_x m/s | min WMI | energy MJ/km |")
    print("|---|---|---|---|---|")
    base = load_vehicle()
    runs = [(d, {}) for d in ("conventional", "part-time", "locked", "torsen", "lsd", "vectoring", "non-optimized",
                              "optimized")]
    runs += [(None, {"center": "locked", "rear_axle": "vectoring"}), ("optimized", {"rear_axle": "vectoring"}),
             ("optimized", {"rear_axle": "locked"})]
    for name, parts in runs:
        v = replace(base, driveline=parts) if parts else base
        T = Terrain(scenario_from_dict(split(grade=0.05, length=300.0)), track=v.geometry.track)
        p = Protocol("speed", 8.0)
        s = run(v, T, name, p, 20.0).summary
        e = s.get("energy_per_km")
        print(f"| `{s['driveline']}` | {s['distance']:.1f} | {s['mean_v_x']:.2f} | {s['min_wmi']:.3f} | "
              + (f"{e / 1e6:.2f} |" if e else "— |"))


def grade_table():
    v = load_vehicle()
    print("| driveline | tan θ limit, μ 0.5, f_r 0.015 | μ 0.3, f_r 0.03 |")
    print("|---|---|---|")
    for d in (*BUILTIN_LAYOUTS, "non-optimized"):
        lay = DiffLayout(*builtin_layout(d))
        print(f"| `{d}` | {grade_limit(v, lay, 0.5, 0.015):.3f} | {grade_limit(v, lay, 0.3, 0.03):.3f} |")


if __name__ == "__main__":
    rear_axle_table()
    print()
    vehicle_table()
    print()
    grade_table()
