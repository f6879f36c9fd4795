"""Conditioned PINNs: train once per field (and goal), then answer many queries.

- ``pinn-x0``: a network conditioned on the start x0, for one field and one goal
  (the seed paper's second network).  Any start in the workspace is answered
  without retraining.
- ``pinn-pair``: conditioned on the start and the goal (the paper's "planning
  multiple paths" section): any endpoint pair of the field.

Model (z = normalized conditioning vector, tau in [0, 1]):

  x(tau)  = x0 + tau (xf - x0) + tau (1 - tau) S N_x(z, tau)     (exact end points: L8 = L9 = 0)
  psi     = atan2(dx2/dtau, dx1/dtau)                              (heading of the path itself)
  p(tau)  = -(lam + c(x, t)) / v (cos psi, sin psi) + N_p(z, tau)   (analytic co-state + correction)
  tf(z)   = |xf - x0| / v * exp(h(z))

The last layers of N_x, N_p and h start at zero, so the untrained model *is* the
cheap analytic guess (straight line at speed v, H = 0 co-states); no separate
supervised warm start is needed.  Derivatives in tau come from forward mode
(``torch.func.jvp``; a nested jvp gives d2x/dtau2 for dpsi/dtau and dH/dtau).

Loss per step, on ``batch`` random conditions x ``n_tau`` stratified tau each:
the PMP residuals L1-L7 of :func:`mintex.residuals.residual_terms` (normalized:
L3+L4 by v^2, the others by (lam + base)^2) plus the trajectory cost (static
fields: the parametrization-free J = int (lam + c)|dx/dtau|/v dtau; time-varying:
tf * mean(lam + c(x, tau tf))), divided by the straight-line cost scale.

At inference a batch of queries is one forward pass; each path is re-timed by
its arc length (t = s / v) so that x, psi and t are exactly consistent with the
kinematics (option ``retime``), which keeps the replayed terminal miss small.

Checkpoints (``torch.save``; loaded with ``weights_only=True``) hold the weights,
the resolved config, the problem (field, workspace, speed, lam) and the goal.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mintex import threat
from mintex.options import apply_options, check_at_least, check_choice
from mintex.problem import Problem
from mintex.solvers import Solver, register
from mintex.trajectory import SolverOutput, Trajectory

CHECKPOINT_FORMAT = "mintex.conditioned/1"
PROBLEM_KEYS = ("field", "workspace", "speed", "lam")  # what a checkpoint must match


@dataclass
class ConditionedConfig:
    """Training and model settings (every field can be overridden by an option)."""

    width: int = 64  # hidden units of the path network N_x (3 x 64 adaptive sine suffices here)
    depth: int = 3  # hidden layers of N_x
    costate_width: int = 32  # the co-state network only corrects an analytic co-state
    costate_depth: int = 2
    epochs: int = 0  # physics-phase Adam steps (fresh conditions each); preset "physics": 800
    batch: int = 64  # conditions (starts or pairs) per step
    n_tau: int = 24  # stratified collocation tau per condition
    lr: float = 1e-3  # Adam learning rate, cosine-decayed to lr_final (the warm start uses lr too)
    lr_final: float = 1e-5
    w_cost: float = 1.0  # weight of the normalized trajectory cost
    w_kinematics: float = 10.0  # L3 + L4 (uniform speed along the path)
    w_costate: float = 0.0  # L5 + L6 (co-state dynamics = Euler-Lagrange); 0.02 costs 3x per step
    w_hamiltonian: float = 1.0  # L1 + L7
    w_l2: float = 0.0  # L2 (dH/dtau); redundant with the others, off by default
    w_box: float = 100.0  # squared excursion [m^2] outside the workspace (paths must stay in the box)
    warm_start: str = "fmm"  # "fmm": supervised warm start on fast-marching paths; "line": none
    warm_epochs: int = 1500  # supervised steps (forward only, cheap) before the physics loss
    warm_lr: float = 3e-3  # Adam learning rate of the warm start (constant)
    warm_batch: int = 256  # teacher paths per supervised step
    warm_goals: int = 64  # pinn-pair: goals with one fast-marching solve each (pinn-x0: 1)
    warm_paths: int = 1024  # traced teacher paths in all
    warm_grid: int = 201  # fast-marching grid points per axis
    min_separation: float = 1.0  # metres: training conditions closer than this are redrawn
    seed: int = 0
    threads: int = 1  # torch CPU threads (0 = torch default); more only contend on small networks
    dtype: str = "float32"  # float64 doubles the training time for no visible gain
    n_out: int = 101  # points per answered trajectory (the evaluator splines them)
    retime: bool = True  # re-time answers by arc length (exact kinematics)
    clip: bool = True  # project answered paths into the workspace box (before re-timing)
    candidates: int = 16  # > 0: also answer from this many starts on a circle around each start,
    candidate_radius: float = 0.0  # re-anchor them to the start and keep the cheapest (cut loci); metres,
    #                                0 = per solver: 1 (pinn-x0), 3 (pinn-pair) - the measured best of each
    candidate_n_tau: int = 11  # tau points on which the candidates are ranked (the winner gets n_out)


PRESETS = {
    "fast": {},  # fast-marching warm start only: measured best delta for the training time
    "physics": {"epochs": 800},  # + 800 steps of the PMP-residual + cost loss (measured: no better)
    "smoke": {"width": 16, "depth": 2, "costate_width": 8, "costate_depth": 1, "epochs": 40,
              "batch": 16, "n_tau": 12, "lr": 5e-3, "n_out": 51, "warm_start": "line", "w_costate": 0.02},
}
SOLVER_OPTIONS = ("checkpoint",)


def resolve_config(preset: str, options: dict | None = None) -> ConditionedConfig:
    """The preset's config with ``options`` applied; unknown keys, bad types or values out of
    range raise OptionError."""
    if preset not in PRESETS:
        raise ValueError(f"preset {preset!r}: choose from {', '.join(PRESETS)}")
    cfg = apply_options(ConditionedConfig(**PRESETS[preset]), options, skip=SOLVER_OPTIONS)
    check_choice("warm_start", cfg.warm_start, ("fmm", "line"))
    check_choice("dtype", cfg.dtype, ("float32", "float64"))
    check_at_least(cfg, {**{k: 1 for k in ("width", "depth", "costate_width", "costate_depth", "batch", "n_tau")},
                         "epochs": 0, "n_out": 2})
    return cfg


# ----------------------------------------------------------------------------------------
# The model


def _build_model(kind: str, cfg: ConditionedConfig, problem: Problem):
    import torch
    from torch import nn

    from mintex.pinn.networks import mlp

    n_cond = 2 if kind == "x0" else 4

    class ConditionedPINN(nn.Module):
        """(z, tau) -> x, p, tf with exact end points (see module docstring)."""

        def __init__(self):
            super().__init__()
            self.path = mlp(n_cond + 1, 2, cfg.width, cfg.depth, "sine")
            self.costate = mlp(n_cond + 1, 2, cfg.costate_width, cfg.costate_depth, "silu")
            self.tf_head = mlp(n_cond, 1, 32, 2, "tanh")
            for net in (self.path, self.costate, self.tf_head):  # start as the analytic guess
                nn.init.zeros_(net[-1].weight)
                nn.init.zeros_(net[-1].bias)
            (a, b), (c, d) = problem.workspace
            self.register_buffer("center", torch.tensor([(a + b) / 2, (c + d) / 2]))
            self.register_buffer("halfw", torch.tensor([(b - a) / 2, (d - c) / 2]))

        def cond(self, x0, xf):  # (B, 2), (B, 2) -> z (B, n_cond)
            z0 = (x0 - self.center) / self.halfw
            return z0 if n_cond == 2 else torch.cat([z0, (xf - self.center) / self.halfw], -1)

        def tf(self, z, x0, xf):  # -> (B, 1)
            dist = torch.linalg.norm(xf - x0, dim=-1, keepdim=True)
            return dist / problem.speed * torch.exp(self.tf_head(z))

        def _inputs(self, z, tau):  # z (B, n), tau (B, N) -> (B, N, n + 1)
            zz = z[:, None, :].expand(*tau.shape, z.shape[-1])
            return torch.cat([zz, (2.0 * tau - 1.0)[..., None]], -1)

        def x(self, z, x0, xf, tau):  # -> (B, N, 2)
            s = tau[..., None]
            return (x0[:, None, :] + s * (xf - x0)[:, None, :]
                    + s * (1.0 - s) * self.halfw * self.path(self._inputs(z, tau)))

        def p_correction(self, z, tau):  # -> (B, N, 2)
            return self.costate(self._inputs(z, tau))

    model = ConditionedPINN()
    return model.to(dtype=getattr(torch, cfg.dtype))


def _evaluate_model(model, problem: Problem, x0, xf, tau, *, second: bool):
    """Everything the losses and the answers need, with tau-derivatives by forward mode.

    x0, xf (B, 2); tau (B, N).  Returns a dict of (B, N) tensors (x1, x2, dx1, ...,
    psi, p1, p2, c, c1, c2, ct, H and, with ``second``, dpsi, dp1, dp2, dH) and tf (B, 1).
    Only the networks go through jvp (a nested one for d2x/dtau2); the threat and its
    derivatives are evaluated once and the tau-derivatives of p and H follow by the
    chain rule, which is exact and several times cheaper than differentiating c by jvp."""
    import torch
    from torch.func import jvp

    f, lam, v = problem.field, problem.lam, problem.speed
    z = model.cond(x0, xf)
    tf = model.tf(z, x0, xf)  # (B, 1)
    ones = torch.ones_like(tau)

    def path(t):
        return model.x(z, x0, xf, t)

    def path_and_rate(t):
        return jvp(path, (t,), (torch.ones_like(t),))

    if second:
        (x, dx), (_, ddx) = jvp(path_and_rate, (tau,), (ones,))  # (B, N, 2) each
        pn, dpn = jvp(lambda t: model.p_correction(z, t), (tau,), (ones,))
    else:
        x, dx = path_and_rate(tau)
        pn = model.p_correction(z, tau)
    x1, x2 = x[..., 0], x[..., 1]
    speed = torch.linalg.norm(dx, dim=-1)  # (B, N)
    u = dx / speed[..., None]
    t = tau * tf
    c, c1, c2, ct = threat.derivatives(f, x1, x2, t)
    p = -(lam + c)[..., None] / v * u + pn  # (B, N, 2)
    H = lam + c + v * (p * u).sum(-1)
    out = {"tf": tf, "x1": x1, "x2": x2, "dx1": dx[..., 0], "dx2": dx[..., 1],
           "psi": torch.atan2(dx[..., 1], dx[..., 0]), "p1": p[..., 0], "p2": p[..., 1], "H": H,
           "c": c, "c1": c1, "c2": c2, "ct": ct}
    if second:
        dpsi = (dx[..., 0] * ddx[..., 1] - dx[..., 1] * ddx[..., 0]) / speed ** 2
        du = dpsi[..., None] * torch.stack([-u[..., 1], u[..., 0]], -1)
        dc = c1 * dx[..., 0] + c2 * dx[..., 1] + tf * ct  # dc/dtau along the path
        dp = -dc[..., None] / v * u - (lam + c)[..., None] / v * du + dpn
        out["dpsi"], out["dp1"], out["dp2"] = dpsi, dp[..., 0], dp[..., 1]
        out["dH"] = dc + v * ((dp * u).sum(-1) + (p * du).sum(-1))
    return out


def loss_terms(model, problem: Problem, x0, xf, tau, cfg: ConditionedConfig):
    """(total loss, dict of per-term means) on one batch of conditions x tau."""
    import torch

    from mintex.residuals import residual_terms

    second = cfg.w_costate > 0 or cfg.w_l2 > 0  # L2, L5, L6 need d2x/dtau2
    q = _evaluate_model(model, problem, x0, xf, tau, second=second)
    if not second:
        nan = float("nan") * q["x1"].detach()
        q.update(dp1=nan, dp2=nan, dH=nan)
    terms = residual_terms(
        lam=problem.lam, speed=problem.speed, time_varying=problem.field.time_varying, tau=tau,
        tf=q["tf"], x1=q["x1"], x2=q["x2"], psi=q["psi"], p1=q["p1"], p2=q["p2"], dx1=q["dx1"],
        dx2=q["dx2"], dp1=q["dp1"], dp2=q["dp2"], dH=q["dH"], c=q["c"], c1=q["c1"], c2=q["c2"],
        ct=q["ct"], x0=x0, xf=xf)
    dist = (xf - x0).norm(dim=-1)  # (B,)
    running = problem.lam + q["c"]
    if problem.field.time_varying:
        cost = q["tf"][:, 0] * running.mean(-1)
    else:  # parametrization-free: no gain from violating the kinematics
        speed = (q["dx1"] ** 2 + q["dx2"] ** 2).sqrt()
        cost = (running * speed).mean(-1) / problem.speed
    c_ref = problem.lam + problem.field.base
    cost_n = cost / (c_ref * dist / problem.speed)
    kin = (terms["L3"] + terms["L4"]) / problem.speed ** 2
    ham = (terms["L1"] + terms["L7"]) / c_ref ** 2
    total = cfg.w_cost * cost_n + cfg.w_kinematics * kin + cfg.w_hamiltonian * ham
    if cfg.w_costate > 0:
        total = total + cfg.w_costate * (terms["L5"] + terms["L6"]) / c_ref ** 2
    if cfg.w_l2 > 0:
        total = total + cfg.w_l2 * terms["L2"] / c_ref ** 2
    (a, b), (c, d) = problem.workspace
    x = torch.stack([q["x1"], q["x2"]], -1)
    over = (torch.relu(x - x.new_tensor([b, d])) + torch.relu(x.new_tensor([a, c]) - x))  # (B, N, 2) metres
    box = (over ** 2).sum(-1).mean(-1)
    total = (total + cfg.w_box * box).mean()
    log = {k: float(terms[k].detach().mean()) for k in ("L1", "L2", "L3", "L4", "L5", "L6", "L7")}
    log["cost_n"] = float(cost_n.detach().mean())
    log["box"] = float(box.detach().mean())
    log["loss"] = float(total.detach())
    return total, log


# ----------------------------------------------------------------------------------------
# Training


def _sample_conditions(kind, problem: Problem, goal, n, gen, cfg, device, dtype):
    """n conditions (x0, xf), uniform in the workspace, pairs closer than min_separation redrawn."""
    import torch

    (a, b), (c, d) = problem.workspace
    lo = torch.tensor([a, c], dtype=dtype)
    span = torch.tensor([b - a, d - c], dtype=dtype)
    x0 = torch.empty(0, 2, dtype=dtype)
    xf = torch.empty(0, 2, dtype=dtype)
    g = None if goal is None else torch.tensor(goal, dtype=dtype)
    for _ in range(100):
        s = lo + span * torch.rand(2 * n, 2, generator=gen, dtype=dtype)
        e = g.expand(2 * n, 2) if g is not None else lo + span * torch.rand(2 * n, 2, generator=gen, dtype=dtype)
        keep = (e - s).norm(dim=-1) >= cfg.min_separation
        x0, xf = torch.cat([x0, s[keep]]), torch.cat([xf, e[keep]])
        if x0.shape[0] >= n:
            break
    if x0.shape[0] < n:
        raise ValueError(f"min_separation {cfg.min_separation} leaves no training starts")
    return x0[:n].to(device), xf[:n].to(device)


def fmm_paths(problem: Problem, starts, goal, n_tau: int, grid: int = 201) -> np.ndarray:
    """Teacher paths from ``starts`` (M, 2) to ``goal`` by fast marching: (M, n_tau, 2), uniform in arc length.

    :mod:`mintex.eikonal` solves |grad T| = (lam + c)/v on a ``grid`` x ``grid`` grid (a
    time-varying field frozen at its time average 0.75 a0) and follows -grad T from every
    start at once.  Fast marching is global, so the paths lie near the globally optimal ones."""
    from mintex import eikonal

    tt = eikonal.travel_time(problem, grid, goal=goal)
    (a, b), (c, d) = problem.workspace
    max_steps = int(8 * np.hypot(b - a, d - c) / tt.spacing)  # four diagonals at half-spacing steps
    return eikonal.resample(eikonal.trace_paths(tt, problem.workspace, starts, goal, max_steps=max_steps), n_tau)


def _teacher(kind, problem: Problem, goal, cfg, gen, dtype):
    """(x0, xf, paths (M, n_tau, 2), lengths (M,)) of fast-marching teacher paths."""
    import torch

    n_goals = 1 if kind == "x0" else cfg.warm_goals
    per_goal = max(1, cfg.warm_paths // n_goals)
    x0s, xfs, paths = [], [], []
    if kind == "x0":
        goals = torch.tensor([goal], dtype=torch.float64)
    else:
        goals = _sample_conditions("pair", problem, None, n_goals, gen, cfg, "cpu", torch.float64)[1]
    for g in goals.numpy():
        s, _ = _sample_conditions("x0", problem, tuple(g), per_goal, gen, cfg, "cpu", torch.float64)
        x0s.append(s.numpy())
        xfs.append(np.broadcast_to(g, s.shape))
        paths.append(fmm_paths(problem, s.numpy(), g, 33, cfg.warm_grid))
    x0, xf, P = (np.concatenate(a) for a in (x0s, xfs, paths))
    P[:, 0], P[:, -1] = x0, xf
    length = np.linalg.norm(np.diff(P, axis=1), axis=-1).sum(1)
    return tuple(torch.as_tensor(a, dtype=dtype) for a in (x0, xf, P, length))


def _warm_start(model, kind, problem, goal, cfg, gen, device, dtype) -> dict:
    """Fit the path network to fast-marching paths (and tf to their length / v); forward passes only."""
    import torch

    t0 = time.perf_counter()
    x0, xf, P, length = (a.to(device) for a in _teacher(kind, problem, goal, cfg, gen, dtype))
    teacher_s = time.perf_counter() - t0
    tau_all = torch.linspace(0.0, 1.0, P.shape[1], dtype=dtype, device=device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.warm_lr)
    loss = torch.zeros(())
    for _ in range(cfg.warm_epochs):
        idx = torch.randint(0, x0.shape[0], (cfg.warm_batch,), generator=gen).to(device)
        a, b = x0[idx], xf[idx]
        z = model.cond(a, b)
        tau = tau_all.expand(cfg.warm_batch, -1)
        err = ((model.x(z, a, b, tau) - P[idx]) / model.halfw) ** 2
        tf_err = (torch.log(model.tf(z, a, b)[:, 0] * problem.speed / length[idx])) ** 2
        loss = err.sum(-1).mean() + 0.1 * tf_err.mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return {"teacher_paths": int(x0.shape[0]), "teacher_s": teacher_s,
            "warm_s": time.perf_counter() - t0, "warm_loss": float(loss.detach())}


def train_model(kind: str, problem: Problem, cfg: ConditionedConfig, goal=None, progress=None, device=None):
    """Train a conditioned model; returns (model, info).  ``progress(step, log)`` is called every 10 steps."""
    from mintex.pinn.networks import cpu_threads, default_device

    device = device or default_device()
    with cpu_threads(cfg.threads, device):
        return _train_model(kind, problem, cfg, goal, progress, device)


def _train_model(kind, problem, cfg, goal, progress, device):
    import torch

    if kind not in ("x0", "pair"):
        raise ValueError(f"kind {kind!r}: x0 or pair")
    if kind == "x0" and goal is None:
        goal = problem.goal
    dtype = getattr(torch, cfg.dtype)
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    model = _build_model(kind, cfg, problem).to(device)
    warm = {}
    t_start = time.perf_counter()
    if cfg.warm_start == "fmm" and cfg.warm_epochs > 0:
        import importlib.util

        if importlib.util.find_spec("skfmm") is None:
            warm = {"warm_start_skipped": "scikit-fmm is not installed"}
        else:
            warm = _warm_start(model, kind, problem, goal, cfg, gen, device, dtype)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    steps = max(cfg.epochs, 1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: (cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (
        1 + math.cos(math.pi * min(k, steps) / steps))) / cfg.lr)
    base = torch.arange(cfg.n_tau, dtype=dtype) / cfg.n_tau
    log: dict = {}
    history = []
    t0 = time.perf_counter()
    for step in range(cfg.epochs):
        x0, xf = _sample_conditions(kind, problem, goal if kind == "x0" else None, cfg.batch, gen, cfg,
                                    device, dtype)
        tau = (base + torch.rand(cfg.batch, cfg.n_tau, generator=gen, dtype=dtype) / cfg.n_tau).to(device)
        loss, log = loss_terms(model, problem, x0, xf, tau, cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % 10 == 0 or step == cfg.epochs - 1:
            history.append({"step": step, **log})
            if progress is not None:
                progress(step, log)
    model.eval()
    info = {"train_time_s": time.perf_counter() - t_start, "physics_s": time.perf_counter() - t0,
            "epochs": cfg.epochs, "final": log, "device": str(device), "history": history, **warm}
    return model, info


# ----------------------------------------------------------------------------------------
# Answering queries


def answer(model, problem: Problem, starts, goals, cfg: ConditionedConfig) -> list[Trajectory]:
    """Trajectories for many (start, goal) queries in ONE forward pass of the networks.

    The path network is sampled at ``n_out`` uniform tau; the heading is the tangent
    of the sampled path (second-order finite differences), the times are its arc
    length / v (``retime``; else tau * tf) and the co-states p = -(lam + c)/v u + N_p."""
    import torch

    par = next(model.parameters())
    starts = np.array(starts, float).reshape(-1, 2)
    goals = np.array(goals, float).reshape(-1, 2)
    n, m = starts.shape[0], cfg.n_out
    (a, b), (c, d) = problem.workspace

    def forward(x0_np, xf_np, tau_np):  # -> x (B, M, 2), p correction (B, M, 2), tf (B, 1)
        x0 = torch.as_tensor(x0_np, dtype=par.dtype, device=par.device)
        xf = torch.as_tensor(xf_np, dtype=par.dtype, device=par.device)
        tau = torch.as_tensor(tau_np, dtype=par.dtype, device=par.device).expand(x0.shape[0], tau_np.size)
        with torch.no_grad():
            z = model.cond(x0, xf)
            return (model.x(z, x0, xf, tau).double().cpu().numpy(),
                    model.p_correction(z, tau).double().cpu().numpy(),
                    model.tf(z, x0, xf).double().cpu().numpy())

    def anchored(x, from_starts, tau_np):  # candidate paths moved to start at their query's start
        x = x + (1.0 - tau_np)[None, :, None] * (np.tile(starts, (len(x) // n, 1)) - from_starts)[:, None, :]
        x[:, -1] = np.tile(goals, (len(x) // n, 1))
        return np.clip(x, [a, c], [b, d]) if cfg.clip else x

    tau1 = np.linspace(0.0, 1.0, m)
    src = starts
    k = cfg.candidates
    if k > 0:  # neighbouring starts: near a cut locus the network averages two routes, they do not
        ang = 2 * np.pi * np.arange(k) / k
        ring = cfg.candidate_radius * np.stack([np.cos(ang), np.sin(ang)], -1)  # (k, 2)
        near = np.clip(starts[None] + ring[:, None], [a, c], [b, d]).reshape(-1, 2)  # (k n, 2)
        allx0 = np.concatenate([starts, near])
        # Rank the k + 1 candidates on a coarse tau grid (cheap), then sample only the winner finely.
        tauc = np.linspace(0.0, 1.0, max(3, min(cfg.candidate_n_tau, m)))
        xc = anchored(forward(allx0, np.tile(goals, (k + 1, 1)), tauc)[0], allx0, tauc)
        mid = 0.5 * (xc[:, 1:] + xc[:, :-1])
        seg = np.linalg.norm(np.diff(xc, axis=1), axis=-1)
        t_mid = (np.cumsum(seg, -1) - 0.5 * seg) / problem.speed  # arc-length times (time-varying fields)
        J = ((problem.lam + threat.value(problem.field, mid[..., 0], mid[..., 1], t_mid))
             * seg).sum(-1).reshape(k + 1, n)
        src = allx0[J.argmin(0) * n + np.arange(n)]  # (n, 2): the start each answer is sampled from
    x, pn, tf = forward(src, goals, tau1)
    if k > 0:
        x = anchored(x, src, tau1)
    x[:, 0], x[:, -1] = starts, goals
    if cfg.clip:  # the network may overshoot the box near its edges; the problem's paths stay inside
        x = np.clip(x, [a, c], [b, d])
    dx = np.gradient(x, tau1, axis=1, edge_order=2)  # (n, m, 2)
    psi = np.unwrap(np.arctan2(dx[..., 1], dx[..., 0]), axis=-1)
    if cfg.retime:  # t = arc length / v: exact constant-speed kinematics along the sampled path
        seg = np.linalg.norm(np.diff(x, axis=1), axis=-1)
        t = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, -1)], -1) / problem.speed
    else:
        t = tau1[None, :] * tf
    c = threat.value(problem.field, x[..., 0], x[..., 1], t)
    u = np.stack([np.cos(psi), np.sin(psi)], -1)
    p = -(problem.lam + c)[..., None] / problem.speed * u + pn
    return [Trajectory(t[k], x[k], psi[k], p[k]) for k in range(n)]


# ----------------------------------------------------------------------------------------
# Checkpoints


def save_checkpoint(path, solver_name: str, model, cfg: ConditionedConfig, problem: Problem, goal,
                    train_info: dict) -> None:
    import torch

    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    info = {k: v for k, v in train_info.items() if k != "history"}
    payload = {"format": CHECKPOINT_FORMAT, "solver": solver_name, "config": asdict(cfg),
               "problem": problem.to_json(), "goal": None if goal is None else [float(g) for g in goal],
               "state_dict": state, "train": info, "history": train_info.get("history", [])}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint(path, solver_name: str, problem: Problem):
    """(model, cfg, goal, train_info); ValueError with a one-line reason when it does not fit."""
    import torch

    from mintex.pinn.networks import default_device

    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same clear message
        raise ValueError(f"checkpoint {path}: cannot read ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"checkpoint {path}: not a {CHECKPOINT_FORMAT} checkpoint")
    if ck["solver"] != solver_name:
        raise ValueError(f"checkpoint {path}: trained for {ck['solver']}, not {solver_name}")
    mine = problem.to_json()
    for key in PROBLEM_KEYS:
        if ck["problem"][key] != mine[key]:
            raise ValueError(f"checkpoint {path}: trained for another {key} than this problem's "
                             f"(retrain with python -m mintex.train)")
    cfg = ConditionedConfig(**ck["config"])
    trained_on = Problem.from_json(ck["problem"])
    model = _build_model("x0" if solver_name == "pinn-x0" else "pair", cfg, trained_on)
    model.load_state_dict(ck["state_dict"])
    model.to(default_device()).eval()
    goal = None if ck["goal"] is None else tuple(ck["goal"])
    return model, cfg, goal, ck.get("train", {})


# ----------------------------------------------------------------------------------------
# Solvers


class _Conditioned(Solver):
    handles = ("static", "time_varying")
    requires = ("torch",)
    presets = tuple(PRESETS)
    kind = "pair"

    @classmethod
    def check_options(cls, preset, options):
        return resolve_config(preset or cls.presets[0], options)

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        self.cfg = self.check_options(self.preset, self.options)
        self.models: dict = {}  # goal (or None for pinn-pair) -> (model, train_info)
        ckpt = self.options.get("checkpoint")
        if ckpt:
            model, cfg, goal, info = load_checkpoint(ckpt, self.name, problem)
            # the checkpoint's own architecture; query-time settings may still be overridden
            query_keys = ("n_out", "retime", "clip", "candidates", "candidate_radius", "candidate_n_tau")
            overrides = {k: v for k, v in self.options.items() if k in query_keys}
            self.cfg = dataclasses.replace(cfg, **overrides)
            self.models[goal] = (model, {**info, "checkpoint": str(ckpt)})
        if self.cfg.candidate_radius <= 0:
            self.cfg = dataclasses.replace(self.cfg, candidate_radius=1.0 if self.kind == "x0" else 3.0)
        if not ckpt:
            self._train(problem.goal if self.kind == "x0" else None)

    def _key(self, goal):
        return None if self.kind == "pair" else tuple(float(g) for g in goal)

    def _train(self, goal):
        key = self._key(goal) if goal is not None else None
        model, info = train_model(self.kind, self.problem, self.cfg, goal=key)
        self.models[key] = (model, info)
        return model, info

    def model_for(self, goal):
        """(model, info, trained_now) for queries to ``goal``."""
        key = self._key(goal)
        if key in self.models:
            return (*self.models[key], False)
        return (*self._train(goal), True)

    def save(self, path, goal=None) -> None:
        """Write the model (pinn-x0: the one for ``goal``, default the build problem's goal) to ``path``."""
        key = None if self.kind == "pair" else self._key(goal if goal is not None else self.problem.goal)
        if key not in self.models:
            raise ValueError(f"no trained {self.name} model for goal {key}")
        model, info = self.models[key]
        save_checkpoint(path, self.name, model, self.cfg, self.problem, key, info)

    def solve_batch(self, starts, goals=None) -> list[Trajectory]:
        """Answer many queries with one forward pass (pinn-x0: one goal for all; default the model's)."""
        starts = np.asarray(starts, float).reshape(-1, 2)
        if goals is None:
            goals = np.broadcast_to(self.problem.xf if self.kind == "pair" or not self.models
                                    else np.asarray(next(iter(self.models)), float), starts.shape)
        goals = np.broadcast_to(np.asarray(goals, float).reshape(-1, 2), starts.shape)
        if self.kind == "x0" and np.ptp(goals, axis=0).max() > 0:
            raise ValueError("pinn-x0 answers one goal per batch; split the queries by goal")
        model, _, _ = self.model_for(goals[0])
        return answer(model, self.problem, starts, goals, self.cfg)

    def solve(self, problem: Problem) -> SolverOutput:
        mine, theirs = self.problem.to_json(), problem.to_json()
        for key in PROBLEM_KEYS:
            if mine[key] != theirs[key]:
                return SolverOutput.failed(f"{self.name} was built for another {key}; build it for this problem")
        try:
            model, info, trained_now = self.model_for(problem.goal)
            t0 = time.perf_counter()
            traj = answer(model, problem, problem.x0[None], problem.xf[None], self.cfg)[0]
            query = time.perf_counter() - t0
        except Exception as exc:  # noqa: BLE001 - a solver reports failures, it does not raise
            return SolverOutput.failed(f"{type(exc).__name__}: {exc}")
        out_info = {"query_time_s": query, "train_time_s": info.get("train_time_s"),
                    "trained_for_this_goal": trained_now}
        if "checkpoint" in info:
            out_info["checkpoint"] = info["checkpoint"]
        msg = "answered from the trained model"
        if trained_now:
            msg = f"trained a new {self.name} model for goal {list(problem.goal)}, then answered"
        return SolverOutput("ok", msg, traj, iterations=info.get("epochs"), info=out_info)

    def config(self) -> dict:
        return {"preset": self.preset, **asdict(self.cfg),
                **({"checkpoint": self.options["checkpoint"]} if self.options.get("checkpoint") else {})}


@register
class PinnX0(_Conditioned):
    name = "pinn-x0"
    kind = "x0"
    description = "PINN conditioned on the start (one field and goal): train once, answer any start"


@register
class PinnPair(_Conditioned):
    name = "pinn-pair"
    kind = "pair"
    description = "PINN conditioned on start and goal: train once per field, answer any pair"
