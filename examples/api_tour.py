"""A tour of hemob's Python API (docs/api.md): vehicle, terrain and scenario, simulation,
run, log reading, the quasi-static model, your own controller.

    python examples/api_tour.py [--out runs/api-tour] [--duration 6]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from hemob_mj.controllers.base import Command

from hemob_mj.io.log import read_log
from hemob_mj.physics.quasistatic import Gearing, WheelTerrain, max_total_force, solve
from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.engine.task import U_MEASURED_MIN_SPEED, u_measured_mask
from hemob_mj.physics.terrain import Terrain, preset_scenario, scenario_from_dict
from hemob_mj.inputs.vehicle import load_vehicle, replace


class FrontFirst:
    """A controller of your own: over-drive the front (u_lock) while the rear slips more."""
    name = "front-first"
    uses_terrain = False

    def __init__(self, vehicle):
        self.u_lock = vehicle.driveline.u_lock

    def reset(self):
        pass

    def update(self, m, terrain):
        s_front, s_rear = m.slip[:2].mean(), m.slip[2:].mean()
        return Command(u_hept=self.u_lock if s_rear > s_front else 1.0)


def main(out: Path, duration: float) -> dict:
    # 1. the vehicle: the shipped description, and a variant of it (dataclasses, SI units)
    v = load_vehicle()
    heavy = replace(v, chassis={"mass": 2600.0})
    print(f"vehicle {v.name}: {v.total_mass:.0f} kg, static wheel load {v.static_wheel_load:.0f} N; "
          f"variant {heavy.total_mass:.0f} kg")

    # 2. terrain: a preset realization, and a scenario of your own (the scenario file's fields)
    soil = Terrain(preset_scenario("soil", seed=3), track=v.geometry.track)
    sc = scenario_from_dict({"name": "ice-patch", "base": "asphalt", "length": 80.0, "grade": 0.05,
                             "roughness": False, "variation": False,
                             "segment": [{"track": "left", "x0": 15.0, "x1": 25.0, "mu_px": 0.1}]})
    ice = Terrain(sc, track=v.geometry.track)
    h, dhdx, dhdy, mu, k, f_r = ice.sample(np.array([10.0, 20.0]), np.array([0.9, 0.9]))
    print(f"terrain queries at x = 10, 20 m on the left track: μ_px = {mu}, height = {h.round(3)}")

    # 3. a simulation stepped by hand: physics every 1 ms, controllers every 20 ms (MuJoCo's
    # mj_step with hemob's engine plugin; Simulation(...) of hemob_mj.engine.sim is the same class)
    sim = make_simulation("auto", v, soil, "optimized", Protocol("speed", 6.0))
    sim.run_steps(2000)
    ind = sim.indices()
    print(f"after {sim.data.time:.2f} s: V_x {sim.chassis_state()[2]:.2f} m/s, η_vmp {ind['eta_vmp']:.3f}, "
          f"WMI {np.round(ind['wmi'], 3)}, u_HE-PTU {sim.u_hept():.3f}")

    # 4. a run: the log and summary that `hemob simulate` writes
    res = run(v, ice, "adaptive", Protocol("speed", 6.0), duration, out_dir=out / "adaptive-ice",
              terrain_name=sc.name)
    print(f"run: {res.summary['distance']:.1f} m, mean η_vmp {res.summary['mean_eta_vmp']:.4f}, "
          f"min WMI {res.summary['min_wmi']:.3f}")

    # 5. your own controller in the same run loop
    mine = run(v, ice, FrontFirst.name, Protocol("speed", 6.0), duration, controller=FrontFirst(v))
    print(f"{FrontFirst.name}: {mine.summary['distance']:.1f} m, mean η_vmp {mine.summary['mean_eta_vmp']:.4f}")

    # 6. the log read back (MCAP; also an unfinished one)
    log = read_log(out / "adaptive-ice" / "run.mcap", topics=["/vehicle", "/wheels", "/driveline"])
    slip = np.array([m["slip"] for m in log["/wheels"]])
    u = np.array([m["u_hept"] for m in log["/driveline"]])
    # the measured u is a ratio of speeds: reported where V_x ≥ 1 m/s (hemob_mj.engine.task)
    moving = u_measured_mask(np.array([m["v_x"] for m in log["/vehicle"]]))
    print(f"log: {len(slip)} rows, peak slip per wheel {slip.max(axis=0).round(3)}, measured u range "
          f"(V_x ≥ {U_MEASURED_MIN_SPEED:g} m/s) [{u[moving].min():.3f}, {u[moving].max():.3f}]")

    # 7. the quasi-static model: the steady state at a force demand, over a batch of u
    w = WheelTerrain(np.full(4, v.static_wheel_load), np.array([0.3, 0.3, 0.8, 0.8]), np.full(4, 7.5),
                     np.full(4, 0.12), v.rolling_radius)
    uu = np.linspace(0.95, 1.25, 7)
    qs = solve(w, "heptu", 4000.0, uu, Gearing.of(v))
    print(f"quasi-static at 4 kN, μ front 0.3 / rear 0.8: η_vmp(u) = {np.round(qs['eta_vmp'], 4)}; "
          f"largest Σ F_x: conventional {max_total_force(w, 'conventional'):.0f} N, "
          f"HE-PTU {max_total_force(w, 'heptu'):.0f} N")
    return {"distance": res.summary["distance"], "mine": mine.summary["distance"], "rows": len(slip)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--duration", type=float, default=6.0)
    a = ap.parse_args()
    if a.out:
        main(Path(a.out), a.duration)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            main(Path(tmp), a.duration)
