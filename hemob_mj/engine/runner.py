"""One run end to end: build, step, log to MCAP, summarize (docs/reference/)."""
from __future__ import annotations

import contextlib
import functools
import gc
import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import orjson

from hemob_mj import __version__
from hemob_mj.io.log import DRIVELINE_FIELDS, VEHICLE_FIELDS, WHEEL_FIELDS, McapLog
from hemob_mj.engine.sim import ControllerFailed, DiagBlock, History, Simulation, SimulationDiverged, has_diag
from hemob_mj.engine.task import (END_MARGIN, IMMOBILE_DISTANCE, IMMOBILE_WINDOW, MEAN_FROM,  # noqa: F401 — re-exported
                   STOP_END, STOP_GOAL, STOP_IMMOBILE, STOP_OFF_ROUTE, STOP_ROUTE_END, ImmobilityWatch, Protocol,
                   Stops, end_note, end_x, summarize)
from hemob_mj.physics.terrain import Terrain
from hemob_mj.inputs.vehicle import Vehicle

WRITER_THREAD = True     # build log rows in a writer thread (with a log, on 2+ CPUs)
BLOCK_ROWS = 50          # rows per buffer (0.5 s at 100 Hz: the log's flush period)
BUFFERS = 8              # buffers in flight: the writer may lag (the scene) by 4 s of rows
LIVE_BUFFERS = 2         # … with a live view, whose writer is paced: the stepping runs at most
                         # a block (0.5 s) ahead of the stream, the loss bound of a killed run
SWITCH_INTERVAL = 2e-5   # s, GIL switch interval while a writer thread runs beside the stepping thread
ENGINES = ("auto", "plugin", "kernel")   # run(engine=...); "kernel" is refused (make_simulation)
KERNEL_GONE = ("the numba kernel was removed: the engine plugin, which reproduced it, "
               "steps every run")


def make_simulation(engine: str, vehicle, terrain, driveline, protocol, controller=None, **kw) -> Simulation:
    """The Simulation of a run (hemob_mj.plugin.runs.PluginSimulation). ``engine``: ``auto`` or
    ``plugin`` (the same); ``kernel`` raises EngineUnsupported (KERNEL_GONE)."""
    if engine not in ENGINES:
        raise ValueError(f"engine: one of {', '.join(ENGINES)}, not {engine!r}")
    from hemob_mj.plugin.runs import EngineUnsupported, PluginSimulation
    if engine == "kernel":
        raise EngineUnsupported(f"--engine kernel: {KERNEL_GONE}; use --engine plugin or auto", KERNEL_GONE)
    return PluginSimulation(vehicle, terrain, driveline, protocol, controller=controller, **kw)


@dataclass
class RunResult:
    summary: dict
    history: History
    diverged: SimulationDiverged | None = None
    note: str = ""
    interrupted: Interrupted | None = None
    failed: ControllerFailed | None = None
    time_to_goal: float | None = None     # s, with ``goal``: when the midpoint advanced goal metres
    stopped_immobilized: bool = False     # with ``stop_when_immobilized``: the run ended immobilized


class Interrupted(Exception):
    """A run stopped by SIGINT or SIGTERM; the log is finished, no summary is written."""

    def __init__(self, signum: int, t: float):
        self.signum = signum
        self.t = t
        self.name = signal.Signals(signum).name
        super().__init__(f"stopped by {self.name} at t = {t:.3f} s")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum        # 130 for SIGINT, 143 for SIGTERM


def write_block(sim, buf, cols, log, driveline) -> None:
    """The MCAP messages of a block of rows (``cols``: rows_columns of ``buf``)."""
    if len(cols["t"]) == 0:
        return
    if has_diag(cols["diag"]):
        _register_adaptive(log)
    if isinstance(cols["diag"], DiagBlock) or not has_diag(cols["diag"]):
        texts, topics, _ = _block_json(cols, driveline, _tf_columns(sim, buf, len(cols["t"])))
        log.write_rows(cols["t"], topics, texts)         # the same messages, a row at a time
    else:
        log.write_many(block_messages(sim, buf, cols, driveline))


