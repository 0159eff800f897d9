"""A run's named arrays, the columns of its log rows, and its stops at a row.

A run (hemob_mj.plugin.runs) keeps what its rows, stops, summary and controllers read in four
flat arrays, filled from the engine plugin's outputs and ``plugin_state`` at each row: ``P``
parameters, ``S`` state carried from step to step, ``O`` outputs of the last step (float64)
and ``IX`` indices into MuJoCo's arrays (int64). Each is laid out by one field list below,
(name, length, meaning), which gives the module constants ``P_<NAME>``, ``S_<NAME>``,
``O_<NAME>``, ``IX_<NAME>`` (a field's first element) and ``<prefix>SIZE``, and a structured
dtype with the same offsets: ``PARAMS.view(P).dt``, ``STATE.view(S).slip`` read and write
the array by name. Field order is the arrays' layout and that of a log row's O and S
columns (:func:`row_layout`); a field is added at the end of its list.
"""
from __future__ import annotations

import numpy as np

from hemob_mj.physics.soil_law import MAX_SOIL_SEGMENTS, MAX_SOILS, NRUT, RUT_FIELDS
from hemob_mj.engine.task import (CODE_END, CODE_GOAL, CODE_IMMOBILE, CODE_NONFINITE, CODE_OFF_ROUTE,
                                  CODE_ROUTE_END, stop_row)
import math


class Layout:
    """A flat array's fields: (name, length, meaning) each, in order."""

    def __init__(self, prefix: str, fields, dtype=np.float64):
        self.prefix = prefix
        self.fields = tuple(fields)
        self.base = np.dtype(dtype)
        self.offsets: dict[str, int] = {}
        self.lengths: dict[str, int] = {}
        off = 0
        for name, n, _doc in self.fields:
            if name in self.offsets:
                raise ValueError(f"{prefix}: field {name} twice")
            self.offsets[name], self.lengths[name] = off, n
            off += n
        self.size = off
        it = self.base.itemsize
        self.dtype = np.dtype({"names": list(self.offsets),
                               "formats": [self.base if self.lengths[k] == 1 else (self.base, (self.lengths[k],))
                                           for k in self.offsets],
                               "offsets": [it * o for o in self.offsets.values()], "itemsize": it * self.size})

    def constants(self) -> dict[str, int]:
        """``<PREFIX><NAME>``: each field's offset, and ``<PREFIX>SIZE``."""
        out = {f"{self.prefix}{k.upper()}": o for k, o in self.offsets.items()}
        out[f"{self.prefix}SIZE"] = self.size
        return out

    def zeros(self, extra: int = 0) -> np.ndarray:
        """A flat array of this layout (``extra`` more entries after it)."""
        return np.zeros(self.size + extra, dtype=self.base)

    def view(self, arr: np.ndarray):
        """The array's fields by name (a numpy record viewing its first ``size`` entries)."""
        if arr.dtype != self.base or arr.ndim != 1 or arr.shape[0] < self.size or not arr.flags.c_contiguous:
            raise ValueError(f"{self.prefix}: not a flat {self.base} array of {self.size} entries")
        return arr[:self.size].view(dtype=self.dtype, type=np.recarray)[0]

    def names(self, index: int) -> str:
        """The field (and element) at ``index``: e.g. 'rw[2]'."""
        for k, o in self.offsets.items():
            if o <= index < o + self.lengths[k]:
                return k if self.lengths[k] == 1 else f"{k}[{index - o}]"
        raise IndexError(index)


