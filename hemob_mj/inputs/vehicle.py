"""The vehicle description: one TOML file, loaded into frozen dataclasses.

Every number of the vehicle model (MJCF, tire, driveline, controllers) comes from
here; code holds templates, not numbers. The default file is
``models/hemob-4x4.toml`` (docs/reference/model.md, the multibody model).
"""
from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path

import numpy as np

G = 9.81  # m/s², gravity (the MJCF uses the same value)


class VehicleError(ValueError):
    """A bad vehicle description; the message names the field (CLI: exit 2)."""


@dataclass(frozen=True)
class Chassis:
    mass: float
    inertia: tuple[float, float, float]
    cg_height: float
    size: tuple[float, float, float]
    box_bottom_clearance: float


@dataclass(frozen=True)
class Geometry:
    wheelbase: float
    track: float


@dataclass(frozen=True)
class Wheel:
    unsprung_mass: float
    upright_mass_fraction: float
    spin_inertia: float
    tire_radius: float
    tire_width: float
    rim_radius: float
    tire_stiffness: float
    tire_damping: float
    rolling_radius: tuple[float, float, float, float]
    # on deformable soil (docs/soils.md) inflation and carcass pressure decide whether the tire
    # acts as a rigid or an elastic wheel; optional in a file
    inflation_pressure: float = 140e3      # Pa, 20 psi: an HMMWV's cross-country setting
    carcass_pressure: float = 30e3         # Pa, the carcass's stiffness as a pressure
    # the section height h (the cone-index law's Bn, docs/cone-index.md); optional in a file,
    # where load_vehicle makes it tire_radius − rim_radius
    section_height: float | None = None

    @property
    def section_h(self) -> float:
        """m, the section height h: ``section_height``, or tire_radius − rim_radius."""
        return self.section_height if self.section_height is not None else self.tire_radius - self.rim_radius


@dataclass(frozen=True)
class Suspension:
    stiffness: float
    damping: float
    travel: float


@dataclass(frozen=True)
class Steering:
    max_angle: float
    kp: float
    damping: float
    armature: float


@dataclass(frozen=True)
class Tire:
    relaxation_length: float
    v_eps: float
    k_alpha: float
    carcass_damping_ratio: float
    sample_offsets: tuple[float, ...]


@dataclass(frozen=True)
class Driveline:
    u_fd: float
    K: float
    u_lock: float
    u_max: float
    u_rate_max: float
    brake_capacity: float
    brake_model: str
    eddy_omega_c: float
    eddy_tau: float
    ring_servo_kp: float
    ring_servo_ki: float
    input_inertia: float
    prop_inertia: float
    ring_inertia: float
    sun_inertia: float
    gear_solref: tuple[float, float]
    gear_solimp: tuple[float, float, float, float, float]
    brake_solimp: tuple[float, float, float, float, float]
    # the differentials (docs/drivelines.md): None where the file does not name them (--driveline does)
    center: str | None = None
    front_axle: str | None = None
    rear_axle: str | None = None
    torsen_bias: float = 3.0            # T_high/T_low of every torsen differential
    clutch_preload: float = 150.0       # N·m, clutch-pack limited slip: preload …
    clutch_ramp: float = 0.3            # … plus this share of the differential's input torque
    vectoring_overdrive: float = 0.1    # torque-vectoring rear: its clutch shaft turns (1 + this)× the case
    vectoring_capacity: float = 1500.0  # N·m, each of its two clutches

    @property
    def g_f(self) -> float:
        """Front axle gearing after the HE-PTU carrier: u_lock·u_fd/(1+K) (docs/reference/model.md, u_HE-PTU)."""
        return self.u_lock * self.u_fd / (1.0 + self.K)


@dataclass(frozen=True)
class PowerUnit:
    torque_max: float
    power_max: float
    governor_kp: float
    governor_ki: float
    ramp_time: float


@dataclass(frozen=True)
class Aero:
    rho: float
    cda: float


