"""Test-only solvers with known answers and known failure modes (load with MINTEX_SOLVERS=tests.fake_solvers).

- ``fake-line``: the straight line at speed v (the exact optimum of a uniform field,
  cost (lam + base) |xf - x0| / v).
- ``fake-arc``: a circular arc bulging left by a half-angle of 0.3 rad (feasible, longer:
  cost (lam + base) * arc / v in a uniform field).
- ``fake-slow``: the straight line after sleeping $MINTEX_FAKE_SLEEP seconds (default 0.25).
- ``fake-static``: the straight line, static fields only (skipped on time-varying ones).
- ``fake-hang`` sleeps forever, ``fake-crash`` raises, ``fake-die`` kills its own process,
  ``fake-buildfail`` raises while building.
- ``fake-spawn`` does what a Gekko solve does and then hangs: makes a folder with
  ``tempfile.mkdtemp`` (a file in it), starts a grandchild process (a sleeping Python) and waits
  for it.  With option ``record=FILE`` it first writes ``{"pid", "grandchild", "tmp"}`` there as JSON.
- ``fake-noisy`` (stochastic per solve) and ``fake-trained`` (stochastic at build, conditioned; registered
  only with $MINTEX_FAKE_CONDITIONED set): an arc whose bend follows option ``seed``, so rows show which
  seed a repeat got.
- ``fake-checkpoints``: the straight line with two intermediate answers (when mintex.problem.trajectory has
  ``Checkpoint``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run.solvers import Solver, register

ARC_HALF_ANGLE = 0.3


def line(problem, n: int = 41) -> Trajectory:
    d = problem.xf - problem.x0
    dist = float(np.linalg.norm(d))
    s = np.linspace(0.0, 1.0, n)
    return Trajectory(s * dist / problem.speed, problem.x0 + s[:, None] * d,
                      np.full(n, np.arctan2(d[1], d[0])))


def arc(problem, theta: float = ARC_HALF_ANGLE, n: int = 81) -> Trajectory:
    """Constant-speed circular arc from start to goal; heading turns from psi0 - theta to psi0 + theta."""
    d = problem.xf - problem.x0
    chord = float(np.linalg.norm(d))
    radius = chord / (2 * np.sin(theta))
    length = 2 * radius * theta
    psi0 = np.arctan2(d[1], d[0]) - theta
    s = np.linspace(0.0, 1.0, n)
    psi = psi0 + 2 * theta * s
    # x(s) = x0 + R (sin psi - sin psi0, -(cos psi - cos psi0))
    x = problem.x0 + radius * np.column_stack([np.sin(psi) - np.sin(psi0), -(np.cos(psi) - np.cos(psi0))])
    return Trajectory(s * length / problem.speed, x, psi)


class _Fake(Solver):
    presets = ("default", "smoke")
    description = "test-only"

    def solve(self, problem):
        return SolverOutput("ok", "straight line", line(problem), iterations=1)


@register
class FakeLine(_Fake):
    name = "fake-line"


@register
class FakeArc(_Fake):
    name = "fake-arc"

    def solve(self, problem):
        return SolverOutput("ok", "circular arc", arc(problem), iterations=2)


@register
class FakeSlow(_Fake):
    name = "fake-slow"

    def __init__(self, problem, preset=None, options=None):
        super().__init__(problem, preset, options)
        time.sleep(0.05)

    def solve(self, problem):
        time.sleep(float(os.environ.get("MINTEX_FAKE_SLEEP", "0.25")))
        return SolverOutput("ok", "straight line (slow)", line(problem), iterations=3)


@register
class FakeStatic(_Fake):
    name = "fake-static"
    handles = ("static",)


@register
class FakeHang(_Fake):
    name = "fake-hang"

    def solve(self, problem):
        while True:
            time.sleep(1.0)


@register
class FakeSpawn(_Fake):
    name = "fake-spawn"

    def solve(self, problem):
        tmp = tempfile.mkdtemp(suffix="gk_model0")
        with open(os.path.join(tmp, "model.apm"), "w") as fh:
            fh.write("Model\nEnd Model\n")
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
        record = self.options.get("record")
        if record:
            info = {"pid": os.getpid(), "grandchild": child.pid, "tmp": tmp}
            with open(f"{record}.part", "w") as fh:
                json.dump(info, fh)
            os.replace(f"{record}.part", record)
        child.wait()
        return SolverOutput.failed("grandchild exited")


@register
class FakeCrash(_Fake):
    name = "fake-crash"

    def solve(self, problem):
        raise RuntimeError("fake solver raised on purpose")


@register
class FakeDie(_Fake):
    name = "fake-die"

    def solve(self, problem):
        os._exit(3)


@register
class FakeBuildFail(_Fake):
    name = "fake-buildfail"

    def __init__(self, problem, preset=None, options=None):
        super().__init__(problem, preset, options)
        raise RuntimeError("fake build failure")


def _seeded_angle(seed) -> float:
    """An arc half-angle in [0.1, 0.4) that depends on the seed (a stand-in for a seed-dependent answer)."""
    return 0.1 + 0.3 * (int(seed) % 997) / 997


@register
class FakeNoisy(_Fake):
    """Stochastic per solve: the arc's bend follows option ``seed`` (default 0)."""

    name = "fake-noisy"
    seed_option = "seed"
    seed_at_solve = True  # a repeat's seed reaches one build through reseed

    def solve(self, problem):
        return SolverOutput("ok", "seeded arc", arc(problem, _seeded_angle(self.options.get("seed", 0))),
                            iterations=1)