PARAMS = Layout("P_", (
    # the step
    ("dt", 1, "s, physics step"),
    ("sigma", 1, "m, tire relaxation length"), ("veps", 1, "m/s, slip regularization"),
    ("zeta", 1, "carcass damping ratio"),
    ("jspin", 1, "kg·m², wheel spin inertia"), ("mcorner", 1, "kg, vehicle mass per wheel"),
    ("tire_r", 1, "m, tire radius"), ("tire_k", 1, "N/m, radial stiffness"), ("tire_c", 1, "N·s/m, radial damping"),
    # driveline and protocol
    ("ufd", 1, "final drive ratio"), ("k", 1, "planetary K"), ("ulock", 1, "u_lock"),
    ("ramp", 1, "s, the protocol's ramp"),
    ("proto", 1, "0 speed protocol, 1 power, 2 torque (S_TCMD)"),
    # terrain grid
    ("tx0", 1, "m, first x node"), ("tdx", 1, "m, x spacing"), ("tnx", 1, "x nodes"),
    ("ty0", 1, "m, first y node"), ("tdy", 1, "m, y spacing"), ("tny", 1, "y nodes"),
    ("rw", 4, "m, rolling radii r_w^0"),
    # the driver and lane keeping (the plugin's)
    ("speed", 1, "m/s, V*"),
    ("lk_a", 1, "lane keeping lead"), ("lk_max", 1, "rad, steering limit"), ("lk_ke", 1, "Stanley gain"),
    ("lk_kr", 1, "yaw-rate gain"), ("lk_vs", 1, "m/s, softening speed"),
    ("goal", 1, "m, the run's goal distance"), ("end_x", 1, "m, course end"),
    ("immobile", 1, "1: the immobility rule stops"), ("row_base", 1, "the step count the rows count from"),
    ("power_drives", 1, "1: the power protocol drives"), ("window", 1, "s, immobility window"),
    ("window_dx", 1, "m, immobility distance"),
    # the optimized and adaptive u controllers (the plugin's)
    ("kctrl", 1, "KCTRL_*: which built-in u controller runs"), ("ctrl_dt", 1, "s, control period"),
    ("mass", 1, "kg, vehicle mass"), ("qs_power", 1, "1: the power objective"),
    ("qs_bw", 1, "brake weight"), ("qs_margin", 1, "WMI margin"), ("qs_tau", 1, "s, demand filter"),
    ("qs_iter", 1, "torque split iterations (QS_NEWTON)"), ("umax", 1, "u_max"),
    ("ka_lam", 1, "EKF forgetting"), ("ka_smin", 1, "EKF slip threshold"), ("ka_noise2", 1, "EKF noise²"),
    ("ncand", 1, "candidate ratios after the layout (P_CAND)"),
    # the tire–terrain law (docs/soils.md)
    ("soil", 1, "0: Eq. 15 everywhere; 1: the Bekker–Wong law somewhere (physics/soil_law.py)"),
    ("soil_tab", 6 * MAX_SOILS, "the soils: n, k_c, k_φ, c, φ (rad), K each"),
    ("soil_course", 1, "the course's soil (its row of soil_tab); −1: Eq. 15"),
    ("soil_nseg", 1, "segments setting a soil"),
    ("soil_seg", 4 * MAX_SOIL_SEGMENTS, "each: x0, x1 (m), side (0 both, 1 left y ≥ 0, 2 right), soil row"),
    ("soil_map", 1, "1: the terrain's maps carry the patches' and classes' soils (a 5th map, "
                    "Terrain.soil_patch)"),
    ("soil_pat", MAX_SOIL_SEGMENTS, "the soil row of each patch, then each class, that sets a soil"),
    ("tire_b", 1, "m, tire width"), ("tire_p", 1, "Pa, inflation + carcass pressure"),
    ("rut_dx", 1, "m, a rut cell along x"),
    # the launch (task.launch_end, physics.driver.target_speed)
    ("launch", 1, "s, the immobility rule judges rows from here"), ("v0", 1, "m/s, V* at t = 0 (start_speed)"),
    # a route (hemob_mj.physics.route): its progress, end and off-route stops
    ("route", 1, "1: a route is followed (progress along it, its end and off-route stops); 0: the line y = 0"),
    ("route_len", 1, "m, the route's length"), ("off_route", 1, "m, |e_y| beyond which the rows stop"),
    # the torque-vectoring rear axle (docs/drivelines.md)
    ("tv_kernel", 1, "1: the plugin runs the vectoring law (SlipYawVectoring) at the control instants"),
))

STATE = Layout("S_", (
    ("slip", 4, "relaxed longitudinal slips"), ("tana", 4, "relaxed tan α"),
    ("gov_i", 1, "governor integral"), ("gov_t", 1, "N·m, power unit torque"),
    ("brk_i", 1, "ring servo integral"), ("brk_t", 1, "N·m, servo torque command"),
    ("brk_f", 1, "eddy field"), ("brk_tgt", 1, "rad/s, ring speed target"),
    ("uref", 1, "rate-limited u"), ("ucmd", 1, "commanded u"), ("w0cmd", 1, "rad/s, ω_0*"),
    ("steer", 1, "rad, steering command"), ("ein", 1, "J, input work"), ("ebrk", 1, "J, brake work"),
    ("ewhl", 1, "J, wheel work"), ("minwmi", 1, "smallest WMI"), ("minvmi", 1, "smallest VMI"),
    ("umeas", 1, "measured u_HE-PTU"), ("steps", 1, "steps taken"), ("etasum", 1, "Σ η_vmp"),
    ("vxprev", 1, "V_x at the last instant (NaN: none)"), ("vstar", 1, "V* at the last instant (NaN: none)"),
    ("xstart", 1, "m, first row's x"),
    ("rhead", 1, "immobility ring head"), ("rlen", 1, "its length"), ("warn0", 1, "MuJoCo's warnings before"),
    ("nctrl", 1, "control instants run"), ("stop", 1, "STOP_*: why the rows stopped"),
    ("fdem", 1, "N, force demand"), ("demand", 1, "N, filtered demand"), ("dset", 1, "1: demand set"),
    ("ulast", 1, "the last chosen u"),
    ("theta", 8, "the adaptive estimates μ̂, k̂ of each wheel (2·i + j)"),
    ("pcov", 16, "their covariances (4·i + 2·a + b)"),
    ("tcmd", 1, "N·m, the torque protocol's T_in command of the step"),
    ("rut", 2 * NRUT * RUT_FIELDS, "the front wheels' ruts along x, a ring per track (physics/soil_law.py)"),
    ("lkidx", 1, "the lane keeping's path segment"), ("ridx", 1, "the chassis point's route segment"),
    ("sroute", 1, "m, the chassis point's arc length along the route"),
    ("ey", 1, "m, its cross-track error (left +)"),
    ("ediff", 1, "J, the differentials' friction work"),
    ("tv_cmd", 2, "N·m, the torque-vectoring clutches' torques (left, right), from its controller"),
    ("zground", 4, "m, the depth below the original surface of the ground under each wheel "
                   "(Bekker–Wong: physics/soil.ramp; 0 on hard ground)"),
    ("zslope", 4, "the slope z/l of each wheel's last step on soil (physics/soil.descent_slope)"),
))

