"""The run folder of one benchmark run: config, pairs, rows and trajectories.

:class:`RunStore` reads and writes ``runs/NAME/`` (``config.json``, ``problem.json``, ``pairs.json``,
``environment.json``, ``solvers.json``, the journal ``pending.jsonl``, ``results.jsonl``,
``checkpoints.jsonl`` and ``trajectories/``), every file written atomically or appended in whole
lines followed by ``fsync``; :meth:`RunStore.load` repairs what a crash can leave, so a resumed run
neither duplicates nor loses rows.  One process writes a folder at a time (:meth:`RunStore.lock`,
:class:`RunLock`); reading needs no lock.  This module only reads and writes; the rows are built by
:mod:`mintex.run.rows`.

See docs/benchmark.md (The run folder, Crash safety, One writer per run folder).
"""

from __future__ import annotations

import errno
import json
import os
import time
from pathlib import Path

import numpy as np

# The row schema lives in mintex.run.rows; re-exported for the readers of run folders.
from mintex.run.io import atomic_write_json, atomic_write_text
from mintex.run.rows import ROW_KEYS, TIMING_KEYS, add_deltas, clean, strip_timings  # noqa: F401

CHECKPOINTS_FIELD = "checkpoints"  # a journal row's checkpoint records (never in results.jsonl)
LOCK_NAME = ".lock"  # the writer's lock file in the run folder (its pid as text while it holds it)


def file_label(label: str) -> str:
    """A solver label as it appears in file names: a variant ``name:preset`` as ``name@preset``."""
    return label.replace(":", "@")


def _key(k) -> tuple[str, int]:
    """(solver, repeat) of an expected key: a bare solver name is repeat 0."""
    return (k, 0) if isinstance(k, str) else (str(k[0]), int(k[1]))


def _row_key(r: dict) -> tuple[str, int]:
    return r["solver"], int(r.get("repeat") or 0)


def _append_lines(path: Path, rows: list[dict]) -> None:
    """Append rows as JSON lines with one write, then fsync (never a half row on success)."""
    data = "".join(json.dumps(clean(r), allow_nan=False) + "\n" for r in rows).encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)
    finally:
        os.close(fd)


def _read_lines(path: Path) -> tuple[list[dict], bool]:
    """Parsed rows of a JSON-lines file and whether it needed repair (a bad or cut line)."""
    if not path.exists():
        return [], False
    rows, bad = [], False
    text = path.read_bytes().decode(errors="replace")
    if text and not text.endswith("\n"):
        bad = True
        text = text[: text.rfind("\n") + 1]
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            bad = True
            continue
        if isinstance(obj, dict) and "trial" in obj and "solver" in obj:
            rows.append(obj)
        else:
            bad = True
    return rows, bad


