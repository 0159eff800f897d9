"""Every input path fuzzed (docs/reference/commands.md, exit codes).

The property, for scenario files, vehicle files and CLI arguments fed with random bytes,
TOML documents of the right shape with random types and values, and awkward paths:
exit 0 only for inputs the spec calls valid, otherwise exit 2 with one line naming the
file or field; never exit 1, never a traceback, never a summary.json for a refused input.

The runs use ``--check`` (validate every input, compile the vehicle model, stop before
simulating), so that a few hundred examples fit in CI; separate tests run real
simulations of accepted edge inputs.
"""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hemob_mj.apps.cli import main

FUZZ = settings(max_examples=int(os.environ.get("HEMOB_FUZZ_EXAMPLES", "60")), deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
                derandomize=True)


# ------------------------------------------------------------------ a small TOML writer
def _tv(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        out = ['"']
        for ch in v:
            if ch in '"\\':
                out.append("\\" + ch)
            elif ord(ch) < 0x20 or ord(ch) == 0x7F or 0xD800 <= ord(ch) <= 0xDFFF:
                out.append(f"\\u{ord(ch):04x}" if ord(ch) < 0x10000 else f"\\U{ord(ch):08x}")
            else:
                out.append(ch)
        return "".join(out) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_tv(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(doc: dict, path: tuple = ()) -> str:
    """TOML text of nested dicts: scalars first, then sub-tables and arrays of tables."""
    lines, tables, arrays = [], [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{_tv(k)} = {_tv(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, t in tables:
        out += f"[{'.'.join(_tv(x) for x in (*path, k))}]\n" + to_toml(t, (*path, k))
    for k, arr in arrays:
        for t in arr:
            out += f"[[{'.'.join(_tv(x) for x in (*path, k))}]]\n" + to_toml(t, (*path, k))
    return out


# ------------------------------------------------------------------ the spec, stated independently
def _num(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def scenario_valid(d: dict) -> bool:
    """docs/reference/files.md and the exit codes: True iff the spec accepts ``d``
    for the default vehicle (wheelbase 3.3 m, track 1.8 m, tire 0.47 m × 0.32 m)."""
    allowed = {"name", "base", "length", "width", "resolution", "grade", "roughness", "variation",
               "start_x", "seed", "segment"}
    if set(d) - allowed:
        return False
    name = d.get("name")
    if not isinstance(name, str) or not name.strip() or not name.isprintable() or len(name) > 200:
        return False
    if d.get("base", "soil") not in ("soil", "meadow", "asphalt"):
        return False
    rng = {"length": (20, 20000, 300.0), "width": (4, 200, 12.0), "resolution": (0.02, 1, 0.1),
           "grade": (-0.6, 0.6, 0.0)}
    val = {}
    for k, (lo, hi, default) in rng.items():
        x = d.get(k, default)
        if not _num(x) or not lo <= x <= hi:
            return False
        val[k] = float(x)
    for k in ("roughness", "variation"):
        if not isinstance(d.get(k, True), bool):
            return False
    sx = d.get("start_x", 5.0)
    if not _num(sx) or sx < 3 or sx > val["length"] - 10:
        return False
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        return False
    # a course of any size is valid: one beyond COURSE_CELLS is held as a moving window
    segs = d.get("segment", [])
    if not isinstance(segs, list):
        return False
    for s in segs:
        if not isinstance(s, dict) or set(s) - {"track", "x0", "x1", "mu_px", "k", "f_r", "grade"}:
            return False
        if s.get("track", "both") not in ("left", "right", "both"):
            return False
        x0, x1 = s.get("x0"), s.get("x1")
        if not (_num(x0) and _num(x1)) or x1 <= x0 or x1 <= 0 or x0 >= val["length"]:
            return False
        given_any = False
        if "grade" in s and s.get("track", "both") != "both":      # a grade is the whole width's
            return False
        for k, ok in (("mu_px", lambda x: 0 < x <= 2), ("k", lambda x: x > 0),
                      ("f_r", lambda x: 0 <= x <= 0.5), ("grade", lambda x: -0.6 <= x <= 0.6)):
            if k in s:
                given_any = True
                if not _num(s[k]) or not ok(s[k]):
                    return False
        if not given_any:
            return False
    # the default vehicle must fit on the course (front axle + stop margin, and the width)
    return sx + 1.65 + 6.0 + 1.0 <= val["length"] and val["width"] / 2 >= 0.9 + 0.32 + 1.0


# ------------------------------------------------------------------ strategies
weird_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, 1e-9, 2**63, -1]),
    st.integers(min_value=-(2**63), max_value=2**63 - 1))
weird_values = st.one_of(weird_numbers, st.booleans(), st.text(max_size=12),
                         st.lists(weird_numbers, max_size=3), st.just(""))


def plausible(lo, hi):
    return st.one_of(st.floats(min_value=lo, max_value=hi), weird_values)


segment_docs = st.fixed_dictionaries(
    {"x0": plausible(-50, 400), "x1": plausible(-50, 400)},
    optional={"track": st.one_of(st.sampled_from(["left", "right", "both", "middle", ""]), weird_values),
              "mu_px": plausible(-0.5, 2.5), "k": plausible(-5, 50), "f_r": plausible(-0.1, 0.7),
              "grade": plausible(-1, 1), "color": weird_values})

scenario_docs = st.fixed_dictionaries(
    {},
    optional={"name": st.one_of(st.text(min_size=0, max_size=20), weird_values),
              "base": st.one_of(st.sampled_from(["soil", "meadow", "asphalt", "mud"]), weird_values),
              "length": plausible(0, 2000), "width": plausible(0, 30),
              "resolution": plausible(0.0, 1.5), "grade": plausible(-1, 1),
              "roughness": st.one_of(st.booleans(), weird_values),
              "variation": st.one_of(st.booleans(), weird_values),
              "start_x": plausible(0, 60), "seed": st.one_of(st.integers(-5, 2**63 - 1), weird_values),
              "segment": st.lists(segment_docs, max_size=3),
              "surprise": weird_values})


def run_cli(args, tmp: Path, capsys):
    out = tmp / "out"
    rc = main([*args, "--quiet", "--out", str(out)] if "--out" not in args else [*args, "--quiet"])
    err = capsys.readouterr().err.strip()
    return rc, err, out


def assert_refused_cleanly(rc, err, out, names=()):
    assert rc == 2, (rc, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    if names:
        assert any(n in err for n in names), err
    assert not (out / "summary.json").exists()


# ------------------------------------------------------------------ the properties
@FUZZ
@given(data=st.binary(max_size=300))
def test_random_bytes_as_scenario_or_vehicle_file(data, capsys):
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        f = tmp / "fuzz.toml"
        f.write_bytes(data)
        for args in (["simulate", "--driveline", "conventional", "--terrain", str(f), "--check"],
                     ["simulate", "--driveline", "conventional", "--terrain", "soil", "--vehicle", str(f),
                      "--check"]):
            rc, err, out = run_cli(args, tmp, capsys)
            if rc != 0:
                assert_refused_cleanly(rc, err, out, names=("fuzz.toml",))


@FUZZ
@given(doc=scenario_docs)
def test_scenario_documents_exit_0_only_when_the_spec_says_valid(doc, capsys):
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        f = tmp / "scn.toml"
        f.write_text(to_toml(doc), encoding="utf-8")
        rc, err, out = run_cli(["simulate", "--driveline", "non-optimized", "--terrain", str(f),
                                "--check"], tmp, capsys)
        if scenario_valid(doc):
            assert rc == 0, (doc, err)
        else:
            assert_refused_cleanly(rc, err, out)
            assert "scn.toml" in err or any(k in err for k in ("start_x", "length", "width")), err


def _vehicle_keys():
    import tomllib

    from hemob_mj.inputs.vehicle import default_path
    raw = tomllib.loads(default_path().read_text())
    return [(t, k) for t, tbl in raw.items() if isinstance(tbl, dict) for k in tbl]


VEHICLE_KEYS = _vehicle_keys()


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(VEHICLE_KEYS + [("chassis", "colour"), ("wings", "span")]),
                                weird_values), min_size=1, max_size=3),
       keep_base=st.booleans())
def test_vehicle_overrides_never_crash(edits, keep_base, capsys):
    doc: dict = {"name": "fuzzed"}
    if keep_base:
        doc["base"] = "hemob-4x4"
    for (table, key), value in edits:
        doc.setdefault(table, {})[key] = value
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        f = tmp / "veh.toml"
        f.write_text(to_toml(doc), encoding="utf-8")
        rc, err, out = run_cli(["simulate", "--driveline", "optimized", "--terrain", "meadow",
                                "--vehicle", str(f), "--check"], tmp, capsys)
        if not keep_base:
            assert_refused_cleanly(rc, err, out, names=("veh.toml",))   # a partial file without base
        elif rc != 0:
            assert_refused_cleanly(rc, err, out, names=("veh.toml",))
            # names a table.key (the one edited, or the one a consistency rule ties it to)
            import re
            assert re.search(r"\b(chassis|geometry|wheel|suspension|steering|tire|driveline|power_unit|"
                             r"aero|sim|wings)(\.[A-Za-z_]+)?[:/ ]", err) or "name" in err, err


OPTIONS = {"--seed": st.one_of(st.integers(-3, 2**64), st.text(max_size=5)),
           "--duration": st.one_of(st.floats(allow_nan=True), st.text(max_size=5)),
           "--speed": st.one_of(st.floats(allow_nan=True), st.text(max_size=5)),
           "--power": st.one_of(st.floats(allow_nan=True), st.text(max_size=5)),
           "--driveline": st.sampled_from(["conventional", "optimized", "adaptive", "hybrid", ""]),
           "--terrain": st.sampled_from(["soil", "meadow", "asphalt", "mud", "", "/", "x.toml"]),
           "--controller": st.sampled_from(["x.py:C", ":", "os:path", "math:Nope", "json:JSONDecoder"]),
           "--bogus": st.text(max_size=4)}


@FUZZ
@given(opts=st.lists(st.sampled_from(sorted(OPTIONS)), min_size=1, max_size=5, unique=True),
       data=st.data())
def test_random_simulate_arguments(opts, data, capsys):
    args = ["simulate", "--check"]
    for o in opts:
        args += [o, str(data.draw(OPTIONS[o]))]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            rc, err, out = run_cli(args, tmp, capsys)
        finally:
            os.chdir(cwd)
        assert rc in (0, 2), (args, rc, err)
        if rc == 2:
            assert_refused_cleanly(rc, err, out)


# ------------------------------------------------------------------ awkward paths
@pytest.mark.parametrize("where", ["terrain", "vehicle"])
def test_a_directory_where_a_file_is_expected(tmp_path, capsys, where):
    args = ["simulate", "--driveline", "conventional", "--terrain", "soil", "--check"]
    args += ["--vehicle", str(tmp_path)] if where == "vehicle" else []
    if where == "terrain":
        d = tmp_path / "course.toml"
        d.mkdir()
        args[4] = str(d)
    rc, err, out = run_cli(args, tmp_path, capsys)
    assert_refused_cleanly(rc, err, out, names=(f"--{where}",))
    assert "directory" in err


def test_an_existing_file_where_a_directory_is_expected(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("not a folder")
    for out in (f, f / "below"):
        rc, err, _ = run_cli(["simulate", "--driveline", "conventional", "--terrain", "soil",
                              "--duration", "0.1", "--out", str(out)], tmp_path, capsys)
        assert_refused_cleanly(rc, err, tmp_path / "none", names=("--out",))
    assert f.read_text() == "not a folder"
    rc, err, _ = run_cli(["compare", "--duration", "0.1", "--out", str(f)], tmp_path, capsys)
    assert_refused_cleanly(rc, err, tmp_path / "none", names=("--out",))
    rc, err, _ = run_cli(["render", "--driveline", "conventional", "--terrain", "soil",
                          "--out", str(tmp_path)], tmp_path, capsys)
    assert_refused_cleanly(rc, err, tmp_path / "none", names=("--out",))


def test_missing_file(tmp_path, capsys):
    rc, err, out = run_cli(["simulate", "--driveline", "conventional", "--terrain", "soil",
                            "--vehicle", str(tmp_path / "nope.toml"), "--check"], tmp_path, capsys)
    assert_refused_cleanly(rc, err, out, names=("nope.toml",))


# ------------------------------------------------------------------ one test per class of defect found
def test_not_utf8_text_is_bad_input(tmp_path, capsys):
    # class: decoding errors escaped as UnicodeDecodeError (exit 1)
    for name in ("scenario", "vehicle"):
        f = tmp_path / f"{name}.toml"
        f.write_bytes(b'name = "caf\xe9"\n')
        args = ["simulate", "--driveline", "conventional", "--check"]
        args += ["--terrain", str(f)] if name == "scenario" else ["--terrain", "soil", "--vehicle", str(f)]
        rc, err, out = run_cli(args, tmp_path, capsys)
        assert_refused_cleanly(rc, err, out, names=(f.name,))
        assert "UTF-8" in err


def test_non_finite_numbers_are_refused(tmp_path, capsys):
    # class: nan/inf passed range checks that compare (nan < x is False) or had none
    cases = {"scn.toml": 'name = "n"\n[[segment]]\nx0 = nan\nx1 = 20.0\nmu_px = 0.3\n',
             "veh.toml": 'name = "v"\nbase = "hemob-4x4"\n[tire]\nk_alpha = inf\n'}
    for fname, text in cases.items():
        f = tmp_path / fname
        f.write_text(text)
        args = ["simulate", "--driveline", "conventional", "--check"]
        args += ["--terrain", str(f)] if fname == "scn.toml" else ["--terrain", "soil", "--vehicle", str(f)]
        rc, err, out = run_cli(args, tmp_path, capsys)
        assert_refused_cleanly(rc, err, out, names=("segment[0].x0", "tire.k_alpha"))
        assert "finite" in err


def test_features_outside_the_course_are_refused(tmp_path, capsys):
    # class: a segment beyond the course ran as if it were valid
    f = tmp_path / "far.toml"
    f.write_text('name = "far"\nlength = 100.0\n[[segment]]\nx0 = 150.0\nx1 = 160.0\nmu_px = 0.1\n')
    rc, err, out = run_cli(["simulate", "--driveline", "conventional", "--terrain", str(f), "--check"],
                           tmp_path, capsys)
    assert_refused_cleanly(rc, err, out, names=("segment[0]",))
    # and a vehicle that does not fit on the course it is asked to drive
    veh = tmp_path / "long.toml"
    veh.write_text('name = "long"\nbase = "hemob-4x4"\n[geometry]\nwheelbase = 9.0\n')
    rc, err, out = run_cli(["simulate", "--driveline", "conventional", "--terrain", "soil",
                            "--vehicle", str(veh), "--check"], tmp_path, capsys)
    assert_refused_cleanly(rc, err, out, names=("start_x",))
    f.write_text('name = "short"\nlength = 20.0\nstart_x = 10.0\n')
    veh.write_text('name = "long"\nbase = "hemob-4x4"\n[geometry]\nwheelbase = 6.5\n')
    rc, err, out = run_cli(["simulate", "--driveline", "conventional", "--terrain", str(f),
                            "--vehicle", str(veh), "--check"], tmp_path, capsys)
    assert_refused_cleanly(rc, err, out, names=("length",))


def _refused_vehicle_edits(tmp_path, capsys, cases):
    for text, field in cases:
        f = tmp_path / "veh.toml"
        f.write_text('name = "v"\nbase = "hemob-4x4"\n' + text)
        rc, err, out = run_cli(["simulate", "--driveline", "conventional", "--terrain", "soil",
                                "--vehicle", str(f), "--check"], tmp_path, capsys)
        assert_refused_cleanly(rc, err, out, names=(field,))


def test_wrong_types_in_a_vehicle_file_name_table_and_key(tmp_path, capsys):
    # class: a string or a short array where numbers belong raised TypeError (exit 1)
    _refused_vehicle_edits(tmp_path, capsys, (
        ('[chassis]\nmass = "heavy"\n', "chassis.mass"),
        ("[chassis]\ninertia = [1.0, 2.0]\n", "chassis.inertia"),
        ("[wheel]\nrolling_radius = 0.46\n", "wheel.rolling_radius"),
        ('[driveline]\nbrake_model = "magic"\n', "driveline.brake_model"),
        ("chassis = 3\n", "chassis"),
        ("[chassis]\ncolour = 1.0\n", "chassis.colour")))


def test_physically_inconsistent_vehicles_are_refused(tmp_path, capsys):
    # class: values each in range whose combination MuJoCo or the tire law cannot use
    _refused_vehicle_edits(tmp_path, capsys, (
        ("[wheel]\nrim_radius = 0.5\n", "wheel.rim_radius"),
        ("[chassis]\ninertia = [100.0, 100.0, 5000.0]\n", "chassis.inertia"),
        ("[wheel]\ntire_stiffness = 2.0e4\n", "wheel.tire_stiffness"),
        ("[driveline]\nu_lock = 1.05\n", "driveline.u_lock"),
        ("[sim]\ncontrol_period = 0.0155\n", "sim.control_period"),
        ("[tire]\nsample_offsets = [-0.6, 0.0, 0.6]\n", "tire.sample_offsets")))


def test_undecodable_argument_bytes_give_one_line(tmp_path, capsys):
    # class: a message holding surrogate-escaped argv bytes could not be printed (exit 1)
    bad = os.fsdecode(b"\xff\xfe.toml")
    rc, err, out = run_cli(["simulate", "--driveline", "conventional", "--terrain", bad], tmp_path, capsys)
    assert_refused_cleanly(rc, err, out, names=("--terrain",))


def test_a_scenario_name_cannot_steer_the_output_path(tmp_path, capsys, monkeypatch):
    # class: the default output folder was built from the file's name verbatim
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "evil.toml"
    f.write_text('name = "../../escape"\nlength = 40.0\nroughness = false\nvariation = false\n')
    rc = main(["simulate", "--driveline", "conventional", "--terrain", str(f), "--duration", "0.05",
               "--quiet"])
    assert rc == 0
    made = [p for p in (tmp_path / "runs").iterdir()]
    assert len(made) == 1 and made[0].parent == tmp_path / "runs" and ".." not in made[0].name
    assert not (tmp_path.parent / "escape-0").exists()


def test_a_file_that_is_not_mcap_given_to_plot(tmp_path, capsys):
    # class: the MCAP reader's exceptions escaped as exit 1
    (tmp_path / "run.mcap").write_bytes(b"garbage" * 10)
    rc = main(["plot", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "RUN_DIR" in err


# ------------------------------------------------------------------ vehicle files with a base
def test_override_equals_the_full_file_with_that_change(tmp_path):
    from hemob_mj.inputs.vehicle import default_path, load_vehicle
    full = "\n".join("mass = 2300.0" if ln.startswith("mass = ") else ln
                     for ln in default_path().read_text().splitlines())
    (tmp_path / "full.toml").write_text(full.replace('name = "hemob-4x4"', 'name = "heavy"'))
    (tmp_path / "over.toml").write_text('name = "heavy"\nbase = "hemob-4x4"\n[chassis]\nmass = 2300.0\n')
    a, b = load_vehicle(tmp_path / "full.toml"), load_vehicle(tmp_path / "over.toml")
    assert a == b and b.chassis.mass == 2300.0 and b.total_mass == pytest.approx(2600.0)
    assert b.geometry == load_vehicle().geometry
    # a base may be another file, relative to the one naming it; a cycle is refused
    (tmp_path / "heavier.toml").write_text('name = "heavier"\nbase = "over.toml"\n[driveline]\nu_lock = 0.97\n')
    c = load_vehicle(tmp_path / "heavier.toml")
    assert c.chassis.mass == 2300.0 and c.driveline.u_lock == 0.97
    from hemob_mj.inputs.vehicle import VehicleError
    (tmp_path / "loop.toml").write_text('name = "loop"\nbase = "loop.toml"\n')
    with pytest.raises(VehicleError, match="base"):
        load_vehicle(tmp_path / "loop.toml")


def test_a_heavier_vehicle_runs_and_needs_more_energy(tmp_path):
    import json
    veh = tmp_path / "heavy.toml"
    veh.write_text('name = "heavy"\nbase = "hemob-4x4"\n[chassis]\nmass = 3100.0\n')
    res = {}
    for name, extra in (("default", []), ("heavy", ["--vehicle", str(veh)])):
        rc = main(["simulate", "--driveline", "conventional", "--terrain", "asphalt", "--duration", "4",
                   "--quiet", "--out", str(tmp_path / name), *extra])
        assert rc == 0
        res[name] = json.loads((tmp_path / name / "summary.json").read_text())
    # same commanded speed ramp: the extra 1000 kg (+42 %) costs input energy in proportion
    # to the kinetic energy and rolling resistance, both ∝ mass (drag is the same)
    ratio = res["heavy"]["energy_in"] / res["default"]["energy_in"]
    assert 1.25 < ratio < 1.45, ratio


axis_values = st.one_of(st.lists(st.one_of(st.floats(-1, 1), weird_numbers), min_size=0, max_size=3),
                        st.fixed_dictionaries({"start": plausible(-1, 1), "stop": plausible(-1, 1),
                                               "num": st.one_of(st.integers(-2, 5), weird_values)}),
                        weird_values)
sweep_docs = st.fixed_dictionaries(
    {"name": st.one_of(st.just("fz"), weird_values),
     "drivelines": st.one_of(st.lists(st.sampled_from(["conventional", "adaptive", "nope"]), max_size=3),
                             weird_values),
     "axes": st.dictionaries(st.sampled_from(["grade", "speed", "segment.0.mu_px", "segment.9.k", "wind",
                                              "resolution", "goal"]), axis_values, max_size=4)},
    optional={"seeds": st.one_of(st.integers(-2, 4), st.lists(st.integers(-1, 3), max_size=3), weird_values),
              "duration": plausible(0, 60), "goal": plausible(0, 100), "speed": plausible(0, 40),
              "protocol": st.one_of(st.sampled_from(["speed", "power", "torque"]), weird_values),
              "scenario": st.one_of(scenario_docs, st.sampled_from(["soil", "mud", "x.toml"])),
              "extra": weird_values})


@FUZZ
@given(doc=sweep_docs)
def test_sweep_specs_of_the_right_shape_never_crash(doc, capsys):
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        f = tmp / "sw.toml"
        f.write_text(to_toml(doc), encoding="utf-8")
        rc = main(["sweep", str(f), "--out", str(tmp / "out"), "--check", "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc in (0, 2), (doc, rc, err)
        if rc == 2:
            assert len(err.splitlines()) == 1 and "Traceback" not in err and "sw.toml" in err, err
        assert not (tmp / "out" / "results.csv").exists()
