"""`reference`: the best-known path, with a certified lower bound of the optimum on static fields.

Static fields: the fast-marching path of a fine grid (:mod:`mintex.physics.eikonal`) and generic guesses are
solved with the Hermite-Simpson NLP on N = 100, the ``polish`` cheapest distinct results re-solved on
``N_fine``, and :mod:`mintex.physics.lower_bound` gives ``info["lower_bound"]`` and ``info["certified_gap"]``.
Time-varying fields: the best of a wide multi-start polished on the fine mesh; best-known, no bound.
Without the box constraint the path is bounded to a larger domain that grows while the answer
touches its edge, and the bound covers the paths that leave it.

    python -m mintex.solve problem.json --solver reference [--option N_fine=400]

See docs/classical.md (``reference``, The lower bound).
"""

from __future__ import annotations

from dataclasses import dataclass

from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder, SolverOutput
from mintex.run.solvers import Solver, register

STATIC_BENDS = (0.3, -0.3, 0.6, -0.6)  # detours on top of the Eikonal seed (insurance only)
TV_BENDS = (0.15, -0.15, 0.3, -0.3, 0.5, -0.5, 0.8, -0.8)  # no global seed exists: go wide


@dataclass
class ReferenceConfig:
    N: int = 100  # mesh of the multi-start stage (the same transcription as `collocation`)
    N_fine: int = 300  # mesh of the polish; HS error scales as h^4, so 300 is ~1e-8 relative of exact
    fmm_grid: int = 601  # Eikonal grid (0.05 m spacing on the paper workspace); order-2 fast marching
    polish: int = 2  # how many of the cheapest distinct multi-start results are polished
    bends: tuple = ()  # lateral detour guesses; empty = STATIC_BENDS / TV_BENDS by field kind
    max_iter: int = 500  # Ipopt iteration limit per start
    tol: float = 1e-9  # Ipopt tolerance (tighter than `collocation`)
    bound: bool = True  # static fields: compute the certified lower bound (mintex.physics.lower_bound)
    bound_iterations: int = 1  # slowness corrections of the bound (each one more fast marching)
    checkpoints: bool = True  # record the cheapest coarse solution after each start (SolverOutput.checkpoints)
    # Without the box constraint (Problem.box_constraint false):
    domain_margin: float = 0.25  # the search domain: the workspace grown by this x its longer side a side
    domain_grow: int = 3  # times the margin is doubled while the answer touches the domain's edge
    bound_grid_max: int = 1201  # most nodes a side of the lower bound's grid (its box grows with the cost)


