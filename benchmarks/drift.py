"""The follow-up's moving-threat benchmark (``drift-9``): the authors' published results beside mintex's.

The authors' study (aeballentine/hybrid_optimal_control_methods, ``minimum_threat/``, MIT licence) solves
the drift-9 problem from 48 starts to (0, 0) with a PINN -> shooting hybrid and logs every shooting run.
This script turns their files into committed tables and compares a ``mintex.compare`` run with them:

    python benchmarks/drift.py parse RAW          # RAW: a copy of their minimum_threat/ folder
        -> benchmarks/data/drift9/authors_runs.csv (every logged run) and nn_paths.npz (their network's paths)
    python benchmarks/drift.py report RUN [--out DIR] [--also RUN2]
        -> DIR/drift9.md and DIR/starts.csv: per start, their best converged J, mintex's best cost, who
           reaches it, delta; their network's paths scored by mintex's evaluator as the row "authors' PINN"

A logged run is *converged* when every residual (goal miss x1, x2 and H(tf)) is below 1e-4 in magnitude
(their criterion) and it stopped before their 200-evaluation limit.  Their shooting flies |tf| (their
``integration`` takes ``abs(tf)``), so a run that converges with tf < 0 is the same forward flight of
|tf|: it is counted as converged and flagged (``negative_tf``), not dropped.  The cost of a run is the
last entry of its "Final state" (J integrated along the converged co-states), printed to 4 significant
digits in their logs, so comparisons with it carry that rounding (about 5e-5 relative).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "benchmarks" / "data" / "drift9"
SOURCE = "aeballentine/hybrid_optimal_control_methods"
COMMIT = "b3066148e18a4ec28a1bc230015a2c0127ef36ad"
TOL = 1e-4  # their success rule: every residual below this
MAX_NFEV = 200  # their least_squares limit
SOLVERS = ("reference", "collocation", "ponn", "shooting-scipy", "pinn", "pinn-shooting")
DELTA = 1e-3  # "reaches the best": within this relative gap
RUN_FIELDS = (
    "x0",
    "y0",
    "run",
    "seed",
    "initial_cost",
    "runtime_s",
    "nfev",
    "tf",
    "p1_0",
    "p2_0",
    "res_x1",
    "res_x2",
    "res_H",
    "J",
    "converged",
    "negative_tf",
)


def _vector(text: str) -> list[float]:
    return [float(v) for v in text.strip().strip("[]").split()]


def parse_log(text: str) -> list[dict]:
    """The runs of one ``*_analytic_dynamic_random.txt`` log, in order."""
    runs = []
    for k, block in enumerate(b for b in text.split("~~~~~~~~~~~~~~~~~~~") if "Solver Run" in b):
        get = {m.group(1).strip(): m.group(2) for m in re.finditer(r"^([^:\n]+):\s*(.*)$", block, re.M)}
        sol = _vector(get["Solution (ans)"])
        res = _vector(get["Residual (integration(ans))"])
        final = _vector(get["Final state"])
        nfev = int(get["Number of iterations"])
        converged = all(abs(r) < TOL for r in res) and nfev < MAX_NFEV
        runs.append(
            {
                "run": k,
                "seed": "network" if "NN Initial" in block else "random",
                "initial_cost": float(get["Initial cost guess"]) if "Initial cost guess" in get else math.nan,
                "runtime_s": float(get["Runtime"].split()[0]),
                "nfev": nfev,
                "tf": sol[0],
                "p1_0": sol[1],
                "p2_0": sol[2],
                "res_x1": res[0],
                "res_x2": res[1],
                "res_H": res[2],
                "J": final[4],
                "converged": converged,
                "negative_tf": converged and sol[0] < 0,
            }
        )
    return runs


def _start_of(name: str) -> tuple[float, float]:
    x, y = name.split("_")[:2]
    return float(x), float(y)


def cmd_parse(args) -> int:
    import pandas as pd

    raw = Path(args.raw)
    logs = sorted((raw / "trial_three_shooting").glob("*_analytic_dynamic_random.txt"))
    if not logs:
        print(f"parse: {raw}/trial_three_shooting holds no *_analytic_dynamic_random.txt", file=sys.stderr)
        return 2
    rows = []
    for path in logs:
        x0, y0 = _start_of(path.name)
        rows += [{"x0": x0, "y0": y0, **r} for r in parse_log(path.read_text())]
    DATA.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows, columns=RUN_FIELDS).to_csv(DATA / "authors_runs.csv", index=False)
    paths = {}
    for path in sorted((raw / "trial_three").glob("*_NN_path.csv")):
        d = pd.read_csv(path)
        n = len(d) // 4
        cols = d[["t", "x1", "x2", "psi", "p1", "p2"]].to_numpy(np.float32)  # their values are float32
        x0, y0 = _start_of(path.name)
        paths[f"{x0:g}_{y0:g}"] = cols[: 4 * n].reshape(4, n, 6)
    np.savez_compressed(DATA / "nn_paths.npz", **paths)
    print(f"{len(rows)} runs of {len(logs)} logs, {len(paths)} network path files -> {DATA}")
    return 0


def authors_best(runs) -> dict:
    """Per start (x0, y0): their best converged J, tf and counts."""
    out = {}
    for (x0, y0), g in runs.groupby(["x0", "y0"]):
        conv = g[g.converged]
        best = conv.loc[conv.J.idxmin()] if len(conv) else None
        out[(x0, y0)] = {
            "runs": len(g),
            "converged": len(conv),
            "network_converged": int((conv.seed == "network").sum()),
            "negative_tf": int(conv.negative_tf.sum()),
            "J": float(best.J) if best is not None else math.nan,
            "tf": abs(float(best.tf)) if best is not None else math.nan,
            "seed": best.seed if best is not None else "",
        }
    return out


def score_network_paths(npz: Path = DATA / "nn_paths.npz") -> dict:
    """Their network's 4 paths per start, each scored by mintex's evaluator on the drift-9 problem: per start,
    the cheapest feasible path's (or, with none feasible, the least-missing one's) scores."""
    from mintex.physics.evaluate import evaluate
    from mintex.problem.presets import drift_problem
    from mintex.problem.trajectory import Trajectory

    out = {}
    with np.load(npz) as data:
        for key in data.files:
            start = tuple(float(v) for v in key.split("_"))
            if start == (0.0, 0.0):
                continue
            prob = drift_problem(start)
            evs = []
            for path in data[key]:
                t, x1, x2, psi, p1, p2 = path.astype(float).T
                evs.append(evaluate(prob, Trajectory(t, np.c_[x1, x2], psi, np.c_[p1, p2])))
            ok = [e for e in evs if e.feasible]
            e = min(ok, key=lambda e: e.credited_cost) if ok else min(evs, key=lambda e: e.terminal_miss)
            out[start] = {
                "cost": e.credited_cost,
                "miss": e.terminal_miss,
                "tf": e.tf,
                "feasible": len(ok),
                **{k: e.residuals.get(k, math.nan) for k in ("L1", "L3", "L4", "L5", "L6", "L7")},
            }
    return out


def _rows(run: Path) -> list[dict]:
    """The run's rows so far (:meth:`mintex.run.runstore.RunStore.rows_so_far`: a run in progress too)."""
    from mintex.run.runstore import RunStore

    return RunStore(run).rows_so_far()


