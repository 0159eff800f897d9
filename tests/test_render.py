"""Clips, the /tf wheel frames and the quick-look plot (issue: visual outputs; the Foxglove
topics themselves: tests/test_log.py)."""
import itertools

import numpy as np
import pytest

pytest.importorskip("imageio_ffmpeg")
import imageio_ffmpeg

from hemob_mj.apps.cli import main
from hemob_mj.io.log import read_log

OLIVE = np.array([107, 115, 82])       # chassis body colour (0.42, 0.45, 0.32), lit


def frames(path):
    g = imageio_ffmpeg.read_frames(str(path))
    meta = next(g)
    w, h = meta["size"]
    return [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in g]


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_rendering_never_changes_the_physics(tmp_path):
    from hemob_mj.apps.render import render_run
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    v = load_vehicle()
    T = Terrain(preset_scenario("soil", seed=4))
    run(v, T, "optimized", Protocol(), 1.5, out_dir=tmp_path / "plain")
    render_run(v, T, "optimized", Protocol(), 1.5, tmp_path / "r.mp4", 96, 64, 10,
               arrows=True, out_dir=tmp_path / "rendered")
    a = read_log(tmp_path / "plain" / "run.mcap")
    b = read_log(tmp_path / "rendered" / "run.mcap")
    assert a == b


@pytest.mark.slow
def test_plot_reads_the_log_back(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--quiet", "--driveline", "conventional", "--terrain", "soil",
                 "--duration", "1", "--out", str(out)]) == 0
    assert main(["plot", "--quiet", str(out)]) == 0
    png = out / "quicklook.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert main(["plot", str(tmp_path / "nothing")]) == 2


# ------------------------------------------------------------------ cameras, gauges, strip chart
CAMS = ("chase", "side", "top", "wheel")


def vehicle_pixels(clip_renderer):
    """Share of the view's pixels that belong to the vehicle (chassis or wheel bodies), from
    MuJoCo's segmentation rendering with the clip camera's own pose."""
    import mujoco
    sim = clip_renderer.sim
    m, d = clip_renderer.model, clip_renderer.data          # the renderer's dressed twin
    r = mujoco.Renderer(m, clip_renderer.view_h, clip_renderer.w)
    r.enable_segmentation_rendering()
    r.update_scene(d, clip_renderer.camera.cam, clip_renderer.opt)
    seg = r.render()
    r.close()
    geom = seg[..., 0]
    ok = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom >= 0)
    bodies = np.full(geom.shape, -1)
    bodies[ok] = m.geom_bodyid[geom[ok]]
    vehicle = {sim.chassis_body, *sim.wheel_body.tolist(),
               *[m.body_parentid[b] for b in sim.wheel_body]}       # uprights too
    return np.isin(bodies, list(vehicle)).mean()


@pytest.mark.slow
@pytest.mark.parametrize("camera", CAMS)
def test_every_camera_decodes_and_has_the_vehicle_in_view(tmp_path, camera):
    from hemob_mj.apps.render import ClipRenderer
    from hemob_mj.engine.runner import make_simulation
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    clip = tmp_path / f"{camera}.mp4"
    rc = main(["render", "--quiet", "--driveline", "optimized", "--terrain", "soil", "--duration", "1",
               "--fps", "5", "--width", "160", "--height", "120", "--camera", camera, "--wheel", "RR",
               "--out", str(clip)])
    assert rc == 0
    fr = frames(clip)
    assert len(fr) == 6 and fr[0].shape == (120, 160, 3) and all(f.std() > 10 for f in fr)
    v = load_vehicle()
    sim = make_simulation("auto", v, Terrain(preset_scenario("soil", 0), track=v.geometry.track), "optimized",
                          Protocol("speed", 8.0))
    assert sim.engine == "plugin"
    c = ClipRenderer(sim, 160, 120, 5, camera=camera, wheel="RR")
    for _ in range(8):
        sim.run_steps(200)
        c.frame()
        share = vehicle_pixels(c)
        assert share > (0.3 if camera == "wheel" else 0.01), (camera, sim.data.time, share)
    c.close()


@pytest.mark.slow
def test_cameras_give_different_images(tmp_path):
    last = {}
    for camera in CAMS:
        clip = tmp_path / f"{camera}.mp4"
        assert main(["render", "--quiet", "--driveline", "conventional", "--terrain", "meadow",
                     "--duration", "0.6", "--fps", "5", "--width", "320", "--height", "240",
                     "--camera", camera, "--out", str(clip)]) == 0
        last[camera] = frames(clip)[-1][80:200].astype(int)      # the view below the HUD
    for a, b in itertools.combinations(CAMS, 2):
        assert np.abs(last[a] - last[b]).mean() > 8, (a, b)


@pytest.mark.slow
def test_plots_strip_changes_over_time_and_is_below_the_view(tmp_path):
    clip = tmp_path / "p.mp4"
    assert main(["render", "--quiet", "--driveline", "optimized", "--terrain", "soil", "--duration", "3",
                 "--fps", "5", "--width", "320", "--height", "240", "--plots", "--out", str(clip)]) == 0
    fr = frames(clip)
    assert fr[0].shape == (240, 320, 3)
    strip_h = int(240 * 0.3) // 2 * 2
    strips = [f[-strip_h:].astype(int) for f in fr]
    assert np.abs(strips[5] - strips[14]).mean() > 1.0          # the traces moved
    assert strips[10].mean() < 80                               # a dark chart panel, not the 3D view


