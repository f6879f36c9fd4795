"""Conditioned solvers (pinn-x0, pinn-pair: PMP-trained; nn-x0, nn-pair: fitted to fast-marching
paths) and the training command: small, CPU-only trainings."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch  # noqa: E402 - a declared dependency: missing fails, never skips

from mintex import solve as solve_cli  # noqa: E402
from mintex import train as train_cli  # noqa: E402
from mintex.neural import conditioned as C  # noqa: E402
from mintex.neural.pinn import conditioned_model as M  # noqa: E402
from mintex.neural.pinn import conditioned_train as T  # noqa: E402
from mintex.physics.evaluate import evaluate  # noqa: E402
from mintex.problem import threat  # noqa: E402
from mintex.problem.presets import paper_problem  # noqa: E402
from mintex.problem.spec import Field, Problem  # noqa: E402
from mintex.run import solvers  # noqa: E402
from mintex.run.cli import run_main  # noqa: E402
from mintex.run.options import OptionError  # noqa: E402

TINY = {"epochs": 15}  # on top of the smoke preset: seconds, quality irrelevant
# A small fast-marching fit (nn-* smoke, or the pinn-* warm start in a test): seconds.
SMALL_FMM = {"warm_epochs": 60, "warm_batch": 32, "warm_goals": 4, "warm_paths": 64, "warm_grid": 61}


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
    cfg = C.PinnPair.check_options("smoke", {"epochs": 5, "seed": 3})
    a, _ = T.train_model("pair", prob, cfg)
    b, _ = T.train_model("pair", prob, cfg)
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
    with pytest.raises(OptionError, match="option 'widht': unknown for pinn-pair"):
        C.PinnPair.check_options("fast", {"widht": 3})
    with pytest.raises(OptionError, match="expected int"):
        C.PinnPair.check_options("fast", {"epochs": "many"})
    with pytest.raises(OptionError, match=r"option epochs = 0: must be >= 1 \(pinn-x0 is trained on the PMP"):
        C.PinnX0.check_options("fast", {"epochs": 0})
    with pytest.raises(OptionError, match="option w_costate = -1.0: must be >= 0"):
        C.PinnX0.check_options("fast", {"w_costate": -1})
    with pytest.raises(OptionError, match="option warm_start = 'none': choose fmm or line"):
        C.PinnX0.check_options("fast", {"warm_start": "none"})
    for key in ("epochs", "w_costate", "lr", "warm_start", "costate_width"):  # nn-* have no PMP stage
        with pytest.raises(OptionError, match=f"option '{key}': unknown for nn-pair"):
            C.NnPair.check_options("fast", {key: 1})
    with pytest.raises(OptionError, match="option warm_epochs = 0: must be >= 1"):
        C.NnX0.check_options("fast", {"warm_epochs": 0})
    with pytest.raises(ValueError, match="preset 'line': nn-x0 has presets fast, smoke"):
        C.NnX0.check_options("line", {})
    assert C.PinnPair.check_options("smoke", {"lr": 1}).lr == 1.0


@pytest.mark.parametrize("name", ["nn-x0", "nn-pair", "pinn-x0", "pinn-pair"])
def test_conditioned_solvers_are_registered_with_honest_descriptions(name):
    entry = solvers.discover()[name]
    cls = entry.cls
    assert entry.module == "mintex.neural.conditioned" and cls.conditioned
    assert cls.presets == tuple(cls.preset_overrides)  # presets are the override dicts' names
    desc = cls.description
    assert ("start and goal" if name.endswith("-pair") else "conditioned on the start") in desc
    if name.startswith("nn-"):
        assert cls.presets == ("fast", "smoke")
        assert "trained on fast-marching paths (supervised), not on the PMP conditions" in desc
        assert "PINN" not in desc
        for preset in cls.presets:
            assert cls.check_options(preset, {}).stages == ("fmm",)
    else:
        assert cls.presets == ("fast", "line", "smoke")
        assert desc.startswith("PINN") and "fast-marching warm start" in desc
        assert "every parameter trained on the PMP losses" in desc


@pytest.mark.parametrize("name", ["pinn-x0", "pinn-pair"])
def test_pinn_presets_train_the_pmp_losses_with_the_costate_terms(name):
    cls = solvers.get(name)
    fast = cls.check_options(None, {})  # the default preset
    assert cls.presets[0] == "fast" and fast.stages == ("fmm", "pmp")
    assert fast.epochs > 0 and fast.w_costate > 0  # L5 + L6 (co-state dynamics) are trained
    for preset in cls.presets:
        cfg = cls.check_options(preset, {})
        assert "pmp" in cfg.stages and cfg.epochs > 0 and cfg.w_costate > 0, preset
        assert cfg.costate_shape is not None
    assert cls.check_options("line", {}).stages == ("pmp",)


@pytest.mark.parametrize("kind", ["x0", "pair"])
def test_pmp_stage_changes_every_parameter_from_its_warm_start_value(kind):
    """pinn-*: the warm start fits the path and tf networks; the PMP stage then trains every
    parameter (path, co-state, tf networks and the adaptive-sine scales) on the PMP loss."""
    prob = paper_problem("paper-static")
    cls = C.PinnX0 if kind == "x0" else C.PinnPair
    cfg = cls.check_options("smoke", {"warm_start": "fmm", **SMALL_FMM, "epochs": 20})
    goal = tuple(prob.goal) if kind == "x0" else None
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(1)
    model = M.build_model(kind, cfg, prob)
    init = {n: p.detach().clone() for n, p in model.named_parameters()}
    T.fit_teacher_paths(model, kind, prob, goal, cfg, gen, "cpu", torch.float32)
    warm = {n: p.detach().clone() for n, p in model.named_parameters()}
    assert all(torch.equal(warm[n], init[n]) for n in warm if n.startswith("costate."))  # the fit leaves N_p
    assert not torch.equal(warm["path.0.weight"], init["path.0.weight"])
    T.pmp_stage(model, kind, prob, goal, cfg, gen, "cpu", torch.float32)
    groups = {n.split(".")[0] for n in warm}
    assert groups == {"path", "costate", "tf_head"}
    unchanged = [n for n, p in model.named_parameters() if torch.equal(p.detach(), warm[n])]
    assert unchanged == [], unchanged
    assert any(n.endswith(".alpha") for n in warm)  # adaptive sine scales are parameters, trained too
    _, info = T.train_model(kind, prob, cfg, goal=goal)  # the same check is recorded by every training
    assert info["stages"] == ["fmm", "pmp"] and info["pmp_unchanged"] == []
    assert info["pmp_parameters"] == len(warm) and info["steps"] == cfg.warm_epochs + cfg.epochs


def test_nn_solver_is_the_fast_marching_fit_alone(tmp_path):
    prob = paper_problem("paper-static")
    solver = C.NnPair(prob, "smoke", {})
    model, info = solver.models[None]
    assert info["stages"] == ["fmm"] and info["epochs"] == 0 and info["physics_s"] == 0.0
    assert model.costate is None  # analytic co-states: p = -(lam + c)/v (cos psi, sin psi)
    goals = STARTS[::-1] * 0.9 + 1.0
    trajs = solver.solve_batch(STARTS, goals)
    for s, g, traj in zip(STARTS, goals, trajs):  # exact end points, analytic co-states
        np.testing.assert_allclose(traj.x[[0, -1]], [s, g], atol=1e-12)
        u = np.stack([np.cos(traj.psi), np.sin(traj.psi)], -1)
        c = threat.value(prob.field, traj.x[:, 0], traj.x[:, 1], traj.t)
        np.testing.assert_allclose(traj.p, -(prob.lam + c)[:, None] / prob.speed * u, atol=1e-12)
    path = tmp_path / "nn.pt"
    solver.save(path)
    again = C.NnPair(prob, "smoke", {"checkpoint": str(path)})
    for a, b in zip(again.solve_batch(STARTS, goals), trajs):
        np.testing.assert_array_equal(a.x, b.x)
    with pytest.raises(ValueError, match="trained for nn-pair, not pinn-pair"):
        C.PinnPair(prob, "smoke", {"checkpoint": str(path)})


def test_a_checkpoint_without_the_pmp_stage_is_not_loaded_as_a_pinn(tmp_path):
    prob = paper_problem("paper-static")
    cfg = C.PinnX0.check_options("smoke", {})
    model = M.build_model("x0", cfg, prob)
    path = tmp_path / "old.pt"
    M.save_checkpoint(path, "pinn-x0", model, dataclasses.replace(cfg, epochs=0), prob, prob.goal, {})
    with pytest.raises(ValueError, match=r"its config does not fit pinn-x0 \(option epochs = 0: must be >= 1"):
        C.PinnX0(prob, "smoke", {"checkpoint": str(path)})


def test_train_cli_bad_input_exits_2_with_one_line(capsys, tmp_path):
    out = str(tmp_path / "m.pt")
    bad = [
        ["--solver", "pinn-x0", "--field", "paper-static", "--out", out, "--option", "bogus=1"],
        ["--solver", "pinn-x0", "--field", "no-such-field", "--out", out],
        ["--solver", "pinn-x1", "--field", "paper-static", "--out", out],
        ["--solver", "pinn-x0", "--field", "paper-static", "--out", out, "--goal", "99", "0"],
        ["--solver", "pinn-pair", "--field", "paper-static", "--out", out, "--goal", "1", "0"],
        ["--solver", "nn-pair", "--field", "paper-static", "--out", out, "--goal", "1", "0"],
        ["--solver", "nn-pair", "--field", "paper-static", "--out", out, "--preset", "line"],
        ["--solver", "nn-x0", "--field", "paper-static", "--out", out, "--option", "w_costate=0.1"],
        ["--solver", "pinn-x0", "--field", "paper-static", "--out", out, "--epochs", "0"],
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


def test_train_cli_trains_an_nn_pair_model(capsys, tmp_path):
    ck = tmp_path / "pair.pt"
    argv = ["--solver", "nn-pair", "--field", "paper-static", "--out", str(ck), "--preset", "smoke",
            "--epochs", "30", "--quiet"]
    assert run_main(train_cli.main, argv) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["stages"] == ["fmm"] and line["warm_epochs"] == 30 and line["epochs"] == 0 and ck.is_file()
    assert torch.load(ck, weights_only=True)["solver"] == "nn-pair"


def test_fast_marching_teacher_paths_are_straight_on_a_uniform_field():
    prob = uniform_problem()
    starts = np.array([[-12.0, -12.0], [12.0, -10.0], [-11.0, 9.0]])
    paths = T.fmm_paths(prob, starts, prob.goal, 33, grid=101)
    assert paths.shape == (3, 33, 2)
    for s, path in zip(starts, paths):
        g = np.array(prob.goal)
        e, r = (g - s) / np.linalg.norm(g - s), path - s
        assert np.abs(e[0] * r[:, 1] - e[1] * r[:, 0]).max() < 0.3  # within one grid cell of the line
        np.testing.assert_allclose(path[0], s) and np.testing.assert_allclose(path[-1], g, atol=0.5)


def test_fast_marching_fit_trains_and_detours_around_a_peak():
    """One peak just below the start-goal line: the nn-x0 path (fitted to fast-marching paths)
    detours above it and costs much less than the straight line."""
    from mintex.problem.spec import RBF

    peak = RBF(2.0, (0.0, -0.7), ((0.5, 0.0), (0.0, 0.5)))
    prob = Problem(((-15.0, 15.0), (-15.0, 15.0)), 10.0, 0.0, Field("static", (peak,), 1.0, 5.0),
                   (-10.0, 0.0), (10.0, 0.0))
    opts = {"warm_grid": 81, "warm_paths": 64, "warm_epochs": 300, "width": 32, "warm_batch": 64}
    solver = C.NnX0(prob, "smoke", opts)
    traj = solver.solve(prob).trajectory
    ev = evaluate(prob, traj)
    line = prob.with_endpoints(prob.start, prob.goal)
    cfg = C.NnX0.check_options("smoke", {})
    straight = M.answer(M.build_model("x0", cfg, line), line, [line.start], [line.goal], cfg)[0]
    assert traj.x[:, 1].max() > 1.5  # a real detour, above the peak
    assert ev.cost < 0.8 * evaluate(prob, straight).cost


def test_candidates_answer_from_the_query_endpoints_and_never_cost_more_than_the_plain_answer(pair_solver):
    # The candidate search ranks k re-anchored answers on a coarse tau grid and keeps the cheapest:
    # it still starts and ends at the query, and (ranked on a fine grid) is never dearer than no search.
    prob = paper_problem("paper-static")
    goals = np.array([[10.0, 8.0], [-9.0, 12.0], [11.0, -12.0], [-12.0, 3.0]])
    answers = {}
    for k, nt in ((0, 11), (8, 101)):
        cfg = dataclasses.replace(pair_solver.cfg, candidates=k, candidate_n_tau=nt, candidate_radius=3.0)
        answers[k] = M.answer(pair_solver.models[None][0], prob, STARTS, goals, cfg)
    for s, g, plain, searched in zip(STARTS, goals, answers[0], answers[8]):
        np.testing.assert_allclose(searched.x[0], s)
        np.testing.assert_allclose(searched.x[-1], g)
        p = prob.with_endpoints(s, g)
        assert evaluate(p, searched).cost <= evaluate(p, plain).cost * (1 + 1e-3)
    assert pair_solver.cfg.candidate_radius == 3.0  # the pinn-pair default (pinn-x0: 1 m)
