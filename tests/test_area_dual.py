"""hemob area's class of both soil laws (docs/area-maps.md, "A class under both laws"): a class that
gives a Bekker–Wong soil and a cone index runs each unit under each law, its design (and direct)
runs once per law with their own keys; units.csv's p_go_bekker_wong and p_go_cone_index are what a
class of that soil alone gives, bit for bit (the same runs), p_go the cone-index law's; report.md
sets NRMM's verdict beside each law and lists the units where the two laws differ. A scenario
file's [terrain.classes] still refuses a class of both (one law per place)."""
from __future__ import annotations

import csv
import hashlib
import json

import numpy as np
import pytest

from hemob_mj.apps.cli import main

pytest.importorskip("rasterio")

DUAL = '{ soil = "lete-sand", ci = 300.0 }'
BEKKER = '"lete-sand"'
CONE = "{ ci = 300.0 }"


def _spec(tmp_path, seven: str, name: str = "spec", extra: str = "", method: str = "surface"):
    """A 800 m × 600 m plane rising 0.1 eastwards in units of 100 m, 2 headings, 2 seeds; class 1
    (west of 400 m) meadow, class 7 (east) ``seven``."""
    from hemob_mj.apps.area import load_area_spec
    x = np.arange(80) * 10.0
    np.save(tmp_path / "dem.npy", 100.0 + 0.1 * np.meshgrid(x, np.arange(60))[0])
    cls = np.ones((60, 80), dtype=np.int16)
    cls[:, 40:] = 7
    np.save(tmp_path / "lc.npy", cls)
    p = tmp_path / f"{name}.toml"
    p.write_text('name = "t"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["conventional", "optimized"]\n' + extra
                 + '[units]\nsize = 100.0\nheadings = 2\n'
                 + f'[runs]\nseeds = 2\nmethod = "{method}"\n' + ('validate = 0\n' if method == "surface" else "")
                 + f'[classes]\nraster = "lc.npy"\nmap = {{ 1 = "meadow", 7 = {seven} }}\n')
    return p, load_area_spec(p)


def test_a_class_may_give_a_bekker_soil_and_a_cone_index_and_each_half_is_the_single_laws_class(tmp_path):
    from hemob_mj.apps.area import class_laws, class_runs, class_table, cut_units
    from hemob_mj.apps.area_report import class_name
    _, dual = _spec(tmp_path, DUAL, "d")
    _, bw = _spec(tmp_path, BEKKER, "b")
    _, cone = _spec(tmp_path, CONE, "c")
    cls = class_table(dual, cut_units(dual, dual.load_dem()))[7]
    assert cls == {"base": "soil", "soil": "lete-sand", "ci": 300.0}
    assert class_laws(cls) == ("cone-index", "bekker-wong")
    assert class_laws(bw.classes["map"][7]) == ("bekker-wong",)
    assert class_laws(cone.classes["map"][7]) == ("cone-index",)
    assert class_laws({"base": "meadow"}) == () and class_runs({"base": "meadow"}) == [(None, {"base": "meadow"})]
    # each law's ground is the class of that soil alone, the cone-index law's first
    assert class_runs(cls) == [("cone-index", cone.classes["map"][7]), ("bekker-wong", bw.classes["map"][7])]
    assert class_name(cls) == "Bekker–Wong lete-sand / cone-index CI 300 kPa (fine-grained), under each law"
    assert dual.fingerprint() not in (bw.fingerprint(), cone.fingerprint())


