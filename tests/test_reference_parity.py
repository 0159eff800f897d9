"""The compiled kernel against the numpy reference it replaces (hemob_mj.engine.kernel vs tire,
terrain, driveline, indices and Simulation's reference path)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hemob_mj import kernel as K
from hemob_mj import driveline, indices
from hemob_mj import quasistatic as Q
from hemob_mj.engine.runner import run
from hemob_mj.engine.sim import Protocol, Simulation
from hemob_mj.physics.terrain import PRESET_NAMES, Terrain, preset_scenario
from hemob_mj.physics.tire import TireParams
from hemob_mj.physics.tire import tire_step as tire_step_compiled
from oracle import terrain_sample as numpy_terrain_sample
from oracle import PowerUnit, RingBrake, indices_now, tire_step
from oracle import choose as numpy_choose
from reference_stepper import ReferenceSimulation
from hemob_mj.inputs.vehicle import load_vehicle, replace

# the kernel's own tests: its compiled laws and runs against the numpy reference
pytestmark = pytest.mark.kernel

V = load_vehicle()
TP = TireParams.from_vehicle(V)
REL = 1e-12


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
    a = {k: np.array([w[k] for w in ws]) for k in ws[0]}
    ref = tire_step(a["s"], a["tan_a"], a["omega"], a["r_w"], a["v_x"], a["v_y"], a["r_z"], a["mu"],
                    a["k"], a["f_r"], TP, dt)
    got = K.tire_step_arrays(a["s"], a["tan_a"], a["omega"], a["r_w"], a["v_x"], a["v_y"], a["r_z"],
                             a["mu"], a["k"], a["f_r"], TP.sigma, TP.v_eps, TP.k_alpha, TP.zeta,
                             TP.spin_inertia, TP.corner_mass, dt)
    assert all(np.array_equal(x, y) for x, y in zip(got, tire_step_compiled(
        a["s"], a["tan_a"], a["omega"], a["r_w"], a["v_x"], a["v_y"], a["r_z"], a["mu"], a["k"], a["f_r"], TP, dt)))
    f_peak = a["mu"] * a["r_z"]
    # slips on their unit scale; forces on μ·R_z (F_x, F_y) and f_r·R_z (R_x)
    for name, r, g, sc in zip(("s", "tan_a", "f_x", "f_y", "r_x"), ref, got,
                              (1.0, 1.0, f_peak, f_peak, a["f_r"] * a["r_z"])):
        assert close(r, g, scale=sc), (name, r, g)


def test_force_law_edge_states_exactly():
    # saturation: |F_x| is μ·R_z exactly; standstill: no force, no NaN; lift: nothing at all
    z = np.zeros(4)
    cases = [dict(s=np.full(4, 0.9), omega=np.full(4, 60.0), v_x=np.full(4, 1.0), r_z=np.full(4, 6000.0)),
             dict(s=z, omega=z, v_x=z, r_z=np.full(4, 6000.0)),
             dict(s=np.full(4, 0.2), omega=np.full(4, -20.0), v_x=np.full(4, -5.0), r_z=z)]
    for c in cases:
        mu, k, fr, r_w = np.full(4, 0.55), np.full(4, 7.5), np.full(4, 0.12), np.full(4, 0.46)
        ref = tire_step(c["s"], z, c["omega"], r_w, c["v_x"], z, c["r_z"], mu, k, fr, TP, 1e-3)
        got = K.tire_step_arrays(c["s"], z, c["omega"], r_w, c["v_x"], z, c["r_z"], mu, k, fr, TP.sigma,
                                 TP.v_eps, TP.k_alpha, TP.zeta, TP.spin_inertia, TP.corner_mass, 1e-3)
        assert np.all(np.isfinite(got))
        for r, g in zip(ref, got):
            assert close(r, g, scale=0.55 * c["r_z"])
    assert np.all(np.abs(got[2:]) == 0.0)        # lifted wheel: F_x = F_y = R_x = 0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(px=st.floats(-20, 320), py=st.floats(-10, 10), seed=st.integers(0, 3))
def test_terrain_queries_match(px, py, seed):
    T = _terrain(seed)
    ref = numpy_terrain_sample(T, np.array([px]), np.array([py]))[:, 0]
    out = np.empty(6)
    K.terrain_sample(T._maps, px, py, T.x[0], T.dx, T.nx, T.y[0], T.dy, T.ny, out)
    assert close(ref, out)
    # the public query is the kernel's function: the same bits
    assert np.array_equal(T.sample_stacked(np.array([px]), np.array([py]))[:, 0], out)
    side = np.full(6, np.nan)                  # the tire's side samples: the height only, the same
    K.terrain_height_sample(T._maps, px, py, T.x[0], T.dx, T.nx, T.y[0], T.dy, T.ny, side)
    assert np.array_equal(side[:3], out[:3]) and np.isnan(side[3:]).all()


def test_the_controllers_terrain_oracle_is_the_numpy_sample():
    """Simulation.terrain_query (compiled on the compiled path) against Terrain.sample,
    at points on the course and off its edges (clamped alike)."""
    T = Terrain(preset_scenario("meadow", seed=2))
    sim = Simulation(V, T, "optimized", Protocol("speed", 8.0))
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
    P = np.zeros(K.P_SIZE)
    P[K.P_RZ_STATIC], P[K.P_UFD] = V.static_wheel_load, V.driveline.u_fd
    P[K.P_RW:K.P_RW + 4] = V.rolling_radius
    O = np.zeros(K.O_SIZE)
    O[K.O_FX:K.O_FX + 4], O[K.O_RZ:K.O_RZ + 4], O[K.O_MU:K.O_MU + 4] = f_x, r_z, mu
    O[K.O_K:K.O_K + 4] = k
    K.indices_into(P, O, omega0, v_x, u)
    ref = indices_now(np.array(f_x), np.array(mu), np.array(r_z), np.full(4, k), V.rolling_radius,
                      V.static_wheel_load, omega0, v_x, u, V.driveline.u_fd)
    assert close(ref["wmi"], O[K.O_WMI:K.O_WMI + 4]) and close(ref["vmi"], O[K.O_VMI])
    for key, at in (("r_a0", K.O_RA0), ("r_a_star0", K.O_RAS), ("v_a", K.O_VA), ("v_a_star", K.O_VAS),
                    ("s_delta_a", K.O_SDA), ("eta_vmp", K.O_ETA)):
        assert close(ref[key], O[at]), key
    assert close(ref["m_h"], O[K.O_MH1:K.O_MH2 + 1])
    pub = indices.indices_now(np.array(f_x), np.array(mu), np.array(r_z), np.full(4, k), V.rolling_radius,
                              V.static_wheel_load, omega0, v_x, u, V.driveline.u_fd)
    assert np.array_equal(pub["wmi"], O[K.O_WMI:K.O_WMI + 4]) and pub["eta_vmp"] == O[K.O_ETA]


@pytest.mark.parametrize("brake_model", ["ideal", "eddy"])
def test_governor_and_ring_servo_match_over_a_random_sequence(brake_model):
    v = replace(V, driveline={"brake_model": brake_model})
    rng = np.random.default_rng(1)
    pu, br = PowerUnit(v), RingBrake(v)
    pub_pu, pub_br = driveline.PowerUnit(v), driveline.RingBrake(v)   # the public classes: the kernel's bits
    P, S = np.zeros(K.P_SIZE), np.zeros(K.S_SIZE)
    d, p = v.driveline, v.power_unit
    for idx, val in ((K.P_GOV_KP, p.governor_kp), (K.P_GOV_KI, p.governor_ki), (K.P_TMAX, p.torque_max),
                     (K.P_PMAX, p.power_max), (K.P_K, d.K), (K.P_ULOCK, d.u_lock), (K.P_BCAP, d.brake_capacity),
                     (K.P_BMODEL, 0.0 if brake_model == "ideal" else 1.0), (K.P_EDDY_WC, d.eddy_omega_c),
                     (K.P_EDDY_TAU, d.eddy_tau), (K.P_SERVO_KP, d.ring_servo_kp), (K.P_SERVO_KI, d.ring_servo_ki)):
        P[idx] = val
    for _ in range(3000):
        w_cmd, w0, wr, u = rng.uniform(0, 200), rng.uniform(-20, 250), rng.uniform(-60, 20), rng.uniform(0.95, 1.25)
        assert close(pu.speed(w_cmd, w0, 1e-3), K._governor(P, S, w_cmd, w0, 1e-3))
        got = K._brake(P, S, u, w0, wr, 1e-3)
        assert close(br.update(u, w0, wr, 1e-3), got)
        assert pub_pu.speed(w_cmd, w0, 1e-3) == S[K.S_GOV_T] and pub_br.update(u, w0, wr, 1e-3) == got
    assert close(pu.integral, S[K.S_GOV_I]) and close(br.integral, S[K.S_BRK_I])


# ------------------------------------------------------------------ whole runs
SUMMARY = ("distance", "mean_v_x", "mean_eta_vmp", "mean_vmi", "energy_in")


@pytest.mark.slow
@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "optimized", "adaptive"])
@pytest.mark.parametrize("terrain", PRESET_NAMES)
def test_whole_runs_agree_with_the_reference_path(terrain, driveline):
    T = Terrain(preset_scenario(terrain, seed=2))
    res = {}
    for compiled in (True, False):
        sim = (Simulation if compiled else ReferenceSimulation)(V, T, driveline, Protocol("speed", 8.0))
        res[compiled] = run(V, T, driveline, Protocol("speed", 8.0), 10.0, sim=sim).summary
    a, b = res[True], res[False]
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
    res = {}
    for compiled in (True, False):
        sim = (Simulation if compiled else ReferenceSimulation)(V, T, driveline, Protocol("speed", 6.0))
        res[compiled] = run(V, T, driveline, Protocol("speed", 6.0), 4.0, sim=sim).summary
    a, b = res[True], res[False]
    assert a["distance"] > 18.0                       # rolling from the start at 5 m/s
    for key in SUMMARY:
        assert a[key] == pytest.approx(b[key], rel=1e-3), key


def test_compiled_runs_rerun_bit_for_bit():
    T = Terrain(preset_scenario("soil", seed=4))
    h = [run(V, T, "optimized", Protocol("speed", 8.0), 3.0).history for _ in range(2)]
    for key in ("x", "v_x", "eta_vmp", "w_slip", "w_f_x", "w_torque", "u_hept", "t_brake"):
        assert np.array_equal(h[0][key], h[1][key]), key


def test_two_simulations_interleaved_in_one_process_do_not_interfere():
    T = Terrain(preset_scenario("meadow", seed=1))
    a = Simulation(V, T, "non-optimized", Protocol("speed", 8.0))
    b = Simulation(V, T, "conventional", Protocol("speed", 8.0))
    alone = Simulation(V, T, "non-optimized", Protocol("speed", 8.0))
    for _ in range(100):
        a.run_steps(10)
        b.run_steps(7)
        alone.run_steps(10)
    assert np.array_equal(a.data.qpos, alone.data.qpos) and a.energy_in == alone.energy_in


def _course(height=0.25, x0=12.0, spike=False, grade=0.0):
    """Flat asphalt (or a ``grade``) with a 0.25 m step at x0, or (``spike``) one terrain node
    raised that much under the front-left wheel's track: narrower than the tire's height samples."""
    from hemob_mj.physics.terrain import scenario_from_dict
    T = Terrain(scenario_from_dict({"name": "step", "base": "asphalt", "length": 60.0, "roughness": False,
                                    "variation": False, "grade": grade}), track=V.geometry.track)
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
    stop must hold (no penetration beyond MuJoCo's soft-contact depth), the vehicle climbs,
    and switching collisions on only near the ground changes nothing, bit for bit. The
    one-node spike (0.1 m wide) is what a sampled test could miss between its samples.
    Nor does MuJoCo's island discovery, which the simulation switches off (sim.ISLANDS):
    with the rims' contacts active the vehicle is still one island."""
    import mujoco

    import hemob_mj.engine.sim as hsim
    T = _course(spike=spike)
    traj = {}
    for gate, islands in ((True, False), (False, False), (True, True)):
        monkeypatch.setattr(hsim, "ISLANDS", islands)
        sim = Simulation(V, T, "non-optimized", Protocol("speed", 3.0), collision_gating=gate)
        assert bool(sim.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ISLAND)) != islands
        m, d = sim.model, sim.data
        rims = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{c}_rim") for c in ("FL", "FR", "RL", "RR")}
        hits, deepest, qpos = 0, 0.0, []
        for _ in range(8000 if not spike else 5000):
            sim.run_steps(1)
            for c in d.contact[:d.ncon]:
                if c.geom1 in rims or c.geom2 in rims:
                    hits += 1
                    deepest = min(deepest, c.dist)
            qpos.append(d.qpos.copy())
        traj[gate, islands] = np.array(qpos)
        assert hits > (100 if not spike else 5)    # the rims did meet the obstacle
        assert deepest > -0.03                     # a soft contact, not a pass-through
        if not spike:
            z = sim.out["wheel_pos"][:, 2]
            assert d.qpos[0] > 14.0 and np.all(z > 0.25 + 0.3)   # all four wheels on top, rims clear
        else:
            assert d.qpos[0] > 14.0                # over it
    assert np.array_equal(traj[True, False], traj[False, False])
    assert np.array_equal(traj[True, False], traj[True, True])


