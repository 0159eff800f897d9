"""Soils set by ``[[patch]]`` (docs/reference/files.md, [soil]): the patch's soil written into the terrain's
maps at its nodes, the engine's soil stage finding it under a wheel, Eq. 15 ground untouched
around it, and a bad soil name refused naming ``patch[i].soil``."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import flat, simulate

from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.soil_catalog import SOILS
from hemob_mj.physics.terrain import ScenarioError, Terrain, patch_soils_of, scenario_from_dict, soils_of

V = load_vehicle()
R, B = V.wheel.tire_radius, V.wheel.tire_width
P_T = V.wheel.inflation_pressure + V.wheel.carcass_pressure
SAND = {"shape": "rectangle", "x0": 20.0, "x1": 32.0, "y0": 0.0, "y1": 3.0, "soil": "lete-sand"}   # left track
DUNE = {"shape": "circle", "x": 26.0, "y": -0.9, "r": 3.0, "soil": "dry-sand"}                       # right track
LEFT = np.array([True, False, True, False])


def test_a_patch_writes_its_soil_at_the_nodes_inside_it_and_eq15_patches_keep_four_maps():
    sc = scenario_from_dict(flat("soil", patch=[SAND, {**DUNE, "soil": None, "mu_px": 0.3}, DUNE]))
    T = Terrain(sc, track=V.geometry.track)
    X, Y = np.meshgrid(T.x, T.y)
    want = np.full(X.shape, -1.0)
    want[sc.patch[0].inside(X, Y)] = 0.0          # the first patch setting a soil
    want[sc.patch[2].inside(X, Y)] = 1.0          # the second (the μ_px patch between sets none)
    assert np.array_equal(T.soil_patch, want) and T._maps.shape[0] == 5
    assert np.array_equal(T._maps[4], want.ravel())
    assert patch_soils_of(sc, B) == [SOILS["lete-sand"], SOILS["dry-sand"]]
    assert soils_of(sc, B) == (None, [])
    # patches without a soil: the four maps of old (h, μ_px, k, f_r), nothing more
    plain = Terrain(scenario_from_dict(flat("soil", patch=[{**DUNE, "soil": None, "mu_px": 0.3}])))
    assert plain.soil_patch is None and plain._maps.shape[0] == 4


def test_a_vehicle_driving_into_sand_patches_sinks_only_inside_them():
    sim, res = simulate("conventional", flat("soil", patch=[SAND, DUNE]), duration=12.0, speed=4.0)
    h = res.history
    assert res.diverged is None and h["x"][-1] > 32.0 + sim.v.geometry.wheelbase + 1.0   # all wheels through
    x_w = h["x"][:, None] + np.array([1, 1, -1, -1]) * sim.v.geometry.wheelbase / 2 * np.cos(h["pitch"])[:, None]
    y_w = h["y"][:, None] + np.where(LEFT, 1, -1) * sim.v.geometry.track / 2
    z, frc, fr, mu = h["w_sinkage"], h["w_f_rc"], h["w_f_r"], h["w_mu_px"]
    # the patches' bounds along each wheel's path, ± a contact length (the wheel's arc in the
    # soil at the deepest sinkage seen) and half a terrain cell (the node nearest to the wheel
    # centre decides)
    l = R * math.acos(1 - float(z.max()) / R)
    margin = l + 0.5 * sim.terrain.dx
    assert 0.05 < l < 0.5
    half = np.sqrt(np.maximum(DUNE["r"] ** 2 - (y_w - DUNE["y"]) ** 2, 0.0))
    lo = np.where(LEFT, SAND["x0"], DUNE["x"] - half)
    hi = np.where(LEFT, SAND["x1"], DUNE["x"] + half)
    inside = (x_w > lo + margin) & (x_w < hi - margin)
    outside = (x_w < lo - margin) | (x_w > hi + margin)
    for i in range(4):
        assert inside[:, i].sum() > 100 and outside[:, i].sum() > 100
        out, on = outside[:, i], inside[:, i]
        # Eq. 15 ground around the patches: no sinkage, no compaction resistance, the base's values
        assert np.all(z[out, i] == 0.0) and np.all(frc[out, i] == 0.0)
        assert np.all(fr[out, i] == 0.12) and np.all(mu[out, i] == 0.55)
        # inside, the soil's law: μ_px is its peak thrust over R_z, not the base's
        assert np.all(mu[on, i] != 0.55) and np.all(z[on, i] >= 0.0) and np.all(frc[on, i] >= 0.0)
        if i < 2:      # the front wheels sink into fresh sand all the way through a patch
            # (save where the left track meets the dune overlapping the sand: the wheel rolls
            # from LETE sand onto the looser dry sand over its contact length (physics/soil.ramp),
            # meanwhile compacting fresh soil only to the depth its front reaches)
            into_dune = LEFT[i] & (np.abs(x_w[:, i] - (DUNE["x"] - half[:, i])) < margin)
            assert np.all(z[on, i] > 0.003) and np.all(frc[on & ~into_dune, i] > 50.0)
        else:          # the rear wheels run in the front wheels' ruts (multi-pass)
            assert frc[on, i].mean() < frc[inside[:, i - 2], i - 2].mean()
    # each patch's own soil: the looser dry sand sinks the right wheel deeper than LETE sand the left
    assert z[inside[:, 1], 1].mean() > z[inside[:, 0], 0].mean()


def test_a_patch_soil_on_a_soil_course_replaces_the_courses_inside_it():
    course = {"law": "bekker-wong", "preset": "lete-sand"}
    patch = {**SAND, "y0": -3.0, "soil": "heavy-clay"}
    sim, res = simulate("conventional", flat("soil", soil=course, patch=[patch]), duration=8.0, speed=4.0)
    h = res.history
    x_f = h["x"] + sim.v.geometry.wheelbase / 2
    z = h["w_sinkage"][:, 0]
    sand = (x_f > 10.0) & (x_f < patch["x0"] - 0.5)
    clay = (x_f > patch["x0"] + 0.5) & (x_f < patch["x1"] - 0.5)
    assert sand.sum() > 50 and clay.sum() > 50
    # heavy clay (n = 0.13, k_φ 1.56 MN/m^(n+2)) holds the wheel far higher than LETE sand
    assert np.all(z[sand] > 0.005) and np.all(z[clay] < 0.3 * z[sand].mean())


def test_bad_patch_soils_are_refused_naming_the_key():
    # (the CLI's exit 2 on an unknown one: tests/test_soil_runs.py's bad-soil cases)
    for soil, what in (("quicksand", "unknown soil 'quicksand'"), ("", "at least 1 character")):
        with pytest.raises(ScenarioError, match=rf"patch\[1\]\.soil: .*{what}"):
            scenario_from_dict(flat("soil", patch=[DUNE, {**SAND, "soil": soil}]))


def test_too_many_soil_patches_are_refused_naming_the_patch():
    from hemob_mj.physics.soil_law import MAX_SOIL_SEGMENTS
    many = [{**SAND, "x0": 1.0 + i, "x1": 1.5 + i} for i in range(MAX_SOIL_SEGMENTS + 1)]
    with pytest.raises(ScenarioError, match=rf"patch\[{MAX_SOIL_SEGMENTS}\]\.soil: at most"):
        scenario_from_dict(flat("soil", patch=many))
