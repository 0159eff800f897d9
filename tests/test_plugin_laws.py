"""The engine plugin's laws (C, hemob_mj/plugin/src) against the physics' Python laws
(hemob_mj.physics.tire, .terrain, .driveline, .soil_law), on random inputs: the port is op for op
(-ffp-contract=off), so they agree to rounding, 1e-12 relative (most are bit for bit)."""
from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from hemob_mj import plugin
from hemob_mj.controllers.lane_keeping import path_steer
from hemob_mj.physics import driveline as dl
from hemob_mj.physics import driver as drv
from hemob_mj.physics import route as rt
from hemob_mj.physics import terrain as tr
from hemob_mj.physics import soil_law as sl
from hemob_mj.physics import tire
from hemob_mj.physics.soil_catalog import SOILS

import soil_stage_oracle as soil_ref     # the soil stage's Python reference (tests/soil_stage_oracle.py)

D = ctypes.c_double
RTOL = 1e-12


from plugin_abi import Brake, Wheel  # noqa: E402 — one declaration for every test file


@pytest.fixture(scope="module")
def lib():
    L = plugin.library()
    for f in ("hm_traction", "hm_normal_force", "hm_torque_limit", "hm_power_torque", "hm_power_capped",
              "hm_ring_speed_for", "hm_kloss", "hm_sign"):
        getattr(L, f).restype = D
    L.hm_wheel_step.argtypes = [D] * 17 + [ctypes.POINTER(Wheel)]
    L.hm_brake_step.argtypes = [D] * 11 + [ctypes.c_int, D, D, ctypes.POINTER(Brake)]
    L.hm_governor_step.argtypes = [D] * 8 + [ctypes.POINTER(D)]
    pp = ctypes.POINTER(D)
    L.hm_sample_point.argtypes = [pp, D, D, D, D, ctypes.c_int, D, D, ctypes.c_int, pp]
    L.hm_sample_height_point.argtypes = L.hm_sample_point.argtypes
    return L


