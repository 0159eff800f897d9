"""The ``hemob`` command line (docs/reference/commands.md). Exit codes: 0 success, 2 bad input
(one line naming the field), 3 diverged simulation, 1 anything else."""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

# Each command imports its own modules, so that `hemob --help` needs no MuJoCo (docs/performance.md).
from hemob_mj.apps.cliargs import (BadInput, _Parser, _ranged, add_engine, check_compare_out,  # noqa: F401
                                    check_out_dir, check_out_file)
from hemob_mj.physics.driveline_names import DRIVELINES

EXIT_OK, EXIT_ERROR, EXIT_BAD_INPUT, EXIT_DIVERGED = 0, 1, 2, 3


def safe_name(text: str) -> str:
    """:func:`hemob_mj.engine.task.safe_name`, imported only when a command names a folder."""
    from hemob_mj.engine.task import safe_name as name
    return name(text)


def check_fit(vehicle, sc, where: str = "") -> None:
    """BadInput unless the vehicle fits the course; ``where``: ``"FILE: "`` of the scenario."""
    from hemob_mj.engine.task import END_MARGIN
    g = vehicle.geometry
    rear = sc.start_x - g.wheelbase / 2 - vehicle.wheel.tire_radius
    if rear < 0.5:
        raise BadInput(f"start_x: {sc.start_x:g} m puts the rear wheels off the course start "
                       f"(need ≥ {sc.start_x - rear + 0.5:.3g} m for wheelbase {g.wheelbase:g} m)")
    if sc.start_x + g.wheelbase / 2 + END_MARGIN + 1.0 > sc.length:
        raise BadInput(f"length: {sc.length:g} m leaves no room to drive from start_x = "
                       f"{sc.start_x:g} m with wheelbase {g.wheelbase:g} m")
    if g.track / 2 + vehicle.wheel.tire_width + 1.0 > sc.width / 2:
        raise BadInput(f"width: {sc.width:g} m is too narrow for track {g.track:g} m")
    from hemob_mj.physics.terrain import ScenarioError, soils_of
    try:
        soils_of(sc, vehicle.wheel.tire_width, where)
    except ScenarioError as e:
        raise BadInput(str(e)) from None


def _terrain(args, duration, speed_est):
    from hemob_mj.mjcf.model import check_model
    from hemob_mj.engine.task import course_length
    from hemob_mj.physics.terrain import PRESET_NAMES, ScenarioError, Terrain, load_scenario, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    vehicle = load_vehicle(args.vehicle)
    check_model(vehicle)
    if args.terrain in PRESET_NAMES:
        sc = preset_scenario(args.terrain, seed=args.seed if args.seed is not None else 0,
                             length=course_length(duration, speed_est))
    elif args.terrain.endswith(".toml") or os.path.exists(args.terrain):
        sc = load_scenario(args.terrain)
        if args.seed is not None:
            sc = sc.model_copy(update={"seed": args.seed})
    else:
        raise BadInput(f"--terrain: {args.terrain!r} is neither a preset "
                       f"({', '.join(PRESET_NAMES)}) nor a scenario .toml file")
    where = "" if args.terrain in PRESET_NAMES else f"{Path(args.terrain).name}: "
    check_fit(vehicle, sc, where)
    try:        # built for --check too: that checks what the scenario's rasters hold
        return vehicle, Terrain(sc, track=vehicle.geometry.track), sc, sc.name
    except ScenarioError as e:
        raise BadInput(f"{where}{e}") from None


def _controller(args, vehicle=None):
    """(label, ControllerSpec or None) of simulate's --driveline / --controller pair."""
    from hemob_mj.apps.controller_plugins import PluginError, resolve
    specs = args.controller or []
    if len(specs) > 1:
        raise BadInput("--controller: a run takes one controller; give it once")
    if not specs:
        return args.driveline, None
    if args.driveline is not None:
        raise BadInput(f"--driveline: {args.driveline!r} names a built-in controller, and --controller "
                       "replaces it; give one of the two")
    try:
        cs = resolve(specs[0])
    except PluginError as e:
        raise BadInput(str(e)) from None
    return cs.label, cs


def _protocol(args):
    """simulate's and render's protocol (--speed or --power) and the speed the course's length assumes."""
    from hemob_mj.engine.task import POWER_SPEED_ESTIMATE, Protocol
    if args.power is not None:
        return Protocol("power", speed=args.speed or 8.0, power=args.power), POWER_SPEED_ESTIMATE
    protocol = Protocol("speed", speed=args.speed or 8.0)
    return protocol, protocol.speed


def _make(cspec, vehicle):
    """The controller of a --controller spec for ``vehicle`` (None for none); its errors are bad input."""
    from hemob_mj.apps.controller_plugins import PluginError
    try:
        return None if cspec is None else cspec.make(vehicle)
    except PluginError as e:
        raise BadInput(str(e)) from None


