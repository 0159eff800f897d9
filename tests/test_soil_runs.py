"""The Bekker–Wong law in the full-body model (docs/soils.md): steady runs on level uniform soil
against the closed forms (Wong, Theory of Ground Vehicles, ch. 2 and 4), multi-pass, the
power balance with the soil's dissipation, and bad [soil] input."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import flat, simulate, window, stderr_tail

from hemob_mj.apps.cli import main
from hemob_mj.physics.soil_catalog import SOILS
from hemob_mj.physics.terrain import ScenarioError, scenario_from_dict
from hemob_mj.inputs.vehicle import load_vehicle

V = load_vehicle()
B, R, D = V.wheel.tire_width, V.wheel.tire_radius, 2 * V.wheel.tire_radius


def soil(name, **kw):
    return flat("soil", soil={"law": "bekker-wong", "preset": name}, **kw)


def z0_wong(w, s):
    """Wong's rigid wheel: z_0 = [3W/((3 − n)(k_c + b·k_φ)√D)]^(2/(2n+1))."""
    return (3 * w / ((3 - s.n) * (s.k_c + B * s.k_phi) * math.sqrt(D))) ** (2 / (2 * s.n + 1))


def rc_wong(z, s):
    """R_c = (k_c + b·k_φ)·z^(n+1)/(n+1)."""
    return (s.k_c + B * s.k_phi) * z ** (s.n + 1) / (s.n + 1)


# a rigid wheel: the tire 250 times stiffer than the default and far above the soil's pressure;
# the front axle undriven (HE-PTU with no ring brake), so it rolls at s ≈ 0 (no slip sinkage)
RIGID = {"wheel": {"tire_stiffness": 1e8, "inflation_pressure": 2e6}, "driveline": {"brake_capacity": 0.0}}


def test_a_rigid_wheel_sinks_z0_and_meets_bekkers_compaction_resistance():
    s = SOILS["sandy-loam"]
    sim, res = simulate("non-optimized", soil("sandy-loam"), duration=8.0, speed=3.0, vehicle=RIGID)
    h = res.history
    w = window(h, 6.0)
    rz, z, frc = h["w_r_z"][w][:, :2], h["w_sinkage"][w][:, :2], h["w_f_rc"][w][:, :2]
    assert np.all(np.abs(h["w_slip"][w][:, :2]) < 0.005)            # free rolling
    assert np.all(np.abs(rz / rz.mean(0) - 1) < 0.03)                # steady load
    w_mean = rz.mean(0)
    z_ref = z0_wong(w_mean, s)
    err_z = np.abs(z.mean(0) / z_ref - 1)
    err_rc = np.abs(frc.mean(0) / rc_wong(z_ref, s) - 1)
    print(f"rigid, sandy loam: W {w_mean}, z {z.mean(0)} vs z_0 {z_ref}, R_c {frc.mean(0)} vs "
          f"{rc_wong(z_ref, s)}: errors {err_z}, {err_rc}")
    assert np.all(err_z < 0.05) and np.all(err_rc < 0.05)
    assert np.all(z.mean(0) > 0.02)                                  # really sinking (cm)
    # the tire really acts rigid: its deflection is far below the sinkage
    assert np.all(w_mean / 1e8 < 0.01 * z.mean(0))
    # the ride height follows the sinkage: the wheel centres stand r − z − R_z/K_t above the
    # original (level, z = 0) surface
    o = sim.out
    assert np.allclose(o["wheel_pos"][:2, 2], R - h["w_sinkage"][-1][:2] - o["r_z"][:2] / 1e8, atol=2e-4)


