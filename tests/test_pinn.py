"""Tests of the per-pair PINN ``pinn`` (mintex/neural/per_pair.py, recipes.py and pinn/)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch  # noqa: E402 - a declared dependency: missing fails, never skips

from mintex.neural.pinn.common import ExactBCModel  # noqa: E402
from mintex.neural.pinn.losses import Annealer, paper_weights, pmp_terms  # noqa: E402
from mintex.neural.pinn.networks import default_device, mlp, mlp_tangent  # noqa: E402
from mintex.neural.recipes import make_config, train  # noqa: E402
from mintex.physics.evaluate import evaluate  # noqa: E402
from mintex.problem.presets import paper_problem  # noqa: E402
from mintex.problem.spec import Field, Problem  # noqa: E402
from mintex.problem.trajectory import Trajectory  # noqa: E402
from mintex.run import solvers  # noqa: E402
from tests.known_problems import PEAK  # noqa: E402

LAM, BASE, V = 0.5, 2.0, 10.0


def uniform_problem(start=(-8.0, -5.0), goal=(9.0, 6.0)) -> Problem:
    return Problem(((-15.0, 15.0), (-15.0, 15.0)), V, LAM, Field("static", (), BASE, 5.0), start, goal)


def test_loss_terms_vanish_on_the_exact_straight_line():
    prob = uniform_problem()
    tau = torch.linspace(0, 1, 64, dtype=torch.float64)
    d = torch.tensor(prob.xf, dtype=torch.float64) - torch.tensor(prob.x0, dtype=torch.float64)
    dist = float(d.norm())
    tf = torch.tensor(dist / V, dtype=torch.float64)
    psi = torch.full_like(tau, math.atan2(float(d[1]), float(d[0])))
    mag = -(LAM + BASE) / V  # H = 0 and dH/dpsi = 0: p = -(lam + c)/v (cos psi, sin psi)
    x1, x2 = prob.x0[0] + tau * float(d[0]), prob.x0[1] + tau * float(d[1])
    zero = torch.zeros_like(tau)
    terms = pmp_terms(prob, tau, tf, x1, x2, psi, mag * torch.cos(psi), mag * torch.sin(psi),
                      zero + float(d[0]), zero + float(d[1]), zero, zero, dpsi=zero)
    for k in [f"L{i}" for i in range(1, 10)]:
        assert float(terms[k]) < 1e-24, (k, float(terms[k]))
    assert float(terms["L10"]) == pytest.approx((LAM + BASE) * dist / V, rel=1e-12)
    # a wrong heading is seen by L3, L4 and L7
    bad = pmp_terms(prob, tau, tf, x1, x2, psi + 0.1, mag * torch.cos(psi), mag * torch.sin(psi),
                    zero + float(d[0]), zero + float(d[1]), zero, zero, dpsi=zero)
    assert float(bad["L3"]) + float(bad["L4"]) > 1e-2 and float(bad["L7"]) > 1e-2


def test_tangent_and_jvp_derivatives_equal_autograd():
    prob = paper_problem("paper-time-varying", (-10.0, -10.0), (10.0, 8.0))
    tau = torch.linspace(0, 1, 33, dtype=torch.float64)[:, None]
    for mode in ("tangent", "jvp"):
        torch.manual_seed(3)
        model = ExactBCModel(prob, 64, 3, "tanh", 2.7, mode).double()
        y, dy = model.outputs_rates(tau)
        t = tau.clone().requires_grad_(True)
        x1, x2, psi, p1, p2, _ = model(t)
        for k, out in enumerate((x1, x2, psi, p1, p2)):
            (g,) = torch.autograd.grad(out.sum(), t, retain_graph=True)
            assert torch.allclose(y[:, k], out, atol=1e-12)
            assert torch.allclose(dy[:, k], g[:, 0], atol=1e-10), (mode, k)
    for act in ("sine", "silu", "tanh"):  # the hand-written tangent for every activation
        net = mlp(1, 3, 8, 2, act).double()
        s = tau.clone().requires_grad_(True)
        h, dh = mlp_tangent(net, s, torch.ones_like(s))
        ref = torch.stack([torch.autograd.grad(net(s)[:, k].sum(), s)[0][:, 0] for k in range(3)], 1)
        assert torch.allclose(dh, ref, atol=1e-10), act


def test_paper_preset_logs_every_term(tmp_path):
    prob = paper_problem("paper-static")
    curve = tmp_path / "curve.csv"
    cfg = make_config("paper", {"epochs": 3, "anneal": True, "curve": str(curve), "n_points": 64})
    res = train(prob, "paper", cfg)
    assert res.epochs == 3 and len(res.history) == 3
    header = curve.read_text().splitlines()[0].split(",")
    assert all(f"L{k}" in header for k in range(1, 11))
    assert res.t.shape == (512,) and res.p.shape == (512, 2) and np.isfinite(res.x).all()
    assert paper_weights("time_varying")["L2"] == 0 and paper_weights("static")["L1"] == 100


def test_annealer_update_matches_a_hand_computed_value():
    # a tiny network y = a * tanh(b * tau) with terms L1 = mean(y^2), L3 = mean((y - 1)^2), L8 = y(0)^2 + a^2
    a = torch.nn.Parameter(torch.tensor(0.5, dtype=torch.float64))
    b = torch.nn.Parameter(torch.tensor(2.0, dtype=torch.float64))
    tau = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    y = a * torch.tanh(b * tau)
    terms = {"L1": (y ** 2).mean(), "L3": ((y - 1) ** 2).mean(), "L8": y[0] ** 2 + a ** 2, "L2": (y ** 4).mean()}
    ann = Annealer({"L1": 100.0, "L3": 1.0, "L8": 50.0, "L2": 0.0}, alpha=0.9, ref="L1", every=10)
    # by hand: g = tanh(b tau), dy/da = g, dy/db = a tau (1 - g^2)
    g = np.tanh(2.0 * np.array([0.0, 0.5, 1.0]))
    yv, da, db = 0.5 * g, g, 0.5 * np.array([0.0, 0.5, 1.0]) * (1 - g ** 2)
    grad_ref = 100.0 * np.array([np.mean(2 * yv * da), np.mean(2 * yv * db)])  # of w_ref L_ref
    grad_l3 = np.array([np.mean(2 * (yv - 1) * da), np.mean(2 * (yv - 1) * db)])
    grad_l8 = np.array([2 * yv[0] * da[0] + 2 * 0.5, 2 * yv[0] * db[0]])
    hat3 = np.abs(grad_ref).max() / np.abs(grad_l3).mean()
    hat8 = np.abs(grad_ref).max() / np.abs(grad_l8).mean()
    out = ann.update(terms, [a, b])
    assert out["L3"] == pytest.approx(0.9 * 1.0 + 0.1 * hat3, rel=1e-12)
    assert out["L8"] == pytest.approx(0.9 * 50.0 + 0.1 * hat8, rel=1e-12)
    assert out["L1"] == 100.0 and out["L2"] == 0.0  # the reference keeps its weight; a zero weight stays 0
    for _ in range(9):  # the next nine calls leave the weights alone, the tenth moves them again
        assert ann.update(terms, [a, b])["L3"] == out["L3"]
    assert ann.update(terms, [a, b])["L3"] != pytest.approx(0.9 * 1.0 + 0.1 * hat3, rel=1e-12)


def test_table_one_weights_are_the_papers():
    s, tv = paper_weights("static"), paper_weights("time_varying")
    assert [s[f"L{k}"] for k in range(1, 10)] == [100, 1, 1, 1, 50, 50, 1, 50, 50]
    assert [tv[f"L{k}"] for k in range(1, 10)] == [100, 0, 2, 2, 200, 200, 75, 50, 50]
    assert s["L10"] == 1.0 and make_config("paper").anneal
    assert make_config("paper").w_l10 == 0.0  # reading r7 of the screen: no L10

def test_options_are_checked_and_config_is_resolved():
    cls = solvers.get("pinn")
    assert cls.presets == ("fast", "paper", "smoke")
    prob = uniform_problem()
    s = cls(prob)
    assert s.preset == "fast" and s.config()["dtype"] == "float64" and s.config()["preset"] == "fast"
    assert cls(prob, "paper", {"seed": 4}).config()["seed"] == 4
    assert s.config()["w_workspace"] > 0 and cls(prob, "paper").config()["w_workspace"] == 0  # paper: off
    with pytest.raises(ValueError, match="unknown"):
        cls(prob, "fast", {"epochs": 3})  # an option of the paper preset only
    with pytest.raises(ValueError, match="expected int"):
        cls(prob, "paper", {"epochs": "many"})
    with pytest.raises(ValueError, match="refine_fallbacks"):
        cls(prob, "fast", {"refine_fallbacks": -1})


def test_cuda_paths_not_taken_on_cpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert default_device().type == "cpu"
    cls = solvers.get("pinn")
    with pytest.raises(ValueError, match="CUDA"):
        cls(uniform_problem(), "smoke", {"device": "cuda"})
    res = train(uniform_problem(), "smoke", make_config("smoke", {"n_points": 32, "candidate_iters": 2,
                                                                  "refine_iters": 2}))
    assert isinstance(res.x, np.ndarray) and res.x.shape == (512, 2)


def test_cli_smoke_prints_the_standard_json(tmp_path):
    path = tmp_path / "problem.json"
    path.write_text(json.dumps(uniform_problem().to_json()))
    proc = subprocess.run([sys.executable, "-m", "mintex.solve", str(path), "--solver", "pinn",
                           "--preset", "smoke"], capture_output=True, text=True, timeout=300)
    rec = json.loads(proc.stdout)
    assert proc.returncode in (0, 1), proc.stderr
    assert rec["solver"] == "pinn" and rec["preset"] == "smoke" and rec["status"] == "ok"
    assert rec["costate_source"] == "solver" and set(rec["residuals"]) == {f"L{k}" for k in range(1, 10)}
    assert rec["cost"] > 0 and rec["iterations"] > 0


def _one_peak_problem(time_varying=False) -> Problem:
    from mintex.problem.spec import RBF

    peak = RBF(1.5, (0.5, 1.0), ((0.3, 0.0), (0.0, 0.3)))
    kind = "time_varying" if time_varying else "static"
    return Problem(((-15.0, 15.0), (-15.0, 15.0)), V, 0.0, Field(kind, (peak,), 1.0, 5.0),
                   (-9.0, -2.0), (9.0, 3.0))


SMALL_FAST = {"width": 32, "detours": [0.3, -0.3], "s_detours": [], "candidate_iters": 60, "refine_iters": 300}


def test_fast_pinn_on_a_uniform_field_reaches_the_straight_line_with_h_zero():
    prob = uniform_problem()
    res = train(prob, "fast", make_config("fast", SMALL_FAST))
    ev = evaluate(prob, Trajectory(res.t, res.x, res.psi, res.p))
    exact = (LAM + BASE) * math.dist(prob.x0, prob.xf) / V
    assert ev.cost == pytest.approx(exact, rel=1e-5) and ev.feasible
    assert ev.tf == pytest.approx(math.dist(prob.x0, prob.xf) / V, rel=1e-5)
    d = np.array(prob.xf) - np.array(prob.x0)
    normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    assert np.abs((res.x - np.array(prob.x0)) @ normal).max() < 1e-3  # both 0.3 bulges were removed
    ham = LAM + BASE + V * (res.p[:, 0] * np.cos(res.psi) + res.p[:, 1] * np.sin(res.psi))
    assert np.abs(ham).max() < 1e-3 and res.terms["L1"] < 1e-8  # H = 0 on a static field


def test_fast_pinn_trains_every_parameter_on_the_pmp_loss():
    # one loss for all parameters: path, heading / co-state network and tf all move from their start
    prob = _one_peak_problem()
    cfg = make_config("fast", {**SMALL_FAST, "detours": [0.3], "candidate_iters": 5, "refine_iters": 5})
    res = train(prob, "fast", cfg)
    stages = [h["stage"] for h in res.history]
    assert stages[0].startswith("candidates") and stages[-1].startswith("refine")
    assert res.info["moved"] == {"path": True, "heading_costate": True, "tf": True}


def test_fast_pinn_on_one_peak_reaches_the_shooting_extremal():
    prob = _one_peak_problem()
    shoot = solvers.get("shooting-scipy")(prob).run(prob)
    assert shoot.status == "ok"
    best = evaluate(prob, shoot.trajectory).credited_cost
    res = train(prob, "fast", make_config("fast", SMALL_FAST))
    ev = evaluate(prob, Trajectory(res.t, res.x, res.psi, res.p))
    assert ev.feasible and abs(ev.credited_cost - best) <= 1e-3 * best, (ev.credited_cost, best)


def test_paper_tangent_terms_equal_the_autograd_ones():
    from mintex.neural.pinn.paper import PaperConfig, PaperModel, paper_terms

    for field in ("paper-static", "paper-time-varying"):
        prob = paper_problem(field)
        torch.manual_seed(1)
        model = PaperModel(prob, PaperConfig(state_width=16, costate_width=16, costate_depth=2)).double()
        tau = torch.linspace(0, 1, 64, dtype=torch.float64)[:, None]
        fwd, _ = paper_terms(prob, model, tau, "tangent")
        ref, _ = paper_terms(prob, model, tau.clone().requires_grad_(True), "autograd")
        for k in ref:
            assert float(fwd[k]) == pytest.approx(float(ref[k]), rel=1e-10, abs=1e-300), (field, k)


@pytest.mark.parametrize("name, key, small", [
    ("pinn", "seed", {"candidate_iters": 5, "refine_iters": 5, "n_points": 32, "candidate_points": 32}),
    ("pinn-shooting", "pinn_seed", {"pinn_candidate_iters": 5, "pinn_refine_iters": 5, "pinn_n_points": 32}),
])
def test_a_reseeded_network_answers_as_one_built_with_that_seed(name, key, small):
    """What lets a repeated per-pair network keep one build (Solver.seed_at_solve)."""
    solvers.discover()
    cls = solvers.get(name)
    assert cls.seed_at_solve and cls.seed_option == key
    reseeded = cls(PEAK, "smoke", small)
    reseeded.reseed(5)
    a = reseeded.run(PEAK)
    b = cls(PEAK, "smoke", {**small, key: 5}).run(PEAK)
    c = cls(PEAK, "smoke", small).run(PEAK)
    assert a.status == b.status == "ok" and reseeded.config()[key] == 5
    assert np.array_equal(a.trajectory.x, b.trajectory.x) and not np.array_equal(a.trajectory.x, c.trajectory.x)


def test_keep_best_returns_the_cheapest_feasible_replay_and_never_an_untrained_fit():
    from mintex.neural.recipes import keep_best
    from mintex.problem.trajectory import Checkpoint

    prob = Problem(((-15.0, 15.0), (-15.0, 15.0)), 10.0, 0.5, Field("static", (), 2.0, 5.0),
                   (-10.0, -10.0), (10.0, 8.0))
    tf = prob.distance / prob.speed
    t = np.linspace(0.0, tf, 80)
    line = Trajectory(t, prob.x0 + np.outer(t / tf, prob.xf - prob.x0),
                      np.full(80, math.atan2(*(prob.xf - prob.x0)[::-1])))
    bent = Trajectory(t, line.x, line.psi + 0.3)  # its replay misses the goal by metres
    slow = Trajectory(t * 1.2, line.x, line.psi)  # flies past the goal: infeasible too
    # The final answer misses: a feasible trained checkpoint is kept, never the fit.
    traj, info = keep_best(prob, bent, [Checkpoint(0.1, line, "fit"), Checkpoint(0.2, slow, "candidates"),
                                        Checkpoint(0.3, line, "refine")])
    assert traj is line and info["kept"] == "refine"
    assert [r[0] for r in info["replays"]] == ["candidates", "refine", "final"]
    assert [r[1] for r in info["replays"]] == [False, True, False]
    # Nothing feasible but the fit: the final answer stays.
    traj, info = keep_best(prob, bent, [Checkpoint(0.1, line, "fit")])
    assert traj is bent and info["kept"] == "final"
    # A feasible final answer that is the cheapest stays the answer, and so does one that ties.
    traj, info = keep_best(prob, line, [Checkpoint(0.2, bent, "refine")])
    assert traj is line and info["kept"] == "final"
    twin = Trajectory(line.t, line.x, line.psi)
    traj, info = keep_best(prob, line, [Checkpoint(0.2, twin, "refine")])
    assert traj is line and info["kept"] == "final"
    # Answers already replayed (known) are not replayed again, and the info says whether one is feasible.
    known = {"refine": (False, 1.0, False)}  # (feasible, credited cost, best-eligible)
    traj, info = keep_best(prob, bent, [Checkpoint(0.3, line, "refine")], known)
    assert traj is bent and info["kept"] == "final" and not info["feasible"]
    assert set(known) == {"refine", "final"} and known["final"][0] is False
    # In a constraining box, an answer whose samples leave it (feasible within the tolerance) is kept only when
    # no answer that keeps to the box is feasible, however cheap.
    boxed = Problem(((-10.0, 10.0), (-15.0, 15.0)), 10.0, 0.5, Field("static", (), 2.0, 5.0),
                    (-10.0, -10.0), (10.0, 8.0))
    out_x = line.x + np.array([-0.02, 0.0]) * np.sin(np.linspace(0, np.pi, 80))[:, None]  # 2 cm out at x = -10
    outside = Trajectory(t, out_x, line.psi)
    known = {"refine": (True, 0.5, False), "final": (True, 0.9, True)}  # the checkpoint cheaper, but out
    traj, info = keep_best(boxed, line, [Checkpoint(0.3, outside, "refine")], known)
    assert traj is line and info["kept"] == "final"
    known = {"refine": (True, 0.5, False), "final": (False, 0.9, True)}  # the in-box answer infeasible
    traj, info = keep_best(boxed, line, [Checkpoint(0.3, outside, "refine")], known)
    assert traj is outside and info["kept"] == "refine"


def test_fast_pinn_refines_the_next_candidates_while_no_answer_is_feasible(monkeypatch):
    from mintex.neural.pinn import keep
    from mintex.physics.evaluate import replay_check

    def only_fallbacks(problem, traj):  # every answer infeasible until the second fallback's
        ev = replay_check(problem, traj)
        ev.feasible = bool(getattr(traj, "second_fallback", False))
        return ev

    monkeypatch.setattr(keep, "replay_check", only_fallbacks)
    from mintex.neural.pinn import fast

    real = fast.trajectory_of

    def tagged(model, *a):  # tag the answers of the second fallback's network
        traj = real(model, *a)
        if traj is not None and getattr(model, "tag", False):
            traj.second_fallback = True
        return traj

    monkeypatch.setattr(fast, "trajectory_of", tagged)
    real_refine = fast._refine

    def refine(problem, cfg, model, tau, rec, history, t0, prefix=""):
        model.tag = prefix == "fallback2:"
        return real_refine(problem, cfg, model, tau, rec, history, t0, prefix)

    monkeypatch.setattr(fast, "_refine", refine)
    prob = paper_problem("paper-static", (-10.0, -10.0), (10.0, 8.0))
    cfg = make_config("smoke", {"detours": (0.0, 0.5, -0.5), "refine_fallbacks": 2})
    res = train(prob, "smoke", cfg)
    assert res.info["kept"].startswith("fallback2:") and res.info["feasible"]
    assert len(res.info["refined"]) == 3 and res.info["candidate"] == res.info["refined"][2]
    assert all(res.info["moved"].values())
    labels = [c.label for c in res.checkpoints]
    assert "fallback1:final" in labels and "fallback2:final" in labels
    assert sum(1 for s in res.history if s["stage"].startswith("fallback1:")) > 0
    # No fallbacks: the first candidate's refinement only, and its final answer when none is feasible.
    res0 = train(prob, "smoke", make_config("smoke", {"detours": (0.0, 0.5, -0.5), "refine_fallbacks": 0}))
    assert res0.info["kept"] == "final" and not res0.info["feasible"] and len(res0.info["refined"]) == 1
    assert not any(c.label.startswith("fallback") for c in res0.checkpoints)


def test_fast_pinn_answer_does_not_depend_on_returning_its_checkpoints():
    prob = paper_problem("paper-static", (-10.0, -10.0), (10.0, 8.0))
    on = train(prob, "smoke", make_config("smoke", {}))
    off = train(prob, "smoke", make_config("smoke", {"checkpoints": False}))
    assert on.checkpoints and off.checkpoints == []  # made for keep_best either way, returned only when asked
    assert np.array_equal(on.x, off.x) and on.info["kept"] == off.info["kept"]
