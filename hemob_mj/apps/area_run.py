"""``hemob area``'s run: the units, the runs their method needs on Dask (durable and
resumable, as sweeps are), the maps of the units and their outputs."""
from __future__ import annotations

import json
from pathlib import Path

from hemob_mj.apps import area_report
from hemob_mj.apps.area import (LAWS, MAIN_LAW, AreaSpec, AreaSpecError, build_surface, class_runs, class_table,
                                cut_units, dual_classes, law_maps, surface_tasks, unit_maps)
from hemob_mj.apps.area_direct import (direct_maps, direct_tasks, route_results, route_scenario, route_tasks, validation,
                                       validation_cells)


def plan(spec: AreaSpec):
    """(the DEM, its units, the spec's fingerprint, the surface's design runs (none for
    ``direct``), the direct runs (and the route's), the held-out units)."""
    dem = spec.load_dem()
    units = cut_units(spec, dem)
    fp = spec.fingerprint()
    if spec.route is not None:             # on the DEM's data, before any run
        dem.check_valid(spec.route.points[:, 0], spec.route.points[:, 1], f"{Path(spec.source).name}: route")
    if spec.method == "surface":
        cells = validation_cells(spec, units, dem, fp)
        return (dem, units, fp, surface_tasks(spec, units, fp),
                direct_tasks(spec, units, fp, cells, "validate") + route_tasks(spec, fp), cells)
    cells = [(int(j), int(i)) for j, i in zip(*units.valid.nonzero())]
    return dem, units, fp, [], direct_tasks(spec, units, fp, cells) + route_tasks(spec, fp), cells


def area_maps(spec: AreaSpec, units, design: list[dict], direct: list[dict], results: dict, cells):
    """(the units' maps, the surface's error on the held-out units (``{}`` for direct runs), the
    design grid for report.md (None for direct runs)) from the runs' ``results``. A class of both
    soil laws runs under each: ``maps`` is MAIN_LAW's there, and ``maps.laws`` each law's
    (hemob_mj.apps.area.law_maps)."""
    laws = LAWS if dual_classes(spec, units) else (MAIN_LAW,)
    if spec.method == "surface":
        surfaces = {law: build_surface(spec, design, results, law) for law in laws}
        by_law = {law: unit_maps(spec, units, S) for law, S in surfaces.items()}
        maps = by_law[MAIN_LAW]
        check = validation(spec, maps, direct_maps(spec, units, direct, results), cells)
        S = surfaces[MAIN_LAW]
        grid = (S.grades, S.sides, sum(len(class_runs(c)) for c in class_table(spec, units).values()))
    else:
        by_law = {law: direct_maps(spec, units, direct, results, law) for law in laws}
        maps, check, grid = by_law[MAIN_LAW], {}, None
    maps.laws = law_maps(spec, units, {law: by_law.get(law, maps) for law in LAWS})
    return maps, check, grid


def area(spec: AreaSpec, out: Path, workers=None, scheduler=None, progress=True, say=print) -> dict:
    """Run what is missing from ``out`` on Dask and write units.csv, the GeoTIFFs, the maps
    and report.md. Returns counts."""
    from hemob_mj.apps.sweep import open_store, run_durable, run_task
    dem, units, fp, design, direct, cells = plan(spec)
    tasks = design + direct
    store = open_store(out, fp, {"spec": json.dumps({"name": spec.name, "source": spec.source})},
                       AreaSpecError, what="area run")
    try:
        have = store.done()
        todo = [t for t in tasks if t["key"] not in have]
        run_durable(store, todo, run_task, workers, scheduler, progress, say, spec.name,
                    f"hemob area: {len(todo)} of {len(tasks)} runs to do")
        results = store.results()
        wall = float(store.meta("wall_time") or 0.0)
    finally:
        store.close()
    route = [t for t in direct if t["kind"] == "route"]
    direct = [t for t in direct if t["kind"] != "route"]
    maps, check, grid = area_maps(spec, units, design, direct, results, cells)
    from hemob_mj.apps.area_nrmm import class_bn, nrmm_units, report_lines
    nu = nrmm_units(spec, units)
    bn = class_bn(design + direct, results)
    written = area_report.write_all(spec, dem, units, grid, maps, out, runs=len(tasks), wall=wall,
                                    nrmm=nu, nrmm_lines=report_lines(spec, units, maps, nu, bn),
                                    validation=check, held_out=len(cells) if spec.method == "surface" else 0,
                                    route=route_results(spec, route, results) if route else None,
                                    route_scenario=route_scenario(spec) if route else None)
    from hemob_mj.apps.area_nrmm import draw_agreement
    drawn = draw_agreement(spec, units, maps, nu, out / "map_nrmm.png")
    if drawn:
        written.append(drawn)
    failed = sum(1 for t in tasks if not str(results.get(t["key"], {}).get("status", "")).startswith("ok"))
    return {"runs": len(tasks), "ran": len(todo), "failed": failed, "wall": wall, "units": int(units.valid.sum()),
            "written": written, "relief": area_report.relief_text(spec, units, short=True)}
