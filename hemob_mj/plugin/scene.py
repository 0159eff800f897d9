"""The scene of a vehicle that MuJoCo alone drives: the MJCF of a :class:`Simulation`'s vehicle,
driveline and terrain with the engine plugin ``hemob.vehicle`` in it, its parameters and
float64 terrain maps as the model's numeric data, and the heightfields as files.

:func:`plugin_scene` gives the MJCF and its assets (compile them with
``mujoco.MjModel.from_xml_string(xml, assets)``); :func:`write_scene` writes them into a
folder as a self-contained ``scene.xml`` (``hemob model --out DIR``), which
``python -m mujoco.viewer --mjcf DIR/scene.xml`` drives from its sliders. The controls:

- ``throttle`` (``drive="throttle"``, the default): 0-1 of the power unit's power P_max (its
  power mode, T = P/max(|omega_0|, omega_min));
- ``speed`` (``drive="speed"``, in the stead of ``throttle``): m/s, the speed V the built-in
  driver holds, as hemob's speed protocol: every control period V*(t) (ramped from rest over
  the power unit's ramp time), omega_0* = V*/r_a*^0, the speed governor's torque on the input
  shaft every step, and lane keeping's steer on the line y = 0 (or the scenario's route);
- ``power`` (``drive="power"``, in the stead of ``throttle``): W, hemob's power protocol: the
  same driver launches toward the Simulation's protocol speed, its governor's torque within
  the power command until the ramp time, then the power command (power mode); lane keeping
  as with ``speed``;
- ``torque`` (``drive="torque"``): N*m, hemob's torque protocol: T_in within the power unit's
  limits (T_max, P_max); lane keeping as with ``speed``;
- ``v_star`` (``v_star=True``, with ``speed`` or ``power``): m/s, V* itself, set at each
  control instant (hemob's V*(t) profile), in the stead of the driver's ramp;
- ``tv_left``, ``tv_right`` (the torque-vectoring rear axle, where the Simulation's vectoring
  controller is not the plugin's slip-yaw law, :func:`vectoring_commanded`): N*m, the two
  clutch torques, set at each control instant (clipped to [0, the clutch capacity]) in the
  stead of the law;
- ``u_hept``: the HE-PTU ratio command (only with an HE-PTU), slewed and held by the ring
  servo and brake; where the Simulation's controller is the built-in ``optimized`` or
  ``adaptive`` one (:func:`plugin_controller`), the plugin runs it at the driver's control
  instants (its u command drives the ring servo) and the actuator's control is ignored (it
  stays as the ring brake's actuator: the eddy brake's torque); the output ``u_cmd`` is the
  command followed, ``mu_hat``, ``k_hat`` and ``u_choice`` the adaptive controller's;
- ``steer``: the mean front steer angle (rad, the bicycle model's front wheel; positive to
  the left), Ackermann to the two front wheels, each held by the vehicle's steer servo.
"""
from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np

from hemob_mj.engine.task import MEAN_FROM
from hemob_mj.plugin import layout, layout_version, register


SPEED_MAX = 30.0       # m/s, the speed actuator's slider range


def _num(x) -> str:
    return repr(float(x))          # the shortest text that reads back as the same float64


DRIVES = ("throttle", "speed", "power", "torque")      # hemob_params drive 0, 1, 2, 3


