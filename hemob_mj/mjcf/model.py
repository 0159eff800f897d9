"""MJCF generation from the vehicle description (menagerie style). ``models/`` holds the files
generated from the default description (``python -m hemob_mj.mjcf.model --write models``; a test
checks they are current); at run time the same functions build the scene with the run's terrain.

Files:
  hemob_4x4.xml               vehicle: chassis, suspension, steering, wheels, sensors
  driveline_conventional.xml  input shaft, interaxle + front + rear open differentials
  driveline_heptu.xml         HE-PTU: rear rigid to input, planetary K to the front, ring
  scene_conventional.xml, scene_heptu.xml   include the above, add terrain, light, keyframe
"""
from __future__ import annotations

import argparse
from pathlib import Path

import mujoco

from hemob_mj.inputs.vehicle import Vehicle, load_vehicle

CORNERS = ("FL", "FR", "RL", "RR")
TOPOLOGIES = ("conventional", "heptu")
VEHICLE_FILE = "hemob_4x4.xml"


def _f(x: float) -> str:
    return f"{x:.6g}"


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


N_TREAD = 18      # tread blocks per tire (visual: make spin and slip visible)
N_SPOKES = 5


def _qy(angle: float) -> str:
    """Quaternion of a rotation about +y (the spin axis) by ``angle``."""
    import math
    return _v(math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


def wheel_visuals(v: Vehicle, c: str) -> str:
    """Tread blocks on the tire and spokes on both faces: visual geoms of the spinning body."""
    import math
    w = v.wheel
    out = []
    for i in range(N_TREAD):
        a = 2 * math.pi * i / N_TREAD
        r = w.tire_radius - 0.012
        out.append(f'<geom name="{c}_tread{i}" class="tread" pos="{_v(r * math.sin(a), 0, r * math.cos(a))}" '
                   f'quat="{_qy(a)}"/>')
    for side in (-1, 1):
        y = side * (w.tire_width / 2 + 0.008)
        for i in range(N_SPOKES):
            a = 2 * math.pi * i / N_SPOKES
            r = w.rim_radius * 0.5
            out.append(f'<geom name="{c}_spoke{i}{"io"[side > 0]}" class="spoke" '
                       f'pos="{_v(r * math.sin(a), y, r * math.cos(a))}" quat="{_qy(a)}"/>')
    return "\n            ".join(out)


def plain_spoke(v: Vehicle, c: str) -> str:
    w = v.wheel
    return (f'<geom name="{c}_spoke" class="visual" type="box" size="{_v(w.rim_radius * 0.95, w.tire_width / 2 + 0.01, 0.035)}" '
            'rgba="0.85 0.55 0.1 1"/>')


BELLY_TILES = 16     # the chassis collision box, as this many boxes: BELLY_ROWS rows across, each along its length
BELLY_ROWS = 2


def belly(size, box_z: float) -> str:
    """The chassis' collision box (``size``: its full lengths) as BELLY_TILES boxes edge to edge,
    BELLY_ROWS rows across y, whose union is the box. MuJoCo's heightfield collision skips only
    the cells below a geom's lowest point, which a tilted long box has at its downhill end, so
    one box tested every cell under it (215-820 µs a step on 10-60 % grades; on a 30 % side
    slope one row of eight 141-208 µs, two rows 20 µs; flat 13 µs). Row by row from -y, each from -x: ``chassis_box``,
    then ``chassis_box_1`` …"""
    nx, ny = BELLY_TILES // BELLY_ROWS, BELLY_ROWS
    hx, hy = size[0] / 2 / nx, size[1] / 2 / ny
    geoms = []
    for j in range(ny):
        for i in range(nx):
            k = j * nx + i
            geoms.append(f'<geom name="chassis_box{"" if k == 0 else f"_{k}"}" class="collision" type="box" '
                         f'size="{_v(hx, hy, size[2] / 2)}" '
                         f'pos="{_v(-size[0] / 2 + (2 * i + 1) * hx, -size[1] / 2 + (2 * j + 1) * hy, box_z)}"/>')
    return "\n      ".join(geoms)


def plain_body(v: Vehicle, box_z: float) -> str:
    ch = v.chassis
    return "\n      ".join([
        f'<geom name="body" class="visual" type="box" size="{_v(ch.size[0] / 2, ch.size[1] / 2 - 0.05, ch.size[2] / 2 * 0.7)}" '
        f'pos="{_v(0, 0, box_z - 0.1)}" rgba="0.42 0.45 0.32 1"/>',
        f'<geom name="cabin" class="visual" type="box" size="{_v(ch.size[0] * 0.22, ch.size[1] / 2 - 0.12, ch.size[2] * 0.3)}" '
        f'pos="{_v(-0.25, 0, box_z + ch.size[2] * 0.45)}" rgba="0.35 0.38 0.27 1"/>',
        f'<geom name="windshield" class="visual" type="box" size="{_v(0.02, ch.size[1] / 2 - 0.15, ch.size[2] * 0.22)}" '
        f'pos="{_v(ch.size[0] * 0.22 - 0.23, 0, box_z + ch.size[2] * 0.47)}" rgba="0.3 0.4 0.5 1"/>'])


def body_visuals(v: Vehicle, box_z: float) -> str:
    """A light tactical 4x4 drawn from the description's sizes: hull, hood, cab with glass,
    cargo bed, bumpers, lights and fenders (visual only, no mass)."""
    ch, w = v.chassis, v.wheel
    L, W, H = ch.size
    zb = box_z - H / 2                         # underside of the collision box
    hull_h = 0.45 * H
    zh = zb + 0.08 + hull_h / 2                # hull centre
    top = zh + hull_h / 2
    cab_l, cab_h = 0.26 * L, 0.42 * H
    xc = -0.05 * L                             # cab centre
    parts = [
        ("body", "box", (L / 2, W / 2 - 0.05, hull_h / 2), (0, 0, zh), "0.42 0.45 0.32 1", None),
        ("hood", "box", (0.21 * L, W / 2 - 0.12, 0.06), (0.27 * L, 0, top + 0.04), "0.40 0.43 0.30 1",
         _qy(0.06)),
        ("cabin", "box", (cab_l / 2, W / 2 - 0.10, cab_h / 2), (xc, 0, top + cab_h / 2), "0.35 0.38 0.27 1", None),
        ("roof", "box", (cab_l / 2 + 0.05, W / 2 - 0.06, 0.025), (xc, 0, top + cab_h + 0.02), "0.33 0.36 0.25 1",
         None),
        ("windshield", "box", (0.015, W / 2 - 0.16, cab_h * 0.34), (xc + cab_l / 2 + 0.005, 0, top + cab_h * 0.58),
         "0.25 0.33 0.42 1", None),
        ("rear_window", "box", (0.015, W / 2 - 0.2, cab_h * 0.28), (xc - cab_l / 2 - 0.005, 0, top + cab_h * 0.6),
         "0.25 0.33 0.42 1", None),
        ("window_l", "box", (cab_l * 0.42, 0.012, cab_h * 0.3), (xc, W / 2 - 0.09, top + cab_h * 0.6),
         "0.25 0.33 0.42 1", None),
        ("window_r", "box", (cab_l * 0.42, 0.012, cab_h * 0.3), (xc, -(W / 2 - 0.09), top + cab_h * 0.6),
         "0.25 0.33 0.42 1", None),
        ("bed_l", "box", (0.16 * L, 0.03, 0.13), (-0.33 * L, W / 2 - 0.08, top + 0.13), "0.38 0.41 0.29 1", None),
        ("bed_r", "box", (0.16 * L, 0.03, 0.13), (-0.33 * L, -(W / 2 - 0.08), top + 0.13), "0.38 0.41 0.29 1", None),
        ("bed_gate", "box", (0.03, W / 2 - 0.08, 0.13), (-0.49 * L, 0, top + 0.13), "0.38 0.41 0.29 1", None),
        ("bumper_f", "box", (0.06, W / 2, 0.09), (L / 2 + 0.04, 0, zh - 0.05), "0.12 0.12 0.12 1", None),
        ("bumper_r", "box", (0.06, W / 2, 0.09), (-L / 2 - 0.04, 0, zh - 0.05), "0.12 0.12 0.12 1", None),
        ("grille", "box", (0.02, W / 2 - 0.35, 0.12), (L / 2 + 0.005, 0, zh + 0.08), "0.08 0.08 0.08 1", None),
    ]
    out = []
    for name, typ, size, pos, rgba, quat in parts:
        q = f' quat="{quat}"' if quat else ""
        out.append(f'<geom name="{name}" class="visual" type="{typ}" size="{_v(*size)}" pos="{_v(*pos)}"{q} '
                   f'rgba="{rgba}"/>')
    for side, y in (("l", W / 2 - 0.3), ("r", -(W / 2 - 0.3))):
        out.append(f'<geom name="light_{side}" class="visual" type="cylinder" size="0.08 0.02" '
                   f'pos="{_v(L / 2 + 0.01, y, zh + 0.08)}" quat="{_v(0.7071068, 0, 0.7071068, 0)}" '
                   f'rgba="1 0.95 0.7 1"/>')
    zc = v.wheel_center_height - ch.cg_height
    for c, (x, y) in zip(CORNERS, v.wheel_xy):
        out.append(f'<geom name="{c}_fender" class="visual" type="box" size="{_v(w.tire_radius + 0.1, w.tire_width / 2 + 0.05, 0.03)}" '
                   f'pos="{_v(x, y, zc + w.tire_radius + v.suspension.travel + 0.04)}" rgba="0.3 0.32 0.23 1"/>')
    return "\n      ".join(out)


def vehicle_xml(v: Vehicle, decor: bool = False) -> str:
    """The vehicle MJCF. ``decor``: the full visual dress (body shapes, tread blocks, spokes)
    for the renderer's own model; the physics model carries a few plain visual geoms only,
    since MuJoCo computes every geom's pose each step (112 decorative geoms cost ~1 µs)."""
    ch, w, su, st = v.chassis, v.wheel, v.suspension, v.steering
    zc = v.wheel_center_height - ch.cg_height        # wheel centre below the CG
    preload = (ch.mass / 4.0) * 9.81 / su.stiffness   # spring compression at static ride
    box_z = ch.box_bottom_clearance + ch.size[2] / 2 - ch.cg_height
    m_up = w.unsprung_mass * w.upright_mass_fraction
    m_wh = w.unsprung_mass - m_up
    i_tr = m_wh * (3 * w.tire_radius ** 2 + w.tire_width ** 2) / 12
    corners = []
    for c, (x, y) in zip(CORNERS, v.wheel_xy):
        steer = (f'\n          <joint name="{c}_steer" class="steer"/>' if c[0] == "F" else "")
        corners.append(f"""
        <body name="{c}_upright" pos="{_v(x, y, zc)}">
          <joint name="{c}_susp" class="suspension"/>{steer}
          <inertial pos="0 0 0" mass="{_f(m_up)}" diaginertia="0.5 0.5 0.5"/>
          <site name="{c}_center" size="0.03" rgba="1 1 0 1" group="4"/>
          <geom class="visual" type="box" size="0.06 0.06 0.12" rgba="0.25 0.25 0.25 1"/>
          <body name="{c}_wheel">
            <joint name="{c}_spin" class="spin"/>
            <inertial pos="0 0 0" mass="{_f(m_wh)}" diaginertia="{_v(i_tr, w.spin_inertia, i_tr)}"/>
            <geom name="{c}_tire" class="tire"/>
            <geom name="{c}_hub" class="visual" type="cylinder" size="{_v(w.rim_radius, w.tire_width / 2 + 0.005)}" quat="1 1 0 0" rgba="0.55 0.55 0.58 1"/>
            {wheel_visuals(v, c) if decor else plain_spoke(v, c)}
            <geom name="{c}_rim" class="rim"/>
          </body>
        </body>""")
    sensors = []
    for c in CORNERS:
        sensors.append(f'    <framepos name="{c}_pos" objtype="site" objname="{c}_center"/>\n'
                       f'    <framelinvel name="{c}_linvel" objtype="site" objname="{c}_center"/>\n'
                       f'    <frameyaxis name="{c}_axis" objtype="site" objname="{c}_center"/>\n'
                       f'    <framezaxis name="{c}_up" objtype="site" objname="{c}_center"/>\n'
                       f'    <jointvel name="{c}_omega" joint="{c}_spin"/>')
    return f"""<!-- {v.name}: generated by hemob_mj.mjcf.model from {Path(v.source).name}; do not edit by hand. -->
<mujoco model="{v.name}">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="{_f(v.sim.timestep)}" integrator="implicitfast" jacobian="dense" gravity="0 0 -9.81"/>

  <default>
    <default class="{v.name}">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
        <default class="tire">
          <geom type="cylinder" size="{_v(w.tire_radius, w.tire_width / 2)}" quat="1 1 0 0" rgba="0.12 0.12 0.12 1"/>
        </default>
        <default class="tread">
          <geom type="box" size="{_v(0.035, w.tire_width / 2 + 0.004, 0.016)}" rgba="0.06 0.06 0.06 1"/>
        </default>
        <default class="spoke">
          <geom type="box" size="{_v(0.03, 0.012, w.rim_radius * 0.48)}" rgba="0.85 0.55 0.1 1"/>
        </default>
      </default>
      <default class="collision">
        <geom contype="2" conaffinity="1" group="3" density="0" condim="3" friction="0.8"/>
        <default class="rim">
          <geom type="cylinder" size="{_v(w.rim_radius, w.tire_width / 2)}" quat="1 1 0 0" condim="1" priority="1"/>
        </default>
      </default>
      <default class="suspension">
        <joint type="slide" axis="0 0 1" stiffness="{_f(su.stiffness)}" springref="{_f(-preload)}" damping="{_f(su.damping)}" range="{_v(-su.travel, su.travel)}"/>
      </default>
      <default class="steer">
        <joint type="hinge" axis="0 0 1" range="{_v(-st.max_angle, st.max_angle)}" armature="{_f(st.armature)}" damping="{_f(st.damping)}"/>
        <position kp="{_f(st.kp)}" ctrlrange="{_v(-st.max_angle, st.max_angle)}"/>
      </default>
      <default class="spin">
        <joint type="hinge" axis="0 1 0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="{_v(0, 0, ch.cg_height)}" childclass="{v.name}">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="{_f(ch.mass)}" diaginertia="{_v(*ch.inertia)}"/>
      <site name="imu" size="0.05" group="4"/>
      {belly(ch.size, box_z)}
      {body_visuals(v, box_z) if decor else plain_body(v, box_z)}{''.join(corners)}
    </body>
  </worldbody>

  <actuator>
    <position name="FL_steer" joint="FL_steer" class="steer"/>
    <position name="FR_steer" joint="FR_steer" class="steer"/>
  </actuator>

  <sensor>
{chr(10).join(sensors)}
    <framepos name="chassis_pos" objtype="site" objname="imu"/>
    <framequat name="chassis_quat" objtype="site" objname="imu"/>
    <framelinvel name="chassis_linvel" objtype="site" objname="imu"/>
    <frameangvel name="chassis_angvel" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
"""


# the outputs (a, b) of each differential that can be other than open, by topology:
# center (interaxle: front prop, rear prop), front axle (FL, FR), rear axle (RL, RR)
DIFF_OUTPUTS = {"conventional": (("prop_front", "prop_rear"), ("FL_spin", "FR_spin"), ("RL_spin", "RR_spin")),
                "heptu": (None, ("FL_spin", "FR_spin"), ("RL_spin", "RR_spin"))}
DIFF_NAMES = ("center", "front", "rear")


def diff_elements(v: Vehicle, topology: str, layout) -> tuple[list[str], list[str]]:
    """The MJCF of the differentials other than open (docs/drivelines.md): each gets a fixed
    tendon ``<name>_rel`` = ½(q_a − q_b), its outputs' turn relative to its case (its
    spider's DOF, massless), on which a locked differential's equality ``<name>_lock`` holds
    the outputs' speeds equal (a weld of the gear set), and a Torsen or clutch-pack
    differential's friction acts: the tendon's friction row, whose bound the engine plugin sets
    each step from the differential's input torque (src/vehicle.c, hm_diff_friction), bounds
    the torque difference between the outputs, |T_a − T_b| ≤ bound (the frictionloss here only
    makes the row exist). Returns (tendons, equalities)."""
    d = v.driveline
    tendons, eqs = [], []
    if layout is None:
        return tendons, eqs
    for name, outs, kind in zip(DIFF_NAMES, DIFF_OUTPUTS[topology], layout.types):
        if outs is None or kind in ("open", "heptu"):
            continue
        if kind == "vectoring":
            tendons += vectoring_tendons(v, topology, layout, name, outs)
            continue
        fric = ""
        if kind in ("torsen", "clutch"):
            fric = (f' frictionloss="{_f(layout.clutch_preload if kind == "clutch" else 0.0)}"'
                    f' solreffriction="{_v(*d.gear_solref)}" solimpfriction="{_v(*d.brake_solimp)}"')
        tendons.append(f'    <fixed name="{name}_rel"{fric}>\n'
                       f'      <joint joint="{outs[0]}" coef="0.5"/>\n'
                       f'      <joint joint="{outs[1]}" coef="-0.5"/>\n    </fixed>')
        if kind == "locked":
            eqs.append(f'    <tendon name="{name}_lock" tendon1="{name}_rel" class="gear"/>')
    return tendons, eqs


# the prop shaft that turns the rear differential's case (its gear set's −2 joint)
REAR_PROP = {"conventional": "prop_rear", "heptu": "input"}


def vectoring_tendons(v: Vehicle, topology: str, layout, name: str, outs) -> list[str]:
    """The torque-vectoring rear axle's two clutches (docs/drivelines.md): the open rear
    differential stays, and a shaft geared to its case turns (1 + overdrive) times faster;
    a clutch from that shaft to each wheel is a fixed tendon ``<name>_tvl``/``_tvr`` =
    (1 + overdrive)/u_fd·q_prop − q_wheel (the clutch's slip), whose frictionloss, the
    clutch torque the controller commands, drives that wheel (the shaft turns faster, so the
    clutch always slips towards it) and brakes the prop (the reaction, through the case)."""
    d = v.driveline
    coef = (1.0 + layout.vectoring_overdrive) / d.u_fd
    out = []
    for side, wheel in zip("lr", outs):
        out.append(f'    <fixed name="{name}_tv{side}" frictionloss="0" solreffriction="{_v(*d.gear_solref)}" '
                   f'solimpfriction="{_v(*d.brake_solimp)}">\n'
                   f'      <joint joint="{REAR_PROP[topology]}" coef="{_f(coef)}"/>\n'
                   f'      <joint joint="{wheel}" coef="-1"/>\n    </fixed>')
    return out


def driveline_xml(v: Vehicle, topology: str, layout=None) -> str:
    """The driveline MJCF of a topology; ``layout`` (a DiffLayout) adds the locked, Torsen and
    clutch differentials (:func:`diff_elements`); open ones (and no layout) give the MJCF of
    the open-differential driveline, unchanged."""
    d, pu = v.driveline, v.power_unit
    solref, solimp = _v(*d.gear_solref), _v(*d.gear_solimp)
    if topology == "conventional":
        shafts = [("input", d.input_inertia), ("prop_front", d.prop_inertia),
                  ("prop_rear", d.prop_inertia)]
        gears = [("interaxle_diff", [("input", -2.0), ("prop_front", 1.0), ("prop_rear", 1.0)]),
                 ("front_diff", [("FL_spin", d.u_fd), ("FR_spin", d.u_fd), ("prop_front", -2.0)]),
                 ("rear_diff", [("RL_spin", d.u_fd), ("RR_spin", d.u_fd), ("prop_rear", -2.0)])]
        title = "conventional: interaxle, front and rear open differentials"
    elif topology == "heptu":
        shafts = [("input", d.input_inertia + d.prop_inertia), ("ring", d.ring_inertia),
                  ("carrier", d.prop_inertia)]
        gears = [("planetary", [("input", 1.0), ("ring", d.K), ("carrier", -(1.0 + d.K))]),
                 ("front_diff", [("FL_spin", d.g_f), ("FR_spin", d.g_f), ("carrier", -2.0)]),
                 ("rear_diff", [("RL_spin", d.u_fd), ("RR_spin", d.u_fd), ("input", -2.0)])]
        title = (f"HE-PTU: rear prop rigid to the input (= sun), planetary K={_f(d.K)}, "
                 f"carrier to the front diff through g_f={_f(d.g_f)}, ring braked")
    else:
        raise ValueError(f"topology: unknown {topology!r}")
    bodies = "\n".join(
        f'      <body name="{n}_shaft" pos="{_v(i * 0.5, 0, 0)}">\n'
        f'        <joint name="{n}" class="shaft" armature="{_f(J)}"'
        + (f' solreffriction="{solref}" solimpfriction="{_v(*d.brake_solimp)}"'
           if n == "ring" else "") + '/>\n'
        '        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>\n'
        '      </body>' for i, (n, J) in enumerate(shafts))
    tendons = "\n".join(
        f'    <fixed name="{g}">\n' + "\n".join(
            f'      <joint joint="{j}" coef="{_f(c)}"/>' for j, c in coefs) + "\n    </fixed>"
        for g, coefs in gears)
    eqs = "\n".join(f'    <tendon name="{g}" tendon1="{g}" class="gear"/>' for g, _ in gears)
    d_ten, d_eqs = diff_elements(v, topology, layout)
    if d_ten:
        tendons += "\n" + "\n".join(d_ten)
        title += "; " + ", ".join(f"{t} {n}" for n, t in zip(DIFF_NAMES, layout.types) if t not in ("open", "heptu"))
    if d_eqs:
        eqs += "\n" + "\n".join(d_eqs)
    return f"""<!-- {v.name} driveline, {title}.
     Generated by hemob_mj.mjcf.model; do not edit by hand. Shafts are hinge joints with
     armature; every gear set is a fixed tendon held at zero length by an equality. -->
<mujoco model="{v.name}-driveline-{topology}">
  <default>
    <default class="shaft">
      <joint type="hinge" axis="0 1 0"/>
    </default>
    <default class="gear">
      <equality solref="{solref}" solimp="{solimp}"/>
    </default>
  </default>

  <worldbody>
    <body name="driveline" pos="0 0 -20">
{bodies}
    </body>
  </worldbody>

  <tendon>
{tendons}
  </tendon>

  <equality>
{eqs}
  </equality>

  <actuator>
    <motor name="power_unit" joint="input" ctrlrange="{_v(-pu.torque_max, pu.torque_max)}"/>
  </actuator>
</mujoco>
"""


def scene_xml(v: Vehicle, topology: str, nrow: int = 2, ncol: int = 2,
              size=(150.0, 6.0, 0.001, 1.0), center_x: float = 150.0,
              z_offset: float = 0.0, start=(5.0, 0.0, 0.0), vis_nrow: int = 2,
              vis_ncol: int = 2, tex_nrow: int | None = None, tex_ncol: int | None = None) -> str:
    """Scene with terrain; the hfield elevations are set after compiling (zeros here).

    Two heightfields share one terrain: ``terrain`` (collision, group 3, the run's full
    resolution) and ``terrain_vis`` (visual only, decimated, μ_px texture), so that a
    software renderer does not draw hundreds of thousands of triangles per frame.
    """
    x0, y0, zg = start
    zc = zg + v.chassis.cg_height
    nq_drive = 3
    nq = 7 + 4 + 2 + 4 + nq_drive
    qpos = [x0, y0, zc, 1, 0, 0, 0] + [0.0] * (nq - 7)
    return f"""<!-- hemob scene: vehicle + {topology} driveline + terrain. Generated by hemob_mj.mjcf.model. -->
<mujoco model="hemob-scene-{topology}">
  <include file="{VEHICLE_FILE}"/>
  <include file="driveline_{topology}.xml"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.35 0.35 0.35" specular="0 0 0"/>
    <map znear="0.02" zfar="500"/>
    <quality shadowsize="2048"/>
    <global offwidth="1920" offheight="1080"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1" width="256" height="256"/>
    <!-- the μ_px map as colour, filled in after compiling (hemob_mj.apps.render); row 0 is +y -->
    <texture name="terrain_mu" type="2d" builtin="flat" rgb1="0.45 0.38 0.28" width="{tex_ncol or vis_ncol}" height="{tex_nrow or vis_nrow}"/>
    <material name="terrain" texture="terrain_mu" texrepeat="1 1" reflectance="0"/>
    <hfield name="terrain" nrow="{nrow}" ncol="{ncol}" size="{_v(*size)}"/>
    <hfield name="terrain_vis" nrow="{vis_nrow}" ncol="{vis_ncol}" size="{_v(*size)}"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 50" dir="0.3 0.2 -1" directional="true" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <geom name="terrain" type="hfield" hfield="terrain" pos="{_v(center_x, 0, z_offset)}" group="3" rgba="0.45 0.38 0.28 1" contype="1" conaffinity="2" condim="3" friction="0.8" priority="0"/>
    <geom name="terrain_vis" type="hfield" hfield="terrain_vis" pos="{_v(center_x, 0, z_offset)}" material="terrain" group="2" contype="0" conaffinity="0"/>
  </worldbody>

  <keyframe>
    <key name="home" qpos="{_v(*qpos)}"/>
  </keyframe>
</mujoco>
"""


def assets(v: Vehicle, decor: bool = False, layout=None) -> dict[str, bytes]:
    out = {VEHICLE_FILE: vehicle_xml(v, decor).encode()}
    for t in TOPOLOGIES:
        out[f"driveline_{t}.xml"] = driveline_xml(v, t, layout if (layout is not None and
                                                                   layout.topology == t) else None).encode()
    return out


def compile_scene(v: Vehicle, topology: str, decor: bool = False, layout=None, **scene_kw) -> mujoco.MjModel:
    """The scene of a topology; ``layout`` (a DiffLayout of that topology) adds its locked,
    Torsen and clutch differentials."""
    return mujoco.MjModel.from_xml_string(scene_xml(v, topology, **scene_kw), assets(v, decor, layout))


def check_model(v: Vehicle) -> None:
    """Compile both scenes of ``v`` and evaluate them once: a description that MuJoCo
    refuses, or whose state is not finite at rest, raises VehicleError (CLI: exit 2)."""
    import numpy as np

    from hemob_mj.inputs.vehicle import VehicleError
    from hemob_mj.physics.driveline import PARTS, DiffLayout
    d = v.driveline
    named = [getattr(d, p) for p in PARTS]
    layout = None
    if any(x is not None for x in named):      # the file's own differentials
        layout = DiffLayout(*(x or ("heptu" if (p == "center" and d.center is None) else "open")
                              for p, x in zip(PARTS, named)),
                            torsen_bias=d.torsen_bias, clutch_preload=d.clutch_preload,
                            clutch_ramp=d.clutch_ramp, vectoring_overdrive=d.vectoring_overdrive,
                            vectoring_capacity=d.vectoring_capacity)
    for topology in TOPOLOGIES:
        try:
            m = compile_scene(v, topology, layout=layout if (layout is not None and
                                                             layout.topology == topology) else None)
        except ValueError as e:
            raise VehicleError(f"--vehicle {v.name}: MuJoCo cannot compile the {topology} model: "
                               f"{str(e).splitlines()[0]}") from None
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
        if not (np.isfinite(d.qacc).all() and np.isfinite(d.xpos).all()):
            raise VehicleError(f"--vehicle {v.name}: the {topology} model is not finite at rest")


def write_models(v: Vehicle, folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    files = dict(assets(v))
    for t in TOPOLOGIES:
        files[f"scene_{t}.xml"] = scene_xml(v, t).encode()
    out = []
    for name, data in files.items():
        p = folder / name
        p.write_bytes(data)
        out.append(p)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hemob_mj.mjcf.model",
                                 description="Write the MJCF files generated from a vehicle description.")
    ap.add_argument("--vehicle", default=None, help="vehicle TOML (default: the shipped hemob-4x4)")
    ap.add_argument("--write", required=True, type=Path, help="output folder (e.g. models)")
    a = ap.parse_args(argv)
    for p in write_models(load_vehicle(a.vehicle), a.write):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
