"""Pieces every per-pair network recipe shares (``pinn`` presets and ``neural-direct``).

- :class:`TrainResult`: a trained path sampled uniformly in tau, plus its training record.
- :class:`ExactBCModel`: the exact-boundary-condition output transform
  x = x0 + tau (xf - x0) + tau (1 - tau) S N_x(s), psi = psi_line + N_h[0], p = P N_h[1:3],
  tf = tf0 exp(q), with every tau-derivative from one forward-mode pass.
- :class:`StackedMLP`: K independent copies of a small network evaluated as one batched one.
- :func:`analytic_costate`: p = -(lam + c - H_d) / v (cos psi, sin psi) (H = H_d, dH/dpsi = 0).
- :func:`lbfgs_stage`: an L-BFGS stage on a loss that returns its named terms, with the
  per-step loss history (the one stage runner of the recipes) and an optional hook after
  every evaluation (where the recipes record checkpoints, :func:`every`).
- :func:`trajectory_of`: a model's current answer as a :class:`mintex.problem.trajectory.Trajectory`.
- :func:`path_cost`: the exposure J of a geometric path (used to rank candidates).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.func import jvp

from mintex.neural.pinn.losses import TERM_NAMES
from mintex.neural.pinn.networks import default_device, mlp, mlp_tangent
from mintex.physics import pmp
from mintex.problem import threat
from mintex.problem.spec import Problem

THREADS = 1  # small networks are per-operation-overhead bound: more CPU threads only contend


@dataclass
class TrainResult:
    """A trained path sampled at n_out uniform tau points, plus the training record."""

    t: np.ndarray  # (n,)
    x: np.ndarray  # (n, 2)
    psi: np.ndarray  # (n,)
    p: np.ndarray  # (n, 2)
    epochs: int  # optimizer steps (Adam epochs + L-BFGS iterations)
    converged: bool
    train_time_s: float
    terms: dict  # final unweighted L1-L10
    history: list = field(default_factory=list)  # per step: {"step", "stage", "total", L1..L10}
    info: dict = field(default_factory=dict)
    checkpoints: list = field(default_factory=list)  # mintex.problem.trajectory.Checkpoint, intermediate answers


def device_of(cfg) -> torch.device:
    return default_device() if cfg.device == "auto" else torch.device(cfg.device)


def floats(terms: dict) -> dict:
    return {k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in terms.items()}


def write_curve(path: str, history: list) -> None:
    """The training curve as CSV: one row per step, every loss term in its own column."""
    if not path or not history:
        return
    cols = ["step", "stage", "time_s", "total", *TERM_NAMES]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(history)


def sample(fn, n, dtype, dev):
    """fn(tau (n, 1)) -> (x1, x2, psi, p1, p2, tf) sampled at n uniform tau: (t, x, psi, p) arrays."""
    tau = torch.linspace(0, 1, n, dtype=dtype, device=dev)[:, None]
    with torch.no_grad():
        x1, x2, psi, p1, p2, tf = fn(tau)
    t = tau[:, 0].cpu().numpy() * float(tf)
    x = torch.stack([x1, x2], -1).cpu().numpy()
    p = torch.stack([p1, p2], -1).cpu().numpy()
    return t, x, psi.cpu().numpy(), p


def trajectory_of(fn, n, dtype, dev):
    """:func:`sample` of ``fn`` as a Trajectory (None when the samples are unusable)."""
    from mintex.problem.trajectory import Trajectory

    traj = Trajectory(*sample(fn, n, dtype, dev))
    return traj if traj.check() is None else None


def every(recorder, k: int, label: str, make):
    """A hook for :func:`lbfgs_stage`: record ``make()`` as "label n" after every k-th evaluation
    (None when the recorder is off or k = 0)."""
    if not recorder.enabled or k <= 0:
        return None

    def hook(n):
        if n % k == 0:
            recorder.add(f"{label} {n}", make)
    return hook


def lbfgs(params, closure, iters, tol=1e-12, history=50):
    """torch L-BFGS (strong Wolfe) for at most ``iters`` iterations; returns the iterations done."""
    if iters <= 0:
        return 0
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=iters, max_eval=int(iters * 1.25) + 1,
                            history_size=history, tolerance_grad=1e-12, tolerance_change=tol,
                            line_search_fn="strong_wolfe")
    opt.step(closure)
    return opt.state[opt._params[0]].get("n_iter", 0)


def lbfgs_stage(params, loss_fn, iters, history, stage, t0, tol=1e-12, memory=50, on_eval=None):
    """L-BFGS on ``loss_fn() -> (loss, terms)``; every evaluation appends a history row
    (step, stage, time, total and the terms, reduced to floats by their minimum over a batch),
    then calls ``on_eval(n)`` with the stage's evaluation count n when given."""
    count = [0]

    def closure():
        for p in params:
            p.grad = None
        loss, terms = loss_fn()
        loss.backward()
        row = {k: float(v.detach().min()) if torch.is_tensor(v) else float(v) for k, v in terms.items()}
        history.append({"step": len(history) + 1, "stage": stage, "time_s": time.perf_counter() - t0,
                        "total": float(loss.detach()), **row})
        count[0] += 1
        if on_eval is not None:
            on_eval(count[0])
        return loss

    return lbfgs(params, closure, iters, tol, memory)