@dataclass(frozen=True)
class SimSettings:
    timestep: float
    control_period: float
    log_period: float

    def steps(self, period: float, what: str) -> int:
        n = round(period / self.timestep)
        if n < 1 or abs(n * self.timestep - period) > 1e-9:
            raise VehicleError(f"sim.{what}: must be an integer multiple of sim.timestep "
                               f"({self.timestep:g} s), got {period:g} s")
        return n


@dataclass(frozen=True)
class Vehicle:
    name: str
    chassis: Chassis
    geometry: Geometry
    wheel: Wheel
    suspension: Suspension
    steering: Steering
    tire: Tire
    driveline: Driveline
    power_unit: PowerUnit
    aero: Aero
    sim: SimSettings
    source: str = field(default="", compare=False)

    @property
    def total_mass(self) -> float:
        return self.chassis.mass + 4 * self.wheel.unsprung_mass

    @property
    def static_wheel_load(self) -> float:
        """N, per wheel, with the CG at mid-wheelbase."""
        return self.total_mass * G / 4.0

    @property
    def wheel_xy(self) -> np.ndarray:
        """(4, 2) wheel-centre x, y relative to the CG, order FL, FR, RL, RR."""
        a, t = self.geometry.wheelbase / 2, self.geometry.track / 2
        return np.array([[a, t], [a, -t], [-a, t], [-a, -t]])

    @property
    def rolling_radius(self) -> np.ndarray:
        return np.asarray(self.wheel.rolling_radius, dtype=float)

    @property
    def static_tire_deflection(self) -> float:
        return self.static_wheel_load / self.wheel.tire_stiffness

    @property
    def wheel_center_height(self) -> float:
        """m, wheel-centre height above flat ground at static ride."""
        return self.wheel.tire_radius - self.static_tire_deflection


_CLASSES = {"chassis": Chassis, "geometry": Geometry, "wheel": Wheel, "suspension": Suspension,
            "steering": Steering, "tire": Tire, "driveline": Driveline, "power_unit": PowerUnit,
            "aero": Aero, "sim": SimSettings}
BASES = ("hemob-4x4",)   # shipped descriptions a file may name as its ``base``

