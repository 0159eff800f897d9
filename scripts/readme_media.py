"""The README's stills (one per camera) and its short GIFs, from real runs, and
docs/terrain.md's clip of the three drivelines on the route over the real DEM.

    python scripts/readme_media.py [--out docs] [--only route]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image

from hemob_mj.apps.render import CAMERAS, ClipRenderer
from hemob_mj.engine.runner import make_simulation
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics.terrain import Terrain, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle


def route_clip(out: Path, seconds: float = 12.0) -> Path:
    """route_dem.mp4: the study's three drivelines side by side on the route of
    ``hemob area --example`` (the Jacksboro DEM), its scenario as ``hemob area`` writes it
    into route.toml: ``hemob render --driveline all`` of that route, 720×240 at 10 frames/s,
    encoded again at a lower quality for the docs (530 kB; the render's own is 1.6 MB, a GIF 3 MB)."""
    import tempfile

    import imageio_ffmpeg
    import numpy as np

    from hemob_mj.apps.area import load_area_spec, write_example
    from hemob_mj.apps.area_direct import route_scenario
    from hemob_mj.apps.render import render_side_by_side
    from hemob_mj.apps.study import STUDY_DRIVELINES
    from hemob_mj.physics.terrain import scenario_from_dict
    v = load_vehicle()
    path = out / "route_dem.mp4"
    with tempfile.TemporaryDirectory() as tmp:
        spec = load_area_spec(write_example(tmp))
        T = Terrain(scenario_from_dict(route_scenario(spec)), track=v.geometry.track)
        clip = Path(tmp) / "r.mp4"
        render_side_by_side(v, T, list(STUDY_DRIVELINES), Protocol("speed", spec.speed), seconds, clip,
                            720, 240, 10)
        frames = imageio_ffmpeg.read_frames(str(clip))
        w, h = next(frames)["size"]
        enc = imageio_ffmpeg.write_frames(str(path), (w, h), fps=10, codec="libx264", pix_fmt_out="yuv420p",
                                          macro_block_size=1, quality=5, ffmpeg_log_level="error")
        enc.send(None)
        for f in frames:
            enc.send(np.frombuffer(f, np.uint8).reshape(h, w, 3))
        enc.close()
    return path


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    ap.add_argument("--only", choices=("route",), help="only docs/terrain.md's route clip")
    a = ap.parse_args()
    out = Path(a.out)
    if a.only == "route":
        print(route_clip(out))
        return
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", 1), track=v.geometry.track)
    for cam in CAMERAS:
        sim = make_simulation("auto", v, T, "optimized", Protocol("speed", 6.0))
        c = ClipRenderer(sim, 640, 480, 30, camera=cam, wheel="FL", plots=(cam == "chase"))
        while sim.data.time < 6.0:
            sim.run_steps(33)
            img = c.frame()
        Image.fromarray(img).save(out / f"still_{cam}.png", optimize=True)
        c.close()
    # a 5 s GIF of the chase view with the strip chart, 10 frames/s
    sim = make_simulation("auto", v, T, "optimized", Protocol("speed", 6.0))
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
    route_clip(out)


if __name__ == "__main__":
    main()
