"""The built-in driver: the target theoretical speed V*(t), the commanded input speed
ω_0* = V*/r_a*^0 (Eq. 21) with the acceleration the driver asks for, and the controllers' force
demand (Eq. 1's right side). The plugin's driver (src/driver.c) is held to these by tests;
Python's control instants (SimulationBase._measure, apps/plugin_env) call them. NaN stands for
"none" (no instant before, no acceleration asked for), as in the C.
"""
from __future__ import annotations

import math


def target_speed(t, speed, ramp, v0=0.0):
    """V*(t): from ``v0`` (the scenario's ``start_speed``; 0: from rest) to ``speed`` (m/s)
    over the power unit's ramp time ``ramp`` (s)."""
    return v0 + (speed - v0) * min(1.0, t / ramp)


def driver_command(v_star, v_star_prev, asks, r_a_star0, ctrl_dt):
    """(ω_0*, a_desired) of a control instant: ω_0* = V*/r_a*^0 (Eq. 21, r_a*^0 of the step
    just taken); with ``asks`` the driver asks for the acceleration of V* over the last
    control period (0 at the first instant, ``v_star_prev`` NaN), else NaN (none: the force
    demand then takes the acceleration that happened)."""
    a_des = math.nan
    if asks:
        a_des = 0.0 if math.isnan(v_star_prev) else (v_star - v_star_prev) / ctrl_dt
    return v_star / r_a_star0, a_des


def force_demand(f_x, mass, a_desired, v_x, v_x_prev, ctrl_dt):
    """Eq. 1's circumferential force demand: Σ F_x − m·a_actual + m·a_desired, a_actual from
    the chassis speed over the last control period (0 at the first instant, ``v_x_prev`` NaN),
    a_desired NaN: a_actual. A wheel spinning on a low-μ patch thus does not lower the demand."""
    a_act = 0.0 if math.isnan(v_x_prev) else (v_x - v_x_prev) / ctrl_dt
    a_des = a_act if math.isnan(a_desired) else a_desired
    f_sum = 0.0
    for i in range(f_x.shape[0]):
        f_sum += f_x[i]
    return f_sum + mass * (a_des - a_act)