def plugin_params(sim, drive: str = "throttle", lane_keeping: bool = True) -> np.ndarray:
    """The plugin's ``hemob_params`` of a Simulation: its vehicle, driveline and terrain grid,
    as the C code lays them out (src/hemob.h, HM_PARAMS). ``drive``: ``throttle``, ``speed``
    (the built-in driver, with the Simulation's governor gains, control period, ramp, lane
    keeping and route), ``power`` (the same driver's launch toward the Simulation's
    protocol speed, then the power command) or ``torque`` (T_in commanded, lane keeping at
    the instants); ``lane_keeping``: whether the driver's lane keeping steers the front
    wheels (the Ackermann stage)."""
    if drive not in DRIVES:
        raise ValueError(f"drive: one of {', '.join(DRIVES)}, not {drive!r}")
    v, T = sim.v, sim.terrain
    dl, pu, tp = v.driveline, v.power_unit, sim.tire_params
    lay = layout("params")
    out = np.zeros(sum(n for _, n in lay.values()))
    offs = np.asarray(v.tire.sample_offsets, float)
    values = dict(
        version=layout_version(), tire_r=v.wheel.tire_radius, tire_k=v.wheel.tire_stiffness,
        tire_c=v.wheel.tire_damping, r_w=np.asarray(sim.r_w, float), sigma=tp.sigma, v_eps=tp.v_eps,
        k_alpha=tp.k_alpha, zeta=tp.zeta, j_spin=tp.spin_inertia, m_corner=tp.corner_mass,
        drag=0.5 * v.aero.rho * v.aero.cda, torque_max=pu.torque_max, power_max=pu.power_max, K=dl.K,
        u_lock=dl.u_lock, u_rate=dl.u_rate_max, servo_kp=dl.ring_servo_kp, servo_ki=dl.ring_servo_ki,
        brake_capacity=dl.brake_capacity, brake_eddy=0.0 if dl.brake_model == "ideal" else 1.0,
        eddy_omega_c=dl.eddy_omega_c, eddy_tau=dl.eddy_tau, map_x0=T.x[0], map_dx=T.dx, map_nx=T.nx,
        map_y0=T.y[0], map_dy=T.dy, map_ny=T.ny, nsamp=len(offs), mid=int(np.argmin(np.abs(offs))),
        offsets=offs, steer_kp=v.steering.kp, steer_max=v.steering.max_angle, wheelbase=v.geometry.wheelbase,
        track=v.geometry.track, r_z_static=sim.r_z_static, u_fd=dl.u_fd,
        diff_code=sim.layout.codes(), diff_bias=sim.layout.torsen_bias, diff_pre=sim.layout.clutch_preload,
        diff_ramp=sim.layout.clutch_ramp, drive=DRIVES.index(drive), ctrl_steps=sim.control_steps,
        ctrl_dt=v.sim.control_period, gov_kp=pu.governor_kp, gov_ki=pu.governor_ki, gov_i0=float(sim.power_unit.integral),
        ramp=pu.ramp_time, v0=sim.start_speed, mass=v.total_mass,
        lk_steer=1.0 if (drive != "throttle" and lane_keeping) else 0.0,
        route=0.0 if sim.route.default else 1.0, launch_speed=sim.protocol.speed, mean_from=MEAN_FROM,
        **_lane_keeping(sim),
        **_controller(sim, lay), **_vectoring(sim))
    if len(offs) > lay["offsets"][1]:
        raise ValueError(f"tire.sample_offsets: at most {lay['offsets'][1]} samples in the plugin")
    values["map_planes"] = len(T._maps)
    for name in set(lay) - set(values) - SOIL_FIELDS:
        raise KeyError(f"plugin_params: no value for the plugin's parameter {name}")
    for name in values:
        o, n = lay[name]
        val = np.atleast_1d(np.asarray(values[name], float))
        out[o:o + len(val)] = val
    # the Bekker-Wong law's soils, segments and patches, as a run's parameters lay them out
    from hemob_mj.engine.soil_params import soil_params
    soil_params(_Fields(out, lay, SOIL_FIELDS), sim.terrain.scenario, v, plugin=True)
    return out


# the parameters of the Bekker-Wong and cone-index laws, filled by engine.soil_params
SOIL_FIELDS = {"soil", "soil_tab", "soil_course", "soil_nseg", "soil_seg", "soil_map", "soil_pat", "tire_b",
               "tire_p", "rut_dx", "soil_law", "soil_ci", "tire_h"}


