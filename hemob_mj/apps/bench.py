"""``hemob bench``: every driveline and controller scored on the standard maps (docs/bench.md).

Each entry (a built-in driveline, a ``--controller`` plug-in, or either with a vehicle
file's axles, ``NAME@VEHICLE.toml``) runs on the standard maps (hemob_mj.apps.maps) and on
a ``hemob area`` spec if one is given, through hemob_mj.apps.sweep (resumable: a rerun with
the same ``--out`` runs only what is missing). An entry's scores on a map, each with the
per-seed values' mean, standard deviation, minimum and maximum:

* ``go_share_90``: the share of the map's cells whose P(go) over the seeds is ≥ 0.9;
  its spread: ``go_share`` (the share of cells that go with seed s);
* ``speed``: the mean speed made good over the go runs (m/s);
* ``energy_per_km``: the mean energy per km over the go runs (J/km, the cost of a crossing);
* ``wmi_low_time``: the mean time a wheel spends below WMI 0.3 per run (s, the summary's
  ``time_wmi_below_0_3``, over the ``ok`` runs).
* ``speed_common``, ``energy_common``: speed and energy over the crossings (cell and seed) in
  which every entry goes: the same runs for all.
* ``region_share_90`` (the area only): the share of the region's valid units whose P(go) is
  ≥ 0.9, read from the area's units.csv: the figure of the area's report.md. (The area's
  ``go_share_90`` counts its runs' cells: design points × headings for ``surface``, units ×
  headings for ``direct``.)

``bench.csv`` has a row per entry and map (and ``all``: the maps pooled), ``bench.md`` the
league, best first by ``go_share_90`` then speed.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hemob_mj.apps.maps import AXES, DEFAULT_SEEDS, EXTRA_MAPS, MAPS, STANDARD_CELLS, map_spec_text  # noqa: F401 — DEFAULT_SEEDS re-exported
from hemob_mj.apps.sweep import SweepSpecError

MAX_CELLS = 50                # per axis of --cells
RUN_COST_S = 0.8              # s of one worker per map run on a loaded 2-core host: --check's estimate
METRICS = ("go_share", "speed", "energy_per_km", "wmi_low_time", "speed_common", "energy_common")


class BenchError(SweepSpecError):
    """Bench input that cannot run; the message names the option (CLI: exit 2, as a sweep's)."""


@dataclass(frozen=True)
class Entry:
    label: str                 # the combination's name (logs, tables): e.g. optimized+locked-rear
    driveline: str             # the sweep's driveline: a built-in name or a controller's label
    vehicle: str | None        # the vehicle file's absolute path, or None (hemob-4x4)
    controller: object = None  # plugins.ControllerSpec of a plug-in


@dataclass
class BenchPlan:
    entries: list[Entry]
    seeds: int
    cells: tuple[int, int]
    area: str | None = None

    def groups(self) -> list[tuple[str | None, list[Entry]]]:
        """The entries by vehicle file (None first): one sweep a map for each."""
        out: dict = {}
        for e in self.entries:
            out.setdefault(e.vehicle, []).append(e)
        return sorted(out.items(), key=lambda kv: (kv[0] is not None, kv[0] or ""))

    def folders(self) -> list[tuple[str, str, str | None, list[Entry]]]:
        """(folder, map, vehicle, entries) of every sweep: ``band``, ``split``, and
        ``band+<vehicle file's stem>`` … for the entries with a vehicle file."""
        out, stems = [], {}
        for vehicle, entries in self.groups():
            tail = ""
            if vehicle is not None:
                stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(vehicle).stem)
                stems[stem] = stems.get(stem, 0) + 1
                tail = f"+{stem}" + (f"-{stems[stem]}" if stems[stem] > 1 else "")
            for kind in (*MAPS, *EXTRA_MAPS):
                out.append((kind + tail, kind, vehicle, entries))
        return out

    def n_runs(self) -> int:
        g, m = self.cells
        return (len(MAPS) + len(EXTRA_MAPS)) * g * m * len(self.entries) * self.seeds


