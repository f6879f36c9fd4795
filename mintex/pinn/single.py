"""Training a PINN for one endpoint pair: the paper's method and our fast one.

- :class:`PaperConfig` / :func:`train_paper`: exactly the seed paper's recipe (two
  networks on (x0, tau), one Adam, L1-L10 with Table I weights, autograd
  derivatives, lr decay at epoch 7,500, at most 10,000 epochs).
- :class:`FastConfig` / :func:`train_fast`: same outputs, trained differently:
  exact boundary conditions x = x0 + tau (xf - x0) + tau (1 - tau) S N(tau),
  forward-mode tau-derivatives (``torch.func.jvp``, one pass for all outputs),
  float64, small tanh networks, and two stages:
  1. *path stage*, per initial detour: L-BFGS on the path's exposure
     J = int (lam + c(x, t)) |x'| / v dtau (t from the arc length), plus a penalty
     making |x'| uniform in tau (it does not change J, it only fixes tau = t / tf).
     Of several initial detours the least-cost path *inside the workspace box* is kept
     (the least-excursion one when none is): the PMP conditions are only necessary, so
     the PINN alone can settle on a worse extremal.  A penalty ``w_workspace`` on the
     squared distance of the collocation points outside the box (shrunk by
     ``workspace_margin``) keeps the path inside: the workspace is a constraint of the
     problem, and without it the cheapest detour often left the box.
  2. *PMP stage*: tf from the arc length, the heading / co-state network pre-fitted
     to the path (psi from x', p = -(lam + c - H_d) / v (cos psi, sin psi)), then
     L-BFGS on the PMP residuals L1-L7 with the path frozen (L8, L9 vanish by
     construction); optionally (``pmp_iters``) Adam and L-BFGS on all parameters
     with a small L10 weight (off by default: it moved paths off the least-cost extremal).
- :class:`SmokeConfig`: a few-second ``fast`` run (quality irrelevant).

Both return a :class:`TrainResult`; :mod:`mintex.pinn.solver` wraps it as a solver.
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

from mintex import threat
from mintex.options import OptionError, apply_options, check_at_least, check_choice
from mintex.pinn.losses import (
    TERM_NAMES,
    Annealer,
    paper_weights,
    pmp_terms,
    weighted_sum,
    workspace_excursion,
    workspace_penalty,
)
from mintex.pinn.networks import CostateNet, StateNet, cpu_threads, default_device, mlp, mlp_tangent
from mintex.problem import Problem
from mintex.residuals import desired_hamiltonian

THREADS = 1  # small networks are per-operation-overhead bound: more CPU threads only contend


@dataclass
class PaperConfig:
    """The paper's hyperparameters ("Tuning Hyperparameters" section)."""

    epochs: int = 10_000  # the paper's maximum number of epochs
    lr: float = 1e-3  # Adam's initial learning rate (paper)
    decay_epoch: int = 7_500  # lr is divided once at this epoch if not yet converged (paper)
    decay: float = 0.0  # lr divisor; 0 = the paper's 2 (static) or 10 (time-varying)
    n_points: int = 512  # collocation points, uniform in tau (paper)
    state_width: int = 128  # state network: 3 x 128 adaptive sine (paper)
    state_depth: int = 3
    costate_width: int = 128  # co-state network: 5 x 128 SiLU (paper)
    costate_depth: int = 5
    l2: float = 1e-6  # L2 regularization of the co-state weights (paper)
    w_l10: float = 1.0  # weight of the cost term L10; the paper does not state one
    tol: float = 1e-3  # the "stated accuracy": stop when every weighted-in L1-L9 is below tol
    anneal: bool = False  # the paper's optional learning-rate annealing of the weights
    anneal_alpha: float = 0.9  # its moving-average factor (paper)
    seed: int = 0  # torch seed; CPU runs are reproducible
    device: str = "auto"  # auto = CUDA when present, else CPU
    dtype: str = "float32"  # the paper trained in PyTorch's default float32
    curve: str = ""  # CSV file for the per-epoch training curve (every loss term); "" = none
    n_out: int = 512  # trajectory samples returned (uniform in tau)
    threads: int = THREADS  # torch CPU threads while training (restored after)
    w_workspace: float = 0.0  # weight of the workspace-box penalty; 0 = off, as in the paper (it has none)
    workspace_margin: float = 0.03  # m: the penalty acts from this far inside the box edges


