"""A grade approached from the flat (issue 20, item 7): a course flat up to x = 25 m, then
rising at a segment's ``grade``. The terrain stays continuous across the grade break, the
tires meet the break where the heightfield has it and with no more load than a grade break
(not a step) implies, and on the grade the driveline climbs or slides back as its
quasi-static limit (hemob_mj.physics.quasistatic.grade_limit) says, pitched at atan(grade)
plus the suspension's static deflection under the load transfer."""
from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
import pytest

from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics.driveline import DiffLayout, builtin_layout
from hemob_mj.physics.quasistatic import grade_demand_and_loads, grade_limit
from hemob_mj.physics.terrain import ScenarioError, Terrain, scenario_from_dict

V = load_vehicle()
MU, FR = 0.5, 0.015           # the segment's μ_px over the whole course, asphalt's f_r
X0 = 25.0                     # m, where the grade starts
SPEED = 3.0                   # m/s, commanded
G_OPEN, G_LOCKED = grade_limit(V, DiffLayout(), MU, FR), grade_limit(V, DiffLayout("locked"), MU, FR)


def _ramp(g: float, length: float = 120.0, **kw) -> dict:
    return {"name": "ramp", "base": "asphalt", "roughness": False, "variation": False, "length": length,
            "segment": [{"x0": 0.0, "x1": length, "mu_px": MU}, {"x0": X0, "x1": length, "grade": g}], **kw}


def test_a_grade_segment_is_a_continuous_grade_break_in_the_heightfield_and_the_tire_queries():
    T = Terrain(scenario_from_dict(_ramp(0.3, length=60.0)), track=V.geometry.track)
    want = 0.3 * np.maximum(T.x - X0, 0.0)
    assert np.allclose(T.height, want[None, :], rtol=0, atol=1e-12)
    # continuous: no node steps by more than the grade over a cell (a step would)
    assert np.abs(np.diff(T.height, axis=1)).max() <= 0.3 * T.dx * (1 + 1e-9)
    # the tire queries across the break: the bilinear surface of those nodes, within the
    # chord's error over the cell holding the kink (≤ Δgrade·dx/4), its slope 0 then 0.3
    px = np.linspace(X0 - 1.0, X0 + 1.0, 401)
    h, dhdx, dhdy, mu, _, _ = T.sample(px, np.full_like(px, 0.4))
    assert np.abs(h - 0.3 * np.maximum(px - X0, 0.0)).max() <= 0.3 * T.dx / 4 + 1e-12
    assert np.allclose(dhdx[px < X0 - T.dx], 0.0) and np.allclose(dhdx[px > X0 + T.dx], 0.3)
    assert np.all(dhdy == 0.0) and np.all(mu == MU)
    # the MuJoCo heightfield holds the same heights (float32 elevations)
    sim = make_simulation("auto", V, T, "conventional", Protocol("speed", 1.0))
    m = sim.model
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, "terrain")
    a, n = m.hfield_adr[i], m.hfield_nrow[i] * m.hfield_ncol[i]
    _, z0, zr = T.hfield()
    elev = m.hfield_data[a:a + n].reshape(m.hfield_nrow[i], m.hfield_ncol[i])
    assert np.allclose(z0 + elev * zr, T.height, atol=1e-6 * zr)


