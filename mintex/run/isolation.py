"""Run a solver in a child process that can really be stopped.

:class:`SolverWorker` keeps one solver built in a child process (its own process group) and solves
endpoint pairs there one at a time; only the solve is timed, in the child.  A solve past its timeout
kills the group (``timeout``), an exception or a crashed child gives ``failed``, and the next solve
restarts and rebuilds the worker.  The child dies with its parent, even a SIGKILLed one, and works in
a private temporary folder that is removed when it ends.

    with SolverWorker("collocation", problem, preset=None, options={}) as w:
        out, wall = w.solve(problem, timeout=30)

See docs/benchmark.md (``python -m mintex.compare``, Solver processes).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

from mintex.problem.spec import Problem
from mintex.problem.trajectory import SolverOutput, crash_error, crash_message
from mintex.run.options import OptionError

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_POLL_S = 0.5  # how often the fallback watcher checks os.getppid()

# The guardian: blocks on the read end of a pipe whose only write end the child holds, so
# the read returns when the child exits (normally, by SIGKILL, by its parent's death ...);
# then removes the child's temporary folder and SIGKILLs the child's process group (itself too).
_GUARDIAN = """\
import os, shutil, signal, sys
fd, pgid, tmp = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
try:
    while os.read(fd, 4096):
        pass
except OSError:
    pass
if tmp:
    shutil.rmtree(tmp, ignore_errors=True)
os.killpg(pgid, signal.SIGKILL)
"""


def set_pdeathsig(sig: int) -> bool:  # pragma: no cover - runs in the child
    """Ask the kernel to send ``sig`` to this process when its parent thread dies (Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError, TypeError):
        return False


def remove_tree(path: str | None, tries: int = 5) -> None:
    """Remove a folder, retrying briefly (a just-killed process may still finish a write)."""
    if not path:
        return
    for i in range(tries):
        shutil.rmtree(path, ignore_errors=True)
        if not os.path.lexists(path):
            return
        time.sleep(0.05 * (i + 1))


def _die(tmpdir: str | None, own_group: bool) -> None:  # pragma: no cover - runs in the child
    """The parent is gone: remove the temporary folder, kill our process group, exit."""
    remove_tree(tmpdir, tries=2)
    if own_group:
        try:
            os.killpg(os.getpid(), signal.SIGKILL)
        except OSError:
            pass
    os._exit(1)


def _watch_parent(parent_pid: int, tmpdir: str | None, own_group: bool) -> None:  # pragma: no cover
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent_pid:
            _die(tmpdir, own_group)


