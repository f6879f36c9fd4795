"""Paper-style report of one benchmark run, made from its rows (and stored trajectories).

    python -m mintex.report runs/NAME [--out DIR] [--no-figures]

Writes ``reports/NAME/`` (or DIR): ``results.csv``, the paper's tables (loss weights; L1-L9 and delta
per solver beside the published values, and their ``_interior`` versions), ``table_solvers``, the
figures (per-trial panels, paths, the multi-path figure, box plots), success at every tolerance
(``table_success_vs_tolerance``, ``fig_success_vs_tolerance``: :mod:`mintex.report.success`), with
``checkpoints.jsonl`` the accuracy-against-time table and figure (:mod:`mintex.report.work_precision`), and
``index.md``.  Captions name the problem: box-constrained, or the paper's (no box constraint).

See docs/benchmark.md (``python -m mintex.report``).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from mintex.physics.evaluate import miss_tolerance
from mintex.physics.residuals import LOSS_NAMES
from mintex.report import profiles, success, work_precision
from mintex.report.tables import (  # noqa: F401 - the tables' names stay importable from mintex.report.build
    SUMMARY_DELTA,
    amax,
    break_even_baseline,
    finite,
    interior_trials,
    loss_weight_table,
    mean,
    median,
    p90,
    repeat_columns,
    residual_table,
    rows_frame,
    seed_table,
    solver_table,
    std,
    summary_table,
    wall_margin,
)
from mintex.run.cli import ArgumentParser, UsageError, run_main
from mintex.run.provenance import session_summary
from mintex.run.runstore import RunStore, file_label
from mintex.run.solvers import attribute


# ---------------------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------------------
def fmt(v, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "--"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float) and math.isinf(v):
        return "never"
    if isinstance(v, (float, np.floating)):
        return f"{float(v) * scale:.4g}"
    return str(v)


def tex_escape(s: str) -> str:
    return str(s).replace("\\", r"\textbackslash{}").replace("_", r"\_").replace("%", r"\%").replace("&", r"\&")


def to_latex(df: pd.DataFrame, caption: str, label: str, scale_rows: set[str] | None = None,
             scale: float = 1.0, headers: list[str] | None = None) -> str:
    """A booktabs table; rows whose first cell is in scale_rows are multiplied by scale."""
    cols = list(df.columns)
    heads = headers or [tex_escape(c) for c in cols]
    lines = [r"\begin{table}", r"\centering", rf"\caption{{{caption}}}", rf"\label{{{label}}}",
             r"\begin{tabular}{l" + "r" * (len(cols) - 1) + "}", r"\toprule", " & ".join(heads) + r" \\",
             r"\midrule"]
    for _, row in df.iterrows():
        sc = scale if scale_rows and row.iloc[0] in scale_rows else 1.0
        cells = [tex_escape(fmt(row.iloc[0]))] + [tex_escape(fmt(v, sc)) for v in row.iloc[1:]]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def to_markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def write_table(out: Path, stem: str, df: pd.DataFrame, tex: str) -> list[str]:
    df.to_csv(out / f"{stem}.csv", index=False)
    (out / f"{stem}.tex").write_text(tex)
    return [f"{stem}.csv", f"{stem}.tex"]


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------
def pick_trial(rows: list[dict]) -> int | None:
    """The trial that most solvers solved feasibly (lowest index on ties)."""
    counts: dict[int, int] = {}
    for r in rows:
        counts.setdefault(r["trial"], 0)
        counts[r["trial"]] += int(r["status"] == "ok" and bool(r["feasible"]))
    return min(counts, key=lambda t: (-counts[t], t)) if counts else None


def make_figures(store: RunStore, rows: list[dict], solvers: list[str], out: Path) -> list[tuple[str, str]]:
    from mintex.report import figures

    made: list[tuple[str, str]] = []  # (png name, one-line description)
    kind = store.problem().field.kind.replace("_", "-")
    trial = pick_trial(rows)
    if trial is not None:
        prob = store.problem(trial)
        trajs = {s: tr for s in solvers if (tr := store.load_trajectory(trial, s)) is not None}
        status = {r["solver"]: r for r in rows if r["trial"] == trial}
        for s, tr in trajs.items():
            r = status[s]
            cost = fmt(r["cost"])
            name = figures.trial_panel(prob, tr, out / f"fig_panel_trial{trial}_{file_label(s)}",
                                       title=f"{s}, trial {trial} ({kind} field): J = {cost}, "
                                             f"status {r['status']}")[0]
            made.append((name, f"Per-trial panel (paper Figs. 1-2) of {s} on trial {trial}: H vs H_d, "
                               "dH/dt vs dc/dt, path over the field, dH/dpsi, co-state and state derivatives "
                               "against the necessary conditions."))
        if trajs:
            name = figures.overlay(prob, trajs, out / f"fig_paths_trial{trial}",
                                   title=f"trial {trial}: all solvers")[0]
            made.append((name, f"All solvers' paths for trial {trial} over the threat field."))
    by_solver = sorted(solvers, key=lambda s: attribute(s, "plot_rank", 100))  # stable: run order breaks ties
    for s in by_solver:
        ok_trials = [r["trial"] for r in rows if r["solver"] == s and r["status"] == "ok"]
        trajs = {t: tr for t in ok_trials[:3] if (tr := store.load_trajectory(t, s)) is not None}
        if trajs:
            name = figures.multipath(store.problem(), trajs, out / "fig_multipath",
                                     title=f"{s}: trials {', '.join(map(str, trajs))}")[0]
            made.append((name, f"Multi-path figure (paper Fig. 3) of {s}: paths of trials "
                               f"{', '.join(map(str, trajs))}, their Hamiltonians, state and co-state dynamics."))
            break
    deltas = {s: [r["delta"] for r in rows if r["solver"] == s and r["status"] == "ok"] for s in solvers}
    name = figures.boxplots(deltas, out / "fig_box_delta", r"$\delta$ = (J - J_best) / J_best",
                            "cost gap to the best feasible solver per trial (ok rows)",
                            symlog=work_precision.DELTA_FLOOR)[0]
    made.append((name, "Box plot per solver of delta, the relative cost gap to the trial's best feasible cost "
                       f"(symlog axis, linear within +-{work_precision.DELTA_FLOOR:g}; dashed line: delta = 0, "
                       "the trial's best)."))
    walls = {s: [r["wall_time_s"] for r in rows if r["solver"] == s and r["status"] == "ok"] for s in solvers}
    name = figures.boxplots(walls, out / "fig_box_wall", "wall time per solve [s]",
                            "solve wall time (ok rows; build excluded)", log=True)[0]
    made.append((name, "Box plot per solver of the solve wall time (log scale; one-time build excluded)."))
    name = profiles.profile_figure(rows, solvers, out / "fig_performance_profile")[0]
    made.append((name, "Dolan-More performance profiles over pairs x repeats: CPU time (solved = feasible with "
                       f"delta <= {profiles.SOLVED_DELTA:g}) and cost ratio 1 + delta; failures are unsolved."))
    box, tol = run_box_constraint(store), run_tolerance(store, rows)
    name = success.figure(rows, solvers, box, out / "fig_success_vs_tolerance", tol)[0]
    made.append((name, success.figure_note(box, tol)))
    if store.checkpoints_path.exists():
        name = work_precision.figure(rows, store.checkpoints(), solvers, out / "fig_work_precision")[0]
        made.append((name, work_precision.FIGURE_NOTE))
    return made


def run_box_constraint(store: RunStore) -> bool:
    """Whether the run's workspace box constrains the paths, read from its stored problem JSON
    (``box_constraint``; absent, as in runs written before the key existed: true)."""
    return success.box_constrained(store.read_json("problem.json"))


def run_tolerance(store: RunStore, rows: list[dict]) -> float:
    """The run's miss tolerance [m]: the rows' ``miss_tol`` (else the workspace's default)."""
    return success.default_tolerance(rows, miss_tolerance(store.problem().workspace))


# ---------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------
def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog="python -m mintex.report", description=__doc__.split("\n")[0])
    ap.add_argument("run", help="run folder (runs/NAME) written by python -m mintex.compare")
    ap.add_argument("--out", help="report folder (default reports/NAME)")
    ap.add_argument("--no-figures", action="store_true", help="tables and index only")
    return ap


