"""The ground's changes along x on Bekker–Wong soil (physics/soil.ramp, docs/soils.md): a wheel
rolling onto a soil, into its front wheel's rut and off the soil changes its depth over its
contact length l, not in one step.

Bounds (the ramp's descent against gravity's). The ground under a wheel descends at most at
v_t·σ, σ = z/l, v_t = max(|v_x|, |ω·r_w|); a wheel starting from rest vertically and
accelerating down at least at g while its load is below the static one (its suspension pushes
it down too) lags that ground by at most (v_t·σ)²/(2g), which its tire's static deflection
δ_s = W_s/K_t loses at most: R_z ≥ W_s·(1 − (v_t·σ)²/(2g·δ_s)). Climbing out, the ground rises
at v_t·σ under a wheel of unsprung mass m_u: its tire compresses at most by v_t·σ·√(m_u/K_t)
(the mass's kinetic energy into the tire) and damps with C_t·v_t·σ: R_z ≤ W + v_t·σ·(√(K_t·m_u)
+ C_t), W the wheel's load in the soil."""
from __future__ import annotations

import math

import numpy as np
from conftest import flat, simulate

from hemob_mj.inputs.vehicle import load_vehicle

V = load_vehicle()
R, B, KT, CT = V.wheel.tire_radius, V.wheel.tire_width, V.wheel.tire_stiffness, V.wheel.tire_damping
P_T = V.wheel.inflation_pressure + V.wheel.carcass_pressure
G = 9.81
X0, X1 = 20.0, 32.0
LOAM = {"shape": "rectangle", "x0": X0, "x1": X1, "y0": -3.0, "y1": 3.0, "soil": "sandy-loam"}
SPEED = 2.0


def run():
    sim, res = simulate("conventional", flat("soil", patch=[LOAM]), duration=24.0, speed=SPEED)
    h = res.history
    wb = sim.v.geometry.wheelbase
    xw = h["x"][:, None] + np.array([1, 1, -1, -1]) * wb / 2 * np.cos(h["pitch"])[:, None]
    v_t = np.maximum(np.abs(h["w_v_x"]), np.abs(h["w_omega"]) * np.asarray(sim.v.rolling_radius))
    return sim, h, xw, v_t


def test_wheels_roll_onto_the_soil_into_the_rut_and_out_of_it_over_their_contact_length():
    sim, h, xw, v_t = run()
    assert h["x"][-1] > X1 + sim.v.geometry.wheelbase + 3.0                     # all wheels through
    rz, z = h["w_r_z"], h["w_sinkage"]
    for i in range(4):
        before = (xw[:, i] > X0 - 4.0) & (xw[:, i] < X0 - 1.0)
        inside = (xw[:, i] > X0 + 4.0) & (xw[:, i] < X1 - 2.0)
        entry = (xw[:, i] > X0 - 0.5) & (xw[:, i] < X0 + 2.0)
        exit_ = (xw[:, i] > X1 - 0.5) & (xw[:, i] < X1 + 2.0)
        w_s, w_in = rz[before, i].mean(), rz[inside, i].mean()
        # the total depth below the original surface (a rear wheel's is below its front's rut)
        depth = z[inside, i].mean() + (z[inside, i - 2].mean() if i >= 2 else 0.0)
        l = max(R * math.acos(1 - depth / R), w_in / (B * P_T))
        ramp = np.max(v_t[entry | exit_, i]) * depth / l             # m/s, the ground's fastest change
        low = w_s * (1 - ramp ** 2 / (2 * G * w_s / KT))
        high = w_in + ramp * (math.sqrt(KT * V.wheel.unsprung_mass) + CT)
        print(f"wheel {i}: W_s {w_s:.0f} N, depth {depth * 1e3:.1f} mm, l {l:.3f} m, v_t·σ {ramp:.2f} m/s; "
              f"entry min R_z {rz[entry, i].min():.0f} N (bound {low:.0f}), "
              f"exit max {rz[exit_, i].max():.0f} N (bound {high:.0f})")
        assert low > 0.3 * w_s                                                 # a bound that says something
        assert rz[entry, i].min() >= low and rz[exit_, i].max() <= high
        if i < 2:   # the front wheel sinks into fresh soil over about its contact length, not at once
            d = xw[entry, i] - X0
            zz = z[entry, i]
            assert np.all(zz[d < 0.25 * l] <= 0.5 * depth)
            assert np.all(zz[(d > 2.0 * l) & (d < 2.0)] >= 0.9 * depth)
    # off the soil, the depth left has decayed: the wheels ride on the original (level) surface,
    # their centres r − R_z/K_t above it
    o = sim.out
    assert h["x"][-1] > X1 + sim.v.geometry.wheelbase + 10.0
    assert np.allclose(o["wheel_pos"][:, 2], R - o["r_z"] / KT, atol=1e-4)
    # the summary's least WMI is not the rut's step any more
    assert np.min(h["w_wmi"][h["t"] > 2.0]) > 0.2
