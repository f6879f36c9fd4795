"""``neural-direct``: a direct method whose path is a neural network, co-states fitted afterwards.

Not a PINN: the path is found by minimizing the exposure J itself (path stage: L-BFGS from several
initial detours, the cheapest inside the workspace box kept), and the PMP conditions only fit the
heading / co-state network and tf to the *frozen* path (PMP stage: L1-L7).  Same model and
derivatives as ``pinn --preset fast`` (:class:`mintex.neural.pinn.common.ExactBCModel`).  Options:
:class:`DirectConfig`.

See docs/pinn.md (``neural-direct``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch

from mintex.neural.pinn.common import (
    ExactBCModel,
    StackedMLP,
    TrainResult,
    analytic_costate,
    detour_offsets,
    device_of,
    every,
    fit,
    floats,
    initial_shapes,
    lbfgs_stage,
    path_cost,
    sample,
    trajectory_of,
    unwrap,
    write_curve,
)
from mintex.neural.pinn.losses import TERM_NAMES, constraint_excursion, pmp_terms, weighted_sum, workspace_penalty
from mintex.physics.residuals import desired_hamiltonian
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder, Trajectory


@dataclass
class DirectConfig:
    """neural-direct: small float64 nets, exact BCs, forward-mode derivatives, path stage then head stage."""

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
    threads: int = 1  # torch CPU threads while training (restored after)
    w_workspace: float = 100.0  # weight of mean(excess^2) (m^2) outside the shrunk box in the path stages:
    #   large against J / J_line = O(1), so converged paths end a few mm past the margin below at most;
    #   1e3 was measured to stiffen the batched path stage (worse extrema on some pairs)
    workspace_margin: float = 0.03  # m: the penalty acts from this far inside the box edges, so that the
    #   replay of psi (which drifts a few cm where the path runs along an edge) stays inside too
    workspace_tol: float = 0.02  # m: after the path stage a candidate counts as inside up to this excursion
    checkpoints: bool = True  # record intermediate answers (SolverOutput.checkpoints); off: none made
    checkpoint_every: int = 200  # L-BFGS evaluations between checkpoints (0 = stage ends only)


# Preset "smoke": a few-second run for smoke tests: tiny nets, the straight-line start only, a handful of
# iterations per stage, coarse collocation.
SMOKE = {"width": 16, "detours": (0.0,), "s_detours": (), "path_iters": 30, "refine_iters": 10, "fit_iters": 20,
         "adam_epochs": 10, "head_iters": 10, "pmp_iters": 30, "n_points": 128}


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
    shapes = initial_shapes(cfg)
    with torch.no_grad():  # N_x = constant 4 a n: a parabolic bulge of height a |xf - x0| to the left
        for m, (a, _) in zip(models, shapes):
            last = m.xnet[-1]
            last.weight.mul_(0.01)
            last.bias.copy_(torch.tensor([4 * a * nx, 4 * a * ny], dtype=last.bias.dtype))
    stack = StackedMLP([m.xnet for m in models]).to(tau.device)
    params = list(stack.parameters())
    if any(b for _, b in shapes):  # S-curves: N_x = (4 a + 10.4 b s) n, fitted (height b |xf - x0|)
        s = 2 * tau - 1
        target = detour_offsets(m0, shapes, s)  # (K, N, 2)
        fit(params, lambda: stack(s, torch.ones_like(s))[0], target, cfg.fit_iters)
    j_line = m0.scale * (problem.lam + problem.field.level) / problem.speed

    def paths(tau=tau):
        x, dx = m0.path_from(tau, *stack(2 * tau - 1, torch.full_like(tau, 2.0)))  # (K, N, 2), ds/dtau = 2
        J, speed, _ = path_cost(problem, tau[:, 0], x, dx)
        return J, speed, x

    def path_loss():
        J, speed, x = paths()
        uniform = ((speed / speed.mean(-1, keepdim=True) - 1) ** 2).mean(-1)  # (K,)
        loss = (J / j_line + cfg.uniform_weight * uniform).sum()
        if cfg.w_workspace:
            loss = loss + cfg.w_workspace * workspace_penalty(problem, x[..., 0], x[..., 1],
                                                              cfg.workspace_margin).sum()
        return loss, {"L10": J}  # the history keeps the least exposure of the detours

    it = lbfgs_stage(params, path_loss, cfg.path_iters, history, "path", t0)
    with torch.no_grad():
        J, _, x = paths(tau_all)
        exc = constraint_excursion(problem, x[..., 0], x[..., 1])
    return J, exc, stack, it


def _path_answer(problem, model, n):
    """The answer of the path alone: n uniform tau samples, heading along the tangent, t from the
    arc length at speed v (None when unusable)."""
    with torch.no_grad():
        tau = torch.linspace(0, 1, n, dtype=model.q.dtype, device=model.q.device)[:, None]
        x, dx = model.position_rate(tau)
        _, speed, _ = path_cost(problem, tau[:, 0], x, dx)
        inc = 0.5 * (speed[1:] + speed[:-1]) * torch.diff(tau[:, 0]) / problem.speed
        t = torch.cat([torch.zeros_like(inc[:1]), torch.cumsum(inc, 0)])
        psi = unwrap(torch.atan2(dx[:, 1], dx[:, 0]), model.psi_line)
    traj = Trajectory(t.cpu().numpy(), x.cpu().numpy(), psi.cpu().numpy())
    return traj if traj.check() is None else None


def _refine_path(problem, cfg, model, tau, history, t0, on_eval=None):
    """L-BFGS on exposure + uniformity for one model's path; returns iterations."""
    params = list(model.xnet.parameters())
    j_line = model.scale * (problem.lam + problem.field.level) / problem.speed

    def refine_loss():
        x, dx = model.position_rate(tau)
        J, speed, _ = path_cost(problem, tau[:, 0], x, dx)
        loss = J / j_line + cfg.uniform_weight * ((speed / speed.mean() - 1) ** 2).mean()
        if cfg.w_workspace:
            loss = loss + cfg.w_workspace * workspace_penalty(problem, x[:, 0], x[:, 1], cfg.workspace_margin)
        return loss, {"L10": J}

    return lbfgs_stage(params, refine_loss, cfg.refine_iters, history, "path-refine", t0, on_eval=on_eval)


