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

import time
from dataclasses import dataclass

import torch
from torch import nn

from mintex import threat
from mintex.pinn.common import TrainResult, device_of, floats, sample, trajectory_of, write_curve
from mintex.pinn.losses import (
    TERM_NAMES,
    Annealer,
    paper_weights,
    pmp_terms,
    weighted_sum,
    workspace_penalty,
)
from mintex.pinn.networks import CostateNet, StateNet, mlp_tangent
from mintex.problem import Problem
from mintex.residuals import hamiltonian
from mintex.trajectory import CheckpointRecorder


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
        p = self.costate(z, tau)
        x1 = self.center[0] + self.half * out[:, 0]
        x2 = self.center[1] + self.half * out[:, 1]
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
        x1 = self.center[0] + self.half * out[:, 0]
        x2 = self.center[1] + self.half * out[:, 1]
        vals = (x1, x2, out[:, 2], p[:, 0], p[:, 1])
        ders = (self.half * dout[:, 0], self.half * dout[:, 1], dout[:, 2], dp[:, 0], dp[:, 1])
        return vals, ders, tf


def paper_terms(problem: Problem, model: PaperModel, tau, derivatives: str = "tangent"):
    """L1-L10 and the outputs (x1, x2, psi, p1, p2, tf) on the collocation points ``tau`` (N, 1)."""
    if derivatives == "tangent":
        (x1, x2, psi, p1, p2), (dx1, dx2, dpsi, dp1, dp2), tf = model.rates(tau)
        terms = pmp_terms(problem, tau[:, 0], tf, x1, x2, psi, p1, p2, dx1, dx2, dp1, dp2, dpsi=dpsi)
        return terms, (x1, x2, psi, p1, p2, tf)
    x1, x2, psi, p1, p2, tf = model(tau)

    def d(y):
        return torch.autograd.grad(y.sum(), tau, create_graph=True)[0][:, 0]

    c = threat.value(problem.field, x1, x2, tau[:, 0] * tf)
    H = hamiltonian(problem.lam, problem.speed, c, p1, p2, psi)
    terms = pmp_terms(problem, tau[:, 0], tf, x1, x2, psi, p1, p2, d(x1), d(x2), d(p1), d(p2), dH=d(H))
    return terms, (x1, x2, psi, p1, p2, tf)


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
    params = list(model.parameters())
    opt = torch.optim.Adam(params, lr=cfg.lr)
    chosen = annealed_terms(cfg.anneal_terms)
    ref = reference_term(cfg.anneal_ref, weights)
    annealer = (Annealer(weights, cfg.anneal_alpha, ref, cfg.anneal_every, cfg.anneal_weighted, chosen,
                         cfg.anneal_mode, cfg.anneal_cap) if cfg.anneal else None)
    costate_w = [m.weight for m in model.costate.modules() if isinstance(m, nn.Linear)]
    tau = torch.linspace(0, 1, cfg.n_points, dtype=dtype, device=dev)[:, None]
    if cfg.derivatives == "autograd":
        tau.requires_grad_(True)
    history, converged, epoch, t0, w = [], False, 0, time.perf_counter(), weights
    rec = CheckpointRecorder(cfg.checkpoints and cfg.checkpoint_every > 0)
    for epoch in range(1, cfg.epochs + 1):
        if epoch == cfg.decay_epoch + 1:
            for g in opt.param_groups:
                g["lr"] = cfg.lr / decay
        opt.zero_grad()
        terms, out = paper_terms(problem, model, tau, cfg.derivatives)
        w = annealer.update(terms, params) if annealer else weights
        loss = weighted_sum(terms, w) + cfg.l2 * sum((p ** 2).sum() for p in costate_w)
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
    info = {"weights": dict(w), "lr_decay": decay, "annealed": bool(annealer)}
    return TrainResult(*res, epochs=epoch, converged=converged, train_time_s=train_time,
                       terms=floats(terms), history=history, info=info, checkpoints=rec.checkpoints)