@pytest.mark.parametrize("entry, field, says", [
    ('{ soil = "lete-sand", ci = 300.0, mu_px = 0.3 }', "classes.map.7.mu_px", "not both"),
    ('{ soil = "lete-sand", ci = 300.0, rci = 200.0 }', "classes.map.7.rci", "give ci or rci, not both"),
    ('{ soil = "lete-sand", ci = -3.0 }', "classes.map.7.ci", "greater than 0"),
    ('{ n = 0.8, ci = 300.0 }', "classes.map.7.k_c", "required without a named soil"),
    ('{ soil = "lete-sand", soil_type = "fine" }', "classes.map.7.ci", "required by the cone-index law"),
    ('{ soil = "lete-sand", rci = 300.0, soil_type = "coarse" }', "classes.map.7.soil_type", "not supported yet"),
    ('{ soil = "quicksand", ci = 300.0 }', "classes.map.7.soil", "unknown soil"),
])
def test_a_bad_class_of_both_laws_exits_2_in_one_line_naming_the_field(tmp_path, capsys, entry, field, says):
    p, _ = _spec(tmp_path, CONE)
    p.write_text(p.read_text().replace(f"7 = {CONE}", f"7 = {entry}"))
    out = tmp_path / "o"
    assert main(["area", str(p), "--check", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"spec.toml: {field}: ") and says in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err and not out.exists()


def test_a_scenario_files_class_of_both_laws_is_still_refused_naming_its_key(tmp_path, capsys):
    """A single run has one law per place: a [terrain.classes] class with a soil and ci exits 2 in
    one line naming the first Bekker–Wong key beside the cone index."""
    np.save(tmp_path / "dem.npy", np.zeros((5, 16)))
    np.save(tmp_path / "cls.npy", np.full((5, 16), 2, np.int64))
    f = tmp_path / "s.toml"
    f.write_text(f'name = "s"\nlength = 60.0\n[terrain]\ndem = "{tmp_path / "dem.npy"}"\ncell = 5.0\n'
                 f'origin = [5.0, 10.0]\n[terrain.classes]\nraster = "{tmp_path / "cls.npy"}"\n'
                 'map = { 2 = { soil = "lete-sand", ci = 300.0 } }\n')
    rc = main(["simulate", "--quiet", "--out", str(tmp_path / "o"), "--driveline", "conventional",
               "--terrain", str(f), "--duration", "1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "terrain.classes.map.2.soil: a Bekker–Wong key beside the cone-index law's ci/rci" in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def _tasks(sp):
    from hemob_mj.apps.area import cut_units, surface_tasks
    units = cut_units(sp, sp.load_dem())
    return units, surface_tasks(sp, units, sp.fingerprint())


def _same_runs(tasks):
    """Each run's scenario, driveline and seed (what decides its result), by (class, law, grade, side)."""
    return sorted((t["class"], t["grade"], t["side"], t["driveline"], t["seed"],
                   json.dumps(t["scenario"], sort_keys=True)) for t in tasks)


def test_the_design_of_a_class_of_both_laws_is_each_single_laws_design_with_keys_apart(tmp_path):
    _, dual = _spec(tmp_path, DUAL, "d")
    _, bw = _spec(tmp_path, BEKKER, "b")
    _, cone = _spec(tmp_path, CONE, "c")
    _, td = _tasks(dual)
    _, tb = _tasks(bw)
    _, tc = _tasks(cone)
    by = {law: [t for t in td if t["class"] == 7 and t["law"] == law] for law in ("cone-index", "bekker-wong")}
    assert by["cone-index"] and len(by["cone-index"]) == len(by["bekker-wong"])
    assert _same_runs(by["bekker-wong"]) == _same_runs([t for t in tb if t["class"] == 7])
    assert _same_runs(by["cone-index"]) == _same_runs([t for t in tc if t["class"] == 7])
    assert _same_runs([t for t in td if t["class"] == 1]) == _same_runs([t for t in tb if t["class"] == 1])
    assert all(t["law"] is None for t in td if t["class"] == 1)
    # a class of one law keeps the keys it had before classes of both laws (an earlier run's store
    # resumes): its key is the hash of (fingerprint, kind, class, grade, side, driveline, seed, scenario)
    for t in tb + [t for t in td if t["class"] == 1]:
        sp = bw if t in tb else dual
        doc = [sp.fingerprint(), "surface", t["class"], t["grade"], t["side"], t["driveline"], t["seed"], t["scenario"]]
        assert t["key"] == hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]
    # every run its own key: the two laws' runs of a design point are not one run to the store
    assert len({t["key"] for t in td}) == len(td) == len(tb) + len(by["cone-index"])
    segs = {json.dumps(t["scenario"]["segment"], sort_keys=True) for t in td if t["class"] == 7}
    assert len(segs) == 2 and all(("ci" in s) != ("lete-sand" in s) for s in segs)


def _fake_results(tasks):
    """A result per run that depends only on what decides a real run's (its scenario, driveline and
    seed), as a run does (the same inputs, the same result bit for bit): on a Bekker–Wong soil a
    no-go uphill, else a go but for some runs drawn by the inputs' hash; a no-go for traction,
    with each wheel's Bn where the run is on a cone-index soil."""
    out = {}
    for t in tasks:
        h = hashlib.sha256(json.dumps([t["scenario"], t["driveline"], t["seed"]], sort_keys=True).encode()).digest()
        soil = json.dumps(t["scenario"].get("segment") or t["scenario"].get("patch") or [])
        cone = "ci" in soil
        uphill = t.get("grade", t.get("heading") == 0) > 0        # a direct run's heading 0 climbs east
        go = h[0] % 7 != 0 and not ("lete-sand" in soil and uphill)
        out[t["key"]] = {"key": t["key"], "status": "ok", "go": go, "speed_made_good": 5.0 * go + h[1] / 255.0,
                         "summary": {"immobilized": not go, "no_go_cause": None if go else "traction",
                                     **({"bn": [20.0, 21.0, 22.0, 23.0]} if cone else {})}}
    return out


def _maps(sp, tasks, units, direct=()):
    from hemob_mj.apps.area_run import area_maps
    results = _fake_results(list(tasks) + list(direct))
    return area_maps(sp, units, list(tasks), list(direct), results, [])[0], results


def test_each_laws_column_is_the_single_laws_class_bit_for_bit_and_p_go_the_cone_index_laws(tmp_path):
    from hemob_mj.apps.area_report import write_units_csv
    _, dual = _spec(tmp_path, DUAL, "d")
    _, bw = _spec(tmp_path, BEKKER, "b")
    _, cone = _spec(tmp_path, CONE, "c")
    units, td = _tasks(dual)
    md, _ = _maps(dual, td, units)
    mb, _ = _maps(bw, _tasks(bw)[1], units)
    mc, _ = _maps(cone, _tasks(cone)[1], units)
    east, west = units.valid & (units.cls == 7), units.valid & (units.cls == 1)
    for d in dual.drivelines:
        assert np.array_equal(md.laws["bekker-wong"].p[d][east], mb.p[d][east])
        assert np.array_equal(md.laws["cone-index"].p[d][east], mc.p[d][east])
        assert np.array_equal(md.p[d], mc.p[d], equal_nan=True)       # p_go: the cone-index law's
        assert np.isnan(md.laws["bekker-wong"].p[d][west]).all() and np.isnan(md.laws["cone-index"].p[d][west]).all()
        # a class of one law has its own P(go) in that law's column
        assert np.array_equal(mb.laws["bekker-wong"].p[d][east], mb.p[d][east])
        assert np.isnan(mb.laws["cone-index"].p[d]).all()
    # not vacuous: here the laws differ on some unit
    assert any(not np.array_equal(mb.p[d][east], mc.p[d][east]) for d in dual.drivelines)
    dem = dual.load_dem()
    write_units_csv(dual, dem, units, md, tmp_path / "units.csv")
    rows = list(csv.DictReader(open(tmp_path / "units.csv", newline="")))
    ny, nx = units.shape
    for r in rows:
        j, i = int(r["row"]), int(r["col"])
        if r["class"] == "7":
            assert r["p_go_bekker_wong"] == f"{mb.p[r['driveline']][j, i]:.6g}"
            assert r["p_go_cone_index"] == r["p_go"] == f"{mc.p[r['driveline']][j, i]:.6g}"
        else:
            assert r["p_go_bekker_wong"] == r["p_go_cone_index"] == "" and r["p_go"] != ""


def test_direct_runs_of_a_class_of_both_laws_run_each_law_and_held_out_units_the_cone_index_laws(tmp_path):
    from hemob_mj.apps.area import cut_units
    from hemob_mj.apps.area_direct import direct_tasks
    _, dual = _spec(tmp_path, DUAL, "d", method="direct")
    _, bw = _spec(tmp_path, BEKKER, "b", method="direct")
    units = cut_units(dual, dual.load_dem())
    cells = [(0, 0), (0, units.shape[1] - 1)]          # a meadow unit, a unit of class 7
    td = direct_tasks(dual, units, dual.fingerprint(), cells)
    assert {(t["class"], t["law"]) for t in td} == {(1, None), (7, "cone-index"), (7, "bekker-wong")}
    assert len({t["key"] for t in td}) == len(td)
    tb = direct_tasks(bw, units, bw.fingerprint(), cells)
    assert _same_runs([dict(t, grade=t["heading"], side=0) for t in td if t["law"] != "cone-index"]) == \
        _same_runs([dict(t, grade=t["heading"], side=0) for t in tb])
    held = direct_tasks(dual, units, dual.fingerprint(), cells, "validate")
    assert {(t["class"], t["law"]) for t in held} == {(1, None), (7, "cone-index")}
    md, _ = _maps(dual, [], units, td)
    mb, _ = _maps(bw, [], units, tb)
    j, i = cells[1]
    for d in dual.drivelines:
        assert md.laws["bekker-wong"].p[d][j, i] == mb.p[d][j, i]


def test_the_report_gives_nrmms_agreement_under_each_law_and_where_the_laws_differ(tmp_path):
    from hemob_mj.apps.area_nrmm import agreement, class_bn, nrmm_units, report_lines, static_sinkage
    from hemob_mj.inputs.vehicle import load_vehicle
    _, dual = _spec(tmp_path, DUAL, "d")
    units, td = _tasks(dual)
    maps, results = _maps(dual, td, units)
    nu = nrmm_units(dual, units)
    east = units.valid & (units.cls == 7)
    assert all(g is True for g in nu.go[east])               # CI 300 kPa is over the vehicle's VCI_1
    bn = class_bn(td, results)
    assert bn == {7: pytest.approx(21.5, rel=1e-12)}
    text = "\n".join(report_lines(dual, units, maps, nu, bn))
    assert "### Under each soil law" in text
    for law, word in (("cone-index", "cone-index (Brixius)"), ("bekker-wong", "Bekker–Wong")):
        rows = [dict(driveline=d, p_go=float(maps.laws[law].p[d][j, i]), nrmm_go=nu.go[j, i])
                for d in dual.drivelines for j, i in zip(*east.nonzero())]
        for d, a in agreement(rows).items():
            assert (f"| {word} | {d} | {a['n']} | {a['share']:.0%} | {a['both_go']} | {a['both_no_go']} | "
                    f"{a['nrmm_only']} | {a['sim_only']} |") in text
    ny, nx = units.shape
    differ = {(d, j * nx + i) for d in dual.drivelines for j, i in zip(*east.nonzero())
              if (maps.laws["cone-index"].p[d][j, i] >= 0.9) != (maps.laws["bekker-wong"].p[d][j, i] >= 0.9)}
    assert differ, "the fake runs should make the laws differ somewhere"
    assert f"Where the two laws differ ({len({u for _, u in differ})} of {int(east.sum())} units" in text
    z0 = static_sinkage({"base": "soil", "soil": "lete-sand"}, load_vehicle())
    assert 0.0 < z0 < 0.5 and f"static sinkage {100 * z0:.1f} cm" in text and "Bn 21.5" in text
    listed = [ln for ln in text.splitlines() if ln.startswith("| ") and " | 7 | " in ln]
    n_by = {d: 0 for d in dual.drivelines}
    for ln in listed:                 # "| 3, 4, … (15) | driveline | 7 | …": up to 6 units, then the count
        ids, d = ln.split(" | ")[0][2:], ln.split(" | ")[1]
        shown = [int(u) for u in ids.split(" … ")[0].split(", ")]
        assert {(d, u) for u in shown} <= differ
        n_by[d] += int(ids.split("(")[1].rstrip(")")) if "…" in ids else len(shown)
    assert n_by == {d: sum(1 for dd, _ in differ if dd == d) for d in dual.drivelines}


def test_static_sinkage_is_the_rigid_wheels_or_the_elastic_tires_the_lesser():
    """z_0 = [3W/((3−n)·b·k·√d)]^(2/(2n+1)) and z_e = (p_t/k)^(1/n), k = k_c/b + k_φ (J. Y. Wong,
    Theory of Ground Vehicles, 4th ed., 2008, ch. 2 and 4), at the vehicle's static wheel load,
    recomputed here from the soil's values: on dry sand the rigid wheel's (its ground pressure
    below p_t), on LETE sand the flattened tire's."""
    from hemob_mj.apps.area_nrmm import static_sinkage
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.soil_catalog import SOILS
    v = load_vehicle()
    b, d, w = v.wheel.tire_width, 2 * v.wheel.tire_radius, v.static_wheel_load
    p_t = v.wheel.inflation_pressure + v.wheel.carcass_pressure
    which = {}
    for name in ("dry-sand", "lete-sand", "heavy-clay"):
        s = SOILS[name]
        k = s.k_c / b + s.k_phi
        z0 = (3 * w / ((3 - s.n) * b * k * np.sqrt(d))) ** (2 / (2 * s.n + 1))
        ze = (p_t / k) ** (1 / s.n)
        assert static_sinkage({"base": "soil", "soil": name}, v) == pytest.approx(min(z0, ze), rel=1e-12)
        which[name] = "rigid" if z0 <= ze else "elastic"
    assert (which["dry-sand"], which["lete-sand"]) == ("rigid", "elastic")
    assert static_sinkage({"base": "soil", "ci": 300.0}, v) is None


@pytest.mark.slow
def test_a_real_area_of_a_class_of_both_laws_gives_each_single_laws_units_byte_for_byte(tmp_path):
    """Three real area runs on a level plane (one heading, one seed, one driveline): class 7 of
    both laws, of LETE sand alone and of CI 300 kPa alone. The dual area's p_go_bekker_wong is
    the sand area's p_go and its p_go_cone_index (and p_go) the cone-index area's, in units.csv's
    own text; report.md gives NRMM's agreement under each law."""
    np.save(tmp_path / "dem.npy", np.full((60, 80), 100.0))
    cls = np.ones((60, 80), dtype=np.int16)
    cls[:, 40:] = 7
    np.save(tmp_path / "lc.npy", cls)
    rows = {}
    for name, seven in (("dual", DUAL), ("bekker", BEKKER), ("cone", CONE)):
        p = tmp_path / f"{name}.toml"
        p.write_text('name = "t"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["conventional"]\n'
                     '[units]\nsize = 100.0\nheadings = 1\n[runs]\nseeds = 1\nvalidate = 0\ngoal = 10.0\n'
                     f'[classes]\nraster = "lc.npy"\nmap = {{ 1 = "meadow", 7 = {seven} }}\n')
        out = tmp_path / f"out-{name}"
        assert main(["area", str(p), "--out", str(out), "--quiet", "--workers", "1"]) == 0
        rows[name] = [r for r in csv.DictReader(open(out / "units.csv", newline="")) if r["valid"] == "1"]
    text = (tmp_path / "out-dual" / "report.md").read_text()
    east = [k for k, r in enumerate(rows["dual"]) if r["class"] == "7"]
    assert east and len(rows["dual"]) == len(rows["bekker"]) == len(rows["cone"])
    for k in east:
        assert rows["dual"][k]["p_go_bekker_wong"] == rows["bekker"][k]["p_go"] == rows["bekker"][k]["p_go_bekker_wong"]
        assert rows["dual"][k]["p_go_cone_index"] == rows["dual"][k]["p_go"] == rows["cone"][k]["p_go"]
        assert rows["dual"][k]["p_go_se"] == rows["cone"][k]["p_go_se"]
    assert "### Under each soil law" in text
    assert "| cone-index (Brixius) | conventional |" in text and "| Bekker–Wong | conventional |" in text
    assert "1 grade × 1 side slope × 3 classes (a class of both soil laws once per law)" in text
