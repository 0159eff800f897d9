"""``field = "2d"`` on a moving window (docs/terrain.md, issue 20): the 2D random fields defined
node by node over the plane's lattice (terrain_fields.PointwiseField: white noise fixed at each
node, convolved with the covariance's square-root kernel; drops a Poisson process drawn tile by
tile), so that any window draws its own block: the preset's statistics, the same values where
windows overlap, and a windowed run that is the run over the same field held whole."""
from __future__ import annotations

import math

import numpy as np
import pytest

import hemob_mj.engine.runner as R
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.terrain import PRESETS, Terrain, scenario_from_dict
from hemob_mj.physics.terrain_fields import PointwiseField, drop_discs_pointwise

V = load_vehicle()


def _sc(**kw):
    return scenario_from_dict({"name": "w2d", "base": "soil", "field": "2d", "length": 100.0, "seed": 4, **kw})


def _rel_se_of_variance(area: float, int_c2: float) -> float:
    """The relative standard error of a Gaussian field's sample variance over ``area``:
    √(2·∫C²dA / A), C the correlation (the variance of the mean of h² over A; A/∫C²dA is
    the number of independent correlation areas it holds)."""
    return math.sqrt(2.0 * int_c2 / area)


def _correlations(f, lag):
    v = np.mean(f * f)
    return (np.mean(f[:, :-lag] * f[:, lag:]) / v, np.mean(f[:-lag] * f[lag:]) / v,
            np.mean(f[:-lag, :-lag] * f[lag:, lag:]) / v)


def test_the_windowed_height_field_has_the_presets_rms_and_correlation():
    """A 200 m × 40 m window of soil's heights: RMS 0.03 m and the smooth profile's
    correlation (1 + 2r/ℓ)·exp(−2r/ℓ), ℓ = 1.5 m, along x, y and the diagonal (isotropic).
    ∫C²dA = (9/16)·πℓ² for this C: over 8000 m², 2000 independent areas, the variance's
    relative standard error is 3.2 % (the RMS's 1.6 %), a correlation's about as much; the
    bounds are four of them."""
    pr = PRESETS["soil"]
    T = Terrain(_sc(length=300.0, width=40.0, variation=False, window=[200.0, 40.0]))
    W = T.window_maps(150.0, 0.0)
    assert W.height.shape == (401, 2001)
    se = _rel_se_of_variance(200.0 * 40.0, 9 / 16 * math.pi * pr.height_corr_length ** 2)
    assert 0.03 < se < 0.035
    h, ell = W.height, pr.height_corr_length
    # the mean's standard error is σ·√(∫C dA / A), ∫C dA = (3/2)·πℓ² for this C
    assert abs(h.mean()) < 4 * pr.height_rms * math.sqrt(1.5 * math.pi * ell ** 2 / (200.0 * 40.0))
    assert h.std() == pytest.approx(pr.height_rms, rel=4 * se / 2)
    for lag_m in (0.5 * ell, ell, 2 * ell):
        lag = round(lag_m / T.dx)
        want = (1 + 2 * lag_m / ell) * math.exp(-2 * lag_m / ell)
        cx, cy, _ = _correlations(h - h.mean(), lag)
        assert cx == pytest.approx(want, abs=4 * se) and cy == pytest.approx(want, abs=4 * se), lag_m
        r = lag_m * math.sqrt(2)
        assert _correlations(h - h.mean(), lag)[2] == pytest.approx((1 + 2 * r / ell) * math.exp(-2 * r / ell),
                                                                    abs=4 * se)


def test_the_pointwise_exponential_field_is_the_ou_profiles_in_two_dimensions():
    """μ_px's field: correlation exp(−r/ℓ) in every direction, RMS σ = 0.07, ℓ = 4 m, over a
    400 m × 100 m block at 0.2 m. ∫C²dA = πℓ²/2: 800 independent areas, the variance's
    relative standard error 3.5 %; the bounds are four of them."""
    ss = np.random.SeedSequence(11)
    F = PointwiseField(ss, 0.2, 0.2, 0.07, 4.0, smooth=False)
    f = F.block(-1000, 300, 2000, 500)
    se = _rel_se_of_variance(400.0 * 100.0, math.pi * 16.0 / 2)
    assert f.std() == pytest.approx(0.07, rel=4 * se / 2)
    for lag in (10, 20, 40):
        cx, cy, cd = _correlations(f - f.mean(), lag)
        want = math.exp(-lag * 0.2 / 4.0)
        assert cx == pytest.approx(want, abs=4 * se) and cy == pytest.approx(want, abs=4 * se), lag
        assert cd == pytest.approx(math.exp(-lag * 0.2 * math.sqrt(2) / 4.0), abs=4 * se), lag
    # the kernel holds the variance whole: σ² at every node, by construction
    assert np.sum(F.kernel ** 2) == pytest.approx(1.0, rel=1e-12)


