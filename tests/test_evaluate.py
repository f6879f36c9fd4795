"""The evaluator against known answers: straight lines, a hand-computed Gaussian integral,
exact PMP extremals (residuals ~ 0) and perturbed ones (residuals not ~ 0)."""

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp
from scipy.special import erf

from mintex.physics.evaluate import (
    evaluate,
    recover_costates,
    relative_gaps,
    trajectory_table,
)
from mintex.physics.residuals import desired_hamiltonian, residual_terms
from mintex.problem import threat
from mintex.problem.presets import paper_problem
from mintex.problem.spec import RBF, Field, Problem
from mintex.problem.trajectory import Trajectory
from mintex.run.io import write_trajectory_csv

WS = ((-15.0, 15.0), (-15.0, 15.0))


def straight(problem, n=60, with_costates=False):
    tf = problem.distance / problem.speed
    t = np.linspace(0, tf, n)
    x = problem.x0 + np.outer(t / tf, problem.xf - problem.x0)
    psi = np.full(n, np.arctan2(*(problem.xf - problem.x0)[::-1]))
    p = None
    if with_costates:
        c = problem.lam + problem.field.threat(x)
        p = -(c / problem.speed)[:, None] * np.column_stack([np.cos(psi), np.sin(psi)])
    return Trajectory(t, x, psi, p)


def test_uniform_field_straight_line_exact_cost():
    prob = Problem(WS, 10.0, 0.5, Field("static", (), 2.0, 5.0), (-10.0, -10.0), (10.0, 8.0))
    ev = evaluate(prob, straight(prob))
    exact = (0.5 + 2.0) * prob.distance / 10.0
    assert ev.cost == pytest.approx(exact, rel=1e-12)
    assert ev.cost_paper == pytest.approx(exact, rel=1e-12)
    assert ev.replay_cost == pytest.approx(exact, rel=1e-9)
    assert ev.terminal_miss < 1e-9 and ev.feasible
    assert max(ev.residuals.values()) < 1e-20
    assert ev.costate_source == "recovered"


def test_flown_cost_completes_a_short_path_and_cannot_undercut_the_straight_line():
    # Uniform field: every flyable path to the goal costs at least (lam + base) * distance / v.
    prob = Problem(WS, 10.0, 0.5, Field("static", (), 2.0, 5.0), (-10.0, -10.0), (10.0, 8.0))
    exact = 2.5 * prob.distance / 10.0
    assert evaluate(prob, straight(prob)).flown_cost == pytest.approx(exact, rel=1e-9)
    # A path that stops 0.03 m short (feasible within the miss tolerance) claims less than the
    # optimum on its own points; its flown cost adds the last 0.03 m back.
    short, f = straight(prob), 1 - 0.03 / prob.distance
    short = Trajectory(short.t * f, prob.x0 + (short.x - prob.x0) * f, short.psi)
    ev = evaluate(prob, short)
    assert ev.feasible and ev.terminal_miss == pytest.approx(0.03, rel=1e-6)
    assert ev.cost < exact * (1 - 1e-3)
    assert ev.flown_cost == pytest.approx(exact, rel=1e-9)
    # A path that flies faster than v between its samples (too short a tf for its points): its
    # own cost is below the optimum; the replay falls short and the flown cost is honest again.
    fast = straight(prob)
    fast = Trajectory(fast.t * 0.99, fast.x, fast.psi)
    ev = evaluate(prob, fast)
    assert ev.cost == pytest.approx(0.99 * exact, rel=1e-9)
    assert ev.flown_cost == pytest.approx(exact, rel=1e-9)
    assert ev.credited_cost == ev.flown_cost


def test_flown_cost_completion_uses_the_later_times_in_a_time_varying_field():
    # A straight path cut short: its replay ends at its last sample; the completion is the cost
    # of the rest of the line flown over [tf, tf + miss / v] (checked against scipy's quad).
    from scipy.integrate import quad

    prob = paper_problem("paper-time-varying")
    traj = straight(prob, n=200)
    cut = Trajectory(traj.t[:-20], traj.x[:-20], traj.psi[:-20])
    ev = evaluate(prob, cut)
    end, tf = cut.x[-1], cut.tf
    u = (prob.xf - end) / np.linalg.norm(prob.xf - end)
    gap = np.linalg.norm(prob.xf - end) / prob.speed

    def c(t):
        x = end + prob.speed * (t - tf) * u
        return prob.lam + float(threat.value(prob.field, x[0], x[1], t))

    expected = quad(c, tf, tf + gap, epsabs=1e-13)[0]
    assert ev.flown_cost - ev.replay_cost == pytest.approx(expected, rel=1e-7)
    assert expected > 0.0


