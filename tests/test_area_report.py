"""hemob area's outputs read as they should: units.csv without float artefacts and with each
unit's class named, counts in the singular for one, the hatching and its legend by each
unit's own class's quasi-static limit."""
from __future__ import annotations

import csv
import re
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("matplotlib")


def _spec(tmp_path, classes: str, headings: int = 1, grade: float = 0.5):
    """A 800 m × 600 m plane rising ``grade`` eastwards in units of 100 m; no class (-1) west
    of x = 400 m, class 7 east."""
    from hemob_mj.apps.area import cut_units, load_area_spec
    x = np.arange(80) * 10.0
    z = 100.0 + grade * np.meshgrid(x, np.arange(60))[0]
    np.save(tmp_path / "dem.npy", z)
    cls = np.full(z.shape, -1, dtype=np.int16)
    cls[:, 40:] = 7
    np.save(tmp_path / "lc.npy", cls)
    p = tmp_path / "spec.toml"
    p.write_text('name = "t"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["conventional"]\n'
                 f'[units]\nsize = 100.0\nheadings = {headings}\n'
                 f'[classes]\nraster = "lc.npy"\nmap = {classes}\n')
    sp = load_area_spec(p)
    dem = sp.load_dem()
    return sp, dem, cut_units(sp, dem)


def _maps(units, p: float):
    full = np.full(units.shape, p)
    from hemob_mj.apps.area_report import CAUSES
    return SimpleNamespace(p={"conventional": full}, se={"conventional": full}, v={"conventional": full},
                           causes={"conventional": {c: np.zeros(units.shape) for c in CAUSES}})


def test_units_csv_prints_a_rounding_artefact_as_0_and_names_each_units_class(tmp_path):
    """A P(go) of 2e-15 (an interpolation weight of 1 − 1e-15) reads 0, a level plane's
    slope 0; beside the class value, its ground in words (the base preset where none)."""
    from hemob_mj.apps.area_report import write_units_csv
    sp, dem, units = _spec(tmp_path, '{ 7 = { soil = "lete-sand", phi = 30 } }', grade=0.0)
    write_units_csv(sp, dem, units, _maps(units, 2e-15), tmp_path / "units.csv")
    rows = list(csv.DictReader(open(tmp_path / "units.csv", newline="")))
    assert len(rows) == units.gx.size and {r["p_go"] for r in rows} == {"0"}
    assert {r["slope"] for r in rows} == {"0"} and {r["max_side_slope"] for r in rows} == {"0"}
    assert {(r["class"], r["class_name"]) for r in rows} == {("", "soil"), ("7", "Bekker–Wong lete-sand (phi 30)")}
    write_units_csv(sp, dem, units, _maps(units, 0.123456789), tmp_path / "units.csv")
    assert {r["p_go"] for r in csv.DictReader(open(tmp_path / "units.csv", newline=""))} == {"0.123457"}


def test_the_hatching_and_its_legend_take_each_units_own_class_limit_and_one_heading_is_singular(
        tmp_path, monkeypatch):
    """On a 0.5 grade, uphill (one heading, east): beyond the soil preset's all-open limit (μ −
    f_r over 1 + 2μh/L ≈ 0.34) the units without a class are hatched, within asphalt's the
    class 7 units are not (the base's limit was every unit's); the legend gives each class's
    limit, and the title and report.md say "1 heading"."""
    import matplotlib.figure

    from hemob_mj.apps.area_report import draw_maps, quasi_static, write_report
    sp, dem, units = _spec(tmp_path, '{ 7 = "asphalt" }')
    lims, below = quasi_static(sp, units)["conventional"]
    assert lims[-1] < 0.5 < lims[7]
    assert np.array_equal(below, units.valid & (units.cls == -1)) and below.any()
    seen = {}

    def savefig(fig, path, **kw):
        (title,) = fig.texts                                            # the title above the panels
        seen["title"] = title.get_text().splitlines()[0]                 # then the key
        seen["legend"] = [t.get_text() for ax in fig.axes if ax.get_legend()
                          for t in ax.get_legend().get_texts()]
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    monkeypatch.setattr("pathlib.Path.replace", lambda self, target: None)
    draw_maps(sp, dem, units, _maps(units, 0.5), tmp_path / "map_p_go.png")
    n = int(below.sum())
    assert seen["title"].endswith(f"{int(units.valid.sum())} units of 100 m, 1 heading"), seen
    assert seen["legend"] == [f"beyond the quasi-static limit\ntan θ ≤ {lims[-1]:.3f} on no class, "
                              f"{lims[7]:.3f} on class 7 ({n} units)"], seen
    monkeypatch.undo()
    write_report(sp, dem, units, None, _maps(units, 0.5), tmp_path / "report.md", 0, 0.0, {}, 0)
    text = (tmp_path / "report.md").read_text()
    assert f"{int(units.valid.sum())} valid units of 100 m (of {units.gx.size}), 1 heading each." in text
    # one driveline: no "others" to gain over it
    assert "## By slope" in text and "Where the others gain" not in text


