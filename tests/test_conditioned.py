"""Conditioned PINNs (pinn-x0, pinn-pair) and the training command: small, CPU-only trainings."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mintex import solve as solve_cli  # noqa: E402
from mintex import train as train_cli  # noqa: E402
from mintex.cli import run_main  # noqa: E402
from mintex.evaluate import evaluate  # noqa: E402
from mintex.pinn import conditioned as C  # noqa: E402
from mintex.presets import paper_problem  # noqa: E402
from mintex.problem import Field, Problem  # noqa: E402

TINY = {"epochs": 15}  # on top of the smoke preset: seconds, quality irrelevant


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def x0_solver():
    return C.PinnX0(paper_problem("paper-static"), "smoke", TINY)


@pytest.fixture(scope="module")
def pair_solver():
    return C.PinnPair(paper_problem("paper-static"), "smoke", TINY)


def uniform_problem(start=(-10.0, -6.0), goal=(9.0, 7.0)) -> Problem:
    return Problem(((-15.0, 15.0), (-15.0, 15.0)), 10.0, 0.5, Field("static", (), 1.0, 5.0), start, goal)


STARTS = np.array([[-12.0, -11.0], [0.5, -13.0], [-3.0, 6.0], [13.0, -2.0]])


def test_checkpoint_round_trip_gives_identical_answers(x0_solver, tmp_path):
    path = tmp_path / "x0.pt"
    x0_solver.save(path)
    again = C.PinnX0(paper_problem("paper-static"), "smoke", {"checkpoint": str(path)})
    assert again.cfg == x0_solver.cfg
    for a, b in zip(x0_solver.solve_batch(STARTS), again.solve_batch(STARTS)):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.psi, b.psi)
        np.testing.assert_array_equal(a.p, b.p)
    ck = torch.load(path, weights_only=True)
    assert ck["goal"] == [10.0, 8.0] and ck["problem"]["field"] == paper_problem().field.to_json()


def test_training_is_seeded():
    prob = paper_problem("paper-static")
    a, _ = C.train_model("pair", prob, C.resolve_config("smoke", {"epochs": 5, "seed": 3}))
    b, _ = C.train_model("pair", prob, C.resolve_config("smoke", {"epochs": 5, "seed": 3}))
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)


@pytest.mark.parametrize("which", ["x0", "pair"])
def test_batch_answers_equal_single_answers(which, x0_solver, pair_solver):
    solver = x0_solver if which == "x0" else pair_solver
    prob = paper_problem("paper-static")
    goals = np.broadcast_to(prob.xf, STARTS.shape) if which == "x0" else STARTS[::-1] * 0.9 + 1.0
    batch = solver.solve_batch(STARTS, goals)
    assert len(batch) == len(STARTS)
    for s, g, traj in zip(STARTS, goals, batch):
        out = solver.solve(prob.with_endpoints(s, g))
        assert out.status == "ok" and out.info["trained_for_this_goal"] is False
        np.testing.assert_allclose(out.trajectory.x, traj.x, atol=1e-5)
        np.testing.assert_allclose(out.trajectory.t, traj.t, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(out.trajectory.x[0], s, atol=1e-12)  # exact end points
        np.testing.assert_allclose(out.trajectory.x[-1], g, atol=1e-12)


def test_checkpoint_for_another_field_is_refused(x0_solver, tmp_path):
    path = tmp_path / "x0.pt"
    x0_solver.save(path)
    other = paper_problem("random:7")
    with pytest.raises(ValueError, match="trained for another field"):
        C.PinnX0(other, "smoke", {"checkpoint": str(path)})
    with pytest.raises(ValueError, match="trained for pinn-x0, not pinn-pair"):
        C.PinnPair(paper_problem("paper-static"), "smoke", {"checkpoint": str(path)})
    out, _, _ = solve_cli.run_solver(C.PinnX0, other, "smoke", {"checkpoint": str(path)})
    assert out.status == "failed" and "another field" in out.message


def test_new_goal_trains_a_new_model_and_says_so(x0_solver):
    prob = paper_problem("paper-static", start=(-10.0, -10.0), goal=(5.0, -12.0))
    out = x0_solver.solve(prob)
    assert out.status == "ok" and out.info["trained_for_this_goal"] is True
    assert "trained a new pinn-x0 model" in out.message
    np.testing.assert_allclose(out.trajectory.x[-1], prob.goal, atol=1e-12)
    assert x0_solver.solve(prob).info["trained_for_this_goal"] is False  # cached per goal
    x0_solver.models.pop((5.0, -12.0))


def test_uniform_field_gives_straight_lines_at_the_exact_cost():
    """On a uniform field the optimum is the straight line, J = (lam + base)|xf - x0|/v."""
    prob = uniform_problem()
    solver = C.PinnPair(prob, "smoke", {"epochs": 60})
    rng = np.random.default_rng(0)
    starts, goals = rng.uniform(-13, 13, (5, 2)), rng.uniform(-13, 13, (5, 2))
    for s, g, traj in zip(starts, goals, solver.solve_batch(starts, goals)):
        p = prob.with_endpoints(s, g)
        e, r = (g - s) / np.linalg.norm(g - s), traj.x - s
        d = e[0] * r[:, 1] - e[1] * r[:, 0]  # signed distance off the line
        assert np.abs(d).max() < 0.05
        ev = evaluate(p, traj)
        exact = (p.lam + 1.0) * p.distance / p.speed
        assert ev.cost == pytest.approx(exact, rel=2e-3)
        assert ev.terminal_miss < 0.01
        assert ev.residuals["L1"] < 1e-4 and ev.residuals["L7"] < 1e-4


def test_options_are_validated():
    with pytest.raises(ValueError, match="option 'widht': unknown"):
        C.resolve_config("fast", {"widht": 3})
    with pytest.raises(ValueError, match="expected int"):
        C.resolve_config("fast", {"epochs": "many"})
    assert C.resolve_config("smoke", {"lr": 1}).lr == 1.0


def test_train_cli_bad_input_exits_2_with_one_line(capsys, tmp_path):
    out = str(tmp_path / "m.pt")
    bad = [
        ["--solver", "pinn-x0", "--field", "paper-static", "--out", out, "--option", "bogus=1"],
        ["--solver", "pinn-x0", "--field", "no-such-field", "--out", out],
        ["--solver", "pinn-x1", "--field", "paper-static", "--out", out],
        ["--solver", "pinn-x0", "--field", "paper-static", "--out", out, "--goal", "99", "0"],
        ["--solver", "pinn-pair", "--field", "paper-static", "--out", out, "--goal", "1", "0"],
    ]
    for argv in bad:
        assert run_main(train_cli.main, argv, prog="mintex.train") == 2
        err = capsys.readouterr().err
        assert err.startswith("mintex.train: error: ") and err.count("\n") == 1, err


def test_train_cli_then_solve_cli_from_the_checkpoint(capsys, tmp_path):
    ck = tmp_path / "x0.pt"
    argv = ["--solver", "pinn-x0", "--field", "paper-static", "--goal", "10", "8", "--out", str(ck),
            "--preset", "smoke", "--epochs", "10", "--seed", "1", "--quiet"]
    assert run_main(train_cli.main, argv) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["goal"] == [10.0, 8.0] and line["epochs"] == 10 and ck.is_file()
    prob = tmp_path / "p.json"
    prob.write_text(paper_problem("paper-static", start=(-8.0, 3.0), goal=(10.0, 8.0)).dumps())
    assert run_main(solve_cli.main, [str(prob), "--solver", "pinn-x0", "--checkpoint", str(ck)]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["status"] == "ok" and rec["terminal_miss"] < 0.5 and rec["cost"] > 0


def test_fast_marching_teacher_paths_are_straight_on_a_uniform_field():
    prob = uniform_problem()
    starts = np.array([[-12.0, -12.0], [12.0, -10.0], [-11.0, 9.0]])
    paths = C.fmm_paths(prob, starts, prob.goal, 33, grid=101)
    assert paths.shape == (3, 33, 2)
    for s, path in zip(starts, paths):
        g = np.array(prob.goal)
        e, r = (g - s) / np.linalg.norm(g - s), path - s
        assert np.abs(e[0] * r[:, 1] - e[1] * r[:, 0]).max() < 0.3  # within one grid cell of the line
        np.testing.assert_allclose(path[0], s) and np.testing.assert_allclose(path[-1], g, atol=0.5)


def test_fast_marching_warm_start_trains_and_detours_around_a_peak():
    """One peak just below the start-goal line: the warm-started path detours above it
    and costs much less than the straight line."""
    from mintex.problem import RBF

    peak = RBF(2.0, (0.0, -0.7), ((0.5, 0.0), (0.0, 0.5)))
    prob = Problem(((-15.0, 15.0), (-15.0, 15.0)), 10.0, 0.0, Field("static", (peak,), 1.0, 5.0),
                   (-10.0, 0.0), (10.0, 0.0))
    opts = {"warm_start": "fmm", "warm_grid": 81, "warm_paths": 64, "warm_epochs": 300, "epochs": 0,
            "width": 32, "warm_batch": 64}
    solver = C.PinnX0(prob, "smoke", opts)
    traj = solver.solve(prob).trajectory
    ev = evaluate(prob, traj)
    line = prob.with_endpoints(prob.start, prob.goal)
    straight = C.answer(C._build_model("x0", C.resolve_config("smoke"), line), line, [line.start], [line.goal],
                        C.resolve_config("smoke"))[0]
    assert traj.x[:, 1].max() > 1.5  # a real detour, above the peak
    assert ev.cost < 0.8 * evaluate(prob, straight).cost


def test_candidates_answer_from_the_query_endpoints_and_never_cost_more_than_the_plain_answer(pair_solver):
    # The candidate search ranks k re-anchored answers on a coarse tau grid and keeps the cheapest:
    # it still starts and ends at the query, and (ranked on a fine grid) is never dearer than no search.
    prob = paper_problem("paper-static")
    goals = np.array([[10.0, 8.0], [-9.0, 12.0], [11.0, -12.0], [-12.0, 3.0]])
    answers = {}
    for k, nt in ((0, 11), (8, 101)):
        cfg = C.dataclasses.replace(pair_solver.cfg, candidates=k, candidate_n_tau=nt, candidate_radius=3.0)
        answers[k] = C.answer(pair_solver.models[None][0], prob, STARTS, goals, cfg)
    for s, g, plain, searched in zip(STARTS, goals, answers[0], answers[8]):
        np.testing.assert_allclose(searched.x[0], s)
        np.testing.assert_allclose(searched.x[-1], g)
        p = prob.with_endpoints(s, g)
        assert evaluate(p, searched).cost <= evaluate(p, plain).cost * (1 + 1e-3)
    assert pair_solver.cfg.candidate_radius == 3.0  # the pinn-pair default (pinn-x0: 1 m)