def test_cost_of_known_trajectory_matches_hand_computation():
    # A line through one isotropic peak: J = tf*base + scale*a0*sigma*sqrt(2 pi)/v * erf(L/(sigma sqrt 2)).
    sigma, a0, L, v = 1.5, 1.2, 6.0, 4.0
    f = Field("static", (RBF(a0, (0.0, 0.0), ((1 / sigma**2, 0.0), (0.0, 1 / sigma**2))),), 1.0, 5.0)
    prob = Problem(WS, v, 0.0, f, (-L, 0.0), (L, 0.0))
    exact = 2 * L / v + 5.0 * a0 * sigma * np.sqrt(2 * np.pi) / v * erf(L / (sigma * np.sqrt(2)))
    ev = evaluate(prob, straight(prob, n=200))
    assert ev.cost == pytest.approx(exact, rel=1e-8)
    assert ev.replay_cost == pytest.approx(exact, rel=1e-8)
    # The paper's right Riemann sum is only first order: close, not exact.
    assert abs(ev.cost_paper - exact) / exact < 1e-2
    assert ev.cost_paper != pytest.approx(exact, rel=1e-8)


def static_extremal(problem, psi0, T, n=400):
    """Integrate the reduced heading ODE: an exact extremal ending wherever it ends."""
    f, v, lam = problem.field, problem.speed, problem.lam

    def rhs(t, y):
        g1, g2 = threat.gradient(f, y[0], y[1])
        c = lam + threat.value(f, y[0], y[1])
        return [v * np.cos(y[2]), v * np.sin(y[2]), v * (np.cos(y[2]) * g2 - np.sin(y[2]) * g1) / c]

    t = np.linspace(0, T, n)
    sol = solve_ivp(rhs, (0, T), [*problem.start, psi0], t_eval=t, method="DOP853", rtol=1e-12, atol=1e-12)
    return problem.with_endpoints(problem.start, sol.y[:2, -1]), Trajectory(t, sol.y[:2].T, sol.y[2])


def tv_extremal(problem, psif, T, n=400):
    """Integrate state + co-state backward from the goal with H(tf) = 0: an exact extremal."""
    f, v, lam = problem.field, problem.speed, problem.lam
    pf = -(lam + threat.value(f, *problem.goal, T)) / v * np.array([np.cos(psif), np.sin(psif)])

    def rhs(t, y):
        psi = np.arctan2(-y[3], -y[2])
        g1, g2 = threat.gradient(f, y[0], y[1], t)
        return [v * np.cos(psi), v * np.sin(psi), -g1, -g2]

    t = np.linspace(0, T, n)
    sol = solve_ivp(rhs, (T, 0), [*problem.goal, *pf], t_eval=t[::-1], method="DOP853",
                    rtol=1e-12, atol=1e-12)
    y = sol.y[:, ::-1]
    psi = np.unwrap(np.arctan2(-y[3], -y[2]))
    return problem.with_endpoints(y[:2, 0], problem.goal), Trajectory(t, y[:2].T, psi, y[2:].T)


@pytest.mark.parametrize("lam", [0.0, 0.7])
def test_residuals_of_exact_static_extremal_vanish(lam):
    prob = paper_problem("paper-static", start=(-10.0, -10.0), goal=(0.0, 0.0))
    prob = Problem(prob.workspace, prob.speed, lam, prob.field, prob.start, prob.goal)
    prob, traj = static_extremal(prob, 0.9, 2.0)
    ev = evaluate(prob, traj)
    assert max(ev.residuals.values()) < 1e-8, ev.residuals
    assert ev.terminal_miss < 1e-5  # the heading's PCHIP interpolant (no overshoot) is third order: 2.6 um here
    # A perturbed heading breaks the state dynamics and is caught by replay.
    tau = traj.t / traj.tf
    bad = Trajectory(traj.t, traj.x, traj.psi + 0.1 * np.sin(np.pi * tau))
    evb = evaluate(prob, bad)
    assert evb.residuals["L3"] + evb.residuals["L4"] > 1e-3
    assert evb.terminal_miss > 0.05 and not evb.feasible


def test_residuals_of_exact_time_varying_extremal_vanish():
    prob = paper_problem("paper-time-varying", start=(-10.0, -10.0), goal=(5.0, 2.0))
    prob, traj = tv_extremal(prob, 2.0, 1.8)
    ev = evaluate(prob, traj)
    # Spline-derivative error of 400 samples of a fast-varying field: ~1e-8, far below a perturbation.
    assert max(ev.residuals.values()) < 1e-6, ev.residuals
    assert ev.terminal_miss < 1e-5 and ev.costate_source == "solver"  # PCHIP heading: third order
    # Recovering the co-states from the path alone gives the same ones.
    p = recover_costates(prob, Trajectory(traj.t, traj.x, traj.psi), traj.t)
    np.testing.assert_allclose(p, traj.p, atol=1e-6)
    ev2 = evaluate(prob, Trajectory(traj.t, traj.x, traj.psi))
    assert max(ev2.residuals.values()) < 1e-6
    # Perturbed co-states violate the Hamiltonian and co-state conditions.
    bad = Trajectory(traj.t, traj.x, traj.psi, traj.p * 1.1)
    evb = evaluate(prob, bad)
    assert evb.residuals["L1"] > 1e-4 and evb.residuals["L5"] + evb.residuals["L6"] > 1e-6