def test_grade_segments_compose_and_a_window_holds_the_same_heights():
    """Segments' grades replace the scenario's over their range, the last one wins where they
    overlap, and beyond them the scenario's grade goes on from the height they reached; a
    moving window's nodes hold the whole grid's heights."""
    sc = _ramp(0.2, grade=0.05, length=100.0)
    sc["segment"][1]["x1"] = 80.0
    sc["segment"] += [{"x0": 40.0, "x1": 50.0, "grade": -0.1}, {"x0": 60.0, "x1": 70.0, "grade": 0.0}]
    T = Terrain(scenario_from_dict(sc), track=V.geometry.track)

    def slope(x):
        g = np.where((x >= X0) & (x < 80.0), 0.2, 0.05)
        g = np.where((x >= 40.0) & (x < 50.0), -0.1, g)
        return np.where((x >= 60.0) & (x < 70.0), 0.0, g)
    fine = np.linspace(0.0, 100.0, 100001)
    want = np.interp(T.x, fine, np.concatenate([[0.0], np.cumsum(slope(fine[:-1] + 5e-4) * 1e-3)]))
    assert np.allclose(T.height[0], want, rtol=0, atol=1e-9)
    Tw = Terrain(scenario_from_dict({**sc, "window": [20.0, 20.0]}), track=V.geometry.track)
    W = Tw.window_maps(47.0, 0.0)
    i0 = int(np.searchsorted(T.x, W.x[0] - 1e-9))
    assert np.array_equal(W.x, T.x[i0:i0 + len(W.x)])
    assert np.allclose(W.height, T.height[:, i0:i0 + len(W.x)], rtol=0, atol=1e-12)


def test_a_grade_segment_covers_the_whole_width():
    bad = _ramp(0.2)
    bad["segment"][1]["track"] = "left"
    with pytest.raises(ScenarioError, match=r'^s\.toml: segment\[1\]\.grade: a grade is the whole width'):
        scenario_from_dict(bad, "s.toml: ")
    with pytest.raises(ScenarioError, match=r"^s\.toml: segment\[1\]\.grade: Input should be less"):
        scenario_from_dict(_ramp(0.7), "s.toml: ")


@functools.cache
def ramp_run(driveline: str, grade: float):
    T = Terrain(scenario_from_dict(_ramp(grade)), track=V.geometry.track)
    p = Protocol("speed", SPEED)
    res = run(V, T, driveline, p, 20.0)          # the default engine (the plugin)
    assert res.diverged is None
    return res.history


def _front_x(h):
    return h["x"] + V.geometry.wheelbase / 2 * np.cos(h["pitch"])


@pytest.mark.parametrize("driveline, where, climbs", [
    ("conventional", 0.93, True),     # just below the all-open limit (the unloaded front axle's)
    ("conventional", "between", False),
    ("part-time", "between", True)])  # a locked center: the whole weight, μ − f_r
