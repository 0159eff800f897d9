"""The engine plugin against the independent references: its per-step laws (the C under
hemob_mj/plugin/src, and the Python laws of hemob_mj.physics that the product keeps beside
them) against the tests' numpy oracle (tests/oracle.py) on random and edge states, the
controllers' quasistatic choice and estimator against their numpy forms, and whole runs of
the plugin against the numpy reference stepper (tests/reference_stepper.py), with the
tolerances of the physics."""
from __future__ import annotations

import ctypes

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hemob_mj import driveline, indices, plugin
from hemob_mj import quasistatic as Q
from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics import terrain as tr
from hemob_mj.physics.terrain import PRESET_NAMES, Terrain, preset_scenario
from hemob_mj.physics.tire import TireParams
from hemob_mj.physics.tire import tire_step as tire_step_product
from oracle import terrain_sample as numpy_terrain_sample
from oracle import PowerUnit, RingBrake, indices_now, tire_step
from oracle import choose as numpy_choose
from reference_stepper import ReferenceSimulation
from hemob_mj.inputs.vehicle import load_vehicle, replace

V = load_vehicle()
TP = TireParams.from_vehicle(V)
REL = 1e-12
D = ctypes.c_double
PD = ctypes.POINTER(D)


from plugin_abi import Brake as _Brake, Wheel as _Wheel  # noqa: E402 — one declaration for every test file


class _Indices(ctypes.Structure):
    _fields_ = [("wmi", D * 4), ("vmi", D), ("k_a", D * 2), ("r_a0", D), ("r_a_star0", D), ("m_h", D * 2),
                ("v_a", D), ("v_a_star", D), ("s_delta_a", D), ("eta_vmp", D)]


def _lib():
    """The engine plugin's library, its laws' signatures declared (hemob_mj/plugin/src/hemob.h)."""
    L = plugin.library()
    L.hm_wheel_step.argtypes = [D] * 17 + [ctypes.POINTER(_Wheel)]
    L.hm_sample_point.argtypes = [PD, D, D, D, D, ctypes.c_int, D, D, ctypes.c_int, PD]
    L.hm_sample_height_point.argtypes = L.hm_sample_point.argtypes
    L.hm_governor_step.argtypes = [D] * 8 + [PD]
    L.hm_brake_step.argtypes = [D] * 11 + [ctypes.c_int, D, D, ctypes.POINTER(_Brake)]
    L.hm_state_indices.argtypes = [PD] * 5 + [D] * 5 + [ctypes.POINTER(_Indices)]
    L.hm_qs_choose.restype = D
    L.hm_qs_choose.argtypes = [PD] * 4 + [D, ctypes.c_int, PD, D, D, D, ctypes.c_int, ctypes.c_int, D, D]
    L.hm_ka_estimate.argtypes = [PD] * 5 + [D] * 3
    return L


LIB = _lib()


def _p(a: np.ndarray):
    """A contiguous float64 array's pointer (the array must outlive the call)."""
    assert a.dtype == np.float64 and a.flags.c_contiguous
    return a.ctypes.data_as(PD)


