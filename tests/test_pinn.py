"""Tests of the single-pair PINN solver ``pinn`` (mintex/pinn/{networks,losses,single,solver}.py)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mintex import solvers  # noqa: E402
from mintex.evaluate import evaluate  # noqa: E402
from mintex.pinn.losses import Annealer, paper_weights, pmp_terms  # noqa: E402
from mintex.pinn.networks import default_device, mlp, mlp_tangent  # noqa: E402
from mintex.pinn.single import FastModel, make_config, train  # noqa: E402
from mintex.presets import paper_problem  # noqa: E402
from mintex.problem import Field, Problem  # noqa: E402
from mintex.trajectory import Trajectory  # noqa: E402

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
        model = FastModel(prob, make_config("fast", {"derivatives": mode}), 2.7).double()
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


def test_short_training_on_a_uniform_field_reaches_the_straight_line():
    prob = uniform_problem()
    cfg = make_config("fast", {"detours": [0.3], "s_detours": [], "path_iters": 60, "refine_iters": 0,
                               "head_iters": 60,
                               "pmp_iters": 40, "n_points": 128, "width": 16})
    res = train(prob, "fast", cfg)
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
    from mintex.problem import RBF

    peak = RBF(2.0, (0.0, 0.0), ((0.5, 0.0), (0.0, 0.5)))
    prob = Problem(((-15.0, 15.0), (-15.0, 15.0)), V, 0.0, Field("static", (peak,), 1.0, 5.0),
                   (-8.0, 0.0), (8.0, 0.0))
    cfg = make_config("fast", {"detours": [0.0, 0.4, -0.4], "s_detours": [], "path_iters": 80, "refine_iters": 0,
                               "head_iters": 0, "pmp_iters": 0, "n_points": 128, "width": 16})
    res = train(prob, "fast", cfg)
    costs = res.info["path_costs"]
    assert abs(costs[1] - costs[2]) < 2e-3 * costs[1]  # the field is symmetric about the line
    straight = (16.0 + 10.0 * math.sqrt(4 * math.pi) * math.erf(4.0)) / V  # through the peak
    assert res.info["path_cost"] == pytest.approx(min(costs)) and min(costs) < 0.5 * straight
    assert np.abs(res.x[:, 1]).max() > 1.0  # it went round the peak


def _edge_problem() -> Problem:
    # start and goal 1 m below the top edge, a peak between them below their line: the
    # cheapest way round it leaves the [-15, 15]^2 box over the top
    from mintex.problem import RBF

    peak = RBF(2.0, (0.0, 11.5), ((0.3, 0.0), (0.0, 0.3)))
    return Problem(((-15.0, 15.0), (-15.0, 15.0)), V, 0.0, Field("static", (peak,), 1.0, 5.0),
                   (-8.0, 14.0), (8.0, 14.0))


EDGE_OPTS = {"s_detours": [], "path_iters": 80, "refine_iters": 40, "head_iters": 60, "n_points": 128,
             "width": 16}


def test_fast_path_stays_inside_the_workspace():
    prob = _edge_problem()
    res = train(prob, "fast", make_config("fast", {**EDGE_OPTS, "detours": [0.0, 0.4, -0.4]}))
    ev = evaluate(prob, Trajectory(res.t, res.x, res.psi, res.p))
    assert ev.workspace_excursion <= 0.05 and ev.feasible
    assert res.x[:, 1].max() < 15.0 + 5e-3  # the path itself within a few mm
    assert res.x[:, 1].max() > 14.5  # it went over the peak along the edge, not the long way below
    # without the penalty the path leaves the box (so the check above can fail) ...
    out = train(prob, "fast", make_config("fast", {**EDGE_OPTS, "detours": [0.0, 0.4], "w_workspace": 0.0}))
    assert evaluate(prob, Trajectory(out.t, out.x, out.psi, out.p)).workspace_excursion > 0.5
    # ... and the selection alone keeps the cheapest candidate inside the box, not the cheapest overall
    sel = train(prob, "fast", make_config("fast", {**EDGE_OPTS, "detours": [0.0, 0.4, -0.4], "w_workspace": 0.0,
                                                   "refine_iters": 0, "head_iters": 0}))
    costs, exc = sel.info["path_costs"], sel.info["path_excursions"]
    assert min(costs) < min(c for c, e in zip(costs, exc) if e <= 0.005)  # a cheaper path outside exists
    assert sel.info["detour"] == [-0.4, 0.0] and exc[2] <= 0.005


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


def test_annealer_moves_weights_towards_gradient_ratio():
    w = torch.nn.Parameter(torch.tensor([1.0, 2.0]))
    terms = {"L1": (w ** 2).sum(), "L3": 1e-3 * (w ** 2).sum()}
    ann = Annealer({"L1": 1.0, "L3": 1.0}, alpha=0.5, every=1)
    out = ann.update(terms, [w])
    # max|grad L1| = max(2w) = 4, mean|grad L3| = 1e-3 mean(2w) = 3e-3; new = 0.5 * 1 + 0.5 * ratio
    assert out["L3"] == pytest.approx(0.5 + 0.5 * 4.0 / 3e-3, rel=1e-6) and out["L1"] == 1.0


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


def test_cuda_paths_not_taken_on_cpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert default_device().type == "cpu"
    cls = solvers.get("pinn")
    with pytest.raises(ValueError, match="CUDA"):
        cls(uniform_problem(), "smoke", {"device": "cuda"})
    res = train(uniform_problem(), "smoke", make_config("smoke", {"n_points": 32, "pmp_iters": 2,
                                                                  "head_iters": 2, "path_iters": 2}))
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