def _driveline_label(driveline, vehicle, controller_label=None) -> str:
    """The run's driveline label from --driveline (or a --controller's label) and the vehicle
    file's [driveline] parts (docs/drivelines.md); a file that names them may stand without
    --driveline, and a disagreement is a VehicleError naming ``driveline.<part>``."""
    from hemob_mj.physics.driveline import PARTS, resolve_layout
    named = any(getattr(vehicle.driveline, p) is not None for p in PARTS)
    if driveline is None and controller_label is None and not named:
        raise BadInput("--driveline: required (one of " + ", ".join(DRIVELINES) +
                       ") unless --controller is given or the --vehicle file's [driveline] names "
                       "center, front_axle or rear_axle")
    return resolve_layout(controller_label or driveline, vehicle.driveline, controller_label is not None)[1]


def _report_stop(cmd: str, res, out: Path | None) -> int | None:
    """The exit code and message of a run that did not finish, else None."""
    kept = f" (log kept: {out / 'run.mcap'})" if out is not None else ""
    if res.interrupted is not None:
        say(f"hemob {cmd}: {res.interrupted}{kept}")
        return res.interrupted.exit_code
    if res.failed is not None:
        say(f"hemob {cmd}: {res.failed}{kept}")
        return EXIT_ERROR
    if res.diverged is not None:
        say(f"hemob {cmd}: {res.diverged}{kept}")
        return EXIT_DIVERGED
    return None


def _live_view(args):
    """simulate's live view (--live, --host, --port, --rate), its address checked; None without
    --live. Its address is printed when the run starts its server (hemob_mj.io.live)."""
    if not args.live:
        return None
    from hemob_mj.io.live import DEFAULT_HOST, DEFAULT_PORT, LiveError, LiveView

    def announce(view):
        if not args.quiet:
            print(f"hemob simulate: live view on ws://{view.host}:{view.port} (Foxglove: open connection)",
                  file=sys.stderr)
    view = LiveView(args.host or DEFAULT_HOST, DEFAULT_PORT if args.port is None else args.port,
                    1.0 if args.rate is None else args.rate, on_start=announce)
    try:
        view.check()
    except LiveError as e:
        raise BadInput(str(e)) from None
    return view


def _engine_simulation(args, vehicle, terrain, driveline, protocol, ctrl):
    """simulate's Simulation for ``--engine`` (runner.make_simulation); what the engine plugin
    cannot run is bad input naming --engine."""
    from hemob_mj.engine.runner import make_simulation
    from hemob_mj.plugin import PluginError
    from hemob_mj.plugin.runs import EngineUnsupported
    try:
        sim = make_simulation(args.engine, vehicle, terrain, driveline, protocol, ctrl)
    except EngineUnsupported as e:
        raise BadInput(str(e)) from None
    except PluginError as e:
        raise BadInput(f"--engine {args.engine}: {e}") from None
    return sim


def cmd_simulate(args) -> int:
    from hemob_mj.engine.runner import run
    from hemob_mj.io.live import LiveError
    label, cspec = _controller(args)
    given = [f"--{k}" for k in ("host", "port", "rate") if getattr(args, k) is not None]
    if given and not args.live:
        raise BadInput(f"{given[0]}: only with --live")
    protocol, speed_est = _protocol(args)
    vehicle, terrain, sc, name = _terrain(args, args.duration, speed_est)
    label = _driveline_label(args.driveline, vehicle, cspec.label if cspec is not None else None)
    seed = sc.seed
    out = check_out_dir(args.out or f"runs/{safe_name(label)}-{safe_name(name)}-{seed}")
    ctrl = _make(cspec, vehicle)
    if not args.quiet:
        from hemob_mj.physics.terrain import dem_notes
        for line in dem_notes(terrain):
            print(f"hemob simulate: {line}", file=sys.stderr)
    sim = _engine_simulation(args, vehicle, terrain, cspec.label if cspec is not None else args.driveline,
                             protocol, ctrl)
    if args.check:
        if not args.quiet:
            print(f"ok: {label} on {name} (seed {seed}), vehicle {vehicle.name}, "
                  f"{args.duration:g} s → {out}")
        return EXIT_OK
    live = _live_view(args)
    try:
        res = run(vehicle, terrain, cspec.label if cspec is not None else args.driveline, protocol,
                  args.duration, out_dir=out,
                  terrain_name=name, seed=seed, progress=sys.stderr.isatty() and not args.quiet,
                  controller=ctrl, live=live, sim=sim)
    except LiveError as e:      # the port taken since it was checked: exit 2, before run.mcap
        raise BadInput(str(e)) from None
    finally:
        if live is not None:
            live.stop()
    code = _report_stop("simulate", res, out)
    if code is not None:
        return code
    s = res.summary
    if res.note:
        print(f"hemob simulate: note: {res.note}", file=sys.stderr)
    if not args.quiet:
        from hemob_mj.engine.task import minima_text, per_km_text, window_label
        print(f"{s['driveline']} on {s['terrain']} (seed {s['seed']}): {s['duration']:.1f} s, "
              f"{s['distance']:.1f} m; {window_label(s.get('window_from', 5.0))}: mean V_x {s['mean_v_x']:.3f} m/s, "
              f"mean η_vmp {_num_text(s['mean_eta_vmp'], '.4f')}; {minima_text(s)}; "
              f"energy {per_km_text(s.get('energy_per_km'), suffix=' MJ/km')}; "
              f"{s['steps_per_second']:.0f} steps/s → {out}")
        from hemob_mj.apps.readings import notes, verdicts
        for n in verdicts(s):
            print(n)
        for n in notes(s, res.history):
            print(f"  note: {n}")
    return EXIT_OK


