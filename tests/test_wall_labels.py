"""Pontryagin answers on the box-constrained problem say whether they reach a wall and, where the solver has
no wall-riding search for the field kind, that the box's optimum may be cheaper (mintex.run.solvers.Solver
.wall_label); ``mintex.solve --list`` states the kinds each solver solves with the box."""

import subprocess
import sys

import pytest

from mintex.problem.presets import paper_problem
from mintex.run import solvers
from mintex.run.solvers import Solver
from tests.fake_solvers import line


class _Indirect(Solver):  # not registered: a straight line, labelled indirect with a static wall search
    name = "test-indirect"
    pontryagin, box_kinds = True, ("static",)

    def solve(self, problem):
        from mintex.problem.trajectory import SolverOutput

        return SolverOutput("ok", "converged", line(problem))


@pytest.mark.parametrize("field, start, goal, contact, search", [
    ("paper-static", (-10.0, 14.99), (10.0, 14.99), True, True),  # along the top wall
    ("paper-static", (-10.0, -10.0), (10.0, 8.0), False, True),
    ("paper-time-varying", (-10.0, -10.0), (10.0, 8.0), False, False),
])
def test_the_message_and_info_say_where_the_answer_is(field, start, goal, contact, search):
    prob = paper_problem(field, start, goal)
    out = _Indirect(prob).run(prob)
    assert out.info["wall_contact"] is contact and out.info["wall_search"] is search
    assert ("reaches a wall of the box" in out.message) is contact
    assert ("interior: " in out.message) is not contact
    assert ("no wall-riding search on time_varying fields, so the box's optimum may be cheaper" in out.message) \
        is not search
    assert out.message.startswith("converged; ")


def test_no_label_without_the_box_or_for_a_direct_method():
    free = paper_problem("paper-time-varying").with_box_constraint(False)
    out = _Indirect(free).run(free)
    assert out.message == "converged" and "wall_contact" not in out.info
    assert not solvers.get("collocation").pontryagin and solvers.get("collocation").solves_box("time_varying")
    assert solvers.get("ponn").pontryagin and solvers.get("ponn").solves_box("static")
    assert solvers.get("pinn").pontryagin and not solvers.get("pinn").solves_box("static")
    shooting = solvers.get("shooting-scipy")
    assert shooting.solves_box("static") and shooting.solves_box("time_varying")
    assert not solvers.get("shooting-gekko").solves_box("time_varying")


def test_ponn_rides_the_walls_on_the_issues_pairs():
    """The issue's pairs, where ponn's interior extremals cost 12.04 and 7.25 and the start and goal on one wall
    had no answer: its wall chains reach the box's optima (reference: 6.189, 5.125; along the left wall), and
    the label says so."""
    from mintex.physics.evaluate import score

    for start, goal, best, walls in [((-15.0, -15.0), (15.0, 15.0), 6.1893, ["left", "top"]),
                                     ((-10.0, 1.0), (15.0, 3.0), 5.1252, ["top", "right"]),
                                     ((-15.0, -5.0), (-15.0, 5.0), 1.17303, ["left"])]:
        prob = paper_problem("paper-static", start, goal)
        out = solvers.get("ponn")(prob, "fast").run(prob)
        ev = score(prob, out)
        assert out.status == "ok" and ev.feasible and abs(ev.credited_cost - best) <= 2e-4 * best, out.message
        assert out.info["boundary_arc"] and out.info["boundary_walls"] == walls and out.info["wall_search"]
        assert "reaches a wall of the box" in out.message and "may be cheaper" not in out.message


def test_list_states_the_kinds_solved_with_the_box():
    proc = subprocess.run([sys.executable, "-m", "mintex.solve", "--list"], capture_output=True, text=True)
    lines = {ln.split()[0]: ln.split()[1:3] for ln in proc.stdout.splitlines()[1:]}
    assert "with the box" in proc.stdout.splitlines()[0]
    assert lines["ponn"] == ["static,time_varying", "static,time_varying"]
    assert lines["pinn"] == ["static,time_varying", "none"]
    assert lines["shooting-scipy"] == ["static,time_varying", "static,time_varying"]
    assert lines["pinn-shooting"] == ["static,time_varying", "static,time_varying"]
    assert lines["collocation"] == ["static,time_varying", "static,time_varying"]


@pytest.mark.parametrize("info, note", [
    ({"wall_candidates": 0, "boundary_arc": False}, "; no wall-riding candidate found"),
    ({"wall_candidates": 2, "boundary_arc": False}, "; 2 wall-riding candidates found, none cheaper"),
    ({"wall_candidates": 1, "boundary_arc": True}, ""),
    ({"wall_search": False}, "; no wall-riding search on static fields, so the box's optimum may be cheaper"),
])
def test_a_searched_interior_answer_says_what_the_wall_search_found(info, note):
    class Searched(_Indirect):
        def solve(self, problem):
            from mintex.problem.trajectory import SolverOutput

            return SolverOutput("ok", "converged", line(problem), info=dict(info))

    prob = paper_problem("paper-static", (-10.0, -10.0), (10.0, 8.0))
    out = Searched(prob).run(prob)
    assert out.message.startswith("converged; interior: ")
    assert out.message.endswith(note or "m from the nearest wall")
    assert out.info["wall_search"] is ("wall_search" not in info)