def fit(net_params, fn, target, iters):
    """Least squares pre-fit of fn() to target by L-BFGS."""
    def closure():
        for p in net_params:
            p.grad = None
        loss = ((fn() - target) ** 2).mean()
        loss.backward()
        return loss

    return lbfgs(net_params, closure, iters)


def initial_shapes(cfg) -> list[tuple[float, float]]:
    """The initial detours of a config (``detours``, ``s_detours``) as (bulge a, S-curve b)
    fractions of |xf - x0|."""
    return [(float(a), 0.0) for a in cfg.detours] + [(0.0, float(b)) for b in cfg.s_detours]


def detour_offsets(model: ExactBCModel, shapes, s):
    """N_x(s) of each detour (K, N, 2) on s = 2 tau - 1 (N, 1): (4 a + 10.4 b s) times the unit
    normal to the left of the start-goal line, i.e. a parabolic bulge of height a |xf - x0| or an
    S-curve of height about b |xf - x0| crossing the line midway."""
    nrm = torch.tensor([-model.d[1] / model.scale, model.d[0] / model.scale], dtype=s.dtype, device=s.device)
    coef = torch.tensor([[4 * a, 10.4 * b] for a, b in shapes], dtype=s.dtype, device=s.device)
    return (coef[:, None, :1] + coef[:, None, 1:] * s) * nrm


def analytic_costate(problem: Problem, c, psi, hd=0.0):
    """:func:`mintex.physics.pmp.analytic_costate` for ``problem`` (H = H_d, dH/dpsi = 0)."""
    return pmp.analytic_costate(problem.lam, problem.speed, c, psi, hd)


def polar_costate(h, dh, psi_line: float, p_unit: float):
    """Network outputs h = (N_psi, N_rho) (..., 2) and their tau-derivatives -> (psi, p1, p2) and
    d/dtau, each (..., 3): psi = psi_line + N_psi, p = -rho (cos psi, sin psi), rho = p_unit N_rho.
    The co-state is antiparallel to the heading, so dH/dpsi = 0 holds exactly (L7 = 0)."""
    psi, dpsi = psi_line + h[..., 0], dh[..., 0]
    rho, drho = p_unit * h[..., 1], p_unit * dh[..., 1]
    cos, sin = torch.cos(psi), torch.sin(psi)
    p1, p2 = -rho * cos, -rho * sin
    dp1, dp2 = -drho * cos + rho * sin * dpsi, -drho * sin - rho * cos * dpsi
    return torch.stack([psi, p1, p2], -1), torch.stack([dpsi, dp1, dp2], -1)


def unwrap(psi, ref: float):
    """Headings (N,) unwrapped along tau, the first within pi of ``ref`` (torch)."""
    psi = ref + torch.remainder(psi - ref + math.pi, 2 * math.pi) - math.pi
    return psi[..., :1] + torch.cumsum(torch.remainder(torch.diff(psi, prepend=psi[..., :1]) + math.pi,
                                                       2 * math.pi) - math.pi, -1)


