"""The conditioned network of ``nn-*`` and ``pinn-*``: model, evaluation, PMP loss terms, answers, checkpoints.

Model (z = normalized conditioning vector: x0, or x0 and xf; tau in [0, 1]):

  x(tau)  = x0 + tau (xf - x0) + tau (1 - tau) S N_x(z, tau)     (exact end points: L8 = L9 = 0)
  psi     = atan2(dx2/dtau, dx1/dtau)                              (heading of the path itself)
  p(tau)  = -(lam + c(x, t)) / v (cos psi, sin psi) + N_p(z, tau)   (analytic co-state + correction)
  tf(z)   = |xf - x0| / v * exp(h(z))

:func:`build_model`, :func:`evaluate_model`, :func:`loss_terms` (the PMP loss of ``pinn-*``),
:func:`answer` (a batch of queries in one forward pass), :func:`save_checkpoint`, :func:`load_checkpoint`.
See docs/conditioned.md (Method).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from mintex.physics.pmp import analytic_costate, hamiltonian_rate
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import SolverError, Trajectory

CHECKPOINT_FORMAT = "mintex.conditioned/1"
PROBLEM_KEYS = ("field", "workspace", "speed", "lam", "box_constraint")  # what a checkpoint must match


def differing_key(mine: dict, theirs: dict) -> str | None:
    """The first of PROBLEM_KEYS in which two problem JSON objects differ (an absent box_constraint
    is true), or None."""
    for key in PROBLEM_KEYS:
        default = True if key == "box_constraint" else None
        if mine.get(key, default) != theirs.get(key, default):
            return key
    return None


def build_model(kind: str, cfg, problem: Problem):
    """The network for ``kind`` "x0" (conditioned on the start) or "pair" (start and goal)."""
    import torch
    from torch import nn

    from mintex.neural.pinn.networks import mlp

    n_cond = 2 if kind == "x0" else 4
    costate_shape = cfg.costate_shape

    class ConditionedNet(nn.Module):
        """(z, tau) -> x, p, tf with exact end points (see module docstring)."""

        def __init__(self):
            super().__init__()
            self.path = mlp(n_cond + 1, 2, cfg.width, cfg.depth, "sine")
            self.costate = (None if costate_shape is None
                            else mlp(n_cond + 1, 2, costate_shape[0], costate_shape[1], "silu"))
            self.tf_head = mlp(n_cond, 1, 32, 2, "tanh")
            for net in (self.path, self.costate, self.tf_head):  # start as the analytic guess
                if net is not None:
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
            if self.costate is None:
                return tau.new_zeros(*tau.shape, 2)
            return self.costate(self._inputs(z, tau))

    return ConditionedNet().to(dtype=getattr(torch, cfg.dtype))


def evaluate_model(model, problem: Problem, x0, xf, tau, *, second: bool):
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
        out["dH"] = hamiltonian_rate(speed=v, tf=tf, c1=c1, c2=c2, ct=ct, dx1=dx[..., 0], dx2=dx[..., 1],
                                     p1=p[..., 0], p2=p[..., 1], dp1=dp[..., 0], dp2=dp[..., 1], dpsi=dpsi,
                                     u1=u[..., 0], u2=u[..., 1])
    return out


def loss_terms(model, problem: Problem, x0, xf, tau, cfg):
    """(total PMP loss, dict of per-term means) on one batch of conditions x tau.  ``cfg``
    supplies the weights w_cost, w_kinematics, w_hamiltonian, w_costate, w_l2, w_box."""
    from mintex.neural.pinn.losses import workspace_penalty
    from mintex.physics.residuals import residual_terms

    second = cfg.w_costate > 0 or cfg.w_l2 > 0  # L2, L5, L6 need d2x/dtau2
    q = evaluate_model(model, problem, x0, xf, tau, second=second)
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
    c_ref = problem.lam + problem.field.level
    cost_n = cost / (c_ref * dist / problem.speed)
    kin = (terms["L3"] + terms["L4"]) / problem.speed ** 2
    ham = (terms["L1"] + terms["L7"]) / c_ref ** 2
    total = cfg.w_cost * cost_n + cfg.w_kinematics * kin + cfg.w_hamiltonian * ham
    if cfg.w_costate > 0:
        total = total + cfg.w_costate * (terms["L5"] + terms["L6"]) / c_ref ** 2
    if cfg.w_l2 > 0:
        total = total + cfg.w_l2 * terms["L2"] / c_ref ** 2
    box = workspace_penalty(problem, q["x1"], q["x2"])  # mean squared distance outside the box (m^2)
    total = (total + cfg.w_box * box).mean()
    log = {k: float(terms[k].detach().mean()) for k in ("L1", "L2", "L3", "L4", "L5", "L6", "L7")}
    log["cost_n"] = float(cost_n.detach().mean())
    log["box"] = float(box.detach().mean())
    log["loss"] = float(total.detach())
    return total, log


def answer(model, problem: Problem, starts, goals, cfg) -> list[Trajectory]:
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
    clip = cfg.clip and problem.box_constraint  # without the box constraint paths may leave the box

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
        return np.clip(x, [a, c], [b, d]) if clip else x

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
    if clip:  # the network may overshoot the box near its edges; the problem's paths stay inside
        x = np.clip(x, [a, c], [b, d])
    dx = np.gradient(x, tau1, axis=1, edge_order=2)  # (n, m, 2)
    psi = np.unwrap(np.arctan2(dx[..., 1], dx[..., 0]), axis=-1)
    if cfg.retime:  # t = arc length / v: exact constant-speed kinematics along the sampled path
        seg = np.linalg.norm(np.diff(x, axis=1), axis=-1)
        t = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, -1)], -1) / problem.speed
    else:
        t = tau1[None, :] * tf
    c = threat.value(problem.field, x[..., 0], x[..., 1], t)
    p = np.stack(analytic_costate(problem.lam, problem.speed, c, psi), -1) + pn
    return [Trajectory(t[k], x[k], psi[k], p[k]) for k in range(n)]


def save_checkpoint(path, solver_name: str, model, cfg, problem: Problem, goal, train_info: dict) -> None:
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


def load_checkpoint(path, solver_name: str, kind: str, make_config, problem: Problem):
    """(model, cfg, goal, train_info); SolverError (a ValueError) with a one-line reason when it does not fit.
    ``make_config(dict)`` turns the stored config into the solver's (and checks it)."""
    import torch

    from mintex.neural.pinn.networks import default_device

    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same clear message
        raise SolverError(f"checkpoint {path}: cannot read ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise SolverError(f"checkpoint {path}: not a {CHECKPOINT_FORMAT} checkpoint")
    if ck["solver"] != solver_name:
        raise SolverError(f"checkpoint {path}: trained for {ck['solver']}, not {solver_name}")
    key = differing_key(ck["problem"], problem.to_json())
    if key is not None:
        raise SolverError(f"checkpoint {path}: trained for another {key} than this problem's "
                         f"(retrain with python -m mintex.train)")
    try:
        cfg = make_config(ck["config"])
    except (TypeError, ValueError) as exc:
        raise SolverError(f"checkpoint {path}: its config does not fit {solver_name} ({exc}); "
                         f"retrain with python -m mintex.train") from None
    trained_on = Problem.from_json(ck["problem"])
    model = build_model(kind, cfg, trained_on)
    model.load_state_dict(ck["state_dict"])
    model.to(default_device()).eval()
    goal = None if ck["goal"] is None else tuple(ck["goal"])
    return model, cfg, goal, ck.get("train", {})
