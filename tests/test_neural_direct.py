"""Tests of ``neural-direct`` (mintex/neural/direct.py): a direct method with a neural path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mintex.neural.recipes import make_config, train  # noqa: E402
from mintex.physics.evaluate import evaluate  # noqa: E402
from mintex.problem.spec import Field, Problem  # noqa: E402
from mintex.problem.trajectory import Trajectory  # noqa: E402

LAM, BASE, V = 0.5, 2.0, 10.0
ND = "neural-direct"


def uniform_problem(start=(-8.0, -5.0), goal=(9.0, 6.0)) -> Problem:
    return Problem(((-15.0, 15.0), (-15.0, 15.0)), V, LAM, Field("static", (), BASE, 5.0), start, goal)


def train_nd(prob, cfg):
    return train(prob, "default", cfg, ND)


def test_short_training_on_a_uniform_field_reaches_the_straight_line():
    prob = uniform_problem()
    cfg = make_config("default", {"detours": [0.3], "s_detours": [], "path_iters": 60, "refine_iters": 0,
                               "head_iters": 60,
                               "pmp_iters": 40, "n_points": 128, "width": 16}, ND)
    res = train(prob, "default", cfg, ND)
    ev = evaluate(prob, Trajectory(res.t, res.x, res.psi, res.p))
    exact = (LAM + BASE) * math.dist(prob.x0, prob.xf) / V
    assert ev.cost == pytest.approx(exact, rel=2e-3)  # the 0.3 bulge was removed
    d = np.array(prob.xf) - np.array(prob.x0)
    normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    assert np.abs((res.x - np.array(prob.x0)) @ normal).max() < 0.05  # metres off the line
    assert ev.terminal_miss < 0.05
    assert res.info["detour"] == [0.3, 0.0] and res.epochs > 0



def test_least_cost_detour_is_kept():
    # one peak on the start-goal line: a symmetric field gives mirror detours of equal cost
    from mintex.problem.spec import RBF

    peak = RBF(2.0, (0.0, 0.0), ((0.5, 0.0), (0.0, 0.5)))
    prob = Problem(((-15.0, 15.0), (-15.0, 15.0)), V, 0.0, Field("static", (peak,), 1.0, 5.0),
                   (-8.0, 0.0), (8.0, 0.0))
    cfg = make_config("default", {"detours": [0.0, 0.4, -0.4], "s_detours": [], "path_iters": 80,
                                  "refine_iters": 0,
                               "head_iters": 0, "pmp_iters": 0, "n_points": 128, "width": 16}, ND)
    res = train(prob, "default", cfg, ND)
    costs = res.info["path_costs"]
    assert abs(costs[1] - costs[2]) < 2e-3 * costs[1]  # the field is symmetric about the line
    straight = (16.0 + 10.0 * math.sqrt(4 * math.pi) * math.erf(4.0)) / V  # through the peak
    assert res.info["path_cost"] == pytest.approx(min(costs)) and min(costs) < 0.5 * straight
    assert np.abs(res.x[:, 1]).max() > 1.0  # it went round the peak



def _edge_problem() -> Problem:
    # start and goal 1 m below the top edge, a peak between them below their line: the
    # cheapest way round it leaves the [-15, 15]^2 box over the top
    from mintex.problem.spec import RBF

    peak = RBF(2.0, (0.0, 11.5), ((0.3, 0.0), (0.0, 0.3)))
    return Problem(((-15.0, 15.0), (-15.0, 15.0)), V, 0.0, Field("static", (peak,), 1.0, 5.0),
                   (-8.0, 14.0), (8.0, 14.0))


EDGE_OPTS = {"s_detours": [], "path_iters": 80, "refine_iters": 40, "head_iters": 60, "n_points": 128,
             "width": 16}


def test_direct_path_stays_inside_the_workspace():
    prob = _edge_problem()
    res = train_nd(prob, make_config("default", {**EDGE_OPTS, "detours": [0.0, 0.4, -0.4]}, ND))
    ev = evaluate(prob, Trajectory(res.t, res.x, res.psi, res.p))
    assert ev.workspace_excursion <= 0.05 and ev.feasible
    assert res.x[:, 1].max() < 15.0 + 5e-3  # the path itself within a few mm
    assert res.x[:, 1].max() > 14.5  # it went over the peak along the edge, not the long way below
    # without the penalty the path leaves the box (so the check above can fail) ...
    out = train_nd(prob, make_config("default", {**EDGE_OPTS, "detours": [0.0, 0.4], "w_workspace": 0.0}, ND))
    assert evaluate(prob, Trajectory(out.t, out.x, out.psi, out.p)).workspace_excursion > 0.5
    # ... and the selection alone keeps the cheapest candidate inside the box, not the cheapest overall
    sel = train_nd(prob, make_config("default", {**EDGE_OPTS, "detours": [0.0, 0.4, -0.4], "w_workspace": 0.0,
                                                   "refine_iters": 0, "head_iters": 0}, ND))
    costs, exc = sel.info["path_costs"], sel.info["path_excursions"]
    assert min(costs) < min(c for c, e in zip(costs, exc) if e <= 0.005)  # a cheaper path outside exists
    assert sel.info["detour"] == [-0.4, 0.0] and exc[2] <= 0.005