COMPARE_DEFAULTS = {"terrains": "soil,meadow,asphalt", "duration": 30.0, "adaptive": False, "power": None,
                    "vehicle": None, "controllers": []}


def compare_params(args, specs) -> dict:
    """What determines a compare's results (kept as DIR/compare.json)."""
    out = {"terrains": args.terrains, "protocol": args.protocol, "seed": args.seed,
           "duration": args.duration, "adaptive": bool(args.adaptive), "power": args.power,
           "vehicle": args.vehicle, "controllers": [c.spec for c in specs]}
    # drivelines and engine only where given, so that the default study's compare.json is unchanged
    if getattr(args, "drivelines", None) is not None:
        out["drivelines"] = args.drivelines
    if getattr(args, "engine", "auto") != "auto":
        out["engine"] = args.engine
    return out


def compare_out(params: dict, labels) -> str:
    """compare's default folder: ``runs/compare-<protocol>-<seed>``, with what differs from the
    default study appended, so that another compare never takes the study's folder."""
    parts = [f"compare-{params['protocol']}-{params['seed'] if params['seed'] is not None else 0}"]
    if params["duration"] != COMPARE_DEFAULTS["duration"]:
        parts.append(f"{params['duration']:g}s")
    if params["terrains"] != COMPARE_DEFAULTS["terrains"]:
        parts.append("+".join(safe_name(Path(t.strip()).stem) for t in params["terrains"].split(",") if t.strip()))
    if params["adaptive"]:
        parts.append("adaptive")
    if params["power"] is not None:
        parts.append(f"{params['power']:g}W")
    if params["vehicle"] is not None:
        parts.append(safe_name(Path(params["vehicle"]).stem))
    if params.get("drivelines") is not None:
        parts.append(safe_name(params["drivelines"].replace(",", "+")))
    if params.get("engine") is not None:
        parts.append(params["engine"])
    parts += [safe_name(label) for label in labels]
    return "runs/" + "-".join(parts)[:150]


def cmd_model(args) -> int:
    from hemob_mj.apps.scene_export import export
    return export(args, *_terrain(args, args.duration, 8.0))


