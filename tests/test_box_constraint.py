"""The workspace's role: a state constraint (``box_constraint`` true, the default) or only the region
where pairs are drawn (false, the paper's formulation).  The key in files and runs, the evaluator's
feasibility, every classical solver and the lower bound in the unconstrained mode."""

import dataclasses
import json

import numpy as np
import pytest

from mintex import compare, solve
from mintex.neural.pinn.losses import constraint_excursion, workspace_penalty
from mintex.physics.evaluate import evaluate
from mintex.physics.lower_bound import edge_distance, free_lower_bound, leave_bound, lower_bound
from mintex.physics.scaling import reflected, rescaled, reversed_endpoints, rotated, shifted
from mintex.problem.domain import grid_points, grown, solve_domain
from mintex.problem.presets import paper_problem
from mintex.problem.spec import RBF, Field, Problem, ProblemError
from mintex.problem.trajectory import Trajectory
from mintex.run import solvers
from mintex.run.cli import run_main

WS = ((-5.0, 5.0), (-5.0, 5.0))
# A wide peak below the start-goal line near the top wall: the best path goes over it, out of the box.
OVER = Problem(WS, 2.0, 0.5, Field("static", (RBF(1.0, (0.0, 2.0), ((0.15, 0.0), (0.0, 0.15))),), 1.0, 5.0),
               (-4.0, 3.5), (4.0, 3.5))
FREE = OVER.with_box_constraint(False)
REL = 1e-6


def run(name, prob, options=None):
    cls = solvers.get(name)
    out = cls(prob, "fast" if "fast" in cls.presets else None, options or {}).run(prob)
    return out, evaluate(prob, out.trajectory)


# -- the key ------------------------------------------------------------------------------------------------
def test_the_key_is_written_only_when_false_and_reads_back():
    assert "box_constraint" not in OVER.to_json()  # files and stored runs of the constrained problem as before
    obj = FREE.to_json()
    assert obj["box_constraint"] is False
    assert Problem.from_json(obj) == FREE and Problem.from_json(OVER.to_json()) == OVER
    assert Problem.from_json({**obj, "box_constraint": True}) == OVER


@pytest.mark.parametrize("value", ["no", 0, 1, None, [False]])
def test_an_invalid_value_is_refused_naming_the_key(value):
    with pytest.raises(ProblemError, match="^box_constraint = .*: expected true or false$"):
        Problem.from_json({**FREE.to_json(), "box_constraint": value})


def test_an_invalid_value_exits_2_in_one_line_from_both_clis(tmp_path, capsys):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({**FREE.to_json(), "box_constraint": "false"}))
    for main, argv in ((solve.main, [str(path), "--solver", "collocation"]),
                       (compare.main, ["--field", str(path), "--trials", "1", "--solvers", "collocation",
                                       "--out", str(tmp_path / "run"), "--no-progress"])):
        assert run_main(main, argv, prog="mintex.x") == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and 'box_constraint = "false"' in err, err
    assert not (tmp_path / "run").exists()
    assert run_main(compare.main, ["--box-constraint", "maybe", "--out", str(tmp_path / "run")], prog="x") == 2
    assert capsys.readouterr().err.count("\n") == 1 and not (tmp_path / "run").exists()


def test_every_transformation_keeps_the_mode():
    for t in (lambda p: rescaled(p, 8.0, 0.5, 2.0), lambda p: rotated(p, 1), reflected, reversed_endpoints,
              lambda p: shifted(p, 0.25)):
        assert t(FREE).box_constraint is False and t(OVER).box_constraint is True


def test_the_solve_domain_is_the_box_or_a_grown_one():
    assert solve_domain(OVER) == WS
    assert solve_domain(FREE) == grown(WS, 2.5) == ((-7.5, 7.5), (-7.5, 7.5))
    assert grid_points(101, WS, WS) == 101 and grid_points(101, WS, grown(WS, 2.5)) == 151


# -- the evaluator ---------------------------------------------------------------------------------------------
def test_leaving_the_box_is_infeasible_only_when_the_box_constrains():
    """A path over the top wall: a semicircle from (-4, 3.5) to (4, 3.5) peaking 4 m above, at y = 7.5."""
    s = np.linspace(0.0, np.pi, 400)
    x = np.column_stack([-4.0 * np.cos(s), 3.5 + 4.0 * np.sin(s)])
    psi = np.unwrap(np.arctan2(np.gradient(x[:, 1]), np.gradient(x[:, 0])))
    t = np.linspace(0.0, 4.0 * np.pi / OVER.speed, s.size)
    traj = Trajectory(t, x, psi)
    box, free = evaluate(OVER, traj), evaluate(FREE, traj)
    assert box.terminal_miss < 0.05 and free.terminal_miss == box.terminal_miss
    assert box.workspace_excursion == pytest.approx(2.5, abs=1e-3) == free.workspace_excursion
    assert not box.feasible and free.feasible


def test_the_pinn_box_terms_vanish_without_the_box_constraint():
    import torch

    x1 = torch.tensor([[0.0, 6.0, -7.0]])
    x2 = torch.tensor([[0.0, 0.0, 9.0]])
    assert float(workspace_penalty(OVER, x1, x2)) == pytest.approx((1 + 4 + 16) / 3)  # (-7, 9): 2 and 4 out
    assert float(constraint_excursion(OVER, x1, x2)) == pytest.approx(20 ** 0.5)
    assert float(workspace_penalty(FREE, x1, x2)) == 0.0 and float(constraint_excursion(FREE, x1, x2)) == 0.0


