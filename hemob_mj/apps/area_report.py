"""What ``hemob area`` writes: units.csv, GeoTIFFs of P(go) and the speed made good on the
units' grid (rasterio, in the DEM's CRS), maps over a hillshade and report.md."""
from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

CAUSES = ("traction", "rollover", "contact", "off_route", "timeout", "error")   # no-go causes
GRADE_LIMIT = 0.6              # the scenario's grade range: steeper units are clipped to it
GO = 0.9          # the go threshold of the maps' contour and the report's shares


def write_all(spec, dem, units, design, maps, out: Path, runs: int, wall: float, validation=None,
              held_out: int = 0, route=None, route_scenario=None, nrmm=None, nrmm_lines=()) -> list[str]:
    """``design``: (grade levels, side-slope levels, the number of classes), None for direct
    runs; ``validation``: the surface's error on ``held_out`` units (area_direct.validation);
    ``route``: the route's runs (area_direct.route_results) and the scenario they ran;
    ``nrmm``: NRMM's verdict per unit (area_nrmm.NrmmUnits) and ``nrmm_lines`` report.md's section."""
    names = [write_units_csv(spec, dem, units, maps, out / "units.csv", nrmm)]
    names += write_geotiffs(spec, dem, units, maps, out)
    names.append(draw_maps(spec, dem, units, maps, out / "map_p_go.png"))
    if route is not None:
        names += write_route(spec, dem, route, route_scenario, out)
    names.append(write_report(spec, dem, units, design, maps, out / "report.md", runs, wall, validation or {},
                              held_out, route, list(nrmm_lines)))
    return names


