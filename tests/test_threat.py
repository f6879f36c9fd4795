"""The threat formula: numpy, torch and CasADi agree; gradients match finite differences."""

import casadi
import numpy as np
import pytest
import torch

from mintex.problem import threat
from mintex.problem.presets import field_preset

FIELDS = ["paper-static", "paper-time-varying", "random:7", "random-tv:7", "drift-9"]
rng = np.random.default_rng(0)
X = rng.uniform(-15, 15, size=(64, 2))
T = rng.uniform(0, 5, size=64)


@pytest.mark.parametrize("name", FIELDS)
def test_backends_agree(name):
    f = field_preset(name)
    ref = [threat.value(f, X[:, 0], X[:, 1], T), *threat.gradient(f, X[:, 0], X[:, 1], T),
           threat.time_derivative(f, X[:, 0], X[:, 1], T)]
    tx = torch.tensor(X, dtype=torch.float64)
    tt = torch.tensor(T, dtype=torch.float64)
    tor = [threat.value(f, tx[:, 0], tx[:, 1], tt), *threat.gradient(f, tx[:, 0], tx[:, 1], tt),
           threat.time_derivative(f, tx[:, 0], tx[:, 1], tt)]
    x1, x2, t = casadi.SX.sym("x1"), casadi.SX.sym("x2"), casadi.SX.sym("t")
    fun = casadi.Function("c", [x1, x2, t], [threat.value(f, x1, x2, t), *threat.gradient(f, x1, x2, t),
                                               threat.time_derivative(f, x1, x2, t)])
    cas = [np.array(v).ravel() for v in fun.map(X.shape[0])(X[:, 0], X[:, 1], T)]
    for a, b, c in zip(ref, tor, cas):
        np.testing.assert_allclose(b.numpy(), a, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c, a, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", FIELDS)
def test_stacked_torch_evaluation_matches_the_per_peak_loop(name):
    """Torch evaluates all peaks on a trailing axis: batched inputs, scalar and 0-d times, and
    derivatives() in one pass give the numpy loop's numbers; autograd of c gives the gradient."""
    f = field_preset(name)
    Xb, Tb = X.reshape(4, 16, 2), T.reshape(4, 16)
    for t_np, t_torch in [(Tb, torch.tensor(Tb)), (0.7, 0.7), (0.7, torch.tensor(0.7, dtype=torch.float64))]:
        ref = [threat.value(f, Xb[..., 0], Xb[..., 1], t_np), *threat.gradient(f, Xb[..., 0], Xb[..., 1], t_np),
               threat.time_derivative(f, Xb[..., 0], Xb[..., 1], t_np)]
        tx = torch.tensor(Xb, requires_grad=True)
        both = threat.derivatives(f, tx[..., 0], tx[..., 1], t_torch)
        for a, b in zip(ref, both):
            assert tuple(b.shape) == (4, 16)
            np.testing.assert_allclose(b.detach().numpy(), np.broadcast_to(a, (4, 16)), rtol=1e-13, atol=1e-13)
        (grad,) = torch.autograd.grad(both[0].sum(), tx)
        np.testing.assert_allclose(grad.numpy(), np.stack(ref[1:3], -1), rtol=1e-12, atol=1e-12)
        npd = threat.derivatives(f, Xb[..., 0], Xb[..., 1], t_np)
        for a, b in zip(ref, npd):
            np.testing.assert_array_equal(np.broadcast_to(b, (4, 16)), np.broadcast_to(a, (4, 16)))


@pytest.mark.parametrize("name", FIELDS)
def test_gradients_match_finite_differences(name):
    f = field_preset(name)
    h = 1e-6
    g1, g2 = threat.gradient(f, X[:, 0], X[:, 1], T)
    fd1 = (threat.value(f, X[:, 0] + h, X[:, 1], T) - threat.value(f, X[:, 0] - h, X[:, 1], T)) / (2 * h)
    fd2 = (threat.value(f, X[:, 0], X[:, 1] + h, T) - threat.value(f, X[:, 0], X[:, 1] - h, T)) / (2 * h)
    fdt = (threat.value(f, X[:, 0], X[:, 1], T + h) - threat.value(f, X[:, 0], X[:, 1], T - h)) / (2 * h)
    np.testing.assert_allclose(g1, fd1, atol=1e-6)
    np.testing.assert_allclose(g2, fd2, atol=1e-6)
    np.testing.assert_allclose(threat.time_derivative(f, X[:, 0], X[:, 1], T), fdt, atol=1e-6)
    if not f.time_varying:
        assert np.all(threat.time_derivative(f, X[:, 0], X[:, 1], T) == 0)


def test_static_formula_by_hand():
    f = field_preset("paper-static")
    x = np.array([0.3, -1.2])
    total = f.base
    for r in f.rbf:
        d = x - np.array(r.center)
        total += f.scale * r.a0 * np.exp(-0.5 * d @ np.array(r.Lambda) @ d)
    assert f.threat(x) == pytest.approx(total, rel=1e-14)
    ftv = field_preset("paper-time-varying")
    t = 0.7
    total = ftv.base
    for r in ftv.rbf:
        d = x - np.array(r.center)
        total += ftv.scale * r.a0 / 2 * (1.5 + np.cos(r.a0 * t)) * np.exp(-0.5 * d @ np.array(r.Lambda) @ d)
    assert ftv.threat(x, t) == pytest.approx(total, rel=1e-14)
