"""The paper's PINN recipe read every way its text allows: a fractional-factorial screen of
``pinn --preset paper`` (docs/pinn.md, "Readings of the paper's text").

    python benchmarks/paper_readings.py run [--trials 5] [--workers 2] [--timeout 3600] [--out runs/readings]
        [--fields paper-static,paper-time-varying] [--only r1,r2] [--epochs N] [--dry-run]
    python benchmarks/paper_readings.py summary [--out runs/readings]
    python benchmarks/paper_readings.py archive --to docs/results/<date>/readings [--out runs/readings]
    python benchmarks/paper_readings.py design

The design lives here only.  Seven two-level factors (the six open choices, the third split into
mode and cap), ``-`` = the base level (the preset the screen started from, 2026-12-19): a 2^(7-4)
resolution-III fraction in 8 readings r1-r8 (generators D = -AB, E = -AC, F = -BC, G = ABC, so r1 is
the base; every main effect is estimable, aliased with two-factor interactions), plus three readings
for the third levels, each one change from r1: L1-L9 annealed with L10 fixed at 1, the same with a
small w_L10 = 0.01, and the reference "heaviest" (Table I's largest weight: L5 on the time-varying
field; on the static field it is L1, r1's, so that reading runs on the time-varying field only).
A reading is given to compare as the options in which it differs from ``pinn --preset paper``
(mintex/neural/pinn/paper.py PaperConfig), so the design stays the same when the preset takes the closest
reading; ``run`` skips the run folders that are finished as that reading (their network's resolved
configuration has its levels).  An unfinished folder begun under other preset defaults cannot be
resumed (its stored options mean another configuration now): ``run`` says so and goes on with the next
reading; delete the folder to run that reading again.

``run``: per reading and field one resumable run folder ``OUT/<field>/<reading>`` of
``python -m mintex.compare --solvers pinn:paper,reference --preset paper --box-constraint false``
(the paper's formulation: no state constraint), readings in turn, both fields each, so that a
screen stopped at any point holds whole readings; run it again to continue.  ``summary``: per
field and reading the mean and sigma of the unweighted L1-L9 and of delta_paper over the ``ok``
rows of finished trials beside Tables II/III, the success rate (ok and feasible), CPU s per solve,
and the closeness to the paper: mean over the table's L1-L9 of |log10(our mean / paper mean)|
(the least is marked); "10x" says whether L3, L4 and L7 are all within a factor 10 of the paper;
then the readings finished on both fields by their mean closeness (the least marked: the closest to
Tables II and III together).  Missing readings show as pending.  Writes OUT/summary.md.
``archive``: copies each run folder's rows and metadata (not its trajectories or checkpoints) to a
folder kept in git, so a screen run over several sessions on different machines keeps its finished
trials: ``summary --out`` reads such a folder, and copying it back to OUT lets ``run`` resume from it.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mintex.problem.presets import paper_results  # noqa: E402
from mintex.run.runstore import RunStore  # noqa: E402

FIELDS = ("paper-static", "paper-time-varying")
LABEL = "pinn:paper"
TERMS = tuple(f"L{k}" for k in range(1, 10))

# factor: (what the paper leaves open, option key, level "-" (the base, r1), level "+")
FACTORS = {
    "A": ("annealed terms", "anneal_terms", "all", "L8,L9"),
    "B": ("reference loss", "anneal_ref", "L1", "L9"),
    "C": ("lambda_k and Table I", "anneal_mode", "replace", "multiply"),
    "D": ("cap on lambda_k (x Table I)", "anneal_cap", 0.0, 10.0),
    "E": ("w_L10", "w_l10", 1.0, 0.0),
    "F": ("tf", "tf", "head", "output"),
    "G": ("stopping tolerance", "tol", 1e-3, 0.0),
}
# The choices the second screen (benchmarks/published.py) varies, held here at the values this screen ran
# with: a reading gives them to compare wherever ``pinn --preset paper``'s defaults now differ, so that this
# design keeps meaning what it measured.
FIXED = {"tf_start": 0.0, "tf_delay": 0, "tf_lr": 0.0, "out_scale": "workspace", "in_scale": "workspace",
         "p_scale": 1.0, "value_weights": False, "residual": "time", "loss": "mse", "lr_steps": ""}
SHORT = {"L8,L9": "L8-9", "replace": "repl", "multiply": "mult", "output": "out", "heaviest": "heavy"}


def _signs(a: int, b: int, c: int) -> dict[str, int]:
    return {"A": a, "B": b, "C": c, "D": -a * b, "E": -a * c, "F": -b * c, "G": a * b * c}


DESIGN = [_signs(a, b, c) for c in (-1, 1) for b in (-1, 1) for a in (-1, 1)]  # standard order
EXTRAS = {  # the third levels, each one change from r1: (changed options, fields)
    "l10-fixed": ({"anneal_terms": "L1-L9"}, FIELDS),
    "l10-small": ({"anneal_terms": "L1-L9", "w_l10": 0.01}, FIELDS),
    "ref-heaviest": ({"anneal_ref": "heaviest"}, ("paper-time-varying",)),
}


def preset_defaults() -> dict:
    """``pinn --preset paper``'s values of the factors' options (PaperConfig and the preset's overrides)."""
    from mintex.run import solvers
    cfg = solvers.get("pinn").check_options("paper", {})
    return {key: getattr(cfg, key) for key in [*(v[1] for v in FACTORS.values()), *FIXED]}


def readings() -> dict[str, dict]:
    """name -> {"options": the options given to compare (where the reading differs from the preset's
    defaults), "levels": factor -> level, "fields": fields run}."""
    defaults = preset_defaults()
    base = {f: FACTORS[f][2] for f in FACTORS}
    out = {}
    for i, signs in enumerate(DESIGN, 1):
        out[f"r{i}"] = {f: FACTORS[f][2 if s < 0 else 3] for f, s in signs.items()}
    for name, (opts, _) in EXTRAS.items():
        out[name] = {**base, **{f: opts[v[1]] for f, v in FACTORS.items() if v[1] in opts}}
    fixed = {k: v for k, v in FIXED.items() if v != defaults.get(k, v)}
    return {name: {"levels": levels,
                   "options": {**{FACTORS[f][1]: v for f, v in levels.items() if v != defaults[FACTORS[f][1]]},
                               **fixed},
                   "fields": EXTRAS[name][1] if name in EXTRAS else FIELDS}
            for name, levels in out.items()}


def preset_reading() -> str | None:
    """The reading whose levels ``pinn --preset paper`` has (its options are only the second screen's choices,
    :data:`FIXED`), if any."""
    return next((n for n, r in readings().items() if set(r["options"]) <= set(FIXED)), None)


def option_text(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def level_text(factor: str, value) -> str:
    return "none" if factor in ("D", "G") and value == 0 else option_text(value)


def command(name: str, field: str, args) -> list[str]:
    """The compare command of one reading on one field."""
    r = readings()[name]
    opts = {**r["options"], **({"epochs": args.epochs} if args.epochs else {})}
    cmd = [sys.executable, "-m", "mintex.compare", "--solvers", f"{LABEL},reference", "--preset", "paper",
           "--trials", str(args.trials), "--workers", str(args.workers), "--resume",
           "--timeout", f"{args.timeout:g}", "--box-constraint", "false", "--field", field,
           "--out", str(Path(args.out) / field / name)]
    for k, v in opts.items():
        cmd += ["--option", f"{LABEL}.{k}={option_text(v)}"]
    return cmd


def selected(args) -> list[tuple[str, str]]:
    names = list(readings()) if not args.only else [n.strip() for n in args.only.split(",")]
    fields = [f.strip() for f in args.fields.split(",")]
    unknown = [n for n in names if n not in readings()] + [f for f in fields if f not in FIELDS]
    if unknown:
        sys.exit(f"paper_readings: unknown reading or field {', '.join(unknown)}")
    return [(n, f) for n in names for f in fields if f in readings()[n]["fields"]]


def finished(folder: Path, name: str, args) -> bool:
    """Whether the run folder holds ``args.trials`` finished trials of both solvers, run as this reading:
    the network's resolved configuration (solvers.json, as it trained, whatever the defaults were then)
    has the reading's levels and the epochs asked for.  Anything else is left to compare --resume."""
    store = RunStore(folder)
    try:
        if not store.exists() or int(store.config().get("trials", -1)) != args.trials:
            return False
        resolved = (store.read_json("solvers.json").get(LABEL) or {}).get("resolved_config") or {}
    except (OSError, ValueError, AttributeError):
        return False
    levels = readings()[name]["levels"]
    if any(resolved.get(FACTORS[f][1]) != v for f, v in levels.items()):
        return False
    if any(resolved.get(k, v) != v for k, v in FIXED.items()):  # older configs lack them: they were these
        return False
    if resolved.get("epochs") != (args.epochs or 10_000):
        return False
    done = {(r.get("trial"), r.get("solver")) for r in store.rows()}
    return all((t, s) in done for t in range(args.trials) for s in (LABEL, "reference"))


def begun_otherwise(folder: Path, cmd: list[str]) -> bool:
    """Whether the run folder holds a run whose stored options of the network differ from ``cmd``'s."""
    from mintex.run.variants import parse_solver_options

    store = RunStore(folder)
    try:
        if not store.exists():
            return False
        stored = store.config()["options"][LABEL]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    items = [cmd[i + 1] for i, c in enumerate(cmd) if c == "--option"]
    return parse_solver_options(items, [LABEL, "reference"])[LABEL] != stored


def run(args) -> int:
    for name, field in selected(args):
        cmd = command(name, field, args)
        folder = Path(args.out) / field / name
        if finished(folder, name, args):
            print(f"paper_readings: {name} on {field}: finished, skipped", flush=True)
            continue
        if begun_otherwise(folder, cmd):
            print(f"paper_readings: {name} on {field}: begun under other preset defaults (its stored options "
                  f"differ), not resumed; delete {folder} to run it again", flush=True)
            continue
        print("$", " ".join(["python", *cmd[1:]]), flush=True)
        if not args.dry_run:
            rc = subprocess.run(cmd).returncode
            if rc:
                print(f"paper_readings: {name} on {field} stopped with exit {rc}", file=sys.stderr)
                return rc
    return 0


# ------------------------------------------------------------------------------------------
# summary
# ------------------------------------------------------------------------------------------
def _stats(values) -> tuple[float, float] | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not vals:
        return None
    mean = sum(vals) / len(vals)
    return mean, math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals))  # population sigma, as the paper