@pytest.mark.slow
def test_the_kernels_sensors_are_mujocos_bit_for_bit(monkeypatch):
    """The kernel evaluates the vehicle's 24 sensors itself while MuJoCo's sensor stages are
    off (kernel.eval_sensors). On states of a rough-soil run and of the 0.25 m step (rims in
    contact) its sensordata equals mj_forward's, bit for bit; whole runs with and without it
    give the same rows, to the bit; and a kernel call leaves the model's flags as it found
    them, so Python's own mj_forward still has sensors."""
    import mujoco

    import hemob_mj.engine.sim as hsim
    sbit = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    for T, speed in ((Terrain(preset_scenario("soil", seed=4)), 8.0), (_course(), 3.0)):
        sim = Simulation(V, T, "optimized", Protocol("speed", speed))
        m, d = sim.model, sim.data
        assert sim._kP[K.P_OWN_SENSORS] == 1.0 and sim._kstab.shape == (m.nsensor, 5)
        twin = mujoco.MjData(m)
        for _ in range(60):
            sim.run_steps(97)
            assert not m.opt.disableflags & sbit
            twin.qpos[:], twin.qvel[:], twin.time = d.qpos, d.qvel, d.time
            mujoco.mj_forward(m, twin)
            mine = np.full(m.nsensordata, np.nan)
            K.eval_sensors(sim._kstab, mine, twin.site_xpos, twin.site_xmat, m.site_quat, twin.xquat,
                           twin.cvel, twin.subtree_com, twin.qvel)
            assert np.array_equal(mine, twin.sensordata)
    T = Terrain(preset_scenario("meadow", seed=2))
    rows = {}
    for own in (True, False):
        monkeypatch.setattr(hsim, "OWN_SENSORS", own)
        sim = Simulation(V, T, "adaptive", Protocol("speed", 8.0))
        assert sim._kP[K.P_OWN_SENSORS] == float(own)
        rows[own] = run(V, T, "adaptive", Protocol("speed", 8.0), 3.0, sim=sim).history.rows
    assert len(rows[True]["t"]) == 300 and rows[True] == rows[False]