def per_start(run: Path, also: list[Path] = ()) -> list[dict]:
    """One record per start of the run: the authors' best, mintex's best and each solver's cost.  The rows of
    the runs ``also`` (the same pairs) replace the run's rows of the same solvers (a solver re-run after a
    change)."""
    import pandas as pd

    from mintex.run.rows import eligible_cost

    pairs = json.loads((run / "pairs.json").read_text())
    theirs = authors_best(pd.read_csv(DATA / "authors_runs.csv"))
    positive = authors_best(
        pd.read_csv(DATA / "authors_runs.csv").assign(converged=lambda d: d.converged & (d.tf > 0))
    )
    nn = score_network_paths()
    rows = _rows(run)
    for other in also:
        if json.loads((other / "pairs.json").read_text()) != pairs:
            raise SystemExit(f"report: {other} holds other pairs than {run}")
        extra = _rows(other)
        again = {r["solver"] for r in extra}
        rows = [r for r in rows if r["solver"] not in again] + extra
    out = []
    for k, (start, _) in enumerate(pairs):
        key = (float(start[0]), float(start[1]))
        mine = {r["solver"]: r for r in rows if r["trial"] == k}
        costs = {s: eligible_cost(r) for s, r in mine.items()}
        finite = {s: c for s, c in costs.items() if math.isfinite(c)}
        best = min(finite.values()) if finite else math.nan
        a = theirs.get(key, {})
        out.append(
            {
                "start": key,
                "authors": a,
                "authors_tf_positive": positive.get(key, {}).get("J", math.nan),
                "nn": nn.get(key, {}),
                "best": best,
                "rows": mine,
                "costs": costs,
                "reach": sorted(s for s, c in finite.items() if c <= best * (1 + DELTA)),
                "best_solver": min(finite, key=finite.get) if finite else "",
                "tf": mine[min(finite, key=finite.get)].get("tf") if finite else math.nan,
            }
        )
    return out


