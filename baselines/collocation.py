"""`collocation`: direct Hermite-Simpson collocation with CasADi Opti + Ipopt, multi-start.

The NLP (:mod:`mintex.methods.transcription`) is built once per field; each endpoint pair is solved from
labelled guesses (``fmm``, ``straight``, ``bend+b`` / ``bend-b``) and the cheapest converged solution
is returned, with co-states from the defect multipliers.  Presets: ``default`` solves every start,
``fast`` stops at the first that converges.

    python -m mintex.solve problem.json --solver collocation [--preset fast]
        [--option N=200] [--option mesh_check=true] [--option 'bends=[0.3,-0.3,0.6]']

See docs/classical.md (``collocation``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder, SolverOutput
from mintex.run.options import OptionError
from mintex.run.solvers import Solver, register


@dataclass
class CollocationConfig:
    N: int = 100  # mesh intervals; HS with N = 100 is within ~1e-6 relative of N = 200 on the paper field
    bends: tuple = (0.3, -0.3)  # lateral detour guesses; +-0.3 reaches the side basins of a central peak
    straight: bool = True  # also start from the straight line (the obvious guess; cheap)
    fmm_grid: int = 101  # grid of the fast-marching seed (0 = no seed); 101^2 takes ~15 ms
    fmm_time_varying: bool = True  # seed time-varying fields from the time-averaged field too
    fallback_only: bool = False  # stop at the first converged start (preset "fast")
    # ... but on time-varying fields try every start all the same: there the first converged start misses the
    # cheapest extremal more often (box-constrained paper-time-varying, fast: 4 of 50 pairs, 2.8-12 % dearer)
    all_starts_time_varying: bool = True
    mesh_check: bool = False  # re-solve the best solution at 2N and report the cost change
    max_iter: int = 200  # Ipopt iteration limit per start (converged starts mostly take 10-60)
    tol: float = 1e-8  # Ipopt tolerance
    checkpoints: bool = True  # record the best solution after each start (SolverOutput.checkpoints)
    sweep: tuple = ()  # coarser meshes solved first, warm-started in turn, as checkpoints (e.g. [10, 25, 50])
    # A start whose headings do not replay to the goal is solved again on refine x N (0: never), from its own
    # solution (built on first need): sharp turns and wall-riding stretches need the finer mesh.
    refine: int = 4


@register
class Collocation(Solver):
    name = "collocation"
    order, paper_baseline_rank, plot_rank = 0, 3, 6  # ranks: see mintex.run.solvers.Solver
    handles = ("static", "time_varying")
    requires = ("casadi", "skfmm")
    description = "CasADi/Ipopt Hermite-Simpson collocation, free tf, multi-start (fmm, straight, bends)"
    config_class = CollocationConfig
    preset_overrides = {"default": {}, "fast": {"fallback_only": True}}
    option_bounds = {"N": 2, "max_iter": 1, "fmm_grid": 0, "refine": 0}

    @classmethod
    def validate(cls, cfg):
        """Sweep meshes are integers in [2, N) (stored as ints)."""
        if any(not float(n).is_integer() or not 2 <= n < cfg.N for n in cfg.sweep):
            raise OptionError(f"option sweep = {list(cfg.sweep)}: mesh sizes must be integers in [2, N = {cfg.N})")
        cfg.sweep = tuple(int(n) for n in cfg.sweep)

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        from mintex.methods.transcription import Transcription

        self.ipopt = ipopt = {"max_iter": self.cfg.max_iter, "tol": self.cfg.tol}
        self.nlp = Transcription(problem, self.cfg.N, ipopt)
        self.nlp.warm_up()
        self.sweep = []
        for n in sorted(set(self.cfg.sweep)) if self.cfg.checkpoints else ():
            self.sweep.append(Transcription(problem, n, ipopt))
            self.sweep[-1].warm_up()
        self.nlp2 = None
        if self.cfg.mesh_check:
            self.nlp2 = Transcription(problem, 2 * self.cfg.N, ipopt)
            self.nlp2.warm_up()

    def _refined(self):
        """The refine x N transcription, built once on first need (its build is part of that solve's time)."""
        if getattr(self, "_fine", None) is None:
            from mintex.methods.transcription import Transcription

            self._fine = Transcription(self.problem, self.cfg.refine * self.cfg.N, self.ipopt)
        return self._fine

    def solve(self, problem: Problem) -> SolverOutput:
        from mintex.methods import transcription as _nlp

        cfg = self.cfg
        tv = problem.field.time_varying
        use_fmm = cfg.fmm_grid > 0 and (not tv or cfg.fmm_time_varying)
        # The fast-marching seed goes first on time-varying fields too (the field's time average is only
        # a heuristic there, but measured on 12 pairs of the paper's field it converged in 11 instead of
        # 26 median iterations and to an equal or cheaper extremal on every pair than the straight line).
        rec = CheckpointRecorder(cfg.checkpoints)
        paths = _nlp.start_paths(self.nlp, problem, cfg.bends, cfg.fmm_grid if use_fmm else 0, cfg.straight)
        if self.sweep and paths:
            _nlp.mesh_sweep(self.sweep, problem, paths[0][1], rec)
        fallback = cfg.fallback_only and not (tv and cfg.all_starts_time_varying)
        best, attempts = _nlp.multistart(self.nlp, problem, paths, fallback, rec if rec.enabled else None,
                                         self._refined if cfg.refine > 1 else None)
        rec.drop_answer(best.result.trajectory if best is not None else None)
        iters = sum(a.result.iterations for a in attempts)
        info = {"starts": _nlp.summary(attempts), "N": cfg.N}
        if best is None:
            last = next((a.result.trajectory for a in reversed(attempts) if a.result.trajectory is not None), None)
            return SolverOutput("failed", _nlp.failure_message(attempts), last, iters, info,
                                checkpoints=rec.checkpoints)
        info.update(best_start=best.label, nlp_cost=best.result.cost, tf=best.result.trajectory.tf)
        if self.nlp2 is not None:
            t0 = time.perf_counter()
            fine = self.nlp2.solve(problem.start, problem.goal,
                                   self.nlp2.guess_from_trajectory(best.result.trajectory))
            rel = (best.result.cost - fine.cost) / fine.cost if fine.success else float("nan")
            info["mesh_check"] = {"N": cfg.N, "cost_N": best.result.cost, "cost_2N": fine.cost,
                                  "rel_change": rel, "converged_2N": fine.success,
                                  "wall_s": time.perf_counter() - t0}
        n_ok = sum(a.result.success for a in attempts)
        msg = (f"best of {n_ok}/{len(attempts)} converged starts: {best.label} "
               f"(J_nlp = {best.result.cost:.6g}, tf = {best.result.trajectory.tf:.4g} s)")
        return SolverOutput("ok", msg, best.result.trajectory, iters, info, checkpoints=rec.checkpoints)
