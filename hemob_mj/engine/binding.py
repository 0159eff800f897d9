"""A Simulation's MuJoCo model and what it reads of it: the scene of a vehicle on a terrain
(:func:`scene_model`), the ids and sensordata addresses of its bodies, joints, sensors and
actuators (:meth:`BindingMixin._build`), and the chassis state read from them."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from hemob_mj.mjcf.model import CORNERS, compile_scene
from hemob_mj.engine.rows import quat_to_euler
from hemob_mj.inputs.vehicle import Vehicle
from hemob_mj.physics.terrain import Terrain

VIS_RESOLUTION = 0.5   # m, cell size of the visual-only heightfield (drawn geometry)
TEX_RESOLUTION = 0.2   # m, texel size of its texture


def _vis_steps(T) -> tuple[int, int]:
    """The decimation of the visual heightfield and of the (finer) texture: steps dividing
    both grid sizes, so the spans stay exact."""
    def step(res):
        return next(k for k in range(max(1, round(res / T.scenario.resolution)), 0, -1)
                    if (T.nx - 1) % k == 0 and (T.ny - 1) % k == 0)
    return step(VIS_RESOLUTION), step(TEX_RESOLUTION)


def scene_args(T) -> dict:
    """hemob_mj.mjcf.model.scene_xml's terrain keywords for ``T``: the grids of the collision
    heightfield, the decimated visual one and its texture, the size and place (the heights'
    range and lowest point)."""
    elev, z0, zr = T.hfield()
    f, ft = _vis_steps(T)
    vis_nrow, vis_ncol = elev[::f, ::f].shape
    return dict(nrow=T.ny, ncol=T.nx, size=((T.x[-1] - T.x[0]) / 2, (T.y[-1] - T.y[0]) / 2, zr, 1.0),
                center_x=(T.x[0] + T.x[-1]) / 2, z_offset=z0, vis_nrow=vis_nrow, vis_ncol=vis_ncol,
                tex_nrow=len(T.y[::ft]), tex_ncol=len(T.x[::ft]))


def scene_model(v: Vehicle, T: Terrain, topology: str, decor: bool = False, layout=None) -> mujoco.MjModel:
    """The compiled scene of a vehicle on a terrain. ``decor``: the renderer's model, with the
    vehicle's full visual dress (the same bodies, joints and state)."""
    m = compile_scene(v, topology, decor=decor, layout=layout, **scene_args(T))
    if T.window is not None:
        place_window(m, T, texture=True)
        return m
    place_terrain(m, T, compiled=True)
    return m


def place_terrain(m: mujoco.MjModel, T: Terrain, compiled: bool = False) -> None:
    """A whole terrain ``T`` into a scene compiled for its grid: the heightfields' data, the
    μ_px texture (row 0 is the +y edge) and, unless the scene was ``compiled`` from T's own
    MJCF, the heightfields' vertical size and geoms' place as that MJCF writes them (6
    significant digits, mjcf.model._f); the caller runs mj_setConst (engine.models)."""
    from hemob_mj.mjcf.model import _f
    from hemob_mj.mjcf.texture import terrain_texture
    elev, z0, zr = T.hfield()
    f, ft = _vis_steps(T)
    cx = (T.x[0] + T.x[-1]) / 2
    for name, data in (("terrain", elev), ("terrain_vis", elev[::f, ::f])):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, name)
        a = m.hfield_adr[i]
        m.hfield_data[a: a + data.size] = data.ravel()
        if not compiled:
            m.hfield_size[i, 2] = float(_f(zr))
            m.geom_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)] = float(_f(cx)), 0.0, float(_f(z0))
    tex = terrain_texture(T, ft)
    t_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "terrain_mu")
    m.tex_data[m.tex_adr[t_id]: m.tex_adr[t_id] + tex.size] = tex.ravel()


def place_window(m: mujoco.MjModel, W, texture: bool = False) -> None:
    """A terrain window ``W`` (a windowed Terrain, or Terrain.window_maps's) into a compiled
    scene, in place: the heightfields' data normalized over the window's height range, their
    geoms' position (the window's centre, z its lowest point), height scale and the bounding
    volumes of MuJoCo's broad phase; with ``texture``, the texture too (a renderer then
    uploads them: mjr_uploadHField, mjr_uploadTexture)."""
    h = W.height
    lo, hi = float(h.min()), float(h.max())
    zr = max(hi - lo, 1e-3)
    elev = ((h - lo) / zr).astype(np.float32)
    f, ft = _vis_steps(W)
    cx, cy = 0.5 * (W.x[0] + W.x[-1]), 0.5 * (W.y[0] + W.y[-1])
    for name, data in (("terrain", elev), ("terrain_vis", elev[::f, ::f])):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, name)
        a = m.hfield_adr[i]
        m.hfield_data[a: a + data.size] = data.ravel()
        m.hfield_size[i, 2] = zr
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        m.geom_pos[g] = cx, cy, lo
        sx, sy, _, base = m.hfield_size[i]
        # as MuJoCo's compiler sets them for a heightfield: the box from −base to the top
        m.geom_aabb[g, 2], m.geom_aabb[g, 5] = 0.5 * (zr - base), 0.5 * (zr + base)
        m.geom_rbound[g] = math.sqrt(sx * sx + sy * sy + max(zr, base) ** 2)
    if texture:
        from hemob_mj.mjcf.texture import terrain_texture
        tex = terrain_texture(W, ft)
        t_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "terrain_mu")
        m.tex_data[m.tex_adr[t_id]: m.tex_adr[t_id] + tex.size] = tex.ravel()


