"""The authors' published pair: ``pinn --preset paper`` (and any reading of it) beside the authors' own
PINN answer (tests/data/published/00-57-40-dynamic.csv) and the best known cost.

    python benchmarks/published.py solve [--reading NAME] [--option KEY=VALUE ...] [--out runs/published]
    python benchmarks/published.py screen [--workers 2] [--only a,b] [--epochs N] [--out runs/published]
    python benchmarks/published.py pairs --readings n-D[,..] [--trials 5] [--workers 2] [--out runs/published]
    python benchmarks/published.py summary [--out runs/published]
    python benchmarks/published.py readings

The pair: start (-4.2610054, 11.437855), goal (8.628517, -1.378726) on paper-time-varying, v = 10, lam = 0,
the paper's formulation (no box constraint).  ``solve`` trains one network (one ``mintex.solve`` process,
seed 0, 10,000 epochs) and prints J, tf, the miss, L1-L9 and CPU beside the CSV's values (the L-terms of
its own derivative columns against its target columns) and the best known cost (``reference``, solved
once and kept in OUT/best.json).  ``screen`` runs every reading of :data:`READINGS` not yet in OUT
(resumable: one OUT/<reading>.json row and .csv trajectory each), ``summary`` prints and writes
OUT/summary.md: each reading's levels, its numbers and whether it **reproduces the pair**: feasible,
delta <= 1e-3 against the best known cost (credited with max(cost, flown cost)), tf within 1 % of the
CSV's, and L3, L4, L7 each at most 10 x the CSV's.  The summary scores every reading's stored trajectory
(OUT/<reading>.csv) again with the current evaluator, so that readings run under older scoring code compare
on one footing.  ``pairs`` runs the readings that reproduce the pair on the 5 + 5 screen pairs (the first
``--trials`` make-benchmark pairs of each paper field, the paper's formulation, ``reference`` beside them:
OUT/pairs/<field>/<reading>, resumable), and the summary adds their Tables II/III closeness
(benchmarks/paper_readings.py's: mean |log10(ours / paper)| over L1-L9) and success.

The readings vary the choices the paper's text leaves open and the authors' CSV or follow-up code
(aeballentine/hybrid_optimal_control_methods, minimum_threat/run.py, training_min_threat_multi.py) hint
at; each factor names its source.  The design: a 2^(7-3) resolution-IV fraction on the seven factors
A-G (generators E = ABC, F = BCD, G = ACD: main effects clear of two-factor interactions), s1-s16, and
a neighbourhood of the near miss measured before the screen (n0: tf's start 1.25 x and positions in
metres), n0 with each other factor changed alone (n-B ... n-G, n-H for the raw start input).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CSV = ROOT / "tests" / "data" / "published" / "00-57-40-dynamic.csv"
PAIR = {"workspace": [[-15, 15], [-15, 15]], "speed": 10.0, "lam": 0.0, "field": "paper-time-varying",
        "start": [-4.2610054, 11.437855], "goal": [8.628517, -1.378726], "box_constraint": False}
TERMS = tuple(f"L{k}" for k in range(1, 10))
DELTA_MAX, TF_TOL, TERM_FACTOR = 1e-3, 0.01, 10.0  # the reproduction rule

# factor: (the choice, its source, options at level "-" (the preset, r7), options at level "+")
FACTORS = {
    "A": ("tf's initial value", "follow-up (1.25-2 x); the CSV's tf is 1.22 x",
          {"tf_start": 0.0}, {"tf_start": 1.25}),
    "B": ("how tf is learned", "follow-up: out of Adam for 500 epochs, then its own group at lr 1e-3",
          {"tf_delay": 0, "tf_lr": 0.0}, {"tf_delay": 500, "tf_lr": 1e-3}),
    "C": ("output scaling", "follow-up: raw outputs (positions in metres)",
          {"out_scale": "workspace"}, {"out_scale": "metres"}),
    "D": ("co-states' starting size", "the CSV: |p| 0.4-0.7 (ours about 0.04)",
          {"p_scale": 1.0}, {"p_scale": 10.0}),
    "E": ("weighting", "follow-up: by value, r = exp(L) + 0.5 exp(L/1e-4); paper: gradient annealing",
          {"value_weights": False}, {"value_weights": True}),
    "F": ("residual form and loss", "follow-up: tau-residuals (x tf) under Huber 0.1; paper: t-residuals, MSE",
          {"residual": "time", "loss": "mse"}, {"residual": "tau", "loss": "huber"}),
    "G": ("learning rate", "follow-up: Adam 3e-4, x 0.8 at 5,000 and 10,000; paper: 1e-3, / 10 at 7,500",
          {"lr": 1e-3, "lr_steps": ""}, {"lr": 3e-4, "lr_steps": "5000,10000"}),
    "H": ("start input", "follow-up: raw inputs", {"in_scale": "workspace"}, {"in_scale": "metres"}),
}


def _fraction() -> dict[str, dict[str, int]]:
    out = {}
    for i in range(16):
        a, b, c, d = (1 if i >> k & 1 else -1 for k in range(4))
        out[f"s{i + 1}"] = {"A": a, "B": b, "C": c, "D": d, "E": a * b * c, "F": b * c * d, "G": a * c * d}
    return out


def _levels() -> dict[str, dict[str, int]]:
    """The neighbourhood of the near miss first (the likeliest to reproduce), then the fraction."""
    near = {"A": 1, "C": 1}
    out = {"n0": dict(near)}
    for f in "BDEFGH":
        out[f"n-{f}"] = {**near, f: 1}
    return {**out, **_fraction()}


def options_of(signs: dict[str, int]) -> dict:
    """The options of a reading, every factor's given at its level ("-" where ``signs`` has none: reading r7's
    values), so that a reading means the same whatever ``pinn --preset paper``'s defaults are."""
    opts: dict = {}
    for f, (_, _, minus, plus) in FACTORS.items():
        opts.update(plus if signs.get(f, -1) > 0 else minus)
    return opts


