"""The clip renderer on Bekker–Wong soil (issue 23): the wheels drawn at their sinkage below
the surface, and the ruts they leave drawn on the terrain along their path, shaded by depth,
nowhere else (tests/test_render.py: the clips themselves)."""
import numpy as np
import pytest
from conftest import flat

pytest.importorskip("imageio_ffmpeg")

from hemob_mj.apps.render import RUT_DEEP, RUT_SPACING, ClipRenderer, RutTrail
from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.terrain import Terrain, scenario_from_dict

pytestmark = pytest.mark.slow      # every test renders frames off-screen

V = load_vehicle()
SAND = {"shape": "rectangle", "x0": 7.0, "x1": 60.0, "y0": -3.0, "y1": 3.0, "soil": "lete-sand"}


def project(cam, pts, w, h):
    """Pixel (column, row) of world points through a scene's OpenGL camera (mjvGLCamera:
    MuJoCo's frustum, its half-width from the aspect ratio when not given)."""
    pos, fwd, up = np.array(cam.pos), np.array(cam.forward), np.array(cam.up)
    v = np.asarray(pts, float) - pos
    zc, xc, yc = v @ fwd, v @ np.cross(fwd, up), v @ up
    hw = cam.frustum_width or 0.5 * w / h * (cam.frustum_top - cam.frustum_bottom)
    col = (xc / zc * cam.frustum_near - (cam.frustum_center - hw)) / (2 * hw) * w
    row = (cam.frustum_top - yc / zc * cam.frustum_near) / (cam.frustum_top - cam.frustum_bottom) * h
    return col, row


def rut_mask(clip, shape):
    """The pixels the rut quads' top faces cover, seen from the clip's camera (two pixels of
    slack around them: the multisampled edges and the quads' 2 mm sides)."""
    from PIL import Image, ImageDraw
    from scipy.ndimage import binary_dilation
    h, w = shape
    im = Image.new("1", (w, h), 0)
    dr = ImageDraw.Draw(im)
    cam = clip.renderer.scene.camera[0]
    for quads in clip.ruts.quads:
        for *_, size, pos, mat, _rgba in quads:
            m = mat.reshape(3, 3)
            corners = [pos + m @ np.array([sx * size[0], sy * size[1], size[2]])
                       for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            c, r = project(cam, corners, w, h)
            dr.polygon(list(zip(c - 0.5, r - 0.5)), fill=1)        # PIL: integer coordinates at pixel centres
    return binary_dilation(np.asarray(im, bool), iterations=2)


def ground_pixels(clip):
    """The pixels of a clip's last frame that show the terrain's heightfield (MuJoCo's
    segmentation rendering with the clip camera's pose)."""
    import mujoco
    m = clip.model
    r = mujoco.Renderer(m, clip.view_h, clip.w)
    r.enable_segmentation_rendering()
    r.update_scene(clip.data, clip.camera.cam, clip.opt)
    seg = r.render()
    r.close()
    geom = seg[..., 0]
    ok = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom >= 0)
    hfield = np.zeros(geom.shape, bool)
    hfield[ok] = m.geom_type[geom[ok]] == int(mujoco.mjtGeom.mjGEOM_HFIELD)
    return hfield


def test_ruts_are_drawn_along_the_wheels_path_on_soil_and_nowhere_else():
    T = Terrain(scenario_from_dict(flat("meadow", patch=[SAND])), track=V.geometry.track)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 4.0))
    assert sim.engine == "plugin"
    ruts = ClipRenderer(sim, 320, 240, 5, camera="chase")
    plain = ClipRenderer(sim, 320, 240, 5, camera="chase", ruts=False)
    frames = []

    def on_rows(s, buf, n):
        for j in range(n):
            if ruts.row_time(buf[j]) + 1e-12 >= ruts.next_t:
                frames.append((ruts.frame_of_row(buf[j]), plain.frame_of_row(buf[j])))
    res = run(V, T, "conventional", Protocol("speed", 4.0), 4.0, sim=sim, on_rows=on_rows)
    assert res.diverged is None and len(frames) >= 20
    first = frames[0]
    assert np.array_equal(first[0], first[1])            # on Eq. 15 ground (the start): no ruts at all
    a, b = frames[-1]
    assert np.all(sim.out["sinkage"][:2] > 0.005)       # the front wheels deep in the sand
    diff = np.any(a != b, axis=2)
    # the pixels differ along the ruts: every trail point in view where the plain frame shows
    # the ground (not the vehicle or the overlay over it) has a changed pixel beside it, and
    # darker (dark soil over the meadow) ...
    cam = ruts.renderer.scene.camera[0]
    h, w = diff.shape
    hud = np.any(plain.renderer.render() != b, axis=2)     # the caption, gauges and scale over the view
    ground = ground_pixels(plain) & ~hud
    pts = np.array([p[:3] for t in ruts.ruts.trails for p in t if p is not None])
    col, row = project(cam, pts + [0.0, 0.0, 0.004], w, h)
    seen = [(int(c), int(r)) for c, r in zip(col, row) if 1 <= c < w - 1 and 1 <= r < h - 1
            and ground[int(r) - 1:int(r) + 2, int(c) - 1:int(c) + 2].all()]
    assert len(seen) >= 8
    for c, r in seen:
        assert diff[r - 1:r + 2, c - 1:c + 2].any(), (c, r)
    lum = lambda f: f.astype(float).sum(2)[diff]
    assert lum(a).mean() < lum(b).mean() - 60
    # ... and nowhere else: every changed pixel lies on the ruts' quads
    assert diff.sum() > 200 and np.all(rut_mask(ruts, diff.shape)[diff])
    ruts.close()
    plain.close()


