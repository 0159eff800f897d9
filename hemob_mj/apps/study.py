"""The paper's study (§4; docs/reference/model.md): drivelines × terrains on one realization
each, run in parallel, with summary.csv, the paper's Figs. 2–5 and a claims report."""
from __future__ import annotations

import csv
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hemob_mj.apps.readings import notes
from hemob_mj.physics.driveline import STUDY_DRIVELINES
from hemob_mj.engine.runner import ENGINES, run
from hemob_mj.engine.task import (MEAN_FROM, Protocol, after_ramp, course_length, energy_per_km,  # noqa: F401 — re-exported
                   per_km_text, safe_name, speed_estimate)
from hemob_mj.physics.terrain import PRESET_NAMES, Terrain, load_scenario, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle

SERIES = ("t", "x", "v_x", "eta_vmp", "vmi", "w_wmi", "u_hept", "p_in", "p_brake", "v_a",
          "v_a_star", "s_delta_a", "omega0",
          "w_slip", "w_r_z", "w_f_x", "w_mu_px")      # the last four: the report's readings (apps.readings)
DEFAULT_POWER = 30e3   # W, the power protocol's input power (about the soil demand at 8 m/s)


@dataclass(frozen=True)
class Job:
    driveline: str
    terrain: str
    seed: int
    duration: float
    protocol: str
    speed: float
    power: float
    out: str
    vehicle: str | None
    controller: object = None      # a plugins.ControllerSpec for a user's controller
    scenario: str | None = None    # a scenario file (``terrain`` is then its name)
    engine: str = "auto"           # what steps the physics (runner.make_simulation)


def terrain_length(duration: float, speed_est: float) -> float:
    """A preset course's length (m): :func:`hemob_mj.engine.task.course_length`."""
    return course_length(duration, speed_est)


def study_scenario(terrain: str, seed: int, duration: float, speed_est: float, path: str | None = None):
    """The scenario a study run drives: a preset course sized for the run, or the scenario
    file ``path`` (``terrain`` its name) with ``seed``."""
    if path is not None:
        return load_scenario(path).model_copy(update={"seed": seed})
    return preset_scenario(terrain, seed, course_length(duration, speed_est))


def resolve_terrains(specs, seed: int | None) -> list[tuple[str, str | None, int]]:
    """(name, scenario file or None, seed) of each of compare's ``--terrains``: a preset,
    or a scenario file as ``simulate --terrain`` takes (its own seed unless ``seed``)."""
    out = []
    for t in specs:
        if t in PRESET_NAMES:
            out.append((t, None, 0 if seed is None else seed))
        else:
            sc = load_scenario(t)            # ScenarioError names the file and field
            out.append((sc.name, t, sc.seed if seed is None else seed))
    names = [n for n, _, _ in out]
    for n in names:
        if names.count(n) > 1:
            raise ValueError(f"--terrains: the terrain name {n!r} is given twice")
    return out


def _run_job(job: Job) -> dict:
    v = load_vehicle(job.vehicle)
    speed_est = speed_estimate(job.protocol, job.speed)
    T = Terrain(study_scenario(job.terrain, job.seed, job.duration, speed_est, job.scenario),
                track=v.geometry.track)
    prot = Protocol(job.protocol, speed=job.speed, power=job.power)
    ctrl = job.controller.make(v) if job.controller is not None else None
    res = run(v, T, job.driveline, prot, job.duration, out_dir=job.out, terrain_name=job.terrain,
              seed=job.seed, controller=ctrl, engine=job.engine)
    h = res.history
    series = {k: (h[k] if k in h else None) for k in SERIES}
    fault = res.diverged or res.failed or res.interrupted
    return {"job": job, "summary": res.summary, "series": series,
            "diverged": str(fault) if fault else None,
            "exit": res.interrupted.exit_code if res.interrupted else (1 if res.failed else 3)}


