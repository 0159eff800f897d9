"""Driveline control hardware (docs/reference/model.md, driveline): power unit, governor, ring
brake, and the differentials' layout (docs/drivelines.md).

The shafts and gear constraints are in the MJCF. The per-step laws here, on plain numbers
(:func:`torque_limit`, :func:`governor_step`, :func:`brake_step`, :func:`diff_friction`), are
the Python form of the engine plugin's (hemob_mj/plugin/src/driveline.c; tests hold them
equal); :class:`PowerUnit` and :class:`RingBrake` keep their state, one call per physics step.
"""
from __future__ import annotations

from dataclasses import dataclass

from hemob_mj.inputs.vehicle import Vehicle, VehicleError
from hemob_mj.physics.driveline_names import BUILTIN_LAYOUTS, DIFF_TYPES, DRIVELINES  # noqa: F401
from hemob_mj.physics.driveline_names import DIFF_CLUTCH, DIFF_OPEN, DIFF_TORSEN  # noqa: F401
from hemob_mj.physics.driveline_names import HEPTU_DRIVELINES, PARTS, STUDY_DRIVELINES  # noqa: F401


class DrivelineConflict(VehicleError):
    """--driveline and the vehicle file's [driveline] parts disagree (CLI: exit 2)."""


@dataclass(frozen=True)
class DiffLayout:
    """Which differential sits where (docs/drivelines.md): ``center`` is open, locked, torsen,
    clutch or heptu (the HE-PTU's planetary in its stead); the axles open, locked, torsen or
    clutch, the rear also vectoring (an open differential with two controlled clutches from
    a shaft ``vectoring_overdrive`` faster than its case, each up to ``vectoring_capacity``).
    ``torsen_bias`` (TBR), ``clutch_preload`` (N·m) and ``clutch_ramp`` (share of the
    differential's input torque) apply to every torsen and clutch differential."""
    center: str = "open"
    front_axle: str = "open"
    rear_axle: str = "open"
    torsen_bias: float = 3.0
    clutch_preload: float = 150.0
    clutch_ramp: float = 0.3
    vectoring_overdrive: float = 0.1
    vectoring_capacity: float = 1500.0

    @property
    def topology(self) -> str:
        return "heptu" if self.center == "heptu" else "conventional"

    @property
    def types(self) -> tuple[str, str, str]:
        return (self.center, self.front_axle, self.rear_axle)

    @property
    def all_open(self) -> bool:
        """Every differential open (today's conventional or HE-PTU MJCF, unchanged)."""
        return all(t in ("open", "heptu") for t in self.types)

    def codes(self) -> tuple[int, int, int]:
        """The DIFF_* code of center, front, rear, the plugin's diff_code (the HE-PTU's center: open)."""
        return tuple(DIFF_TYPES.index(t) if t in DIFF_TYPES else DIFF_OPEN for t in self.types)

    def label(self, heptu_name: str = "heptu") -> str:
        """The combination's name, e.g. ``locked-center+torsen-rear``, ``optimized+locked-rear``;
        a built-in driveline's differentials its name (all open: ``conventional``; a Torsen
        center and rear: ``torsen``), however they were given."""
        if self.center != "heptu":
            for name, types in BUILTIN_LAYOUTS.items():
                if tuple(self.types) == types:
                    return name
        words = {"center": "center", "front_axle": "front", "rear_axle": "rear"}
        parts = [heptu_name] if self.center == "heptu" else []
        parts += [f"{t}-{words[p]}" for p, t in zip(PARTS, self.types) if t not in ("open", "heptu")]
        return "+".join(parts) if parts else "conventional"


def builtin_layout(driveline: str) -> tuple[str, str, str]:
    """(center, front axle, rear axle) of a built-in driveline name."""
    if driveline in HEPTU_DRIVELINES:
        return ("heptu", "open", "open")
    return BUILTIN_LAYOUTS[driveline]


