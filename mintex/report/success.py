"""Success at every tolerance: how a run's success rate depends on the tolerance it is judged at.

Used by :mod:`mintex.report.build` (``fig_success_vs_tolerance``, ``table_success_vs_tolerance``).  The
rows' ``feasible`` fixes one miss tolerance (``miss_tol``, 0.05 m on the paper's workspace); here each
criterion maps a row to one error and a row counts as solved at tolerance t when its error is <= t,
so every tolerance can be read off at once:

- *replayed*: ``max(terminal_miss, workspace_excursion)`` of the replayed heading, the excursion only
  when the workspace box constrains the problem (``box_constraint``; absent means true);
- *own end point*: the paper's criterion, ``max(sqrt(L8), sqrt(L9))``, how far the solver's own first
  and last points lie from the start and the goal;
- *delta* (an accuracy profile, as Moré and Wild's data profiles but on accuracy): the row's ``delta``
  (credited cost against the trial's best feasible credited cost, :func:`mintex.run.rows.add_deltas`),
  and on the solver's own path ``cost / best - 1`` against the same best; only feasible rows
  (at ``miss_tol``) have one.

Every error is infinite for a row whose status is not ``ok`` or whose value is missing (NaN), so
failures and timeouts count as unsolved.  Fractions are over a label's *attempted* rows, every
(trial, repeat) except the ``skipped`` ones (a solver that does not handle the field); a label
with only skipped rows has none, and its fractions are NaN (shown as skipped, not as 0).

See docs/benchmark.md (``fig_success_vs_tolerance``).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from mintex.report.work_precision import trial_best

TAUS = (1e-3, 5e-3, 1e-2, 5e-2, 1e-1, 5e-1, 1.0)  # m: the table's tolerances
TAU_RANGE = (1e-3, 1.0)  # m: the x axis of the tolerance panels
DELTAS = (1e-6, 1e-4, 1e-2, 1e-1)  # the table's delta thresholds
DELTA_RANGE = (1e-8, 1.0)  # the x axis of the accuracy profile
GRID_POINTS = 300  # log-spaced points of each axis (the rows' own values in range are added)
CRITERIA = ("replayed", "own", "delta", "own_delta")


def box_constrained(problem) -> bool:
    """Whether the workspace box constrains the problem: a problem JSON object's ``box_constraint``
    or a :class:`~mintex.problem.spec.Problem`'s attribute (absent, as in runs written before it: true)."""
    value = problem.get("box_constraint", True) if isinstance(problem, dict) else \
        getattr(problem, "box_constraint", True)
    return bool(value)


def mode_suffix(box: bool) -> str:
    """The problem a run is about, as the report's captions and titles name it."""
    return "(box-constrained)" if box else "(no box constraint: the paper's problem)"


def _num(v) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return math.nan
    return v if math.isfinite(v) else math.nan


def _error(v: float) -> float:
    return math.inf if math.isnan(v) else v


def attempted(rows: list[dict], solver: str) -> list[dict]:
    """The solver label's rows that were attempted: every (trial, repeat) but the skipped ones."""
    return [r for r in rows if r["solver"] == solver and not r.get("skipped")]


def replayed_error(row: dict, box: bool) -> float:
    """The replayed terminal miss [m], or the larger of it and the workspace excursion when the box
    constrains the problem; inf when the status is not ok or a value is missing."""
    if row.get("status") != "ok":
        return math.inf
    parts = [_num(row.get("terminal_miss"))] + ([_num(row.get("workspace_excursion"))] if box else [])
    return math.inf if any(math.isnan(v) for v in parts) else max(parts)


def own_error(row: dict) -> float:
    """The paper's end-point error [m] of the solver's own path, max(sqrt(L8), sqrt(L9)); inf when the
    status is not ok or a value is missing."""
    if row.get("status") != "ok":
        return math.inf
    l8, l9 = _num(row.get("L8")), _num(row.get("L9"))
    return _error(math.sqrt(max(l8, l9)) if l8 >= 0 and l9 >= 0 else math.nan)