@functools.lru_cache(maxsize=16)
def _templates(driveline: str):
    """The bytes orjson makes of :func:`row_messages`' dicts, with %b where a number goes:
    /vehicle, /wheels, /driveline, and the built-in adaptive controller's /adaptive."""
    vec = lambda n: b"[" + b",".join([b"%b"] * n) + b"]"
    key = lambda k: b'"%s":' % k.encode()
    veh = b"{" + b",".join(key(k) + b"%b" for k in VEHICLE_FIELDS) + b"}"
    whl = b'{"t":%b,' + b",".join(key(k) + vec(4) for k in WHEEL_FIELDS) + b"}"
    drv = (b'{"t":%b,"driveline":' + orjson.dumps(driveline).replace(b"%", b"%%") + b","
           + b",".join(key(k) + (vec(_WIDTHS[k]) if k in _WIDTHS else b"%b") for k in _DRIVELINE_NUMBERS)
           + b"}")
    adp = (b'{"t":%b,' + b",".join(key(k) + (b"%b" if k == "u_choice" else vec(4)) for k in DiagBlock.KEYS)
           + b"}")
    return veh, whl, drv, adp


_SEP = b"\n"      # between a block's messages in its one text: JSON text holds no raw newline


@functools.lru_cache(maxsize=64)
def _block_template(driveline: str, adaptive: bool, n: int) -> tuple[bytes, tuple]:
    """The text of ``n`` rows' JSON messages (/vehicle, /wheels, /driveline, /adaptive of the
    built-in adaptive controller, /tf), %b for each number and /tf time stamp; and a row's topics."""
    from hemob_mj.io import foxglove as fg
    veh, whl, drv, adp = _templates(driveline)
    row = _SEP.join(([veh, whl, drv, adp] if adaptive else [veh, whl, drv]) + [fg.tf_template()])
    topics = ("/vehicle", "/wheels", "/driveline") + (("/adaptive",) if adaptive else ()) + ("/tf",)
    return _SEP.join([row] * n), topics


def _block_json(cols, driveline, tf) -> tuple[list, tuple, bool]:
    """A block's JSON messages, the bytes orjson makes of :func:`row_messages`' dicts and of
    /tf's (foxglove.frame_transforms of ``tf``, each row's 35 frame numbers). All numbers go
    through one orjson pass (Python's float text: shortest round trip, NaN as null), the /tf
    time stamps' texts replace placeholder columns, and :func:`_block_template` is filled at
    once. Returns the messages, a row's topics and whether /adaptive (a DiagBlock) is among them."""
    from hemob_mj.io import foxglove as fg
    num = lambda v: np.asarray([math.nan if x is None else x for x in v], float) if isinstance(v, list) else v
    adaptive = isinstance(cols["diag"], DiagBlock)
    t = cols["t"]
    parts = ([cols[k] for k in VEHICLE_FIELDS] + [t] + [cols["w_" + k] for k in WHEEL_FIELDS]
             + [t] + [num(cols[k]) for k in _DRIVELINE_NUMBERS])
    if adaptive:
        parts += [t, *cols["diag"].arrays]
    for k in range(len(fg.FRAMES)):     # a frame: a column for its time stamp, its 7 numbers
        parts += [t, tf[:, 7 * k:7 * k + 7]]
    matrix = np.column_stack(parts)
    numbers = orjson.dumps(matrix.ravel(), option=orjson.OPT_SERIALIZE_NUMPY)[1:-1].split(b",")
    width, texts = matrix.shape[1], fg.stamp_texts(t)       # the numbers are row by row
    for k in range(len(fg.FRAMES)):
        numbers[width - 8 * (len(fg.FRAMES) - k)::width] = texts
    template, topics = _block_template(driveline, adaptive, len(t))
    return (template % tuple(numbers)).split(_SEP), topics, adaptive