def test_the_sensor_flag_is_given_back_as_the_call_found_it():
    """A user who switched MuJoCo's sensors off (mjDSBL_SENSOR) still gets the same steps
    (the kernel writes the sensors it needs), and the flag stays as they set it."""
    import mujoco
    T = Terrain(preset_scenario("soil", seed=2))
    sbit = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    a = Simulation(V, T, "non-optimized", Protocol("speed", 8.0))
    b = Simulation(V, T, "non-optimized", Protocol("speed", 8.0))
    for k in range(6):
        off = k % 2 == 1
        if off:
            b.model.opt.disableflags |= sbit
        else:
            b.model.opt.disableflags &= ~sbit
        a.run_steps(333)
        b.run_steps(333)
        assert bool(b.model.opt.disableflags & sbit) == off and not a.model.opt.disableflags & sbit
    assert np.array_equal(a.data.qpos, b.data.qpos) and np.array_equal(a.data.sensordata, b.data.sensordata)


def test_an_unsupported_sensor_keeps_mujocos_sensor_stages():
    """A sensor the kernel does not evaluate (here an accelerometer, or a frame sensor in a
    reference frame) leaves MuJoCo's sensor stages on."""
    import mujoco
    xml = """<mujoco><worldbody><body><freejoint/><geom size="0.1"/><site name="s"/></body>
             <site name="w"/></worldbody><sensor>{}</sensor></mujoco>"""
    ok = mujoco.MjModel.from_xml_string(xml.format('<framepos objtype="site" objname="s"/>'
                                                   '<framelinvel objtype="site" objname="s"/>'))
    assert K.sensor_table(ok) is not None
    for extra in ('<accelerometer site="s"/>',
                  '<framepos objtype="site" objname="s" reftype="site" refname="w"/>',
                  '<framepos objtype="site" objname="s" cutoff="1"/>'):
        m = mujoco.MjModel.from_xml_string(xml.format('<framepos objtype="site" objname="s"/>' + extra))
        assert K.sensor_table(m) is None, extra


