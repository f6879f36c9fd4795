"""shooting-scipy's state-constrained (wall-riding) extremals on a problem with an exact answer.

The threat depends on x2 only (one Gaussian ridge along the bottom wall, Lambda_11 ~ 0), so the
running cost n(x2) = lam + c falls all the way up to the top wall and the unconstrained optimum
between two points below it would leave the box.  The optimum rides the top wall: interior arc,
boundary arc, interior arc, with tangential junctions.  On the interior arcs Snell's law holds,
n(x2) cos(psi) = const = n(top) (the heading is along the wall at the junction), so an arc from
height y0 up to the wall covers dx = int n_top / sqrt(n^2 - n_top^2) dx2 and costs
int n^2 / sqrt(n^2 - n_top^2) dx2 / v; the rest of the way is ridden along the wall at n_top / v
per metre.  Quadrature of those integrals gives the optimum to ~1e-12."""

import numpy as np
import pytest
from scipy.integrate import quad

from mintex.physics.evaluate import score
from mintex.problem.spec import RBF, Field, Problem
from mintex.run import solvers

WS = ((-10.0, 10.0), (-5.0, 5.0))
TOP = WS[1][1]
V, LAM = 2.0, 0.5
RIDGE = Field("static", (RBF(1.0, (0.0, -5.0), ((1e-12, 0.0), (0.0, 1.0 / 16.0))),), 1.0, 5.0)


def n(x2, field=RIDGE):
    return LAM + field.base + field.scale * field.rbf[0].a0 * np.exp(-0.5 * (x2 + 5.0) ** 2 / 16.0)


def snell_arc(y0, field=RIDGE):
    """(horizontal extent, cost) of the extremal from height y0 to its tangential arrival on the
    top wall; x2 = TOP - u^2 removes the 1/sqrt singularity at the wall."""
    def n(x2):
        return globals()["n"](x2, field)

    nt = n(TOP)

    def root(u):
        return np.sqrt(n(TOP - u * u) ** 2 - nt ** 2)

    u0 = np.sqrt(TOP - y0)
    dx = quad(lambda u: 2 * u * nt / root(u), 0.0, u0, epsabs=1e-13, epsrel=1e-13)[0]
    cost = quad(lambda u: 2 * u * n(TOP - u * u) ** 2 / root(u), 0.0, u0, epsabs=1e-13, epsrel=1e-13)[0] / V
    return dx, cost


def exact_cost(start, goal, field=RIDGE):
    """Optimum of a start -> top wall -> goal path (start left of goal, both arcs fit) on the static ridge
    ``field`` (RIDGE, or another weight of its peak)."""
    total, extent = 0.0, 0.0
    for y in (start[1], goal[1]):
        if y < TOP:
            dx, cost = snell_arc(y, field)
            total, extent = total + cost, extent + dx
    ride = goal[0] - start[0] - extent
    assert ride > 0, "the test problem must have a boundary arc"
    return total + n(TOP, field) * ride / V


def solve(problem, **options):
    return solvers.get("shooting-scipy")(problem, None, options).solve(problem)


@pytest.mark.parametrize("start,goal", [
    ((-8.0, 2.0), (8.0, 2.0)),  # entry arc, boundary arc, exit arc
    ((-8.0, TOP), (7.0, 1.0)),  # the start on the wall: boundary arc from the start, exit arc
])
def test_wall_riding_extremal_matches_the_exact_optimum(start, goal):
    prob = Problem(WS, V, LAM, RIDGE, start, goal)
    out = solve(prob)
    assert out.status == "ok", out.message
    assert out.info["boundary_arc"] and out.info["boundary_walls"] == ["top"]
    assert out.info["n_boundary_extremals"] >= 1
    ev = score(prob, out)
    exact = exact_cost(start, goal)
    assert abs(ev.cost - exact) <= 1e-6 * exact
    assert ev.feasible and ev.terminal_miss <= 1e-4 and ev.workspace_excursion <= 1e-4
    tr = out.trajectory
    on_wall = np.abs(tr.x[:, 1] - TOP) <= 1e-9
    assert on_wall.sum() > 10  # samples along the boundary arc
    assert np.all(np.abs(np.cos(tr.psi[on_wall]) - 1.0) <= 1e-9)  # heading along the wall (+x1)
    # co-states p = -(lam + c)/v (cos psi, sin psi): H = 0 everywhere, the boundary arc included
    c = RIDGE.threat(tr.x)
    ham = LAM + c + V * (tr.p[:, 0] * np.cos(tr.psi) + tr.p[:, 1] * np.sin(tr.psi))
    assert np.abs(ham).max() <= 1e-9


def test_without_boundary_arcs_the_optimum_is_out_of_reach():
    start, goal = (-8.0, 2.0), (8.0, 2.0)
    prob = Problem(WS, V, LAM, RIDGE, start, goal)
    out = solve(prob, boundary_arcs="false")  # the CLI's string form of the option
    exact = exact_cost(start, goal)
    assert "boundary_arc" not in out.info
    assert out.status != "ok" or score(prob, out).cost > exact * (1 + 1e-3)
