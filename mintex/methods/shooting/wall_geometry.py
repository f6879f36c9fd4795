"""The walls of the workspace box as the wall-arc search sees them.

A wall w (:class:`Wall`) is the line P(s) = origin + s e (e its along-wall unit vector, s in its
span) with an inward normal.  A *fan* (:class:`Fan`) is where the rays of the wall sweep start:
the points of one wall with the heading +e or -e, or the start or the goal with any heading.  A
*target* (:class:`Target`) is where an arc ends: the start, the goal, or a tangential arrival on a
wall.  :func:`wall_cost` and :func:`wall_table` integrate the running cost along a wall,
:func:`path_cost` along a polyline; :func:`ride` and :func:`ride_samples` give a boundary arc of a
time-varying field (its cost, the rise of H, its samples), :func:`joined` a chain's pieces as one
trajectory.  See docs/shooting.md (wall-riding extremals).
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import numpy as np

from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


class Wall(IntEnum):
    BOTTOM = 0
    TOP = 1
    LEFT = 2
    RIGHT = 3

    @property
    def label(self) -> str:
        return self.name.lower()


class Fan(IntEnum):
    """Fan 2 w + 0 rides wall w along +e, 2 w + 1 along -e; START and GOAL fans start at the
    start / goal with the ray's parameter s as their heading."""

    BOTTOM_PLUS = 0
    BOTTOM_MINUS = 1
    TOP_PLUS = 2
    TOP_MINUS = 3
    LEFT_PLUS = 4
    LEFT_MINUS = 5
    RIGHT_PLUS = 6
    RIGHT_MINUS = 7
    START = 8
    GOAL = 9


class Target(IntEnum):
    """Where an arc ends: the start (an entry arc, flown backwards), the goal (an exit arc) or a
    tangential arrival on a wall (``wall_target(w)``, a wall-to-wall arc)."""

    START = 0
    GOAL = 1
    BOTTOM = 2
    TOP = 3
    LEFT = 4
    RIGHT = 5


WALL_FANS = int(Fan.START)  # fans 0 .. WALL_FANS - 1 start on the walls


def wall_target(wall):
    """The target of a tangential arrival on ``wall`` (elementwise on arrays)."""
    return int(Target.BOTTOM) + wall


def target_wall(target):
    """The wall of a wall target (elementwise on arrays)."""
    return target - int(Target.BOTTOM)


def is_wall_fan(fan):
    """Does the fan start on a wall (not at the start or the goal)?  Elementwise on arrays."""
    return fan < Fan.START


def fan_wall_sign(fan):
    """(wall, sign of e) of wall fans (elementwise on arrays)."""
    fan = np.asarray(fan)
    return fan // 2, 1 - 2 * (fan % 2)


def fan_of(wall, sign) -> int:
    """The fan of ``wall`` with the heading ``sign`` e."""
    return int(2 * wall + (0 if sign > 0 else 1))


class Box(NamedTuple):
    """The walls bottom, top, left, right of the workspace box, (4, 2) and (4, 2) arrays."""

    org: np.ndarray  # a point of the wall's line (s = 0)
    e: np.ndarray  # along-wall unit vector
    inward: np.ndarray  # inward unit normal
    span: np.ndarray  # s range of the wall

    @property
    def size(self) -> float:
        """The longest wall."""
        return float(np.max(self.span[:, 1] - self.span[:, 0]))


def geometry(problem: Problem) -> Box:
    (a, b), (c, d) = problem.workspace
    org = np.array([[0.0, c], [0.0, d], [a, 0.0], [b, 0.0]])
    e = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    inward = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])
    span = np.array([[a, b], [a, b], [c, d], [c, d]])
    return Box(org, e, inward, span)


def heading(problem: Problem, fan):
    """The initial heading of wall fans."""
    e = geometry(problem).e
    w, sg = fan_wall_sign(fan)
    return np.arctan2(sg * e[w, 1], sg * e[w, 0])


def point(problem: Problem, fan, s):
    """The wall points P(s) of wall fans, (..., 2)."""
    box = geometry(problem)
    w, _ = fan_wall_sign(fan)
    return box.org[w] + np.asarray(s, float)[..., None] * box.e[w]


def inside(problem: Problem, x1, x2, eps=1e-6):
    (a, b), (c, d) = problem.workspace
    with np.errstate(invalid="ignore"):
        return (x1 >= a - eps) & (x1 <= b + eps) & (x2 >= c - eps) & (x2 <= d + eps)


def start_states(problem: Problem, fan, s):
    """Initial states (4, M) of rays (fan, s): a wall fan starts at P(s) with the fan's heading,
    the start fan and the goal fan at the start / goal with heading s."""
    fan, s = np.asarray(fan), np.asarray(s, float)
    y0 = np.zeros((4, s.size))
    wall = is_wall_fan(fan)
    if wall.any():
        p = point(problem, fan[wall], s[wall])
        y0[0, wall], y0[1, wall], y0[2, wall] = p[:, 0], p[:, 1], heading(problem, fan[wall])
    for f, pt in ((Fan.START, problem.x0), (Fan.GOAL, problem.xf)):
        at = fan == f
        y0[0, at], y0[1, at], y0[2, at] = pt[0], pt[1], s[at]
    return y0