def delta_error(row: dict) -> float:
    """The row's delta when it is ok and feasible; inf otherwise."""
    if row.get("status") != "ok" or not row.get("feasible"):
        return math.inf
    return _error(_num(row.get("delta")))


def own_delta_error(row: dict, best: dict) -> float:
    """delta on the solver's own path, ``cost / best - 1`` with best the trial's least feasible
    credited cost (``best``: :func:`mintex.report.work_precision.trial_best`), when the row is ok and
    feasible; inf otherwise."""
    b = best.get(row["trial"])
    if row.get("status") != "ok" or not row.get("feasible") or not b:
        return math.inf
    return _error(_num(row.get("cost")) / b - 1.0)


def errors(rows: list[dict], solvers: list[str], box: bool) -> dict[str, dict[str, np.ndarray]]:
    """{solver: {criterion: errors of its attempted rows}} for the criteria :data:`CRITERIA`."""
    best = trial_best(rows)
    out = {}
    for s in solvers:
        mine = attempted(rows, s)
        out[s] = {"replayed": np.array([replayed_error(r, box) for r in mine], float),
                  "own": np.array([own_error(r) for r in mine], float),
                  "delta": np.array([delta_error(r) for r in mine], float),
                  "own_delta": np.array([own_delta_error(r, best) for r in mine], float)}
    return out


def fraction(errs: np.ndarray, tols) -> np.ndarray:
    """The fraction of errs <= each tolerance (NaN for every tolerance when errs is empty)."""
    tols = np.asarray(tols, float)
    if errs.size == 0:
        return np.full(tols.shape, np.nan)
    return np.searchsorted(np.sort(errs), tols, side="right") / errs.size


def tau_name(tau: float) -> str:
    """A tolerance in metres as the table's column names write it: 1mm, 5cm, 1m."""
    if tau < 1e-2:
        return f"{tau * 1e3:g}mm"
    return f"{tau * 1e2:g}cm" if tau < 1 else f"{tau:g}m"


def table(rows: list[dict], solvers: list[str], box: bool) -> pd.DataFrame:
    """One row per solver label: ``n`` (attempted rows), ``skipped``, the fractions solved at the
    replayed tolerances :data:`TAUS` (``replayed_1mm`` ...), by the own end point at the same
    (``own_1mm`` ...) and with delta at or below :data:`DELTAS` (``delta_1e-06`` ...)."""
    errs = errors(rows, solvers, box)
    out = []
    for s in solvers:
        e = errs[s]
        rec = {"solver": s, "n": int(e["replayed"].size),
               "skipped": sum(bool(r.get("skipped")) for r in rows if r["solver"] == s)}
        for key in ("replayed", "own"):
            rec.update({f"{key}_{tau_name(t)}": float(f) for t, f in zip(TAUS, fraction(e[key], TAUS))})
        rec.update({f"delta_{d:.0e}": float(f) for d, f in zip(DELTAS, fraction(e["delta"], DELTAS))})
        out.append(rec)
    return pd.DataFrame(out)


def default_tolerance(rows: list[dict], fallback: float | None = None) -> float | None:
    """The run's miss tolerance [m]: the median of the rows' ``miss_tol`` (``fallback`` if none has one)."""
    tols = [v for v in (_num(r.get("miss_tol")) for r in rows) if not math.isnan(v)]
    return float(np.median(tols)) if tols else fallback


def _grid(lo: float, hi: float, errs: np.ndarray) -> np.ndarray:
    """Log grid over [lo, hi] with the errors inside it added (the steps fall on them)."""
    return np.unique(np.concatenate([np.geomspace(lo, hi, GRID_POINTS), errs[(errs >= lo) & (errs <= hi)]]))