def _start_guardian(tmpdir: str | None):  # pragma: no cover - runs in the child
    """Start the guardian process; returns (pipe write end, Popen) to hold until exit, or None."""
    r, w = os.pipe()  # non-inheritable: no grandchild holds the write end
    try:
        proc = subprocess.Popen([sys.executable, "-I", "-S", "-c", _GUARDIAN, str(r), str(os.getpid()),
                                 tmpdir or ""], pass_fds=(r,), stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except (OSError, ValueError, TypeError):
        os.close(w)
        return None
    finally:
        os.close(r)
    return w, proc


def _use_tmpdir(path: str) -> None:  # pragma: no cover - runs in the child
    for var in ("TMPDIR", "TEMP", "TMP"):
        os.environ[var] = path
    tempfile.tempdir = path


def _tie_to_parent(parent_pid: int | None, use_prctl: bool, tmpdir: str | None):  # pragma: no cover
    """Make this child (and its process group) die with its parent: ``prctl(PR_SET_PDEATHSIG)`` when
    ``use_prctl`` (then a check of ``os.getppid()`` in case the parent died before that call), else a
    daemon thread polling ``os.getppid()``; a guardian process in the child's group removes ``tmpdir`` and
    kills the group when the child exits (docs/benchmark.md, Solver processes).
    Returns the guardian's handle, to be held for the child's lifetime."""
    own_group = hasattr(os, "getpgrp") and os.getpgrp() == os.getpid()
    guardian = _start_guardian(tmpdir) if own_group else None
    if parent_pid is None:
        return guardian
    if not (use_prctl and set_pdeathsig(signal.SIGKILL)):
        threading.Thread(target=_watch_parent, args=(parent_pid, tmpdir, own_group), daemon=True,
                         name="mintex-parent-watch").start()
    if os.getppid() != parent_pid:  # the parent died before we could ask
        _die(tmpdir, own_group)
    return guardian


def _child(conn, name, problem, preset, options, parent_pid=None, tmpdir=None,
           use_prctl=True):  # pragma: no cover - runs in the child
    try:
        os.setsid()
    except OSError:
        pass
    if tmpdir:
        _use_tmpdir(tmpdir)
    guardian = _tie_to_parent(parent_pid, use_prctl, tmpdir)  # noqa: F841 - held open until exit
    try:
        from mintex.run import solvers

        cls = solvers.get(name)
        t0 = time.perf_counter()
        solver = cls(problem, preset, options)
        build = time.perf_counter() - t0
        conn.send(("built", build, solver.config(), solver.versions()))
    except OptionError as exc:  # the user's input: the caller may report it as such
        conn.send(("invalid", f"build failed: {type(exc).__name__}: {exc}", str(exc)))
        return
    except BaseException as exc:  # noqa: BLE001
        conn.send(("error", crash_message(exc, "build"), crash_error(exc)))
        return
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg[0] == "stop":
            return
        prob, seed = msg[1], msg[2]
        t0 = time.perf_counter()
        try:
            if seed is not None:
                solver.reseed(seed)
            out = solver.run(prob)
        except BaseException as exc:  # noqa: BLE001 - SystemExit & co. in a solver: a failed row
            out = SolverOutput.crashed(exc)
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
        self.invalid_option: str | None = None  # the message, when the build failed on an invalid option
        self.build_exception: str | None = None  # the exception's text, when the build crashed
        self.config: dict = {}
        self.versions: dict = {}
        self.tmpdir: str | None = None  # the child's private temporary folder (while it runs)

    # -- lifecycle -------------------------------------------------------------------
    def start(self) -> bool:
        """(Re)start the child and build the solver; False (with build_error) on failure."""
        self.close()
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.name)[:40]
        self.tmpdir = tempfile.mkdtemp(prefix=f"mintex-{safe}-")
        # PR_SET_PDEATHSIG fires when the *thread* that started the child ends: use it only from
        # the main thread (which lives as long as the process); elsewhere the child polls getppid.
        use_prctl = threading.current_thread() is threading.main_thread()
        self.proc = ctx.Process(target=_child, daemon=True,
                                args=(child, self.name, self.problem, self.preset, self.options,
                                      os.getpid(), self.tmpdir, use_prctl))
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
        if msg[0] in ("error", "invalid"):
            self.close()
            self.build_error = msg[1]
            self.invalid_option = msg[2] if msg[0] == "invalid" else None
            self.build_exception = msg[2] if msg[0] == "error" else None
            return False
        _, self.build_time_s, self.config, self.versions = msg
        self.build_error = self.invalid_option = None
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
        if self.tmpdir is not None:  # the child and its process group are gone by now
            remove_tree(self.tmpdir)
            self.tmpdir = None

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

    def build_failure(self) -> SolverOutput:
        """The ``failed`` output of a build that did not succeed (the crashed build's text in ``error``)."""
        extra = {"error": self.build_exception} if self.build_exception else {}
        return SolverOutput.failed(self.build_error or "build failed", **extra)

    # -- solving ---------------------------------------------------------------------
    def solve(self, problem: Problem, timeout: float | None = None,
              seed: int | None = None) -> tuple[SolverOutput, float]:
        """Solve one pair (with ``seed``: :meth:`mintex.run.solvers.Solver.reseed` first); returns (output, solve
        wall seconds)."""
        if not self.alive and not self.start():
            return self.build_failure(), 0.0
        t0 = time.perf_counter()
        self.conn.send(("solve", problem, seed))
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
