"""``hemob model``: a run's scene written as a MuJoCo model that ``mj_step`` alone drives
(hemob's engine plugin, :mod:`hemob_mj.plugin.scene`)."""
from __future__ import annotations

from pathlib import Path

from hemob_mj.apps.cliargs import BadInput, check_out_dir
from hemob_mj.physics.driveline_names import HEPTU_DRIVELINES

# the drivelines a scene.xml can carry (open, locked, Torsen, clutch-pack, torque-vectoring, HE-PTU)
MODEL_DRIVELINES = ("conventional", "part-time", "locked", "torsen", "lsd", "vectoring") + HEPTU_DRIVELINES


def add_parser(sub, common, func) -> None:
    mo = sub.add_parser("model", help="the scene as a MuJoCo model that mj_step alone drives (scene.xml)")
    mo.add_argument("--driveline", default=None, choices=MODEL_DRIVELINES, help="default conventional")
    mo.add_argument("--drive", default="throttle", choices=("throttle", "speed", "power", "torque"),
                    help="the drive actuator: throttle (0-1 of P_max, the default), speed (m/s: hemob's "
                         "built-in driver, its speed governor and lane keeping) or power (W: hemob's power "
                         "protocol, the driver's launch to 8 m/s within that power, then that power) or torque (N*m: "
                         "T_in within the power unit's limits, lane keeping steering)")
    common(mo)
    mo.add_argument("--out", required=True, help="folder for scene.xml, its includes and heightfields")
    mo.set_defaults(func=func)


def export(args, vehicle, terrain, sc, name) -> int:
    from hemob_mj.controllers.fixed import FixedRatio
    from hemob_mj.engine.simbase import Protocol, SimulationBase
    from hemob_mj.plugin.scene import plugin_scene, write_scene
    out = check_out_dir(args.out)
    driveline = args.driveline or "conventional"
    drive = getattr(args, "drive", "throttle")
    # non-optimized: u_hept is the caller's actuator; optimized and adaptive: the plugin runs the
    # driveline's own controller at the driver's instants (its u drives the ring servo)
    ctrl = FixedRatio(1.0) if driveline == "non-optimized" else None
    protocol = Protocol("speed") if drive == "speed" else Protocol("power", power=0.0)   # launch: 8 m/s
    if drive == "torque":
        protocol = Protocol("torque")
    sim = SimulationBase(vehicle, terrain, driveline, protocol, controller=ctrl)      # its scene and start
    try:
        if args.check:
            plugin_scene(sim, maps=False, drive=drive)
            if not args.quiet:
                print(f"ok: {sim.driveline} on {name} (seed {sc.seed}), vehicle {vehicle.name} → {out}/scene.xml")
            return 0
        path = write_scene(sim, Path(out), drive=drive)
    except ValueError as e:
        raise BadInput(str(e)) from None
    if not args.quiet:
        from hemob_mj.plugin.scene import plugin_controller
        own = plugin_controller(sim) != 0
        acts = f"{drive}, " + ("u_hept, " if sim.topology == "heptu" and not own else "")
        if own:
            acts += f"u_hept ignored: the {driveline} controller drives u, "
        acts = acts + "steer" if drive == "throttle" else acts.rstrip(", ") + " (lane keeping steers)"
        print(f"{path}: {vehicle.name} with the {sim.driveline} driveline on {name} (seed {sc.seed}); "
              f"actuators {acts}. View it: python -m mujoco.viewer --mjcf {path}")
    return 0
