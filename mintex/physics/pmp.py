"""The problem's physics written once: Pontryagin relations, path exposure and the box excess.

Every function is elementwise and dispatches ``cos``/``sin``/``sqrt`` to the backend of its
inputs the way :mod:`mintex.problem.threat` does (numpy, torch, CasADi SX/MX and, for the heading
functions, Gekko), so all solvers evaluate literally the same expression.  ``c, c1, c2, ct`` are
the threat, its gradient and its time derivative at the point (:func:`mintex.problem.threat.derivatives`);
u = (cos psi, sin psi) is the heading; t is in seconds.  Right-hand sides (:func:`velocity`,
:func:`heading_system`, :func:`costate_system`, ...), relations (:func:`analytic_costate`,
:func:`hamiltonian_rate`), path integrals (:func:`interval_rule`, :func:`segment_exposure`) and the
box (:func:`box_excess`); the residuals and H live in :mod:`mintex.physics.residuals`.

See docs/evaluator.md (The physics, written once).
"""

from __future__ import annotations

import functools

import numpy as np

from mintex.problem import threat
from mintex.problem.threat import _backend

GAUSS_POINTS = 5  # points per interval of the exposure quadrature (error ~ (h / peak width)^10)


# -- right-hand sides ------------------------------------------------------------------------------
def velocity(speed, psi):
    """x' = v (cos psi, sin psi).  ``speed`` may be an expression (Gekko's tf * v on tau)."""
    xp = _backend(psi, speed)
    return speed * xp.cos(psi), speed * xp.sin(psi)


def _turn(lam, speed, c, c1, c2, cos, sin):
    return speed * (cos * c2 - sin * c1) / (lam + c)


def heading_rate(lam, speed, c, c1, c2, psi):
    """psi' = v (cos psi c2 - sin psi c1) / (lam + c), the reduced heading ODE of static fields."""
    xp = _backend(psi, c, c1, c2, speed)
    return _turn(lam, speed, c, c1, c2, xp.cos(psi), xp.sin(psi))


def heading_system(lam, speed, c, c1, c2, psi):
    """(x1', x2', psi', J') of the reduced heading ODE, one cos and one sin of psi shared.

    On Gekko's scaled time tau = t / tf pass ``speed = tf * v`` and scale J' by tf: the first
    three are then the tau-derivatives as Gekko's equations write them."""
    xp = _backend(psi, c, c1, c2, speed)
    cos, sin = xp.cos(psi), xp.sin(psi)
    return speed * cos, speed * sin, _turn(lam, speed, c, c1, c2, cos, sin), lam + c


def heading_rhs(problem, x1, x2, psi):
    """:func:`heading_system` of ``problem``'s static field at (x1, x2)."""
    f = problem.field
    c = threat.value(f, x1, x2, 0.0)
    c1, c2 = threat.gradient(f, x1, x2, 0.0)
    return heading_system(problem.lam, problem.speed, c, c1, c2, psi)


def _norm(p1, p2):
    """|p|: hypot on numpy and torch, sqrt(p1^2 + p2^2) on CasADi (the form of the compiled
    co-state ODE); the two agree to rounding."""
    xp = _backend(p1, p2)
    if xp is np or getattr(xp, "__name__", "") == "torch":
        return xp.hypot(p1, p2)
    return xp.sqrt(p1 ** 2 + p2 ** 2)


def costate_velocity(speed, p1, p2):
    """x' = v (cos psi, sin psi) with psi = atan2(-p2, -p1), i.e. -v p / |p|."""
    norm = _norm(p1, p2)
    return -speed * p1 / norm, -speed * p2 / norm


def costate_rate(c1, c2):
    """p' = -grad c."""
    return -c1, -c2


def costate_system(lam, speed, c, c1, c2, p1, p2):
    """(x1', x2', p1', p2', J') of the state/co-state system (any field)."""
    return (*costate_velocity(speed, p1, p2), *costate_rate(c1, c2), lam + c)


def costate_rhs(problem, t, x1, x2, p1, p2):
    """:func:`costate_system` of ``problem``'s field at (x1, x2, t)."""
    f = problem.field
    c = threat.value(f, x1, x2, t)
    c1, c2 = threat.gradient(f, x1, x2, t)
    return costate_system(problem.lam, problem.speed, c, c1, c2, p1, p2)


def costate_hamiltonian(lam, speed, c, p1, p2):
    """H = lam + c + v p . u with u = -p / |p|, i.e. lam + c - v |p|."""
    return lam + c - speed * _norm(p1, p2)