@register
class Reference(Solver):
    name = "reference"
    order, paper_baseline_rank, plot_rank = 3, 0, 5  # ranks: see mintex.run.solvers.Solver
    handles = ("static", "time_varying")
    requires = ("casadi", "skfmm")
    description = ("fine-grid fast marching seed + collocation polish: best-known path; "
                   "static: certified lower bound, gap in the message")
    config_class = ReferenceConfig
    option_bounds = {"N": 2, "N_fine": 2, "max_iter": 1, "fmm_grid": 3, "bound_iterations": 0,
                     "domain_margin": 0.0, "domain_grow": 0, "bound_grid_max": 3}

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        from mintex.methods.transcription import Transcription

        ipopt = {"max_iter": self.cfg.max_iter, "tol": self.cfg.tol}
        self.coarse = Transcription(problem, self.cfg.N, ipopt)
        self.coarse.warm_up()
        self.fine = Transcription(problem, self.cfg.N_fine, ipopt)
        self.fine.warm_up()

    def solve(self, problem: Problem) -> SolverOutput:
        """Without the box constraint the search runs on the workspace grown by ``domain_margin``; an answer
        within one fast-marching spacing of that domain's edge doubles the margin and solves again."""
        import numpy as np

        from mintex.physics.evaluate import wall_clearance
        from mintex.problem.domain import solve_domain

        cfg = self.cfg
        rec = CheckpointRecorder(cfg.checkpoints)  # the clock starts with the solve
        margin, grown = cfg.domain_margin, []
        while True:
            box = solve_domain(problem, margin)
            out, tt, spacing = self._solve_in(problem, box, rec)
            if problem.box_constraint or out.status != "ok":
                break
            clearance = wall_clearance(box, out.trajectory.x)
            out.info.update(domain=[list(r) for r in box], domain_clearance=clearance, domain_grown=grown)
            if clearance >= spacing or len(grown) >= cfg.domain_grow:
                break
            grown.append(margin)
            margin *= 2
        if out.status != "ok":
            return out
        info, res = out.info, out.trajectory
        tv = problem.field.time_varying
        kind = "best-known (multi-start; no bound on time-varying fields)"
        if not problem.box_constraint:
            clear = info["domain_clearance"] >= spacing
            kind = kind.replace("best-known", "best-known without the box constraint" + (
                "" if clear else f" (still at the edge of the domain grown {len(grown)} times)"))
        if not tv:
            fmm_cost = info["fmm_cost"]
            info["fmm_gap"] = (float((fmm_cost - info["nlp_cost"]) / info["nlp_cost"])
                               if np.isfinite(fmm_cost) else None)
            kind = kind.replace("(multi-start; no bound on time-varying fields)", "(fast-marching seeded)")
            if cfg.bound:
                info.update(self._certificate(problem, tt, info["nlp_cost"]))
                kind += f", certified within {info['certified_gap']:.2%} (J* >= {info['lower_bound']:.6g})"
        msg = (f"{kind}: {info['best_start']} polished on N = {info['mesh']} (J_nlp = {info['nlp_cost']:.8g}, "
               f"tf = {res.tf:.5g} s)")
        return SolverOutput("ok", msg, res, out.iterations, info, checkpoints=rec.drop_answer(res))

    def _solve_in(self, problem: Problem, box, rec) -> tuple[SolverOutput, object, float]:
        """The multi-start and polish with the path bounded to ``box``: (the output, its message left to
        :meth:`solve`; the fast marching; its grid spacing)."""
        from mintex.methods import transcription as _nlp
        from mintex.physics import eikonal
        from mintex.problem.domain import grid_points

        cfg, tv = self.cfg, problem.field.time_varying
        self.coarse.set_box(box)
        self.fine.set_box(box)
        tt = eikonal.travel_time(problem, grid_points(cfg.fmm_grid, problem.workspace, box), box=box)
        fmm_path, fmm_cost = eikonal.trace_path(tt, problem), tt.at(problem.start)
        bends = cfg.bends or (TV_BENDS if tv else STATIC_BENDS)
        paths = [("fmm", fmm_path)] + _nlp.start_paths(self.coarse, problem, bends, 0, True)
        _, attempts = _nlp.multistart(self.coarse, problem, paths, record=rec if rec.enabled else None)
        iters = sum(a.result.iterations for a in attempts)
        info = {"starts": _nlp.summary(attempts), "N": cfg.N, "N_fine": cfg.N_fine, "lower_bound": None}
        if not tv:
            info["fmm_cost"] = fmm_cost
        # converged starts, and those rejected only by the heading replay: the fine mesh of the polish decides
        ok = sorted((a for a in attempts if a.result.success or _nlp.replay_rejected(a.result)),
                    key=lambda a: a.result.cost)
        distinct = []  # one per local optimum: costs differing by more than 1e-7 relative
        for a in ok:
            if all(abs(a.result.cost - b.result.cost) > 1e-7 * abs(b.result.cost) for b in distinct):
                distinct.append(a)
        if not distinct:
            last = next((a.result.trajectory for a in reversed(attempts) if a.result.trajectory is not None), None)
            return SolverOutput("failed", _nlp.failure_message(attempts), last, iters, info), tt, tt.spacing
        polished = []  # (coarse attempt, fine result) for every converged polish
        info["polish"] = []
        for a in distinct[: max(1, cfg.polish)]:
            guess = self.fine.guess_from_trajectory(a.result.trajectory)
            res = self.fine.solve(problem.start, problem.goal, guess)
            iters += res.iterations
            info["polish"].append({"start": a.label, "cost_N": a.result.cost, "cost_fine": res.cost,
                                   "converged": res.success})
            if res.success:
                polished.append((a, res))
        coarse = [a for a in distinct if a.result.success]
        if polished:
            best, res = min(polished, key=lambda ar: ar[1].cost)
            mesh = cfg.N_fine
        elif coarse:  # no polish converged: the coarse optimum is still a valid (less accurate) answer
            best, res, mesh = coarse[0], coarse[0].result, cfg.N
        else:
            last = distinct[0].result.trajectory
            return SolverOutput("failed", _nlp.failure_message(attempts), last, iters, info), tt, tt.spacing
        info.update(best_start=best.label, nlp_cost=res.cost, mesh=mesh, tf=res.trajectory.tf)
        return SolverOutput("ok", "", res.trajectory, iters, info), tt, tt.spacing

    def _certificate(self, problem: Problem, tt, cost: float) -> dict:
        """The lower bound of the optimum (:mod:`mintex.physics.lower_bound`): from the seed's fast marching in the
        box; without the box constraint over every path (a grid on a box that leaving cannot pay for)."""
        from mintex.physics.lower_bound import free_lower_bound, lower_bound

        cfg = self.cfg
        if problem.box_constraint:
            lb = lower_bound(problem, tt, iterations=cfg.bound_iterations)
            extra = {}
        else:
            lb = free_lower_bound(problem, cost, cfg.fmm_grid, cfg.bound_iterations, cfg.bound_grid_max)
            extra = {"bound_box": [list(r) for r in lb.box], "bound_grid": lb.grid, "bound_inside": lb.inside,
                     "bound_leave": lb.leave}
        return {"lower_bound": lb.value, "certified_gap": float((cost - lb.value) / cost),
                "bound_ratio_min": lb.ratio_min, "bound_s": lb.seconds, **extra}
