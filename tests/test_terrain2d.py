"""Terrain in two dimensions (docs/terrain.md): side slopes, isotropic 2D random
fields, patches; what the tire queries and the MuJoCo heightfield read of them, and the
limits a vehicle meets on a side slope."""
import math

import numpy as np
import pytest

from hemob_mj.engine.runner import make_simulation
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.terrain import PRESETS, ScenarioError, Terrain, random_field_2d, scenario_from_dict

V = load_vehicle()
G = 9.81


def _flat(**kw):
    base = {"name": "t", "base": "asphalt", "length": 60.0, "roughness": False, "variation": False}
    return Terrain(scenario_from_dict({**base, **kw}), track=V.geometry.track)


# ------------------------------------------------------------------ the fields
def test_side_slope_and_grade_are_the_plane_and_nothing_else_changes():
    T0, T = _flat(grade=0.1), _flat(grade=0.1, side_slope=0.25)
    assert np.allclose(T.height - T0.height, 0.25 * T.y[:, None], rtol=0, atol=1e-12)
    assert np.array_equal(T.mu, T0.mu) and np.array_equal(T.fr, T0.fr)
    h, dhdx, dhdy, *_ = T.sample(np.array([20.0, 31.3]), np.array([0.4, -2.2]))
    assert dhdx == pytest.approx([0.1, 0.1], abs=1e-9) and dhdy == pytest.approx([0.25, 0.25], abs=1e-9)


def test_the_2d_height_field_has_the_presets_rms_and_correlation_length():
    """Heights of field = "2d" on soil: RMS 0.03 m and the smooth profile's correlation
    (1 + 2r/ℓ)·exp(−2r/ℓ), ℓ = 1.5 m, along x and along y. Over 200 m × 40 m (about 3500
    correlation areas) the sampling error of the variance is ~3 %, of a correlation ~0.03:
    the bounds are four such errors."""
    pr = PRESETS["soil"]
    T = Terrain(scenario_from_dict({"name": "f", "base": "soil", "field": "2d", "length": 200.0, "width": 40.0,
                                    "variation": False, "seed": 3}))
    h = T.height - T.height.mean()
    assert h.std() == pytest.approx(pr.height_rms, rel=0.12)
    ell = pr.height_corr_length
    for lag_m in (0.5 * ell, ell, 2 * ell):
        lag = round(lag_m / T.dx)
        want = (1 + 2 * lag_m / ell) * math.exp(-2 * lag_m / ell)
        along_x = np.mean(h[:, :-lag] * h[:, lag:]) / h.var()
        along_y = np.mean(h[:-lag] * h[lag:]) / h.var()
        assert along_x == pytest.approx(want, abs=0.12) and along_y == pytest.approx(want, abs=0.12)


def test_the_exponential_2d_field_is_the_ou_profiles_in_two_dimensions():
    """μ_px's field: correlation exp(−r/ℓ) in every direction (the tracks' OU profile), its
    RMS σ: an ensemble of 12 fields of 100 m × 12 m at ℓ = 4 m (~900 correlation areas:
    sampling error ~5 % of the variance, ~0.05 of a correlation; bounds of three)."""
    fs = [random_field_2d(np.random.default_rng(s), (121, 1001), 0.1, 0.1, 0.07, 4.0, smooth=False)
          for s in range(12)]
    var = np.mean([np.mean(f * f) for f in fs])
    assert math.sqrt(var) == pytest.approx(0.07, rel=0.08)
    for lag in (20, 40):
        cx = np.mean([np.mean(f[:, :-lag] * f[:, lag:]) for f in fs]) / var
        cy = np.mean([np.mean(f[:-lag] * f[lag:]) for f in fs]) / var
        want = math.exp(-lag * 0.1 / 4.0)
        assert cx == pytest.approx(want, abs=0.15) and cy == pytest.approx(want, abs=0.15)