@dataclass
class FastConfig:
    """Our preset: small float64 nets, exact BCs, jvp derivatives, path stage then PMP stage."""

    width: int = 64  # hidden units of each network (32: L3-L7 ~3x higher, 1 of 20 pairs infeasible)
    depth: int = 3  # hidden layers of each network
    activation: str = "tanh"  # smooth and cheap; adaptive sine brought nothing here
    n_points: int = 512  # collocation points, uniform in tau (same as the evaluator's grid)
    detours: tuple = (0.0, 0.25, -0.25, 0.6, -0.6, 1.0, -1.0)  # initial bulges, fraction of |xf - x0|
    s_detours: tuple = (0.2, -0.2)  # initial S-curves (crossing the line midway), fraction of |xf - x0|
    path_iters: int = 150  # L-BFGS iterations of the path stage (all detours together)
    path_points: int = 256  # collocation points of the path stage (0 = n_points); refinement uses n_points
    refine_iters: int = 1200  # L-BFGS iterations refining the least-cost path alone (600 with head_iters 600:
    #   time-varying interior L5, L6 6x higher, above Table III; 200: 2.6x the static delta)
    uniform_weight: float = 10.0  # weight of the |x'| uniformity penalty in the path stage
    fit_iters: int = 60  # L-BFGS iterations pre-fitting heading / co-state nets to the path
    adam_epochs: int = 0  # Adam epochs before L-BFGS (measured: Adam first only disturbs the pre-fit)
    adam_lr: float = 1e-3  # Adam learning rate of the PMP stage
    head_iters: int = 1000  # L-BFGS iterations on the PMP loss with the path frozen (still falling at 600)
    pmp_iters: int = 0  # L-BFGS iterations on all parameters after that (0: measured to move the path
    #   off the least-cost extremal, by up to +5 % in cost, with w_l10 = 0.02)
    w_l10: float = 0.02  # weight on the cost L10 in the all-parameter PMP stage (pmp_iters > 0)
    tol: float = 1e-9  # stop the PMP stage when the weighted loss changes less than this
    seed: int = 0  # torch seed; CPU runs are reproducible
    device: str = "auto"  # auto = CUDA when present, else CPU
    dtype: str = "float64"  # float64: L-BFGS reaches residuals float32 cannot resolve
    derivatives: str = "tangent"  # d/dtau: 'tangent' (by hand, forward mode) or 'jvp' (torch.func)
    curve: str = ""  # CSV file for the training curve (every loss term); "" = none
    n_out: int = 512  # trajectory samples returned (uniform in tau)
    threads: int = THREADS  # torch CPU threads while training (restored after)
    w_workspace: float = 100.0  # weight of mean(excess^2) (m^2) outside the shrunk box in the path stages:
    #   large against J / J_line = O(1), so converged paths end a few mm past the margin below at most;
    #   1e3 was measured to stiffen the batched path stage (worse extrema on some pairs)
    workspace_margin: float = 0.03  # m: the penalty acts from this far inside the box edges, so that the
    #   replay of psi (which drifts a few cm where the path runs along an edge) stays inside too
    workspace_tol: float = 0.02  # m: after the path stage a candidate counts as inside up to this excursion


@dataclass
class SmokeConfig(FastConfig):
    """A few-second ``fast`` run for smoke tests: one detour, a handful of iterations."""

    width: int = 16  # tiny nets
    detours: tuple = (0.0,)  # straight-line start only
    s_detours: tuple = ()  # no S-curves
    path_iters: int = 30  # a few path iterations
    refine_iters: int = 10  # a few refinement iterations
    fit_iters: int = 20  # a few pre-fit iterations
    adam_epochs: int = 10  # a few Adam epochs
    head_iters: int = 10  # a few head iterations
    pmp_iters: int = 30  # a few PMP iterations
    n_points: int = 128  # coarse collocation


