"""The path a vehicle follows on a route (docs/terrain.md): the waypoints' polyline with each
corner rounded by a circular arc the vehicle can drive, sampled densely with its arc length,
heading, curvature and planned speed, and its queries (:func:`project`, :func:`planned_speed`),
the Python form of the plugin's (src/driver.c) that the lane keeping, driver and stops use.

The corners: an arc of radius r at a waypoint where the polyline turns by θ departs from the
waypoint by r·(1/cos(θ/2) − 1). Its radius is the largest of (a) the one departing by
CORNER_TOLERANCE and (b) the vehicle's drivable turning radius (TURN_FACTOR × L/tan δ_max),
but never more than fits on the two segments (half of each, the whole of a first or last
one), so that a densely sampled curve keeps its own radius and a sharp corner between long
legs is rounded as tightly as the vehicle can drive it.

The speed: v ≤ sqrt(a_lat/|κ|) everywhere (v²·κ ≤ a_lat), lowered ahead of a curve so that
the driver need not brake harder than ROUTE_DECEL, and raised after one no faster than
ROUTE_ACCEL. Where nothing limits it the table holds V_FREE (the driver's own V* rules).

The default route (no ``[route]`` in a scenario) is the line y = 0 along +x: on it
:func:`project` gives e = y and heading 0 exactly.
"""
from __future__ import annotations

import math

import numpy as np

ROUTE_DS = 0.2            # m, spacing of the path's samples
CORNER_TOLERANCE = 0.5    # m, how far a rounded corner may depart from its waypoint
TURN_FACTOR = 1.5         # the tightest corner arc, in units of the vehicle's minimum turning radius
ROUTE_DECEL = 1.0         # m/s², the deceleration planned ahead of a curve
ROUTE_ACCEL = 1.0         # m/s², the acceleration planned out of one
V_FREE = 1.0e3            # m/s, the planned speed where no curve limits it
OFF_ROUTE = 2.0           # m, |e_y| beyond which a run stops off its route (summary no_go_cause)

# the columns of a path table
C_X, C_Y, C_S, C_H, C_K, C_V = range(6)


class Route:
    """A path: ``table`` (n, 6) of samples x, y, s (arc length from the start), heading
    (rad, unwrapped), curvature (1/m, left +) and planned speed (m/s), its ``length`` (m),
    the ``waypoints`` it was made of and whether it is the ``default`` line y = 0."""

    def __init__(self, table: np.ndarray, waypoints: np.ndarray, a_lat: float, default: bool = False):
        self.table = np.ascontiguousarray(table, dtype=float)
        self.waypoints = np.asarray(waypoints, dtype=float)
        self.a_lat = float(a_lat)
        self.default = default
        self.length = math.inf if default else float(self.table[-1, C_S])

    @classmethod
    def line(cls) -> Route:
        """The default route: the line y = 0 along +x (its one segment extends both ways)."""
        t = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, V_FREE], [1.0, 0.0, 1.0, 0.0, 0.0, V_FREE]])
        return cls(t, t[:, :2], math.inf, default=True)

    @classmethod
    def of(cls, spec, wheelbase: float, max_steer: float) -> Route:
        """The route of a scenario's ``[route]`` (an inputs.route.RouteSpec, or None: the line
        y = 0) for a vehicle of this wheelbase and steering limit."""
        if spec is None:
            return cls.line()
        r_min = wheelbase / math.tan(max_steer) if max_steer > 0 else math.inf
        return cls.from_points(spec.points, spec.a_lat, TURN_FACTOR * r_min)

    @classmethod
    def from_points(cls, pts, a_lat: float, r_turn: float, ds: float = ROUTE_DS) -> Route:
        pts = np.asarray(pts, dtype=float)
        table = sample_path(pts, r_turn, ds)
        table[:, C_V] = plan_speed(table[:, C_S], table[:, C_K], a_lat)
        return cls(table, pts, a_lat)

    @property
    def start(self) -> tuple[float, float, float]:
        """(x, y, heading) where the vehicle starts: the first waypoint, facing the second."""
        t = self.table
        return float(t[0, C_X]), float(t[0, C_Y]), float(t[0, C_H])


def _corner_radius(theta: float, avail: float, r_turn: float) -> float:
    """The arc's radius at a corner turning by |θ| with ``avail`` metres of tangent length."""
    half = 0.5 * abs(theta)
    r_fit = avail / math.tan(half)
    sec = 1.0 / math.cos(half) - 1.0
    r_tol = CORNER_TOLERANCE / sec if sec > 0 else math.inf
    return min(r_fit, max(r_turn, r_tol))