def _arr(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


def plugin_tire_step(s, tan_a, omega, r_w, v_x, v_y, r_z, mu, k, f_r, p: TireParams, dt):
    """The plugin's wheel law (hm_wheel_step) on the four wheels: (s', tan_a', F_x, F_y, R_x)."""
    out, w = np.empty((5, 4)), _Wheel()
    for i in range(4):
        LIB.hm_wheel_step(s[i], tan_a[i], omega[i], r_w[i], v_x[i], v_y[i], r_z[i], mu[i], k[i], f_r[i], p.sigma,
                          p.v_eps, p.k_alpha, p.zeta, p.spin_inertia, p.corner_mass, dt, ctypes.byref(w))
        out[:, i] = w.s, w.tan_a, w.f_x, w.f_y, w.r_x
    return tuple(out)


def close(a, b, rel=REL, scale=0.0):
    """|a − b| ≤ rel·max(|a|, |b|, scale): relative to the value, or to the quantity's own
    scale where the value is a near-cancelling sum (a force of 1e-11 N that is the
    difference of two terms of μ·R_z has no 12 significant digits to agree on)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.all(np.abs(a - b) <= rel * np.maximum(np.maximum(np.abs(a), np.abs(b)), scale))


speeds = st.one_of(st.floats(-30, 30), st.sampled_from([0.0, 1e-12, -1e-12, 0.005, -0.005]))
wheel_states = st.fixed_dictionaries({
    "s": st.one_of(st.floats(-1, 1), st.just(0.0)),
    "tan_a": st.floats(-2, 2),
    "omega": st.one_of(st.floats(-80, 80), st.just(0.0)),       # rad/s: standstill, reversing
    "v_x": speeds, "v_y": st.floats(-5, 5),
    "r_z": st.one_of(st.floats(0, 30000), st.just(0.0)),        # wheel lift: R_z = 0
    "mu": st.floats(0.05, 1.2), "k": st.floats(1, 40), "f_r": st.floats(0, 0.5),
    "r_w": st.floats(0.3, 0.6)})


@settings(max_examples=300, deadline=None, derandomize=True)
@given(ws=st.lists(wheel_states, min_size=4, max_size=4), dt=st.sampled_from([1e-3, 5e-4, 2e-3]))
def test_force_law_matches_the_numpy_reference(ws, dt):
    """The plugin's wheel law (C) and the product's Python law against the numpy oracle."""
    a = {k: np.array([w[k] for w in ws]) for k in ws[0]}
    args = tuple(a[k] for k in ("s", "tan_a", "omega", "r_w", "v_x", "v_y", "r_z", "mu", "k", "f_r"))
    ref = tire_step(*args, TP, dt)
    f_peak = a["mu"] * a["r_z"]
    for who, got in (("plugin", plugin_tire_step(*args, TP, dt)), ("python", tire_step_product(*args, TP, dt))):
        # slips on their unit scale; forces on μ·R_z (F_x, F_y) and f_r·R_z (R_x)
        for name, r, g, sc in zip(("s", "tan_a", "f_x", "f_y", "r_x"), ref, got,
                                  (1.0, 1.0, f_peak, f_peak, a["f_r"] * a["r_z"])):
            assert close(r, g, scale=sc), (who, name, r, g)


def test_force_law_edge_states_exactly():
    # saturation: |F_x| is μ·R_z exactly; standstill: no force, no NaN; lift: nothing at all
    z = np.zeros(4)
    cases = [dict(s=np.full(4, 0.9), omega=np.full(4, 60.0), v_x=np.full(4, 1.0), r_z=np.full(4, 6000.0)),
             dict(s=z, omega=z, v_x=z, r_z=np.full(4, 6000.0)),
             dict(s=np.full(4, 0.2), omega=np.full(4, -20.0), v_x=np.full(4, -5.0), r_z=z)]
    for c in cases:
        mu, k, fr, r_w = np.full(4, 0.55), np.full(4, 7.5), np.full(4, 0.12), np.full(4, 0.46)
        ref = tire_step(c["s"], z, c["omega"], r_w, c["v_x"], z, c["r_z"], mu, k, fr, TP, 1e-3)
        got = np.array(plugin_tire_step(c["s"], z, c["omega"], r_w, c["v_x"], z, c["r_z"], mu, k, fr, TP, 1e-3))
        assert np.all(np.isfinite(got))
        for r, g in zip(ref, got):
            assert close(r, g, scale=0.55 * c["r_z"])
        if c["s"][0] == 0.9:
            assert np.array_equal(np.abs(got[2]), 0.55 * c["r_z"])      # saturated: |F_x| = μ·R_z
    assert np.all(np.abs(got[2:]) == 0.0)        # lifted wheel: F_x = F_y = R_x = 0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(px=st.floats(-20, 320), py=st.floats(-10, 10), seed=st.integers(0, 3))
def test_terrain_queries_match(px, py, seed):
    """The plugin's terrain query (C) and the product's Python one against the numpy oracle,
    on the course and beyond its edges (clamped alike)."""
    T = _terrain(seed)
    ref = numpy_terrain_sample(T, np.array([px]), np.array([py]))[:, 0]
    maps = _arr(T._maps)
    grid = (float(T.x[0]), float(T.dx), int(T.nx), float(T.y[0]), float(T.dy), int(T.ny))
    out = np.empty(6)
    LIB.hm_sample_point(_p(maps), px, py, *grid, _p(out))
    assert close(ref, out)
    mine = np.empty(6)
    tr.sample_point(maps, px, py, *grid, mine)
    assert close(ref, mine)
    # the public query is the Python function's: the same bits
    assert np.array_equal(T.sample_stacked(np.array([px]), np.array([py]))[:, 0], mine)
    side = np.full(6, np.nan)                  # the tire's side samples: the height only, the same
    LIB.hm_sample_height_point(_p(maps), px, py, *grid, _p(side))
    assert np.array_equal(side[:3], out[:3]) and np.isnan(side[3:]).all()


def test_the_controllers_terrain_oracle_is_the_numpy_sample():
    """A plugin run's terrain_query (what the Python controllers are handed) against the
    numpy sample, at points on the course and off its edges (clamped alike)."""
    T = Terrain(preset_scenario("meadow", seed=2))
    sim = make_simulation("auto", V, T, "optimized", Protocol("speed", 8.0))
    assert sim.engine == "plugin"
    rng = np.random.default_rng(0)
    px = rng.uniform(T.x[0] - 5, T.x[-1] + 5, 400)
    py = rng.uniform(T.y[0] - 2, T.y[-1] + 2, 400)
    got = sim.terrain_query(px, py)
    ref = numpy_terrain_sample(T, px, py)[3:]
    for g, r in zip(got, ref):
        assert close(g, r)


_TERRAINS = {}


def _terrain(seed):
    if seed not in _TERRAINS:
        _TERRAINS[seed] = Terrain(preset_scenario(PRESET_NAMES[seed % 3], seed))
    return _TERRAINS[seed]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(f_x=st.lists(st.floats(-8000, 8000), min_size=4, max_size=4),
       r_z=st.lists(st.one_of(st.floats(0, 20000), st.just(0.0)), min_size=4, max_size=4),
       mu=st.lists(st.floats(0.05, 1.2), min_size=4, max_size=4), k=st.floats(1, 40),
       omega0=st.floats(-400, 400), v_x=st.floats(-30, 30), u=st.floats(0.95, 1.25))
def test_indices_match(f_x, r_z, mu, k, omega0, v_x, u):
    """The plugin's indices of a state (C) and the product's Python ones against the numpy
    oracle (Eqs. 18, 19, 9, 11, 21, 8, 4, 22, 2, 23)."""
    ref = indices_now(np.array(f_x), np.array(mu), np.array(r_z), np.full(4, k), V.rolling_radius,
                      V.static_wheel_load, omega0, v_x, u, V.driveline.u_fd)
    out = _Indices()
    f_, mu_, rz_, k_, rw_ = (_arr(x) for x in (f_x, mu, r_z, np.full(4, k), V.rolling_radius))
    LIB.hm_state_indices(_p(f_), _p(mu_), _p(rz_), _p(k_), _p(rw_), V.static_wheel_load, omega0, v_x, u,
                         V.driveline.u_fd, ctypes.byref(out))
    pub = indices.indices_now(np.array(f_x), np.array(mu), np.array(r_z), np.full(4, k), V.rolling_radius,
                              V.static_wheel_load, omega0, v_x, u, V.driveline.u_fd)
    c = {"wmi": list(out.wmi), "vmi": out.vmi, "K_a": list(out.k_a), "r_a0": out.r_a0, "r_a_star0": out.r_a_star0,
         "m_h": list(out.m_h), "v_a": out.v_a, "v_a_star": out.v_a_star, "s_delta_a": out.s_delta_a,
         "eta_vmp": out.eta_vmp}
    for who, got in (("plugin", c), ("python", pub)):
        for key in ("wmi", "vmi", "K_a", "r_a0", "r_a_star0", "m_h", "v_a", "v_a_star", "s_delta_a", "eta_vmp"):
            assert close(ref[key], got[key]), (who, key, ref[key], got[key])


@pytest.mark.parametrize("brake_model", ["ideal", "eddy"])
def test_governor_and_ring_servo_match_over_a_random_sequence(brake_model):
    """The power unit's governor and the ring-speed servo and brake, stepped over a random
    sequence of commands and speeds: the plugin's (C, its state carried from step to step as
    the plugin carries it) and the product's Python classes against the plain-Python oracle."""
    v = replace(V, driveline={"brake_model": brake_model})
    rng = np.random.default_rng(1)
    pu, br = PowerUnit(v), RingBrake(v)
    pub_pu, pub_br = driveline.PowerUnit(v), driveline.RingBrake(v)
    d, p = v.driveline, v.power_unit
    eddy = brake_model == "eddy"
    gov, brk = (D * 2)(), _Brake()
    gov_i = 0.0
    for _ in range(3000):
        w_cmd, w0, wr, u = rng.uniform(0, 200), rng.uniform(-20, 250), rng.uniform(-60, 20), rng.uniform(0.95, 1.25)
        ref_t = pu.speed(w_cmd, w0, 1e-3)
        LIB.hm_governor_step(gov_i, w_cmd, w0, 1e-3, p.governor_kp, p.governor_ki, p.torque_max, p.power_max, gov)
        gov_i = gov[0]
        assert close(ref_t, gov[1]) and close(ref_t, pub_pu.speed(w_cmd, w0, 1e-3))
        ref_b = br.update(u, w0, wr, 1e-3)
        LIB.hm_brake_step(brk.integral, brk.field, u, w0, wr, 1e-3, d.K, d.u_lock, d.ring_servo_kp, d.ring_servo_ki,
                          d.brake_capacity, int(eddy), d.eddy_omega_c, d.eddy_tau, ctypes.byref(brk))
        assert close(ref_b, (brk.frictionloss, brk.torque)) and close(ref_b, pub_br.update(u, w0, wr, 1e-3))
        assert 0.0 <= brk.t_cmd <= d.brake_capacity          # the brake only brakes
    assert close(pu.integral, gov_i) and close(br.integral, brk.integral) and close(br.field, brk.field)
    assert close(pu.integral, pub_pu.integral) and close(br.integral, pub_br.integral)