PRINTED = 5e-5  # their logs print J with 4 decimals: |J - printed J| <= 5e-5


def _f(v, fmt=".4f") -> str:
    return "–" if v is None or not math.isfinite(float(v)) else format(float(v), fmt)


def _median(values) -> float:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.median(vals)) if vals else math.nan


def summary(records: list[dict]) -> list[str]:
    """The targets of the comparison, as measured."""
    conv = [r for r in records if r["authors"].get("converged")]
    lower = [r for r in conv if r["best"] < r["authors"]["J"] - PRINTED]
    equal = [r for r in conv if abs(r["best"] - r["authors"]["J"]) <= PRINTED + 1e-6 * r["authors"]["J"]]
    higher = [r for r in conv if not (r in lower or r in equal)]
    none = [r for r in records if not r["authors"].get("converged")]
    pmp = ("ponn", "shooting-scipy", "pinn-shooting")
    ref_ok = [r for r in none if math.isfinite(r["costs"].get("reference", math.nan))]
    pmp_ok = [r for r in none if any(math.isfinite(r["costs"].get(s, math.nan)) for s in pmp)]
    ponn = [r for r in records if "ponn" in r["reach"]]
    ponn_cpu = _median(r["rows"]["ponn"].get("cpu_s") for r in records if "ponn" in r["rows"])
    lines = [
        f"- Starts solved so far: {len(records)} of 48 (every solver's row present on "
        f"{sum(1 for r in records if all(s in r['rows'] for s in SOLVERS))}).",
        f"- Where the authors' hybrid converged ({len(conv)} starts): mintex's best is cheaper on {len(lower)}, "
        "equal "
        f"within their printed digits (5e-5) on {len(equal)}, dearer on {len(higher)}"
        + (
            ": " + ", ".join(f"{_start(r)} ({r['best']:.4f} vs {r['authors']['J']:.4f})" for r in higher)
            if higher
            else ""
        )
        + ".",
        f"- Where no run of theirs converged ({len(none)} starts): `reference` feasible on {len(ref_ok)}, "
        "a Pontryagin "
        f"method (ponn, shooting-scipy or pinn-shooting) on {len(pmp_ok)}, both on "
        f"{sum(1 for r in ref_ok if r in pmp_ok)}"
        + (
            ": not on " + ", ".join(_start(r) for r in none if not (r in ref_ok and r in pmp_ok))
            if len(none) > sum(1 for r in ref_ok if r in pmp_ok)
            else ""
        )
        + ".",
        f"- `ponn` within {DELTA:g} of the best on {len(ponn)} of {len(records)} starts, "
        f"median CPU {ponn_cpu:.2f} s.",
    ]
    pinn = [r["costs"].get("pinn", math.nan) for r in records]
    nn = [r["nn"].get("cost", math.nan) if r["nn"].get("feasible") else math.nan for r in records]
    pinn_miss = _median(r["rows"]["pinn"].get("terminal_miss") for r in records if "pinn" in r["rows"])
    nn_miss = _median(r["nn"].get("miss") for r in records)
    lines.append(
        f"- `pinn` (fast) feasible on {sum(map(math.isfinite, pinn))} starts, median cost {_median(pinn):.4f}, "
        f"median replayed miss {pinn_miss:.2g} m; "
        f"the authors' PINN (best of its 4 paths, scored by mintex) feasible on {sum(map(math.isfinite, nn))}, "
        f"median cost {_median(nn):.4f}, median replayed miss {nn_miss:.2g} m."
    )
    return lines


def _start(r) -> str:
    return f"({r['start'][0]:g}, {r['start'][1]:g})"


def solver_table(records: list[dict]) -> list[str]:
    lines = [
        "| solver | feasible | within 1e-3 of the best | median δ | median CPU s | median wall s |",
        "|---|---|---|---|---|---|",
    ]
    for s in SOLVERS:
        have = [r for r in records if s in r["rows"]]
        feas = [r for r in have if math.isfinite(r["costs"][s])]
        gaps = [r["costs"][s] / r["best"] - 1 for r in feas]
        lines.append(
            f"| `{s}` | {len(feas)}/{len(have)} | {sum(1 for r in have if s in r['reach'])} | "
            f"{_f(_median(gaps), '.1e')} | {_f(_median(r['rows'][s].get('cpu_s') for r in have), '.1f')} | "
            f"{_f(_median(r['rows'][s].get('wall_time_s') for r in have), '.1f')} |"
        )
    nn = [r for r in records if r["nn"]]
    feas = [r for r in nn if r["nn"].get("feasible")]
    lines.append(
        f"| the authors' PINN (best of 4 paths) | {len(feas)}/{len(nn)} | "
        f"{sum(1 for r in feas if r['nn']['cost'] <= r['best'] * (1 + DELTA))} | "
        f"{_f(_median(r['nn']['cost'] / r['best'] - 1 for r in feas), '.1e')} | – | – |"
    )
    return lines


