"""``pinn --preset fast``: a PINN trained on the paper's loss family, fast on a CPU.

The network's path, heading, co-states and tf (:class:`mintex.neural.pinn.common.ExactBCModel`: exact
boundary conditions, so L8 = L9 = 0) are trained together, every parameter by one unit-free loss of
the paper's terms (:func:`weighted_loss`), from several neutral starts trained together, with L10
continued towards zero; the cheapest candidate inside the box is then refined alone (and, when none
of its answers replays feasibly, the next ones in turn: ``refine_fallbacks``).  The answer is the
cheapest feasible checkpoint (:func:`mintex.neural.pinn.keep.keep_best`).  Nothing here solves the problem by
another method.  Options: :class:`FastPinnConfig`.

See docs/pinn.md (``pinn --preset fast``).
"""

from __future__ import annotations

import copy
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
from mintex.neural.pinn.keep import keep_best
from mintex.neural.pinn.losses import constraint_excursion, pmp_terms, workspace_penalty
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder, Trajectory


@dataclass
class FastPinnConfig:
    """Our PINN preset: small float64 nets, exact BCs, forward-mode derivatives, L-BFGS, continuation."""

    width: int = 64  # hidden units of each network
    depth: int = 3  # hidden layers of each network
    activation: str = "tanh"  # smooth and cheap
    detours: tuple = (0.0, 0.25, -0.25, 0.6, -0.6, 1.0, -1.0)  # initial bulges, fraction of |xf - x0|
    s_detours: tuple = (0.2, -0.2)  # initial S-curves (crossing the line midway), fraction of |xf - x0|
    candidate_points: int = 128  # collocation points while all candidates train together
    candidate_w_l10: tuple = (1.0, 0.1)  # L10 weights of the candidate stages (continuation)
    candidate_w_pmp: tuple = (0.01, 0.1)  # factor on the co-state terms (L1, L7, L5, L6) per candidate stage:
    #   the candidates first follow the cost and the kinematics, the co-states catch up (measured: without
    #   it the hard pairs stall with the kinematics unresolved, or diverge)
    candidate_iters: int = 150  # L-BFGS iterations per candidate stage
    n_points: int = 512  # collocation points of the refinement (the evaluator's grid)
    refine_w_l10: tuple = (0.01, 0.0)  # L10 weights of the refinement stages (ends on the PMP terms alone)
    refine_w_pmp: tuple = (1.0,)  # factor on the co-state terms per refinement stage
    refine_iters: int = 800  # L-BFGS iterations per refinement stage
    init_iters: int = 60  # L-BFGS iterations fitting the nets to the initial guesses
    tf: str = "free"  # 'free': a trained scalar, as in the paper; 'arclength': tf = path length / v (an
    #   output transform; measured no better on the hard pairs)
    costate: str = "free"  # 'free': p1, p2 two network outputs, as in the paper; 'polar': p = -rho (cos psi,
    #   sin psi), so dH/dpsi = 0 (L7) holds exactly, as in the authors' follow-up (measured worse here)
    w_kin: float = 10.0  # L3 + L4 (kinematics)
    w_ham: float = 1.0  # L1 + L7 (H = H_d, dH/dpsi = 0)
    w_costate: float = 1.0  # L5 + L6 (co-state dynamics)
    w_l2: float = 0.0  # L2 (dH/dt = dc/dt); redundant with L1 on exact derivatives
    w_workspace: float = 100.0  # weight of mean(excess^2) (m^2) outside the shrunk box
    workspace_margin: float = 0.03  # m: the penalty acts from this far inside the box edges
    workspace_tol: float = 0.02  # m: a candidate counts as inside the box up to this excursion
    tol: float = 1e-12  # L-BFGS tolerance on the change of the loss
    history: int = 50  # L-BFGS history size of the refinement
    seed: int = 0  # torch seed; CPU runs are reproducible
    device: str = "auto"  # auto = CUDA when present, else CPU
    dtype: str = "float64"  # float64: L-BFGS reaches residuals float32 cannot resolve
    derivatives: str = "tangent"  # d/dtau: 'tangent' (by hand, forward mode) or 'jvp' (torch.func)
    curve: str = ""  # CSV file for the training curve (every loss term); "" = none
    n_out: int = 512  # trajectory samples returned (uniform in tau)
    threads: int = 1  # torch CPU threads while training (restored after)
    checkpoints: bool = True  # record intermediate answers (SolverOutput.checkpoints); off: none made
    checkpoint_every: int = 200  # refinement L-BFGS evaluations between checkpoints (0 = stage ends only)
    keep_best: bool = True  # answer: the cheapest checkpoint (or final state) whose replay is feasible, not
    #   simply the last (mintex.neural.pinn.keep.keep_best; its replays count in the solve's CPU time)
    refine_fallbacks: int = 2  # with keep_best: when no answer of the refined candidate replays feasibly, refine
    #   the next candidates (by the same ranking) in turn, up to this many, until one does (0 = never)