def cmd_compare(args) -> int:
    import json

    from hemob_mj.apps.study import DEFAULT_POWER, compare, resolve_terrains
    terrains = [t.strip() for t in args.terrains.split(",") if t.strip()]
    if not terrains:
        raise BadInput("--terrains: give at least one of soil, meadow, asphalt or a scenario .toml file")
    from hemob_mj.mjcf.model import check_model
    from hemob_mj.apps.controller_plugins import PluginError, resolve
    from hemob_mj.physics.terrain import PRESET_NAMES, load_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    vehicle = load_vehicle(args.vehicle)
    check_model(vehicle)
    for t in terrains:
        if t not in PRESET_NAMES and not (t.endswith(".toml") or os.path.exists(t)):
            raise BadInput(f"--terrains: {t!r} is neither a preset ({', '.join(PRESET_NAMES)}) "
                           "nor a scenario .toml file")
        if t not in PRESET_NAMES:
            check_fit(vehicle, load_scenario(t), f"{Path(t).name}: ")
    try:
        resolve_terrains(terrains, args.seed)
    except ValueError as e:          # a bad scenario file, or a name given twice
        raise BadInput(str(e)) from None
    specs = []
    for spec in args.controller or []:
        try:
            cs = resolve(spec)
        except PluginError as e:
            raise BadInput(str(e)) from None
        _make(cs, vehicle)
        if cs.label in [c.label for c in specs]:
            raise BadInput(f"--controller {spec}: label {cs.label!r} is given twice")
        specs.append(cs)
    drivelines = None
    if args.drivelines is not None:
        drivelines = [d.strip() for d in args.drivelines.split(",") if d.strip()]
        if not drivelines:
            raise BadInput("--drivelines: give a comma list of distinct drivelines (" + ", ".join(DRIVELINES) + ")")
        twice = [d for i, d in enumerate(drivelines) if d in drivelines[:i]]
        if twice:
            raise BadInput(f"--drivelines: {twice[0]!r} is given twice")
        for d in drivelines:
            if d not in DRIVELINES:
                raise BadInput(f"--drivelines: {d!r} is not one of {', '.join(DRIVELINES)}")
            _driveline_label(d, vehicle)
    from hemob_mj.physics.driveline import STUDY_DRIVELINES
    for d in [*(drivelines or STUDY_DRIVELINES), *(["adaptive"] if args.adaptive else [])]:
        _driveline_label(d, vehicle)        # the vehicle file's differentials must agree with each
    params = compare_params(args, specs)
    out = check_out_dir(args.out or compare_out(params, [c.label for c in specs]))
    check_compare_out(out, params, args.force)
    if args.check:
        if not args.quiet:
            print(f"ok: compare on {', '.join(terrains)} ({args.protocol}), "
                  f"{len(specs)} user controller(s) → {out}")
        return EXIT_OK
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(json.dumps(params, indent=2) + "\n")
    from hemob_mj.plugin.runs import EngineUnsupported
    try:
        _results, rows, bad = compare(terrains, args.protocol, args.seed, args.duration, out,
                                     adaptive=args.adaptive, power=args.power or DEFAULT_POWER,
                                     vehicle=args.vehicle, jobs=args.jobs,
                                     progress=sys.stderr.isatty() and not args.quiet,
                                     controllers=specs, drivelines=drivelines, engine=args.engine)
    except EngineUnsupported as e:       # a run the engine plugin cannot drive
        raise BadInput(str(e)) from None
    if args.video and not bad:
        from hemob_mj.apps import render
        from hemob_mj.apps.study import STUDY_DRIVELINES, study_scenario
        from hemob_mj.engine.task import POWER_SPEED_ESTIMATE, Protocol
        from hemob_mj.physics.terrain import Terrain
        v = load_vehicle(args.vehicle)
        t0, path0, seed0 = resolve_terrains(terrains[:1], args.seed)[0]
        T = Terrain(study_scenario(t0, seed0, args.duration, POWER_SPEED_ESTIMATE, path0), track=v.geometry.track)
        prot = Protocol(args.protocol, power=args.power or DEFAULT_POWER)
        render.render_side_by_side(v, T, list(STUDY_DRIVELINES), prot, args.duration,
                                   out / f"side_by_side_{safe_name(t0)}.mp4",
                                   progress=sys.stderr.isatty() and not args.quiet)
    if not args.quiet:
        from hemob_mj.engine.task import minima_text, per_km_text
        for r in rows:
            print(f"{r['terrain']:8s} {r['driveline']:14s} V_x {r['mean_v_x']:6.3f} m/s  η_vmp "
                  f"{r['mean_eta_vmp']:.4f}  {minima_text(r)}  "
                  f"{per_km_text(r.get('energy_per_km'), suffix=' MJ/km')}")
        for r in rows:
            for n in r.get("notes", ()):
                print(f"  note: {r['driveline']} on {r['terrain']}: {n}")
        print(f"→ {out}/summary.csv, report.md, fig2_friction.png … fig5_wmi_vmi.png")
    if bad:
        for r in bad:
            say(f"hemob compare: {r['job'].driveline} on {r['job'].terrain}: {r['diverged']}")
        return max(r.get("exit", EXIT_DIVERGED) for r in bad)
    return EXIT_OK


def cmd_render(args) -> int:
    from hemob_mj.physics.driveline import DRIVELINES, STUDY_DRIVELINES
    _, cspec = _controller(args)       # --controller: one run of it, instead of --driveline
    if cspec is not None:
        drivelines = [cspec.label]
    elif args.driveline is None:
        drivelines = [None]            # the --vehicle file's [driveline] must define it (below)
    elif args.driveline == "all":
        drivelines = list(STUDY_DRIVELINES)
    else:
        drivelines = [d.strip() for d in args.driveline.split(",")]
    for d in drivelines if cspec is None else ():
        if d is not None and d not in DRIVELINES:
            raise BadInput(f"--driveline: {d!r} is not one of {', '.join(DRIVELINES)} (or 'all', or a "
                           "comma list for a side-by-side clip)")
    for name in ("width", "height"):
        if getattr(args, name) % 2:
            raise BadInput(f"--{name}: must be even for H.264 (got {getattr(args, name)})")
    protocol, speed_est = _protocol(args)
    vehicle, terrain, sc, name = _terrain(args, args.duration, speed_est)
    ctrl = _make(cspec, vehicle)
    labels = ([_driveline_label(None, vehicle, cspec.label)] if cspec is not None
              else [_driveline_label(d, vehicle) for d in drivelines])
    out = check_out_file(args.out or (f"runs/{safe_name('-'.join(labels))}-{safe_name(name)}-{sc.seed}.mp4"),
                         suffixes=(".mp4",))
    from hemob_mj.apps import render
    if args.check:
        problems = render.check_ready()
        if problems:
            for p in problems:
                say(f"hemob render: cannot render: {p}")
            return EXIT_ERROR
        if not args.quiet:
            print(f"ok: render {', '.join(labels)} on {name} → {out} (encoder and "
                  f"MUJOCO_GL={os.environ.get('MUJOCO_GL', 'egl')} renderer ready)")
        return EXIT_OK
    out.parent.mkdir(parents=True, exist_ok=True)
    progress = sys.stderr.isatty() and not args.quiet
    if len(drivelines) == 1:
        res, n = render.render_run(vehicle, terrain, drivelines[0], protocol, args.duration, out,
                                   args.width, args.height, args.fps, args.arrows,
                                   progress=progress, terrain_name=name, seed=sc.seed,
                                   camera=args.camera, wheel=args.wheel, plots=args.plots,
                                   controller=ctrl)
        code = _report_stop("render", res, None)
        if code is not None:
            return code
    else:
        from hemob_mj.engine.sim import SimulationDiverged
        try:
            n = render.render_side_by_side(vehicle, terrain, drivelines, protocol, args.duration,
                                           out, args.width, args.height, args.fps, args.arrows,
                                           progress=progress, camera=args.camera, wheel=args.wheel,
                                           plots=args.plots)
        except SimulationDiverged as e:
            print(f"hemob render: {e}", file=sys.stderr)
            return EXIT_DIVERGED
    if not args.quiet:
        print(f"{n} frames → {out}")
    return EXIT_OK