def figure(rows: list[dict], solvers: list[str], box: bool, stem, miss_tol: float | None = None) -> list[str]:
    """``fig_success_vs_tolerance``: (a) fraction solved against the replayed tolerance, (b) against the
    own end-point error, (c) the accuracy profile of delta (dashed: on the solver's own path); one
    colour per solver label in ``solvers`` order (C0, C1, ... as the other figures)."""
    from mintex.report.figures import plt, save  # figures selects the non-interactive backend first

    errs = errors(rows, solvers, box)
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2))
    replay = "replayed miss and box excursion" if box else "replayed terminal miss"
    panels = ((axes[0], ("replayed",), TAU_RANGE, f"(a) {replay} ≤ τ [m]"),
              (axes[1], ("own",), TAU_RANGE, "(b) own end-point error max(√L8, √L9) ≤ τ [m]"),
              (axes[2], ("delta", "own_delta"), DELTA_RANGE, "(c) δ ≤ d (dashed: δ on its own path)"))
    for ax, keys, (lo, hi), label in panels:
        for j, s in enumerate(solvers):
            colour = f"C{j % 10}"
            if errs[s]["replayed"].size == 0:
                ax.plot([], [], color=colour, label=f"{s} (skipped)")
                continue
            for key, style in zip(keys, ("-", "--")):
                grid = _grid(lo, hi, errs[s][key])
                ax.step(grid, fraction(errs[s][key], grid), where="post", color=colour, ls=style,
                        label=s if style == "-" else None)
        ax.set_xscale("log")
        ax.set_xlim(lo, hi)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3, which="both")
    if miss_tol is not None:
        for ax in axes[:2]:
            ax.axvline(miss_tol, color="0.3", lw=1, ls=":", label=f"run's tolerance {miss_tol:g} m")
    axes[0].set_ylabel("fraction of attempted (trial, repeat) rows")
    handles, labels = axes[0].get_legend_handles_labels()
    for style, text in (("-", "(c) δ of the credited cost (the row's δ)"), ("--", "(c) δ of the own path's cost")):
        handles += axes[2].plot([], [], "k" + style)
        labels.append(text)
    ncol = min(6, len(labels))
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle(f"Success at every tolerance {mode_suffix(box)}; failures and timeouts count as unsolved, "
                 "skipped rows are left out")
    legend_rows = -(-len(labels) // ncol)
    fig.tight_layout(rect=(0, 0.02 + 0.045 * legend_rows, 1, 1))
    return save(fig, stem)


def figure_note(box: bool, miss_tol: float | None) -> str:
    """The figure's line in index.md."""
    tol = f"{miss_tol:g} m" if miss_tol is not None else "the run's miss_tol"
    crit = "replayed terminal miss and workspace excursion" if box else \
        "replayed terminal miss (no box constraint: the excursion does not count)"
    return (f"Success at every tolerance {mode_suffix(box)}, per solver over its attempted (trial, repeat) rows "
            "(skipped rows left out; failures, timeouts and missing values unsolved): (a) the fraction ok with "
            f"the {crit} <= tau, tau 1 mm - 1 m (dotted: the run's tolerance, {tol}); (b) the paper's "
            "criterion, ok with the own end-point error max(sqrt(L8), sqrt(L9)) <= tau; (c) accuracy profile, "
            "the fraction ok and feasible (at the run's tolerance) with delta <= d, d 1e-8 - 1; dashed: delta "
            "on the solver's own path (cost vs the same per-trial best).")


def table_note(box: bool) -> str:
    """The table's line in index.md."""
    replay = "replayed miss and box excursion" if box else "replayed terminal miss (the excursion does not count)"
    return (f"Per solver {mode_suffix(box)}: n attempted (trial, repeat) rows (skipped ones left out and counted "
            f"in skipped; a solver with only skipped rows has n = 0 and no fractions); the fraction ok with the "
            f"{replay} <= {', '.join(tau_name(t) for t in TAUS)} (replayed_*); ok with the own end-point "
            "error max(sqrt(L8), sqrt(L9)) at or below the same (own_*); ok, feasible at the run's tolerance and "
            f"delta <= {', '.join(f'{d:g}' for d in DELTAS)} (delta_*). Failures and timeouts count as unsolved.")
