"""The README's stills (one per camera) and its short GIF, from real runs.

    python scripts/readme_media.py [--out docs]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image

from hemob_mj.apps.render import CAMERAS, ClipRenderer
from hemob_mj.engine.sim import Protocol, Simulation
from hemob_mj.physics.terrain import Terrain, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    a = ap.parse_args()
    out = Path(a.out)
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", 1), track=v.geometry.track)
    for cam in CAMERAS:
        sim = Simulation(v, T, "optimized", Protocol("speed", 6.0))
        c = ClipRenderer(sim, 640, 480, 30, camera=cam, wheel="FL", plots=(cam == "chase"))
        while sim.data.time < 6.0:
            sim.run_steps(33)
            img = c.frame()
        Image.fromarray(img).save(out / f"still_{cam}.png", optimize=True)
        c.close()
    # a 5 s GIF of the chase view with the strip chart, 10 frames/s
    sim = Simulation(v, T, "optimized", Protocol("speed", 6.0))
    c = ClipRenderer(sim, 480, 360, 10, camera="chase", plots=True)
    frames = []
    while sim.data.time < 9.0:
        sim.run_steps(100)
        img = c.frame()
        if sim.data.time >= 4.0:
            frames.append(Image.fromarray(img).convert("P", palette=Image.ADAPTIVE, colors=96))
    frames[0].save(out / "clip_chase.gif", save_all=True, append_images=frames[1:], duration=100, loop=0,
                   optimize=True)
    c.close()
    # the study's three drivelines side by side, one shared chase camera
    import tempfile

    import imageio_ffmpeg
    import numpy as np

    from hemob_mj.apps.render import render_side_by_side
    from hemob_mj.apps.study import STUDY_DRIVELINES
    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "s.mp4"
        render_side_by_side(v, T, list(STUDY_DRIVELINES), Protocol("speed", 8.0), 12.0, clip, 720, 240, 5)
        g = imageio_ffmpeg.read_frames(str(clip))
        w, h = next(g)["size"]
        frames = [Image.fromarray(np.frombuffer(f, np.uint8).reshape(h, w, 3)).convert(
            "P", palette=Image.ADAPTIVE, colors=64) for i, f in enumerate(g) if i >= 20]
    frames[0].save(out / "side_by_side_soil.gif", save_all=True, append_images=frames[1:], duration=200,
                   loop=0, optimize=True)


if __name__ == "__main__":
    main()
