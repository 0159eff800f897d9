"""Mobility maps: ``hemob sweep SPEC.toml`` and ``hemob map DIR`` (docs/mobility-maps.md).

A sweep runs every combination of the axes' values × drivelines × seeds, each as ``hemob
simulate`` would, on Dask (a LocalCluster of worker processes, or an existing cluster). Each
finished run is committed to ``DIR/results.sqlite`` as the client receives it (the client is
its only writer, WAL mode, synchronous=FULL: a SIGKILL loses no committed run). A rerun with
the same spec runs only the missing keys; a different spec against the same ``--out`` is refused.

A run is **go** when the vehicle's midpoint advanced ``goal`` metres along +x within
``duration`` and it was never immobilized (hemob_mj.engine.task: advanced < 0.5 m over the last
3 s, all with drive commanded, after the launch); it stops at the goal or at immobilization.
Speed made good: goal / time to goal. Unless the scenario sets ``start_speed``, each run starts
rolling at its commanded speed (speed protocol) or POWER_START_SPEED (power), so that a launch is
not an immobilization (docs/mobility-maps.md).
"""
from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hemob_mj import __version__
from hemob_mj.apps.mapdraw import GO, axis_label, draw_go_boundary
from hemob_mj.engine.task import END_MARGIN, energy_per_km, per_km_text

RUN_FIELDS = {"speed": (0.0, 30.0, True), "power": (0.0, 150e3, True), "duration": (0.0, 3600.0, True),
              "goal": (0.0, 20000.0, True)}
SCENARIO_AXES = ("length", "width", "resolution", "grade", "roughness", "variation", "start_x", "start_speed")
POWER_START_SPEED = 1.0   # m/s, a power-protocol run's rolling start where the scenario gives none
# the launch rule (module docstring), part of the fingerprint
LAUNCH_RULE = "rolling start at the commanded speed; immobility after the launch"
SEGMENT_FIELDS = ("x0", "x1", "mu_px", "k", "f_r", "track", "grade")
SOIL_FIELDS = ("ci", "rci")        # axes soil.FIELD: the course's [soil] table (a cone-index soil's strength)
TOP_KEYS = {"name", "drivelines", "seeds", "duration", "goal", "protocol", "speed", "power", "scenario",
            "axes", "vehicle"}
WALL_NOTE_S = 2.0      # s: how often a running sweep adds its wall time to the store's
TIMING = ("wall_time", "steps_per_second")     # the fields that differ between identical runs


class SweepSpecError(ValueError):
    """A sweep spec that cannot run; the message names the file and field (CLI: exit 2)."""


@dataclass
class SweepSpec:
    name: str
    drivelines: list[str]
    seeds: list[int]
    duration: float
    goal: float
    protocol: str
    speed: float
    power: float
    scenario: dict
    axes: list[tuple[str, list]]
    vehicle: str | None
    source: str = ""
    controllers: dict = field(default_factory=dict)     # label → plugins.ControllerSpec

    # -------------------------------------------------------------- derived
    def cells(self) -> list[tuple]:
        return list(itertools.product(*[vals for _, vals in self.axes]))

    def run_params(self, cell) -> dict:
        p = {"duration": self.duration, "goal": self.goal, "speed": self.speed, "power": self.power}
        for (name, _), val in zip(self.axes, cell):
            if name in RUN_FIELDS:
                p[name] = float(val)
        return p

    def scenario_of(self, cell) -> dict:
        sc = json.loads(json.dumps(self.scenario))
        if "start_speed" not in sc:           # not given: a rolling start (LAUNCH_RULE)
            sc["start_speed"] = self.run_params(cell)["speed"] if self.protocol == "speed" else POWER_START_SPEED
        for (name, _), val in zip(self.axes, cell):
            if name in RUN_FIELDS:
                continue
            if name.startswith("segment."):
                _, i, fld = name.split(".")
                sc["segment"][int(i)][fld] = val
            elif name.startswith("soil."):
                sc.setdefault("soil", {})[name.split(".", 1)[1]] = val
            else:
                sc[name] = val
        return sc

    def fingerprint(self) -> str:
        """A stable hash of everything that determines the results."""
        vh = hashlib.sha256(Path(self.vehicle).read_bytes()).hexdigest() if self.vehicle else "default"
        ctrl = {}
        for label, c in sorted(self.controllers.items()):
            src = c.source.rpartition(":")[0]
            ctrl[label] = [c.source, hashlib.sha256(Path(src).read_bytes()).hexdigest()
                           if Path(src).is_file() else ""]
        doc = {"drivelines": self.drivelines, "seeds": self.seeds, "duration": self.duration,
               "goal": self.goal, "protocol": self.protocol, "speed": self.speed, "power": self.power,
               "scenario": self.scenario, "axes": self.axes, "vehicle": vh, "controllers": ctrl,
               "version": __version__, "launch": LAUNCH_RULE}
        dem = (self.scenario.get("terrain") or {}).get("dem")
        if dem and Path(dem).is_file():
            doc["dem"] = hashlib.sha256(Path(dem).read_bytes()).hexdigest()      # the heights, not the name
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]

    def tasks(self, out: Path | None, logs: bool) -> list[dict]:
        fp = self.fingerprint()
        out_tasks = []
        for cell in self.cells():
            sc = self.scenario_of(cell)
            rp = self.run_params(cell)
            for d in self.drivelines:
                for seed in self.seeds:
                    key = hashlib.sha256(json.dumps([fp, list(cell), d, seed], default=str)
                                         .encode()).hexdigest()[:16]
                    out_tasks.append({
                        "key": key, "cell": list(cell), "driveline": d, "seed": seed, "scenario": sc,
                        "protocol": self.protocol, **rp, "vehicle": self.vehicle,
                        "controller": self.controllers.get(d),
                        "log_dir": str(out / "runs" / key) if (logs and out is not None) else None})
        return out_tasks


