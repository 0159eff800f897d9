"""The paper's study redone on a sand and a clay (docs/soils.md), over seeds.

    python scripts/soil_study.py [--seeds 3] [--duration 30] [--soils lete-sand north-gower-clayey-loam]
                                 [--out /tmp/soil_study] [--jobs 1]

Each course is the `soil` preset (its random heights and, for Eq. 15, its μ_px field: a seed
changes them) with, for a named soil, `[soil] law = "bekker-wong"`. Two parts:

1. the drivelines: conventional and optimized HE-PTU under the speed protocol (8 m/s) and the
   power protocol (30 kW), on the Eq. 15 `soil` preset and on each soil;
2. the front/rear split: the HE-PTU held at a fixed ratio u (``FixedRatio(u)``) under the power
   protocol, on each soil with the multi-pass effect as the law has it and without it. "Without"
   is a counterfactual of this script only: the rut ring's cell (``rut_dx``, physics/soil_law.py)
   is set to 1 nm, so that a rear wheel never finds the cell its front wheel wrote (the front
   moves millimetres a step) and runs on virgin soil; nothing else changes.

Prints the tables (means and spread over the seeds) and writes soil_study.csv into --out;
with --docs DIR also soil_study.png (V_x against the split, with and without multi-pass) and
data/soil_study.csv there. ``--from CSV`` redraws the tables and the figure from a CSV.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SPLITS = (0.95, 0.975, 1.0, 1.025, 1.05, 1.1, 1.2)
NO_RUT_DX = 1e-9          # m: a rear wheel never meets its front wheel's cell (see above)


def _scenario(soil, seed, length):
    from hemob_mj.physics.terrain import Scenario
    extra = {} if soil == "eq15" else {"soil": {"law": "bekker-wong", "preset": soil}}
    return Scenario.model_validate({"name": soil, "base": "soil", "seed": seed, "length": length, **extra})


def one(job):
    """A run: job = (part, soil, seed, driveline, protocol, u, multipass, duration)."""
    part, soil, seed, driveline, protocol, u, multipass, duration = job
    from hemob_mj.controllers.fixed import FixedRatio
    from hemob_mj.engine import bridge
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.engine.task import after_ramp, course_length, speed_estimate
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain
    original = bridge.soil_params
    if not multipass:
        def no_ruts(p, scenario, vehicle):
            original(p, scenario, vehicle)
            p.rut_dx = NO_RUT_DX
        bridge.soil_params = no_ruts
    try:
        v = load_vehicle()
        prot = Protocol(protocol, speed=8.0, power=30e3)
        T = Terrain(_scenario(soil, seed, course_length(duration, speed_estimate(protocol, 8.0))),
                    track=v.geometry.track)
        ctrl = FixedRatio(u) if u is not None else None
        res = run(v, T, driveline, prot, duration, seed=seed, controller=ctrl)
    finally:
        bridge.soil_params = original
    s, h = res.summary, res.history
    w = after_ramp(h["t"])
    if not multipass:      # the counterfactual took: the rear wheels meet the front ones' resistance
        frc = h["w_f_rc"][w]
        if not frc[:, 2:].mean() > 0.5 * frc[:, :2].mean():
            raise RuntimeError("the no-rut counterfactual did not take effect (bridge.soil_params not called?)")
    fx = h["w_f_x"][w]
    row = {"part": part, "soil": soil, "seed": seed, "driveline": driveline, "protocol": protocol,
           "u": u, "multipass": multipass, "v_x": s["mean_v_x"], "eta_vmp": s["mean_eta_vmp"],
           "mj_km": s["energy_in"] / max(s["distance"], 1e-9) / 1e3, "immobilized": s["immobilized"],
           "diverged": res.diverged is not None}
    if "w_f_rc" in h:
        rc, z = h["w_f_rc"][w], h["w_sinkage"][w]
        row.update(rc_front=rc[:, :2].mean(), rc_rear=rc[:, 2:].mean(), z_front=z[:, :2].mean(),
                   z_rear=z[:, 2:].mean())
    tot = fx.sum(axis=1)
    row["front_share"] = float(np.mean(fx[:, :2].sum(axis=1)) / np.mean(tot)) if np.mean(tot) else math.nan
    return row


def jobs_of(soils, seeds, duration):
    out = []
    for soil in ("eq15", *soils):
        for seed in range(seeds):
            for prot in ("speed", "power"):
                for d in ("conventional", "optimized"):
                    out.append(("drivelines", soil, seed, d, prot, None, True, duration))
            for u in SPLITS:
                for mp in ((True,) if soil == "eq15" else (True, False)):
                    out.append(("split", soil, seed, "non-optimized", "power", u, mp, duration))
    return out


def _ms(vals):
    a = np.asarray([x for x in vals if x is not None and not (isinstance(x, float) and math.isnan(x))], float)
    if a.size == 0:
        return "–"
    return f"{a.mean():.3f} ± {a.std(ddof=1):.3f}" if a.size > 1 else f"{a.mean():.3f}"


def tables(rows, soils):
    def sel(**kw):
        return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]
    print("\n## drivelines (mean ± sd over seeds)")
    print("| terrain | protocol | conv V_x | opt V_x | opt/conv V_x | conv η_vmp | opt η_vmp | conv MJ/km | opt MJ/km | immobilized |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for soil in ("eq15", *soils):
        for prot in ("speed", "power"):
            c = sorted(sel(part="drivelines", soil=soil, protocol=prot, driveline="conventional"), key=lambda r: r["seed"])
            o = sorted(sel(part="drivelines", soil=soil, protocol=prot, driveline="optimized"), key=lambda r: r["seed"])
            ratio = [b["v_x"] / a["v_x"] for a, b in zip(c, o)]
            imm = sum(r["immobilized"] or r["diverged"] for r in c + o)
            print(f"| {soil} | {prot} | {_ms([r['v_x'] for r in c])} | {_ms([r['v_x'] for r in o])} | {_ms(ratio)} | "
                  f"{_ms([r['eta_vmp'] for r in c])} | {_ms([r['eta_vmp'] for r in o])} | "
                  f"{_ms([r['mj_km'] for r in c])} | {_ms([r['mj_km'] for r in o])} | {imm} |")
    print("\n## split (non-optimized HE-PTU at fixed u, 30 kW; mean ± sd over seeds)")
    print("| terrain | multi-pass | u | V_x | front share ΣF_x | R_c front / rear (N) | sinkage front / rear (cm) |")
    print("|---|---|---|---|---|---|---|")
    for soil in ("eq15", *soils):
        for mp in ((True,) if soil == "eq15" else (True, False)):
            for u in SPLITS:
                rs = sel(part="split", soil=soil, u=u, multipass=mp)
                rc = (f"{np.mean([r['rc_front'] for r in rs]):.0f} / {np.mean([r['rc_rear'] for r in rs]):.0f}"
                      if rs and "rc_front" in rs[0] else "–")
                zz = (f"{100 * np.mean([r['z_front'] for r in rs]):.2f} / {100 * np.mean([r['z_rear'] for r in rs]):.2f}"
                      if rs and "z_front" in rs[0] else "–")
                print(f"| {soil} | {'on' if mp else 'off'} | {u:.3f} | {_ms([r['v_x'] for r in rs])} | "
                      f"{_ms([r['front_share'] for r in rs])} | {rc} | {zz} |")
            best = []
            for seed in sorted({r["seed"] for r in sel(part="split", soil=soil)}):
                rs = sel(part="split", soil=soil, multipass=mp, seed=seed)
                best.append(max(rs, key=lambda r: r["v_x"])["u"])
            print(f"best u per seed ({soil}, multi-pass {'on' if mp else 'off'}): {best}")


def figure(rows, soils, path):
    """V_x against u (mean ± sd over the seeds), a panel a soil, multi-pass on and off."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(soils), figsize=(5.2 * len(soils), 3.8), squeeze=False)
    for ax, soil in zip(axes[0], soils):
        for mp, style in ((True, "o-"), (False, "s--")):
            m = [[r["v_x"] for r in rows if r["part"] == "split" and r["soil"] == soil and r["u"] == u
                  and r["multipass"] == mp] for u in SPLITS]
            ax.errorbar(SPLITS, [np.mean(a) for a in m], yerr=[np.std(a, ddof=1) if len(a) > 1 else 0 for a in m],
                        fmt=style, capsize=3, label=f"multi-pass {'on' if mp else 'off'}")
        ax.set(xlabel="u (fixed HE-PTU ratio; < 1 front-biased)", ylabel="V_x at 30 kW (m/s)", title=soil)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def _typed(r):
    out = dict(r)
    for k in ("seed",):
        out[k] = int(r[k])
    for k in ("v_x", "eta_vmp", "mj_km", "rc_front", "rc_rear", "z_front", "z_rear", "front_share"):
        if r.get(k) not in (None, ""):
            out[k] = float(r[k])
        else:
            out.pop(k, None)
    out["u"] = float(r["u"]) if r["u"] else None
    for k in ("multipass", "immobilized", "diverged"):
        out[k] = r[k] == "True"
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--soils", nargs="+", default=["lete-sand", "north-gower-clayey-loam"])
    ap.add_argument("--out", default="/tmp/soil_study")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--docs", default=None)
    ap.add_argument("--from", dest="src", default=None)
    args = ap.parse_args(argv)
    if args.src:
        with open(args.src) as f:
            rows = [_typed(r) for r in csv.DictReader(f)]
        tables(rows, args.soils)
        if args.docs:
            figure(rows, args.soils, Path(args.docs) / "soil_study.png")
        return
    todo = jobs_of(args.soils, args.seeds, args.duration)
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            rows = list(ex.map(one, todo))
    else:
        rows = [one(j) for j in todo]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "soil_study.csv", "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=keys)
        wr.writeheader()
        wr.writerows(rows)
    tables(rows, args.soils)
    if args.docs:
        docs = Path(args.docs)
        (docs / "data").mkdir(parents=True, exist_ok=True)
        import shutil
        shutil.copy(out / "soil_study.csv", docs / "data" / "soil_study.csv")
        figure(rows, args.soils, docs / "soil_study.png")
    print(f"\n{len(rows)} runs; wrote {out / 'soil_study.csv'}", file=sys.stderr)


if __name__ == "__main__":
    main()