PRESET_CONFIGS = {"fast": FastConfig, "paper": PaperConfig, "smoke": SmokeConfig}

# Smallest allowed value of the size and count options (those a config has).
_AT_LEAST = {"n_points": 2, "n_out": 2, "width": 1, "depth": 1, "state_width": 1, "state_depth": 1,
             "costate_width": 1, "costate_depth": 1, "epochs": 0, "decay_epoch": 0, "path_iters": 0,
             "path_points": 0, "refine_iters": 0, "fit_iters": 0, "adam_epochs": 0, "head_iters": 0,
             "pmp_iters": 0, "threads": 0}


def make_config(preset: str, options: dict | None = None):
    """The preset's config with ``options`` applied; unknown keys, bad types or values out of
    range raise OptionError."""
    cfg = apply_options(PRESET_CONFIGS[preset](), options, context=f" for preset {preset}")
    check_choice("device", cfg.device, ("auto", "cpu", "cuda"))
    check_choice("derivatives", getattr(cfg, "derivatives", "jvp"), ("tangent", "jvp"))
    check_choice("dtype", cfg.dtype, ("float32", "float64"))
    check_at_least(cfg, _AT_LEAST)
    if getattr(cfg, "path_points", 0) == 1:
        raise OptionError("option path_points = 1: must be 0 (= n_points) or >= 2")
    return cfg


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


def _device(cfg) -> torch.device:
    return default_device() if cfg.device == "auto" else torch.device(cfg.device)


def _floats(terms: dict) -> dict:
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


# --------------------------------------------------------------------------- paper


class PaperModel(nn.Module):
    """The paper's two networks on inputs (x0 normalized, tau)."""

    def __init__(self, problem: Problem, cfg: PaperConfig):
        super().__init__()
        (a, b), (c, d) = problem.workspace
        self.center = ((a + b) / 2, (c + d) / 2)
        self.half = max(b - a, d - c) / 2  # workspace coordinates -> about [-1, 1]
        self.tf_unit = 2 * self.half / problem.speed  # tf in units of the time to cross the workspace
        self.state = StateNet(2, cfg.state_width, cfg.state_depth, "sine")
        self.costate = CostateNet(2, cfg.costate_width, cfg.costate_depth, "silu")
        self.z = ((problem.x0[0] - self.center[0]) / self.half, (problem.x0[1] - self.center[1]) / self.half)

    def forward(self, tau):
        """tau (N, 1) -> x1, x2, psi, p1, p2 (N,) and tf (scalar)."""
        z = torch.tensor(self.z, dtype=tau.dtype, device=tau.device).expand(tau.shape[0], 2)
        out, raw = self.state(z, tau)
        p = self.costate(z, tau)
        tf = self.tf_unit * nn.functional.softplus(raw[0, 0] + 1.0)
        x1 = self.center[0] + self.half * out[:, 0]
        x2 = self.center[1] + self.half * out[:, 1]
        return x1, x2, out[:, 2], p[:, 0], p[:, 1], tf


def _paper_terms(problem: Problem, model: PaperModel, tau):
    """L1-L10 with every tau-derivative from torch.autograd.grad (one pass per output)."""
    x1, x2, psi, p1, p2, tf = model(tau)

    def d(y):
        return torch.autograd.grad(y.sum(), tau, create_graph=True)[0][:, 0]

    t = tau[:, 0] * tf
    c = threat.value(problem.field, x1, x2, t)
    H = problem.lam + c + problem.speed * (p1 * torch.cos(psi) + p2 * torch.sin(psi))
    terms = pmp_terms(problem, tau[:, 0], tf, x1, x2, psi, p1, p2, d(x1), d(x2), d(p1), d(p2), dH=d(H))
    return terms, (x1, x2, psi, p1, p2, tf)


