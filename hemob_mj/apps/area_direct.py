"""``hemob area``'s direct runs: a full-body run across a terrain unit on its own terrain.

A direct run starts ``DIRECT_LEAD`` m before the unit, rolling at the commanded speed,
and drives a straight route through the unit's centre along the heading, over the DEM
itself (the scenario's ``[terrain] dem`` with its origin at the unit's centre, the route
in that frame) with the class's terrain and an isotropic 2D field of the preset's
roughness; it goes when it has crossed the unit (the route's end) without being
immobilized, sliding off the route or rolling over. ``method = "direct"`` runs every unit
and heading so; the surface method runs ``validate`` held-out units so, to measure its
error (:func:`validation`).
"""
from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from hemob_mj.apps.area import CAUSES, MAIN_LAW, AreaSpec, UnitMaps, Units, cause_of, class_runs, class_table

DIRECT_LEAD = 15.0     # m of run-up before the unit
DIRECT_REACH = 30.0    # m around a direct run's route that its terrain window takes from the DEM
ROUTE_RESOLUTION = 0.2  # m, the grid of a route's terrain (its bounding box is held whole)


def direct_scenario(spec: AreaSpec, cls: dict, centre: tuple[float, float], heading: float) -> dict:
    """A direct run's scenario: the DEM under the unit at ``centre`` (m, the DEM's frame),
    the route across it along ``heading`` (rad, 0 east)."""
    c, s = math.cos(heading), math.sin(heading)
    half = spec.size / 2
    a, b = -(half + DIRECT_LEAD), half
    sc = {"name": "area-direct", "base": cls["base"], "field": "2d", "length": 20.0,
          "start_speed": float(spec.speed),
          "terrain": {"dem": spec.dem, "origin": [float(centre[0]), float(centre[1])], "z_scale": spec.z_scale},
          "route": {"waypoints": [[a * c, a * s], [b * c, b * s]]}}
    if spec.dem_key is not None:
        sc["terrain"]["dem_key"] = spec.dem_key
    if spec.cell is not None:
        sc["terrain"]["cell"] = float(spec.cell)
    if spec.rows is not None:
        sc["terrain"]["rows"] = spec.rows
    vals = {k: v for k, v in cls.items() if k != "base"}      # mu_px, k, f_r, or a soil
    if vals:
        r = half + DIRECT_LEAD + 5.0
        sc["patch"] = [{"shape": "rectangle", "x0": -r, "x1": r, "y0": -r, "y1": r, **vals}]
    return sc


def direct_goal(spec: AreaSpec) -> float:
    """m along the route that makes a direct run go: the unit crossed."""
    return spec.size + DIRECT_LEAD - 1.0


def direct_tasks(spec: AreaSpec, units: Units, fp: str, cells, kind: str = "direct") -> list[dict]:
    """The runs of every heading, driveline and seed across each unit of ``cells`` ((j, i)); a
    unit of a class of both laws runs under each (``validate``: under MAIN_LAW only, the law of
    the surface's P(go) that the held-out units check)."""
    xc, yc = units.centres()
    classes = class_table(spec, units)
    duration = round(3.0 * (spec.size + DIRECT_LEAD) / spec.speed + 8.0, 1)
    tasks = []
    for j, i in cells:
        c = int(units.cls[j, i])
        runs = class_runs(classes.get(c, {"base": spec.base}))
        for law, cls in (runs[:1] if kind == "validate" else runs):
            for k in range(spec.headings):
                sc = direct_scenario(spec, cls, (xc[i], yc[j]), 2 * math.pi * k / spec.headings)
                for d in spec.drivelines:
                    for seed in spec.seeds:
                        doc = [fp, kind, int(j), int(i), k, d, seed, sc] + ([law] if law else [])
                        key = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]
                        tasks.append({"key": key, "kind": kind, "unit": [int(j), int(i)], "class": c, "law": law,
                                      "heading": k, "driveline": d, "seed": seed, "scenario": sc, "protocol": "speed",
                                      "speed": spec.speed, "power": 0.0, "duration": duration,
                                      "goal": direct_goal(spec), "vehicle": spec.vehicle, "controller": None,
                                      "log_dir": None})
    return tasks


def direct_maps(spec: AreaSpec, units: Units, tasks: list[dict], results: dict, law: str = MAIN_LAW) -> UnitMaps:
    """Per driveline, each run unit's P(go) over its headings and seeds, its standard error
    (binomial, Agresti–Coull as the surface's), the speed made good (0 for a no-go) and the
    causes' shares; NaN where a unit was not run. A class of both laws by its runs under ``law``."""
    out = UnitMaps({}, {}, {}, {})
    acc = {}
    for t in tasks:
        if t.get("law") not in (None, law):
            continue
        r = results.get(t["key"])
        if r is None:
            continue
        a = acc.setdefault((t["driveline"], *t["unit"]), {"n": 0, "go": 0, "v": 0.0, "c": dict.fromkeys(CAUSES, 0)})
        a["n"] += 1
        a["go"] += bool(r.get("go"))
        a["v"] += float(r.get("speed_made_good") or 0.0)
        cause = cause_of(r)
        if cause is not None:
            a["c"][cause] += 1
    for d in spec.drivelines:
        P = np.full(units.shape, np.nan)
        SE, V = P.copy(), P.copy()
        C = {c: P.copy() for c in CAUSES}
        for (dd, j, i), a in acc.items():
            if dd != d:
                continue
            P[j, i], V[j, i] = a["go"] / a["n"], a["v"] / a["n"]
            pa = (a["go"] + 2) / (a["n"] + 4)
            SE[j, i] = math.sqrt(pa * (1 - pa) / (a["n"] + 4))
            for c in CAUSES:
                C[c][j, i] = a["c"][c] / a["n"]
        out.p[d], out.se[d], out.v[d], out.causes[d] = P, SE, V, C
    return out


