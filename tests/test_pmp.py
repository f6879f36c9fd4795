"""The physics kernel (mintex/pmp.py): hand-computed values, quadrature accuracy, and numpy,
torch and CasADi (and Gekko's expressions) giving the same numbers."""

import math

import casadi
import numpy as np
import pytest
import torch
from scipy.integrate import quad

from mintex.physics import pmp
from mintex.problem import threat
from mintex.problem.presets import paper_problem
from mintex.problem.spec import RBF, Field, Problem

WS = ((-15.0, 15.0), (-15.0, 15.0))
PEAK = Problem(WS, 10.0, 0.5, Field("static", (RBF(1.0, (1.0, -2.0), ((0.3, 0.1), (0.1, 0.2))),), 1.0, 5.0),
               (-8.0, 0.0), (8.0, 0.0))


def test_right_hand_sides_match_hand_computed_values():
    lam, v, c, c1, c2, psi = 0.5, 10.0, 2.0, 0.3, -0.4, math.pi / 3
    x1d, x2d = pmp.velocity(v, psi)
    assert (x1d, x2d) == pytest.approx((5.0, 5.0 * math.sqrt(3.0)), rel=1e-15)
    turn = v * (0.5 * -0.4 - math.sqrt(3.0) / 2 * 0.3) / 2.5  # v (cos psi c2 - sin psi c1) / (lam + c)
    assert pmp.heading_rate(lam, v, c, c1, c2, psi) == pytest.approx(turn, rel=1e-15)
    assert pmp.heading_system(lam, v, c, c1, c2, psi) == pytest.approx((x1d, x2d, turn, 2.5), rel=1e-15)
    # p = (3, 4): |p| = 5, x' = -v p / |p| = (-6, -8), p' = -grad c, H = lam + c - v |p|
    assert pmp.costate_system(lam, v, c, c1, c2, 3.0, 4.0) == pytest.approx((-6.0, -8.0, -0.3, 0.4, 2.5))
    assert pmp.costate_hamiltonian(lam, v, c, 3.0, 4.0) == pytest.approx(2.5 - 50.0)
    p1, p2 = pmp.analytic_costate(lam, v, c, psi, hd=0.5)  # -(0.5 + 2 - 0.5)/10 (cos, sin)
    assert (p1, p2) == pytest.approx((-0.1, -0.1 * math.sqrt(3.0)), rel=1e-15)


def test_hamiltonian_rate_matches_hand_computed_value_and_finite_differences():
    kw = dict(speed=10.0, tf=2.0, c1=0.3, c2=-0.4, ct=0.7, dx1=4.0, dx2=-3.0, p1=-0.2, p2=0.1,
              dp1=0.05, dp2=-0.02, dpsi=1.5, u1=0.6, u2=0.8)
    hand = 0.3 * 4 + 0.4 * 3 + 2 * 0.7 + 10 * (0.05 * 0.6 - 0.02 * 0.8 + (0.2 * 0.8 + 0.1 * 0.6) * 1.5)
    assert pmp.hamiltonian_rate(**kw) == pytest.approx(hand, rel=1e-14)
    # along a smooth trajectory of a time-varying field: dH/dtau of H = lam + c + v p . u
    prob = paper_problem("paper-time-varying")
    tf, h = 3.0, 1e-5

    def state(tau):
        x = np.array([-8.0 + 16 * tau, 3 * np.sin(2 * tau)])
        psi, p = 0.4 + np.sin(3 * tau), np.array([-0.5 + 0.1 * tau, 0.2 * np.cos(tau)])
        return x, psi, p

    def ham(tau):
        x, psi, p = state(tau)
        c = threat.value(prob.field, x[0], x[1], tau * tf)
        return prob.lam + c + prob.speed * (p[0] * np.cos(psi) + p[1] * np.sin(psi))

    tau = 0.37
    x, psi, p = state(tau)
    d = [(a - b) / (2 * h) for a, b in zip(state(tau + h), state(tau - h))]
    c1, c2 = threat.gradient(prob.field, x[0], x[1], tau * tf)
    ct = threat.time_derivative(prob.field, x[0], x[1], tau * tf)
    got = pmp.hamiltonian_rate(speed=prob.speed, tf=tf, c1=c1, c2=c2, ct=ct, dx1=d[0][0], dx2=d[0][1],
                               p1=p[0], p2=p[1], dp1=d[2][0], dp2=d[2][1], dpsi=d[1],
                               u1=np.cos(psi), u2=np.sin(psi))
    assert got == pytest.approx((ham(tau + h) - ham(tau - h)) / (2 * h), rel=1e-7)


