"""``pinn --preset paper``: the seed paper's recipe for one endpoint pair.

Two networks on (x0, tau) — a 3 x 128 adaptive-sine state network giving x, psi and tf,
a 5 x 128 SiLU co-state network giving p — trained together by one Adam on L1-L10 with
the Table I weights and the paper's learning-rate annealing, the lr divided at epoch
7,500, at most 10,000 epochs, 512 collocation points, L2 regularization of the co-state
weights.  docs/pinn.md has one row per element of the method: what the paper says, what
this preset does, and "ours" where the paper is silent.

The tau-derivatives are forward-mode tangents through the layers (``derivatives =
'tangent'``, the default) or ``torch.autograd.grad`` as in the paper (``'autograd'``);
both compute the same exact derivatives (dH/dtau by the chain rule in the first case),
the first in one pass instead of five.  Checkpoints (``checkpoints``): the networks' answer
every ``checkpoint_every`` epochs.  Options: :class:`PaperConfig`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch
from torch import nn

from mintex.neural.pinn.common import TrainResult, device_of, floats, sample, trajectory_of, write_curve
from mintex.neural.pinn.losses import (
    TERM_NAMES,
    Annealer,
    paper_weights,
    pmp_terms,
    weighted_sum,
    workspace_penalty,
)
from mintex.neural.pinn.networks import CostateNet, StateNet, mlp_tangent
from mintex.physics.residuals import hamiltonian
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder


@dataclass
class PaperConfig:
    """The paper's hyperparameters ("Tuning Hyperparameters" section); "ours" where it is silent."""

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
    anneal: bool = True  # the paper's learning-rate annealing of the loss weights (paper: "we also implement")
    anneal_alpha: float = 0.9  # its moving-average factor on the old weight (paper)
    anneal_every: int = 10  # steps between weight updates (ours: Wang et al.'s code)
    # The defaults of the six open choices below are reading r7 of the readings screen (docs/pinn.md,
    # benchmarks/paper_readings.py), the closest to Tables II and III over both fields; ours, as the
    # paper leaves them open.  Reading r1 (the preset before the screen): anneal_ref L1, anneal_mode
    # replace, anneal_cap 0, w_l10 1.
    anneal_ref: str = "L9"  # the reference loss L1..L9 or "heaviest" (Table I's: L1 static, L5 time-varying)
    # (the paper names no L_ref)
    anneal_weighted: bool = False  # denominator mean|grad(lambda_k L_k)| as in Wang et al.'s code (paper: of L_k)
    anneal_terms: str = "all"  # the annealed terms: "all" (paper: k = 1..10) or a list of names and ranges,
    # e.g. "L8,L9" (Wang et al.), "L1-L9" (L10 keeps w_l10)
    anneal_mode: str = "multiply"  # lambda_k "replace"-s Table I's w_k (starting there; the paper's loss has
    # lambda_k alone) or multiplies it
    anneal_cap: float = 10.0  # bound every annealed weight by anneal_cap x its Table I weight; 0 = none
    w_l10: float = 0.0  # initial weight of the cost term L10 (the paper gives none); 0 = no L10
    tf: str = "head"  # tf from a head on x0 ("head", ours), a free "scalar" or the state net's 4th "output"
    tol: float = 1e-3  # stop when every weighted-in unweighted L1-L9 is below tol (ours: "a minimum accuracy");
    # 0 = never stop early
    seed: int = 0  # torch seed; CPU runs are reproducible
    device: str = "auto"  # auto = CUDA when present, else CPU
    dtype: str = "float32"  # the paper trained in PyTorch's default float32
    derivatives: str = "tangent"  # 'tangent' (forward mode, one pass) or 'autograd' (the paper's way)
    curve: str = ""  # CSV file for the per-epoch training curve (every loss term); "" = none
    n_out: int = 512  # trajectory samples returned (uniform in tau)
    threads: int = 1  # torch CPU threads while training (restored after)
    w_workspace: float = 0.0  # weight of the workspace-box penalty; 0 = off, as in the paper (it has none)
    workspace_margin: float = 0.03  # m: the penalty acts from this far inside the box edges
    checkpoints: bool = True  # record intermediate answers (SolverOutput.checkpoints); off: none made
    checkpoint_every: int = 500  # epochs between checkpoints (0 = none)
    # Choices the paper's text leaves open that the authors' published answer (the CSV of their
    # repository) and their follow-up code (hybrid_optimal_control_methods) hint at: the second readings
    # screen, on the authors' published pair (benchmarks/published.py, docs/pinn.md).  The defaults are its
    # reading n-D, the one that reproduces that pair: tf_start 1.25, out_scale metres, p_scale 10; the rest
    # as reading r7.
    tf_start: float = 1.25  # tf's initial value as k x the straight-line time |xf - x0|/v (follow-up: 1.25-2);
    # 0 = softplus(1) x the time to cross the workspace (reading r7)
    tf_delay: int = 0  # epochs before tf is trained (follow-up: 500; 0 = from the first epoch)
    tf_lr: float = 0.0  # tf's own Adam learning rate once trained (follow-up: 1e-3); 0 = the networks' lr
    out_scale: str = "metres"  # positions x = centre + net ("metres", as the follow-up's raw outputs) or
    # centre + half-width x net ("workspace", reading r7)
    in_scale: str = "workspace"  # the start input (x0 - centre)/half-width ("workspace", ours) or x0 ("metres")
    p_scale: float = 10.0  # co-states = p_scale x the co-state network's output (the CSV's |p| is 0.4-0.7; a
    # fresh network's output is about 0.04; reading r7: 1)
    value_weights: bool = False  # the follow-up's weighting by value in place of the annealing:
    # r_k = exp(L_k) + 0.5 exp(L_k/1e-4), each clipped at 500; lambda <- 0.8 lambda + 0.2 r/sum(r) each epoch
    residual: str = "time"  # the dynamics residuals in t ((1/tf) dx/dtau - v cos psi, the paper's) or in
    # tau (dx/dtau - tf v cos psi, the follow-up's); the reported L1-L9 are always the paper's
    loss: str = "mse"  # each term's reduction: "mse" (the paper's) or "huber" (the follow-up's, delta below)
    huber_delta: float = 0.1  # the Huber loss's delta (follow-up: 0.1)
    lr_steps: str = ""  # epochs at which every lr is multiplied by lr_gamma (follow-up: "5000,10000");
    # "" = the paper's single division at decay_epoch
    lr_gamma: float = 0.8  # the factor at each of lr_steps (follow-up: 0.8)