def close(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.all(np.abs(a - b) <= RTOL * np.maximum(np.abs(b), 1.0)), (a, b)


def test_the_libraries_layout_is_the_one_python_reads():
    params = plugin.layout("params")
    assert params["version"] == (0, 1) and plugin.layout_version() == 9
    for name in ("tire_r", "r_w", "sigma", "map_nx", "offsets", "brake_capacity", "diff_code", "diff_bias", "kctrl",
                 "cand"):
        assert name in params
    assert plugin.layout("state")["slip"] == (0, 4)
    assert plugin.layout("outputs")["f_x"] == (0, 4)


def test_wheel_step_matches_the_python_law_on_random_states(lib):
    rng = np.random.default_rng(1)
    n = 4000
    out = Wheel()
    for _ in range(n):
        s, ta = rng.uniform(-1.2, 1.2, 2)
        omega = rng.uniform(-40, 40)
        v_x, v_y = rng.uniform(-15, 15), rng.uniform(-3, 3)
        if rng.random() < 0.1:
            omega, v_x = 0.0, 0.0                          # standstill
        r_z = rng.uniform(0, 2e4)
        mu, k, f_r = rng.uniform(0.05, 1.2), rng.uniform(2, 30), rng.uniform(0, 0.1)
        args = (s, ta, omega, 0.45, v_x, v_y, r_z, mu, k, f_r, 0.3, 0.5, 8.0, 0.7, 2.5, 550.0, 0.002)
        ref = tire.wheel_step(*args)
        lib.hm_wheel_step(*args, ctypes.byref(out))
        close([out.s, out.tan_a, out.f_x, out.f_y, out.r_x], ref)
        # the friction circle, in C too: |F_x|, |F_y| <= mu*R_z
        assert abs(out.f_x) <= mu * r_z * (1 + 1e-15) and abs(out.f_y) <= mu * r_z * (1 + 1e-15)


def test_traction_and_normal_force_match(lib):
    rng = np.random.default_rng(2)
    for _ in range(2000):
        s, mu, rz, k = rng.uniform(-2, 2), rng.uniform(0, 1.2), rng.uniform(0, 2e4), rng.uniform(1, 30)
        close(lib.hm_traction(D(s), D(mu), D(rz), D(k)), tire.traction(s, mu, rz, k))
        defl, rate = rng.uniform(-0.05, 0.08), rng.uniform(-2, 2)
        close(lib.hm_normal_force(D(defl), D(rate), D(3e5), D(4e3)), tire.normal_force(defl, rate, 3e5, 4e3))
    assert lib.hm_traction(D(0.0), D(0.8), D(5e3), D(10.0)) == 0.0      # odd: zero at zero slip
    assert lib.hm_normal_force(D(-0.01), D(-50.0), D(3e5), D(4e3)) == 0.0   # never pulls off the ground


def test_terrain_queries_match_in_and_beyond_the_grid(lib):
    rng = np.random.default_rng(3)
    nx, ny, x0, dx, y0, dy = 37, 11, -3.0, 0.25, -1.5, 0.3
    maps = np.ascontiguousarray(rng.normal(size=(4, ny * nx)))
    pm = maps.ctypes.data_as(ctypes.POINTER(D))
    out = (D * 6)()
    ref = np.empty(6)
    for _ in range(3000):
        px, py = rng.uniform(x0 - 2, x0 + dx * nx + 2), rng.uniform(y0 - 2, y0 + dy * ny + 2)
        tr.sample_point(maps, px, py, x0, dx, nx, y0, dy, ny, ref)
        lib.hm_sample_point(pm, px, py, x0, dx, nx, y0, dy, ny, out)
        close(list(out), ref)
        lib.hm_sample_height_point(pm, px, py, x0, dx, nx, y0, dy, ny, out)
        close(list(out)[:3], ref[:3])


def test_power_unit_and_governor_match(lib):
    rng = np.random.default_rng(4)
    g = (D * 2)()
    for _ in range(3000):
        T, w = rng.uniform(-3000, 3000), rng.uniform(-300, 300)
        if rng.random() < 0.05:
            w = 0.0
        close(lib.hm_torque_limit(D(T), D(w), D(1500.0), D(1.2e5)), dl.torque_limit(T, w, 1500.0, 1.2e5))
        P = rng.uniform(-2e5, 2e5)
        close(lib.hm_power_torque(D(P), D(w), D(1500.0), D(1.2e5)), dl.power_torque(P, w, 1500.0, 1.2e5))
        close(lib.hm_power_capped(D(T), D(abs(P)), D(w)), dl.power_capped(T, abs(P), w))
        integ, wc = rng.uniform(-50, 50), rng.uniform(-100, 300)
        lib.hm_governor_step(integ, wc, w, 0.002, 40.0, 200.0, 1500.0, 1.2e5, g)
        close(list(g), dl.governor_step(integ, wc, w, 0.002, 40.0, 200.0, 1500.0, 1.2e5))


@pytest.mark.parametrize("eddy", [False, True])
def test_ring_brake_servo_matches(lib, eddy):
    rng = np.random.default_rng(5 + eddy)
    out = Brake()
    for _ in range(3000):
        integ, field = rng.uniform(-5, 5), rng.uniform(0, 1)
        u, w0, wr = rng.uniform(0.85, 1.3), rng.uniform(-200, 200), rng.uniform(-150, 150)
        args = (integ, field, u, w0, wr, 0.002, 1.6, 0.9, 30.0, 400.0, 2500.0)
        ref = dl.brake_step(*args, eddy, 40.0, 0.05)
        lib.hm_brake_step(*args, int(eddy), 40.0, 0.05, ctypes.byref(out))
        close([out.integral, out.field, out.target, out.t_cmd, out.frictionloss, out.torque], ref)
        assert 0.0 <= out.t_cmd <= 2500.0                       # the brake only brakes


def test_the_docs_tables_are_the_c_layout():
    """docs/plugin.md lists the parameters, state and outputs field by field, as the C code
    lays them out (names, lengths, order)."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "docs" / "plugin.md").read_text()
    for which, title in (("params", "parameters"), ("state", "state"), ("outputs", "outputs")):
        sec = text.split(f"| {title} field |")[1].split("\n\n")[0]
        rows = re.findall(r"^\| `(\w+)` \| (\d+) \|", sec, re.M)
        assert [(n, int(k)) for n, k in rows] == [(n, ln) for n, (_, ln) in plugin.layout(which).items()], which


def test_another_mujoco_release_is_refused_in_one_line_with_the_rebuild_command(monkeypatch):
    assert plugin.mismatch() is None and plugin.built_against() == __import__("mujoco").__version__
    assert plugin.installed_mujoco() == __import__("mujoco").__version__
    monkeypatch.setattr(plugin, "installed_mujoco", lambda: "4.0.1")
    why = plugin.mismatch()
    assert why is not None and "\n" not in why
    assert f"built against MuJoCo {plugin.built_against()}" in why and "4.0.1" in why and "pip install" in why
    monkeypatch.setattr(plugin, "_registered", False)
    with pytest.raises(plugin.PluginError, match="rebuild"):
        plugin.register()


def test_differential_friction_limits_match(lib):
    """The Torsen and clutch-pack limits from a differential's input torque; open and locked
    differentials have none."""
    lib.hm_diff_friction.restype = D
    lib.hm_diff_friction.argtypes = [ctypes.c_int, D, D, D, D]
    rng = np.random.default_rng(7)
    for _ in range(2000):
        code = int(rng.integers(0, 4))
        t_in, bias, pre, ramp = rng.uniform(-4000, 4000), rng.uniform(1.0, 6.0), rng.uniform(0, 400), rng.uniform(0, 1)
        close(lib.hm_diff_friction(code, t_in, bias, pre, ramp), dl.diff_friction(code, t_in, bias, pre, ramp))
    assert lib.hm_diff_friction(dl.DIFF_TORSEN, -1000.0, 3.0, 0.0, 0.0) == 500.0     # (3-1)/(3+1)·|T_in|


# ---------------------------------------------------------------- the Bekker-Wong soil law
pp = ctypes.POINTER(D)


def _ptr(a):
    return a.ctypes.data_as(pp)


@pytest.fixture(scope="module")
def soil_lib(lib):
    for f in ("hm_rigid_load", "hm_compaction", "hm_elastic_sinkage", "hm_slip_sinkage_factor", "hm_contact_length",
              "hm_descent_slope", "hm_rut_cell", "hm_rut_read", "hm_travel"):
        getattr(lib, f).restype = D
    lib.hm_rigid_load.argtypes = [D] * 5
    lib.hm_compaction.argtypes = [D] * 5
    lib.hm_elastic_sinkage.argtypes = [D] * 3
    lib.hm_slip_sinkage_factor.argtypes = [D]
    lib.hm_jh_shape.argtypes = [D, pp]
    lib.hm_contact_length.argtypes = [D] * 5
    lib.hm_contact.argtypes = [D] * 11 + [pp]
    lib.hm_soil_contact.argtypes = [D] * 4 + [pp] + [D] * 5 + [pp]
    lib.hm_descent_slope.argtypes = [D] * 5
    lib.hm_ramp.argtypes = [D] * 8 + [pp]
    lib.hm_rut_write.argtypes = [pp, ctypes.c_int, D, D, D, D]
    lib.hm_rut_cell.argtypes = [pp, ctypes.c_int, D, D, D]
    lib.hm_rut_read.argtypes = [pp, ctypes.c_int, D, D, D, D]
    lib.hm_soil_shear.argtypes = [D] * 9 + [pp] + [D] * 9 + [pp]
    lib.hm_travel.argtypes = [D] * 4
    return lib


def _soil(rng):
    """A named soil (n, k_c, k_phi, c, phi (rad), K) of the catalogue, its parameters varied."""
    s = list(SOILS.values())[int(rng.integers(len(SOILS)))].array()
    return np.ascontiguousarray(s * rng.uniform(0.7, 1.3, 6))


TIRE = dict(b=0.3, r=0.45, p_t=2.6e5, k_t=3e5, c_t=4e3)


def test_the_soil_laws_sizes_are_the_python_laws(soil_lib):
    par, st = plugin.layout("params"), plugin.layout("state")
    assert par["soil_tab"][1] == 6 * sl.MAX_SOILS and par["soil_seg"][1] == 4 * sl.MAX_SOIL_SEGMENTS
    assert par["soil_pat"][1] == sl.MAX_SOIL_SEGMENTS and st["rut"][1] == 2 * sl.NRUT * sl.RUT_FIELDS
    from hemob_mj.engine import kstate
    for name in ("soil_tab", "soil_seg", "soil_pat"):
        assert par[name][1] == kstate.PARAMS.lengths[name], name
    assert st["rut"][1] == kstate.STATE.lengths["rut"]


def test_the_soil_closed_forms_match(soil_lib):
    L = soil_lib
    rng = np.random.default_rng(11)
    out = (D * 2)()
    for _ in range(3000):
        soil = _soil(rng)
        n, k = soil[0], soil[1] / TIRE["b"] + soil[2]
        z, z2 = rng.uniform(-0.01, 0.3, 2)
        w = rng.uniform(-100, 2e4)
        close(L.hm_rigid_load(z, n, k, 0.3, 0.9), sl.rigid_load(z, n, k, 0.3, 0.9))
        z_from, z_to = max(z, 0.0), max(z2, 0.0)                     # depths (the rut's floor) are >= 0
        close(L.hm_compaction(z_from, z_to, n, k, 0.3), sl.compaction(z_from, z_to, n, k, 0.3))
        p_t = rng.uniform(1e4, 5e5)
        close(L.hm_elastic_sinkage(p_t, n, k), sl.elastic_sinkage(p_t, n, k))
        s = rng.uniform(-2, 2)
        close(L.hm_slip_sinkage_factor(s), sl.slip_sinkage_factor(s))
        x = rng.choice([rng.uniform(0, 0.5), rng.uniform(0.5, 60), rng.uniform(0.45, 0.55), 0.0])
        L.hm_jh_shape(x, out)
        close(list(out), sl.jh_shape(x))
        close(L.hm_contact_length(z, 0.45, w, 0.3, p_t), sl.contact_length(z, 0.45, w, 0.3, p_t))
        close(L.hm_descent_slope(w, z, 0.45, 0.3, p_t), sl.descent_slope(w, z, 0.45, 0.3, p_t))
        v_x, omega = rng.uniform(-15, 15), rng.uniform(-40, 40)
        close(L.hm_travel(v_x, omega, 0.45, 0.002), soil_ref.travel(v_x, omega, 0.45, 0.002))


def test_the_soil_contact_and_ramp_match(soil_lib):
    """The tire and the soil in series: the rut's floor, the elastic cap and the Newton root,
    then the descent ramp, as the Python law; the load never pulls."""
    L = soil_lib
    rng = np.random.default_rng(12)
    out = (D * 2)()
    branches = set()
    for _ in range(4000):
        soil = _soil(rng)
        s, d0, rate = rng.uniform(-1.5, 1.5), rng.uniform(-0.02, 0.25), rng.uniform(-1.5, 1.5)
        z_rut = rng.choice([0.0, rng.uniform(0, 0.15)])
        k_t, p_t = rng.choice([3e5, 1e8]), rng.choice([2.6e5, 2e6])
        args = (s, d0, rate, z_rut)
        tail = (TIRE["b"], TIRE["r"], p_t, k_t, TIRE["c_t"])
        ref = sl.soil_contact(*args, soil, *tail)
        L.hm_soil_contact(*args, _ptr(soil), *tail, out)
        close(list(out), ref)
        assert out[0] >= 0.0 and out[1] >= z_rut
        branches.add("root" if z_rut < ref[1] < sl.slip_sinkage_factor(s) * sl.elastic_sinkage(
            p_t, soil[0], soil[1] / TIRE["b"] + soil[2]) else ("floor" if ref[1] == z_rut else "cap"))
        # the plain contact, its f_s given
        f_s = rng.uniform(1, 4)
        n, k = soil[0], soil[1] / TIRE["b"] + soil[2]
        cargs = (d0, rate, k_t, TIRE["c_t"], z_rut, f_s, n, k, TIRE["b"], 2 * TIRE["r"], p_t)
        L.hm_contact(*cargs, out)
        close(list(out), sl.contact(*cargs))
        # the ramp from the last step's depth
        w, z = ref
        zeta, dz = rng.uniform(0, 0.2), rng.choice([0.0, rng.uniform(0, 0.01)])
        rargs = (w, z, d0, rate, k_t, TIRE["c_t"], zeta, dz)
        L.hm_ramp(*rargs, out)
        close(list(out), sl.ramp(*rargs))
    assert branches == {"root", "floor", "cap"}, branches


def test_the_ruts_match(soil_lib):
    """Front wheels write their ruts into the ring, rear wheels read them back (linear between
    cell centres, nothing from another x or another line): the same ring, the same depths."""
    L = soil_lib
    rng = np.random.default_rng(13)
    ring_c = np.zeros(2 * sl.NRUT * sl.RUT_FIELDS)
    ring_p = np.zeros_like(ring_c)
    dx, hw = 0.1, 0.15
    x = rng.uniform(-20, 5)
    hits = 0
    for _ in range(4000):
        track = int(rng.integers(2))
        x += rng.uniform(-0.02, 0.12)
        y = rng.uniform(-0.2, 0.2) + (0.8 if track == 0 else -0.8)
        if rng.random() < 0.5:
            z = rng.uniform(0, 0.1)
            sl.rut_write(ring_p, track, x, y, z, dx)
            L.hm_rut_write(_ptr(ring_c), track, x, y, z, dx)
            assert np.array_equal(ring_c, ring_p)
        xr = x - rng.uniform(0, 0.5)
        got, ref = L.hm_rut_read(_ptr(ring_c), track, xr, y, dx, hw), sl.rut_read(ring_p, track, xr, y, dx, hw)
        close(got, ref)
        hits += ref > 0.0
        cell = float(np.floor(xr / dx))
        close(L.hm_rut_cell(_ptr(ring_c), track, cell, y, hw), sl.rut_cell(ring_p, track, cell, y, hw))
    assert hits > 100


def test_the_soil_shear_matches(soil_lib):
    """Janosi-Hanamoto over the contact, the relaxed slips, the friction circle and the
    compaction resistance: the ten values of the Python law."""
    L = soil_lib
    rng = np.random.default_rng(14)
    out = (D * 10)()
    for _ in range(4000):
        soil = _soil(rng)
        s, ta = rng.uniform(-1.2, 1.2, 2)
        omega, v_x, v_y = rng.uniform(-40, 40), rng.uniform(-15, 15), rng.uniform(-3, 3)
        if rng.random() < 0.1:
            omega, v_x, s = 0.0, 0.0, 0.0                  # standstill
        z_rut = rng.choice([0.0, rng.uniform(0, 0.1)])
        w, z = rng.choice([0.0, rng.uniform(0, 2e4)]), z_rut + rng.uniform(0, 0.15)
        args = (s, ta, omega, 0.45, v_x, v_y, w, z, z_rut)
        tail = (TIRE["b"], TIRE["r"], TIRE["p_t"], 0.3, 0.5, 0.7, 2.5, 550.0, 0.002)
        ref = sl.soil_shear(*args, soil, *tail)
        L.hm_soil_shear(*args, _ptr(soil), *tail, out)
        close(list(out), ref)
        assert abs(out[2]) <= out[8] * w * (1 + 1e-15) + 1e-9     # |F_x| <= F_max


# the soil stage's Python reference (tests/soil_stage_oracle.py) on a run's named arrays (engine/kstate),
# the plugin's on its structs (the same numbers under the plugin's and kstate's field names)
SHARED = {"map_x0": "tx0", "map_dx": "tdx", "map_nx": "tnx", "map_y0": "ty0", "map_dy": "tdy", "map_ny": "tny",
          "sigma": "sigma", "v_eps": "veps", "zeta": "zeta", "j_spin": "jspin", "m_corner": "mcorner",
          "tire_r": "tire_r", "tire_k": "tire_k", "tire_c": "tire_c", "soil": "soil", "soil_tab": "soil_tab",
          "soil_course": "soil_course", "soil_nseg": "soil_nseg", "soil_seg": "soil_seg", "soil_map": "soil_map",
          "soil_pat": "soil_pat", "tire_b": "tire_b", "tire_p": "tire_p", "rut_dx": "rut_dx"}


def _both_params(rng, nx=23, ny=9):
    """A random soil setup as kstate's P and the plugin's hemob_params, and 5 maps whose 5th
    plane holds patch indices (-1 none)."""
    from hemob_mj.engine import kstate
    P = kstate.PARAMS.zeros()
    p = kstate.PARAMS.view(P)
    p.tx0, p.tdx, p.tnx, p.ty0, p.tdy, p.tny = -2.0, 0.5, nx, -2.0, 0.5, ny
    p.sigma, p.veps, p.zeta, p.jspin, p.mcorner = 0.3, 0.5, 0.7, 2.5, 550.0
    p.tire_r, p.tire_k, p.tire_c, p.tire_b, p.tire_p, p.rut_dx = 0.45, 3e5, 4e3, 0.3, 2.6e5, 0.094
    p.soil, p.soil_map = 1.0, float(rng.integers(2))
    p.soil_course = float(rng.integers(-1, sl.MAX_SOILS))
    p.soil_nseg = float(rng.integers(0, 6))
    for j in range(int(p.soil_nseg)):
        x0 = rng.uniform(-3, 9)
        p.soil_seg[4 * j:4 * j + 4] = x0, x0 + rng.uniform(0.2, 4), float(rng.integers(3)), float(rng.integers(sl.MAX_SOILS))
    p.soil_pat[:] = rng.integers(0, sl.MAX_SOILS, sl.MAX_SOIL_SEGMENTS)
    for j in range(sl.MAX_SOILS):
        p.soil_tab[6 * j:6 * j + 6] = _soil(rng)
    maps = np.ascontiguousarray(rng.normal(size=(5, ny * nx)))
    maps[4] = rng.integers(-1, 5, ny * nx)
    lay = plugin.layout("params")
    C = np.zeros(sum(n for _, n in lay.values()))
    for mine, theirs in SHARED.items():
        o, n = lay[mine]
        C[o:o + n] = getattr(p, theirs)
    C[lay["map_planes"][0]] = 5.0
    return P, C, maps


def test_the_soil_under_a_wheel_matches(soil_lib):
    """The patch or class at the nearest node (the maps' 5th plane), else the last segment
    covering the wheel on its side, else the course's soil: the reference's row
    (tests/soil_stage_oracle.py)."""
    L = soil_lib
    L.hm_soil_row.restype = ctypes.c_int
    L.hm_soil_row.argtypes = [pp, pp, D, D]
    rng = np.random.default_rng(15)
    rows = set()
    for _ in range(40):
        P, C, maps = _both_params(rng)
        for _ in range(100):
            x, y = rng.uniform(-4, 12), rng.uniform(-4, 4)
            ref = soil_ref.soil_row(P, maps, x, y)
            assert L.hm_soil_row(_ptr(C), _ptr(maps), x, y) == ref
            rows.add(ref)
    assert -1 in rows and len(rows) == sl.MAX_SOILS + 1


class SoilWheel(ctypes.Structure):
    _fields_ = [(n, D) for n in ("s", "tan_a", "f_x", "f_y", "r_x", "r_z", "mu", "k", "f_r", "sinkage", "r_c")]


def test_a_wheels_step_on_soil_matches_the_reference(soil_lib):
    """soil_tire and hard_ground, a step of the four wheels in the plugin's order (the front
    wheels writing the ruts the rear wheels read): the tire law's values, R_z, the
    equivalent mu_px, k, f_r, sinkage and compaction resistance, and the state the step ends in
    (the ruts, the ground's depths and slopes) as the Python reference's
    (tests/soil_stage_oracle.py)."""
    from hemob_mj.engine import kstate
    L = soil_lib
    L.hm_soil_tire.argtypes = [pp, pp, pp, ctypes.c_int, ctypes.c_int] + [D] * 9 + [ctypes.POINTER(SoilWheel)]
    L.hm_hard_ground.restype = D
    L.hm_hard_ground.argtypes = [pp, pp, ctypes.c_int, D, D, D, D]
    rng = np.random.default_rng(16)
    st = plugin.layout("state")
    out = SoilWheel()
    rut_reads = 0
    for _ in range(300):
        P, C, _ = _both_params(rng)
        S, O = kstate.STATE.zeros(), kstate.OUTPUTS.zeros()
        s = kstate.STATE.view(S)
        s.slip[:], s.tana[:] = rng.uniform(-1, 1, 4), rng.uniform(-0.3, 0.3, 4)
        s.zground[:], s.zslope[:] = rng.uniform(0, 0.1, 4) * (rng.random(4) < 0.7), rng.uniform(0, 0.3, 4)
        cur = np.zeros(sum(n for _, n in st.values()))
        for mine, theirs in (("slip", "slip"), ("tan_a", "tana"), ("zground", "zground"), ("zslope", "zslope"),
                             ("rut", "rut")):
            o, n = st[mine]
            cur[o:o + n] = S[kstate.STATE.offsets[theirs]:][:n]
        nxt = cur.copy()
        x0 = rng.uniform(-1, 6)
        for i in range(4):
            px = x0 + (0.0 if i < 2 else -rng.uniform(0.0, 0.3))      # a rear wheel where its front one was
            py = (0.8 if i % 2 == 0 else -0.8) + rng.uniform(-0.1, 0.1)
            defl, rate = rng.uniform(-0.02, 0.2), rng.uniform(-1, 1)
            omega, v_x, v_y = rng.uniform(-20, 20), rng.uniform(-8, 8), rng.uniform(-2, 2)
            dt = 0.001
            if rng.random() < 0.2:
                ref = soil_ref.hard_ground(S, i, v_x, omega, 0.44, dt)
                close(L.hm_hard_ground(_ptr(cur), _ptr(nxt), i, v_x, omega, 0.44, dt), ref)
                continue
            row = int(rng.integers(sl.MAX_SOILS))
            ref = soil_ref.soil_tire(P, S, O, i, row, px, py, defl, rate, omega, 0.44, v_x, v_y, dt)
            L.hm_soil_tire(_ptr(C), _ptr(cur), _ptr(nxt), i, row, px, py, defl, rate, omega, 0.44, v_x, v_y, dt,
                           ctypes.byref(out))
            close([getattr(out, f) for f, _ in SoilWheel._fields_[:9]], ref)
            close([out.sinkage, out.r_c], [O[kstate.OUTPUTS.offsets["sinkage"] + i], O[kstate.OUTPUTS.offsets["frc"] + i]])
            rut_reads += i >= 2 and S[kstate.STATE.offsets["zground"] + i] - out.sinkage > 1e-6
        for mine, theirs in (("zground", "zground"), ("zslope", "zslope"), ("rut", "rut")):
            o, n = st[mine]
            close(nxt[o:o + n], S[kstate.STATE.offsets[theirs]:][:n])
    assert rut_reads > 20, rut_reads


def test_the_drivers_laws_match(lib):
    """V*(t) with its ramp and start speed, the driver's command omega_0* = V*/r_a*^0 and the
    acceleration it asks for (NaN: none, or no instant before), and Eq. 1's force demand."""
    pp = ctypes.POINTER(D)
    lib.hm_target_speed.restype = D
    lib.hm_target_speed.argtypes = [D] * 4
    lib.hm_driver_command.argtypes = [D, D, ctypes.c_int, D, D, pp]
    lib.hm_force_demand.restype = D
    lib.hm_force_demand.argtypes = [pp, D, D, D, D, D]
    rng = np.random.default_rng(8)
    out = (D * 2)()
    nan_seen = 0
    for _ in range(3000):
        t, speed, ramp, v0 = rng.uniform(0, 20), rng.uniform(-2, 25), rng.uniform(0.01, 10), rng.uniform(0, 10)
        close(lib.hm_target_speed(t, speed, ramp, v0), drv.target_speed(t, speed, ramp, v0))
        vs, vs_prev = rng.uniform(0, 25), (math.nan if rng.random() < 0.2 else rng.uniform(0, 25))
        asks, ras, cdt = bool(rng.random() < 0.7), rng.uniform(0.02, 0.2), rng.choice([0.01, 0.02, 0.05])
        lib.hm_driver_command(vs, vs_prev, int(asks), ras, cdt, out)
        w, a = drv.driver_command(vs, vs_prev, asks, ras, cdt)
        close(out[0], w)
        assert math.isnan(out[1]) == math.isnan(a)
        nan_seen += math.isnan(a)
        if not math.isnan(a):
            close(out[1], a)
        fx = np.ascontiguousarray(rng.uniform(-8e3, 8e3, 4))
        a_des = math.nan if rng.random() < 0.3 else rng.uniform(-3, 3)
        vx, vxp = rng.uniform(-2, 25), (math.nan if rng.random() < 0.2 else rng.uniform(-2, 25))
        close(lib.hm_force_demand(fx.ctypes.data_as(pp), 3200.0, a_des, vx, vxp, cdt),
              drv.force_demand(fx, 3200.0, a_des, vx, vxp, cdt))
    assert nan_seen > 0
    assert lib.hm_target_speed(0.0, 10.0, 4.0, 0.0) == 0.0 and lib.hm_target_speed(8.0, 10.0, 4.0, 2.0) == 10.0


def _routes(rng):
    """The line y = 0 and random routes of rounded corners (hemob_mj.physics.route)."""
    yield rt.Route.line().table
    for _ in range(6):
        pts = np.cumsum(np.c_[rng.uniform(5, 40, 6), rng.uniform(-25, 25, 6)], axis=0)
        yield rt.Route.from_points(pts, rng.uniform(1.0, 4.0), rng.uniform(3, 12)).table


def test_the_route_queries_and_the_stanley_steer_match(lib):
    """project (walking on from a segment), planned_speed and lane keeping's path_steer, on
    the line y = 0 and on random routes, from points along, beside, before and past them."""
    pp = ctypes.POINTER(D)
    lib.hm_project.argtypes = [pp, ctypes.c_int, ctypes.c_int, D, D, pp]
    lib.hm_planned_speed.restype = D
    lib.hm_planned_speed.argtypes = [pp, ctypes.c_int, ctypes.c_int, D]
    lib.hm_path_steer.restype = D
    lib.hm_path_steer.argtypes = [pp, ctypes.c_int, pp] + [D] * 10
    rng = np.random.default_rng(9)
    out = (D * 5)()
    st = (D * 1)()
    for path in _routes(rng):
        path = np.ascontiguousarray(path)
        n, ptr = path.shape[0], path.ctypes.data_as(pp)
        span = path[-1, 2] - path[0, 2]
        for _ in range(400):
            j = int(rng.integers(0, n))
            px, py = path[j, 0] + rng.normal(0, 3), path[j, 1] + rng.normal(0, 3)
            if rng.random() < 0.1:
                px = path[0, 0] - rng.uniform(0, 10) if rng.random() < 0.5 else path[-1, 0] + rng.uniform(0, 10)
            i0 = int(np.clip(j + rng.integers(-3, 4), -2, n + 2))
            lib.hm_project(ptr, n, i0, px, py, out)
            close(list(out), rt.project(path, i0, px, py))
            s = rng.uniform(path[0, 2] - 5, path[-1, 2] + 5) if span > 0 else rng.uniform(-5, 5)
            close(lib.hm_planned_speed(ptr, n, i0, s), rt.planned_speed(path, i0, s))
            yaw, vx, r = rng.uniform(-4, 4), rng.uniform(-3, 20), rng.uniform(-1, 1)
            if rng.random() < 0.1:
                vx = -0.05 + rng.choice([-1e-3, 0.0, 1e-3])     # the reversing threshold
            args = (px, py, yaw, vx, r, 1.6, 0.6, 1.0, 0.05, 1.0)
            ref_state = np.array([float(max(i0, 0))])
            st[0] = ref_state[0]
            close(lib.hm_path_steer(ptr, n, st, *args), path_steer(path, ref_state, *args))
            assert st[0] == ref_state[0]


def test_the_torque_vectoring_law_matches(lib):
    """hm_tv_law against the Python law it runs at a control instant: SlipYawVectoring.update
    (hemob_mj.controllers.vectoring) clipped to [0, capacity] as Simulation._apply_vectoring
    clips it, on random rear wheel spins, speeds, steers and yaw rates: either clutch driving
    on slip beyond the band, on too little or too much yaw, both, neither (|V_x| <= 1 m/s: no
    yaw term), the capacity binding. Bit for bit (the same operations in the same order)."""
    from types import SimpleNamespace

    from hemob_mj.controllers.vectoring import SlipYawVectoring
    lib.hm_tv_law.restype = None
    lib.hm_tv_law.argtypes = [D] * 10 + [ctypes.POINTER(D)]
    rng = np.random.default_rng(7)
    seen = set()
    out = (D * 2)()
    for _ in range(3000):
        k_slip, band, k_yaw = rng.uniform(50, 500), rng.uniform(0, 1), rng.uniform(500, 5000)
        cap, wb = float(rng.choice([200.0, 800.0, 5000.0])), rng.uniform(2.0, 3.5)
        vehicle = SimpleNamespace(geometry=SimpleNamespace(wheelbase=wb),
                                  driveline=SimpleNamespace(vectoring_capacity=cap))
        law = SlipYawVectoring(vehicle, k_slip=k_slip, k_yaw=k_yaw, band=band)
        omega = np.zeros(4)
        omega[2:] = rng.uniform(-5, 40, 2) if rng.random() < 0.9 else (10.0, 10.0)
        v_x = rng.uniform(-3, 15) if rng.random() < 0.8 else rng.uniform(-1, 1)
        steer, r = rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)
        t_l, t_r = law.update(SimpleNamespace(omega=omega, v_x=v_x, yaw_rate=r), steer)
        ref = [min(max(t_l, 0.0), cap), min(max(t_r, 0.0), cap)]        # Simulation._apply_vectoring
        lib.hm_tv_law(omega[2], omega[3], v_x, steer, r, k_slip, band, k_yaw, cap, wb, out)
        assert list(out) == ref, (list(out), ref)
        t = np.array(ref)
        seen.add(("both" if np.all(t > 0) else "one" if np.any(t > 0) else "neither")
                 + (", capped" if np.any(t == cap) else "") + (", no yaw" if abs(v_x) <= 1 else ""))
    assert {"both", "one", "one, capped", "neither, no yaw", "one, no yaw"} <= seen, seen
