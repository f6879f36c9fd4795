"""``shooting-scipy``: indirect shooting on the PMP conditions with scipy.

Static fields use the paper's reduced heading ODE (see :mod:`baselines._heading_ode`):
the unknowns are the initial heading psi0 and the final time tf, the residual is
x(tf) - goal.  Time-varying fields use the full state/co-state system: the
unknowns are p(0) and tf, the conditions x(tf) = goal and H(tf) = 0.

One solve:

1. sweep: fan out ``headings`` initial headings (time-varying: times each of
   ``radii`` multiples of the H(0) = 0 co-state norm), integrate to ``horizon``
   straight-line travel times and keep the wavefront crossings of the goal
   (bisected, static) and the close approaches to it;
2. static only: multiple shooting (``segments`` arcs) seeded by a Dijkstra path on a
   grid of the workspace, solved with ``least_squares``; it reaches the extremals
   whose endpoint is too sensitive to psi0 for the sweep;
3. refine all sweep candidates together by damped Newton (finite-difference Jacobian
   columns for the initial unknowns, the exact time derivative for tf);
4. polish the cheapest distinct extremals with ``scipy.optimize.least_squares``
   at tight tolerances (``rtol``) and return the cheapest converged one, with
   its co-states.

Extremals that leave the workspace are dropped (``stay_in_workspace``), because
the box is part of the problem.

State-constrained extremals (static fields, ``boundary_arcs=True``, the default).
Where the cheap ground runs along the edge of the box, the optimum rides a wall: the
box is a first-order state constraint and the control is continuous, so the path is
interior arc -> boundary arc -> interior arc with *tangential* junctions (heading
along the wall where it meets and leaves it), or a chain of such pieces over two
walls (``wall_chain``).  No interior extremal can represent that, so a second search
(:class:`_WallArcs`) runs after the interior one:

5. wall sweep: fans of ``wall_rays`` rays per wall and heading (+-the wall direction)
   started on the wall, plus fans of ``wall_headings`` headings from the start and
   from the goal, all in one stacked integration (``wall_rtol``, rays followed up to
   ``wall_ray_cost`` times the cost cap).  The reduced heading ODE is reversible, so a
   wall ray through the goal is an exit arc, one through the start is (flown
   backwards) an entry arc, one that touches another wall tangentially is a
   wall-to-wall arc, and a start / goal ray that touches a wall is an entry / exit
   arc.  Ray intervals where the wavefront sweeps over the start or the goal, or where
   the closest approach to a wall changes sign, are refined (``wall_depth`` levels,
   each interval split ``wall_split`` ways, ``wall_max_rays`` intervals per level,
   ``wall_quota`` per fan and target), those that cannot be part of a chain cheaper
   than the cap being dropped.  The cap is the cheaper of the best interior extremal
   and the grid's least-cost path (a path in the box) times 1 + ``wall_margin``;
6. the seeds of the cheapest approximate chains (at most ``wall_candidates``) are
   solved as 2 x 2 shooting problems in (s, t) (position along the wall, duration) by
   batched Newton and polished at ``rtol``: x(t) = start or goal, or (distance to
   the other wall, normal heading component) = 0 at t;
7. converged arcs that stay in the box are chained, entry -> wall -> (wall-to-wall
   arc -> wall ->) exit, each boundary arc running forwards along its wall
   (sign (s_leave - s_arrive) >= 0; equal for a touch point) and costing
   int (lam + c)/v ds along it (composite Gauss-Legendre).  Where the start or the
   goal lies on a wall an empty entry / exit arc is added.  The cheapest chain
   competes with the interior extremals; the cheaper one is returned.

The returned wall-riding trajectory has ``n_out`` samples spread over its legs (the
junctions included) with psi along the wall on the boundary arcs.  Its co-states are
p = -(lam + c)/v (cos psi, sin psi) throughout: on the interior arcs that is exact
(H = 0, dH/dpsi = 0), on the boundary arcs it keeps H = 0 and dH/dpsi = 0 but not
p' = -grad c, whose normal part the state constraint's multiplier takes up there.
``info`` records ``n_boundary_extremals`` (chains found), ``boundary_arc`` (whether
the winner rides a wall), ``boundary_walls`` and ``boundary_length`` for such a
winner, and the counts of the wall search (``n_wall_seeds``, ``n_wall_refined``,
``n_wall_arcs``).  Time-varying fields are unaffected.  Run it with::

    python -m mintex.solve problem.json --solver shooting-scipy [--option headings=36]
        [--option boundary_arcs=false] [--option wall_rays=60]
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np

from baselines._heading_ode import (
    BatchFunction,
    Candidates,
    GraphSeed,
    HeadingODE,
    close_approaches,
    compile_costate_rhs,
    heading_sweep,
    static_costates,
)
from mintex import threat
from mintex.problem import Problem
from mintex.solvers import Solver, register
from mintex.trajectory import SolverOutput, Trajectory


@dataclass
class ShootingOptions:
    headings: int = 72  # initial headings of the sweep (5 degree spacing finds every branch on the paper field)
    horizon: float = 3.0  # sweep length in straight-line travel times (detours are rarely 3x longer)
    sweep_depth: int = 8  # bisection levels of the sweep's wavefront crossings
    near: float = 0.35  # close approach = within this fraction of the start-goal distance
    max_candidates: int = 8  # candidates refined per solve, cheapest crossings first
    max_iter: int = 40  # damped Newton steps per candidate
    tol: float = 1e-6  # converged: polished terminal miss [m] (and scaled |H(tf)|) below this
    rtol: float = 1e-10  # integration tolerance of the polish and the returned trajectory
    newton_tol: float = 1e-4  # residual at which the batched Newton hands a candidate to the polish
    newton_rtol: float = 1e-7  # integration tolerance of the batched Newton
    polish: int = 3  # cheapest distinct extremals polished (those within 1% of the best polished)
    polish_iter: int = 20  # least_squares evaluations per polish
    n_out: int = 501  # samples of the returned trajectory
    stay_in_workspace: bool = True  # drop extremals that leave the workspace box
    graph_grid: int = 81  # static: grid of the Dijkstra seed that centres a dense local fan (0 = off)
    fan_rays: int = 0  # rays of a dense local fan around the grid path's heading (0 = off: multiple shooting wins)
    fan_width: float = 0.25  # its half-width [rad]
    segments: int = 4  # static: arcs of the graph-seeded multiple shooting (0 = off)
    ms_iter: int = 60  # least_squares evaluations of the multiple shooting
    fan_depth: int = 16  # bisection levels in that fan (2^-16 of its ray spacing)
    fan_max_rays: int = 32  # new rays per bisection level in that fan
    radii: tuple = (0.7, 1.0, 1.4)  # time-varying: multiples of (lam + c(x0, 0))/v swept for |p(0)|
    boundary_arcs: bool = True  # static: also try extremals that ride a wall of the workspace
    wall_rays: int = 40  # rays per wall and heading of the wall sweep (0.75 m apart on the paper box)
    wall_grid: int = 200  # time samples of the wall sweep
    wall_depth: int = 5  # refinement levels of the wall sweep's crossing / tangency intervals
    wall_split: int = 4  # each refined interval is split into this many (4^5 = 1024 after 5 levels)
    wall_max_rays: int = 48  # intervals refined per level of the wall sweep
    wall_quota: int = 4  # of which at most this many per fan and target (start, goal, each wall)
    wall_headings: int = 48  # headings of the start and goal fans that look for tangential wall arrivals
    wall_candidates: int = 16  # wall-arc seeds refined per solve (those of the cheapest approximate chains)
    wall_margin: float = 0.1  # refine only chains within this fraction of the cheapest (and of the interior best)
    wall_ray_cost: float = 2.0  # rays of the wall sweep are followed up to this times that cost
    wall_rtol: float = 1e-5  # integration tolerance of the wall sweep (Newton refines at newton_rtol)
    wall_chain: int = 2  # most walls ridden by one path (1: one boundary arc; 2: wall -> arc -> wall)

    @staticmethod
    def parse(options: dict) -> ShootingOptions:
        names = {f.name: f for f in fields(ShootingOptions)}
        out = ShootingOptions()
        for key, value in options.items():
            if key not in names:
                raise ValueError(f"unknown option {key!r} (known: {', '.join(names)})")
            default = getattr(out, key)
            if isinstance(default, tuple):
                value = tuple(float(v) for v in (value if isinstance(value, (list, tuple)) else [value]))
            elif isinstance(default, bool):
                value = value if isinstance(value, bool) else str(value).lower() in ("1", "true", "yes")
            else:
                value = type(default)(value)
            setattr(out, key, value)
        return out


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _newton(evaluate, z, max_iter: int, tol: float, step_limit, patience: int = 4, indexed: bool = False):
    """Damped Newton on a batch of square systems.  evaluate(z (N,k)) -> (r (N,k), jac (N,k,k))
    (``indexed``: evaluate(z, rows) and step_limit(z, rows) with the row numbers of z in the batch);
    a candidate whose residual has not halved in ``patience`` steps is abandoned.
    Returns (z, r, converged (N,), steps taken)."""
    n = z.shape[0]
    r = np.full(z.shape, np.nan)
    conv = np.zeros(n, dtype=bool)
    alive = np.ones(n, dtype=bool)
    best = np.full(n, np.inf)
    stale = np.zeros(n, dtype=int)
    iters = 0
    for it in range(max_iter + 1):
        idx = np.nonzero(alive & ~conv)[0]
        if idx.size == 0:
            break
        ri, ji = evaluate(z[idx], idx) if indexed else evaluate(z[idx])
        r[idx] = ri
        ok = np.isfinite(ri).all(axis=1) & np.isfinite(ji).all(axis=(1, 2)) & (z[idx, -1] > 0)
        size = np.where(ok, np.abs(np.nan_to_num(ri, nan=np.inf)).max(axis=1), np.inf)
        improved = size < 0.5 * best[idx]
        stale[idx] = np.where(improved, 0, stale[idx] + 1)
        best[idx] = np.minimum(best[idx], size)
        ok &= stale[idx] < patience
        alive[idx[~ok]] = False
        done = ok & (size < tol)
        conv[idx[done]] = True
        step_idx = ok & ~done
        if it == max_iter or not step_idx.any():
            break
        iters += 1
        sel = idx[step_idx]
        jac, res = ji[step_idx], ri[step_idx]
        dz = np.zeros_like(res)
        good = np.abs(np.linalg.det(jac)) > 1e-300
        if good.any():
            dz[good] = -np.linalg.solve(jac[good], res[good][..., None])[..., 0]
        alive[sel[~good]] = False
        limit = step_limit(z[sel], sel) if indexed else step_limit(z[sel])
        factor = np.minimum(1.0, np.min(limit / np.maximum(np.abs(dz), 1e-300), axis=1))
        z[sel] = z[sel] + factor[:, None] * dz
    return z, r, conv, iters


class _StaticShooting:
    """psi0, tf shooting on the reduced heading ODE."""

    def __init__(self, problem: Problem, opt: ShootingOptions):
        self.problem, self.opt = problem, opt
        self.ode = HeadingODE(problem)
        self.graph = GraphSeed(problem, opt.graph_grid) if opt.graph_grid > 1 else None
        self.walls = _WallArcs(self)

    def candidates(self, problem: Problem) -> Candidates:
        o, ode = self.opt, self.ode
        ode.problem = problem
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
        self.ode.problem = problem
        tu, inv = np.unique(z[:, 1], return_inverse=True)
        sol = self.ode.integrate(np.concatenate([z[:, 0], z[:, 0] + h]), tu[-1], rtol, t_eval=tu)
        if not sol.success or sol.y.shape[1] != tu.size:
            return np.full((n, 2), np.nan), np.full((n, 2, 2), np.nan), np.full(n, np.nan)
        y = sol.y[:, inv].reshape(4, 2 * n, n)
        ar = np.arange(n)
        base, pert = y[:, ar, ar], y[:, n + ar, ar]  # (4, n)
        r = (base[:2] - problem.xf[:, None]).T
        jac = np.empty((n, 2, 2))
        jac[:, :, 0] = ((pert[:2] - base[:2]) / h).T
        jac[:, 0, 1] = v * np.cos(base[2])
        jac[:, 1, 1] = v * np.sin(base[2])
        return r, jac, base[3]

    def start(self, cands: Candidates):
        return np.column_stack([cands.psi0, cands.t])

    def multiple_shooting(self, problem: Problem):
        """Multiple shooting seeded by the grid's least-cost path: ``segments`` arcs of equal
        duration tf/K from nodes (x_j, psi_j); unknowns psi_0, (x_j, psi_j) for j >= 1 and tf;
        conditions: each arc ends on the next node (position and heading) and the last on the
        goal.  Splitting the path tames the sensitivity of x(tf) to psi0 (often 1e3-1e4 m/rad
        on the paper field) that defeats single shooting.  Returns (psi0, tf) or None."""
        from scipy.optimize import least_squares

        o, K = self.opt, self.opt.segments
        if self.graph is None or K < 2:
            return None
        self.ode.problem = problem
        path = self.graph.path(problem.x0, problem.xf)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        s = np.linspace(0.0, arc[-1], 4 * K + 1)
        pts = np.column_stack([np.interp(s, arc, path[:, i]) for i in range(2)])
        head = np.arctan2(*np.gradient(pts, axis=0).T[::-1])
        nodes, heads = pts[::4][:K], np.unwrap(head[::4][:K])
        z0 = np.concatenate([[heads[0]], np.column_stack([nodes[1:], heads[1:]]).ravel(),
                             [arc[-1] / problem.speed]])
        x0, goal = problem.x0, problem.xf

        def unpack(z):
            y0 = np.empty((4, K))
            y0[:2, 0], y0[2, 0] = x0, z[0]
            rest = z[1:-1].reshape(K - 1, 3)
            y0[:2, 1:], y0[2, 1:] = rest[:, :2].T, rest[:, 2]
            y0[3] = 0.0
            return y0, z[-1]

        n, h = z0.size, 1e-7

        def resid(y0, end):
            r = [end[:2, :-1] - y0[:2, 1:], _wrap(end[2, :-1] - y0[2, 1:])[None, :]]
            return np.concatenate([np.vstack(r).T.ravel(), end[:2, -1] - goal])

        cache: dict = {}

        def evaluate(z):
            """Residual and Jacobian together: the base arcs and one perturbed copy per
            unknown but tf go in one stacked integration; d/dtf of an arc's end is f(end)/K."""
            key = tuple(z)
            if key in cache:
                return cache[key]
            y0, tf = unpack(z)
            if not tf > 0:
                return np.full(n, 1e3), np.eye(n)
            ys = [y0] + [unpack(z + h * np.eye(n)[l])[0] for l in range(n - 1)]
            sol = self.ode.integrate_from(np.concatenate(ys, axis=1), tf / K, o.newton_rtol)
            if not sol.success:
                return np.full(n, 1e3), np.eye(n)
            ends = sol.y[:, -1].reshape(4, n, K)  # (state, copy, arc)
            r = resid(y0, ends[:, 0])
            jac = np.empty((n, n))
            for l in range(n - 1):
                jac[:, l] = (resid(ys[l + 1], ends[:, l + 1]) - r) / h
            dend = self.ode.rhs(0.0, ends[:, 0].ravel()).reshape(4, K) / K
            jac[:, -1] = resid(y0, ends[:, 0] + dend) - r
            cache.clear()
            cache[key] = (r, jac)
            return r, jac

        try:
            ls = least_squares(lambda z: evaluate(z)[0], z0, jac=lambda z: evaluate(z)[1], method="lm",
                               max_nfev=o.ms_iter, xtol=1e-12, ftol=1e-12)
        except Exception:  # noqa: BLE001 - a failed seed is just no candidate
            return None
        if not np.all(np.isfinite(ls.fun)) or np.abs(ls.fun).max() > o.newton_tol:
            return None
        return np.array([ls.x[0], ls.x[-1]])

    def step_limit(self, z):
        return np.column_stack([np.full(len(z), 0.3), 0.5 * z[:, 1]])

    def same(self, a, b):
        return abs(_wrap(a[0] - b[0])) < 1e-5 and abs(a[1] - b[1]) < 1e-5 * max(1.0, a[1])

    def paths(self, problem, z, rtol, n=201):
        """[(x samples (n, 2), cost)] of the extremals z (one stacked integration)."""
        self.ode.problem = problem
        sol = self.ode.integrate(z[:, 0], z[:, 1].max(), rtol, dense=True)
        k = len(z)
        out = []
        for j, tf in enumerate(z[:, 1]):
            y = sol.sol(np.linspace(0.0, tf, n)).reshape(4, k, n)[:, j]
            out.append((y[:2].T, float(y[3, -1])))
        return out

    def trajectory(self, problem, z, rtol, n_out) -> tuple[Trajectory, float]:
        t = np.linspace(0.0, z[1], n_out)
        self.ode.problem = problem
        sol = self.ode.integrate(z[0], z[1], rtol, t_eval=t)
        x, psi, cost = sol.y[:2].T, sol.y[2], float(sol.y[3, -1])
        return Trajectory(sol.t, x, psi, static_costates(problem, x, psi)), cost