def paper_table(field: str) -> dict[str, tuple[float, float] | None]:
    t = paper_results()["static_table" if field == "paper-static" else "time_varying_table"]
    return {k: None if t["mean"].get(k) is None else (t["mean"][k], t["std"][k]) for k in (*TERMS, "delta")}


def summarize(store: RunStore, field: str) -> dict:
    """One reading's statistics on one field from its run folder (only finished trials)."""
    if not store.exists():
        return {"state": "pending"}
    trials = int(store.config().get("trials", 0))
    rows = [r for r in store.rows() if r.get("solver") == LABEL]
    ok = [r for r in rows if r.get("status") == "ok"]
    s = {k: _stats(r.get(k) for r in ok) for k in TERMS}
    s["delta"] = _stats(r.get("delta_paper") for r in ok)
    paper = paper_table(field)
    logs = {k: abs(math.log10(s[k][0] / paper[k][0])) for k in TERMS
            if paper[k] and s[k] and s[k][0] > 0 and paper[k][0] > 0}
    cpu = [r["cpu_s"] for r in rows if r.get("cpu_s") is not None]
    return {"state": "done" if len(rows) >= trials else "partial", "trials": trials, "done": len(rows),
            "ok": len(ok), "success": sum(bool(r.get("feasible")) for r in ok), "stats": s,
            "closeness": sum(logs.values()) / len(logs) if logs else None,
            "within10": all(logs.get(k, math.inf) <= 1.0 for k in ("L3", "L4", "L7")),
            "cpu": sum(cpu) / len(cpu) if cpu else None}