def test_a_2d_field_is_its_seeds_bit_for_bit_and_has_drops_with_their_f_r():
    sc = {"name": "f", "base": "soil", "field": "2d", "length": 100.0}
    a, b = (Terrain(scenario_from_dict({**sc, "seed": 5})) for _ in range(2))
    c = Terrain(scenario_from_dict({**sc, "seed": 6}))
    assert np.array_equal(a._maps, b._maps) and not np.array_equal(a._maps, c._maps)
    pr = PRESETS["soil"]
    assert 0.0 < a.drops.mean() < 0.5                      # discs of 0.5–3 m, 6 per 100 m of line
    assert a.mu.min() >= 0.05 and a.mu.max() <= 1.2
    inside, outside = a.drops > 0.5, a.drops < 0.5
    # drops in μ come with +30 % f_r (docs/reference/model.md, terrain): the same field sets both
    assert a.fr[inside].mean() > 1.2 * a.fr[outside].mean()
    assert a.fr[outside].mean() == pytest.approx(pr.f_r, rel=0.1)


# ------------------------------------------------------------------ patches
def test_patches_are_what_the_tires_and_the_heightfield_read():
    """A circular mud hole (μ_px 0.2, 0.3 m deep) then an icy rectangle over part of it, in
    that order: the tire queries read the patch values inside and the base's outside, and
    the MuJoCo heightfield holds the same heights."""
    T = _flat(patch=[{"shape": "circle", "x": 20.0, "y": 1.0, "r": 2.0, "mu_px": 0.2, "dz": -0.3},
                     {"shape": "rectangle", "x0": 21.0, "x1": 30.0, "y0": -1.0, "y1": 4.0, "mu_px": 0.08,
                      "f_r": 0.02},
                     {"shape": "polygon", "points": [[40.0, -2.0], [44.0, -2.0], [42.0, 1.0]], "dz": 0.2}])
    pr = PRESETS["asphalt"]
    h, _, _, mu, k, fr = T.sample(np.array([19.0, 21.5, 25.0, 42.0, 42.0, 10.0]),
                                  np.array([1.0, 1.0, 3.0, -1.0, 2.0, 0.0]))
    assert mu == pytest.approx([0.2, 0.08, 0.08, pr.mu_mean, pr.mu_mean, pr.mu_mean])
    assert fr == pytest.approx([pr.f_r, 0.02, 0.02, pr.f_r, pr.f_r, pr.f_r])
    assert h == pytest.approx([-0.3, -0.3, 0.0, 0.2, 0.0, 0.0], abs=1e-12)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 1.0))
    m = sim.model
    import mujoco
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, "terrain")
    a, n = m.hfield_adr[i], m.hfield_nrow[i] * m.hfield_ncol[i]
    elev = m.hfield_data[a:a + n].reshape(m.hfield_nrow[i], m.hfield_ncol[i])
    _, z0, zr = T.hfield()
    assert np.allclose(z0 + elev * zr, T.height, atol=1e-6 * zr)     # float32 elevations


@pytest.mark.parametrize("patch, field", [
    ({"shape": "hexagon", "x": 1.0, "y": 0.0, "r": 1.0, "mu_px": 0.2}, "patch[1].shape"),
    ({"shape": "circle", "x": 10.0, "y": 0.0, "r": 0.0, "mu_px": 0.2}, "patch[1].r"),
    ({"shape": "circle", "x": 10.0, "y": 0.0, "mu_px": 0.2}, "patch[1].r"),
    ({"shape": "polygon", "points": [[0.0, 0.0], [1.0, 1.0]], "mu_px": 0.2}, "patch[1].points"),
    ({"shape": "polygon", "points": [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], "mu_px": 0.2}, "patch[1].points"),
    ({"shape": "rectangle", "x0": 5.0, "x1": 5.0, "y0": 0.0, "y1": 1.0, "mu_px": 0.2}, "patch[1].x1"),
    ({"shape": "rectangle", "x0": 5.0, "x1": 6.0, "y0": 0.0, "y1": 1.0}, "patch[1]: sets none"),
    ({"shape": "rectangle", "x0": 5.0, "x1": 6.0, "y0": 0.0, "y1": 1.0, "mu_px": 2.5}, "patch[1].mu_px"),
    ({"shape": "rectangle", "x0": 5.0, "x1": 6.0, "y0": 0.0, "y1": 1.0, "r": 1.0, "k": 3.0}, "patch[1].r"),
    ({"shape": "circle", "x": 500.0, "y": 0.0, "r": 1.0, "dz": 0.1}, "patch[1]: "),
])
def test_bad_patches_are_refused_naming_the_field(patch, field):
    ok = {"shape": "circle", "x": 10.0, "y": 0.0, "r": 1.0, "k": 5.0}
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict({"name": "p", "length": 60.0, "patch": [ok, patch]}, "s.toml: ")
    assert str(e.value).startswith(f"s.toml: {field}"), str(e.value)
    assert "\n" not in str(e.value)


