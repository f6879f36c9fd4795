"""The run folder of one benchmark run: config, pairs, rows and trajectories.

Layout of ``runs/NAME/`` (every file written atomically or appended line by line)::

    config.json          resolved run configuration (options, field, solvers and their presets)
    problem.json         the problem (field, workspace, speed, lam) with the first pair's endpoints
    pairs.json           the endpoint pairs, [[start, goal], ...], written before any solve
    environment.json     package versions and the machine (CPU/GPU)
    solvers.json         per solver: module, description, resolved config and versions
    pending.jsonl        journal: one row per finished (trial, solver), appended + fsync'd
    results.jsonl        one flat row per (trial, solver) with delta/delta_paper; a trial's
                         rows are appended together, in one write, once all its solvers finished
    trajectories/trial_0003/<solver>.npz   t, x, psi (and p when the solver has co-states)

Crash safety: rows are written with a single ``write`` of whole lines followed by
``fsync``.  :meth:`RunStore.load` repairs what a crash can leave (a partial last line,
a trial whose rows were cut short) so a resumed run neither duplicates nor loses rows:
complete trials come from ``results.jsonl``; finished solves of incomplete trials come
from ``pending.jsonl``; everything else is run again.  When a run completes,
``results.jsonl`` is rewritten sorted by (trial, solver) and the journal is removed.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from mintex.evaluate import credited_cost
from mintex.io import atomic_write_json, atomic_write_text
from mintex.residuals import LOSS_NAMES

# Keys of every row, in order (the CSV export flattens start/goal into start_x1 ...).
ROW_KEYS = ("trial", "solver", "status", "message", "skipped", "cost", "cost_paper", "replay_cost",
            "flown_cost", "terminal_miss", "workspace_excursion", "tf", "feasible", "delta", "delta_paper",
            "delta_paper_vs",
            *LOSS_NAMES,
            "costate_source", "wall_time_s", "cpu_s", "build_time_s", "iterations", "seed", "preset",
            "start", "goal", "parallel")
# Keys that vary from run to run with the machine and its load, not with the solve (excluded
# when comparing runs).  Rows written before cpu_s existed lack it; readers use row.get("cpu_s").
TIMING_KEYS = ("wall_time_s", "cpu_s", "build_time_s", "parallel")
# Whose right-Riemann cost is the paper's "analytic" cost for delta_paper (first present wins).
DELTA_PAPER_BASELINES = ("reference", "shooting-gekko", "shooting-scipy", "collocation")


def clean(obj):
    """JSON-safe copy: NaN/inf become null, numpy scalars become Python numbers."""
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def add_deltas(rows: list[dict], baselines=DELTA_PAPER_BASELINES) -> list[dict]:
    """Fill delta and delta_paper of one trial's rows (in place; also returned).

    delta = (J - best) / best with J a row's credited cost max(``cost``, ``flown_cost``) (the
    latter: the evaluator's cost of flying its heading and then straight to the goal; see
    :mod:`mintex.evaluate`) and best the least J among the trial's feasible ``ok`` rows;
    delta_paper = (cost_paper - base) / base with base the right-Riemann cost of the first of
    ``baselines`` (default
    :data:`DELTA_PAPER_BASELINES`) that solved the trial feasibly
    (the paper's delta = (C_PINN - C_analytic) / C_analytic)."""
    def credited(r):  # rows written before flown_cost existed fall back to their own cost
        return credited_cost(r["cost"], r["flown_cost"]) if "flown_cost" in r else r["cost"]

    good = [r for r in rows if r["status"] == "ok" and r["feasible"] and credited(r) is not None]
    best = min((credited(r) for r in good), default=None)
    base_row = next((r for name in baselines for r in good
                     if r["solver"] == name and r["cost_paper"] is not None), None)
    for r in rows:
        r["delta"] = None if best is None or credited(r) is None else clean((credited(r) - best) / best)
        if base_row is None or r["cost_paper"] is None:
            r["delta_paper"], r["delta_paper_vs"] = None, None
        else:
            base = base_row["cost_paper"]
            r["delta_paper"] = clean((r["cost_paper"] - base) / base)
            r["delta_paper_vs"] = base_row["solver"]
    return rows


def strip_timings(row: dict) -> dict:
    """The row without the keys that depend on machine load (for run-to-run comparison)."""
    return {k: v for k, v in row.items() if k not in TIMING_KEYS}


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
    """Reads and writes one run folder (see module docstring)."""

    def __init__(self, path):
        self.path = Path(path)

    # -- paths -------------------------------------------------------------------------
    @property
    def results_path(self) -> Path:
        return self.path / "results.jsonl"

    @property
    def pending_path(self) -> Path:
        return self.path / "pending.jsonl"

    def trajectory_path(self, trial: int, solver: str) -> Path:
        return self.path / "trajectories" / f"trial_{trial:04d}" / f"{solver}.npz"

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
    def append_pending(self, row: dict) -> None:
        _append_lines(self.pending_path, [row])

    def append_trial(self, rows: list[dict]) -> None:
        _append_lines(self.results_path, rows)

    def load(self, solvers: list[str]) -> tuple[dict[int, list[dict]], dict[tuple[int, str], dict]]:
        """(complete trials {trial: rows}, finished solves of incomplete trials {(trial, solver): row}).

        Repairs the files on disk when a crash left a cut line or a partial trial."""
        wanted = set(solvers)
        rows, bad = _read_lines(self.results_path)
        groups: dict[int, dict[str, dict]] = {}
        for r in rows:
            if r["solver"] in wanted:
                groups.setdefault(int(r["trial"]), {}).setdefault(r["solver"], r)
        complete = {t: [g[s] for s in solvers] for t, g in groups.items() if set(g) == wanted}
        kept = [r for t in sorted(complete) for r in complete[t]]
        if bad or len(kept) != len(rows):
            self._rewrite(self.results_path, kept)
        pend_rows, pend_bad = _read_lines(self.pending_path)
        pending: dict[tuple[int, str], dict] = {}
        for r in pend_rows:
            t = int(r["trial"])
            if t not in complete and r["solver"] in wanted:
                pending.setdefault((t, r["solver"]), r)
        if pend_bad:
            self._rewrite(self.pending_path, list(pending.values()))
        return complete, pending

    def rows(self) -> list[dict]:
        """The rows of results.jsonl (what reports are made from)."""
        rows, _ = _read_lines(self.results_path)
        return rows

    def finalize(self, solvers: list[str]) -> list[dict]:
        """Rewrite results.jsonl sorted by (trial, solver order) and drop the journal."""
        complete, _ = self.load(solvers)
        rows = [r for t in sorted(complete) for r in complete[t]]
        self._rewrite(self.results_path, rows)
        if self.pending_path.exists():
            self.pending_path.unlink()
        return rows

    @staticmethod
    def _rewrite(path: Path, rows: list[dict]) -> None:
        atomic_write_text(path, "".join(json.dumps(clean(r), allow_nan=False) + "\n" for r in rows))

    # -- trajectories ------------------------------------------------------------------
    def save_trajectory(self, trial: int, solver: str, traj: dict) -> None:
        """Write one trajectory (dict of arrays t, x, psi[, p]) atomically as .npz."""
        path = self.trajectory_path(trial, solver)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        arrays = {k: np.asarray(v, dtype=float) for k, v in traj.items() if v is not None}
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)

    def load_trajectory(self, trial: int, solver: str):
        from mintex.trajectory import Trajectory

        path = self.trajectory_path(trial, solver)
        if not path.exists():
            return None
        with np.load(path) as z:
            return Trajectory(z["t"], z["x"], z["psi"], z["p"] if "p" in z.files else None)