def train_paper(problem: Problem, cfg: PaperConfig) -> TrainResult:
    dev, dtype = _device(cfg), getattr(torch, cfg.dtype)
    torch.manual_seed(cfg.seed)
    model = PaperModel(problem, cfg).to(dev, dtype)
    kind = problem.field.kind
    weights = paper_weights(kind, cfg.w_l10)
    checked = [k for k in TERM_NAMES[:9] if weights[k]]
    decay = cfg.decay or (10.0 if problem.field.time_varying else 2.0)
    params = list(model.parameters())
    opt = torch.optim.Adam(params, lr=cfg.lr)
    annealer = Annealer(weights, cfg.anneal_alpha) if cfg.anneal else None
    costate_w = [m.weight for m in model.costate.modules() if isinstance(m, nn.Linear)]
    tau = torch.linspace(0, 1, cfg.n_points, dtype=dtype, device=dev)[:, None].requires_grad_(True)
    history, converged, epoch, t0 = [], False, 0, time.perf_counter()
    for epoch in range(1, cfg.epochs + 1):
        if epoch == cfg.decay_epoch + 1:
            for g in opt.param_groups:
                g["lr"] = cfg.lr / decay
        opt.zero_grad()
        terms, out = _paper_terms(problem, model, tau)
        w = annealer.update(terms, params) if annealer else weights
        loss = weighted_sum(terms, w) + cfg.l2 * sum((p ** 2).sum() for p in costate_w)
        if cfg.w_workspace:  # optional, not in the paper
            loss = loss + cfg.w_workspace * workspace_penalty(problem, out[0], out[1], cfg.workspace_margin)
        if not torch.isfinite(loss):
            break
        loss.backward()
        opt.step()
        row = _floats(terms)
        history.append({"step": epoch, "stage": "adam", "time_s": time.perf_counter() - t0,
                        "total": float(loss.detach()), **row})
        if max(row[k] for k in checked) < cfg.tol:
            converged = True
            break
    train_time = time.perf_counter() - t0
    write_curve(cfg.curve, history)
    res = _sample(problem, lambda tt: model(tt), cfg.n_out, dtype, dev, grad=False)
    terms, _ = _paper_terms(problem, model, tau)
    info = {"weights": w if annealer else weights, "lr_decay": decay}
    return TrainResult(*res, epochs=epoch, converged=converged, train_time_s=train_time,
                       terms=_floats(terms), history=history, info=info)


def _sample(problem, fn, n, dtype, dev, grad):
    tau = torch.linspace(0, 1, n, dtype=dtype, device=dev)[:, None]
    with torch.no_grad():
        x1, x2, psi, p1, p2, tf = fn(tau)
    tfv = float(tf)
    t = tau[:, 0].cpu().numpy() * tfv
    x = torch.stack([x1, x2], -1).cpu().numpy()
    p = torch.stack([p1, p2], -1).cpu().numpy()
    return t, x, psi.cpu().numpy(), p


# --------------------------------------------------------------------------- fast