class _Fields:
    """Some fields of a flat parameter array by name, as a run's parameter record has them
    (a field of length 1 a number, a longer one a view into the array)."""

    def __init__(self, arr, lay, names):
        object.__setattr__(self, "_at", {k: lay[k] for k in names})
        object.__setattr__(self, "_arr", arr)

    def __getattr__(self, name):
        o, n = self._at[name]
        return self._arr[o] if n == 1 else self._arr[o:o + n]

    def __setattr__(self, name, value):
        o, n = self._at[name]
        self._arr[o:o + n] = value


CONTROLLER_FIELDS = ("kctrl", "qs_tau", "qs_iter", "qs_power", "qs_bw", "qs_margin", "u_max", "ka_lam", "ka_smin",
                     "ka_noise2", "ka_theta0", "ka_pcov0", "n_cand", "cand")


def plugin_controller(sim) -> int:
    """The built-in HE-PTU controller the plugin runs for ``sim`` (HM_KCTRL_*: 1 optimized, 2
    adaptive): where its ``controller``'s class declares it (``runs_in_kernel``, a name kept for
    users' classes), it was built for this vehicle, and the instants allow it
    (``RunArrays._controller_instants``: the built-in lane keeping, no T_in(t)); else 0 (none, or another
    controller: the ``u_hept`` actuator is then the caller's)."""
    if sim.topology != "heptu" or sim.controller is None or not sim._controller_instants():
        return 0
    kctrl = sim._builtin_controller()
    from hemob_mj.engine.arrays import controller_fits
    return kctrl if (kctrl and controller_fits(sim)) else 0


def _controller(sim, lay) -> dict:
    """The built-in HE-PTU controller's parameters (as a run's P_KCTRL ... P_CAND take
    them, arrays._arrays_params), zeros without one."""
    kctrl = plugin_controller(sim)
    out = {k: 0.0 for k in CONTROLLER_FIELDS}
    if not kctrl:
        return out
    import copy
    from hemob_mj.engine import kstate as K
    from hemob_mj.physics.quasistatic import QS_NEWTON
    c = sim.controller
    n = len(c.u)
    if n > lay["cand"][1]:
        raise ValueError(f"controller: at most {lay['cand'][1]} candidate ratios in the plugin, not {n}")
    fresh = copy.deepcopy(c)        # the estimates and covariances the controller resets to
    fresh.reset()
    out.update(kctrl=kctrl, qs_tau=c.tau, qs_iter=QS_NEWTON, qs_power=1.0 if c.protocol == "power" else 0.0,
               qs_bw=c.brake_weight, qs_margin=c.margin, u_max=sim.v.driveline.u_max, n_cand=n,
               cand=np.asarray(c.u, float))
    if kctrl == K.KCTRL_ADAPTIVE:
        out.update(ka_lam=c.lam, ka_smin=c.s_min, ka_noise2=c.noise2,
                   ka_theta0=np.asarray(fresh.theta, float).ravel(), ka_pcov0=np.asarray(fresh.P, float).ravel())
    return out


def vectoring_commanded(sim) -> bool:
    """Whether the plugin takes the torque-vectoring rear axle's clutch torques from its
    ``tv_left`` and ``tv_right`` actuators (the caller's, at each control instant) rather than
    running the slip-yaw law itself: where Python calls the Simulation's vectoring controller,
    a controller other than SlipYawVectoring at the driveline's capacity
    (:meth:`Simulation._vectoring_compiled`), or any with a steering of the user's."""
    return "vectoring" in sim.layout.types and not (sim._vectoring_compiled() and sim._builtin_steers())


def _vectoring(sim) -> dict:
    """The torque-vectoring rear axle's controller gains (SlipYawVectoring's), zeros without
    the law in the plugin; its clutch capacity (the law's clip, and the commands' of
    :func:`vectoring_commanded`)."""
    tv = sim.vectoring if "vectoring" in sim.layout.types else None
    if tv is None:
        return dict(tv_kslip=0.0, tv_band=0.0, tv_kyaw=0.0, tv_cap=0.0, tv_wb=0.0)
    if vectoring_commanded(sim):
        return dict(tv_kslip=0.0, tv_band=0.0, tv_kyaw=0.0, tv_cap=sim.layout.vectoring_capacity, tv_wb=0.0)
    return dict(tv_kslip=tv.k_slip, tv_band=tv.band, tv_kyaw=tv.k_yaw, tv_cap=tv.capacity, tv_wb=tv.wheelbase)