# ------------------------------------------------------------------ whole runs
SUMMARY = ("distance", "mean_v_x", "mean_eta_vmp", "mean_vmi", "energy_in")


def _plugin_and_reference(T, driveline, protocol):
    """The same run made twice: on the engine plugin (the default engine) and on the numpy
    reference stepper."""
    a = make_simulation("auto", V, T, driveline, protocol)
    assert a.engine == "plugin" and a.compiled
    b = ReferenceSimulation(V, T, driveline, protocol)
    assert b.engine == "reference" and not b.compiled
    return a, b


def _summaries(T, driveline, protocol, duration):
    """(plugin's, reference's) summaries of a run."""
    a, b = _plugin_and_reference(T, driveline, protocol)
    return tuple(run(V, T, driveline, protocol, duration, sim=sim).summary for sim in (a, b))


@pytest.mark.slow
@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "optimized", "adaptive"])
@pytest.mark.parametrize("terrain", PRESET_NAMES)
def test_whole_runs_agree_with_the_reference_path(terrain, driveline):
    T = Terrain(preset_scenario(terrain, seed=2))
    a, b = _summaries(T, driveline, Protocol("speed", 8.0), 10.0)
    assert a["engine"] == "plugin" and b["engine"] == "reference"
    for key in SUMMARY:
        assert a[key] == pytest.approx(b[key], rel=1e-3), key
    # minima are near 0 on soil: the same instant's value, to 0.1 % of the scale (1)
    assert a["min_wmi"] == pytest.approx(b["min_wmi"], abs=1e-3)
    assert a["min_vmi"] == pytest.approx(b["min_vmi"], abs=1e-3)
    assert a["energy_brake"] == pytest.approx(b["energy_brake"], rel=1e-3, abs=1e-3 * a["energy_in"])