def _open(run):
    """The run's store, config, problem and rows; UsageError where the folder is no finished run."""
    store = RunStore(run)
    if not store.path.is_dir():
        raise UsageError(f"{run}: no such run folder")
    if not store.exists() or not store.results_path.exists():
        raise UsageError(f"{run}: not a run folder (needs config.json and results.jsonl)")
    try:
        config = store.config()
        problem = store.problem()
    except Exception as exc:  # noqa: BLE001 - an unreadable run folder is invalid input
        raise UsageError(f"{run}: unreadable run folder ({type(exc).__name__}: {exc})") from None
    rows = store.rows()
    if not rows:
        raise UsageError(f"{run}: results.jsonl has no rows yet")
    return store, config, problem, rows


def make_report(run, out=None, figures: bool = True) -> Path:
    store, config, problem, rows = _open(run)
    solvers = [s for s in config["solvers"] if any(r["solver"] == s for r in rows)]
    out = Path(out) if out else Path("reports") / store.path.name
    out.mkdir(parents=True, exist_ok=True)
    rows_frame(rows).to_csv(out / "results.csv", index=False)
    tables = paper_tables(out, store, config, problem, rows, solvers)  # (files, description, frame)
    tables += run_tables(out, store, config, problem, rows, solvers)
    mode = success.mode_suffix(run_box_constraint(store))
    figs = [(png, f"{desc} {mode}") for png, desc in make_figures(store, rows, solvers, out)] if figures else []
    summary = summary_table(rows, solvers, mode[1:-1])
    write_index(out, store, config, rows, summary, tables, figs)
    return out


