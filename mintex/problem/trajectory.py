"""What every solver returns: a trajectory (t, x, psi[, p]) plus a status.

Solvers never score themselves; :mod:`mintex.physics.evaluate` does, identically for all.
A solver that has intermediate answers (a network during training, a multi-start, a
refinement) also returns them as :class:`Checkpoint` s, collected by a
:class:`CheckpointRecorder` that keeps its own CPU time out of the checkpoints' clock.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

STATUSES = ("ok", "failed", "timeout")


@dataclass
class Trajectory:
    """Samples of one trajectory: times t (n,) from 0 to tf, positions x (n, 2),
    headings psi (n,) in radians, and co-states p (n, 2) when the method has them."""

    t: np.ndarray  # (n,)
    x: np.ndarray  # (n, 2)
    psi: np.ndarray  # (n,)
    p: np.ndarray | None = None  # (n, 2)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float).reshape(-1)
        self.x = np.asarray(self.x, dtype=float).reshape(-1, 2)
        self.psi = np.asarray(self.psi, dtype=float).reshape(-1)
        if self.p is not None:
            self.p = np.asarray(self.p, dtype=float).reshape(-1, 2)

    @property
    def tf(self) -> float:
        return float(self.t[-1] - self.t[0])

    def check(self) -> str | None:
        """Why this trajectory cannot be scored, or None when it can."""
        n = self.t.size
        if n < 2:
            return "trajectory has fewer than 2 points"
        if self.x.shape[0] != n or self.psi.size != n or (self.p is not None and self.p.shape[0] != n):
            return "trajectory arrays have different lengths"
        arrays = [self.t, self.x, self.psi] + ([self.p] if self.p is not None else [])
        if not all(np.isfinite(a).all() for a in arrays):
            return "trajectory contains non-finite values"
        if abs(self.t[0]) > 1e-9:
            return f"trajectory must start at t = 0 (got {self.t[0]:.3g})"
        if np.any(np.diff(self.t) <= 0):
            return "trajectory times are not strictly increasing"
        return None

    def to_dict(self) -> dict:
        d = {"t": self.t.tolist(), "x": self.x.tolist(), "psi": self.psi.tolist()}
        d["p"] = None if self.p is None else self.p.tolist()
        return d

    @staticmethod
    def from_dict(d: dict) -> Trajectory:
        return Trajectory(d["t"], d["x"], d["psi"], d.get("p"))


@dataclass
class Checkpoint:
    """An intermediate answer: the solver's CPU seconds since the start of the solve when it
    existed, its trajectory and a label (e.g. "epoch 500", "N=20", "start fmm")."""

    cpu_s: float
    trajectory: Trajectory
    label: str = ""


class CheckpointRecorder:
    """Collects checkpoints of one solve.  ``cpu_s`` counts CPU seconds since the recorder was made
    (``clock``: this process's by default; a solver whose work runs in child processes passes one that
    counts theirs too), less the time spent making checkpoints, so recording does not move the clock of
    the answers after it.  A disabled recorder calls nothing."""

    def __init__(self, enabled: bool = True, clock: Callable[[], float] = time.process_time):
        self.enabled = bool(enabled)
        self.checkpoints: list[Checkpoint] = []
        self._clock = clock
        self._t0 = clock()
        self._spent = 0.0

    def cpu_s(self) -> float:
        return self._clock() - self._t0 - self._spent

    def add(self, label: str, make: Callable[[], Trajectory | None]) -> None:
        """Record ``make()`` (a Trajectory, or None for no answer yet) under ``label``; unusable
        trajectories (:meth:`Trajectory.check`) are skipped."""
        if not self.enabled:
            return
        now, c0 = self.cpu_s(), self._clock()
        traj = make()
        if traj is not None and traj.check() is None:
            self.checkpoints.append(Checkpoint(now, traj, label))
        self._spent += self._clock() - c0

    def drop_answer(self, answer: Trajectory | None) -> list[Checkpoint]:
        """The checkpoints without a last one that is ``answer`` itself (SolverOutput.trajectory)."""
        if self.checkpoints and answer is not None and self.checkpoints[-1].trajectory is answer:
            self.checkpoints.pop()
        return self.checkpoints


class SolverError(ValueError):
    """A failure a solver states in the user's terms (a checkpoint for another field, an unusable option
    value found while building): raised, its text becomes the output's message as it is (SolverOutput.crashed),
    unlike any other exception's."""


@dataclass
class SolverOutput:
    """A solver's answer: status ok|failed|timeout, a message, the trajectory (None
    when it has none), its iteration count, any solver-specific information and the
    intermediate answers (:class:`Checkpoint`, CPU-ordered, the final answer not among them)."""

    status: str
    message: str = ""
    trajectory: Trajectory | None = None
    iterations: int | None = None
    info: dict = field(default_factory=dict)
    checkpoints: list[Checkpoint] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @staticmethod
    def failed(message: str, **info) -> SolverOutput:
        return SolverOutput("failed", message, None, info=info)

    @staticmethod
    def crashed(exc: BaseException, stage: str = "solve") -> SolverOutput:
        """A ``failed`` output for an exception a solver let escape.  The message names the exception's type
        and where it was raised, never its text (a library's internals mean nothing to the user: a solver
        states a failure in the problem's terms itself); the text and traceback are kept in ``info``.  A
        :class:`SolverError` is a stated failure: its text is the message."""
        error = crash_error(exc)
        if error is None:
            return SolverOutput.failed(crash_message(exc, stage))
        return SolverOutput.failed(crash_message(exc, stage), error=error,
                                   traceback="".join(traceback.format_exception(exc))[-2000:])


def crash_error(exc: BaseException) -> str | None:
    """The text a row's ``error`` keeps of an escaped exception (None for a :class:`SolverError`, whose text
    is the message itself)."""
    return None if isinstance(exc, SolverError) else f"{type(exc).__name__}: {exc}"[:500]


def crash_message(exc: BaseException, stage: str = "solve") -> str:
    """'<stage> failed: <its text>' for a :class:`SolverError`; else
    '<stage> crashed: <Type> raised in <where>' with where = the last frame of mintex's own code (or of the
    solver's module) and, when the exception came from a library below it, that library's frame."""
    if isinstance(exc, SolverError):
        return " ".join(f"{stage} failed: {exc}".split())[:500]
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "site-packages" not in f.filename and "/lib/python" not in f.filename]
    where = []
    if ours:
        where.append(f"{os.path.basename(ours[-1].filename)}:{ours[-1].lineno} ({ours[-1].name})")
    if frames and (not ours or frames[-1] is not ours[-1]):
        lib = frames[-1].filename.replace(os.sep, "/").split("site-packages/")[-1]
        where.append(f"the library at {lib}:{frames[-1].lineno}")
    at = f" raised in {', from '.join(where)}" if where else ""
    return (f"{stage} crashed: {type(exc).__name__}{at} (a fault of the solver, not a verdict on the problem; "
            "the error and traceback are in the row's info)")