def _pmp_terms(problem, model, tau, path=None):
    y, dy = model.outputs_rates(tau, path)  # (N, 5) values and tau-derivatives in one pass
    tf = model.tf()
    return pmp_terms(problem, tau[:, 0], tf, y[:, 0], y[:, 1], y[:, 2], y[:, 3], y[:, 4],
                     dy[:, 0], dy[:, 1], dy[:, 3], dy[:, 4], dpsi=dy[:, 2])


def direct_weights(problem: Problem, cfg: DirectConfig) -> dict[str, float]:
    """Unit weights on L1-L7 (the residuals are O(1) in SI units here), L8/L9 exact, small L10."""
    w = {k: 1.0 for k in TERM_NAMES[:7]}
    w.update(L8=0.0, L9=0.0, L10=cfg.w_l10)
    return w


def _best_path(problem: Problem, cfg: DirectConfig, tau, history: list, t0: float, rec):
    """Stage 1: one path per initial detour (trained together), the least exposure kept and refined.
    Returns (model, steps, info) with the path stage's costs and excursions in ``info``."""
    dev, dtype = tau.device, tau.dtype
    tf_line = math.dist(problem.x0, problem.xf) / problem.speed
    steps = 0
    models = []
    shapes = initial_shapes(cfg)
    if not shapes:
        raise ValueError("no initial detour: give detours or s_detours")
    for k in range(len(shapes)):
        torch.manual_seed(cfg.seed + k)
        models.append(ExactBCModel(problem, cfg.width, cfg.depth, cfg.activation, tf_line,
                                   cfg.derivatives).to(dev, dtype))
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
    path_now = lambda: _path_answer(problem, model, cfg.n_out)  # noqa: E731
    rec.add("path", path_now)
    if cfg.refine_iters:  # the kept path alone, L-BFGS no longer shares line searches with the others
        steps += _refine_path(problem, cfg, model, tau, history, t0,
                              every(rec, cfg.checkpoint_every, "path-refine", path_now))
        rec.add("path-refine", path_now)
        with torch.no_grad():
            J_path = float(path_cost(problem, tau[:, 0], *model.position_rate(tau))[0])
    with torch.no_grad():
        xk = model.position(tau)
        exc_path = float(constraint_excursion(problem, xk[:, 0], xk[:, 1]))
    info = {"path_cost": J_path, "detour": detour, "path_costs": [float(j) for j in Js],
            "path_excursions": [float(e) for e in exc], "path_excursion": exc_path}
    return model, steps, info