# ------------------------------------------------------------------ the route
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def scenario_toml(sc: dict) -> str:
    """A scenario (keys, then its tables) as TOML text, for ``hemob simulate`` / ``render``."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in sc.items() if not isinstance(v, dict)]
    for k, v in sc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def write_route(spec, dem, rows, sc, out: Path) -> list[str]:
    """route.csv (a row per run), route.toml (the scenario the runs drove: ``hemob render
    --terrain route.toml --driveline …`` shows one) and route_map.png (where each stopped)."""
    tmp = out / "route.csv.part"
    keys = ["driveline", "seed", "status", "go", "s_reached", "route_length", "stop_x", "stop_y", "time",
            "no_go_cause"]
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r[k] is None else r[k]) for k in keys})
    tmp.replace(out / "route.csv")
    sc = dict(sc)
    # the DEM relative to route.toml's folder (so the two can move together); absolute only
    # where no relative path exists (another drive)
    dem_path = Path(sc["terrain"]["dem"]).resolve()
    try:
        rel = os.path.relpath(dem_path, out.resolve())
    except ValueError:
        rel = str(dem_path)
    sc["terrain"] = {**sc["terrain"], "dem": Path(rel).as_posix()}
    (out / "route.toml").write_text(scenario_toml(sc))
    return ["route.csv", "route.toml", draw_route(spec, dem, rows, out / "route_map.png")]


def draw_route(spec, dem, rows, path: Path) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource
    from matplotlib.transforms import ScaledTranslation
    pts = spec.route.points
    pad = 150.0
    x0, x1 = pts[:, 0].min() - pad, pts[:, 0].max() + pad
    y0, y1 = pts[:, 1].min() - pad, pts[:, 1].max() + pad
    gx, gy = dem.nodes()
    x0, x1, y0, y1 = max(x0, gx[0]), min(x1, gx[-1]), max(y0, gy[0]), min(y1, gy[-1])
    step = max((x1 - x0) / 400, (y1 - y0) / 400, 1.0)
    xs, ys = np.arange(x0, x1, step), np.arange(y0, y1, step)
    shade = LightSource(azdeg=315, altdeg=45).hillshade(dem.heights(xs, ys, spec.z_scale), vert_exag=2.0,
                                                         dx=step, dy=step)
    fig, ax = plt.subplots(figsize=(7.5, 6.5), constrained_layout=True)
    km = 1e-3
    ax.imshow(shade, cmap="gray", origin="lower", extent=[x0 * km, x1 * km, y0 * km, y1 * km], vmin=0, vmax=1)
    ax.plot(pts[:, 0] * km, pts[:, 1] * km, "-", color="#1f77b4", lw=2, label="route")
    ax.plot(pts[0, 0] * km, pts[0, 1] * km, "o", color="#1f77b4", ms=7, mec="white", label="start")
    ax.plot(pts[-1, 0] * km, pts[-1, 1] * km, "s", mfc="none", mec="#1f77b4", ms=9, mew=1.5, label="end")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"][1:]
    for k, d in enumerate(spec.drivelines):
        mine = [r for r in rows if r["driveline"] == d]
        n_go = sum(r["go"] for r in mine)
        stops = [r for r in mine if not r["go"]]
        goes = [r for r in mine if r["go"]]
        label = f"{d}: {n_go}/{len(mine)} reached the end"
        if stops:
            ax.plot([r["stop_x"] * km for r in stops], [r["stop_y"] * km for r in stops], "x",
                    color=colors[k % len(colors)], ms=10, mew=2.5,
                    label=label + (" (★ at the end, x: stopped)" if goes else " (x: stopped)"))
            for r in stops:
                ax.annotate(r["no_go_cause"] or "?", (r["stop_x"] * km, r["stop_y"] * km), fontsize=7,
                            xytext=(4, 4), textcoords="offset points", color=colors[k % len(colors)])
        if goes:
            # the runs that reached the end: a filled marker at the route's end, one per
            # driveline side by side (each ringed in white so that it reads over the relief)
            ox, oy = _end_offset(pts, k, len(spec.drivelines))
            shift = ax.transData + ScaledTranslation(ox / 72, oy / 72, fig.dpi_scale_trans)
            ex, ey = pts[-1, 0] * km, pts[-1, 1] * km
            ax.plot(ex, ey, "*", color=colors[k % len(colors)], ms=15, mec="white", mew=1.2, zorder=5,
                    transform=shift, label=label + " (★ at the end)" if not stops else None)
            ax.annotate(f"{len(goes)}/{len(mine)}", (ex, ey), fontsize=7, xytext=(ox + 8, oy - 3),
                        textcoords="offset points", color=colors[k % len(colors)], weight="bold", zorder=5)
        if not stops and not goes:
            ax.plot([], [], "x", color=colors[k % len(colors)], label=label)
    ax.set_xlabel("x east, km")
    ax.set_ylabel("y north, km")
    ax.set_title(f"{spec.name}: the route ({rows[0]['route_length'] / 1e3:.2f} km), where each run stopped"
                 if rows else spec.name, fontsize=10)
    ax.legend(fontsize=8, loc="best")
    tmp = path.with_suffix(".part.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path.name


END_MARK_GAP = 16.0     # pt, between the drivelines' "reached the end" markers


def _end_offset(pts, k: int, n: int) -> tuple[float, float]:
    """Where driveline ``k`` of ``n`` marks its runs that reached the end, in points from the
    route's end: the drivelines side by side across its last leg, END_MARK_GAP apart (no
    marker hides another, at any scale of the map)."""
    d = pts[-1, :2] - pts[-2, :2]
    d = d / max(float(np.hypot(*d)), 1e-9)
    o = END_MARK_GAP * (k - (n - 1) / 2) * np.array([-d[1], d[0]])
    return float(o[0]), float(o[1])


def _route_lines(spec, rows) -> list[str]:
    if not rows:
        return []
    out = ["", "## The route", "",
           f"{rows[0]['route_length']:.0f} m through {len(spec.route.points)} waypoints, driven by each driveline "
           f"with each seed at {spec.speed:g} m/s commanded (`route.csv`, `route_map.png`; "
           "`hemob render --terrain route.toml --driveline NAME` shows a run):", "",
           "| driveline | reached the end | mean distance made, m | where the others stopped (m along the route: cause) |",
           "|---|---|---|---|"]
    for d in spec.drivelines:
        mine = [r for r in rows if r["driveline"] == d]
        stops = "; ".join(f"{r['s_reached']:.0f}: {r['no_go_cause']}" for r in mine if not r["go"]) or "—"
        out.append(f"| {d} | {sum(r['go'] for r in mine)}/{len(mine)} | "
                   f"{np.mean([r['s_reached'] for r in mine]):.0f} | {stops} |")
    return out


def write_units_csv(spec, dem, units, maps, path: Path, nrmm=None) -> str:
    """One row per unit and driveline: where it is, its slopes and soil, P(go) and speed, NRMM's
    verdict (``nrmm``: area_nrmm.NrmmUnits; empty cells where it has none) and P(go) under each
    soil law its class's ground has (``maps.laws``; empty under a law it has not)."""
    xc, yc = units.centres()
    ny, nx = units.shape
    along, across = units.along_across(spec.headings)
    names = {c: class_name(ground(spec, c)).replace("`", "") for c in np.unique(units.cls).tolist()}
    tmp = path.with_suffix(".csv.part")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["unit", "col", "row", "x", "y", "easting", "northing", "driveline", "valid", "p_go", "p_go_se",
                    "speed_made_good", *[f"share_{c}" for c in CAUSES], "slope", "max_grade_along",
                    "max_side_slope", "roughness", "class", "class_name", "rci", "rci_margin", "nrmm_go",
                    *[f"p_go_{law.replace('-', '_')}" for law in LAWS]])
        laws = getattr(maps, "laws", None) or {}
        for j in range(ny):
            for i in range(nx):
                for d in spec.drivelines:
                    ok = bool(units.valid[j, i])
                    f = (lambda a: _num(a[j, i])) if ok else (lambda a: "")
                    e, n = dem.to_crs(xc[i], yc[j])
                    w.writerow([j * nx + i, i, j, f"{xc[i]:.3f}", f"{yc[j]:.3f}", f"{e:.10g}", f"{n:.10g}", d, int(ok),
                                f(maps.p[d]), f(maps.se[d]), f(maps.v[d]), *[f(maps.causes[d][c]) for c in CAUSES],
                                _num(units.slope()[j, i]), _num(along[:, j, i].max()),
                                _num(across[:, j, i].max()), _num(units.rough[j, i]),
                                "" if units.cls[j, i] == -1 else int(units.cls[j, i]),
                                names[int(units.cls[j, i])], *_nrmm_cells(nrmm, j, i),
                                *[_cell(laws[law].p[d], j, i) if law in laws and ok else "" for law in LAWS]])
    tmp.replace(path)
    return path.name