class PaperModel(nn.Module):
    """The paper's two networks on inputs (x0 normalized, tau)."""

    def __init__(self, problem: Problem, cfg: PaperConfig):
        super().__init__()
        (a, b), (c, d) = problem.workspace
        self.center = ((a + b) / 2, (c + d) / 2)
        self.half = max(b - a, d - c) / 2  # workspace coordinates -> about [-1, 1]
        if cfg.tf_start > 0:  # k x the straight-line time at raw = 0 (softplus(1) cancels)
            line = math.dist(problem.x0, problem.xf) / problem.speed
            self.tf_unit = cfg.tf_start * line / math.log1p(math.e)
        else:  # tf in units of the time to cross the workspace
            self.tf_unit = 2 * self.half / problem.speed
        self.x_gain = self.half if cfg.out_scale == "workspace" else 1.0  # metres per unit of output
        self.p_gain = cfg.p_scale
        self.state = StateNet(2, cfg.state_width, cfg.state_depth, "sine")
        self.costate = CostateNet(2, cfg.costate_width, cfg.costate_depth, "silu")
        if cfg.in_scale == "workspace":
            self.z = ((problem.x0[0] - self.center[0]) / self.half, (problem.x0[1] - self.center[1]) / self.half)
        else:
            self.z = (float(problem.x0[0]), float(problem.x0[1]))
        # tf: "head" (StateNet's head on x0 plus a bias), "scalar" (the bias alone) or "output" (a 4th
        # output of the state network's last layer, averaged over the points).  The other networks
        # are drawn first, so their initial weights are the same in all three.
        if cfg.tf != "head":
            self.state.tf_head = None
        self.tf_out = nn.Linear(cfg.state_width, 1) if cfg.tf == "output" else None

    def _z(self, tau):
        return torch.tensor(self.z, dtype=tau.dtype, device=tau.device).expand(tau.shape[0], 2)

    def _tf(self, raw):
        return self.tf_unit * nn.functional.softplus(raw + 1.0)

    def forward(self, tau):
        """tau (N, 1) -> x1, x2, psi, p1, p2 (N,) and tf (scalar)."""
        z = self._z(tau)
        if self.tf_out is not None:
            h = self.state.body[:-1](torch.cat([z, tau], -1))
            out, raw = self.state.body[-1](h), None
            # one tf per trajectory: d/dtau (autograd) must not see its dependence on the points
            h_tf = self.state.body[:-1](torch.cat([z, tau.detach()], -1)) if tau.requires_grad else h
            tf = self._tf(self.tf_out(h_tf)[:, 0]).mean()
        else:
            out, raw = self.state(z, tau)
            tf = self._tf(raw[0, 0])
        p = self.p_gain * self.costate(z, tau)
        x1 = self.center[0] + self.x_gain * out[:, 0]
        x2 = self.center[1] + self.x_gain * out[:, 1]
        return x1, x2, out[:, 2], p[:, 0], p[:, 1], tf

    def rates(self, tau):
        """The outputs and their tau-derivatives by tangents through the layers (one pass):
        (x1, x2, psi, p1, p2), (dx1, dx2, dpsi, dp1, dp2) (N,) each, and tf."""
        z = self._z(tau)
        inp = torch.cat([z, tau], -1)
        dinp = torch.zeros_like(inp)
        dinp[:, -1] = 1.0
        if self.tf_out is not None:
            h, dh = mlp_tangent(self.state.body[:-1], inp, dinp)
            last = self.state.body[-1]
            out, dout = last(h), dh @ last.weight.T
            tf = self._tf(self.tf_out(h)[:, 0]).mean()
        else:
            out, dout = mlp_tangent(self.state.body, inp, dinp)
            head = self.state.tf_head
            tf = self._tf(self.state.tf_bias + head(z[:1])[0, 0] if head is not None else self.state.tf_bias)
        p, dp = mlp_tangent(self.costate.body, inp, dinp)
        p, dp, g = self.p_gain * p, self.p_gain * dp, self.x_gain
        x1 = self.center[0] + g * out[:, 0]
        x2 = self.center[1] + g * out[:, 1]
        vals = (x1, x2, out[:, 2], p[:, 0], p[:, 1])
        ders = (g * dout[:, 0], g * dout[:, 1], dout[:, 2], dp[:, 0], dp[:, 1])
        return vals, ders, tf

    def tf_parameters(self) -> list[nn.Parameter]:
        """The parameters that only tf depends on (its head and bias, or its output layer)."""
        if self.tf_out is not None:
            return list(self.tf_out.parameters())
        head = self.state.tf_head
        return [self.state.tf_bias, *(head.parameters() if head is not None else ())]