OUTPUTS = Layout("O_", (
    ("fx", 4, "N"), ("fy", 4, "N"), ("rx", 4, "N"), ("rz", 4, "N"), ("vx", 4, "m/s, contact frame"),
    ("omega", 4, "rad/s"), ("mu", 4, "μ_px"), ("k", 4, ""), ("fr", 4, "f_r"), ("torque", 4, "N·m, wheel torques"),
    ("wmi", 4, "WMI"), ("wpos", 12, "m, wheel-centre positions (4 × 3)"),
    ("tbrk", 1, "N·m, brake torque"), ("tin", 1, "N·m, input torque"), ("w0", 1, "rad/s, input speed"),
    ("wring", 1, "rad/s, ring speed"), ("pin", 1, "W, input power"), ("pbrk", 1, "W, brake power"),
    ("pshaft", 1, "W, shafts' d(kinetic energy)/dt"), ("vmi", 1, "VMI"), ("ka1", 1, "K_a front"),
    ("ka2", 1, "K_a rear"), ("ra0", 1, "m, r_a^0"), ("ras", 1, "m, r_a*^0"), ("mh1", 1, "m_H front"),
    ("mh2", 1, "m_H rear"), ("va", 1, "m/s, V_a"), ("vas", 1, "m/s, V_a*"), ("sda", 1, "s_δa"),
    ("eta", 1, "η_vmp"), ("cvx", 1, "m/s, chassis V_x"),
    ("sinkage", 4, "m, sinkage below the surface the wheel meets (Bekker–Wong; 0 on Eq. 15)"),
    ("frc", 4, "N, compaction resistance (Bekker–Wong; 0 on Eq. 15)"),
    ("diff_dt", 3, "N·m, each differential's torque difference T_a − T_b (center, front, rear)"),
    ("diff_dw", 3, "rad/s, its speed difference ω_a − ω_b"),
    ("diff_p", 3, "W, the power its friction dissipates"),
    ("diff_tin", 3, "N·m, its input torque (Σ of its outputs' gear torques)"),
))

INDEX = Layout("IX_", (
    ("scvel", 3, "sensordata addresses: chassis linear velocity"), ("scpos", 3, "chassis position"),
), dtype=np.int64)

LAYOUTS = (PARAMS, STATE, OUTPUTS, INDEX)

# The offsets as module constants (P_DT, P_RW, …, S_SLIP, O_FX, IX_SPOS, P_SIZE, …).
__all__ = ["Layout", "PARAMS", "STATE", "OUTPUTS", "INDEX", "LAYOUTS"]
for _layout in LAYOUTS:
    for _name, _off in _layout.constants().items():
        globals()[_name] = _off
        __all__.append(_name)
del _layout, _name, _off


P_CAND = P_SIZE    # noqa: F821  the built-in u controller's candidate ratios follow P
KCTRL_NONE, KCTRL_OPTIMIZED, KCTRL_ADAPTIVE = 0, 1, 2      # P_KCTRL: which built-in u controller runs
# S_STOP: why the rows stopped (task's codes)
STOP_GOAL, STOP_END, STOP_IMMOBILE, STOP_NONFINITE = CODE_GOAL, CODE_END, CODE_IMMOBILE, CODE_NONFINITE
STOP_ROUTE_END, STOP_OFF_ROUTE = CODE_ROUTE_END, CODE_OFF_ROUTE
__all__ += ["P_CAND", "KCTRL_NONE", "KCTRL_OPTIMIZED", "KCTRL_ADAPTIVE"]


# ------------------------------------------------------------------ layout of a log row
R_T, R_UCMD, R_W0CMD, R_STEER = 0, 1, 2, 3
R_ROLL, R_PITCH, R_YAW, R_VX = 4, 5, 6, 7      # the chassis angles and V_x
R_SD = 8


