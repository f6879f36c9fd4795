"""Score a run's stored answers again with the current evaluator and say what changes.

    python benchmarks/rescore.py runs/NAME [--out runs/NAME-rescored]

For every row with a stored trajectory: the row as stored beside the current evaluator's feasibility,
best-eligibility, credited cost and the trial's delta (recomputed over the re-scored rows by
:func:`mintex.run.rows.add_deltas`, so the best-setting rule applies).  Prints per solver how many rows change
feasibility, the largest change of the credited cost and of delta, and the rows that set a best under the old
scoring but may not now; with ``--out`` also writes the re-scored rows (results.jsonl) there.  Rows without
a trajectory keep their stored scores.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mintex.physics.evaluate import credited_cost, evaluate  # noqa: E402
from mintex.run.rows import add_deltas, clean  # noqa: E402
from mintex.run.runstore import RunStore  # noqa: E402

SCORES = ("cost", "flown_cost", "replay_cost", "cost_paper", "terminal_miss", "workspace_excursion",
          "sample_excursion", "feasible", "best_eligible")


def rescore(run: Path) -> tuple[list[dict], list[dict]]:
    """(stored rows, re-scored rows), the latter with deltas recomputed per trial."""
    st = RunStore(run)
    old = st.rows()
    new = []
    for r in old:
        tr = st.load_trajectory(r["trial"], r["solver"], r.get("repeat", 0))
        if tr is None or r["status"] != "ok":
            new.append(dict(r))
            continue
        ev = evaluate(st.problem(r["trial"]), tr, r.get("miss_tol"))
        new.append({**r, **{k: getattr(ev, k) for k in SCORES}, **ev.residuals})
    by_trial: dict[int, list[dict]] = {}
    for r in new:
        by_trial.setdefault(r["trial"], []).append(r)
    baselines = st.config().get("paper_baselines") or []
    for rows in by_trial.values():
        add_deltas(rows, baselines)
    return old, [clean(r) for r in new]


def _credit(r):
    c = credited_cost(r.get("cost"), r.get("flown_cost"))
    return float("nan") if c is None else c


def report(old: list[dict], new: list[dict]) -> list[str]:
    lines = ["| solver | rows | feasibility changed | max rel. change of credited cost | max |Δδ| | "
             "set the best before, may not now |", "|---|---|---|---|---|---|"]
    for s in dict.fromkeys(r["solver"] for r in old):
        pairs = [(a, b) for a, b in zip(old, new) if a["solver"] == s]
        flips = sum(bool(a.get("feasible")) != bool(b.get("feasible")) for a, b in pairs)
        cc = [abs(_credit(b) / _credit(a) - 1) for a, b in pairs if a["status"] == "ok" and _credit(a) > 0]
        dd = [abs(b["delta"] - a["delta"]) for a, b in pairs if a.get("delta") is not None
              and b.get("delta") is not None]
        lost = sum(a.get("delta") == 0.0 and a.get("feasible") and not b.get("best_eligible", True)
                   for a, b in pairs)
        lines.append(f"| {s} | {len(pairs)} | {flips} | {max(cc, default=float('nan')):.1e} | "
                     f"{max(dd, default=float('nan')):.1e} | {lost} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    if not RunStore(args.run).exists():
        print(f"rescore: {args.run}: not a run folder", file=sys.stderr)
        return 2
    old, new = rescore(Path(args.run))
    print("\n".join(report(old, new)))
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in new))
    return 0


if __name__ == "__main__":
    sys.exit(main())