def paper_terms(problem: Problem, model: PaperModel, tau, derivatives: str = "tangent", reduce: bool = True):
    """L1-L10 and the outputs (x1, x2, psi, p1, p2, tf) on the collocation points ``tau`` (N, 1);
    ``reduce=False``: L1-L7 per point (squared residuals, N,)."""
    if derivatives == "tangent":
        (x1, x2, psi, p1, p2), (dx1, dx2, dpsi, dp1, dp2), tf = model.rates(tau)
        terms = pmp_terms(problem, tau[:, 0], tf, x1, x2, psi, p1, p2, dx1, dx2, dp1, dp2, dpsi=dpsi,
                          reduce=reduce)
        return terms, (x1, x2, psi, p1, p2, tf)
    x1, x2, psi, p1, p2, tf = model(tau)

    def d(y):
        return torch.autograd.grad(y.sum(), tau, create_graph=True)[0][:, 0]

    c = threat.value(problem.field, x1, x2, tau[:, 0] * tf)
    H = hamiltonian(problem.lam, problem.speed, c, p1, p2, psi)
    terms = pmp_terms(problem, tau[:, 0], tf, x1, x2, psi, p1, p2, d(x1), d(x2), d(p1), d(p2), dH=d(H),
                      reduce=reduce)
    return terms, (x1, x2, psi, p1, p2, tf)


