"""The engine plugin's laws (C, hemob_mj/plugin/src) against today's compiled Python laws
(hemob_mj.physics.tire, .terrain, .driveline), on random inputs: the port is op for op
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
from hemob_mj.physics import tire

D = ctypes.c_double
RTOL = 1e-12


class Wheel(ctypes.Structure):
    _fields_ = [(n, D) for n in ("s", "tan_a", "f_x", "f_y", "r_x")]


class Brake(ctypes.Structure):
    _fields_ = [(n, D) for n in ("integral", "field", "target", "t_cmd", "frictionloss", "torque")]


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
    assert params["version"] == (0, 1) and plugin.layout_version() == 3
    for name in ("tire_r", "r_w", "sigma", "map_nx", "offsets", "brake_capacity", "diff_code", "diff_bias"):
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
