"""The single-pair PINN solver ``pinn``: one training per endpoint pair.

    python -m mintex.solve problem.json --solver pinn [--preset fast|paper|smoke] [--option KEY=VALUE]

Presets (configs in :mod:`mintex.pinn.single`, every option documented there and in
docs/pinn.md): ``fast`` (default, ours), ``paper`` (the seed paper's recipe),
``smoke`` (a few seconds, for smoke runs).  Unknown options are rejected at build.
"""

from __future__ import annotations

import dataclasses
import math

from mintex.options import OptionError
from mintex.problem import Problem
from mintex.solvers import Solver, register
from mintex.trajectory import SolverOutput, Trajectory


@register
class PinnSolver(Solver):
    name = "pinn"
    handles = ("static", "time_varying")
    requires = ("torch",)
    presets = ("fast", "paper", "smoke")
    description = "PINN on the PMP conditions, trained per pair (fast: ours; paper: the seed paper's)"

    @classmethod
    def check_options(cls, preset, options):
        from mintex.pinn.single import make_config

        cfg = make_config(preset or cls.presets[0], options)
        if cfg.device == "cuda":
            import torch

            if not torch.cuda.is_available():
                raise OptionError("option device='cuda': CUDA is not available (use auto or cpu)")
        return cfg

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        self.cfg = self.check_options(self.preset, self.options)

    def config(self) -> dict:
        d = dataclasses.asdict(self.cfg)
        for k in ("detours", "s_detours"):
            if k in d:
                d[k] = list(d[k])
        return {"preset": self.preset, **d}

    def solve(self, problem: Problem) -> SolverOutput:
        from mintex.pinn.single import train

        if math.dist(problem.x0, problem.xf) < 1e-9:
            return SolverOutput.failed("start and goal coincide")
        try:
            res = train(problem, self.preset, self.cfg)
        except (FloatingPointError, RuntimeError) as exc:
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
        info = {"train_time_s": res.train_time_s, "converged": res.converged, "terms": res.terms,
                **{k: v for k, v in res.info.items()}}
        return SolverOutput("ok", msg, traj, iterations=res.epochs, info=info)