def check_scheduler(address: str | None) -> None:
    if address is not None and not address.startswith(("tcp://", "tls://", "ws://", "wss://")):
        raise BadInput(f"--scheduler: {address!r} is not a scheduler address like tcp://HOST:8786")


def on_dask(args, fn, *a, **kw):
    """``fn(*a, **kw)`` on Dask as ``--workers``/``--scheduler`` say, with a progress bar on a
    terminal (none with ``--quiet``); an unreachable scheduler is bad input."""
    try:
        return fn(*a, workers=args.workers, scheduler=args.scheduler,
                  progress=sys.stderr.isatty() and not args.quiet,
                  say=(lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr)), **kw)
    except OSError as e:
        if args.scheduler:
            raise BadInput(f"--scheduler: cannot reach {args.scheduler}: {e}") from None
        raise


def cmd_sweep(args) -> int:
    from hemob_mj.apps.controller_plugins import PluginError, resolve
    from hemob_mj.apps.sweep import load_spec, sweep
    specs = []
    for spec in args.controller or []:
        try:
            cs = resolve(spec)
        except PluginError as e:
            raise BadInput(str(e)) from None
        specs.append(cs)
    sp = load_spec(args.spec, specs)
    out = check_out_dir(args.out or f"runs/sweep-{safe_name(sp.name)}")
    check_scheduler(args.scheduler)
    n_tasks = len(sp.cells()) * len(sp.drivelines) * len(sp.seeds)
    if args.check:
        if not args.quiet:
            print(f"ok: {sp.name}: {len(sp.cells())} cells × {len(sp.drivelines)} drivelines × "
                  f"{len(sp.seeds)} seeds = {n_tasks} runs → {out}")
        return EXIT_OK
    res = on_dask(args, sweep, sp, out, logs=args.logs)
    if not args.quiet:
        print(f"{res['runs']} runs ({res['ran']} this time, {res['failed']} failed) in {res['wall']:.1f} s "
              f"→ {out}/results.csv, " + _written(out, ("cells.csv", "map_p_go.png", "map_speed.png",
                                                         "map_gain.png", "report.md")))
    return EXIT_OK


def _written(d: Path, names) -> str:
    """Those of ``names`` that ``d`` holds (a map is drawn for 2 axes only)."""
    return ", ".join(n for n in names if (Path(d) / n).is_file())


def cmd_area(args) -> int:
    from hemob_mj.apps.area import load_area_spec, write_example
    from hemob_mj.apps.area_run import area, plan
    if args.example is not None:
        if args.spec is not None:
            raise BadInput("--example: writes a sample area to try; give SPEC.toml or --example DIR, not both")
        folder = check_out_dir(args.example)
        if (Path(folder) / "area.toml").exists():
            raise BadInput(f"--example: {folder}/area.toml exists (an area spec perhaps edited): give another "
                           "folder or remove it")
        spec = write_example(folder)
        if not args.quiet:
            print(f"→ {folder}/jacksboro.tif, {spec.name}: run it with  hemob area {spec}")
        return EXIT_OK
    if args.spec is None:
        raise BadInput("SPEC.toml: required (or --example DIR to write a sample area)")
    sp = load_area_spec(args.spec)
    out = check_out_dir(args.out or f"runs/area-{safe_name(sp.name)}")
    check_scheduler(args.scheduler)
    if args.check:
        from hemob_mj.apps.area import AreaSpecError
        from hemob_mj.apps.sweep import check_store
        dem, units, fp, design, direct, _ = plan(sp)
        check_store(out, fp, AreaSpecError, what="area run")
        n = len(design) + len(direct)
        if sp.size < max(dem.cell_x, dem.cell_y) and not args.quiet:
            print(f"note: units of {sp.size:g} m are smaller than the DEM's cells ({dem.cell_x:.3g} × "
                  f"{dem.cell_y:.3g} m): their slopes are the bicubic surface's between cell centres")
        if not args.quiet:
            from hemob_mj.apps.area import area_dem_notes
            from hemob_mj.apps.area_report import plural, relief_text
            for line in area_dem_notes(sp):
                print(f"hemob area: {line}", file=sys.stderr)
            print(f"ok: {sp.name}: {plural(int(units.valid.sum()), 'unit')} of {sp.size:g} m × "
                  f"{plural(sp.headings, 'heading')}; {n} runs → {out}")
            if relief_text(sp, units):
                print(f"note: {relief_text(sp, units, short=True)}")
        return EXIT_OK
    res = on_dask(args, area, sp, out)
    if not args.quiet:
        from hemob_mj.apps.area import area_dem_notes
        for line in area_dem_notes(sp):
            print(f"hemob area: {line}", file=sys.stderr)
        print(f"{res['runs']} runs ({res['ran']} this time, {res['failed']} failed) over {res['units']} units "
              f"in {res['wall']:.1f} s → {out}/" + ", ".join(res["written"]))
        if res.get("relief"):
            print(f"note: {res['relief']}")
    return EXIT_OK