# ------------------------------------------------------------------ input
def parse_cells(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m or not all(1 <= int(v) <= MAX_CELLS for v in m.groups()):
        raise BenchError(f"--cells: {text!r} is not GRADESxFRICTIONS with each in [1, {MAX_CELLS}] (e.g. 7x6)")
    return int(m.group(1)), int(m.group(2))


def make_plan(drivelines: str | None, controllers=(), seeds: int = DEFAULT_SEEDS, cells: str | None = None,
              area: str | None = None) -> BenchPlan:
    """The bench of ``--drivelines`` (NAME or NAME@VEHICLE.toml, comma-separated; default every
    built-in driveline), the ``--controller`` handles (each also benched on the default vehicle),
    ``--seeds``, ``--cells`` and ``--area``; BenchError names the option."""
    from hemob_mj.inputs.vehicle import VehicleError, load_vehicle
    from hemob_mj.physics.driveline import DRIVELINES, resolve_layout
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 1000:
        raise BenchError(f"--seeds: {seeds!r} is not a count in [1, 1000]")
    grid = parse_cells(cells) if cells is not None else STANDARD_CELLS
    ctrl = {c.label: c for c in controllers}
    items = [x.strip() for x in drivelines.split(",")] if drivelines is not None else list(DRIVELINES)
    if not items or any(not x for x in items):
        raise BenchError(f"--drivelines: {drivelines!r} has an empty name")
    items += [lb for lb in ctrl if lb not in items]
    entries, seen = [], {}
    for item in items:
        name, _, vfile = item.partition("@")
        if name not in DRIVELINES and name not in ctrl:
            raise BenchError(f"--drivelines: {name!r} is not one of {', '.join(DRIVELINES)} nor a --controller label")
        vehicle = None
        if vfile:
            p = Path(vfile).expanduser()
            if not p.is_file():
                raise BenchError(f"--drivelines: {item}: no such vehicle file {vfile}")
            vehicle = str(p.resolve())
        try:
            v = load_vehicle(vehicle)
            label = resolve_layout(name, v.driveline, name in ctrl)[1]
        except (VehicleError, ValueError) as e:
            raise BenchError(f"--drivelines: {item}: {e}") from None
        if label in seen:
            raise BenchError(f"--drivelines: {item} and {seen[label]} are both {label!r}")
        seen[label] = item
        entries.append(Entry(label, name, vehicle, ctrl.get(name)))
    if area is not None:
        check_area(area, entries)
    return BenchPlan(entries, seeds, grid, area)


def check_area(area: str, entries: list[Entry]) -> None:
    """``--area``'s spec checked as ``hemob area --check`` does, and that the bench has a built-in
    driveline on the default vehicle to run on it; BenchError naming ``--area`` and the field."""
    from hemob_mj.apps.area import AreaSpecError, load_area_spec
    from hemob_mj.apps.area_run import plan as area_plan
    from hemob_mj.inputs.dem import DemError
    if not Path(area).is_file():
        raise BenchError(f"--area: no such file {area}")
    try:
        area_plan(load_area_spec(area))
    except (AreaSpecError, DemError) as e:
        raise BenchError(f"--area: {e}") from None
    if not any(e.vehicle is None and e.controller is None for e in entries):
        raise BenchError("--area: no built-in driveline on the default vehicle to run on it")


def area_runs(plan: BenchPlan) -> int:
    """How many runs ``--area``'s spec takes with the bench's built-in drivelines and seeds."""
    from hemob_mj.apps.area import load_area_spec
    from hemob_mj.apps.area_run import plan as area_plan
    names = [e.driveline for e in plan.entries if e.vehicle is None and e.controller is None]
    sp = dataclasses.replace(load_area_spec(plan.area), drivelines=names, seeds=list(range(plan.seeds)))
    _, _, _, design, direct, _ = area_plan(sp)
    return len(design) + len(direct)


def check_text(plan: BenchPlan, workers: int, out) -> str:
    """``--check``'s line: the entries, the number of map (and area) runs and the expected time."""
    n = plan.n_runs()
    na = area_runs(plan) if plan.area else 0
    g, m = plan.cells
    t = (n + na) * RUN_COST_S / workers
    when = f"{t / 60:.0f} min" if t >= 90 else f"{t:.0f} s"
    return (f"ok: {len(plan.entries)} entries ({', '.join(e.label for e in plan.entries)}) × {len(MAPS) + len(EXTRA_MAPS)} maps × "
            f"{g}x{m} cells × {plan.seeds} seeds = {n} map runs" + (f" and {na} area runs" if plan.area else "")
            + f"; about {when} on {workers} worker(s) at ~{RUN_COST_S:g} s a run → {out}")


def check_out(plan: BenchPlan, out: Path) -> None:
    """BenchError naming ``--out`` where a map folder holds another sweep (other entries, seeds
    or cells), as the run would refuse it (sweep.check_store): ``--check`` says so first."""
    import tempfile

    from hemob_mj.apps.sweep import check_store, load_spec
    with tempfile.TemporaryDirectory() as tmp:
        for folder, kind, vehicle, entries in plan.folders():
            f = Path(tmp) / f"{kind}.toml"
            f.write_text(map_spec_text(kind, [e.driveline for e in entries], plan.seeds, plan.cells, vehicle))
            spec = load_spec(f, [e.controller for e in entries if e.controller is not None])
            check_store(out / folder, spec.fingerprint(), BenchError)


# ------------------------------------------------------------------ runs
def run_maps(plan: BenchPlan, out: Path, workers=None, scheduler=None, progress=True, say=print) -> dict:
    """Every map sweep of the plan into ``out/<folder>`` (resumable), then the area, on one
    Dask cluster (``scheduler``'s, or a LocalCluster of ``workers`` started once); returns
    ``by_map`` ({map: [run dicts]} with each run's entry label) and the counts."""
    import contextlib
    from hemob_mj.apps.sweep import Store, load_spec, read_results, sweep
    runs: dict[str, list[dict]] = {}
    counts = {"runs": 0, "ran": 0, "failed": 0, "wall": 0.0, "wall_total": 0.0}
    with contextlib.ExitStack() as stack:
        for folder, kind, vehicle, entries in plan.folders():
            d = out / folder
            d.mkdir(parents=True, exist_ok=True)
            f = d / "spec.toml"
            f.write_text(map_spec_text(kind, [e.driveline for e in entries], plan.seeds, plan.cells, vehicle))
            spec = load_spec(f, [e.controller for e in entries if e.controller is not None])
            if scheduler is None and _missing(spec, d, Store):       # one cluster for every map, if needed
                scheduler = stack.enter_context(_local_cluster(workers))
            res = sweep(spec, d, workers=workers, scheduler=scheduler, progress=progress,
                        say=lambda msg, f=folder: say(f"{f}: {msg}"))
            for k in ("runs", "ran", "failed", "wall"):
                counts[k] += res[k]
            rows, _, wall = read_results(d)
            counts["wall_total"] += wall
            label = {e.driveline: e.label for e in entries}
            a0, a1 = AXES[kind]
            for r in rows:
                runs.setdefault(kind, []).append({
                    "label": label[r["driveline"]], "cell": (r[a0], r[a1]), "vehicle": vehicle,
                    "seed": int(r["seed"]), "go": r["go"] == "True", "status": r["status"],
                    "speed_made_good": _f(r["speed_made_good"]), "energy_per_km": _f(r["energy_per_km"]),
                    "wmi_low_time": _f(r["time_wmi_below_0_3"])})
        if plan.area is not None:
            area_runs, c = run_area(plan, out / "area", workers, scheduler, progress, say)
            runs["area"] = area_runs
            for k in ("runs", "ran", "failed", "wall"):
                counts[k] += c[k]
    return {"by_map": runs, **counts}


def _missing(spec, d: Path, Store) -> bool:
    """Whether the sweep of ``spec`` in ``d`` has runs to do (a store of another sweep: sweep() refuses it)."""
    if not (d / "results.sqlite").exists():
        return True
    st = Store(d / "results.sqlite")
    try:
        return bool({t["key"] for t in spec.tasks(None, False)} - st.done())
    finally:
        st.close()


class _local_cluster:
    """A LocalCluster for the whole bench (sweep() would start one a map): its address."""

    def __init__(self, workers):
        self.workers = workers

    def __enter__(self) -> str:
        import os
        from dask.distributed import LocalCluster
        n = self.workers or os.cpu_count() or 1
        self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                    dashboard_address="127.0.0.1:0", silence_logs=50)
        return self.cluster.scheduler_address

    def __exit__(self, *exc):
        self.cluster.close()


