"""hemob area's [classes] with Bekker–Wong soils (docs/area-maps.md: a class is a terrain preset,
a named soil or values, as [terrain.classes]): the soil reaches the design and direct runs'
wheels, and a bad soil exits 2 naming the spec's field, before anything runs."""
from __future__ import annotations

import numpy as np
import pytest

from hemob_mj.apps.cli import main

pytest.importorskip("rasterio")

BASIC = 'name = "t"\ndem = "dem.npy"\ncell = 10.0\n[units]\nsize = 100.0\nheadings = 4\n'


def _area(tmp_path, classes: str):
    """A 800 m × 600 m plane rising 0.1 eastwards, class 1 west of x = 400 m, class 7 east."""
    x = np.arange(80) * 10.0
    z = 100.0 + 0.1 * np.meshgrid(x, np.arange(60))[0]
    np.save(tmp_path / "dem.npy", z)
    cls = np.ones(z.shape, dtype=np.int16)
    cls[:, 40:] = 7
    np.save(tmp_path / "lc.npy", cls)
    p = tmp_path / "spec.toml"
    p.write_text(BASIC + f'[classes]\nraster = "lc.npy"\nmap = {classes}\n')
    return p


def test_a_class_may_name_a_soil_or_give_its_bekker_values(tmp_path):
    from hemob_mj.apps.area import class_table, cut_units, load_area_spec
    from hemob_mj.physics.soil_catalog import SOILS
    s = SOILS["lete-sand"]
    p = _area(tmp_path, '{ 1 = "meadow", 7 = "lete-sand" }')
    sp = load_area_spec(p)
    assert class_table(sp, cut_units(sp, sp.load_dem())) == {1: {"base": "meadow"},
                                                              7: {"base": "soil", "soil": "lete-sand"}}
    vals = ", ".join(f"{k} = {getattr(s, k)!r}" for k in ("n", "k_c", "k_phi", "c", "phi", "K"))
    p = _area(tmp_path, f'{{ 1 = "meadow", 7 = {{ {vals} }} }}')
    sp = load_area_spec(p)
    assert class_table(sp, cut_units(sp, sp.load_dem()))[7]["k_phi"] == s.k_phi


