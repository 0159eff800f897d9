"""The paper's claims over several terrain seeds, both protocols (docs/reproduction.md).

Runs `hemob compare` (with the adaptive driveline) for seeds 0..N-1 under `speed` and
`power`, collects every run's summary in docs/data/reproduction_runs.csv and prints the
gains of each driveline over the conventional one (mean ± std over seeds) plus each
claim's verdict count. The seed-0 `speed` figures are copied to docs/.

    python scripts/reproduce.py [--seeds 5] [--duration 30] [--out runs/reproduce] [--engine auto]
"""
from __future__ import annotations

import argparse
import csv
import shutil
from pathlib import Path

import numpy as np

from hemob_mj.apps.study import claims, compare

TERRAINS = ("soil", "meadow", "asphalt")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", default="runs/reproduce")
    ap.add_argument("--docs", default="docs")
    ap.add_argument("--engine", default="auto", choices=("auto", "plugin"),
                    help="what steps every run (hemob compare's --engine; both the engine plugin)")
    a = ap.parse_args()
    docs = Path(a.docs)
    (docs / "data").mkdir(parents=True, exist_ok=True)
    all_rows, verdicts = [], {}
    for protocol in ("speed", "power"):
        for seed in range(a.seeds):
            out = Path(a.out) / f"{protocol}-{seed}"
            results, rows, bad = compare(TERRAINS, protocol, seed, a.duration, out, adaptive=True,
                                         progress=False, engine=a.engine)
            assert not bad, bad
            all_rows += rows
            for text, ok, _ in claims(rows, results, TERRAINS, protocol):
                verdicts.setdefault((protocol, text), []).append(bool(ok))
            if protocol == "speed" and seed == 0:
                for f in out.glob("fig*.png"):
                    shutil.copy(f, docs / f.name)
                shutil.copy(out / "report.md", docs / "report_speed_seed0.md")
            if protocol == "power" and seed == 0:
                shutil.copy(out / "report.md", docs / "report_power_seed0.md")
            print(f"done {protocol} seed {seed}", flush=True)
    keys = list(all_rows[0])
    with open(docs / "data" / "reproduction_runs.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(all_rows)

    def val(protocol, terrain, driveline, key, seed):
        for r in all_rows:
            if (r["protocol"], r["terrain"], r["driveline"], r["seed"]) == (protocol, terrain, driveline, seed):
                v = r[key]      # None where a run is too short for it (energy per km under 1 m, ...)
                return np.nan if v is None else v
        return np.nan

    print("\n| protocol | terrain | driveline | V_x gain vs conv (%) | η_vmp gain (%) | energy/km vs conv (%) | 1st-pct WMI | mean u |")
    print("|---|---|---|---|---|---|---|---|")
    for protocol in ("speed", "power"):
        for t in TERRAINS:
            for d in ("optimized", "non-optimized", "adaptive", "conventional"):
                g_v, g_e, g_k, p01, uu = [], [], [], [], []
                for s in range(a.seeds):
                    def gain(k, d=d, s=s, protocol=protocol, t=t):
                        return 100 * (val(protocol, t, d, k, s) / val(protocol, t, "conventional", k, s) - 1)
                    g_v.append(gain("mean_v_x"))
                    g_e.append(gain("mean_eta_vmp"))
                    g_k.append(gain("energy_per_km"))
                    p01.append(val(protocol, t, d, "wmi_p01", s))
                    uu.append(val(protocol, t, d, "mean_u_hept", s))
                f = lambda v: f"{np.mean(v):+.2f} ± {np.std(v):.2f}"
                u = f"{np.nanmean(uu):.3f}" if np.isfinite(uu).any() else "—"
                print(f"| {protocol} | {t} | {d} | {f(g_v)} | {f(g_e)} | {f(g_k)} | "
                      f"{np.mean(p01):.3f} ± {np.std(p01):.3f} | {u} |")
    print("\n| protocol | claim | holds in |")
    print("|---|---|---|")
    for (protocol, text), oks in verdicts.items():
        print(f"| {protocol} | {text} | {sum(oks)}/{len(oks)} seeds |")


if __name__ == "__main__":
    main()