def run_study(terrains, drivelines=STUDY_DRIVELINES, protocol="speed", seed=0, duration=30.0,
              out="runs/compare", speed=8.0, power=DEFAULT_POWER, vehicle=None, jobs=None,
              progress=True, controllers=None, scenarios=None, seeds=None, engine="auto") -> list[dict]:
    """``controllers``: label → plugins.ControllerSpec for drivelines that are users' classes;
    ``scenarios``: terrain name → scenario file, ``seeds``: terrain name → seed, where
    a terrain is not a preset (:func:`resolve_terrains`); ``engine``: what steps every run
    (``auto`` or ``plugin``: runner.make_simulation's)."""
    controllers = controllers or {}
    scenarios, seeds = scenarios or {}, seeds or {}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    todo = [Job(d, t, seeds.get(t, seed), duration, protocol, speed, power,
                str(out / f"{safe_name(d)}-{safe_name(t)}-{seeds.get(t, seed)}"), vehicle, controllers.get(d),
                scenarios.get(t), engine)
            for t in terrains for d in drivelines]
    n = jobs or min(len(todo), os.cpu_count() or 1)
    results = []
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), unit="run", desc=f"compare ({protocol})", file=sys.stderr)
    if n <= 1:
        for j in todo:
            results.append(_run_job(j))
            if bar:
                bar.update()
    else:
        with ProcessPoolExecutor(max_workers=n) as ex:
            for r in ex.map(_run_job, todo):
                results.append(r)
                if bar:
                    bar.update()
    if bar:
        bar.close()
    return results


# ---------------------------------------------------------------------- tables
def summary_rows(results, protocol) -> list[dict]:
    rows = []
    for r in results:
        s = dict(r["summary"])
        s["protocol"] = protocol
        s["energy_per_km"] = energy_per_km(s["energy_in"], s["distance"])     # None below 1 m
        u = r["series"]["u_hept"]
        t = r["series"]["t"]
        sel = after_ramp(t)
        s["mean_u_hept"] = float(np.nanmean(u[sel])) if u is not None and np.isfinite(u[sel]).any() \
            else None
        wmin = r["series"]["w_wmi"][sel].min(axis=1)       # the weakest wheel at each instant
        s["wmi_p01"] = float(np.percentile(wmin, 1))         # depth of the WMI drops
        s["time_wmi_below_0.3"] = float(np.mean(wmin < 0.3))  # share of time with a wheel < 0.3
        s["notes"] = notes(s, r["series"])                   # the console's and report.md's, not the csv's
        rows.append(s)
    return rows


def _sentence(note: str) -> str:
    """A note as a sentence: its first word capitalized where it is a plain word (not a
    quantity's symbol: η_vmp, μ_px, u_hept stay as written)."""
    first = note.split(" ", 1)[0]
    return note[0].upper() + note[1:] if note and first.isascii() and first.isalpha() else note


def write_csv(rows, path: Path):
    keys = ["protocol"] + [k for k in rows[0] if k not in ("protocol", "notes")]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)


def _pick(rows, terrain, driveline):
    for r in rows:
        if r["terrain"] == terrain and r["driveline"] == driveline:
            return r
    return None


def gearing_share(results, terrain):
    """Split ln(η_opt/η_conv) into gearing ln(V_a/V_a*) and slip ln((1−s_δa)/(1−s_δa,conv))."""
    def means(d):
        for r in results:
            if r["job"].terrain == terrain and r["job"].driveline == d:
                s = r["series"]
                sel = after_ramp(s["t"])
                va, vas, vx = s["v_a"][sel], s["v_a_star"][sel], s["v_x"][sel]
                return np.mean(va) / np.mean(vas), np.mean(vx) / np.mean(va)
        return None
    o, c = means("optimized"), means("conventional")
    if o is None or c is None:
        return None
    gear = math.log(o[0] / c[0])
    slip = math.log(o[1] / c[1])
    return gear, slip


def _at_least(a: float, b: float, digits: int = 3) -> bool | None:
    """a ≥ b as evidence: True where a is above b, False where below, None where the two
    are equal to the ``digits`` shown (a tie, e.g. both 0.000, supports nothing)."""
    if round(a, digits) == round(b, digits):
        return None
    return a > b


def _all_of(*verdicts) -> bool | None:
    """False if any comparison fails, else None if any is a tie, else True."""
    if any(v is False for v in verdicts):
        return False
    return None if any(v is None for v in verdicts) else True