def paper_tables(out: Path, store: RunStore, config: dict, problem, rows, solvers) -> list[tuple]:
    """Table I, Tables II/III over each solver's ok rows and, with the box, over the interior trials."""
    kind = problem.field.kind
    tables = []
    w = loss_weight_table()
    tables.append((write_table(out, "table1_loss_weights", w, to_latex(
        w, "Weights used for the loss terms (the paper's Table I).", "tab:loss-weights",
        headers=["", *[f"$w_{{\\mathcal{{L}}_{k}}}$" for k in range(1, 10)]])),
        "The paper's hand-tuned PINN loss weights (Table I).", w))
    res = residual_table(rows, solvers, kind)
    stem, label = ("table2_static", "Table II") if kind == "static" else ("table3_time_varying", "Table III")
    heads = ["", r"paper $\mu$", r"paper $\sigma$"] + [f"{tex_escape(s)} {m}" for s in solvers
                                                     for m in (r"$\mu$", r"$\sigma$")]
    tables.append((write_table(out, stem, res, to_latex(
        res, f"Unweighted $\\mathcal{{L}}_1$--$\\mathcal{{L}}_9$ ($\\times 10^{{-3}}$) and $\\delta$ "
             f"(paper definition, on one 512-point grid of each flown path) over each solver's feasible rows, "
             f"and where its co-states came from, {kind.replace('_', '-')} field "
             f"{success.mode_suffix(problem.box_constraint)}, beside the paper's {label}.", f"tab:{stem}",
        scale_rows=set(LOSS_NAMES), scale=1e3, headers=heads)),
        f"Mean and sigma of the unweighted L1-L9 and of delta (paper definition: right-Riemann cost on one "
        f"512-point grid of the flown path vs the first of {', '.join(config.get('paper_baselines') or ['-'])} "
        f"that solved the trial) per solver over its feasible ok rows, and where its co-states came from "
        f"(the solver's own, or recovered by the evaluator: then L1 and L7 vanish on static fields), beside "
        f"the paper's {label} (CSV in plain units; LaTeX losses x 1e-3).", res))
    inner = set(interior_trials(store, rows)) if problem.box_constraint else set()  # no walls without the box
    if inner and len(inner) < len({r["trial"] for r in rows}):
        ires = residual_table([r for r in rows if r["trial"] in inner], solvers, kind)
        tables.append((write_table(out, f"{stem}_interior", ires, to_latex(
            ires, f"As {label}, over the {len(inner)} trials whose best path stays at least "
                  f"{wall_margin(problem.workspace):g} m inside the workspace (on the others it rides a wall).",
            f"tab:{stem}-interior",
            scale_rows=set(LOSS_NAMES), scale=1e3, headers=heads)),
            f"The same over the {len(inner)} of {len({r['trial'] for r in rows})} trials whose best path stays "
            f"at least {wall_margin(problem.workspace):g} m inside the box. On the other trials the optimum "
            "rides a wall of the workspace, where the unconstrained co-state equations (L5, L6) do not hold "
            "for any correct solver, so their residuals say nothing about a solver's accuracy.", ires))
    return tables