def test_the_default_width_grows_to_hold_the_patches_a_given_one_stays():
    far = {"shape": "rectangle", "x0": 10.0, "x1": 20.0, "y0": 5.0, "y1": 14.0, "mu_px": 0.3}
    assert scenario_from_dict({"name": "w", "patch": [far]}).width == 29.0
    assert scenario_from_dict({"name": "w", "width": 12.0, "patch": [far]}).width == 12.0


def test_the_cli_refuses_a_bad_patch_with_exit_2_and_one_line(tmp_path, capsys):
    from hemob_mj.apps.cli import main
    sc = tmp_path / "bad.toml"
    sc.write_text('name = "bad"\nlength = 60.0\n[[patch]]\nshape = "circle"\nx = 10.0\ny = 0.0\nr = -1.0\n'
                  'dz = -0.2\n')
    rc = main(["simulate", "--driveline", "conventional", "--terrain", str(sc), "--duration", "1",
               "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "patch[0].r" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ a vehicle on them
def test_at_rest_on_a_side_slope_the_lateral_tire_forces_balance_the_weight():
    """tan β = 0.2 on asphalt (μ_px 0.85 > tan β: it holds): after 2.5 s at rest the tires'
    lateral forces carry m·g·sin β and their loads m·g·cos β, the vehicle creeps at under
    1 cm/s and its roll is the slope's plus the suspension's (a few hundredths of a rad).
    The residual is m·a_y of the creep and the small steer of lane keeping: 0.5 %."""
    T = _flat(side_slope=0.2)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 0.0))
    fy, rz = [], []
    for k in range(250):
        sim.run_steps(10)
        if k >= 150:
            fy.append(sim.out["f_y"].sum())
            rz.append(sim.out["r_z"].sum())
    beta = math.atan(0.2)
    M = V.total_mass
    assert np.mean(fy) == pytest.approx(M * G * math.sin(beta), rel=0.005)
    assert np.mean(rz) == pytest.approx(M * G * math.cos(beta), rel=0.005)
    _, (roll, _, _), _, v_y, _ = sim.chassis_state()
    assert abs(v_y) < 0.01 and beta < roll < beta + 0.05


def test_on_a_side_slope_steeper_than_the_grip_it_slides():
    """tan β = 0.5 on a surface of μ_px 0.3: the lateral grip cannot carry m·g·sin β, so the
    vehicle slides down the slope, accelerating (at about g·(sin β − μ·cos β) ≈ 1.8 m/s² for
    a fully sliding tire): over 1 m/s down-slope within 2 s."""
    T = _flat(side_slope=0.5, width=30.0, segment=[{"x0": 0.0, "x1": 60.0, "mu_px": 0.3}])
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 0.0))
    sim.run_steps(2000)
    pos, _, _, v_y, _ = sim.chassis_state()
    assert v_y < -1.0 and pos[1] < -0.5