def row_layout(nsd: int, nb: int, nq: int = 0) -> dict:
    """Column offsets of a row (plugin.runs._RowStage writes them): time, commands, sensordata,
    the /tf bodies' xpos, xquat, xmat, O and S, the /tf frames (7 each: translation, rotation
    x y z w; the first body in the world, the others in its frame), then the ``nq`` of qpos
    after the row's step (what a renderer poses the model with)."""
    xpos = R_SD + nsd
    xquat = xpos + 3 * nb
    xmat = xquat + 4 * nb
    o = xmat + 9 * nb
    s = o + O_SIZE
    tf = s + S_SIZE
    qpos = tf + 7 * nb
    return {"sd": R_SD, "xpos": xpos, "xquat": xquat, "xmat": xmat, "O": o, "S": s, "tf": tf,
            "qpos": qpos, "width": qpos + nq}


def row_stops(P, S, ring, t, x, w0cmd, x_chassis):
    """task.stop_row at a row with P and S (the first row's progress, the immobility ring's
    head and length): ``x`` the progress (chassis x, or arc length on a route),
    ``x_chassis`` the chassis x (the course end). Sets S_STOP; returns whether to stop."""
    # 0.05: task.DRIVE_OMEGA0; rows of the launch are outside the window (task.launch_end)
    driving = (w0cmd > 0.05 or P[P_POWER_DRIVES] != 0.0) and t >= P[P_LAUNCH]
    S[S_STOP] = stop_row(ring, S[S_RHEAD:S_RHEAD + 2], S[S_XSTART:S_XSTART + 1], t, x, x_chassis, S[S_EY],
                         driving, P[P_GOAL], P[P_END_X], P[P_IMMOBILE] != 0.0, P[P_WINDOW], P[P_WINDOW_DX],
                         P[P_ROUTE_LEN] if P[P_ROUTE] != 0.0 else -1.0, P[P_OFF_ROUTE])
    return S[S_STOP] != 0.0


def tf_frames(tfb, xpos, xquat, xmat, row, c):
    """The /tf frames of a row into ``row[c:]``, in foxglove.transforms_lists' operations: the
    first body's pose in the world, each other's in the first's frame (R₀ᵀ·Δp, q₀*·q)."""
    b0 = tfb[0]
    cx, cy, cz = xpos[b0, 0], xpos[b0, 1], xpos[b0, 2]
    w0, a0, b0q, c0 = xquat[b0, 0], xquat[b0, 1], xquat[b0, 2], xquat[b0, 3]
    r00, r01, r02 = xmat[b0, 0], xmat[b0, 1], xmat[b0, 2]
    r10, r11, r12 = xmat[b0, 3], xmat[b0, 4], xmat[b0, 5]
    r20, r21, r22 = xmat[b0, 6], xmat[b0, 7], xmat[b0, 8]
    row[c], row[c + 1], row[c + 2] = cx, cy, cz
    row[c + 3], row[c + 4], row[c + 5], row[c + 6] = a0, b0q, c0, w0
    for i in range(1, tfb.shape[0]):
        b = tfb[i]
        dx, dy, dz = xpos[b, 0] - cx, xpos[b, 1] - cy, xpos[b, 2] - cz
        w, a, bb, cc = xquat[b, 0], xquat[b, 1], xquat[b, 2], xquat[b, 3]
        k = c + 7 * i
        row[k] = r00 * dx + r10 * dy + r20 * dz
        row[k + 1] = r01 * dx + r11 * dy + r21 * dz
        row[k + 2] = r02 * dx + r12 * dy + r22 * dz
        row[k + 3] = w0 * a - a0 * w - b0q * cc + c0 * bb
        row[k + 4] = w0 * bb + a0 * cc - b0q * w - c0 * a
        row[k + 5] = w0 * cc - a0 * bb + b0q * a - c0 * w
        row[k + 6] = w0 * w + a0 * a + b0q * bb + c0 * cc


def stage_stops(P, IX, S, O, sensordata, window, t_row):
    """The stops after a row: a non-finite vehicle state, then :func:`row_stops` (S_STOP says
    which). Returns whether the rows stop."""
    finite = math.isfinite(O[O_ETA]) and math.isfinite(O[O_VMI])
    for q in range(3):
        finite = finite and math.isfinite(sensordata[IX[IX_SCPOS + q]]) and \
            math.isfinite(sensordata[IX[IX_SCVEL + q]])
    if not finite:
        S[S_STOP] = STOP_NONFINITE
        return True
    x = sensordata[IX[IX_SCPOS]]
    return row_stops(P, S, window, t_row, S[S_SROUTE] if P[P_ROUTE] != 0.0 else x, S[S_W0CMD], x)