def test_residual_terms_torch_equals_numpy():
    prob = paper_problem("paper-time-varying", start=(-10.0, -10.0), goal=(5.0, 2.0))
    rng = np.random.default_rng(1)
    n = 50
    arrays = {k: rng.normal(size=n) for k in
              ["x1", "x2", "psi", "p1", "p2", "dx1", "dx2", "dp1", "dp2", "dH", "c", "c1", "c2", "ct"]}
    common = dict(lam=0.1, speed=10.0, time_varying=True)
    tau = np.linspace(0, 1, n)
    a = residual_terms(tau=tau, tf=2.0, x0=np.zeros(2), xf=np.ones(2), **arrays, **common)
    b = residual_terms(tau=torch.tensor(tau), tf=torch.tensor([2.0]), **common,
                       x0=torch.zeros(2, dtype=torch.float64), xf=torch.ones(2, dtype=torch.float64),
                       **{k: torch.tensor(v) for k, v in arrays.items()})
    for k in a:
        assert float(b[k]) == pytest.approx(float(a[k]), rel=1e-12), k
    del prob


def test_desired_hamiltonian_backward_midpoint():
    tau = np.linspace(0, 1, 5)
    ct = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    hd = desired_hamiltonian(tau, ct, 2.0)
    # H_d(1) = 0; H_d(tau_3) = -2 * (4 + 5)/2 * 0.25
    assert hd[-1] == 0 and hd[3] == pytest.approx(-2 * 4.5 * 0.25)
    assert hd[0] == pytest.approx(-2 * np.trapezoid(ct, tau))


def test_relative_gaps():
    d = relative_gaps([2.0, 2.2, 1.5, np.nan], [True, True, False, False])
    np.testing.assert_allclose(d[:3], [0.0, 0.1, -0.25])
    assert np.isnan(d[3])
    assert np.all(np.isnan(relative_gaps([1.0], [False])))
    np.testing.assert_allclose(relative_gaps([2.0], [True], reference=1.0), [1.0])


def test_unusable_trajectories_are_not_scored():
    prob = paper_problem()
    assert not evaluate(prob, None).feasible
    bad = Trajectory([0.0, 1.0, 1.0], np.zeros((3, 2)), np.zeros(3))
    assert bad.check() and np.isnan(evaluate(prob, bad).cost)
    nan = Trajectory([0.0, 1.0], [[0, 0], [np.nan, 0]], [0, 0])
    assert "non-finite" in nan.check()


def test_trajectory_csv_has_the_analysis_columns(tmp_path):
    prob = paper_problem()
    traj = straight(prob)
    path = tmp_path / "traj.csv"
    write_trajectory_csv(path, prob, traj)
    header = path.read_text().splitlines()[0].split(",")
    for col in ["time", "x1", "x2", "psi", "p1", "p2", "hamiltonian", "control_constraint",
                "x0", "y0", "xf", "yf"]:
        assert col in header
    table = trajectory_table(prob, traj)
    np.testing.assert_allclose(table["hamiltonian"], 0, atol=1e-12)  # recovered p gives H = 0
    assert len(path.read_text().splitlines()) == traj.t.size + 1


def test_a_path_outside_the_workspace_is_infeasible():
    # Straight line hugging x2 = 14 but bulging to x2 = 16 (outside the [-15, 15] box).
    prob = Problem(WS, 10.0, 0.0, Field("static", (), 1.0, 5.0), (-10.0, 14.0), (10.0, 14.0))
    t = np.linspace(0, 1, 400)
    x = np.column_stack([-10 + 20 * t, 14 + 2 * np.sin(np.pi * t)])
    v = np.gradient(x, t, axis=0)
    tf = np.trapezoid(np.hypot(*v.T), t) / 10.0
    traj = Trajectory(t * tf, x, np.arctan2(v[:, 1], v[:, 0]))
    ev = evaluate(prob, traj)
    assert ev.workspace_excursion == pytest.approx(1.0, abs=1e-3)
    assert not ev.feasible
    assert evaluate(prob, straight(prob)).workspace_excursion == 0.0
