"""The two standard mobility maps of docs/mobility-maps.md, as sweep specs.

(a) ``band``: grade × μ_px of a full-width low-friction band (x = 10…30 m) that the vehicle
must cross on a rough meadow course; (b) ``split``: grade × μ_px of a low-friction left
track (split friction), the right track on meadow (μ_px 0.65). The speed protocol at
V* = 4 m/s, goal 30 m within 30 s. ``scripts/mobility_maps.py`` draws them for the
study's drivelines; ``hemob bench`` scores every driveline on them.
"""
from __future__ import annotations

import json

# the standard grid: 7 grades × 6 frictions (42 cells a map)
GRADE_RANGE = (0.0, 0.30)
MU_RANGE = (0.1, 0.6)
STANDARD_CELLS = (7, 6)
DEFAULT_SEEDS = 2            # hemob bench's terrain realizations a cell (here: `hemob --help` needs no numba)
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


def axis_text(lo: float, hi: float, num: int) -> str:
    """A sweep axis ``{ start, stop, num }`` (one value: ``lo``)."""
    return f"{{ start = {lo}, stop = {hi if num > 1 else lo}, num = {num} }}"


def map_spec_text(kind: str, drivelines, seeds, cells: tuple[int, int] = STANDARD_CELLS,
                  vehicle: str | None = None) -> str:
    """The sweep spec (TOML text) of standard map ``kind`` (``band`` or ``split``) for
    ``drivelines`` and ``seeds`` (a count or a list), on ``cells`` = (grades, frictions)
    points over the standard ranges (7 × 6: the maps of docs/mobility-maps.md), with
    ``vehicle`` (a vehicle file's absolute path) or the default vehicle."""
    title, track, x0, x1 = MAPS[kind]
    g, m = cells
    grades = GRADES if g == STANDARD_CELLS[0] else axis_text(*GRADE_RANGE, g)
    mus = MUS if m == STANDARD_CELLS[1] else axis_text(*MU_RANGE, m)
    return SPEC.format(title=title, track=track, x0=x0, x1=x1, drivelines=json.dumps(list(drivelines)),
                       seeds=json.dumps(seeds), grades=grades, mus=mus,
                       vehicle=f"vehicle = {json.dumps(vehicle)}\n" if vehicle else "")
