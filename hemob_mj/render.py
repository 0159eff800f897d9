"""Off-screen clips (MUJOCO_GL=egl; on a CPU through Mesa llvmpipe).

A chase camera follows the vehicle (first-order smoothing of position and heading); the
terrain carries its μ_px map as colour (scale drawn in the frame); each tire is coloured
by its WMI (green margin → red immobilization); optional arrows show the tire forces;
a caption gives time, V_x, η_vmp, u_HE-PTU and the driveline. Rendering only reads the
simulation: the model and data are never written, so the physics is the same with or
without a clip (a test checks the logs are identical).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco

from .foxglove import mu_color
from .model import CORNERS


def wmi_color(w):
    """WMI 0 → red, 0.5 → yellow, 1 → green."""
    w = float(np.clip(w, 0, 1))
    return (min(1.0, 2 * (1 - w)), min(1.0, 2 * w), 0.1, 1.0)


class ChaseCamera:
    def __init__(self, distance=11.0, elevation=-20.0, tau=0.6):
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.distance = distance
        self.cam.elevation = elevation
        self.tau = tau
        self.state = None

    def update(self, pos, yaw, dt):
        az = math.degrees(yaw)
        if self.state is None:
            self.state = [np.array(pos, float), az]
        else:
            a = min(1.0, dt / self.tau)
            self.state[0] += a * (np.asarray(pos) - self.state[0])
            d = (az - self.state[1] + 180) % 360 - 180
            self.state[1] += a * d
        self.cam.lookat[:] = self.state[0] + np.array([0, 0, 0.3])
        self.cam.azimuth = self.state[1]
        return self.cam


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

    def draw(self, img, lines, title):
        from PIL import Image, ImageDraw
        im = Image.fromarray(img)
        dr = ImageDraw.Draw(im, "RGBA")
        pad = self.size // 2
        lh = int(self.size * 1.25)
        box_h = lh * (len(lines) + 1) + pad
        box_w = max(dr.textlength(t, font=self.font) for t in [title, *lines]) + 2 * pad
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
        dr.text((self.w - int(self.size * 14), self.h - lh - pad), "tires: WMI 0 red → 1 green",
                font=self.font, fill=(255, 255, 255, 255))
        return np.array(im)


class ClipRenderer:
    """Renders frames of one simulation at a fixed frame rate."""

    def __init__(self, sim, width=640, height=480, fps=30, arrows=False, shadows=False, label=None):
        self.sim = sim
        self.w, self.h, self.fps = width, height, fps
        m = sim.model
        if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
            raise ValueError(f"--width/--height: at most {m.vis.global_.offwidth}x"
                             f"{m.vis.global_.offheight}")
        self.renderer = mujoco.Renderer(m, height, width)
        self.opt = mujoco.MjvOption()
        self.opt.flags[mujoco.mjtVisFlag.mjVIS_STATIC] = 1
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
        self.camera = ChaseCamera()
        self.overlay = Overlay(width, height)
        self.arrows = arrows
        self.label = label or sim.driveline
        self.tire_geoms = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{c}_tire"): i
                           for i, c in enumerate(CORNERS)}
        self.next_t = 0.0
        self.last_t = None

    def due(self) -> bool:
        return self.sim.data.time + 1e-12 >= self.next_t

    def frame(self, target=None) -> np.ndarray:
        """The next frame; ``target`` = (position, yaw) overrides what the camera follows
        (a side-by-side clip shares one camera so the faster vehicle pulls ahead)."""
        sim, d = self.sim, self.sim.data
        pos, (_, _, yaw), v_x, _, _ = sim.chassis_state()
        if target is not None:
            pos, yaw = target
        dt = (d.time - self.last_t) if self.last_t is not None else 0.0
        self.last_t = d.time
        self.next_t += 1.0 / self.fps
        cam = self.camera.update(pos, yaw, dt)
        r = self.renderer
        r.update_scene(d, cam, self.opt)
        ind = sim.indices()
        wmi = ind["wmi"]
        scn = r.scene
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid in self.tire_geoms:
                g.rgba[:] = wmi_color(wmi[self.tire_geoms[g.objid]])
        if self.arrows:
            self._force_arrows(scn)
        img = r.render()
        u = sim.u_hept()
        lines = [f"t = {d.time:6.2f} s   V_x = {v_x:5.2f} m/s",
                 f"η_vmp = {float(ind['eta_vmp']):.3f}   VMI = {float(ind['vmi']):.2f}",
                 "u_HE-PTU = " + (f"{u:.3f}" if u is not None else "— (open diffs)")]
        return self.overlay.draw(img, lines, self.label)

    def _force_arrows(self, scn):
        o = self.sim.out
        pos = o["wheel_pos"]
        scale = 1.0 / 2000.0      # m per N
        side = np.array([1.0, -1.0, 1.0, -1.0])
        for i in range(4):
            if scn.ngeom >= scn.maxgeom:
                return
            ax = self.sim.data.sensordata[self.sim.s_axis[i]]          # spin axis (≈ +y)
            fwd = np.array([ax[1], -ax[0], 0.0])
            fwd /= max(np.linalg.norm(fwd), 1e-9)
            lat = np.array([-fwd[1], fwd[0], 0.0])
            # drawn beside the wheel, at hub height, outboard so the body does not hide it
            a = pos[i] + lat * side[i] * (self.sim.v.wheel.tire_width / 2 + 0.15)
            b = a + (o["f_x"][i] * fwd + o["f_y"][i] * lat) * scale
            if np.linalg.norm(b - a) < 0.02:
                continue
            g = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3),
                                np.zeros(9), np.array([0.2, 0.4, 1.0, 1.0], np.float32))
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 0.04, a, b)
            scn.ngeom += 1

    def close(self):
        self.renderer.close()


class VideoWriter:
    """H.264 mp4 through imageio-ffmpeg (its own ffmpeg binary); written to a temporary
    name and renamed when complete, so a partial file is never passed off as a clip."""

    def __init__(self, path, width, height, fps):
        try:
            import imageio_ffmpeg
        except ImportError as e:
            raise RuntimeError("video output needs imageio-ffmpeg: pip install 'hemob[video]'") from e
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
               fps=30, arrows=False, out_dir=None, progress=False, terrain_name=None, seed=0):
    """One driveline's run, rendered (and logged to out_dir if given)."""
    from .runner import run
    from .sim import Simulation
    sim = Simulation(vehicle, terrain, driveline, protocol)
    clip = ClipRenderer(sim, width, height, fps, arrows)
    writer = VideoWriter(path, width, height, fps)
    bar = _bar(progress, duration, fps, driveline)

    def on_step(s):
        if clip.due():
            writer.write(clip.frame())
            if bar is not None:
                bar.update()
    ok = False
    try:
        res = run(vehicle, terrain, driveline, protocol, duration, out_dir=out_dir, sim=sim,
                  on_step=on_step, terrain_name=terrain_name, seed=seed)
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
                        height=480, fps=30, arrows=False, progress=False):
    """The drivelines on the same terrain realization, stepped in lockstep, one pane each,
    all seen by one camera that follows their mean position: the faster one pulls ahead."""
    from .sim import Simulation
    n = len(drivelines)
    pw = (width // n) // 2 * 2
    sims = [Simulation(vehicle, terrain, d, protocol) for d in drivelines]
    clips = [ClipRenderer(s, pw, height, fps, arrows) for s in sims]
    writer = VideoWriter(path, pw * n, height, fps)
    bar = _bar(progress, duration, fps, "+".join(drivelines))
    ok = False
    try:
        for _ in range(round(duration / vehicle.sim.timestep)):
            for s in sims:
                s.step()
            if clips[0].due():
                states = [s.chassis_state() for s in sims]
                centre = np.mean([st[0] for st in states], axis=0)
                yaw = float(np.mean([st[1][2] for st in states]))
                panes = [c.frame((centre, yaw)) for c in clips]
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
