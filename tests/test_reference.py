"""docs/reference/ is kept true: each table is compared with the code's own options, keys
and fields, so that an option, key, axis, log field or summary field added without being
documented (or documented without existing) fails here."""
from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
import re
import signal
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "docs" / "reference"
_SUP = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")


# ------------------------------------------------------------------ reading the pages
def section(page: str, heading: str) -> str:
    """The text under ``heading`` (a full heading line without the #s) up to the next
    heading of the same or a higher level."""
    text = (REF / page).read_text()
    lines = text.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"(#+) (.*)$", line)
        if m and m.group(2).strip() == heading:
            level = len(m.group(1))
            out = []
            for nxt in lines[i + 1:]:
                n = re.match(r"(#+) ", nxt)
                if n and len(n.group(1)) <= level:
                    break
                out.append(nxt)
            return "\n".join(out)
    raise AssertionError(f"{page}: no heading {heading!r}")


def table(text: str) -> list[list[str]]:
    """The rows of the first markdown table in ``text`` (header and rule left out)."""
    rows, started = [], False
    for line in text.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if started or rows:
                if not set("".join(cells)) <= set("-: "):
                    rows.append(cells)
            started = True
        elif started:
            break
    return rows


def keyed(rows) -> dict[str, list[str]]:
    """Rows by their first cell's first code word (`--out DIR` → --out)."""
    out = {}
    for r in rows:
        m = re.match(r"`([^`\s]+)", r[0])
        assert m, f"row without a `name`: {r}"
        out[m.group(1)] = r
    return out


def numbers(cell: str) -> list[float]:
    """The numbers written in a cell: 4.1·10⁵, 10⁻⁵, −0.6, 2^63, 150000."""
    s = cell.replace("−", "-").replace("\\", "")
    s = re.sub(r"(\d+(?:\.\d+)?)·10([⁻]?[⁰-⁹¹²³]+)", lambda m: f"{m.group(1)}e{m.group(2).translate(_SUP)}", s)
    s = re.sub(r"(?<![\d.e])10([⁻]?[⁰-⁹¹²³]+)", lambda m: f"1e{m.group(1).translate(_SUP)}", s)
    s = s.replace("2^63", str(2 ** 63))
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", s)]


def same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)


# ------------------------------------------------------------------ commands
def _subparsers():
    from hemob_mj.apps.cli import build_parser
    ap = build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def _documented_name(action) -> str:
    if action.option_strings:
        return max(action.option_strings, key=len)
    return (action.metavar or action.dest).upper()


def test_every_command_and_option_is_documented_with_its_default_and_choices():
    cmds = _subparsers()
    text = (REF / "commands.md").read_text()
    documented_cmds = set(re.findall(r"^## hemob (\w+)$", text, re.M))
    assert documented_cmds == set(cmds)
    for name, p in cmds.items():
        rows = keyed(table(section("commands.md", f"hemob {name}")))
        rows = {k.upper() if not k.startswith("-") else k: v for k, v in rows.items()}
        actions = {_documented_name(a): a for a in p._actions if not isinstance(a, argparse._HelpAction)}
        assert set(rows) == set(actions), f"hemob {name}: documented {sorted(rows)}, parser {sorted(actions)}"
        for key, a in actions.items():
            _, default, meaning = rows[key]
            if a.required:
                assert default == "required", (name, key)
            elif a.default in (None, False):
                pass                        # unset: the row says what happens then
            elif isinstance(a.default, str):
                assert f"`{a.default}`" in default, (name, key, a.default, default)
            else:
                assert numbers(default) and same(numbers(default)[0], float(a.default)), (name, key, default)
            for c in a.choices or ():
                assert f"`{c}`" in rows[key][0] + meaning or c in rows[key][0], (name, key, c)