def resolve_layout(driveline: str | None, d, controller: bool = False) -> tuple[DiffLayout, str]:
    """The differentials of a run and its label, from ``--driveline`` (a built-in name, or None)
    and the vehicle's ``[driveline]`` table ``d`` (its ``center``, ``front_axle``,
    ``rear_axle``: None where the file does not name them). A file that names parts defines
    the driveline (unnamed parts open; an HE-PTU ``--driveline`` or ``controller`` supplies the
    center and may take the file's axles); a ``--driveline`` given beside it must agree, else
    :class:`DrivelineConflict` naming ``driveline.<part>``."""
    named = {p: getattr(d, p, None) for p in PARTS}
    tune = dict(torsen_bias=d.torsen_bias, clutch_preload=d.clutch_preload, clutch_ramp=d.clutch_ramp,
                vectoring_overdrive=d.vectoring_overdrive, vectoring_capacity=d.vectoring_capacity)
    if controller:
        driveline = driveline or "heptu"
    if all(v is None for v in named.values()):
        if driveline is None:
            driveline = "conventional"
        if controller or driveline in HEPTU_DRIVELINES:
            return DiffLayout("heptu", "open", "open", **tune), driveline
        if driveline not in BUILTIN_LAYOUTS:
            raise ValueError(f"driveline: unknown {driveline!r}")
        return DiffLayout(*BUILTIN_LAYOUTS[driveline], **tune), driveline
    heptu_given = controller or driveline in HEPTU_DRIVELINES
    if named["center"] == "heptu" and not heptu_given:
        raise DrivelineConflict(
            "driveline.center: 'heptu' takes its u controller from --driveline "
            f"({', '.join(HEPTU_DRIVELINES)}) or --controller"
            + (f", not --driveline {driveline}" if driveline else ""))
    if heptu_given:
        if named["center"] not in (None, "heptu"):
            raise DrivelineConflict(f"driveline.center: the vehicle file says {named['center']!r}, "
                                    f"--driveline {driveline} is the HE-PTU ('heptu')")
        lay = DiffLayout("heptu", named["front_axle"] or "open", named["rear_axle"] or "open", **tune)
        return lay, lay.label(driveline)
    lay = DiffLayout(*(named[p] or "open" for p in PARTS), **tune)
    if driveline is not None:
        if driveline not in BUILTIN_LAYOUTS:
            raise ValueError(f"driveline: unknown {driveline!r}")
        for p, mine, theirs in zip(PARTS, lay.types, BUILTIN_LAYOUTS[driveline]):
            if mine != theirs:
                raise DrivelineConflict(f"driveline.{p}: the vehicle file gives {mine!r}, --driveline "
                                        f"{driveline} has {theirs!r} (leave --driveline out, or make them agree)")
        return lay, driveline
    return lay, lay.label()


def topology_of(driveline: str) -> str:
    return "conventional" if driveline in BUILTIN_LAYOUTS else "heptu"


def diff_friction(code, t_in, bias, preload, ramp):
    """The friction torque limit between a differential's outputs (docs/drivelines.md), from its
    input torque: Torsen (TBR−1)/(TBR+1)·|T_in|, so that T_high ≤ TBR·T_low; clutch-pack
    T_pre + c·|T_in|; open, locked and vectoring (its controller sets its clutches): 0."""
    if code == DIFF_TORSEN:
        return (bias - 1.0) / (bias + 1.0) * abs(t_in)
    if code == DIFF_CLUTCH:
        return preload + ramp * abs(t_in)
    return 0.0


def u_hept_from_speeds(omega0: float, omega_front_axle: float, u_fd: float) -> float:
    """u_HE-PTU = (ω_0/ω_front_axle)/u_fd (docs/reference/model.md, u_HE-PTU)."""
    return omega0 / (omega_front_axle * u_fd)


OMEGA_MIN = 2.0  # rad/s: power mode applies T = P*/OMEGA_MIN below it (src: HM_OMEGA_MIN)


def ring_speed_for(u, omega0, K, u_lock):
    """Ring speed that gives ratio u: from ω_s + K·ω_r = (1+K)·ω_c and the front gearing,
    u = u_lock·ω_0/(ω_0 + K·ω_r)  ⇒  ω_r = ω_0·(u_lock/u − 1)/K."""
    return omega0 * (u_lock / u - 1.0) / K


def kloss(x):
    """Normalized eddy-current brake torque curve (Kloss form), x = ω/ω_c: 2x/(1+x²)."""
    return 2.0 * x / (1.0 + x * x)


def torque_limit(torque, omega0, torque_max, power_max):
    """The power unit's torque within |T| ≤ T_max and |T·ω_0| ≤ P_max."""
    tmax = torque_max
    if abs(omega0) > 1e-6:
        tmax = min(tmax, power_max / abs(omega0))
    return max(-tmax, min(tmax, torque))


def power_torque(power_cmd, omega0, torque_max, power_max):
    """Power mode: T = P*/max(|ω_0|, ω_min) within the limits."""
    w = max(abs(omega0), OMEGA_MIN)
    return torque_limit(power_cmd / w, omega0, torque_max, power_max)


def power_capped(torque, power, omega0):
    """A torque additionally limited to |T·ω_0| ≤ power (the power protocol's ramp)."""
    cap = power / max(abs(omega0), OMEGA_MIN)
    return max(-cap, min(cap, torque))


def governor_step(integral, omega0_cmd, omega0, dt, kp, ki, torque_max, power_max):
    """One step of the PI speed governor with conditional-integration anti-windup (the
    integral grows only while unsaturated or unwinding): (integral', torque)."""
    e = omega0_cmd - omega0
    raw = kp * e + ki * (integral + e * dt)
    t = torque_limit(raw, omega0, torque_max, power_max)
    if t == raw or (raw > t and e < 0) or (raw < t and e > 0):
        integral += e * dt
    return integral, torque_limit(kp * e + ki * integral, omega0, torque_max, power_max)