@pytest.mark.slow
@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
def test_a_rolling_start_on_2d_terrain_agrees_with_the_reference_path(driveline):
    """The new terrain and the launch through both paths: a rolling start (the governor at
    its holding torque) on a 2D rough field with a side slope and a mud patch."""
    from hemob_mj.physics.terrain import scenario_from_dict
    T = Terrain(scenario_from_dict({"name": "2d", "base": "meadow", "length": 60.0, "field": "2d",
                                    "side_slope": 0.1, "start_speed": 5.0, "seed": 3,
                                    "patch": [{"shape": "circle", "x": 14.0, "y": 0.9, "r": 1.5,
                                               "mu_px": 0.2, "dz": -0.05}]}), track=V.geometry.track)
    a, b = _summaries(T, driveline, Protocol("speed", 6.0), 4.0)
    assert a["distance"] > 18.0                       # rolling from the start at 5 m/s
    for key in SUMMARY:
        assert a[key] == pytest.approx(b[key], rel=1e-3), key


def test_plugin_runs_rerun_bit_for_bit():
    T = Terrain(preset_scenario("soil", seed=4))
    res = [run(V, T, "optimized", Protocol("speed", 8.0), 3.0) for _ in range(2)]
    assert all(r.summary["engine"] == "plugin" for r in res)
    h = [r.history for r in res]
    for key in ("x", "v_x", "eta_vmp", "w_slip", "w_f_x", "w_torque", "u_hept", "t_brake"):
        assert np.array_equal(h[0][key], h[1][key]), key


def test_two_simulations_interleaved_in_one_process_do_not_interfere():
    T = Terrain(preset_scenario("meadow", seed=1))
    a = make_simulation("auto", V, T, "non-optimized", Protocol("speed", 8.0))
    b = make_simulation("auto", V, T, "conventional", Protocol("speed", 8.0))
    alone = make_simulation("auto", V, T, "non-optimized", Protocol("speed", 8.0))
    assert {s.engine for s in (a, b, alone)} == {"plugin"}
    for _ in range(100):
        a.run_steps(10)
        b.run_steps(7)
        alone.run_steps(10)
    assert np.array_equal(a.data.qpos, alone.data.qpos) and a.energy_in == alone.energy_in


