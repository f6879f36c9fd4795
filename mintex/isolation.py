"""Run a solver in a child process that can really be stopped.

:class:`SolverWorker` keeps one solver built in a child process (its own process
group, so a stuck Ipopt or Gekko's local ``apm`` binary dies with it) and solves
endpoint pairs there one at a time.  A solve that outlives its timeout kills the
whole group and comes back as a ``timeout`` output; an exception or a crashed
child comes back as ``failed``.  The next solve restarts the worker (and rebuilds).

    with SolverWorker("collocation", problem, preset=None, options={}) as w:
        out, wall = w.solve(problem, timeout=30)

Only the ``solver.run`` (solve) call is timed (in the child); the build is timed separately.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
import traceback

from mintex.problem import Problem
from mintex.trajectory import SolverOutput


def _child(conn, name, problem, preset, options):  # pragma: no cover - runs in the child
    try:
        os.setsid()
    except OSError:
        pass
    try:
        from mintex import solvers

        cls = solvers.get(name)
        t0 = time.perf_counter()
        solver = cls(problem, preset, options)
        build = time.perf_counter() - t0
        conn.send(("built", build, solver.config(), solver.versions()))
    except BaseException as exc:  # noqa: BLE001
        conn.send(("error", f"build failed: {type(exc).__name__}: {exc}", traceback.format_exc()))
        return
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg[0] == "stop":
            return
        prob = msg[1]
        t0 = time.perf_counter()
        try:
            out = solver.run(prob)
        except BaseException as exc:  # noqa: BLE001 - SystemExit & co. in a solver: a failed row
            out = SolverOutput.failed(f"{type(exc).__name__}: {exc}"[:500],
                                      traceback=traceback.format_exc()[-2000:])
        conn.send(("result", out, time.perf_counter() - t0))


class SolverWorker:
    """One solver, built once, in a killable child process."""

    def __init__(self, name: str, problem: Problem, preset: str | None = None,
                 options: dict | None = None, build_timeout: float | None = None):
        self.name, self.problem, self.preset = name, problem, preset
        self.options = dict(options or {})
        self.build_timeout = build_timeout
        self.proc = None
        self.conn = None
        self.build_time_s: float | None = None
        self.build_error: str | None = None
        self.config: dict = {}
        self.versions: dict = {}

    # -- lifecycle -------------------------------------------------------------------
    def start(self) -> bool:
        """(Re)start the child and build the solver; False (with build_error) on failure."""
        self.close()
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_child, daemon=True,
                                args=(child, self.name, self.problem, self.preset, self.options))
        self.proc.start()
        child.close()
        if not self.conn.poll(self.build_timeout):
            self.close()
            self.build_error = f"build timed out after {self.build_timeout:g} s"
            return False
        try:
            msg = self.conn.recv()
        except EOFError:
            self.close()
            self.build_error = "build crashed (worker process died)"
            return False
        if msg[0] == "error":
            self.close()
            self.build_error = msg[1]
            return False
        _, self.build_time_s, self.config, self.versions = msg
        self.build_error = None
        return True

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.is_alive()

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.is_alive():
                try:
                    self.conn.send(("stop",))
                except (OSError, BrokenPipeError):
                    pass
                self.proc.join(0.5)
            self._kill()
        self.proc = None
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def _kill(self) -> None:
        if self.proc is None or self.proc.pid is None:
            return
        for target in (lambda: os.killpg(self.proc.pid, signal.SIGKILL),
                       lambda: os.kill(self.proc.pid, signal.SIGKILL)):
            try:
                target()
            except (ProcessLookupError, PermissionError, OSError):
                pass
        self.proc.join(5)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- solving ---------------------------------------------------------------------
    def solve(self, problem: Problem, timeout: float | None = None) -> tuple[SolverOutput, float]:
        """Solve one pair; returns (output, solve wall seconds)."""
        if not self.alive and not self.start():
            return SolverOutput.failed(self.build_error or "build failed"), 0.0
        t0 = time.perf_counter()
        self.conn.send(("solve", problem))
        if not self.conn.poll(timeout):
            wall = time.perf_counter() - t0
            self.close()
            return SolverOutput("timeout", f"no answer within {timeout:g} s; worker killed"), wall
        try:
            _, out, wall = self.conn.recv()
        except (EOFError, OSError):
            wall = time.perf_counter() - t0
            self.close()
            return SolverOutput.failed("solver process died (crash or out of memory)"), wall
        return out, wall
