"""``shooting-scipy``: indirect shooting on the PMP conditions with scipy.

Static fields use the paper's reduced heading ODE, unknowns (psi0, tf): a heading sweep,
graph-seeded multiple shooting, batched Newton and a ``least_squares`` polish, then a search for
wall-riding extremals (``boundary_arcs``; only where the box constrains the problem).  Time-varying
fields use co-state shooting on the full system, unknowns (p(0), tf).  The methods live in
:mod:`mintex.baselines._shooting`; this module is the solver adapter (options: :class:`ShootingOptions`).

    python -m mintex.solve problem.json --solver shooting-scipy [--option headings=36]
        [--option boundary_arcs=false] [--option wall_rays=60]

See docs/shooting.md (``shooting-scipy``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mintex.baselines._shooting.costate import CostateShooting
from mintex.baselines._shooting.interior import interior_extremal
from mintex.baselines._shooting.static import StaticShooting
from mintex.baselines._shooting.wall_arcs import wall_extremal

from mintex.problem import Problem
from mintex.solvers import Solver, register
from mintex.trajectory import CheckpointRecorder, SolverOutput


@dataclass
class ShootingOptions:
    headings: int = 72  # initial headings of the sweep (5 degree spacing finds every branch on the paper field)
    horizon: float = 3.0  # sweep length in straight-line travel times (detours are rarely 3x longer)
    sweep_depth: int = 8  # bisection levels of the sweep's wavefront crossings
    near: float = 0.35  # close approach = within this fraction of the start-goal distance
    max_candidates: int = 8  # candidates refined per solve, cheapest crossings first
    max_iter: int = 40  # damped Newton steps per candidate
    tol: float = 1e-6  # converged: polished terminal miss [m] (and scaled |H(tf)|) below this
    accept_tol: float = 1e-4  # fallback: when no extremal reaches tol, the cheapest polished below this
    rtol: float = 1e-10  # integration tolerance of the polish and the returned trajectory
    newton_tol: float = 1e-4  # residual at which the batched Newton hands a candidate to the polish
    newton_rtol: float = 1e-7  # integration tolerance of the batched Newton
    polish: int = 3  # cheapest distinct extremals polished (those within 1% of the best polished)
    polish_iter: int = 20  # least_squares evaluations per polish
    n_out: int = 501  # samples of the returned trajectory
    stay_in_workspace: bool = True  # drop extremals that leave the workspace box (where the box constrains)
    graph_grid: int = 81  # static: grid of the Dijkstra seed that centres a dense local fan (0 = off)
    fan_rays: int = 0  # rays of a dense local fan around the grid path's heading (0 = off: multiple shooting wins)
    fan_width: float = 0.25  # its half-width [rad]
    segments: int = 4  # static: arcs of the graph-seeded multiple shooting (0 = off)
    ms_iter: int = 60  # least_squares evaluations of the multiple shooting
    fan_depth: int = 16  # bisection levels in that fan (2^-16 of its ray spacing)
    fan_max_rays: int = 32  # new rays per bisection level in that fan
    radii: tuple = (0.7, 1.0, 1.4)  # time-varying: multiples of (lam + c(x0, 0))/v swept for |p(0)|
    boundary_arcs: bool = True  # static, box-constrained: also try extremals that ride a wall of the workspace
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
    checkpoints: bool = True  # record the intermediate extremals (SolverOutput.checkpoints)


@register
class ShootingScipy(Solver):
    name = "shooting-scipy"
    order, paper_baseline_rank, plot_rank = 1, 2, 7  # ranks: see mintex.solvers.Solver
    handles = ("static", "time_varying")
    requires = ("scipy", "casadi")
    description = "indirect PMP shooting: heading sweep + graph-seeded multiple shooting, Newton, least_squares"
    config_class = ShootingOptions

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        kind = CostateShooting if problem.field.time_varying else StaticShooting
        self.method = kind(problem, self.cfg)  # compiles the field's right-hand side once

    def solve(self, problem: Problem) -> SolverOutput:
        """The interior search (:func:`mintex.baselines._shooting.interior.interior_extremal`), then on
        static fields the wall-riding one (:func:`mintex.baselines._shooting.wall_arcs.wall_extremal`);
        the cheaper wins."""
        o, m = self.cfg, self.method
        rec = CheckpointRecorder(o.checkpoints)
        interior = interior_extremal(m, problem, o, rec if rec.enabled else None)
        best, iters, info, why = interior.best, interior.steps, interior.info, interior.why
        walls = o.boundary_arcs and isinstance(m, StaticShooting) and problem.box_constraint
        if walls:
            info["boundary_arc"] = False
            search = wall_extremal(m.ode.at(problem), m.graph, o, np.inf if best is None else best.cost)
            info.update(search.info)
            iters += info.get("wall_newton_steps", 0)
            if search.best is not None and (best is None or search.best.cost < best.cost):
                best = search.best
                info["boundary_arc"] = True
            why += "; no wall-riding extremal either" if best is None else ""
        if best is None:
            return SolverOutput("failed", why, None, iters, info, checkpoints=rec.checkpoints)
        cost, traj, res = best
        rec.drop_answer(traj)  # the answer itself is SolverOutput.trajectory
        info.update(cost=cost, residual=res)
        found = f"{info.get('n_in_workspace', 0)} extremal(s)" + (" in the workspace" if problem.box_constraint
                                                                   else " (no box constraint)")
        if walls:
            found += f", {info.get('n_boundary_extremals', 0)} with a boundary arc"
        which = " (rides the wall)" if info.get("boundary_arc") else (
            f" (multiple shooting, {o.segments} arcs joined)" if info.get("answer") == "multiple shooting" else
            f" (polished only to accept_tol = {o.accept_tol:g}: no extremal reached tol = {o.tol:g})"
            if info.get("answer") == "loose polish" else "")
        return SolverOutput("ok", f"{found}; cheapest J = {cost:.6g}{which} (residual {res:.1e})", traj, iters,
                            info, checkpoints=rec.checkpoints)