def _course(height=0.25, x0=12.0, spike=False):
    """Flat asphalt with a 0.25 m step at x0, or (``spike``) one terrain node raised that much
    under the front-left wheel's track: narrower than the tire's height samples."""
    from hemob_mj.physics.terrain import scenario_from_dict
    T = Terrain(scenario_from_dict({"name": "step", "base": "asphalt", "length": 60.0, "roughness": False,
                                    "variation": False}), track=V.geometry.track)
    if spike:
        j = int(np.argmin(np.abs(T.y - V.geometry.track / 2)))
        i = int(np.argmin(np.abs(T.x - x0)))
        T.height = T.height.copy()
        T.height[j, i] += height
    else:
        T.height = T.height + np.where(T.x[None, :] >= x0, height, 0.0)
    T._maps = np.stack([T.height, T.mu, T.k, T.fr]).reshape(4, -1)
    return T


@pytest.mark.slow
@pytest.mark.parametrize("spike", [False, True], ids=["step", "one-node spike"])
def test_rims_meet_a_025_m_step_and_nothing_passes_through(spike, monkeypatch):
    """A 0.25 m step: the rim (r = 0.30 m, its bottom 0.16 m above the ground at ride) hits
    the step's face before the tire's height samples see the step. The frictionless bump
    stop must hold (no penetration beyond MuJoCo's soft-contact depth) and the vehicle
    climbs. The one-node spike (0.1 m wide) is what a sampled test could miss between its
    samples. Nor does MuJoCo's island discovery, which the simulation switches off
    (sim.ISLANDS), change anything, bit for bit: with the rims' contacts active the vehicle
    is still one island."""
    import mujoco

    import hemob_mj.engine.sim as hsim
    T = _course(spike=spike)
    traj = {}
    for islands in (False, True):
        monkeypatch.setattr(hsim, "ISLANDS", islands)
        sim = make_simulation("auto", V, T, "non-optimized", Protocol("speed", 3.0))
        assert sim.engine == "plugin"
        assert bool(sim.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ISLAND)) != islands
        m, d = sim.model, sim.data
        rims = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{c}_rim") for c in ("FL", "FR", "RL", "RR")}
        assert -1 not in rims
        hits, deepest, qpos = 0, 0.0, []
        for _ in range(8000 if not spike else 5000):
            sim.run_steps(1)
            for c in d.contact[:d.ncon]:
                if c.geom1 in rims or c.geom2 in rims:
                    hits += 1
                    deepest = min(deepest, c.dist)
            qpos.append(d.qpos.copy())
        traj[islands] = np.array(qpos)
        assert hits > (100 if not spike else 5)    # the rims did meet the obstacle
        assert deepest > -0.03                     # a soft contact, not a pass-through
        if not spike:
            z = sim.out["wheel_pos"][:, 2]
            assert d.qpos[0] > 14.0 and np.all(z > 0.25 + 0.3)   # all four wheels on top, rims clear
        else:
            assert d.qpos[0] > 14.0                # over it
    assert np.array_equal(traj[False], traj[True])


@settings(max_examples=500, deadline=None, derandomize=True)
@given(T=st.one_of(st.floats(-30000, 30000), st.sampled_from([0.0, -0.0])), r_z=st.floats(1, 12000),
       mu=st.floats(0.05, 1.2), k=st.floats(1, 40), r=st.floats(0.3, 0.6),
       edge=st.sampled_from([None, 1.0, -1.0, 1.0 - 1e-9, 1.0 - 2e-9, 0.999]))
def test_the_newton_steps_one_slip_per_wheel_is_the_two_functions_bit_for_bit(T, r_z, mu, k, r, edge):
    """_qs_wheel_gdg (ω/V_x and its derivative from one slip) gives the bits of _qs_g∘_qs_slip
    and _qs_wheel_dg, which compute the slip each: inside the clip, at it and beyond it."""
    if edge is not None:                     # the force at (or a hair from) μ·R_z·QS_EDGE
        T = edge * mu * r_z * 2.0 * r
    g, dg = Q._qs_wheel_gdg(T, r_z, mu, k, r)
    assert np.array_equal(g, Q._qs_g(Q._qs_slip(T / (2.0 * r), mu, r_z, k), r))
    assert np.array_equal(dg, Q._qs_wheel_dg(T, r_z, mu, k, r))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(r_z=st.lists(st.floats(500, 12000), min_size=4, max_size=4),
       mu=st.lists(st.floats(0.05, 1.2), min_size=4, max_size=4),
       k=st.lists(st.floats(2, 30), min_size=4, max_size=4),
       r_w=st.sampled_from([(0.46,) * 4, (0.47, 0.47, 0.45, 0.45), (0.44, 0.45, 0.47, 0.46)]),
       f=st.floats(-3000, 12000))
