"""What ``hemob area`` writes: units.csv, GeoTIFFs of P(go) and the speed made good on the
units' grid (rasterio, in the DEM's CRS), maps over a hillshade and report.md."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

CAUSES = ("traction", "rollover", "contact", "off_route", "timeout", "error")   # no-go causes
GO = 0.9          # the go threshold of the maps' contour and the report's shares


def write_all(spec, dem, units, design, maps, out: Path, runs: int, wall: float) -> list[str]:
    """``design``: (grade levels, side-slope levels, the number of classes)."""
    names = [write_units_csv(spec, dem, units, maps, out / "units.csv")]
    names += write_geotiffs(spec, dem, units, maps, out)
    names.append(draw_maps(spec, dem, units, maps, out / "map_p_go.png"))
    names.append(write_report(spec, dem, units, design, maps, out / "report.md", runs, wall))
    return names


def write_units_csv(spec, dem, units, maps, path: Path) -> str:
    """One row per unit and driveline: where it is, its slopes and soil, P(go) and speed."""
    xc, yc = units.centres()
    ny, nx = units.shape
    along, across = units.along_across(spec.headings)
    tmp = path.with_suffix(".csv.part")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["unit", "col", "row", "x", "y", "easting", "northing", "driveline", "valid", "p_go", "p_go_se",
                    "speed_made_good", *[f"share_{c}" for c in CAUSES], "slope", "max_grade_along",
                    "max_side_slope", "roughness", "class"])
        for j in range(ny):
            for i in range(nx):
                for d in spec.drivelines:
                    ok = bool(units.valid[j, i])
                    f = (lambda a: f"{a[j, i]:.6g}") if ok else (lambda a: "")
                    e, n = dem.to_crs(xc[i], yc[j])
                    w.writerow([j * nx + i, i, j, f"{xc[i]:.3f}", f"{yc[j]:.3f}", f"{e:.10g}", f"{n:.10g}", d, int(ok),
                                f(maps.p[d]), f(maps.se[d]), f(maps.v[d]), *[f(maps.causes[d][c]) for c in CAUSES],
                                f"{units.slope()[j, i]:.6g}", f"{along[:, j, i].max():.6g}",
                                f"{across[:, j, i].max():.6g}", f"{units.rough[j, i]:.6g}",
                                "" if units.cls[j, i] == -1 else int(units.cls[j, i])])
    tmp.replace(path)
    return path.name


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


def draw_maps(spec, dem, units, maps, path: Path) -> str:
    """One panel per driveline (P(go) over the hillshade, its 90 % contour), and the gain in
    P(go) of each over the first."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shade, _ = _hillshade(spec, dem, units)
    ny, nx = units.shape
    km = 1e-3
    ext = [units.x0 * km, (units.x0 + nx * units.size) * km, units.y0 * km, (units.y0 + ny * units.size) * km]
    first = spec.drivelines[0]
    n = len(spec.drivelines)
    cols = n + (n - 1)
    fig, axes = plt.subplots(1, cols, figsize=(3.6 * cols, 3.8), squeeze=False, constrained_layout=True)
    xc, yc = units.centres()
    for k, d in enumerate(spec.drivelines):
        ax = axes[0, k]
        ax.imshow(shade, cmap="gray", origin="lower", extent=ext, vmin=0, vmax=1)
        im = ax.imshow(np.ma.masked_invalid(maps.p[d]), cmap="RdYlGn", vmin=0, vmax=1, alpha=0.55,
                       origin="lower", extent=ext, interpolation="nearest")
        if np.isfinite(maps.p[d]).sum() > 3 and min(units.shape) > 1:
            ax.contour(xc * km, yc * km, np.nan_to_num(maps.p[d], nan=0.0), levels=[GO], colors="k", linewidths=0.8)
        share = _share(maps.p[d], units)
        ax.set_title(f"{d}: P(go), {share:.0%} at ≥{GO:.0%}", fontsize=9)
        ax.set_xlabel("x east, km")
        if k == 0:
            ax.set_ylabel("y north, km")
    fig.colorbar(im, ax=axes[0, :n].tolist(), shrink=0.8, label="P(go)")
    for k, d in enumerate(spec.drivelines[1:]):
        ax = axes[0, n + k]
        ax.imshow(shade, cmap="gray", origin="lower", extent=ext, vmin=0, vmax=1)
        g = ax.imshow(np.ma.masked_invalid(maps.p[d] - maps.p[first]), cmap="PuOr", vmin=-1, vmax=1, alpha=0.65,
                      origin="lower", extent=ext, interpolation="nearest")
        ax.set_title(f"gain: {d} − {first}", fontsize=9)
        ax.set_xlabel("x east, km")
        fig.colorbar(g, ax=ax, shrink=0.8, label="ΔP(go)")
    fig.suptitle(f"{spec.name}: {int(units.valid.sum())} units of {units.size:g} m, {spec.headings} headings",
                 fontsize=10)
    tmp = path.with_suffix(".part.png")
    fig.savefig(tmp, dpi=130)
    plt.close(fig)
    tmp.replace(path)
    return path.name