def run_area(plan: BenchPlan, out: Path, workers, scheduler, progress, say):
    """The ``--area`` spec with the bench's built-in drivelines on the default vehicle (plug-ins
    and vehicle files are map-only) and seeds; each (unit or design point, heading) a cell."""
    from hemob_mj.apps.area import load_area_spec
    from hemob_mj.apps.area_run import area, plan as area_plan
    from hemob_mj.apps.sweep import Store
    sp = load_area_spec(plan.area)
    names = [e.driveline for e in plan.entries if e.vehicle is None and e.controller is None]
    if not names:
        raise BenchError("--area: no built-in driveline on the default vehicle to run on it")
    sp = dataclasses.replace(sp, drivelines=names, seeds=list(range(plan.seeds)))
    res = area(sp, out, workers=workers, scheduler=scheduler, progress=progress,
               say=lambda msg: say(f"area: {msg}"))
    region = region_shares(out / "units.csv")
    _, _, _, design, direct, _ = area_plan(sp)
    st = Store(out / "results.sqlite")
    results = st.results()
    st.close()
    runs = []
    for t in design + direct:
        r = results.get(t["key"])
        if r is None:
            continue
        s = r.get("summary") or {}
        cell = (t["kind"], str(t.get("unit", t.get("class"))), t.get("heading", (t.get("grade"), t.get("side"))))
        cell += (t["law"],) if t.get("law") else ()       # a class of both soil laws: each law's runs a cell
        runs.append({"label": t["driveline"], "cell": json.dumps(cell, default=str), "seed": t["seed"],
                     "go": bool(r["go"]), "status": r["status"], "speed_made_good": _f(r["speed_made_good"]),
                     "energy_per_km": _f(s.get("energy_per_km")), "wmi_low_time": _f(s.get("time_wmi_below_0_3")),
                     "region_share_90": region.get(t["driveline"], math.nan)})
    return runs, {k: res[k] for k in ("runs", "ran", "failed", "wall")}