def brake_step(integral, field, u_cmd, omega0, omega_ring, dt, K, u_lock, kp, ki, capacity,
               eddy, omega_c, tau):
    """One step of the ring-speed servo and brake (:class:`RingBrake`): (integral', field',
    ω_r target, servo torque command, frictionloss, applied ring torque)."""
    target = ring_speed_for(u_cmd, omega0, K, u_lock)
    direction = 1.0 if omega0 >= 0 else -1.0
    # Positive error: the ring turns backwards faster than wanted → more brake.
    e = (target - omega_ring) * direction
    raw = kp * e + ki * (integral + e * dt)
    t = min(max(raw, 0.0), capacity)
    if t == raw or (raw > t and e < 0) or (raw < t and e > 0):
        integral += e * dt
    t_cmd = min(max(kp * e + ki * integral, 0.0), capacity)
    if not eddy:
        return integral, field, target, t_cmd, t_cmd, 0.0
    # eddy: the field that gives t_cmd at the *target* ring speed (the measured speed would
    # close a second, unstable loop through the Kloss curve), then the field lag; kloss is
    # odd, so the torque opposes ω_r.
    x_t = max(abs(target), 0.05 * omega_c) / omega_c
    f_cmd = min(1.0, t_cmd / (capacity * kloss(x_t)))
    field += (f_cmd - field) * min(1.0, dt / tau)
    return integral, field, target, t_cmd, 0.0, -capacity * field * kloss(omega_ring / omega_c)


class PowerUnit:
    """Torque source at the transfer-case input, within |T| ≤ T_max and |T·ω_0| ≤ P_max. Speed
    mode: the PI governor tracks ω_0*; power mode: T = P*/max(|ω_0|, ω_min); torque mode: T given."""

    def __init__(self, v: Vehicle):
        self.p = v.power_unit
        self.integral = 0.0
        self.torque = 0.0

    def limit(self, torque: float, omega0: float) -> float:
        return torque_limit(torque, omega0, self.p.torque_max, self.p.power_max)

    def speed(self, omega0_cmd: float, omega0: float, dt: float) -> float:
        p = self.p
        self.integral, self.torque = governor_step(self.integral, omega0_cmd, omega0, dt, p.governor_kp,
                                                   p.governor_ki, p.torque_max, p.power_max)
        return self.torque

    def power(self, power_cmd: float, omega0: float) -> float:
        self.torque = power_torque(power_cmd, omega0, self.p.torque_max, self.p.power_max)
        return self.torque

    def speed_within_power(self, omega0_cmd: float, omega0: float, dt: float, power: float) -> float:
        """The governor, additionally limited to |T·ω_0| ≤ power (the power protocol's ramp)."""
        self.torque = power_capped(self.speed(omega0_cmd, omega0, dt), power, omega0)
        return self.torque

    def set_torque(self, torque_cmd: float, omega0: float) -> float:
        self.torque = self.limit(torque_cmd, omega0)
        return self.torque


class RingBrake:
    """HE-PTU ring brake and its ring-speed servo. The servo turns a commanded u_HE-PTU into a
    target ring speed (:func:`ring_speed_for`) and a PI brake torque T_B ∈ [0, capacity]; the
    brake only opposes the ring's rotation (P_brake = |T_B·ω_r| ≥ 0).

    ``ideal``: the torque is the command, holding at zero slip (the ring joint's frictionloss,
    a constraint). ``eddy``: T = capacity·f·kloss(|ω_r|/ω_c), field f ∈ [0, 1] with a
    first-order lag τ, no holding torque at rest (an explicit applied torque: implicit joint
    damping would bypass the gear constraints, which MuJoCo solves with M alone)."""

    def __init__(self, v: Vehicle):
        self.d = v.driveline
        self.model = self.d.brake_model
        self.integral = 0.0
        self.t_cmd = 0.0        # N·m, the servo's torque command
        self.field = 0.0        # eddy field f
        self.omega_target = 0.0

    def update(self, u_cmd: float, omega0: float, omega_ring: float, dt: float) -> tuple[float, float]:
        """One physics step: (frictionloss, applied torque) of the ring joint; ideal (T_B, 0),
        eddy (0, −T(ω_r)·sign(ω_r))."""
        d = self.d
        (self.integral, self.field, self.omega_target, self.t_cmd, frictionloss, torque) = brake_step(
            self.integral, self.field, u_cmd, omega0, omega_ring, dt, d.K, d.u_lock, d.ring_servo_kp,
            d.ring_servo_ki, d.brake_capacity, self.model != "ideal", d.eddy_omega_c, d.eddy_tau)
        return frictionloss, torque