# front wheels a hair from their slip limit for u ≤ 0.99: there a step below tolerance was
# once taken for the root at u = 1.0 too (T_f 460 N·m, where h > 0), 30 N·m from it
@example(r_z=[500.0] * 4, mu=[1.0, 1.0, 1.0, 0.25], k=[2.0, 19.0, 2.0, 2.0], r_w=(0.46,) * 4, f=1363.0)
# low-k wheels past their slip clip under a demand they cannot carry (found by a CI run)
@example(r_z=[4794.0, 5544.0, 1023.0, 1151.0], mu=[1.0, 1.0, 1.125, 1.0], k=[2.0] * 4, r_w=(0.46,) * 4, f=11577.0)
@example(r_z=[1019.0, 1151.0, 3042.0, 2694.0], mu=[1.0] * 4, k=[2.0] * 4, r_w=(0.44, 0.45, 0.47, 0.46), f=7334.0)
@example(r_z=[1018.0, 1151.0, 3042.0, 3108.0], mu=[1.0] * 4, k=[2.0] * 4, r_w=(0.44, 0.45, 0.47, 0.46), f=8162.0)
def test_the_quasistatic_choice_matches_the_numpy_solve(r_z, mu, k, r_w, f):
    from hemob_mj.controllers.optimizing import OptimizingHEPTU

    from hemob_mj.physics.quasistatic import WheelTerrain, solve
    w = WheelTerrain(np.array(r_z), np.array(mu), np.array(k), np.full(4, 0.1), np.array(r_w))
    c = OptimizingHEPTU(V)
    g = c.gear
    args = (w.r_z, w.mu, w.k, w.r_w, float(f), c.u, g.u_fd, g.K, g.u_lock)
    rz_, mu_, k_, rw_ = (_arr(x) for x in (w.r_z, w.mu, w.k, w.r_w))
    # 1. the bisection twin: the same operations in the same order, so every feasibility
    #    decision agrees, and values to the ulps of log1p/exp carried through 32 halvings
    #    (7e-12 seen over 62 000); a wheel at or past its slip clip (|s| → 1, where a
    #    demand beyond μ·R_z·(1 − e^(−k)) puts a low-k wheel) carries them into
    #    ω/V_x = 1/(r·(1 − s)) magnified by 1/(1 − s), up to 1e9
    got = dict(zip(("feasible", "min_wmi", "eta_vmp", "p_slip_per_vx", "p_brake_per_vx"),
                   Q.qs_heptu_batch(*args, 32)))
    ref = solve(w, "heptu", f, c.u, c.gear, iterations=32)
    assert np.array_equal(got["feasible"], ref["feasible"])
    clip = 1.0 - np.minimum(np.abs(ref["s"]).max(axis=1), Q.QS_EDGE)
    rel = 1e-10 + 64 * np.finfo(float).eps / clip
    for key in ("eta_vmp", "p_slip_per_vx", "p_brake_per_vx"):
        assert close(got[key], ref[key], rel=rel, scale=1e-6), key
    assert close(got["min_wmi"], ref["wmi"].min(axis=1), rel=1e-10, scale=1e-9)
    # 2. the controllers' split, Newton's: a root of h = g_front − g_rear/u to 1e-12 of the
    #    bracket (h changes sign within ±ε of it; near a wheel's friction limit h is steep
    #    and noisy, so the sign change is what defines the root; at the slip clip it can
    #    vanish on a whole interval), or the bracket's end where
    #    h keeps one sign; and the converged bisection's (64 halvings) T_f within ε of it
    #    wherever that is a root too (its end point can sit on the jump where T_r reaches its
    #    clip, which is none)
    a_f, a_r, tf_max, tr_max, _, _ = Q._qs_setup(w.r_z, w.mu, w.k, w.r_w, g.u_fd, g.K, g.u_lock)
    eps = 1e-12 * tf_max
    edge = tf_max * Q.QS_EDGE
    ref64 = solve(w, "heptu", f, c.u, c.gear, iterations=64)
    x1 = x2 = f / (a_f + a_r)              # the controllers' first guesses (_qs_guess)
    for b, ub in enumerate(c.u):
        def h(t, ub=ub):
            tr = min(max((f - t * a_f) / a_r, -tr_max * Q.QS_EDGE), tr_max * Q.QS_EDGE)
            return Q._qs_axle_g(t, w.r_z, w.mu, w.k, w.r_w, 0) - Q._qs_axle_g(tr, w.r_z, w.mu, w.k, w.r_w, 2) / ub

        def is_root(t):
            return ((h(max(t - eps, -edge)) <= 0 or t - eps <= -edge)
                    and (h(min(t + eps, edge)) >= 0 or t + eps >= edge))
        tf = Q._qs_split(w.r_z, w.mu, w.k, w.r_w, float(f), ub, Q.QS_NEWTON, a_f, a_r, tf_max, tr_max,
                         Q._qs_guess(c.u, b, x1, x2))
        # where Newton hands the candidate its last iterate's ω/V_x, they are the ones the
        # candidate computes at T_f, bit for bit
        sol = Q._qs_solve(w.r_z, w.mu, w.k, w.r_w, float(f), ub, Q.QS_NEWTON, a_f, a_r, tf_max, tr_max,
                          Q._qs_guess(c.u, b, x1, x2))
        assert sol[0] == tf
        if sol[5]:
            tr = (f - tf * a_f) / a_r
            own = [Q._qs_g(Q._qs_slip(t / (2.0 * w.r_w[i]), w.mu[i], w.r_z[i], w.k[i]), w.r_w[i])
                   for i, t in enumerate((tf, tf, tr, tr))]
            assert list(sol[1:5]) == own, (ub, sol, own)
        x1, x2 = tf, x1
        assert is_root(tf), (ub, tf)
        tf_ref = ref64["T_axle"][b][0]
        # (where every wheel is at its slip clip h vanishes on an interval: all of it solves)
        assert abs(tf - tf_ref) <= eps or not is_root(tf_ref) or h(tf) == 0.0, (ub, tf, tf_ref)
    # 3. the choice: the compiled controller (Newton), the numpy one (converged bisection),
    #    the array-free twin (qs_choose) and the plugin's (C, hm_qs_choose: what a plugin run's
    #    control instant runs) pick the same u, or, where a wheel works so close to
    #    its friction limit that the candidates' values are noise, u that tie to 1e-6 in the
    #    reference's own values; where a wheel of both picks is at or past its slip clip,
    #    every candidate's split, feasibility and values are the clip's noise (all candidates
    #    find the same T_f there), and only that is asserted
    for protocol in ("speed", "power"):
        for margin in (0.0, 0.3, 0.95):          # 0.95: no candidate keeps it
            a = OptimizingHEPTU(V, protocol, wmi_margin=margin)
            b = OptimizingHEPTU(V, protocol, wmi_margin=margin)
            b.compiled = False
            u, out = b.choose(w, f)
            assert numpy_choose(b, out) == u          # the compiled rule is numpy's
            got, out_a = a.choose(w, f)
            assert numpy_choose(a, out_a) == got
            assert Q.qs_choose(*args, Q.QS_NEWTON, protocol == "power", a.brake_weight, margin) == got
            cu = _arr(a.u)
            assert LIB.hm_qs_choose(_p(rz_), _p(mu_), _p(k_), _p(rw_), float(f), len(cu), _p(cu), g.u_fd, g.K,
                                    g.u_lock, Q.QS_NEWTON, int(protocol == "power"), a.brake_weight, margin) == got
            if got != u:
                i, j = int(np.flatnonzero(a.u == got)[0]), int(np.flatnonzero(a.u == u)[0])
                ok = out["feasible"] & (out["min_wmi"] >= margin)
                val = (out["min_wmi"] if not ok.any() else out["p_slip_per_vx"] + out["p_brake_per_vx"]
                       if protocol == "power" else out["eta_vmp"])
                slip_clip = np.abs(ref64["s"][[i, j]]).max(axis=1) >= 1.0 - 1e-6
                if slip_clip.all():
                    continue
                assert out["feasible"][i] and (ok[i] or not ok.any()), (got, u)
                # only at the friction limit: a wheel of both picks with WMI ≈ 0
                assert max(out["min_wmi"][i], out["min_wmi"][j]) < 1e-6, (got, u, out["min_wmi"][[i, j]])
                assert abs(val[i] - val[j]) <= 1e-6 * abs(val[j]), (got, u, val[i], val[j])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(s=st.lists(st.one_of(st.floats(-1, 1), st.sampled_from([0.0, 0.01, -0.01, 0.0099])), min_size=4, max_size=4),
       f=st.lists(st.floats(-9000, 9000), min_size=4, max_size=4),
       r_z=st.lists(st.one_of(st.floats(0, 12000), st.just(500.0)), min_size=4, max_size=4),
       mu=st.lists(st.floats(0.05, 1.5), min_size=4, max_size=4),
       k=st.lists(st.floats(1, 60), min_size=4, max_size=4),
       p=st.lists(st.floats(-5, 30), min_size=12, max_size=12), steps=st.integers(1, 4))