def region_shares(units_csv: Path) -> dict[str, float]:
    """Each driveline's share of the valid units whose P(go) is ≥ 0.9 (units.csv of an area run)."""
    by: dict[str, list[bool]] = {}
    with open(units_csv, newline="") as fh:
        for row in csv.DictReader(fh):
            if row["valid"] == "1":
                by.setdefault(row["driveline"], []).append(float(row["p_go"]) >= 0.9)
    return {d: float(np.mean(v)) for d, v in by.items()}


def _f(x) -> float:
    try:
        v = float(x)
        return v if math.isfinite(v) else math.nan
    except (TypeError, ValueError):
        return math.nan


# ------------------------------------------------------------------ scores
def _mean(xs) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return float(np.mean(xs)) if xs else math.nan


def score(runs: list[dict], seeds, common=None) -> dict:
    """One entry's scores on one map from its runs (dicts with ``cell``, ``seed``, ``go``,
    ``status``, ``speed_made_good``, ``energy_per_km``, ``wmi_low_time``): ``go_share_90`` and,
    for each of METRICS, ``_mean``, ``_std`` (sample; 0 for one seed), ``_min`` and ``_max`` over
    the seeds (NaN where none has a value). ``common``: the (cell, seed) pairs of common_go."""
    cells = sorted({r["cell"] for r in runs}, key=str)
    p_go = {c: np.mean([r["go"] for r in runs if r["cell"] == c]) for c in cells}
    out = {"cells": len(cells), "runs": len(runs), "failed": sum(r["status"] != "ok" for r in runs),
           "go_share_90": float(np.mean([p >= 0.9 for p in p_go.values()])) if cells else math.nan,
           "region_share_90": runs[0].get("region_share_90", math.nan) if runs else math.nan}
    per = {m: [] for m in METRICS}
    for s in seeds:
        rs = [r for r in runs if r["seed"] == s]
        if not rs:
            continue
        go = [r for r in rs if r["go"]]
        per["go_share"].append(float(np.mean([r["go"] for r in rs])))
        per["speed"].append(_mean([r["speed_made_good"] for r in go]))
        per["energy_per_km"].append(_mean([r["energy_per_km"] for r in go]))
        per["wmi_low_time"].append(_mean([r["wmi_low_time"] for r in rs if r["status"] == "ok"]))
        both = [r for r in go if common is not None and (r["cell"], r["seed"]) in common]
        per["speed_common"].append(_mean([r["speed_made_good"] for r in both]))
        per["energy_common"].append(_mean([r["energy_per_km"] for r in both]))
    for m, vals in per.items():
        v = np.array([x for x in vals if math.isfinite(x)])
        out[f"{m}_mean"] = float(v.mean()) if len(v) else math.nan
        out[f"{m}_std"] = float(v.std(ddof=1)) if len(v) > 1 else (0.0 if len(v) else math.nan)
        out[f"{m}_min"] = float(v.min()) if len(v) else math.nan
        out[f"{m}_max"] = float(v.max()) if len(v) else math.nan
    return out


