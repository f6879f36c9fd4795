"""Flying a heading: the evaluator's replay, by adaptive composite Gauss-Legendre quadrature.

The kinematics dx/dt = v (cos psi(t), sin psi(t)) do not depend on the state, so flying a heading is
quadrature, not an initial value problem:

    x(t) = x0 + int_0^t v (cos psi, sin psi) ds,        J(t) = int_0^t (lam + c(x(s), s)) ds.

The heading is the PCHIP interpolant of the answer's samples (:func:`mintex.physics.evaluate._monotone`), a
cubic between knots.  Each knot interval is cut into panels, a priori by the field's length and time scales
and by the heading's turn; each panel is integrated by Gauss-Legendre at N_HIGH nodes, with positions inside
it from the Legendre integration matrix; a panel whose increments (of x and of J) differ from an N_LOW-node
rule's by more than the tolerance is halved, until none does.  Every panel is evaluated in one array
expression and the threat over all peaks at once (:mod:`mintex.problem.threat`), so one replay is a few
array operations on some thousands of points instead of thousands of Python right-hand-side calls.

Used by :mod:`mintex.physics.evaluate` (see docs/evaluator.md).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from mintex.problem import threat
from mintex.problem.spec import Problem

N_HIGH, N_LOW = 6, 4  # Gauss-Legendre nodes per panel: the rule, and the one it is checked against (6/4 measured
# as accurate as 10/6, to 5e-11 of a tight DOP853 on the stored answers, in half the time)
REL_TOL = 1e-11  # per panel: |increment(N_HIGH) - increment(N_LOW)| <= REL_TOL x the problem's scale
MAX_HALVINGS = 30  # refinement rounds (a panel halved 30 times is 1e-9 of its knot interval)
TURN_PER_PANEL = 0.5  # a priori: at most this heading change [rad] per panel
SPAN_PER_PANEL = 0.5  # a priori: at most this many field length scales flown per panel


class BudgetExceeded(RuntimeError):
    """The quadrature needed more nodes than the caller's budget."""


@functools.lru_cache(maxsize=8)
def gauss_rule(n: int):
    """Nodes xi (n,) in (0, 1), weights w (n,) summing to 1, and the integration matrix S (n, n) with
    S @ f(xi) = (int_0^{xi_k} f)_k, exact for polynomials of degree < n (Legendre basis)."""
    z, wz = legendre.leggauss(n)
    xi, w = (z + 1.0) / 2.0, wz / 2.0
    vander = legendre.legvander(z, n - 1)  # P_m(z_k)
    integ = np.column_stack([legendre.legval(z, legendre.legint(np.eye(n)[m], lbnd=-1.0)) / 2.0
                             for m in range(n)])
    return xi, w, np.linalg.solve(vander.T, integ.T).T


def threat_length(field) -> float:
    """The shortest length over which the threat changes: the narrowest peak's sigma, or the grid's step."""
    if field.grid is not None:
        x1, x2 = field.grid.axes()
        return float(min(np.diff(x1).min(), np.diff(x2).min()))
    lam = field.arrays["Lambda"]
    return float(1.0 / math.sqrt(max(np.linalg.eigvalsh(lam).max(), 1e-300))) if lam.size else math.inf


def threat_time(field) -> float:
    """The shortest time over which a time-varying threat changes (inf for a static field; for moving peaks
    the shorter of 1 / the fastest frequency and the narrowest sigma / the fastest centre's speed)."""
    if not field.time_varying:
        return math.inf
    if field.grid is not None:
        return float(np.diff(field.grid.times).min()) if len(field.grid.times) > 1 else math.inf
    if field.moving:  # the fastest term, and the time a peak's centre takes to cross its own width
        omega = max(r.motion.frequency() for r in field.rbf)
        drift = max(r.motion.centre_speed() for r in field.rbf)
        return float(min(1.0 / omega if omega > 0 else math.inf,
                         threat_length(field) / drift if drift > 0 else math.inf))
    a0 = np.abs(field.arrays["a0"])
    return float(1.0 / a0.max()) if a0.size and a0.max() > 0 else math.inf


