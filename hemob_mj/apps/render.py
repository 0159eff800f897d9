"""Off-screen clips (MUJOCO_GL=egl; on a CPU through Mesa llvmpipe).

The terrain carries its μ_px map as colour; each tire is coloured by its WMI (green margin →
red immobilization); on soil the wheels sit at their sinkage below the drawn surface and leave
ruts (:class:`RutTrail`); optional arrows show the tire forces; a caption gives time, V_x,
η_vmp, u_HE-PTU and the driveline. Rendering only reads the simulation (its own model takes
the run's qpos), so the physics is the same with or without a clip (a test checks the logs).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco

from hemob_mj.mjcf.texture import mu_color
from hemob_mj.mjcf.model import CORNERS
from hemob_mj.engine.rows import quat_to_euler


def wmi_color(w):
    """WMI 0 → red, 0.5 → yellow, 1 → green."""
    w = float(np.clip(w, 0, 1))
    return (min(1.0, 2 * (1 - w)), min(1.0, 2 * w), 0.1, 1.0)


CAMERAS = ("chase", "side", "top", "wheel")
NEAR, FAR = 0.05, 250.0     # m, clip planes


class ChaseCamera:
    """Behind and above the vehicle, following its heading and position (first-order smoothing,
    time constants ``tau`` and ``tau_pos``). The other cameras differ in where they sit."""
    azimuth_offset = 0.0
    lift = 0.3

    def __init__(self, distance=8.0, elevation=-14.0, tau=0.6, tau_pos=None):
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.distance = distance
        self.cam.elevation = elevation
        self.tau = tau
        self.tau_pos = tau if tau_pos is None else tau_pos
        self.state = None

    def target(self, pos, yaw, sim, sd=None):
        return np.asarray(pos, float)

    def update(self, pos, yaw, dt, sim=None, sd=None):
        """``sd``: the sensordata the frame shows (default: the simulation's now)."""
        az = math.degrees(yaw) + self.azimuth_offset
        p = self.target(pos, yaw, sim, sd)
        if self.state is None:
            self.state = [np.array(p, float), az]
        else:
            ap = min(1.0, dt / self.tau_pos) if self.tau_pos > 0 else 1.0
            self.state[0] += ap * (p - self.state[0])
            d = (az - self.state[1] + 180) % 360 - 180
            self.state[1] += min(1.0, dt / self.tau) * d
        self.cam.lookat[:] = self.state[0] + np.array([0, 0, self.lift])
        self.cam.azimuth = self.state[1]
        return self.cam


class SideCamera(ChaseCamera):
    """Broadside from the left: wheels, suspension travel and body pitch in view."""
    azimuth_offset = -90.0
    lift = -0.1

    def __init__(self):
        super().__init__(distance=8.5, elevation=-6.0, tau=0.3, tau_pos=0.0)


class TopCamera(ChaseCamera):
    """From above, heading up the frame: the tracks, the μ_px map, lane keeping."""
    lift = 0.0

    def __init__(self):
        super().__init__(distance=16.0, elevation=-88.0, tau=0.3, tau_pos=0.0)


class WheelCamera(ChaseCamera):
    """Close on one wheel from its outboard side: tread motion shows spin and slip."""
    lift = 0.05

    def __init__(self, wheel: int):
        super().__init__(distance=2.4, elevation=-8.0, tau=0.15, tau_pos=0.0)
        self.wheel = wheel
        self.azimuth_offset = -90.0 if wheel in (0, 2) else 90.0   # left wheels from the left

    def target(self, pos, yaw, sim, sd=None):
        if sim is None:
            return np.asarray(pos, float)
        sd = sim.data.sensordata if sd is None else sd
        return sd[sim.s_pos[self.wheel]].copy()


def make_camera(name: str = "chase", wheel: str = "FL"):
    if name == "chase":
        return ChaseCamera()
    if name == "side":
        return SideCamera()
    if name == "top":
        return TopCamera()
    if name == "wheel":
        return WheelCamera(CORNERS.index(wheel))
    raise ValueError(f"--camera: {name!r} is not one of {', '.join(CAMERAS)}")


class StripChart:
    """η_vmp, VMI, the weakest WMI and u_HE-PTU over the last ``window`` seconds, drawn with
    Pillow below the 3D view, in step with it."""

    def __init__(self, width, height, font, u_range=(0.95, 1.25), window=10.0):
        self.w, self.h, self.font, self.window = width, height, font, window
        self.u_lo, self.u_hi = u_range
        self.t: list[float] = []
        self.series = {"η_vmp": [], "VMI": [], "min WMI": [], "u_HE-PTU": []}
        self.colors = {"η_vmp": (80, 200, 120), "VMI": (240, 240, 240), "min WMI": (250, 110, 80),
                       "u_HE-PTU": (120, 170, 255)}

    def add(self, t, eta, vmi, wmin, u):
        self.t.append(t)
        for k, val in zip(self.series, (eta, vmi, wmin, u)):
            self.series[k].append(np.nan if val is None else float(val))
        while self.t and self.t[0] < t - self.window:
            self.t.pop(0)
            for v in self.series.values():
                v.pop(0)

    def draw(self) -> np.ndarray:
        from PIL import Image, ImageDraw
        im = Image.new("RGB", (self.w, self.h), (22, 24, 28))
        dr = ImageDraw.Draw(im)
        pad = max(4, self.h // 14)
        fs = self.font.size if hasattr(self.font, "size") else 11
        x0, x1 = pad + 3 * fs, self.w - pad
        bottom = self.h - pad // 2 - fs - 2          # the time axis' label below the panels,
        labelled = bottom - (self.h // 2 + pad // 2) >= fs    # where that leaves room for traces
        bottom = bottom if labelled else self.h - pad
        panels = [((pad, self.h // 2 - pad // 2), ("η_vmp", "VMI", "min WMI"), (0.0, 1.1), "0", "1"),
                  ((self.h // 2 + pad // 2, bottom), ("u_HE-PTU",), (self.u_lo, self.u_hi),
                   f"{self.u_lo:g}", f"{self.u_hi:g}")]
        t_now = self.t[-1] if self.t else 0.0
        for (y0, y1), keys, (lo, hi), lo_s, hi_s in panels:
            dr.rectangle([x0, y0, x1, y1], outline=(90, 90, 90))
            dr.text((pad, y1 - fs), lo_s, font=self.font, fill=(170, 170, 170))
            dr.text((pad, y0), hi_s, font=self.font, fill=(170, 170, 170))
            if len(self.t) < 2:
                continue
            tt = np.asarray(self.t)
            px = x0 + (tt - (t_now - self.window)) / self.window * (x1 - x0)
            for k in keys:
                y = np.asarray(self.series[k])
                py = y1 - (np.clip(y, lo, hi) - lo) / (hi - lo) * (y1 - y0)
                pts = [(float(a), float(b)) for a, b, c in zip(px, py, y) if math.isfinite(c)]
                if len(pts) > 1:
                    dr.line(pts, fill=self.colors[k], width=2)
            lx = x0 + 6
            for k in keys:
                dr.text((lx, y0 + 2), k, font=self.font, fill=self.colors[k])
                lx += int(dr.textlength(k, font=self.font)) + 14
        label = f"last {self.window:g} s"
        if labelled:
            dr.text((x1 - int(dr.textlength(label, font=self.font)), bottom + 1), label, font=self.font,
                    fill=(150, 150, 150))
        return np.asarray(im)


class Overlay:
    """Caption and colour scales, drawn with Pillow onto each frame."""

    def __init__(self, width, height):
        from PIL import ImageFont
        size = max(11, height // 32)
        try:   # DejaVu Sans ships with matplotlib and has η, μ, →
            import matplotlib
            ttf = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
            self.font = ImageFont.truetype(str(ttf), size)
        except OSError:
            self.font = ImageFont.load_default()
        self.size = size
        n = 128
        self.mu_bar = (mu_color(np.linspace(0.05, 1.2, n)) * 255).astype(np.uint8)
        self.w, self.h = width, height

    def draw(self, img, lines, title, wmi=None, u=None, u_range=(0.95, 1.25)):
        from PIL import Image, ImageDraw
        im = Image.fromarray(img)
        dr = ImageDraw.Draw(im, "RGBA")
        pad = self.size // 2
        lh = int(self.size * 1.25)
        box_h = lh * (len(lines) + 1) + pad
        box_w = max(dr.textlength(t, font=self.font) for t in [title, *lines]) + 2 * pad
        top = 0
        if wmi is not None:
            # top right beside the caption, or bottom right in a frame too narrow for both
            gauge_w = int(self.size * (2 * 4.2 + 4.4))
            gauge_h = int(self.size * 6.6)
            top = 0 if box_w + gauge_w <= self.w else self.h - gauge_h
            self._gauges(dr, wmi, u, u_range, top)
        dr.rectangle([0, 0, int(min(box_w, self.w)), box_h], fill=(0, 0, 0, 150))
        dr.text((pad, pad // 2), title, font=self.font, fill=(255, 255, 255, 255))
        for i, ln in enumerate(lines):
            dr.text((pad, pad // 2 + lh * (i + 1)), ln, font=self.font, fill=(230, 230, 230, 255))
        # μ_px colour bar, bottom left
        bw, bh = int(self.w * 0.3), max(6, self.h // 50)
        x0, y0 = pad, self.h - bh - lh - pad
        bar = np.repeat(self.mu_bar[None], bh, axis=0)
        im.paste(Image.fromarray(bar).resize((bw, bh)), (x0, y0))
        dr.text((x0, y0 - lh), "terrain μ_px", font=self.font, fill=(255, 255, 255, 255))
        dr.text((x0, y0 + bh + 2), "0.05", font=self.font, fill=(255, 255, 255, 255))
        dr.text((x0 + bw - 3 * self.size, y0 + bh + 2), "1.2", font=self.font, fill=(255, 255, 255, 255))
        legend = "tires: WMI 0 red → 1 green"
        if top == 0 and bw + 2 * pad + dr.textlength(legend, font=self.font) + pad <= self.w:
            dr.text((self.w - int(dr.textlength(legend, font=self.font)) - pad, self.h - lh - pad), legend,
                    font=self.font, fill=(255, 255, 255, 255))
        return np.array(im)


def _gauge_colour(w):
    r, g, b, _ = wmi_color(w)
    return (int(255 * r), int(255 * g), int(255 * b), 255)


def _gauges_impl(self, dr, wmi, u, u_range, top=0):
    """Per-wheel WMI bars (a 2 × 2 block laid out like the wheels) and the u_HE-PTU gauge,
    at the right edge, ``top`` pixels down."""
    s = self.size
    bw, bh = int(s * 4.2), int(s * 0.9)
    gap = int(2.1 * s)                  # a wheel's label and the space before it
    x0 = max(s // 2, self.w - 2 * bw - int(1.3 * s) - gap - s)
    y0 = top + s // 2
    dr.rectangle([x0 - s // 2, top, self.w, y0 + 4 * bh + int(2.4 * s)], fill=(0, 0, 0, 150))
    dr.text((x0, y0), "WMI", font=self.font, fill=(255, 255, 255, 255))
    for i, name in enumerate(CORNERS):
        col, row = i % 2, i // 2
        bx = x0 + int(1.3 * s) + col * (bw + gap)
        by = y0 + int(1.3 * s) + row * (bh + s // 3)
        dr.text((bx - int(dr.textlength(name, font=self.font)) - s // 4, by - 2), name, font=self.font,
                fill=(220, 220, 220, 255))
        dr.rectangle([bx, by, bx + bw, by + bh], outline=(200, 200, 200, 255))
        w = float(np.clip(wmi[i], 0, 1))
        dr.rectangle([bx + 1, by + 1, bx + 1 + int((bw - 2) * w), by + bh - 1], fill=_gauge_colour(w))
    gy = y0 + int(1.3 * s) + 2 * (bh + s // 3) + s // 3
    lo, hi = u_range
    gx0, gx1 = x0 + int(1.3 * s), self.w - s
    dr.text((x0, gy - 2), "u", font=self.font, fill=(255, 255, 255, 255))
    dr.rectangle([gx0, gy, gx1, gy + bh], outline=(200, 200, 200, 255))
    x1 = gx0 + (1.0 - lo) / (hi - lo) * (gx1 - gx0)
    dr.line([(x1, gy), (x1, gy + bh)], fill=(150, 150, 150, 255), width=1)
    if u is not None and math.isfinite(u):
        xu = gx0 + (float(np.clip(u, lo, hi)) - lo) / (hi - lo) * (gx1 - gx0)
        dr.rectangle([xu - 2, gy - 2, xu + 2, gy + bh + 2], fill=(120, 170, 255, 255))


Overlay._gauges = _gauges_impl


RUT_SPACING = 0.15     # m, between a trail's points
RUT_BREAK = 2.0        # m, a longer step between frames breaks the trail
RUT_REACH = 80.0       # m, trails drawn within this distance of the camera's target
RUT_DEEP = 0.10        # m, the depth drawn darkest
RUT_COLOUR = np.array([0.40, 0.30, 0.20])   # a shallow rut: dark soil; deeper: darker


class RutTrail:
    """The ruts the wheels leave on soil: a point under each wheel at each frame where its
    sinkage is > 0 (at least RUT_SPACING apart), drawn as thin quads on the terrain between
    consecutive points, the tire's width across, shaded by depth (darkest from RUT_DEEP). A
    rear wheel's sinkage is below the front rut it runs in (physics/soil_law.py): its depth is
    its own plus the nearest front rut's, and its trail is drawn over the front's."""

    def __init__(self, terrain, tire_width: float):
        self.terrain, self.half_w = terrain, 0.5 * tire_width
        self.trails: list[list] = [[] for _ in range(4)]     # each wheel: (x, y, h, depth) or None (a break)
        self.quads: list[list] = [[] for _ in range(4)]      # each wheel: (x, y, size, pos, mat, rgba)

    def _front_depth(self, i: int, x: float, y: float) -> float:
        """The depth of front wheel i's rut nearest (x, y) (its last 200 points), 0 if none is
        within reach (a tire half-width across, a spacing along)."""
        best, depth = max(self.half_w, RUT_SPACING) ** 2, 0.0
        for p in self.trails[i][-200:]:
            if p is not None:
                d2 = (p[0] - x) ** 2 + (p[1] - y) ** 2
                if d2 <= best:
                    best, depth = d2, p[3]
        return depth

    def add(self, wheel_pos, sinkage) -> None:
        """The wheels' places and sinkage at a frame: their trails' next points and quads."""
        for i in range(4):
            x, y, z = float(wheel_pos[i][0]), float(wheel_pos[i][1]), float(sinkage[i])
            trail = self.trails[i]
            last = trail[-1] if trail else None
            if not z > 0.0:
                if last is not None:
                    trail.append(None)
                continue
            step = math.hypot(x - last[0], y - last[1]) if last is not None else math.inf
            if step < RUT_SPACING:
                continue
            depth = z + (self._front_depth(i - 2, x, y) if i >= 2 else 0.0)
            trail.append((x, y, float(self.terrain.height_at(x, y)[0]), depth))
            if step <= RUT_BREAK:
                self.quads[i].append(self._quad(last, trail[-1], 0.004 if i < 2 else 0.006))

    def _quad(self, a, b, lift):
        """A thin box lying ``lift`` above the surface from point a to b, the tire's width
        across, its shade the ruts' mean depth."""
        pa = np.array([a[0], a[1], a[2] + lift])
        pb = np.array([b[0], b[1], b[2] + lift])
        ex = pb - pa
        length = float(np.linalg.norm(ex))
        ex /= length
        ey = np.array([-ex[1], ex[0], 0.0]) / max(math.hypot(ex[0], ex[1]), 1e-9)
        ez = np.cross(ex, ey)
        shade = 1.0 - 0.8 * min(0.5 * (a[3] + b[3]) / RUT_DEEP, 1.0)
        return (b[0], b[1], np.array([0.5 * length + 0.01, self.half_w, 0.002]), 0.5 * (pa + pb),
                np.column_stack([ex, ey, ez]).ravel(), np.append(RUT_COLOUR * shade, 1.0).astype(np.float32))

    def draw(self, scn, centre, spare: int = 0) -> None:
        """The quads within RUT_REACH of ``centre`` into the scene's free geoms, the newest
        first, leaving ``spare`` of them free; the rear wheels' over the front's."""
        cx, cy = float(centre[0]), float(centre[1])
        for i in (0, 1, 2, 3):
            for x, y, size, pos, mat, rgba in reversed(self.quads[i]):
                if scn.ngeom >= scn.maxgeom - spare:
                    return
                if (x - cx) ** 2 + (y - cy) ** 2 <= RUT_REACH ** 2:
                    mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_BOX, size, pos, mat, rgba)
                    scn.ngeom += 1


class ClipRenderer:
    """Renders frames of one simulation at a fixed frame rate; ``ruts``: draw :class:`RutTrail`."""

    def __init__(self, sim, width=640, height=480, fps=30, arrows=False, shadows=False, label=None,
                 camera="chase", wheel="FL", plots=False, ruts=True):
        self.sim = sim
        self.ruts = RutTrail(sim.terrain, sim.v.wheel.tire_width) if ruts else None
        self.w, self.h, self.fps = width, height, fps
        # its own model, with the visual geometry the physics leaves out, posed by the run's qpos
        from hemob_mj.engine.sim import scene_model
        self.model = m = scene_model(sim.v, sim.terrain, sim.topology, decor=True, layout=getattr(sim, "layout", None))
        self.data = mujoco.MjData(m)
        if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
            raise ValueError(f"--width/--height: at most {m.vis.global_.offwidth}x"
                             f"{m.vis.global_.offheight}")
        self.strip_h = (int(height * 0.3) // 2 * 2) if plots else 0
        self.view_h = height - self.strip_h
        # MuJoCo scales the clip planes by the model's extent (~150 m with a 300 m heightfield),
        # which would put the near plane metres away: set them in metres (visual-only fields)
        ext = max(float(m.stat.extent), 1e-6)
        m.vis.map.znear = NEAR / ext
        m.vis.map.zfar = FAR / ext
        self.renderer = mujoco.Renderer(m, self.view_h, width)
        self._window = sim.terrain.bounds if getattr(sim.terrain, "window", None) is not None else None
        self.opt = mujoco.MjvOption()
        self.opt.flags[mujoco.mjtVisFlag.mjVIS_STATIC] = 1
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
        self.camera = make_camera(camera, wheel)
        self.overlay = Overlay(width, self.view_h)
        d = sim.v.driveline
        self.u_range = (d.u_lock, d.u_max)
        self.strip = StripChart(width, self.strip_h, self.overlay.font, self.u_range) if plots else None
        self.arrows = arrows
        self.label = label or sim.driveline
        self.tire_geoms = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{c}_tire"): i
                           for i, c in enumerate(CORNERS)}
        self.next_t = 0.0
        self.last_t = None

    def due(self) -> bool:
        return self.sim.data.time + 1e-12 >= self.next_t

    def frame(self, target=None) -> np.ndarray:
        """The next frame, of the simulation's state now; ``target`` = (position, yaw)
        overrides what the camera follows (a side-by-side clip shares one camera so the
        faster vehicle pulls ahead)."""
        sim, d = self.sim, self.sim.data
        ind, o = sim.indices(), sim.out
        return self._draw(d.time, d.sensordata, d.qpos, ind["wmi"], float(ind["eta_vmp"]),
                          float(ind["vmi"]), sim.u_hept(), o["wheel_pos"], o["f_x"], o["f_y"], target,
                          o.get("sinkage"))

    def frames_of_rows(self, buf: np.ndarray, count: int) -> list[np.ndarray]:
        """The frames due within a block of the run loop's rows (``run(on_rows=…)``), each drawn
        from the first row whose step ends at or after its instant (within a log period)."""
        out = []
        for j in range(count):
            if self.row_time(buf[j]) + 1e-12 >= self.next_t:
                out.append(self.frame_of_row(buf[j]))
        return out

    def row_time(self, row: np.ndarray) -> float:
        """When a row's step ends (``sim.data.time`` just after it): the time its qpos has."""
        from hemob_mj.engine import kstate as K
        return float(row[K.R_T]) + self.sim.dt

    def row_position(self, row: np.ndarray):
        """(chassis position, yaw) of a row, what a shared camera follows."""
        sim, c = self.sim, self.sim.row_cols
        sd = row[c["sd"]:c["xpos"]]
        return sd[sim.s_cpos].copy(), quat_to_euler(sd[sim.s_cquat])[2]

    def frame_of_row(self, row: np.ndarray, target=None) -> np.ndarray:
        """The next frame, of the state a run loop's row carries (see :meth:`frame`)."""
        from hemob_mj.engine import kstate as K
        sim, c = self.sim, self.sim.row_cols
        # the row's copies of the run's named arrays O (outputs) and S (state)
        O, S = row[c["O"]:c["S"]], row[c["S"]:c["tf"]]
        u = float(S[K.S_UMEAS]) if sim.topology == "heptu" else None
        return self._draw(
            self.row_time(row), row[c["sd"]:c["xpos"]], row[c["qpos"]:c["qpos"] + sim.model.nq],
            O[K.O_WMI:K.O_WMI + 4], float(O[K.O_ETA]), float(O[K.O_VMI]), u,
            O[K.O_WPOS:K.O_WPOS + 12].reshape(4, 3), O[K.O_FX:K.O_FX + 4], O[K.O_FY:K.O_FY + 4], target,
            O[K.O_SINKAGE:K.O_SINKAGE + 4])

    def _draw(self, t, sd, qpos, wmi, eta, vmi, u, wheel_pos, f_x, f_y, target=None, sinkage=None) -> np.ndarray:
        """A frame of the state given: its time, sensordata, qpos, indices, tire forces and
        sinkage (the ruts; None: none)."""
        sim = self.sim
        roll_pitch_yaw = quat_to_euler(sd[sim.s_cquat])
        yaw = roll_pitch_yaw[2]
        vel = sd[sim.s_cvel]
        v_x = math.cos(yaw) * vel[0] + math.sin(yaw) * vel[1]
        pos = sd[sim.s_cpos].copy()
        if target is not None:
            pos, yaw = target
        dt = (t - self.last_t) if self.last_t is not None else 0.0
        self.last_t = t
        self.next_t += 1.0 / self.fps
        cam = self.camera.update(pos, yaw, dt, sim, sd)
        self._follow_window(pos)
        rd = self.data
        rd.qpos[:] = qpos
        rd.time = t
        mujoco.mj_kinematics(self.model, rd)
        mujoco.mj_camlight(self.model, rd)
        r = self.renderer
        r.update_scene(rd, cam, self.opt)
        scn = r.scene
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid in self.tire_geoms:
                g.rgba[:] = wmi_color(wmi[self.tire_geoms[g.objid]])
        if self.ruts is not None and sinkage is not None:
            self.ruts.add(wheel_pos, sinkage)
            self.ruts.draw(scn, pos, spare=8 if self.arrows else 0)     # room for the force arrows
        if self.arrows:
            self._force_arrows(scn, sd, wheel_pos, f_x, f_y)
        img = r.render()
        lines = [f"t = {t:6.2f} s   V_x = {v_x:5.2f} m/s",
                 f"η_vmp = {eta:.3f}   VMI = {vmi:.2f}",
                 "u_HE-PTU = " + (f"{u:.3f}" if u is not None else "— (open diffs)")]
        view = self.overlay.draw(img, lines, self.label, wmi=wmi, u=u, u_range=self.u_range)
        if self.strip is None:
            return view
        self.strip.add(t, eta if t >= 1.0 else None, vmi, float(np.min(wmi)), u)   # η undefined near standstill
        return np.concatenate([view, self.strip.draw()], axis=0)

    def _follow_window(self, pos) -> None:
        """On a moving-window terrain, the renderer's window moved to the vehicle once it leaves
        it (binding.place_window; a new renderer uploads the heightfield and texture again)."""
        b = self._window
        if b is None or (b[0] <= pos[0] <= b[1] and b[2] <= pos[1] <= b[3]):
            return
        from hemob_mj.engine.binding import place_window
        W = self.sim.terrain.window_maps(float(pos[0]), float(pos[1]))
        place_window(self.model, W, texture=True)
        self._window = W.bounds
        shadow = self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW]
        self.renderer.close()
        self.renderer = mujoco.Renderer(self.model, self.view_h, self.w)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadow

    def _force_arrows(self, scn, sd, pos, f_x, f_y):
        scale = 1.0 / 2000.0      # m per N
        side = np.array([1.0, -1.0, 1.0, -1.0])
        for i in range(4):
            if scn.ngeom >= scn.maxgeom:
                return
            ax = sd[self.sim.s_axis[i]]          # spin axis (≈ +y)
            fwd = np.array([ax[1], -ax[0], 0.0])
            fwd /= max(np.linalg.norm(fwd), 1e-9)
            lat = np.array([-fwd[1], fwd[0], 0.0])
            # drawn beside the wheel, at hub height, outboard so the body does not hide it
            a = pos[i] + lat * side[i] * (self.sim.v.wheel.tire_width / 2 + 0.15)
            b = a + (f_x[i] * fwd + f_y[i] * lat) * scale
            if np.linalg.norm(b - a) < 0.02:
                continue
            g = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3),
                                np.zeros(9), np.array([0.2, 0.4, 1.0, 1.0], np.float32))
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 0.04, a, b)
            scn.ngeom += 1

    def close(self):
        self.renderer.close()


def check_ready(width: int = 64, height: int = 64) -> list[str]:
    """What a clip needs, checked without running: the H.264 encoder (imageio-ffmpeg and its
    ffmpeg binary) and an off-screen OpenGL context of MUJOCO_GL's backend. Returns the
    problems found, one line each (empty: ready)."""
    problems = []
    try:
        import imageio_ffmpeg
        exe = imageio_ffmpeg.get_ffmpeg_exe()
        if not exe or not os.path.exists(exe):
            problems.append("the encoder: imageio-ffmpeg finds no ffmpeg binary")
    except ImportError:
        problems.append("the encoder: imageio-ffmpeg is not installed (pip install imageio-ffmpeg)")
    except Exception as e:  # noqa: BLE001 — imageio-ffmpeg's own error, reported as such
        problems.append(f"the encoder: {type(e).__name__}: {e}")
    backend = os.environ.get("MUJOCO_GL", "egl")
    try:
        ctx = mujoco.GLContext(width, height)
        ctx.make_current()
        ctx.free()
    except Exception as e:  # noqa: BLE001 — no display, no EGL device, no OSMesa
        problems.append(f"the renderer: no off-screen OpenGL context with MUJOCO_GL={backend} "
                        f"({type(e).__name__}: {e})")
    return problems


class VideoWriter:
    """H.264 mp4 through imageio-ffmpeg (its own ffmpeg binary); written to a temporary
    name and renamed when complete, so a partial file is never passed off as a clip."""

    def __init__(self, path, width, height, fps):
        try:
            import imageio_ffmpeg
        except ImportError as e:
            raise RuntimeError("video output needs imageio-ffmpeg: pip install imageio-ffmpeg") from e
        self.path = str(path)
        self.tmp = self.path + ".part.mp4"
        self.gen = imageio_ffmpeg.write_frames(self.tmp, (width, height), fps=fps, codec="libx264",
                                               pix_fmt_out="yuv420p", macro_block_size=1,
                                               quality=7, ffmpeg_log_level="error")
        self.gen.send(None)
        self.n = 0

    def write(self, frame):
        self.gen.send(np.ascontiguousarray(frame))
        self.n += 1

    def close(self, ok=True):
        self.gen.close()
        if ok:
            os.replace(self.tmp, self.path)
        elif os.path.exists(self.tmp):
            os.remove(self.tmp)


def render_run(vehicle, terrain, driveline, protocol, duration, path, width=640, height=480,
               fps=30, arrows=False, out_dir=None, progress=False, terrain_name=None, seed=0,
               camera="chase", wheel="FL", plots=False, controller=None):
    """One driveline's run, rendered (and logged to out_dir if given)."""
    from hemob_mj.engine.runner import make_simulation, run
    sim = make_simulation("auto", vehicle, terrain, driveline, protocol, controller=controller)
    clip = ClipRenderer(sim, width, height, fps, arrows, camera=camera, wheel=wheel, plots=plots)
    writer = VideoWriter(path, width, height, fps)
    bar = _bar(progress, duration, fps, sim.driveline)

    def write(frames):
        for f in frames:
            writer.write(f)
            if bar is not None:
                bar.update()

    def on_rows(s, buf, count):              # the run loop's rows: the frames due among them
        write(clip.frames_of_rows(buf, count))
    ok = False
    try:
        res = run(vehicle, terrain, driveline, protocol, duration, out_dir=out_dir, sim=sim,
                  on_rows=on_rows, terrain_name=terrain_name, seed=seed)
        if clip.due():                       # the end of the run, past the last row
            write([clip.frame()])
        ok = res.diverged is None
    finally:
        writer.close(ok)
        clip.close()
        if bar is not None:
            bar.close()
    return res, writer.n


def _bar(progress, duration, fps, desc):
    if not progress:
        return None
    import sys

    from tqdm import tqdm
    return tqdm(total=int(duration * fps) + 1, unit="frame", desc=f"render {desc}", file=sys.stderr)


def render_side_by_side(vehicle, terrain, drivelines, protocol, duration, path, width=1280,
                        height=480, fps=30, arrows=False, progress=False, camera="chase", wheel="FL",
                        plots=False):
    """The drivelines on the same terrain realization, one pane each, seen by one camera on
    their mean position (the faster one pulls ahead). Each runs in turn (no log), keeping
    the rows due at the frame instants; then the frames of all are drawn instant by instant."""
    from hemob_mj.engine.runner import make_simulation
    n = len(drivelines)
    pw = (width // n) // 2 * 2
    sims = [make_simulation("auto", vehicle, terrain, d, protocol) for d in drivelines]
    clips = [ClipRenderer(s, pw, height, fps, arrows, camera=camera, wheel=wheel, plots=plots) for s in sims]
    writer = VideoWriter(path, pw * n, height, fps)
    bar = _bar(progress, duration, fps, "+".join(drivelines))
    ok = False
    try:
        from hemob_mj.engine.runner import run
        picked = []
        for s, c in zip(sims, clips):
            keep, nxt = [], [0.0]

            def on_rows(sim, buf, count, c=c, keep=keep, nxt=nxt):
                for j in range(count):
                    if c.row_time(buf[j]) + 1e-12 >= nxt[0]:
                        keep.append(buf[j].copy())
                        nxt[0] += 1.0 / fps
            res = run(vehicle, terrain, s.driveline, protocol, duration, sim=s, on_rows=on_rows)
            if res.interrupted is not None:      # a signal stopped the run: stop the clip as it says
                if res.interrupted.name == "SIGINT":
                    raise KeyboardInterrupt
                raise SystemExit(res.interrupted.exit_code)
            err = res.diverged or res.failed
            if err is not None:
                raise err
            if s.data.time + 1e-12 >= nxt[0]:
                keep.append(None)                # the end of the run, past the last row: its live state
            picked.append(keep)
        for rows in zip(*picked):
            at = [c.row_position(r) if r is not None else
                  (lambda st: (st[0], st[1][2]))(c.sim.chassis_state()) for c, r in zip(clips, rows)]
            centre = np.mean([a[0] for a in at], axis=0)
            yaw = float(np.mean([a[1] for a in at]))
            panes = [c.frame_of_row(r, (centre, yaw)) if r is not None else c.frame((centre, yaw))
                     for c, r in zip(clips, rows)]
            for p in panes[1:]:
                p[:, :2] = 255               # a thin divider
            writer.write(np.concatenate(panes, axis=1))
            if bar is not None:
                bar.update()
        ok = True
    finally:                     # a SimulationDiverged propagates; the partial clip is removed
        writer.close(ok)
        for c in clips:
            c.close()
        if bar is not None:
            bar.close()
    return writer.n