def test_the_wheels_are_drawn_at_their_sinkage_below_the_surface():
    T = Terrain(scenario_from_dict(flat("meadow", soil={"law": "bekker-wong", "preset": "lete-sand"})),
                track=V.geometry.track)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 3.0))
    assert sim.engine == "plugin"
    clip = ClipRenderer(sim, 96, 64, 5, camera="side")
    sim.run_steps(3000)
    clip.frame()
    import mujoco
    z, free = sim.out["sinkage"], V.wheel.tire_radius - sim.out["r_z"] / V.wheel.tire_stiffness
    assert np.all(z[:2] > 0.005)
    for i, c in enumerate(("FL", "FR", "RL", "RR")):
        g = mujoco.mj_name2id(clip.model, mujoco.mjtObj.mjOBJ_GEOM, f"{c}_tire")
        centre = clip.data.geom_xpos[g]
        # drawn where the simulation has it: the renderer poses the state after the step, the
        # engine's outputs are of its start, a step's travel V·dt behind
        assert np.allclose(centre[:2], sim.out["wheel_pos"][i, :2], atol=1.5 * 3.0 * sim.dt)
        if i < 2:
            # a front wheel's drawn centre stands r − z − R_z/K_t above the (level, z = 0)
            # surface: its rim reaches the sinkage (and the carcass deflection) below the ground
            assert centre[2] == pytest.approx(free[i] - z[i], abs=2e-4)
        else:
            # a rear wheel's sinkage is below the front's rut it runs in: drawn deeper still
            assert centre[2] < free[i] - z[i % 2] + 2e-3
    clip.close()


def test_a_rut_trail_spaces_its_points_deepens_in_the_front_rut_and_shades_by_depth():
    T = Terrain(scenario_from_dict(flat("meadow")))
    trail = RutTrail(T, 0.3)
    xs = np.arange(0.0, 6.0, 0.05)
    for x in xs:      # a front wheel sinking ever deeper, its rear wheel 1 m behind, 1 cm more
        z_f = 0.02 * x
        pos = np.array([[x, 0.9, 0.4], [x, -0.9, 0.4], [x - 1.0, 0.9, 0.4], [x - 1.0, -0.9, 0.4]])
        trail.add(pos, [z_f, 0.0, 0.01 if x >= 1.0 else 0.0, 0.0])
    front = [p for p in trail.trails[0] if p is not None]
    steps = np.diff([p[0] for p in front])
    assert np.all(steps >= RUT_SPACING - 1e-12) and np.all(steps < RUT_SPACING + 0.05 + 1e-12)
    assert trail.trails[1] == [] and trail.quads[1] == []             # no sinkage: no rut
    assert len(trail.quads[0]) == len(front) - 1
    # the rear wheel's depth: its own 1 cm below the front's rut it runs in
    for x, _, _, depth in (p for p in trail.trails[2] if p is not None):
        assert depth == pytest.approx(0.01 + 0.02 * x, abs=0.02 * (RUT_SPACING + 0.05))
    # deeper is darker, down to the darkest at RUT_DEEP
    shade = [q[5][:3].sum() for q in trail.quads[0]]
    deep = [0.5 * (a[3] + b[3]) for a, b in zip(front, front[1:])]
    assert all(s1 <= s0 + 1e-7 for s0, s1 in zip(shade, shade[1:])) and shade[0] > 1.5 * shade[-1]
    assert shade[-1] == pytest.approx(shade[int(np.searchsorted(deep, RUT_DEEP))], abs=1e-6)