def test_a_grade_approached_from_the_flat(driveline, where, climbs):
    lim = grade_limit(V, DiffLayout(*builtin_layout(driveline)), MU, FR)
    grade = round(0.5 * (G_OPEN + G_LOCKED) if where == "between" else where * lim, 4)
    h = ramp_run(driveline, grade)
    t, x, vx, xf = h["t"], h["x"], h["v_x"], _front_x(h)
    # on the flat, before the front wheels reach the grade, it reaches its speed: the slip that
    # rolling resistance asks on asphalt is f_r/k = 0.015/20 < 0.1 %; 1 % holds the servo's ripple
    flat = (t > 4.0) & (xf < X0 - 1.0)
    assert flat.sum() > 100 and np.abs(vx[flat] - SPEED).max() < 0.01 * SPEED
    # the tires meet the grade break where the heightfield has it. Crossing it, a wheel's
    # vertical velocity changes by Δv = V·sin(atan(grade)); the load that can add to a wheel
    # (unsprung m_u on a tire k_t, c_t, under a suspension damper c_s to a far heavier body)
    # is at most Δv·(√(k_t·m_u) + c_t + c_s) above its static load (a step would add far
    # more), and no wheel leaves the ground
    rz = h["w_r_z"]
    wh = V.wheel
    m_u = wh.unsprung_mass
    dv = SPEED * math.sin(math.atan(grade))
    jump = dv * (math.sqrt(wh.tire_stiffness * m_u) + wh.tire_damping + V.suspension.damping)
    near = (xf > X0 - 5.0) & (x < X0 + V.geometry.wheelbase / 2 + 5.0)
    static = rz[flat].mean(axis=0)
    assert np.all(rz[near] > 0.0)
    assert np.all(rz[near].max(axis=0) - static < jump), (rz[near].max(axis=0) - static, jump)
    assert rz[near].max(axis=0).min() - static.max() > 0.3 * jump     # it is felt
    # where: the front wheels' peak with their centre within a contact length (R·tan(Δθ/2)
    # ahead) and a log period's travel of the break; the rear's a wheelbase later
    for i, off in ((0, V.geometry.wheelbase / 2), (2, -V.geometry.wheelbase / 2)):
        k = np.flatnonzero(near)[np.argmax(rz[near, i])]
        assert x[k] + off * math.cos(h["pitch"][k]) == pytest.approx(X0, abs=0.3), i
    on = xf > X0 + 1.0
    assert on.any()                                       # it reached the grade
    last = t >= t[-1] - 3.0
    advanced = x[last][-1] - x[last][0]
    if not climbs:
        # above its limit it cannot hold the grade: it stops on it and slides back
        assert xf.max() > X0 + 1.0 and advanced < 0.0 and vx[-1] < -0.1
        return
    assert advanced > 0.5 * SPEED * 3.0 and np.all(vx[last] > 0.5 * SPEED)
    # steady on the grade: the axle loads are the quasi-static load transfer's (within
    # W·sinθ·δ/L per axle, δ = 0.02 m: the CG's shift with the springs' deflection), and
    # the pitch is atan(grade) plus the springs' (in series with the tires) deflection under
    # it, (ΔR_z,r − ΔR_z,f)/(k_eff·L), within 15 % of that deflection's pitch
    th = math.atan(grade)
    _, qs = grade_demand_and_loads(V, grade, FR, SPEED)
    W = V.total_mass * 9.81
    tol = W * math.sin(th) * 0.02 / V.geometry.wheelbase / 2
    rz_on = rz[last].mean(axis=0)
    assert np.abs(rz_on - qs).max() < tol, (rz_on, qs, tol)
    k_eff = 1.0 / (1.0 / V.suspension.stiffness + 1.0 / wh.tire_stiffness)
    level = W * math.cos(th) / 4                                    # each wheel's load without the transfer
    d_pitch = ((qs[2] - level) - (qs[0] - level)) / (k_eff * V.geometry.wheelbase)
    pitch = -h["pitch"][last]                                       # nose up is negative
    assert np.abs(pitch - (th + d_pitch)).max() < 0.15 * d_pitch, (pitch.mean(), th, d_pitch)


def test_the_grade_from_flat_example_climbs_and_crests(tmp_path):
    """examples/grade-from-flat.toml: the vehicle drives onto the 0.30 climb from the flat
    (asphalt, below every driveline's limit) and over the crest at x = 60 m: at the top it has
    risen 35 m × 0.30 = 10.5 m (less the chassis' change of pitch, a few cm), and on the
    climb it pitched up by atan(0.30) within the suspension's deflection (0.02 rad)."""
    import math
    from pathlib import Path

    from hemob_mj.apps.cli import main
    from hemob_mj.io.log import read_log
    ex = Path(__file__).resolve().parents[1] / "examples" / "grade-from-flat.toml"
    out = tmp_path / "o"
    assert main(["simulate", "--driveline", "conventional", "--terrain", str(ex), "--speed", "4",
                 "--duration", "22", "--out", str(out)]) == 0
    veh = read_log(out / "run.mcap", topics=["/vehicle"])["/vehicle"]
    x = np.array([m["x"] for m in veh])
    z = np.array([m["z"] for m in veh])
    pitch = np.array([m["pitch"] for m in veh])
    assert x[-1] > 65.0                                   # over the crest
    flat, top = z[x < 15.0].mean(), z[(x > 66.0) & (x < 80.0)].mean()
    assert top - flat == pytest.approx(0.30 * 35.0, abs=0.1)
    on = (x > 35.0) & (x < 50.0)                          # the whole wheelbase on the climb
    assert abs(np.median(-pitch[on]) - math.atan(0.30)) < 0.02     # nose up is negative
