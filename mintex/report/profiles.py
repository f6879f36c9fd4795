"""Across-pair statistics of a run: bootstrap intervals, shifted geometric means, performance profiles.

Used by :mod:`mintex.report.build`. Every function works on result rows (dicts as in ``results.jsonl``);
a "problem" is one (trial, repeat). Failures, timeouts and infeasible answers are never dropped:

- a *solved* answer is ``status == "ok"``, feasible and ``delta <= SOLVED_DELTA`` (the time profile
  and ``cpu_sgm_s`` count everything else as unsolved, i.e. infinitely slow, or at the timeout);
- the cost profile scores every feasible ok answer by ``1 + delta`` (its cost over the trial's best)
  and everything else as infinitely bad.

Performance profiles follow Dolan & More (2002): for solver s, rho_s(tau) is the fraction of
problems on which s's metric is within a factor tau of the best solver's on that problem.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

SOLVED_DELTA = 1e-3  # an answer within 0.1 % of the trial's best cost counts as solved
SGM_SHIFT = 1.0  # seconds: the shift of the shifted geometric mean of CPU time
BOOT_RESAMPLES = 2000
BOOT_SEED = 0  # the intervals are part of the report: the same rows give the same intervals


def finite(values) -> np.ndarray:
    """The finite values (None read as NaN and dropped) as a float array."""
    a = np.asarray([np.nan if v is None else v for v in values], dtype=float)
    return a[np.isfinite(a)]


def bootstrap_ci(values, statistic=np.median, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over the finite values (NaN, NaN when < 2)."""
    a = finite(values)
    if a.size < 2:
        return float("nan"), float("nan")
    if np.all(a == a[0]):
        return float(a[0]), float(a[0])
    res = stats.bootstrap((a,), statistic, n_resamples=BOOT_RESAMPLES, confidence_level=level,
                          method="percentile", random_state=np.random.default_rng(BOOT_SEED))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def shifted_geomean(values, shift: float = SGM_SHIFT) -> float:
    """exp(mean(log(t + shift))) - shift over the given (non-negative, finite) values."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return float("nan")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError("shifted_geomean: values must be finite and non-negative")
    return float(np.exp(np.mean(np.log(a + shift))) - shift)


def solved(row: dict, tol: float = SOLVED_DELTA) -> bool:
    d = row.get("delta")
    return (row.get("status") == "ok" and bool(row.get("feasible")) and d is not None
            and math.isfinite(d) and d <= tol)


def row_seconds(row: dict) -> float:
    """The solve's CPU seconds (its wall seconds in rows that predate ``cpu_s``)."""
    for key in ("cpu_s", "wall_time_s"):
        v = row.get(key)
        if v is not None and math.isfinite(v):
            return float(v)
    return float("nan")


def cpu_sgm(rows: list[dict], timeout: float, tol: float = SOLVED_DELTA) -> float:
    """Shifted geometric mean of CPU seconds, unsolved answers counted at ``timeout``."""
    return shifted_geomean([min(row_seconds(r), timeout) if solved(r, tol) and
                            math.isfinite(row_seconds(r)) else timeout for r in rows])


def _problems(rows: list[dict]) -> list[tuple]:
    return sorted({(r["trial"], r.get("repeat", 0)) for r in rows})


def _metric(rows, solvers, kind: str, tol: float) -> np.ndarray:
    """Matrix [problem, solver] of the profile metric; inf where unsolved or missing."""
    probs = _problems(rows)
    index = {p: i for i, p in enumerate(probs)}
    m = np.full((len(probs), len(solvers)), np.inf)
    for r in rows:
        if r["solver"] not in solvers:
            continue
        i, j = index[(r["trial"], r.get("repeat", 0))], solvers.index(r["solver"])
        if kind == "time":
            v = row_seconds(r) if solved(r, tol) else np.inf
        else:
            d = r.get("delta")
            ok = r.get("status") == "ok" and r.get("feasible") and d is not None and math.isfinite(d)
            v = 1.0 + max(d, 0.0) if ok else np.inf
        m[i, j] = v if np.isfinite(v) else np.inf
    return m


def performance_profile(rows: list[dict], solvers: list[str], kind: str = "time",
                        tol: float = SOLVED_DELTA, taus: np.ndarray | None = None):
    """Dolan-More profile: (taus, {solver: rho(tau)}), ``kind`` "time" (CPU s) or "cost" (1 + delta).

    A problem no solver solved counts as unsolved for every solver (rho never reaches it).
    """
    if kind not in ("time", "cost"):
        raise ValueError(f"performance_profile: kind must be 'time' or 'cost', not {kind!r}")
    m = _metric(rows, solvers, kind, tol)
    best = m.min(axis=1, initial=np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.isfinite(m) & (best[:, None] > 0), m / best[:, None],
                         np.where(np.isfinite(m), 1.0, np.inf))
    if taus is None:
        fin = ratio[np.isfinite(ratio)]
        top = max(2.0, float(fin.max()) * 1.05) if fin.size else 2.0
        taus = np.unique(np.concatenate([np.geomspace(1.0, top, 200), fin]))
    n = max(len(m), 1)
    curves = {s: np.array([(ratio[:, j] <= t).sum() / n for t in taus]) for j, s in enumerate(solvers)}
    return np.asarray(taus), curves


def profile_figure(rows: list[dict], solvers: list[str], stem, tol: float = SOLVED_DELTA) -> list[str]:
    """``fig_performance_profile``: time (CPU s, solved = feasible with delta <= tol) and cost panels."""
    from mintex.report.figures import plt, save  # figures selects the non-interactive backend first

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    n = len(_problems(rows))
    for ax, kind, label in ((axes[0], "time", f"CPU-time ratio τ (solved: feasible, δ ≤ {tol:g})"),
                            (axes[1], "cost", "cost ratio τ = (1 + δ) / best")):
        taus, curves = performance_profile(rows, solvers, kind, tol)
        for s, rho in curves.items():
            ax.step(taus, rho, where="post", label=s)
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"fraction of {n} problems")
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle("Performance profiles (Dolan–Moré); failures and timeouts count as unsolved")
    return save(fig, stem)


def interval_columns(rows: list[dict], timeout: float, tol: float = SOLVED_DELTA) -> dict:
    """Per-solver extra columns of ``table_solvers``: bootstrap 95 % intervals and ``cpu_sgm_s``."""
    ok = [r for r in rows if r.get("status") == "ok"]
    d_lo, d_hi = bootstrap_ci([r.get("delta") for r in ok], np.median)
    dm_lo, dm_hi = bootstrap_ci([r.get("delta") for r in ok], np.mean)
    c_lo, c_hi = bootstrap_ci([r.get("cpu_s") for r in ok], np.median)
    return {"delta_median_ci_lo": d_lo, "delta_median_ci_hi": d_hi,
            "delta_mean_ci_lo": dm_lo, "delta_mean_ci_hi": dm_hi,
            "cpu_median_ci_lo": c_lo, "cpu_median_ci_hi": c_hi,
            "solved_rate": (sum(solved(r, tol) for r in rows) / len(rows)) if rows else float("nan"),
            "cpu_sgm_s": cpu_sgm(rows, timeout, tol) if rows else float("nan")}