# -- relations ---------------------------------------------------------------------------------------
def analytic_costate(lam: float, speed: float, c, psi, hd=0.0):
    """(p1, p2) = -(lam + c - hd)/speed (cos psi, sin psi), elementwise on any backend: the co-state for
    which H = hd and dH/dpsi = 0 (static fields: hd = 0, and it is the co-state of any extremal)."""
    xp = _backend(c, psi)
    mag = -(lam + c - hd) / speed
    return mag * xp.cos(psi), mag * xp.sin(psi)


def hamiltonian_rate(*, speed, tf, c1, c2, ct, dx1, dx2, p1, p2, dp1, dp2, dpsi, u1, u2):
    """dH/dtau of H = lam + c + v p . u along a trajectory on tau = t / tf, by the chain rule:

        dH/dtau = c1 dx1 + c2 dx2 + tf ct + v (dp . u + p . u_perp dpsi),   u_perp = (-u2, u1)

    with ``dx1 = dx1/dtau`` etc. and (u1, u2) the heading's unit vector (cos psi, sin psi),
    or the path's unit tangent."""
    return c1 * dx1 + c2 * dx2 + tf * ct + speed * (dp1 * u1 + dp2 * u2 + (-p1 * u2 + p2 * u1) * dpsi)


# -- path exposure -----------------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _legendre(n: int):
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = w.flags.writeable = False
    return x, w


def gauss_legendre(n: int = GAUSS_POINTS):
    """Nodes and weights (n,) of the n-point Gauss-Legendre rule on [-1, 1] (read-only arrays)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n = {n!r}: need a positive number of Gauss-Legendre points")
    return _legendre(int(n))


def interval_rule(a, b, n: int = GAUSS_POINTS):
    """The composite rule on the intervals [a, b] (arrays of one shape (...)): nodes and weights,
    (..., n) each, so that int_a^b f = sum(weights * f(nodes)) per interval."""
    x, w = gauss_legendre(n)
    a, b = np.asarray(a, float)[..., None], np.asarray(b, float)[..., None]
    half = 0.5 * (b - a)
    return half * x + 0.5 * (a + b), half * w


def segment_exposure(problem, p0, p1, t0=0.0, n: int = GAUSS_POINTS):
    """J = int (lam + c(x, t)) dt of the straight flights at speed v from p0 (reached at time t0)
    to p1: p0, p1 (..., 2), t0 scalar or (...) -> J (...).  A polyline's exposure is the sum
    over its segments (with t0 the arrival time at each segment's start; any t0 on static fields)."""
    x, w = gauss_legendre(n)
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    step = p1 - p0
    dur = np.hypot(step[..., 0], step[..., 1]) / problem.speed
    s = 0.5 * (x + 1.0)  # fractions of each segment
    x1 = p0[..., 0, None] + s * step[..., 0, None]
    x2 = p0[..., 1, None] + s * step[..., 1, None]
    t = np.asarray(t0, float)[..., None] + s * dur[..., None]
    c = problem.lam + threat.value(problem.field, x1, x2, t)
    return 0.5 * dur * np.sum(w * c, axis=-1)


# -- the workspace box -------------------------------------------------------------------------------
def _relu(v):
    xp = _backend(v)
    if getattr(xp, "__name__", "") == "torch":
        return xp.relu(v)
    if xp is np:
        return np.maximum(v, 0.0)
    return xp.fmax(v, 0.0)


def box_excess(workspace, x1, x2, margin: float = 0.0):
    """Per point, per coordinate: how far (x1, x2) lie outside the workspace box shrunk by
    ``margin`` on every side, relu(a + margin - x) + relu(x - (b - margin)) (0 inside); numpy,
    torch or CasADi."""
    (a, b), (c, d) = workspace
    e1 = _relu(a + margin - x1) + _relu(x1 - (b - margin))
    e2 = _relu(c + margin - x2) + _relu(x2 - (d - margin))
    return e1, e2


def box_excursion(workspace, x1, x2):
    """Largest distance of the points outside the box, over the last axis (..., N) -> (...)
    (numpy or torch; 0 when all are inside, NaN when a point is NaN)."""
    e1, e2 = box_excess(workspace, x1, x2)
    xp = _backend(e1, e2)
    if xp is np:
        return np.max(np.hypot(e1, e2), axis=-1)
    return xp.hypot(e1, e2).amax(-1)