# ------------------------------------------------------------------ loading and validation
def _err(where: str, msg: str):
    raise SweepSpecError(f"{where}: {msg}")


def spec_header(p: Path, error: type[ValueError], top_keys, default_drivelines: list[str] | None = None,
                labels=None) -> tuple[dict, str, str, list[str]]:
    """(raw table, file name, ``name``, ``drivelines``) of a sweep's or an area's spec, their
    shared header checked: only ``top_keys``, a ``name``, distinct ``drivelines``
    (``default_drivelines`` where they may be left out; ``labels``: the --controller labels
    they may name, None where none). Every error is ``error("FILE: field: …")``."""
    from hemob_mj.physics.driveline import DRIVELINES
    from hemob_mj.inputs.vehicle import read_toml

    w = p.name

    def err(where, msg):
        raise error(f"{w}: {where}: {msg}")
    raw = read_toml(p, error, "SPEC")
    extra = set(raw) - top_keys
    if extra:
        from hemob_mj.inputs.keys import unknown_key
        err(min(extra), unknown_key(min(extra), top_keys))
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip() or not name.isprintable():
        err("name", "required, a printable non-empty string")
    dl = raw.get("drivelines", default_drivelines)
    if not isinstance(dl, list) or not dl or not all(isinstance(x, str) for x in dl):
        err("drivelines", ("required," if default_drivelines is None else "must be")
            + " a non-empty list of driveline names")
    for d in dl:
        if d not in DRIVELINES and d not in (labels or ()):
            err("drivelines", f"{d!r} is not one of {', '.join(DRIVELINES)}"
                + (" nor a --controller label" if labels is not None else ""))
    if len(set(dl)) != len(dl):
        err("drivelines", "lists a driveline twice")
    return raw, w, name, dl


