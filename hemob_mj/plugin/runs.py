"""hemob's runs on the engine plugin: MuJoCo's ``mj_step`` on the plugin scene
(:func:`hemob_mj.plugin.scene.compile_plugin_scene`) carries the physics; Python orchestrates.

The plugin (C) runs, at each step or control instant: the driver, governor and lane keeping
(speed, power or torque drive), the built-in optimized and adaptive HE-PTU controllers and the
vectoring axle's slip-yaw law. Their Python objects are then not called; their commands and
state are mapped into the run's S for the rows, the /adaptive channel and the controller
object. Python sets, between ``mj_step`` calls: a V*(t) profile on the ``v_star`` actuator and
the lane keeping's (or the user's) steer on the two steer servos at each instant, the torque
protocol's T_in(t) on ``torque`` at each step, the u command of any other controller once a
control period (a FixedRatio at the first instant only), and a user's vectoring commands on
``tv_left``/``tv_right``.

The log rows have the columns of :func:`hemob_mj.engine.kstate.row_layout`. They are filled from
the plugin's outputs and ``plugin_state`` and MuJoCo's sensordata, xpos, xquat, xmat and qpos,
through the run's arrays O (outputs) and S (state), which the run loop, the History, the log and
the summary (:mod:`hemob_mj.engine.runner`) read. Computed here rather than in C: the input
power ``t_in*omega0`` and the brake's ``|t_brake*omega_ring|``. The running minima of the WMI and
VMI from ``MEAN_FROM`` and the sum of eta_vmp are the plugin's state, so the steps between
events that need Python are one ``mj_step(nstep)`` call. The ring servo's torque command and
speed target (S_BRK_T, S_BRK_TGT) are NaN: nothing reads them.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from hemob_mj.controllers.base import Measurement
from hemob_mj.engine.arrays import _runs_in_c
from hemob_mj.engine.errors import ControllerFailed, SimulationDiverged
from hemob_mj.engine.kstate import KCTRL_ADAPTIVE, stage_stops as _stage_stops, tf_frames as _tf_frames
from hemob_mj.engine.rows import quat_to_euler
from hemob_mj.engine.simbase import SimulationBase

# the plugin's outputs (layout("outputs")) and the O fields of the same quantity
_OUT_TO_O = {"f_x": "O_FX", "f_y": "O_FY", "r_x": "O_RX", "r_z": "O_RZ", "v_x": "O_VX", "omega": "O_OMEGA",
             "mu": "O_MU", "k": "O_K", "f_r": "O_FR", "torque": "O_TORQUE", "wmi": "O_WMI", "t_in": "O_TIN",
             "omega0": "O_W0", "vmi": "O_VMI", "k_a": "O_KA1", "r_a0": "O_RA0", "r_a_star0": "O_RAS",
             "m_h": "O_MH1", "v_a": "O_VA", "v_a_star": "O_VAS", "s_delta_a": "O_SDA", "eta_vmp": "O_ETA",
             "v_x_chassis": "O_CVX", "sinkage": "O_SINKAGE", "r_c": "O_FRC", "diff_dt": "O_DIFF_DT",
             "diff_dw": "O_DIFF_DW", "diff_p": "O_DIFF_P", "diff_tin": "O_DIFF_TIN", "p_shaft": "O_PSHAFT"}
_OUT_TO_O_HEPTU = {"t_brake": "O_TBRK", "omega_ring": "O_WRING"}
# the plugin's plugin_state (layout("state")) and the S fields of the same quantity
_STATE_TO_S = {"slip": "S_SLIP", "tan_a": "S_TANA", "gov_i": "S_GOV_I", "brake_i": "S_BRK_I",
               "brake_field": "S_BRK_F", "u_ref": "S_UREF", "w0_cmd": "S_W0CMD", "steer_cmd": "S_STEER",
               "e_in": "S_EIN", "e_brake": "S_EBRK", "e_wheels": "S_EWHL", "steps": "S_STEPS",
               "vx_prev": "S_VXPREV", "v_star": "S_VSTAR", "instants": "S_NCTRL", "f_demand": "S_FDEM",
               "rut": "S_RUT", "lk_idx": "S_LKIDX", "route_idx": "S_RIDX", "s_route": "S_SROUTE",
               "e_y": "S_EY", "e_diff": "S_EDIFF", "zground": "S_ZGROUND", "zslope": "S_ZSLOPE",
               "min_wmi": "S_MINWMI", "min_vmi": "S_MINVMI", "eta_sum": "S_ETASUM"}
# the summary's running minima and sum among them (the plugin's, over every physics step)
_SUMS = ("min_wmi", "min_vmi", "eta_sum")
# the built-in HE-PTU controller's state (where the plugin runs it) and its S fields
_CTRL_TO_S = {"theta": "S_THETA", "pcov": "S_PCOV", "demand": "S_DEMAND", "dset": "S_DSET", "ulast": "S_ULAST",
              "ucmd": "S_UCMD"}


class EngineUnsupported(ValueError):
    """What the engine cannot run (a bad-input error: one line); ``why``: what it is, in words."""

    def __init__(self, message: str, why: str = ""):
        super().__init__(message)
        self.why = why or message


def check_supported(sim: SimulationBase) -> None:
    """Refuse (EngineUnsupported) what the engine plugin cannot run: the tests' Python path."""
    if not sim.compiled or sim.python_control:
        why = ("the Python control path (compiled=False, HEMOB_REFERENCE=1) is the tests' numpy "
               "reference's (tests/reference_stepper.py), not a run's")
        raise EngineUnsupported(f"HEMOB_REFERENCE: {why} ({sim.driveline}); unset it: every --engine runs "
                                "on the engine plugin", why)