def _lane_keeping(sim) -> dict:
    """The lane keeping's gains (hemob_mj.controllers.lane_keeping.LaneKeeping), or the vehicle's defaults where the Simulation steers otherwise; ``lk_a``,
    where the driver looks up a route's planned speed ahead of the chassis point, is then the
    steering's ``a`` where it has one (as Simulation._measure), else half the wheelbase."""
    from hemob_mj.controllers.lane_keeping import LaneKeeping
    lk = sim.steering if isinstance(sim.steering, LaneKeeping) else LaneKeeping(
        sim.v.geometry.wheelbase, sim.v.steering.max_angle)
    a = lk.a if lk is sim.steering else getattr(sim.steering, "a", sim.v.geometry.wheelbase / 2)
    return dict(lk_a=a, lk_max=lk.max_angle, lk_ke=lk.k_e, lk_kr=lk.k_r, lk_vs=lk.v_soft)


def _hfield_file(elev: np.ndarray) -> bytes:
    """MuJoCo's custom heightfield file: int32 rows, int32 columns, float32 heights."""
    e = np.ascontiguousarray(elev, dtype="<f4")
    return struct.pack("<ii", *e.shape) + e.tobytes()


def check_scene(sim, drive: str, keyframe_start: bool = True, moving_window: bool = False) -> None:
    """What the plugin cannot drive yet, or not under ``drive``: ValueError naming the field.
    ``keyframe_start``: the scene starts from its keyframe (:func:`_start_keyframe`, a rolling
    start's included); False: the caller sets the start (PluginSimulation: the start scene's
    state and its start into plugin_state). ``moving_window``: the caller moves a
    windowed terrain's window between steps (PluginSimulation); without it such a terrain is
    refused: a scene by itself holds its window's maps where they are (no Python moves them)."""
    T = sim.terrain
    if getattr(T, "window", None) is not None and not moving_window:
        raise ValueError("terrain: a moving-window terrain (a long DEM route, a long course) has no written "
                         "plugin scene: the scene cannot move its window (hemob simulate runs it on the "
                         "plugin)")
    if "vectoring" in sim.layout.types:
        if drive == "throttle":
            raise ValueError("drive: the torque-vectoring rear axle's law runs at the built-in driver's control "
                             "instants: drive speed, power or torque, not throttle")
    if drive not in DRIVES:
        raise ValueError(f"drive: one of {', '.join(DRIVES)}, not {drive!r}")
    if drive == "throttle" and plugin_controller(sim):
        raise ValueError(f"drive: the {sim.driveline} HE-PTU controller runs at the built-in driver's control "
                         f"instants (its force demand): drive speed, power or torque, not throttle")