# -- the solvers -------------------------------------------------------------------------------------------------
def test_collocation_reference_and_shooting_agree_off_the_box_and_beat_the_constrained_optimum():
    box_cost = run("reference", OVER)[1].cost
    costs = {}
    for name in ("collocation", "reference", "shooting-scipy"):
        out, ev = run(name, FREE)
        assert out.status == "ok" and ev.feasible, (name, out.message)
        assert ev.workspace_excursion > 2.0  # the answer leaves the box by about 2.2 m
        costs[name] = ev.cost
    assert costs["collocation"] == pytest.approx(costs["reference"], rel=REL)
    assert costs["shooting-scipy"] == pytest.approx(costs["reference"], rel=REL)
    assert costs["reference"] < box_cost * (1 - 0.05)  # 14.087 against 15.379 in the box


def test_the_reference_grows_its_domain_while_the_answer_touches_its_edge():
    out, ev = run("reference", FREE, {"domain_margin": 0.05})
    assert out.status == "ok" and out.info["domain_grown"] == [0.05, 0.1, 0.2]
    box = out.info["domain"]
    # The workspace grown by 0.4 x its side, 4 m: +-9 m, in the solver's units of 1/3 m (10 m side / the paper's
    # 30 m, mintex.physics.scaling).
    assert np.allclose(box, [[-27.0, 27.0], [-27.0, 27.0]], rtol=1e-12)
    assert out.info["domain_clearance"] > 0.1
    default = run("reference", FREE)[1]
    assert ev.cost == pytest.approx(default.cost, rel=1e-9)
    touching, _ = run("reference", FREE, {"domain_margin": 0.02})  # 3 doublings are not enough: said so
    assert "still at the edge of the domain grown 3 times" in touching.message


def test_the_lower_bound_covers_the_paths_that_leave():
    cost = run("reference", FREE)[1].cost
    lb = free_lower_bound(FREE, cost, n=201)
    assert lb.value <= cost and lb.value == min(lb.inside, lb.leave)
    assert lb.leave >= cost * (1 - 1e-12)  # the box was grown until leaving it cannot pay
    rate = (FREE.lam + FREE.field.lower_bound()) / FREE.speed
    assert leave_bound(FREE, lb.box) == pytest.approx(
        rate * (edge_distance(lb.box, FREE.x0) + edge_distance(lb.box, FREE.xf)), rel=1e-15)
    # The constrained bound is above the unconstrained optimum: it does not hold without the box.
    assert lower_bound(OVER, n=201).value > cost
    tight = free_lower_bound(FREE, 0.0, n=201)  # a box too small: the leave bound is the weaker one
    assert tight.value == tight.leave < tight.inside


def test_a_run_states_its_mode_and_resume_keeps_it(tmp_path):
    out = tmp_path / "run"
    args = ["--field", "paper-static", "--trials", "1", "--solvers", "collocation", "--no-progress",
            "--out", str(out)]
    assert run_main(compare.main, [*args, "--box-constraint", "false"], prog="x") == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["problem"]["box_constraint"] is False
    assert json.loads((out / "problem.json").read_text())["box_constraint"] is False
    assert run_main(compare.main, [*args, "--resume"], prog="x") == 2  # the constrained problem: another run


def test_paper_pair_one_leaves_the_box_by_3_m_and_costs_less():
    """The issue's example, make-benchmark static trial 1: 6.038 in the box, 5.395 without it."""
    from mintex.problem.pairs import sample_pairs

    start, goal = sample_pairs(paper_problem().workspace, 2, 0)[1]
    prob = paper_problem().with_endpoints(start, goal)
    box = run("shooting-scipy", prob)[1]
    free = run("shooting-scipy", prob.with_box_constraint(False))[1]
    assert box.cost == pytest.approx(6.038192, abs=1e-5) and box.feasible
    assert free.cost == pytest.approx(5.395253, abs=1e-5) and free.feasible
    assert free.workspace_excursion == pytest.approx(3.05, abs=0.01)


def test_a_problem_with_the_key_false_is_not_equal_to_one_without():
    assert FREE != OVER and dataclasses.replace(FREE, box_constraint=True) == OVER


def test_mintex_solve_answers_the_unconstrained_problem_and_its_plot_shows_the_path(tmp_path, capsys):
    from mintex.report.plotting import frame

    path = tmp_path / "p.json"
    path.write_text(FREE.dumps())
    plot = tmp_path / "t.png"
    assert run_main(solve.main, [str(path), "--solver", "collocation", "--plot", str(plot)], prog="x") == 0
    row = json.loads(capsys.readouterr().out)
    assert row["feasible"] and row["workspace_excursion"] > 2.0 and plot.stat().st_size > 0
    out, _ = run("collocation", FREE)
    (a, b), (c, d) = frame(FREE, [out.trajectory])
    assert (a, b) == WS[0] and d > out.trajectory.x[:, 1].max() > 7.0  # grown over the top wall only
    assert frame(OVER, [out.trajectory]) == WS  # the constrained problem is framed by its box