def path_cost(problem: Problem, tau, x, dx):
    """Exposure of the geometric path x(tau): J = int (lam + c(x, t)) |x'| / v dtau, with
    t(tau) = int_0^tau |x'| / v (the vehicle moves at constant speed).

    tau (N,), x and dx (..., N, 2) -> J (...), |x'| (..., N), t (..., N)."""
    v = problem.speed
    speed = torch.sqrt((dx ** 2).sum(-1) + 1e-30)  # (..., N) metres per unit tau
    if problem.field.time_varying:
        inc = 0.5 * (speed[..., 1:] + speed[..., :-1]) * (tau[1:] - tau[:-1]) / v
        t = torch.cat([torch.zeros_like(inc[..., :1]), torch.cumsum(inc, -1)], -1)
    else:
        t = torch.zeros_like(speed)
    y = (problem.lam + threat.value(problem.field, x[..., 0], x[..., 1], t)) * speed / v
    return (0.5 * (y[..., 1:] + y[..., :-1]) * (tau[1:] - tau[:-1])).sum(-1), speed, t


def _ones_jvp(fn, tau):
    """(fn(tau), d fn / d tau) in one forward-mode pass (tau is (N, 1))."""
    return jvp(fn, (tau,), (torch.ones_like(tau),))


class ExactBCModel(nn.Module):
    """Two small nets on s = 2 tau - 1 with exact boundary conditions.

    x(tau)        = x0 + tau (xf - x0) + tau (1 - tau) S N_x(s)   (x(0) = x0, x(1) = xf exactly)
    psi(tau)      = psi_line + N_h(s)[0]
    p(tau)        = P N_h(s)[1:3]
    tf            = tf0 exp(q)

    ``derivatives`` = 'tangent' (tangents propagated by hand through the layers) or
    'jvp' (``torch.func.jvp``); both give d/dtau of all outputs in one forward pass."""

    def __init__(self, problem: Problem, width: int, depth: int, activation: str, tf0: float,
                 derivatives: str = "tangent", polar: bool = False):
        super().__init__()
        self.x0 = problem.x0
        self.d = (problem.xf[0] - problem.x0[0], problem.xf[1] - problem.x0[1])
        self.scale = math.hypot(*self.d)  # S: bulges in units of the start-goal distance
        self.psi_line = math.atan2(self.d[1], self.d[0])
        self.p_unit = (problem.lam + problem.field.level) / problem.speed  # |p| on a flat field
        self.xnet = mlp(1, 2, width, depth, activation)
        self.polar = polar  # co-state as -rho (cos psi, sin psi): dH/dpsi = 0 (L7) by construction
        self.hnet = mlp(1, 2 if polar else 3, width, depth, activation)
        self.tf0 = tf0
        self.q = nn.Parameter(torch.zeros(()))
        self.mode = derivatives

    def position(self, tau):
        """tau (N, 1) -> x (N, 2)."""
        n = self.xnet(2 * tau - 1)
        line = torch.cat([self.x0[0] + tau * self.d[0], self.x0[1] + tau * self.d[1]], -1)
        return line + tau * (1 - tau) * self.scale * n

    def heading_costate(self, tau):
        """tau (N, 1) -> (N, 3): psi, p1, p2."""
        if self.polar:
            return self.heading_costate_rate(tau)[0]
        h = self.hnet(2 * tau - 1)
        return torch.cat([self.psi_line + h[:, :1], self.p_unit * h[:, 1:]], -1)

    def position_rate(self, tau):
        """(x, dx/dtau), each (N, 2)."""
        if self.mode == "jvp":
            return _ones_jvp(self.position, tau)
        n, dn = mlp_tangent(self.xnet, 2 * tau - 1, torch.full_like(tau, 2.0))  # ds/dtau = 2
        return self.path_from(tau, n, dn)

    def path_from(self, tau, n, dn):
        """The exact-BC transform of a path network's output n = N_x(s) and its tau-derivative dn
        ((..., N, 2), e.g. stacked copies) -> (x, dx/dtau)."""
        d = torch.tensor(self.d, dtype=tau.dtype, device=tau.device)
        x0 = torch.tensor(self.x0, dtype=tau.dtype, device=tau.device)
        b = tau * (1 - tau) * self.scale
        return x0 + tau * d + b * n, d + (1 - 2 * tau) * self.scale * n + b * dn

    def heading_costate_from(self, tau, h, dh):
        """The output transform of a heading / co-state network's output h and dh/dtau (..., N, 2|3)
        -> (psi, p1, p2) and their tau-derivatives, each (..., N, 3)."""
        if self.polar:
            return polar_costate(h, dh, self.psi_line, self.p_unit)
        scale = torch.tensor([1.0, self.p_unit, self.p_unit], dtype=tau.dtype, device=tau.device)
        h = h * scale + torch.tensor([self.psi_line, 0.0, 0.0], dtype=tau.dtype, device=tau.device)
        return h, dh * scale

    def heading_costate_rate(self, tau):
        """(h, dh/dtau), each (N, 3): psi, p1, p2."""
        if self.mode == "jvp" and not self.polar:
            return _ones_jvp(self.heading_costate, tau)
        h, dh = mlp_tangent(self.hnet, 2 * tau - 1, torch.full_like(tau, 2.0))
        return self.heading_costate_from(tau, h, dh)

    def outputs_rates(self, tau, path=None):
        """(y, dy/dtau), each (N, 5): x1, x2, psi, p1, p2.  ``path``: a precomputed (x, dx/dtau)
        (the path frozen), so that only the heading / co-state network is evaluated."""
        if self.mode == "jvp" and path is None and not self.polar:
            return _ones_jvp(lambda t: torch.cat([self.position(t), self.heading_costate(t)], -1), tau)
        x, dx = self.position_rate(tau) if path is None else path
        h, dh = self.heading_costate_rate(tau)
        return torch.cat([x, h], -1), torch.cat([dx, dh], -1)

    def tf(self):
        return self.tf0 * torch.exp(self.q)

    def forward(self, tau):
        y = torch.cat([self.position(tau), self.heading_costate(tau)], -1)
        return y[:, 0], y[:, 1], y[:, 2], y[:, 3], y[:, 4], self.tf()


