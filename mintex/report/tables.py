"""The report's tables computed from result rows: residuals beside the paper, the solver comparison.

Used by :mod:`mintex.report.build` (which writes them as CSV and LaTeX). Statistics: mean and sigma
(population, ddof = 0) over the rows with finite values; intervals, shifted geometric means and
profiles come from :mod:`mintex.report.profiles`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from mintex.physics.evaluate import miss_tolerance, wall_clearance
from mintex.physics.residuals import LOSS_NAMES
from mintex.problem.presets import paper_results
from mintex.report import profiles
from mintex.report.profiles import finite
from mintex.run.rows import skip_note
from mintex.run.runstore import RunStore
from mintex.run.solvers import attribute

# m: a best path closer than this to the box edge "rides a wall" (interior tables); None: the problem's
# miss tolerance, mintex.physics.evaluate.miss_tolerance (0.05 m on the paper's 30 m workspace).
WALL_CLEARANCE: float | None = None


def _stat(values, fn) -> float:
    a = finite(values)
    return float(fn(a)) if a.size else float("nan")


def mean(values) -> float:
    return _stat(values, np.mean)


def std(values) -> float:
    return _stat(values, np.std)


def median(values) -> float:
    return _stat(values, np.median)


def p90(values) -> float:
    return _stat(values, lambda a: np.percentile(a, 90))


def amax(values) -> float:
    return _stat(values, np.max)


def rows_frame(rows: list[dict]) -> pd.DataFrame:
    flat = []
    for r in rows:
        r = dict(r)
        for key in ("start", "goal"):
            v = r.pop(key, None) or [None, None]
            r[f"{key}_x1"], r[f"{key}_x2"] = v[0], v[1]
        flat.append(r)
    return pd.DataFrame(flat)


def loss_weight_table() -> pd.DataFrame:
    w = paper_results()["loss_weights"]
    return pd.DataFrame([{"field": label, **{f"w_{k}": w[kind][k] for k in LOSS_NAMES}}
                         for label, kind in (("Static", "static"), ("Time-varying", "time_varying"))])


def residual_table(rows: list[dict], solvers: list[str], kind: str) -> pd.DataFrame:
    """Rows L1..L9 and delta, then where each solver's co-states came from; columns the paper's mean/std, then
    each solver's mean/std over its feasible ok rows (delta: the paper's definition, each cost the right
    Riemann sum on one 512-point grid of the flown path)."""
    paper = paper_results()["static_table" if kind == "static" else "time_varying_table"]
    out = []
    good = {s: [r for r in rows if r["solver"] == s and r["status"] == "ok" and r.get("feasible")]
            for s in solvers}
    for metric in (*LOSS_NAMES, "delta"):
        key = "delta_paper" if metric == "delta" else metric
        rec = {"metric": metric, "paper_mean": paper["mean"].get(metric), "paper_std": paper["std"].get(metric)}
        for s in solvers:
            vals = [r[key] for r in good[s]]
            rec[f"{s}_mean"], rec[f"{s}_std"] = mean(vals), std(vals)
        out.append(rec)
    # L1 and L7 of a static field vanish by construction where the evaluator recovers the co-states
    rec = {"metric": RECOVERED, "paper_mean": 0.0, "paper_std": None}
    for s in solvers:
        rec[f"{s}_mean"], rec[f"{s}_std"] = mean([r.get("costate_source") == "recovered" for r in good[s]]), None
    out.append(rec)
    return pd.DataFrame(out)


# The residual table's last row: the fraction of a solver's rows whose co-states the evaluator recovered from
# the path (0: the solver's own, as the paper's network), where L1 and L7 mean less (0 on static fields).
RECOVERED = "costates_recovered"


def wall_margin(workspace) -> float:
    """The interior tables' clearance [m]: ``WALL_CLEARANCE``, or the workspace's miss tolerance."""
    return miss_tolerance(workspace) if WALL_CLEARANCE is None else WALL_CLEARANCE


def interior_trials(store: RunStore, rows: list[dict], clearance: float | None = None) -> list[int]:
    """Trials whose best path (the stored trajectory of a feasible row with delta = 0) stays at least
    ``clearance`` metres inside the workspace box.  On the others the optimum rides a wall, where the
    *unconstrained* co-state equations (L5, L6) do not hold for any correct solver."""
    workspace = store.problem().workspace
    clearance = wall_margin(workspace) if clearance is None else clearance
    out = []
    for t in sorted({r["trial"] for r in rows}):
        best = [r for r in rows if r["trial"] == t and r.get("feasible") and r.get("delta") == 0.0]
        traj = store.load_trajectory(t, best[0]["solver"], best[0].get("repeat", 0)) if best else None
        if traj is not None and wall_clearance(workspace, traj.x) >= clearance:
            out.append(t)
    return out


SUMMARY_DELTA = 1e-3  # "within 1e-3 of the best": the summary's accuracy column


def summary_table(rows: list[dict], solvers: list[str], problem: str) -> pd.DataFrame:
    """The report's opening table, one row per solver: success (ok and feasible, of the attempted rows: skipped
    ones left out), how many of those are within SUMMARY_DELTA of the trial's best, the median solve CPU
    seconds and the median delta of the successes, the problem the run is about, and ``note``: its skipped rows
    (:func:`mintex.run.rows.skip_note`; skipped rows are no failures)."""
    out = []
    for s in solvers:
        mine = [r for r in rows if r["solver"] == s and not r.get("skipped")]
        good = [r for r in mine if r["status"] == "ok" and r["feasible"]]
        close = [r for r in good if r.get("delta") is not None and r["delta"] <= SUMMARY_DELTA]
        out.append({"solver": s, "success": f"{len(good)}/{len(mine)}",
                    f"within {SUMMARY_DELTA:g}": f"{len(close)}/{len(mine)}",
                    "CPU median (s)": median(r.get("cpu_s") for r in mine if r["status"] == "ok"),
                    "δ median": median(r["delta"] for r in good), "problem": problem,
                    "note": skip_note([r for r in rows if r["solver"] == s])})
    return pd.DataFrame(out)


def solver_table(rows: list[dict], solvers: list[str], timeout: float | dict = 300.0) -> pd.DataFrame:
    """Per solver statistics; ``timeout``: the per-solve limit, or one per label (a merged run)."""
    out = []
    for s in solvers:
        mine = [r for r in rows if r["solver"] == s]
        limit = float(timeout.get(s) or 300.0) if isinstance(timeout, dict) else timeout
        ok = [r for r in mine if r["status"] == "ok"]
        good = [r for r in ok if r["feasible"]]
        n = len(mine)
        out.append({
            "solver": s, "trials": n, "ok": len(ok), "feasible": len(good),
            "success_rate": len(good) / n if n else float("nan"),
            "timeouts": sum(r["status"] == "timeout" for r in mine),
            "skipped": sum(bool(r.get("skipped")) for r in mine),
            "wall_median_s": median(r["wall_time_s"] for r in ok),
            # the solver's own CPU seconds per solve (rows of older runs have no cpu_s: NaN)
            "cpu_median_s": median(r.get("cpu_s") for r in ok),
            "wall_p90_s": p90(r["wall_time_s"] for r in ok),
            "delta_mean": mean(r["delta"] for r in ok), "delta_median": median(r["delta"] for r in ok),
            "delta_max": amax(r["delta"] for r in ok),
            "delta_paper_mean": mean(r["delta_paper"] for r in ok),
            "miss_median_m": median(r["terminal_miss"] for r in ok),
            "miss_max_m": amax(r["terminal_miss"] for r in ok),
            "build_time_s": median(r["build_time_s"] for r in mine),
            "parallel": any(bool(r.get("parallel")) for r in mine),
            **profiles.interval_columns(mine, limit),
            **repeat_columns(mine),
        })
    df = pd.DataFrame(out)
    df["break_even_queries"], df["break_even_vs"] = float("nan"), None
    # skipped rows are no failures: "skipped K/N: <reason>" (the rows' messages), empty otherwise
    df["note"] = [skip_note([r for r in rows if r["solver"] == s]) for s in solvers]
    by = {r["solver"]: r for r in out}
    for i, s in enumerate(solvers):
        if not attribute(s, "conditioned", False):
            continue
        base = break_even_baseline(out)
        if base is None:
            continue
        gain = by[base]["wall_median_s"] - by[s]["wall_median_s"]
        build = by[s]["build_time_s"]
        df.loc[i, "break_even_vs"] = base
        df.loc[i, "break_even_queries"] = build / gain if gain > 0 and np.isfinite(build) else float("inf")
    return df


def repeat_columns(rows: list[dict]) -> dict:
    """One solver's repeats (1: deterministic, or a run without --repeats) and the median across-seed
    spread of delta per pair: the median over trials of max - min delta among its ok repeats (NaN
    without a trial with two such repeats)."""
    by_trial: dict[int, list] = {}
    for r in rows:
        by_trial.setdefault(r["trial"], []).append(r)
    spreads = []
    for trial_rows in by_trial.values():
        d = finite(r["delta"] for r in trial_rows if r["status"] == "ok")
        if d.size >= 2:
            spreads.append(float(d.max() - d.min()))
    repeats = max((len({r.get("repeat", 0) for r in g}) for g in by_trial.values()), default=0)
    return {"repeats": repeats, "delta_spread_median": median(spreads)}


def seed_table(rows: list[dict], solvers: list[str]) -> pd.DataFrame:
    """Per solver run with repeats (``--repeats``), how its answers vary with the seed, failures counted:
    pairs; repeats; pairs solved (ok and feasible) by every, by some and by no seed; the success rate's
    mean and population standard deviation over the repeats (each repeat's rate over all pairs); the
    smallest and largest per-repeat median delta of the successes; the median over pairs (with two or
    more successes) of max - min delta; the median over pairs of the CPU seconds' coefficient of
    variation (std / mean over its repeats).  Empty when no solver has two repeats."""
    out = []
    for s in solvers:
        mine = [r for r in rows if r["solver"] == s]
        reps = sorted({int(r.get("repeat", 0)) for r in mine})
        if len(reps) < 2:
            continue
        pairs = sorted({r["trial"] for r in mine})
        good = {(r["trial"], int(r.get("repeat", 0))) for r in mine if r["status"] == "ok" and r["feasible"]}
        solved = [sum((t, k) in good for k in reps) for t in pairs]
        rates = np.array([sum((t, k) in good for t in pairs) / len(pairs) for k in reps])
        med = [median(r["delta"] for r in mine if int(r.get("repeat", 0)) == k and (r["trial"], k) in good)
               for k in reps]
        spread, cv = [], []
        for t in pairs:
            d = finite(r["delta"] for r in mine if r["trial"] == t and (t, int(r.get("repeat", 0))) in good)
            if d.size >= 2:
                spread.append(float(d.max() - d.min()))
            c = finite(r.get("cpu_s") for r in mine if r["trial"] == t)
            if c.size >= 2 and c.mean() > 0:
                cv.append(float(c.std() / c.mean()))
        out.append({"solver": s, "pairs": len(pairs), "repeats": len(reps),
                    "all_solved": sum(n == len(reps) for n in solved),
                    "some_solved": sum(0 < n < len(reps) for n in solved),
                    "none_solved": sum(n == 0 for n in solved),
                    "success_mean": float(rates.mean()), "success_std": float(rates.std()),
                    "delta_median_lo": _stat(med, np.min), "delta_median_hi": _stat(med, np.max),
                    "delta_spread_median": median(spread), "cpu_cv_median": median(cv)})
    return pd.DataFrame(out)


def break_even_baseline(stats: list[dict]) -> str | None:
    """The per-pair solver a conditioned solver (class attribute ``conditioned``: ``pinn-x0``,
    ``pinn-pair``, ``nn-x0``, ``nn-pair``) is compared with: ``pinn`` (retrained per pair) when it solved some
    pair feasibly, else the fastest per-pair solver that did."""
    per_pair = [r for r in stats if not attribute(r["solver"], "conditioned", False) and r["feasible"] > 0
                and np.isfinite(r["wall_median_s"])]
    for r in per_pair:
        if r["solver"] == "pinn":
            return "pinn"
    return min(per_pair, key=lambda r: r["wall_median_s"])["solver"] if per_pair else None
