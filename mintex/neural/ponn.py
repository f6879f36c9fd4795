"""``ponn``: a Pontryagin neural network (Schiassi et al. 2024, on X-TFC, the extreme Theory of Functional
Connections) solved per pair.

The states are constrained expressions with x(0) = x0 and x(1) = xf built in (L8 = L9 = 0 exactly), the
co-states a free expansion on the same fixed features, the heading eliminated by stationarity
psi = atan2(-p2, -p1) (L7 = 0), tf = tf0 exp(q); the unknowns are the output weights and q, found by
Levenberg-Marquardt (damped Gauss-Newton) on the PMP residuals at the collocation points with an exact
Jacobian.  Only the output layer is trained: the hidden features (Chebyshev polynomials or seeded random
tanh features on tau elements) are fixed, so this is not a ``pinn-*`` solver.  Multi-start from the fast
PINN's neutral starts (line, bulges, S-curves) and the fast-marching path (``fmm_grid``); the elements are
split where the residual between the points is not resolved.  The numerics: :mod:`mintex.neural.ponn_core`.

    python -m mintex.solve problem.json --solver ponn [--preset fast] [--option basis=random]

See docs/pinn.md (``ponn``: Pontryagin neural network).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mintex.neural.ponn_starts import initial_fields, polyline_path, start_path, starts
from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder, SolverOutput, Trajectory
from mintex.run.options import OptionError, check_choice
from mintex.run.solvers import Solver, register

BASES = ("chebyshev", "random")
MU_REFINED = 1e-6  # LM's initial damping after a refinement (the projection is near a solution)


@dataclass
class PonnConfig:
    basis: str = "chebyshev"  # features: 'chebyshev' (T_2..T_{terms+1} per element) or 'random' (X-TFC tanh)
    terms: int = 8  # features per element and field (8: degree-9 polynomials per element)
    points: int = 12  # Chebyshev-Gauss-Lobatto collocation points per element (> terms + 1: overdetermined)
    elements: int = 16  # initial uniform tau elements (narrow peaks need short elements: 1 global basis of
    #   40 terms stalls at residual 0.1, of 100 terms takes 15 s per start)
    max_elements: int = 128  # most elements after refinement
    refinements: int = 4  # times the unresolved elements are split in two (each followed by LM from there)
    tol: float = 1e-7  # LM target: max |weighted residual| at the collocation points
    check_tol: float = 1e-5  # converged: max |residual| (unweighted) at 2 points - 1 per element below this
    check_tol_grid: float = 3e-4  # check_tol on a gridded field: its C2 spline's third derivative jumps at the
    #   knots, and the check residual floors at 1e-5-1e-3 (radar, random-grid:1), where the answers of the
    #   same extremal agree with those that pass 1e-5 to 1e-8 in J (docs/pinn.md)
    refine_below: float = 1.0  # an LM floor above this is a spurious least-squares minimum: the start is dropped
    #   (1e-2 dropped resolution floors of 0.1-0.4 on 16 elements and missed the optimum of the paper's pair)
    refine_gain: float = 0.5  # a refinement must cut the check residual to this fraction, or the start is dropped
    max_iter: int = 150  # LM iterations per mesh (converging starts take 10-90 on the first mesh, 1-10 after)
    stall_window: int = 10  # LM stops when its sum of squares fell by less than stall_drop over this many steps:
    stall_drop: float = 0.05  #   a start crawling at a large residual (measured: < 2 % per 8 steps) is abandoned
    w_kinematics: float = 1.0  # weight of (dx/dtau + tf v p/|p|) / S
    w_costate: float = 0.05  # weight of (dp/dtau + tf grad c) / (P/v): 0.05 measured 3x fewer LM iterations
    #   than 1 on the paper field (|tf grad c| reaches ~100 P/v near its narrow peaks)
    retry_w_costate: float = 1.0  # time-varying: a start that does not converge is run again with this co-state
    #   weight (0: no retry); measured on the box-constrained time-varying pairs: each weight alone reaches
    #   extremals the other misses (docs/results/2026-12-25)
    w_hamiltonian: float = 1.0  # weight of (lam + c - v|p| - H_d) / P (and of (dH_d/dtau - tf dc/dt) / P)
    detours: tuple = (0.0, 0.25, -0.25, 0.6, -0.6, 1.0, -1.0)  # bulge starts, fractions of |xf - x0| (fast PINN)
    s_detours: tuple = (0.2, -0.2)  # S-curve starts crossing the line midway, fractions of |xf - x0|
    wall_arcs: bool = True  # box-constrained: also solve wall-riding chains over up to two walls
    #   (mintex.neural.ponn_walls) seeded by the wall stretches of the fast-marching path and of the converged
    #   starts that leave the box
    wall_seeds: int = 6  # most distinct wall seeds solved per pair
    fmm_grid: int = 101  # also start from the fast-marching path on this grid (the field's time average on a
    #   time-varying field; 0: no such start): a global guess the neutral shapes can miss
    feature_scale: float = 1.0  # random features: slopes w uniform in [-scale, scale] on z = 2 sigma - 1
    seed: int = 0  # random features: their seed (nothing else is random)
    n_out: int = 512  # trajectory samples returned (uniform in tau)
    checkpoints: bool = True  # record the best answer so far after each start (SolverOutput.checkpoints)


@register
class PonnSolver(Solver):
    name = "ponn"
    order, plot_rank = 11, 9  # ranks: see mintex.run.solvers.Solver
    handles = ("static", "time_varying")
    pontryagin, box_kinds = True, ("static", "time_varying")  # wall arcs: mintex.neural.ponn_walls
    requires = ("scipy",)
    description = ("Pontryagin neural network (X-TFC): constrained-expression states, fixed features, "
                   "Gauss-Newton least squares on the PMP residuals, from neutral shapes and the fast-marching "
                   "path; in a constraining box also wall-riding chains of such arcs with tangential junctions")
    config_class = PonnConfig
    preset_overrides = {"default": {}, "fast": {"detours": (0.0, 0.25, -0.25, 0.6, -0.6), "s_detours": ()},
                        "smoke": {"detours": (0.0, 0.5), "s_detours": (), "max_iter": 40, "refinements": 1}}
    option_bounds = {"terms": 1, "points": 3, "elements": 1, "max_elements": 1, "refinements": 0, "max_iter": 1,
                     "fmm_grid": 0, "n_out": 2, "feature_scale": 0.0, "stall_window": 1, "stall_drop": 0.0,
                     "refine_gain": 0.0, "wall_seeds": 0, "retry_w_costate": 0.0}
    seed_option = "seed"  # the random features' seed (mintex.run.solvers.Solver)
    seed_at_solve = True  # features are drawn per solve: a repeat's seed needs no new build

    @classmethod
    def seed_key(cls, options):
        """Chebyshev features are not random: nothing to seed."""
        return cls.seed_option if options.get("basis", PonnConfig.basis) == "random" else None

    @classmethod
    def validate(cls, cfg):
        check_choice("basis", cfg.basis, BASES)
        if cfg.points < cfg.terms + 2:
            raise OptionError(f"option points = {cfg.points}: need >= terms + 2 = {cfg.terms + 2} "
                              "(more residuals than weights per element)")
        if cfg.max_elements < cfg.elements:
            raise OptionError(f"option max_elements = {cfg.max_elements}: must be >= elements = {cfg.elements}")
        for key in ("tol", "check_tol", "check_tol_grid", "refine_below", "refine_gain", "w_kinematics",
                    "w_costate", "w_hamiltonian"):
            if not getattr(cfg, key) > 0:
                raise OptionError(f"option {key} = {getattr(cfg, key)!r}: must be > 0")
        if not cfg.detours and not cfg.s_detours:
            raise OptionError("options detours, s_detours: no start left (give at least one)")

    def solve(self, problem: Problem) -> SolverOutput:
        from mintex.neural import ponn_core as core
        from mintex.physics.evaluate import box_tolerance, wall_clearance

        cfg = self.cfg
        rec = CheckpointRecorder(cfg.checkpoints)
        basis = core.Basis(cfg.basis, cfg.terms, cfg.seed, cfg.feature_scale)
        best, runs, iterations = None, [], 0
        paths = [(label, start_path(problem, a, b)) for label, a, b in starts(cfg)]
        guides = []  # polylines whose wall stretches seed the wall arcs
        if cfg.fmm_grid:
            from mintex.physics.eikonal import seed_path

            fmm = seed_path(problem, cfg.fmm_grid)[0]
            paths.insert(1, ("fmm", polyline_path(fmm)))
            guides.append(fmm)
        for label, path in paths:
            run = self._from_start(core, problem, basis, path)
            iterations += sum(run["iterations"])
            if not run["converged"] and problem.field.time_varying and cfg.retry_w_costate > 0:
                again = self._from_start(core, problem, basis, path, cfg.retry_w_costate)
                iterations += sum(again["iterations"])
                run = {**again, "retried": True} if again["converged"] else run
            res, theta = run.pop("residual"), run.pop("theta")
            run["start"] = label
            if run["converged"]:
                traj = self._trajectory(res, theta)
                run["clearance"] = wall_clearance(problem.workspace, traj.x)
                run["kept"] = not (problem.box_constraint and run["clearance"] < -box_tolerance(problem.workspace))
                if run["kept"] and (best is None or run["cost"] < best[0]["cost"]):
                    best = (run, traj)
                if not run["kept"]:
                    guides.append(traj.x)
            runs.append(run)
            answer = None if best is None else best[1]
            rec.add(label, lambda answer=answer: answer)
        info = {"starts": runs, "basis": cfg.basis}
        if problem.box_constraint and not cfg.wall_arcs:
            info["wall_search"] = False  # turned off by the options
        if problem.box_constraint and cfg.wall_arcs:
            walled, n_seeds, n_solves = self._walls(core, problem, basis, guides)
            inside = [w for w in walled if np.all(np.isfinite(w[1].x))
                      and wall_clearance(problem.workspace, w[1].x) >= -box_tolerance(problem.workspace)]
            info.update(wall_seeds=n_seeds, wall_arc_solves=n_solves, wall_extremals=len(walled),
                        wall_candidates=len(inside))
            for cost, traj, record in inside:
                if best is None or cost < best[0]["cost"]:
                    record.update(start="wall arcs", cost=cost, tf=float(traj.t[-1]))
                    best = (record, traj)
            if best is not None and best[0]["start"] == "wall arcs":
                rec.add("wall arcs", lambda answer=best[1]: answer)
        if best is None:
            why = "no start converged" if not any(r["converged"] for r in runs) else \
                "every converged start leaves the workspace box"
            if "wall_seeds" in info:
                why += f", and no wall-riding chain converged ({info['wall_seeds']} seeds)"
            out = SolverOutput.failed(f"{why} ({len(runs)} starts; least check residual "
                                      f"{min(r['check_residual'] for r in runs):.2g})", **info)
            out.iterations, out.checkpoints = iterations, rec.checkpoints
            return out
        run, traj = best
        info.update(best_start=run["start"], elements=run["elements"], check_residual=run["check_residual"])
        info["boundary_arc"] = run["start"] == "wall arcs"
        n_ok = sum(r["converged"] for r in runs)
        what = ""
        if info["boundary_arc"]:
            from mintex.methods.shooting.wall_geometry import Wall

            info["boundary_walls"] = [Wall(r["wall"]).label for r in run["walls"]]
            what = f"rides the {' and '.join(info['boundary_walls'])} wall{'s' if len(run['walls']) > 1 else ''}, "
        msg = (f"converged from {n_ok}/{len(runs)} starts; best {run['start']}: {what}J = {run['cost']:.8g}, "
               f"tf = {run['tf']:.5g} s, {run['elements']} elements, max residual {run['check_residual']:.1e}")
        return SolverOutput("ok", msg, traj, iterations, info, checkpoints=rec.drop_answer(traj))

    def _walls(self, core, problem: Problem, basis, guides):
        """The wall-riding extremals (cost, trajectory, record) the guides' wall stretches seed (at most
        ``wall_seeds`` distinct chains), the number of seeds and of arc solves."""
        from mintex.neural.ponn_walls import WallArcs, seeds

        arcs, todo, seen = WallArcs(self, core, problem, basis), [], set()
        scale = 0.02 * max(np.ptp(problem.workspace, axis=1))
        for x in guides:
            for sd in seeds(problem, np.asarray(x, float)):
                ends = tuple(round(s / scale) for s in sd["s_in"] + sd["s_out"])
                key = (tuple(sd["walls"]), tuple(sd["sigma"]), ends)
                if key not in seen and len(todo) < self.cfg.wall_seeds:
                    seen.add(key)
                    todo.append(sd)
        found = [got for got in (arcs.solve(sd) for sd in todo) if got is not None]
        return sorted(found, key=lambda f: f[0]), len(todo), arcs.solves

    def _from_start(self, core, problem: Problem, basis, path, w_costate: float | None = None) -> dict:
        """LM from one start (with the co-state weight ``w_costate``, default the option's), splitting the
        unresolved elements after each floor; the run's record."""
        cfg = self.cfg
        weights = self.weights if w_costate is None else (cfg.w_kinematics, w_costate, cfg.w_hamiltonian)
        res = core.PairResidual(problem, basis, np.linspace(0.0, 1.0, cfg.elements + 1), cfg.points, weights)
        return self.converge(core, problem, basis, res, res.fit(*initial_fields(core, problem, path)))

    @property
    def weights(self):
        return self.cfg.w_kinematics, self.cfg.w_costate, self.cfg.w_hamiltonian

    def converge(self, core, problem: Problem, basis, res, theta, refined: bool = False) -> dict:
        """LM on ``res`` from ``theta``, splitting the unresolved elements after each floor; the run's record
        (``refined``: theta is near a solution, as after a refinement or from a neighbouring problem's)."""
        cfg = self.cfg
        check_tol = cfg.check_tol if problem.field.grid is None else cfg.check_tol_grid
        its, checks = [], []
        for level in range(cfg.refinements + 1):
            theta, r, it = core.levenberg_marquardt(res, theta, cfg.tol, cfg.max_iter, cfg.stall_window,
                                                    cfg.stall_drop, mu=MU_REFINED if level or refined else 1e-3)
            its.append(it)
            floor = float(np.abs(r).max())
            if not math.isfinite(floor):
                break
            probe = res.with_points(2 * cfg.points - 1)
            per_element = np.abs(probe.evaluate(theta, jac=False)[0]).reshape(res.E, -1).max(1)
            checks.append(float(per_element.max()))
            if (checks[-1] <= check_tol or floor > cfg.refine_below or level == cfg.refinements
                    or level and checks[-1] > cfg.refine_gain * checks[-2]):
                break
            split = np.flatnonzero(per_element > check_tol)[:cfg.max_elements - res.E]
            if split.size == 0:
                break
            edges = np.sort(np.r_[res.edges, 0.5 * (res.edges[split] + res.edges[split + 1])])
            finer = res.with_edges(edges)
            theta, res = finer.refit(res, theta), finer
        check = checks[-1] if checks else math.inf
        ok = bool(check <= check_tol)
        return {"converged": ok, "cost": res.cost(theta) if ok else math.nan,
                "tf": float(res.coefficients(theta)[1]), "check_residual": check, "checks": checks,
                "elements": res.E, "iterations": its, "residual": res, "theta": theta}

    def _trajectory(self, res, theta) -> Trajectory:
        tau = np.linspace(0.0, 1.0, self.cfg.n_out)
        val, _, tf = res.sample(theta, tau)
        psi = np.unwrap(np.arctan2(-val[3], -val[2]))
        return Trajectory(tau * tf, val[:2].T, psi, val[2:4].T)