# (low, high, low_open) of every number (of each element of an array): wide enough for a quad
# bike or a heavy truck, narrow enough that MuJoCo and the force laws stay meaningful
_RANGES: dict[str, tuple[float, float, bool]] = {
    "chassis.mass": (1.0, 1e5, False), "chassis.inertia": (0.0, 1e7, True),
    "chassis.cg_height": (0.0, 5.0, True), "chassis.size": (0.0, 30.0, True),
    "chassis.box_bottom_clearance": (0.0, 5.0, False),
    "geometry.wheelbase": (0.3, 20.0, False), "geometry.track": (0.3, 5.0, False),
    "wheel.unsprung_mass": (0.1, 5000.0, False), "wheel.upright_mass_fraction": (0.0, 1.0, True),
    "wheel.spin_inertia": (0.0, 1000.0, True), "wheel.tire_radius": (0.05, 2.0, False),
    "wheel.tire_width": (0.01, 2.0, False), "wheel.rim_radius": (0.0, 2.0, True),
    "wheel.tire_stiffness": (1e3, 1e8, False), "wheel.tire_damping": (0.0, 1e6, False),
    "wheel.rolling_radius": (0.05, 2.0, False),
    "wheel.inflation_pressure": (5e3, 2e6, False), "wheel.carcass_pressure": (0.0, 1e6, False), "wheel.section_height": (0.0, 2.0, True),
    "suspension.stiffness": (1e2, 1e8, False), "suspension.damping": (0.0, 1e7, False),
    "suspension.travel": (0.005, 2.0, False),
    "steering.max_angle": (0.0, 1.5, True), "steering.kp": (0.0, 1e8, True),
    "steering.damping": (0.0, 1e7, False), "steering.armature": (0.0, 1e4, True),
    "tire.relaxation_length": (0.0, 5.0, True), "tire.v_eps": (0.0, 1.0, False),
    "tire.k_alpha": (0.0, 1e3, True), "tire.carcass_damping_ratio": (0.0, 10.0, False),
    "tire.sample_offsets": (-1.0, 1.0, False),
    "driveline.u_fd": (0.1, 100.0, False), "driveline.K": (0.1, 20.0, False),
    "driveline.u_lock": (0.1, 10.0, False), "driveline.u_max": (0.1, 10.0, False),
    "driveline.u_rate_max": (0.0, 100.0, True), "driveline.brake_capacity": (0.0, 1e6, False),
    "driveline.eddy_omega_c": (0.0, 1e4, True), "driveline.eddy_tau": (0.0, 10.0, True),
    "driveline.ring_servo_kp": (0.0, 1e7, False), "driveline.ring_servo_ki": (0.0, 1e9, False),
    "driveline.input_inertia": (0.0, 1e3, True), "driveline.prop_inertia": (0.0, 1e3, True),
    "driveline.ring_inertia": (0.0, 1e3, True), "driveline.sun_inertia": (0.0, 1e3, True),
    "driveline.gear_solref": (0.0, 1.0, True),
    "driveline.gear_solimp": (0.0, 10.0, True), "driveline.brake_solimp": (0.0, 10.0, True),
    "driveline.torsen_bias": (1.0, 100.0, True), "driveline.clutch_preload": (0.0, 1e5, False),
    "driveline.clutch_ramp": (0.0, 1.0, False), "driveline.vectoring_overdrive": (0.0, 1.0, True),
    "driveline.vectoring_capacity": (0.0, 1e5, False),
    "power_unit.torque_max": (0.0, 1e6, True), "power_unit.power_max": (0.0, 1e8, True),
    "power_unit.governor_kp": (0.0, 1e7, False), "power_unit.governor_ki": (0.0, 1e8, False),
    "power_unit.ramp_time": (0.0, 600.0, True),
    "aero.rho": (0.0, 10.0, False), "aero.cda": (0.0, 100.0, False),
    "sim.timestep": (1e-5, 0.1, False), "sim.control_period": (1e-5, 10.0, False),
    "sim.log_period": (1e-5, 10.0, False),
}
_LENGTHS = {"chassis.inertia": 3, "chassis.size": 3, "wheel.rolling_radius": 4,
            "driveline.gear_solref": 2, "driveline.gear_solimp": 5, "driveline.brake_solimp": 5}
_STRINGS = {"driveline.brake_model": ("ideal", "eddy"),
            "driveline.center": ("open", "locked", "torsen", "clutch", "heptu"),
            "driveline.front_axle": ("open", "locked", "torsen", "clutch"),
            "driveline.rear_axle": ("open", "locked", "torsen", "clutch", "vectoring")}


def choices(name: str) -> tuple[str, ...]:
    """The accepted values of a string field ``table.key``, e.g. ``driveline.rear_axle``."""
    return _STRINGS[name]


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _value(name: str, x):
    """One TOML value checked against its field: type, length, finiteness and range."""
    import math
    if name in _STRINGS:
        if not isinstance(x, str) or x not in _STRINGS[name]:
            raise VehicleError(f"{name}: must be one of {', '.join(map(repr, _STRINGS[name]))}, "
                               f"got {x!r}")
        return x
    lo, hi, lo_open = _RANGES[name]
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    is_array = name in _LENGTHS or name == "tire.sample_offsets"
    if is_array:
        if not isinstance(x, list):
            raise VehicleError(f"{name}: must be an array of numbers, got {type(x).__name__}")
        n = _LENGTHS.get(name)
        if (n is not None and len(x) != n) or len(x) == 0 or len(x) > 16:
            raise VehicleError(f"{name}: needs {n or '1 to 16'} numbers, got {len(x)}")
        items = x
    else:
        items = [x]
    for e in items:
        if not _is_number(e):
            raise VehicleError(f"{name}: must be a number, got {type(e).__name__} {e!r}"[:200])
        if not math.isfinite(e):
            raise VehicleError(f"{name}: must be finite, got {e}")
        if not ((e > lo if lo_open else e >= lo) and e <= hi):
            raise VehicleError(f"{name}: {e:g} is outside the accepted range {rng}")
    return tuple(float(e) for e in items) if is_array else float(x)