def _nrmm_cells(nrmm, j: int, i: int) -> list[str]:
    """units.csv's ``rci``, ``rci_margin`` (kPa) and ``nrmm_go`` (true / false) of a unit; empty without."""
    if nrmm is None or not math.isfinite(nrmm.rci[j, i]):
        return ["", "", ""]
    g = nrmm.go[j, i]
    return [_num(nrmm.rci[j, i]), _num(nrmm.margin[j, i]), "" if g is None else ("true" if g else "false")]


def _cell(a, j: int, i: int) -> str:
    """A unit's value of ``a``, empty where it is NaN (a per-law P(go) where its class has no such law)."""
    return _num(a[j, i]) if math.isfinite(a[j, i]) else ""


def _num(x) -> str:
    """A unit's value in units.csv: 6 significant digits; 0 below 1e-9, a rounding artefact (a
    P(go) is a share of at most 1000 seeds × 72 headings; a slope of 1e-9 is level)."""
    return f"{x if abs(x) >= 1e-9 else 0.0:.6g}"


def write_geotiffs(spec, dem, units, maps, out: Path) -> list[str]:
    """p_go_<driveline>.tif and speed_<driveline>.tif: float32, NaN off the valid units, on
    the units' grid in the DEM's CRS (none for a bare array)."""
    import rasterio
    from rasterio.transform import from_origin
    ny, nx = units.shape
    west, north = dem.to_crs(units.x0, units.y0 + ny * units.size)
    _, _, sx, sy = dem.geo
    tr = from_origin(float(west), float(north), units.size * sx, units.size * sy)
    names = []
    for d in spec.drivelines:
        for what, arr in (("p_go", maps.p[d]), ("speed", maps.v[d])):
            name = f"{what}_{d}.tif"
            tmp = out / (name + ".part")
            with rasterio.open(tmp, "w", driver="GTiff", height=ny, width=nx, count=1, dtype="float32",
                               crs=dem.crs, transform=tr, nodata=float("nan")) as dst:
                dst.write(np.flipud(arr).astype(np.float32), 1)       # row 0 north
                dst.update_tags(driveline=d, quantity=what, units="1" if what == "p_go" else "m/s",
                                hemob_area=spec.name)
            tmp.replace(out / name)
            names.append(name)
    return names


def _hillshade(spec, dem, units):
    from matplotlib.colors import LightSource
    ny, nx = units.shape
    step = max(min(dem.cell_x, units.size / 4), 1.0)
    xs = np.arange(units.x0, units.x0 + nx * units.size + step / 2, step)
    ys = np.arange(units.y0, units.y0 + ny * units.size + step / 2, step)
    z = dem.heights(xs, ys, spec.z_scale)
    return LightSource(azdeg=315, altdeg=45).hillshade(z, vert_exag=2.0, dx=step, dy=step), z


def nice_step(span: float, n: int = 8) -> float:
    """A round interval (1, 2 or 5 × 10^k) giving about ``n`` steps over ``span``."""
    if not span > 0:
        return 1.0
    raw = span / n
    e = 10.0 ** math.floor(math.log10(raw))
    return next(m * e for m in (1.0, 2.0, 5.0, 10.0) if m * e >= raw)


BORDER_MIN_PX = 5.0      # a unit this many pixels across or more gets its border drawn


