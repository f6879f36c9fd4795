"""Benchmark the single-pair PINN solver ``pinn`` on random endpoint pairs of one field.

    python benchmarks/pinn.py --trials 20 [--field paper-static|paper-time-varying|random:S]
        [--preset fast|paper|smoke] [--option KEY=VALUE ...] [--seed 0] [--threads 0]
        [--reference reference] [--reference-cache FILE] [--timeout 600] [--json OUT.json]

Pairs come from :func:`mintex.pairs.sample_pairs`.  The PINN is built once and
trained per pair in this process (training time = the solve's wall time, measured
with time.perf_counter); the comparison solver (``reference`` when available, else
``collocation``) runs in a killable child process, its results optionally cached
by endpoints (:mod:`benchmarks._reference`, shared with ``benchmarks/conditioned.py``).
Every trajectory is scored by :func:`mintex.evaluate.score`.

Printed per pair: training time, epochs, J_pinn, J_ref, delta = (J_pinn - J_ref) / J_ref,
replayed terminal miss, workspace excursion (metres the path or its replay leaves the
box); then the summary: median training time, mean / median / max delta (pairs where
both are feasible: miss <= 0.05 m and excursion <= 0.05 m), the feasible count with the
pairs failing on miss and on excursion, median miss, and the unweighted L1-L9 means
beside the paper's Table II (``mintex/data/paper_results.json``), over all pairs and over the
interior pairs (the comparison solver's path keeps ``mintex.report.WALL_CLEARANCE`` off the
box edges; on the others the optimum rides a wall, where the co-state residuals L5, L6 cannot
vanish for any solver).  Cached comparison
results from before the evaluator checked the workspace carry no excursion; those are
shown as unknown (nan) and their cached ``feasible`` (miss only) is used.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._reference import pick_reference, ref_cost, reference_results  # noqa: E402
from mintex import solvers  # noqa: E402
from mintex.cli import parse_options  # noqa: E402
from mintex.evaluate import MISS_TOL, score  # noqa: E402
from mintex.io import atomic_write_json  # noqa: E402
from mintex.pairs import sample_pairs  # noqa: E402
from mintex.presets import paper_problem, paper_results  # noqa: E402
from mintex.report import WALL_CLEARANCE  # noqa: E402
from mintex.residuals import LOSS_NAMES  # noqa: E402


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=20, help="number of random endpoint pairs")
    ap.add_argument("--field", default="paper-static", help="field preset")
    ap.add_argument("--preset", default="fast", help="pinn preset: fast | paper | smoke")
    ap.add_argument("--option", action="append", metavar="KEY=VALUE", help="pinn option")
    ap.add_argument("--seed", type=int, default=0, help="pair sampling seed")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    ap.add_argument("--reference", default="", help="comparison solver (default reference, else collocation)")
    ap.add_argument("--reference-cache", default="", help="JSON cache of the comparison solver's results")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per comparison solve")
    ap.add_argument("--json", default="", help="write per-pair rows and the summary here")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    base = paper_problem(args.field)
    kind = base.field.kind
    pairs = sample_pairs(base.workspace, args.trials, seed=args.seed)
    ref_name = pick_reference(args.reference)
    print(f"field {args.field} ({kind}), {args.trials} pairs (seed {args.seed}); pinn preset {args.preset}; "
          f"comparison: {ref_name}", flush=True)
    refs = reference_results(ref_name, base, pairs[:, 0], pairs[:, 1], args.timeout, args.reference_cache)
    cls = solvers.get("pinn")
    t0 = time.perf_counter()
    solver = cls(base, args.preset, parse_options(args.option))
    print(f"pinn build {time.perf_counter() - t0:.2f} s; config {json.dumps(solver.config())}", flush=True)
    rows = []
    print(f"{'k':>3} {'train_s':>8} {'cpu_s':>7} {'epochs':>6} {'J_pinn':>9} {'J_ref':>9} {'delta':>9} "
          f"{'miss_m':>8} {'excur_m':>8} {'ref_exc':>8}")
    for k, ((s, g), ref) in enumerate(zip(pairs, refs)):
        prob = base.with_endpoints(tuple(s), tuple(g))
        t0, c0 = time.perf_counter(), time.process_time()
        out = solver.solve(prob)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ev = score(prob, out)
        ok = ev.feasible and ref["feasible"]
        jr, jp = ref_cost(ref), ev.credited_cost  # deltas on credited costs, as in the runner
        delta = (jp - jr) / jr if ok else float("nan")
        best = min(jp, jr) if ok else float("nan")
        delta_best = (jp - best) / best if ok else float("nan")  # against the best known cost
        rows.append({"k": k, "start": list(s), "goal": list(g), "status": out.status, "train_s": wall,
                     "train_cpu_s": cpu, "epochs": out.iterations, "cost": ev.cost, "flown_cost": ev.flown_cost,
                     "ref_cost": jr,
                     "delta": delta, "delta_best": delta_best, "miss": ev.terminal_miss,
                     "feasible": ev.feasible, "excursion": ev.workspace_excursion,
                     "ref_excursion": ref.get("excursion", float("nan")), "ref_feasible": ref["feasible"],
                     "ref_clearance": ref.get("clearance"),
                     "residuals": ev.residuals, "ref_wall_s": ref["wall_s"]})
        print(f"{k:3d} {wall:8.1f} {cpu:7.1f} {out.iterations or 0:6d} {jp:9.5f} {jr:9.5f} "
              f"{delta:9.2e} {ev.terminal_miss:8.4f} {ev.workspace_excursion:8.4f} "
              f"{ref.get('excursion', float('nan')):8.4f}", flush=True)
    summary = summarize(rows, kind)
    print_summary(summary, kind)
    if args.json:
        atomic_write_json(args.json, {"args": vars(args), "reference": ref_name, "config": solver.config(),
                                      "rows": rows, "summary": summary})
    return 0


def summarize(rows, kind) -> dict:
    d = np.array([r["delta"] for r in rows], float)
    db = np.array([r["delta_best"] for r in rows], float)
    res = {k: float(np.nanmean([r["residuals"][k] for r in rows])) for k in LOSS_NAMES}
    known = [r for r in rows if r.get("ref_clearance") is not None and np.isfinite(r["ref_clearance"])]
    inner = [r for r in known if r["ref_clearance"] >= WALL_CLEARANCE]
    res_in = {k: float(np.nanmean([r["residuals"][k] for r in inner])) if inner else float("nan")
              for k in LOSS_NAMES}
    return {"train_s_median": float(np.median([r["train_s"] for r in rows])),
            "train_cpu_s_median": float(np.median([r["train_cpu_s"] for r in rows])),
            "delta_mean": float(np.nanmean(d)) if np.isfinite(d).any() else float("nan"),
            "delta_median": float(np.nanmedian(d)) if np.isfinite(d).any() else float("nan"),
            "delta_max": float(np.nanmax(d)) if np.isfinite(d).any() else float("nan"),
            "delta_best_mean": float(np.nanmean(db)) if np.isfinite(db).any() else float("nan"),
            "ref_beaten": int(np.sum(d < -1e-5)),
            "compared": int(np.isfinite(d).sum()), "pairs": len(rows),
            "feasible": int(sum(r["feasible"] for r in rows)),
            "miss_fail": int(sum(not (r["miss"] <= MISS_TOL) for r in rows)),
            "excursion_fail": int(sum(not (r["excursion"] <= MISS_TOL) for r in rows)),
            "excursion_max": float(np.nanmax([r["excursion"] for r in rows])),
            "ref_feasible": int(sum(bool(r["ref_feasible"]) for r in rows)),
            "miss_median": float(np.nanmedian([r["miss"] for r in rows])),
            "residual_means": res,
            "interior_pairs": len(inner), "clearance_unknown": len(rows) - len(known),
            "residual_means_interior": res_in,
            "ref_wall_s_median": float(np.median([r["ref_wall_s"] for r in rows]))}


def print_summary(s, kind) -> None:
    table = paper_results()["static_table" if kind == "static" else "time_varying_table"]["mean"]
    print(f"\ntraining time median {s['train_s_median']:.1f} s/pair wall, {s['train_cpu_s_median']:.1f} s CPU "
          f"(comparison solver median "
          f"{s['ref_wall_s_median']:.1f} s/pair)")
    print(f"delta mean {s['delta_mean']:.2e}  median {s['delta_median']:.2e}  max {s['delta_max']:.2e}  "
          f"over {s['compared']}/{s['pairs']} pairs (paper static mean 0.094)")
    print(f"delta against the best known cost (min of both): mean {s['delta_best_mean']:.2e}; "
          f"pinn below the comparison solver by > 1e-5 on {s['ref_beaten']} pairs")
    print(f"feasible (miss <= {MISS_TOL} m and workspace excursion <= {MISS_TOL} m) {s['feasible']}/{s['pairs']} "
          f"(miss too large on {s['miss_fail']}, outside the workspace on {s['excursion_fail']}; "
          f"max excursion {s['excursion_max']:.4f} m); "
          f"comparison solver feasible {s['ref_feasible']}/{s['pairs']}")
    print(f"terminal miss median {s['miss_median']:.4f} m")
    print(f"unweighted residual means over all {s['pairs']} pairs and over the {s['interior_pairs']} interior "
          f"pairs (the comparison path stays >= {WALL_CLEARANCE:g} m inside the box; on the others the optimum "
          f"rides a wall, where L5, L6 cannot hold"
          + (f"; clearance unknown for {s['clearance_unknown']} cached pairs" if s["clearance_unknown"] else "")
          + ")")
    print(f"{'term':>5} {'all':>10} {'interior':>10} {'paper':>10} {'below':>6} {'below':>8}")
    for k in LOSS_NAMES:
        p = table.get(k)
        flags = ["-" if p is None or not np.isfinite(v) else ("yes" if v < p else "NO")
                 for v in (s["residual_means"][k], s["residual_means_interior"][k])]
        print(f"{k:>5} {s['residual_means'][k]:10.2e} {s['residual_means_interior'][k]:10.2e} "
              f"{p if p is not None else float('nan'):10.2e} {flags[0]:>6} {flags[1]:>8}")


if __name__ == "__main__":
    sys.exit(main())
