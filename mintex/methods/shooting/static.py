"""psi0, tf shooting on the reduced heading ODE of a static field, and its grid seed.

- :class:`StaticShooting`: candidates from the heading sweep (:mod:`mintex.methods.shooting.heading_sweep`),
  the shooting residual x(tf) - goal with its Jacobian, the graph-seeded multiple shooting, and
  the returned extremal with its co-states;
- :class:`GraphSeed`: Dijkstra on a grid of the workspace, the global guess of the optimal path.

The method is described in docs/shooting.md (``shooting-scipy``, static fields).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mintex.methods.shooting.heading_sweep import Candidates, heading_sweep
from mintex.methods.shooting.multiple import join_arcs, path_nodes, solve_lm
from mintex.methods.shooting.ode import HeadingODE, stacked_paths, static_costates
from mintex.physics.pmp import velocity
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory

if TYPE_CHECKING:
    from mintex.methods.shooting.options import ShootingOptions


class GraphSeed:
    """A cheap global guess of the optimal path: Dijkstra on a 16-connected grid of the workspace (of
    :func:`mintex.problem.domain.solve_domain` without the box constraint; edge weight = length x (lam + c
    at the edge midpoint) / v), built once per field. Its initial direction centres a dense local
    heading fan, which finds the extremals that thread narrow gaps between peaks: there the endpoint
    is so sensitive to psi0 (~1e3 m/rad on the paper field) that a uniform sweep of the whole circle
    steps right over them. Its path also seeds the multiple shooting, and its cost bounds the
    wall-arc search."""

    OFFSETS = [(1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)]

    def __init__(self, problem: Problem, n: int = 81):
        from scipy.sparse import coo_matrix

        from mintex.problem.domain import grid_points, solve_domain

        box = solve_domain(problem)  # the workspace, or a larger domain without the box constraint
        n = grid_points(n, problem.workspace, box)
        (a, b), (c, d) = box
        self.n, self.problem = n, problem
        self.g1, self.g2 = np.linspace(a, b, n), np.linspace(c, d, n)
        self.h = min(self.g1[1] - self.g1[0], self.g2[1] - self.g2[0])
        idx = np.arange(n * n).reshape(n, n)  # [i, j] -> node of (g1[i], g2[j])
        rows, cols, w = [], [], []
        for di, dj in self.OFFSETS:
            i0, i1 = max(0, -di), n - max(0, di)
            j0, j1 = max(0, -dj), n - max(0, dj)
            src = idx[i0:i1, j0:j1]
            dst = idx[i0 + di:i1 + di, j0 + dj:j1 + dj]
            p1 = self.nodes(src.ravel())
            p2 = self.nodes(dst.ravel())
            mid = 0.5 * (p1 + p2)
            cost = (problem.lam + threat.value(problem.field, mid[:, 0], mid[:, 1], 0.0)) * \
                np.linalg.norm(p2 - p1, axis=1) / problem.speed
            rows += [src.ravel(), dst.ravel()]
            cols += [dst.ravel(), src.ravel()]
            w += [cost, cost]
        self.graph = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                                shape=(n * n, n * n)).tocsr()

    def nodes(self, k):
        k = np.asarray(k)
        return np.column_stack([self.g1[k // self.n], self.g2[k % self.n]])

    def nearest(self, x) -> int:
        i = int(np.clip(np.rint((x[0] - self.g1[0]) / (self.g1[1] - self.g1[0])), 0, self.n - 1))
        j = int(np.clip(np.rint((x[1] - self.g2[0]) / (self.g2[1] - self.g2[0])), 0, self.n - 1))
        return i * self.n + j

    def path(self, start, goal) -> np.ndarray:
        """The grid's least-cost polyline from start to goal, (k, 2)."""
        from scipy.sparse.csgraph import dijkstra

        s, g = self.nearest(start), self.nearest(goal)
        _, pred = dijkstra(self.graph, indices=s, return_predecessors=True)
        chain = [g]
        while chain[-1] != s and pred[chain[-1]] >= 0:
            chain.append(int(pred[chain[-1]]))
        pts = self.nodes(np.array(chain[::-1]))
        return np.vstack([np.asarray(start, float), pts[1:-1], np.asarray(goal, float)])

    def heading(self, start, goal, lookahead: float = 3.0) -> float:
        """Initial direction of the grid path: towards its point ``lookahead`` cells along."""
        pts = self.path(start, goal)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        target = np.array([np.interp(min(lookahead * self.h, arc[-1]), arc, pts[:, i]) for i in range(2)])
        return float(np.arctan2(*(target - np.asarray(start, float))[::-1]))


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class StaticShooting:
    """psi0, tf shooting on the reduced heading ODE (static fields): the methods the interior
    search (:func:`mintex.methods.shooting.interior.interior_extremal`) calls, each for one
    endpoint pair ``problem`` of the field the object was built for."""

    def __init__(self, problem: Problem, opt: ShootingOptions):
        self.opt = opt
        self.ode = HeadingODE(problem)  # compiled once per field
        self.graph = GraphSeed(problem, opt.graph_grid) if opt.graph_grid > 1 else None
        self._ms = None  # the last multiple-shooting solution: (x0, xf, z)

    def candidates(self, problem: Problem) -> Candidates:
        o, ode = self.opt, self.ode.at(problem)
        full = heading_sweep(ode, o.headings, o.horizon, 1e-6, o.near, o.max_candidates, depth=o.sweep_depth)
        if self.graph is None or o.fan_rays < 2:
            return full
        centre = self.graph.heading(problem.x0, problem.xf)
        local = heading_sweep(ode, o.fan_rays, o.horizon, 1e-6, o.near, o.max_candidates,
                              depth=o.fan_depth, max_rays=o.fan_max_rays, fan=(centre, o.fan_width))
        k = min(local.psi0.size, max(1, o.max_candidates // 2))  # half the slots to the graph-guided fan
        rest = o.max_candidates - k
        return Candidates(*(np.concatenate([getattr(local, f)[:k], getattr(full, f)[:rest]])
                            for f in ("psi0", "t", "miss")))

    def endpoint(self, problem, z, rtol, h=1e-6):
        """Residuals and Jacobians for z = (psi0, tf) rows; aux = cost J(tf)."""
        n, v = z.shape[0], problem.speed
        tu, inv = np.unique(z[:, 1], return_inverse=True)
        sol = self.ode.at(problem).integrate(np.concatenate([z[:, 0], z[:, 0] + h]), tu[-1], rtol, t_eval=tu)
        if not sol.success or sol.y.shape[1] != tu.size:
            return np.full((n, 2), np.nan), np.full((n, 2, 2), np.nan), np.full(n, np.nan)
        y = sol.y[:, inv].reshape(4, 2 * n, n)
        ar = np.arange(n)
        base, pert = y[:, ar, ar], y[:, n + ar, ar]  # (4, n)
        r = (base[:2] - problem.xf[:, None]).T
        jac = np.empty((n, 2, 2))
        jac[:, :, 0] = ((pert[:2] - base[:2]) / h).T
        jac[:, 0, 1], jac[:, 1, 1] = velocity(v, base[2])
        return r, jac, base[3]

    def start(self, cands: Candidates):
        return np.column_stack([cands.psi0, cands.t])

    def multiple_shooting(self, problem: Problem):
        """Multiple shooting seeded by the grid's least-cost path: ``segments`` arcs of equal
        duration tf/K from nodes (x_j, psi_j); unknowns psi_0, (x_j, psi_j) for j >= 1 and tf;
        conditions: each arc ends on the next node (position and heading) and the last on the
        goal.  Splitting the path tames the sensitivity of x(tf) to psi0 (often 1e3-1e4 m/rad
        on the paper field) that defeats single shooting.  Returns (psi0, tf) or None; the whole
        solution is kept for :meth:`multiple_shooting_extremal`."""
        o, K = self.opt, self.opt.segments
        self._ms = None
        if self.graph is None or K < 2:
            return None
        nodes, heads, length = path_nodes(self.graph, problem, K)
        heads = np.unwrap(heads)
        z0 = np.concatenate([[heads[0]], np.column_stack([nodes[1:], heads[1:]]).ravel(),
                             [length / problem.speed]])
        z = self._ms_solve(problem, z0, o.newton_rtol, o.ms_iter)
        if z is None or z[1] > o.newton_tol:
            return None
        self._ms = (tuple(problem.x0), tuple(problem.xf), z[0])
        return np.array([z[0][0], z[0][-1]])

    def multiple_shooting_extremal(self, problem: Problem, rtol: float, tol: float, n_out: int):
        """The multiple-shooting solution itself as an extremal: solved again at ``rtol`` until every
        node and the goal are met within ``tol``, its K arcs integrated from their nodes and joined
        (heading and position continuous within ``tol``).  Where the single-arc polish of its psi0
        cannot hold the extremal (x(tf) moves metres per 1e-4 rad), this is still the extremal.
        (Trajectory, cost, residual) or None."""
        if self._ms is None or self._ms[:2] != (tuple(problem.x0), tuple(problem.xf)):
            return None
        K, ode = self.opt.segments, self.ode.at(problem)
        z = self._ms_solve(problem, self._ms[2], rtol, self.opt.polish_iter)
        if z is None or z[1] > tol:
            return None
        y0, tf = self._unpack(problem, z[0])
        per = max(2, n_out // K)
        t_arc = np.linspace(0.0, tf / K, per)
        sol = ode.integrate_from(y0, tf / K, rtol, t_eval=t_arc)
        if not sol.success:
            return None
        y = sol.y.reshape(4, K, per)  # (state, arc, time)
        t, states = join_arcs(y, np.array([j * tf / K + t_arc for j in range(K)]), 3)
        x, psi = states[:2].T, states[2]
        return Trajectory(t, x, psi, static_costates(problem, x, psi)), float(states[3, -1]), z[1]

    def _unpack(self, problem: Problem, z):
        K = self.opt.segments
        y0 = np.empty((4, K))
        y0[:2, 0], y0[2, 0] = problem.x0, z[0]
        rest = z[1:-1].reshape(K - 1, 3)
        y0[:2, 1:], y0[2, 1:] = rest[:, :2].T, rest[:, 2]
        y0[3] = 0.0
        return y0, z[-1]

    def _ms_solve(self, problem: Problem, z0, rtol: float, max_nfev: int):
        """Levenberg-Marquardt on the multiple-shooting conditions from z0: (z, max |residual|) or None."""
        K, ode = self.opt.segments, self.ode.at(problem)
        goal = problem.xf

        def unpack(z):
            return self._unpack(problem, z)

        n, h = z0.size, 1e-7

        def resid(y0, end):
            r = [end[:2, :-1] - y0[:2, 1:], _wrap(end[2, :-1] - y0[2, 1:])[None, :]]
            return np.concatenate([np.vstack(r).T.ravel(), end[:2, -1] - goal])

        def evaluate(z):
            """Residual and Jacobian together: the base arcs and one perturbed copy per
            unknown but tf go in one stacked integration; d/dtf of an arc's end is f(end)/K."""
            y0, tf = unpack(z)
            if not tf > 0:
                return np.full(n, 1e3), np.eye(n)
            ys = [y0] + [unpack(z + h * np.eye(n)[l])[0] for l in range(n - 1)]
            sol = ode.integrate_from(np.concatenate(ys, axis=1), tf / K, rtol)
            if not sol.success:
                return np.full(n, 1e3), np.eye(n)
            ends = sol.y[:, -1].reshape(4, n, K)  # (state, copy, arc)
            r = resid(y0, ends[:, 0])
            jac = np.empty((n, n))
            for l in range(n - 1):
                jac[:, l] = (resid(ys[l + 1], ends[:, l + 1]) - r) / h
            dend = ode.rhs(0.0, ends[:, 0].ravel()).reshape(4, K) / K
            jac[:, -1] = resid(y0, ends[:, 0] + dend) - r
            return r, jac

        return solve_lm(evaluate, z0, max_nfev)

    def step_limit(self, z):
        return np.column_stack([np.full(len(z), 0.3), 0.5 * z[:, 1]])

    def same(self, a, b):
        return abs(_wrap(a[0] - b[0])) < 1e-5 and abs(a[1] - b[1]) < 1e-5 * max(1.0, a[1])

    def paths(self, problem, z, rtol, n=201):
        """[(x samples (n, 2), cost)] of the extremals z (one stacked integration)."""
        sol = self.ode.at(problem).integrate(z[:, 0], z[:, 1].max(), rtol, dense=True)
        return stacked_paths(sol, z[:, 1], 4, n)

    def trajectory(self, problem, z, rtol, n_out) -> tuple[Trajectory, float]:
        t = np.linspace(0.0, z[1], n_out)
        sol = self.ode.at(problem).integrate(z[0], z[1], rtol, t_eval=t)
        x, psi, cost = sol.y[:2].T, sol.y[2], float(sol.y[3, -1])
        return Trajectory(sol.t, x, psi, static_costates(problem, x, psi)), cost
