"""The PINN losses: the paper's L1-L10 on network outputs, their weights, and annealing.

The residual formulas live once in :func:`mintex.physics.residuals.residual_terms` (the evaluator uses the
same function); :func:`pmp_terms` supplies it with torch tensors, dH/dtau from autograd (the paper's
way) or by the chain rule from forward-mode derivatives.  Also :func:`paper_weights` (Table I),
:func:`weighted_sum` (weighting happens only here), :func:`workspace_penalty` (a constraint of the
problem, not a PMP condition; the paper has no such term) and :class:`Annealer` (the paper's
learning-rate annealing).

See docs/pinn.md (``pinn --preset paper``, ``pinn --preset fast``).
"""

from __future__ import annotations

import torch

from mintex.physics.pmp import box_excess, box_excursion, hamiltonian_rate
from mintex.physics.residuals import residual_terms
from mintex.problem import threat
from mintex.problem.presets import paper_results
from mintex.problem.spec import Problem

TERM_NAMES = tuple(f"L{k}" for k in range(1, 11))


def paper_weights(kind: str, w_l10: float = 1.0) -> dict[str, float]:
    """Table I weights for ``kind`` ('static' | 'time_varying'), plus w_L10."""
    w = {k: float(v) for k, v in paper_results()["loss_weights"][kind].items()}
    w["L10"] = float(w_l10)
    return w


def pmp_terms(problem: Problem, tau, tf, x1, x2, psi, p1, p2, dx1, dx2, dp1, dp2,
              dpsi=None, dH=None, reduce=True) -> dict[str, torch.Tensor]:
    """Unweighted L1-L10 of :func:`mintex.physics.residuals.residual_terms` on network outputs.

    All arrays are (..., N) over ``tau`` (N,); ``tf`` is a scalar tensor or (..., 1).
    Give either ``dH`` (dH/dtau, e.g. from autograd) or ``dpsi`` (dpsi/dtau), from
    which dH/dtau follows by the chain rule:
    dH/dtau = c1 dx1 + c2 dx2 + tf ct + v (dp . u + p . u' dpsi), u = (cos psi, sin psi)."""
    f, v = problem.field, problem.speed
    t = tau * tf  # (..., N) physical time at the samples
    c, c1, c2, ct = threat.derivatives(f, x1, x2, t)
    if dH is None:
        dH = hamiltonian_rate(speed=v, tf=tf, c1=c1, c2=c2, ct=ct, dx1=dx1, dx2=dx2, p1=p1, p2=p2,
                              dp1=dp1, dp2=dp2, dpsi=dpsi, u1=torch.cos(psi), u2=torch.sin(psi))
    x0 = torch.as_tensor(problem.x0, dtype=x1.dtype, device=x1.device)
    xf = torch.as_tensor(problem.xf, dtype=x1.dtype, device=x1.device)
    return residual_terms(lam=problem.lam, speed=v, time_varying=f.time_varying, tau=tau, tf=tf,
                          x1=x1, x2=x2, psi=psi, p1=p1, p2=p2, dx1=dx1, dx2=dx2, dp1=dp1, dp2=dp2,
                          dH=dH, c=c, c1=c1, c2=c2, ct=ct, x0=x0, xf=xf, reduce=reduce)


def weighted_sum(terms: dict[str, torch.Tensor], weights: dict[str, float]) -> torch.Tensor:
    """sum_k w_k L_k over the terms with a nonzero weight."""
    total = 0.0
    for k, w in weights.items():
        if w:
            total = total + w * terms[k]
    return total


def workspace_penalty(problem: Problem, x1, x2, margin: float = 0.0):
    """mean over the points of excess_1^2 + excess_2^2 (m^2) outside the box shrunk by ``margin``
    (:func:`mintex.physics.pmp.box_excess`), reduced over the last axis (..., N) -> (...); 0 without the box
    constraint (the paper's formulation has no penalty: nothing to keep the path in)."""
    e1, e2 = box_excess(problem.workspace, x1, x2, margin)
    if not problem.box_constraint:
        return (e1 * 0.0).sum(-1)
    return (e1 ** 2 + e2 ** 2).mean(-1)


def constraint_excursion(problem: Problem, x1, x2):
    """How far the points leave the box where it constrains the problem: :func:`mintex.physics.pmp.box_excursion`
    over the last axis (..., N) -> (...), or 0 without the box constraint (torch)."""
    exc = box_excursion(problem.workspace, x1, x2)
    return exc if problem.box_constraint else torch.where(torch.isfinite(exc), exc * 0.0, exc)


