"""`ponn` (Pontryagin neural network, mintex/neural/ponn.py): the exact Jacobian, known answers, the
unconstrained mode and the options contract."""

import dataclasses

import numpy as np
import pytest

from mintex.physics.evaluate import score, wall_clearance
from mintex.problem import threat
from mintex.problem.presets import paper_problem
from mintex.problem.spec import RBF, Field, Problem
from mintex.run import solvers
from mintex.run.options import OptionError
from tests.known_problems import PEAK, UNIFORM


@pytest.fixture(scope="module")
def Ponn():
    """The solver class (registered by discovery as ``ponn``)."""
    from mintex.neural.ponn import PonnSolver

    assert solvers.get("ponn") is PonnSolver
    return PonnSolver


def shooting_cost(problem):
    out = solvers.get("shooting-scipy")(problem, None, {}).run(problem)
    assert out.status == "ok", out.message
    return score(problem, out).cost


def hamiltonian(problem, traj):
    c = problem.lam + problem.field.threat(traj.x, traj.t)
    return c + problem.speed * (traj.p[:, 0] * np.cos(traj.psi) + traj.p[:, 1] * np.sin(traj.psi))


@pytest.mark.parametrize("field", ["paper-static", "paper-time-varying"])
def test_threat_derivatives_and_jacobian_match_finite_differences(field):
    from mintex.neural import ponn_core as core

    pr = paper_problem(field)
    rng = np.random.default_rng(0)
    x1, x2, t = rng.uniform(-15, 15, 40), rng.uniform(-15, 15, 40), rng.uniform(0, 3, 40)
    c, grad, hess, ct, ctx, ctt = threat.second_derivatives(pr.field, x1, x2, t)
    assert np.allclose(c, threat.value(pr.field, x1, x2, t), rtol=0, atol=1e-12)
    assert np.allclose(grad, threat.gradient(pr.field, x1, x2, t), rtol=0, atol=1e-12)
    assert np.allclose(ct, threat.time_derivative(pr.field, x1, x2, t), rtol=0, atol=1e-12)
    h = 1e-6
    for k, (d1, d2) in enumerate([(h, 0.0), (0.0, h)]):
        up, dn = threat.gradient(pr.field, x1 + d1, x2 + d2, t), threat.gradient(pr.field, x1 - d1, x2 - d2, t)
        fd = [(u - d) / (2 * h) for u, d in zip(up, dn)]
        assert np.allclose(fd, [hess[k], hess[k + 1]], atol=1e-6)
    # The assembled Jacobian (element blocks) against central differences of the residual.
    for kind in ("chebyshev", "random"):
        res = core.PairResidual(pr, core.Basis(kind, 5, seed=1), [0.0, 0.3, 0.55, 1.0], 8, (1.0, 0.05, 1.0))
        theta = 0.3 * rng.normal(size=res.size)
        r, Jl = res.evaluate(theta)
        J = np.zeros((r.size, res.size))
        rows = Jl.shape[1]
        for e in range(res.E):
            keep = res.lc[e] >= 0
            J[e * rows:(e + 1) * rows, res.lc[e][keep]] += Jl[e][:, :-1][:, keep]
            J[e * rows:(e + 1) * rows, -1] += Jl[e][:, -1]
        step = 1e-6
        fd = np.stack([(res.evaluate(theta + step * u, False)[0] - res.evaluate(theta - step * u, False)[0])
                       / (2 * step) for u in np.eye(res.size)], 1)
        assert np.abs(J - fd).max() <= 1e-6 * max(1.0, np.abs(J).max())
        # The condensed damped step solves the full damped normal equations.
        A, g = J.T @ J, J.T @ r
        D = np.maximum(np.diag(A), 1e-12 * np.diag(A).max())
        step_ref = -np.linalg.solve(A + 1e-2 * np.diag(D), g)
        got, diag, grad_ = res.damped_step(res.normal_equations(r, Jl), 1e-2)
        assert np.allclose(got, step_ref, rtol=1e-8, atol=1e-10 * np.abs(step_ref).max())
        assert np.allclose(diag, D) and np.allclose(grad_, g)