class FastModel(nn.Module):
    """Two small nets on s = 2 tau - 1 with exact boundary conditions.

    x(tau)        = x0 + tau (xf - x0) + tau (1 - tau) S N_x(s)   (x(0) = x0, x(1) = xf exactly)
    psi(tau)      = psi_line + N_h(s)[0]
    p(tau)        = P N_h(s)[1:3]
    tf            = tf0 exp(q)

    ``derivatives`` = 'tangent' (tangents propagated by hand through the layers) or
    'jvp' (``torch.func.jvp``); both give d/dtau of all outputs in one forward pass."""

    def __init__(self, problem: Problem, cfg: FastConfig, tf0: float):
        super().__init__()
        self.x0 = problem.x0
        self.d = (problem.xf[0] - problem.x0[0], problem.xf[1] - problem.x0[1])
        self.scale = math.hypot(*self.d)  # S: bulges in units of the start-goal distance
        self.psi_line = math.atan2(self.d[1], self.d[0])
        self.p_unit = (problem.lam + problem.field.base) / problem.speed  # |p| on a flat field
        self.xnet = mlp(1, 2, cfg.width, cfg.depth, cfg.activation)
        self.hnet = mlp(1, 3, cfg.width, cfg.depth, cfg.activation)
        self.tf0 = tf0
        self.q = nn.Parameter(torch.zeros(()))
        self.mode = cfg.derivatives

    def position(self, tau):
        """tau (N, 1) -> x (N, 2)."""
        n = self.xnet(2 * tau - 1)
        line = torch.cat([self.x0[0] + tau * self.d[0], self.x0[1] + tau * self.d[1]], -1)
        return line + tau * (1 - tau) * self.scale * n

    def heading_costate(self, tau):
        """tau (N, 1) -> (N, 3): psi, p1, p2."""
        h = self.hnet(2 * tau - 1)
        return torch.cat([self.psi_line + h[:, :1], self.p_unit * h[:, 1:]], -1)

    def position_rate(self, tau):
        """(x, dx/dtau), each (N, 2)."""
        if self.mode == "jvp":
            return _ones_jvp(self.position, tau)
        n, dn = mlp_tangent(self.xnet, 2 * tau - 1, torch.full_like(tau, 2.0))  # ds/dtau = 2
        d = torch.tensor(self.d, dtype=tau.dtype, device=tau.device)
        b = tau * (1 - tau) * self.scale
        return self.x0_t(tau) + tau * d + b * n, d + (1 - 2 * tau) * self.scale * n + b * dn

    def x0_t(self, tau):
        return torch.tensor(self.x0, dtype=tau.dtype, device=tau.device)

    def heading_costate_rate(self, tau):
        """(h, dh/dtau), each (N, 3): psi, p1, p2."""
        if self.mode == "jvp":
            return _ones_jvp(self.heading_costate, tau)
        h, dh = mlp_tangent(self.hnet, 2 * tau - 1, torch.full_like(tau, 2.0))
        scale = torch.tensor([1.0, self.p_unit, self.p_unit], dtype=tau.dtype, device=tau.device)
        h = h * scale + torch.tensor([self.psi_line, 0.0, 0.0], dtype=tau.dtype, device=tau.device)
        return h, dh * scale

    def outputs_rates(self, tau, path=None):
        """(y, dy/dtau), each (N, 5): x1, x2, psi, p1, p2.  ``path``: a precomputed (x, dx/dtau)
        (the path frozen), so that only the heading / co-state network is evaluated."""
        if self.mode == "jvp" and path is None:
            return _ones_jvp(lambda t: torch.cat([self.position(t), self.heading_costate(t)], -1), tau)
        x, dx = self.position_rate(tau) if path is None else path
        h, dh = self.heading_costate_rate(tau)
        return torch.cat([x, h], -1), torch.cat([dx, dh], -1)

    def tf(self):
        return self.tf0 * torch.exp(self.q)

    def forward(self, tau):
        y = torch.cat([self.position(tau), self.heading_costate(tau)], -1)
        return y[:, 0], y[:, 1], y[:, 2], y[:, 3], y[:, 4], self.tf()


def _ones_jvp(fn, tau):
    """(fn(tau), d fn / d tau) in one forward-mode pass (tau is (N, 1))."""
    return jvp(fn, (tau,), (torch.ones_like(tau),))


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


def _lbfgs(params, closure, iters, tol=1e-12):
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=iters, max_eval=int(iters * 1.25) + 1,
                            history_size=50, tolerance_grad=1e-12, tolerance_change=tol,
                            line_search_fn="strong_wolfe")
    opt.step(closure)
    return opt.state[opt._params[0]].get("n_iter", 0)


def _fit(net_params, fn, target, iters):
    """Least squares pre-fit of fn() to target by L-BFGS."""
    def closure():
        for p in net_params:
            p.grad = None
        loss = ((fn() - target) ** 2).mean()
        loss.backward()
        return loss

    return _lbfgs(net_params, closure, iters)


class StackedMLP(nn.Module):
    """K independent copies of an :func:`mlp` (tanh or SiLU) evaluated as one batched
    network, with the tau-tangent propagated alongside (K models for the cost of one
    here: these small nets are dominated by per-operation overhead)."""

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
        """x, dx (N, n_in) -> (K, N, n_out) twice."""
        h, dh = x.expand(len(self.W[0]), *x.shape), dx.expand(len(self.W[0]), *dx.shape)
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