def test_every_keyword_of_the_environment_is_documented_with_its_default():
    import inspect

    from hemob_mj.apps.env import HeptuEnv
    rows = keyed(table(section("commands.md", "The Gymnasium environment")))
    params = {k: p for k, p in inspect.signature(HeptuEnv.__init__).parameters.items() if k != "self"}
    assert set(rows) == set(params), f"documented {sorted(rows)}, HeptuEnv {sorted(params)}"
    for key, p in params.items():
        _, default, _meaning = rows[key]
        if p.default is None:
            assert default.startswith("—") or "hemob-4x4" in default, (key, default)
        elif isinstance(p.default, str):
            assert f"`{p.default}`" in default, (key, p.default, default)
        else:
            assert numbers(default) and same(numbers(default)[0], float(p.default)), (key, default)


def test_the_exit_codes_are_the_codes_the_commands_return():
    from hemob_mj import cli
    documented = {int(r[0]) for r in table(section("commands.md", "Exit codes"))}
    assert documented == {cli.EXIT_OK, cli.EXIT_ERROR, cli.EXIT_BAD_INPUT, cli.EXIT_DIVERGED,
                          128 + signal.SIGINT, 128 + signal.SIGTERM}


# ------------------------------------------------------------------ scenario file
def _check_pydantic(model, rows):
    from pydantic_core import PydanticUndefined
    assert set(rows) == set(model.model_fields), (sorted(rows), sorted(model.model_fields))
    for name, f in model.model_fields.items():
        _, _typ, _unit, rng, default, _ = rows[name]
        if f.is_required():
            assert default == "required", name
        elif isinstance(f.default, bool):
            assert default == str(f.default).lower(), name
        elif isinstance(f.default, (int, float)):
            assert same(numbers(default)[0], f.default), (name, default)
        elif isinstance(f.default, str):
            assert f"`{f.default}`" in default, name
        else:
            assert f.default is PydanticUndefined or f.default is None or f.default == [] or \
                f.default_factory is not None, name
        for m in f.metadata:
            for attr in ("ge", "gt", "le", "lt"):
                b = getattr(m, attr, None)
                if b is not None:
                    assert any(same(x, b) for x in numbers(rng)), (name, attr, b, rng)


def test_scenario_keys_are_the_schemas():
    from hemob_mj.inputs.route import RouteSpec
    from hemob_mj.physics.terrain import DemTable, Patch, Scenario, Segment
    _check_pydantic(Scenario, keyed(table(section("files.md", "Top-level keys"))))
    _check_pydantic(Segment, keyed(table(section("files.md", "`[[segment]]`"))))
    _check_pydantic(Patch, keyed(table(section("files.md", "`[[patch]]`"))))
    _check_pydantic(DemTable, keyed(table(section("files.md", "`[terrain]`"))))
    from hemob_mj.physics.terrain import SoilTable
    _check_pydantic(SoilTable, keyed(table(section("files.md", "`[soil]`"))))
    _check_pydantic(RouteSpec, keyed(table(section("files.md", "`[route]`"))))
    # the choices of the string keys
    rows = keyed(table(section("files.md", "Top-level keys")))
    from typing import get_args
    for c in get_args(Scenario.model_fields["base"].annotation):
        assert f"`{c}`" in rows["base"][3]
    seg = keyed(table(section("files.md", "`[[segment]]`")))
    for c in get_args(Segment.model_fields["track"].annotation):
        assert f"`{c}`" in seg["track"][3]
    for c in get_args(Scenario.model_fields["field"].annotation):
        assert f"`{c}`" in rows["field"][3]
    pat = keyed(table(section("files.md", "`[[patch]]`")))
    for c in get_args(Patch.model_fields["shape"].annotation):
        assert f"`{c}`" in pat["shape"][3]


def _toml_blocks(page: str, heading: str) -> list[str]:
    return re.findall(r"```toml\n(.*?)```", section(page, heading), re.S)


def test_the_scenario_example_is_a_valid_scenario():
    from hemob_mj.physics.terrain import scenario_from_dict
    (block,) = _toml_blocks("files.md", "Scenario file")[:1]
    sc = scenario_from_dict(tomllib.loads(block))
    assert sc.segment[0].mu_px == 0.08 and sc.grade == 0.10


