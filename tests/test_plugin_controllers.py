"""The built-in HE-PTU controllers' laws in C (hemob_mj/plugin/src/controllers.c) against the
Python laws they port: the optimized controller's quasi-static choice of u among its
candidate ratios (hemob_mj.physics.quasistatic: _qs_slip ... qs_choose), the adaptive
controller's estimator (controllers/adaptive.estimate_step) and the control instant they
make up (hm_ctrl_instant against the Python laws composed as the controllers' update
composes them, _ctrl_instant), on random inputs from realistic ranges (loads 500-8000 N,
mu_px 0.1-1.0, k 2-20, demands from braking to beyond traction, hemob's own candidate
ratios) and on the instants of hemob's own plugin runs. The port is op for op
(-ffp-contract=off): numbers agree to 1e-12 relative, choices, flags and branches exactly;
each branch is counted."""
from __future__ import annotations

import ctypes
import math
import sys
from collections import Counter

import numpy as np
import pytest

from hemob_mj import plugin
from hemob_mj.controllers.adaptive import estimate_step
from hemob_mj.controllers.optimizing import candidates
from hemob_mj.inputs.vehicle import load_vehicle
from hemob_mj.physics import quasistatic as qs

D = ctypes.c_double
I = ctypes.c_int
pp = ctypes.POINTER(D)
pi = ctypes.POINTER(I)
RTOL = 1e-12
V = load_vehicle()
GEAR = qs.Gearing.of(V)
U = candidates(V.driveline.u_lock, V.driveline.u_max, 31)        # the controllers' default candidates
HM_MAX_CAND = 64


class Shared(ctypes.Structure):
    _fields_ = [(n, D) for n in ("a_f", "a_r", "Tf_max", "Tr_max", "ras", "g_f")]


class Root(ctypes.Structure):
    _fields_ = [("x", D), ("g", D * 4), ("known", I)]


class Cand(ctypes.Structure):
    _fields_ = [("ok", I)] + [(n, D) for n in ("wmin", "eta", "p_slip", "p_brake", "Tf")]


class Choice(ctypes.Structure):
    _fields_ = [("any_feas", I), ("i_wmi", I), ("i_ok", I), ("best_wmi", D), ("best", D)]


class Grid(ctypes.Structure):
    _fields_ = [("x0", D), ("dx", D), ("y0", D), ("dy", D), ("nx", I), ("ny", I), ("maps", pp)]


class CtrlParams(ctypes.Structure):
    _fields_ = ([(n, D) for n in ("kind", "soil", "ctrl_dt", "qs_tau")] + [("r_w", D * 4)]
                + [(n, D) for n in ("u_fd", "K", "u_lock", "u_max", "qs_iter", "qs_power", "qs_bw", "qs_margin",
                                    "ka_lam", "ka_smin", "ka_noise2", "n_cand")]
                + [("u", D * HM_MAX_CAND)])


class CtrlState(ctypes.Structure):
    _fields_ = [("theta", D * 8), ("cov", D * 16)] + [(n, D) for n in ("demand", "demand_set", "u_last", "u_cmd")]


class CtrlInput(ctypes.Structure):
    _fields_ = [(n, D * 4) for n in ("slip", "f_x", "r_z", "mu", "k")] + [("wpos", D * 12), ("f_demand", D)]


def _p(a):
    return np.ascontiguousarray(a, dtype=float).ctypes.data_as(pp)


@pytest.fixture(scope="module")
def lib():
    L = plugin.library()
    for f in ("hm_qs_slip", "hm_qs_g", "hm_qs_axle_g", "hm_qs_wheel_dg", "hm_qs_h", "hm_qs_split", "hm_qs_guess",
              "hm_choice_of", "hm_choose_among", "hm_qs_choose", "hm_ctrl_instant"):
        getattr(L, f).restype = D
    L.hm_qs_slip.argtypes = [D] * 4
    L.hm_qs_g.argtypes = [D] * 2
    L.hm_qs_axle_g.argtypes = [D, pp, pp, pp, pp, I]
    L.hm_qs_setup.argtypes = [pp] * 4 + [D] * 3 + [ctypes.POINTER(Shared)]
    L.hm_qs_wheel_dg.argtypes = [D] * 5
    L.hm_qs_wheel_gdg.argtypes = [D] * 5 + [pp]
    L.hm_qs_h.argtypes = [D] + [pp] * 4 + [D] * 5
    L.hm_qs_solve.argtypes = [pp] * 4 + [D, D, I] + [D] * 5 + [ctypes.POINTER(Root)]
    L.hm_qs_split.argtypes = [pp] * 4 + [D, D, I] + [D] * 5
    L.hm_qs_candidate.argtypes = [pp] * 4 + [D] * 5 + [I, ctypes.POINTER(Shared), D, ctypes.POINTER(Cand)]
    L.hm_qs_guess.argtypes = [pp, I, D, D]
    L.hm_qs_heptu_batch.argtypes = [pp] * 4 + [D, I, pp, D, D, D, I, pi] + [pp] * 4
    L.hm_choice_init.argtypes = [ctypes.POINTER(Choice)]
    L.hm_choice_step.argtypes = [I, I] + [D] * 4 + [I, D, D, ctypes.POINTER(Choice)]
    L.hm_choice_of.argtypes = [pp, ctypes.POINTER(Choice)]
    L.hm_choose_among.argtypes = [I, pp, pi] + [pp] * 4 + [I, D, D]
    L.hm_qs_choose.argtypes = [pp] * 4 + [D, I, pp, D, D, D, I, I, D, D]
    L.hm_ka_estimate.argtypes = [pp] * 5 + [D] * 3
    L.hm_ctrl_instant.argtypes = [ctypes.POINTER(CtrlParams), ctypes.POINTER(Grid), ctypes.POINTER(CtrlInput),
                                  ctypes.POINTER(CtrlState), ctypes.POINTER(CtrlState)]
    return L