class StackedMLP(nn.Module):
    """K independent copies of an :func:`mlp` (tanh or SiLU) evaluated as one batched
    network, with the tau-tangent propagated alongside (K models for little more than the
    cost of one: these small nets are dominated by per-operation overhead)."""

    def __init__(self, nets: list[nn.Sequential]):
        super().__init__()
        lin = [[m for m in n if isinstance(m, nn.Linear)] for n in nets]
        self.acts = [m for m in nets[0] if not isinstance(m, nn.Linear)]
        if any(not isinstance(a, (nn.Tanh, nn.SiLU)) for a in self.acts):
            raise ValueError("StackedMLP supports tanh and silu activations")
        self.W = nn.ParameterList([nn.Parameter(torch.stack([ls[i].weight.detach() for ls in lin]))
                                   for i in range(len(lin[0]))])  # (K, out, in) per layer
        self.b = nn.ParameterList([nn.Parameter(torch.stack([ls[i].bias.detach() for ls in lin]))
                                   for i in range(len(lin[0]))])  # (K, out) per layer

    def forward(self, x, dx):
        """x, dx (N, n_in) or (K, N, n_in) -> (K, N, n_out) twice."""
        k = len(self.W[0])
        h, dh = x.expand(k, *x.shape[-2:]), dx.expand(k, *dx.shape[-2:])
        for i, (W, b) in enumerate(zip(self.W, self.b)):
            h = torch.baddbmm(b[:, None, :], h, W.transpose(1, 2))
            dh = torch.bmm(dh, W.transpose(1, 2))
            if i < len(self.acts):
                if isinstance(self.acts[i], nn.Tanh):
                    h = torch.tanh(h)
                    dh = (1 - h * h) * dh
                else:
                    sg = torch.sigmoid(h)
                    h, dh = h * sg, (sg * (1 + h * (1 - sg))) * dh
        return h, dh

    def copy_to(self, k: int, net: nn.Sequential) -> None:
        """Load copy k into the plain network ``net``."""
        with torch.no_grad():
            for i, m in enumerate(m for m in net if isinstance(m, nn.Linear)):
                m.weight.copy_(self.W[i][k])
                m.bias.copy_(self.b[i][k])
