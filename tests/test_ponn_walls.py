"""ponn's wall-riding chains (mintex.neural.ponn_walls) on tests/test_shooting_walls.py's ridge, whose optimum
is known exactly: one boundary arc on the top wall between two Snell arcs, or from a start on the wall."""

import numpy as np
import pytest

from mintex.physics.evaluate import score
from mintex.problem.spec import Problem
from mintex.run import solvers
from tests.test_shooting_walls import LAM, RIDGE, TOP, WS, V, exact_cost


@pytest.mark.parametrize("start,goal", [
    ((-8.0, 2.0), (8.0, 2.0)),  # entry arc, boundary arc, exit arc
    ((-8.0, TOP), (7.0, 1.0)),  # the start on the wall: boundary arc from the start, exit arc
])
def test_ponn_reaches_the_exact_wall_riding_optimum(start, goal):
    prob = Problem(WS, V, LAM, RIDGE, start, goal)
    out = solvers.get("ponn")(prob, "fast").run(prob)
    assert out.status == "ok" and out.info["boundary_arc"] and out.info["boundary_walls"] == ["top"], out.message
    ev = score(prob, out)
    exact = exact_cost(start, goal)
    assert abs(ev.cost - exact) <= 1e-6 * exact
    assert ev.feasible and ev.workspace_excursion <= 1e-4
    tr = out.trajectory
    on_wall = np.abs(tr.x[:, 1] - TOP) <= 1e-9
    assert on_wall.sum() > 10 and np.all(np.abs(np.cos(tr.psi[on_wall]) - 1.0) <= 1e-9)
    c = RIDGE.threat(tr.x)
    ham = LAM + c + V * (tr.p[:, 0] * np.cos(tr.psi) + tr.p[:, 1] * np.sin(tr.psi))
    assert np.abs(ham).max() <= 1e-6 * (LAM + RIDGE.level)  # H = 0 along the whole chain


def test_no_wall_arcs_where_the_box_does_not_constrain():
    prob = Problem(WS, V, LAM, RIDGE, (-8.0, 2.0), (8.0, 2.0), box_constraint=False)
    out = solvers.get("ponn")(prob, "fast").run(prob)
    assert out.status == "ok" and "wall_seeds" not in out.info and not out.info["boundary_arc"]
    assert score(prob, out).cost < exact_cost((-8.0, 2.0), (8.0, 2.0))  # the free extremal leaves the box
