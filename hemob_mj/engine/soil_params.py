"""A scenario's soils as parameters (docs/soils.md, docs/cone-index.md), in the layout of the
engine plugin's ``hemob_params`` (src/hemob.h) and of a run's P (kstate.PARAMS)."""
from __future__ import annotations


def soil_params(p, scenario, vehicle, plugin: bool = False) -> None:
    """The tire–terrain law of the scenario's [soil] table and of its segments', patches' and
    classes' soils into ``p`` (parameters by name); the patches' and classes' soils are
    looked up through the terrain's maps (Terrain.soil_patch). ``plugin``: ``p`` is the
    plugin's, which also takes cone-index soils (soil_law, soil_ci); P has no rows for those."""
    from hemob_mj.physics.cone_index import ConeSoil
    from hemob_mj.physics.soil_law import NRUT
    from hemob_mj.physics.terrain import patch_soils_of, soils_of
    w = vehicle.wheel
    course, segs = soils_of(scenario, w.tire_width)
    pats = patch_soils_of(scenario, w.tire_width)
    rows: list = []

    def row(soil):
        if soil not in rows:
            rows.append(soil)
        return rows.index(soil)
    p.soil_course = -1.0 if course is None else row(course)
    for j, (x0, x1, side, soil) in enumerate(segs):
        p.soil_seg[4 * j:4 * j + 4] = x0, x1, {"both": 0.0, "left": 1.0, "right": 2.0}[side], row(soil)
    p.soil_nseg = len(segs)
    for j, soil in enumerate(pats):
        p.soil_pat[j] = row(soil)
    p.soil_map = 1.0 if pats else 0.0
    for j, soil in enumerate(rows):
        if not isinstance(soil, ConeSoil):
            p.soil_tab[6 * j:6 * j + 6] = soil.array()
        elif plugin:
            p.soil_law[j], p.soil_ci[j] = soil.law_code, soil.ci * 1e3      # Pa
    if plugin:
        p.tire_h = w.section_h
    p.soil = 1.0 if rows else 0.0
    p.tire_b, p.tire_p = w.tire_width, w.inflation_pressure + w.carcass_pressure
    p.rut_dx = max(0.05, 2.0 * vehicle.geometry.wheelbase / NRUT)   # the ring spans 2 wheelbases


def has_cone_index(scenario) -> bool:
    """Whether the scenario sets a cone-index soil anywhere (docs/cone-index.md)."""
    from hemob_mj.physics.cone_index import ConeSoil
    from hemob_mj.physics.terrain import patch_soils_of, soils_of
    if scenario is None:
        return False
    course, segs = soils_of(scenario, None)
    found = [course, *(q[3] for q in segs), *patch_soils_of(scenario, None)]
    return any(isinstance(s, ConeSoil) for s in found)