def test_mujocos_stage_timers_are_off_for_the_kernels_steps_and_given_back(monkeypatch):
    """The mujoco bindings' process-wide stage clock (mjcb_time) is cleared while the kernel
    steps and is the same pointer again after every call, also when two threads step two
    simulations at once; the steps are not timed (mjData.timer), unless MUJOCO_TIMERS."""
    import ctypes
    import threading

    import mujoco

    import hemob_mj.engine.sim as hsim
    addr = K.timer_callback_address()
    assert addr != 0
    cb = ctypes.c_void_p.from_address(addr)
    before = cb.value
    assert before                                   # the bindings installed one
    T = Terrain(preset_scenario("asphalt", seed=0))
    pos = int(mujoco.mjtTimer.mjTIMER_POS_KINEMATICS)
    for timers in (False, True):
        monkeypatch.setattr(hsim, "MUJOCO_TIMERS", timers)
        sim = Simulation(V, T, "conventional", Protocol("speed", 8.0))
        sim.run_steps(10)
        t0 = sim.data.timer[pos].duration
        sim.run_steps(500)
        assert cb.value == before
        assert (sim.data.timer[pos].duration > t0) == timers
    monkeypatch.setattr(hsim, "MUJOCO_TIMERS", False)
    sims = [Simulation(V, T, dl, Protocol("speed", 8.0)) for dl in ("conventional", "optimized")]
    ts = [threading.Thread(target=lambda s=s: [s.run_steps(50) for _ in range(40)]) for s in sims]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert cb.value == before and all(s.data.time > 1.9 for s in sims)