def test_driven_thrust_is_janosi_hanamoto_over_the_contact_and_rear_wheels_gain_from_the_ruts():
    s = SOILS["lete-sand"]
    sim, res = simulate("conventional", soil("lete-sand", grade=0.05), duration=8.0, speed=4.0)
    h = res.history
    w = window(h, 6.0)
    fx, rz, z = h["w_f_x"][w], h["w_r_z"][w], h["w_sinkage"][w]
    omega, vx = h["w_omega"][w], h["w_v_x"][w]
    r_w = np.asarray(sim.v.rolling_radius)
    slip = 1 - vx / (omega * r_w)                                   # the paper's slip, driving
    assert np.all(slip[:, :2] > 0.02)                                # really driving
    p_t = V.wheel.inflation_pressure + V.wheel.carcass_pressure
    zf = z[:, :2]                                                   # the front wheels: no rut
    l = np.maximum(R * np.arccos(1 - zf / R), rz[:, :2] / (B * p_t))
    x = slip[:, :2] * l / s.K
    jh = (B * l * s.c + rz[:, :2] * math.tan(math.radians(s.phi))) * (1 - (1 - np.exp(-x)) / x)
    err = np.abs(fx[:, :2].mean(0) / jh.mean(0) - 1)
    print(f"thrust lete-sand: F_x {fx[:, :2].mean(0)} vs Janosi–Hanamoto {jh.mean(0)}: errors {err}")
    assert np.all(err < 0.05)
    # multi-pass: the rear wheels in the front wheels' ruts sink less and meet less resistance
    frc = h["w_f_rc"][w]
    assert np.all(z[:, 2:].mean(0) < z[:, :2].mean(0))
    assert np.all(frc[:, 2:].mean(0) < frc[:, :2].mean(0))
    assert np.all(frc[:, :2].mean(0) > 100.0)
    # μ_px of the indices is the peak thrust over R_z
    assert np.allclose(h["w_mu_px"][w][:, :2], (B * l * s.c + rz[:, :2] * math.tan(math.radians(s.phi)))
                       / rz[:, :2], rtol=1e-9)


def test_the_power_balance_closes_with_the_soils_dissipation():
    # steady on level soil: the wheels' drive power = compaction (Σ f_rc·|V_x|) + slip
    # (Σ F_x·(ω·r_w − V_x)) + the air's drag; no term is left over
    sim, res = simulate("conventional", soil("lete-sand"), duration=8.0, speed=4.0)
    h = res.history
    w = window(h, 6.0)
    r_w = np.asarray(sim.v.rolling_radius)
    p_wheels = (h["w_torque"][w] * h["w_omega"][w]).sum(1).mean()
    p_soil = (h["w_f_rc"][w] * np.abs(h["w_v_x"][w])).sum(1).mean()
    p_slip = (h["w_f_x"][w] * (h["w_omega"][w] * r_w - h["w_v_x"][w])).sum(1).mean()
    v = h["v_x"][w]
    p_drag = (0.5 * sim.v.aero.rho * sim.v.aero.cda * v ** 3).mean()
    print(f"power: wheels {p_wheels:.1f} W = soil {p_soil:.1f} + slip {p_slip:.1f} + drag {p_drag:.1f}")
    assert p_soil > 0.5 * p_wheels                                  # the soil takes most of it
    assert p_soil + p_slip + p_drag == pytest.approx(p_wheels, rel=0.02)


