"""The standard mobility maps of docs/mobility-maps.md, as sweep specs.

(a) ``band``: grade × μ_px of a full-width low-friction band (x = 10…30 m) that the vehicle
must cross on a rough meadow course; (b) ``split``: grade × μ_px of a low-friction left
track (split friction), the right track on meadow (μ_px 0.65); (c) ``cone``: grade × cone
index of a fine-grained soil under the cone-index law (docs/cone-index.md) over the whole
course, which NRMM's one-pass line RCI = VCI_1 crosses (hemob bench sets that verdict
beside). The speed protocol at V* = 4 m/s, goal 30 m within 30 s. ``scripts/mobility_maps.py``
draws them for the study's drivelines; ``hemob bench`` scores every driveline on them.
"""
from __future__ import annotations

import json

# the standard grid: 7 grades × 6 frictions (42 cells a map)
GRADE_RANGE = (0.0, 0.30)
MU_RANGE = (0.1, 0.6)
STANDARD_CELLS = (7, 6)
DEFAULT_SEEDS = 2            # hemob bench's terrain realizations a cell (here: `hemob --help` imports no more)
GRADES = "{ start = 0.0, stop = 0.30, num = 7 }"
MUS = "{ start = 0.1, stop = 0.6, num = 6 }"
STUDY_DRIVELINES = ["conventional", "non-optimized", "optimized", "adaptive"]

SPEC = '''
name = "{title}"
drivelines = {drivelines}
seeds = {seeds}
duration = 30.0
goal = 30.0
speed = 4.0
{vehicle}[scenario]
base = "meadow"
length = 70.0
roughness = true
variation = false
[[scenario.segment]]
track = "{track}"
x0 = {x0}
x1 = {x1}
mu_px = 0.3
[axes]
grade = {grades}
"segment.0.mu_px" = {mus}
'''
# (title, track, x0, x1) of each map's low-friction segment
MAPS = {
    "band": ("band: grade x mu_px of a full-width low-friction band on a rough course", "both", 10.0, 30.0),
    "split": ("split: grade x mu_px of a low-friction left track", "left", 0.0, 70.0),
}


CI_RANGE = (100.0, 600.0)          # kPa: across the default vehicle's VCI_1 (127 kPa) and well above it
CONE_SPEC = '''
name = "{title}"
drivelines = {drivelines}
seeds = {seeds}
duration = 30.0
goal = 30.0
speed = 4.0
{vehicle}[scenario]
base = "soil"
length = 70.0
roughness = true
variation = false
[scenario.soil]
law = "cone-index"
ci = 300.0
soil_type = "fine"
[axes]
grade = {grades}
"soil.ci" = {cis}
'''
EXTRA_MAPS = {"cone": "cone: grade x cone index of a fine-grained soil (the cone-index law)"}
AXES = {"band": ("grade", "segment.0.mu_px"), "split": ("grade", "segment.0.mu_px"), "cone": ("grade", "soil.ci")}


def axis_text(lo: float, hi: float, num: int) -> str:
    """A sweep axis ``{ start, stop, num }`` (one value: ``lo``)."""
    return f"{{ start = {lo}, stop = {hi if num > 1 else lo}, num = {num} }}"


def map_spec_text(kind: str, drivelines, seeds, cells: tuple[int, int] = STANDARD_CELLS,
                  vehicle: str | None = None) -> str:
    """The sweep spec (TOML text) of standard map ``kind`` for ``drivelines`` and ``seeds`` (a
    count or a list), on ``cells`` = (grades, frictions) points over the standard ranges (7 × 6;
    ``cone``: its frictions the cone indices over CI_RANGE), with ``vehicle`` (a vehicle file's
    absolute path) or the default vehicle."""
    g, m = cells
    grades = GRADES if g == STANDARD_CELLS[0] else axis_text(*GRADE_RANGE, g)
    if kind in EXTRA_MAPS:               # the cone map: its second axis the soil's cone index
        return CONE_SPEC.format(title=EXTRA_MAPS[kind], drivelines=json.dumps(list(drivelines)),
                                seeds=json.dumps(seeds), grades=grades, cis=axis_text(*CI_RANGE, m),
                                vehicle=f"vehicle = {json.dumps(vehicle)}\n" if vehicle else "")
    title, track, x0, x1 = MAPS[kind]
    mus = MUS if m == STANDARD_CELLS[1] else axis_text(*MU_RANGE, m)
    return SPEC.format(title=title, track=track, x0=x0, x1=x1, drivelines=json.dumps(list(drivelines)),
                       seeds=json.dumps(seeds), grades=grades, mus=mus,
                       vehicle=f"vehicle = {json.dumps(vehicle)}\n" if vehicle else "")