@dataclass
class Flight:
    """The flown path on its panels: starts ``a`` (P,), lengths ``h`` (P,), positions at the panel
    starts ``x_start`` (P, 2), and the end state."""

    heading: object  # callable t -> psi (the PCHIP interpolant)
    speed: float
    a: np.ndarray
    h: np.ndarray
    x_start: np.ndarray
    end: np.ndarray  # x(tf)
    cost: float  # J(tf)
    nodes: int  # quadrature nodes used (all rounds)

    def positions(self, ts) -> np.ndarray:
        """x at the times ``ts`` (k,): from the containing panel's start, by N_HIGH-node quadrature."""
        ts = np.asarray(ts, dtype=float)
        k = np.clip(np.searchsorted(self.a, ts, side="right") - 1, 0, self.a.size - 1)
        xi, w, _ = gauss_rule(N_HIGH)
        d = ts - self.a[k]
        psi = self.heading(self.a[k][:, None] + d[:, None] * xi)
        step = self.speed * d[:, None] * np.stack([np.cos(psi) @ w, np.sin(psi) @ w], axis=-1)
        return self.x_start[k] + step


def _panels(problem: Problem, heading, knots: np.ndarray):
    """A priori panels: each knot interval cut by the field's scales and the heading's turn."""
    h = np.diff(knots)
    psi = heading(knots)
    turn = np.abs(np.diff(psi))
    span = problem.speed * h / threat_length(problem.field)
    m = np.maximum.reduce([np.ones_like(h), np.ceil(turn / TURN_PER_PANEL), np.ceil(span / SPAN_PER_PANEL),
                           np.ceil(h / (0.5 * threat_time(problem.field)))])
    m = m.astype(np.int64)
    idx = np.repeat(np.arange(h.size), m)
    j = np.arange(idx.size) - np.repeat(np.cumsum(m) - m, m)
    return knots[idx] + h[idx] * j / m[idx], h[idx] / m[idx]


def _velocity(problem: Problem, heading, a, h, n: int):
    """Times (P, n), velocities (P, n, 2) at the n-node rule's nodes, and the position increments (P, 2)."""
    xi, w, _ = gauss_rule(n)
    t = a[:, None] + h[:, None] * xi
    psi = heading(t)
    u = problem.speed * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    return t, u, h[:, None] * np.einsum("j,pjc->pc", w, u)


def _cost(problem: Problem, t, u, h, x_start, n: int):
    """Cost increments (P,) at the n-node rule's nodes, positions from the panel starts."""
    _, w, S = gauss_rule(n)
    x = x_start[:, None, :] + h[:, None, None] * np.einsum("kj,pjc->pkc", S, u)
    r = problem.lam + threat.value(problem.field, x[..., 0], x[..., 1], t)
    return h * (r @ w)


def fly(problem: Problem, heading, knots: np.ndarray, max_nodes: int, tol_length: float,
        tol_cost: float) -> Flight:
    """Fly ``heading`` (callable on arrays of t) from the problem's start over [knots[0], knots[-1]].
    ``tol_length`` [m] and ``tol_cost`` bound each panel's error estimate; BudgetExceeded after more than
    ``max_nodes`` quadrature nodes in all."""
    a, h = _panels(problem, heading, np.asarray(knots, dtype=float))
    used = 0
    x0 = np.asarray(problem.start, dtype=float)
    for _ in range(MAX_HALVINGS + 1):
        used += a.size * (N_HIGH + N_LOW)
        if used > max_nodes:
            raise BudgetExceeded(f"more than {max_nodes} quadrature nodes")
        t, u, dx = _velocity(problem, heading, a, h, N_HIGH)
        x_start = x0 + np.vstack([np.zeros((1, 2)), np.cumsum(dx, axis=0)[:-1]])
        dj = _cost(problem, t, u, h, x_start, N_HIGH)
        t_lo, u_lo, dx_lo = _velocity(problem, heading, a, h, N_LOW)
        dj_lo = _cost(problem, t_lo, u_lo, h, x_start, N_LOW)
        bad = (np.abs(dx - dx_lo).max(axis=1) > tol_length) | (np.abs(dj - dj_lo) > tol_cost)
        if not bad.any():
            break
        half = h[bad] / 2.0
        a = np.concatenate([a[~bad], a[bad], a[bad] + half])
        h = np.concatenate([h[~bad], half, half])
        order = np.argsort(a, kind="stable")
        a, h = a[order], h[order]
    end = x_start[-1] + dx[-1]
    return Flight(heading, problem.speed, a, h, x_start, end, float(np.sum(dj)), used)
