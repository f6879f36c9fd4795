"""A score that cannot be gamed: the best-setting rule, the replay's heading interpolant, feasibility at its
boundaries, wrapped headings and wrong co-states (mintex/physics/evaluate.py, mintex/run/rows.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mintex.physics.evaluate import BEST_EXCURSION, evaluate, may_set_best, miss_tolerance, replay
from mintex.problem.presets import paper_problem
from mintex.problem.spec import Field, Problem
from mintex.problem.trajectory import Trajectory
from mintex.run.rows import add_deltas

ROOT = Path(__file__).resolve().parents[1]
V = 10.0


def uniform(box=((0.0, 20.0), (0.0, 20.0)), start=(0.0, 0.0), goal=(20.0, 20.0), constrained=True) -> Problem:
    return Problem(box, V, 0.0, Field("static", (), 1.0, 5.0), start, goal, box_constraint=constrained)


def corner_path(n: int) -> Trajectory:
    """20 m east along the bottom wall, then 20 m north along the right wall: the heading jumps 0 -> pi/2."""
    t = np.linspace(0.0, 4.0, n)
    x = np.where(t[:, None] < 2.0, np.c_[V * t, 0 * t], np.c_[np.full(n, 20.0), V * (t - 2.0)])
    return Trajectory(t, x, np.where(t < 2.0, 0.0, np.pi / 2))


# ------------------------------------------------------------------ the heading interpolant
def test_the_corner_path_replays_without_leaving_the_box():
    prob = uniform(box=((-5.0, 20.0), (0.0, 25.0)))  # the path rides the bottom and right walls
    for n in (201, 1001):
        ev = evaluate(prob, corner_path(n))
        # a not-a-knot cubic through the heading rings at the jump and flies 1.7 cm (201) / 3.3 mm (1001) out
        assert ev.workspace_excursion < 1e-6, n
        assert ev.sample_excursion == 0.0
    # the miss is the sampling's: the corner is only known to within a step (14 cm at 201 samples)
    assert evaluate(prob, corner_path(1001)).feasible
    assert not evaluate(prob, corner_path(201)).feasible


def test_the_replay_follows_a_wrapped_heading_westward():
    """A westward path whose headings alternate between -pi and pi (the same direction): without the unwrap
    the interpolant would sweep through 0 and fly east."""
    prob = uniform(box=((-15.0, 15.0), (-15.0, 15.0)), start=(10.0, 0.0), goal=(-10.0, 0.0), constrained=False)
    n = 101
    t = np.linspace(0.0, 2.0, n)
    psi = np.where(np.arange(n) % 2, np.pi, -np.pi)
    traj = Trajectory(t, np.c_[10.0 - V * t, 0 * t], psi)
    miss, _, _ = replay(prob, traj)
    assert miss < 1e-8


# ------------------------------------------------------------------ feasibility at its boundaries
@pytest.mark.parametrize("offset, feasible", [(0.049, True), (0.051, False)])
def test_terminal_miss_boundary(offset, feasible):
    prob = uniform(box=((-15.0, 15.0), (-15.0, 15.0)), start=(-10.0, 0.0), goal=(10.0, 0.0))
    assert miss_tolerance(prob.workspace) == pytest.approx(0.05)
    t = np.linspace(0.0, 2.0, 201)
    traj = Trajectory(t, np.c_[-10.0 + V * t, 0 * t], np.full(t.size, np.arctan2(offset, 20.0)))
    ev = evaluate(prob, traj)
    assert abs(ev.terminal_miss - offset) < 1e-4 and ev.feasible is feasible


@pytest.mark.parametrize("out, feasible", [(0.049, True), (0.051, False)])
def test_box_excursion_boundary_and_the_best_rule(out, feasible):
    """A path along the bottom wall whose middle bulges ``out`` metres below it."""
    prob = uniform(box=((-15.0, 15.0), (-15.0, 15.0)), start=(-10.0, -15.0), goal=(10.0, -15.0))
    n = 401
    s = np.linspace(0.0, 1.0, n)
    bump = -out * np.sin(np.pi * s) ** 2
    x = np.c_[-10.0 + 20.0 * s, -15.0 + bump]
    seg = np.r_[0.0, np.cumsum(np.hypot(*np.diff(x, axis=0).T))]
    t = seg / V
    d = np.gradient(x, t, axis=0)
    traj = Trajectory(t, x, np.arctan2(d[:, 1], d[:, 0]))
    ev = evaluate(prob, traj)
    assert ev.sample_excursion == pytest.approx(out, rel=1e-6)
    assert ev.feasible is feasible
    assert not ev.best_eligible and not may_set_best(ev.to_dict())  # out of the box by far more than 1e-6 x 30 m
    on_wall = evaluate(prob, Trajectory(t, np.c_[x[:, 0], np.full(n, -15.0)], np.zeros(n)))
    assert on_wall.sample_excursion == 0.0 and on_wall.best_eligible


def test_a_nan_excursion_is_infeasible_with_the_box():
    prob = uniform(box=((-15.0, 15.0), (-15.0, 15.0)), start=(-10.0, 0.0), goal=(10.0, 0.0))
    t = np.linspace(0.0, 2.0, 11)
    traj = Trajectory(t, np.c_[-10.0 + V * t, 0 * t], np.zeros(11))
    traj.x[5, 1] = np.nan
    ev = evaluate(prob, traj)
    assert not ev.feasible and not ev.best_eligible


def test_the_best_rule_applies_to_rows():
    rows = [{"trial": 0, "solver": "honest", "status": "ok", "feasible": True, "best_eligible": True,
             "cost": 6.0382, "flown_cost": 6.0382, "cost_paper": None},
            {"trial": 0, "solver": "gamer", "status": "ok", "feasible": True, "best_eligible": False,
             "cost": 6.0106, "flown_cost": 6.0106, "cost_paper": None},
            {"trial": 0, "solver": "old", "status": "ok", "feasible": False, "cost": 5.0, "flown_cost": 5.0,
             "cost_paper": None}]
    add_deltas(rows)
    assert rows[0]["delta"] == 0.0 and rows[1]["delta"] < 0  # the gamer shows as cheaper than the best
    assert may_set_best({"status": "ok", "feasible": True})  # a row scored before the rule: feasibility stands
    assert BEST_EXCURSION == 1e-6


def test_a_solver_in_a_grown_box_cannot_set_the_best(tmp_path):
    """The issue's case: collocation in the box grown by 0.98 x the tolerance on paper-static trial 1."""
    env = dict(os.environ, MINTEX_SOLVERS="tests.fake_solvers",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "mintex.compare", "--field", "paper-static", "--trials", "2",
                        "--solvers", "collocation,fake-grown-box", "--preset", "fast", "--out", str(out),
                        "--no-progress", "--workers", "1"], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    rows = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    by = {(r["trial"], r["solver"]): r for r in rows}
    gamer, honest = by[(1, "fake-grown-box")], by[(1, "collocation")]
    assert gamer["feasible"] and not gamer["best_eligible"] and gamer["sample_excursion"] > 0.04
    assert honest["best_eligible"] and honest["delta"] == 0.0
    assert gamer["delta"] < -1e-3  # visibly cheaper than any answer that keeps to the box