# Preset "smoke": a few-second ``fast`` run for smoke tests (quality irrelevant).
SMOKE = {"width": 16, "detours": (0.0, 0.5), "s_detours": (), "candidate_iters": 15, "refine_iters": 20,
         "init_iters": 10, "n_points": 128, "candidate_points": 64}


def _stage_value(values, i, default=1.0):
    """The i-th value of a per-stage tuple (its last one past its end; ``default`` when empty)."""
    return float(values[min(i, len(values) - 1)]) if values else default


def _scales(problem: Problem):
    s = problem.distance
    P = problem.lam + problem.field.level
    return {"v2": problem.speed ** 2, "P2": P ** 2, "G2": (P / s) ** 2, "D2": (P * problem.speed / s) ** 2,
            "J": s * P / problem.speed}


def weighted_loss(problem, cfg, terms, w_l10, x1, x2, w_pmp=1.0):
    """The normalized loss per candidate (...,) from the unweighted terms,

        loss = w_kin (L3 + L4)/v^2 + w_ham (L1 + L7)/P^2 + w_costate (L5 + L6)/(P/S)^2
               + w_l2 L2/(P v/S)^2 + w_l10(stage) L10/J_line + w_workspace box penalty

    with P = lam + base (the flat-field threat), S = |xf - x0| and J_line the flat-field straight-line
    cost; ``w_pmp`` scales the co-state terms (L1, L7, L5, L6) of a continuation stage."""
    sc = _scales(problem)
    loss = (cfg.w_kin * (terms["L3"] + terms["L4"]) / sc["v2"]
            + w_pmp * cfg.w_ham * (terms["L1"] + terms["L7"]) / sc["P2"]
            + w_pmp * cfg.w_costate * (terms["L5"] + terms["L6"]) / sc["G2"] + w_l10 * terms["L10"] / sc["J"])
    if cfg.w_l2:
        loss = loss + cfg.w_l2 * terms["L2"] / sc["D2"]
    if cfg.w_workspace:
        loss = loss + cfg.w_workspace * workspace_penalty(problem, x1, x2, cfg.workspace_margin)
    return loss