# ------------------------------------------------------------------ vehicle file
def test_vehicle_keys_units_ranges_and_defaults_are_the_descriptions():
    from hemob_mj import vehicle as V
    v = V.load_vehicle()
    text = section("files.md", "Vehicle file")
    documented = set(re.findall(r"^### `\[(\w+)\]`$", text, re.M))
    tables = {f.name for f in dataclasses.fields(v) if dataclasses.is_dataclass(getattr(v, f.name))}
    assert documented == tables
    for tname in sorted(tables):
        part = getattr(v, tname)
        rows = keyed(table(section("files.md", f"`[{tname}]`")))
        names = {f.name for f in dataclasses.fields(part)}
        assert set(rows) == names, (tname, sorted(rows), sorted(names))
        for key in names:
            _, unit, rng, default, _ = rows[key]
            val = getattr(part, key)
            full = f"{tname}.{key}"
            if val is None or isinstance(val, str):      # None: an optional choice the file may leave unnamed
                assert (f"`{val}`" if val is not None else "unnamed") in default, full
                for c in V._STRINGS[full]:
                    assert f"`{c}`" in rng, full
                continue
            vals = list(val) if isinstance(val, tuple) else [val]
            got = numbers(default)
            assert len(got) == len(vals) and all(same(a, b) for a, b in zip(got, vals)), (full, default, vals)
            lo, hi, lo_open = V._RANGES[full]
            m = re.search(r"([(\[])([^,]+),([^\]]+)\]", rng)
            assert m, (full, rng)
            assert (m.group(1) == "(") == lo_open, (full, rng)
            assert same(numbers(m.group(2))[0], lo) and same(numbers(m.group(3))[0], hi), (full, rng, lo, hi)
            n = V._LENGTHS.get(full)
            if n:
                assert rng.startswith(f"{n} × "), (full, rng)


def test_vehicle_example_loads(tmp_path):
    from hemob_mj.inputs.vehicle import load_vehicle
    (block,) = _toml_blocks("files.md", "Vehicle file")[:1]
    p = tmp_path / "heavy.toml"
    p.write_text(block)
    assert load_vehicle(p).chassis.mass == 3100.0


# ------------------------------------------------------------------ sweep spec
def test_sweep_keys_axes_and_defaults_are_sweeps():
    from hemob_mj import sweep
    keys = keyed(table(section("files.md", "Keys")))
    assert set(keys) == set(sweep.TOP_KEYS)
    axes = keyed(table(section("files.md", "Axes")))
    assert set(axes) == set(sweep.RUN_FIELDS) | set(sweep.SCENARIO_AXES) | {"segment.I.FIELD", "soil.FIELD"}
    for f in sweep.SEGMENT_FIELDS:
        assert f"`{f}`" in axes["segment.I.FIELD"][2], f
    for f in sweep.SOIL_FIELDS:
        assert f"`{f}`" in axes["soil.FIELD"][2], f
    for f, (lo, hi, lo_open) in sweep.RUN_FIELDS.items():
        rng = axes[f][1]
        assert rng.startswith("(" if lo_open else "[") and [lo, hi] == numbers(rng)[:2], (f, rng)
        assert keys[f][3] == rng.split(" ")[0] + " " + rng.split(" ")[1], (f, keys[f][3], rng)


def test_sweep_defaults_are_load_specs(tmp_path):
    from hemob_mj.apps.sweep import load_spec
    p = tmp_path / "s.toml"
    p.write_text('name = "d"\ndrivelines = ["conventional"]\n[axes]\ngrade = [0.0]\n')
    sp = load_spec(p)
    keys = keyed(table(section("files.md", "Keys")))
    assert sp.seeds == list(range(int(numbers(keys["seeds"][4])[0])))
    for k in ("duration", "goal", "speed", "power"):
        assert same(getattr(sp, k), numbers(keys[k][4])[0]), k
    assert f"`{sp.protocol}`" in keys["protocol"][4]
    assert sp.scenario["base"] == "soil" and sp.scenario["name"] == "d" and sp.vehicle is None


