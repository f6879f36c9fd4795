"""Solvers used by the registry and CLI tests (loaded with MINTEX_SOLVERS=tests.example_solvers).

``straight-line`` is also the smallest complete example of a user solver (README,
"Add your own solver")."""

import time

import numpy as np

from mintex.solvers import Solver, register
from mintex.trajectory import SolverOutput, Trajectory


@register
class StraightLine(Solver):
    name = "straight-line"
    description = "the straight line at full speed (a baseline, optimal only in uniform fields)"
    presets = ("default", "slow")

    def solve(self, problem):
        if self.preset == "slow":
            time.sleep(float(self.options.get("sleep", 60)))
        tf = problem.distance / problem.speed
        t = np.linspace(0.0, tf, 101)
        x = problem.x0 + np.outer(t / tf, problem.xf - problem.x0)
        d = problem.xf - problem.x0
        return SolverOutput("ok", "straight line", Trajectory(t, x, np.full(t.size, np.arctan2(d[1], d[0]))))


@register
class NeedsMissingDependency(Solver):
    name = "needs-missing-dep"
    requires = ("a_module_that_does_not_exist_4711",)
    description = "listed as unavailable"

    def solve(self, problem):  # pragma: no cover - never available
        raise AssertionError