def _share(p, units) -> float:
    ok = units.valid & np.isfinite(p)
    return float(np.mean(p[ok] >= GO)) if ok.any() else math.nan


def _slope_bins(units):
    s = units.slope()
    edges = [0.0, 0.1, 0.2, 0.3, 0.4, np.inf]
    return [(f"{a:g}–{b:g}" if np.isfinite(b) else f"≥{a:g}", units.valid & (s >= a) & (s < b))
            for a, b in zip(edges[:-1], edges[1:])]


def write_report(spec, dem, units, design, maps, path: Path, runs: int, wall: float) -> str:
    first = spec.drivelines[0]
    grades, sides, n_classes = design
    nv = int(units.valid.sum())
    lines = [f"# hemob area: {spec.name}", "",
             f"DEM `{Path(spec.dem).name}`: {dem.z.shape[1]} × {dem.z.shape[0]} cells of {dem.cell_x:.4g} × "
             f"{dem.cell_y:.4g} m" + (", with its CRS" if dem.crs else ", no CRS (a bare array)") + ". "
             f"Region {units.shape[1] * units.size / 1e3:.3g} × {units.shape[0] * units.size / 1e3:.3g} km: "
             f"{nv} valid units of {units.size:g} m (of {units.gx.size}), {spec.headings} headings each.", "",
             f"Method `{spec.method}`: {runs} full-body runs ({len(grades)} grades × {len(sides)} side slopes × "
             f"{n_classes} class(es) × {len(spec.drivelines)} drivelines × {len(spec.seeds)} seeds) "
             f"at {spec.speed:g} m/s commanded, started rolling, a go reaching {spec.goal:g} m; "
             f"wall time {wall:.1f} s. Grades {grades[0]:+.2f}…{grades[-1]:+.2f} by {spec.grade_step:g}, "
             f"side slopes 0…{sides[-1]:.2f} by {spec.side_step:g}; a unit's P(go) is the mean over its "
             "headings of the surface interpolated (bilinear) at each heading's grade and side slope.", "",
             "## Where each driveline goes", "",
             f"| driveline | share of the region at P(go) ≥ {GO:.0%} | mean P(go) | mean speed made good, m/s "
             "| mean P(go) standard error |", "|---|---|---|---|---|"]
    for d in spec.drivelines:
        ok = units.valid & np.isfinite(maps.p[d])
        lines.append(f"| {d} | {_share(maps.p[d], units):.1%} | {np.mean(maps.p[d][ok]):.3f} | "
                     f"{np.mean(maps.v[d][ok]):.2f} | {np.mean(maps.se[d][ok]):.3f} |")
    lines += ["", f"## Where the others gain over {first}", "",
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
        lines += ["", f"- **{d}** goes at 90 % on {gain.sum()} units where {first} does not "
                  f"({gain.sum() / max(nv, 1):.1%} of the region; mean slope there "
                  f"{np.mean(units.slope()[gain]) if gain.any() else math.nan:.3f}), and fails on {loss.sum()} "
                  f"where {first} goes."]
    lines += ["", "## No-go causes (share of runs, over the region's units and headings)", "",
              "| driveline | " + " | ".join(CAUSES) + " |", "|---|" + "---|" * len(CAUSES)]
    for d in spec.drivelines:
        ok = units.valid & np.isfinite(maps.p[d])
        lines.append(f"| {d} | " + " | ".join(f"{np.mean(maps.causes[d][c][ok]):.1%}" for c in CAUSES) + " |")
    lines += ["", "Files: `units.csv` (a row per unit and driveline), "
              + ", ".join(f"`p_go_{d}.tif`, `speed_{d}.tif`" for d in spec.drivelines)
              + " (the units' grid in the DEM's CRS), `map_p_go.png`.", ""]
    tmp = path.with_suffix(".md.part")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path.name
