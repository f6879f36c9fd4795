"""The run folder of one benchmark run: config, pairs, rows and trajectories.

:class:`RunStore` reads and writes ``runs/NAME/`` (``config.json``, ``problem.json``, ``pairs.json``,
``environment.json``, ``solvers.json``, the journal ``pending.jsonl``, ``results.jsonl``,
``checkpoints.jsonl`` and ``trajectories/``), every file written atomically or appended in whole
lines followed by ``fsync``; :meth:`RunStore.load` repairs what a crash can leave, so a resumed run
neither duplicates nor loses rows.  This module only reads and writes; the rows are built by
:mod:`mintex.rows`.

See docs/benchmark.md (The run folder, Crash safety).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

# The row schema lives in mintex.rows; re-exported for the readers of run folders.
from mintex.io import atomic_write_json, atomic_write_text
from mintex.rows import ROW_KEYS, TIMING_KEYS, add_deltas, clean, strip_timings  # noqa: F401

CHECKPOINTS_FIELD = "checkpoints"  # a journal row's checkpoint records (never in results.jsonl)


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
        from mintex.problem import Problem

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
        from mintex.trajectory import Trajectory

        path = self.trajectory_path(trial, solver, repeat)
        if not path.exists():
            return None
        with np.load(path) as z:
            return Trajectory(z["t"], z["x"], z["psi"], z["p"] if "p" in z.files else None)