@pytest.mark.parametrize("table,key", [
    ({"law": "bekker-wong", "preset": "lete-sand", "n": 0.0}, "soil.n"),
    ({"law": "bekker-wong", "preset": "lete-sand", "n": -1.0}, "soil.n"),
    ({"law": "bekker-wong", "preset": "lete-sand", "phi": 0.0}, "soil.phi"),
    ({"law": "bekker-wong", "preset": "lete-sand", "phi": 60.0}, "soil.phi"),
    ({"law": "bekker-wong", "preset": "lete-sand", "K": 0.0}, "soil.K"),
    ({"law": "bekker-wong", "preset": "lete-sand", "c": -1.0}, "soil.c"),
    ({"law": "bekker-wong", "preset": "mud"}, "soil.preset"),
    ({"law": "bekker-wong", "n": 0.8}, "soil.k_c"),
    ({"law": "sand"}, "soil.law"),
    ({"preset": "lete-sand"}, "soil.preset"),
    ({"law": "bekker-wong", "preset": "lete-sand", "k_c": 0.0, "k_phi": 0.0}, "soil.k_phi"),
    ({"law": "bekker-wong", "preset": "lete-sand", "kc": 1.0}, "soil.kc"),
    ("segment", "segment[0].soil"),
    ("patch", "patch[0].soil"),
])
def test_bad_soil_exits_2_naming_the_key(tmp_path, capsys, table, key):
    if table == "segment":
        body = 'name = "bad-soil"\n[[segment]]\nx0 = 10.0\nx1 = 20.0\nsoil = "quicksand"\n'
    elif table == "patch":
        body = ('name = "bad-soil"\n[[patch]]\nshape = "rectangle"\nx0 = 10.0\nx1 = 20.0\ny0 = -1.0\n'
                'y1 = 1.0\nsoil = "quicksand"\n')
    else:
        body = 'name = "bad-soil"\n[soil]\n' + "".join(
            f"{k} = {v!r}\n".replace("'", '"') for k, v in table.items())
    f = tmp_path / "bad.toml"
    f.write_text(body)
    rc = main(["simulate", "--quiet", "--out", str(tmp_path / "o"), "--driveline", "conventional",
               "--terrain", str(f), "--duration", "1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and key in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_a_soil_table_with_the_default_law_is_the_eq15_scenario():
    a = scenario_from_dict(flat("soil"))
    b = scenario_from_dict(flat("soil", soil={"law": "eq15"}))
    assert a == b
    with pytest.raises(ScenarioError, match="soil.n"):
        scenario_from_dict(flat("soil", soil={"law": "bekker-wong", "preset": "lete-sand", "n": 3.5}))


@pytest.mark.slow
# the default engine (the plugin) running the controller built in, or the controller on its
# numpy path in Python at the control instants (its terrain oracle queried from Python)
@pytest.mark.parametrize("path", ["auto", "python"])
@pytest.mark.parametrize("driveline", ["optimized", "adaptive"])
def test_the_optimizing_controllers_drive_on_soil_with_the_wheels_peak_thrust(driveline, path):
    from hemob_mj.engine.runner import make_simulation, run
    from hemob_mj.engine.sim import Protocol, default_controller
    from hemob_mj.physics.terrain import Terrain
    sc = scenario_from_dict(soil("lete-sand"))
    T = Terrain(sc, track=V.geometry.track)
    ctrl = None
    if path == "python":
        ctrl = default_controller(driveline, V)
        ctrl.compiled = False           # the numpy solve: the plugin calls it at each instant
    sim = make_simulation("auto", V, T, driveline, Protocol("speed", 6.0), controller=ctrl)
    assert sim.engine == "plugin" and sim.instants_compiled == (path == "auto")
    res = run(V, T, driveline, Protocol("speed", 6.0), 6.0, sim=sim)
    assert res.diverged is None
    h = res.history
    w = window(h, 4.0)
    assert h["v_x"][w].mean() > 5.0
    u = np.asarray(h["u_hept_cmd"], float)[w]
    assert np.all(np.isfinite(u)) and np.all((u >= V.driveline.u_lock - 1e-12) & (u <= V.driveline.u_max + 1e-12))
    if driveline == "optimized":
        # the oracle on soil: the wheels' μ_px is their peak thrust over R_z, not the base's map
        q = sim.terrain_query(sim.out["wheel_pos"][:, 0], sim.out["wheel_pos"][:, 1])
        assert np.array_equal(q[0], sim.out["mu"]) and np.all(q[0] != T.sample_properties(
            sim.out["wheel_pos"][:, 0], sim.out["wheel_pos"][:, 1])[0])


def test_a_segment_sets_a_soil_on_its_track_of_an_eq15_course():
    seg = [{"track": "left", "x0": 40.0, "x1": 200.0, "soil": "lete-sand"}]
    sim, res = simulate("conventional", flat("soil", segment=seg), duration=8.0, speed=4.0)
    h = res.history
    x_wheel = h["x"][:, None] + np.array([1, 1, -1, -1]) * sim.v.geometry.wheelbase / 2
    on = x_wheel >= 40.5
    z, frc, fr = h["w_sinkage"], h["w_f_rc"], h["w_f_r"]
    left = np.array([True, False, True, False])
    assert np.all(z[:, ~left] == 0.0) and np.all(frc[:, ~left] == 0.0)      # the right track: Eq. 15
    assert np.all(fr[:, ~left] == pytest.approx(0.12))
    assert np.all(z[:, 0][~on[:, 0]] == 0.0) and np.all(z[:, 0][on[:, 0]] > 0.005)   # FL in the sand
    assert np.all(frc[:, 0][on[:, 0]] > 100.0)
    assert res.diverged is None and h["v_x"][-200:].mean() > 3.0


@pytest.mark.slow
def test_the_benchmarks_soil_suite_prints_the_bekker_law_as_a_ratio_to_eq15(tmp_path):
    """scripts/benchmark.py --soil, shortened (no timing is asserted): every driveline on Eq. 15,
    on a [soil] course and a soil patch, as µs/step and ×eq15, writing nothing where it runs."""
    import subprocess
    import sys
    from pathlib import Path
    script = Path(__file__).resolve().parents[1] / "scripts" / "benchmark.py"
    out = subprocess.run([sys.executable, str(script), "--soil", "--seconds", "0.2", "--repeat", "1"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, stderr_tail(out.stderr)
    lines = out.stdout.splitlines()
    assert lines[0].startswith("soil suite") and all(c in lines[1] for c in ("eq15", "lete-sand", "lete patch"))
    for dl in ("conventional", "non-optimized", "optimized", "adaptive"):
        line = next(ln for ln in lines if ln.strip().startswith(dl + " "))
        assert line.count("x)") == 3 and "(1.00x)" in line, line
    assert list(tmp_path.iterdir()) == []