class Candidates:
    """K exact-BC models evaluated as one batch (stacked networks, one tf each)."""

    def __init__(self, models: list[ExactBCModel]):
        m = models[0]
        self.m0 = m
        self.xs = StackedMLP([mm.xnet for mm in models])
        self.hs = StackedMLP([mm.hnet for mm in models])
        self.q = torch.nn.Parameter(torch.stack([mm.q.detach() for mm in models]))  # (K,)

    def parameters(self):
        return [*self.xs.parameters(), *self.hs.parameters(), self.q]

    def tf(self):
        return self.m0.tf0 * torch.exp(self.q)[:, None]  # (K, 1)

    def position_rate(self, tau):
        """tau (N, 1) -> x, dx/dtau (K, N, 2)."""
        return self.m0.path_from(tau, *self.xs(2 * tau - 1, torch.full_like(tau, 2.0)))

    def outputs_rates(self, tau):
        """(x, dx, h, dh): h = (psi, p1, p2) (K, N, 3) with its tau-derivative."""
        x, dx = self.position_rate(tau)
        h, dh = self.m0.heading_costate_from(tau, *self.hs(2 * tau - 1, torch.full_like(tau, 2.0)))
        return x, dx, h, dh

    def terms(self, problem, tau, arclength=False):
        x, dx, h, dh = self.outputs_rates(tau)
        tf = arclength_tf(problem, tau, dx) if arclength else self.tf()
        t = pmp_terms(problem, tau[:, 0], tf, x[..., 0], x[..., 1], h[..., 0], h[..., 1], h[..., 2],
                      dx[..., 0], dx[..., 1], dh[..., 1], dh[..., 2], dpsi=dh[..., 0])
        return t, x

    def copy_to(self, k, model: ExactBCModel):
        self.xs.copy_to(k, model.xnet)
        self.hs.copy_to(k, model.hnet)
        with torch.no_grad():
            model.q.copy_(self.q[k])


def arclength_tf(problem, tau, dx):
    """tf = (length of the path) / v by the trapezoid rule on ``tau`` (N, 1); dx (..., N, 2) -> (..., 1)."""
    speed = torch.sqrt((dx ** 2).sum(-1) + 1e-30)
    w = torch.diff(tau[:, 0])
    return ((0.5 * (speed[..., 1:] + speed[..., :-1]) * w).sum(-1) / problem.speed)[..., None]


def _initialize(problem, cfg, cands: Candidates, tau):
    """Fit each candidate to its initial guess: the detour's path, its heading, the analytic
    co-state along it (H = H_d with H_d = 0) and the arc-length tf.  Returns fit iterations."""
    m0, shapes = cands.m0, initial_shapes(cfg)
    s = 2 * tau - 1
    xt = detour_offsets(m0, shapes, s)  # (K, N, 2)
    xp = list(cands.xs.parameters())
    steps = fit(xp, lambda: cands.xs(s, torch.ones_like(s))[0], xt, cfg.init_iters)
    with torch.no_grad():
        x, dx = cands.position_rate(tau)
        _, speed, t = path_cost(problem, tau[:, 0], x, dx)
        tf = speed.mean(-1) / problem.speed  # (K,)
        cands.q.copy_(torch.log(tf / m0.tf0))
        psi = unwrap(torch.atan2(dx[..., 1], dx[..., 0]), m0.psi_line)
        c = threat.value(problem.field, x[..., 0], x[..., 1], tau[:, 0] * tf[:, None])
        if m0.polar:  # rho = (lam + c)/v: H = 0 along the guess
            ht = torch.stack([psi - m0.psi_line, (problem.lam + c) / problem.speed / m0.p_unit], -1)
        else:
            p1, p2 = analytic_costate(problem, c, psi)
            ht = torch.stack([psi - m0.psi_line, p1 / m0.p_unit, p2 / m0.p_unit], -1)  # (K, N, 3)
    hp = list(cands.hs.parameters())
    steps += fit(hp, lambda: cands.hs(s, torch.ones_like(s))[0], ht, cfg.init_iters)
    return steps


def _ranking(problem, cfg, cands: Candidates, tau):
    """The candidates in the order they are refined: those inside the box by the least path exposure,
    then the others by the least excursion (diverged ones last).  Returns (order, J (K,), excursion (K,))."""
    with torch.no_grad():
        x, dx = cands.position_rate(tau)
        J = path_cost(problem, tau[:, 0], x, dx)[0]
        exc = constraint_excursion(problem, x[..., 0], x[..., 1])
        J = torch.where(torch.isfinite(J), J, torch.full_like(J, math.inf))
        exc = torch.where(torch.isfinite(exc), exc, torch.full_like(exc, math.inf))
    inside = [float(e) <= cfg.workspace_tol for e in exc]
    order = sorted(range(len(J)), key=lambda k: (not inside[k], float(J[k]) if inside[k] else float(exc[k]), k))
    return order, J, exc