def _driveline_files(sim, drive: str, steer: str, v_star: bool) -> dict[str, bytes]:
    """The vehicle's and driveline's MJCF files of :func:`plugin_scene`: the plugin's
    actuators in place of the power unit's motor (the drive, ``v_star``, the vectoring
    commands, ``steer``, ``u_hept``), the steer servos dropped for ``ackermann``, and the
    friction rows the plugin bounds (the ideal ring brake's, the Torsen and clutch
    differentials')."""
    from hemob_mj.mjcf.model import assets
    v, topo = sim.v, sim.topology
    files = assets(v, False, sim.layout)
    # the driveline: the plugin's actuators in place of the power unit's motor
    key = f"driveline_{topo}.xml"
    dxml = files[key].decode()
    if drive == "throttle":
        acts = '<plugin name="throttle" joint="input" instance="vehicle" ctrllimited="true" ctrlrange="0 1"/>'
    elif drive == "speed":
        acts = (f'<plugin name="speed" joint="input" instance="vehicle" ctrllimited="true" '
                f'ctrlrange="0 {_num(SPEED_MAX)}"/>')
    elif drive == "power":
        acts = (f'<plugin name="power" joint="input" instance="vehicle" ctrllimited="true" '
                f'ctrlrange="0 {_num(v.power_unit.power_max)}"/>')
    else:
        tm = _num(v.power_unit.torque_max)
        acts = f'<plugin name="torque" joint="input" instance="vehicle" ctrllimited="true" ctrlrange="-{tm} {tm}"/>'
    if v_star:
        acts += '\n    <plugin name="v_star" joint="input" gear="0" instance="vehicle"/>'
    if vectoring_commanded(sim):         # the clutch torques of the caller's vectoring controller
        cap = _num(sim.layout.vectoring_capacity)
        for side in ("left", "right"):
            acts += (f'\n    <plugin name="tv_{side}" joint="input" gear="0" instance="vehicle" '
                     f'ctrllimited="true" ctrlrange="0 {cap}"/>')
    if steer == "ackermann":
        # the plugin's steer (its servo torques are passive forces: no transmission of its own)
        vkey = next(k for k in files if k not in (f"driveline_{t}.xml" for t in ("conventional", "heptu")))
        vxml, n = re.subn(r'\s*<position name="F[LR]_steer"[^>]*/>', "", files[vkey].decode())
        assert n == 2, "the vehicle MJCF has the two steer servos"
        files[vkey] = vxml.encode()
        lim = _num(v.steering.max_angle)
        if drive == "throttle":       # with the other drives, lane keeping steers
            acts += (f'\n    <plugin name="steer" joint="FL_steer" gear="0" instance="vehicle" ctrllimited="true" '
                     f'ctrlrange="-{lim} {lim}"/>')
    elif steer != "wheels":
        raise ValueError(f"steer: 'ackermann' or 'wheels', not {steer!r}")
    if topo == "heptu":
        d = v.driveline
        acts += (f'\n    <plugin name="u_hept" joint="ring" instance="vehicle" ctrllimited="true" '
                 f'ctrlrange="{_num(d.u_lock)} {_num(d.u_max)}"/>')
        if d.brake_model == "ideal":
            # the ideal brake's friction row exists where the ring has frictionloss; the plugin
            # sets its bound every step (the model's value is only the row's existence, so a
            # brake of no capacity, a free ring, keeps its row too)
            dxml = dxml.replace('<joint name="ring" class="shaft"',
                                '<joint name="ring" class="shaft" frictionloss="1"', 1)
    # the Torsen and clutch differentials' friction rows exist where their relative tendons
    # have frictionloss; the plugin sets their bounds every step (as the ring brake's)
    dxml = re.sub(r'(<fixed name="(?:center|front|rear)_(?:rel|tvl|tvr)") frictionloss="[^"]*"', r'\1 frictionloss="1"',
                  dxml)
    dxml, n = re.subn(r'<motor name="power_unit"[^>]*/>', acts, dxml)
    assert n == 1, "the driveline MJCF has one power_unit motor"
    files[key] = dxml.encode()
    return files