def _tf_columns(sim, buf, n):
    """The /tf frames' numbers the run wrote into the first ``n`` rows of ``buf``."""
    c = sim.row_cols["tf"]
    return buf[:n, c:c + 7 * len(sim.tf_bodies)]


def block_messages(sim, buf, cols, driveline) -> list:
    """(topic, t, message) of every message of a block, row by row: JSON bytes
    (:func:`_block_json`), except a Python controller's /adaptive, a dict."""
    if len(cols["t"]) == 0:
        return []
    texts, topics, adaptive = _block_json(cols, driveline, _tf_columns(sim, buf, len(cols["t"])))
    diag = cols["diag"]
    ts = cols["t"].tolist()
    m = len(topics)
    if adaptive or not has_diag(diag):
        return [(topic, t, text) for j, t in enumerate(ts) for topic, text in
                zip(topics, texts[j * m:(j + 1) * m])]
    msgs = []
    for j, t in enumerate(ts):
        msgs += zip(topics, (t,) * m, texts[j * m:(j + 1) * m])
        if diag[j] is not None:
            msgs.insert(len(msgs) - 1, ("/adaptive", t, {"t": t, **diag[j]}))   # before /tf
    return msgs


def _cpus() -> int:
    """CPUs this process may run on (its affinity: taskset, a container's cpuset)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class _RowSink(threading.Thread):
    """Builds History columns and MCAP messages from row blocks in its own thread: mj_step
    releases the GIL, so on a second core writing overlaps stepping. Blocks are handled in
    order; the first error is raised by :meth:`close`."""

    def __init__(self, sim, log, driveline, history):
        super().__init__(name="hemob-log", daemon=True)
        import queue
        self.sim, self.log, self.driveline, self.h = sim, log, driveline, history
        self.q = queue.SimpleQueue()
        self.error = None
        self.start()

    def put(self, job):
        """A callable, run in order with the blocks (e.g. the scene message)."""
        self.q.put(job)

    def put_block(self, buf, count, marks, free):
        """A buffer of ``count`` rows (and a Python controller's diagnostics marks) into the
        history and the log; the buffer then goes back to ``free``."""
        self.q.put((buf, count, marks, free))

    def _block(self, buf, count, marks):
        cols = self.sim.rows_columns(buf, count, marks)
        self.h.extend(cols)
        write_block(self.sim, buf, cols, self.log, self.driveline)

    def run(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            try:
                if self.error is not None:
                    continue
                if isinstance(item, tuple):
                    self._block(*item[:3])
                else:
                    item()
            except BaseException as e:  # noqa: BLE001 — handed to the main thread
                self.error = e
            finally:
                if isinstance(item, tuple):
                    item[3].put(item[0])

    def close(self):
        if self.is_alive():
            self.q.put(None)
            self.join()
        if self.error is not None:
            raise self.error


@contextlib.contextmanager
def _frozen_gc():
    """Every live object moved to the GC's permanent generation for the block, so that the
    passes the log's short-lived messages trigger walk only what the run makes."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@contextlib.contextmanager
def _switch_interval(seconds: float | None):
    """Python's GIL switch interval for the block (None: unchanged). The writer thread must
    hand the GIL back as soon as mj_step returns: the default 5 ms would stall stepping."""
    old = sys.getswitchinterval()
    if seconds is not None:
        sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


class _StopOnSignal:
    """SIGINT/SIGTERM set a flag that the run loop polls every log period (main thread only:
    elsewhere Python delivers no signals, and the caller's handlers stay untouched)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = None
        self._old = {}

    def _handler(self, signum, frame):
        self.signum = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


class _WarningLog:
    """MuJoCo's warning handler for the block (the previous one restored after): the text goes
    to the run's own ``MUJOCO_LOG.TXT``, never the working directory's or stderr; without an
    output folder it is dropped (the run loop detects warnings from data.warning)."""

    def __init__(self, out_dir: Path | None):
        self.path = Path(out_dir) / "MUJOCO_LOG.TXT" if out_dir is not None else None
        self._prev = None

    def __enter__(self):
        self._prev = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self)
        return self

    def __exit__(self, *exc):
        mujoco.set_mju_user_warning(self._prev)
        return False

    def __call__(self, msg: str) -> None:
        if self.path is not None:
            with open(self.path, "a") as fh:
                fh.write(f"WARNING {time.strftime('%Y-%m-%d %H:%M:%S')}: {msg}\n")


ADAPTIVE_SCHEMA = {"title": "hemob.AdaptiveEstimate", "type": "object", "properties": {
    "t": {"type": "number"}, "u_choice": {"type": "number"},
    **{k: {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4,
           "description": "FL, FR, RL, RR"} for k in ("mu_hat", "k_hat", "mu_true", "k_true")}}}


_DRIVELINE_NUMBERS = DRIVELINE_FIELDS[2:]      # after "t" and "driveline"
_WIDTHS = {"m_h": 2, "diff_torque_delta": 3, "diff_speed_delta": 3, "diff_power_loss": 3}   # the arrays


def row_messages(r: dict, driveline: str) -> list:
    """The (topic, t, message) of a log row: /vehicle, /wheels, /driveline and, with the
    controller's diagnostics, /adaptive."""
    t = r["t"]
    out = [("/vehicle", t, {k: r[k] for k in VEHICLE_FIELDS}),
           ("/wheels", t, {"t": t, **{k: r["w_" + k] for k in WHEEL_FIELDS}}),
           ("/driveline", t, {"t": t, "driveline": driveline, **{k: r[k] for k in _DRIVELINE_NUMBERS}})]
    if r.get("diag") is not None:
        out.append(("/adaptive", t, {"t": t, **r["diag"]}))
    return out


def _register_adaptive(log: McapLog) -> None:
    if not log.has("/adaptive"):
        log.register("/adaptive", "hemob.AdaptiveEstimate", ADAPTIVE_SCHEMA)


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _rows_loop(sim, n_steps, stop, sink, h, log, driveline, bar, stops_args, warn0, on_step=None,
               on_rows=None):
    """The run loop: each ``run_rows`` call steps many log periods into a preallocated buffer,
    checking the stops at each row (kstate.row_stops, task.stop_row). With ``on_step`` blocks
    are of one row and ``on_step(sim)`` is called after each and at the end.
    ``on_rows(sim, buf, count)`` gets each block's buffer (read only, in this thread, before
    it is refilled). Returns (the stop's reason or None, its time)."""
    import queue
    sim.begin_rows(*stops_args[:3], warn0)
    free = queue.SimpleQueue()
    live = log is not None and log.live is not None
    for _ in range((LIVE_BUFFERS if live else BUFFERS) if sink is not None else 1):
        free.put(np.empty((BLOCK_ROWS if on_step is None else 1, sim.row_cols["width"])))
    base = sim.step_count
    K = sim._K
    reasons = {K.STOP_GOAL: STOP_GOAL, K.STOP_IMMOBILE: STOP_IMMOBILE, K.STOP_END: STOP_END,
               K.STOP_ROUTE_END: STOP_ROUTE_END, K.STOP_OFF_ROUTE: STOP_OFF_ROUTE}
    done = 0
    while done < n_steps:
        if stop.signum is not None:
            raise Interrupted(stop.signum, sim.data.time)
        buf = free.get()
        count, stopped, err = sim.run_rows(n_steps - done, buf)
        done = sim.step_count - base
        why = int(sim._kS[K.S_STOP]) if stopped and err is None else 0
        if why == K.STOP_NONFINITE:
            count -= 1                     # the run loop logs no non-finite row
        t_last = float(buf[count - 1, K.R_T]) if count else None
        if on_rows is not None and count:
            on_rows(sim, buf, count)
        if sink is not None and count:
            # the block's columns, history and messages are built in the writer thread
            sink.put_block(buf, count, sim._row_diag, free)
        else:
            if count:
                cols = sim.rows_columns(buf, count)
                h.extend(cols)
                if log is not None:
                    write_block(sim, buf, cols, log, driveline)
            free.put(buf)
        if bar is not None and count:
            bar.n = round(t_last, 2)
            bar.refresh()
        if on_step is not None and err is None and why != K.STOP_NONFINITE:
            on_step(sim)
        if err is not None:
            raise err
        if why == K.STOP_NONFINITE:
            raise SimulationDiverged(float(buf[count, K.R_T]), "non-finite vehicle state")
        if why:
            return reasons[why], t_last
    return None, None


def _write_summary(out_dir, summary: dict) -> None:
    """summary.json, atomically (a complete run's only)."""
    clean = {k: (_finite(v) if isinstance(v, float) else v) for k, v in summary.items()}
    text = json.dumps(clean, indent=2, allow_nan=False)
    tmp = Path(out_dir) / "summary.json.tmp"
    tmp.write_text(text + "\n")
    tmp.replace(Path(out_dir) / "summary.json")


def _open_log(out_dir, sim, vehicle, terrain, driveline, protocol, duration, name, seed, live=None):
    """The run's McapLog (None without ``out_dir``) and its /scene writer (or None)."""
    if out_dir is None:
        return None, None
    from hemob_mj.io import foxglove as fg
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").unlink(missing_ok=True)    # never leave a stale summary
    # every topic from the start (a live view advertises them as a viewer connects)
    channels = [(topic, schema_name, fg.schema_text(topic)) for topic, (schema_name, _) in fg.SCHEMAS.items()]
    if callable(getattr(sim.controller, "diagnostics", None)):
        channels.append(("/adaptive", "hemob.AdaptiveEstimate", json.dumps(ADAPTIVE_SCHEMA).encode()))
    log = McapLog(out / "run.mcap", metadata={
        "driveline": driveline, "terrain": name, "seed": seed, "protocol": protocol.kind,
        "duration": duration, "vehicle": vehicle.name, "hemob_version": __version__}, live=live,
        channels=channels)
    reach = terrain.scenario.start_x + 1.3 * max(protocol.speed, 10.0) * duration + 20.0
    if not sim.route.default:
        reach = None               # a route may go anywhere on its terrain: the scene shows all of it

    def scene():                 # the log's first message (terrain and vehicle), and its write
        # a live view gets the same scene in parts (each under 1 MiB)
        parts = fg.live_scene(sim, x_max=reach) if live is not None else None
        return functools.partial(log.write, "/scene", 0.0, fg.scene(sim, x_max=reach), latch=True,
                                 live_parts=parts)
    return log, scene


def run(vehicle: Vehicle, terrain: Terrain, driveline: str, protocol: Protocol, duration: float,
        out_dir: str | Path | None = None, terrain_name: str | None = None, seed: int = 0,
        progress: bool = False, controller=None, sim: Simulation | None = None,
        on_step=None, goal: float | None = None, stop_when_immobilized: bool = False,
        live=None, on_rows=None, engine: str = "auto") -> RunResult:
    """Simulate ``duration`` seconds; with ``out_dir`` write run.mcap and summary.json there.

    ``goal`` (m): stop when the midpoint has advanced that far (``RunResult.time_to_goal``).
    ``stop_when_immobilized``: stop as soon as the summary's immobility rule holds (task:
    < 0.5 m over the last 3 s of commanded drive), as mobility maps need.
    A diverging run stops at the first non-finite state; its log is closed readable and the
    result carries the exception. ``on_step(sim)``, ``on_rows(sim, buf, count)``: read-only
    hooks after each row's step and for each block of rows (laid out by ``sim.row_cols``,
    each row's qpos included), as :func:`_rows_loop` calls them (a clip renderer).
    ``live`` (an io.live.LiveView, with ``out_dir``): the log is also served to Foxglove,
    paced to its rate.
    ``engine`` (without ``sim``): :func:`make_simulation`'s.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: one of {', '.join(ENGINES)}, not {engine!r}")
    sim = sim or make_simulation(engine, vehicle, terrain, driveline, protocol, controller=controller)
    driveline = sim.driveline        # its label: the name, or the combination of differentials
    name = terrain_name or terrain.scenario.name
    log, scene = _open_log(out_dir, sim, vehicle, terrain, driveline, protocol, duration, name, seed, live)
    h = History()
    n_steps = round(duration / sim.dt)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=round(duration, 3), unit="sim s", desc=f"{driveline}/{name}",
                   file=sys.stderr, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")
    diverged = interrupted = failed = None
    why = t_stop = None
    wall0 = time.perf_counter()
    x_end = end_x(terrain.length, vehicle.geometry.wheelbase)
    # on a route: its end and its off-route limit stop the run (the terrain covers the route)
    route_stops = (None, math.inf) if sim.route.default else (sim.route.length, sim._setting("OFF_ROUTE"))
    if not sim.route.default:
        x_end = terrain.extent[1]          # the grid's end (or a moving window's range)
    warn0 = int(sim.data.warning.number.sum())
    # a writer thread pays only with an MCAP to write and a second CPU: on one, its GIL
    # hand-offs cost more than writing inline (measured: 19 against 14 µs a step)
    sink = _RowSink(sim, log, driveline, h) if (sim.compiled and log is not None and WRITER_THREAD
                                                and _cpus() > 1) else None
    try:
        with _frozen_gc(), _WarningLog(out_dir), _StopOnSignal() as stop, \
                _switch_interval(SWITCH_INTERVAL if sink is not None else None):
            if scene is not None:
                # ~25 ms of mesh building here, before stepping (it reads the simulation, which
                # mj_step writes without the GIL); its writing in the writer thread
                write = scene()
                sink.put(write) if sink is not None else write()
            # a simulation may bring its own loop (the tests' numpy reference does)
            loop = getattr(sim, "run_loop", None) or _rows_loop
            why, t_stop = loop(sim, n_steps, stop, sink, h, log, driveline, bar,
                               (goal, x_end, stop_when_immobilized, *route_stops), warn0, on_step, on_rows)
    except SimulationDiverged as e:
        diverged = e
    except Interrupted as e:
        interrupted = e
    except ControllerFailed as e:
        failed = e
    finally:
        try:
            if log is not None and (interrupted or diverged or failed or sys.exc_info()[0] is not None):
                log.hurry()         # a live view's pacing ends where the run stopped short
            if sink is not None:
                sink.close()        # every row taken so far is in the log before it closes
        finally:
            if bar is not None:
                bar.n = round(sim.data.time, 2)
                bar.close()
            if log is not None:
                log.close()
    wall = time.perf_counter() - wall0
    time_to_goal = t_stop if why == STOP_GOAL else None
    note = end_note(t_stop, why) if why in (STOP_END, STOP_ROUTE_END, STOP_OFF_ROUTE) else ""
    summary = summarize(sim, h, name, seed, wall, why, None if goal is None else why == STOP_GOAL) if len(h) else {}
    if summary:
        from hemob_mj.physics.terrain import dem_summary
        summary.update(dem_summary(terrain))
        from hemob_mj.engine.soil_params import has_cone_index
        from hemob_mj.physics.nrmm import run_fields
        cone = has_cone_index(getattr(terrain, "scenario", None))
        summary.update(run_fields(sim.v, terrain.scenario.soil, cone))     # a cone-index soil's NRMM verdict
        summary["engine"] = sim.engine
        if cone and hasattr(sim, "cone_bn"):
            summary["bn"] = sim.cone_bn()     # docs/reference/summary.md
    if summary and diverged is not None:
        summary["diverged_at"] = diverged.t
    if summary and note:
        summary["note"] = note
    if summary and (interrupted or failed):
        summary["stopped_at"] = (interrupted or failed).t
    if out_dir is not None and summary and diverged is None and interrupted is None and failed is None:
        _write_summary(out_dir, summary)  # a complete run's only: a diverged run leaves its log alone
    if summary and goal is not None:
        summary["time_to_goal"] = time_to_goal
    return RunResult(summary, h, diverged, note, interrupted, failed, time_to_goal, why == STOP_IMMOBILE)