def test_the_gate_switches_the_collision_pipeline_off_in_cruise_and_gives_the_flags_back():
    """On asphalt at 8 m/s no rim or chassis comes near the ground: the gate keeps every
    body's collisions off (and MuJoCo's collision pipeline with them, mjDSBL_CONTACT), and
    the state is the always-colliding run's. A reset hands the model its own flags back."""
    import mujoco
    T = Terrain(preset_scenario("asphalt", seed=0))
    a = Simulation(V, T, "conventional", Protocol("speed", 8.0))
    b = Simulation(V, T, "conventional", Protocol("speed", 8.0), collision_gating=False)
    bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    a.run_steps(1000)
    b.run_steps(1000)
    on0, s0 = a._kS[K.S_GATE_ON], a._kS[K.S_STEPS]
    a.run_steps(4000)
    b.run_steps(4000)
    assert a.data.time > 4.9 and a.data.qvel[0] > 5.0
    assert (a._kS[K.S_GATE_ON] - on0) / (a._kS[K.S_STEPS] - s0) == 0.0     # body-steps colliding
    assert a.model.opt.disableflags & bit and not b.model.opt.disableflags & bit
    assert np.array_equal(a.data.qpos, b.data.qpos) and np.array_equal(a.data.qvel, b.data.qvel)
    a.reset()
    assert not a.model.opt.disableflags & bit


@pytest.mark.slow
def test_on_a_grade_the_gate_stays_off_and_still_meets_a_step():
    """A 0.25 m step on a 0.2 grade (issue 20): on the smooth grade before it no rim or chassis
    collides (the clearance is measured from the slope, not from the highest node under the
    chassis), the rims meet the step's face, and the run is the always-colliding run's, bit
    for bit: the gate was on at every step where that run found a contact."""
    import mujoco
    T = _course(grade=0.2)
    runs, off_before = {}, None
    for gate in (True, False):
        sim = Simulation(V, T, "non-optimized", Protocol("speed", 3.0), collision_gating=gate)
        m, d = sim.model, sim.data
        rims = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{c}_rim") for c in ("FL", "FR", "RL", "RR")}
        hits, qpos = 0, []
        for _ in range(8000):
            sim.run_steps(1)
            hits += sum(c.geom1 in rims or c.geom2 in rims for c in d.contact[:d.ncon])
            qpos.append(d.qpos.copy())
            if gate and off_before is None and sim.out["wheel_pos"][0, 0] >= 12.0 - 2.0:
                off_before = sim._kS[K.S_GATE_ON]     # body-steps colliding until the front wheel is 2 m from it
        runs[gate] = (np.array(qpos), hits)
        assert hits > 100 and d.qpos[0] > 14.0        # the rims met the step, and the vehicle climbed it
    assert off_before == 0.0
    assert np.array_equal(runs[True][0], runs[False][0])


