"""Degenerate corners of valid problems: one rule for every solver and the evaluator.

The spec refuses a pair whose start and goal are not farther apart than the default miss tolerance (the
workspace's longer side / 600): a path of zero length would already arrive.  Near the corners it accepts (a
pair just beyond that distance, start and goal on one wall, the goal in a corner of the box, a peak exactly
on the start), every registered solver answers in its own terms: ``ok``, or a failure that it explains.
None crashes (a crash's message would name only the exception's type and place: SolverOutput.crashed)."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mintex.physics.evaluate import box_tolerance, score, wall_clearance
from mintex.physics.scaling import rescaled
from mintex.problem.presets import paper_problem
from mintex.problem.spec import RBF, ProblemError, min_pair_distance
from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run import solvers

PAPER = paper_problem("paper-static")
PAPER_TV = paper_problem("paper-time-varying")
LEAST = min_pair_distance(PAPER.workspace)  # 0.05 m
REAL = [e.name for e in solvers.entries() if not e.module.startswith("tests.")]
EXACT = ("reference", "collocation", "shooting-scipy", "ponn", "pinn-shooting")  # converge on the close corner
CHEAP = {"reference": {"N": 40, "N_fine": 80, "fmm_grid": 201, "polish": 1}}  # corners, not accuracy


def peak_at(prob, point):
    """The problem with its first peak moved onto ``point``."""
    f = prob.field
    peaks = (RBF(f.rbf[0].a0, tuple(point), f.rbf[0].Lambda), *f.rbf[1:])
    return dataclasses.replace(prob, field=dataclasses.replace(f, rbf=peaks))


def test_pairs_not_farther_apart_than_the_miss_tolerance_are_refused_in_any_units():
    for k in (1e-3, 1.0, 1e3):
        prob = rescaled(PAPER, k)
        least = min_pair_distance(prob.workspace)
        assert least == pytest.approx(k * 0.05, rel=1e-12)
        start = np.array(prob.start)
        for gap, ok in ((0.0, False), (1e-7 * k, False), (least * (1 - 1e-9), False), (least * (1 + 1e-9), True)):
            goal = start + [0.0, gap]
            if ok:
                assert prob.with_endpoints(start, goal).distance > least
                continue
            with pytest.raises(ProblemError, match="a degenerate pair, already at its goal") as err:
                prob.with_endpoints(start, goal)
            assert "\n" not in str(err.value)


def test_the_solve_cli_refuses_a_degenerate_file_in_one_line(tmp_path):
    obj = PAPER.to_json()
    obj.update(start=[-10.0, 1.0], goal=[-10.0, 1.0000001])
    path = tmp_path / "close.json"
    path.write_text(json.dumps(obj))
    r = subprocess.run([sys.executable, "-m", "mintex.solve", str(path), "--solver", "reference"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "close.json" in lines[0] and "goal = [-10.0, 1.0000001]" in lines[0]


def test_the_evaluator_keeps_a_pair_on_one_wall_in_the_box():
    """A straight flight along the wall x1 = -15 is in the box and may set the best."""
    prob = PAPER.with_endpoints((-15.0, -5.0), (-15.0, 5.0))
    t = np.linspace(0.0, 1.0, 101)
    x = np.column_stack([np.full_like(t, -15.0), -5.0 + 10.0 * t])
    ev = score(prob, SolverOutput("ok", "", Trajectory(t, x, np.full_like(t, np.pi / 2))))
    assert ev.feasible and ev.best_eligible and ev.sample_excursion == 0.0
    assert box_tolerance(prob.workspace) == pytest.approx(3e-5)
    assert wall_clearance(prob.workspace, x) == 0.0


# The named corners, each valid: every solver is run on each.
CORNERS = {
    # start on the wall x1 = -15 under a peak's centre, the goal just beyond the least distance along the wall
    "close-on-wall-under-a-peak": peak_at(PAPER, (-15.0, 2.0)).with_endpoints(
        (-15.0, 2.0), (-15.0, 2.0 + LEAST * (1 + 1e-6))),
    # time-varying, start and goal on one wall, the goal in the box's corner
    "one-wall-to-the-corner": PAPER_TV.with_endpoints((-15.0, -5.0), (-15.0, 15.0)),
}


def corners_drawn():
    """A pair near a degenerate corner: just beyond the least distance, or on one wall, or from a peak."""
    def build(kind, box, where, u, y, ang):
        prob = (PAPER_TV if kind else PAPER).with_box_constraint(box)
        if where == "close":
            start = np.array([-15.0, y])
            d = LEAST * (1 + u)
            goal = start + d * np.array([abs(np.cos(ang)), np.sin(ang)])
        elif where == "wall":
            start, goal = np.array([y, 15.0]), np.array([-y, 15.0]) if abs(y) > 1 else np.array([15.0, 15.0])
        else:  # a peak exactly on the start
            start, goal = np.array(prob.field.rbf[0].center), np.array([15.0, y])
        return (peak_at(prob, start) if where == "close" else prob).with_endpoints(start, goal)

    return st.builds(build, st.booleans(), st.booleans(), st.sampled_from(("close", "wall", "peak")),
                     st.floats(1e-9, 1.0), st.floats(-14.0, 14.0), st.floats(-1.5, 1.5))


def answer_of(name, prob):
    cls = solvers.get(name)
    reason = cls.skip(prob)
    if reason:
        return None, reason
    preset = "smoke" if "smoke" in cls.presets else "fast" if "fast" in cls.presets else None
    out = cls(prob, preset, CHEAP.get(name, {})).run(prob)
    return out, score(prob, out)


def check_answer(name, label, out):
    assert out.status in ("ok", "failed"), (name, label, out.status)
    assert "crashed" not in out.message and "error" not in out.info, (name, label, out.message,
                                                                      out.info.get("error"))
    assert out.message == " ".join(out.message.split())[:2000]  # one line


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name", REAL)
def test_every_solver_answers_the_named_corners_in_its_own_terms(name):
    for label, prob in CORNERS.items():
        out, ev = answer_of(name, prob)
        if out is None:  # skipped with its reason (shooting-gekko: static fields only)
            continue
        check_answer(name, label, out)
        if label.startswith("close") and name in EXACT:  # the 5 cm flight along the wall: J agreed by all five
            assert out.status == "ok" and ev.feasible, out.message
            assert ev.cost == pytest.approx(0.0158096, rel=1e-4)
        if out.status == "ok" and ev.feasible:
            assert ev.cost >= prob.field.base * prob.distance / prob.speed * (1 - 1e-6)


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name", REAL)
@settings(max_examples=2, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(prob=corners_drawn())
def test_every_solver_answers_drawn_corners_in_its_own_terms(name, prob):
    out, _ = answer_of(name, prob)
    if out is not None:
        check_answer(name, "drawn", out)