def _shapes(cfg) -> list[tuple[float, float]]:
    """Initial detours as (bulge a, S-curve b) fractions of |xf - x0|."""
    return [(float(a), 0.0) for a in cfg.detours] + [(0.0, float(b)) for b in cfg.s_detours]


def _path_stage(problem, cfg, models, tau_all, history, t0):
    """All initial detours at once: bulge preset, then L-BFGS on exposure + uniformity on
    ``cfg.path_points`` collocation points (the stage only has to tell the detours apart;
    the kept one is refined on all of them).

    Returns (J per detour (K,), excursion outside the box per detour (K,), both on ``tau_all``,
    stack, iterations); the best copy is loaded by the caller."""
    n_fit = min(cfg.path_points or tau_all.shape[0], tau_all.shape[0])
    tau = torch.linspace(0, 1, n_fit, dtype=tau_all.dtype, device=tau_all.device)[:, None]
    m0 = models[0]
    nx, ny = -m0.d[1] / m0.scale, m0.d[0] / m0.scale
    shapes = _shapes(cfg)
    with torch.no_grad():  # N_x = constant 4 a n: a parabolic bulge of height a |xf - x0| to the left
        for m, (a, _) in zip(models, shapes):
            last = m.xnet[-1]
            last.weight.mul_(0.01)
            last.bias.copy_(torch.tensor([4 * a * nx, 4 * a * ny], dtype=last.bias.dtype))
    stack = StackedMLP([m.xnet for m in models]).to(tau.device)
    params = list(stack.parameters())
    if any(b for _, b in shapes):  # S-curves: N_x = (4 a + 10.4 b s) n, fitted (height b |xf - x0|)
        s = 2 * tau - 1
        coef = torch.tensor([[4 * a, 10.4 * b] for a, b in shapes], dtype=tau.dtype, device=tau.device)
        amp = coef[:, None, :1] + coef[:, None, 1:] * s  # (K, N, 1)
        target = amp * torch.tensor([nx, ny], dtype=tau.dtype, device=tau.device)  # (K, N, 2)

        def fit():
            for p in params:
                p.grad = None
            loss = ((stack(s, torch.ones_like(s))[0] - target) ** 2).mean()
            loss.backward()
            return loss

        _lbfgs(params, fit, cfg.fit_iters)
    d = torch.tensor(m0.d, dtype=tau.dtype, device=tau.device)
    x0 = torch.tensor(m0.x0, dtype=tau.dtype, device=tau.device)
    j_line = m0.scale * (problem.lam + problem.field.base) / problem.speed

    def paths(tau=tau):
        bulge = tau * (1 - tau) * m0.scale  # (N, 1)
        n, dn = stack(2 * tau - 1, torch.full_like(tau, 2.0))  # (K, N, 2), ds/dtau = 2
        x = x0 + tau * d + bulge * n
        dx = d + (1 - 2 * tau) * m0.scale * n + bulge * dn
        J, speed, _ = path_cost(problem, tau[:, 0], x, dx)
        return J, speed, x

    def closure():
        for p in params:
            p.grad = None
        J, speed, x = paths()
        uniform = ((speed / speed.mean(-1, keepdim=True) - 1) ** 2).mean(-1)  # (K,)
        loss = (J / j_line + cfg.uniform_weight * uniform).sum()
        if cfg.w_workspace:
            loss = loss + cfg.w_workspace * workspace_penalty(problem, x[..., 0], x[..., 1],
                                                              cfg.workspace_margin).sum()
        loss.backward()
        history.append({"step": len(history) + 1, "stage": "path", "total": float(loss.detach()),
                        "time_s": time.perf_counter() - t0, "L10": float(J.detach().min())})
        return loss

    it = _lbfgs(params, closure, cfg.path_iters)
    with torch.no_grad():
        J, _, x = paths(tau_all)
        exc = workspace_excursion(problem, x[..., 0], x[..., 1])
    return J, exc, stack, it


