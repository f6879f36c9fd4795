"""Solvers used by the registry and CLI tests (loaded with MINTEX_SOLVERS=tests.example_solvers).

``straight-line`` is also the smallest complete example of a user solver (README,
"Add your own solver")."""

import time
from dataclasses import dataclass

import numpy as np

from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run.solvers import Solver, register


@dataclass
class StraightLineConfig:
    n: int = 101  # samples of the returned path
    sleep: float = 0.0  # seconds to wait before answering (preset slow: a solver that outlasts a timeout)


@register
class StraightLine(Solver):
    name = "straight-line"
    description = "the straight line at full speed (a baseline, optimal only in uniform fields)"
    config_class = StraightLineConfig
    preset_overrides = {"default": {}, "slow": {"sleep": 60.0}}
    option_bounds = {"n": 2, "sleep": 0.0}

    def solve(self, problem):
        time.sleep(self.cfg.sleep)
        tf = problem.distance / problem.speed
        t = np.linspace(0.0, tf, self.cfg.n)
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
