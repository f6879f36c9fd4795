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
    assert solvers.get("ponn").pontryagin and not solvers.get("ponn").solves_box("static")
    assert solvers.get("shooting-scipy").solves_box("static") and solvers.get("shooting-scipy").solves_box("time_varying")
    assert not solvers.get("shooting-gekko").solves_box("time_varying")


def test_ponn_says_it_has_no_wall_search_on_a_wall_riding_pair():
    """The issue's pair: from corner to corner the box's optimum rides the walls (reference 6.189);
    ponn's interior extremal costs 12.04 and its message says a wall-riding path may be cheaper."""
    from mintex.physics.evaluate import score

    prob = paper_problem("paper-static", (-15.0, -15.0), (15.0, 15.0))
    out = solvers.get("ponn")(prob, "fast").run(prob)
    assert out.status == "ok" and score(prob, out).credited_cost > 6.19 * 1.5
    assert out.message.endswith("no wall-riding search on static fields, so the box's optimum may be cheaper")


def test_list_states_the_kinds_solved_with_the_box():
    proc = subprocess.run([sys.executable, "-m", "mintex.solve", "--list"], capture_output=True, text=True)
    lines = {ln.split()[0]: ln.split()[1:3] for ln in proc.stdout.splitlines()[1:]}
    assert "with the box" in proc.stdout.splitlines()[0]
    assert lines["ponn"] == ["static,time_varying", "none"]
    assert lines["shooting-scipy"] == ["static,time_varying", "static,time_varying"]
    assert lines["pinn-shooting"] == ["static,time_varying", "static,time_varying"]
    assert lines["collocation"] == ["static,time_varying", "static,time_varying"]