@pytest.mark.slow
def test_a_ditch_crossed_diagonally_is_the_always_colliding_run():
    """A 0.3 m deep, 1.2 m wide ditch ([[patch]] polygon) across the course at 45°: the wheels
    drop in one at a time, the rims and the chassis meet its edges, and the gated run is the
    always-colliding run bit for bit (the gate was on wherever that run found a contact)."""
    import mujoco
    from hemob_mj.physics.terrain import scenario_from_dict
    ditch = [[10.0, -6.0], [11.2, -6.0], [23.2, 6.0], [22.0, 6.0]]
    T = Terrain(scenario_from_dict({"name": "ditch", "base": "asphalt", "length": 60.0, "roughness": False,
                                    "variation": False, "patch": [{"shape": "polygon", "points": ditch,
                                                                   "dz": -0.3}]}), track=V.geometry.track)
    runs = {}
    for gate in (True, False):
        sim = Simulation(V, T, "non-optimized", Protocol("speed", 3.0), collision_gating=gate)
        m, d = sim.model, sim.data
        body = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{c}_rim") for c in ("FL", "FR", "RL", "RR")}
        body.add(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "chassis_box"))
        hits, qpos = 0, []
        for _ in range(7000):
            sim.run_steps(1)
            hits += sum(c.geom1 in body or c.geom2 in body for c in d.contact[:d.ncon])
            qpos.append(d.qpos.copy())
        runs[gate] = np.array(qpos)
        wx, wy = sim.out["wheel_pos"][:2, 0], sim.out["wheel_pos"][:2, 1]
        assert hits > 20 and np.all(wx > 17.2 + wy + 0.5)    # the ditch was met, the front wheels crossed it
    assert np.array_equal(runs[True], runs[False])


@settings(max_examples=200, deadline=None, derandomize=True)
@given(x=st.floats(-2, 12), y=st.floats(-3, 3), w=st.floats(0, 3), h=st.floats(0, 2), seed=st.integers(0, 99),
       gx=st.sampled_from([0.0, 0.3, -0.6]), gy=st.sampled_from([0.0, -0.2, 0.5]))