def _stretch(s: int, most: int, csteps: int, lsteps: int, base: int | None) -> tuple[int, bool]:
    """(steps, whether its last step is a log row's) of the stretch from step ``s``, at most
    ``most``: up to the next control instant, and up to and including the next log row's step
    (``base``: the rows' first step), or without rows (``base`` None) up to the next check,
    every ``lsteps``."""
    k = min(most, csteps - s % csteps)
    if base is None:
        return min(k, lsteps - s % lsteps), False
    r = (base - s) % lsteps + 1        # steps up to and including the next row's
    return (r, True) if r <= k else (k, False)


def _columns(rows: np.ndarray, a: int, b: int, *shape) -> np.ndarray:
    """The columns a:b of every row of ``rows`` as an array of ``shape`` a row (a view)."""
    v = rows[:, a:b].view()
    v.shape = (rows.shape[0], *shape)       # raises where it could not be a view
    return v


class _RowStage:
    """The log rows of a :meth:`PluginSimulation.run_rows` call (``kstate.row_layout``), in two
    passes. At a row (:meth:`put`) what changes with the state is copied: time, commands, V_x,
    sensordata, the /tf bodies' xpos, xquat and xmat, O, S and (where the rows have room) qpos.
    At the call's end (:meth:`finish`), for all its rows at once, what the copies give: the
    chassis angles (``rows.quat_to_euler``) and the /tf frames (``kstate.tf_frames``)."""

    def __init__(self, sim, rows: np.ndarray):
        K, lay = sim._K, sim.row_cols
        nsd, nb = sim._nsd, len(sim._tf_bodies)
        self.rows, self.K, self.nb = rows, K, nb
        self.tfb = sim._tf_bodies.astype(np.int64)
        self.cq = [K.R_SD + int(c) for c in sim.s_cquat]      # the chassis quaternion's columns
        self.tf = lay["tf"]
        self.sd = _columns(rows, K.R_SD, K.R_SD + nsd, nsd)
        self.xpos = _columns(rows, lay["xpos"], lay["xquat"], nb, 3)
        self.xquat = _columns(rows, lay["xquat"], lay["xmat"], nb, 4)
        self.xmat = _columns(rows, lay["xmat"], lay["O"], nb, 9)
        self.O = _columns(rows, lay["O"], lay["S"], K.O_SIZE)
        self.S = _columns(rows, lay["S"], lay["S"] + K.S_SIZE, K.S_SIZE)
        nq = sim.model.nq
        room = rows.shape[1] >= lay["qpos"] + nq
        self.qpos = _columns(rows, lay["qpos"], lay["qpos"] + nq, nq) if room else None
        # what a row copies: the run's O and S, and views of the plugin's data
        d = sim.data
        self.kO, self.kS = sim._kO, sim._kS
        self.d_sd, self.d_qpos = d.sensordata[:nsd], d.qpos
        self.d_xpos, self.d_xquat, self.d_xmat = d.xpos, d.xquat, d.xmat
        # the stops' inputs: the run's parameters and indices, which they only read, as
        # Python lists (an item of a list costs a third of an array's; the same numbers)
        self.stop_args = (sim._kP.tolist(), sim._kIX.tolist(), sim._kS, sim._kO, d.sensordata, sim._kring)

    def stops(self, t_row: float) -> bool:
        """The stops at the row just put (``kstate.stage_stops``): whether the rows stop."""
        return _stage_stops(*self.stop_args, t_row)

    def put(self, i: int, t_row: float) -> None:
        """Row ``i``: the state of the step just taken (O and S filled from it)."""
        K, r, tfb, O, S = self.K, self.rows[i], self.tfb, self.kO, self.kS
        r[K.R_T] = t_row
        r[K.R_UCMD], r[K.R_W0CMD], r[K.R_STEER] = S[K.S_UCMD], S[K.S_W0CMD], S[K.S_STEER]
        r[K.R_VX] = O[K.O_CVX]
        self.sd[i] = self.d_sd
        self.xpos[i], self.xquat[i], self.xmat[i] = self.d_xpos[tfb], self.d_xquat[tfb], self.d_xmat[tfb]
        self.O[i], self.S[i] = O, S
        if self.qpos is not None:
            self.qpos[i] = self.d_qpos

    def finish(self, a: int, b: int) -> None:
        """Rows a:b's chassis angles and /tf frames, from their copies."""
        if b <= a:
            return
        K, block = self.K, self.rows[a:b]
        assert (K.R_PITCH, K.R_YAW) == (K.R_ROLL + 1, K.R_ROLL + 2)     # three adjacent columns
        block[:, K.R_ROLL:K.R_YAW + 1] = [quat_to_euler(q) for q in block[:, self.cq].tolist()]
        ax = lambda x: x[a:b].transpose(1, 2, 0)        # (bodies, numbers, rows)
        _tf_frames(np.arange(self.nb), ax(self.xpos), ax(self.xquat), ax(self.xmat), block.T, self.tf)