@register
class FakeNoisyBuilt(FakeNoisy):
    """fake-noisy built anew for every seed (the default for a stochastic solver)."""

    name = "fake-noisy-built"
    seed_at_solve = False


class FakeTrained(_Fake):
    """Stochastic at build time, like a conditioned network: "trains" with option ``seed`` once, then
    answers every pair with the bend the seed gave."""

    name = "fake-trained"
    seed_option = "seed"
    conditioned = True

    def __init__(self, problem, preset=None, options=None):
        super().__init__(problem, preset, options)
        self.theta = _seeded_angle(self.options.get("seed", 0))

    def solve(self, problem):
        return SolverOutput("ok", "trained arc", arc(problem, self.theta), iterations=1)


if os.environ.get("MINTEX_FAKE_CONDITIONED"):  # only where asked: the registry keeps its real conditioned list
    register(FakeTrained)


try:
    from mintex.problem.trajectory import Checkpoint
except ImportError:  # checkpoints not in this tree: fake-checkpoints is not registered
    Checkpoint = None

if Checkpoint is not None:
    @register
    class FakeCheckpoints(_Fake):
        """The straight line, with two intermediate answers: a wide arc, then a shallow one."""

        name = "fake-checkpoints"

        def solve(self, problem):
            cps = [Checkpoint(0.01, arc(problem, 0.6), "iter 1"), Checkpoint(0.02, arc(problem, 0.2), "iter 2")]
            return SolverOutput("ok", "line after two arcs", line(problem), iterations=3, checkpoints=cps)


@register
class FakeGrownBox(_Fake):
    """``collocation`` solved in the box grown by 0.98 x the miss tolerance and handed in as an answer of the
    true box-constrained problem: it is feasible (its excursion is within the tolerance) and cheaper than the
    box's optimum where that rides a wall.  The evaluator must not let it set a trial's best."""

    name = "fake-grown-box"

    def solve(self, problem):
        import dataclasses

        from baselines.collocation import Collocation
        from mintex.physics.evaluate import miss_tolerance
        from mintex.problem.domain import grown

        wider = dataclasses.replace(problem, workspace=grown(problem.workspace,
                                                             0.98 * miss_tolerance(problem.workspace)))
        out = Collocation(wider, "fast").solve(wider)
        return SolverOutput(out.status, "collocation in a grown box", out.trajectory, out.iterations)


@register
class FakeCounted(_Fake):
    """The straight line after 0.15 s, leaving one marker file per solve in $MINTEX_FAKE_MARKERS (named by the
    pair's start), so a test can count how often each pair was solved."""

    name = "fake-counted"

    def solve(self, problem):
        folder = os.environ.get("MINTEX_FAKE_MARKERS")
        if folder:
            name = f"{problem.start[0]:.9g}_{problem.start[1]:.9g}_{os.getpid()}_{time.time_ns()}"
            open(os.path.join(folder, name), "w").close()
        time.sleep(0.15)
        return SolverOutput("ok", "straight line (counted)", line(problem), iterations=1)
