"""Training of the conditioned networks: condition sampling, fast-marching teacher paths, the
supervised fit to them, and the PMP stage.

- :func:`fit_teacher_paths`: the supervised fit of the path network (and of tf) to
  fast-marching paths; the whole training of ``nn-*``, the optional warm start of ``pinn-*``.
- :func:`pmp_stage`: Adam on the PMP loss :func:`mintex.neural.pinn.conditioned_model.loss_terms`
  over freshly sampled conditions (starts, or start-goal pairs) and stratified tau, with
  every parameter of the model in the optimizer; cosine learning-rate decay.
- :func:`train_model`: the stages the config asks for (``cfg.stages``), seeded.  Its info
  records, per stage, the wall and CPU seconds, and after the PMP stage the parameters that it left
  unchanged from their warm-start value (``pmp_unchanged``; empty when every one trained).
"""

from __future__ import annotations

import math
import time

import numpy as np

from mintex.neural.pinn.conditioned_model import build_model, loss_terms
from mintex.problem.spec import Problem


def sample_conditions(kind, problem: Problem, goal, n, gen, cfg, device, dtype):
    """n conditions (x0, xf), uniform in the workspace (``kind`` "x0": all to ``goal``); pairs
    closer than ``cfg.min_separation`` are redrawn."""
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

    :mod:`mintex.physics.eikonal` solves |grad T| = (lam + c)/v on a ``grid`` x ``grid`` grid (a
    time-varying field frozen at its time average 0.75 a0) and follows -grad T from every
    start at once.  Fast marching is global, so the paths lie near the globally optimal ones."""
    from mintex.physics import eikonal
    from mintex.problem.domain import grid_points, solve_domain

    box = solve_domain(problem)  # the workspace, or a larger domain without the box constraint
    tt = eikonal.travel_time(problem, grid_points(grid, problem.workspace, box), goal=goal, box=box)
    (a, b), (c, d) = box
    max_steps = int(8 * np.hypot(b - a, d - c) / tt.spacing)  # four diagonals at half-spacing steps
    return eikonal.resample(eikonal.trace_paths(tt, box, starts, goal, max_steps=max_steps), n_tau)


def teacher_paths(kind, problem: Problem, goal, cfg, gen, dtype):
    """(x0, xf, paths (M, 33, 2), lengths (M,)) of fast-marching teacher paths: ``warm_paths``
    in all, to one goal (``kind`` "x0") or to ``warm_goals`` random goals."""
    import torch

    n_goals = 1 if kind == "x0" else cfg.warm_goals
    per_goal = max(1, cfg.warm_paths // n_goals)
    x0s, xfs, paths = [], [], []
    if kind == "x0":
        goals = torch.tensor([goal], dtype=torch.float64)
    else:
        goals = sample_conditions("pair", problem, None, n_goals, gen, cfg, "cpu", torch.float64)[1]
    for g in goals.numpy():
        s, _ = sample_conditions("x0", problem, tuple(g), per_goal, gen, cfg, "cpu", torch.float64)
        x0s.append(s.numpy())
        xfs.append(np.broadcast_to(g, s.shape))
        paths.append(fmm_paths(problem, s.numpy(), g, 33, cfg.warm_grid))
    x0, xf, P = (np.concatenate(a) for a in (x0s, xfs, paths))
    P[:, 0], P[:, -1] = x0, xf
    length = np.linalg.norm(np.diff(P, axis=1), axis=-1).sum(1)
    return tuple(torch.as_tensor(a, dtype=dtype) for a in (x0, xf, P, length))


def fit_teacher_paths(model, kind, problem, goal, cfg, gen, device, dtype, progress=None) -> dict:
    """Fit the path network to fast-marching paths (and tf to their length / v) for
    ``warm_epochs`` Adam steps; forward passes only (no tau-derivatives)."""
    import torch

    t0, c0 = time.perf_counter(), time.process_time()
    x0, xf, P, length = (a.to(device) for a in teacher_paths(kind, problem, goal, cfg, gen, dtype))
    teacher_s = time.perf_counter() - t0
    tau_all = torch.linspace(0.0, 1.0, P.shape[1], dtype=dtype, device=device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.warm_lr)
    loss = torch.zeros(())
    for step in range(cfg.warm_epochs):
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
        if progress is not None and (step % 10 == 0 or step == cfg.warm_epochs - 1):
            progress(step, {"stage": "warm", "loss": float(loss.detach())})
    return {"teacher_paths": int(x0.shape[0]), "teacher_s": teacher_s,
            "warm_s": time.perf_counter() - t0, "warm_cpu_s": time.process_time() - c0,
            "warm_loss": float(loss.detach())}


def pmp_stage(model, kind, problem, goal, cfg, gen, device, dtype, progress=None, offset: int = 0):
    """``cfg.epochs`` Adam steps on the PMP loss, all parameters of ``model`` trained; each step
    draws ``batch`` conditions and ``n_tau`` stratified tau per condition.  Returns
    (last log, history every 10 steps)."""
    import torch

    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    steps = max(cfg.epochs, 1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: (cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (
        1 + math.cos(math.pi * min(k, steps) / steps))) / cfg.lr)
    base = torch.arange(cfg.n_tau, dtype=dtype) / cfg.n_tau
    log: dict = {}
    history = []
    for step in range(cfg.epochs):
        x0, xf = sample_conditions(kind, problem, goal if kind == "x0" else None, cfg.batch, gen, cfg,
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
                progress(offset + step, {"stage": "pmp", **log})
    return log, history


def train_model(kind: str, problem: Problem, cfg, goal=None, progress=None, device=None):
    """Train a conditioned model through ``cfg.stages`` ("fmm": :func:`fit_teacher_paths`,
    "pmp": :func:`pmp_stage`); returns (model, info).  ``progress(step, log)`` is called every
    10 steps, ``step`` counting over both stages."""
    from mintex.neural.pinn.networks import cpu_threads, default_device

    device = device or default_device()
    with cpu_threads(cfg.threads, device):
        return _train_model(kind, problem, cfg, goal, progress, device)


def _train_model(kind, problem, cfg, goal, progress, device):
    import importlib.util

    import torch

    if kind not in ("x0", "pair"):
        raise ValueError(f"kind {kind!r}: x0 or pair")
    if kind == "x0" and goal is None:
        goal = problem.goal
    dtype = getattr(torch, cfg.dtype)
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    model = build_model(kind, cfg, problem).to(device)
    stages = cfg.stages
    info: dict = {"stages": list(stages), "warm_epochs": 0, "epochs": 0, "physics_s": 0.0}
    t_start = time.perf_counter()
    if "fmm" in stages:
        if importlib.util.find_spec("skfmm") is None:
            if "pmp" not in stages:
                raise RuntimeError("scikit-fmm is not installed: no teacher paths to train on")
            info["warm_start_skipped"] = "scikit-fmm is not installed"
        else:
            info.update(fit_teacher_paths(model, kind, problem, goal, cfg, gen, device, dtype, progress))
            info["warm_epochs"] = cfg.warm_epochs
    log, history = {}, []
    if "pmp" in stages:
        before = {n: p.detach().clone() for n, p in model.named_parameters()}
        t0, c0 = time.perf_counter(), time.process_time()
        log, history = pmp_stage(model, kind, problem, goal, cfg, gen, device, dtype, progress,
                                 offset=info["warm_epochs"])
        info["physics_s"], info["physics_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        info["epochs"] = cfg.epochs
        info["pmp_parameters"] = len(before)
        info["pmp_unchanged"] = [n for n, p in model.named_parameters() if torch.equal(p.detach(), before[n])]
    model.eval()
    info.update({"train_time_s": time.perf_counter() - t_start, "steps": info["warm_epochs"] + info["epochs"],
                 "final": log, "device": str(device), "history": history})
    return model, info
