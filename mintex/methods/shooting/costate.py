"""Co-state shooting on the full PMP system, on static and time-varying fields alike.

The unknowns are z = (p1(0), p2(0), tf); x' = v (cos psi, sin psi), p' = -grad c(x, t), J' = lam + c,
psi = atan2(-p2, -p1) is integrated from x(0) = start, and the residual is (x(tf) - goal, H(tf) scaled
to metres) with H = lam + c - v |p|.  :class:`CostateSystem` gives residuals, Jacobians and the
returned path (``pinn-shooting`` polishes its guess on them); :class:`CostateShooting` is
``shooting-scipy``'s method on time-varying fields.

See docs/shooting.md (time-varying fields, ``pinn-shooting``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mintex.methods.shooting.heading_sweep import Candidates, close_approaches
from mintex.methods.shooting.multiple import join_arcs, path_nodes, solve_lm
from mintex.methods.shooting.ode import CostateODE, stacked_paths
from mintex.physics.pmp import costate_hamiltonian, costate_velocity
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory

if TYPE_CHECKING:
    from mintex.methods.shooting.options import ShootingOptions


class CostateSystem:
    """The co-state shooting conditions of one field, for any endpoint pair ``problem`` of it."""

    def __init__(self, problem: Problem):
        self.ode = CostateODE(problem)  # compiled once per field

    def r0(self, problem):
        """|p(0)| of H(0) = 0: (lam + c(x0, 0)) / v."""
        c0 = float(threat.value(problem.field, problem.x0[0], problem.x0[1], 0.0))
        return (problem.lam + c0) / problem.speed

    def _h_scale(self, problem):
        return problem.distance / (problem.speed * self.r0(problem))

    def endpoint(self, problem, z, rtol, h=1e-6):
        """Residuals (n, 3) (x(tf) - goal, H(tf) scaled to metres), Jacobians (n, 3, 3) and costs
        J(tf) (n,) for the rows z = (p1(0), p2(0), tf): forward differences of relative step ``h``
        in p(0), the exact time derivative for tf.  NaN where the integration fails."""
        n, v, f = z.shape[0], problem.speed, problem.field
        p0 = z[:, :2]
        hs = h * np.maximum(np.linalg.norm(p0, axis=1), 1e-3)
        stack = np.concatenate([p0, p0 + np.column_stack([hs, 0 * hs]), p0 + np.column_stack([0 * hs, hs])])
        tf = z[:, 2]
        tu, inv = np.unique(tf, return_inverse=True)
        sol = self.ode.at(problem).integrate(stack, tu[-1], rtol, t_eval=tu)
        if not sol.success or sol.y.shape[1] != tu.size:
            return np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), np.full(n, np.nan)
        y = sol.y[:, inv].reshape(5, 3 * n, n)
        ar = np.arange(n)
        sc = self._h_scale(problem)

        def resid(s):  # (5, n) states at tf -> (n, 3)
            c = threat.value(f, s[0], s[1], tf)
            ham = costate_hamiltonian(problem.lam, v, c, s[2], s[3])
            return np.column_stack([s[0] - problem.xf[0], s[1] - problem.xf[1], sc * ham])

        base = y[:, ar, ar]
        r = resid(base)
        jac = np.empty((n, 3, 3))
        jac[:, :, 0] = (resid(y[:, n + ar, ar]) - r) / hs[:, None]
        jac[:, :, 1] = (resid(y[:, 2 * n + ar, ar]) - r) / hs[:, None]
        jac[:, 0, 2], jac[:, 1, 2] = costate_velocity(v, base[2], base[3])
        jac[:, 2, 2] = sc * threat.time_derivative(f, base[0], base[1], tf)
        return r, jac, base[4]

    def trajectory(self, problem, z, rtol, n_out) -> tuple[Trajectory, float]:
        """The extremal of z = (p1(0), p2(0), tf) at ``n_out`` uniform times, with its co-states, and its cost."""
        t = np.linspace(0.0, z[2], n_out)
        sol = self.ode.at(problem).integrate(z[:2], z[2], rtol, t_eval=t)
        x, p = sol.y[:2].T, sol.y[2:4].T
        return Trajectory(sol.t, x, np.arctan2(-p[:, 1], -p[:, 0]), p), float(sol.y[4, -1])


class CostateShooting(CostateSystem):
    """p(0), tf shooting on the full state/co-state system (time-varying fields): the methods the
    interior search (:func:`mintex.methods.shooting.interior.interior_extremal`) calls; the endpoint
    residuals and the returned trajectory are :class:`CostateSystem`'s."""

    def __init__(self, problem: Problem, opt: ShootingOptions):
        from mintex.methods.shooting.static import GraphSeed

        super().__init__(problem)
        self.opt = opt
        # the grid seed of the multiple shooting: the field's snapshot at t = 0
        self.graph = GraphSeed(problem, opt.graph_grid) if opt.graph_grid > 1 and opt.segments > 1 else None
        self._ms = None  # the last multiple-shooting solution: (x0, xf, z)

    def candidates(self, problem: Problem) -> Candidates:
        o = self.opt
        a = np.linspace(-np.pi, np.pi, o.headings, endpoint=False) + np.arctan2(*(problem.xf - problem.x0)[::-1])
        r0 = self.r0(problem)
        t_end = o.horizon * problem.distance / problem.speed
        tg = np.linspace(0.0, t_end, 600)
        radii = np.array(o.radii, float) * r0
        aa, rr = np.meshgrid(a, radii)  # (R, A)
        p0 = -np.column_stack([(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel()])
        sol = self.ode.at(problem).integrate(p0, t_end, 1e-6, t_eval=tg)
        if not sol.success:
            return Candidates(np.empty(0), np.empty(0), np.empty(0), np.empty(0))
        y = sol.y.reshape(5, len(radii), len(a), -1)
        parts = [close_approaches(sol.t, y[0, i], y[1, i], problem.xf, a, o.near * problem.distance,
                                  o.max_candidates, extra=np.full(len(a), radii[i])) for i in range(len(radii))]
        miss = np.concatenate([c.miss for c in parts])
        order = np.argsort(miss, kind="stable")[:o.max_candidates]
        cat = [np.concatenate([getattr(c, k) for c in parts])[order] for k in ("psi0", "t", "miss", "extra")]
        return Candidates(*cat)

    def start(self, cands: Candidates):
        return np.column_stack([-cands.extra * np.cos(cands.psi0), -cands.extra * np.sin(cands.psi0), cands.t])

    def step_limit(self, z):
        pn = np.linalg.norm(z[:, :2], axis=1)
        return np.column_stack([0.3 * pn, 0.3 * pn, 0.5 * z[:, 2]])

    def same(self, a, b):
        return np.linalg.norm(a[:2] - b[:2]) < 1e-5 * max(1.0, np.linalg.norm(a[:2])) and \
            abs(a[2] - b[2]) < 1e-5 * max(1.0, a[2])

    def paths(self, problem, z, rtol, n=201):
        """[(x samples (n, 2), cost)] of the extremals z (one stacked integration)."""
        sol = self.ode.at(problem).integrate(z[:, :2], z[:, 2].max(), rtol, dense=True)
        return stacked_paths(sol, z[:, 2], 5, n)

    def multiple_shooting(self, problem: Problem):
        """Multiple shooting on the full system, seeded by the grid's least-cost path of the field at
        t = 0: ``segments`` arcs of duration tf/K, arc j from time j tf/K; unknowns p(0), the interior
        nodes (x_j, p_j) and tf; conditions: each arc ends on the next node (position and co-state),
        the last on the goal, and H(tf) = 0.  Nodes start on the path with p = -(lam + c)/v times
        its direction.  Returns (p1(0), p2(0), tf) or None; the solution is kept for
        :meth:`multiple_shooting_extremal`."""
        o, K = self.opt, self.opt.segments
        self._ms = None
        if self.graph is None:
            return None
        nodes, heads, length = path_nodes(self.graph, problem, K)
        tf0 = length / problem.speed
        c = threat.value(problem.field, nodes[:, 0], nodes[:, 1], np.arange(K) * tf0 / K)
        pn = (problem.lam + c) / problem.speed
        p = -np.column_stack([pn * np.cos(heads), pn * np.sin(heads)])
        z0 = np.concatenate([p[0], np.column_stack([nodes[1:], p[1:]]).ravel(), [tf0]])
        z = self._ms_solve(problem, z0, o.newton_rtol, o.ms_iter)
        if z is None or z[1] > o.newton_tol:
            return None
        self._ms = (tuple(problem.x0), tuple(problem.xf), z[0])
        return np.array([z[0][0], z[0][1], z[0][-1]])

    def _unpack(self, problem: Problem, z):
        K = self.opt.segments
        y0 = np.zeros((5, K))
        y0[:2, 0], y0[2:4, 0] = problem.x0, z[:2]
        rest = z[2:-1].reshape(K - 1, 4)
        y0[:4, 1:] = rest.T
        return y0, z[-1]

    def _ms_solve(self, problem: Problem, z0, rtol: float, max_nfev: int):
        """Levenberg-Marquardt on the conditions from z0: (z, max |scaled residual|) or None."""
        K, ode, f, v = self.opt.segments, self.ode.at(problem), problem.field, problem.speed
        sc = self._h_scale(problem)  # H and the co-state jumps in metres
        n = z0.size

        def resid(y0, ends, tf):
            jumps = ends[:4, :-1] - y0[:4, 1:]
            jumps[2:] *= problem.distance / self.r0(problem)
            xe = ends[:, -1]
            ham = costate_hamiltonian(problem.lam, v, threat.value(f, xe[0], xe[1], tf), xe[2], xe[3])
            return np.concatenate([jumps.T.ravel(), xe[:2] - problem.xf, [sc * ham]])

        def arcs(zs):
            """Ends (5, copy, arc) of the arcs of every row of zs, one stacked integration."""
            y0s, t0s, tfs = [], [], []
            for z in zs:
                y0, tf = self._unpack(problem, z)
                y0s.append(y0)
                t0s.append(np.arange(K) * tf / K)
                tfs.append(tf)
            # arcs of different tf have different durations: integrate in units of the arc's duration
            return y0s, np.array(tfs), np.concatenate(t0s)

        def evaluate(z):
            if not z[-1] > 0:
                return np.full(n, 1e3), np.eye(n)
            hs = 1e-7 * np.maximum(np.abs(z), 1e-3)
            zs = [z] + [z + hs[k] * np.eye(n)[k] for k in range(n)]
            y0s, tfs, t0 = arcs(zs)
            ends = self._scaled_arcs(ode, np.concatenate(y0s, axis=1), t0, np.repeat(tfs / K, K), rtol)
            if ends is None:
                return np.full(n, 1e3), np.eye(n)
            ends = ends.reshape(5, n + 1, K)
            r = resid(y0s[0], ends[:, 0], tfs[0])
            jac = np.column_stack([(resid(y0s[k + 1], ends[:, k + 1], tfs[k + 1]) - r) / hs[k] for k in range(n)])
            return r, jac

        return solve_lm(evaluate, z0, max_nfev)

    @staticmethod
    def _scaled_arcs(ode, y0, t0, durations, rtol, t_eval=None):
        """Ends (5, M) of arcs of different durations: integrated in s = t / duration over [0, 1]."""
        from scipy.integrate import solve_ivp

        m = y0.shape[1]
        f, z = ode.f, np.empty((m, 6))

        def rhs(s, y):
            z[:, 0] = t0 + s * durations
            z[:, 1:] = y.reshape(5, m).T
            return (f(z) * durations[:, None]).T.ravel()

        sol = solve_ivp(rhs, (0.0, 1.0), y0.ravel(), method="DOP853", rtol=rtol, atol=rtol, t_eval=t_eval)
        if not sol.success:
            return None
        return sol.y[:, -1].reshape(5, m) if t_eval is None else sol.y.reshape(5, m, -1)

    def multiple_shooting_extremal(self, problem: Problem, rtol: float, tol: float, n_out: int):
        """The multiple-shooting solution itself as an extremal, solved again at ``rtol`` to ``tol`` and
        its K arcs joined (as :meth:`StaticShooting.multiple_shooting_extremal`): (Trajectory, cost,
        residual) or None."""
        if self._ms is None or self._ms[:2] != (tuple(problem.x0), tuple(problem.xf)):
            return None
        K, ode = self.opt.segments, self.ode.at(problem)
        z = self._ms_solve(problem, self._ms[2], rtol, self.opt.polish_iter)
        if z is None or z[1] > tol:
            return None
        y0, tf = self._unpack(problem, z[0])
        per = max(2, n_out // K)
        s = np.linspace(0.0, 1.0, per)
        y = self._scaled_arcs(ode, y0, np.arange(K) * tf / K, np.full(K, tf / K), rtol, t_eval=s)
        if y is None:
            return None
        t, states = join_arcs(y, np.array([(j + s) * tf / K for j in range(K)]), 4)
        x, p = states[:2].T, states[2:4].T
        return Trajectory(t, x, np.unwrap(np.arctan2(-p[:, 1], -p[:, 0])), p), float(states[4, -1]), z[1]