def _rank(problem, cfg, cands: Candidates, tau):
    """The candidate to keep: the first of :func:`_ranking`.  Returns (k, J (K,), excursion (K,))."""
    order, J, exc = _ranking(problem, cfg, cands, tau)
    return order[0], J, exc


def _candidate_answer(problem, cfg, cands, tau, scratch, dtype, dev):
    """The trajectory of the candidate :func:`_rank` keeps now (loaded into ``scratch``), or None."""
    k, J, _ = _rank(problem, cfg, cands, tau)
    if not math.isfinite(float(J[k])):
        return None
    cands.copy_to(k, scratch)
    return trajectory_of(scratch, cfg.n_out, dtype, dev)


def _single_terms(problem, model, tau, arclength=False):
    y, dy = model.outputs_rates(tau)
    tf = arclength_tf(problem, tau, dy[:, :2])[0] if arclength else model.tf()
    return pmp_terms(problem, tau[:, 0], tf, y[:, 0], y[:, 1], y[:, 2], y[:, 3], y[:, 4],
                     dy[:, 0], dy[:, 1], dy[:, 3], dy[:, 4], dpsi=dy[:, 2]), y


def _refine(problem, cfg, model, tau, rec, history, t0, prefix=""):
    """Refine one candidate alone (the ``refine_*`` stages, checkpoints labelled ``prefix`` + stage);
    returns the optimizer steps."""
    arc, steps = cfg.tf == "arclength", 0
    dtype, dev = tau.dtype, tau.device
    mp = list(model.parameters()) if not arc else [*model.xnet.parameters(), *model.hnet.parameters()]
    refined_now = lambda: trajectory_of(model, cfg.n_out, dtype, dev)  # noqa: E731
    for i, w10 in enumerate(cfg.refine_w_l10):
        wp = _stage_value(cfg.refine_w_pmp, i)

        def ref_loss(w10=w10, wp=wp):
            terms, y = _single_terms(problem, model, tau, arc)
            return weighted_loss(problem, cfg, terms, w10, y[:, 0], y[:, 1], wp), terms
        stage = f"{prefix}refine-w10={w10:g}"
        hook = every(rec, cfg.checkpoint_every, stage, refined_now)
        steps += lbfgs_stage(mp, ref_loss, cfg.refine_iters, history, stage, t0, cfg.tol, cfg.history, hook)
        if i < len(cfg.refine_w_l10) - 1:
            rec.add(stage, refined_now)
    if arc:  # tf of the trained path, for sampling
        with torch.no_grad():
            model.q.copy_(torch.log(arclength_tf(problem, tau, model.position_rate(tau)[1])[0] / model.tf0))
    return steps