def _refine_path(problem, cfg, model, tau, history, t0):
    """L-BFGS on exposure + uniformity for one model's path; returns iterations."""
    params = list(model.xnet.parameters())
    j_line = model.scale * (problem.lam + problem.field.base) / problem.speed

    def closure():
        for p in params:
            p.grad = None
        x, dx = model.position_rate(tau)
        J, speed, _ = path_cost(problem, tau[:, 0], x, dx)
        loss = J / j_line + cfg.uniform_weight * ((speed / speed.mean() - 1) ** 2).mean()
        if cfg.w_workspace:
            loss = loss + cfg.w_workspace * workspace_penalty(problem, x[:, 0], x[:, 1], cfg.workspace_margin)
        loss.backward()
        history.append({"step": len(history) + 1, "stage": "path-refine", "total": float(loss.detach()),
                        "time_s": time.perf_counter() - t0, "L10": float(J.detach())})
        return loss

    return _lbfgs(params, closure, cfg.refine_iters)


def _fast_terms(problem, model, tau, path=None):
    y, dy = model.outputs_rates(tau, path)  # (N, 5) values and tau-derivatives in one pass
    tf = model.tf()
    return pmp_terms(problem, tau[:, 0], tf, y[:, 0], y[:, 1], y[:, 2], y[:, 3], y[:, 4],
                     dy[:, 0], dy[:, 1], dy[:, 3], dy[:, 4], dpsi=dy[:, 2])


def fast_weights(problem: Problem, cfg: FastConfig) -> dict[str, float]:
    """Unit weights on L1-L7 (the residuals are O(1) in SI units here), L8/L9 exact, small L10."""
    w = {k: 1.0 for k in TERM_NAMES[:7]}
    w.update(L8=0.0, L9=0.0, L10=cfg.w_l10)
    return w