def league(rows: list[dict]) -> list[dict]:
    """Best first: by ``go_share_90``, then the mean speed made good (NaN last), then the label."""
    def key(r):
        sp = r["speed_mean"]
        return (-r["go_share_90"], -(sp if math.isfinite(sp) else -math.inf), r["driveline"])
    return sorted(rows, key=key)


def common_go(runs: list[dict]) -> set:
    """The (cell, seed) pairs in which every entry that ran there goes (and every entry ran)."""
    labels = {r["label"] for r in runs}
    by: dict = {}
    for r in runs:
        by.setdefault((r["cell"], r["seed"]), []).append(r)
    return {k for k, rs in by.items() if {r["label"] for r in rs} == labels and all(r["go"] for r in rs)}


def score_all(plan: BenchPlan, runs: dict[str, list[dict]]) -> list[dict]:
    """bench.csv's rows: per entry, each map's scores and ``all`` (the maps pooled, area excluded:
    its cells are not the maps')."""
    seeds = range(plan.seeds)
    rows = []
    pooled = []
    for kind, rs in runs.items():
        common = common_go(rs)
        for e in plan.entries:
            mine = [r for r in rs if r["label"] == e.label]
            if mine:
                rows.append({"driveline": e.label, "map": kind, **score(mine, seeds, common)})
        if kind in MAPS:
            pooled += [{**r, "cell": (kind, *r["cell"])} for r in rs]
    common = common_go(pooled)
    for e in plan.entries:
        mine = [r for r in pooled if r["label"] == e.label]
        if mine:
            rows.append({"driveline": e.label, "map": "all", **score(mine, seeds, common)})
    return rows


# ------------------------------------------------------------------ outputs
CSV_FIELDS = ["driveline", "map", "cells", "runs", "failed", "go_share_90"] + \
    [f"{m}_{s}" for m in METRICS for s in ("mean", "std", "min", "max")] + ["region_share_90"]


def write_csv(rows, path: Path) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(r[k], float) and math.isnan(r[k]) else r[k]) for k in CSV_FIELDS})
    tmp.replace(path)


def _spread(r, m, fmt, scale=1.0) -> str:
    mean, lo, hi = (r[f"{m}_{s}"] for s in ("mean", "min", "max"))
    if not math.isfinite(mean):
        return "—"
    text = format(mean * scale, fmt)
    return text if lo == hi else f"{text} ({format(lo * scale, fmt)}–{format(hi * scale, fmt)})"