def _heading_targets(problem: Problem, model, tau):
    """Stage 2a's targets: tf from the path's mean speed (set in ``model``), heading from its
    tangent and the analytic co-states, (N, 3)."""
    with torch.no_grad():
        x, dx = model.position_rate(tau)
        _, speed, t = path_cost(problem, tau[:, 0], x, dx)
        model.q.fill_(math.log(float(speed.mean()) / problem.speed / model.tf0))
        psi = unwrap(torch.atan2(dx[:, 1], dx[:, 0]), model.psi_line)
        tq = tau[:, 0] * model.tf()
        c = threat.value(problem.field, x[:, 0], x[:, 1], tq)
        ct = threat.time_derivative(problem.field, x[:, 0], x[:, 1], tq)
        Hd = desired_hamiltonian(tau[:, 0], ct, model.tf()) if problem.field.time_varying else 0 * c
        p1, p2 = analytic_costate(problem, c, psi, Hd)
        return torch.stack([psi, p1, p2], -1)  # (N, 3)


def train_direct(problem: Problem, cfg: DirectConfig) -> TrainResult:
    """Path stage (:func:`_best_path`), heading/co-state fit to the frozen path, then the PMP stages."""
    dev, dtype = device_of(cfg), getattr(torch, cfg.dtype)
    t0 = time.perf_counter()
    tau = torch.linspace(0, 1, cfg.n_points, dtype=dtype, device=dev)[:, None]
    history: list = []
    rec = CheckpointRecorder(cfg.checkpoints)
    model, steps, path_info = _best_path(problem, cfg, tau, history, t0, rec)
    # Stage 2a: tf, heading and co-states from the path.
    target = _heading_targets(problem, model, tau)
    steps += fit(list(model.hnet.parameters()), lambda: model.heading_costate(tau), target, cfg.fit_iters)
    net_now = lambda: trajectory_of(model, cfg.n_out, dtype, dev)  # noqa: E731
    if cfg.head_iters or cfg.pmp_iters:  # the pre-fit is not the last stage
        rec.add("fit", net_now)
    # Stage 2b: the PMP residuals, Adam then L-BFGS on all parameters.
    weights = direct_weights(problem, cfg)
    params = list(model.parameters())
    if cfg.adam_epochs and cfg.pmp_iters:
        opt = torch.optim.Adam(params, lr=cfg.adam_lr)
        for _ in range(cfg.adam_epochs):
            opt.zero_grad()
            terms = _pmp_terms(problem, model, tau)
            loss = weighted_sum(terms, weights)
            loss.backward()
            opt.step()
            steps += 1
            history.append({"step": len(history) + 1, "stage": "adam", "total": float(loss.detach()),
                            "time_s": time.perf_counter() - t0, **floats(terms)})

    def pmp_loss(weights, box=False, path=None):
        def loss_fn():
            terms = _pmp_terms(problem, model, tau, path)
            loss = weighted_sum(terms, weights)
            if box and cfg.w_workspace:  # the path moves in this stage: keep it in the box
                xb = model.position(tau)
                loss = loss + cfg.w_workspace * workspace_penalty(problem, xb[:, 0], xb[:, 1],
                                                                  cfg.workspace_margin)
            return loss, terms
        return loss_fn

    if cfg.head_iters:  # path frozen: heading, co-states and tf settle on it first
        head = [*model.hnet.parameters(), model.q]
        # no L10 here: with the path frozen it could only pull tf below the kinematic value
        head_w = {**weights, "L10": 0.0}
        with torch.no_grad():  # the path is frozen: evaluate it once, not in every iteration
            frozen = model.position_rate(tau)
        steps += lbfgs_stage(head, pmp_loss(head_w, path=frozen), cfg.head_iters, history, "lbfgs-head", t0,
                             cfg.tol, on_eval=every(rec, cfg.checkpoint_every, "lbfgs-head", net_now))
        if cfg.pmp_iters:
            rec.add("lbfgs-head", net_now)
    if cfg.pmp_iters:
        steps += lbfgs_stage(params, pmp_loss(weights, box=True), cfg.pmp_iters, history, "lbfgs", t0, cfg.tol,
                             on_eval=every(rec, cfg.checkpoint_every, "lbfgs", net_now))
    train_time = time.perf_counter() - t0
    terms = floats(_pmp_terms(problem, model, tau))
    write_curve(cfg.curve, history)
    res = sample(model, cfg.n_out, dtype, dev)
    pmp_ok = all(math.isfinite(v) for v in terms.values())
    info = {**path_info, "weights": weights}
    return TrainResult(*res, epochs=steps, converged=pmp_ok, train_time_s=train_time,
                       terms=terms, history=history, info=info, checkpoints=rec.checkpoints)