def test_uniform_field_gives_the_straight_line_at_the_exact_cost_with_h_zero(Ponn):
    out = Ponn(UNIFORM, None, {}).run(UNIFORM)
    assert out.status == "ok", out.message
    ev = score(UNIFORM, out)
    exact = (UNIFORM.lam + UNIFORM.field.base) * UNIFORM.distance / UNIFORM.speed
    assert abs(ev.cost - exact) <= 1e-9 * exact
    assert abs(out.trajectory.tf - UNIFORM.distance / UNIFORM.speed) <= 1e-9 * out.trajectory.tf
    d = (UNIFORM.xf - UNIFORM.x0) / UNIFORM.distance
    rel = out.trajectory.x - UNIFORM.x0
    assert np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() <= 1e-6  # m, on a 15 m line
    assert np.abs(hamiltonian(UNIFORM, out.trajectory)).max() <= 1e-8
    assert ev.residuals["L8"] == 0.0 and ev.residuals["L9"] <= 1e-24  # the end points are built in
    assert ev.feasible and ev.terminal_miss <= 1e-6
    # one checkpoint per start (the best answer so far), CPU-ordered, the answer itself not among them
    cps = out.checkpoints
    assert len(cps) == len(out.info["starts"]) - 1 and all(a.cpu_s <= b.cpu_s for a, b in zip(cps, cps[1:]))


def test_one_peak_matches_the_shooting_extremal(Ponn):
    out = Ponn(PEAK, None, {}).run(PEAK)
    assert out.status == "ok", out.message
    ev = score(PEAK, out)
    assert ev.feasible
    assert abs(ev.cost / shooting_cost(PEAK) - 1) <= 1e-6
    assert np.abs(out.trajectory.x[:, 1]).max() > 1.0  # around the peak, not over it
    assert np.abs(hamiltonian(PEAK, out.trajectory)).max() <= 1e-6  # static: H = 0 along the path


def test_time_varying_peak_matches_the_shooting_extremal(Ponn):
    tv = dataclasses.replace(PEAK, field=Field("time_varying", PEAK.field.rbf, 1.0, 5.0), start=(-8.0, 1.0))
    out = Ponn(tv, "fast", {}).run(tv)
    assert out.status == "ok", out.message
    ev = score(tv, out)
    assert ev.feasible and ev.residuals["L1"] <= 1e-10  # H = H_d, H_d from H(tf) = 0 and dH/dt = dc/dt
    assert abs(ev.cost / shooting_cost(tv) - 1) <= 1e-6


def test_without_the_box_constraint_the_path_may_leave_the_box(Ponn):
    """A peak just below the start-goal line near the top wall: the optimum passes above it, outside the box."""
    ws = ((-5.0, 5.0), (-5.0, 5.0))
    field = Field("static", (RBF(1.0, (0.0, 3.5), ((0.5, 0.0), (0.0, 0.5))),), 1.0, 5.0)
    free = Problem(ws, 10.0, 0.0, field, (-4.0, 4.0), (4.0, 4.0), box_constraint=False)
    out = Ponn(free, None, {}).run(free)
    assert out.status == "ok", out.message
    assert wall_clearance(ws, out.trajectory.x) < -1.0 and out.trajectory.x[:, 1].max() > 6.0
    assert score(free, out).feasible
    assert abs(score(free, out).cost / shooting_cost(free) - 1) <= 1e-6
    boxed = free.with_box_constraint(True)  # the same candidates; those leaving the box are not kept
    inside = Ponn(boxed, None, {}).run(boxed)
    assert inside.status == "ok" and wall_clearance(ws, inside.trajectory.x) >= -1e-6
    assert score(boxed, inside).cost > score(free, out).cost


@pytest.mark.parametrize("options", [{"basis": "fourier"}, {"points": 9}, {"tol": 0.0}, {"no_such_option": 1},
                                     {"max_elements": 4}, {"detours": [], "s_detours": []}, {"terms": 0}])
def test_invalid_options_are_refused(Ponn, options):
    with pytest.raises(OptionError):
        Ponn.check_options(None, options)


def test_metadata_and_seed(Ponn):
    assert Ponn.name == "ponn" and not Ponn.name.startswith("pinn")
    assert "Pontryagin neural network (X-TFC)" in Ponn.description
    assert Ponn.presets == ("default", "fast", "smoke")
    assert Ponn.seed_key({}) is None and Ponn.seed_key({"basis": "random"}) == "seed"


def test_the_fast_marching_start_reaches_the_extremal_the_neutral_starts_miss():
    """make benchmark's static pair 22 (paper's problem): the neutral shapes end on an extremal 40 % dearer than
    the best known (9.506 against reference's 6.7696); the fast-marching start lands on the best."""
    from mintex.physics.evaluate import score
    from mintex.problem.presets import paper_problem
    from mintex.run import solvers

    prob = paper_problem("paper-static", (-4.359320593484496, -1.9516355054606684),
                         (13.049738261953966, 1.7424915823967968)).with_box_constraint(False)
    with_fmm = solvers.get("ponn")(prob, "fast").run(prob)
    assert with_fmm.info["best_start"] == "fmm"
    assert score(prob, with_fmm).credited_cost == pytest.approx(6.7696, rel=1e-4)
    without = solvers.get("ponn")(prob, "fast", {"fmm_grid": 0}).run(prob)
    assert score(prob, without).credited_cost > 9.0