@pytest.mark.parametrize("entry, field, says", [
    ('"quicksand"', "classes.map.7", "is not a terrain preset"),
    ('{ soil = "quicksand" }', "classes.map.7.soil", "unknown soil"),
    ('{ soil = "lete-sand", n = -0.2 }', "classes.map.7.n", "greater than 0"),
    ('{ soil = "lete-sand", phi = 75.0 }', "classes.map.7.phi", "less than 60"),
    ('{ n = 0.8, k_c = 100.0 }', "classes.map.7.k_phi", "required without a named soil"),
    ('{ soil = "lete-sand", mu_px = 0.3 }', "classes.map.7.mu_px", "not both"),
])
def test_a_bad_class_soil_exits_2_naming_the_field(tmp_path, capsys, entry, field, says):
    p = _area(tmp_path, f'{{ 1 = "meadow", 7 = {entry} }}')
    out = tmp_path / "o"
    assert main(["area", str(p), "--check", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"spec.toml: {field}" in err and says in err and "Traceback" not in err, err
    assert not out.exists()


def test_a_soil_class_sinks_the_design_runs_wheels_and_a_preset_class_does_not():
    """The design scenario of each class, driven 2 s: on the LETE sand class the wheels sink
    (Bekker's z > 0 under the wheel's load) and meet compaction resistance, the rear wheels in
    the front ones' ruts no more than those (multi-pass); on the meadow class the law is
    Eq. 15 (no sinkage, no f_rc)."""
    from hemob_mj.apps.area import AreaSpec, design_scenario
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    v = load_vehicle()
    spec = AreaSpec.__new__(AreaSpec)
    spec.goal, spec.speed = 10.0, 3.0
    out = {}
    for name, cls in (("sand", {"base": "soil", "soil": "lete-sand"}), ("meadow", {"base": "meadow"})):
        T = Terrain(scenario_from_dict(design_scenario(spec, cls, 0.0, 0.0)), track=v.geometry.track)
        h = run(v, T, "non-optimized", Protocol("speed", 3.0), 2.0).history
        out[name] = (h["w_sinkage"][-1], h["w_f_rc"][-1])
    z, frc = out["sand"]
    assert np.all(z[:2] > 1e-3) and np.all(frc[:2] > 10.0)
    assert np.all(z[2:] <= z[:2]) and np.all(frc[2:] <= frc[:2])
    assert np.all(out["meadow"][0] == 0.0) and np.all(out["meadow"][1] == 0.0)


def test_the_quasi_static_comparison_leaves_a_soil_class_out(tmp_path):
    """report.md's comparison with the quasi-static limits (Eq. 15's μ_px and f_r): a unit of
    a Bekker–Wong soil class has no such limit, so it is neither hatched nor counted, and the
    report says so; the preset class's units are compared as before."""
    from types import SimpleNamespace

    from hemob_mj.apps.area import cut_units, load_area_spec
    from hemob_mj.apps.area_report import quasi_static, quasi_static_lines
    sp = load_area_spec(_area(tmp_path, '{ 1 = "meadow", 7 = "lete-sand" }'))
    units = cut_units(sp, sp.load_dem())
    lims, below = quasi_static(sp, units)["conventional"]
    assert set(lims) == {1} and not below[units.cls == 7].any()
    maps = SimpleNamespace(p={d: np.where(units.cls == 1, 1.0, 0.0) for d in sp.drivelines})
    text = "\n".join(quasi_static_lines(sp, units, maps))
    n_meadow = int((units.valid & (units.cls == 1)).sum())
    assert "soil classes (Bekker–Wong or cone-index) are left out" in text
    row = next(ln for ln in text.splitlines() if ln.startswith("| conventional |"))
    assert row.split(" | ")[3] == str(n_meadow)        # the runs' go units: the meadow ones only


def test_example_never_overwrites_a_spec(tmp_path, capsys):
    """hemob area --example DIR writes the sample; a second call on the same folder (whose
    area.toml a user may have edited) exits 2 naming --example and leaves it as it was; a
    SPEC beside --example is refused rather than ignored."""
    d = tmp_path / "ex"
    assert main(["area", "--example", str(d), "--quiet"]) == 0
    (d / "area.toml").write_text((d / "area.toml").read_text() + "# edited\n")
    assert main(["area", "--example", str(d), "--quiet"]) == 2
    assert "--example:" in capsys.readouterr().err and (d / "area.toml").read_text().endswith("# edited\n")
    assert main(["area", str(d / "area.toml"), "--example", str(tmp_path / "other")]) == 2
    assert "not both" in capsys.readouterr().err and not (tmp_path / "other").exists()


def test_the_report_has_a_row_per_class_with_its_ground(tmp_path):
    """report.md's "By class" table: each class of the raster with its ground in words (a
    preset, a Bekker–Wong soil), its units and each driveline's share at P(go) ≥ 90 %."""
    from types import SimpleNamespace

    from hemob_mj.apps.area import cut_units, load_area_spec
    from hemob_mj.apps.area_report import class_lines
    sp = load_area_spec(_area(tmp_path, '{ 1 = "meadow", 7 = { soil = "lete-sand", phi = 30.0 } }'))
    units = cut_units(sp, sp.load_dem())
    maps = SimpleNamespace(p={d: np.where(units.cls == 1, 1.0, 0.25) for d in sp.drivelines})
    text = "\n".join(class_lines(sp, units, maps))
    n1, n7 = (int((units.valid & (units.cls == c)).sum()) for c in (1, 7))
    assert f"| 1 | `meadow` | {n1} | 100.0% / 1.000 |" in text
    assert f"| 7 | Bekker–Wong lete-sand (phi 30) | {n7} | 0.0% / 0.250 |" in text


@pytest.mark.parametrize("entry", [
    '"quicksand"', '{ soil = "quicksand" }', '{ soil = "lete-sand", n = -0.2 }',
    '{ soil = "lete-sand", mu_px = 0.3 }', '{ mu_px = 2.5 }', '{ k = 0.0 }',
    '{ f_r = "a" }', '{ kc = 1.0 }'])
def test_a_bad_class_is_refused_as_a_scenarios_class_is_on_the_specs_field(tmp_path, entry):
    """hemob area checks a class entry with the scenario's [terrain.classes] checks: the
    same message, naming the spec's `classes.map.7[.KEY]`."""
    import tomllib

    from hemob_mj.apps.area import AreaSpecError, load_area_spec
    from hemob_mj.inputs.classes import ClassesTable
    from hemob_mj.physics.soil_catalog import SOILS
    from hemob_mj.physics.terrain import PRESETS
    with pytest.raises(ValueError) as scenario:
        ClassesTable(raster="lc.npy", map={"7": tomllib.loads(f"v = {entry}")["v"]}).rows(PRESETS, SOILS)
    with pytest.raises(AreaSpecError) as area:
        load_area_spec(_area(tmp_path, f'{{ 1 = "meadow", 7 = {entry} }}'))
    assert str(area.value) == "spec.toml: " + str(scenario.value).removeprefix("terrain.")


def test_a_class_k_is_any_positive_value_as_a_scenarios(tmp_path):
    """k's range is a scenario class's and a segment's, > 0 (docs/reference/files.md)."""
    from hemob_mj.apps.area import load_area_spec
    sp = load_area_spec(_area(tmp_path, '{ 1 = "meadow", 7 = { mu_px = 0.3, k = 5000.0 } }'))
    assert sp.classes["map"][7] == {"base": "soil", "mu_px": 0.3, "k": 5000.0}


def test_a_class_may_give_a_cone_index_and_its_design_run_takes_the_cone_index_law(tmp_path, capsys):
    """A class of { ci = … } (docs/cone-index.md) reaches the design scenario as a cone-index
    segment (the plugin's law there: each wheel's Bn in the summary); Bekker keys beside it make
    a class of both laws, whose Bekker–Wong soil must be whole: a lone n exits 2 naming the
    first value missing."""
    from hemob_mj.apps.area import AreaSpec, class_table, cut_units, design_scenario, load_area_spec
    from hemob_mj.apps.area_report import class_name
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    sp = load_area_spec(_area(tmp_path, '{ 1 = "meadow", 7 = { rci = 400.0 } }'))
    cls = class_table(sp, cut_units(sp, sp.load_dem()))[7]
    assert cls == {"base": "soil", "rci": 400.0} and class_name(cls) == "cone-index RCI 400 kPa (fine-grained)"
    v = load_vehicle()
    spec = AreaSpec.__new__(AreaSpec)
    spec.goal, spec.speed = 10.0, 3.0
    T = Terrain(scenario_from_dict(design_scenario(spec, cls, 0.0, 0.0)), track=v.geometry.track)
    res = run(v, T, "non-optimized", Protocol("speed", 3.0), 2.0)
    assert res.summary["engine"] == "plugin" and all(b is not None and b > 5.0 for b in res.summary["bn"])
    p = _area(tmp_path, '{ 1 = "meadow", 7 = { ci = 400.0, n = 0.5 } }')
    assert main(["area", str(p), "--check", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "spec.toml: classes.map.7.k_c: required without a named soil" in err and "under each law" in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