@pytest.mark.slow
def test_rendering_with_other_cameras_and_plots_never_changes_the_physics(tmp_path):
    from hemob_mj.apps.render import render_run
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    v = load_vehicle()
    T = Terrain(preset_scenario("meadow", seed=2))
    run(v, T, "adaptive", Protocol(), 1.0, out_dir=tmp_path / "plain")
    render_run(v, T, "adaptive", Protocol(), 1.0, tmp_path / "r.mp4", 96, 64, 10, camera="wheel",
               wheel="FR", plots=True, out_dir=tmp_path / "rendered")
    assert read_log(tmp_path / "plain" / "run.mcap") == read_log(tmp_path / "rendered" / "run.mcap")


@pytest.mark.parametrize("args,field", [(["--camera", "drone"], "--camera"), (["--wheel", "XX"], "--wheel"),
                                        (["--height", "121"], "--height")])
def test_unknown_camera_wheel_or_odd_size_is_bad_input(tmp_path, capsys, args, field):
    rc = main(["render", "--quiet", "--driveline", "optimized", "--terrain", "soil", *args,
               "--out", str(tmp_path / "x.mp4")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and field in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.mp4").exists()


def test_wheel_frames_match_mujocos_quaternion_algebra():
    """/tf's chassis → wheel transforms, R_cᵀ·(p_i − p_c) and q_c* ⊗ q_i, against mju_negQuat,
    mju_mulQuat and the chassis matrix, on a rolling, steering, pitching vehicle."""
    import mujoco

    from hemob_mj.io.foxglove import transforms
    from hemob_mj.engine.runner import make_simulation
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    v = load_vehicle()
    sim = make_simulation("auto", v, Terrain(preset_scenario("soil", 2), track=v.geometry.track), "optimized",
                          Protocol("speed", 8.0))
    assert sim.engine == "plugin"
    for _ in range(5):
        sim.run_steps(700)
        d, cb = sim.data, sim.chassis_body
        tf = transforms(sim, d.time)["transforms"]
        qc = np.empty(4)
        mujoco.mju_negQuat(qc, d.xquat[cb])
        R = d.xmat[cb].reshape(3, 3)
        for k, b in enumerate(sim.wheel_body, start=1):
            q = np.empty(4)
            mujoco.mju_mulQuat(q, qc, d.xquat[b])
            got_p = [tf[k]["translation"][c] for c in "xyz"]
            got_q = [tf[k]["rotation"][c] for c in "wxyz"]
            assert np.allclose(got_p, R.T @ (d.xpos[b] - d.xpos[cb]), atol=1e-12)
            assert np.allclose(got_q, q, atol=1e-12)


@pytest.mark.slow
def test_the_run_loops_rows_carry_the_state_a_frame_poses():
    """The clip renderer draws from the block loop's rows (run(on_rows=…)): each row carries
    the qpos and sensordata of the simulation just after its step, bit for bit those of a
    twin stepped to the same step, so a frame from a row is the frame of that state."""
    from hemob_mj.engine.runner import make_simulation, run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    v = load_vehicle()
    T = Terrain(preset_scenario("meadow", 1), track=v.geometry.track)
    a = make_simulation("auto", v, T, "non-optimized", Protocol("speed", 8.0))
    assert a.engine == "plugin"
    blocks = []
    run(v, T, "non-optimized", Protocol("speed", 8.0), 1.2, sim=a,
        on_rows=lambda s, buf, n: blocks.append(buf[:n].copy()))
    rows, c, nq = np.concatenate(blocks), a.row_cols, a.model.nq
    assert len(rows) == 120
    b = make_simulation("auto", v, T, "non-optimized", Protocol("speed", 8.0))
    # the rows hold the scene's own sensors: the plugin's sensordata has its outputs after them
    nsd = b.start_model.nsensordata
    assert c["xpos"] - c["sd"] == nsd
    for j in range(0, 120, 7):
        b.run_steps(1 + j * a.log_steps - b.step_count)
        row = rows[j]
        assert np.array_equal(row[c["qpos"]:c["qpos"] + nq], b.data.qpos), j
        assert np.array_equal(row[c["sd"]:c["xpos"]], b.data.sensordata[:nsd]), j
        assert row[0] + b.dt == pytest.approx(b.data.time, abs=1e-12)
    assert b.data.qpos[0] > T.scenario.start_x + 1.0           # it moved: the rows are not all one state


@pytest.mark.slow
def test_render_runs_your_own_controller(tmp_path, capsys):
    """render --controller: the clip is a run of the file's controller (it is called at
    the control instants, and its label names the default clip); with --driveline too, exit 2."""
    calls = tmp_path / "calls.txt"
    ctl = tmp_path / "mine.py"
    ctl.write_text("from hemob_mj.controllers.base import Command\n"
                   "class Mine:\n    name = 'mine-rule'\n"
                   "    def update(self, m, terrain):\n"
                   f"        open({str(calls)!r}, 'a').write(f'{{m.t:.3f}}\\n')\n"
                   "        return Command(u_hept=1.1)\n")
    clip = tmp_path / "m.mp4"
    rc = main(["render", "--quiet", "--controller", f"{ctl}:Mine", "--terrain", "soil", "--duration", "1",
               "--fps", "5", "--width", "96", "--height", "64", "--out", str(clip)])
    assert rc == 0 and len(frames(clip)) == 6
    t = [float(x) for x in calls.read_text().split()]
    assert len(t) >= 45 and t[0] == 0.0 and np.allclose(np.diff(t), 0.02, atol=1e-3)   # every 20 ms
    rc = main(["render", "--quiet", "--controller", f"{ctl}:Mine", "--terrain", "soil", "--check"])
    assert rc == 0
    rc = main(["render", "--quiet", "--controller", f"{ctl}:Mine", "--driveline", "optimized",
               "--terrain", "soil", "--out", str(tmp_path / "x.mp4")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("--driveline") and len(err.splitlines()) == 1