def run_tables(out: Path, store: RunStore, config: dict, problem, rows, solvers) -> list[tuple]:
    """The solver comparison, the seeds' spread, success against tolerance and accuracy against time."""
    kind = problem.field.kind
    tables = []
    limit = float(config.get("timeout") or 300.0)
    comp = solver_table(rows, solvers, {s: (config.get("solver_timeouts") or {}).get(s) or limit for s in solvers})
    skips = "; ".join(f"{s} {note}" for s, note in zip(comp["solver"], comp["note"]) if note)
    tables.append((write_table(out, "table_solvers", comp, to_latex(  # the LaTeX table: skips in the caption
        comp.drop(columns=["note"]),
        f"Solver comparison on {len({r['trial'] for r in rows})} trials ({kind.replace('_', '-')} field)."
        + (f" Not failures: {tex_escape(skips)}." if skips else ""), "tab:solvers")),
        "Per solver: success rate (ok and feasible), timeouts, median/p90 solve wall time, median "
        "solve CPU time (the solver's own, less sensitive to machine load; -- where a row has none), delta "
        "mean/median/max, terminal miss, build/training time, break-even queries for conditioned solvers; "
        "bootstrap 95 % intervals (over pairs x repeats) of the median and mean delta and the median CPU time; "
        f"solved_rate (feasible, delta <= {profiles.SOLVED_DELTA:g}; failures and timeouts count) and "
        f"cpu_sgm_s, the shifted geometric mean of CPU seconds (shift {profiles.SGM_SHIFT:g} s, unsolved "
        "counted at the timeout); with --repeats, trials counts pairs x repeats, repeats the solves per pair "
        "(1 for a deterministic solver) and delta_spread_median the median over pairs of the max - min "
        "delta across its seeds; note: rows skipped and why (skipped K/N: the solver's reason, e.g. static "
        "fields only; a skipped row is not a failure).", comp))
    seeds = seed_table(rows, solvers)
    if len(seeds):
        tables.append((write_table(out, "table_seeds", seeds, to_latex(
            seeds, "How each repeated solver's answers vary with its seed (failures counted).", "tab:seeds")),
            "Per solver run with --repeats: pairs; repeats; pairs solved (ok and feasible) by all, some and "
            "none of its seeds; mean and standard deviation over the repeats of the success rate (each "
            "repeat over all pairs, failures and timeouts counted); smallest and largest per-repeat median "
            "delta of the successes; median over pairs of the max - min delta among the successful seeds; "
            "median over pairs of the CPU seconds' coefficient of variation across seeds.", seeds))
    box = run_box_constraint(store)
    suc = success.table(rows, solvers, box)
    tables.append((write_table(out, "table_success_vs_tolerance", suc, to_latex(
        suc, f"Fraction of each solver's attempted pairs solved at every tolerance {success.mode_suffix(box)}: "
             "replayed miss, own end point (the paper's criterion), delta.", "tab:success-vs-tolerance")),
        success.table_note(box), suc))
    if store.checkpoints_path.exists():  # accuracy against time (mintex.report.work_precision)
        ttd = work_precision.table(rows, store.checkpoints(), solvers)
        tables.append((write_table(out, "table_time_to_delta", ttd, to_latex(
            ttd, "CPU seconds to a feasible answer within delta of the best, and the fraction of runs that "
                 "get there.", "tab:time-to-delta")), work_precision.TABLE_NOTE, ttd))
    return tables