def start_table(records: list[dict]) -> list[str]:
    head = [
        "start",
        "their runs converged",
        "their best J",
        "(tf > 0 only)",
        "mintex best",
        "reached by",
        "δ vs theirs",
        *SOLVERS,
        "their PINN: cost / miss m",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in records:
        a = r["authors"]
        d = r["best"] / a["J"] - 1 if a.get("converged") else math.nan
        nn = r["nn"]
        lines.append(
            "| "
            + " | ".join(
                [
                    _start(r),
                    f"{a.get('converged', 0)}/{a.get('runs', 0)}",
                    _f(a.get("J")),
                    _f(r["authors_tf_positive"]),
                    _f(r["best"]),
                    ", ".join(r["reach"]) or "–",
                    _f(d, "+.1e"),
                    *(_f(r["costs"].get(s)) for s in SOLVERS),
                    f"{_f(nn.get('cost'))} / {_f(nn.get('miss'), '.2g')}" if nn else "–",
                ]
            )
            + " |"
        )
    return lines


def cmd_report(args) -> int:
    import pandas as pd

    run = Path(args.run)
    if not (run / "pairs.json").is_file():
        print(f"report: {run}: not a run folder (no pairs.json)", file=sys.stderr)
        return 2
    also = [Path(p) for p in args.also]
    records = [r for r in per_start(run, also) if r["rows"]]
    out = Path(args.out) if args.out else run / "drift9"
    out.mkdir(parents=True, exist_ok=True)
    config = json.loads((run / "config.json").read_text())
    text = [
        "# drift-9: the follow-up's 48 starts, mintex beside the authors' published runs",
        "",
        f"Problem: the follow-up's moving 9-peak field (`--field drift-9`), v = 3, lam = 0, goal (0, 0), no box "
        f"constraint. Run `{run.name}`: {', '.join(config.get('solvers', []))}, preset {config.get('preset')}"
        + "".join(
            f"; the rows of {', '.join(json.loads((o / 'config.json').read_text()).get('solvers', []))} "
            f"from the later run `{o.name}`"
            for o in also
        )
        + ". "
        f"The authors' runs: {SOURCE} at {COMMIT[:10]} (MIT licence), parsed into "
        "`benchmarks/data/drift9/authors_runs.csv`; their best J counts every converged run (|tf| flown: their "
        "shooting integrates abs(tf)); the column (tf > 0 only) drops those that converged with tf < 0. "
        "Costs are mintex's credited cost, max(own, flown), of feasible answers.",
        "",
        "## Summary",
        "",
        *summary(records),
        "",
        "## Per solver",
        "",
        *solver_table(records),
        "",
        "## Per start",
        "",
        *start_table(records),
        "",
    ]
    (out / "drift9.md").write_text("\n".join(text))
    flat = [
        {
            "x0": r["start"][0],
            "y0": r["start"][1],
            "authors_converged": r["authors"].get("converged", 0),
            "authors_J": r["authors"].get("J", math.nan),
            "authors_J_tf_positive": r["authors_tf_positive"],
            "mintex_best": r["best"],
            "best_solver": r["best_solver"],
            "best_tf": r["tf"],
            "reached_by": " ".join(r["reach"]),
            **{f"cost_{s}": r["costs"].get(s, math.nan) for s in SOLVERS},
            **{f"authors_pinn_{k}": v for k, v in r["nn"].items()},
        }
        for r in records
    ]
    pd.DataFrame(flat).to_csv(out / "starts.csv", index=False)
    print("\n".join(summary(records)))
    print(f"-> {out / 'drift9.md'}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/drift.py", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("parse", help="the authors' logs and network paths -> benchmarks/data/drift9")
    p.add_argument("raw", help="a copy of their minimum_threat/ folder")
    p = sub.add_parser("report", help="a drift-9 run beside the authors' results")
    p.add_argument("run", help="the run folder of `mintex.compare --field drift-9 --pairs drift-9`")
    p.add_argument("--out", help="report folder (default RUN/drift9)")
    p.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="RUN2",
        help="a later run of some solvers on the same pairs: its rows replace RUN's for those solvers",
    )
    args = ap.parse_args(argv)
    return cmd_parse(args) if args.cmd == "parse" else cmd_report(args)


if __name__ == "__main__":
    sys.exit(main())