def wall_cost(problem: Problem, wall, s0, s1, panel=0.1):
    """int (lam + c(P(s)))/v ds between s0 and s1 on ``wall`` (composite 8-point Gauss-Legendre)."""
    lo, hi = min(s0, s1), max(s0, s1)
    if hi <= lo:
        return 0.0
    box = geometry(problem)
    n = max(2, int(np.ceil((hi - lo) / panel)))
    edges = np.linspace(lo, hi, n + 1)
    half = 0.5 * (edges[1:] - edges[:-1])
    sq = ((edges[:-1] + half)[:, None] + half[:, None] * _GL_X[None, :]).ravel()
    wq = (half[:, None] * _GL_W[None, :]).ravel()
    p = box.org[wall] + sq[:, None] * box.e[wall]
    c = threat.value(problem.field, p[:, 0], p[:, 1], 0.0)
    return float(np.sum(wq * (problem.lam + c)) / problem.speed)


class WallTable(NamedTuple):
    """The cumulative wall cost F (4, n + 1) from the low end of each wall to s (4, n + 1)."""

    s: np.ndarray
    F: np.ndarray


def wall_table(problem: Problem, n=600) -> WallTable:
    """:class:`WallTable` of the four walls, n panels of 8-point Gauss-Legendre each."""
    box = geometry(problem)
    s = np.linspace(box.span[:, 0], box.span[:, 1], n + 1).T
    half = 0.5 * np.diff(s, axis=1)
    sq = (s[:, :-1] + half)[..., None] + half[..., None] * _GL_X
    p = box.org[:, None, None, :] + sq[..., None] * box.e[:, None, None, :]
    c = threat.value(problem.field, p[..., 0], p[..., 1], 0.0)
    seg = (half[..., None] * _GL_W * (problem.lam + c)).sum(axis=-1) / problem.speed
    return WallTable(s, np.concatenate([np.zeros((4, 1)), np.cumsum(seg, axis=1)], axis=1))


def path_cost(problem: Problem, pts) -> float:
    """Cost of the polyline ``pts`` (k, 2) flown at the problem's speed (3-point Gauss-Legendre per
    segment)."""
    xg, wg = np.polynomial.legendre.leggauss(3)
    a, b = pts[:-1], pts[1:]
    q = 0.5 * (a + b)[:, None, :] + 0.5 * (b - a)[:, None, :] * xg[None, :, None]
    c = threat.value(problem.field, q[..., 0], q[..., 1], 0.0)
    seg = np.linalg.norm(b - a, axis=1)
    return float(np.sum(0.5 * seg[:, None] * wg[None, :] * (problem.lam + c)) / problem.speed)


_GL16_X, _GL16_W = np.polynomial.legendre.leggauss(16)


def _ride_points(problem: Problem, wall, sigma, x_in, T, t):
    velocity = sigma * problem.speed * geometry(problem).e[wall]
    return np.asarray(x_in, float)[None, :] + (t - T)[:, None] * velocity[None, :]


def ride(problem: Problem, wall, sigma, x_in, T, S) -> tuple[float, float]:
    """(int_T^S (lam + c) dt, int_T^S dc/dt dt) along the boundary arc on ``wall`` that leaves x_in at T with the
    heading sigma e (16-point Gauss-Legendre; the second is H's rise along the arc, 0 on static fields)."""
    if not S > T:
        return 0.0, 0.0
    t = T + (S - T) * (_GL16_X + 1.0) / 2.0
    x = _ride_points(problem, wall, sigma, x_in, T, t)
    w = (S - T) / 2.0 * _GL16_W
    cost = float(w @ (problem.lam + threat.value(problem.field, x[:, 0], x[:, 1], t)))
    if not problem.field.time_varying:
        return cost, 0.0
    return cost, float(w @ threat.time_derivative(problem.field, x[:, 0], x[:, 1], t))


def ride_samples(problem: Problem, wall, sigma, x_in, T, S, h_in: float, n: int):
    """(t, x, p) at n times of that boundary arc, H starting at h_in and rising by dc/dt (trapezoids), and
    p = -(lam + c - H)/v sigma e: H and dH/dpsi = 0 hold; p' = -grad c does not (the constraint's multiplier
    takes up its normal part)."""
    t = np.linspace(T, S, n)
    x = _ride_points(problem, wall, sigma, x_in, T, t)
    h = np.full(n, float(h_in))
    if problem.field.time_varying:
        rate = threat.time_derivative(problem.field, x[:, 0], x[:, 1], t)
        h += np.r_[0.0, np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))]
    mag = (problem.lam + threat.value(problem.field, x[:, 0], x[:, 1], t) - h) / problem.speed
    return t, x, -mag[:, None] * (sigma * geometry(problem).e[wall])[None, :]


def joined(pieces, tf: float) -> Trajectory:
    """One trajectory of a chain's pieces (t, x (n, 2), p (n, 2)) in time order: the junction samples that
    two pieces share kept once, the heading that of the co-states (psi = atan2(-p2, -p1), unwrapped)."""
    t = np.concatenate([q[0] for q in pieces])
    x, p = np.concatenate([q[1] for q in pieces]), np.concatenate([q[2] for q in pieces])
    keep = np.r_[True, np.diff(t) > 1e-12 * tf]
    t, x, p = t[keep], x[keep], p[keep]
    return Trajectory(t, x, np.unwrap(np.arctan2(-p[:, 1], -p[:, 0])), p)
