"""Accuracy against time: work-precision curves and time-to-delta tables from checkpoints.

Used by :mod:`mintex.report.build` when a run has ``checkpoints.jsonl``.  A run (solver, trial, repeat) is
traced by its checkpoint records in CPU order (a row without records is one point, the row itself);
a point's delta is taken on its credited cost against the trial's best feasible row, as for the
rows' own delta (:func:`mintex.run.rows.add_deltas`), and a run's answer at CPU time t is its last point
by then (:func:`answer_at`).  :func:`curves` and :func:`figure` draw them, :func:`time_to_delta` and
:func:`table` tabulate them.

See docs/benchmark.md (Accuracy against time).
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from mintex.run.rows import credited, eligible_cost

THRESHOLDS = (1e-1, 1e-2, 1e-3)
DELTA_FLOOR = 1e-10  # deltas below this (and negative ones) are drawn at this value on the log axis
BAND = (0.25, 0.75)  # quantiles of the band around the median curve
GRID_POINTS = 80  # CPU-time grid of the curves (log-spaced)


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def _credited(r: dict) -> float:
    return _num(credited(r))


def _key(r: dict) -> tuple:
    return r["solver"], r["trial"], r.get("repeat") or 0


def trial_best(rows: list[dict]) -> dict:
    """{trial: least credited cost of its rows that may set it (:func:`mintex.run.rows.eligible_cost`)}
    (trials with none are left out)."""
    best: dict = {}
    for r in rows:
        c = eligible_cost(r)
        if math.isfinite(c):
            best[r["trial"]] = min(best.get(r["trial"], math.inf), c)
    return best


def traces(rows: list[dict], records: list[dict]) -> dict[tuple, list[dict]]:
    """{(solver, trial, repeat): [{"cpu_s", "delta", "feasible", "label"}, ...] in CPU order} for every
    row; delta is NaN where the trial has no feasible best or the point has no cost."""
    best = trial_best(rows)
    by_run = defaultdict(list)
    for c in records:
        by_run[_key(c)].append(c)
    out = {}
    for r in rows:
        key = _key(r)
        pts = by_run.get(key) or [{**r, "label": "final",
                                   "feasible": r.get("status") == "ok" and r.get("feasible")}]
        trace = []
        for p in pts:
            t = p.get("cpu_s") if p.get("cpu_s") is not None else r.get("cpu_s")
            if t is None or not math.isfinite(float(t)):
                continue
            b = best.get(r["trial"])
            d = _credited(p) / b - 1.0 if b else float("nan")
            trace.append({"cpu_s": float(t), "delta": d, "feasible": bool(p.get("feasible")) and math.isfinite(d),
                          "label": p.get("label", "")})
        out[key] = sorted(trace, key=lambda p: p["cpu_s"])
    return out


def first_reach(trace: list[dict], threshold: float) -> float:
    """CPU seconds of the trace's first feasible point with delta <= threshold (inf if none)."""
    return next((p["cpu_s"] for p in trace if p["feasible"] and p["delta"] <= threshold), math.inf)


def time_to_delta(rows: list[dict], records: list[dict], solvers: list[str],
                  thresholds=THRESHOLDS) -> list[dict]:
    """One dict per solver: runs, then per threshold d ``t_<d>_s`` (median CPU seconds to reach, over the
    runs that reach; NaN when none does) and ``reached_<d>`` (fraction of all the solver's runs)."""
    tr = traces(rows, records)
    table = []
    for s in solvers:
        mine = [v for k, v in tr.items() if k[0] == s]
        n = sum(1 for r in rows if r["solver"] == s)  # a run whose trace has no timed point still counts
        row = {"solver": s, "runs": n}
        for d in thresholds:
            times = [t for t in (first_reach(v, d) for v in mine) if math.isfinite(t)]
            row[f"t_{d:g}_s"] = float(np.median(times)) if times else float("nan")
            row[f"reached_{d:g}"] = len(times) / n if n else float("nan")
        table.append(row)
    return table


def answer_at(trace: list[dict], t: float) -> dict | None:
    """The run's answer at CPU time t: its last point with cpu_s <= t (None before the first)."""
    last = None
    for p in trace:
        if p["cpu_s"] > t:
            break
        last = p
    return last


