"""Fast-marching seed paths: the Eikonal equation |grad T| = (lam + c) / v solved with scikit-fmm.

:func:`travel_time` computes the cost-to-go T to the goal on a regular grid (a time-varying field is
frozen, e.g. at its time average: the path is then only a guess); :func:`trace_path` follows -grad T
from the start to the goal (:func:`trace_paths`: many starts at once).  It seeds ``collocation`` and
``reference`` and teaches the conditioned networks, hence its place in ``mintex``.

    T = travel_time(problem, n=301)
    path = trace_path(T, problem)          # (m, 2) from start to goal
    cost = T.at(problem.start)             # estimate of the optimal J

See docs/classical.md (the shared helpers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mintex.problem import threat
from mintex.problem.spec import Field, Problem


@dataclass
class TravelTime:
    """T on the grid: T[j, i] at (x1 = g1[i], x2 = g2[j]); units are cost (= time-weighted threat)."""

    g1: np.ndarray  # (n1,)
    g2: np.ndarray  # (n2,)
    T: np.ndarray  # (n2, n1)

    @property
    def spacing(self) -> float:
        return float(min(self.g1[1] - self.g1[0], self.g2[1] - self.g2[0]))

    def _interp(self, values):
        from scipy.interpolate import RegularGridInterpolator

        return RegularGridInterpolator((self.g2, self.g1), values, bounds_error=False, fill_value=None)

    def at(self, x) -> float:
        x = np.asarray(x, float)
        return float(self._interp(self.T)([[x[1], x[0]]])[0])


# The least running cost the seed's fast marching uses, as a fraction of lam + the field's level: far from
# every peak of a field without a base (lam = 0, drift-9) c falls to 1e-10 and below, and scikit-fmm returns
# NaN where the front's speed varies by that much (measured: 42 of 451^2 nodes at the far edge).  No field
# with base >= level / 1000 reaches the floor (the paper's: c >= base = level).
SLOWNESS_FLOOR = 1e-3


def mean_field(field: Field) -> Field:
    """The static field whose peak weights equal the time average of the time-varying ones (0.75 a0; moving
    peaks: a0 at their mean centres, a guess only); a gridded field's mean frame."""
    from dataclasses import replace

    if not field.time_varying:
        return field
    if field.grid is not None:  # a gridded field: the mean of its frames
        from mintex.problem.gridfield import Grid

        g = field.grid
        return replace(field, kind="static", grid=Grid(g.x1, g.x2, g.values.mean(axis=0)))
    if field.moving:
        return replace(field, kind="static", rbf=tuple(replace(r, motion=None) for r in field.rbf))
    return replace(field, kind="static", scale=0.75 * field.scale)


def grid_axes(problem: Problem, n: int, box=None) -> tuple[np.ndarray, np.ndarray]:
    """The n x n grid's axes (g1, g2) on ``box`` (default the workspace box), edges included."""
    (a, b), (c, d) = problem.workspace if box is None else box
    return np.linspace(a, b, n), np.linspace(c, d, n)


def travel_time(problem: Problem, n: int = 301, order: int = 2, field: Field | None = None,
                goal=None, slowness: np.ndarray | None = None, box=None) -> TravelTime:
    """Solve |grad T| = (lam + c)/v from the goal on an n x n grid of ``box`` (default the
    workspace; static field; a time-varying field is replaced by ``field`` or by its time average);
    ``goal`` overrides the problem's goal; ``slowness`` (n, n), indexed [j, i] = (x2, x1), replaces
    (lam + c)/v on the grid (:mod:`mintex.physics.lower_bound` lowers it where the grid's solution is too
    steep)."""
    import skfmm

    goal = np.asarray(problem.goal if goal is None else goal, float)

    f = field if field is not None else mean_field(problem.field)
    g1, g2 = grid_axes(problem, n, box)
    X1, X2 = np.meshgrid(g1, g2)  # (n2, n1)
    dx = (g1[1] - g1[0], g2[1] - g2[0])
    r0 = 1.5 * max(dx)
    r = np.hypot(X1 - goal[0], X2 - goal[1])
    phi = r - r0
    if slowness is None:  # metres per unit cost; the floor keeps it finite where c underflows (lam = 0, no base)
        floor = SLOWNESS_FLOOR * (problem.lam + f.level)
        speed = problem.speed / np.maximum(problem.lam + threat.value(f, X1, X2, 0.0), floor)
        cost_rate = problem.lam + float(threat.value(f, goal[0], goal[1], 0.0))
    else:
        speed = 1.0 / slowness
        cost_rate = float(slowness[phi <= 0].min()) * problem.speed
    T = skfmm.travel_time(phi, speed, dx=(dx[1], dx[0]), order=order)
    T = np.ma.filled(T, 0.0)
    # Inside the disc (and on its rim) T is the straight-line cost to the goal (with a given
    # slowness: at its least value in the disc).
    T = np.where(phi <= 0, r * cost_rate / problem.speed, T + r0 * cost_rate / problem.speed)
    return TravelTime(g1, g2, np.asarray(T, float))


