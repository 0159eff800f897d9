"""Terrain presets, reproducibility and scenario validation (docs/reference/model.md, docs/reference/files.md)."""
import numpy as np
import pytest

from hemob_mj.physics.terrain import (
    PRESETS,
    ScenarioError,
    Terrain,
    load_scenario,
    preset_scenario,
    scenario_from_dict,
)


@pytest.mark.parametrize("name", list(PRESETS))
def test_preset_statistics_along_1km(name):
    pr = PRESETS[name]
    means, sigmas, drops, h_rms = [], [], [], []
    for seed in range(4):
        T = Terrain(preset_scenario(name, seed=seed, length=1000.0))
        for side in ("left", "right"):
            tr = T.tracks[side]
            means.append(tr["mu"].mean())
            smooth = tr["mu"][tr["drops"] == 0]
            sigmas.append(smooth.std())
            edges = np.count_nonzero(np.diff(tr["drops"]) > 0)
            drops.append(edges / 10.0)          # per 100 m
            h_rms.append(tr["h"].std())
    # the smooth field has the table's mean and σ; drops (depth × coverage) pull the mean down
    # a little. Tolerance 10 %: the estimate's own spread over 8 km is ≈ sqrt(ℓ/L) ≈ 3.5 %.
    assert np.mean(means) == pytest.approx(pr.mu_mean, rel=0.10)
    assert np.mean(sigmas) == pytest.approx(pr.mu_sigma, rel=0.10)
    assert np.mean(drops) == pytest.approx(pr.drops_per_100m, rel=0.35)  # Poisson, ≈ 80 events
    assert np.mean(h_rms) == pytest.approx(pr.height_rms, rel=0.10)
    # heights are a smooth (second-order) process: the slope variance stays finite as the
    # grid refines: σ_slope = σ_h/τ with τ = ℓ/2 (−C″(0)); an OU profile gives σ·sqrt(2/(ℓ·dx))
    from hemob_mj.physics.terrain import smooth_profile
    fine = smooth_profile(np.random.default_rng(0), 400_000, 0.02, 1.0, pr.height_corr_length)
    slope = np.diff(fine).std() / 0.02
    assert slope == pytest.approx(1.0 / (pr.height_corr_length / 2), rel=0.05)
    # f_r rises by 30 % in drops; μ within its clip range
    T = Terrain(preset_scenario(name, seed=1, length=1000.0))
    tr = T.tracks["left"]
    assert tr["mu"].min() >= 0.05 and tr["mu"].max() <= 1.2
    assert tr["fr"][tr["drops"] == 1].mean() > 1.2 * tr["fr"][tr["drops"] == 0].mean()


def test_same_seed_same_maps_other_seed_other_maps():
    a = Terrain(preset_scenario("soil", seed=7))
    b = Terrain(preset_scenario("soil", seed=7))
    c = Terrain(preset_scenario("soil", seed=8))
    for key in ("mu", "k", "fr", "height"):
        assert np.array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.mu, c.mu) and not np.array_equal(a.height, c.height)
    # the two tracks are independent draws
    assert not np.allclose(a.tracks["left"]["mu"], a.tracks["right"]["mu"])


def test_tracks_sit_under_the_wheels_and_blend_between():
    T = Terrain(preset_scenario("meadow", seed=3))
    x = np.full(3, 50.0)
    mu = T.sample(x, np.array([0.9, -0.9, 0.0]))[3]
    i = np.searchsorted(T.x, 50.0)
    assert mu[0] == pytest.approx(T.tracks["left"]["mu"][i], abs=1e-9)
    assert mu[1] == pytest.approx(T.tracks["right"]["mu"][i], abs=1e-9)
    assert min(mu[:2]) - 1e-12 <= mu[2] <= max(mu[:2]) + 1e-12


def test_segments_grade_and_bilinear_height():
    sc = scenario_from_dict({"name": "s", "base": "asphalt", "roughness": False, "variation": False,
                             "grade": 0.1, "segment": [{"track": "right", "x0": 20.0, "x1": 30.0,
                                                        "mu_px": 0.1, "f_r": 0.2}]})
    T = Terrain(sc)
    h, hx, hy, mu, _k, fr = T.sample(np.array([25.0, 25.0, 40.05]), np.array([0.9, -0.9, -0.9]))
    assert np.allclose(h, 0.1 * np.array([25.0, 25.0, 40.05]))
    assert np.allclose(hx, 0.1) and np.allclose(hy, 0.0)
    assert mu.tolist() == pytest.approx([0.85, 0.1, 0.85]) and fr[1] == pytest.approx(0.2)