READINGS = {name: options_of(signs) for name, signs in _levels().items()}
LEVELS = _levels()


def option_text(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)


def csv_values(path: Path = CSV) -> dict:
    """The authors' answer in its own terms: its L1-L9 (derivative columns against target columns, as the
    paper defines them), tf, its cost (trapezoid of its running-cost column) and its training time."""
    import pandas as pd

    d = pd.read_csv(path)
    sq = lambda a, b: float(np.mean((d[a] - d[b]) ** 2))  # noqa: E731
    x0 = (d.x0[0], d.y0[0])
    xf = (d.xf[0], d.yf[0])
    t, c = d.time.to_numpy(), d.cost.to_numpy()
    return {"L1": sq("hamiltonian", "hamiltonian_desired"), "L2": sq("h_dot", "h_dot_desired"),
            "L3": sq("x1_dot", "x1_desired"), "L4": sq("x2_dot", "x2_desired"),
            "L5": sq("p1_dot", "p1_desired"), "L6": sq("p2_dot", "p2_desired"),
            "L7": float(np.mean(d.control_constraint ** 2)),
            "L8": float((d.x1.iloc[0] - x0[0]) ** 2 + (d.x2.iloc[0] - x0[1]) ** 2),
            "L9": float((d.x1.iloc[-1] - xf[0]) ** 2 + (d.x2.iloc[-1] - xf[1]) ** 2),
            "tf": float(t[-1]), "cost": float(np.sum(0.5 * (c[1:] + c[:-1]) * np.diff(t))),
            "cpu_s": float(d.elapsed_time[0])}


