"""The open choices of ``pinn --preset paper`` that the published pair's screen varies (neural/pinn/paper.py:
tf_start, tf_delay, tf_lr, out_scale, in_scale, p_scale, value_weights, residual, loss, lr_steps)."""

from __future__ import annotations

import math

import pytest
import torch  # noqa: E402 - a declared dependency: missing fails, never skips

from mintex.neural.pinn.paper import (  # noqa: E402
    PaperConfig,
    PaperModel,
    ValueWeights,
    paper_terms,
    reduced,
    train_paper,
    training_terms,
)
from mintex.neural.recipes import make_config  # noqa: E402
from mintex.problem.presets import paper_problem  # noqa: E402
from mintex.run.options import OptionError  # noqa: E402

SMALL = {"state_width": 16, "costate_width": 16, "costate_depth": 2, "n_points": 32, "checkpoints": False}
ALL_ON = {"tf_start": 1.25, "out_scale": "metres", "in_scale": "metres", "p_scale": 10.0}


def test_tf_starts_at_k_times_the_straight_line_time():
    prob = paper_problem("paper-time-varying", (-4.0, 11.0), (8.0, -1.0))
    model = PaperModel(prob, PaperConfig(tf="scalar", tf_start=1.25, **SMALL))
    _, _, _, _, _, tf = model(torch.linspace(0, 1, 8)[:, None])
    assert float(tf.detach()) == pytest.approx(1.25 * math.dist(prob.x0, prob.xf) / prob.speed, rel=1e-6)


@pytest.mark.parametrize("options", [ALL_ON, {"out_scale": "metres"}, {"p_scale": 10.0, "in_scale": "metres"}])
def test_scaled_outputs_keep_tangent_and_autograd_terms_equal(options):
    prob = paper_problem("paper-time-varying")
    torch.manual_seed(1)
    model = PaperModel(prob, PaperConfig(**SMALL, **options)).double()
    tau = torch.linspace(0, 1, 64, dtype=torch.float64)[:, None]
    fwd, out = paper_terms(prob, model, tau, "tangent")
    ref, _ = paper_terms(prob, model, tau.clone().requires_grad_(True), "autograd")
    for k in ref:
        assert float(fwd[k].detach()) == pytest.approx(float(ref[k].detach()), rel=1e-10, abs=1e-300), k
    if options.get("out_scale") == "metres":  # x = centre + net: a fresh network stays within metres of it
        assert float(out[0].detach().abs().max()) < 5.0


def test_output_scaling_multiplies_positions_and_costates():
    prob = paper_problem("paper-static")
    tau = torch.linspace(0, 1, 16)[:, None]
    torch.manual_seed(3)
    base = PaperModel(prob, PaperConfig(**SMALL, out_scale="workspace", p_scale=1.0))
    torch.manual_seed(3)
    scaled = PaperModel(prob, PaperConfig(**SMALL, out_scale="metres", p_scale=10.0))
    x1, _, psi, p1, _, _ = base(tau)
    y1, _, phi, q1, _, _ = scaled(tau)
    assert torch.allclose(y1 * base.half, x1)  # centre 0: x = half x net against net
    assert torch.allclose(q1, 10 * p1) and torch.equal(psi, phi)


def test_tau_residuals_and_huber_loss():
    prob = paper_problem("paper-time-varying")
    torch.manual_seed(2)
    model = PaperModel(prob, PaperConfig(**SMALL)).double()
    tau = torch.linspace(0, 1, 32, dtype=torch.float64)[:, None]
    per_point, out = paper_terms(prob, model, tau, reduce=False)
    tf = out[5]
    plain = training_terms(per_point, tf)
    assert all(torch.equal(plain[k], v) for k, v in reduced(per_point).items())
    in_tau = training_terms(per_point, tf, residual="tau")
    for k in ("L2", "L3", "L4", "L5", "L6"):
        assert float(in_tau[k].detach()) == pytest.approx(float((plain[k] * tf ** 2).detach()), rel=1e-12)
    for k in ("L1", "L7", "L8", "L9", "L10"):
        assert torch.equal(in_tau[k], plain[k])
    sq = torch.tensor([0.0, 0.0025, 0.04, 4.0], dtype=torch.float64, requires_grad=True)  # |r| 0, .05, .2, 2
    hub = training_terms({"L3": sq}, tf, loss="huber", delta=0.1)["L3"]
    want = (0.0 + 0.5 * 0.0025 + 0.1 * (0.2 - 0.05) + 0.1 * (2.0 - 0.05)) / 4
    assert float(hub.detach()) == pytest.approx(want, rel=1e-12)
    hub.backward()
    assert torch.isfinite(sq.grad).all()  # no NaN from the square root at r = 0


def test_value_weights_follow_the_follow_ups_rule():
    w = {"L1": 10.0, "L3": 1.0, "L8": 0.0, "L10": 0.5}
    vw = ValueWeights(w)
    terms = {"L1": torch.tensor(1e-4), "L3": torch.tensor(2.0), "L8": torch.tensor(1.0), "L10": torch.tensor(3.0)}
    out = vw.update(terms)
    r1 = math.exp(1e-4) + 0.5 * math.e
    r3 = math.exp(2.0) + 0.5 * 500.0  # exp(2 / 1e-4) is clipped at 500
    assert out["L1"] == pytest.approx(10.0 * (0.8 + 0.2 * r1 / (r1 + r3)))
    assert out["L3"] == pytest.approx(1.0 * (0.8 + 0.2 * r3 / (r1 + r3)))
    assert out["L8"] == 0.0 and out["L10"] == 0.5  # a zero weight stays off; L10 keeps its own


def test_tf_waits_for_its_delay_and_the_lr_steps():
    prob = paper_problem("paper-static", (-10.0, -10.0), (10.0, 8.0))
    cfg = make_config("paper", {**SMALL, "epochs": 6, "tf_delay": 3, "tf_lr": 1e-2, "lr_steps": "2,4",
                                "lr_gamma": 0.5, "tol": 0.0, "anneal": False})
    seen = []
    orig = torch.optim.Adam.step

    def spy(self, *a, **k):
        seen.append([(len(g["params"]), g["lr"]) for g in self.param_groups])
        return orig(self, *a, **k)

    torch.optim.Adam.step = spy
    try:
        train_paper(prob, cfg)
    finally:
        torch.optim.Adam.step = orig
    n_tf = 1 + sum(1 for _ in PaperModel(prob, cfg).state.tf_head.parameters())
    assert [len(s) for s in seen] == [1, 1, 1, 2, 2, 2]  # tf's group joins after 3 epochs
    assert seen[3][1] == (n_tf, 1e-2)
    assert [s[0][1] for s in seen] == pytest.approx([1e-3, 1e-3, 5e-4, 5e-4, 2.5e-4, 2.5e-4])


@pytest.mark.parametrize("key, value", [("out_scale", "feet"), ("in_scale", "x"), ("residual", "s"),
                                        ("loss", "l1"), ("lr_steps", "5000,later"), ("p_scale", 0.0),
                                        ("huber_delta", -1.0), ("tf_start", -1.0), ("tf_delay", -1)])
def test_bad_reading_options_are_refused(key, value):
    with pytest.raises(OptionError, match=key):
        make_config("paper", {key: value})
