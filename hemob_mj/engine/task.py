"""The task's rules, in one place: what the driver is told (the protocols), when a run
stops (goal, course end, immobility, divergence), how long a preset course is, and the
summary's metrics (``summary.json``, docs/reference/summary.md).

The run loop (engine.runner, whose rows call :func:`stop_row` through kstate.row_stops with
the constants below, set by ``Simulation.begin_rows``), the sweep, the study and the
Gymnasium environment take their rules from here. It imports nothing of hemob's but the
version string, so every module may import it.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


# ------------------------------------------------------------------ the protocols


@dataclass
class Protocol:
    """What the driver commands. ``speed``: ω_0* = V*(t)/r_a*^0 with V*(t) ramping from
    rest to ``speed`` over the power unit's ramp time (or a given profile). ``power``:
    the same ramp, then constant input power ``power``. ``torque``: T_in(t) given."""
    kind: str = "speed"                     # speed | power | torque
    speed: float = 8.0                      # m/s, V*
    power: float = 0.0                      # W
    profile: Callable[[float], float] | None = None   # V*(t) (speed) or T_in(t) (torque)

    def __post_init__(self):
        if self.kind not in ("speed", "power", "torque"):
            raise ValueError(f"protocol: unknown kind {self.kind!r}")


POWER_SPEED_ESTIMATE = 25.0   # m/s, what a preset course is sized for under the power protocol


def speed_estimate(kind: str, speed: float) -> float:
    """The speed (m/s) a preset course is sized for: V* for ``speed``, else 25 m/s."""
    return POWER_SPEED_ESTIMATE if kind == "power" else speed


def course_length(duration: float, speed_est: float) -> float:
    """Length (m) of a preset course for a run of ``duration`` s at about ``speed_est`` m/s:
    the start, 1.3x the distance at that speed, 30 m to spare, rounded up to 10 m, and at
    least 300 m (``hemob simulate``, ``hemob compare`` and the environment alike)."""
    return max(300.0, math.ceil((5.0 + 1.3 * speed_est * duration + 30.0) / 10) * 10)


# ------------------------------------------------------------------ the stops
MEAN_FROM = 5.0          # s, means (and the minima of WMI, VMI) are taken after the start ramp
IMMOBILE_WINDOW = 3.0    # s
IMMOBILE_DISTANCE = 0.5  # m
DRIVE_OMEGA0 = 0.05      # rad/s, the power unit commands drive above this ω_0* (or under power)
END_MARGIN = 6.0         # m, the run stops when the front axle comes this close to the course end


def launch_end(ramp_time: float, start_speed: float, speed: float) -> float:
    """When the launch ends (s): a vehicle started below the commanded speed is launching
    while V* ramps (the power unit's ramp time); one started rolling at or above it has no
    launch (0). A launch is not an immobilization (docs/terrain.md): the immobility rule's
    window holds only rows at or after this time."""
    return 0.0 if 0.0 < speed <= start_speed else ramp_time


def end_x(course_length_m: float, wheelbase: float) -> float:
    """The midpoint's x past which a run stops at the course end."""
    return course_length_m - END_MARGIN - wheelbase / 2


STOP_GOAL, STOP_IMMOBILE, STOP_END = "goal", "immobilized", "course end"
STOP_ROUTE_END, STOP_OFF_ROUTE = "route end", "off route"
# the stops' codes (stop_row's, the run's S_STOP); 4: a non-finite state (kstate.stage_stops)
CODE_GOAL, CODE_END, CODE_IMMOBILE, CODE_NONFINITE, CODE_ROUTE_END, CODE_OFF_ROUTE = 1, 2, 3, 4, 5, 6
STOP_OF_CODE = {CODE_GOAL: STOP_GOAL, CODE_IMMOBILE: STOP_IMMOBILE, CODE_END: STOP_END,
                CODE_ROUTE_END: STOP_ROUTE_END, CODE_OFF_ROUTE: STOP_OFF_ROUTE}


class Stops:
    """A run's stops (:func:`stop_row`) checked row by row: by the environment and the tests'
    reference run loop. On a route (``route_length``, m) the advance is the arc length."""

    def __init__(self, goal: float | None, end: float, immobile: bool, route_length: float | None = None,
                 off_route: float = math.inf, launch: float = 0.0):
        self.goal, self.end = goal, end
        self.watch = ImmobilityWatch(launch)      # its ring, used with ``immobile``
        self.immobile = immobile
        self.x_start = np.array([math.nan])
        self.route_length, self.off_route = route_length, off_route

    def check(self, t: float, x: float, driving: bool, s_route: float | None = None,
              e_y: float | None = None) -> str | None:
        """``x``: the chassis x; on a route ``s_route`` and ``e_y`` of the row too."""
        on_route = self.route_length is not None
        w = self.watch
        w.make_room()
        code = stop_row(w.ring, w.rs, self.x_start, float(t), float(s_route if on_route else x), float(x),
                        float(e_y) if on_route else 0.0, bool(driving) and t >= w.launch,
                        math.inf if self.goal is None else float(self.goal), float(self.end), self.immobile,
                        IMMOBILE_WINDOW, IMMOBILE_DISTANCE, float(self.route_length) if on_route else -1.0,
                        float(self.off_route))
        return STOP_OF_CODE.get(code)


def end_note(t: float, why: str = STOP_END) -> str:
    """The console's and summary's note of a run that stopped at an end (or off its route)."""
    if why == STOP_ROUTE_END:
        return f"the vehicle reached the end of the route at t = {t:.2f} s"
    if why == STOP_OFF_ROUTE:
        return f"the vehicle left its route (cross-track error beyond the limit) at t = {t:.2f} s"
    return f"the vehicle reached the end of the course at t = {t:.2f} s"


# Divergence: a run stops at the first logged row whose vehicle state (chassis position,
# velocity, η_vmp, VMI) is not finite, or after a step on which MuJoCo raised a warning
# (runner.run; exit 3). It is reported, not judged here.


def immobile_row(ring, rs, t, x, driving, window, distance):
    """The immobility rule at one row (t, x, ``driving``: drive commanded and the launch over),
    the one implementation (:func:`stop_row`, :class:`ImmobilityWatch`, :func:`immobilized`).
    A row is immobilized when every row of the last ``window`` s drove and the vehicle
    advanced less than ``distance`` over it. ``ring`` (capacity, 2) holds ``rs[1]`` rows (t, x)
    from its head ``rs[0]``, the last row at or before t − window; a row without drive empties it."""
    if not driving:
        rs[1] = 0.0
        return False
    cap = ring.shape[0]
    head, n = int(rs[0]), int(rs[1])
    tail = (head + n) % cap
    ring[tail, 0], ring[tail, 1] = t, x
    n += 1
    while n > 1 and ring[(head + 1) % cap, 0] <= t - window:
        head = (head + 1) % cap
        n -= 1
    rs[0], rs[1] = head, n
    t0, x0 = ring[head, 0], ring[head, 1]
    return t >= window and t0 <= t - window + 1e-9 and x - x0 < distance


def stop_row(ring, rs, x_start, t, p, x, e_y, driving, goal, end, immobile, window, distance,
             route_length, off_route):
    """The stops at a logged row, in order (:class:`Stops` and kstate.row_stops call it): the
    goal (the progress ``p`` ``goal`` m past the first row's, ``x_start[0]``, NaN until that
    row), immobility (with ``immobile``: :func:`immobile_row` on ``ring``, ``rs``), then on a
    route (``route_length`` ≥ 0) off it (|``e_y``| > ``off_route``) and its end (``p`` ≥
    ``route_length``), then the course end (the chassis ``x`` past ``end``). Returns the
    stop's code (CODE_*), 0 for none."""
    if math.isnan(x_start[0]):
        x_start[0] = p
    if p - x_start[0] >= goal:
        return CODE_GOAL
    if immobile and immobile_row(ring, rs, t, p, driving, window, distance):
        return CODE_IMMOBILE
    if route_length >= 0.0:
        if abs(e_y) > off_route:
            return CODE_OFF_ROUTE
        if p >= route_length:
            return CODE_ROUTE_END
    return CODE_END if x > end else 0


def ring_rows(period: float) -> int:
    """The rows an immobility ring holds for rows every ``period`` s (the window and a margin)."""
    return int(IMMOBILE_WINDOW / period) + 16


class ImmobilityWatch:
    """The immobility rule online (:func:`immobile_row`): drive commanded over the whole last
    IMMOBILE_WINDOW (rows without drive, and the launch's, t < ``launch``, break it) with
    less than IMMOBILE_DISTANCE of advance. Fed (t, x, driving) per row by the tests'
    reference run loop and per action by the environment."""

    def __init__(self, launch: float = 0.0):
        self.ring, self.rs = np.zeros((ring_rows(0.01), 2)), np.zeros(2)
        self.launch = launch

    def make_room(self) -> None:
        """Twice the ring's room, its rows in order, where it is full (rows closer than 10 ms)."""
        if self.rs[1] >= len(self.ring):
            self.ring = np.concatenate([np.roll(self.ring, -int(self.rs[0]), axis=0), np.zeros_like(self.ring)])
            self.rs[0] = 0.0

    def update(self, t: float, x: float, driving: bool) -> bool:
        self.make_room()
        return bool(immobile_row(self.ring, self.rs, float(t), float(x), bool(driving) and t >= self.launch,
                                 IMMOBILE_WINDOW, IMMOBILE_DISTANCE))


def _immobilized_rows(t, x, driving, window, distance):
    ring, rs = np.zeros((len(t), 2)), np.zeros(2)
    out = False
    for j in range(len(t)):
        out = immobile_row(ring, rs, t[j], x[j], driving[j], window, distance)
    return out


def immobilized(t: np.ndarray, x: np.ndarray, driving: np.ndarray, launch: float = 0.0) -> bool:
    """The immobility rule's verdict at the last of these rows (the summary's
    ``immobilized``): :func:`immobile_row` over the run's columns."""
    t = np.ascontiguousarray(t, dtype=float)
    drive = np.asarray(driving, bool) & (t >= launch)
    return bool(_immobilized_rows(t, np.ascontiguousarray(x, dtype=float), drive, IMMOBILE_WINDOW,
                                  IMMOBILE_DISTANCE))


# ------------------------------------------------------------------ the summary's metrics
PER_KM_MIN_DISTANCE = 1.0    # m: energy per km is null for a run that advanced less
U_MEASURED_MIN_SPEED = 1.0   # m/s: the reported measured u_HE-PTU is taken where V_x ≥ this
ETA_MIN_SPEED = 1.0          # m/s: the mean η_vmp is taken where V_a* ≥ this


def has_window(t: np.ndarray) -> bool:
    """Whether a run's logged rows reach MEAN_FROM: then its means and minima are taken
    over t ≥ MEAN_FROM, else over the whole run (one rule for the means, the minima and
    their label, ``summary.json``'s ``window_from``)."""
    return bool(len(t) and t[-1] >= MEAN_FROM)


def after_ramp(t: np.ndarray) -> np.ndarray:
    """The samples the means use: t ≥ MEAN_FROM, or the whole run if its rows end before."""
    return t >= MEAN_FROM if has_window(t) else np.ones_like(t, bool)


def energy_per_km(energy_in: float, distance: float) -> float | None:
    """Input energy per km advanced (J/km); None where the run advanced less than
    PER_KM_MIN_DISTANCE (standing, or sliding back)."""
    if distance is None or not math.isfinite(distance) or distance < PER_KM_MIN_DISTANCE:
        return None
    return energy_in / distance * 1000.0


def per_km_text(e_per_km: float | None, unit: float = 1e6, suffix: str = "") -> str:
    """Energy per km (MJ/km by default) for tables and the console, with ``suffix`` (a unit)
    after a number; '—' with the rule where undefined."""
    if e_per_km is None or not math.isfinite(e_per_km):
        return f"— (advanced < {PER_KM_MIN_DISTANCE:g} m)"
    return f"{e_per_km / unit:.3f}{suffix}"


def u_measured_mask(v_x: np.ndarray) -> np.ndarray:
    """The rows at which the measured u_HE-PTU = (ω_0/ω_front)/u_fd is reported: V_x ≥
    U_MEASURED_MIN_SPEED; below, it is a ratio of small speeds that says nothing of the
    gearing (the controllers still see every value)."""
    return np.asarray(v_x) >= U_MEASURED_MIN_SPEED


NO_GO_CAUSES = (None, "traction", "rollover", "contact", "off_route", "timeout")


def rollover_roll(track: float, cg_height: float) -> float:
    """rad, the roll beyond which a vehicle has tipped over: its static stability,
    atan(T/(2h)) (the CG over the downhill wheels)."""
    return math.atan(track / (2.0 * cg_height))


def no_go_cause(roll: np.ndarray, immobile: bool, held_by_contact: bool, stability_roll: float,
                goal_reached: bool | None, off_route: bool = False) -> str | None:
    """Why a run is a no-go (``summary.json``'s ``no_go_cause``), checked in this order:
    ``rollover`` (|roll| beyond the static stability in some row), ``off_route`` (stopped
    off its route: |e_y| beyond the limit), ``contact`` (immobilized with a rim or the
    chassis touching the ground), ``traction`` (immobilized otherwise), ``timeout`` (a goal
    not reached in the run's time); None: no cause (the goal or the route's end reached, or
    a run without a goal that was not stopped)."""
    if len(roll) and np.nanmax(np.abs(roll)) > stability_roll:
        return "rollover"
    if off_route:
        return "off_route"
    if immobile:
        return "contact" if held_by_contact else "traction"
    if goal_reached is False:
        return "timeout"
    return None


WMI_LOW = 0.3                # a wheel below this WMI is near its traction limit (time_wmi_below_0_3)


def time_wmi_below(t: np.ndarray, wmi: np.ndarray, level: float = WMI_LOW) -> float:
    """Seconds of the run's rows in which some wheel's WMI is below ``level``: a left Riemann
    sum, each row standing for t_{i+1} − t_i (the last adds nothing). NaN (a wheel off the
    ground) is not below."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return 0.0
    w = np.asarray(wmi, float).reshape(len(t), -1)
    with np.errstate(invalid="ignore"):
        low = (w < level).any(axis=1)
    return float(np.sum(np.diff(t)[low[:-1]]))


def summarize(sim, h, terrain_name: str, seed: int, wall: float, stop: str | None = None,
              goal_reached: bool | None = None) -> dict:
    """``summary.json`` of a run: ``sim`` the Simulation, ``h`` its History, ``stop`` where its
    rows stopped (a STOP_* reason, or None); ``goal_reached``: whether a run with a goal
    reached it (None: no goal). On a route, the distance and the immobility rule are along
    it (``s_route``), and the route's length and the arc length reached are added."""
    from hemob_mj import __version__
    t = h["t"]
    if len(t) == 0:
        raise RuntimeError("no rows logged")
    after = has_window(t)
    sel = after_ramp(t)

    def tmean(key, where=sel):
        return float(np.mean(h[key][where])) if where.any() else math.nan
    route = getattr(sim, "route", None)
    on_route = route is not None and not route.default
    x = h["s_route"] if on_route else h["x"]
    wmi = h["w_wmi"]
    vmi = h["vmi"]
    distance = float(x[-1] - x[0])
    energy_in = float(sim.energy_in)
    steps = sim.step_count
    e_km = energy_per_km(energy_in, distance)
    # η_vmp = V_x/V_a* is a ratio of small speeds while V_a* is small (the launch): those rows
    # are left out of its mean (a short run's whole-run window would include them)
    eta_sel = sel & (np.abs(h["v_a_star"]) >= ETA_MIN_SPEED)
    immobile = immobilized(t, x, h["driving"] > 0.5, getattr(sim, "launch", 0.0))
    held = bool(getattr(sim, "ground_contact", lambda: False)())
    cause = no_go_cause(h["roll"], immobile, held,
                        rollover_roll(sim.v.geometry.track, sim.v.chassis.cg_height), goal_reached,
                        off_route=stop == STOP_OFF_ROUTE)
    return {
        "driveline": sim.driveline, "terrain": terrain_name, "seed": int(seed),
        "duration": float(sim.data.time), "distance": distance,
        "mean_v_x": tmean("v_x"), "mean_eta_vmp": tmean("eta_vmp", eta_sel),
        # minima over every physics step of the window, or over the logged rows of a run
        # whose rows end before MEAN_FROM: the same window as the means
        "min_wmi": float(sim.min_wmi if after and math.isfinite(sim.min_wmi) else np.min(wmi[sel])),
        "min_vmi": float(sim.min_vmi if after and math.isfinite(sim.min_vmi) else np.min(vmi[sel])),
        "window_from": MEAN_FROM if after else 0.0,
        "mean_vmi": tmean("vmi"), "energy_in": energy_in,
        "energy_brake": float(sim.energy_brake),
        "immobilized": immobile,
        "wall_time": float(wall), "steps_per_second": float(steps / wall) if wall > 0 else 0.0,
        "hemob_version": __version__,
        # added fields: the whole run's minima (every logged row, the start ramp included)
        # and the energy per km (None where it is undefined, with its reason)
        "min_wmi_run": float(np.nanmin(wmi)) if np.isfinite(wmi).any() else None,
        "min_vmi_run": float(np.nanmin(vmi)) if np.isfinite(vmi).any() else None,
        "energy_per_km": e_km,
        "energy_per_km_note": None if e_km is not None else
        f"undefined: advanced {distance:.3g} m < {PER_KM_MIN_DISTANCE:g} m",
        "no_go_cause": cause,
        "time_wmi_below_0_3": time_wmi_below(t, wmi),
    } | ({"route_length": float(route.length), "s_route": float(x[-1])} if on_route else {}) | (
        {"window_moves": list(sim.window_moves)} if getattr(sim, "window_moves", None) is not None else {})


# ------------------------------------------------------------------ run names
def safe_name(text: str) -> str:
    """A scenario or controller name made safe for a default output folder name."""
    out = re.sub(r"[^A-Za-z0-9._+-]+", "_", text).strip("._") or "run"
    return out[:80]


def window_label(window_from: float) -> str:
    """What the means and the after-ramp minima cover, from ``summary.json``'s
    ``window_from`` (MEAN_FROM, or 0 for the whole run)."""
    return f"t ≥ {window_from:g} s" if window_from > 0 else "whole run"


def minima_text(s: dict) -> str:
    """The console's minimum WMI of a summary, labelled: over its window, and over the run."""
    run = s.get("min_wmi_run")
    w = s.get("window_from", MEAN_FROM)
    whole = "" if run is None or w <= 0 else f", {run:.3f} over the run"
    return f"min WMI {s['min_wmi']:.3f} ({window_label(w)}){whole}"