class PluginSimulation(SimulationBase):
    """The Simulation (``hemob_mj.Simulation``): ``model`` and ``data`` are the plugin scene's;
    ``start_model``/``start_data`` the scene without the plugin, whose reset sets the start."""

    engine = "plugin"
    reaches_mujoco_structs = False      # no ctypes, no offsets: MuJoCo's own mj_step and bindings
    stretch_max: int | None = None      # the most steps of one mj_step(nstep) call (None: no limit)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        check_supported(self)
        self._plugin_init()

    def cone_bn(self) -> list:
        """Each wheel's load-weighted mean Brixius mobility number over the steps it was loaded on
        cone-index soil, sum(Bn*R_z)/sum(R_z) (the plugin's state bn_wsum over bn_load;
        docs/cone-index.md), None where never."""
        ps = self.data.plugin_state
        o, q = self._st["bn_wsum"][0], self._st["bn_load"][0]
        return [float(ps[o + i] / ps[q + i]) if ps[q + i] > 0 else None for i in range(4)]

    def reset(self):
        if getattr(self, "start_model", None) is not None:
            # the start scene sets the start (its reset places the vehicle on the terrain)
            self.model, self.data = self.start_model, self.start_data
            super().reset()
            self._plugin_start()
        else:
            super().reset()

    # ------------------------------------------------------------------ the plugin scene
    def _plugin_init(self):
        from hemob_mj.plugin import layout
        from hemob_mj.plugin.scene import compile_plugin_scene, plugin_controller
        km, kd = self.model, self.data
        p = self.protocol
        drive = p.kind            # speed, power or torque
        # the two steer servos, the start scene's start (_plugin_start), a V*(t) profile on the
        # v_star actuator, a windowed terrain's window (moved between steps: run_rows)
        profiled = p.profile is not None and drive in ("speed", "power")
        pm = compile_plugin_scene(self, steer="wheels", drive=drive, keyframe_start=False, v_star=profiled,
                                  moving_window=True)
        pm.opt.disableflags |= km.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        nsd = km.nsensordata
        same = (pm.nbody == km.nbody and pm.njnt == km.njnt and pm.ngeom == km.ngeom and pm.nq == km.nq
                and pm.nv == km.nv and all(pm.sensor(i).name == km.sensor(i).name for i in range(km.nsensor))
                and int(pm.sensor("hemob").adr[0]) == nsd)
        assert same, "the plugin scene has the start scene's bodies, joints, geoms and sensors"
        self.start_model, self.start_data = km, kd
        self.plugin_model = pm
        self._nsd = nsd
        self._hem = nsd
        self._out, self._st = layout("outputs"), layout("state")
        act = {pm.actuator(i).name: i for i in range(pm.nu)}
        self._a_drive = act[drive]
        self._a_steer = (act["FL_steer"], act["FR_steer"])
        self._a_u = act.get("u_hept")
        self._a_vstar = act.get("v_star")
        # T_in(t), at each step (none given: 0)
        self._t_in = (p.profile or _no_torque) if drive == "torque" else None
        self._own_steer, self._u_called = self._python_steers(), None    # (_u_due's last call's)
        K = self._K
        self._o_pairs = [(self._hem + self._out[k][0], getattr(K, f), self._out[k][1])
                         for k, f in (_OUT_TO_O | (_OUT_TO_O_HEPTU if self.topology == "heptu" else {})).items()]
        # the built-in controller and the vectoring law where the plugin runs them
        self._kctrl = plugin_controller(self)
        self._tv_in = self.vectoring is not None          # its slip-yaw law (check_supported)
        st_map = (_STATE_TO_S | (_CTRL_TO_S if self._kctrl else {})
                  | ({"tv_cmd": "S_TV_CMD"} if self._tv_in else {}))
        self._s_pairs = [(self._st[k][0], getattr(K, f), self._st[k][1]) for k, f in st_map.items()]
        # the same as index arrays (one gather a row): sensordata -> O, plugin_state -> S
        span = lambda pairs, side: np.concatenate([np.arange(p[side], p[side] + p[2]) for p in pairs])
        self._o_from, self._o_to = span(self._o_pairs, 0), span(self._o_pairs, 1)
        self._o_from = np.concatenate([self._o_from, self.s_pos.ravel()])
        self._o_to = np.concatenate([self._o_to, np.arange(K.O_WPOS, K.O_WPOS + 12)])
        self._s_from, self._s_to = span(self._s_pairs, 0), span(self._s_pairs, 1)
        self._o_umeas = self._hem + self._out["u_meas"][0]
        self._o_w0cmd = self._hem + self._out["omega0_cmd"][0]
        self._o_steer = self._hem + self._out["steer_cmd"][0]
        self._o_fdem = self._hem + self._out["f_demand"][0]
        self._o_ucmd = self._hem + self._out["u_cmd"][0]
        self._sum_from = np.array([self._st[k][0] for k in _SUMS])
        self._sum_to = np.array([getattr(K, _STATE_TO_S[k]) for k in _SUMS])
        # a windowed terrain's window is looked at each instant where the instants need Python
        self._win_instants = not self.instants_compiled
        self._plugin_start()

    def _plugin_start(self):
        """The plugin's data at the start: its reset (no measurement yet: the first instant
        measures the state), the start scene's state (qpos, qvel, warmstart, time: a rolling
        start's speeds included), and what Simulation.reset sets otherwise than the plugin's
        reset: the governor's integral (a rolling start's holding torque; 0 from rest) and the
        HE-PTU's u_ref 1 (the plugin's reset holds the ring at u_lock)."""
        K, S = self._K, self._kS
        kd, pm = self.start_data, self.plugin_model
        pd = mujoco.MjData(pm)
        pd.qpos[:], pd.qvel[:], pd.qacc_warmstart[:], pd.time = kd.qpos, kd.qvel, kd.qacc_warmstart, kd.time
        pd.plugin_state[self._st["gov_i"][0]] = S[K.S_GOV_I]
        pd.plugin_state[self._sum_from] = S[self._sum_to]     # the reset's (inf, inf, 0)
        if self._a_u is not None:
            pd.plugin_state[self._st["u_ref"][0]] = S[K.S_UREF]
        if self.terrain.window is not None:
            # the window at its start (the start scene's reset placed it: _window_home)
            from hemob_mj.engine.binding import place_window
            from hemob_mj.plugin.scene import place_window_maps
            place_window(pm, self.terrain, texture=True)
            place_window_maps(pm, self)
        mujoco.mj_forward(pm, pd)        # its sensors at the start (side-effect free: a test)
        self.model, self.data = pm, pd
        self._warnings = pd.warning.number          # a view: MuJoCo's warning counts
        self._qpos, self._qvel = pd.qpos, pd.qvel     # views (the finite state's check)
        self._ctrl_set = False

    # ------------------------------------------------------------------ the run's arrays
    def _fill_arrays(self, store=True):
        """The plugin's outputs and state of the step just taken into O and S (what the rows,
        stops, summary and Measurement read); ``store``: the built-in controller's state into
        its object too (run_rows leaves that to its end)."""
        K, O, S, d = self._K, self._kO, self._kS, self.data
        sd = d.sensordata
        O[self._o_to] = sd[self._o_from]          # the outputs and the wheel centres
        S[self._s_to] = d.plugin_state[self._s_from]
        O[K.O_PIN] = O[K.O_TIN] * O[K.O_W0]
        if self.topology == "heptu":
            O[K.O_PBRK] = abs(O[K.O_TBRK] * O[K.O_WRING])
            S[K.S_UMEAS] = sd[self._o_umeas]
        S[K.S_GOV_T] = O[K.O_TIN]
        if self._own_steer:       # the user's steering's angle
            S[K.S_STEER] = self.steer_cmd
        S[K.S_BRK_T] = S[K.S_BRK_TGT] = math.nan
        if not self._kctrl:
            S[K.S_UCMD] = self.u_cmd if self.u_cmd is not None else 1.0
        elif store:      # its u command and state (S_UCMD among them) into the controller
            self._kctrl_store()
        if self._tv_in:
            self.tv_cmd = (float(S[K.S_TV_CMD]), float(S[K.S_TV_CMD + 1]))
        self._dirty = True

    # ------------------------------------------------------------------ control instants
    def _instant(self):
        """A control instant. mj_forward runs the plugin's driver, lane keeping and (where built
        in) u controller and vectoring law of this instant without committing them (it is
        side-effect free). Then, in Simulation's order (_measure, _apply_controller), on the
        Measurement now (the sensors and outputs of the step before, and this instant's force
        demand): a user's steering (its angle replaces lane keeping's), a user's vectoring
        controller (its clipped clutch torques onto ``tv_left``/``tv_right``), a Python u
        controller (its u onto ``u_hept``); last the steer onto the two servos. Where the plugin
        runs the u controller, its u_cmd output is the Simulation's u command."""
        self._pending = None      # begin_control's Measurement (the observer's) is spent here
        m, d = self.model, self.data
        p = self.protocol
        if not self._ctrl_set and self._t_in is None:   # the drive's command: the driver's V, or P*
            d.ctrl[self._a_drive] = p.speed if p.kind == "speed" else p.power
            self._ctrl_set = True
        if self._a_vstar is not None:      # V*(t) of this instant (Simulation._measure's)
            d.ctrl[self._a_vstar] = float(p.profile(d.time))
        own_steer = self._own_steer = self._python_steers()
        a_tv = self._tv_actuators()
        py_ctrl = _u_due(self)
        meas = None
        if py_ctrl or own_steer or a_tv is not None:
            if self.step_count > 0:        # at the start O and S as reset (zero)
                self._fill_arrays()
            meas = self._measurement_now()
        mujoco.mj_forward(m, d)
        sd = d.sensordata
        if meas is not None:
            meas.f_demand = float(sd[self._o_fdem])
        if own_steer:
            self._apply_steering(meas)            # the Simulation's steer_cmd
            steer = self.steer_cmd
        else:
            steer = float(sd[self._o_steer])
        d.ctrl[self._a_steer[0]] = d.ctrl[self._a_steer[1]] = steer
        if a_tv is not None:
            self.steer_cmd = steer                # the angle the controller is handed
            self._apply_vectoring(meas)           # clipped to the capacity
            d.ctrl[a_tv[0]], d.ctrl[a_tv[1]] = self.tv_cmd
        if py_ctrl:
            self._apply_u_controller(meas)        # (the vectoring law, where built in, the plugin's)
            self._u_called = self.controller
            diag = getattr(self.controller, "diagnostics", None)
            if diag is not None:
                self._row_diag.append((self._nrows, diag()))
        if self._kctrl:       # the plugin's controller's command of this instant
            self.u_cmd = float(sd[self._o_ucmd])
        elif self._a_u is not None:
            d.ctrl[self._a_u] = self.u_cmd
        self.omega0_cmd, self.steer_cmd = float(sd[self._o_w0cmd]), steer

    def _python_steers(self) -> bool:
        """Whether the steering is the user's (called in Python at each instant), not the
        plugin's lane keeping."""
        return not self._builtin_steers()

    def _tv_actuators(self):
        """The plugin scene's ``tv_left`` and ``tv_right`` actuators (a user's vectoring
        controller's commands), or None where the plugin runs the slip-yaw law or the driveline
        has no vectoring axle."""
        m = self.plugin_model
        if getattr(self, "_tv_acts_of", None) is not m:
            act = mujoco.mjtObj.mjOBJ_ACTUATOR
            ids = tuple(mujoco.mj_name2id(m, act, f"tv_{s}") for s in ("left", "right"))
            self._tv_acts = ids if min(ids) >= 0 else None
            self._tv_acts_of = m
        return self._tv_acts

    def _measurement_now(self) -> Measurement:
        """What the controllers see at this instant (Simulation.measurement's fields), from the
        plugin's sensors and O and S as filled from the step before; the caller sets its force
        demand (this instant's)."""
        K, O, S, sd = self._K, self._kO, self._kS, self.data.sensordata
        pos = sd[self.s_cpos]
        _, _, yaw = quat_to_euler(sd[self.s_cquat])
        vel = sd[self.s_cvel]
        c, s = math.cos(yaw), math.sin(yaw)
        wpos = O[K.O_WPOS:K.O_WPOS + 12].reshape(4, 3)
        heptu = self.topology == "heptu"
        return Measurement(
            t=self.data.time, x=float(pos[0]), y=float(pos[1]), yaw=yaw, v_x=c * vel[0] + s * vel[1],
            v_y=-s * vel[0] + c * vel[1], yaw_rate=float(sd[self.s_cang][2]), omega0=float(O[K.O_W0]),
            t_in=float(O[K.O_TIN]), omega=O[K.O_OMEGA:K.O_OMEGA + 4].copy(), slip=S[K.S_SLIP:K.S_SLIP + 4].copy(),
            f_x=O[K.O_FX:K.O_FX + 4].copy(), r_z=O[K.O_RZ:K.O_RZ + 4].copy(), wheel_x=wpos[:, 0].copy(),
            wheel_y=wpos[:, 1].copy(), u_hept=float(S[K.S_UMEAS]) if heptu else None,
            omega_ring=float(O[K.O_WRING]) if heptu else 0.0, t_brake=float(O[K.O_TBRK]) if heptu else 0.0,
            f_demand=math.nan)

    # ------------------------------------------------------------------ stepping
    def _advance(self, n: int):
        self.run_rows(n, self._knorows)

    def run_steps(self, n: int):
        """``n`` physics steps of the plugin scene, the control instants among them."""
        self.run_rows(n, self._knorows)

    def begin_rows(self, goal, end_x, immobile, warn0) -> None:
        super().begin_rows(goal, end_x, immobile, warn0)
        # the rows hold the start scene's sensors (the plugin scene's first nsensordata)
        self.row_cols = self._K.row_layout(self._nsd, len(self._tf_bodies), self.model.nq)

    @property
    def estimates_in_state(self) -> bool:
        return self._kctrl == KCTRL_ADAPTIVE       # the plugin's, in S as _fill_arrays maps them

    def run_rows(self, n: int, rows: np.ndarray):
        """Up to ``n`` physics steps, the control instants included, the log rows written into
        ``rows``. Returns (rows written, stopped, divergence or None): it returns when ``rows``
        is full, after a row at which the run loop must stop, or at a divergence (not raised).
        MuJoCo's warnings (in rows mode counted from S_WARN0) and a non-finite state are checked
        every log period and at the end; a reset of MuJoCo's data after a bad step, after every
        stretch (:func:`_reset_in_stretch`).

        The steps are taken in stretches, ``mujoco.mj_step(m, d, nstep=k)``, between the events
        that need Python: a control instant (:meth:`_instant`, before its step), a log row's
        step (a stretch's last), a look at a moving window, a check, the end; under the torque
        protocol each step (T_in(t) at its time). ``stretch_max`` (None: no limit) cuts them
        shorter, which changes nothing (a test).

        A windowed terrain's window is looked at this call's start, then after as many steps as
        the chassis cannot leave the window's margin in (WindowMixin._window_steps), at each
        instant where the instants need Python (and in run_steps, which ends with a look), and
        each step under the torque protocol. Where the chassis left the box it may roam in, the
        window moves before the step (WindowMixin._follow_window) and the plugin's maps and grid
        origin with it (scene.place_window_maps): model data written between steps only."""
        K, P, S = self._K, self._kP, self._kS
        m, d = self.model, self.data
        self._row_diag = []
        self._nrows = 0
        self._own_steer = self._python_steers()
        csteps, lsteps = self.control_steps, self.log_steps
        base = int(P[K.P_ROW_BASE])
        want_rows = rows.shape[0] > 0
        stage = _RowStage(self, rows) if want_rows else None
        warn0 = int(S[K.S_WARN0]) if want_rows else None
        dt = m.opt.timestep
        j = j0 = 0           # steps taken, and taken when O and S were last filled
        err, stopped = None, False
        t_in = self._t_in
        windowed = self.terrain.window is not None
        look_every_step = t_in is not None
        look_at_instants = self._win_instants or not want_rows
        win_left = 0         # steps until the next look at the window
        cut = self.stretch_max or n
        # rows mode: the state at each stretch's start, to find the step MuJoCo reset after
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        if want_rows:
            if getattr(self, "_saved_of", None) is not m:
                self._saved, self._saved_of = np.empty(mujoco.mj_stateSize(m, spec)), m
            saved = self._saved
        try:
            while j < n:
                s = self.step_count
                if windowed and (win_left <= 0 or look_every_step
                                 or (look_at_instants and s % csteps == 0)):
                    self._plugin_follow_window()
                    win_left = self._window_steps()
                if s % csteps == 0:
                    try:
                        self._instant()
                    except ControllerFailed as e:
                        err = e
                        break
                # the torque protocol: a step at a time, T_in(t) at each step's time
                most = 1 if t_in is not None else min(n - j, cut, max(win_left, 1) if windowed else n)
                k, row_step = _stretch(s, most, csteps, lsteps, base if want_rows else None)
                if t_in is not None:
                    d.ctrl[self._a_drive] = t_in(d.time)
                t0 = d.time
                if want_rows:
                    mujoco.mj_getState(m, d, saved, spec)
                mujoco.mj_step(m, d, k)
                self.step_count += k
                j += k
                win_left -= k
                if want_rows and d.time < t0 + (k - 0.5) * dt:
                    err = _reset_in_stretch(self, saved, spec, k, warn0)
                    if err is not None:
                        break
                if row_step or j == n or (not want_rows and self.step_count % lsteps == 0):
                    # MuJoCo's warnings and a non-finite state, every log period and at the end
                    err = _diverged(self, warn0, dt)
                    if err is not None:
                        break
                if row_step:
                    self._fill_arrays(store=False)
                    j0 = j
                    t_row = d.time - dt
                    stage.put(self._nrows, t_row)
                    self._nrows += 1
                    if stage.stops(t_row):
                        stopped = True
                        break
                    if self._nrows == rows.shape[0]:
                        break
        finally:
            if j > j0 and err is None:
                self._fill_arrays()
            elif isinstance(err, ControllerFailed):
                self._fill_summary()         # every step taken (the state is sound)
            if self._kctrl and self._nrows:
                self._kctrl_store()          # the rows' fills left it to here
        if want_rows:
            stage.finish(0, self._nrows)
        if windowed and not want_rows and err is None and not stopped:
            self._plugin_follow_window()             # a call without rows ends with a look
        return self._nrows, stopped or err is not None, err

    def _fill_summary(self) -> None:
        """The plugin's running minima and sum of eta_vmp (its state now) into S."""
        S, ps = self._kS, self.data.plugin_state
        S[self._sum_to] = ps[self._sum_from]

    def _plugin_follow_window(self) -> None:
        """A look at the window (WindowMixin._follow_window, on the plugin's heightfields), the
        plugin's maps and grid origin with it where it moved."""
        if self._follow_window():
            from hemob_mj.plugin.scene import place_window_maps
            place_window_maps(self.model, self)