def _solve(solver: str, preset: str, options: dict, out: Path, name: str, timeout: float = 3600) -> dict:
    """One ``mintex.solve`` of the pair in its own process; the row is kept in OUT/<name>.json."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as fh:
        json.dump(PAIR, fh)
    cmd = [sys.executable, "-m", "mintex.solve", fh.name, "--solver", solver, "--preset", preset,
           "--timeout", f"{timeout:g}", "--trajectory", str(out / f"{name}.csv")]
    for k, v in options.items():
        cmd += ["--option", f"{k}={option_text(v)}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    Path(fh.name).unlink(missing_ok=True)
    try:
        row = json.loads(proc.stdout)
    except json.JSONDecodeError:
        row = {"status": "error", "message": (proc.stderr.strip().splitlines() or ["no output"])[-1]}
    row["options"] = options
    tmp = out / f"{name}.json.tmp"
    tmp.write_text(json.dumps(row, indent=1))
    tmp.replace(out / f"{name}.json")
    return row


BEST_SOLVERS = ("reference", "ponn", "collocation")


def best_known(out: Path) -> dict:
    """The cheapest feasible answer of ``reference``, ``ponn`` and ``collocation`` on the pair (solved once,
    kept in OUT/best.json with the solver that gave it)."""
    path = out / "best.json"
    if path.is_file():
        return json.loads(path.read_text())
    rows = {s: _solve(s, "default", {}, out, f"best-{s}") for s in BEST_SOLVERS}
    ok = {s: r for s, r in rows.items() if r.get("feasible") and math.isfinite(credited(r))}
    if not ok:
        raise SystemExit("published: no solver of " + ", ".join(BEST_SOLVERS) + " found a feasible answer")
    solver = min(ok, key=lambda s: credited(ok[s]))
    best = {**ok[solver], "best_solver": solver}
    path.write_text(json.dumps(best, indent=1))
    return best


def credited(row: dict) -> float:
    vals = [row.get("cost"), row.get("flown_cost")]
    vals = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
    return max(vals) if vals else float("nan")


def verdict(row: dict, best: float, ref: dict) -> tuple[bool, list[str]]:
    """Whether ``row`` reproduces the pair, and the rule's parts it misses."""
    res = row.get("residuals") or {}
    delta = credited(row) / best - 1
    misses = []
    if not row.get("feasible"):
        misses.append("infeasible")
    if not delta <= DELTA_MAX:
        misses.append(f"delta {delta:.1e}")
    tf = row.get("tf")
    if tf is None or not abs(float(tf) / ref["tf"] - 1) <= TF_TOL:
        misses.append(f"tf {float(tf if tf is not None else 'nan'):.3f}")
    for k in ("L3", "L4", "L7"):
        v = res.get(k)
        if v is None or not float(v) <= TERM_FACTOR * ref[k]:
            misses.append(f"{k} {float(v if v is not None else 'nan'):.1e}")
    return not misses, misses


def _g(v, fmt=".2e") -> str:
    try:
        return format(float(v), fmt)
    except (TypeError, ValueError):
        return "–"