class Annealer:
    """Learning-rate annealing of the loss weights, as the paper writes it (Wang et al. 2021, as used
    by Bischof and Kraus 2021):

        lambda_hat_k = max |grad_theta (w_ref L_ref)| / mean |grad_theta L_k|
        lambda_k    <- alpha lambda_k + (1 - alpha) lambda_hat_k          (alpha = 0.9)
        loss         = w_ref L_ref + sum_{k != ref} lambda_k L_k

    Where the paper is silent we follow Wang, Teng and Perdikaris (2021), whose method it
    cites: the reference is one of the terms (``ref``, default L1, the Hamiltonian) and keeps
    its fixed weight ``w_ref`` (its Table I weight): it is not annealed and not counted twice.
    The max and the mean run over *all* trainable parameters ``params`` (both networks, the
    adaptive-sine factors, tf), the gradients being those of the unweighted terms.  The
    weights are updated every ``every`` steps (10, as in Wang et al.'s code) and start at the
    given ``weights`` (Table I, L10 included); a zero weight stays 0 (Table I's w_L2 = 0 on
    time-varying fields).  The numerator is the gradient of the reference *as it enters the
    loss* (``w_ref L_ref``).  ``terms`` restricts the annealing to some terms (the paper anneals
    all ten; Wang et al. only the boundary terms); ``weighted`` takes the denominator of the
    weighted term, mean |grad(lambda_k L_k)|, as Wang et al.'s code does.

    ``mode`` is how lambda_k meets Table I: "replace" (above: lambda_k *is* the weight, starting at
    w_k) or "multiply" (lambda_k starts at 1 and multiplies w_k: loss = w_ref L_ref +
    sum_k w_k lambda_k L_k, lambda_hat_k = max |grad L_ref| / mean |grad L_k| on the unweighted terms,
    so the annealing balances the raw gradients and Table I keeps its priorities on top).  ``cap``
    > 0 bounds every annealed weight by cap times its initial (Table I) weight after each update
    (lambda_k <= cap in "multiply" mode); 0 = no bound."""

    def __init__(self, weights: dict[str, float], alpha: float = 0.9, ref: str = "L1", every: int = 10,
                 weighted: bool = False, terms=None, mode: str = "replace", cap: float = 0.0):
        if mode not in ("replace", "multiply"):
            raise ValueError(f"annealing mode {mode!r}: replace or multiply")
        self.alpha, self.ref, self.every, self.weighted = alpha, ref, every, weighted
        self.mode, self.cap = mode, cap
        self.terms = tuple(terms) if terms else tuple(weights)  # the annealed terms (default: all)
        self.initial = dict(weights)  # Table I
        self.weights = dict(weights)  # the weights in the loss
        self.factors = dict.fromkeys(weights, 1.0)  # "multiply": lambda_k, weights = initial * factors
        self.step = 0

    @staticmethod
    def _abs_grads(loss, params):
        g = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
        flat = [(x if x is not None else torch.zeros_like(p)).abs().reshape(-1) for x, p in zip(g, params)]
        return torch.cat(flat)

    def update(self, terms: dict[str, torch.Tensor], params: list[torch.nn.Parameter]) -> dict[str, float]:
        """Move the weights (every ``every``-th call, the first included) and return them."""
        self.step += 1
        if (self.step - 1) % self.every:
            return self.weights
        if self.mode == "multiply":
            return self._update_factors(terms, params)
        gmax = float(self._abs_grads(self.weights[self.ref] * terms[self.ref], params).max())
        for k, w in self.weights.items():
            if k == self.ref or k not in self.terms or not w or not terms[k].requires_grad:
                continue
            gmean = float(self._abs_grads(w * terms[k] if self.weighted else terms[k], params).mean())
            if gmean > 0:
                self.weights[k] = self.alpha * w + (1.0 - self.alpha) * gmax / gmean
                if self.cap > 0:
                    self.weights[k] = min(self.weights[k], self.cap * self.initial[k])
        return self.weights

    def _update_factors(self, terms, params) -> dict[str, float]:
        """The "multiply" update: lambda_k on the unweighted terms, weights = Table I * lambda_k."""
        gmax = float(self._abs_grads(terms[self.ref], params).max())
        for k, lam in self.factors.items():
            if k == self.ref or k not in self.terms or not self.initial[k] or not terms[k].requires_grad:
                continue
            gmean = float(self._abs_grads(lam * terms[k] if self.weighted else terms[k], params).mean())
            if gmean > 0:
                lam = self.alpha * lam + (1.0 - self.alpha) * gmax / gmean
                self.factors[k] = min(lam, self.cap) if self.cap > 0 else lam
                self.weights[k] = self.initial[k] * self.factors[k]
        return self.weights