def test_interval_rule_is_exact_for_degree_nine_and_checks_its_point_count():
    a, b = np.array([0.0, 1.0, -2.5]), np.array([1.0, 3.0, 4.0])
    nodes, weights = pmp.interval_rule(a, b)
    assert nodes.shape == weights.shape == (3, pmp.GAUSS_POINTS)
    np.testing.assert_allclose((weights * nodes ** 9).sum(-1), (b ** 10 - a ** 10) / 10, rtol=1e-13)
    assert not pmp.gauss_legendre()[0].flags.writeable
    with pytest.raises(ValueError, match="n = 0"):
        pmp.gauss_legendre(0)


def test_segment_exposure_is_the_line_integral_along_the_straight_flight():
    p0, p1 = np.array([-6.0, 1.0]), np.array([5.0, -3.0])
    length = float(np.hypot(*(p1 - p0)))

    def integrand(s):  # J = int (lam + c) dt = int (lam + c) ds / v
        x = p0 + s / length * (p1 - p0)
        return PEAK.lam + float(threat.value(PEAK.field, x[0], x[1], 0.0))

    exact = quad(integrand, 0.0, length, epsabs=1e-13, epsrel=1e-13)[0] / PEAK.speed
    pts = np.linspace(0.0, 1.0, 41)[:, None] * (p1 - p0) + p0  # a polyline of 40 pieces
    assert pmp.segment_exposure(PEAK, pts[:-1], pts[1:]).sum() == pytest.approx(exact, rel=1e-12)
    uniform = Problem(WS, 2.0, 0.5, Field("static", (), 1.0, 5.0), (-6.0, -3.0), (7.0, 4.0))
    assert float(pmp.segment_exposure(uniform, p0, p1)) == pytest.approx(1.5 * length / 2.0, rel=1e-15)
    assert float(pmp.segment_exposure(uniform, p0, p0)) == 0.0
    # time-varying field: the times run t0 .. t0 + length / v along the segment
    tv = paper_problem("paper-time-varying")

    def integrand_tv(t):
        x = p0 + t * tv.speed / length * (p1 - p0)
        return tv.lam + float(threat.value(tv.field, x[0], x[1], 2.0 + t))

    exact_tv = quad(integrand_tv, 0.0, length / tv.speed, epsabs=1e-13, epsrel=1e-13)[0]
    tq = 2.0 + np.arange(40) * length / 40 / tv.speed
    assert pmp.segment_exposure(tv, pts[:-1], pts[1:], tq).sum() == pytest.approx(exact_tv, rel=1e-12)