def _no_torque(t: float) -> float:
    """The torque protocol's T_in(t) where none is given: 0 N·m."""
    return 0.0


def _u_due(sim: PluginSimulation) -> bool:
    """Whether Python calls the Simulation's u controller at this instant: one the plugin does
    not run; a FixedRatio (the same u at every instant) at the run's first instant only, and
    again where the Simulation was handed another controller."""
    c = sim.controller
    return (c is not None and not sim._kctrl
            and (sim.step_count == 0 or sim._u_called is not c or _runs_in_c(c) != "fixed"))


def _diverged(sim: PluginSimulation, warn0, dt: float):
    """SimulationDiverged where the steps went wrong, else None: MuJoCo's warnings beyond
    ``warn0`` (rows mode), at the step's time, or a non-finite state. (A reset of MuJoCo's data
    after a bad step is found after its stretch: :func:`_reset_in_stretch`.)"""
    d = sim.data
    if warn0 is not None and sum(sim._warnings.tolist()) > warn0:
        names = [mujoco.mjtWarning(w).name for w in range(len(d.warning)) if d.warning[w].number]
        return SimulationDiverged(d.time - dt, f"MuJoCo warning {', '.join(names)}")
    # a quick look (a sum of Python floats: no ufunc's call), then each number where it is not finite
    if not math.isfinite(sum(sim._qpos.tolist()) + sum(sim._qvel.tolist())):
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return SimulationDiverged(d.time, "non-finite MuJoCo state")
    return None


def _reset_in_stretch(sim: PluginSimulation, saved: np.ndarray, spec, k: int, warn0: int):
    """Where a stretch of ``k`` steps from the state ``saved`` ended short of its time (MuJoCo
    reset its data after a bad step: its time fell back, its warnings rose), the
    SimulationDiverged at the time before that step: the stretch is stepped again one step at a
    time from ``saved`` (MuJoCo's step is deterministic) to the step whose time fell back, and
    the running minima and sum of eta_vmp of the steps before it go into S. None where no
    step's time fell back (a reset at the run's first steps: the warnings' check reports it)."""
    m, d = sim.model, sim.data
    if int(sim._warnings.sum()) <= warn0:
        return None
    mujoco.mj_setState(m, d, saved, spec)
    sim.step_count -= k
    for _ in range(k):
        t_before = d.time
        sums = d.plugin_state[sim._sum_from]
        mujoco.mj_step(m, d)
        sim.step_count += 1
        if d.time < t_before:
            sim._kS[sim._sum_to] = sums
            return SimulationDiverged(t_before, "MuJoCo found a NaN or huge acceleration "
                                                "(mjWARN_BADQACC)")
    return None