def train_fast_pinn(problem: Problem, cfg: FastPinnConfig) -> TrainResult:
    dev, dtype = device_of(cfg), getattr(torch, cfg.dtype)
    t0 = time.perf_counter()
    shapes = initial_shapes(cfg)
    if not shapes:
        raise ValueError("no initial guess: give detours or s_detours")
    tf_line = problem.distance / problem.speed
    models = []
    for k in range(len(shapes)):
        torch.manual_seed(cfg.seed + k)
        models.append(ExactBCModel(problem, cfg.width, cfg.depth, cfg.activation, tf_line,
                                   cfg.derivatives, cfg.costate == "polar").to(dev, dtype))
    history: list = []
    # keep_best picks among the checkpoints, so they are made for it even when not returned (the answer is
    # then the same with checkpoints on or off; returned only with checkpoints on); arclength: tf is set at
    # the end.
    rec = CheckpointRecorder((cfg.checkpoints or cfg.keep_best) and cfg.tf != "arclength")
    tau_c = torch.linspace(0, 1, cfg.candidate_points, dtype=dtype, device=dev)[:, None]
    tau = torch.linspace(0, 1, cfg.n_points, dtype=dtype, device=dev)[:, None]
    cands = Candidates(models)
    scratch = copy.deepcopy(models[0]) if rec.enabled else None
    candidate_now = lambda: _candidate_answer(problem, cfg, cands, tau, scratch, dtype, dev)  # noqa: E731
    steps = _initialize(problem, cfg, cands, tau_c)
    rec.add("fit", candidate_now)
    arc = cfg.tf == "arclength"
    params = cands.parameters() if not arc else [*cands.xs.parameters(), *cands.hs.parameters()]
    start = {"path": [p.detach().clone() for p in cands.xs.parameters()],
             "heading_costate": [p.detach().clone() for p in cands.hs.parameters()]}
    if not arc:
        start["tf"] = [cands.q.detach().clone()]
    for i, w10 in enumerate(cfg.candidate_w_l10):  # all candidates together, L10 continued towards zero
        wp = _stage_value(cfg.candidate_w_pmp, i)

        def cand_loss(w10=w10, wp=wp):
            terms, x = cands.terms(problem, tau_c, arc)
            return weighted_loss(problem, cfg, terms, w10, x[..., 0], x[..., 1], wp).sum(), terms
        stage = f"candidates-w10={w10:g}"
        steps += lbfgs_stage(params, cand_loss, cfg.candidate_iters, history, stage, t0, cfg.tol)
        rec.add(stage, candidate_now)
    order, J, exc = _ranking(problem, cfg, cands, tau)  # by the exposure of each path, inside the box first
    k = order[0]
    if not math.isfinite(float(J[k])):
        raise FloatingPointError("every candidate diverged")
    model = models[k]
    cands.copy_to(k, model)
    steps += _refine(problem, cfg, model, tau, rec, history, t0)
    terms = floats(_single_terms(problem, model, tau)[0])
    res = sample(model, cfg.n_out, dtype, dev)
    ok = all(math.isfinite(v) for v in terms.values())
    info = {"candidate_costs": [float(j) for j in J], "candidate_excursions": [float(e) for e in exc]}
    refined, source = [k], k
    if cfg.keep_best:  # the cheapest feasible answer; the next candidates refined while there is none
        known: dict = {}  # replays by label, so each answer is replayed once
        final = Trajectory(*res)
        answer, kept = keep_best(problem, final, rec.checkpoints, known)
        for n, kk in enumerate(order[1:1 + cfg.refine_fallbacks] if rec.enabled else [], 1):
            if kept["feasible"] or not math.isfinite(float(J[kk])):
                break
            fallback = models[kk]
            cands.copy_to(kk, fallback)
            steps += _refine(problem, cfg, fallback, tau, rec, history, t0, f"fallback{n}:")
            rec.add(f"fallback{n}:final", lambda m=fallback: trajectory_of(m, cfg.n_out, dtype, dev))
            refined.append(kk)
            answer, kept = keep_best(problem, final, rec.checkpoints, known)
        if kept["kept"].startswith("fallback"):
            source = refined[int(kept["kept"].split(":")[0][len("fallback"):])]
        res = (answer.t, answer.x, answer.psi, answer.p)
        info.update(kept)
    train_time = time.perf_counter() - t0
    write_curve(cfg.curve, history)

    def stacked_order(net):  # StackedMLP order: every layer's weight, then every layer's bias
        lin = [m for m in net if isinstance(m, torch.nn.Linear)]
        return [m.weight for m in lin] + [m.bias for m in lin]

    kept_model = models[source]
    now = {"path": stacked_order(kept_model.xnet), "heading_costate": stacked_order(kept_model.hnet),
           "tf": [kept_model.q]}
    moved = {key: any(not torch.equal(a[source], b.detach()) for a, b in zip(start[key], now[key]))
             for key in start}  # every parameter group of the answer's network was trained by the loss
    info = {"moved": moved, "candidate": list(shapes[source]), "refined": [list(shapes[j]) for j in refined],
            **info}
    return TrainResult(*res, epochs=steps, converged=ok, train_time_s=train_time, terms=terms,
                       history=history, info=info, checkpoints=rec.checkpoints if cfg.checkpoints else [])