def cmd_bench(args) -> int:
    from hemob_mj.apps.bench import bench, check_out, check_text, make_plan
    from hemob_mj.apps.controller_plugins import PluginError, resolve
    try:
        specs = [resolve(spec) for spec in args.controller or []]
    except PluginError as e:
        raise BadInput(str(e)) from None
    plan = make_plan(args.drivelines, specs, args.seeds, args.cells, args.area)     # BenchError: exit 2
    out = check_out_dir(args.out)
    check_scheduler(args.scheduler)
    if args.check:
        check_out(plan, out)
        if not args.quiet:
            print(check_text(plan, args.workers or os.cpu_count() or 1, out))
        return EXIT_OK
    res = on_dask(args, bench, plan, out)
    if not args.quiet:
        print(f"{res['runs']} runs ({res['ran']} this time, {res['failed']} failed) in {res['wall']:.1f} s "
              f"→ {out}/bench.csv, bench.md and the maps")
    return EXIT_OK


def cmd_map(args) -> int:
    from hemob_mj.apps.sweep import draw
    d = Path(args.dir)
    if not (d / "results.csv").is_file():
        raise BadInput(f"DIR: no results.csv in {d}")
    if not os.access(d, os.W_OK):
        raise BadInput(f"DIR: {d} is not writable")
    draw(d)
    if not args.quiet:
        print(f"→ {d}/" + _written(d, ("cells.csv", "map_p_go.png", "map_speed.png", "map_gain.png", "report.md")))
    return EXIT_OK


def cmd_plot(args) -> int:
    from hemob_mj.io.log import LogError
    from hemob_mj.apps.plot import plot_run
    run_dir = Path(args.run_dir)
    if not (run_dir / "run.mcap").is_file():
        raise BadInput(f"RUN_DIR: no run.mcap in {run_dir}")
    out = check_out_file(args.out, suffixes=(".png",)) if args.out else None
    if out is None and not os.access(run_dir, os.W_OK):
        raise BadInput(f"RUN_DIR: {run_dir} is not writable; give --out")
    try:
        out = plot_run(run_dir, out)
    except LogError as e:
        raise BadInput(f"RUN_DIR: {e}") from None
    if not args.quiet:
        print(f"→ {out}")
    return EXIT_OK