_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
WALL_NAMES = ("bottom", "top", "left", "right")


@dataclass
class _WallArc:
    """A converged interior arc that leaves a wall tangentially.

    It is integrated forward from the wall point P(s) of fan ``fan`` (wall ``fan // 2``, heading
    +e of that wall for an even fan, -e for an odd one) for ``t`` seconds and ends on ``target``:
    0 = the start (an entry arc, flown backwards), 1 = the goal (an exit arc), 2 + w = a tangential
    arrival on wall w (a wall-to-wall arc) at position ``s2`` along it, heading ``sign2`` times its e."""

    fan: int
    target: int
    s: float
    t: float
    cost: float
    s2: float = float("nan")
    sign2: int = 0
    orig: _WallArc | None = None  # a reversed wall-to-wall arc: the arc it is, flown backwards
    residual: float = 0.0  # of its polished shooting conditions


@dataclass
class _WallPath:
    """start -> entry arc -> (boundary arc -> wall-to-wall arc ->)* boundary arc -> exit arc -> goal.

    ``legs``: ("entry" | "arc" | "exit", _WallArc) and ("wall", wall, sign, s_from, s_to, cost)."""

    legs: list
    cost: float

    @property
    def walls(self) -> list[str]:
        return [WALL_NAMES[leg[1]] for leg in self.legs if leg[0] == "wall"]

    @property
    def length(self) -> float:
        return float(sum(abs(leg[4] - leg[3]) for leg in self.legs if leg[0] == "wall"))


