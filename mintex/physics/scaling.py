"""Units and symmetries of a problem: the copy every solver works on, and the transformations
that leave the answer unchanged.

**Units.**  :func:`nondimensional` rescales a problem (:func:`units`) so that its length, time and
running-cost scales are the paper's (L = 30 m, T = 3 s, R = 1), where the solvers' tolerances were
tuned.  The factors are the exact ratios, not a nearby power of two: every solver then sees the same
numbers (to rounding) in any units, so a solver whose tolerances or starts are absolute (Ipopt's are)
still answers alike; a copy within 1e-12 of the paper's scales is solved as given, so the paper's
problems (and problems a power of two away, bit for bit) are unchanged.
**Symmetries** (the metamorphic tests): :func:`rescaled`, :func:`rotated`, :func:`reflected`,
:func:`reversed_endpoints` and :func:`shifted`, composed by :class:`Symmetry`.

See docs/benchmark.md (The solver contract: Units, Symmetries).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mintex.problem.spec import RBF, Field, Problem
from mintex.problem.trajectory import SolverOutput, Trajectory

# The paper's problem (mintex/problem/data/paper_field.json): 30 m workspace side, v = 10 m/s, lam + min c = 1.
PAPER_LENGTH = 30.0
PAPER_TIME = 3.0
PAPER_RATE = 1.0
SNAP = 1e-12  # a factor within this of 1 is 1: the copy of a copy is itself


def length_scale(workspace) -> float:
    """The longer side of the workspace box (metres)."""
    (a, b), (c, d) = workspace
    return float(max(b - a, d - c))


def time_scale(problem: Problem) -> float:
    """L / v: the time to fly the workspace's longer side."""
    return length_scale(problem.workspace) / problem.speed


def rate_scale(problem: Problem) -> float:
    """lam + (lower bound of the threat): the least running cost; where that is 0 (lam = 0 on a field of
    positive peaks on no base, :meth:`mintex.problem.spec.Field.positive_peaks`), the field's level (its highest
    peak's |scale * a0|)."""
    low = problem.lam + problem.field.lower_bound()
    return low if low > 0 else problem.lam + problem.field.level


def factor(ratio: float) -> float:
    """``ratio``, or exactly 1 when it is within :data:`SNAP` of 1 (so copying a copy changes nothing)."""
    if not (math.isfinite(ratio) and ratio > 0):
        raise ValueError(f"scale ratio {ratio!r}: must be a finite positive number")
    return 1.0 if abs(ratio - 1.0) <= SNAP else ratio


@dataclass(frozen=True)
class Scale:
    """Physical = scaled x factor: lengths ``length``, times ``time``, running costs ``rate``
    (so the cost J scales by time * rate and the co-state dJ/dx by time * rate / length)."""

    length: float = 1.0
    time: float = 1.0
    rate: float = 1.0

    @property
    def identity(self) -> bool:
        return self.length == 1.0 and self.time == 1.0 and self.rate == 1.0

    @property
    def cost(self) -> float:
        return self.time * self.rate

    def to_physical(self, out: SolverOutput) -> SolverOutput:
        """The answer of the scaled problem in the physical problem's units (the same object when
        the factors are 1).  ``info`` and ``message`` stay the solver's own, for the scaled copy;
        ``info["nondimensional"]`` then records the factors and the message says so."""
        if self.identity:
            return out
        traj = out.trajectory
        if traj is not None:
            p = None if traj.p is None else traj.p * (self.cost / self.length)
            traj = Trajectory(traj.t * self.time, traj.x * self.length, traj.psi, p)
        info = {**out.info, "nondimensional": dataclasses.asdict(self)}
        note = f"[numbers below in solver units: x{self.length:g} m, x{self.time:g} s, J x{self.cost:g}] "
        return dataclasses.replace(out, trajectory=traj, info=info,
                                   message=f"{note}{out.message}" if out.message else out.message)


def units(problem: Problem) -> Scale:
    """The factors between the problem's units and the paper's (exactly 1 for the paper's problems):
    what :func:`nondimensional` divides by."""
    return Scale(factor(length_scale(problem.workspace) / PAPER_LENGTH),
                 factor(time_scale(problem) / PAPER_TIME),
                 factor(rate_scale(problem) / PAPER_RATE))


def nondimensional(problem: Problem) -> tuple[Problem, Scale]:
    """The problem in the paper's units (see module docstring) and the factors that map
    its answer back; ``problem`` itself and ``Scale()`` when the factors are 1."""
    scale = units(problem)
    if scale.identity:
        return problem, scale
    return rescaled(problem, 1.0 / scale.length, 1.0 / scale.time, 1.0 / scale.rate), scale