def draw_maps(spec, dem, units, maps, path: Path) -> str:
    """P(go) of each driveline with its 90 % line (the top row), and the gain in P(go) of
    each over the first (below, on a scale of the largest gain). The values are opaque:
    the relief shows as the hillshade around the valid units and as grey elevation lines,
    never as a tint of the colour that encodes a value. The units' borders are drawn (the
    figure's resolution raised until a unit is BORDER_MIN_PX pixels across, up to 300 dpi),
    and the 90 % line follows the units' edges."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from hemob_mj.apps.mapdraw import draw_cell_borders, draw_go_boundary
    shade, z = _hillshade(spec, dem, units)
    limits = quasi_static(spec, units)
    ny, nx = units.shape
    km = 1e-3
    ext = [units.x0 * km, (units.x0 + nx * units.size) * km, units.y0 * km, (units.y0 + ny * units.size) * km]
    xe = (units.x0 + np.arange(nx + 1) * units.size) * km
    ye = (units.y0 + np.arange(ny + 1) * units.size) * km
    first, n = spec.drivelines[0], len(spec.drivelines)
    rows = 2 if n > 2 else 1                   # two drivelines: their gain in the same row
    cols = n + 1 if n == 2 else n
    fig, axes = plt.subplots(rows, cols, figsize=(3.9 * cols + 1.0, 3.9 * rows), squeeze=False,
                             constrained_layout=True)
    panel_in = 2.9                                # about a panel's width, inches
    dpi = float(np.clip(BORDER_MIN_PX * max(nx, ny) / panel_in, 110, 300))
    borders = panel_in * dpi / max(nx, ny) >= BORDER_MIN_PX
    zs = z[np.isfinite(z)]
    step = nice_step(float(zs.max() - zs.min())) if zs.size else 1.0
    zx = np.linspace(ext[0], ext[1], z.shape[1])
    zy = np.linspace(ext[2], ext[3], z.shape[0])
    levels = np.arange(math.floor(zs.min() / step) * step, zs.max() + step, step) if zs.size else []

    def base(ax, title):
        ax.imshow(shade, cmap="gray", origin="lower", extent=ext, vmin=0, vmax=1, zorder=0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x east, km")
        ax.set_ylabel("y north, km")

    def over(ax):
        """What goes over the values: the elevation lines and the units' borders."""
        if len(levels) > 1:
            ax.contour(zx, zy, z, levels=levels, colors="0.15", linewidths=0.35, alpha=0.6, zorder=2)
        if borders:
            draw_cell_borders(ax, xe, ye, units.valid, color="0.45", lw=0.2)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])

    for k, d in enumerate(spec.drivelines):
        ax = axes[0, k]
        base(ax, f"{d}: P(go), {_share(maps.p[d], units):.0%} of the units at ≥ {GO:.0%}")
        im = ax.imshow(np.ma.masked_invalid(maps.p[d]), cmap="RdYlGn", vmin=0, vmax=1, origin="lower",
                       extent=ext, interpolation="nearest", zorder=1)
        over(ax)
        draw_go_boundary(ax, xe, ye, np.where(units.valid, maps.p[d], np.nan), GO, lw=1.0)
        lims, below = limits[d]
        if not lims:           # every unit of a soil class: no Eq. 15 limit to hatch or name
            continue
        _hatch(ax, units, below, km)
        ax.legend(handles=[Patch(facecolor="none", edgecolor="k", hatch="///", label="beyond the quasi-static "
                                 f"limit\ntan θ ≤ {limit_text(lims, by_class=True)} "
                                 f"({plural(int(below.sum()), 'unit')})")],
                  loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=6, frameon=False)
    fig.colorbar(im, ax=axes[0, :n].tolist(), shrink=0.85, label="P(go); black line: 90 %")
    if n == 2:
        g = maps.p[spec.drivelines[1]] - maps.p[first]
        top = math.ceil(max(float(np.nanmax(np.abs(g))) if np.isfinite(g).any() else 0.0, 0.05) * 20) / 20
        base(axes[0, 2], f"gain in P(go): {spec.drivelines[1]} − {first}")
        gi = axes[0, 2].imshow(np.ma.masked_invalid(g), cmap="PuOr", vmin=-top, vmax=top,
                               origin="lower", extent=ext, interpolation="nearest", zorder=1)
        over(axes[0, 2])
        fig.colorbar(gi, ax=axes[0, 2], shrink=0.85, label="ΔP(go)")
    if rows == 2:
        gains = {d: maps.p[d] - maps.p[first] for d in spec.drivelines[1:]}
        top = max([float(np.nanmax(np.abs(g))) for g in gains.values() if np.isfinite(g).any()] + [0.05])
        top = math.ceil(top * 20) / 20
        axes[1, 0].set_axis_off()
        axes[1, 0].text(0.5, 0.5, f"the gains over\n{first}", ha="center", va="center", fontsize=10,
                        transform=axes[1, 0].transAxes)
        for k, (d, g) in enumerate(gains.items()):
            ax = axes[1, k + 1]
            base(ax, f"gain in P(go): {d} − {first}")
            gi = ax.imshow(np.ma.masked_invalid(g), cmap="PuOr", vmin=-top, vmax=top,
                           origin="lower", extent=ext, interpolation="nearest", zorder=1)
            over(ax)
        fig.colorbar(gi, ax=axes[1, :].tolist(), shrink=0.85, label="ΔP(go)")
    outline = ("grey outlines: the units" if borders else
               f"units under {BORDER_MIN_PX:g} px at this scale, not outlined")
    import textwrap
    width = int(fig.get_figwidth() * 13)          # characters of 9 pt text across the figure
    head = f"{spec.name}: {plural(int(units.valid.sum()), 'unit')} of {units.size:g} m, " \
           f"{plural(spec.headings, 'heading')}"
    key = (f"black: the 90 % line along the units' edges; grey lines: elevation every {step:g} m; {outline}; "
           "hillshade outside the valid units")
    # the title and key above the panels, outside the constrained layout's box (inside, a second
    # line runs into the panels' titles); bbox_inches="tight" saves them and the legends
    fig.text(0.5, 1.015, "\n".join(textwrap.wrap(head, width) + textwrap.wrap(key, width)), ha="center",
             va="bottom", fontsize=9)
    tmp = path.with_suffix(".part.png")
    fig.savefig(tmp, dpi=dpi, bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)
    tmp.replace(path)
    return path.name