def _pm(st) -> str:
    return "–" if st is None else f"{st[0]:.3g} ± {st[1]:.2g}"


def design_table() -> list[str]:
    lines = ["| reading | " + " | ".join(f"{f}: {FACTORS[f][0]}" for f in FACTORS) + " | options |",
             "|---|" + "---|" * (len(FACTORS) + 1)]
    for name, r in readings().items():
        opts = " ".join(f"{k}={option_text(v)}" for k, v in r["options"].items()) or "(the preset)"
        only = "" if r["fields"] == FIELDS else f" ({', '.join(r['fields'])} only)"
        lines.append(f"| {name} | " + " | ".join(level_text(f, r["levels"][f]) for f in FACTORS)
                     + f" | {opts}{only} |")
    return lines


def field_results(out: Path, field: str) -> dict[str, dict]:
    """:func:`summarize` of every reading run on ``field``, by name."""
    return {n: summarize(RunStore(out / field / n), field) for n, r in readings().items() if field in r["fields"]}


def field_table(field: str, results: dict[str, dict]) -> list[str]:
    paper = paper_table(field)
    head = ["reading", "levels A-G", "trials", *TERMS, "δ (paper def.)", "success", "CPU s / solve", "closeness",
            "10x"]
    lines = [f"### {field}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines.append("| paper (Table " + ("II" if field == "paper-static" else "III") + ") | | 50 | "
                 + " | ".join(_pm(paper[k]) for k in (*TERMS, "delta")) + " | | | | |")
    scored = {n: s["closeness"] for n, s in results.items() if s.get("closeness") is not None}
    best = min(scored, key=scored.get) if scored else None
    for name, s in results.items():
        levels = "/".join(SHORT.get(v, level_text(f, v)) for f, v in readings()[name]["levels"].items())
        if s["state"] == "pending":
            lines.append(f"| {name} | {levels} | pending |" + " |" * (len(head) - 3))
            continue
        mark = " ◀ closest" if name == best else ""
        cpu = "–" if s["cpu"] is None else f"{s['cpu']:.0f}"
        close = "–" if s["closeness"] is None else f"{s['closeness']:.2f}{mark}"
        lines.append(f"| {name} | {levels} | {s['done']}/{s['trials']} | "
                     + " | ".join(_pm(s["stats"][k]) for k in (*TERMS, "delta"))
                     + f" | {s['success']}/{s['done']} | {cpu} | {close} | {'yes' if s['within10'] else 'no'} |")
    hits = [n for n, s in results.items() if s.get("within10")]
    lines += ["", f"Within 10x of the paper on L3, L4 and L7: {', '.join(hits) if hits else 'none'}."]
    return lines