def claims(rows, results, terrains, protocol) -> list[tuple[str, bool | None, str]]:
    """The paper's qualitative claims (docs/reference/model.md), each with the measured
    numbers; the verdict None where the numbers tie (inconclusive)."""
    out = []
    g = {}
    for t in terrains:
        o, c, n = (_pick(rows, t, d) for d in ("optimized", "conventional", "non-optimized"))
        if not (o and c and n):
            continue
        eta_ok = o["mean_eta_vmp"] > max(c["mean_eta_vmp"], n["mean_eta_vmp"])
        vx_ok = o["mean_v_x"] > max(c["mean_v_x"], n["mean_v_x"])
        g[t] = 100 * (o["mean_v_x"] / c["mean_v_x"] - 1)
        out.append((f"{t}: optimized η_vmp highest", eta_ok,
                    (f"η_vmp opt {o['mean_eta_vmp']:.4f}, conv {c['mean_eta_vmp']:.4f}, "
                    f"non-opt {n['mean_eta_vmp']:.4f}")))
        out.append((f"{t}: optimized V_x highest", vx_ok,
                    (f"V_x opt {o['mean_v_x']:.3f}, conv {c['mean_v_x']:.3f}, non-opt "
                    f"{n['mean_v_x']:.3f} m/s (gain vs conv {g[t]:+.2f} %)")))
    if all(t in g for t in ("soil", "meadow", "asphalt")):
        ok = g["soil"] > g["meadow"] > g["asphalt"] or (g["soil"] == max(g.values()) and
                                                       g["asphalt"] == min(g.values()))
        out.append(("gain largest on soil, small on asphalt", ok,
                    ", ".join(f"{t} {g[t]:+.2f} %" for t in ("soil", "meadow", "asphalt"))))
    if "soil" in terrains:
        o, c, n = (_pick(rows, "soil", d) for d in ("optimized", "conventional", "non-optimized"))
        if o and c and n:
            # depth of a drop: the 1st percentile of the weakest wheel's WMI (min WMI itself
            # is 0 for every driveline once a wheel saturates in a low-μ patch)
            deepest = c["wmi_p01"] < min(o["wmi_p01"], n["wmi_p01"])
            out.append(("soil: conventional shows the deepest WMI drop, below 0.3",
                        bool(deepest and c["wmi_p01"] < 0.3),
                        (f"1st-percentile WMI conv {c['wmi_p01']:.3f}, opt {o['wmi_p01']:.3f}, "
                        f"non-opt {n['wmi_p01']:.3f}; time with a wheel < 0.3: conv "
                        f"{100 * c['time_wmi_below_0.3']:.1f} %, opt {100 * o['time_wmi_below_0.3']:.1f} %, "
                        f"non-opt {100 * n['time_wmi_below_0.3']:.1f} %; min WMI (t ≥ 5 s) "
                        f"{c['min_wmi']:.3f} / {o['min_wmi']:.3f} / {n['min_wmi']:.3f}")))
            out.append(("soil: optimized never falls below the conventional's margin",
                        _all_of(_at_least(o["wmi_p01"], c["wmi_p01"]), _at_least(o["min_vmi"], c["min_vmi"])),
                        (f"1st-percentile WMI opt {o['wmi_p01']:.3f} vs conv {c['wmi_p01']:.3f}; "
                        f"min VMI (t ≥ 5 s) opt {o['min_vmi']:.3f} vs conv {c['min_vmi']:.3f}")))
    return out