def timeout_text(config: dict) -> str:
    """The per-solve limit; a merged run's per label where its sources' differ."""
    limits = config.get("solver_timeouts") or {}
    if len({v for v in limits.values()}) > 1:
        return ", ".join(f"{s} {v:g} s" for s, v in limits.items() if v is not None)
    return f"{config['timeout']} s"


def write_index(out: Path, store: RunStore, config: dict, rows, summary, tables, figs) -> None:
    env = store.read_json("environment.json") if (store.path / "environment.json").exists() else {}
    mach = env.get("machine", {})
    parallel = any(bool(r.get("parallel")) for r in rows)
    lines = [f"# Benchmark report: {store.path.name}", "",
             f"- field: `{config['field']}` ({store.problem().field.kind}), trials: "
             f"{len({r['trial'] for r in rows})}, preset: `{config['preset']}`, seed: {config['seed']}, "
             f"min separation: {config['min_separation']} m" + (f", goal fixed at {config['goal']}"
                                                                if config.get("goal") else ""),
             f"- problem: {success.mode_suffix(run_box_constraint(store))[1:-1]}",
             f"- solvers: {', '.join(config['solvers'])}; timeout {timeout_text(config)} per solve",
             f"- machine: {mach.get('cpu_model', mach.get('processor', '?'))}, {mach.get('cpu_count', '?')} "
             f"CPUs, GPU: {mach.get('gpu', 'none')}"
             + ("; timings taken under parallel workers" if parallel else ""),
             f"- run created {config.get('created', '?')}: `{config.get('command', '')}`",
             "- rows: [results.csv](results.csv)"]
    sessions = session_summary(config, rows)
    if sessions:
        lines.append(f"- {sessions}")
    lines += ["", "## Summary", "",
             f"Success: ok and feasible; within {SUMMARY_DELTA:g}: of those, δ ≤ {SUMMARY_DELTA:g} against the "
             "trial's best; CPU: the solve's median; δ median over the successes. Every column of every solver: "
             "[table_solvers.csv](table_solvers.csv).", "", to_markdown(summary.drop(columns=["note"])), ""]
    notes = [f"{s} {n}" for s, n in zip(summary["solver"], summary["note"]) if n]
    if notes:
        lines += [f"Not failures: {'; '.join(notes)}.", ""]
    lines += ["## Tables", ""]
    for files, desc, df in tables:
        lines += [f"**{files[0].rsplit('.', 1)[0]}** ([CSV]({files[0]}), [LaTeX]({files[1]})): {desc}", ""]
        if files[0] != "table_solvers.csv":  # the 30-column comparison stays in its files
            lines += [to_markdown(df), ""]
    lines += ["## Figures", ""]
    for png, desc in figs:
        pdf = png.rsplit(".", 1)[0] + ".pdf"
        lines += [f"**{png}** ([PDF]({pdf})): {desc}", "", f"![{desc}]({png})", ""]
    (out / "index.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    out = make_report(args.run, args.out, figures=not args.no_figures)
    print(f"report: {out / 'index.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, prog="mintex.report"))