def _number(where, x, lo, hi, lo_open=True):
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        _err(where, f"must be a number, got {type(x).__name__}")
    if not math.isfinite(x):
        _err(where, f"must be finite, got {x}")
    if not ((x > lo if lo_open else x >= lo) and x <= hi):
        _err(where, f"{x:g} is outside the accepted range {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    return float(x)


def _axis_values(where, v) -> list:
    if isinstance(v, list):
        if not v:
            _err(where, "is an empty list")
        if len(v) > 1000:
            _err(where, "has more than 1000 values")
        return v
    if isinstance(v, dict):
        extra = set(v) - {"start", "stop", "num"}
        if extra or set(v) != {"start", "stop", "num"}:
            _err(where, "must be a list or {start, stop, num}" + (f" (unknown key {min(extra)})" if extra else ""))
        a = _number(f"{where}.start", v["start"], -1e9, 1e9)
        b = _number(f"{where}.stop", v["stop"], -1e9, 1e9)
        n = v["num"]
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 1000:
            _err(f"{where}.num", "must be an integer in [1, 1000]")
        return [float(x) for x in np.linspace(a, b, n)]
    _err(where, f"must be a list or {{start, stop, num}}, got {type(v).__name__}")


def _axes_table(raw: dict, w: str) -> dict:
    """The spec's [axes] table: 1 to 3 axes (exit 2 naming ``axes`` otherwise)."""
    axes = raw.get("axes")
    if not isinstance(axes, dict) or not axes:
        _err(f"{w}: axes", "required, a table of 1 to 3 axes")
    if len(axes) > 3:
        _err(f"{w}: axes", f"{len(axes)} axes given; a sweep takes 1 to 3")
    return axes


def _spec_scenario(raw: dict, p: Path, w: str, name: str) -> dict:
    """The spec's ``scenario`` (a table, a relative ``terrain.dem`` beside the spec, or a preset /
    file name), validated, as a table of every scenario field but the seed (and ``start_speed``
    where it gives none: SweepSpec.scenario_of fills it in)."""
    from hemob_mj.physics.terrain import PRESET_NAMES, ScenarioError, load_scenario, scenario_from_dict
    sc = raw.get("scenario", {"name": name})
    if isinstance(sc, str):
        if sc in PRESET_NAMES:
            sc = {"name": sc, "base": sc}
        else:
            sp = (p.parent / sc) if not Path(sc).is_absolute() else Path(sc)
            try:
                sc = load_scenario(sp).model_dump(exclude_unset=True)
            except ScenarioError as e:
                _err(f"{w}: scenario", str(e))
    elif isinstance(sc, dict):
        sc = dict(sc)
        sc.setdefault("name", name)
        t = sc.get("terrain")
        if isinstance(t, dict) and isinstance(t.get("dem"), str) and t["dem"] and not Path(t["dem"]).is_absolute():
            sc["terrain"] = {**t, "dem": str(p.parent / t["dem"])}
    else:
        _err(f"{w}: scenario", "must be a table or a preset / scenario file name")
    try:
        base = scenario_from_dict(sc, base=p.parent)       # a route file beside the spec
    except ScenarioError as e:
        _err(f"{w}: scenario.{str(e).split(':', 1)[0]}", str(e).split(":", 1)[-1].strip())
    sc = json.loads(base.model_dump_json())
    sc.pop("seed", None)
    if "start_speed" not in base.model_fields_set:
        sc.pop("start_speed")
    return sc


def load_spec(path: str | Path, controllers=()) -> SweepSpec:
    """Read and validate a sweep spec; every error names ``FILE: field``. ``controllers``:
    plugins.ControllerSpec objects whose labels may appear in ``drivelines``."""
    from hemob_mj.physics.terrain import ScenarioError, scenario_from_dict
    p = Path(path)
    labels = {c.label: c for c in controllers}
    raw, w, name, dl = spec_header(p, SweepSpecError, TOP_KEYS, labels=labels)
    for label in labels:
        if label not in dl:
            dl.append(label)
    seeds = raw.get("seeds", 1)
    if isinstance(seeds, bool):
        _err(f"{w}: seeds", "must be a count or a list of integers")
    if isinstance(seeds, int):
        if not 1 <= seeds <= 10000:
            _err(f"{w}: seeds", f"count {seeds} is outside [1, 10000]")
        seeds = list(range(seeds))
    elif isinstance(seeds, list) and seeds and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        if any(not 0 <= s < 2**63 for s in seeds) or len(set(seeds)) != len(seeds):
            _err(f"{w}: seeds", "must be distinct integers in [0, 2^63)")
    else:
        _err(f"{w}: seeds", "must be a count or a non-empty list of integers")
    protocol = raw.get("protocol", "speed")
    if protocol not in ("speed", "power"):
        _err(f"{w}: protocol", f"must be 'speed' or 'power', got {protocol!r}")
    run = {}
    for k, default in (("duration", 30.0), ("goal", 40.0), ("speed", 8.0), ("power", 30e3)):
        lo, hi, lo_open = RUN_FIELDS[k]
        run[k] = _number(f"{w}: {k}", raw.get(k, default), lo, hi, lo_open)
    vehicle = raw.get("vehicle")
    if vehicle is not None:
        if not isinstance(vehicle, str):
            _err(f"{w}: vehicle", "must be a path to a vehicle TOML")
        vehicle = str((p.parent / vehicle) if not Path(vehicle).is_absolute() else Path(vehicle))
    sc = _spec_scenario(raw, p, w, name)
    axes_raw = _axes_table(raw, w)
    axes = []
    for aname, v in axes_raw.items():
        where = f"{w}: axes.{aname}"
        if aname in RUN_FIELDS:
            lo, hi, lo_open = RUN_FIELDS[aname]
            vals = [_number(where, x, lo, hi, lo_open) for x in _axis_values(where, v)]
        elif aname in SCENARIO_AXES:
            vals = _axis_values(where, v)
        elif aname.startswith("segment."):
            parts = aname.split(".")
            if len(parts) != 3 or not parts[1].isdigit() or parts[2] not in SEGMENT_FIELDS:
                _err(where, f"a segment axis is segment.I.FIELD, FIELD one of {', '.join(SEGMENT_FIELDS)}")
            if int(parts[1]) >= len(sc["segment"]):
                _err(where, f"the scenario has {len(sc['segment'])} segment(s); I counts from 0")
            vals = _axis_values(where, v)
        elif aname.startswith("soil."):
            if aname.split(".", 1)[1] not in SOIL_FIELDS:
                _err(where, f"a soil axis is soil.FIELD, FIELD one of {', '.join(SOIL_FIELDS)}")
            vals = _axis_values(where, v)
        elif aname in SEGMENT_FIELDS:
            _err(where, f"unknown axis: {aname} is a segment field; give the scenario a [[scenario.segment]] "
                 f"from x0 = 0 to x1 = its length and name the axis \"segment.0.{aname}\"")
        else:
            _err(where, "unknown axis (a scenario field, segment.I.FIELD, soil.FIELD, or speed / power / duration / "
                 "goal)")
        axes.append((aname, vals))
    spec = SweepSpec(name=name, drivelines=list(dl), seeds=seeds, protocol=protocol, scenario=sc, axes=axes,
                     vehicle=vehicle, source=str(p), controllers=labels, **run)
    # every combination's scenario must pass the scenario file's validation before anything runs
    from hemob_mj.inputs.vehicle import VehicleError, load_vehicle
    try:
        veh = load_vehicle(vehicle)
    except VehicleError as e:
        _err(f"{w}: vehicle", str(e))
    for cell in spec.cells():
        scd = spec.scenario_of(cell)
        try:
            s = scenario_from_dict(scd)
        except ScenarioError as e:
            axis = next((a for a, _ in axes if a.split(".")[-1] in str(e) or a in str(e)), None)
            vals = ", ".join(f"{a} = {x}" for (a, _), x in zip(axes, cell))
            _err(f"{w}: axes.{axis}" if axis else f"{w}: scenario", f"at {vals}: {e}")
        _check_goal_fits(w, s, spec.run_params(cell)["goal"], veh)
    return spec


def _check_goal_fits(w: str, s, goal: float, veh) -> None:
    """The goal must fit on the course from start_x, or on a route along it: no longer than
    its polyline (its path is shorter still)."""
    if s.route is not None:
        along = float(np.sum(np.hypot(*np.diff(s.route.points, axis=0).T)))
        if goal > along:
            _err(f"{w}: goal", f"{goal:g} m is longer than the route ({along:.4g} m)")
    elif s.start_x + veh.geometry.wheelbase / 2 + goal + END_MARGIN > s.length:
        _err(f"{w}: goal", f"{goal:g} m from start_x = {s.start_x:g} m does not fit on the {s.length:g} m course")


# ------------------------------------------------------------------ one run, on a worker
_VEHICLES: dict = {}
_MODELS = None        # the worker's MuJoCo scenes (hemob_mj.engine.models.ModelCache), made at its first run


def run_task(task: dict) -> dict:
    """One run of the sweep (executed on a Dask worker). Never raises: a failure is a status."""
    global _MODELS
    t0 = time.perf_counter()
    try:
        from hemob_mj.engine.models import ModelCache
        from hemob_mj.engine.runner import make_simulation, run
        from hemob_mj.engine.task import Protocol
        from hemob_mj.physics.terrain import Terrain, scenario_from_dict
        from hemob_mj.inputs.vehicle import load_vehicle
        vp = task["vehicle"]
        if vp not in _VEHICLES:                     # a worker loads each vehicle file once
            _VEHICLES[vp] = load_vehicle(vp)
        v = _VEHICLES[vp]
        sc = scenario_from_dict({**task["scenario"], "seed": task["seed"]})
        T = Terrain(sc, track=v.geometry.track)
        prot = Protocol(task["protocol"], speed=task["speed"], power=task["power"])
        ctrl = task["controller"].make(v) if task["controller"] is not None else None
        # a worker's runs share its scenes, only the terrain replaced: the same run, bit for bit
        # (hemob_mj.engine.models)
        _MODELS = _MODELS or ModelCache()
        sim = make_simulation(task.get("engine", "auto"), v, T, task["driveline"], prot, controller=ctrl,
                              models=_MODELS)
        res = run(v, T, task["driveline"], prot, task["duration"], out_dir=task["log_dir"],
                  terrain_name=sc.name, seed=task["seed"], controller=ctrl, goal=task["goal"],
                  stop_when_immobilized=True, sim=sim)
        s = dict(res.summary)
        if res.diverged is not None:
            status = "diverged"
        elif res.failed is not None:
            status = f"error: {res.failed}"
        elif res.interrupted is not None:
            status = f"error: {res.interrupted}"
        else:
            status = "ok"
        ttg = res.time_to_goal
        go = bool(status == "ok" and ttg is not None and not res.stopped_immobilized)
        s.pop("time_to_goal", None)
        return {"key": task["key"], "status": status, "go": go, "time_to_goal": ttg,
                "speed_made_good": task["goal"] / ttg if go and ttg else 0.0, "summary": s,
                "task_wall": time.perf_counter() - t0}
    except Exception as e:  # noqa: BLE001 — recorded, the sweep goes on
        return {"key": task["key"], "status": f"error: {type(e).__name__}: {e}"[:500], "go": False,
                "time_to_goal": None, "speed_made_good": 0.0, "summary": {},
                "task_wall": time.perf_counter() - t0}


# ------------------------------------------------------------------ the durable store
class Store:
    """results.sqlite: one row per finished run, committed as it arrives."""

    def __init__(self, path: Path):
        self.path = path
        self.db = sqlite3.connect(path, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (k TEXT PRIMARY KEY, v TEXT)")
        self.db.execute("CREATE TABLE IF NOT EXISTS runs (key TEXT PRIMARY KEY, result TEXT, finished REAL)")

    def meta(self, k):
        row = self.db.execute("SELECT v FROM meta WHERE k = ?", (k,)).fetchone()
        return row[0] if row else None

    def set_meta(self, k, v):
        self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (k, v))

    def done(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT key FROM runs")}

    def add(self, result: dict):
        self.db.execute("INSERT OR REPLACE INTO runs VALUES (?, ?, ?)",
                        (result["key"], json.dumps(result, allow_nan=True), time.time()))

    def results(self) -> dict[str, dict]:
        return {k: json.loads(r) for k, r in self.db.execute("SELECT key, result FROM runs")}

    def close(self):
        self.db.close()


# ------------------------------------------------------------------ the sweep
def sweep(spec: SweepSpec, out: Path, workers: int | None = None, scheduler: str | None = None,
          logs: bool = False, progress: bool = True, say=print) -> dict:
    """Run what is missing from ``out`` on Dask, then write results.csv, cells.csv, the maps
    and report.md. Returns counts."""
    store = open_store(out, spec.fingerprint(), {"spec": json.dumps(spec_doc(spec))}, SweepSpecError)
    tasks = spec.tasks(out, logs)
    have = store.done()
    todo = [t for t in tasks if t["key"] not in have]
    wall = run_durable(store, todo, run_task, workers, scheduler, progress, say, spec.name,
                       f"hemob sweep: {len(todo)} of {len(tasks)} runs to do")
    results = store.results()
    store.close()
    rows = result_rows(spec, tasks, results)
    write_results(rows, spec, out / "results.csv")
    draw(out)
    return {"runs": len(tasks), "ran": len(todo), "failed": sum(r["status"] != "ok" for r in rows),
            "wall": wall}


def check_store(out: Path, fingerprint: str, error: type[Exception], what: str = "sweep") -> None:
    """``error`` if ``out`` holds the store of other work than ``fingerprint``'s (``--check``
    says so before anything runs; nothing is made)."""
    if not (Path(out) / "results.sqlite").is_file():
        return
    store = Store(Path(out) / "results.sqlite")
    try:
        old = store.meta("fingerprint")
    finally:
        store.close()
    if old is not None and old != fingerprint:
        raise error(f"--out: {out} holds a different {what} ({store_name(out)}); "
                    "give another --out or remove it")


def open_store(out: Path, fingerprint: str, meta: dict, error: type[Exception], what: str = "sweep") -> Store:
    """``out``'s results.sqlite for the work of ``fingerprint`` (made, with ``meta``, if new);
    ``error`` if ``out`` holds other work."""
    check_store(out, fingerprint, error, what)
    out.mkdir(parents=True, exist_ok=True)
    store = Store(out / "results.sqlite")
    old = store.meta("fingerprint")
    if old is None:
        store.set_meta("fingerprint", fingerprint)
        for k, v in meta.items():
            store.set_meta(k, v)
        store.set_meta("started", time.strftime("%Y-%m-%d %H:%M:%S"))
    return store


def run_durable(store: Store, todo: list[dict], fn, workers, scheduler, progress, say, label: str,
                intro: str) -> float:
    """``fn`` of each task on Dask (a LocalCluster of ``workers`` processes, or the cluster at
    ``scheduler``), each result committed to ``store`` as it arrives (a worker that dies under
    a run records an error for it). The store's wall time grows every WALL_NOTE_S, so that a
    killed session's time still counts; returns this session's."""
    import os
    import sys
    wall0 = time.perf_counter()
    prev = float(store.meta("wall_time") or 0.0)
    noted = wall0 - WALL_NOTE_S       # the first finished run notes the wall time
    failed = 0
    if todo:
        from dask.distributed import Client, LocalCluster, as_completed
        cluster = None
        if scheduler:
            client = Client(scheduler, timeout="30s")
        else:
            n = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0", silence_logs=50)
            client = Client(cluster)
        try:
            link = client.dashboard_link
        except Exception:  # noqa: BLE001 — no dashboard without bokeh
            link = None
        nw = len(client.scheduler_info().get("workers", {}))
        say(f"{intro} on {nw} worker(s)" + (f"; dashboard {link}" if link else ""))
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(todo), unit="run", desc=label, file=sys.stderr)
        try:
            futs = client.map(fn, todo, key=[f"hemob-{t['key']}" for t in todo], pure=False)
            for fut in as_completed(futs):
                try:
                    r = fut.result()
                except Exception as e:  # noqa: BLE001 — a worker died under this run
                    key = fut.key.removeprefix("hemob-") if isinstance(fut.key, str) else str(fut.key)
                    r = {"key": key, "status": f"error: {type(e).__name__}: {e}"[:500], "go": False,
                         "time_to_goal": None, "speed_made_good": 0.0, "summary": {}}
                store.add(r)
                if (now := time.perf_counter()) - noted >= WALL_NOTE_S:
                    store.set_meta("wall_time", str(prev + now - wall0))
                    noted = now
                if r["status"] != "ok":
                    failed += 1
                if bar is not None:
                    bar.set_postfix(failed=failed, refresh=False)
                    bar.update()
        finally:
            if bar is not None:
                bar.close()
            client.close()
            if cluster is not None:
                cluster.close()
    wall = time.perf_counter() - wall0
    store.set_meta("wall_time", str(prev + wall))
    return wall


def store_name(out: Path) -> str:
    try:
        st = Store(out / "results.sqlite")
        doc = json.loads(st.meta("spec") or "{}")
        st.close()
        return f"'{doc.get('name', '?')}'"
    except Exception:  # noqa: BLE001
        return "?"


def spec_doc(spec: SweepSpec) -> dict:
    return {"name": spec.name, "drivelines": spec.drivelines, "seeds": spec.seeds, "duration": spec.duration,
            "goal": spec.goal, "protocol": spec.protocol, "speed": spec.speed, "power": spec.power,
            "scenario": spec.scenario, "axes": spec.axes, "vehicle": spec.vehicle, "source": spec.source,
            "controllers": {k: c.spec for k, c in spec.controllers.items()}}


SUMMARY_FIELDS = ("terrain", "duration", "distance", "mean_v_x", "mean_eta_vmp", "min_wmi", "min_vmi",
                  "mean_vmi", "energy_in", "energy_brake", "immobilized", "wall_time", "steps_per_second",
                  "hemob_version", "min_wmi_run", "min_vmi_run", "energy_per_km", "energy_per_km_note",
                  "window_from", "no_go_cause", "time_wmi_below_0_3", "engine")
# summary fields present only in some runs (docs/reference/summary.md): columns of results.csv
# where any run has one (results.sqlite keeps each whole summary)
PRESENT_ONLY = ("note", "route_length", "s_route", "vci_1", "vci_50", "nrmm_go")


def result_rows(spec: SweepSpec, tasks, results) -> list[dict]:
    rows = []
    for t in tasks:
        r = results.get(t["key"])
        if r is None:
            continue
        row = {"key": t["key"]}
        for (a, _), val in zip(spec.axes, t["cell"]):
            row[a] = val
        row.update(driveline=t["driveline"], seed=t["seed"], go=r["go"], time_to_goal=r["time_to_goal"],
                   speed_made_good=r["speed_made_good"])
        s = r.get("summary") or {}
        for k in SUMMARY_FIELDS:
            row[k] = s.get(k)
        row.update((k, s[k]) for k in PRESENT_ONLY if s.get(k) is not None)
        row["status"] = r["status"]
        rows.append(row)
    return rows


def write_results(rows, spec: SweepSpec, path: Path):
    keys = (["key"] + [a for a, _ in spec.axes] + ["driveline", "seed", "go", "time_to_goal",
            "speed_made_good"] + list(SUMMARY_FIELDS) + ["status"]
            + [k for k in PRESENT_ONLY if any(k in r for r in rows)])
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    tmp.replace(path)


# ------------------------------------------------------------------ cells, maps, report
def read_results(out: Path):
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    st = Store(out / "results.sqlite") if (out / "results.sqlite").exists() else None
    doc = json.loads(st.meta("spec")) if st and st.meta("spec") else None
    wall = float(st.meta("wall_time") or 0.0) if st else 0.0
    if st:
        st.close()
    return rows, doc, wall


def _f(x):
    try:
        v = float(x)
        return v if math.isfinite(v) else math.nan
    except (TypeError, ValueError):
        return math.nan


def cell_table(rows, axes: list[str], drivelines: list[str]) -> list[dict]:
    groups: dict = {}
    for r in rows:
        groups.setdefault((tuple(r[a] for a in axes), r["driveline"]), []).append(r)
    out = []
    for (cell, d), rs in groups.items():
        go = [r["go"] in ("True", True) for r in rs]
        ok = [r for r in rs if r["status"] == "ok"]
        # energy per km over the ok runs that advanced ≥ 1 m (task.energy_per_km); None where none did
        e_km = [e for e in (energy_per_km(_f(r["energy_in"]), _f(r["distance"])) for r in ok) if e is not None]
        out.append({**dict(zip(axes, cell)), "driveline": d, "p_go": float(np.mean(go)), "n": len(rs),
                    "n_failed": len(rs) - len(ok),
                    "speed_made_good": float(np.mean([_f(r["speed_made_good"]) for r in rs])),
                    "energy_per_km": float(np.nanmean(e_km)) if e_km else None,
                    "min_wmi": float(np.nanmean([_f(r["min_wmi"]) for r in ok])) if ok else math.nan})
    order = {d: i for i, d in enumerate(drivelines)}
    out.sort(key=lambda c: (order.get(c["driveline"], 99), [_f(c[a]) for a in axes]))
    return out


def draw(out: Path, qs_boundary=None) -> None:
    """cells.csv, map_p_go.png, map_speed.png, map_gain.png and report.md from results.csv."""
    rows, doc, wall = read_results(out)
    if not rows:
        raise SweepSpecError(f"DIR: {out}/results.csv has no runs")
    axes = [a for a, _ in doc["axes"]] if doc else [k for k in rows[0] if k not in (
        "key", "driveline", "seed", "go", "time_to_goal", "speed_made_good", "status", *SUMMARY_FIELDS,
        *PRESENT_ONLY)]
    drivelines = doc["drivelines"] if doc else sorted({r["driveline"] for r in rows})
    cells = cell_table(rows, axes, drivelines)
    with open(out / "cells.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(cells[0]))
        w.writeheader()
        w.writerows(cells)
    maps = []
    if len(axes) >= 2:
        maps = _maps(out, cells, axes[:2], drivelines, doc, qs_boundary)
    _report(out, doc, rows, cells, axes, drivelines, wall, maps)


def _grid(cells, axes, d, key, fixed):
    xs = sorted({_f(c[axes[0]]) for c in cells})
    ys = sorted({_f(c[axes[1]]) for c in cells})
    Z = np.full((len(ys), len(xs)), np.nan)
    for c in cells:
        if c["driveline"] != d or any(_f(c[a]) != v for a, v in fixed.items()):
            continue
        Z[ys.index(_f(c[axes[1]])), xs.index(_f(c[axes[0]]))] = c[key]
    return np.array(xs), np.array(ys), Z


def _maps(out, cells, axes, drivelines, doc, qs_boundary):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    extra = [a for a in (c for c in cells[0] if c not in ("driveline", "p_go", "n", "n_failed",
             "speed_made_good", "energy_per_km", "min_wmi")) if a not in axes]
    fixed = {a: _f(cells[0][a]) for a in extra}       # a third axis: its first value
    files = []
    nd = len(drivelines)
    for key, fname, label, cmap, vmin, vmax in (
            ("p_go", "map_p_go.png", "P(go)", "RdYlGn", 0.0, 1.0),
            ("speed_made_good", "map_speed.png", "speed made good (m/s)", "viridis", 0.0, None)):
        fig, axs = plt.subplots(1, nd, figsize=(3.6 * nd + 1, 3.8), squeeze=False, sharey=True,
                                constrained_layout=True)
        vm = vmax if vmax is not None else _scale_top([c[key] for c in cells])
        for i, d in enumerate(drivelines):
            ax = axs[0, i]
            xs, ys, Z = _grid(cells, axes, d, key, fixed)
            im = ax.pcolormesh(_edges(xs), _edges(ys), Z, cmap=cmap, vmin=vmin, vmax=vm, shading="flat")
            if key == "p_go":       # the go line along the cells' edges, not across them
                draw_go_boundary(ax, _edges(xs), _edges(ys), Z, GO)
            if qs_boundary and d in qs_boundary:
                bx, by = qs_boundary[d]
                ax.plot(bx, by, "w--", lw=1.4, label="quasi-static limit")
                ax.legend(loc="lower right", fontsize=7)
            ax.set_title(d, fontsize=10)
            ax.set_xlabel(axis_label(axes[0], doc, wrap=36))
            if i == 0:
                ax.set_ylabel(axis_label(axes[1], doc, wrap=36))
        fig.colorbar(im, ax=axs[0, :].tolist(), label=label, shrink=0.9)
        title = f"{doc['name'] if doc else out.name}: {label}"
        if key == "p_go":
            title += "\n(black: the go/no-go line of 90 % reliability, along the cells' edges)"
        fig.suptitle(title, fontsize=10)
        fig.savefig(out / fname, dpi=110, bbox_inches="tight")
        plt.close(fig)
        files.append(fname)
    # gains over the first driveline
    if nd > 1:
        fig, axs = plt.subplots(2, nd - 1, figsize=(3.6 * (nd - 1) + 1, 6.4), squeeze=False, sharey=True)
        for i, d in enumerate(drivelines[1:]):
            for j, (key, label) in enumerate((("p_go", "ΔP(go)"), ("speed_made_good", "Δ speed made good (m/s)"))):
                ax = axs[j, i]
                xs, ys, Z = _grid(cells, axes, d, key, fixed)
                _, _, Z0 = _grid(cells, axes, drivelines[0], key, fixed)
                D = Z - Z0
                lim = _scale_top(np.abs(D).ravel())
                im = ax.pcolormesh(_edges(xs), _edges(ys), D, cmap="RdBu", vmin=-lim, vmax=lim, shading="flat")
                fig.colorbar(im, ax=ax, label=label)
                same = np.isfinite(D).any() and np.nanmax(np.abs(D)) == 0.0
                ax.set_title(f"{d} − {drivelines[0]}" + (" (no difference)" if same else ""), fontsize=9)
                ax.set_xlabel(axis_label(axes[0], doc, wrap=36))
                if i == 0:
                    ax.set_ylabel(axis_label(axes[1], doc, wrap=36))
        fig.tight_layout()
        fig.savefig(out / "map_gain.png", dpi=110)
        plt.close(fig)
        files.append("map_gain.png")
    return files


def _scale_top(values) -> float:
    """The top of a colour scale: the largest finite value, or 1 where none is above zero."""
    v = np.asarray(values, float)
    top = np.nanmax(v) if np.isfinite(v).any() else 0.0
    return float(top) if top > 0 else 1.0


def _edges(v):
    v = np.asarray(v, float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _report(out, doc, rows, cells, axes, drivelines, wall, maps):
    n_ok = sum(r["status"] == "ok" for r in rows)
    lines = [f"# hemob sweep — {doc['name'] if doc else out.name}", "",
             f"{len(rows)} runs ({n_ok} ok, {len(rows) - n_ok} failed), "
             f"{len({tuple(r[a] for a in axes) for r in rows})} cells × {len(drivelines)} drivelines; "
             f"wall time {wall:.1f} s (all sessions of this sweep).", ""]
    if doc:
        lines += ["## Spec", "", "```json", json.dumps(doc, indent=2, default=str), "```", ""]
    lines += ["## Cells", "", "| " + " | ".join(axes) + " | driveline | P(go) | n | speed made good (m/s) | "
              "energy (MJ/km) | mean min WMI (t ≥ 5 s, or the run if shorter) |", "|" + "---|" * (len(axes) + 6)]
    for c in cells:
        lines.append("| " + " | ".join(f"{_f(c[a]):g}" for a in axes) + f" | {c['driveline']} | {c['p_go']:.2f} | "
                     f"{c['n']} | {c['speed_made_good']:.2f} | {per_km_text(c['energy_per_km'])} | "
                     f"{c['min_wmi']:.3f} |")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["", "## Failed runs", ""] + [f"- `{r['key']}` {r['driveline']} seed {r['seed']}: {r['status']}"
                                                for r in failed[:50]]
    if maps:
        lines += ["", "## Maps", ""] + [f"![{m}]({m})" for m in maps]
    (out / "report.md").write_text("\n".join(lines) + "\n")