def _add_map_commands(sub) -> None:
    """sweep, area and map: the commands of mobility maps."""
    w = sub.add_parser("sweep", help="mobility maps: axes × drivelines × seeds on Dask")
    w.add_argument("spec", metavar="SPEC.toml")
    w.add_argument("--out", default=None, help="output folder (default runs/sweep-<name>)")
    w.add_argument("--workers", type=_ranged("--workers", 1, 1024, int), default=None,
                   help="local worker processes (default: the number of cores)")
    w.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need hemob)")
    w.add_argument("--logs", action="store_true", help="keep each run's run.mcap under DIR/runs/")
    w.add_argument("--controller", action="append", default=None, metavar="FILE.py:Class",
                   help="add your own HE-PTU controller as a driveline (repeatable)")
    w.add_argument("--check", action="store_true", help="validate the spec and exit without running")
    w.add_argument("--quiet", action="store_true")
    w.set_defaults(func=cmd_sweep)

    ar = sub.add_parser("area", help="mobility over a real region: a DEM's terrain units × headings on Dask")
    ar.add_argument("spec", metavar="SPEC.toml", nargs="?", default=None)
    ar.add_argument("--out", default=None, help="output folder (default runs/area-<name>)")
    ar.add_argument("--workers", type=_ranged("--workers", 1, 1024, int), default=None,
                    help="local worker processes (default: the number of cores)")
    ar.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need hemob)")
    ar.add_argument("--check", action="store_true", help="validate the spec and the DEM, count the runs, exit")
    ar.add_argument("--example", default=None, metavar="DIR",
                    help="write a sample area (a real DEM as a GeoTIFF, and its spec) into DIR and exit")
    ar.add_argument("--quiet", action="store_true")
    ar.set_defaults(func=cmd_area)

    from hemob_mj.apps.maps import DEFAULT_SEEDS
    b = sub.add_parser("bench", help="score every driveline and controller on the standard mobility maps")
    b.add_argument("--drivelines", default=None, metavar="A,B,...",
                   help="built-in names or --controller labels, each optionally NAME@VEHICLE.toml "
                        "(default: every built-in driveline)")
    b.add_argument("--controller", action="append", default=None, metavar="FILE.py:Class",
                   help="add your own HE-PTU controller (repeatable)")
    b.add_argument("--seeds", type=_ranged("--seeds", 1, 1000, int), default=DEFAULT_SEEDS,
                   help=f"terrain realizations a cell (default {DEFAULT_SEEDS})")
    b.add_argument("--cells", default="7x6", metavar="GxM",
                   help="grades x frictions of each map over the standard ranges (default 7x6)")
    b.add_argument("--area", default=None, metavar="SPEC.toml", help="also an area spec (hemob area)")
    b.add_argument("--out", default="runs/bench", help="output folder (default runs/bench)")
    b.add_argument("--workers", type=_ranged("--workers", 1, 1024, int), default=None,
                   help="local worker processes (default: the number of cores)")
    b.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need hemob)")
    b.add_argument("--check", action="store_true", help="validate, print the run count and the expected time, exit")
    b.add_argument("--quiet", action="store_true")
    b.set_defaults(func=cmd_bench)

    mp = sub.add_parser("map", help="redraw a sweep's maps and report from its results.csv")
    mp.add_argument("dir", metavar="DIR")
    mp.add_argument("--quiet", action="store_true")
    mp.set_defaults(func=cmd_map)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="hemob", description="HE-PTU 4x4 mobility simulator (MuJoCo).")
    from hemob_mj import __version__
    ap.add_argument("--version", action="version", version=f"hemob {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(p):
        p.add_argument("--terrain", required=True, help="soil, meadow, asphalt or a scenario .toml")
        p.add_argument("--seed", type=_ranged("--seed", 0, 2**63 - 1, int), default=None,
                       help="terrain seed (default 0, or the scenario file's)")
        p.add_argument("--duration", type=_ranged("--duration", 0.0, 3600.0, float, True),
                       default=30.0, help="simulated seconds (default 30)")
        p.add_argument("--vehicle", default=None, help="vehicle description TOML (default hemob-4x4)")
        p.add_argument("--quiet", action="store_true", help="no progress bar or result line")
        p.add_argument("--check", action="store_true",
                       help="validate every input (files, ranges, output path) and exit without running")

    s = sub.add_parser("simulate", help="one full-body run → run.mcap, summary.json")
    s.add_argument("--driveline", default=None, choices=DRIVELINES,
                   help="required unless --controller is given")
    s.add_argument("--controller", action="append", default=None, metavar="FILE.py:Class",
                   help="your own HE-PTU controller (FILE.py:Class or module:Class)")
    common(s)
    g = s.add_mutually_exclusive_group()
    g.add_argument("--speed", type=_ranged("--speed", 0.0, 30.0, float, True), default=None,
                   help="target theoretical speed V* in m/s (default 8)")
    g.add_argument("--power", type=_ranged("--power", 0.0, 150e3, float, True), default=None,
                   help="constant input power in W after the ramp (the power protocol)")
    s.add_argument("--out", default=None, help="output folder (default runs/<driveline>-<terrain>-<seed>)")
    add_engine(s)
    s.add_argument("--live", action="store_true",
                   help="serve the run to the Foxglove app while it runs (WebSocket, ws://HOST:PORT)")
    s.add_argument("--host", default=None, help="the live view's address (default 127.0.0.1)")
    s.add_argument("--port", type=_ranged("--port", 0, 65535, int), default=None,
                   help="the live view's port (default 8765; 0: any free one)")
    s.add_argument("--rate", type=_ranged("--rate", 0.0, 1000.0, float), default=None,
                   help="the live view's pace, simulated seconds per real second (default 1; 0: unpaced)")
    s.set_defaults(func=cmd_simulate)

    from hemob_mj.apps.scene_export import add_parser as _model_parser
    _model_parser(sub, common, cmd_model)

    c = sub.add_parser("compare", help="the study: drivelines × terrains, figures and report")
    c.add_argument("--terrains", default="soil,meadow,asphalt",
                   help="comma list of presets (soil, meadow, asphalt) and scenario .toml files")
    c.add_argument("--protocol", choices=("speed", "power"), default="speed")
    c.add_argument("--seed", type=_ranged("--seed", 0, 2**63 - 1, int), default=None)
    c.add_argument("--duration", type=_ranged("--duration", 0.0, 3600.0, float, True), default=30.0)
    c.add_argument("--power", type=_ranged("--power", 0.0, 150e3, float, True), default=None,
                   help="input power of the power protocol in W (default 30 kW)")
    c.add_argument("--drivelines", default=None, metavar="A,B,…",
                   help="the drivelines to run (default: the study's optimized, conventional, non-optimized)")
    c.add_argument("--adaptive", action="store_true", help="add the adaptive (no-oracle) driveline")
    c.add_argument("--jobs", type=_ranged("--jobs", 1, 256, int), default=None,
                   help="parallel runs (default: the CPU count)")
    c.add_argument("--vehicle", default=None)
    c.add_argument("--controller", action="append", default=None, metavar="FILE.py:Class",
                   help="add your own HE-PTU controller as a driveline (repeatable)")
    add_engine(c)
    c.add_argument("--out", default=None,
                   help="output folder (default runs/compare-<protocol>-<seed>, with what differs from the "
                        "default study appended: e.g. -15s, a terrain, a controller's label)")
    c.add_argument("--force", action="store_true",
                   help="overwrite an output folder that holds another compare")
    c.add_argument("--quiet", action="store_true")
    c.add_argument("--check", action="store_true", help="validate the inputs and exit without running")
    c.add_argument("--video", action="store_true",
                   help="also render a side-by-side clip of the drivelines on the first terrain")
    c.set_defaults(func=cmd_compare)

    r = sub.add_parser("render", help="an off-screen rendered mp4 of a run (side by side for several)")
    r.add_argument("--driveline", default=None,
                   help="one driveline, 'all' (the study's three side by side) or a comma list; may be left "
                        "out where the --vehicle file's [driveline] names its differentials")
    r.add_argument("--controller", action="append", default=None, metavar="FILE.py:Class",
                   help="render a run of your own HE-PTU controller (FILE.py:Class or module:Class) "
                        "instead of a --driveline")
    common(r)
    r.set_defaults(duration=10.0)
    g = r.add_mutually_exclusive_group()
    g.add_argument("--speed", type=_ranged("--speed", 0.0, 30.0, float, True), default=None)
    g.add_argument("--power", type=_ranged("--power", 0.0, 150e3, float, True), default=None)
    r.add_argument("--out", default=None, help="clip path (default runs/<driveline>-<terrain>-<seed>.mp4)")
    r.add_argument("--width", type=_ranged("--width", 64, 1920, int), default=640)
    r.add_argument("--height", type=_ranged("--height", 64, 1080, int), default=480)
    r.add_argument("--fps", type=_ranged("--fps", 1, 120, int), default=30)
    r.add_argument("--arrows", action="store_true", help="draw the tire forces")
    r.add_argument("--camera", choices=("chase", "side", "top", "wheel"), default="chase",
                   help="chase (behind), side (broadside), top, wheel (close on --wheel)")
    r.add_argument("--wheel", choices=("FL", "FR", "RL", "RR"), default="FL",
                   help="the wheel the wheel camera looks at")
    r.add_argument("--plots", action="store_true",
                   help="a strip chart of η_vmp, VMI, u_HE-PTU and the weakest WMI below the view")
    r.set_defaults(func=cmd_render)

    _add_map_commands(sub)

    from hemob_mj.apps.vci import add_parser as _vci_parser
    _vci_parser(sub)
    p = sub.add_parser("plot", help="quick-look figure of one run, read back from its run.mcap")
    p.add_argument("run_dir")
    p.add_argument("--out", default=None, help="PNG path (default RUN_DIR/quicklook.png)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_plot)
    return ap


def say(msg: str) -> None:
    """One line on stderr, whatever the text holds (undecodable bytes are escaped)."""
    line = (str(msg).splitlines() or [""])[0]
    enc = getattr(sys.stderr, "encoding", None) or "utf-8"
    try:
        line.encode(enc)
    except (UnicodeEncodeError, LookupError):
        line = line.encode(enc, "backslashreplace").decode(enc, "replace")
    print(line, file=sys.stderr)


def _num_text(x, fmt: str) -> str:
    """A summary number for the console: ``—`` where the summary has none (null: NaN)."""
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


# The errors that are bad input (exit 2), by module: caught only where a command loaded it.
_BAD_INPUT_ERRORS = (("hemob_mj.physics.terrain", "ScenarioError"), ("hemob_mj.apps.sweep", "SweepSpecError"),
                     ("hemob_mj.apps.area", "AreaSpecError"), ("hemob_mj.inputs.dem", "DemError"))


def _loaded_errors(names) -> tuple[type, ...]:
    """The exception classes of ``names`` whose modules are imported (no other can have been raised)."""
    return tuple(getattr(sys.modules[m], c) for m, c in names if m in sys.modules)


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (BadInput, *_loaded_errors(_BAD_INPUT_ERRORS)) as e:
        say(str(e))
        return EXIT_BAD_INPUT
    except _loaded_errors([("hemob_mj.inputs.vehicle", "VehicleError")]) as e:    # bad vehicle description
        say(f"hemob: {e}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        say("hemob: interrupted (SIGINT)")
        return 130
    except Exception as e:
        if os.environ.get("HEMOB_DEBUG"):
            raise
        say(f"hemob: error: {type(e).__name__}: {e}")
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
