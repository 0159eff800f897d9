"""Clips, the Foxglove topics and the quick-look plot (issue: visual outputs)."""
import itertools

import numpy as np
import pytest

pytest.importorskip("imageio_ffmpeg")
import imageio_ffmpeg
import jsonschema

from hemob_mj.cli import main
from hemob_mj.foxglove import FRAME_TRANSFORMS, SCENE_UPDATE
from hemob_mj.log import read_log

OLIVE = np.array([107, 115, 82])       # chassis body colour (0.42, 0.45, 0.32), lit


def frames(path):
    g = imageio_ffmpeg.read_frames(str(path))
    meta = next(g)
    w, h = meta["size"]
    return [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in g]


def test_render_clip_decodes_moves_and_keeps_the_vehicle_in_view(tmp_path):
    clip = tmp_path / "c.mp4"
    rc = main(["render", "--quiet", "--driveline", "non-optimized", "--terrain", "meadow",
               "--duration", "2", "--fps", "10", "--width", "160", "--height", "120",
               "--out", str(clip)])
    assert rc == 0 and clip.exists() and not (tmp_path / "c.mp4.part.mp4").exists()
    fr = frames(clip)
    assert len(fr) == 2 * 10 + 1                        # t = 0, 0.1, …, 2.0 s
    for f in fr:
        assert f.std() > 10                             # not blank
    moving = fr[8:]                                     # the vehicle is well under way
    for a, b in itertools.pairwise(moving):
        assert np.abs(a.astype(int) - b.astype(int)).mean() > 0.5
    for f in fr:                                        # the chassis near the image centre
        h, w, _ = f.shape
        centre = f[h // 4: 3 * h // 4, w // 4: 3 * w // 4].astype(int)
        olive = np.all(np.abs(centre - OLIVE) < 45, axis=2)
        assert olive.mean() > 0.03


def test_side_by_side_clip(tmp_path):
    clip = tmp_path / "s.mp4"
    rc = main(["render", "--quiet", "--driveline", "all", "--terrain", "soil", "--duration", "1",
               "--fps", "5", "--width", "240", "--height", "80", "--out", str(clip)])
    assert rc == 0
    fr = frames(clip)
    assert len(fr) == 6 and fr[0].shape == (80, 240, 3)
    # three panes, each with its own vehicle: every pane has content
    for k in range(3):
        assert fr[-1][:, 80 * k + 2: 80 * (k + 1)].std() > 10


def test_odd_size_is_bad_input(tmp_path, capsys):
    rc = main(["render", "--quiet", "--driveline", "optimized", "--terrain", "soil", "--width", "161",
               "--out", str(tmp_path / "x.mp4")])
    assert rc == 2 and "--width" in capsys.readouterr().err


def test_rendering_never_changes_the_physics(tmp_path):
    from hemob_mj.render import render_run
    from hemob_mj.runner import run
    from hemob_mj.sim import Protocol
    from hemob_mj.terrain import Terrain, preset_scenario
    from hemob_mj.vehicle import load_vehicle
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=4))
    run(v, T, "optimized", Protocol(), 1.5, out_dir=tmp_path / "plain")
    render_run(v, T, "optimized", Protocol(), 1.5, tmp_path / "r.mp4", 96, 64, 10,
               arrows=True, out_dir=tmp_path / "rendered")
    a = read_log(tmp_path / "plain" / "run.mcap")
    b = read_log(tmp_path / "rendered" / "run.mcap")
    assert a == b


def test_foxglove_topics_decode_against_their_schemas(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--quiet", "--driveline", "optimized", "--terrain", "asphalt",
                 "--duration", "1", "--out", str(out)]) == 0
    from mcap.reader import make_reader
    with open(out / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        names = {ch.topic: reader.get_summary().schemas[ch.schema_id].name
                 for ch in reader.get_summary().channels.values()}
    assert names["/tf"] == "foxglove.FrameTransforms" and names["/scene"] == "foxglove.SceneUpdate"
    log = read_log(out / "run.mcap")
    for m in log["/tf"][::10]:
        jsonschema.validate(m, FRAME_TRANSFORMS)
        frames_ = {(t["parent_frame_id"], t["child_frame_id"]) for t in m["transforms"]}
        assert frames_ == {("world", "chassis")} | {("chassis", w) for w in ("FL", "FR", "RL", "RR")}
    assert len(log["/scene"]) == 1
    sc = log["/scene"][0]
    jsonschema.validate(sc, SCENE_UPDATE)
    ids = {e["id"] for e in sc["entities"]}
    assert {"terrain", "chassis", "tire_FL", "tire_RR"} <= ids
    tri = next(e for e in sc["entities"] if e["id"] == "terrain")["triangles"][0]
    assert len(tri["indices"]) % 3 == 0 and max(tri["indices"]) < len(tri["points"])
    # the chassis transform follows the logged vehicle position
    v = log["/vehicle"][-1]
    tf = log["/tf"][-1]["transforms"][0]["translation"]
    assert (tf["x"], tf["y"]) == pytest.approx((v["x"], v["y"]), abs=1e-9)


def test_plot_reads_the_log_back(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--quiet", "--driveline", "conventional", "--terrain", "soil",
                 "--duration", "1", "--out", str(out)]) == 0
    assert main(["plot", "--quiet", str(out)]) == 0
    png = out / "quicklook.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert main(["plot", str(tmp_path / "nothing")]) == 2