def sample_path(pts: np.ndarray, r_turn: float, ds: float) -> np.ndarray:
    """The rounded polyline's samples (x, y, s, heading, curvature, 0), ``ds`` apart at most."""
    d = np.diff(pts, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    u = d / seg[:, None]
    heads = np.arctan2(u[:, 1], u[:, 0])
    n = len(seg)
    theta = np.zeros(n + 1)            # the turn at each waypoint (0 at the ends)
    tangent = np.zeros(n + 1)          # its arc's tangent length
    radius = np.full(n + 1, math.inf)
    for k in range(1, n):
        th = math.atan2(u[k - 1, 0] * u[k, 1] - u[k - 1, 1] * u[k, 0], float(u[k - 1] @ u[k]))
        if abs(th) < 1e-9:
            continue
        avail = min(seg[k - 1] * (1.0 if k == 1 else 0.5), seg[k] * (1.0 if k == n - 1 else 0.5))
        r = _corner_radius(th, avail, r_turn)
        theta[k], radius[k], tangent[k] = th, r, r * math.tan(0.5 * abs(th))
    rows = [(pts[0, 0], pts[0, 1], 0.0, heads[0], 0.0)]
    piece = [0]                  # the piece each row ends (the start: the first)
    kap_of = [0.0]               # each piece's curvature
    s, h = 0.0, float(heads[0])

    def line(p0, p1, h):
        nonlocal s
        ln = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
        if ln < 1e-9:
            return
        m = max(1, math.ceil(ln / ds))
        kap_of.append(0.0)
        for j in range(1, m + 1):
            f = j / m
            rows.append((p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1]), s + f * ln, h, 0.0))
            piece.append(len(kap_of) - 1)
        s += ln

    for j in range(n):
        a = pts[j] + u[j] * tangent[j]
        b = pts[j + 1] - u[j] * tangent[j + 1]
        line(a, b, h)
        k = j + 1
        if theta[k] != 0.0:
            # the arc from b, turning by θ about its centre on the inside of the corner
            sg = 1.0 if theta[k] > 0 else -1.0
            r, th = radius[k], theta[k]
            cx, cy = b[0] - sg * r * u[j, 1], b[1] + sg * r * u[j, 0]
            a0 = math.atan2(b[1] - cy, b[0] - cx)
            ln = r * abs(th)
            m = max(1, math.ceil(ln / ds))
            kap_of.append(sg / r)
            for i in range(1, m + 1):
                f = i / m
                ang = a0 + f * th
                rows.append((cx + r * math.cos(ang), cy + r * math.sin(ang), s + f * ln, h + f * th, sg / r))
                piece.append(len(kap_of) - 1)
            s += ln
            h += th
    t = np.zeros((len(rows), 6))
    t[:, :5] = rows
    # where one piece ends and the next begins, the curvature steps: the junction takes the mean
    pc = np.asarray(piece)
    kap = np.asarray(kap_of)
    for i in range(len(rows) - 1):
        if pc[i + 1] != pc[i]:
            t[i, C_K] = 0.5 * (kap[pc[i]] + kap[pc[i + 1]])
    return t


def plan_speed(s: np.ndarray, kappa: np.ndarray, a_lat: float) -> np.ndarray:
    """The planned speed at each sample: v²·|κ| ≤ a_lat, reached braking at ROUTE_DECEL and
    left accelerating at ROUTE_ACCEL at most; V_FREE where no curve limits it."""
    k = np.abs(kappa)
    v = np.where(k > 0, np.sqrt(a_lat / np.maximum(k, 1e-300)), V_FREE)
    v = np.minimum(v, V_FREE)
    ds = np.diff(s)
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * ROUTE_DECEL * ds[i]))
    for i in range(1, len(v)):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * ROUTE_ACCEL * ds[i - 1]))
    return v


# ------------------------------------------------------------------ the queries (src/driver.c: hm_project)
def project(path, i0, px, py):
    """The projection of the point (px, py) on the path, found by walking from segment ``i0``
    (a path crossing itself is followed where the vehicle is, not where it is nearest): returns
    (segment, s, e, heading, curvature), e the signed lateral offset (left of the path +).
    Before the start and past the end the first and last segments extend as lines."""
    nseg = path.shape[0] - 1
    i = min(max(i0, 0), nseg - 1)
    moved = False
    while i < nseg - 1 and _param(path, i, px, py) > 1.0:
        i += 1
        moved = True
    if not moved:
        while i > 0 and _param(path, i, px, py) < 0.0:
            i -= 1
    ax, ay = path[i, 0], path[i, 1]
    dx, dy = path[i + 1, 0] - ax, path[i + 1, 1] - ay
    ln = math.sqrt(dx * dx + dy * dy)
    ux, uy = dx / ln, dy / ln
    t = ((px - ax) * ux + (py - ay) * uy) / ln
    if i > 0:
        t = max(t, 0.0)
    if i < nseg - 1:
        t = min(t, 1.0)
    e = (py - ay) * ux - (px - ax) * uy
    s = path[i, 2] + t * (path[i + 1, 2] - path[i, 2])
    h = path[i, 3] + t * (path[i + 1, 3] - path[i, 3])
    k = path[i, 4] + t * (path[i + 1, 4] - path[i, 4])
    return i, s, e, h, k


def _param(path, i, px, py):
    ax, ay = path[i, 0], path[i, 1]
    dx, dy = path[i + 1, 0] - ax, path[i + 1, 1] - ay
    return ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)


def planned_speed(path, i0, s):
    """The planned speed (m/s) at arc length ``s``, the segment searched from ``i0``."""
    n = path.shape[0]
    i = min(max(i0, 0), n - 2)
    while i < n - 2 and path[i + 1, 2] < s:
        i += 1
    while i > 0 and path[i, 2] > s:
        i -= 1
    s0, s1 = path[i, 2], path[i + 1, 2]
    t = min(max((s - s0) / (s1 - s0), 0.0), 1.0)
    return path[i, 5] + t * (path[i + 1, 5] - path[i, 5])


def project_points(path, xs, ys):
    """:func:`project` of a sequence of points, each walk starting where the last ended
    (a track along the path): (s, e) arrays."""
    n = xs.shape[0]
    s = np.empty(n)
    e = np.empty(n)
    i = 0
    for j in range(n):
        i, s[j], e[j], _, _ = project(path, i, xs[j], ys[j])
    return s, e