def test_the_adaptive_estimate_matches_the_numpy_update(s, f, r_z, mu, k, p, steps):
    """The EKF/RLS step on Eq. 15 (AdaptiveHEPTU.estimate, and the plugin's hm_ka_estimate,
    what a plugin run's control instant runs) against the numpy update, repeated, at the
    clips (μ̂ ∈ [0.05, 1.5], k̂ ∈ [1, 60]), below s_min and at light loads (R_z ≤ 500 N: no
    update)."""
    from oracle import adaptive_estimate

    from hemob_mj.controllers.adaptive import AdaptiveHEPTU
    a = AdaptiveHEPTU(V)
    cov = np.array(p).reshape(4, 3)
    a.theta = np.stack([mu, k], axis=1).astype(float)
    a.P = np.stack([np.diag([abs(x) + 1e-3, abs(z) + 1e-3]) + y * 0.01 * (1 - np.eye(2)) for x, y, z in cov])
    theta, P = a.theta.copy(), a.P.copy()
    th_c, cov_c = _arr(a.theta.ravel()), _arr(a.P.ravel())
    s, f, r_z = np.array(s), np.array(f), np.array(r_z)
    f_, rz_ = _arr(f), _arr(r_z)
    for i in range(steps):
        # P − G·PHᵀ cancels: its entries agree to 1e-12 of the covariance they came from
        scale = np.abs(P).max() / a.lam
        si = _arr(s * (1 + 0.1 * i))
        a.estimate(si, f, r_z)
        LIB.hm_ka_estimate(_p(th_c), _p(cov_c), _p(si), _p(f_), _p(rz_), a.lam, a.s_min, a.noise2)
        theta, P = adaptive_estimate(theta, P, si, f, r_z, a.lam, a.s_min, a.noise2)
        assert close(a.theta, theta) and close(a.P, P, scale=scale)
        assert close(th_c.reshape(4, 2), theta) and close(cov_c.reshape(4, 2, 2), P, scale=scale)
    used = (np.abs(s * (1 + 0.1 * (steps - 1))) >= a.s_min) & (r_z > 500.0)     # at some step
    assert np.array_equal(a.theta[~used], np.stack([mu, k], axis=1)[~used])


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
@pytest.mark.slow
def test_the_torque_protocol_steps_on_the_plugin_as_the_reference(driveline):
    """Protocol("torque", profile=T_in(t)): the plugin limits the profile's torque at each
    step's time as the reference's PowerUnit.set_torque, and the runs agree (0.1 %)."""
    T = Terrain(preset_scenario("soil", seed=2))
    knots = np.array([0.0, 900.0, 1500.0, 400.0, 1200.0])
    prof = lambda t: float(np.interp(t, np.arange(5) * 0.5, knots))      # noqa: E731
    a, b = _plugin_and_reference(T, driveline, Protocol("torque", profile=prof))
    for sim in (a, b):
        sim.run_steps(2000)
    assert a.compiled and not b.compiled and a.step_count == b.step_count == 2000
    assert a.data.time == b.data.time
    assert a.out["t_in"] == pytest.approx(b.out["t_in"], rel=1e-3)
    assert a.power_unit.torque == pytest.approx(b.power_unit.torque, rel=1e-3)
    assert a.chassis_state()[2] == pytest.approx(b.chassis_state()[2], rel=1e-3)
    assert a.energy_in == pytest.approx(b.energy_in, rel=1e-3)


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
@pytest.mark.slow
def test_the_torque_protocol_without_a_profile_coasts_as_the_reference(driveline):
    """Protocol("torque") without a T_in(t) profile is T_in = 0: a rolling start (5 m/s)
    coasts down on the plugin as on the reference, no energy put in (0.1 %)."""
    from hemob_mj.physics.terrain import scenario_from_dict
    T = Terrain(scenario_from_dict({"name": "coast", "base": "meadow", "length": 60.0, "start_speed": 5.0,
                                    "seed": 3}), track=V.geometry.track)
    a, b = _plugin_and_reference(T, driveline, Protocol("torque"))
    for sim in (a, b):
        sim.run_steps(3000)
        assert sim.out["t_in"] == 0.0 and sim.power_unit.torque == 0.0 and sim.energy_in == 0.0
        assert 0.0 < sim.chassis_state()[2] < 0.8 * 5.0          # slowed by rolling resistance and drag
    assert a.chassis_state()[2] == pytest.approx(b.chassis_state()[2], rel=1e-3)
    assert a.data.qpos[0] == pytest.approx(b.data.qpos[0], rel=1e-3)