def write_report(rows, results, terrains, protocol, path: Path, duration, seed):
    lines = [f"# hemob compare — protocol `{protocol}`, seed {seed}, {duration:g} s per run", "",
             ("Means, and the minima marked (t ≥ 5 s), are taken after the start ramp (t ≥ 5 s, or "
              "the whole run if shorter); the minima marked (run) over every logged row. Gains are "
              "relative to the conventional driveline. Energy per km is left out (—) for a run that "
              "advanced less than 1 m. Definitions: docs/reference/summary.md and "
              "docs/reference/model.md in hemob's repository."), "",
             "## The paper's claims", "",
             "| claim | verdict | measured |", "|---|---|---|"]
    for text, ok, num in claims(rows, results, terrains, protocol):
        verdict = "holds" if ok else ("inconclusive (the numbers tie)" if ok is None else "does not hold")
        lines.append(f"| {text} | {verdict} | {num} |")
    lines += ["", "## Runs", "",
              ("| terrain | driveline | mean V_x (m/s) | mean η_vmp | mean u | min WMI (t ≥ 5 s) | "
               "min WMI (run) | min VMI (t ≥ 5 s) | energy (MJ/km) | brake energy (kJ) | immobilized |"),
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        u = f"{r['mean_u_hept']:.3f}" if r.get("mean_u_hept") is not None else "—"
        wr = f"{r['min_wmi_run']:.3f}" if r.get("min_wmi_run") is not None else "—"
        lines.append(f"| {r['terrain']} | {r['driveline']} | {r['mean_v_x']:.3f} | "
                     f"{r['mean_eta_vmp']:.4f} | {u} | {r['min_wmi']:.3f} | {wr} | {r['min_vmi']:.3f} | "
                     f"{per_km_text(r.get('energy_per_km'))} | {r['energy_brake'] / 1e3:.1f} | "
                     f"{r['immobilized']} |")
    if protocol == "speed":
        lines += ["", "## Where the `speed` gain comes from", "",
                  ("η_vmp = (V_a/V_a*)·(1 − s_δa): at a fixed ω_0 a front path geared faster (u < 1) "
                  "raises V_a above V_a* by gearing alone. Split of ln(η_opt/η_conv):"), "",
                  "| terrain | gearing ln(V_a/V_a*) | slip ln((1−s_δa)/(1−s_δa,conv)) |", "|---|---|---|"]
        for t in terrains:
            gs = gearing_share(results, t)
            if gs:
                lines.append(f"| {t} | {100 * gs[0]:+.2f} % | {100 * gs[1]:+.2f} % |")
        lines += ["", ("Whether a gain survives at equal input power is the `power` protocol's "
                  "question: `hemob compare --protocol power`.")]
    noted = [r for r in rows if r.get("notes")]
    if noted:
        lines += ["", "## Reading the numbers", "",
                  "What the numbers above that stop a reader mean, run by run (which wheel, when, why):", ""]
        for r in noted:
            lines += [f"- **{r['driveline']} on {r['terrain']}**: " + " ".join(_sentence(n) for n in r["notes"])]
    lines.append("")
    path.write_text("\n".join(lines))


# ---------------------------------------------------------------------- figures
COLORS = {"optimized": "tab:green", "conventional": "tab:red", "non-optimized": "tab:blue",
          "adaptive": "tab:purple"}
SPARE_COLORS = ("tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray", "gold", "black")


def colors_for(drivelines) -> dict:
    """A colour for each driveline: the study's own, then a spare one for each other label
    (a user's controller) in order, so that no two lines share one."""
    out = {d: COLORS[d] for d in drivelines if d in COLORS}
    spare = iter(SPARE_COLORS)
    for d in drivelines:
        if d not in out:
            out[d] = next(spare, None)
    return out


def _series(results, terrain, driveline):
    for r in results:
        if r["job"].terrain == terrain and r["job"].driveline == driveline:
            return r["series"]
    return None


def smooth(y, n=20):
    """Centred moving mean over n log samples (0.2 s at 100 Hz)."""
    if len(y) < n:
        return y
    k = np.ones(n) / n
    pad = np.concatenate([np.full(n // 2, y[0]), y, np.full(n - n // 2 - 1, y[-1])])
    return np.convolve(pad, k, mode="valid")


def figures(results, terrains, drivelines, out: Path, seed: int, duration: float, vehicle=None,
            scenarios=None, seeds=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    v = load_vehicle(vehicle)
    n = len(terrains)
    letters = "abc"
    # Fig. 2: μ_px profiles of the two tracks over the distance driven
    fig, axs = plt.subplots(n, 1, figsize=(9, 2.4 * n), squeeze=False, sharex=False)
    for i, t in enumerate(terrains):
        reach = max((float(np.max(r["series"]["x"])) for r in results if r["job"].terrain == t),
                    default=100.0)
        T = Terrain(study_scenario(t, (seeds or {}).get(t, seed), duration, 25.0, (scenarios or {}).get(t)),
                    track=v.geometry.track)
        sel = (T.x >= 0) & (T.x <= reach + 5)
        ax = axs[i, 0]
        ax.plot(T.x[sel], T.tracks["left"]["mu"][sel], lw=0.9, label="left track")
        ax.plot(T.x[sel], T.tracks["right"]["mu"][sel], lw=0.9, label="right track")
        ax.set_ylabel(r"$\mu_{px}$ (–)")
        ax.set_title(f"{letters[i % 3]}) {t}", loc="left", fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 1.1)
    axs[-1, 0].set_xlabel("x along the course (m)")
    axs[0, 0].legend(loc="lower right", fontsize=8)
    fig.suptitle("Peak friction coefficient of the two tracks "
                 f"(seed {', '.join(sorted({str((seeds or {}).get(t, seed)) for t in terrains}))})")
    fig.tight_layout()
    fig.savefig(out / "fig2_friction.png", dpi=130)
    plt.close(fig)

    colors = colors_for(drivelines)
    for fname, key, ylabel, title in (
            ("fig3_eta_vmp.png", "eta_vmp", r"$\eta_{vmp}$ (–)", "Velocity-based mobility performance index"),
            ("fig4_velocity.png", "v_x", r"$V_x$ (m/s)", "Actual velocity of the vehicle")):
        fig, axs = plt.subplots(n, 1, figsize=(9, 2.6 * n), squeeze=False, sharex=True)
        for i, t in enumerate(terrains):
            ax = axs[i, 0]
            for d in drivelines:
                s = _series(results, t, d)
                if s is not None:
                    y = s[key]
                    if key == "eta_vmp":
                        y = np.where(s["t"] < 1.0, np.nan, y)   # undefined at rest
                    ax.plot(s["t"], y, lw=0.9, color=colors[d], label=d)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{letters[i % 3]}) {t}", loc="left", fontsize=10)
            ax.grid(alpha=0.3)
            if key == "eta_vmp":
                ax.set_ylim(0.6, 1.1)
        axs[-1, 0].set_xlabel("time (s)")
        axs[0, 0].legend(loc="lower right", fontsize=8, ncol=len(drivelines))
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=130)
        plt.close(fig)

    # Fig. 5: WMI of the four wheels and VMI, each driveline, on soil (or the first terrain)
    t = "soil" if "soil" in terrains else terrains[0]
    fig, axs = plt.subplots(len(drivelines), 1, figsize=(9, 2.5 * len(drivelines)), squeeze=False,
                            sharex=True)
    for i, d in enumerate(drivelines):
        s = _series(results, t, d)
        ax = axs[i, 0]
        if s is not None:
            for j, name in enumerate(("FL", "FR", "RL", "RR")):
                ax.plot(s["t"], smooth(s["w_wmi"][:, j]), lw=0.8, label=f"WMI {name}")
            ax.plot(s["t"], smooth(s["vmi"]), color="k", lw=1.4, label="VMI")
        ax.axhline(0.3, color="grey", ls="--", lw=0.8)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("index (–)")
        ax.set_title(f"{chr(ord('a') + i)}) {d}", loc="left", fontsize=10)
        ax.grid(alpha=0.3)
    axs[0, 0].legend(loc="lower right", fontsize=7, ncol=5)
    axs[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"Wheel and vehicle mobility indices on {t} (0.2 s moving means)")
    fig.tight_layout()
    fig.savefig(out / "fig5_wmi_vmi.png", dpi=130)
    plt.close(fig)


def compare(terrains, protocol="speed", seed=0, duration=30.0, out="runs/compare", adaptive=False,
            speed=8.0, power=DEFAULT_POWER, vehicle=None, jobs=None, progress=True, controllers=(),
            drivelines=None, engine="auto"):
    """The study; ``controllers`` (plugins.ControllerSpec) add users' drivelines by label;
    ``drivelines``: the built-in ones to run (default the study's three, STUDY_DRIVELINES).
    ``terrains``: presets or scenario files (:func:`resolve_terrains`; ``seed`` None: 0 for
    a preset, a file's own seed for a file). ``engine``: what steps every run (``auto``,
    or ``plugin``: runner.make_simulation's)."""
    if engine not in ENGINES:
        raise ValueError(f"engine: one of {', '.join(ENGINES)}, not {engine!r}")
    extra = {c.label: c for c in controllers}
    base = tuple(drivelines) if drivelines else STUDY_DRIVELINES
    drivelines = base + (("adaptive",) if adaptive and "adaptive" not in base else ()) + tuple(extra)
    out = Path(out)
    resolved = resolve_terrains(terrains, seed)
    names = [n for n, _, _ in resolved]
    scenarios = {n: p for n, p, _ in resolved if p is not None}
    seeds = {n: sd for n, _, sd in resolved}
    seed = 0 if seed is None else seed
    results = run_study(names, drivelines, protocol, seed, duration, out, speed, power, vehicle,
                        jobs, progress, controllers=extra, scenarios=scenarios, seeds=seeds, engine=engine)
    bad = [r for r in results if r["diverged"] or not r["summary"]]
    rows = summary_rows([r for r in results if r["summary"]], protocol)
    if rows:
        write_csv(rows, out / "summary.csv")
    figures(results, names, drivelines, out, seed, duration, vehicle, scenarios, seeds)
    write_report(rows, results, names, protocol, out / "report.md", duration, seed)
    return results, rows, bad