class BindingMixin:
    """A Simulation's MuJoCo model and data, and the ids and addresses it reads them by."""

    def _build(self):
        v, T = self.v, self.terrain
        models = getattr(self, "_models", None)       # a map's runs share compiled scenes (engine.models)
        self.model = m = (models.model(v, T, self.topology, layout=self.layout) if models is not None
                          else scene_model(v, T, self.topology, layout=self.layout))
        if not self._setting("ISLANDS"):
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self.data = mujoco.MjData(m)
        name = lambda t, n: mujoco.mj_name2id(m, t, n)
        J, B, S, A = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY,
                      mujoco.mjtObj.mjOBJ_SENSOR, mujoco.mjtObj.mjOBJ_ACTUATOR)
        self.chassis_body = name(B, "chassis")
        self._drag = 0.5 * v.aero.rho * v.aero.cda
        self.wheel_body = np.array([name(B, f"{c}_wheel") for c in CORNERS])
        self._tf_bodies = np.concatenate([[self.chassis_body], self.wheel_body])
        self.spin_dof = np.array([m.jnt_dofadr[name(J, f"{c}_spin")] for c in CORNERS])
        self.susp_qpos = np.array([m.jnt_qposadr[name(J, f"{c}_susp")] for c in CORNERS])

        def sens(n):
            i = name(S, n)
            return np.arange(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i])
        self.s_pos = np.stack([sens(f"{c}_pos") for c in CORNERS])
        self.s_vel = np.stack([sens(f"{c}_linvel") for c in CORNERS])
        self.s_axis = np.stack([sens(f"{c}_axis") for c in CORNERS])
        self.s_omega = np.concatenate([sens(f"{c}_omega") for c in CORNERS])
        self.s_cpos, self.s_cquat = sens("chassis_pos"), sens("chassis_quat")
        self.s_cvel, self.s_cang = sens("chassis_linvel"), sens("chassis_angvel")
        self.a_steer = np.array([name(A, "FL_steer"), name(A, "FR_steer")])
        self.a_pu = name(A, "power_unit")
        self.dof_in = m.jnt_dofadr[name(J, "input")]
        if self.topology == "heptu":
            self.dof_ring = m.jnt_dofadr[name(J, "ring")]
            self.dof_carrier = m.jnt_dofadr[name(J, "carrier")]
            self.shaft_dofs = np.array([self.dof_in, self.dof_ring, self.dof_carrier])
        else:
            self.dof_ring = None
            self.shaft_dofs = np.array([self.dof_in, m.jnt_dofadr[name(J, "prop_front")],
                                        m.jnt_dofadr[name(J, "prop_rear")]])
        self.shaft_inertia = m.dof_armature[self.shaft_dofs].copy()
        # which gear equality drives each wheel, and with which tendon coefficient
        self._wheel_eq = np.zeros(4, dtype=int)
        self._wheel_coef = np.zeros(4)
        spin_jnt = [m.dof_jntid[dof] for dof in self.spin_dof]
        for e in range(m.neq):
            ten = m.eq_obj1id[e]
            if m.tendon(ten).name.endswith("_rel"):
                continue                     # a locked differential's weld, not a gear set
            for w in range(m.tendon_adr[ten], m.tendon_adr[ten] + m.tendon_num[ten]):
                if m.wrap_objid[w] in spin_jnt:
                    i = spin_jnt.index(m.wrap_objid[w])
                    self._wheel_eq[i], self._wheel_coef[i] = e, m.wrap_prm[w]
        assert np.all(self._wheel_coef != 0), "each wheel must sit in a gear constraint"
        self.neq = m.neq
        self.r_w = v.rolling_radius
        self.r_z_static = v.static_wheel_load
        offs = np.asarray(v.tire.sample_offsets, float)
        self._offs = offs[None, :]
        self._nsamp = len(offs)
        self._mid = int(np.argmin(np.abs(offs)))
        self._bind_diffs()

    def _bind_diffs(self):
        """Each differential's (center, front, rear) relative tendon (mjcf.model.diff_elements)
        and the friction at rest of the Torsen and clutch ones."""
        from hemob_mj.mjcf.model import DIFF_NAMES, DIFF_OUTPUTS
        from hemob_mj.physics.driveline import DIFF_TYPES, diff_friction
        m = self.model
        self.diff_code = np.array(self.layout.codes(), dtype=float)
        self.diff_friction0 = []
        lay = self.layout
        for k, (nm, outs) in enumerate(zip(DIFF_NAMES, DIFF_OUTPUTS[self.topology])):
            if outs is None:
                continue
            ten = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"{nm}_rel")
            code = int(self.diff_code[k])
            if ten >= 0 and DIFF_TYPES[code] in ("torsen", "clutch"):
                self.diff_friction0.append((int(ten), float(diff_friction(
                    code, 0.0, lay.torsen_bias, lay.clutch_preload, lay.clutch_ramp))))

    def _rolling_start(self, speed: float) -> None:
        """The current (forwarded) state set rolling at ``speed`` (m/s): the chassis along its
        own x axis (with the ground's slope), every wheel without slip (ω = V/r_w^0) and the
        shafts at the speeds the gear equalities give (least squares, exact where they fix
        them), so the constraints start satisfied; then mj_forward."""
        m, d = self.model, self.data
        fwd = d.xmat[self.chassis_body].reshape(3, 3)[:, 0]
        d.qvel[:] = 0.0
        d.qvel[0:3] = speed * fwd
        d.qvel[self.spin_dof] = speed / np.asarray(self.r_w, float)
        J = np.zeros((m.neq, m.nv))      # the equalities' velocity rows (linear part)
        for e in range(m.neq):
            for obj, sign in ((m.eq_obj1id[e], 1.0), (m.eq_obj2id[e], -float(m.eq_data[e][1]))):
                if obj < 0:
                    continue
                if m.eq_type[e] == mujoco.mjtEq.mjEQ_TENDON:
                    for w in range(m.tendon_adr[obj], m.tendon_adr[obj] + m.tendon_num[obj]):
                        J[e, m.jnt_dofadr[m.wrap_objid[w]]] += sign * m.wrap_prm[w]
                elif m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT:
                    J[e, m.jnt_dofadr[obj]] += sign
        shafts = np.asarray(self.shaft_dofs)
        rest = np.setdiff1d(np.arange(m.nv), shafts)
        d.qvel[shafts] = np.linalg.lstsq(J[:, shafts], -J[:, rest] @ d.qvel[rest], rcond=None)[0]
        mujoco.mj_forward(m, d)

    def ground_contact(self) -> bool:
        """Whether a rim or the chassis box touches the terrain in the current contacts."""
        rims, box = self._ground_geoms()
        body = set(rims) | set(box)
        d = self.data
        return any(c.geom1 in body or c.geom2 in body for c in d.contact[:d.ncon])

    def _ground_geoms(self):
        """The rims' geoms and the chassis box's tiles (mjcf.model.belly): the bump stops that
        may touch the terrain (the tire's radial model carries the load)."""
        from hemob_mj.mjcf.model import BELLY_TILES
        geom = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n)
        return ([geom(f"{c}_rim") for c in CORNERS],
                [geom("chassis_box" if i == 0 else f"chassis_box_{i}") for i in range(BELLY_TILES)])

    @property
    def tf_bodies(self) -> np.ndarray:
        """Body ids of the /tf frames: the chassis, then the wheels FL, FR, RL, RR (read-only)."""
        b = self._tf_bodies.view()
        b.flags.writeable = False
        return b

    def chassis_state(self):
        return chassis_state(self.data.sensordata, self.s_cpos, self.s_cquat, self.s_cvel, self.s_cang)

    def shaft_kinetic_energy(self) -> float:
        """J, Σ ½·J·ω² of the driveline shafts (input, props or ring and carrier)."""
        w = self.data.qvel[self.shaft_dofs]
        return float(0.5 * np.sum(self.shaft_inertia * w * w))


def chassis_state(sd, s_cpos, s_cquat, s_cvel, s_cang):
    """The chassis from its sensors (``sd`` a sensordata vector, the others indices into it):
    position, (roll, pitch, yaw), V_x and V_y in the heading's frame, and the yaw rate."""
    q = sd[s_cquat]
    roll, pitch, yaw = quat_to_euler(q)
    vel = sd[s_cvel]
    c, s = math.cos(yaw), math.sin(yaw)
    v_x = c * vel[0] + s * vel[1]
    v_y = -s * vel[0] + c * vel[1]
    return sd[s_cpos].copy(), (roll, pitch, yaw), v_x, v_y, float(sd[s_cang][2])