def test_overlapping_windows_agree_and_the_field_is_its_seeds():
    """Two windows about different points hold the same heights, μ_px and f_r (drops
    included) at the nodes both hold: a field defined node by node, each window's values
    computed on their own (an FFT convolution's rounding: 1e-12 of the values)."""
    sc = _sc(length=200.0, width=60.0, window=[40.0, 40.0])
    T = Terrain(sc)
    A, B = T.window_maps(60.0, -5.0), T.window_maps(81.3, 7.9)
    i, j = int(np.searchsorted(A.x, B.x[0] - 1e-9)), int(np.searchsorted(A.y, B.y[0] - 1e-9))
    assert i > 50 and j > 50 and np.array_equal(A.x[i:], B.x[:len(A.x) - i])
    ov_a, ov_b = (slice(j, None), slice(i, None)), (slice(0, len(A.y) - j), slice(0, len(A.x) - i))
    for key in ("height", "mu", "fr", "k"):
        a, b = getattr(A, key)[ov_a], getattr(B, key)[ov_b]
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max(), key
    pr = PRESETS["soil"]
    drops = A.mu < pr.mu_mean + pr.drop_depth + 4 * pr.mu_sigma           # μ_px 0.30 lower in a drop
    assert drops.any() and not drops.all()
    # the same seed, the same windows, bit for bit; another seed, another field
    C = Terrain(sc).window_maps(60.0, -5.0)
    assert np.array_equal(A.height, C.height) and np.array_equal(A.mu, C.mu)
    D = Terrain(_sc(length=200.0, width=60.0, window=[40.0, 40.0], seed=5)).window_maps(60.0, -5.0)
    assert not np.allclose(A.height, D.height)
    # segments set their values on a window's 2D field as on a whole grid's
    S = Terrain(_sc(length=200.0, width=60.0, window=[40.0, 40.0],
                    segment=[{"x0": 50.0, "x1": 60.0, "track": "left", "mu_px": 0.2}])).window_maps(60.0, -5.0)
    sel = (S.x >= 50.0) & (S.x < 60.0)
    assert np.all(S.mu[np.ix_(S.y >= 0.0, sel)] == 0.2) and np.array_equal(S.mu[S.y < 0.0], A.mu[A.y < 0.0])


def test_a_window_of_a_2d_field_runs_as_the_same_field_held_whole():
    """A run over a soil 2D field (heights and μ_px) in a 20 m window, moved as it drives, is
    the run over the same pointwise field in one window holding the whole grid (it never
    moves), within 1e-9 of each signal's range, as for the tracks' windows
    (tests/test_window.py); the grid held whole keeps the FFT field (another realization).
    On the default engine (the plugin)."""
    out = []
    for window in ([100.0, 20.0], [20.0, 20.0]):
        T = Terrain(_sc(window=window), track=V.geometry.track)
        sim = R.make_simulation("auto", V, T, "conventional", Protocol("speed", 6.0))
        assert sim.engine == "plugin"
        x0 = sim.terrain.x[0]
        out.append(R.run(V, T, "conventional", Protocol("speed", 6.0), 12.0, sim=sim))
        moved = sim.terrain.x[0] - x0
        assert (moved > 30.0) if window[0] == 20.0 else (moved == 0.0 and T.nx == 1001), (window, moved)
    a, b = out
    assert a.summary["distance"] > 50.0 and np.ptp(a.history["w_r_z"][:, 0]) > 500.0   # it felt the ground
    assert len(a.history["t"]) == len(b.history["t"])
    for key in ("x", "y", "z", "v_x", "pitch", "roll", "w_r_z", "w_mu_px"):
        ha, hb = np.asarray(a.history[key]), np.asarray(b.history[key])
        assert np.abs(ha - hb).max() <= 1e-9 * (np.ptp(ha) + 1e-3), key
    whole = Terrain(_sc(), track=V.geometry.track)
    held = Terrain(_sc(window=[100.0, 20.0]), track=V.geometry.track)
    assert whole.window is None and whole.height.shape == held.height.shape
    assert not np.allclose(whole.height, held.height)


def test_the_windowed_drops_cover_what_their_poisson_process_covers():
    """Drops on a window: discs of diameters U(0.5, 3) m at λ = 6/100/1.75 m⁻² (a line meets 6
    per 100 m) cover 1 − exp(−λ·E[πD²/4]) of the ground (a Boolean model), 9.2 % on soil,
    whatever the tiles the discs were drawn in. Over 200 m × 40 m (about 270 discs) the
    covered share's relative standard error is √(E[a²]/(λ·A·E[a]²)) = 7.4 %; four of them."""
    pr = PRESETS["soil"]
    lo, hi = pr.drop_length
    lam = pr.drops_per_100m / 100.0 / (0.5 * (lo + hi))
    e_d2, e_d4 = (hi ** 3 - lo ** 3) / (3 * (hi - lo)), (hi ** 5 - lo ** 5) / (5 * (hi - lo))
    e_a, e_a2 = math.pi / 4 * e_d2, (math.pi / 4) ** 2 * e_d4
    want = 1.0 - math.exp(-lam * e_a)
    se = math.sqrt(e_a2 / (lam * 200.0 * 40.0 * e_a ** 2))
    assert want == pytest.approx(0.092, abs=0.001) and se == pytest.approx(0.074, abs=0.001)
    T = Terrain(_sc(length=300.0, width=40.0, roughness=False, window=[200.0, 40.0]))
    W = T.window_maps(150.0, 0.0)
    drops = drop_discs_pointwise(T._fields["drops"], W.x, W.y, pr.drops_per_100m, pr.drop_length)
    assert np.mean(drops) == pytest.approx(want, rel=4 * se)
    # and they are the window's drops: inside one μ_px is the smooth field less 0.30 and f_r
    # 30 % up on what that field gives (docs/reference/model.md, terrain), outside both are the field's
    inside = drops > 0.5

    def fr_of(mu_s):
        return pr.f_r * (1.0 - 0.5 * (np.clip(mu_s, 0.05, 1.2) - pr.mu_mean) / pr.mu_mean)
    sel = inside & (W.mu > 0.05)
    assert sel.sum() > 0.9 * inside.sum()
    assert np.allclose(W.fr[sel], 1.3 * fr_of(W.mu[sel] - pr.drop_depth), rtol=1e-12)
    assert np.allclose(W.fr[~inside], fr_of(W.mu[~inside]), rtol=1e-12)