def train_fast(problem: Problem, cfg: FastConfig) -> TrainResult:
    dev, dtype = _device(cfg), getattr(torch, cfg.dtype)
    t0 = time.perf_counter()
    tau = torch.linspace(0, 1, cfg.n_points, dtype=dtype, device=dev)[:, None]
    tf_line = math.dist(problem.x0, problem.xf) / problem.speed
    history: list = []
    steps = 0
    # Stage 1: one path per initial detour (trained together), keep the least exposure.
    models = []
    shapes = _shapes(cfg)
    if not shapes:
        raise ValueError("no initial detour: give detours or s_detours")
    for k in range(len(shapes)):
        torch.manual_seed(cfg.seed + k)
        models.append(FastModel(problem, cfg, tf_line).to(dev, dtype))
    Js, exc, stack, it = _path_stage(problem, cfg, models, tau, history, t0)
    steps += it
    Js = torch.where(torch.isfinite(Js), Js, torch.full_like(Js, math.inf))
    exc = torch.where(torch.isfinite(Js) & torch.isfinite(exc), exc, torch.full_like(exc, math.inf))
    inside = exc <= cfg.workspace_tol
    if bool(inside.any()):  # the cheapest candidate inside the box
        k = int(torch.argmin(torch.where(inside, Js, torch.full_like(Js, math.inf))))
    else:  # none inside: the least excursion
        k = int(torch.argmin(exc))
    if not math.isfinite(float(Js[k])):
        raise FloatingPointError("every initial detour diverged in the path stage")
    J_path, model, detour = float(Js[k]), models[k], list(shapes[k])
    stack.copy_to(k, model.xnet)
    if cfg.refine_iters:  # the kept path alone, L-BFGS no longer shares line searches with the others
        steps += _refine_path(problem, cfg, model, tau, history, t0)
        with torch.no_grad():
            J_path = float(path_cost(problem, tau[:, 0], *model.position_rate(tau))[0])
    with torch.no_grad():
        xk = model.position(tau)
        exc_path = float(workspace_excursion(problem, xk[:, 0], xk[:, 1]))
    # Stage 2a: tf, heading and co-states from the path.
    with torch.no_grad():
        x, dx = model.position_rate(tau)
        _, speed, t = path_cost(problem, tau[:, 0], x, dx)
        model.q.fill_(math.log(float(speed.mean()) / problem.speed / model.tf0))
        psi = torch.atan2(dx[:, 1], dx[:, 0])
        psi = model.psi_line + torch.remainder(psi - model.psi_line + math.pi, 2 * math.pi) - math.pi
        psi = psi[0] + torch.cumsum(torch.remainder(torch.diff(psi, prepend=psi[:1]) + math.pi,
                                                    2 * math.pi) - math.pi, 0)  # unwrapped
        tq = tau[:, 0] * model.tf()
        c = threat.value(problem.field, x[:, 0], x[:, 1], tq)
        ct = threat.time_derivative(problem.field, x[:, 0], x[:, 1], tq)
        Hd = desired_hamiltonian(tau[:, 0], ct, model.tf()) if problem.field.time_varying else 0 * c
        mag = -(problem.lam + c - Hd) / problem.speed
        target = torch.stack([psi, mag * torch.cos(psi), mag * torch.sin(psi)], -1)  # (N, 3)
    steps += _fit(list(model.hnet.parameters()), lambda: model.heading_costate(tau), target, cfg.fit_iters)
    # Stage 2b: the PMP residuals, Adam then L-BFGS on all parameters.
    weights = fast_weights(problem, cfg)
    params = list(model.parameters())
    if cfg.adam_epochs and cfg.pmp_iters:
        opt = torch.optim.Adam(params, lr=cfg.adam_lr)
        for _ in range(cfg.adam_epochs):
            opt.zero_grad()
            terms = _fast_terms(problem, model, tau)
            loss = weighted_sum(terms, weights)
            loss.backward()
            opt.step()
            steps += 1
            history.append({"step": len(history) + 1, "stage": "adam", "total": float(loss.detach()),
                            "time_s": time.perf_counter() - t0, **_floats(terms)})

    def pmp_closure(ps, stage, weights, box=False, path=None):
        def closure():
            for p in ps:
                p.grad = None
            terms = _fast_terms(problem, model, tau, path)
            loss = weighted_sum(terms, weights)
            if box and cfg.w_workspace:  # the path moves in this stage: keep it in the box
                xb = model.position(tau)
                loss = loss + cfg.w_workspace * workspace_penalty(problem, xb[:, 0], xb[:, 1],
                                                                  cfg.workspace_margin)
            loss.backward()
            history.append({"step": len(history) + 1, "stage": stage, "total": float(loss.detach()),
                            "time_s": time.perf_counter() - t0, **_floats(terms)})
            return loss
        return closure

    if cfg.head_iters:  # path frozen: heading, co-states and tf settle on it first
        head = [*model.hnet.parameters(), model.q]
        # no L10 here: with the path frozen it could only pull tf below the kinematic value
        head_w = {**weights, "L10": 0.0}
        with torch.no_grad():  # the path is frozen: evaluate it once, not in every iteration
            frozen = model.position_rate(tau)
        steps += _lbfgs(head, pmp_closure(head, "lbfgs-head", head_w, path=frozen), cfg.head_iters, cfg.tol)
    if cfg.pmp_iters:
        steps += _lbfgs(params, pmp_closure(params, "lbfgs", weights, box=True), cfg.pmp_iters, cfg.tol)
    train_time = time.perf_counter() - t0
    terms = _floats(_fast_terms(problem, model, tau))
    write_curve(cfg.curve, history)
    res = _sample(problem, model, cfg.n_out, dtype, dev, grad=False)
    pmp_ok = all(math.isfinite(v) for v in terms.values())
    info = {"path_cost": J_path, "detour": detour, "path_costs": [float(j) for j in Js],
            "path_excursions": [float(e) for e in exc], "path_excursion": exc_path, "weights": weights}
    return TrainResult(*res, epochs=steps, converged=pmp_ok, train_time_s=train_time,
                       terms=terms, history=history, info=info)


def train(problem: Problem, preset: str, cfg) -> TrainResult:
    """Train with the preset's recipe (``paper`` or ``fast``/``smoke``)."""
    with cpu_threads(cfg.threads, _device(cfg)):
        return train_paper(problem, cfg) if preset == "paper" else train_fast(problem, cfg)