class RunStore:
    """Reads and writes one run folder (layout and crash safety: docs/benchmark.md, The run folder)."""

    def __init__(self, path):
        self.path = Path(path)

    # -- paths -------------------------------------------------------------------------
    @property
    def results_path(self) -> Path:
        return self.path / "results.jsonl"

    @property
    def pending_path(self) -> Path:
        return self.path / "pending.jsonl"

    @property
    def checkpoints_path(self) -> Path:
        return self.path / "checkpoints.jsonl"

    def trajectory_path(self, trial: int, solver: str, repeat: int = 0) -> Path:
        """The trajectory file of (trial, solver label, repeat); a variant's ``:`` is written ``@`` (no ``:``
        in file names: Windows), except in a run written before, whose file keeps its name."""
        folder = self.path / "trajectories" / f"trial_{trial:04d}"
        suffix = ".npz" if not repeat else f".repeat{int(repeat)}.npz"
        path = folder / (file_label(solver) + suffix)
        legacy = folder / (solver + suffix)
        return legacy if legacy != path and legacy.exists() and not path.exists() else path

    def exists(self) -> bool:
        return (self.path / "config.json").exists()

    def lock(self) -> RunLock:
        """Take the folder's writer lock (:class:`RunLock`; the folder is created) or raise
        :class:`RunFolderBusy` naming the holder's pid.  Readers need no lock."""
        return RunLock(self.path).acquire()

    # -- metadata ----------------------------------------------------------------------
    def write_json(self, name: str, obj) -> None:
        atomic_write_json(self.path / name, clean(obj))

    def read_json(self, name: str):
        return json.loads((self.path / name).read_text())

    def config(self) -> dict:
        return self.read_json("config.json")

    def pairs(self) -> np.ndarray:
        return np.asarray(self.read_json("pairs.json"), dtype=float).reshape(-1, 2, 2)

    def problem(self, trial: int | None = None):
        from mintex.problem.spec import Problem

        prob = Problem.from_json(self.read_json("problem.json"))
        if trial is None:
            return prob
        start, goal = self.pairs()[trial]
        return prob.with_endpoints(start, goal)

    def update_solver_info(self, name: str, info: dict) -> None:
        path = self.path / "solvers.json"
        data = json.loads(path.read_text()) if path.exists() else {}
        data.setdefault(name, {}).update(clean(info))
        atomic_write_json(path, data)

    # -- rows --------------------------------------------------------------------------
    def append_pending(self, row: dict, checkpoints: list[dict] | None = None) -> None:
        """Journal one finished solve; its checkpoint records travel in the same line."""
        _append_lines(self.pending_path, [{**row, CHECKPOINTS_FIELD: checkpoints} if checkpoints else row])

    def append_trial(self, rows: list[dict], checkpoints: list[dict] | None = None) -> None:
        """A complete trial: its checkpoint records first, then its rows (each one write + fsync).  A crash
        between the two leaves the trial incomplete, and :meth:`load` drops its checkpoint records."""
        if checkpoints:
            _append_lines(self.checkpoints_path, checkpoints)
        _append_lines(self.results_path, [{k: v for k, v in r.items() if k != CHECKPOINTS_FIELD} for r in rows])

    def load(self, expected) -> tuple[dict[int, list[dict]], dict[tuple[int, str, int], dict]]:
        """(complete trials {trial: rows}, finished solves of incomplete trials {(trial, solver, repeat): row}).

        ``expected``: the (solver, repeat) keys a complete trial has (a bare name means repeat 0; rows
        without ``repeat`` read as repeat 0).  Journal rows keep their checkpoint records under
        ``CHECKPOINTS_FIELD``.  Repairs the files on disk when a crash left a cut line or a partial trial,
        and keeps in checkpoints.jsonl only the records of complete trials."""
        keys = [_key(k) for k in expected]
        wanted = set(keys)
        rows, bad = _read_lines(self.results_path)
        groups: dict[int, dict[tuple[str, int], dict]] = {}
        for r in rows:
            if _row_key(r) in wanted:
                groups.setdefault(int(r["trial"]), {}).setdefault(_row_key(r), r)
        complete = {t: [g[k] for k in keys] for t, g in groups.items() if set(g) == wanted}
        kept = [r for t in sorted(complete) for r in complete[t]]
        if bad or len(kept) != len(rows):
            self._rewrite(self.results_path, kept)
        pend_rows, pend_bad = _read_lines(self.pending_path)
        pending: dict[tuple[int, str, int], dict] = {}
        for r in pend_rows:
            t = int(r["trial"])
            if t not in complete and _row_key(r) in wanted:
                pending.setdefault((t, *_row_key(r)), r)
        if pend_bad:
            self._rewrite(self.pending_path, list(pending.values()))
        self._repair_checkpoints(complete, wanted)
        return complete, pending

    def _repair_checkpoints(self, complete, wanted) -> None:
        recs, bad = _read_lines(self.checkpoints_path)
        kept = [c for c in recs if int(c["trial"]) in complete and _row_key(c) in wanted]
        if bad or len(kept) != len(recs):
            self._rewrite(self.checkpoints_path, kept)

    def rows(self) -> list[dict]:
        """The rows of results.jsonl (what reports are made from)."""
        rows, _ = _read_lines(self.results_path)
        return rows

    def rows_so_far(self) -> list[dict]:
        """The rows of results.jsonl and, for a run in progress, the finished solves of its open trials in
        pending.jsonl: one row per (trial, solver, repeat), the finished trial's where both hold one.  Reads
        only (nothing is repaired; a cut last line is skipped), so a report may look at a running run."""
        rows, _ = _read_lines(self.results_path)
        done = {(int(r["trial"]), *_row_key(r)) for r in rows}
        pending, _ = _read_lines(self.pending_path)
        return rows + [r for r in pending if (int(r["trial"]), *_row_key(r)) not in done]

    def checkpoints(self) -> list[dict]:
        """The checkpoint records of checkpoints.jsonl (none when the run's solvers gave none)."""
        recs, _ = _read_lines(self.checkpoints_path)
        return recs

    def finalize(self, expected) -> list[dict]:
        """Rewrite results.jsonl (and checkpoints.jsonl) sorted by (trial, expected order) and drop the journal."""
        complete, _ = self.load(expected)
        rows = [r for t in sorted(complete) for r in complete[t]]
        self._rewrite(self.results_path, rows)
        recs = self.checkpoints()
        if recs:
            order = {_key(k): i for i, k in enumerate(expected)}
            recs = sorted(recs, key=lambda c: (int(c["trial"]), order.get(_row_key(c), len(order))))
            self._rewrite(self.checkpoints_path, recs)
        if self.pending_path.exists():
            self.pending_path.unlink()
        return rows

    @staticmethod
    def _rewrite(path: Path, rows: list[dict]) -> None:
        atomic_write_text(path, "".join(json.dumps(clean(r), allow_nan=False) + "\n" for r in rows))

    # -- trajectories ------------------------------------------------------------------
    def save_trajectory(self, trial: int, solver: str, traj: dict, repeat: int = 0) -> None:
        """Write one trajectory (dict of arrays t, x, psi[, p]) atomically as .npz."""
        path = self.trajectory_path(trial, solver, repeat)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        arrays = {k: np.asarray(v, dtype=float) for k, v in traj.items() if v is not None}
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)

    def load_trajectory(self, trial: int, solver: str, repeat: int = 0):
        from mintex.problem.trajectory import Trajectory

        path = self.trajectory_path(trial, solver, repeat)
        if not path.exists():
            return None
        with np.load(path) as z:
            return Trajectory(z["t"], z["x"], z["psi"], z["p"] if "p" in z.files else None)


