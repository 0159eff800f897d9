"""``hemob area`` beside NRMM: each terrain unit's NRMM verdict (its rating cone index against the
vehicle's VCI_1, :mod:`hemob_mj.physics.nrmm`) set beside the simulated P(go), and their agreement
(docs/area-maps.md, "NRMM beside the simulation").

A unit's RCI comes from the spec's ``ci_raster`` where it has one (the median of the raster over
the unit), else from its class's cone-index soil (``rci``, or ``ci``: a remolding index of 1).
NRMM's verdict is its level rule, RCI ≥ VCI_1 on fine-grained soil: hemob has no published
traction-against-grade relation it could check (docs/cone-index.md), so a unit's grade does not
enter it; the report names the grade where the two disagree on a slope."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hemob_mj.apps.area_report import CAUSES, GO, LAWS, class_laws, class_table, law_ground

MAX_LISTED = 12          # report.md lists at most this many groups of the units where the two differ
SLOPE_NOTED = 0.05       # a grade along of this or more is named as a reason where the two differ


@dataclass
class NrmmUnits:
    """The vehicle's VCI_1 and VCI_50 (kPa), and per unit (ny, nx): ``rci`` (kPa, NaN where none),
    ``margin`` = RCI − VCI_1 (kPa) and ``go`` (object: True, False or None where NRMM has no
    verdict: no RCI, or coarse-grained soil)."""
    vci_1: float
    vci_50: float
    mi: float
    rci: np.ndarray
    margin: np.ndarray
    go: np.ndarray

    def any(self) -> bool:
        return any(g is not None for g in self.go.ravel())


def class_cone_index(cls: dict) -> tuple[float | None, str]:
    """(RCI in kPa or None, soil type) of an area class: its ``rci``, else its ``ci``; ``soil_type``
    (fine where not given)."""
    rci = cls.get("rci", cls.get("ci"))
    return (None if rci is None else float(rci)), (cls.get("soil_type") or "fine")


def nrmm_units(spec, units, vehicle=None) -> NrmmUnits:
    """NRMM's verdict of every unit for the spec's vehicle (or ``vehicle``)."""
    from hemob_mj.physics.nrmm import nrmm_go, vehicle_vci
    if vehicle is None:
        from hemob_mj.inputs.vehicle import load_vehicle
        vehicle = load_vehicle(spec.vehicle)
    r = vehicle_vci(vehicle)
    rci = np.full(units.shape, np.nan)
    kind = np.full(units.shape, "fine", dtype=object)
    if units.rci is not None:
        rci[:] = units.rci
    else:
        for c, cls in class_table(spec, units).items():
            sel = (units.cls == c) if c != -1 else np.ones(units.shape, bool)
            value, soil_type = class_cone_index(cls)
            rci[sel] = np.nan if value is None else value
            kind[sel] = soil_type
    go = np.empty(units.shape, dtype=object)
    for j, i in np.ndindex(units.shape):
        ok = bool(units.valid[j, i]) and math.isfinite(rci[j, i])
        go[j, i] = nrmm_go(float(rci[j, i]), r.vci_1, kind[j, i]) if ok else None
    return NrmmUnits(r.vci_1, r.vci_50, r.mi, rci, rci - r.vci_1, go)


def agreement(rows, threshold: float = GO) -> dict:
    """Per driveline, how NRMM's verdict and the simulation agree over ``rows`` (dicts with
    ``driveline``, ``p_go`` (float, None or NaN off the valid units) and ``nrmm_go`` (True, False or
    None)): the simulation says go where P(go) ≥ ``threshold``. Units without both verdicts are left
    out. Returns {driveline: {"n", "both_go", "both_no_go", "nrmm_only" (NRMM go, simulation no-go),
    "sim_only" (the other way), "share" (agreeing / n; None for n = 0), "differ" (the rows)}}."""
    out: dict = {}
    for r in rows:
        p, g = r.get("p_go"), r.get("nrmm_go")
        if g is None or p is None or (isinstance(p, float) and math.isnan(p)):
            continue
        a = out.setdefault(r["driveline"], {"n": 0, "both_go": 0, "both_no_go": 0, "nrmm_only": 0, "sim_only": 0,
                                            "differ": []})
        sim = p >= threshold
        a["n"] += 1
        if sim and g:
            a["both_go"] += 1
        elif not sim and not g:
            a["both_no_go"] += 1
        else:
            a["nrmm_only" if g else "sim_only"] += 1
            a["differ"].append(r)
    for a in out.values():
        a["share"] = (a["both_go"] + a["both_no_go"]) / a["n"] if a["n"] else None
    return out


def unit_rows(spec, units, maps, nu: NrmmUnits) -> list[dict]:
    """A row per valid unit and driveline: its P(go), NRMM's verdict and what explains a difference
    (the RCI margin, the steepest grade along a heading, the simulation's main no-go cause)."""
    along, _ = units.along_across(spec.headings)
    ny, nx = units.shape
    rows = []
    for d in spec.drivelines:
        for j, i in np.ndindex(units.shape):
            if not units.valid[j, i]:
                continue
            laws = getattr(maps, "laws", None) or {}
            rows.append({"unit": j * nx + i, "driveline": d, "p_go": float(maps.p[d][j, i]), "nrmm_go": nu.go[j, i],
                         "rci": float(nu.rci[j, i]), "margin": float(nu.margin[j, i]),
                         "max_grade": float(along[:, j, i].max()), "cause": _cause(maps, d, j, i),
                         "class": int(units.cls[j, i]), "p_law": {law: float(m.p[d][j, i]) for law, m in laws.items()},
                         "cause_law": {law: _cause(m, d, j, i) for law, m in laws.items()}})
    return rows


def _cause(maps, d: str, j: int, i: int) -> str | None:
    """The main no-go cause of a unit's runs (None where none stopped)."""
    shares = {c: float(maps.causes[d][c][j, i]) for c in CAUSES}
    cause = max(shares, key=shares.get)
    return cause if shares[cause] > 0 else None


def class_bn(tasks, results) -> dict[int, float]:
    """Per class, Brixius's mobility number Bn of its runs on a cone-index soil: each run's
    summary ``bn`` (per wheel, load-weighted) averaged over its wheels, then over the runs."""
    acc: dict = {}
    for t in tasks:
        r = results.get(t["key"]) or {}
        bn = [b for b in ((r.get("summary") or {}).get("bn") or []) if b is not None and math.isfinite(b)]
        if "class" in t and bn:
            acc.setdefault(t["class"], []).append(sum(bn) / len(bn))
    return {c: float(np.mean(v)) for c, v in acc.items()}


def static_sinkage(cls: dict, vehicle) -> float | None:
    """m, the static sinkage of a wheel of the vehicle on a class's Bekker–Wong soil under its
    static wheel load W, as the law's tire meets it before slip (docs/soils.md, "The law"): the
    rigid wheel's z_0 = [3W/((3 − n)·b·k·√d)]^(2/(2n+1)), or the elastic tire's z_e = (p_t/k)^(1/n)
    where that is less (the tire flattens at its inflation plus carcass pressure p_t); k = k_c/b +
    k_φ, b the tire's width, d its diameter (the closed forms of hemob_mj.physics.soil_law). None
    without such a soil."""
    from hemob_mj.inputs.soil_keys import SOIL_KEYS
    from hemob_mj.physics.soil_law import elastic_sinkage, rigid_sinkage
    from hemob_mj.physics.soil_scenario import soil_from
    if "bekker-wong" not in class_laws(cls):
        return None
    w = vehicle.wheel
    b, d = w.tire_width, 2.0 * w.tire_radius
    soil = soil_from(cls.get("soil"), {k: cls[k] for k in SOIL_KEYS if k in cls}, "", "soil", b, "an area class")
    k = soil.k_c / b + soil.k_phi
    return float(min(rigid_sinkage(vehicle.static_wheel_load, soil.n, k, b, d),
                     elastic_sinkage(w.inflation_pressure + w.carcass_pressure, soil.n, k)))


def why(r: dict) -> str:
    """Why NRMM and the simulation differ on a unit, in words."""
    grade = r["max_grade"] >= SLOPE_NOTED
    if r["nrmm_go"]:
        text = f"RCI {r['margin']:+.0f} kPa over VCI_1, yet P(go) is below {GO:g}"
        text += f" (runs stopped: {r['cause']})" if r["cause"] else ""
        return text + (f"; a grade of {r['max_grade']:.2f} along a heading, which NRMM's level rule does not see"
                       if grade else "")
    return (f"RCI {-r['margin']:.0f} kPa below VCI_1, yet the simulated runs go" + (
        f" (on a grade of {r['max_grade']:.2f} along)" if grade else ""))


def report_lines(spec, units, maps, nu: NrmmUnits, bn=None) -> list[str]:
    """report.md's section: the vehicle's VCI, the agreement per driveline, the units that differ;
    with classes of both soil laws, the agreement under each law and where the two laws differ
    (:func:`law_lines`; ``bn``: :func:`class_bn`)."""
    if not nu.any():
        return []
    rows = unit_rows(spec, units, maps, nu)
    return _verdict_lines(spec, units, nu, rows) + law_lines(spec, units, maps, rows, bn or {})


def _verdict_lines(spec, units, nu: NrmmUnits, rows) -> list[str]:
    ag = agreement(rows)
    src = "`ci_raster` (its median over each unit)" if units.rci is not None else "each class's `rci` (or `ci`)"
    if units.rci is not None and (not spec.classes or spec.classes.get("from_ci")):
        # the runs drive a binned cone index: near VCI_1 the two sides can judge different soils
        src += (f"; the runs drive it binned to `ci_step` = {spec.ci_step:g} kPa (each unit's class in units.csv), "
                f"so a unit within {spec.ci_step / 2:g} kPa of VCI_1 may be judged by NRMM on one side of it and "
                "run on the other (a smaller `ci_step` narrows that, with more design runs)")
    out = ["", "## NRMM beside the simulation", "",
           f"NRMM's vehicle cone index of the vehicle: VCI_1 = {nu.vci_1:.1f} kPa, VCI_50 = {nu.vci_50:.1f} kPa "
           f"(mobility index {nu.mi:.1f}; `hemob vci`). A unit's RCI: {src}. NRMM's verdict is its level rule, "
           "RCI ≥ VCI_1 on fine-grained soil (none on coarse-grained soil or without an RCI; units.csv's "
           f"`nrmm_go`); the grade does not enter it. The simulation says go where P(go) ≥ {GO:g}. "
           "`map_nrmm.png` maps where they agree and differ.", "",
           "| driveline | units compared | agree | both go | both no-go | NRMM go, simulation no-go | "
           "NRMM no-go, simulation go |", "|---|---|---|---|---|---|---|"]
    for d in spec.drivelines:
        a = ag.get(d)
        if a is None:
            continue
        out.append(f"| {d} | {a['n']} | {a['share']:.0%} | {a['both_go']} | {a['both_no_go']} | {a['nrmm_only']} | "
                   f"{a['sim_only']} |")
    differ = [r for d in spec.drivelines for r in ag.get(d, {}).get("differ", [])]
    if differ:
        groups: dict = {}
        for r in differ:     # units alike (driveline, RCI, grade, P(go) and reason) make one row
            k = (r["driveline"], round(r["rci"], 1), round(r["max_grade"], 2), round(r["p_go"], 2), why(r))
            groups.setdefault(k, []).append(r)
        keys = sorted(groups, key=lambda k: (-abs(groups[k][0]["margin"]), spec.drivelines.index(k[0]), k))
        out += ["", "Where they differ (units alike grouped, the largest RCI margins first"
                + (f"; {len(keys) - MAX_LISTED} more groups in units.csv" if len(keys) > MAX_LISTED else "") + "):", "",
                "| units | driveline | RCI, kPa | RCI − VCI_1, kPa | steepest grade along | P(go) | why |",
                "|---|---|---|---|---|---|---|"]
        for k in keys[:MAX_LISTED]:
            rs = groups[k]
            r = rs[0]
            ids = ", ".join(str(q["unit"]) for q in rs[:6]) + (f" … ({len(rs)})" if len(rs) > 6 else "")
            out.append(f"| {ids} | {r['driveline']} | {r['rci']:.0f} | {r['margin']:+.0f} | "
                       f"{r['max_grade']:.2f} | {r['p_go']:.2f} | {k[4]} |")
    return out


LAW_WORDS = {"cone-index": "cone-index (Brixius)", "bekker-wong": "Bekker–Wong"}


def law_lines(spec, units, maps, rows, bn: dict) -> list[str]:
    """With classes of both soil laws (each unit run under each): NRMM's agreement with each law's
    P(go) (units.csv's ``p_go_cone_index``, ``p_go_bekker_wong``; each over the units whose class
    has that law), and the units where the two laws put a driveline on different sides of the go
    threshold, with why (each law's main no-go cause, the cone-index runs' Bn, the Bekker–Wong
    soil's static sinkage)."""
    classes = class_table(spec, units)
    dual = [c for c, cls in classes.items() if len(class_laws(cls)) == 2]
    if not dual or not getattr(maps, "laws", None):
        return []
    names = ", ".join(str(c) for c in dual)
    out = ["", "### Under each soil law", "",
           f"{'Class' if len(dual) == 1 else 'Classes'} {names} give{'s' if len(dual) == 1 else ''} both a "
           f"Bekker–Wong soil and a cone index: each of {'its' if len(dual) == 1 else 'their'} units ran under "
           "each law, with the same design grid, "
           "seeds and drivelines (`p_go` above is the cone-index law's, the law NRMM's cone index belongs to; "
           "units.csv's `p_go_cone_index` and `p_go_bekker_wong` give each). NRMM's verdict against each law's "
           "P(go), over the units whose class has that law:", "",
           "| law | driveline | units compared | agree | both go | both no-go | NRMM go, simulation no-go | "
           "NRMM no-go, simulation go |", "|---|---|---|---|---|---|---|---|"]
    for law in LAWS:
        ag = agreement([dict(r, p_go=r["p_law"].get(law, math.nan)) for r in rows])
        for d in spec.drivelines:
            a = ag.get(d)
            if a is not None:
                out.append(f"| {LAW_WORDS[law]} | {d} | {a['n']} | {a['share']:.0%} | {a['both_go']} | "
                           f"{a['both_no_go']} | {a['nrmm_only']} | {a['sim_only']} |")
    mine = [r for r in rows if r["class"] in dual and all(math.isfinite(r["p_law"].get(law, math.nan)) for law in LAWS)]
    differ = [r for r in mine if (r["p_law"]["cone-index"] >= GO) != (r["p_law"]["bekker-wong"] >= GO)]
    n_units = len({r["unit"] for r in mine})
    if not differ:
        return out + ["", f"The two laws put every driveline on the same side of P(go) = {GO:g} on all "
                      f"{n_units} units of {'that class' if len(dual) == 1 else 'those classes'}."]
    from hemob_mj.inputs.vehicle import load_vehicle
    v = load_vehicle(spec.vehicle)
    z0 = {c: static_sinkage(law_ground(classes[c], "bekker-wong"), v) for c in dual}
    groups: dict = {}
    for r in differ:
        k = (r["driveline"], r["class"], round(r["p_law"]["cone-index"], 2), round(r["p_law"]["bekker-wong"], 2),
             round(r["max_grade"], 2), law_why(r, bn.get(r["class"]), z0[r["class"]]))
        groups.setdefault(k, []).append(r)
    keys = sorted(groups, key=lambda k: (spec.drivelines.index(k[0]), k[1:]))
    out += ["", f"Where the two laws differ ({len({r['unit'] for r in differ})} of {n_units} units, a driveline on "
            f"different sides of {GO:g}; units alike grouped"
            + (f", {len(keys) - MAX_LISTED} more groups in units.csv" if len(keys) > MAX_LISTED else "") + "):", "",
            "| units | driveline | class | P(go) cone-index | P(go) Bekker–Wong | steepest grade along | why |",
            "|---|---|---|---|---|---|---|"]
    for k in keys[:MAX_LISTED]:
        rs = groups[k]
        ids = ", ".join(str(q["unit"]) for q in rs[:6]) + (f" … ({len(rs)})" if len(rs) > 6 else "")
        out.append(f"| {ids} | {k[0]} | {k[1]} | {k[2]:.2f} | {k[3]:.2f} | {k[4]:.2f} | {k[5]} |")
    return out


def law_why(r: dict, bn: float | None, z0: float | None) -> str:
    """Why the two laws differ on a unit, in words: the law whose runs stop and their main cause,
    and each law's measure of the soil (Brixius's Bn of the cone-index runs, the static sinkage on
    the Bekker–Wong soil: :func:`static_sinkage`)."""
    cone_goes = r["p_law"]["cone-index"] >= GO
    stops = "bekker-wong" if cone_goes else "cone-index"
    cause = r["cause_law"].get(stops)
    soil = ([f"Bn {bn:.1f} on the cone-index soil (its runs' mean)"] if bn is not None else []) + (
        [f"static sinkage {100 * z0:.1f} cm on the Bekker–Wong soil"] if z0 is not None else [])
    return (f"the {LAW_WORDS[stops]} runs stop" + (f" ({cause})" if cause else "") +
            f", the {LAW_WORDS['cone-index' if stops == 'bekker-wong' else 'bekker-wong']} ones go"
            + (f"; {', '.join(soil)}" if soil else ""))


# the categories of map_nrmm.png: (code, label, colour)
KINDS = ((0, "both go", "#1a9850"), (1, "both no-go", "#7f7f7f"), (2, "NRMM go, simulation no-go", "#f46d43"),
         (3, "NRMM no-go, simulation go", "#4575b4"))


def agreement_grid(units, p: np.ndarray, go: np.ndarray, threshold: float = GO) -> np.ndarray:
    """Per unit (ny, nx): the KINDS code of NRMM's verdict beside the simulation's (P(go) ≥
    ``threshold``), NaN where either has none."""
    out = np.full(units.shape, np.nan)
    for j, i in np.ndindex(units.shape):
        g = go[j, i]
        if g is None or not units.valid[j, i] or not math.isfinite(p[j, i]):
            continue
        sim = p[j, i] >= threshold
        out[j, i] = 0 if (sim and g) else 1 if (not sim and not g) else 2 if g else 3
    return out


def draw_agreement(spec, units, maps, nu: NrmmUnits, path) -> str | None:
    """map_nrmm.png: per driveline, where NRMM's verdict and the simulation agree and the two ways
    they differ, over the units' grid (none without an NRMM verdict anywhere)."""
    if not nu.any():
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    ny, nx = units.shape
    km = 1e-3
    ext = [units.x0 * km, (units.x0 + nx * units.size) * km, units.y0 * km, (units.y0 + ny * units.size) * km]
    n = len(spec.drivelines)
    fig, axes = plt.subplots(1, n, figsize=(3.9 * n + 0.5, 4.2), squeeze=False, constrained_layout=True)
    cmap = ListedColormap([c for _, _, c in KINDS])
    for k, d in enumerate(spec.drivelines):
        ax = axes[0, k]
        grid = agreement_grid(units, maps.p[d], nu.go)
        ok = np.isfinite(grid)
        share = float(np.mean(grid[ok] <= 1)) if ok.any() else float("nan")
        ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=-0.5, vmax=3.5, origin="lower", extent=ext,
                  interpolation="nearest")
        ax.set_title(f"{d}: NRMM and simulation agree on {share:.0%}", fontsize=9)
        ax.set_xlabel("x east, km")
        ax.set_ylabel("y north, km")
    fig.legend(handles=[Patch(color=c, label=lb) for _, lb, c in KINDS], loc="lower center", ncol=4, fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, -0.06))
    fig.suptitle(f"{spec.name}: NRMM's verdict (RCI ≥ VCI_1 = {nu.vci_1:.0f} kPa, level rule) beside P(go) ≥ {GO:g}",
                 fontsize=9)
    tmp = path.with_name(path.stem + ".part.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path.name