def _hatch(ax, units, sel, km) -> None:
    """Hatching over the units ``sel`` (each unit's square, merged into one path)."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath
    verts, codes = [], []
    for j, i in zip(*np.nonzero(sel)):
        x0, y0 = (units.x0 + i * units.size) * km, (units.y0 + j * units.size) * km
        s = units.size * km
        verts += [(x0, y0), (x0 + s, y0), (x0 + s, y0 + s), (x0, y0 + s), (x0, y0)]
        codes += [MPath.MOVETO, MPath.LINETO, MPath.LINETO, MPath.LINETO, MPath.CLOSEPOLY]
    if verts:
        ax.add_patch(PathPatch(MPath(verts, codes), facecolor="none", edgecolor="k", hatch="///", lw=0.0,
                               alpha=0.6))


def plural(n: int, noun: str) -> str:
    """``n noun``, the noun plural but for one: "1 heading", "8 headings", "2 classes"."""
    return f"{n} {noun}" + ("" if n == 1 else "es" if noun.endswith("s") else "s")


def _share(p, units) -> float:
    ok = units.valid & np.isfinite(p)
    return float(np.mean(p[ok] >= GO)) if ok.any() else math.nan


def soil_class(cls: dict) -> bool:
    """Whether a class (hemob_mj.apps.area._class_of's table) sets a soil (Bekker–Wong, cone-index or both)."""
    return bool(set(cls) - {"base", "mu_px", "k", "f_r"})


LAWS = ("cone-index", "bekker-wong")     # the soil laws a class may set, by their [soil] law names
MAIN_LAW = "cone-index"                  # a class under both: the law of units.csv's p_go (docs/area-maps.md)
_LAW_KEYS = {"cone-index": ("ci", "rci", "soil_type"), "bekker-wong": ("soil", "n", "k_c", "k_phi", "c", "phi", "K")}


def class_laws(cls: dict) -> tuple[str, ...]:
    """The soil laws of a class's ground, in LAWS' order: none (Eq. 15), one, or both (a class
    that gives a Bekker–Wong soil and a cone index: its units run under each law)."""
    return tuple(law for law in LAWS if any(k in cls for k in _LAW_KEYS[law]))


def law_ground(cls: dict, law: str | None) -> dict:
    """A class's ground under ``law``: for a class of both laws, its ``base`` and that law's keys
    only (the same table as a class of that soil alone); any other class as it is."""
    if law is None or len(class_laws(cls)) < 2:
        return cls
    return {k: v for k, v in cls.items() if k == "base" or k in _LAW_KEYS[law]}


def class_runs(cls: dict) -> list[tuple[str | None, dict]]:
    """(law, ground) of each set of runs a class needs: [(None, cls)], or a class of both laws'
    two, MAIN_LAW's first."""
    if len(class_laws(cls)) < 2:
        return [(None, cls)]
    return [(law, law_ground(cls, law)) for law in LAWS]


def class_name(cls: dict) -> str:
    """A class's ground in words: its preset, its values, its Bekker–Wong or its cone-index soil
    (a class of both: the two, each law's runs beside the other's)."""
    if len(class_laws(cls)) == 2:
        return " / ".join(class_name(law_ground(cls, law)) for law in reversed(LAWS)) + ", under each law"
    cone = [k for k in ("ci", "rci") if k in cls]
    if cone:
        return f"cone-index {cone[0].upper()} {cls[cone[0]]:g} kPa ({cls.get('soil_type', 'fine')}-grained)"
    if soil_class(cls):
        given = {k: v for k, v in cls.items() if k not in ("base", "soil")}
        return f"Bekker–Wong {cls.get('soil', 'soil of its values')}" + (f" ({', '.join(f'{k} {v:g}' for k, v in given.items())})"
                                                              if given and "soil" in cls else "")
    vals = {k: cls[k] for k in ("mu_px", "k", "f_r") if k in cls}
    return f"`{cls['base']}`" + (f" ({', '.join(f'{k} {v:g}' for k, v in vals.items())})" if vals else "")


def class_lines(spec, units, maps) -> list[str]:
    """With a ``[classes]`` raster: each class's ground, its units and each driveline's share
    of them at P(go) ≥ 90 % and mean P(go)."""
    if not spec.classes:
        return []
    out = ["", "## By class", "", "| class | ground | units | " + " | ".join(
        f"{d}: at ≥ 90 % / mean P(go)" for d in spec.drivelines) + " |",
           "|---|---|---|" + "---|" * len(spec.drivelines)]
    for c, cls in class_table(spec, units).items():
        sel = units.valid & (units.cls == c)
        if not sel.any():
            continue
        out.append(f"| {c} | {class_name(cls)} | {int(sel.sum())} | " + " | ".join(
            f"{np.mean(maps.p[d][sel] >= GO):.1%} / {np.mean(maps.p[d][sel]):.3f}" for d in spec.drivelines) + " |")
    return out


def _slope_bins(units):
    s = units.slope()
    edges = [0.0, 0.1, 0.2, 0.3, 0.4, np.inf]
    return [(f"{a:g}–{b:g}" if np.isfinite(b) else f"≥{a:g}", units.valid & (s >= a) & (s < b))
            for a, b in zip(edges[:-1], edges[1:])]


def _method_text(spec, design, runs: int, wall: float, dual: bool = False) -> str:
    """``dual``: some class runs under both soil laws (the design's classes count it once per law)."""
    if design is None:
        return (f"Method `direct`: {runs} full-body runs, across every unit along each heading on the DEM "
                f"itself ({plural(len(spec.drivelines), 'driveline')} × {plural(len(spec.seeds), 'seed')}), at {spec.speed:g} m/s "
                f"commanded, started rolling 15 m before the unit, a go crossing it; wall time {wall:.1f} s.")
    grades, sides, n_classes = design
    held = ", and the held-out units' direct runs" if spec.validate else ""
    return (f"Method `surface`: {runs} full-body runs ({plural(len(grades), 'grade')} × "
            f"{plural(len(sides), 'side slope')} × {plural(n_classes, 'class')}"
            f"{' (a class of both soil laws once per law)' if dual else ''} × "
            f"{plural(len(spec.drivelines), 'driveline')} × {plural(len(spec.seeds), 'seed')} on planes "
            f"carrying the preset's 2D field{held}) at {spec.speed:g} m/s "
            f"commanded, started rolling, a go reaching {spec.goal:g} m; wall time {wall:.1f} s. Grades "
            f"{grades[0]:+.2f}…{grades[-1]:+.2f} by {spec.grade_step:g}, side slopes 0…{sides[-1]:.2f} by "
            f"{spec.side_step:g}; a unit's P(go) is the mean over its headings of the surface interpolated "
            "(bilinear) at each heading's grade and side slope, a design run going along a straight line up "
            "its plane's grade (leaving it by 2 m, sliding down the side slope, is a no-go).")


def beyond_text(spec, units, limit: float) -> str:
    """The units with a heading's grade or side slope beyond ``limit`` (the scenario's range,
    where the surface is clipped): their count, or nothing."""
    along, across = units.along_across(spec.headings)
    over = units.valid & ((np.abs(along) > limit) | (across > limit)).any(axis=0)
    return (f" {int(over.sum())} valid units have a heading's grade or side slope beyond ±{limit:g} (the "
            "scenario's range): the surface's edge stands for them, an optimistic bound." if over.any() else "")


def _validation_lines(spec, validation: dict, held_out: int) -> list[str]:
    if spec.method != "surface":
        return []
    out = ["", "## The surface against direct runs", ""]
    if not validation:
        return out + [f"No held-out unit ({held_out} drawn): set `[runs] validate` to measure the surface's error."]
    out += [f"{held_out} held-out units, drawn at random, were also run `direct`: every heading and seed across "
            "the unit on the DEM itself. The surface's error there (P(go) is a mean over headings and seeds, so "
            "part of the difference is the seeds' sampling error, the standard error above):", "",
            r"| driveline | units | mean \|ΔP(go)\| | largest \|ΔP(go)\| | same side of 90 % | "
            r"mean P(go) direct / surface | mean \|Δspeed\|, m/s |", "|---|---|---|---|---|---|---|"]
    for d, v in validation.items():
        out.append(f"| {d} | {v['units']} | {v['p_mae']:.3f} | {v['p_max']:.3f} | {v['same_side']}/{v['units']} | "
                   f"{v['direct_mean_p']:.3f} / {v['surface_mean_p']:.3f} | {v['v_mae']:.2f} |")
    bias = np.mean([v["surface_mean_p"] - v["direct_mean_p"] for v in validation.values()])
    if abs(bias) > 0.05:
        out += ["", f"**The surface is {'optimistic' if bias > 0 else 'pessimistic'}**: its P(go) is "
                f"{abs(bias):.2f} {'above' if bias > 0 else 'below'} the direct runs' on average. A unit's grade "
                "and side slope are its mean plane's, while a run across the unit stops at the steepest pitch it "
                "meets and crosses the whole unit (the design's runs go " f"{spec.goal:g} m on a plane): read the "
                "surface's maps as an upper bound where the terrain curves within a unit, and use `direct` (or "
                "smaller units) where that matters."]
    return out


def class_table(spec, units) -> dict[int, dict]:
    """Class value → its terrain (preset and values) for the classes present (-1: base)."""
    present = sorted(set(np.unique(units.cls[units.valid]).tolist())) or [-1]
    return {c: ground(spec, c) for c in present}


def ground(spec, c: int) -> dict:
    """The terrain of class value ``c`` (hemob_mj.apps.area._class_of's table; -1: no class,
    the ``base`` preset)."""
    return {"base": spec.base} if c == -1 else spec.classes["map"][c]


def quasi_static(spec, units) -> dict:
    """Per driveline (tan θ limit per class, the valid units the limit puts below P(go) =
    90 %): the steepest steady climb on each unit's class's mean ground (its μ_px and f_r, the
    preset's where the class gives none; hemob_mj.physics.quasistatic.grade_limit), a unit
    going by it where at least 90 % of its headings' grades along are within it (a heading
    downhill always goes)."""
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.driveline import resolve_layout
    from hemob_mj.physics.quasistatic import grade_limit
    from hemob_mj.physics.terrain import PRESETS
    v = load_vehicle(spec.vehicle)
    along, _ = units.along_across(spec.headings)
    classes = class_table(spec, units)
    out = {}
    for d in spec.drivelines:
        layout = resolve_layout(d, v.driveline)[0]
        lims, below = {}, np.zeros(units.shape, bool)
        for c, cls in classes.items():
            if soil_class(cls):
                continue        # a Bekker–Wong soil class: the limit is Eq. 15's (μ_px, f_r), not a soil's
            pr = PRESETS[cls["base"]]
            lims[c] = lim = grade_limit(v, layout, cls.get("mu_px", pr.mu_mean), cls.get("f_r", pr.f_r))
            sel = units.valid & (units.cls == c)          # -1: the units without a class
            below |= sel & ~(np.mean(along <= lim, axis=0) >= GO)
        out[d] = (lims, below)
    return out


def limit_text(lims: dict, by_class: bool = False) -> str:
    """A driveline's tan θ limit over the classes: one value, or their range (— where every
    class is a Bekker–Wong soil, which has no Eq. 15 limit); ``by_class``: each class's
    (up to four; more, the range's ends' classes)."""
    if not lims:
        return "—"
    lo, hi = min(lims.values()), max(lims.values())
    if hi - lo < 5e-4:
        return f"{lo:.3f}"
    if not by_class:
        return f"{lo:.3f}–{hi:.3f}"
    name = {c: "no class" if c == -1 else f"class {c}" for c in lims}
    if len(lims) <= 4:
        return ", ".join(f"{v:.3f} on {name[c]}" for c, v in lims.items())
    (c0, v0), (c1, v1) = min(lims.items(), key=lambda cv: cv[1]), max(lims.items(), key=lambda cv: cv[1])
    return f"{v0:.3f} on {name[c0]} … {v1:.3f} on {name[c1]}, by class"


def _where(units, sel) -> str:
    """The slopes (the plane's steepest grade) of the units ``sel`` (some): their range and mean."""
    s = units.slope()[sel]
    if len(s) == 1:
        return f"1 unit of slope {s[0]:.2f}"
    return f"{int(sel.sum())} units of slope {s.min():.2f}–{s.max():.2f} (mean {s.mean():.2f})"


def quasi_static_lines(spec, units, maps) -> list[str]:
    """Each driveline's quasi-static grade limit (:func:`quasi_static`), the units it puts at
    P(go) ≥ 90 % against the runs', and where the two disagree."""
    from hemob_mj.physics.terrain import PRESETS
    pr = PRESETS[spec.base]
    ground = (f"uniform `{spec.base}` ground (μ_px {pr.mu_mean:g}, f_r {pr.f_r:g})" if not spec.classes else
              f"each unit's class's mean ground (its μ_px and f_r, `{spec.base}`'s where it gives none)")
    out = ["", "## Against the quasi-static limits", "",
           f"Each driveline's steepest steady climb on {ground}: all open, (μ − f_r)/(1 + 2μh/L), the "
           "unloaded front axle's limit; axles coupled by the whole weight, μ − f_r. A unit goes by it where "
           "at least 90 % of its headings' grades along are within the limit (side slopes and roughness "
           "ignored); `map_p_go.png` hatches the units it puts below 90 %:", "",
           "| driveline | tan θ limit | units at ≥ 90 % by the limit | by the runs | agree | the runs go where the limit does not / fail where it goes |",
           "|---|---|---|---|---|---|"]
    where = []
    soil = False
    limits = quasi_static(spec, units)
    if not any((units.valid & np.isin(units.cls, list(lims))).any() for lims, _ in limits.values()):
        return out[:3] + ["Every unit is of a soil class (Bekker–Wong or cone-index): their ground has no "
                          "Eq. 15 μ_px and f_r, so no such limit to set beside the runs."]
    for d, (lims, below) in limits.items():
        # the units of a class with a limit (a Bekker–Wong soil class has none: left out)
        ok = units.valid & np.isin(units.cls, list(lims))
        soil |= bool((units.valid & ~ok).any())
        qs = ok & ~below
        runs = (maps.p[d] >= GO) & ok
        agree = f"{np.mean((qs == runs)[ok]):.1%}" if ok.any() else "—"
        out.append(f"| {d} | {limit_text(lims)} | {qs.sum()} | {runs.sum()} | {agree} | "
                   f"{(runs & ~qs).sum()} / {(qs & ~runs).sum()} |")
        over, under = runs & ~qs, qs & ~runs
        parts = ([f"the runs go where the limit does not on {_where(units, over)}"] if over.any() else []) + \
                ([f"the runs fail where the limit goes on {_where(units, under)}"] if under.any() else [])
        where.append(f"- **{d}**: " + ("; ".join(parts) if parts else "the runs and the limit agree on every unit")
                     + ".")
    if soil:
        out += ["", "The units of soil classes (Bekker–Wong or cone-index) are left out: their ground has no "
                "Eq. 15 μ_px and f_r, so no such limit."]
    out += ["", "Where they disagree:", ""] + where
    out += ["", "Where they do, the runs see what the limit leaves out: the preset's spread of μ_px "
            "and its drops (a run stops on a weak patch below the mean's limit), the side slope (the "
            "tires' grip shared between climbing and holding the vehicle sideways), and the launch onto "
            "the slope."]
    return out


RELIEF_GRADE = 0.1      # a unit whose grade departs from its plane's by more than this at its edges


def relief_text(spec, units, short: bool = False) -> str:
    """What units.csv's ``roughness`` is, with this region's numbers: the RMS of the DEM's
    surface about each unit's plane, the relief inside a unit that its plane leaves out (a
    ridge or a valley smaller than the unit), not the ground's roughness under the tires.
    A unit curved one way (a parabola across it) with an RMS r about its plane has a grade
    at its edges ±√180·r/L ≈ ±13·r/L from the plane's (L the unit's size)."""
    from hemob_mj.physics.terrain import PRESETS
    r = units.rough[units.valid & np.isfinite(units.rough)]
    if not r.size:
        return ""
    k = math.sqrt(180.0) / units.size
    over = int(np.sum(r * k > RELIEF_GRADE))
    big = float(r.max())
    if short:
        return (f"units.csv's `roughness` (median {np.median(r):.2g} m, up to {big:.3g} m) is the relief inside a "
                f"unit that its plane leaves out, not the ground under the tires (the `{spec.base}` preset's, RMS "
                f"{PRESETS[spec.base].height_rms * 100:.1f} cm); {plural(over, 'unit')} curve so that their grade "
                f"departs from their plane's by more than ±{RELIEF_GRADE:g} (report.md)")
    return (f"units.csv's `roughness` is the relief inside each unit that its plane leaves out (the RMS of the "
            f"DEM's surface about the plane; here median {np.median(r):.2g} m, up to {big:.3g} m): ridges and "
            f"valleys smaller than a unit of {units.size:g} m, not the ground's roughness under the tires, which "
            f"is the `{spec.base}` preset's random heights (RMS {PRESETS[spec.base].height_rms * 100:.1f} cm) "
            "that the runs drive on. A unit curved one way with an RMS r has grades at its edges about "
            f"±13·r/L from its plane's (so {big:.3g} m is ±{big * k:.2g}: a ridge or a valley across the unit); "
            f"{plural(over, 'unit')} depart by more than ±{RELIEF_GRADE:g}, where a unit's single grade and side "
            "slope stand poorly for its ground (smaller units, or `direct`).")


def write_report(spec, dem, units, design, maps, path: Path, runs: int, wall: float, validation: dict,
                 held_out: int, route=None, nrmm_lines=()) -> str:
    first = spec.drivelines[0]
    nv = int(units.valid.sum())
    dual = any(len(class_laws(c)) == 2 for c in class_table(spec, units).values())
    lines = [f"# hemob area: {spec.name}", "",
             f"DEM `{Path(spec.dem).name}`: {dem.z.shape[1]} × {dem.z.shape[0]} cells of {dem.cell_x:.4g} × "
             f"{dem.cell_y:.4g} m" + (", with its CRS" if dem.crs else ", no CRS (a bare array)") + ". "
             f"Region {units.shape[1] * units.size / 1e3:.3g} × {units.shape[0] * units.size / 1e3:.3g} km: "
             f"{plural(nv, 'valid unit')} of {units.size:g} m (of {units.gx.size}), "
             f"{plural(spec.headings, 'heading')} each.", "",
             _method_text(spec, design, runs, wall, dual)
             + (beyond_text(spec, units, GRADE_LIMIT) if design else ""), "",
             relief_text(spec, units), "",
             "## Where each driveline goes", "",
             f"| driveline | share of the region at P(go) ≥ {GO:.0%} | mean P(go) | mean speed made good, m/s "
             "| mean P(go) standard error |", "|---|---|---|---|---|"]
    for d in spec.drivelines:
        ok = units.valid & np.isfinite(maps.p[d])
        lines.append(f"| {d} | {_share(maps.p[d], units):.1%} | {np.mean(maps.p[d][ok]):.3f} | "
                     f"{np.mean(maps.v[d][ok]):.2f} | {np.mean(maps.se[d][ok]):.3f} |")
    lines += class_lines(spec, units, maps)
    heading = f"Where the others gain over {first}" if len(spec.drivelines) > 1 else "By slope"
    lines += ["", f"## {heading}", "",
              "Share of the units of each slope class (the plane's steepest grade) at P(go) ≥ 90 %:", "",
              "| slope | units | " + " | ".join(spec.drivelines) + " |",
              "|---|---|" + "---|" * len(spec.drivelines)]
    for label, sel in _slope_bins(units):
        if not sel.any():
            continue
        lines.append(f"| {label} | {int(sel.sum())} | " + " | ".join(
            f"{np.mean(maps.p[d][sel] >= GO):.1%}" for d in spec.drivelines) + " |")
    for d in spec.drivelines[1:]:
        ok = units.valid & np.isfinite(maps.p[d]) & np.isfinite(maps.p[first])
        gain = ok & (maps.p[d] >= GO) & (maps.p[first] < GO)
        loss = ok & (maps.p[d] < GO) & (maps.p[first] >= GO)
        there = f"; mean slope there {np.mean(units.slope()[gain]):.3f}" if gain.any() else ""
        lines += ["", f"- **{d}** goes at 90 % on {gain.sum()} units where {first} does not "
                  f"({gain.sum() / max(nv, 1):.1%} of the region{there}), and fails on {loss.sum()} "
                  f"where {first} goes."]
    lines += ["", "## No-go causes (share of runs, over the region's units and headings)", "",
              "| driveline | " + " | ".join(CAUSES) + " |", "|---|" + "---|" * len(CAUSES)]
    for d in spec.drivelines:
        ok = units.valid & np.isfinite(maps.p[d])
        lines.append(f"| {d} | " + " | ".join(f"{np.mean(maps.causes[d][c][ok]):.1%}" for c in CAUSES) + " |")
    lines += quasi_static_lines(spec, units, maps)
    lines += _validation_lines(spec, validation, held_out)
    lines += _route_lines(spec, route)
    lines += list(nrmm_lines)
    lines += ["", "Files: `units.csv` (a row per unit and driveline), "
              + ", ".join(f"`p_go_{d}.tif`, `speed_{d}.tif`" for d in spec.drivelines)
              + " (the units' grid in the DEM's CRS), `map_p_go.png`"
              + (", `route.csv`, `route.toml`, `route_map.png`." if route else "."), ""]
    tmp = path.with_suffix(".md.part")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path.name