def rescaled(problem: Problem, length: float, time: float = 1.0, rate: float = 1.0) -> Problem:
    """The same problem in other units: every length times ``length``, every time times ``time``,
    every running cost (lam, c) times ``rate``; the optimal cost becomes J * time * rate.

    Centres and the workspace scale by ``length``, Lambda by 1 / length^2, v by length / time.
    Time-varying peaks w(t) = (a0/2)(1.5 + cos(a0 t)) keep their shape in the new time with
    a0 / time and the field's scale times rate * time; moving peaks keep a0, their frequencies become
    omega / time and their centre offsets scale by ``length``."""
    for name, k in (("length", length), ("time", time), ("rate", rate)):
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f"{name} = {k!r}: must be a finite positive number")
    f = problem.field
    tv = f.time_varying and not f.moving  # the paper's law: a0 is the weight and the frequency
    peaks = tuple(RBF(r.a0 / time if tv else r.a0, _times(r.center, length),
                      _matrix(np.asarray(r.Lambda) / (length * length)),
                      None if r.motion is None else r.motion.scaled(length, time)) for r in f.rbf)
    if f.grid is not None:  # c = base + scale s(x, t): the values keep, the axes and frame times scale
        field = Field(f.kind, (), f.base * rate, f.scale * rate, f.grid.scaled(length, time))
    else:
        field = Field(f.kind, peaks, f.base * rate, f.scale * rate * (time if tv else 1.0))
    return Problem(tuple(_times(w, length) for w in problem.workspace), problem.speed * length / time,
                   problem.lam * rate, field, _times(problem.start, length), _times(problem.goal, length),
                   problem.box_constraint)


def rotated(problem: Problem, quarter_turns: int) -> Problem:
    """The problem turned by quarter_turns x 90 degrees about the origin (exact: swaps and negations)."""
    out = problem
    for _ in range(quarter_turns % 4):
        out = _linear_map(out, lambda v: (-v[1], v[0]), np.array([[0.0, -1.0], [1.0, 0.0]]),
                          lambda box: ((-box[1][1], -box[1][0]), box[0]))
    return out


def reflected(problem: Problem) -> Problem:
    """The mirror image in the x2 axis (x1 -> -x1)."""
    return _linear_map(problem, lambda v: (-v[0], v[1]), np.array([[-1.0, 0.0], [0.0, 1.0]]),
                       lambda box: ((-box[0][1], -box[0][0]), box[1]))


def reversed_endpoints(problem: Problem) -> Problem:
    """Start and goal swapped (the same optimal cost on static fields only)."""
    return dataclasses.replace(problem, start=problem.goal, goal=problem.start)


def shifted(problem: Problem, k: float) -> Problem:
    """c + k with lam - k (the same running cost lam + c); needs lam >= k."""
    if k > problem.lam:
        raise ValueError(f"shift {k!r}: must be <= lam = {problem.lam!r}")
    return dataclasses.replace(problem, lam=problem.lam - k,
                               field=dataclasses.replace(problem.field, base=problem.field.base + k))


@dataclass(frozen=True)
class Symmetry:
    """Lengths and speed times ``k`` (so J and tf are unchanged), ``turns`` quarter turns, the mirror
    image, start and goal swapped (static fields), c + ``shift`` with lam - ``shift``: in that order."""

    k: float = 1.0
    turns: int = 0
    mirror: bool = False
    reverse: bool = False
    shift: float = 0.0

    def __call__(self, problem: Problem) -> Problem:
        out = rotated(rescaled(problem, self.k) if self.k != 1.0 else problem, self.turns)
        out = reflected(out) if self.mirror else out
        out = reversed_endpoints(out) if self.reverse else out
        return shifted(out, self.shift) if self.shift else out

    def __str__(self) -> str:
        parts = ([f"x{self.k:g}"] if self.k != 1.0 else []) + ([f"turn {90 * (self.turns % 4)}"]
                                                               if self.turns % 4 else [])
        parts += ["mirror"] * self.mirror + ["reverse"] * self.reverse + ([f"shift {self.shift:g}"]
                                                                         if self.shift else [])
        return ", ".join(parts) or "identity"


def _linear_map(problem: Problem, point, matrix: np.ndarray, box) -> Problem:
    """Apply the orthogonal map x -> matrix x (``point`` does it on a pair exactly) to the field,
    endpoints and workspace (``box`` maps the box)."""
    f = problem.field
    peaks = tuple(RBF(r.a0, point(r.center), _matrix(matrix @ np.asarray(r.Lambda) @ matrix.T),
                      None if r.motion is None else r.motion.mapped(matrix)) for r in f.rbf)
    field = dataclasses.replace(f, rbf=peaks, grid=None if f.grid is None else f.grid.mapped(matrix))
    return Problem(box(problem.workspace), problem.speed, problem.lam, field,
                   point(problem.start), point(problem.goal), problem.box_constraint)


def _times(pair, k: float) -> tuple[float, float]:
    return (float(pair[0] * k), float(pair[1] * k))


def _matrix(m) -> tuple[tuple[float, float], tuple[float, float]]:
    m = np.asarray(m, dtype=float)
    return ((float(m[0, 0]), float(m[0, 1])), (float(m[1, 0]), float(m[1, 1])))