def league_table(rows) -> list[str]:
    lines = ["| rank | driveline | go cells at 90 % | go share per seed | speed made good (m/s) | "
             "energy (MJ/km) | speed where all go (m/s) | energy where all go (MJ/km) | "
             "time below WMI 0.3 (s/run) | runs (failed) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(league(rows), 1):
        lines.append(f"| {i} | `{r['driveline']}` | {100 * r['go_share_90']:.1f} % | "
                     f"{_spread(r, 'go_share', '.1f', 100)} % | {_spread(r, 'speed', '.2f')} | "
                     f"{_spread(r, 'energy_per_km', '.2f', 1e-6)} | {_spread(r, 'speed_common', '.2f')} | "
                     f"{_spread(r, 'energy_common', '.2f', 1e-6)} | {_spread(r, 'wmi_low_time', '.2f')} | "
                     f"{r['runs']} ({r['failed']}) |")
    return lines


def cone_verdicts(runs: list[dict]) -> dict[str, dict]:
    """Per entry on the cone map: NRMM's one-pass verdict at each cell (its cone index ≥ the entry's
    vehicle's VCI_1, the level rule: the grade does not enter it) beside the simulation's (P(go) over
    the seeds ≥ 0.9): {label: {"vci_1", "cells", "agree", "nrmm_only", "sim_only"}}."""
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.nrmm import vehicle_vci
    vci: dict = {}
    by: dict = {}
    for r in runs:
        by.setdefault(r["label"], {}).setdefault(r["cell"], []).append(r["go"])
        vci.setdefault(r["label"], r.get("vehicle"))
    out = {}
    for label, cells in by.items():
        v1 = vehicle_vci(load_vehicle(vci[label])).vci_1
        a = {"vci_1": v1, "cells": len(cells), "agree": 0, "nrmm_only": 0, "sim_only": 0}
        for (grade, ci), gos in cells.items():
            sim, nrmm = float(np.mean(gos)) >= 0.9, float(ci) >= v1
            a["agree" if sim == nrmm else ("nrmm_only" if nrmm else "sim_only")] += 1
        out[label] = a
    return out


def cone_lines(plan: BenchPlan, runs: list[dict]) -> list[str]:
    """bench.md's NRMM lines under the cone map's league."""
    ver = cone_verdicts(runs)
    if not ver:
        return []
    lines = ["NRMM beside it: a cell is NRMM's go where its cone index ≥ the vehicle's VCI_1 (`hemob vci`; the "
             "level rule, blind to the grade), the simulation's where P(go) ≥ 0.9 over the seeds.", "",
             "| driveline | VCI_1 (kPa) | cells where they agree | NRMM go, simulation no-go | NRMM no-go, simulation go |",
             "|---|---|---|---|---|"]
    for e in plan.entries:
        a = ver.get(e.label)
        if a is not None:
            lines.append(f"| `{e.label}` | {a['vci_1']:.1f} | {a['agree']}/{a['cells']} "
                         f"({a['agree'] / a['cells']:.0%}) | {a['nrmm_only']} | {a['sim_only']} |")
    return lines + [""]


def write_md(plan: BenchPlan, rows, path: Path, counts: dict, runs_of: dict | None = None) -> None:
    runs_of = runs_of or {}
    g, m = plan.cells
    lines = ["# hemob bench", "",
             f"{len(plan.entries)} entries × {plan.seeds} seed(s) on the standard maps (band, split) at "
             f"{g} grades × {m} frictions, and the cone-index map (cone) at {g} grades × {m} cone indices"
             + (f" and the area {plan.area}" if plan.area else "") +
             f": {counts['runs']} runs ({counts['ran']} this time, {counts['failed']} failed); wall time of the "
             f"maps' sweeps {counts['wall_total']:.0f} s (all sessions), {counts['wall']:.0f} s this time.", "",
             "Best first by the share of cells that go at 90 % (P(go) ≥ 0.9 over the seeds), then by the "
             "speed made good over the go runs. Each score is the mean over the seeds, with the seeds' "
             "min–max in brackets where they differ. Speed and energy per km: over each entry's go runs, "
             "and over the crossings (cell and seed) in which every entry goes (the same runs for all); "
             "the time below WMI 0.3 (a wheel near its traction limit): per run.", ""]
    maps = ["all"] + [k for k in dict.fromkeys(r["map"] for r in rows) if k != "all"]
    for kind in maps:
        sel = [r for r in rows if r["map"] == kind]
        if not sel:
            continue
        lines += [f"## {'both maps' if kind == 'all' else kind}", ""] + league_table(sel) + [""]
        if kind == "area":
            lines += ["The go cells of the area are its runs' (design point or unit) × heading. The share of "
                      "the region each entry goes at P(go) ≥ 90 % (its units, as the area's report.md): "
                      + ", ".join(f"`{r['driveline']}` {100 * r['region_share_90']:.1f} %" for r in sel
                                  if math.isfinite(r["region_share_90"])) + ".", ""]
        if kind in EXTRA_MAPS:
            lines += cone_lines(plan, runs_of.get(kind, []))
    lines += ["## Maps", ""] + [f"- `{f}/`: map_p_go.png, map_speed.png, map_gain.png, report.md"
                                for f, *_ in plan.folders()]
    if plan.area:
        lines.append("- `area/`: the area's maps and report.md")
    path.write_text("\n".join(lines) + "\n")


def bench(plan: BenchPlan, out: Path, workers=None, scheduler=None, progress=True, say=print) -> dict:
    """Run what is missing of ``plan`` into ``out`` and write bench.csv and bench.md."""
    out.mkdir(parents=True, exist_ok=True)
    res = run_maps(plan, out, workers, scheduler, progress, say)
    rows = score_all(plan, res["by_map"])
    write_csv(rows, out / "bench.csv")
    write_md(plan, rows, out / "bench.md", res, res["by_map"])
    return {k: v for k, v in res.items() if k != "by_map"} | {"rows": rows}