def test_box_excess_and_excursion():
    x1 = np.array([0.0, 16.0, -15.5, 15.0, 14.99])
    x2 = np.array([0.0, 17.0, 3.0, -15.0, 0.0])
    e1, e2 = pmp.box_excess(WS, x1, x2)
    np.testing.assert_array_equal(e1, [0.0, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(e2, [0.0, 2.0, 0.0, 0.0, 0.0])
    m1, _ = pmp.box_excess(WS, x1, x2, margin=0.03)
    np.testing.assert_allclose(m1, [0.0, 1.03, 0.53, 0.03, 0.02], atol=1e-12)
    assert pmp.box_excursion(WS, x1, x2) == pytest.approx(math.sqrt(5.0), rel=1e-15)
    assert pmp.box_excursion(WS, x1[[0, 3]], x2[[0, 3]]) == 0.0
    assert np.isnan(pmp.box_excursion(WS, np.array([0.0, np.nan]), np.zeros(2)))


def _casadi_eval(fun, *columns):
    """Evaluate fun (scalar CasADi symbols -> tuple of expressions) on columns of numbers."""
    syms = [casadi.SX.sym(f"a{i}") for i in range(len(columns))]
    f = casadi.Function("f", syms, list(np.atleast_1d(fun(*syms))))
    out = f.map(len(columns[0]))(*columns)
    return [np.array(r).ravel() for r in (out if isinstance(out, (list, tuple)) else [out])]


def test_numpy_torch_and_casadi_agree():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(13, 64)) * 3
    x[3] = np.abs(x[3]) + 0.5  # lam + c > 0
    cases = {
        "heading_system": lambda c, c1, c2, psi, *_: pmp.heading_system(0.5, 10.0, c, c1, c2, psi),
        "heading_rate": lambda c, c1, c2, psi, *_: (pmp.heading_rate(0.5, 10.0, c, c1, c2, psi),),
        "costate_system": lambda c, c1, c2, psi, p1, p2, *_: pmp.costate_system(0.5, 10.0, c, c1, c2, p1, p2),
        "costate_hamiltonian": lambda c, c1, c2, psi, p1, p2, *_: (pmp.costate_hamiltonian(0.5, 10.0, c, p1, p2),),
        "analytic_costate": lambda c, c1, c2, psi, *_: pmp.analytic_costate(0.5, 10.0, c, psi, 0.2),
        "hamiltonian_rate": lambda c, c1, c2, psi, p1, p2, a, b, d, e, f, g, h: (pmp.hamiltonian_rate(
            speed=10.0, tf=2.5, c1=c1, c2=c2, ct=a, dx1=b, dx2=d, p1=p1, p2=p2, dp1=e, dp2=f, dpsi=g, u1=h,
            u2=psi),),
        "box_excess": lambda c, c1, *_: pmp.box_excess(((-1.0, 1.0), (-2.0, 2.0)), c, c1, 0.1),
    }
    cols = [x[3], *x[[0, 1, 2]], *x[4:]]  # c > 0 first
    for name, fun in cases.items():
        ref = [np.asarray(r) for r in fun(*cols)]
        tor = [r.numpy() for r in fun(*[torch.tensor(c) for c in cols])]
        cas = _casadi_eval(fun, *cols)
        for a, b, c in zip(ref, tor, cas):
            np.testing.assert_allclose(b, a, rtol=1e-14, atol=1e-14, err_msg=name)
            np.testing.assert_allclose(c, a, rtol=1e-14, atol=1e-14, err_msg=name)
    e = [torch.tensor(x[0]).reshape(4, 16), torch.tensor(x[1]).reshape(4, 16)]
    np.testing.assert_array_equal(pmp.box_excursion(((-1.0, 1.0), (-2.0, 2.0)), *e).numpy(),
                                  pmp.box_excursion(((-1.0, 1.0), (-2.0, 2.0)), *(v.numpy() for v in e)))


def test_field_level_right_hand_sides_use_the_threat():
    prob = paper_problem("paper-time-varying")
    x1, x2, psi, t = np.array([1.0, -3.0]), np.array([2.0, 4.0]), np.array([0.3, 2.0]), np.array([0.5, 1.5])
    c = threat.value(prob.field, x1, x2, t)
    c1, c2 = threat.gradient(prob.field, x1, x2, t)
    got = pmp.costate_rhs(prob, t, x1, x2, -np.cos(psi), -np.sin(psi))
    want = pmp.costate_system(prob.lam, prob.speed, c, c1, c2, -np.cos(psi), -np.sin(psi))
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(got[:2], pmp.velocity(prob.speed, psi), rtol=1e-15)  # psi = atan2(-p2, -p1)
    static = paper_problem("paper-static")
    c = threat.value(static.field, x1, x2, 0.0)
    c1, c2 = threat.gradient(static.field, x1, x2, 0.0)
    for a, b in zip(pmp.heading_rhs(static, x1, x2, psi), pmp.heading_system(static.lam, static.speed, c, c1,
                                                                              c2, psi)):
        np.testing.assert_array_equal(a, b)


def test_gekko_heading_expressions_are_the_kernel_formula():
    """On Gekko variables (time scaled by tf: speed tf v) the kernel writes the paper's equations."""
    import gekko  # noqa: E402 - a declared dependency: missing fails, never skips
    m = gekko.GEKKO(remote=False)
    try:
        m.time = np.linspace(0.0, 1.0, 3)
        psi, c, c1, c2 = m.Var(), m.Var(), m.Var(), m.Var()
        tf = m.FV(value=2.0)
        got = pmp.heading_system(0.5, tf * 10.0, c, c1, c2, psi)
        want = (tf * 10.0 * m.cos(psi), tf * 10.0 * m.sin(psi),
                tf * 10.0 * (m.cos(psi) * c2 - m.sin(psi) * c1) / (0.5 + c), 0.5 + c)
        assert [str(g) for g in got] == [str(w) for w in want]
    finally:
        m.cleanup()
