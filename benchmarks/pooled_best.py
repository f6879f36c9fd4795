"""Success and "within 1e-3 of the best" of a run's solvers against the best of several runs on the same pairs.

A run measures its solvers against the cheapest answer among its own rows.  When a solver is re-run alone
(after a change), its rows are compared here with a pooled best: the cheapest credited cost, max(own, flown),
of every row that may set a best (:func:`mintex.physics.evaluate.may_set_best`) in the run and in the stored
``results.csv`` of earlier reports on the same problem.  Trials are matched by their start and goal.

    python benchmarks/pooled_best.py runs/box-tv-classical \\
        --with docs/results/2026-12-24/paper-time-varying-box-pinn/results.csv
"""

from __future__ import annotations

import math
import sys
from argparse import ArgumentParser
from pathlib import Path

import numpy as np
import pandas as pd

from mintex.run.rows import eligible_cost
from mintex.run.runstore import RunStore

DELTA = 1e-3


def _key(row) -> tuple:
    return tuple(round(float(row[k]), 6) for k in ("start_x1", "start_x2", "goal_x1", "goal_x2"))


def run_rows(run: Path) -> list[dict]:
    """The run's rows so far, each with its pair's start and goal (the CSV rows' columns)."""
    store = RunStore(run)
    pairs = store.pairs()
    rows = []
    for r in store.rows_so_far():
        (x0, y0), (x1, y1) = pairs[int(r["trial"])]
        rows.append({**r, "start_x1": x0, "start_x2": y0, "goal_x1": x1, "goal_x2": y1})
    return rows


def csv_rows(path: Path) -> list[dict]:
    frame = pd.read_csv(path)
    out = []
    for r in frame.to_dict("records"):
        r["feasible"] = bool(r.get("feasible")) if not pd.isna(r.get("feasible")) else False
        if "best_eligible" in r and pd.isna(r["best_eligible"]):
            del r["best_eligible"]
        out.append(r)
    return out


def main(argv=None) -> int:
    ap = ArgumentParser(prog="benchmarks/pooled_best.py", description=__doc__.split("\n")[0])
    ap.add_argument("run", help="the run folder whose solvers are scored")
    ap.add_argument(
        "--with", dest="others", action="append", default=[], help="an earlier results.csv (repeatable)"
    )
    args = ap.parse_args(argv)
    run = Path(args.run)
    if not (run / "pairs.json").is_file():
        print(f"pooled_best: {run}: not a run folder (no pairs.json)", file=sys.stderr)
        return 2
    for p in args.others:
        if not Path(p).is_file():
            print(f"pooled_best: --with {p}: no such file", file=sys.stderr)
            return 2
    mine = run_rows(run)
    pool = mine + [r for p in args.others for r in csv_rows(Path(p))]
    best: dict[tuple, tuple[float, str]] = {}
    for r in pool:
        c = eligible_cost(r)
        if math.isfinite(c) and (_key(r) not in best or c < best[_key(r)][0]):
            best[_key(r)] = (c, r["solver"])
    print("| solver | success | within 1e-3 of the pooled best | median δ | max δ | median CPU s |")
    print("|---|---|---|---|---|---|")
    for s in sorted({r["solver"] for r in mine}):
        rows = [r for r in mine if r["solver"] == s and not r.get("skipped")]
        good = [r for r in rows if r["status"] == "ok" and r["feasible"]]
        gaps = [eligible_cost(r) / best[_key(r)][0] - 1 for r in good if _key(r) in best]
        worst, mid = max(gaps, default=math.nan), float(np.median(gaps)) if gaps else math.nan
        cpu = float(np.median([r["cpu_s"] for r in rows if r["status"] == "ok" and r.get("cpu_s") is not None]))
        print(
            f"| `{s}` | {len(good)}/{len(rows)} | {sum(g <= DELTA for g in gaps)} | {mid:.2g} | {worst:.2g} "
            f"| {cpu:.3g} |"
        )
    misses = [
        (r["trial"], r["solver"], eligible_cost(r), best[_key(r)])
        for r in mine
        if r["status"] == "ok"
        and r["feasible"]
        and _key(r) in best
        and eligible_cost(r) > best[_key(r)][0] * (1 + DELTA)
    ]
    for t, s, c, (b, who) in sorted(misses):
        print(f"- trial {t}, `{s}`: {c:.6g} against {b:.6g} (`{who}`)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
