"""The vehicle description: one TOML file, loaded into frozen dataclasses.

Every number of the vehicle model (MJCF, tire, driveline, controllers) comes from
here; code holds templates, not numbers. The default file is
``models/hemob-4x4.toml`` (physics.md §2).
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

    @property
    def g_f(self) -> float:
        """Front axle gearing after the HE-PTU carrier: u_lock·u_fd/(1+K) (physics.md §3.3)."""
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
                             f"({self.timestep} s), got {period} s")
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

    # --- derived quantities (never stored twice) ---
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


_SECTIONS = {f.name: f.type for f in fields(Vehicle) if f.name not in ("name", "source")}


def _build(cls, data: dict, where: str):
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise VehicleError(f"{where}.{min(unknown)}: unknown key")
    missing = names - set(data)
    if missing:
        raise VehicleError(f"{where}.{min(missing)}: missing")
    out = {}
    for f in fields(cls):
        v = data[f.name]
        if isinstance(v, list):
            v = tuple(float(x) for x in v)
        elif isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        out[f.name] = v
    return cls(**out)


# fields that may be zero (everything else numeric must be > 0); all must be finite
_MAY_BE_ZERO = {"suspension.damping", "steering.damping", "wheel.tire_damping", "tire.v_eps",
                "tire.carcass_damping_ratio", "driveline.brake_capacity", "driveline.ring_servo_ki",
                "power_unit.governor_ki", "aero.cda", "aero.rho", "chassis.box_bottom_clearance"}
_MAY_BE_NEGATIVE = {"tire.sample_offsets"}


def _check_values(v: Vehicle) -> None:
    import math
    for sec in _SECTIONS:
        obj = getattr(v, sec)
        for f in fields(obj):
            name = f"{sec}.{f.name}"
            val = getattr(obj, f.name)
            vals = val if isinstance(val, tuple) else (val,)
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    continue
                if not math.isfinite(x):
                    raise VehicleError(f"{name}: must be finite, got {x}")
                if name in _MAY_BE_NEGATIVE:
                    continue
                if x < 0 or (x == 0 and name not in _MAY_BE_ZERO):
                    rng = "[0, ∞)" if name in _MAY_BE_ZERO else "(0, ∞)"
                    raise VehicleError(f"{name}: {x} is outside the accepted range {rng}")


def default_path() -> Path:
    return Path(str(resources.files("hemob_mj.models").joinpath("hemob-4x4.toml")))


def read_toml(p: Path, error: type[Exception], field_name: str) -> dict:
    """A TOML file as a dict; unreadable or malformed files raise ``error`` naming the field."""
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except OSError as e:
        raise error(f"{field_name}: cannot read {p}: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{field_name}: {p.name} is not valid TOML: {e}") from None


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load a vehicle description TOML (default: the shipped hemob-4x4)."""
    p = Path(path) if path is not None else default_path()
    raw = read_toml(p, VehicleError, "--vehicle")
    classes = {"chassis": Chassis, "geometry": Geometry, "wheel": Wheel,
               "suspension": Suspension, "steering": Steering, "tire": Tire,
               "driveline": Driveline, "power_unit": PowerUnit, "aero": Aero,
               "sim": SimSettings}
    unknown = set(raw) - set(classes) - {"name"}
    if unknown:
        raise VehicleError(f"{min(unknown)}: unknown section in {p.name}")
    parts = {k: _build(c, raw.get(k, {}), k) for k, c in classes.items()}
    v = Vehicle(name=str(raw.get("name", p.stem)), source=str(p), **parts)
    _check_values(v)
    if len(v.wheel.rolling_radius) != 4:
        raise VehicleError("wheel.rolling_radius: needs 4 values (FL, FR, RL, RR)")
    if v.driveline.brake_model not in ("ideal", "eddy"):
        raise VehicleError("driveline.brake_model: must be 'ideal' or 'eddy'")
    if not v.driveline.u_lock < 1.0 < v.driveline.u_max:
        raise VehicleError("driveline.u_lock/u_max: need u_lock < 1 < u_max")
    v.sim.steps(v.sim.control_period, "control_period")
    v.sim.steps(v.sim.log_period, "log_period")
    return v


def replace(v: Vehicle, **sections) -> Vehicle:
    """A copy of ``v`` with some fields of its sections replaced, e.g.
    ``replace(v, driveline={"brake_model": "eddy"})``."""
    kw = {name: dataclasses.replace(getattr(v, name), **changes)
          for name, changes in sections.items()}
    return dataclasses.replace(v, **kw)