def close(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    same_nan = np.isnan(a) & np.isnan(b)
    ok = same_nan | (a == b) | (np.abs(a - b) <= RTOL * np.maximum(np.abs(b), 1.0))
    assert np.all(ok), (a, b)


class Lines:
    """The lines of a Python law's source that calls run under ``with``: each branch of the
    law is reached where every line of it has run."""

    def __init__(self, fn):
        self.fn = fn
        self.code, self.hit = fn.__code__, set()

    def __call__(self, *args):
        with self:
            return self.fn(*args)

    def __enter__(self):
        def trace(frame, event, arg):
            if frame.f_code is self.code:
                if event == "line":
                    self.hit.add(frame.f_lineno)
                return trace
            return None
        self._old = sys.gettrace()
        sys.settrace(trace)
        return self

    def __exit__(self, *exc):
        sys.settrace(self._old)

    def missed(self):
        import linecache
        c = self.code
        lines = {ln for _, _, ln in c.co_lines() if ln is not None and ln > c.co_firstlineno}
        return [f"{ln}: {linecache.getline(c.co_filename, ln).strip()}" for ln in sorted(lines - self.hit)]


def _wheels(rng):
    """Four wheels' R_z, mu_px, k and r_w from realistic ranges: uniform ground, split mu, one
    wheel nearly unloaded (its R_z of 1 N, as the controllers clamp it, or below the WMI's
    0.01 N threshold)."""
    r_z = rng.uniform(500.0, 8000.0, 4)
    mu = rng.uniform(0.1, 1.0, 4)
    k = rng.uniform(2.0, 20.0, 4)
    case = rng.integers(4)
    if case == 0:                                      # uniform ground
        mu[:], k[:] = mu[0], k[0]
    elif case == 1:                                    # split mu: one side on ice
        mu[[0, 2]] = rng.uniform(0.1, 0.2)
    elif case == 2 and rng.random() < 0.5:             # a wheel in the air
        r_z[rng.integers(4)] = rng.choice([1.0, 0.005])
    r_w = V.rolling_radius * rng.uniform(0.97, 1.03, 4)
    return r_z, mu, k, r_w


def _demand(rng, r_z, mu):
    """Sum F_x from braking to beyond the traction limit (Sum mu*R_z), zero now and then."""
    if rng.random() < 0.05:
        return 0.0
    return float(rng.uniform(-1.2, 1.6) * np.sum(mu * r_z))


# ---------------------------------------------------------------- a wheel: slip, omega/V_x and its slope
def test_a_wheels_slip_speed_and_slope_match(lib):
    rng = np.random.default_rng(31)
    out = (D * 2)()
    seen = Counter()
    cover = {f.__name__: Lines(f) for f in (qs._qs_slip, qs._qs_g, qs._qs_wheel_dg, qs._qs_wheel_gdg)}
    for _ in range(20000):
        r_z, mu, k, r = rng.uniform(500, 8000), rng.uniform(0.1, 1.0), rng.uniform(2, 20), rng.uniform(0.44, 0.48)
        murz = mu * r_z
        f = murz * rng.choice([rng.uniform(-1.3, 1.3), rng.uniform(-1, 1) * 1e-3, 1 - 10 ** -rng.uniform(5, 10),
                               -(1 - 10 ** -rng.uniform(5, 10)), 1.0, 0.0])
        T = 2.0 * r * f
        s = qs._qs_slip(f, mu, r_z, k)
        assert lib.hm_qs_slip(f, mu, r_z, k) == s
        for ss in (s, rng.uniform(-0.9, 0.0), rng.uniform(1.0 - 1e-9, 5.0)):
            assert lib.hm_qs_g(ss, r) == qs._qs_g(ss, r)
        dg = qs._qs_wheel_dg(T, r_z, mu, k, r)
        close(lib.hm_qs_wheel_dg(T, r_z, mu, k, r), dg)
        lib.hm_qs_wheel_gdg(T, r_z, mu, k, r, out)
        close(list(out), qs._qs_wheel_gdg(T, r_z, mu, k, r))
        F = T / (2.0 * r)
        seen["clipped" if abs(F) >= murz * qs.QS_EDGE else
             ("slip limit" if s >= qs.QS_EDGE else ("driving" if s >= 0 else "braking"))] += 1
        assert cover["_qs_slip"](f, mu, r_z, k) == s and cover["_qs_g"](s, r) == qs._qs_g(s, r)
        assert cover["_qs_wheel_dg"](T, r_z, mu, k, r) == dg
        assert cover["_qs_wheel_gdg"](T, r_z, mu, k, r) == qs._qs_wheel_gdg(T, r_z, mu, k, r)
    assert set(seen) == {"clipped", "slip limit", "driving", "braking"}, seen
    for name, c in cover.items():
        assert not c.missed(), (name, c.missed())


def test_an_axles_speed_the_shared_terms_and_the_residual_match(lib):
    rng = np.random.default_rng(32)
    sh = Shared()
    for _ in range(5000):
        r_z, mu, k, r_w = _wheels(rng)
        args = [np.ascontiguousarray(a) for a in (r_z, mu, k, r_w)]
        ptrs = [_p(a) for a in args]
        T = rng.uniform(-1.3, 1.3) * 2 * np.max(mu * r_z * r_w)
        for i0 in (0, 2):
            close(lib.hm_qs_axle_g(T, *ptrs, i0), qs._qs_axle_g(T, *args, i0))
        ref = qs._qs_setup(*args, GEAR.u_fd, GEAR.K, GEAR.u_lock)
        lib.hm_qs_setup(*ptrs, GEAR.u_fd, GEAR.K, GEAR.u_lock, ctypes.byref(sh))
        close([sh.a_f, sh.a_r, sh.Tf_max, sh.Tr_max, sh.ras, sh.g_f], ref)
        a_f, a_r, _, Tr_max, _, _ = ref
        f, ub = _demand(rng, r_z, mu), float(rng.choice(U))
        close(lib.hm_qs_h(T, *ptrs, f, ub, a_f, a_r, Tr_max), qs._qs_h(T, *args, f, ub, a_f, a_r, Tr_max))


# demands a hair below the traction limit where Newton's rarest ways out are taken (found by a
# search of such demands): a slope that jumped and a root not confirmed past the step, the
# bracket then shrunk from above (1) and from below (2); Newton's iterations all spent (3)
RARE_SPLITS = [
    ([5541.726093926155, 4354.835448418407, 7920.937113792553, 0.005],
     [0.21063955286140976, 0.3986081767836359, 0.3789461441713621, 0.4387606611572715],
     [10.978141013610406, 12.016662859310756, 17.067220839312867, 19.14877229156911],
     [0.45123001149020886, 0.4709343867628085, 0.46784768225544665, 0.4695928389602323],
     -2285.719061189504, 1.15, 1053.4472546109498),
    ([3232.779085671946, 1056.6047067245845, 7608.37210184003, 0.005],
     [0.8688627017720159, 0.8409868887921079, 0.8156644219826965, 0.4505908564429888],
     [5.53112853331354, 17.033469613649764, 2.9216527208046243, 14.997217085983216],
     [0.4577394332241404, 0.4732555429791339, 0.47342665342907936, 0.44934330030731895],
     1807.3064981581092, 0.97, 418.58075056434143),
    ([2854.3318046501486, 3178.8560505895166, 2162.210185123367, 1928.426201592161],
     [0.8031810597101033, 0.9010888021676106, 0.5046908138923757, 0.9897097848667356],
     [9.786389845145386, 5.289853651820581, 17.323995981352567, 9.807453847776326],
     [0.4545600790710141, 0.4722619121470301, 0.4556416652731788, 0.46341526266214356],
     -6663.108351449481, 1.02, -1537.0497085821685),
]


def test_the_torque_split_matches_in_every_branch(lib):
    """Newton (QS_NEWTON: converged where the slope held, confirmed by h's sign past the
    step, not confirmed and the bracket shrunk, the bracket collapsed, its iterations spent)
    and the bisection (ITERATIONS): the same T_f, the same omega/V_x and whether they are
    known; every line of the law run."""
    rng = np.random.default_rng(33)
    rt = Root()
    seen = Counter()
    cover = Lines(qs._qs_solve)

    def one(r_z, mu, k, r_w, f, ub, x0, iterations):
        args = [np.ascontiguousarray(a, dtype=float) for a in (r_z, mu, k, r_w)]
        ptrs = [_p(a) for a in args]
        a_f, a_r, Tf_max, Tr_max, _, _ = qs._qs_setup(*args, GEAR.u_fd, GEAR.K, GEAR.u_lock)
        ref = qs._qs_solve(*args, f, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0)
        assert cover(*args, f, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0) == ref
        lib.hm_qs_solve(*ptrs, f, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0, ctypes.byref(rt))
        close([rt.x, *rt.g], ref[:5])
        assert bool(rt.known) == ref[5]
        close(lib.hm_qs_split(*ptrs, f, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0),
              qs._qs_split(*args, f, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0))
        seen["known" if ref[5] else "recomputed"] += 1
        seen["at the edge" if abs(ref[0]) >= Tf_max * qs.QS_EDGE * (1 - 1e-9) else "inside"] += 1

    for iterations in (qs.QS_NEWTON, qs.ITERATIONS):
        for _ in range(3000):
            r_z, mu, k, r_w = _wheels(rng)
            a_f, a_r, Tf_max, Tr_max, _, _ = qs._qs_setup(r_z, mu, k, r_w, GEAR.u_fd, GEAR.K, GEAR.u_lock)
            f, ub = _demand(rng, r_z, mu), float(rng.choice(U))
            if rng.random() < 0.3:                       # a hair below the traction limit
                f = (Tf_max * a_f + Tr_max * a_r) * rng.choice([1, -1]) * (1 - 10 ** -rng.uniform(1, 12))
            x0 = rng.choice([f / (a_f + a_r), rng.uniform(-1.5, 1.5) * Tf_max, math.nan, math.inf])
            one(r_z, mu, k, r_w, f, ub, x0, iterations)
    for case in RARE_SPLITS:
        one(*case, qs.QS_NEWTON)
    assert not cover.missed(), cover.missed()
    assert all(seen[b] > 0 for b in ("known", "recomputed", "at the edge", "inside")), seen


def _branches(args, f, ub, iterations, sh, out):
    """Which of _qs_candidate's branches a candidate took (from the Python law's numbers)."""
    r_z = args[0]
    Tr = (f - out[5] * sh[1]) / sh[0 + 1]
    fits = abs(out[5]) < sh[2] and abs(Tr) < sh[3]
    passive = ub <= GEAR.u_lock + 1e-12 or out[5] >= -1e-9
    b = []
    if out[0]:
        b.append("feasible")
    elif not fits:
        b.append("beyond traction")
    elif not passive:
        b.append("brake would drive the ring")
    else:
        b.append("no kinematic link")
    if out[0] and out[4] == 0.0:
        b.append("brake loss saturated at 0")
    if np.any(r_z <= 0.01):
        b.append("zero load")
    return b


@pytest.mark.parametrize("iterations", [qs.QS_NEWTON, qs.ITERATIONS])
def test_a_candidate_matches_in_every_branch(lib, iterations):
    """Feasible; infeasible beyond traction, where a passive brake would have to drive the
    ring, or where the split found no kinematic link; the brake loss saturated at zero; an
    unloaded wheel's WMI: (feasible, min WMI, eta_vmp, slip and brake loss, T_f) as the law's."""
    rng = np.random.default_rng(35 + iterations)
    c, sh = Cand(), Shared()
    seen = Counter()
    cover = Lines(qs._qs_candidate)
    for _ in range(4000):
        r_z, mu, k, r_w = _wheels(rng)
        args = [np.ascontiguousarray(a) for a in (r_z, mu, k, r_w)]
        ptrs = [_p(a) for a in args]
        shared = qs._qs_setup(*args, GEAR.u_fd, GEAR.K, GEAR.u_lock)
        lib.hm_qs_setup(*ptrs, GEAR.u_fd, GEAR.K, GEAR.u_lock, ctypes.byref(sh))
        f, ub = _demand(rng, r_z, mu), float(rng.choice(U))
        x0 = f / (shared[0] + shared[1]) * rng.uniform(0.5, 1.5)
        ref = qs._qs_candidate(*args, f, ub, GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations, *shared, x0)
        lib.hm_qs_candidate(*ptrs, f, ub, GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations, ctypes.byref(sh), x0,
                            ctypes.byref(c))
        assert bool(c.ok) == ref[0]
        close([c.wmin, c.eta, c.p_slip, c.p_brake, c.Tf], ref[1:])
        seen.update(_branches(args, f, ub, iterations, shared, ref))
        assert cover(*args, f, ub, GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations, *shared, x0) == ref
    assert not cover.missed(), cover.missed()
    assert set(seen) == {"feasible", "beyond traction", "brake would drive the ring", "no kinematic link",
                         "brake loss saturated at 0", "zero load"}, seen


def test_newtons_first_guess_matches(lib):
    rng = np.random.default_rng(37)
    for _ in range(3000):
        u = np.ascontiguousarray(np.sort(rng.choice(U, 5)))          # repeated ratios among them
        b = int(rng.integers(5))
        x1, x2 = rng.uniform(-3000, 3000, 2)
        assert lib.hm_qs_guess(_p(u), b, x1, x2) == qs._qs_guess(u, b, x1, x2)


@pytest.mark.parametrize("iterations", [qs.QS_NEWTON, qs.ITERATIONS])
def test_the_batch_of_candidates_matches(lib, iterations):
    rng = np.random.default_rng(38 + iterations)
    n = len(U)
    feas = (I * n)()
    outs = [np.empty(n) for _ in range(4)]
    nfeas = Counter()
    for _ in range(600):
        r_z, mu, k, r_w = _wheels(rng)
        args = [np.ascontiguousarray(a) for a in (r_z, mu, k, r_w)]
        f = _demand(rng, r_z, mu)
        ref = qs.qs_heptu_batch(*args, f, U, GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations)
        lib.hm_qs_heptu_batch(*[_p(a) for a in args], f, n, _p(U), GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations,
                              feas, *[o.ctypes.data_as(pp) for o in outs])
        assert list(feas) == [int(x) for x in ref[0]]
        for got, want in zip(outs, ref[1:]):
            close(got, want)
        nfeas["none" if not ref[0].any() else ("all" if ref[0].all() else "some")] += 1
    assert set(nfeas) == {"none", "all", "some"}, nfeas


# ---------------------------------------------------------------- the rule among the candidates
def _choice_case(rng, n):
    feas = rng.random(n) < rng.choice([0.0, 0.3, 1.0])
    wmin = rng.choice([rng.uniform(-0.2, 1.0, n), np.round(rng.uniform(0, 1, n), 1)])     # ties
    eta = rng.choice([rng.uniform(0.7, 1.0, n), np.round(rng.uniform(0.7, 1.0, n), 1)])
    ps, pb = rng.uniform(0, 500, n), rng.uniform(0, 200, n)
    for a in (wmin, eta, ps):
        a[rng.random(n) < 0.05] = math.nan
    return (np.ascontiguousarray(feas), np.ascontiguousarray(wmin), np.ascontiguousarray(eta),
            np.ascontiguousarray(ps), np.ascontiguousarray(pb))


def test_the_choice_among_candidates_is_the_same_candidate(lib):
    """choice_step over the candidates and choose_among: the same index, ties and NaN as
    numpy's argmax/argmin take them; none feasible gives u = 1, none keeping the margin the
    largest smallest WMI."""
    rng = np.random.default_rng(39)
    n = len(U)
    ch = Choice()
    seen = Counter()
    cover = [Lines(qs.choice_step), Lines(qs.choice_of)]
    for _ in range(1500):
        feas, wmin, eta, ps, pb = _choice_case(rng, n)
        power, bw, margin = bool(rng.integers(2)), float(rng.choice([0.0, 1.0, rng.uniform(0, 3)])), \
            float(rng.choice([0.0, 0.3, rng.uniform(0, 0.9)]))
        ref = qs.choose_among(U, feas, wmin, eta, ps, pb, power, bw, margin)
        fi = np.ascontiguousarray(feas, dtype=np.intc)
        got = lib.hm_choose_among(n, _p(U), fi.ctypes.data_as(pi), _p(wmin), _p(eta), _p(ps), _p(pb), power, bw,
                                  margin)
        assert got == ref
        state = (False, -1, 0.0, -1, 0.0)
        lib.hm_choice_init(ctypes.byref(ch))
        for b in range(n):
            new = qs.choice_step(b, feas[b], wmin[b], eta[b], ps[b], pb[b], power, bw, margin, *state)
            py = cover[0](b, bool(feas[b]), float(wmin[b]), float(eta[b]), float(ps[b]), float(pb[b]), power, bw,
                          margin, *state)
            assert py[0] == new[0] and py[1] == new[1] and py[3] == new[3]
            state = new
            lib.hm_choice_step(b, int(feas[b]), wmin[b], eta[b], ps[b], pb[b], power, bw, margin, ctypes.byref(ch))
            assert (bool(ch.any_feas), ch.i_wmi, ch.i_ok) == (state[0], state[1], state[3])
            close([ch.best_wmi, ch.best], [state[2], state[4]])
        assert lib.hm_choice_of(_p(U), ctypes.byref(ch)) == qs.choice_of(U, state[0], state[1], state[3]) == ref
        assert cover[1](U, state[0], state[1], state[3]) == ref
        seen["none feasible" if not state[0] else ("none keeps the margin" if state[3] < 0 else
                                                   ("least loss" if power else "largest eta"))] += 1
    assert set(seen) == {"none feasible", "none keeps the margin", "least loss", "largest eta"}, seen
    for c in cover:
        assert not c.missed(), c.missed()


# the Python law runs uncompiled since the kernel's removal: its 32-iteration case (the numpy
# solve's count; the plugin's instants run QS_NEWTON) takes ~28 s, so it is in the full suite only
@pytest.mark.parametrize("iterations", [qs.QS_NEWTON, pytest.param(qs.ITERATIONS, marks=pytest.mark.slow)])
def test_the_quasi_static_choice_is_the_same_ratio(lib, iterations):
    """qs_choose on random wheels and demands (both objectives, with and without a WMI
    margin): the same candidate, in every outcome of the rule."""
    rng = np.random.default_rng(40 + iterations)
    n = len(U)
    seen = Counter()
    for _ in range(1500):
        r_z, mu, k, r_w = _wheels(rng)
        args = [np.ascontiguousarray(a) for a in (r_z, mu, k, r_w)]
        f = _demand(rng, r_z, mu)
        power, bw, margin = bool(rng.integers(2)), float(rng.choice([0.0, 1.0, rng.uniform(0, 3)])), \
            float(rng.choice([0.0, 0.3, rng.uniform(0, 0.9)]))
        ref = qs.qs_choose(*args, f, U, GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations, power, bw, margin)
        got = lib.hm_qs_choose(*[_p(a) for a in args], f, n, _p(U), GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations,
                               power, bw, margin)
        assert got == ref
        feas, wmin, _, _, _ = qs.qs_heptu_batch(*args, f, U, GEAR.u_fd, GEAR.K, GEAR.u_lock, iterations)
        seen["none feasible" if not feas.any() else
             ("none keeps the margin" if not np.any(feas & (wmin >= margin)) else "best")] += 1
        seen["u = 1" if got == 1.0 else "u != 1"] += 1
    assert set(seen) == {"none feasible", "none keeps the margin", "best", "u = 1", "u != 1"}, seen


# ---------------------------------------------------------------- the adaptive controller's estimator
def test_the_estimator_matches(lib):
    """One EKF/RLS step of the four wheels: updated (|s| >= s_min on a loaded wheel) or left
    alone (small slip, NaN slip, R_z <= 500 N), the estimates clipped to their bounds."""
    rng = np.random.default_rng(42)
    seen = Counter()
    cover = Lines(estimate_step)
    for _ in range(6000):
        th = np.ascontiguousarray(np.ravel(np.column_stack([rng.uniform(0.05, 1.5, 4), rng.uniform(1.0, 60.0, 4)])))
        cov = np.zeros(16)
        for n in range(4):
            a = rng.normal(size=(2, 2)) * [[0.3], [5.0]]
            cov[4 * n:4 * n + 4] = (a @ a.T + np.diag([1e-3, 1e-1])).ravel()
        slip = rng.choice([rng.uniform(-0.5, 0.5), rng.uniform(-0.01, 0.01), 0.0, math.nan], 4)
        r_z = rng.choice([rng.uniform(500, 8000), rng.uniform(0, 500), 500.0], 4, p=[0.8, 0.1, 0.1])
        f_x = rng.uniform(-1.5, 1.5, 4) * r_z
        lam, s_min, noise2 = rng.uniform(0.98, 1.0), 0.01, rng.uniform(1.0, 1e4)
        th_c, cov_c, th_py, cov_py = th.copy(), cov.copy(), th.copy(), cov.copy()
        estimate_step(th, cov, slip, f_x, r_z, lam, s_min, noise2)
        cover(th_py, cov_py, slip, f_x, r_z, lam, s_min, noise2)
        assert np.array_equal(th_py, th) and np.array_equal(cov_py, cov)
        lib.hm_ka_estimate(_p(th_c), _p(cov_c), _p(slip), _p(f_x), _p(r_z), lam, s_min, noise2)
        close(th_c, th)
        close(cov_c, cov)
        for n in range(4):
            upd = abs(slip[n]) >= s_min and r_z[n] > 500.0
            seen["updated" if upd else "left alone"] += 1
            if upd and th[2 * n] in (0.05, 1.5):
                seen["mu at its bound"] += 1
            if upd and th[2 * n + 1] in (1.0, 60.0):
                seen["k at its bound"] += 1
    assert set(seen) == {"updated", "left alone", "mu at its bound", "k at its bound"}, seen
    assert not cover.missed(), cover.missed()


# ---------------------------------------------------------------- the control instant
def _c_instant(K, P, S, O, maps):
    """A run's named arrays (engine/kstate: P, S, O) and maps as hm_ctrl_instant's structs (the
    same numbers)."""
    n = int(P[K.P_NCAND])
    p = CtrlParams(kind=P[K.P_KCTRL], soil=P[K.P_SOIL], ctrl_dt=P[K.P_CTRL_DT], qs_tau=P[K.P_QS_TAU],
                   r_w=(D * 4)(*P[K.P_RW:K.P_RW + 4]), u_fd=P[K.P_UFD], K=P[K.P_K], u_lock=P[K.P_ULOCK],
                   u_max=P[K.P_UMAX], qs_iter=P[K.P_QS_ITER], qs_power=P[K.P_QS_POWER], qs_bw=P[K.P_QS_BW],
                   qs_margin=P[K.P_QS_MARGIN], ka_lam=P[K.P_KA_LAM], ka_smin=P[K.P_KA_SMIN],
                   ka_noise2=P[K.P_KA_NOISE2], n_cand=P[K.P_NCAND])
    p.u[:n] = P[K.P_CAND:K.P_CAND + n]
    g = Grid(x0=P[K.P_TX0], dx=P[K.P_TDX], y0=P[K.P_TY0], dy=P[K.P_TDY], nx=int(P[K.P_TNX]), ny=int(P[K.P_TNY]),
             maps=maps.ctypes.data_as(pp))
    x = CtrlInput(slip=(D * 4)(*S[K.S_SLIP:K.S_SLIP + 4]), f_x=(D * 4)(*O[K.O_FX:K.O_FX + 4]),
                  r_z=(D * 4)(*O[K.O_RZ:K.O_RZ + 4]), mu=(D * 4)(*O[K.O_MU:K.O_MU + 4]),
                  k=(D * 4)(*O[K.O_K:K.O_K + 4]), wpos=(D * 12)(*O[K.O_WPOS:K.O_WPOS + 12]), f_demand=S[K.S_FDEM])
    s = CtrlState(theta=(D * 8)(*S[K.S_THETA:K.S_THETA + 8]), cov=(D * 16)(*S[K.S_PCOV:K.S_PCOV + 16]),
                  demand=S[K.S_DEMAND], demand_set=S[K.S_DSET], u_last=S[K.S_ULAST], u_cmd=S[K.S_UCMD])
    return p, g, x, s


def _ctrl_instant(P, S, O, maps):
    """A control instant of the optimized (terrain oracle) or adaptive (estimates) HE-PTU
    controller, composed of the Python laws as the controllers' ``update`` composes them
    (controllers/optimizing.py, controllers/adaptive.py), on a run's named arrays (kstate), in
    place on S: the adaptive estimator's step (estimate_step), the wheels' mu_px and k (the
    maps at the wheel centres, physics.terrain.sample_point; on Bekker-Wong soil the law's at
    the wheel, an unloaded wheel's 0 read as mu_px 0.5, k 1: its weight is 1 N), the loads
    below 1 N at 1 N, the demand's low-pass filter, the quasi-static choice among the
    candidates (physics.quasistatic.qs_choose; u = 1 without load), u_cmd clipped to
    [u_lock, u_max]."""
    from hemob_mj.engine import kstate as K
    from hemob_mj.physics.terrain import sample_point
    kc = P[K.P_KCTRL]
    if kc == K.KCTRL_ADAPTIVE:
        estimate_step(S[K.S_THETA:K.S_THETA + 8], S[K.S_PCOV:K.S_PCOV + 16], S[K.S_SLIP:K.S_SLIP + 4],
                      O[K.O_FX:K.O_FX + 4], O[K.O_RZ:K.O_RZ + 4], P[K.P_KA_LAM], P[K.P_KA_SMIN], P[K.P_KA_NOISE2])
    wt, smp = np.empty((4, 3)), np.empty(6)
    for i in range(4):
        if kc == K.KCTRL_OPTIMIZED and P[K.P_SOIL] != 0.0:
            wt[i, 1] = O[K.O_MU + i] if O[K.O_MU + i] > 0.0 else 0.5
            wt[i, 2] = O[K.O_K + i] if O[K.O_K + i] > 0.0 else 1.0
        elif kc == K.KCTRL_OPTIMIZED:
            sample_point(maps, O[K.O_WPOS + 3 * i], O[K.O_WPOS + 3 * i + 1], P[K.P_TX0], P[K.P_TDX],
                         int(P[K.P_TNX]), P[K.P_TY0], P[K.P_TDY], int(P[K.P_TNY]), smp)
            wt[i, 1], wt[i, 2] = smp[3], smp[4]
        else:
            wt[i, 1], wt[i, 2] = S[K.S_THETA + 2 * i], S[K.S_THETA + 2 * i + 1]
        rz = O[K.O_RZ + i]
        wt[i, 0] = rz if (rz >= 1.0 or math.isnan(rz)) else 1.0
    f = S[K.S_FDEM]
    a = min(1.0, P[K.P_CTRL_DT] / P[K.P_QS_TAU])
    S[K.S_DEMAND] = f if S[K.S_DSET] == 0.0 else S[K.S_DEMAND] + a * (f - S[K.S_DEMAND])
    S[K.S_DSET] = 1.0
    if sum(O[K.O_RZ + i] for i in range(4)) <= 0:
        u = 1.0
    else:
        n = int(P[K.P_NCAND])
        u = qs.qs_choose(wt[:, 0].copy(), wt[:, 1].copy(), wt[:, 2].copy(), P[K.P_RW:K.P_RW + 4].copy(), S[K.S_DEMAND],
                         P[K.P_CAND:K.P_CAND + n].copy(), P[K.P_UFD], P[K.P_K], P[K.P_ULOCK], int(P[K.P_QS_ITER]),
                         P[K.P_QS_POWER] != 0.0, P[K.P_QS_BW], P[K.P_QS_MARGIN])
        S[K.S_ULAST] = u
    S[K.S_UCMD] = min(max(u, P[K.P_ULOCK]), P[K.P_UMAX])


def _both_instants(lib, K, P, S, O, maps, cover):
    """The Python composition (_ctrl_instant, traced by ``cover``) on copies of (P, S, O,
    maps) and hm_ctrl_instant on the same numbers: the state each leaves (S after the
    Python's, and the C struct after the plugin's) compared. Returns the Python's S after it."""
    maps = np.ascontiguousarray(maps, dtype=float)
    p, g, x, s = _c_instant(K, P, S, O, maps)
    Sk = S.copy()
    cover(P.copy(), Sk, O.copy(), maps.copy())
    nxt = CtrlState()
    u = lib.hm_ctrl_instant(ctypes.byref(p), ctypes.byref(g), ctypes.byref(x), ctypes.byref(s), ctypes.byref(nxt))
    assert u == nxt.u_cmd == Sk[K.S_UCMD] or math.isnan(Sk[K.S_UCMD]) and math.isnan(u) and math.isnan(nxt.u_cmd)
    close([nxt.u_last], [Sk[K.S_ULAST]])                     # the same candidate (or NaN alike)
    assert nxt.demand_set == Sk[K.S_DSET]
    close([nxt.demand], [Sk[K.S_DEMAND]])
    close(list(nxt.theta), Sk[K.S_THETA:K.S_THETA + 8])
    close(list(nxt.cov), Sk[K.S_PCOV:K.S_PCOV + 16])
    # in place (next = st) as well
    lib.hm_ctrl_instant(ctypes.byref(p), ctypes.byref(g), ctypes.byref(x), ctypes.byref(s), ctypes.byref(s))
    assert bytes(s) == bytes(nxt)
    return Sk


def test_the_control_instant_matches_on_random_states(lib):
    """hm_ctrl_instant against the instant the Python laws compose (_ctrl_instant) on random
    states: the oracle's mu_px, k from the maps (optimized), from the law at the wheel on
    soil (an unloaded wheel's 0 replaced), the adaptive estimates; loads below 1 N clamped, no
    load at all (u = 1), the demand filter's first instant and the later ones, the clip of u
    to [u_lock, u_max]; every line of the composition run."""
    from hemob_mj.engine import kstate
    K = kstate
    rng = np.random.default_rng(43)
    cover = Lines(_ctrl_instant)
    nx, ny = 41, 13
    maps = np.ascontiguousarray(np.stack([rng.normal(0, 0.05, ny * nx), rng.uniform(0.1, 1.0, ny * nx),
                                          rng.uniform(2, 20, ny * nx), rng.uniform(0.01, 0.1, ny * nx)]))
    seen = Counter()
    for _ in range(800):
        P = kstate.PARAMS.zeros(len(U))
        p = kstate.PARAMS.view(P)
        kind = int(rng.choice([K.KCTRL_OPTIMIZED, K.KCTRL_ADAPTIVE]))
        p.kctrl, p.soil = kind, float(rng.integers(2))
        p.ctrl_dt, p.qs_tau = V.sim.control_period, rng.choice([0.2, 0.01])
        p.rw, p.ufd, p.k, p.ulock = V.rolling_radius * rng.uniform(0.97, 1.03, 4), GEAR.u_fd, GEAR.K, GEAR.u_lock
        p.umax = rng.choice([V.driveline.u_max, 1.05])               # a clip below the largest candidate
        p.qs_iter = rng.choice([qs.QS_NEWTON, qs.ITERATIONS])
        p.qs_power, p.qs_bw, p.qs_margin = float(rng.integers(2)), rng.choice([0.0, 1.0]), rng.choice([0.0, 0.3])
        p.ka_lam, p.ka_smin, p.ka_noise2 = 0.995, 0.01, 2500.0
        p.tx0, p.tdx, p.tnx, p.ty0, p.tdy, p.tny = -2.0, 0.5, nx, -3.0, 0.5, ny
        p.ncand = len(U)
        P[K.P_CAND:] = U
        S, O = kstate.STATE.zeros(), kstate.OUTPUTS.zeros()
        s, o = kstate.STATE.view(S), kstate.OUTPUTS.view(O)
        r_z, mu, k, _ = _wheels(rng)
        if rng.random() < 0.1:
            r_z[:] = rng.choice([0.0, -1.0, 0.5])                    # no load at all
        elif rng.random() < 0.2:
            r_z[rng.integers(4)] = rng.uniform(-10, 1)               # a wheel below 1 N
        elif rng.random() < 0.03:
            r_z[rng.integers(4)] = math.nan                          # a non-finite load (the run then stops)
        o.rz, o.mu, o.k = r_z, mu, k
        if rng.random() < 0.2:
            o.mu[rng.integers(4)], o.k[rng.integers(4)] = 0.0, 0.0    # an unloaded wheel on soil
        o.fx = rng.uniform(-1, 1, 4) * mu * r_z
        o.wpos = np.ravel(np.column_stack([rng.uniform(-4, 22, 4), rng.uniform(-4, 4, 4), np.zeros(4)]))
        s.slip = rng.uniform(-0.3, 0.3, 4)
        s.theta = np.ravel(np.column_stack([rng.uniform(0.05, 1.5, 4), rng.uniform(1, 60, 4)]))
        s.pcov = np.tile([0.1, 0.0, 0.0, 25.0], 4)
        s.fdem = _demand(rng, np.maximum(r_z, 1.0), mu)
        s.dset, s.demand, s.ulast, s.ucmd = float(rng.integers(2)), rng.uniform(-5e3, 5e3), 1.0, 1.0
        Sk = _both_instants(lib, K, P, S, O, maps, cover)
        seen["adaptive" if kind == K.KCTRL_ADAPTIVE else ("soil oracle" if p.soil else "maps oracle")] += 1
        seen["no load" if np.sum(r_z) <= 0 else "loaded"] += 1
        if np.any(r_z < 1.0) and np.sum(r_z) > 0:
            seen["a wheel clamped to 1 N"] += 1
        if np.any(np.isnan(r_z)):
            seen["a NaN load"] += 1
        seen["first instant" if s.dset == 0 else "filtered"] += 1
        u = Sk[K.S_UCMD]
        seen["clipped at u_max" if u == p.umax and Sk[K.S_ULAST] > p.umax else "within"] += 1
    assert set(seen) == {"adaptive", "soil oracle", "maps oracle", "no load", "loaded", "a wheel clamped to 1 N",
                         "a NaN load", "first instant", "filtered", "clipped at u_max", "within"}, seen
    assert not cover.missed(), cover.missed()


def test_more_candidates_than_the_plugin_holds_are_refused(lib):
    """hm_ctrl_instant given more candidate ratios than its struct holds: u NaN (the run then
    stops), the controller's state left as it was."""
    from hemob_mj.engine import kstate
    K = kstate
    P = kstate.PARAMS.zeros(len(U))
    P[K.P_NCAND], P[K.P_KCTRL] = len(U), K.KCTRL_ADAPTIVE
    p, g, x, s = _c_instant(K, P, kstate.STATE.zeros(), kstate.OUTPUTS.zeros(), np.zeros((4, 4)))
    p.n_cand = HM_MAX_CAND + 1
    s.demand = 7.0
    nxt = CtrlState()
    assert math.isnan(lib.hm_ctrl_instant(ctypes.byref(p), ctypes.byref(g), ctypes.byref(x), ctypes.byref(s),
                                          ctypes.byref(nxt)))
    assert bytes(nxt) == bytes(s)                                 # the state left as it was


# ---------------------------------------------------------------- the instant inside a plugin run
REAL = {"rough": {"name": "rough", "base": "soil", "length": 400.0},
        "bekker-wong": {"name": "sand", "base": "soil", "length": 400.0,
                        "soil": {"law": "bekker-wong", "preset": "lete-sand"}}}
# the controller's state in plugin_state and kstate's S fields of the same quantity
CTRL_STATE = {"theta": "S_THETA", "pcov": "S_PCOV", "demand": "S_DEMAND", "dset": "S_DSET", "ulast": "S_ULAST",
              "ucmd": "S_UCMD"}


@pytest.mark.parametrize("terrain", list(REAL))
@pytest.mark.parametrize("driveline", ["optimized", "adaptive"])
def test_the_control_instant_of_a_plugin_run_is_the_python_laws(driveline, terrain):
    """hemob's own run of the driveline (the plugin runs its control instants itself) 2 s in,
    then at 40 control instants: what the plugin's instant reads (plugin_state before the
    instant's step: the slips, what the step before measured, F_x, R_z, mu_px, k and the wheel
    centres, the controller's state; the force demand its driver computes first) handed to
    the Python laws' composition (_ctrl_instant, the maps the plugin's: hemob_maps) gives the
    state the plugin's instant left, bit for bit: estimates, covariances, filtered demand,
    choice and command."""
    import mujoco

    from hemob_mj.engine import kstate as K
    from hemob_mj.engine.sim import Protocol, Simulation
    from hemob_mj.physics.terrain import Terrain, scenario_from_dict
    layout = plugin.layout("state")

    def get(ps, name):
        o, n = layout[name]
        return ps[o:o + n].copy()
    T = Terrain(scenario_from_dict(REAL[terrain]), track=V.geometry.track)
    sim = Simulation(V, T, driveline, Protocol("speed", 8.0))
    assert sim.engine == "plugin" and sim.instants_compiled
    assert sim._kP[K.P_KCTRL] == (K.KCTRL_OPTIMIZED if driveline == "optimized" else K.KCTRL_ADAPTIVE)
    assert (sim._kP[K.P_SOIL] != 0.0) == (terrain == "bekker-wong")
    m, d = sim.model, sim.data
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "hemob_maps")
    maps = m.numeric_data[m.numeric_adr[i]:m.numeric_adr[i] + m.numeric_size[i]].reshape(-1, T.nx * T.ny)
    cs = sim.control_steps
    sim.run_steps(cs * round(2.0 / (sim.dt * cs)))          # 2 s in
    us = set()
    for _ in range(40):
        assert sim.step_count % cs == 0                       # the next step opens with a control instant
        ps0, P = d.plugin_state.copy(), sim._kP.copy()
        sim.run_steps(1)                                      # the plugin's own instant, and its step
        S, O = K.STATE.zeros(), K.OUTPUTS.zeros()
        S[K.S_SLIP:K.S_SLIP + 4] = get(ps0, "slip")
        for name, k in CTRL_STATE.items():
            x = get(ps0, name)
            S[getattr(K, k):getattr(K, k) + x.size] = x
        S[K.S_FDEM] = get(d.plugin_state, "f_demand")[0]     # the instant's driver ran first
        for name, k in (("m_fx", "O_FX"), ("m_rz", "O_RZ"), ("m_mu", "O_MU"), ("m_k", "O_K")):
            O[getattr(K, k):getattr(K, k) + 4] = get(ps0, name)
        O[K.O_WPOS:K.O_WPOS + 12] = np.c_[get(ps0, "m_wpos").reshape(4, 2), np.zeros(4)].ravel()
        _ctrl_instant(P, S, O, maps)
        for name, k in CTRL_STATE.items():
            x = get(d.plugin_state, name)
            assert np.array_equal(x, S[getattr(K, k):getattr(K, k) + x.size]), (name, d.time)
        us.add(float(get(d.plugin_state, "ucmd")[0]))
        sim.run_steps(3 * cs - 1)                             # 3 control periods between samples
    print(driveline, terrain, "commands:", sorted(us))
    assert len(us) > 1 and d.time > 4.0