def _bilinear(tt: TravelTime, values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a grid array at points x (..., 2) (clamped to the grid)."""
    g1, g2 = tt.g1, tt.g2
    u = np.clip((x[..., 0] - g1[0]) / (g1[1] - g1[0]), 0.0, g1.size - 1.000001)
    w = np.clip((x[..., 1] - g2[0]) / (g2[1] - g2[0]), 0.0, g2.size - 1.000001)
    i, j = u.astype(int), w.astype(int)
    fu, fw = u - i, w - j
    v = values
    lower = (1 - fu) * v[j, i] + fu * v[j, i + 1]
    upper = (1 - fu) * v[j + 1, i] + fu * v[j + 1, i + 1]
    return (1 - fw) * lower + fw * upper


def trace_paths(tt: TravelTime, workspace, starts, goal, step: float | None = None,
                max_steps: int = 20000) -> np.ndarray:
    """Follow -grad T from every start (M, 2) at once (midpoint rule, step ``step`` or half the
    grid spacing) until it is within two grid spacings of the goal, then add the goal:
    (M, K, 2), start and goal included; a path that arrived early repeats its last point."""
    h = step or 0.5 * tt.spacing
    G2, G1 = np.gradient(tt.T, tt.g2, tt.g1)
    (a, b), (c, d) = workspace
    lo, hi = np.array([a, c]), np.array([b, d])
    goal = np.asarray(goal, float)

    def direction(x):  # (M, 2) -> unit -grad T (towards the goal where the gradient vanishes)
        g = np.stack([_bilinear(tt, G1, x), _bilinear(tt, G2, x)], -1)
        n = np.hypot(g[:, 0], g[:, 1])[:, None]
        to_goal = goal - x
        to_goal = to_goal / np.maximum(np.hypot(to_goal[:, 0], to_goal[:, 1])[:, None], 1e-12)
        return np.where(n < 1e-12, to_goal, -g / np.maximum(n, 1e-300))

    x = np.array(starts, float).reshape(-1, 2)
    pts = [x.copy()]
    done = np.hypot(*(goal - x).T) <= 2.0 * tt.spacing
    for _ in range(max_steps):
        if done.all():
            break
        k = direction(x)
        nxt = np.clip(x + h * direction(np.clip(x + 0.5 * h * k, lo, hi)), lo, hi)
        x = np.where(done[:, None], x, nxt)
        done |= np.hypot(*(goal - x).T) <= 2.0 * tt.spacing
        pts.append(x.copy())
    pts.append(np.broadcast_to(goal, x.shape).copy())
    return np.stack(pts, 1)


def grid_box(tt: TravelTime):
    """The box ((x1 min, max), (x2 min, max)) that the grid of ``tt`` covers."""
    return ((float(tt.g1[0]), float(tt.g1[-1])), (float(tt.g2[0]), float(tt.g2[-1])))


def trace_path(tt: TravelTime, problem: Problem, step: float | None = None, max_steps: int = 20000) -> np.ndarray:
    """Follow -grad T from the start to the goal (midpoint rule) inside the grid's box; (m, 2)
    points, start and goal included."""
    return trace_paths(tt, grid_box(tt), problem.x0[None], problem.xf, step, max_steps)[0]


def resample(paths: np.ndarray, n: int) -> np.ndarray:
    """Paths (M, K, 2) resampled at n points uniform in arc length: (M, n, 2)."""
    seg = np.linalg.norm(np.diff(paths, axis=1), axis=-1)
    s = np.concatenate([np.zeros((paths.shape[0], 1)), np.cumsum(seg, 1)], 1)
    tau = np.linspace(0.0, 1.0, n)
    out = np.empty((paths.shape[0], n, 2))
    for m in range(paths.shape[0]):
        keep = np.concatenate([[True], seg[m] > 1e-12])
        sm = s[m, keep] / max(s[m, -1], 1e-12)
        out[m, :, 0] = np.interp(tau, sm, paths[m, keep, 0])
        out[m, :, 1] = np.interp(tau, sm, paths[m, keep, 1])
    return out


def seed_path(problem: Problem, n: int = 301, order: int = 2, field: Field | None = None):
    """(path (m, 2), estimated cost) of the fast-marching seed for this problem's endpoints, on the
    problem's :func:`mintex.problem.domain.solve_domain` (n nodes across the workspace, the same spacing
    beyond)."""
    from mintex.problem.domain import grid_points, solve_domain

    box = solve_domain(problem)
    tt = travel_time(problem, grid_points(n, problem.workspace, box), order, field, box=box)
    return trace_path(tt, problem), tt.at(problem.start)