def overall_table(results: dict[str, dict[str, dict]]) -> list[str]:
    """The readings finished on both fields (``results``: field -> :func:`field_results`), by their mean
    closeness over the two (the least marked: the reading closest to Tables II and III together)."""
    both = [n for n, r in readings().items() if r["fields"] == FIELDS]
    head = ["reading", *(f"closeness {f}" for f in FIELDS), "mean", "10x on both", "success"]
    lines = ["### Both fields", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = {}
    for name in both:
        sums = [results[f][name] for f in FIELDS]
        if all(s["state"] == "done" and s["closeness"] is not None for s in sums):
            rows[name] = sums
    best = min(rows, key=lambda n: sum(s["closeness"] for s in rows[n])) if rows else None
    for name, sums in rows.items():
        mean = sum(s["closeness"] for s in sums) / len(sums)
        mark = " ◀ closest" if name == best else ""
        lines.append(f"| {name} | " + " | ".join(f"{s['closeness']:.2f}" for s in sums) + f" | {mean:.2f}{mark} | "
                     + ("yes" if all(s["within10"] for s in sums) else "no") + " | "
                     + ", ".join(f"{s['success']}/{s['done']}" for s in sums) + " |")
    waiting = [n for n in both if n not in rows]
    lines += ["", f"Closest over both fields: {best or 'none yet'}"
              + (f" (not finished on both fields: {', '.join(waiting)})." if waiting else ".")]
    return lines


def summary(args) -> int:
    out = Path(args.out)
    lines = ["# The paper's recipe, read every way its text allows", "",
             "Factors (the base level, r1's, first) and readings; options: where a reading differs "
             f"from `pinn --preset paper` (now {preset_reading() or 'none of them'}):", "", *design_table(), "",
             "Mean ± σ (population) over each reading's `ok` rows of finished trials, unweighted L1–L9 "
             "(not ×1e-3); δ: `delta_paper`; success: ok and feasible; closeness: mean over the paper's "
             "L1–L9 of |log10(ours / paper)| (least marked); 10x: L3, L4 and L7 all within a factor 10 "
             "of the paper.", ""]
    results = {field: field_results(out, field) for field in FIELDS}  # each run folder read once
    for field in FIELDS:
        lines += [*field_table(field, results[field]), ""]
    lines += [*overall_table(results), ""]
    text = "\n".join(lines)
    print(text)
    if out.is_dir():
        (out / "summary.md").write_text(text + "\n")
    return 0


ARCHIVED = ("config.json", "problem.json", "pairs.json", "environment.json", "solvers.json", "results.jsonl")


def archive(args) -> int:
    """Copy the rows and metadata of every run folder under OUT to TO (finished trials only: the
    journal of unfinished ones stays behind), then write TO/summary.md."""
    out, to = Path(args.out), Path(args.to)
    copied = 0
    for field in FIELDS:
        for name in readings():
            src = out / field / name
            if not RunStore(src).exists():
                continue
            dst = to / field / name
            dst.mkdir(parents=True, exist_ok=True)
            for f in ARCHIVED:
                if (src / f).exists():
                    shutil.copy2(src / f, dst / f)
            copied += 1
    print(f"paper_readings: archived {copied} run folders to {to}")
    args.out = str(to)
    return summary(args)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run (or continue) the screen")
    r.add_argument("--trials", type=int, default=5)
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--timeout", type=float, default=3600)
    r.add_argument("--fields", default=",".join(FIELDS))
    r.add_argument("--only", default="", help="comma list of readings (default: all)")
    r.add_argument("--epochs", type=int, default=0, help="override the epochs (tests; 0 = the paper's 10,000)")
    r.add_argument("--dry-run", action="store_true", help="print the commands only")
    s = sub.add_parser("summary", help="tabulate the finished run folders")
    a = sub.add_parser("archive", help="copy the rows of every run folder to a folder kept in git")
    a.add_argument("--to", required=True)
    for p in (r, s, a):
        p.add_argument("--out", default="runs/readings")
    sub.add_parser("design", help="print the design table")
    args = ap.parse_args(argv)
    if args.cmd == "design":
        print("\n".join(design_table()))
        return 0
    return {"run": run, "summary": summary, "archive": archive}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