def plugin_scene(sim, maps: bool = True, steer: str = "ackermann", drive: str = "throttle",
                 keyframe_start: bool = True, v_star: bool = False,
                 moving_window: bool = False) -> tuple[str, dict[str, bytes]]:
    """The MJCF of ``sim``'s scene driven by the plugin, and its assets (the vehicle and
    driveline includes, the heightfield files). ``maps=False`` leaves the terrain maps'
    values out of the XML (``size`` only; fill ``numeric_data`` after compiling with
    :func:`fill_maps`): a long course's maps are tens of MB of text. ``steer``: ``ackermann``
    (the plugin actuator ``steer``, the mean front steer angle, Ackermann to the wheels) or
    ``wheels`` (the vehicle's own position servos ``FL_steer`` and ``FR_steer``, one angle each,
    as hemob's runs steer them). ``drive``: the drive actuator, ``throttle`` (0-1 of P_max),
    ``speed`` (m/s: the built-in driver and its governor), ``power`` (W: hemob's power
    protocol, the driver's launch toward the protocol's speed under the governor within that
    power until the ramp time, then that power) or ``torque`` (N*m: hemob's torque protocol,
    T_in within the power unit's limits). ``v_star`` (with ``speed`` or ``power``): the actuator
    ``v_star`` too, m/s, V* itself, which the caller sets at each control instant (hemob's
    V*(t) profile) and the driver takes in the stead of its ramp (and, with ``speed``, of the
    ``speed`` command's); it exerts no force. ``keyframe_start`` (:func:`check_scene`): False
    where the caller sets the start state. With the last three drives the driver's lane keeping
    steers: with ``steer="ackermann"`` in the stead of a ``steer`` actuator; with
    ``steer="wheels"`` the wheels' servos are the caller's and lane keeping's angle is the
    output ``steer_cmd`` only. The torque-vectoring rear axle's slip-yaw law runs at the
    driver's instants too (its clutch torques the bounds of their friction rows), or, where the
    Simulation's vectoring controller is not that law (:func:`vectoring_commanded`), the
    actuators ``tv_left`` and ``tv_right`` carry the caller's clutch torques, taken at the
    same instants: a ``throttle`` drive has none (ValueError naming ``drive``). With the
    built-in ``optimized`` or ``adaptive`` HE-PTU controller (:func:`plugin_controller`) the
    plugin runs it at the driver's instants: a ``throttle`` drive has none (ValueError naming
    ``drive``). ``moving_window``: a windowed terrain's scene, its maps, grid and heightfields
    those of the window where it is now, which the caller moves between steps
    (PluginSimulation: :func:`place_window_maps` and hemob_mj.engine.binding.place_window);
    else such a terrain is a ValueError naming ``terrain``."""
    from hemob_mj.mjcf.model import scene_xml
    from hemob_mj.engine.binding import _vis_steps, scene_args
    register()
    v, T, topo = sim.v, sim.terrain, sim.topology
    check_scene(sim, drive, keyframe_start, moving_window)
    if v_star and drive not in ("speed", "power"):
        raise ValueError(f"drive: the v_star actuator (V*(t)) is the driver's: drive speed or power, "
                         f"not {drive}")
    files = _driveline_files(sim, drive, steer, v_star)
    # the terrain: heightfields from files, the maps and parameters as numeric data
    elev, _, _ = T.hfield()
    f, _ = _vis_steps(T)
    files["terrain.bin"] = _hfield_file(elev)
    files["terrain_vis.bin"] = _hfield_file(elev[::f, ::f])
    xml = scene_xml(v, topo, **scene_args(T))
    for name in ("terrain", "terrain_vis"):
        xml, n = re.subn(rf'<hfield name="{name}" nrow="\d+" ncol="\d+"',
                         f'<hfield name="{name}" file="{name}.bin"', xml)
        assert n == 1
    P = plugin_params(sim, drive, lane_keeping=steer == "ackermann")
    grid = np.ascontiguousarray(T._maps, dtype=float).ravel()
    soil_plane = ", the soil patches' and classes' index" if len(T._maps) == 5 else ""
    data = (f'data="{" ".join(map(_num, grid))}"' if maps else f'size="{grid.size}"')
    route = ""
    if not sim.route.default:
        tab = np.ascontiguousarray(sim.route.table, dtype=float).ravel()
        rdata = f'data="{" ".join(map(_num, tab))}"' if maps else f'size="{tab.size}"'
        route = (f'\n    <!-- the route: x, y, s, heading, curvature, planned speed of each sample -->'
                 f'\n    <numeric name="hemob_route" {rdata}/>')
    plug = f"""
  <extension>
    <plugin plugin="hemob.vehicle">
      <instance name="vehicle"/>
    </plugin>
  </extension>

  <custom>
    <!-- the plugin's parameters (hemob_mj.plugin.layout("params")) -->
    <numeric name="hemob_params" data="{' '.join(map(_num, P))}"/>
    <!-- the terrain maps: h, mu_px, k, f_r{soil_plane} over {T.ny} x {T.nx} nodes (float64) -->
    <numeric name="hemob_maps" {data}/>{route}
  </custom>

  <sensor>
    <plugin name="hemob" instance="vehicle"/>
  </sensor>
"""
    xml = xml.replace("\n  <keyframe>", plug + "\n  <keyframe>", 1)
    if keyframe_start:
        xml = _start_keyframe(xml, sim)
    return xml, files


