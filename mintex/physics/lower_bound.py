"""A certified lower bound J* >= LB of the optimal cost on a static field, from a fast-marching value.

From the fast-marching cost-to-go T (:mod:`mintex.physics.eikonal`), :func:`lower_bound` builds a Lipschitz
phi = F(T_I) (T_I piecewise linear on a triangulation, :func:`triangle_ratios`; F by
:func:`level_scaling`) whose slope on each triangle stays below a rigorous lower bound of
rho = (lam + c)/v (:func:`hessian_bound`), so J* >= phi(start) - phi(goal) for paths in the box;
``iterations`` improve T and march again, and the largest bound is kept.  Without the box
constraint, :func:`free_lower_bound` adds the paths that leave a larger box (:func:`leave_bound`).

    lb = lower_bound(problem, tt, iterations=1)   # lb.value <= J*; tt from eikonal.travel_time

See docs/classical.md (The lower bound).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mintex.physics import eikonal
from mintex.problem import threat
from mintex.problem.spec import Field, Problem

TAIL_T = 80.0  # t = d^T L d beyond which a peak's Hessian bound is the constant 80 exp(-40)


@dataclass
class LowerBound:
    """J* >= ``value`` (the problem's units) and how it was found."""

    value: float
    ratio_min: float | None  # least r_K of the grid that gave ``value`` (None: the straight-line bound won)
    grid: int  # n of the n x n fast-marching grid
    iterations: int  # slowness corrections tried
    seconds: float  # wall time of the bound (a fast marching passed in as ``tt`` not included)


def _hessian_factor(t_lo: np.ndarray) -> np.ndarray:
    """sup over t >= t_lo of max(t, 1) exp(-t/2) (peaked at t = 0 and at t = 2)."""
    e = np.exp(-0.5 * t_lo)
    return np.where(t_lo <= 1.0, np.maximum(e, 2.0 / np.e), np.where(t_lo <= 2.0, 2.0 / np.e, t_lo * e))


def hessian_bound(field: Field, q1: np.ndarray, q2: np.ndarray, radius: float) -> np.ndarray:
    """A bound of ||Hess c|| (spectral norm) on the discs of ``radius`` about the points (q1, q2).

    A peak a g with g = exp(-t/2), t = d^T L d, d = x - centre, has Hessian a g (L d d^T L - L); both
    terms are positive semi-definite, so its norm is at most |a| g max(|L d|^2, ||L||) <=
    |a| lmax exp(-t/2) max(t, 1) (|L d|^2 <= lmax t, lmax the largest eigenvalue of L).  On the
    disc sqrt(t) >= sqrt(t(q)) - sqrt(lmax) radius, and the bound is summed over the peaks."""
    if field.time_varying:
        raise ValueError("field.kind = time_varying: the lower bound covers static fields only")
    q1, q2 = np.broadcast_arrays(np.asarray(q1, float), np.asarray(q2, float))
    total = np.zeros(q1.shape)
    for r in field.rbf:
        lam = np.asarray(r.Lambda, float)
        lmax = float(np.linalg.eigvalsh(lam).max())
        weight = abs(field.scale * r.a0) * lmax
        d1, d2 = q1 - r.center[0], q2 - r.center[1]
        t = lam[0, 0] * d1 * d1 + 2.0 * lam[0, 1] * d1 * d2 + lam[1, 1] * d2 * d2
        # Far from the peak (t_lo >= TAIL_T) the factor is at most its value at TAIL_T (it falls
        # beyond t = 2): that constant, instead of an exp per point.
        near = t < (np.sqrt(TAIL_T) + np.sqrt(lmax) * radius) ** 2
        root = np.maximum(np.sqrt(np.maximum(t[near], 0.0)) - np.sqrt(lmax) * radius, 0.0)
        total += weight * TAIL_T * np.exp(-0.5 * TAIL_T)
        total[near] += weight * (_hessian_factor(root * root) - TAIL_T * np.exp(-0.5 * TAIL_T))
    return total


def triangle_rates(problem: Problem, g1: np.ndarray, g2: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(4, n2-1, n1-1): rho_K, a lower bound of (lam + c)/v on each square's triangles ABC, DCB,
    ABD, ACD (corners as in :func:`triangle_ratios`), from c on the grid (n2, n1).

    c >= I c - M R^2 / 2 on a triangle, I c the linear interpolant of its vertex values, M a bound
    of ||Hess c|| on it and R = d / 2 its circumradius (d the square's diagonal; the square's
    circumscribed disc holds both of its triangles); so c >= (least vertex value) - M d^2 / 8, and
    never below the field's floor."""
    if problem.field.grid is not None:
        return np.broadcast_to(grid_square_rates(problem, g1, g2), (4, g2.size - 1, g1.size - 1))
    h1, h2 = g1[1] - g1[0], g2[1] - g2[0]
    q1, q2 = np.meshgrid(0.5 * (g1[1:] + g1[:-1]), 0.5 * (g2[1:] + g2[:-1]))
    slack = hessian_bound(problem.field, q1, q2, 0.5 * np.hypot(h1, h2)) * (h1 * h1 + h2 * h2) / 8.0
    floor = problem.field.lower_bound()
    cA, cB, cC, cD = c[:-1, :-1], c[:-1, 1:], c[1:, :-1], c[1:, 1:]
    corners = ((cA, cB, cC), (cD, cC, cB), (cA, cB, cD), (cA, cC, cD))
    return np.stack([(problem.lam + np.maximum(np.minimum(np.minimum(x, y), z) - slack, floor))
                     / problem.speed for x, y, z in corners])


def grid_square_rates(problem: Problem, g1: np.ndarray, g2: np.ndarray) -> np.ndarray:
    """(n2-1, n1-1): a lower bound of (lam + c)/v on each square of the grid (g1, g2) for a gridded
    field c = base + scale s.  On a cell of the data grid the spline s is a convex combination of the
    16 coefficients of the B-splines that do not vanish there (convex hull property), so s is at
    least their least one (their largest, when scale < 0); a square takes the least such bound over
    the data cells it meets, its coordinates clamped to the data rectangle as the field is."""
    f = problem.field
    sp = f.grid.spline
    block = np.lib.stride_tricks.sliding_window_view(sp.coef, (4, 4))  # (n2-1, n1-1, 4, 4): one per data cell
    cell = f.scale * (block.min(axis=(-1, -2)) if f.scale >= 0 else block.max(axis=(-1, -2)))
    ranges = []
    for g, (lo, hi), knots in ((g1, f.grid.x1, sp.knots[0]), (g2, f.grid.x2, sp.knots[1])):
        inner = knots[3:-3]  # the data nodes: cell k is [inner[k], inner[k+1]]
        a, b = np.clip(g[:-1], lo, hi), np.clip(g[1:], lo, hi)
        first = np.clip(np.searchsorted(inner, a, side="right") - 1, 0, inner.size - 2)
        last = np.clip(np.searchsorted(inner, b, side="left") - 1, 0, inner.size - 2)
        ranges.append((first, np.maximum(last, first)))
    (f1, l1), (f2, l2) = ranges
    best = np.full((g2.size - 1, g1.size - 1), np.inf)
    for a in range(int((l1 - f1).max()) + 1):
        i = np.minimum(f1 + a, l1)
        for b in range(int((l2 - f2).max()) + 1):
            j = np.minimum(f2 + b, l2)
            best = np.minimum(best, cell[np.ix_(j, i)])
    return np.maximum(problem.lam + f.base + best, 0.0) / problem.speed  # lam + c > 0: 0 is below it


def _ratio(gx, gy, rate):
    """min(1, rate / |g|) (1 where g = 0)."""
    norm = np.hypot(gx, gy)
    return np.where(norm > rate, rate / np.maximum(norm, 1e-300), 1.0)


def triangle_ratios(T: np.ndarray, g1, g2, rates: np.ndarray):
    """The triangulation and its ratios r_K, for T on the grid (n2, n1) and :func:`triangle_rates`.

    Square (j, i) has corners A = [j, i], B = [j, i+1], C = [j+1, i], D = [j+1, i+1].  Split by the
    diagonal B-C its triangles are ABC and DCB, by A-D they are ABD and ACD; each square takes the
    split whose worse triangle has the larger ratio.  Returns (main, ratio, lo, hi): ``main`` (n2-1,
    n1-1) is True where the square is split by A-D; ``ratio``, ``lo``, ``hi`` (2, n2-1, n1-1) are
    r_K and the least and largest vertex value of T of the square's two triangles."""
    h1, h2 = g1[1] - g1[0], g2[1] - g2[0]
    A, B, C, D = T[:-1, :-1], T[:-1, 1:], T[1:, :-1], T[1:, 1:]
    bx, ux, ly, ry = (B - A) / h1, (D - C) / h1, (C - A) / h2, (D - B) / h2  # bottom, top, left, right
    anti = (_ratio(bx, ly, rates[0]), _ratio(ux, ry, rates[1]))
    main_r = (_ratio(bx, ry, rates[2]), _ratio(ux, ly, rates[3]))
    main = np.minimum(*main_r) > np.minimum(*anti)
    ratio = np.stack([np.where(main, main_r[0], anti[0]), np.where(main, main_r[1], anti[1])])
    lo = np.stack([np.minimum(np.minimum(A, np.where(main, D, C)), B),
                   np.minimum(np.minimum(np.where(main, A, B), C), D)])
    hi = np.stack([np.maximum(np.maximum(A, np.where(main, D, C)), B),
                   np.maximum(np.maximum(np.where(main, A, B), C), D)])
    return main, ratio, lo, hi


def level_scaling(ratio: np.ndarray, lo: np.ndarray, hi: np.ndarray, bins_per_range: int = 2):
    """(edges, F): the piecewise-linear F with F(edges[0]) = 0 and, on each bin, F' = the least
    ratio of the triangles whose closed value range [lo, hi] meets the bin (bins as wide as the
    widest range over ``bins_per_range``, widened by a relative 1e-9 on both sides)."""
    r, lo, hi = ratio.ravel(), lo.ravel(), hi.ravel()
    t0 = float(lo.min())
    width = max(float((hi - lo).max()) / bins_per_range, 1e-12 * max(1.0, abs(float(hi.max()))))
    first = np.floor((lo - t0) / width - 1e-9).astype(np.int64).clip(0)
    last = np.floor((hi - t0) / width + 1e-9).astype(np.int64)
    slope = np.ones(int(last.max()) + 1)
    for k in range(int((last - first).max()) + 1):
        m = first + k <= last
        np.minimum.at(slope, first[m] + k, r[m])
    edges = t0 + width * np.arange(slope.size + 1)
    return edges, np.concatenate([[0.0], np.cumsum(slope * width)])


def interpolant(T: np.ndarray, g1, g2, main: np.ndarray, x) -> float:
    """T_I(x): the triangulation's piecewise-linear interpolant at x (inside the grid)."""
    u = float(np.clip((x[0] - g1[0]) / (g1[1] - g1[0]), 0.0, g1.size - 1))
    w = float(np.clip((x[1] - g2[0]) / (g2[1] - g2[0]), 0.0, g2.size - 1))
    i, j = min(int(u), g1.size - 2), min(int(w), g2.size - 2)
    fu, fw = u - i, w - j
    A, B, C, D = T[j, i], T[j, i + 1], T[j + 1, i], T[j + 1, i + 1]
    if main[j, i]:
        return A + fu * (B - A) + fw * (D - B) if fu >= fw else A + fw * (C - A) + fu * (D - C)
    return A + fu * (B - A) + fw * (C - A) if fu + fw <= 1.0 else D + (1 - fu) * (C - D) + (1 - fw) * (B - D)


def walls_raised(T: np.ndarray) -> np.ndarray:
    """T with each edge row and column of the grid raised to the next row's values where those are
    larger.  Where the best path rides a wall of the box the value has a square-root boundary layer
    (its normal derivative vanishes like sqrt(distance)), and the first row of triangles is steeper
    than the rate at the wall; lifting the edge flattens that row.  Any grid values give a valid bound."""
    T = T.copy()
    T[0, :] = np.maximum(T[0, :], T[1, :])
    T[-1, :] = np.maximum(T[-1, :], T[-2, :])
    T[:, 0] = np.maximum(T[:, 0], T[:, 1])
    T[:, -1] = np.maximum(T[:, -1], T[:, -2])
    return T


def rounding_margin(problem: Problem, value: float, f_max: float, bins: int) -> float:
    """What floating point can take off a computed bound ``value`` (docs/classical.md, The lower bound,
    rounding): every computed slope r_K |g_K| is within a relative (16 + 4 peaks) u of the exact
    rho_K it was checked against (u = 2^-53: differences, hypot, a division, the peaks' exp and their
    sum, each within a few ulp), so the computed phi is a valid bound for rho (1 + eps) and
    J* >= value / (1 + eps); the cumulative sum F of ``bins`` slopes and the two interpolations add at
    most (bins + 8) u f_max, f_max = F's largest value."""
    u = float(np.finfo(float).eps) / 2.0
    eps = (16 + 4 * len(problem.field.rbf)) * u
    return eps * abs(value) + (bins + 8) * u * abs(f_max)


def bound_from(problem: Problem, T: np.ndarray, g1, g2, rates: np.ndarray):
    """(LB, ratio_min, ratio per square (n2-1, n1-1)) for one grid function T (walls raised); LB has
    its :func:`rounding_margin` taken off."""
    T = walls_raised(T)
    main, ratio, lo, hi = triangle_ratios(T, g1, g2, rates)
    edges, F = level_scaling(ratio, lo, hi)
    phi = [np.interp(interpolant(T, g1, g2, main, x), edges, F) for x in (problem.x0, problem.xf)]
    value = float(phi[0] - phi[1])
    return value - rounding_margin(problem, value, float(F[-1]), F.size), float(ratio.min()), ratio.min(axis=0)


def straight_bound(problem: Problem) -> float:
    """The trivial bound (lam + floor of c) |goal - start| / v."""
    return (problem.lam + problem.field.lower_bound()) * problem.distance / problem.speed


def lower_bound(problem: Problem, tt: eikonal.TravelTime | None = None, n: int = 601,
                iterations: int = 1, box=None) -> LowerBound:
    """J* >= LowerBound.value for a static field, over the paths that stay in ``box`` (default the
    workspace); ``tt`` is a fast-marching solution on the grid of :func:`mintex.physics.eikonal.grid_axes`
    on that box (computed with ``n`` when None).  Each iteration multiplies the slowness at every
    node by the least ratio of its squares and marches again.  Without the box constraint,
    :func:`free_lower_bound` covers every path."""
    if problem.field.time_varying:
        raise ValueError("field.kind = time_varying: the lower bound covers static fields only")
    t_start = time.perf_counter()
    box = problem.workspace if box is None else box
    if tt is None:
        tt = eikonal.travel_time(problem, n, box=box)
    n = tt.g1.size
    (a, b), (c0, d) = box
    if (tt.g1[0], tt.g1[-1], tt.g2[0], tt.g2[-1]) != (a, b, c0, d) or tt.g2.size != n:
        raise ValueError("travel time: its grid must be the n x n grid of the whole box")
    X1, X2 = np.meshgrid(tt.g1, tt.g2)
    c = threat.value(problem.field, X1, X2, 0.0)
    rates = triangle_rates(problem, tt.g1, tt.g2, c)
    best, best_ratio = straight_bound(problem), None
    best -= 8 * float(np.finfo(float).eps) * abs(best)  # its few products and the hypot, rounded
    slowness, T = (problem.lam + c) / problem.speed, tt.T
    for k in range(iterations + 1):
        if k:
            T = eikonal.travel_time(problem, n, slowness=slowness, box=box).T
        value, rmin, per_square = bound_from(problem, T, tt.g1, tt.g2, rates)
        if value > best:
            best, best_ratio = value, rmin
        node = np.ones_like(slowness)  # each node: the least ratio of its (up to four) squares
        for sl in ((slice(None, -1), slice(None, -1)), (slice(None, -1), slice(1, None)),
                   (slice(1, None), slice(None, -1)), (slice(1, None), slice(1, None))):
            node[sl] = np.minimum(node[sl], per_square)
        slowness = slowness * node
    return LowerBound(best, best_ratio, n, iterations, time.perf_counter() - t_start)


def edge_distance(box, x) -> float:
    """The distance from a point x inside ``box`` to the box's boundary."""
    (a, b), (c, d) = box
    return float(min(x[0] - a, b - x[0], x[1] - c, d - x[1]))


def floor_rate(problem: Problem) -> float:
    """(lam + floor of c)/v: the least cost per metre of any path."""
    return (problem.lam + problem.field.lower_bound()) / problem.speed


def leave_bound(problem: Problem, box) -> float:
    """A lower bound of the cost of any path that leaves ``box``: it flies from the start to the box's
    boundary and back from it to the goal, at a cost rate of at least :func:`floor_rate`."""
    return floor_rate(problem) * (edge_distance(box, problem.x0) + edge_distance(box, problem.xf))


@dataclass
class FreeLowerBound(LowerBound):
    """J* >= ``value`` over every path (no box constraint): min(the bound in ``box``, ``leave``)."""

    box: tuple = ()  # the box the grid bound covers
    inside: float = float("nan")  # the bound over the paths that stay in ``box``
    leave: float = float("nan")  # the bound over the paths that leave it (:func:`leave_bound`)


def free_lower_bound(problem: Problem, cost: float, n: int = 601, iterations: int = 1,
                     max_grid: int = 1201) -> FreeLowerBound:
    """J* >= value for a static field without the box constraint.  The grid bound is computed on the
    workspace grown until :func:`leave_bound` reaches ``cost`` (a known path's cost, so that leaving
    cannot pay), with the spacing of an n-node grid across the workspace and
    at most ``max_grid`` nodes a side; the bound is the lesser of the two, so it holds whatever ``cost`` is."""
    from mintex.problem.domain import grid_points, grown

    d0 = edge_distance(problem.workspace, problem.x0) + edge_distance(problem.workspace, problem.xf)
    grow = max(0.0, 0.5 * (cost / floor_rate(problem) - d0)) if np.isfinite(cost) else 0.0
    box = grown(problem.workspace, float(np.nextafter(grow, np.inf)) if grow > 0 else 0.0)
    m = min(grid_points(n, problem.workspace, box), max_grid)
    inside = lower_bound(problem, None, m, iterations, box=box)
    leave = leave_bound(problem, box)
    value = min(inside.value, leave)
    return FreeLowerBound(value, inside.ratio_min if inside.value <= leave else None, m, iterations,
                          inside.seconds, box, inside.value, leave)
