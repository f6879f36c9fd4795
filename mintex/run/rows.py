"""Result rows: one flat, JSON-safe record per solve, built the same way for every runner.

:mod:`mintex.compare` (one row per trial, solver label and repeat, see :data:`ROW_KEYS`) and
:mod:`mintex.solve` (one record per call) both score a :class:`mintex.problem.trajectory.SolverOutput`
through :func:`score_output` and take their fields from :func:`measurements`.  Also here:
the per-trial deltas (:func:`add_deltas`), the seeds of repeated stochastic solves
(:func:`derive_seed`) and the checkpoint records stored beside the rows (:func:`checkpoint_records`).
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

from mintex.physics.evaluate import Evaluation, ScoringBudgetExceeded, credited_cost, may_set_best, score
from mintex.physics.residuals import LOSS_NAMES

# Keys of every row, in order (the CSV export flattens start/goal into start_x1 ...).  A row without
# ``repeat`` reads as repeat 0 (readers use row.get("repeat", 0)).  ``error``: the text of an exception a
# solver let escape (its message names only the type and place: SolverOutput.crashed), else None.
ROW_KEYS = ("trial", "solver", "repeat", "status", "message", "error", "skipped", "cost", "cost_paper",
            "replay_cost", "flown_cost", "terminal_miss", "workspace_excursion", "sample_excursion", "tf",
            "feasible", "best_eligible", "miss_tol", "delta", "delta_paper", "delta_paper_vs",
            *LOSS_NAMES,
            "costate_source", "wall_time_s", "cpu_s", "build_time_s", "iterations", "seed", "solver_seed",
            "preset", "start", "goal", "parallel", "session")
# Keys that vary from run to run with the machine and its load or with the run's history (``session``: the
# runner's session that made the row, config.json ``sessions``), not with the solve (excluded when comparing
# runs).  Readers use row.get("cpu_s"): a row may have none.
TIMING_KEYS = ("wall_time_s", "cpu_s", "build_time_s", "parallel", "session")
# Keys of one checkpoint record (checkpoints.jsonl): an intermediate answer scored like a final one.
CHECKPOINT_KEYS = ("trial", "solver", "repeat", "label", "cpu_s", "cost", "flown_cost", "terminal_miss",
                   "feasible")
MESSAGE_CHARS = 500  # a row's message is cut to this length


def clean(obj):
    """JSON-safe copy: NaN/inf become null, numpy scalars and arrays become Python numbers and lists."""
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "iub" or (obj.dtype.kind == "f" and np.isfinite(obj).all()):
            return obj.tolist()  # nothing to replace: the list as it is (a trajectory's arrays, fast)
        return clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def cpu_seconds(out) -> float | None:
    """The solver's CPU seconds for the solve (``info["cpu_s"]``, set by ``Solver.run``); None when
    absent (a timeout, a crashed or skipped solve) or not a finite number."""
    v = (out.info or {}).get("cpu_s")
    if isinstance(v, bool):
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def derive_seed(run_seed: int, label: str, repeat: int, trial: int | None = None) -> int:
    """The seed of one repeated stochastic solve, in [0, 2**31): a SHA-256 of (run seed, solver label,
    repeat, trial), the same in every process and Python run.  ``trial`` None: one seed per repeat
    for solvers that train once and answer every pair (they are built once per repeat)."""
    key = f"mintex-seed|{int(run_seed)}|{label}|{int(repeat)}|{'-' if trial is None else int(trial)}"
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "big") & 0x7FFFFFFF


def score_output(problem, out, miss_tol: float | None = None):
    """(output, evaluation): an output the evaluator cannot score becomes a ``failed`` output with an
    empty evaluation (the solver's CPU time is kept in its info)."""
    from mintex.problem.trajectory import SolverOutput

    try:
        return out, score(problem, out, miss_tol)
    except ScoringBudgetExceeded as exc:  # a pathological answer: failed in its own terms
        failed = SolverOutput("failed", f"not scored (ScoringBudgetExceeded): {exc}",
                              info={"cpu_s": cpu_seconds(out)})
        return failed, Evaluation()
    except Exception as exc:  # noqa: BLE001 - a trajectory the evaluator chokes on is a failed row
        failed = SolverOutput.crashed(exc, "evaluation")
        failed.info["cpu_s"] = cpu_seconds(out)
        return failed, Evaluation()


def measurements(out, ev, build, wall) -> dict:
    """The fields a row and a solve record share (residuals flat, by name)."""
    return {"status": out.status, "cost": ev.cost, "cost_paper": ev.cost_paper, "replay_cost": ev.replay_cost,
            "flown_cost": ev.flown_cost, "terminal_miss": ev.terminal_miss,
            "workspace_excursion": ev.workspace_excursion, "sample_excursion": ev.sample_excursion, "tf": ev.tf,
            "feasible": ev.feasible, "best_eligible": ev.best_eligible, "miss_tol": ev.miss_tol, **ev.residuals,
            "costate_source": ev.costate_source or None,
            "wall_time_s": wall, "cpu_s": cpu_seconds(out), "build_time_s": build, "iterations": out.iterations}


def run_row(out, ev, *, trial: int, solver: str, repeat: int, skipped: bool, build, wall, seed: int,
            solver_seed: int | None, preset: str, start, goal, parallel: bool) -> dict:
    """One row of ``results.jsonl`` (keys :data:`ROW_KEYS`; deltas filled per trial by :func:`add_deltas`)."""
    row = {"trial": trial, "solver": solver, "repeat": repeat, "message": str(out.message or "")[:MESSAGE_CHARS],
           "error": (out.info or {}).get("error"),
           "skipped": skipped, "delta": None, "delta_paper": None, "delta_paper_vs": None,
           **measurements(out, ev, build, wall), "seed": seed, "solver_seed": solver_seed, "preset": preset,
           "start": list(start), "goal": list(goal), "parallel": parallel, "session": None}
    return clean({k: row[k] for k in ROW_KEYS})


def solve_record(name: str, preset: str, out, ev, build, wall) -> dict:
    """The JSON object ``python -m mintex.solve`` prints (residuals nested under ``residuals``)."""
    m = measurements(out, ev, build, wall)
    residuals = {k: m.pop(k) for k in LOSS_NAMES}
    keys = ("status", "cost", "cost_paper", "replay_cost", "flown_cost", "terminal_miss", "workspace_excursion",
            "sample_excursion", "tf", "feasible", "best_eligible", "miss_tol", "wall_time_s", "cpu_s",
            "build_time_s", "iterations")
    return clean({"solver": name, "preset": preset, "status": m["status"], "message": out.message,
                  "error": (out.info or {}).get("error"),
                  **{k: m[k] for k in keys[1:]}, "residuals": residuals,
                  "costate_source": ev.costate_source})


def trajectory_arrays(out) -> dict | None:
    """The output's trajectory as JSON-safe arrays t, x, psi, p (None when it cannot be scored)."""
    traj = out.trajectory
    if traj is None or traj.check() is not None:
        return None
    return clean({"t": traj.t, "x": traj.x, "psi": traj.psi, "p": traj.p})


def checkpoint_records(problem, out, *, trial: int, solver: str, repeat: int, final=None) -> list[dict]:
    """Records of the output's intermediate answers (``out.checkpoints``), each scored by
    ``mintex.physics.evaluate.score_checkpoints`` (the final answer last, labelled "final": ``final``, the
    row's own evaluation, when given); empty when the output has none or the evaluator has no
    ``score_checkpoints``."""
    from mintex.physics import evaluate

    scorer = getattr(evaluate, "score_checkpoints", None)
    if scorer is None or not getattr(out, "checkpoints", None):
        return []
    try:
        scored = scorer(problem, out, final=final)
    except Exception:  # noqa: BLE001 - checkpoints the evaluator chokes on are left out, the row stays
        return []
    head = {"trial": trial, "solver": solver, "repeat": repeat}
    return [clean({k: {**head, **c}.get(k) for k in CHECKPOINT_KEYS}) for c in scored]


def credited(row: dict) -> float | None:
    """A row's (or checkpoint record's) credited cost max(``cost``, ``flown_cost``); rows written
    before ``flown_cost`` existed fall back to their own ``cost``."""
    return credited_cost(row.get("cost"), row.get("flown_cost")) if "flown_cost" in row else row.get("cost")


def eligible_cost(row: dict) -> float:
    """A row's credited cost where it may set a trial's best (:func:`mintex.physics.evaluate.may_set_best`),
    NaN otherwise: a trial's best (:func:`add_deltas`) is the least of these over its rows."""
    c = credited(row) if may_set_best(row) else None
    return float("nan") if c is None else float(c)


def add_deltas(rows: list[dict], baselines=()) -> list[dict]:
    """Fill delta and delta_paper of one trial's rows, all solvers and repeats (in place; also returned).

    delta = (J - best) / best with J a row's credited cost max(``cost``, ``flown_cost``) (the
    latter: the evaluator's cost of flying its heading and then straight to the goal; see
    :mod:`mintex.physics.evaluate`) and best the least J among the trial's rows that may set it (ok, feasible
    and with the box their samples in it: :func:`mintex.physics.evaluate.may_set_best`);
    delta_paper = (cost_paper - base) / base with base the right-Riemann cost of the first of
    ``baselines`` (the run's, from :func:`mintex.run.solvers.paper_baselines`) that solved the trial feasibly
    (its first such row when it ran several repeats; the paper's delta = (C_PINN - C_analytic) / C_analytic)."""
    good = [r for r in rows if r["status"] == "ok" and r["feasible"] and credited(r) is not None]
    best = min((credited(r) for r in good if may_set_best(r)), default=None)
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


def skip_reason(row: dict) -> str:
    """Why a skipped row was skipped: its message without the ``skipped: `` prefix."""
    msg = str(row.get("message") or "").strip()
    return (msg[len("skipped:"):].strip() if msg.startswith("skipped:") else msg) or "no reason given"


def skip_note(rows: list[dict]) -> str:
    """``""`` when none of one solver's rows was skipped, else ``skipped K/N: <reason>[; <reason>]``."""
    skipped = [r for r in rows if r.get("skipped")]
    if not skipped:
        return ""
    reasons = list(dict.fromkeys(skip_reason(r) for r in skipped))
    return f"skipped {len(skipped)}/{len(rows)}: " + "; ".join(reasons)