def _build(cls, data, where: str):
    if not isinstance(data, dict):
        raise VehicleError(f"{where}: must be a table, got {type(data).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        from hemob_mj.inputs.keys import unknown_key
        raise VehicleError(f"{where}.{min(unknown)}: {unknown_key(min(unknown), names)}")
    missing = {f.name for f in fields(cls) if f.default is dataclasses.MISSING} - set(data)
    if missing:
        raise VehicleError(f"{where}.{min(missing)}: missing")
    return cls(**{f.name: _value(f"{where}.{f.name}", data[f.name]) for f in fields(cls) if f.name in data})


def _check_consistency(v: Vehicle) -> None:
    """Relations between values that no single range expresses; each names its field."""
    w, d = v.wheel, v.driveline
    if not d.u_lock < 1.0 < d.u_max:
        raise VehicleError(f"driveline.u_lock/u_max: need u_lock < 1 < u_max "
                           f"(got {d.u_lock:g}, {d.u_max:g})")
    if not w.rim_radius < w.tire_radius:
        raise VehicleError(f"wheel.rim_radius: {w.rim_radius:g} must be below wheel.tire_radius "
                           f"({w.tire_radius:g})")
    if w.section_height is not None and not w.section_height < w.tire_radius:
        raise VehicleError(f"wheel.section_height: {w.section_height:g} must be below wheel.tire_radius "
                           f"({w.tire_radius:g})")
    for r in w.rolling_radius:
        if not w.rim_radius < r <= w.tire_radius:
            raise VehicleError(f"wheel.rolling_radius: {r:g} must lie in (rim_radius, tire_radius] "
                               f"= ({w.rim_radius:g}, {w.tire_radius:g}]")
    if not v.static_tire_deflection < w.tire_radius - w.rim_radius:
        raise VehicleError(f"wheel.tire_stiffness: the static load deflects the tire by "
                           f"{v.static_tire_deflection:.3g} m, down to the rim "
                           f"(tire_radius − rim_radius = {w.tire_radius - w.rim_radius:.3g} m)")
    sag = v.chassis.mass * G / 4.0 / v.suspension.stiffness
    if not sag < 2.0:
        raise VehicleError(f"suspension.stiffness: the static sag is {sag:.3g} m (limit 2 m)")
    if not v.chassis.box_bottom_clearance < v.chassis.cg_height:
        raise VehicleError("chassis.box_bottom_clearance: must be below chassis.cg_height")
    a, b, c = v.chassis.inertia
    if a + b < c or b + c < a or a + c < b:
        raise VehicleError(f"chassis.inertia: {list(v.chassis.inertia)} violates the triangle "
                           "inequality of principal moments (each ≤ the sum of the other two)")
    if not v.geometry.track > w.tire_width:
        raise VehicleError("geometry.track: must exceed wheel.tire_width")
    for o in v.tire.sample_offsets:
        if not abs(o) < w.tire_radius:
            raise VehicleError(f"tire.sample_offsets: {o:g} lies outside the tire (|offset| < "
                               f"tire_radius = {w.tire_radius:g})")
    for i, name in ((0, "d0"), (1, "dwidth")):
        for key in ("gear_solimp", "brake_solimp"):
            x = getattr(d, key)[i]
            if not 0.0001 <= x <= 0.9999:
                raise VehicleError(f"driveline.{key}: {name} = {x:g} is outside [0.0001, 0.9999]")
    for key in ("gear_solimp", "brake_solimp"):
        if not 0.0 < getattr(d, key)[3] < 1.0:
            raise VehicleError(f"driveline.{key}: midpoint must lie in (0, 1)")
        if not getattr(d, key)[4] >= 1.0:
            raise VehicleError(f"driveline.{key}: power must be ≥ 1")
    v.sim.steps(v.sim.control_period, "control_period")
    v.sim.steps(v.sim.log_period, "log_period")


def default_path() -> Path:
    return Path(str(resources.files("hemob_mj.models").joinpath("hemob-4x4.toml")))


def read_toml(p: Path, error: type[Exception], field_name: str) -> dict:
    """A TOML file as a dict; unreadable, non-UTF-8 or malformed files raise ``error``
    naming the field and the file, in one line."""
    try:
        is_dir = p.is_dir()
    except (OSError, ValueError):
        is_dir = False                    # open() below says why it cannot be read
    if is_dir:
        raise error(f"{field_name}: {p} is a directory, not a TOML file")
    try:
        with open(p, "rb") as fh:
            data = fh.read(16 * 2**20 + 1)
    except OSError as e:
        raise error(f"{field_name}: cannot read {p}: {e.strerror or e}") from None
    except ValueError as e:     # e.g. an embedded NUL in the path
        raise error(f"{field_name}: cannot read {p!r}: {e}") from None
    if len(data) > 16 * 2**20:
        raise error(f"{field_name}: {p.name} is larger than 16 MiB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{field_name}: {p.name} is not UTF-8 text (byte {e.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{field_name}: {p.name} is not valid TOML: {str(e).splitlines()[0]}") from None
    except RecursionError:
        raise error(f"{field_name}: {p.name} is nested too deeply") from None


def _raw_with_base(p: Path, depth: int = 0) -> dict:
    """The file's tables merged over its ``base`` (key by key), recursively."""
    raw = read_toml(p, VehicleError, "--vehicle")
    if "base" not in raw:
        return raw
    base = raw.pop("base")
    if not isinstance(base, str) or not base:
        raise VehicleError(f"base: must be a vehicle name ({', '.join(BASES)}) or a .toml path")
    if depth > 8:
        raise VehicleError(f"base: more than 8 levels of base files (a cycle?) at {p.name}")
    if base in BASES:
        bp = default_path().with_name(f"{base}.toml")
    elif base.endswith(".toml"):
        bp = (p.parent / base) if not Path(base).is_absolute() else Path(base)
    else:
        raise VehicleError(f"base: {base!r} is neither a shipped vehicle ({', '.join(BASES)}) "
                           "nor a .toml path")
    merged = _raw_with_base(bp, depth + 1)
    for key, val in raw.items():
        if key in _CLASSES:
            if not isinstance(val, dict):
                raise VehicleError(f"{key}: must be a table, got {type(val).__name__}")
            tbl = merged.get(key)
            merged[key] = {**(tbl if isinstance(tbl, dict) else {}), **val}
        else:
            merged[key] = val
    return merged


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load a vehicle description TOML (default: the shipped hemob-4x4). A file with ``base``
    (a shipped name or another file's path) gives only the values that change, one without it
    every value. Every error is a :class:`VehicleError` naming ``table.key``."""
    # "hemob-4x4" names the shipped vehicle, as the options' help does
    p = Path(path) if path is not None and not (str(path) == "hemob-4x4" and not Path(path).exists()) \
        else default_path()
    raw = _raw_with_base(p)
    try:
        return _from_raw(raw, p)
    except VehicleError as e:
        raise VehicleError(f"--vehicle {p.name}: {e}") from None


def _from_raw(raw: dict, p: Path) -> Vehicle:
    unknown = set(raw) - set(_CLASSES) - {"name"}
    if unknown:
        raise VehicleError(f"{min(unknown)}: unknown table or key in {p.name}")
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        raise VehicleError(f"name: required, a non-empty string of at most 200 characters "
                           f"(in {p.name})")
    parts = {k: _build(c, raw.get(k, {}), k) for k, c in _CLASSES.items()}
    w = parts["wheel"]
    if w.section_height is None:        # the default: the tire's own section, tire_radius − rim_radius
        parts["wheel"] = dataclasses.replace(w, section_height=w.tire_radius - w.rim_radius)
    v = Vehicle(name=name, source=str(p), **parts)
    _check_consistency(v)
    return v


def replace(v: Vehicle, **sections) -> Vehicle:
    """A copy of ``v`` with some fields of its sections replaced, e.g.
    ``replace(v, driveline={"brake_model": "eddy"})``."""
    kw = {name: dataclasses.replace(getattr(v, name), **changes)
          for name, changes in sections.items()}
    return dataclasses.replace(v, **kw)
