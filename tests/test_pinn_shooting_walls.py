"""pinn-shooting where the box constrains a static field: a guess that runs along a wall (and over it) is
polished into the exact wall-riding optimum (tests/test_shooting_walls.py's ridge problem), which no
interior polish reaches; ``wall_arcs=false`` gives the guess back."""

import numpy as np
import pytest

from mintex.physics.evaluate import score
from mintex.physics.pmp import analytic_costate
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory
from mintex.run import solvers
from tests.test_shooting_walls import LAM, RIDGE, TOP, WS, V, exact_cost

START, GOAL = (-8.0, 2.0), (8.0, 2.0)
PROBLEM = Problem(WS, V, LAM, RIDGE, START, GOAL)


def over_the_wall(problem, rise=0.015, n=201):
    """A PINN-like guess: up past the top wall by ``rise`` of the box's width, along it from a quarter to
    three quarters of the way, down to the goal, at speed v, with the co-states of H = 0 (in the units of
    ``problem``: the solver may scale it)."""
    (a, b), (_, top) = problem.workspace
    x0, xf = problem.x0, problem.xf
    up = top + rise * (b - a)
    corners = np.array([x0, (x0[0] + 0.25 * (xf[0] - x0[0]), up), (x0[0] + 0.75 * (xf[0] - x0[0]), up), xf])
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    s = np.linspace(0.0, seg.sum(), n)
    x = np.column_stack([np.interp(s, np.r_[0.0, np.cumsum(seg)], corners[:, k]) for k in range(2)])
    d = np.gradient(x, axis=0)
    psi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    c = problem.field.threat(x)
    p = np.column_stack(analytic_costate(problem.lam, problem.speed, c, psi))
    return Trajectory(s / problem.speed, x, psi, p)


@pytest.fixture
def guessed(monkeypatch):
    """pinn-shooting with its PINN replaced by the guess above (no training, no checkpoints)."""
    cls = solvers.get("pinn-shooting")
    monkeypatch.setattr(cls, "_pinn", lambda self, problem, info: (over_the_wall(problem), []))
    return lambda **options: cls(PROBLEM, "smoke", options).run(PROBLEM)


def test_a_guess_along_the_wall_is_polished_into_the_wall_riding_optimum(guessed):
    out = guessed()
    assert out.status == "ok" and out.info["answer"] == "polished", out.message
    assert out.info["boundary_arc"] and out.info["polished_from"].startswith("wall arcs")
    assert "rides the wall" in out.message and out.info["wall_seeds"] > 0
    ev = score(PROBLEM, out)
    exact = exact_cost(START, GOAL)
    assert abs(ev.cost - exact) <= 1e-6 * exact
    assert ev.feasible and ev.workspace_excursion <= 1e-4
    assert (np.abs(out.trajectory.x[:, 1] - TOP) <= 1e-9).sum() > 10  # samples along the boundary arc
    interior = [t for t in out.info["polishes"] if not t[0].startswith("wall arcs")]
    assert all(t[2] is None for t in interior)  # no interior polish stays in the box here


def test_without_wall_arcs_the_guess_comes_back(guessed):
    out = guessed(wall_arcs=False)
    assert out.info["answer"] == "pinn" and "boundary_arc" not in out.info and "wall_seeds" not in out.info
    assert np.allclose(out.trajectory.x, over_the_wall(PROBLEM).x, rtol=1e-12, atol=1e-12)


def test_no_wall_arcs_where_the_box_does_not_constrain(guessed):
    free = PROBLEM.with_box_constraint(False)
    out = solvers.get("pinn-shooting")(free, "smoke", {}).run(free)
    assert "wall_seeds" not in out.info and not any(t[0].startswith("wall arcs") for t in out.info["polishes"])