# ---------------------------------------------------------------------------------------
# One writer per run folder
# ---------------------------------------------------------------------------------------
class RunFolderBusy(Exception):
    """Another process holds the run folder's lock."""

    def __init__(self, path: Path, pid: int | None):
        self.path, self.pid = Path(path), pid
        who = f"pid {pid}" if pid else "a process whose pid is not written yet"
        super().__init__(f"{self.path}: in use by another writer ({who}); wait for it to end or stop it")


_HELD: dict[int, int] = {}  # lock file descriptor -> pid of the process that took the lock


def _close_held_in_child() -> None:
    """A forked child closes its copies of the parent's lock descriptors: flock locks belong to the
    open file, so a child holding a copy would keep the folder locked after the runner died."""
    for fd in list(_HELD):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_held_in_child)


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


class RunLock:
    """An exclusive, non-blocking ``fcntl.flock`` on ``<folder>/.lock``, which holds the holder's pid.

    The kernel releases it when the holder exits, however it exits (SIGKILL included), so a later
    ``--resume`` takes it over; the lock file left behind is reused.  The descriptor is close-on-exec
    (no solver, pool or Dask process started by exec holds it) and a forked child closes its copy
    (``os.register_at_fork``); :meth:`release` does nothing in a process other than the one that took
    the lock.  A clean :meth:`release` removes the file."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.fd: int | None = None
        self.pid: int | None = None

    def acquire(self) -> RunLock:
        """Take the lock (creating the folder) or raise :class:`RunFolderBusy`; writes nothing else."""
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                    os.close(fd)
                    raise
                pid = _read_pid(fd)
                for _ in range(10):  # a holder that has just taken it writes its pid next
                    if pid is not None:
                        break
                    time.sleep(0.02)
                    pid = _read_pid(fd)
                os.close(fd)
                raise RunFolderBusy(self.folder, pid) from None
            try:  # a holder releasing the lock removes the file: then this one is stale, open it again
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd, self.pid = fd, os.getpid()
        _HELD[fd] = self.pid
        return self

    def release(self) -> None:
        """Remove the lock file and drop the lock (only in the process that took it)."""
        fd, self.fd = self.fd, None
        if fd is None or self.pid != os.getpid() or _HELD.get(fd) != self.pid:
            return  # not held, or a forked child: the parent's lock is not ours to drop
        import fcntl

        del _HELD[fd]
        try:
            if os.path.samestat(os.fstat(fd), os.stat(self.path)):
                os.unlink(self.path)
        except OSError:
            pass
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def __enter__(self) -> RunLock:
        return self if self.fd is not None else self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