def curves(rows: list[dict], records: list[dict], solvers: list[str], points: int = GRID_POINTS,
           band=BAND) -> tuple[np.ndarray, dict]:
    """(CPU grid, {solver: {"median", "lo", "hi", "feasible"}}): at each grid time, the median and
    ``band`` quantiles of delta over the runs whose answer then is feasible (NaN where none is;
    deltas floored at DELTA_FLOOR) and the fraction of the solver's runs with a feasible answer.
    Each solver's arrays are NaN past its slowest run's last point."""
    tr = traces(rows, records)
    times = [p["cpu_s"] for v in tr.values() for p in v if p["cpu_s"] > 0]
    if not times:
        return np.array([]), {}
    grid = np.geomspace(min(times), max(times), points) if max(times) > min(times) else np.array(times[:1])
    out = {}
    for s in solvers:
        mine = [v for k, v in tr.items() if k[0] == s]
        if not mine:
            continue
        end = max((v[-1]["cpu_s"] for v in mine if v), default=-math.inf)
        med, lo, hi, feas = (np.full(grid.size, np.nan) for _ in range(4))
        for i, t in enumerate(grid):
            if t > end * (1 + 1e-12):
                break
            now = [answer_at(v, t) for v in mine]
            ds = np.array([max(p["delta"], DELTA_FLOOR) for p in now if p is not None and p["feasible"]])
            feas[i] = ds.size / len(mine)
            if ds.size:
                med[i], lo[i], hi[i] = np.median(ds), np.quantile(ds, band[0]), np.quantile(ds, band[1])
        out[s] = {"median": med, "lo": lo, "hi": hi, "feasible": feas}
    return grid, out


def figure(rows: list[dict], records: list[dict], solvers: list[str], stem) -> list[str]:
    """``fig_work_precision``: median delta of feasible answers (quantile band) against CPU seconds,
    log-log, one curve per solver; beside it the fraction of runs whose answer is feasible."""
    from mintex.report.figures import plt, save  # figures selects the non-interactive backend first

    grid, cs = curves(rows, records, solvers)
    fig, (ax, axf) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    for s, c in cs.items():
        (line,) = ax.plot(grid, c["median"], label=s)
        ax.fill_between(grid, c["lo"], c["hi"], color=line.get_color(), alpha=0.15, linewidth=0)
        axf.plot(grid, c["feasible"], color=line.get_color(), label=s)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("solver CPU seconds")
    ax.set_ylabel(f"median δ of feasible answers (band: {BAND[0]:g}–{BAND[1]:g} quantiles)")
    for d in THRESHOLDS:
        ax.axhline(d, color="0.6", lw=0.6, ls=":")
    ax.text(0.01, 0.01, f"δ ≤ {DELTA_FLOOR:g} (the trial's best: δ = 0) drawn at {DELTA_FLOOR:g}",
            transform=ax.transAxes, fontsize=7, color="0.4")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    axf.set_xscale("log")
    axf.set_ylim(0, 1.02)
    axf.set_xlabel("solver CPU seconds")
    axf.set_ylabel("fraction of runs with a feasible answer")
    axf.grid(alpha=0.3)
    fig.suptitle("Accuracy against time: each run's answer at CPU time t is its last checkpoint by then")
    fig.tight_layout()
    return save(fig, stem)


TABLE_NOTE = ("Per solver: the median CPU seconds at which a run first holds a feasible answer with "
              f"delta <= {', '.join(f'{d:g}' for d in THRESHOLDS)} (intermediate answers included; median over "
              "the runs that get there, NaN when none does) and the fraction of all runs that ever do "
              "(failures, timeouts and runs that never get there count against it).")
FIGURE_NOTE = ("Accuracy against time: median delta of the runs whose answer at CPU time t (their last "
               f"checkpoint by then) is feasible, with the {BAND[0]:g}-{BAND[1]:g} quantile band, log-log, and "
               "the fraction of runs with a feasible answer at t; a solver without intermediate answers is "
               "one point per run, at its final CPU time.")


def table(rows: list[dict], records: list[dict], solvers: list[str]):
    """:func:`time_to_delta` as a DataFrame (the report's ``table_time_to_delta``)."""
    import pandas as pd

    return pd.DataFrame(time_to_delta(rows, records, solvers))