def test_gate_clearance_is_the_planes_least_height_over_the_nodes_under_the_rectangle(x, y, w, h, seed, gx, gy):
    """The clearance of a tilted plane bounds its height over the bilinear surface everywhere
    in the rectangle within the grid (dense check; beyond it there is no heightfield to touch,
    and the queries' edge values are not a surface) and is that over a node of the cells it covers: exact, so
    no spike hides between samples; level (g = 0) it is the lowest point against the highest
    node, in those bits."""
    rng = np.random.default_rng(seed)
    nx, ny, dx, dy, x0, y0 = 41, 21, 0.25, 0.2, 0.0, -2.0
    hmap = rng.normal(0, 0.1, (ny, nx))
    hmap[rng.integers(ny), rng.integers(nx)] += 0.5                          # a spike
    maps = np.stack([hmap, hmap, hmap, hmap]).reshape(4, -1)
    P = np.zeros(K.P_SIZE)
    P[K.P_TX0], P[K.P_TDX], P[K.P_TNX], P[K.P_TY0], P[K.P_TDY], P[K.P_TNY] = x0, dx, nx, y0, dy, ny
    zc, xc, yc = 0.7, x + 0.3, y - 0.1
    got = K.clearance(P, maps, x, x + w, y, y + h, zc, xc, yc, gx, gy)
    px, py = np.meshgrid(np.linspace(x, x + w, 60), np.linspace(y, y + h, 60))
    smp = np.empty(6)
    inside = (px <= x0 + (nx - 1) * dx) & (px >= x0) & (py >= y0) & (py <= y0 + (ny - 1) * dy)
    dense = min((zc + gx * (a - xc) + gy * (b - yc) - K._terrain_h(P, maps, a, b, smp)
                 for a, b in zip(px[inside], py[inside])), default=np.inf)
    assert got <= dense + 1e-12
    cell = lambda v, lo, d, n: int(np.floor(min(max((v - lo) / d, 0.0), n - 1.000001)))
    i0, i1 = cell(x, x0, dx, nx), cell(x + w, x0, dx, nx) + 1
    j0, j1 = cell(y, y0, dy, ny), cell(y + h, y0, dy, ny) + 1
    nodes_x, nodes_y = np.meshgrid(x0 + np.arange(i0, i1 + 1) * dx, y0 + np.arange(j0, j1 + 1) * dy)
    plane = zc + gx * (nodes_x - xc) + gy * (nodes_y - yc)
    assert got == pytest.approx((plane - hmap[j0:j1 + 1, i0:i1 + 1]).min(), abs=1e-12)   # the covered cells' nodes
    if gx == 0.0 and gy == 0.0:
        assert got == zc - hmap[j0:j1 + 1, i0:i1 + 1].max()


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
def test_compiled_quasistatic_choice_matches_the_numpy_solve(r_z, mu, k, r_w, f):
    from hemob_mj.controllers.optimizing import OptimizingHEPTU

    from hemob_mj.physics.quasistatic import WheelTerrain, solve
    w = WheelTerrain(np.array(r_z), np.array(mu), np.array(k), np.full(4, 0.1), np.array(r_w))
    c = OptimizingHEPTU(V)
    g = c.gear
    args = (w.r_z, w.mu, w.k, w.r_w, float(f), c.u, g.u_fd, g.K, g.u_lock)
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
    x1 = x2 = f / (a_f + a_r)              # the kernel's first guesses (_qs_guess)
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
    # 3. the choice: the compiled controller (Newton), the numpy one (converged bisection) and
    #    the kernel's array-free twin pick the same u, or, where a wheel works so close to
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
def test_compiled_adaptive_estimate_matches_the_numpy_update(s, f, r_z, mu, k, p, steps):
    """The EKF/RLS step on Eq. 15 (AdaptiveHEPTU.estimate, compiled, the kernel's) against
    the numpy update, repeated, at the clips (μ̂ ∈ [0.05, 1.5], k̂ ∈ [1, 60]), below s_min and
    at light loads (R_z ≤ 500 N: no update)."""
    from oracle import adaptive_estimate

    from hemob_mj.controllers.adaptive import AdaptiveHEPTU
    a = AdaptiveHEPTU(V)
    cov = np.array(p).reshape(4, 3)
    a.theta = np.stack([mu, k], axis=1).astype(float)
    a.P = np.stack([np.diag([abs(x) + 1e-3, abs(z) + 1e-3]) + y * 0.01 * (1 - np.eye(2)) for x, y, z in cov])
    theta, P = a.theta.copy(), a.P.copy()
    s, f, r_z = np.array(s), np.array(f), np.array(r_z)
    for i in range(steps):
        # P − G·PHᵀ cancels: its entries agree to 1e-12 of the covariance they came from
        scale = np.abs(P).max() / a.lam
        a.estimate(s * (1 + 0.1 * i), f, r_z)
        theta, P = adaptive_estimate(theta, P, s * (1 + 0.1 * i), f, r_z, a.lam, a.s_min, a.noise2)
        assert close(a.theta, theta) and close(a.P, P, scale=scale)
    used = (np.abs(s * (1 + 0.1 * (steps - 1))) >= a.s_min) & (r_z > 500.0)     # at some step
    assert np.array_equal(a.theta[~used], np.stack([mu, k], axis=1)[~used])


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized"])
@pytest.mark.slow
def test_the_torque_protocol_steps_in_the_kernel_as_the_reference(driveline):
    """Protocol("torque", profile=T_in(t)): the kernel limits the profile's torque at each
    step's time as the reference's PowerUnit.set_torque, and the runs agree (0.1 %)."""
    T = Terrain(preset_scenario("soil", seed=2))
    knots = np.array([0.0, 900.0, 1500.0, 400.0, 1200.0])
    prof = lambda t: float(np.interp(t, np.arange(5) * 0.5, knots))      # noqa: E731
    a = Simulation(V, T, driveline, Protocol("torque", profile=prof))
    b = ReferenceSimulation(V, T, driveline, Protocol("torque", profile=prof))
    for sim in (a, b):
        sim.run_steps(2000)
    assert a.compiled and not b.compiled and a.step_count == b.step_count == 2000
    assert a.data.time == b.data.time
    assert a.out["t_in"] == pytest.approx(b.out["t_in"], rel=1e-3)
    assert a.power_unit.torque == pytest.approx(b.power_unit.torque, rel=1e-3)
    assert a.chassis_state()[2] == pytest.approx(b.chassis_state()[2], rel=1e-3)
    assert a.energy_in == pytest.approx(b.energy_in, rel=1e-3)