def table(rows: dict[str, dict], best: dict, ref: dict) -> list[str]:
    """Markdown: the CSV, the best known, then each row; J, tf, miss, L1-L9, CPU and the verdict."""
    b = credited(best)
    head = ["", "J (credited)", "δ", "tf", "miss (m)", *TERMS, "CPU s", "reproduces"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines.append("| the authors' PINN (CSV) | " + " | ".join(
        [_g(ref["cost"], ".6f"), _g(ref["cost"] / b - 1), _g(ref["tf"], ".4f"), "–",
         *(_g(ref[k]) for k in TERMS), f"{ref['cpu_s']:.0f} (GPU)", "–"]) + " |")
    theirs = rescored({"cpu_s": None}, CSV)  # the authors' samples through mintex's evaluator: the rule's check
    rows = {"the authors' PINN, scored by mintex": theirs, **rows}
    lines.append(f"| best known (`{best.get('best_solver', 'reference')}`) | " + " | ".join(
        [_g(b, ".6f"), "0", _g(best.get("tf"), ".4f"), _g(best.get("terminal_miss")), *(["–"] * 9),
         _g(best.get("cpu_s"), ".1f"), "–"]) + " |")
    for name, row in rows.items():
        ok, misses = verdict(row, b, ref)
        res = row.get("residuals") or {}
        lines.append(f"| {name} | " + " | ".join(
            [_g(credited(row), ".6f"), _g(credited(row) / b - 1), _g(row.get("tf"), ".4f"),
             _g(row.get("terminal_miss")), *(_g(res.get(k)) for k in TERMS), _g(row.get("cpu_s"), ".0f"),
             "**yes**" if ok else "no: " + ", ".join(misses)]) + " |")
    return lines


def cmd_solve(args) -> int:
    out = Path(args.out)
    opts = dict(READINGS[args.reading]) if args.reading else {}
    for item in args.option or []:
        key, _, value = item.partition("=")
        opts[key.strip()] = value.strip()
    if args.epochs:
        opts["epochs"] = args.epochs
    name = args.reading or "preset"
    best = best_known(out)
    row = _solve("pinn", "paper", opts, out, f"solve-{name}")
    print(f"pinn --preset paper{' (reading ' + args.reading + ')' if args.reading else ''}"
          f"{' ' + json.dumps(opts) if opts else ''} on the published pair; {row.get('message', '')}")
    print("\n".join(table({f"`pinn --preset paper` {name}": row}, best, csv_values())))
    return 0 if row.get("status") == "ok" else 1


def cmd_screen(args) -> int:
    out = Path(args.out)
    names = [n.strip() for n in args.only.split(",")] if args.only else list(READINGS)
    unknown = [n for n in names if n not in READINGS]
    if unknown:
        print(f"published: unknown reading {', '.join(unknown)}", file=sys.stderr)
        return 2
    best_known(out)
    todo = [n for n in names if not (out / f"{n}.json").is_file()]
    print(f"published: {len(names) - len(todo)} readings finished, {len(todo)} to run", flush=True)

    def one(name):
        opts = {**READINGS[name], **({"epochs": args.epochs} if args.epochs else {})}
        row = _solve("pinn", "paper", opts, out, name)
        print(f"published: {name} J {credited(row):.6f} tf {_g(row.get('tf'), '.4f')} "
              f"cpu {_g(row.get('cpu_s'), '.0f')} s", flush=True)

    with ThreadPoolExecutor(max_workers=args.workers) as pool:
        list(pool.map(one, todo))
    return cmd_summary(args)


def rescored(row: dict, csv: Path) -> dict:
    """``row`` with the current evaluator's scores of its stored trajectory (the row itself without one)."""
    import pandas as pd

    from mintex.physics.evaluate import evaluate
    from mintex.problem.loader import loads_problem
    from mintex.problem.trajectory import Trajectory

    if not csv.is_file():
        return row
    d = pd.read_csv(csv)
    p = np.c_[d.p1, d.p2] if "p1" in d else None
    ev = evaluate(loads_problem(json.dumps(PAIR)), Trajectory(d.time.to_numpy(float), np.c_[d.x1, d.x2],
                                                             d.psi.to_numpy(float), p))
    keys = ("cost", "flown_cost", "terminal_miss", "tf", "feasible", "residuals")
    return {**row, **{k: getattr(ev, k) for k in keys}}


def pair_command(name: str, field: str, args) -> list[str]:
    """The compare run of one reading on the screen pairs of one field."""
    cmd = [sys.executable, "-m", "mintex.compare", "--solvers", "pinn:paper,reference", "--preset", "paper",
           "--trials", str(args.trials), "--workers", str(args.workers), "--timeout", "3600", "--resume",
           "--box-constraint", "false", "--field", field, "--out", str(Path(args.out) / "pairs" / field / name),
           "--no-progress"]
    for k, v in READINGS[name].items():
        cmd += ["--option", f"pinn:paper.{k}={option_text(v)}"]
    return cmd


def cmd_pairs(args) -> int:
    names = [n.strip() for n in args.readings.split(",") if n.strip()]
    if not names or any(n not in READINGS for n in names):
        print(f"published: --readings {args.readings}: names of {', '.join(READINGS)}", file=sys.stderr)
        return 2
    for name in names:
        for field in ("paper-static", "paper-time-varying"):
            print("$", " ".join(["python", *pair_command(name, field, args)[1:]]), flush=True)
            rc = subprocess.run(pair_command(name, field, args), cwd=ROOT).returncode
            if rc:
                return rc
    return 0


def pairs_table(out: Path) -> list[str]:
    """Per reading run on the screen pairs: success, delta median and closeness per field."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from paper_readings import summarize  # noqa: E402 - the first screen's statistics

    from mintex.run.runstore import RunStore

    root = out / "pairs" / "paper-static"
    done = sorted(p.name for p in root.glob("*")) if root.is_dir() else []
    if not done:
        return []
    lines = ["", "Readings that reproduce the pair, on the first `make benchmark` pairs of each field (their "
             "count in each row; paper's formulation; closeness: mean |log10(ours / paper)| over L1-L9 of the "
             "ok rows against Tables II and III, 0 is the paper's):", "",
             "| reading | field | success | δ median vs best | closeness | L3, L4, L7 within 10 × | CPU s |",
             "|---|---|---|---|---|---|---|"]
    for name in done:
        for field in ("paper-static", "paper-time-varying"):
            store = RunStore(out / "pairs" / field / name)
            s = summarize(store, field)
            if s.get("state") == "pending":
                continue
            deltas = sorted(r["delta"] for r in store.rows()
                            if r["solver"] == "pinn:paper" and r.get("feasible") and r.get("delta") is not None)
            med = _g(deltas[len(deltas) // 2]) if deltas else "–"
            close = "–" if s["closeness"] is None else f"{s['closeness']:.2f}"
            lines.append(f"| {name} | {field} | {s['success']}/{s['done']} of {s['trials']} | {med} | {close} | "
                         f"{'yes' if s['within10'] else 'no'} | {_g(s['cpu'], '.0f')} |")
    return lines


def cmd_summary(args) -> int:
    out = Path(args.out)
    known = best_known(out)
    best, ref = rescored(known, out / f"best-{known.get('best_solver', 'reference')}.csv"), csv_values()
    rows = {n: rescored(json.loads((out / f"{n}.json").read_text()), out / f"{n}.csv")
            for n in READINGS if (out / f"{n}.json").is_file()}
    lines = ["# The published pair: readings of `pinn --preset paper`", "",
             "Paper-time-varying, start (-4.2610054, 11.437855), goal (8.628517, -1.378726), the paper's "
             "formulation; 10,000 epochs, seed 0. A reading reproduces the pair when it is feasible, "
             f"δ ≤ {DELTA_MAX:g}, tf within {TF_TOL:.0%} of the CSV's and L3, L4, L7 ≤ {TERM_FACTOR:g} × "
             "the CSV's. The CSV's row is its own columns (J: the trapezoid of its running-cost column); the "
             "next row scores its samples with mintex's evaluator (J credited: max(cost, flown cost)), as every "
             "reading is scored.",
             "", "| factor | choice | source | level + |", "|---|---|---|---|"]
    for f, (what, src, _, plus) in FACTORS.items():
        lines.append(f"| {f} | {what} | {src} | {', '.join(f'{k}={option_text(v)}' for k, v in plus.items())} |")
    lines += ["", "| reading | + factors |", "|---|---|"]
    lines += [f"| {n} | {''.join(f for f, s in LEVELS[n].items() if s > 0) or '(the preset)'} |" for n in rows]
    lines += ["", *table(rows, best, ref)]
    pending = [n for n in READINGS if n not in rows]
    if pending:
        lines += ["", f"Pending: {', '.join(pending)}."]
    lines += pairs_table(out)
    text = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(text)
    print(text)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="published", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("solve", "screen", "pairs", "summary", "readings"):
        p = sub.add_parser(name)
        p.add_argument("--out", default="runs/published")
        if name == "solve":
            p.add_argument("--reading", choices=sorted(READINGS))
            p.add_argument("--option", action="append", help="KEY=VALUE for pinn --preset paper")
        if name in ("solve", "screen"):
            p.add_argument("--epochs", type=int, default=0, help="override the 10,000 epochs (tests)")
        if name in ("screen", "pairs"):
            p.add_argument("--workers", type=int, default=2)
        if name == "screen":
            p.add_argument("--only", default="")
        if name == "pairs":
            p.add_argument("--readings", required=True)
            p.add_argument("--trials", type=int, default=5)
    args = ap.parse_args(argv)
    if args.cmd == "readings":
        for n, opts in READINGS.items():
            print(n, json.dumps(opts))
        return 0
    cmds = {"solve": cmd_solve, "screen": cmd_screen, "pairs": cmd_pairs, "summary": cmd_summary}
    return cmds[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