@pytest.mark.parametrize("name", ["soil", "meadow"])
def test_grid_samples_are_the_pointwise_samples_bit_for_bit(name):
    """sample_grid (the Foxglove mesh) gives sample's bits at every node of a grid, off the
    terrain's nodes, across cells and clamped past each edge."""
    T = Terrain(preset_scenario(name, seed=5))
    xs = np.arange(T.x[0] - 2.0, T.x[-1] + 3.0, 0.37)
    ys = np.arange(T.y[0] - 0.7, T.y[-1] + 0.9, 0.23)
    X, Y = np.meshgrid(xs, ys)
    s = T.sample(X.ravel(), Y.ravel())
    g = T.sample_grid(xs, ys, (0, 1, 2, 3))
    assert g.shape == (4, len(ys), len(xs))
    for q, k in enumerate((0, 3, 4, 5)):          # h, μ_px, k, f_r
        assert np.array_equal(g[q].ravel(), s[k])


BAD = [
    ({"name": "x", "colour": 1}, "colour: unknown key"),
    ({"name": "x", "resolution": 0.01}, "resolution"),
    ({"name": "x", "resolution": 2.0}, "resolution"),
    ({"name": "x", "base": "ice"}, "base"),
    ({"name": "x", "length": "long"}, "length"),
    ({"name": "x", "roughness": 1}, "roughness"),
    ({"base": "soil"}, "name"),
    ({"name": "x", "segment": [{"x0": 5.0, "x1": 5.0}]}, "segment[0]: x1 must be greater than x0"),
    ({"name": "x", "segment": [{"x0": 1.0, "x1": 5.0, "mu_px": 0.0}]}, "segment[0].mu_px"),
    ({"name": "x", "segment": [{"x0": 1.0, "x1": 5.0, "mu_px": 2.5}]}, "segment[0].mu_px"),
    ({"name": "x", "segment": [{"x0": 1.0, "x1": 5.0, "k": -1.0}]}, "segment[0].k"),
    ({"name": "x", "segment": [{"x0": 1.0, "x1": 5.0, "f_r": 0.6}]}, "segment[0].f_r"),
    ({"name": "x", "segment": [{"x0": 1.0, "x1": 5.0, "track": "middle"}]}, "segment[0].track"),
    ({"name": "x", "segment": [{"x0": 1.0, "x1": 5.0, "mu": 0.3}]}, "segment[0].mu: unknown key"),
]


@pytest.mark.parametrize("data,field", BAD)
def test_every_scenario_error_names_its_field(data, field):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(data)
    msg = str(e.value)
    assert field in msg and "\n" not in msg


def test_scenario_file_errors(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\nresolution = 0.001\n')
    with pytest.raises(ScenarioError, match=r"bad.toml: resolution: .*0.02"):
        load_scenario(p)
    p.write_text("name = = 1\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    p.write_text('name = "ok"\nbase = "meadow"\nlength = 100\n[[segment]]\nx0 = 1\nx1 = 2\nmu_px = 0.3\n')
    sc = load_scenario(p)
    assert sc.length == 100.0 and sc.segment[0].mu_px == 0.3


def test_the_terrain_queries_match_the_numpy_oracle():
    """Terrain.sample (hemob_mj.physics.terrain's own query, plain Python) against the numpy
    formulas of tests/oracle.py, on the course, off its edges and on nodes; shapes as the
    points'."""
    import oracle
    T = Terrain(preset_scenario("meadow", seed=4))
    rng = np.random.default_rng(0)
    px = np.concatenate([rng.uniform(T.x[0] - 5, T.x[-1] + 5, 2000), T.x[:50]])
    py = np.concatenate([rng.uniform(T.y[0] - 2, T.y[-1] + 2, 2000), np.full(50, T.y[3])])
    got, ref = np.array(T.sample(px, py)), oracle.terrain_sample(T, px, py)
    scale = np.array([np.ptp(T.height) + 1.0, 10.0, 10.0, 1.0, np.max(T.k), 1.0])[:, None]
    assert np.all(np.abs(got - ref) <= 1e-12 * scale)
    assert np.array(T.sample(px.reshape(41, -1), py.reshape(41, -1))).shape == (6, 41, 50)
