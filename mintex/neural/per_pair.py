"""Solver adapters of the per-pair network recipes (:mod:`mintex.neural.recipes`).

    python -m mintex.solve problem.json --solver pinn [--preset fast|paper|smoke] [--option KEY=VALUE]
    python -m mintex.solve problem.json --solver neural-direct [--option KEY=VALUE]

``pinn``: a network trained on the PMP conditions (the paper's loss family), every
parameter by that loss; with ``keep_best`` (the fast preset) it returns its cheapest checkpoint whose
replay is feasible (:func:`mintex.neural.pinn.keep.keep_best`), not simply the last.  ``neural-direct``: a
direct method whose path is a network, co-states fitted to the frozen path afterwards (not a PINN).
docs/pinn.md has both.
"""

from __future__ import annotations

from mintex.problem.spec import Problem
from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run.solvers import Solver, register


class _PerPairNetwork(Solver):
    handles = ("static", "time_varying")
    seed_option = "seed"  # torch seed of each training (mintex.run.solvers.Solver)
    seed_at_solve = True  # each solve trains from scratch: the seed can change between solves
    requires = ("torch",)
    method = "pinn"

    @classmethod
    def check_options(cls, preset, options):
        """The recipe's config (:func:`mintex.neural.recipes.make_config`: its class and presets by method)."""
        from mintex.neural.recipes import make_config

        return make_config(preset or cls.presets[0], options, cls.method)

    def solve(self, problem: Problem) -> SolverOutput:
        from mintex.neural.recipes import train

        if problem.distance < 1e-9:
            return SolverOutput.failed("start and goal coincide")
        try:
            res = train(problem, self.preset, self.cfg, self.method)
        except (FloatingPointError, RuntimeError, ValueError) as exc:
            return SolverOutput.failed(f"training failed: {exc}")
        traj = Trajectory(res.t, res.x, res.psi, res.p)
        reason = traj.check()
        if reason:
            return SolverOutput.failed(f"training gave an unusable trajectory: {reason}",
                                       terms=res.terms, epochs=res.epochs)
        if self.preset == "paper":
            msg = "converged (tol reached)" if res.converged else "stopped at the epoch limit without reaching tol"
        else:
            msg = f"trained ({res.epochs} optimizer steps)"
        info = {"train_time_s": res.train_time_s, "converged": res.converged, "terms": res.terms, **res.info}
        if info.get("kept", "final") != "final":  # keep_best (fast): chosen in training, its replays in this CPU
            msg += f"; answer: the checkpoint '{info['kept']}' (the cheapest feasible replay)"
        return SolverOutput("ok", msg, traj, iterations=res.epochs, info=info, checkpoints=res.checkpoints)


@register
class PinnSolver(_PerPairNetwork):
    name = "pinn"
    order, plot_rank = 4, 2  # ranks: see mintex.run.solvers.Solver
    pontryagin, box_kinds = True, ()  # the box is a penalty on its path, not a wall-riding search
    presets = ("fast", "paper", "smoke")
    description = ("PINN trained per pair on the PMP conditions L1-L10, every parameter by that loss "
                   "(fast: ours; paper: our reading of the seed paper's recipe, with annealing, that reproduces "
                   "the authors' published pair)")


@register
class NeuralDirectSolver(_PerPairNetwork):
    name = "neural-direct"
    order = 6  # ranks: see mintex.run.solvers.Solver
    method = "neural-direct"
    presets = ("default", "smoke")
    description = ("direct method with a neural path: minimizes the exposure J over the network path, "
                   "then fits heading and co-state nets to the frozen path (not a PINN)")