def validation_cells(spec: AreaSpec, units: Units, dem, fp: str) -> list[tuple[int, int]]:
    """``spec.validate`` valid units drawn at random (seeded by the spec's fingerprint) among
    those whose direct runs' terrain lies on the DEM's data."""
    xc, yc = units.centres()
    reach = spec.size / 2 + DIRECT_LEAD + DIRECT_REACH
    ok = []
    for j in range(units.shape[0]):
        for i in range(units.shape[1]):
            if not units.valid[j, i]:
                continue
            px = xc[i] + np.array([-reach, reach, -reach, reach, 0.0])
            py = yc[j] + np.array([-reach, -reach, reach, reach, 0.0])
            if dem.valid_at(px, py).all():
                ok.append((j, i))
    rng = np.random.default_rng(int(fp[:12], 16))
    n = min(spec.validate, len(ok))
    return [ok[k] for k in sorted(rng.choice(len(ok), size=n, replace=False))] if n else []


def validation(spec: AreaSpec, surface: UnitMaps, direct: UnitMaps, cells) -> dict:
    """The surface's error against the direct runs on the held-out units, per driveline:
    the mean absolute difference in P(go) and in speed made good, the largest difference
    in P(go), and how many units the two put on the same side of P(go) = 0.9."""
    out = {}
    for d in spec.drivelines:
        if not cells:
            continue
        ps = np.array([surface.p[d][c] for c in cells])
        pd = np.array([direct.p[d][c] for c in cells])
        vs = np.array([surface.v[d][c] for c in cells])
        vd = np.array([direct.v[d][c] for c in cells])
        ok = np.isfinite(ps) & np.isfinite(pd)
        if not ok.any():
            continue
        out[d] = {"units": int(ok.sum()), "p_mae": float(np.mean(np.abs(ps - pd)[ok])),
                  "p_max": float(np.max(np.abs(ps - pd)[ok])), "v_mae": float(np.mean(np.abs(vs - vd)[ok])),
                  "same_side": int(np.sum(((ps >= 0.9) == (pd >= 0.9))[ok])),
                  "direct_mean_p": float(np.mean(pd[ok])), "surface_mean_p": float(np.mean(ps[ok]))}
    return out


# ------------------------------------------------------------------ route mobility
def route_scenario(spec: AreaSpec) -> dict:
    """The scenario of the spec's route across the DEM: its frame's origin at the centre of
    the route's bounding box (the terrain a run holds is that box, on a 0.2 m grid), the base
    preset's 2D field, the vehicle started rolling on the first waypoint facing the second."""
    pts = spec.route.points
    o = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    sc = {"name": "area-route", "base": spec.base, "field": "2d", "length": 20.0, "resolution": ROUTE_RESOLUTION,
          "start_speed": float(spec.speed),
          "terrain": {"dem": spec.dem, "origin": [float(o[0]), float(o[1])], "z_scale": spec.z_scale},
          "route": {"waypoints": (pts - o).tolist(), "a_lat": spec.route.a_lat}}
    if spec.dem_key is not None:
        sc["terrain"]["dem_key"] = spec.dem_key
    if spec.cell is not None:
        sc["terrain"]["cell"] = float(spec.cell)
    if spec.rows is not None:
        sc["terrain"]["rows"] = spec.rows
    return sc


def route_length(points: np.ndarray) -> float:
    """m, the waypoints' polyline (the path rounds its corners: shorter by < 1 m a corner)."""
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))


def route_tasks(spec: AreaSpec, fp: str) -> list[dict]:
    """Every driveline and seed along the route; a go reaches its end."""
    if spec.route is None:
        return []
    sc = route_scenario(spec)
    length = route_length(spec.route.points)
    goal = max(length - 2.0, 1.0)
    duration = round(3.0 * length / spec.speed + 10.0, 1)
    out = []
    for d in spec.drivelines:
        for seed in spec.seeds:
            key = hashlib.sha256(json.dumps([fp, "route", d, seed, sc], sort_keys=True).encode()).hexdigest()[:16]
            out.append({"key": key, "kind": "route", "driveline": d, "seed": seed, "scenario": sc,
                        "protocol": "speed", "speed": spec.speed, "power": 0.0, "duration": duration, "goal": goal,
                        "vehicle": spec.vehicle, "controller": None, "log_dir": None})
    return out


def point_along(points: np.ndarray, s: float) -> tuple[float, float]:
    """The point at arc length ``s`` along the waypoints' polyline (clipped to its ends)."""
    seg = np.hypot(*np.diff(points, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = float(np.clip(s, 0.0, cum[-1]))
    k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
    f = (s - cum[k]) / seg[k] if seg[k] > 0 else 0.0
    p = points[k] + f * (points[k + 1] - points[k])
    return float(p[0]), float(p[1])


def route_results(spec: AreaSpec, tasks: list[dict], results: dict) -> list[dict]:
    """Per run along the route: whether it reached the end, how far it came (the arc length
    along the route), where it stopped (the DEM's frame) and why."""
    rows = []
    pts = spec.route.points if spec.route is not None else None
    for t in tasks:
        r = results.get(t["key"])
        if r is None:
            continue
        s = (r.get("summary") or {})
        reached = float(s.get("s_route", s.get("distance", 0.0)) or 0.0)
        x, y = point_along(pts, reached)
        rows.append({"driveline": t["driveline"], "seed": t["seed"], "status": r.get("status"),
                     "go": bool(r.get("go")), "s_reached": reached, "route_length": route_length(pts),
                     "stop_x": x, "stop_y": y, "time": s.get("duration"), "no_go_cause": cause_of(r)})
    return rows