# ------------------------------------------------------------------ co-states
def test_a_wrong_solver_costate_raises_l1_and_l7():
    prob = paper_problem("paper-static", (-10.0, -10.0), (10.0, 8.0)).with_box_constraint(False)
    t = np.linspace(0.0, 2.8, 301)
    d = np.subtract(prob.xf, prob.x0)
    x = prob.x0 + np.outer(t / t[-1], d)
    psi = np.full(t.size, np.arctan2(d[1], d[0]))
    recovered = evaluate(prob, Trajectory(t, x, psi))
    assert recovered.costate_source == "recovered" and recovered.residuals["L7"] < 1e-12
    wrong = evaluate(prob, Trajectory(t, x, psi, np.tile([0.3, -0.2], (t.size, 1))))
    assert wrong.costate_source == "solver"
    assert wrong.residuals["L1"] > 1e-2 and wrong.residuals["L7"] > 1e-2


# ------------------------------------------------------------------ scoring's budget
def test_a_pathological_answer_exhausts_the_scoring_budget_and_fails(monkeypatch):
    from mintex.physics import evaluate as E
    from mintex.problem.trajectory import SolverOutput
    from mintex.run.rows import score_output

    prob = uniform(box=((-15.0, 15.0), (-15.0, 15.0)), start=(-10.0, 0.0), goal=(10.0, 0.0))
    n = 2001
    t = np.linspace(0.0, 2.0, n)
    rng = np.random.default_rng(0)
    wild = Trajectory(t, np.c_[-10.0 + V * t, 0 * t], rng.uniform(-np.pi, np.pi, n))  # a heading of noise
    monkeypatch.setattr(E, "MAX_FLIGHT_NODES", 100_000)  # the smooth answer below takes 20,000
    with pytest.raises(E.ScoringBudgetExceeded):
        evaluate(prob, wild)
    out, ev = score_output(prob, SolverOutput("ok", "noise", wild))
    assert out.status == "failed" and "ScoringBudgetExceeded" in out.message and not ev.feasible
    assert not E.replay_check(prob, wild).feasible  # a solver choosing among its answers drops it
    smooth = Trajectory(t, np.c_[-10.0 + V * t, 0 * t], np.zeros(n))
    assert evaluate(prob, smooth).feasible  # a smooth answer is far inside the budget