def test_the_sweep_example_loads_and_a_bare_friction_axis_points_to_the_segment_form(tmp_path):
    from hemob_mj.apps.sweep import SweepSpecError, load_spec
    (block,) = _toml_blocks("files.md", "Sweep spec")[:1]
    p = tmp_path / "spec.toml"
    p.write_text(block)
    sp = load_spec(p)
    cells = sp.cells()
    assert len(cells) == 36 and sp.scenario_of(cells[-1])["segment"][0]["mu_px"] == pytest.approx(0.6)
    for field in ("mu_px", "k", "f_r"):
        p.write_text(f'name = "m"\ndrivelines = ["conventional"]\n[axes]\n{field} = [0.2, 0.5]\n')
        with pytest.raises(SweepSpecError, match=rf'segment\.0\.{field}'):
            load_spec(p)


# ------------------------------------------------------------------ area spec
def test_area_keys_and_defaults_are_load_area_specs(tmp_path):
    import numpy as np
    from hemob_mj.apps import area
    keys = keyed(table(section("files.md", "Area keys")))
    assert set(keys) == set(area.TOP_KEYS)
    runs = keyed(table(section("files.md", "`[runs]`")))
    assert set(runs) == set(area.RUN_KEYS)
    for k in area.UNIT_KEYS:
        assert f"`{k}`" in keys["units"][5], k
    np.save(tmp_path / "d.npy", np.zeros((8, 8)))
    p = tmp_path / "a.toml"
    p.write_text('name = "a"\ndem = "d.npy"\ncell = 10.0\n')
    sp = area.load_area_spec(p)
    assert sp.drivelines == json.loads(keys["drivelines"][4].strip("`"))
    assert sp.seeds == list(range(int(numbers(runs["seeds"][4])[0])))
    for k in ("speed", "goal", "grade_step", "side_step", "validate"):
        assert same(float(getattr(sp, k)), numbers(runs[k][4])[0]), k
    assert same(sp.duration, 3 * sp.goal / sp.speed + 8) and "3·goal/speed + 8" in runs["duration"][4]
    assert f"`{sp.method}`" == runs["method"][4] and f"`{sp.base}`" == keys["base"][4]
    assert (sp.size, sp.headings) == (50.0, 8) and "default 50" in keys["units"][5] and "default 8" in keys["units"][5]


# ------------------------------------------------------------------ a real run: log and summary
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """One short adaptive run (it logs every topic), with its log, summary and history."""
    from hemob_mj.engine.runner import run
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.physics.terrain import Terrain, preset_scenario
    from hemob_mj.inputs.vehicle import load_vehicle
    out = tmp_path_factory.mktemp("ref-run")
    v = load_vehicle()
    T = Terrain(preset_scenario("asphalt", 0, 300.0), track=v.geometry.track)
    res = run(v, T, "adaptive", Protocol("speed"), 1.0, out_dir=out)
    return out, res


def _channels(path: Path) -> dict[str, tuple[str, dict | None, int]]:
    from mcap.reader import make_reader
    with open(path, "rb") as fh:
        summ = make_reader(fh).get_summary()
    out = {}
    for cid, ch in summ.channels.items():
        sch = summ.schemas[ch.schema_id]
        doc = json.loads(sch.data) if sch.encoding == "jsonschema" else None
        out[ch.topic] = (sch.name, doc, summ.statistics.channel_message_counts.get(cid, 0))
    return out


def test_every_topic_and_field_of_the_log_is_documented_with_its_unit(run_dir):
    out, res = run_dir
    ch = _channels(out / "run.mcap")
    topics = {k: r for k, r in keyed(table(section("log.md", "The run log: `run.mcap`"))).items()}
    assert set(topics) == set(ch)
    for topic, (schema, doc, count) in ch.items():
        assert topics[topic][1] == f"`{schema}`", topic
        if schema.startswith("foxglove."):
            assert section("log.md", f"`{topic}` — `{schema}`")
            continue
        rows = keyed(table(section("log.md", f"`{topic}` — `{schema}`")))
        assert set(rows) == set(doc["properties"]), (topic, sorted(rows), sorted(doc["properties"]))
        for f, prop in doc["properties"].items():
            desc = prop.get("description", "")
            unit = desc.split("; ")[-1] if ";" in desc or prop.get("type") != "array" else ""
            if unit and unit not in ("FL, FR, RL, RR", "front, rear"):
                assert rows[f][1] == unit, (topic, f, unit, rows[f][1])
    assert ch["/vehicle"][2] == 100 and ch["/scene"][2] == 1      # 1 s at 100 Hz; the scene once