_PER_TF = ("L2", "L3", "L4", "L5", "L6")  # the residuals that divide a tau-derivative by tf


def training_terms(point_terms: dict, tf, residual: str = "time", loss: str = "mse", delta: float = 0.1):
    """The terms the optimizer sees, from :func:`paper_terms` with ``reduce=False``: the paper's L1-L10
    ("time", "mse"), or the dynamics residuals in tau (L2-L6 times tf: dx/dtau - tf v cos psi) and/or
    each term's squared residuals reduced by the Huber loss of ``delta`` (L8, L9: of the distance)."""
    out = {}
    for k, sq in point_terms.items():
        if k == "L10":
            out[k] = sq
            continue
        if residual == "tau" and k in _PER_TF:
            sq = sq * tf ** 2
        if loss == "huber":
            big = delta * (torch.sqrt(torch.clamp(sq, min=delta ** 2)) - 0.5 * delta)
            sq = torch.where(sq < delta ** 2, 0.5 * sq, big)
        out[k] = sq.mean(-1) if sq.dim() else sq
    return out


def reduced(point_terms: dict) -> dict:
    """The paper's L1-L10 from per-point terms (means over the points)."""
    return {k: (v.mean(-1) if k != "L10" and v.dim() else v) for k, v in point_terms.items()}


class ValueWeights:
    """The follow-up's weighting by value: every epoch r_k = min(exp(L_k), 500) + 0.5 min(exp(L_k/1e-4),
    500) over the weighted-in terms, lambda <- 0.8 lambda + 0.2 r/sum(r) (lambda starts at 1); the loss
    weights are Table I's times lambda (L10 keeps its own weight)."""

    def __init__(self, weights: dict[str, float], alpha: float = 0.8, floor: float = 1e-4, cap: float = 500.0):
        self.initial, self.alpha, self.floor, self.cap = dict(weights), alpha, floor, cap
        self.keys = [k for k, w in weights.items() if w and k != "L10"]
        self.factors = dict.fromkeys(self.keys, 1.0)

    def update(self, terms: dict) -> dict[str, float]:
        vals = [float(terms[k].detach()) for k in self.keys]
        r = [min(math.exp(min(v, 700.0)), self.cap) + 0.5 * min(math.exp(min(v / self.floor, 700.0)), self.cap)
             for v in vals]
        total = sum(r)
        for k, rk in zip(self.keys, r):
            self.factors[k] = self.alpha * self.factors[k] + (1 - self.alpha) * rk / total
        return {k: w * self.factors.get(k, 1.0) for k, w in self.initial.items()}


def annealed_terms(spec: str) -> list[str] | None:
    """The terms named by ``anneal_terms``: None for "all", else the names of a comma list of terms
    ("L8") and ranges ("L1-L9"); ValueError for anything else."""
    if spec.strip() == "all":
        return None
    names: list[str] = []
    for item in (x.strip() for x in spec.split(",")):
        lo, dash, hi = item.partition("-")
        ends = [lo.strip(), hi.strip()] if dash else [item]
        if not all(e in TERM_NAMES for e in ends):
            raise ValueError(item)
        i, j = TERM_NAMES.index(ends[0]), TERM_NAMES.index(ends[-1])
        if j < i:
            raise ValueError(item)
        names += [k for k in TERM_NAMES[i:j + 1] if k not in names]
    return names


def reference_term(ref: str, weights: dict[str, float]) -> str:
    """The annealing's reference: ``ref`` itself, or for "heaviest" the first L1-L9 of largest weight."""
    if ref != "heaviest":
        return ref
    return max(TERM_NAMES[:9], key=lambda k: (weights[k], -TERM_NAMES.index(k)))


