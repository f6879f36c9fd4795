"""The options of the shooting methods (``shooting-scipy``'s, and those ``pinn-shooting`` and ``shooting-gekko``
pass to the shared code): one dataclass, each default with its reason.  See docs/shooting.md."""

from __future__ import annotations

from dataclasses import dataclass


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
    wall_bvp: bool = True  # time-varying: solve_bvp on guessed chains of arcs (walls where the box constrains)
    bvp_detours: tuple = (0.25, -0.25, 0.6, -0.6)  # its bulge guesses, fractions of |xf - x0| (and fast marching)
    bvp_extremals: int = 4  # its guesses among the sweep's extremals (cheapest first, in the box or not)
    bvp_chains: int = 16  # most distinct chains it solves per pair
    bvp_fmm_grid: int = 101  # nodes across the workspace of its fast-marching guess (mean field; 0 = none)
    checkpoints: bool = True  # record the intermediate extremals (SolverOutput.checkpoints)