def test_a_legend_of_more_than_four_limits_names_the_classes_at_the_ends_of_their_range():
    from hemob_mj.apps.area_report import limit_text
    lims = {1: 0.40, 2: 0.30, 3: 0.45, 4: 0.35, 9: 0.50}
    assert limit_text(lims, by_class=True) == "0.300 on class 2 … 0.500 on class 9, by class"
    assert limit_text(lims) == "0.300–0.500" and limit_text({1: 0.3, 2: 0.3002}, by_class=True) == "0.300"


def test_area_check_says_1_heading(tmp_path, capsys):
    from hemob_mj.apps.cli import main
    sp, _, units = _spec(tmp_path, '{ 7 = "asphalt" }')
    assert main(["area", sp.source, "--check", "--out", str(tmp_path / "o")]) == 0
    assert f"{int(units.valid.sum())} units of 100 m × 1 heading;" in capsys.readouterr().out


def test_the_method_line_counts_in_words_and_names_direct_runs_only_when_there_are_some():
    from types import SimpleNamespace

    from hemob_mj.apps.area_report import _method_text, plural
    assert (plural(1, "class"), plural(2, "class"), plural(1, "seed"), plural(3, "seed")) == \
        ("1 class", "2 classes", "1 seed", "3 seeds")
    spec = SimpleNamespace(drivelines=["conventional"], seeds=[0], speed=6.0, goal=30.0, grade_step=0.1,
                           side_step=0.2, validate=0)
    text = _method_text(spec, (np.linspace(-0.6, 0.6, 13), np.array([0.0, 0.2]), 2), 52, 10.0)
    assert "13 grades × 2 side slopes × 2 classes × 1 driveline × 1 seed on planes" in text
    assert "held-out" not in text
    assert "held-out units' direct runs" in _method_text(SimpleNamespace(**{**vars(spec), "validate": 4}),
                                                        (np.linspace(-0.6, 0.6, 13), np.array([0.0]), 1), 30, 1.0)
    assert "(1 driveline × 1 seed)" in _method_text(spec, None, 4, 1.0)


def test_the_report_says_what_a_units_roughness_is_and_how_far_its_grade_departs(tmp_path):
    """A DEM flat west of x = 400 m and curved one way east of it, z = a·(x − 400)²: inside
    a unit of size L on the curve its plane leaves out a parabola, whose RMS is a·L²/√180
    and whose grade at the unit's edges departs from the plane's by ±a·L (0.15 here). The
    units measure that RMS (within the 9 × 9 sampling's few %), and report.md says what the
    column is and counts the units on the curve as departing by more than ±0.1."""
    from hemob_mj.apps.area import cut_units, load_area_spec
    from hemob_mj.apps.area_report import RELIEF_GRADE, relief_text, write_report
    a = 1.5e-3                                   # 1/m: the grade changes by 0.15 over 100 m
    x = np.arange(80) * 10.0
    z = 100.0 + a * np.maximum(np.meshgrid(x, np.arange(60))[0] - 400.0, 0.0) ** 2
    np.save(tmp_path / "dem.npy", z)
    p = tmp_path / "spec.toml"
    p.write_text('name = "t"\ndem = "dem.npy"\ncell = 10.0\ndrivelines = ["conventional"]\n'
                 '[units]\nsize = 100.0\nheadings = 1\n')
    sp = load_area_spec(p)
    dem = sp.load_dem()
    units = cut_units(sp, dem)
    L = units.size
    west = units.x0 + np.arange(units.shape[1]) * L
    curved = units.valid & (west >= 400.0 - 1e-9)[None, :]
    flat = units.valid & (west + L <= 400.0 + 1e-9)[None, :]
    assert curved.any() and flat.any()
    assert np.allclose(units.rough[curved], a * L ** 2 / np.sqrt(180.0), rtol=0.05)
    assert np.all(units.rough[flat] * np.sqrt(180.0) / L < 0.01)
    assert a * L > RELIEF_GRADE
    write_report(sp, dem, units, None, _maps(units, 0.5), tmp_path / "report.md", 0, 0.0, {}, 0)
    text = (tmp_path / "report.md").read_text()
    assert relief_text(sp, units) in text and "not the ground's roughness under the tires" in text
    # the units across the bend (part flat, part curved) may depart or not: the count lies between
    n = int(re.search(r"; (\d+) units? depart by more than", text).group(1))
    assert int(curved.sum()) <= n <= int((units.valid & ~flat).sum())