def train_paper(problem: Problem, cfg: PaperConfig) -> TrainResult:
    dev, dtype = device_of(cfg), getattr(torch, cfg.dtype)
    torch.manual_seed(cfg.seed)
    model = PaperModel(problem, cfg).to(dev, dtype)
    weights = paper_weights(problem.field.kind, cfg.w_l10)
    checked = [k for k in TERM_NAMES[:9] if weights[k]]
    decay = cfg.decay or (10.0 if problem.field.time_varying else 2.0)
    steps = {int(e) for e in cfg.lr_steps.split(",") if e.strip()}
    params = list(model.parameters())
    tf_params = model.tf_parameters() if cfg.tf_delay or cfg.tf_lr else []
    tf_ids = {id(p) for p in tf_params}
    opt = torch.optim.Adam([p for p in params if id(p) not in tf_ids], lr=cfg.lr)
    if tf_params and not cfg.tf_delay:
        opt.add_param_group({"params": tf_params, "lr": cfg.tf_lr or cfg.lr})
    chosen = annealed_terms(cfg.anneal_terms)
    ref = reference_term(cfg.anneal_ref, weights)
    annealer = (Annealer(weights, cfg.anneal_alpha, ref, cfg.anneal_every, cfg.anneal_weighted, chosen,
                         cfg.anneal_mode, cfg.anneal_cap) if cfg.anneal and not cfg.value_weights else None)
    by_value = ValueWeights(weights) if cfg.value_weights else None
    costate_w = [m.weight for m in model.costate.modules() if isinstance(m, nn.Linear)]
    tau = torch.linspace(0, 1, cfg.n_points, dtype=dtype, device=dev)[:, None]
    if cfg.derivatives == "autograd":
        tau.requires_grad_(True)
    history, converged, epoch, t0, w = [], False, 0, time.perf_counter(), weights
    rec = CheckpointRecorder(cfg.checkpoints and cfg.checkpoint_every > 0)
    for epoch in range(1, cfg.epochs + 1):
        _schedule(opt, cfg, epoch, decay, steps, tf_params)
        opt.zero_grad()
        for p in tf_params:
            p.grad = None
        per_point, out = paper_terms(problem, model, tau, cfg.derivatives, reduce=False)
        terms = reduced(per_point)
        fit = training_terms(per_point, out[5], cfg.residual, cfg.loss, cfg.huber_delta)
        if by_value:
            w = by_value.update(fit)
        else:
            w = annealer.update(fit, params) if annealer else weights
        loss = weighted_sum(fit, w) + cfg.l2 * sum((p ** 2).sum() for p in costate_w)
        if cfg.w_workspace:  # optional, not in the paper
            loss = loss + cfg.w_workspace * workspace_penalty(problem, out[0], out[1], cfg.workspace_margin)
        if not torch.isfinite(loss):
            break
        loss.backward()
        opt.step()
        row = floats(terms)
        history.append({"step": epoch, "stage": "adam", "time_s": time.perf_counter() - t0,
                        "total": float(loss.detach()), **row})
        if max(row[k] for k in checked) < cfg.tol:
            converged = True
            break
        if rec.enabled and epoch % cfg.checkpoint_every == 0 and epoch < cfg.epochs:
            rec.add(f"epoch {epoch}", lambda: trajectory_of(model, cfg.n_out, dtype, dev))
    train_time = time.perf_counter() - t0
    write_curve(cfg.curve, history)
    res = sample(model, cfg.n_out, dtype, dev)
    terms, _ = paper_terms(problem, model, tau, cfg.derivatives)
    info = {"weights": dict(w), "lr_decay": decay if not steps else cfg.lr_gamma,
            "annealed": bool(annealer), "value_weights": bool(by_value)}
    return TrainResult(*res, epochs=epoch, converged=converged, train_time_s=train_time,
                       terms=floats(terms), history=history, info=info, checkpoints=rec.checkpoints)


def _schedule(opt, cfg: PaperConfig, epoch: int, decay: float, steps: set[int], tf_params: list) -> None:
    """The learning rates before ``epoch``: the paper's division at decay_epoch, or x lr_gamma at each of
    ``steps``; tf's group joins after tf_delay epochs (at tf_lr, or the networks' current lr)."""
    if tf_params and cfg.tf_delay and epoch == cfg.tf_delay + 1:
        opt.add_param_group({"params": tf_params, "lr": cfg.tf_lr or opt.param_groups[0]["lr"]})
    if steps:
        if epoch - 1 in steps:
            for g in opt.param_groups:
                g["lr"] *= cfg.lr_gamma
    elif epoch == cfg.decay_epoch + 1:
        for g in opt.param_groups:
            g["lr"] = g["lr"] / decay
