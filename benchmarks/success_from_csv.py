"""Success at every tolerance from a report's stored ``results.csv`` (no run folder needed).

Reports kept in docs/results/<date>/ hold their rows as CSV but not the run folder, so
``python -m mintex.report`` cannot be rerun on them.  This writes ``table_success_vs_tolerance``
(CSV, LaTeX) and ``fig_success_vs_tolerance`` for those rows with :mod:`mintex.report.success`, the same
code the report uses; the problem's mode comes from the folder's ``config.json``.

    python benchmarks/success_from_csv.py docs/results/2026-12-15/paper-static [--out DIR]
"""

from __future__ import annotations

import json
import math
import sys
from argparse import ArgumentParser
from pathlib import Path

import pandas as pd

from mintex.report import success
from mintex.report.build import to_latex, write_table

NUMERIC_TEXT = ("status", "message", "solver", "preset", "costate_source", "delta_paper_vs")


def rows_of(csv: Path) -> list[dict]:
    """The rows of a report's results.csv as the store gives them (booleans, NaN for empty cells)."""
    frame = pd.read_csv(csv)
    out = []
    for rec in frame.to_dict("records"):
        for k in ("feasible", "skipped", "parallel"):
            if k in rec and not isinstance(rec[k], bool):
                rec[k] = str(rec[k]).lower() == "true"
        for k, v in rec.items():
            if k not in NUMERIC_TEXT and isinstance(v, float) and math.isnan(v):
                rec[k] = float("nan")
        out.append(rec)
    return out


def main(argv=None) -> int:
    ap = ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", help="a report folder holding results.csv and config.json")
    ap.add_argument("--out", help="where to write (default: the folder)")
    args = ap.parse_args(argv)
    folder = Path(args.folder)
    out = Path(args.out) if args.out else folder
    out.mkdir(parents=True, exist_ok=True)
    config = json.loads((folder / "config.json").read_text())
    box = success.box_constrained(config.get("problem", {}))
    rows = rows_of(folder / "results.csv")
    solvers = [s for s in config["solvers"] if any(r["solver"] == s for r in rows)]
    tol = success.default_tolerance(rows)
    tab = success.table(rows, solvers, box)
    write_table(out, "table_success_vs_tolerance", tab, to_latex(
        tab, f"Fraction of each solver's attempted pairs solved at every tolerance {success.mode_suffix(box)}.",
        "tab:success-vs-tolerance"))
    success.figure(rows, solvers, box, out / "fig_success_vs_tolerance", tol)
    print(tab.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