def test_every_summary_field_is_documented(run_dir):
    out, res = run_dir
    written = json.loads((out / "summary.json").read_text())
    rows = keyed(table(section("summary.md", "`summary.json`")))
    optional = {k for k, r in rows.items() if "present only" in r[2]}
    assert set(written) <= set(rows), sorted(set(written) - set(rows))
    assert set(rows) - optional <= set(written), sorted(set(rows) - optional - set(written))
    # compare's summary.csv: the summary's fields plus the study's own columns
    from hemob_mj.apps.study import SERIES, summary_rows
    h = res.history
    (row,) = summary_rows([{"summary": res.summary, "series": {k: h[k] if k in h else None for k in SERIES}}],
                          "speed")
    extra = set(row) - set(res.summary) - {"protocol", "notes"}    # notes: console and report.md only
    assert "notes" in row
    assert extra == set(keyed(table(section("summary.md", "`summary.csv` of `hemob compare`"))))
    # a sweep's results.csv carries every summary field but these
    from hemob_mj.apps.sweep import SUMMARY_FIELDS
    assert set(SUMMARY_FIELDS) == set(rows) - {"driveline", "seed"} - optional


# ------------------------------------------------------------------ nothing points outside the repository
_OUTSIDE = re.compile(r"\.\./shared|shared/spec|\bphysics\.md|\binterfaces\.md")


def _shipped_strings(path: Path):
    """String literals of a module, its docstrings left out (report and message templates)."""
    tree = ast.parse(path.read_text())
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docs.add(id(first.value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def test_no_shipped_text_points_outside_the_repository():
    bad = []
    texts = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    for p in texts:
        for i, line in enumerate(p.read_text().splitlines(), 1):
            if _OUTSIDE.search(line):
                bad.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()[:100]}")
            for target in re.findall(r"\]\(([^)\s]+)\)", line):
                if re.match(r"[a-z]+:", target) or target.startswith("#"):
                    if p.is_relative_to(REF) and not target.startswith("#"):
                        bad.append(f"{p.relative_to(ROOT)}:{i}: links outside: {target}")
                    continue
                dest = (p.parent / target.split("#")[0]).resolve()
                if not dest.is_relative_to(ROOT) or not dest.exists():
                    bad.append(f"{p.relative_to(ROOT)}:{i}: broken or outside link {target}")
    for folder in ("hemob_mj", "controllers", "examples", "scripts"):
        for p in sorted((ROOT / folder).rglob("*.py")):
            for lineno, s in _shipped_strings(p):
                if _OUTSIDE.search(s):
                    bad.append(f"{p.relative_to(ROOT)}:{lineno}: {s.strip()[:100]!r}")
            # docstrings and comments too: a reader of the source has the repository, not the spec
            for lineno, line in enumerate(p.read_text().splitlines(), 1):
                if _OUTSIDE.search(line):
                    bad.append(f"{p.relative_to(ROOT)}:{lineno}: {line.strip()[:100]}")
    assert not bad, "\n".join(bad)


def test_every_module_path_the_docs_name_imports():
    """A dotted ``hemob_mj.…`` name in README or docs/ is an importable module or an attribute
    of one: a module moved or a function renamed fails here, not in a reader's script."""
    import importlib

    bad = []
    for p in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for name in sorted(set(re.findall(r"\bhemob_mj(?:\.[A-Za-z_]\w*)+", p.read_text()))):
            parts = name.split(".")
            for i in range(len(parts), 0, -1):
                try:
                    obj = importlib.import_module(".".join(parts[:i]))
                    break
                except ImportError:
                    continue
            try:
                for attr in parts[i:]:
                    obj = getattr(obj, attr)
            except AttributeError:
                bad.append(f"{p.relative_to(ROOT)}: {name}")
    assert not bad, "\n".join(bad)