def _start_keyframe(xml: str, sim) -> str:
    """``xml`` with its keyframe at the Simulation's start: the start scene's state at reset
    (SimulationBase.reset: the vehicle placed on the terrain with its static loads, a rolling
    start's speeds too), its qpos and, rolling, its qvel (every number as the shortest text that
    reads back as the same float64). The plugin's reset sets plugin_state (keyframes hold none):
    the governor's integral at a rolling start's holding torque (``gov_i0``), V* from the start
    speed (``v0``)."""
    d = sim.start_data if getattr(sim, "start_data", None) is not None else sim.data
    key = f'<key name="home" qpos="{" ".join(map(_num, d.qpos))}"'
    if np.any(d.qvel != 0.0):
        key += f' qvel="{" ".join(map(_num, d.qvel))}"'
    xml, n = re.subn(r'<key name="home" qpos="[^"]*"', key, xml)
    assert n == 1
    return xml


def fill_maps(model, sim) -> None:
    """The terrain maps of ``sim``, and its route's table where it has one, into a model
    compiled with ``plugin_scene(sim, maps=False)`` (their sizes only in its XML: a long
    route's table as text is tens of MB to build)."""
    _numeric_into(model, "hemob_maps", sim.terrain._maps)
    if not sim.route.default:
        _numeric_into(model, "hemob_route", sim.route.table)


def _numeric_into(model, name: str, values) -> None:
    """``values`` (flattened, float64) into the model's numeric ``name`` (its size)."""
    import mujoco
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    a, n = model.numeric_adr[i], model.numeric_size[i]
    model.numeric_data[a:a + n] = np.ascontiguousarray(values, dtype=float).ravel()


def place_window_maps(model, sim) -> None:
    """A windowed terrain's window where it is now (Terrain.recentre) into a model compiled
    with ``plugin_scene(sim, moving_window=True)``, in place: its maps (``hemob_maps``) and
    its grid's first node (``map_x0``, ``map_y0`` of ``hemob_params``), which the plugin
    reads every call; the heightfields are hemob_mj.engine.binding.place_window's. Between
    steps only (never within one)."""
    import mujoco
    T = sim.terrain
    _numeric_into(model, "hemob_maps", T._maps)
    lay = layout("params")
    a = model.numeric_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "hemob_params")]
    model.numeric_data[a + lay["map_x0"][0]] = T.x[0]
    model.numeric_data[a + lay["map_y0"][0]] = T.y[0]


def compile_plugin_scene(sim, maps: bool = False, steer: str = "ackermann", drive: str = "throttle",
                         keyframe_start: bool = True, v_star: bool = False, moving_window: bool = False):
    """``sim``'s plugin scene, compiled (its maps filled in)."""
    import mujoco
    xml, files = plugin_scene(sim, maps=maps, steer=steer, drive=drive, keyframe_start=keyframe_start,
                              v_star=v_star, moving_window=moving_window)
    m = mujoco.MjModel.from_xml_string(xml, files)
    if not maps:
        fill_maps(m, sim)
    return m


def write_scene(sim, folder: Path, drive: str = "throttle") -> Path:
    """A self-contained scene of ``sim`` in ``folder``: scene.xml, its includes and heightfield
    files. Returns scene.xml's path."""
    xml, files = plugin_scene(sim, maps=True, drive=drive)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (folder / name).write_bytes(data)
    out = folder / "scene.xml"
    out.write_text(xml)
    return out