def test_the_example_scenario_runs(tmp_path):
    """examples/side-slope-patches.toml (docs/terrain.md): a short run starts rolling at its
    start_speed (2 m/s) on the 2D field, V* ramping to simulate's 8 m/s over 3 s: in 2 s it
    covers more than at 2 m/s and no more than V*'s 2·2 + 2²·(6/3)/2 = 8 m (plus slack)."""
    import json
    from pathlib import Path

    from hemob_mj.apps.cli import main
    ex = Path(__file__).resolve().parents[1] / "examples" / "side-slope-patches.toml"
    out = tmp_path / "o"
    assert main(["simulate", "--driveline", "conventional", "--terrain", str(ex), "--duration", "2",
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert 4.0 < s["distance"] < 8.5 and not s["immobilized"]


def test_vehicle_steer_is_the_front_wheels_mean_angle(tmp_path):
    """/vehicle gains steer: the mean front-wheel steer angle (left +), read from the wheels'
    spin axes in the chassis frame. A steering that commands 0.1 rad: the logged angle
    settles there (the position servo holds it within its compliance under the tires'
    aligning loads, 0.01 rad), and the vehicle turns left (yaw grows)."""
    from hemob_mj.controllers.base import Command
    from hemob_mj.engine.runner import run
    from hemob_mj.io.log import read_log

    class Left:
        uses_terrain = False

        def reset(self):
            pass

        def update(self, meas, terrain):
            return Command(steer=0.1)

    T = _flat()
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 3.0), steering=Left())
    run(V, T, "conventional", Protocol("speed", 3.0), 3.0, out_dir=tmp_path / "o", sim=sim)
    veh = read_log(tmp_path / "o" / "run.mcap", topics=["/vehicle"])["/vehicle"]
    steer, yaw = np.array([m["steer"] for m in veh]), np.array([m["yaw"] for m in veh])
    assert abs(steer[0]) < 1e-6                               # straight at the start
    assert steer[-100:] == pytest.approx(0.1, abs=0.01)
    assert yaw[-1] > 0.1


def test_on_a_side_slope_the_load_moves_downhill_as_the_static_stability_says():
    """At rest across slopes tan β = 0.4 and 0.6 (grip 1.2: it holds), each side's tire loads
    are the statics of a rigid vehicle, Mg·(cos β/2 ∓ sin β·h/T) uphill/downhill (h the CG
    height, T the track), within 4 %: the suspension's roll and the tires' deflection move
    the CG a little. The CG height the loads imply, h_eff = (½ − R_up/ΣR)·T/tan β, is h
    within 4 %, so the uphill wheels lift (the vehicle tips) at tan β = T/(2·h_eff), the
    static stability factor T/(2h) = 1.06 within that (docs/terrain.md)."""
    M, h, T = V.total_mass, V.chassis.cg_height, V.geometry.track
    for s in (0.4, 0.6):
        Tr = _flat(side_slope=s, width=30.0, segment=[{"x0": 0.0, "x1": 60.0, "mu_px": 1.2}])
        sim = make_simulation("auto", V, Tr, "conventional", Protocol("speed", 0.0))
        sim.run_steps(1500)
        rz = sim.out["r_z"]
        b = math.atan(s)
        up, down = rz[[0, 2]].sum(), rz[[1, 3]].sum()                     # FL, RL: the +y side, uphill
        assert up == pytest.approx(M * G * (math.cos(b) / 2 - math.sin(b) * h / T), rel=0.04)
        assert down == pytest.approx(M * G * (math.cos(b) / 2 + math.sin(b) * h / T), rel=0.04)
        h_eff = (0.5 - up / (up + down)) * T / s
        assert h_eff == pytest.approx(h, rel=0.04)
        assert T / (2 * h_eff) == pytest.approx(T / (2 * h), rel=0.04)


def test_segments_on_a_2d_field_set_their_half_of_the_width():
    T = Terrain(scenario_from_dict({"name": "f", "base": "soil", "field": "2d", "length": 60.0,
                                    "segment": [{"track": "left", "x0": 10.0, "x1": 20.0, "mu_px": 0.1},
                                                {"track": "both", "x0": 30.0, "x1": 40.0, "f_r": 0.3}]}))
    _, _, _, mu, _, fr = T.sample(np.array([15.0, 15.0, 35.0, 35.0, 25.0]), np.array([2.0, -2.0, 4.0, -4.0, 2.0]))
    assert mu[0] == pytest.approx(0.1) and mu[1] != pytest.approx(0.1)
    assert fr[2] == pytest.approx(0.3) and fr[3] == pytest.approx(0.3) and fr[4] != pytest.approx(0.3)