class _WallArcs:
    """State-constrained extremals of a static field: interior arcs joined by boundary arcs.

    The workspace box is a first-order state constraint with a continuous control, so every
    junction is tangential: the path meets a wall with its heading along the wall, rides it, and
    leaves it with its heading along it.  The reduced heading ODE is reversible (x(-t) with heading
    psi + pi solves it too), so every interior arc of such a path is a forward integration from a
    wall point P(s) = origin + s e with heading +-e (a *fan* per wall and heading):

    - one that reaches the goal is an exit arc of the riding direction of its heading;
    - one that reaches the start is, flown backwards, an entry arc of the opposite direction;
    - one that touches another wall tangentially is a wall-to-wall arc (and so is its reverse);

    and a ray from the start (goal) that touches a wall tangentially is an entry (exit) arc.

    :meth:`sweep` integrates all ten fans in one stacked integration (in chunks, dropping rays
    that have grown too dear), finds the ray intervals where the wavefront sweeps over the start
    or the goal and where the closest approach to another wall changes from staying inside to
    crossing it, and refines them where the endpoint is sensitive to s; :meth:`select` keeps the
    seeds of the cheapest approximate chains (:meth:`through`, a dynamic programme over the
    riding states), :meth:`refine` solves each arc's 2 x 2 shooting problem in (s, t) by batched
    Newton (x(t) = start/goal, or distance to the other wall and normal heading component = 0)
    and polishes it, and :meth:`paths` chains the converged arcs, with forward boundary arcs
    between them (cost int (lam + c)/v ds along the wall, Gauss-Legendre), into complete paths
    (up to ``wall_chain`` walls)."""

    def __init__(self, shooting: _StaticShooting):
        self.sh = shooting

    # -- geometry ----------------------------------------------------------------------------
    @staticmethod
    def geometry(problem):
        """origin, along-wall unit e, inward normal, s range of the walls bottom, top, left, right."""
        (a, b), (c, d) = problem.workspace
        org = np.array([[0.0, c], [0.0, d], [a, 0.0], [b, 0.0]])
        e = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
        inward = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])
        span = np.array([[a, b], [a, b], [c, d], [c, d]])
        return org, e, inward, span

    @staticmethod
    def fan_wall_sign(fan):
        fan = np.asarray(fan)
        return fan // 2, 1 - 2 * (fan % 2)

    @staticmethod
    def fan_of(wall, sign):
        return int(2 * wall + (0 if sign > 0 else 1))

    def heading(self, problem, fan):
        _, e, _, _ = self.geometry(problem)
        w, sg = self.fan_wall_sign(fan)
        return np.arctan2(sg * e[w, 1], sg * e[w, 0])

    def point(self, problem, fan, s):
        org, e, _, _ = self.geometry(problem)
        w, _ = self.fan_wall_sign(fan)
        return org[w] + np.asarray(s, float)[..., None] * e[w]

    @staticmethod
    def inside(problem, x1, x2, eps=1e-6):
        (a, b), (c, d) = problem.workspace
        with np.errstate(invalid="ignore"):
            return (x1 >= a - eps) & (x1 <= b + eps) & (x2 >= c - eps) & (x2 <= d + eps)

    def start_states(self, problem, fan, s):
        """Initial states (4, M) of rays (fan, s): a wall fan (0-7) starts at P(s) with the fan's
        heading, the start fan (8) and the goal fan (9) at the start / goal with heading s."""
        fan, s = np.asarray(fan), np.asarray(s, float)
        y0 = np.zeros((4, s.size))
        wall = fan < 8
        if wall.any():
            p = self.point(problem, fan[wall], s[wall])
            y0[0, wall], y0[1, wall], y0[2, wall] = p[:, 0], p[:, 1], self.heading(problem, fan[wall])
        for f, pt in ((8, problem.x0), (9, problem.xf)):
            at = fan == f
            y0[0, at], y0[1, at], y0[2, at] = pt[0], pt[1], s[at]
        return y0

    def wall_cost(self, problem, wall, s0, s1, panel=0.1):
        """int (lam + c(P(s)))/v ds between s0 and s1 on ``wall`` (composite 8-point Gauss-Legendre)."""
        lo, hi = min(s0, s1), max(s0, s1)
        if hi <= lo:
            return 0.0
        org, e, _, _ = self.geometry(problem)
        n = max(2, int(np.ceil((hi - lo) / panel)))
        edges = np.linspace(lo, hi, n + 1)
        half = 0.5 * (edges[1:] - edges[:-1])
        sq = ((edges[:-1] + half)[:, None] + half[:, None] * _GL_X[None, :]).ravel()
        wq = (half[:, None] * _GL_W[None, :]).ravel()
        p = org[wall] + sq[:, None] * e[wall]
        c = threat.value(problem.field, p[:, 0], p[:, 1], 0.0)
        return float(np.sum(wq * (problem.lam + c)) / problem.speed)

    def wall_table(self, problem, n=600):
        """s (4, n+1) and the wall cost F (4, n+1) from the low end of each wall to s."""
        org, e, _, span = self.geometry(problem)
        s = np.linspace(span[:, 0], span[:, 1], n + 1).T
        half = 0.5 * np.diff(s, axis=1)
        sq = (s[:, :-1] + half)[..., None] + half[..., None] * _GL_X
        p = org[:, None, None, :] + sq[..., None] * e[:, None, None, :]
        c = threat.value(problem.field, p[..., 0], p[..., 1], 0.0)
        seg = (half[..., None] * _GL_W * (problem.lam + c)).sum(axis=-1) / problem.speed
        return s, np.concatenate([np.zeros((4, 1)), np.cumsum(seg, axis=1)], axis=1)

    def graph_cost(self, problem) -> float:
        """Cost of the grid's least-cost polyline (:class:`GraphSeed`, 3-point Gauss-Legendre per
        segment): a path in the box, so an upper bound of the optimum up to quadrature error
        (inf without a grid)."""
        graph = self.sh.graph
        if graph is None:
            return np.inf
        pts = graph.path(problem.x0, problem.xf)
        xg, wg = np.polynomial.legendre.leggauss(3)
        a, b = pts[:-1], pts[1:]
        q = 0.5 * (a + b)[:, None, :] + 0.5 * (b - a)[:, None, :] * xg[None, :, None]
        c = threat.value(problem.field, q[..., 0], q[..., 1], 0.0)
        seg = np.linalg.norm(b - a, axis=1)
        return float(np.sum(0.5 * seg[:, None] * wg[None, :] * (problem.lam + c)) / problem.speed)

    # -- sweep -------------------------------------------------------------------------------
    def rays(self, problem, fan, s, tg, jmax, rtol=1e-6, chunks=4):
        """Rays from the wall points (fan, s), sampled at tg: y (4, M, G), NaN after the first
        sample past J > jmax, and inbox (M, G), True up to the first sample outside the box (that
        one included).  The rays go on outside the box, so that the wavefront stays continuous
        across the rays that only just leave it.  Integrated in ``chunks`` pieces; a ray that is
        done is not carried into the next piece."""
        ode = self.sh.ode
        ode.problem = problem
        m, g = len(s), len(tg)
        y = np.full((4, m, g), np.nan)
        y[:, :, 0] = self.start_states(problem, fan, s)
        live, k0 = np.arange(m), 0
        for part in np.array_split(np.arange(1, g), chunks):
            if live.size == 0 or part.size == 0:
                break
            t0 = tg[k0]
            sol = ode.integrate_from(y[:, live, k0], tg[part[-1]] - t0, rtol, t_eval=tg[part] - t0)
            if not sol.success or sol.y.shape[1] != part.size:
                break
            y[:, live[:, None], part[None, :]] = sol.y.reshape(4, live.size, part.size)
            live, k0 = live[(y[3, live][:, part] <= jmax).all(axis=1)], part[-1]

        def prefix(ok):
            alive = np.cumprod(ok, axis=1).astype(bool)
            alive[:, 1:] |= alive[:, :-1]
            return alive

        with np.errstate(invalid="ignore"):
            y[:, ~prefix(y[3] <= jmax)] = np.nan
        return y, prefix(self.inside(problem, y[0], y[1]))

    def features(self, problem, fan, y, inbox, near):
        """Closest approach of each ray to each wall while in the box: (4 walls, M) arrays g (the
        least distance to the wall, < 0 at the sample just past it when the ray leaves the box
        through it; NaN where never closer than ``near``, and for the ray's own wall) and the
        sample index k of it.  A tangential arrival lies where g changes sign between two rays."""
        org, _, inward, _ = self.geometry(problem)
        w_own, _ = self.fan_wall_sign(fan)
        m = y.shape[1]
        gs, ks = np.full((4, m), np.nan), np.zeros((4, m), dtype=int)
        for w in range(4):
            dn = (y[0] - org[w, 0]) * inward[w, 0] + (y[1] - org[w, 1]) * inward[w, 1]
            dn = np.where(inbox & np.isfinite(dn), dn, np.inf)
            k = np.argmin(dn, axis=1)
            g = dn[np.arange(m), k]
            ks[w] = k
            gs[w] = np.where((g < near) & (w_own != w), g, np.nan)
        return gs, ks

    def events(self, problem, pairs, stop, wide, near):
        """Events between the neighbouring rays of each (lo, hi) in ``pairs`` (ray dicts of fan, s,
        y (4, G), g, k): per pair a list of (target, s, t, J, resolved, k, s2, sign2) with target
        0 = start, 1 = goal, 2 + w = wall w (s2, sign2: approximate arrival on that wall).

        Start / goal: the wavefront segment between the rays sweeps over the point (where the rays
        are more than ``wide`` apart any crossing of their line counts: bisection sorts out false
        alarms), or, failing that, the loop ray lo - segment - ray hi - wall winds around it (the
        wavefront between far-apart rays is curved) or the far-apart rays pass on opposite sides
        of it, within ``near``: an unresolved event.  Wall: one ray's closest approach to the wall
        stays inside, the other's crosses it.  An event is resolved once the rays are within
        ``stop`` of each other there."""
        tg = self.tg
        out: list[list] = [[] for _ in pairs]
        if not pairs:
            return out
        ya = np.stack([lo["y"] for lo, _ in pairs])  # (B, 4, G)
        yb = np.stack([hi["y"] for _, hi in pairs])
        inb = np.stack([lo["in"] for lo, _ in pairs]) | np.stack([hi["in"] for _, hi in pairs])  # one in the box
        sa = np.array([lo["s"] for lo, _ in pairs])
        sb = np.array([hi["s"] for _, hi in pairs])
        ar = np.arange(len(pairs))
        ex, ey = yb[:, 0] - ya[:, 0], yb[:, 1] - ya[:, 1]
        ee = ex * ex + ey * ey
        wall_fan = np.array([lo["fan"] < 8 for lo, _ in pairs])  # the start / goal fans: walls only
        for target, pt in ((0, problem.x0), (1, problem.xf)):
            wx, wy = pt[0] - ya[:, 0], pt[1] - ya[:, 1]
            side = ex * wy - ey * wx
            along = (ex * wx + ey * wy) / np.maximum(ee, 1e-300)
            with np.errstate(invalid="ignore"):
                near_seg = ((along > -0.25) & (along < 1.25)) | (ee > wide * wide)
                hit = (side[:, :-1] * side[:, 1:] <= 0) & (near_seg[:, :-1] | near_seg[:, 1:]) & inb[:, 1:] \
                    & wall_fan[:, None]
            for i, k in zip(*np.nonzero(hit)):
                q = side[i, k] / (side[i, k] - side[i, k + 1]) if side[i, k] != side[i, k + 1] else 0.0
                al = float(np.clip((1 - q) * along[i, k] + q * along[i, k + 1], 0.0, 1.0))
                cost = (1 - al) * ya[i, 3, k] + al * yb[i, 3, k]
                out[i].append((target, sa[i] + al * (sb[i] - sa[i]), tg[k] + q * (tg[k + 1] - tg[k]),
                               float(cost), bool(np.sqrt(ee[i, k]) <= stop), k + 1, np.nan, 0))
            # winding test where the segment test found nothing
            quiet = ~hit.any(axis=1) & wall_fan
            if quiet.any():
                qa, qb = ya[quiet], yb[quiet]
                pa = np.unwrap(np.arctan2(qa[:, 1] - pt[1], qa[:, 0] - pt[0]), axis=1)
                pb = np.unwrap(np.arctan2(qb[:, 1] - pt[1], qb[:, 0] - pt[0]), axis=1)
                seg = np.angle(np.exp(1j * (pb - pa)))
                wind = (pa - pa[:, :1]) + seg - (pb - pb[:, :1]) - seg[:, :1]
                # or the two far-apart rays pass on opposite sides of the point, near it
                gap = np.hypot(*(pt[:, None, None] - 0.5 * (qa[:, :2] + qb[:, :2]).transpose(1, 0, 2)))
                with np.errstate(invalid="ignore"):
                    enc = ((np.abs(wind) > np.pi) | ((np.abs(seg) > 0.5 * np.pi) & (ee[quiet] > wide * wide)
                                                     & (gap < near))) & inb[quiet]
                for j in np.flatnonzero(enc.any(axis=1)):
                    i = ar[quiet][j]
                    k = int(np.argmax(enc[j]))
                    cost = min(ya[i, 3, k], yb[i, 3, k])
                    out[i].append((target, 0.5 * (sa[i] + sb[i]), tg[k], float(cost), False, k, np.nan, 0))
        org, e_w, _, _ = self.geometry(problem)
        ga = np.stack([lo["g"] for lo, _ in pairs])  # (B, 4)
        gb = np.stack([hi["g"] for _, hi in pairs])
        ka = np.stack([lo["k"] for lo, _ in pairs])
        kb = np.stack([hi["k"] for _, hi in pairs])
        with np.errstate(invalid="ignore"):
            flip = np.isfinite(ga) & np.isfinite(gb) & (ga * gb <= 0)
        for i, w in zip(*np.nonzero(flip)):
            g0, g1, k0, k1 = ga[i, w], gb[i, w], ka[i, w], kb[i, w]
            q = g0 / (g0 - g1) if g0 != g1 else 0.5
            xa, xb = ya[i, :2, k0], yb[i, :2, k1]
            near_ray, kn = (ya[i], k0) if abs(g0) <= abs(g1) else (yb[i], k1)  # the closer to tangency
            head = float(e_w[w] @ np.array([np.cos(near_ray[2, kn]), np.sin(near_ray[2, kn])]))
            if abs(head) < 0.1:
                continue  # (nearly) square to the wall: no tangential arrival nearby
            cost = (1 - q) * ya[i, 3, k0] + q * yb[i, 3, k1]
            s2 = float(e_w[w] @ (near_ray[:2, kn] - org[w]))
            out[i].append((2 + w, sa[i] + q * (sb[i] - sa[i]), (1 - q) * tg[k0] + q * tg[k1], float(cost),
                           bool(np.hypot(*(xa - xb)) <= stop), max(k0, k1), s2, int(np.sign(head))))
        return out

    def sweep(self, problem, jmax):
        """Seeds [(fan, target, s, t, approximate J, s2, sign2)] of the wall arcs of the chains
        costing at most jmax (s2, sign2: approximate arrival of a wall-to-wall arc).  The rays
        themselves are followed up to wall_ray_cost x jmax: their neighbours in a sensitive
        stretch of a fan can cost far more than the extremal between them."""
        o = self.sh.opt
        n = o.wall_rays
        _, _, inward, span = self.geometry(problem)
        dist = problem.distance
        stop, near, wide = 0.03 * dist, 0.35 * dist, 0.2 * dist
        t_end = o.horizon * dist / problem.speed
        self.tg = tg = np.linspace(0.0, t_end, o.wall_grid)
        self.table = self.wall_table(problem)
        fans = np.repeat(np.arange(8), n)
        w, sg = self.fan_wall_sign(fans)
        s = span[w, 0] + (np.tile(np.arange(n), 8) + 0.5) / n * (span[w, 1] - span[w, 0])
        y0 = self.start_states(problem, fans, s)
        dpsi = self.sh.ode.rhs(0.0, y0.ravel()).reshape(4, -1)[2]
        perp = np.column_stack([-np.sin(y0[2]), np.cos(y0[2])])
        turn_in = dpsi * (perp * inward[w]).sum(axis=1) > -1e-12  # the others leave the box at once
        nh = o.wall_headings  # the start and the goal fans: headings around the circle (first one repeated)
        if nh >= 3:
            heads = np.arctan2(*(problem.xf - problem.x0)[::-1]) + 2 * np.pi * np.arange(nh + 1) / nh
            fans = np.concatenate([fans, np.full(nh + 1, 8), np.full(nh + 1, 9)])
            s = np.concatenate([s, heads, heads + np.pi])
            turn_in = np.concatenate([turn_in, np.ones(2 * nh + 2, dtype=bool)])
        idx = np.flatnonzero(turn_in)
        if idx.size == 0:
            return []
        jray = o.wall_ray_cost * jmax
        y, inbox = self.rays(problem, fans[idx], s[idx], tg, jray, o.wall_rtol)
        gs, ks = self.features(problem, fans[idx], y, inbox, near)
        rays: list = [None] * fans.size
        for j, i in enumerate(idx):
            rays[i] = {"fan": int(fans[i]), "s": float(s[i]), "y": y[:, j], "in": inbox[j], "g": gs[:, j],
                       "k": ks[:, j]}
        intervals = [(rays[i], rays[i + 1]) for i in range(fans.size - 1)
                     if fans[i] == fans[i + 1] and rays[i] is not None and rays[i + 1] is not None]
        seeds = []
        for level in range(o.wall_depth + 1):
            pending = []
            last = level == o.wall_depth
            for (lo, hi), evs in zip(intervals, self.events(problem, intervals, stop, wide, near)):
                # resolved events are seeds; so are the unresolved ones after the last level (their
                # interval is then wall_split^-wall_depth of the ray spacing: Newton may still get them)
                seeds += [(lo["fan"], *ev[:4], *ev[6:]) for ev in evs if ev[4] or (last and level > 0)]
                for ev in evs:
                    if not ev[4]:
                        pending.append((ev[3], (lo["fan"], ev[0]), lo, hi, ev[5], ev[1], ev[6], ev[7]))
            if not pending or last:
                break
            pending = self.rank_pending(problem, seeds, pending, jmax)
            if not pending:
                break
            chosen, per, seen = [], {}, set()
            for p_ in pending:  # most promising first, at most wall_quota intervals per fan and target
                key = (id(p_[2]), id(p_[3]))
                if per.get(p_[1], 0) >= o.wall_quota or key in seen:
                    continue
                per[p_[1]] = per.get(p_[1], 0) + 1
                seen.add(key)
                chosen.append(p_)
                if len(chosen) >= o.wall_max_rays:
                    break
            k_need = min(len(tg), max(int(1.2 * p_[4]) + 8 for p_ in chosen))
            split = max(2, o.wall_split)  # each interval into this many
            frac = np.arange(1, split) / split
            fan_m = np.repeat([p_[2]["fan"] for p_ in chosen], split - 1)
            s_m = np.concatenate([p_[2]["s"] + frac * (p_[3]["s"] - p_[2]["s"]) for p_ in chosen])
            ym = np.full((4, fan_m.size, len(tg)), np.nan)  # NaN past k_need: no event there
            inm = np.zeros((fan_m.size, len(tg)), dtype=bool)
            ym[:, :, :k_need], inm[:, :k_need] = self.rays(problem, fan_m, s_m, tg[:k_need], jray, o.wall_rtol, 1)
            gm, km = self.features(problem, fan_m, ym, inm, near)
            intervals = []
            for j, (_c, _key, lo, hi, *_rest) in enumerate(chosen):
                chain = [lo] + [{"fan": int(fan_m[i]), "s": float(s_m[i]), "y": ym[:, i], "in": inm[i],
                                 "g": gm[:, i], "k": km[:, i]}
                                for i in range(j * (split - 1), (j + 1) * (split - 1))] + [hi]
                intervals += list(zip(chain[:-1], chain[1:]))
        # close approaches of the initial rays to the start and the goal, closer than their neighbours'
        from scipy.ndimage import minimum_filter1d

        full = np.full((2, fans.size, len(tg)), np.inf)
        full[:, idx] = np.where(np.isfinite(y[:2]) & inbox, y[:2], np.inf)
        full = full[:, :8 * n]
        for target, pt in ((0, problem.x0), (1, problem.xf)):
            d = np.hypot(full[0] - pt[0], full[1] - pt[1]).reshape(8, n, -1)
            d = np.where(np.isfinite(d), d, np.inf)
            win = minimum_filter1d(d, size=2 * max(2, len(tg) // 20) + 1, axis=2, mode="nearest")
            inf = np.full((8, 1, len(tg)), np.inf)
            nb = np.minimum(np.concatenate([win[:, 1:], inf], axis=1), np.concatenate([inf, win[:, :-1]], axis=1))
            loc = (d[..., 1:-1] <= d[..., :-2]) & (d[..., 1:-1] < d[..., 2:]) & (d[..., 1:-1] < 0.1 * dist) \
                & (d[..., 1:-1] <= nb[..., 1:-1])
            where = {int(i): j for j, i in enumerate(idx)}
            for f_, i_, k in zip(*np.nonzero(loc)):
                j = where[int(f_ * n + i_)]
                seeds.append((int(fans[idx[j]]), target, float(s[idx[j]]), tg[k + 1], float(y[3, j, k + 1]),
                              np.nan, 0))
        return seeds

    def wall_forms(self, fan, target, s, s2, sign2):
        """The wall arcs [(fan, target, s, s2, sign2)] that an arc of the sweep stands for.  A start /
        goal fan arc (fan 8 / 9, tangential arrival on wall target - 2 at s2 heading sign2 e) is the
        entry / exit arc it is flown backwards (none without an arrival); a wall-to-wall arc is
        itself and its reverse (the heading ODE is reversible); an entry or exit arc is itself."""
        if fan < 8:
            if target < 2:
                return [(fan, target, s, s2, sign2)]
            if sign2 == 0 or not np.isfinite(s2):
                return []
            w, sg = self.fan_wall_sign(fan)
            return [(fan, target, s, s2, sign2), (self.fan_of(target - 2, -sign2), 2 + int(w), s2, s, -int(sg))]
        if sign2 == 0 or not np.isfinite(s2):
            return []
        return [(self.fan_of(target - 2, -sign2), 0 if fan == 8 else 1, s2, np.nan, 0)]

    def rank_pending(self, problem, seeds, pending, cap):
        """The unresolved events that can take part in a chain (with the resolved seeds and the
        other unresolved events) no dearer than ``cap``, most promising first.  An unresolved
        event is only known to within its interval, and for the cut its cost is counted at the
        lower bound (lam + min c) t (between far-apart rays the interpolated cost means little);
        the order is that of the cheapest chain with the events' interpolated costs."""
        floor = problem.lam + problem.field.lower_bound()
        items = []
        for q in seeds:
            items += [(*f, q[4], None, 0.0) for f in self.wall_forms(q[0], q[1], q[2], q[5], q[6])]
        n_seeds = len(items)
        _, _, _, span = self.geometry(problem)
        size = float(np.max(span[:, 1] - span[:, 0]))
        low = []  # the lower-bound costs of the unresolved items
        for j, p_ in enumerate(pending):
            (fan, target), cost = p_[1], p_[0]
            if target < 2:
                forms = [(*f, cost, j, abs(p_[3]["s"] - p_[2]["s"]))
                         for f in self.wall_forms(fan, target, p_[5], p_[6], p_[7])]
            else:  # where and which way an unresolved tangency arrives is a guess: any place, either way
                s2 = p_[6] if np.isfinite(p_[6]) else 0.0
                forms = [(*f, cost, j, size) for sign2 in (1, -1)
                         for f in self.wall_forms(fan, target, p_[5], s2, sign2)]
            items += forms
            low += [min(cost, floor * self.tg[min(p_[4], len(self.tg) - 1)])] * len(forms)
        lows = items[:n_seeds] + [it[:5] + (c,) + it[6:] for it, c in zip(items[n_seeds:], low)]
        cut = self.through(problem, lows, cap)
        order = self.through(problem, items, np.inf)
        rank: dict = {}
        for i in range(n_seeds, len(items)):
            if cut[i] <= cap:
                j = items[i][6]
                rank[j] = min(rank.get(j, np.inf), order[i])
        return [pending[j] for j in sorted(rank, key=lambda j_: (rank[j_], pending[j_][0]))]

    def through(self, problem, items, cap):
        """The cheapest approximate chain cost through each item (fan, target, s, s2, sign2, cost,
        ref[, width]) in wall form, inf where none is below ``cap``: a dynamic programme over the
        eight riding states (wall, direction), up to wall_chain walls.  A boundary arc between an
        arrival at s_a and a departure at s_d of one state costs F(s_d) - F(s_a) (the wall table)
        and needs sign (s_d - s_a) >= -(slack + the widths: how far the items may be off)."""
        n = len(items)
        best = np.full(n, np.inf)
        if n == 0:
            return best
        s_tab, F = self.table
        _, _, _, span = self.geometry(problem)
        slack = float(np.max(span[:, 1] - span[:, 0])) / self.sh.opt.wall_rays
        fan = np.array([it[0] for it in items], dtype=int)
        tgt = np.array([it[1] for it in items], dtype=int)
        pos = np.array([it[2] for it in items], dtype=float)
        pos2 = np.array([it[3] for it in items], dtype=float)
        sign2 = np.array([it[4] for it in items], dtype=int)
        cost = np.array([it[5] for it in items], dtype=float)
        width = np.array([it[7] if len(it) > 7 else 0.0 for it in items], dtype=float)
        ent, ext, mid = np.flatnonzero(tgt == 0), np.flatnonzero(tgt == 1), np.flatnonzero(tgt >= 2)
        # arrivals: entries (on the opposite riding state of their fan) and wall-to-wall arrivals
        arr = np.concatenate([ent, mid])
        a_state = np.concatenate([fan[ent] ^ 1, 2 * (tgt[mid] - 2) + (sign2[mid] < 0)])
        a_pos = np.concatenate([pos[ent], pos2[mid]])
        dep = np.concatenate([ext, mid])  # departures: exits and wall-to-wall arcs, on their fan's state
        d_state, d_pos = fan[dep], pos[dep]

        def cum(state, x):
            out = np.empty(x.size)
            for w in range(4):
                on = state // 2 == w
                out[on] = np.interp(x[on], s_tab[w], F[w])
            return out

        sign = 1 - 2 * (d_state % 2)
        diff = sign[None, :] * (d_pos[None, :] - a_pos[:, None])
        tol = slack + width[arr][:, None] + width[dep][None, :]
        ok = (a_state[:, None] == d_state[None, :]) & (diff >= -tol)
        ride = np.abs(cum(d_state, d_pos)[None, :] - cum(a_state, a_pos)[:, None])
        link = np.where(ok, np.where(diff > 0, ride, 0.0), np.inf)  # (arrivals, departures)
        n_ent, n_ext = ent.size, ext.size
        a_val = np.concatenate([cost[ent], np.full(mid.size, np.inf)])  # best cost on arriving
        b_val = np.concatenate([cost[ext], np.full(mid.size, np.inf)])  # best cost from departing
        d_val = np.full(dep.size, np.inf)
        r_val = np.full(arr.size, np.inf)
        for _ in range(max(1, self.sh.opt.wall_chain)):
            if arr.size and dep.size:
                d_val = np.min(a_val[:, None] + link, axis=0)
                r_val = np.min(link + b_val[None, :], axis=1)
            a_val[n_ent:] = d_val[n_ext:] + cost[mid]
            b_val[n_ext:] = cost[mid] + r_val[n_ent:]
        best[ent] = cost[ent] + r_val[:n_ent]
        best[ext] = d_val[:n_ext] + cost[ext]
        best[mid] = d_val[n_ext:] + cost[mid] + r_val[n_ent:]
        return np.where(best <= cap, best, np.inf)

    def select(self, problem, seeds, bound, margin):
        """The seeds whose cheapest approximate chain is within ``margin`` of the cheapest (and of
        ``bound``), cheapest first, at most wall_candidates."""
        if not seeds:
            return []
        o = self.sh.opt
        per: dict = {}
        for j, q in enumerate(seeds):  # the cheapest few seeds per fan and target
            per.setdefault((q[0], q[1]), []).append(j)
        items = []
        for js in per.values():
            for j in sorted(js, key=lambda j_: seeds[j_][4])[:o.wall_candidates]:
                fan, target, s, _t, cost, s2, sign2 = seeds[j]
                items += [(*f, cost, j) for f in self.wall_forms(fan, target, s, s2, sign2)]
        through = self.through(problem, items, bound * (1 + margin))
        if not np.isfinite(through).any():
            return []
        top = min(float(through.min()), bound) * (1 + margin)
        order: dict = {}
        for i in np.argsort(through, kind="stable"):
            if through[i] > top:
                break
            order.setdefault(items[i][6], through[i])
        return [seeds[j] for j in list(order)[:o.wall_candidates]]

    # -- Newton --------------------------------------------------------------------------------
    def endpoint(self, problem, fan, target, z, rtol, h=1e-6):
        """Residuals, Jacobians d/d(s, t), costs J(t) and end states of the arcs z = (s, t) rows:
        x(t) - start/goal, or (distance to wall w, normal heading component) for target 2 + w."""
        n, v = z.shape[0], problem.speed
        ode = self.sh.ode
        ode.problem = problem
        org, e, inward, span = self.geometry(problem)
        w = np.minimum(self.fan_wall_sign(fan)[0], 3)
        r, jac = np.full((n, 2), np.nan), np.full((n, 2, 2), np.nan)
        cost, end = np.full(n, np.nan), np.full((4, n), np.nan)
        with np.errstate(invalid="ignore"):
            on = (z[:, 0] >= span[w, 0]) & (z[:, 0] <= span[w, 1])
            ok = (z[:, 1] > 0) & (on | (fan >= 8)) & np.isfinite(z).all(axis=1)
        if not ok.any():
            return r, jac, cost, end
        zi, fi, ti = z[ok], fan[ok], target[ok]
        m = zi.shape[0]
        y0 = self.start_states(problem, fi, zi[:, 0])
        yp = self.start_states(problem, fi, zi[:, 0] + h)
        tu, inv = np.unique(zi[:, 1], return_inverse=True)
        sol = ode.integrate_from(np.hstack([y0, yp]), tu[-1], rtol, t_eval=tu)
        if not sol.success or sol.y.shape[1] != tu.size:
            return r, jac, cost, end
        y = sol.y[:, inv].reshape(4, 2 * m, m)
        ar = np.arange(m)
        base, pert = y[:, ar, ar], y[:, m + ar, ar]

        def resid(st):  # (4, m) -> (m, 2)
            out = np.empty((m, 2))
            pt = ti <= 1
            goal = np.where(ti[:, None] == 0, problem.x0[None, :], problem.xf[None, :])
            out[pt] = (st[:2].T - goal)[pt]
            ww = np.clip(ti - 2, 0, 3)
            nn = inward[ww]
            dn = (st[0] - org[ww, 0]) * nn[:, 0] + (st[1] - org[ww, 1]) * nn[:, 1]
            un = np.cos(st[2]) * nn[:, 0] + np.sin(st[2]) * nn[:, 1]
            out[~pt] = np.column_stack([dn, un])[~pt]
            return out

        rr = resid(base)
        jj = np.empty((m, 2, 2))
        jj[:, :, 0] = (resid(pert) - rr) / h
        dpsi = ode.rhs(0.0, base.ravel()).reshape(4, m)[2]
        u = np.vstack([np.cos(base[2]), np.sin(base[2])])
        up = np.vstack([-np.sin(base[2]), np.cos(base[2])])
        ww = np.clip(ti - 2, 0, 3)
        nn = inward[ww].T
        wall_t = np.column_stack([v * (nn * u).sum(axis=0), dpsi * (nn * up).sum(axis=0)])
        jj[:, :, 1] = np.where((ti <= 1)[:, None], v * u.T, wall_t)
        r[ok], jac[ok], cost[ok], end[:, ok] = rr, jj, base[3], base
        return r, jac, cost, end

    def refine(self, problem, seeds):
        """Newton (newton_rtol) then a tight Newton polish (rtol) of the seeds: the converged,
        distinct arcs that stay in the box, and the Newton steps taken."""
        o = self.sh.opt
        if not seeds:
            return [], 0
        fan = np.array([q[0] for q in seeds], dtype=int)
        tgt = np.array([q[1] for q in seeds], dtype=int)
        z = np.array([[q[2], q[3]] for q in seeds], dtype=float)
        _, e, _, span = self.geometry(problem)
        size = float(np.max(span[:, 1] - span[:, 0]))

        def step_limit(zz, rows):  # metres along a wall, radians of a start / goal heading
            return np.column_stack([np.where(fan[rows] < 8, 0.05 * size, 0.3), 0.5 * zz[:, 1]])

        def ev(rtol, h):
            return lambda zz, rows: self.endpoint(problem, fan[rows], tgt[rows], zz, rtol, h)[:2]

        z, _, conv, iters = _newton(ev(o.newton_rtol, 1e-6), z, o.max_iter, o.newton_tol, step_limit, indexed=True)
        keep = np.flatnonzero(conv)
        if keep.size == 0:
            return [], iters
        fan, tgt, z = fan[keep], tgt[keep], z[keep]
        pt = np.flatnonzero(fan >= 8)  # start / goal fan arcs: over to their wall form
        if pt.size:
            org, e, _, _ = self.geometry(problem)
            _, _, _, end = self.endpoint(problem, fan[pt], tgt[pt], z[pt], o.newton_rtol)
            for j, i in enumerate(pt):
                w2 = tgt[i] - 2
                s2 = float(e[w2] @ (end[:2, j] - org[w2]))
                sign2 = int(np.sign(e[w2] @ np.array([np.cos(end[2, j]), np.sin(end[2, j])])))
                f = self.wall_forms(int(fan[i]), int(tgt[i]), z[i, 0], s2, sign2)
                if not f or not np.isfinite(end[0, j]):
                    z[i] = np.nan
                    continue
                fan[i], tgt[i], z[i, 0] = f[0][0], f[0][1], f[0][2]
            good = np.isfinite(z).all(axis=1)
            fan, tgt, z = fan[good], tgt[good], z[good]
        order = np.lexsort((z[:, 1], z[:, 0], tgt, fan))  # drop the duplicates before the polish
        fan, tgt, z = fan[order], tgt[order], z[order]
        dup = np.zeros(len(z), dtype=bool)
        dup[1:] = (fan[1:] == fan[:-1]) & (tgt[1:] == tgt[:-1]) & (np.abs(np.diff(z[:, 0])) < 1e-5) & \
            (np.abs(np.diff(z[:, 1])) < 1e-5 * np.maximum(1.0, z[1:, 1]))
        fan, tgt, z = fan[~dup], tgt[~dup], z[~dup]
        zp, _, _, it2 = _newton(ev(o.rtol, 1e-7), z.copy(), 6, 1e-2 * o.tol, step_limit, indexed=True)
        r, _, cost, end = self.endpoint(problem, fan, tgt, zp, o.rtol, 1e-7)
        good = np.isfinite(r).all(axis=1) & (np.abs(np.nan_to_num(r, nan=np.inf)).max(axis=1) <= o.tol)
        arcs = []
        org, e, _, _ = self.geometry(problem)
        for j in np.flatnonzero(good):
            a = _WallArc(int(fan[j]), int(tgt[j]), float(zp[j, 0]), float(zp[j, 1]), float(cost[j]),
                         residual=float(np.abs(r[j]).max()))
            if a.target >= 2:
                w2 = a.target - 2
                a.s2 = float(e[w2] @ (end[:2, j] - org[w2]))
                a.sign2 = int(np.sign(e[w2] @ np.array([np.cos(end[2, j]), np.sin(end[2, j])])))
                if a.sign2 == 0:
                    continue
            if not any(b.fan == a.fan and b.target == a.target and abs(a.s - b.s) < 1e-6
                       and abs(a.t - b.t) < 1e-6 * max(1.0, a.t) for b in arcs):
                arcs.append(a)
        if arcs:  # drop the arcs that leave the box (one stacked dense integration)
            y0 = self.start_states(problem, np.array([a.fan for a in arcs]), np.array([a.s for a in arcs]))
            sol = self.sh.ode.integrate_from(y0, max(a.t for a in arcs), o.rtol, dense=True)
            if not sol.success:
                return [], iters + it2
            inside = []
            for j, a in enumerate(arcs):  # a wall-to-wall arc ends on the wall: allow its residual
                yy = sol.sol(np.linspace(0.0, a.t, 201)).reshape(4, len(arcs), -1)[:, j]
                inside.append(bool(np.all(self.inside(problem, yy[0], yy[1], eps=max(1e-6, 10 * o.tol)))))
            arcs = [a for a, i in zip(arcs, inside) if i]
        return arcs, iters + it2

    def endpoint_arcs(self, problem, tol=1e-9):
        """Empty entry / exit arcs (t = 0) where the start / the goal lies on a wall: the path may
        ride that wall from the start, or to the goal, in either direction."""
        org, e, inward, span = self.geometry(problem)
        size = float(np.max(span[:, 1] - span[:, 0]))
        out = []
        for target, pt in ((0, problem.x0), (1, problem.xf)):
            for w in range(4):
                if abs(inward[w] @ (pt - org[w])) <= tol * size:
                    s = float(e[w] @ (pt - org[w]))
                    for sigma in (1, -1):  # entries leave the point riding sigma: fan of -sigma
                        out.append(_WallArc(self.fan_of(w, -sigma if target == 0 else sigma), target, s, 0.0, 0.0))
        return out

    # -- chains ----------------------------------------------------------------------------
    def _links(self, items):
        """Arcs or seeds (fan, target, s, s2, sign2, cost) sorted into entries by riding state (w, sign)
        [(s, cost, item)], departures (exit or wall-to-wall) by the state they leave."""
        entries, departs = {}, {}
        for it in items:
            fan, target = it[0], it[1]
            w, sg = self.fan_wall_sign(fan)
            if target == 0:
                entries.setdefault((int(w), -int(sg)), []).append(it)
            else:
                departs.setdefault((int(w), int(sg)), []).append(it)
        return entries, departs

    def chains(self, items, wall_cost, slack, max_walls, cap=np.inf):
        """All chains entry -> (wall, wall-to-wall arc)* -> wall -> exit of the items
        (fan, target, s, s2, sign2, cost, ref), as (total cost, [items], [wall legs]); partial
        chains dearer than ``cap`` are not continued."""
        entries, departs = self._links(items)
        out = []

        def width(it):  # how far an item's positions may be off (unresolved sweep events)
            return it[7] if len(it) > 7 else 0.0

        def ride(state, s_in, cost, chain, legs, depth):
            if cost > cap:
                return
            w, sg = state
            for d in departs.get(state, []):
                if sg * (d[2] - s_in) < -(slack + width(d) + width(chain[-1])):
                    continue
                wc = wall_cost(w, s_in, d[2]) if sg * (d[2] - s_in) > 0 else 0.0
                leg = (w, sg, s_in, d[2] if sg * (d[2] - s_in) > 0 else s_in, wc)
                if d[1] == 1:
                    if cost + wc + d[5] <= cap:
                        out.append((cost + wc + d[5], chain + [d], legs + [leg]))
                elif depth < max_walls:
                    ride((d[1] - 2, d[4]), d[3], cost + wc + d[5], chain + [d], legs + [leg], depth + 1)

        for state, es in entries.items():
            for e_ in es:
                ride(state, e_[2], e_[5], [e_], [], 1)
        out.sort(key=lambda c: c[0])
        return out

    def paths(self, problem, arcs):
        """Every chain of the converged arcs (exact wall costs), cheapest first."""
        rev = []
        for a in arcs:  # every wall-to-wall arc flown backwards is one too
            if a.target >= 2:
                f = self.wall_forms(a.fan, a.target, a.s, a.s2, a.sign2)[1]
                rev.append(_WallArc(f[0], f[1], f[2], a.t, a.cost, f[3], f[4], orig=a, residual=a.residual))
        arcs = arcs + rev
        items = [(a.fan, a.target, a.s, a.s2, a.sign2, a.cost, j) for j, a in enumerate(arcs)]
        out = []
        for total, chain, legs in self.chains(items, lambda w, a, b: self.wall_cost(problem, w, a, b), 1e-9,
                                              self.sh.opt.wall_chain):
            seq = []
            for k, it in enumerate(chain):
                a = arcs[it[6]]
                kind = "entry" if k == 0 else ("exit" if a.target == 1 else "arc")
                if k > 0:
                    seq.append(("wall", *legs[k - 1]))
                seq.append((kind, a))
            out.append(_WallPath(seq, total))
        out.sort(key=lambda p_: p_.cost)
        return out

    def trajectory(self, problem, path: _WallPath, rtol, n_out) -> tuple[Trajectory, float]:
        """Samples of the path's legs (entry arc flown backwards); the co-states are
        p = -(lam + c)/v (cos psi, sin psi) throughout (see the module docstring)."""
        ode, v = self.sh.ode, problem.speed
        ode.problem = problem
        _, e, _, _ = self.geometry(problem)
        dur = [leg[1].t if leg[0] != "wall" else abs(leg[4] - leg[3]) / v for leg in path.legs]
        ends = np.cumsum(dur)
        total = float(ends[-1])
        grid = np.linspace(0.0, total, n_out)
        junctions = np.unique(ends[:-1])
        gap = 0.25 * total / max(1, n_out - 1)
        if junctions.size:
            grid = grid[np.all(np.abs(grid[:, None] - junctions[None, :]) > gap, axis=1)]
        t = np.unique(np.concatenate([grid, junctions, [0.0, total]]))
        x, psi = np.empty((t.size, 2)), np.empty(t.size)
        start, cost = 0.0, 0.0
        taken = np.zeros(t.size, dtype=bool)
        for leg, d in zip(path.legs, dur):
            sel = ~taken & (t <= start + d + 1e-12 * max(1.0, total))
            taken |= sel
            local = np.clip(t[sel] - start, 0.0, d)
            if leg[0] == "wall":
                w, sg, s0, _s1, wc = leg[1:]
                x[sel] = self.point(problem, np.full(local.size, 2 * w), s0 + sg * v * local)
                psi[sel] = np.arctan2(sg * e[w, 1], sg * e[w, 0])
                cost += wc
            else:
                a = leg[1]
                back = leg[0] == "entry" or a.orig is not None  # flown backwards
                a = a.orig or a
                y0 = self.start_states(problem, np.array([a.fan]), np.array([a.s]))
                tau = np.clip(a.t - local[::-1] if back else local, 0.0, a.t)
                if a.t > 0:
                    sol = ode.integrate_from(y0, a.t, rtol, t_eval=np.unique(np.concatenate([tau, [a.t]])))
                    ys = sol.y[:, np.searchsorted(sol.t, tau)]
                    cost += float(sol.y[3, -1])
                else:  # the start or the goal on the wall: an empty arc
                    ys = np.repeat(y0, tau.size, axis=1)
                if back:
                    x[sel], psi[sel] = ys[:2, ::-1].T, ys[2, ::-1] + np.pi
                else:
                    x[sel], psi[sel] = ys[:2].T, ys[2]
            start += d
        psi = np.unwrap(psi)
        return Trajectory(t, x, psi, static_costates(problem, x, psi)), cost


class _CostateShooting:
    """p(0), tf shooting on the full state/co-state system (time-varying fields)."""

    def __init__(self, problem: Problem, opt: ShootingOptions):
        self.problem, self.opt = problem, opt
        self._f = BatchFunction(compile_costate_rhs(problem))

    def _r0(self, problem):
        c0 = float(threat.value(problem.field, problem.x0[0], problem.x0[1], 0.0))
        return (problem.lam + c0) / problem.speed

    def integrate(self, problem, p0, t_end, rtol, t_eval=None, dense=False):
        from scipy.integrate import solve_ivp

        p0 = np.atleast_2d(p0)
        m = p0.shape[0]
        y0 = np.concatenate([np.full(m, problem.x0[0]), np.full(m, problem.x0[1]), p0[:, 0], p0[:, 1],
                             np.zeros(m)])
        f = self._f

        z = np.empty((m, 6))

        def rhs(t, y):
            z[:, 0] = t
            z[:, 1:] = y.reshape(5, m).T
            return f(z).T.ravel()

        return solve_ivp(rhs, (0.0, float(t_end)), y0, method="DOP853", rtol=rtol, atol=rtol,
                         t_eval=t_eval, dense_output=dense)

    def candidates(self, problem: Problem) -> Candidates:
        o = self.opt
        a = np.linspace(-np.pi, np.pi, o.headings, endpoint=False) + np.arctan2(*(problem.xf - problem.x0)[::-1])
        r0 = self._r0(problem)
        t_end = o.horizon * problem.distance / problem.speed
        tg = np.linspace(0.0, t_end, 600)
        radii = np.array(o.radii, float) * r0
        aa, rr = np.meshgrid(a, radii)  # (R, A)
        p0 = -np.column_stack([(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel()])
        sol = self.integrate(problem, p0, t_end, 1e-6, t_eval=tg)
        if not sol.success:
            return Candidates(np.empty(0), np.empty(0), np.empty(0), np.empty(0))
        y = sol.y.reshape(5, len(radii), len(a), -1)
        parts = [close_approaches(sol.t, y[0, i], y[1, i], problem.xf, a, o.near * problem.distance,
                                  o.max_candidates, extra=np.full(len(a), radii[i])) for i in range(len(radii))]
        miss = np.concatenate([c.miss for c in parts])
        order = np.argsort(miss, kind="stable")[:o.max_candidates]
        cat = [np.concatenate([getattr(c, k) for c in parts])[order] for k in ("psi0", "t", "miss", "extra")]
        return Candidates(*cat)

    def _h_scale(self, problem):
        return problem.distance / (problem.speed * self._r0(problem))

    def endpoint(self, problem, z, rtol, h=1e-6):
        """Residuals (x(tf) - goal, H(tf) scaled to metres) for z = (p1(0), p2(0), tf)."""
        n, v, f = z.shape[0], problem.speed, problem.field
        p0 = z[:, :2]
        hs = h * np.maximum(np.linalg.norm(p0, axis=1), 1e-3)
        stack = np.concatenate([p0, p0 + np.column_stack([hs, 0 * hs]), p0 + np.column_stack([0 * hs, hs])])
        tf = z[:, 2]
        tu, inv = np.unique(tf, return_inverse=True)
        sol = self.integrate(problem, stack, tu[-1], rtol, t_eval=tu)
        if not sol.success or sol.y.shape[1] != tu.size:
            return np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), np.full(n, np.nan)
        y = sol.y[:, inv].reshape(5, 3 * n, n)
        ar = np.arange(n)
        sc = self._h_scale(problem)

        def resid(s):  # (5, n) states at tf -> (n, 3)
            c = threat.value(f, s[0], s[1], tf)
            ham = problem.lam + c - v * np.hypot(s[2], s[3])
            return np.column_stack([s[0] - problem.xf[0], s[1] - problem.xf[1], sc * ham])

        base = y[:, ar, ar]
        r = resid(base)
        jac = np.empty((n, 3, 3))
        jac[:, :, 0] = (resid(y[:, n + ar, ar]) - r) / hs[:, None]
        jac[:, :, 1] = (resid(y[:, 2 * n + ar, ar]) - r) / hs[:, None]
        norm = np.hypot(base[2], base[3])
        jac[:, 0, 2] = -v * base[2] / norm
        jac[:, 1, 2] = -v * base[3] / norm
        jac[:, 2, 2] = sc * threat.time_derivative(f, base[0], base[1], tf)
        return r, jac, base[4]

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
        sol = self.integrate(problem, z[:, :2], z[:, 2].max(), rtol, dense=True)
        k = len(z)
        out = []
        for j, tf in enumerate(z[:, 2]):
            y = sol.sol(np.linspace(0.0, tf, n)).reshape(5, k, n)[:, j]
            out.append((y[:2].T, float(y[4, -1])))
        return out

    def trajectory(self, problem, z, rtol, n_out) -> tuple[Trajectory, float]:
        t = np.linspace(0.0, z[2], n_out)
        sol = self.integrate(problem, z[:2], z[2], rtol, t_eval=t)
        x, p = sol.y[:2].T, sol.y[2:4].T
        return Trajectory(sol.t, x, np.arctan2(-p[:, 1], -p[:, 0]), p), float(sol.y[4, -1])


@register
class ShootingScipy(Solver):
    name = "shooting-scipy"
    handles = ("static", "time_varying")
    requires = ("scipy", "casadi")
    description = "indirect PMP shooting: heading sweep + graph-seeded multiple shooting, Newton, least_squares"

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        self.opt = ShootingOptions.parse(self.options)
        kind = _CostateShooting if problem.field.time_varying else _StaticShooting
        self.method = kind(problem, self.opt)  # compiles the field's right-hand side once

    def config(self) -> dict:
        return {"preset": self.preset, **{f.name: getattr(self.opt, f.name) for f in fields(self.opt)}}

    def _inside(self, problem, x) -> bool:
        (a, b), (c, d) = problem.workspace
        eps = 1e-6
        return bool(np.all((x[:, 0] >= a - eps) & (x[:, 0] <= b + eps)
                           & (x[:, 1] >= c - eps) & (x[:, 1] <= d + eps)))

    def solve(self, problem: Problem) -> SolverOutput:
        cpu0 = time.process_time()
        out = self._solve(problem)
        out.info["cpu_s"] = time.process_time() - cpu0
        return out

    def _solve(self, problem: Problem) -> SolverOutput:
        o, m = self.opt, self.method
        best, iters, info, why = self._interior(problem)
        walls = o.boundary_arcs and isinstance(m, _StaticShooting)
        if walls:
            info["boundary_arc"] = False
            wall = self._boundary(problem, np.inf if best is None else best[0], info)
            iters += info.get("wall_newton_steps", 0)
            if wall is not None and (best is None or wall[0] < best[0]):
                best = wall
                info["boundary_arc"] = True
            why += "; no wall-riding extremal either" if best is None else ""
        if best is None:
            return SolverOutput("failed", why, None, iters, info)
        cost, traj, res = best
        info.update(cost=cost, residual=res)
        found = f"{info.get('n_in_workspace', 0)} extremal(s) in the workspace"
        if walls:
            found += f", {info.get('n_boundary_extremals', 0)} with a boundary arc"
        which = " (rides the wall)" if info.get("boundary_arc") else ""
        return SolverOutput("ok", f"{found}; cheapest J = {cost:.6g}{which} (residual {res:.1e})", traj, iters,
                            info)

    def _boundary(self, problem, bound, info):
        """The cheapest converged wall-riding extremal (see :class:`_WallArcs`) as (cost, traj, residual),
        or None; counts go to ``info``."""
        o, walls = self.opt, self.method.walls
        cap = min(bound, walls.graph_cost(problem))  # both are costs of paths in the box
        jmax = cap * (1 + o.wall_margin) if np.isfinite(cap) else np.inf
        seeds = walls.sweep(problem, jmax)
        chosen = walls.select(problem, seeds, cap, o.wall_margin)
        arcs, steps = walls.refine(problem, chosen)
        arcs += walls.endpoint_arcs(problem)
        paths = walls.paths(problem, arcs)
        info.update(n_wall_seeds=len(seeds), n_wall_refined=len(chosen), n_wall_arcs=len(arcs),
                    n_boundary_extremals=len(paths), wall_newton_steps=int(steps))
        for path in paths[:2]:
            if path.cost >= bound:
                break
            traj, cost = walls.trajectory(problem, path, o.rtol, o.n_out)
            eps = max(1e-6, 10 * o.tol)  # the arcs end on the wall to within the shooting tolerance
            if o.stay_in_workspace and not np.all(walls.inside(problem, traj.x[:, 0], traj.x[:, 1], eps)):
                continue
            info.update(boundary_walls=path.walls, boundary_length=path.length)
            return cost, traj, max(leg[1].residual for leg in path.legs if leg[0] != "wall")
        return None

    def _interior(self, problem: Problem):
        """The cheapest converged interior extremal: ((cost, traj, residual) or None, Newton steps,
        info, why it failed)."""
        from scipy.optimize import least_squares

        o, m = self.opt, self.method
        cands = m.candidates(problem)
        if cands.psi0.size == 0:
            return None, 0, {"n_candidates": 0}, (
                f"heading sweep found no close approach to the goal within {o.near:g} x "
                f"distance over {o.horizon:g} travel times")
        z, r, conv, iters = _newton(lambda zz: m.endpoint(problem, zz, o.newton_rtol)[:2], m.start(cands),
                                    o.max_iter, o.newton_tol, m.step_limit)
        seeds = list(z[conv])
        zm = m.multiple_shooting(problem) if hasattr(m, "multiple_shooting") else None
        if zm is not None:
            seeds.insert(0, zm)
        distinct: list[np.ndarray] = []
        for zi in seeds:
            if not any(m.same(zi, d) for d in distinct):
                distinct.append(zi.copy())
        info = {"n_candidates": int(cands.psi0.size), "n_converged": int(conv.sum()),
                "multiple_shooting": zm is not None,
                "n_extremals": len(distinct)}
        if not distinct:
            best = np.nanmin(np.abs(r).max(axis=1)) if np.isfinite(r).any() else float("nan")
            return None, iters, info, (f"no shooting candidate converged after {iters} Newton step(s) "
                                       f"(best residual {best:.3g})")
        # Coarse costs of the distinct extremals (one stacked integration); drop those leaving the box.
        coarse = m.paths(problem, np.array(distinct), o.newton_rtol)
        ranked = [(cost, zi) for zi, (x, cost) in zip(distinct, coarse)
                  if not o.stay_in_workspace or self._inside(problem, x)]
        info["n_outside_workspace"] = len(distinct) - len(ranked)
        info["n_in_workspace"] = len(ranked)
        if not ranked:
            return None, iters, info, f"all {len(distinct)} converged extremal(s) leave the workspace"
        ranked.sort(key=lambda cz: cz[0])
        best, fails = None, []
        for cost0, zi in ranked[:max(1, o.polish)]:
            if best is not None and cost0 > best[0] * (1 + 1e-2):
                break  # far dearer than a polished extremal: polishing cannot make it the cheapest
            zp, res, why = self._polish(problem, zi, least_squares)
            if res > o.tol:
                fails.append(why)
                continue
            traj, cost = m.trajectory(problem, zp, o.rtol, o.n_out)
            if o.stay_in_workspace and not self._inside(problem, traj.x):
                fails.append("polished extremal leaves the workspace")
                continue
            if best is None or cost < best[0]:
                best = (cost, traj, res)
        if best is None:
            return None, iters, info, f"polish failed on every converged extremal: {'; '.join(fails)}"
        return best, iters, info, ""

    def _polish(self, problem, z0, least_squares):
        """least_squares at the tight tolerance from a Newton-converged z0: (z, residual, why)."""
        m, o = self.method, self.opt
        cache: dict = {}

        def ev(zz):
            key = tuple(zz)
            if key not in cache:
                if zz[-1] <= 0:
                    cache[key] = (np.full(zz.size, 1e6), np.eye(zz.size))
                else:
                    rr, jj, _ = m.endpoint(problem, np.atleast_2d(np.array(zz, float)), o.rtol, h=1e-7)
                    cache[key] = (rr[0], jj[0])
            return cache[key]

        try:
            ls = least_squares(lambda zz: ev(zz)[0], z0, jac=lambda zz: ev(zz)[1], method="lm",
                               xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=o.polish_iter)
        except Exception as exc:  # noqa: BLE001 - a broken polish is a failed extremal, not a crash
            return z0, float("inf"), f"least_squares raised {type(exc).__name__}: {exc}"
        res = float(np.abs(ls.fun).max()) if np.all(np.isfinite(ls.fun)) else float("inf")
        return ls.x, res, f"least_squares stopped at residual {res:.2g} ({ls.message})"
