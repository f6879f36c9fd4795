"""Wall-riding extremals of a time-varying field, against a proved bound: shooting-scipy and pinn-shooting.

tests/test_shooting_walls.py's ridge with its peak weighted 1 + EPS sin(OMEGA t).  At every point and time
the running cost lies between those of the static ridges scaled by 1 - EPS and 1 + EPS, so the optimum J*
obeys J_lo <= J* <= J_hi, the exact optima of those two static problems (the Snell quadrature of
``exact_cost``), and every path that beats J_hi must ride the top wall as theirs do.  The answers must also
agree with ``reference`` (a direct method, no co-states) and keep the co-state conditions of a time-varying
extremal: H(tf) = 0 and dH/dt = dc/dt along the whole path, the boundary arc included."""

import numpy as np
import pytest

from mintex.physics.evaluate import score
from mintex.problem import threat
from mintex.problem.motion import Motion
from mintex.problem.spec import RBF, Field, Problem
from mintex.run import solvers
from tests.test_pinn_shooting_walls import over_the_wall
from tests.test_shooting_walls import LAM, RIDGE, TOP, WS, V, exact_cost

EPS, OMEGA = 0.1, 0.8
START, GOAL = (-8.0, 2.0), (8.0, 2.0)


def ridge(weight=1.0, motion=None):
    (peak,) = RIDGE.rbf
    return Field("time_varying" if motion else "static",
                 (RBF(weight * peak.a0, peak.center, peak.Lambda, motion),), RIDGE.base, RIDGE.scale)


FIELD = ridge(motion=Motion(amplitude=(("sin", EPS, OMEGA, 0.0),)))
PROBLEM = Problem(WS, V, LAM, FIELD, START, GOAL)


def bracket():
    """(J_lo, J_hi): the exact optima of the static ridges of weight 1 -+ EPS."""
    return tuple(exact_cost(START, GOAL, ridge(1.0 + s * EPS)) for s in (-1, 1))


@pytest.fixture(scope="module")
def reference():
    out = solvers.get("reference")(PROBLEM).run(PROBLEM)
    assert out.status == "ok", out.message
    return score(PROBLEM, out).cost


def check_extremal(out, reference):
    lo, hi = bracket()
    ev = score(PROBLEM, out)
    assert ev.feasible and ev.workspace_excursion <= 1e-4
    assert lo <= reference <= hi and lo <= ev.cost <= hi
    assert abs(ev.cost - reference) <= 1e-4 * reference
    tr = out.trajectory
    on_wall = np.abs(tr.x[:, 1] - TOP) <= 1e-9
    assert on_wall.sum() > 10 and np.all(np.abs(np.cos(tr.psi[on_wall]) - 1.0) <= 1e-9)
    c = threat.value(FIELD, tr.x[:, 0], tr.x[:, 1], tr.t)
    ham = LAM + c + V * (tr.p[:, 0] * np.cos(tr.psi) + tr.p[:, 1] * np.sin(tr.psi))
    rate = threat.time_derivative(FIELD, tr.x[:, 0], tr.x[:, 1], tr.t)
    rise = np.r_[0.0, np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(tr.t))]  # int_0^t dc/dt
    unit = LAM + FIELD.level
    assert abs(ham[-1]) <= 1e-6 * unit  # free final time
    assert np.abs(ham - rise - (ham[-1] - rise[-1])).max() <= 1e-4 * unit  # dH/dt = dc/dt
    assert np.ptp(ham) > 1e-2 * unit  # and H does vary: the field is time-varying where the path goes


def test_the_bracket_is_a_wall_riding_one():
    lo, hi = bracket()
    assert 0 < hi - lo < 0.1 * hi


def test_shooting_scipy_rides_the_wall_of_a_time_varying_field(reference):
    out = solvers.get("shooting-scipy")(PROBLEM, None, {}).run(PROBLEM)
    assert out.status == "ok" and out.info["boundary_arc"] and out.info["bvp_walls"] == [1], out.message
    assert "rides the wall" in out.message and "reaches a wall of the box" in out.message
    check_extremal(out, reference)


def test_without_the_wall_chains_shooting_scipy_misses_the_bracket():
    out = solvers.get("shooting-scipy")(PROBLEM, None, {"wall_bvp": "false"}).run(PROBLEM)
    assert "bvp_chains" not in out.info
    assert out.status != "ok" or score(PROBLEM, out).cost > bracket()[1]


@pytest.fixture
def guessed(monkeypatch):
    """pinn-shooting with its PINN replaced by a guess over the top wall (no training)."""
    cls = solvers.get("pinn-shooting")
    monkeypatch.setattr(cls, "_pinn", lambda self, problem, info: (over_the_wall(problem), []))
    return lambda **options: cls(PROBLEM, "smoke", options).run(PROBLEM)


def test_pinn_shooting_polishes_a_guess_over_the_wall_into_the_time_varying_optimum(guessed, reference):
    out = guessed()
    assert out.status == "ok" and out.info["answer"] == "polished", out.message
    assert out.info["boundary_arc"] and out.info["polished_from"].startswith("wall arcs")
    check_extremal(out, reference)


def test_pinn_shooting_without_wall_arcs_gives_the_guess_back(guessed):
    out = guessed(wall_arcs=False)
    assert out.info["answer"] == "pinn" and "wall_seeds" not in out.info


def test_ponn_rides_the_wall_of_a_time_varying_field(reference):
    out = solvers.get("ponn")(PROBLEM, "fast").run(PROBLEM)
    assert out.status == "ok" and out.info["boundary_arc"] and out.info["boundary_walls"] == ["top"], out.message
    assert out.info["best_start"] == "wall arcs" and "rides the top wall" in out.message
    check_extremal(out, reference)


def test_ponn_without_wall_arcs_misses_the_bracket():
    out = solvers.get("ponn")(PROBLEM, "fast", {"wall_arcs": False}).run(PROBLEM)
    assert "wall_seeds" not in out.info
    assert out.status != "ok" or score(PROBLEM, out).cost > bracket()[1]
