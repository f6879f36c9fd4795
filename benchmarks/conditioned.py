"""Benchmark the conditioned solvers side by side: one training, many queries.

    python benchmarks/conditioned.py --trials 50 [--field paper-static]
        [--solvers nn-x0,pinn-x0,nn-pair,pinn-pair] [--preset fast] [--seed 0]
        [--option SOLVER.KEY=VALUE ...] [--reference NAME] [--timeout 120] [--json OUT.json]
        [--reference-cache FILE] [--checkpoint-dir DIR]

``nn-*`` are fitted to fast-marching paths (supervised), ``pinn-*`` are trained on the PMP
conditions (after the same fit as a warm start in their ``fast`` preset); both kinds are
measured by default.  For each solver: build it (= train; wall and CPU seconds), draw
``--trials`` held-out queries with :func:`mintex.problem.pairs.sample_pairs` (-x0: the starts of the
drawn pairs that lie >= 10 m from the field's fixed goal, the paper's (10, 8);
-pair: the pairs themselves), answer them all in ONE batched forward pass
and also one at a time, and solve the same queries with the per-pair reference
solver (``reference`` when available, else ``collocation``; run in a killable
child process, ``--timeout`` per solve).  Every trajectory is scored by
:func:`mintex.physics.evaluate.evaluate`.  Printed per solver:

- training time; batched and single-query time per trajectory; throughput of a
  batch of 1,000 queries (trajectories per second, best of 3);
- delta = (J - J_ref) / J_ref on credited costs (see :mod:`mintex.physics.evaluate`) over the
  queries the reference solved feasibly (min / p10 / median / mean / p90 / max, fraction <= 0.05);
- the replayed terminal miss (median / p90 / max, fraction <= 0.05 m);
- the mean residuals L1, L5, L6, L7 of the answers and the median L5, L6 (the co-state dynamics;
  a few wall-riding pairs dominate the means);
- break-even number of queries = training time / (reference time per pair - query time).

Reference results can be cached (``--reference-cache``) so a rerun does not solve them again
(:mod:`benchmarks._reference`).
A side-by-side summary of all solvers is printed last.  ``--preset`` applies to the solvers
that have it (``line`` is a ``pinn-*`` preset); the others use their default.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._reference import pick_reference, ref_cost, reference_results  # noqa: E402
from mintex.physics.evaluate import evaluate  # noqa: E402
from mintex.problem.pairs import sample_pairs  # noqa: E402
from mintex.problem.presets import paper_problem  # noqa: E402
from mintex.run import solvers  # noqa: E402
from mintex.run.cli import parse_options  # noqa: E402
from mintex.run.io import atomic_write_json, machine_info  # noqa: E402

X0_MIN_SEPARATION = 10.0  # metres between an -x0 query start and the fixed goal (as sample_pairs uses)
THROUGHPUT_BATCH = 1000
CONDITIONED = tuple(e.name for e in solvers.entries() if e.cls is not None and e.cls.conditioned)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=50, help="held-out queries per solver")
    ap.add_argument("--field", default="paper-static", help="field preset")
    ap.add_argument("--solvers", default=",".join(CONDITIONED), help=f"comma-separated: {', '.join(CONDITIONED)}")
    ap.add_argument("--preset", default="fast", help="training preset (fast|smoke; line: pinn-* only)")
    ap.add_argument("--option", action="append", metavar="SOLVER.KEY=VALUE",
                    help="solver option, e.g. pinn-pair.w_costate=0 (VALUE parsed as JSON when it parses)")
    ap.add_argument("--label", default="", help="name of this configuration in the printed summary")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument("--pair-seed", type=int, default=2024, help="seed of the held-out queries")
    ap.add_argument("--reference", default="", help="per-pair solver to compare with (default: reference, "
                                                    "else collocation)")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per reference solve")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--reference-cache", default="", help="JSON cache of reference results")
    ap.add_argument("--checkpoint-dir", default="", help="save the trained checkpoints here")
    ap.add_argument("--json", default="", help="write all numbers to this JSON file")
    return ap.parse_args(argv)


def queries(kind: str, base, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    if kind.endswith("-pair"):
        pairs = sample_pairs(base.workspace, n, seed=seed)
        return pairs[:, 0], pairs[:, 1]
    pool = sample_pairs(base.workspace, 20 * n, seed=seed)[:, 0]
    starts = pool[np.hypot(*(pool - base.xf).T) >= X0_MIN_SEPARATION][:n]
    return starts, np.broadcast_to(base.xf, starts.shape).copy()


def quantiles(a) -> dict:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"n": 0}
    q = np.quantile(a, [0.0, 0.1, 0.5, 0.9, 1.0])
    return {"n": int(a.size), "min": q[0], "p10": q[1], "median": q[2], "mean": float(a.mean()),
            "p90": q[3], "max": q[4]}


def fmt(d: dict, keys=("min", "p10", "median", "mean", "p90", "max"), spec=".4f") -> str:
    return "  ".join(f"{k} {d[k]:{spec}}" for k in keys if k in d)


def bench_one(name, args, base, ref_name, options) -> dict:
    import torch

    cls = solvers.get(name)
    preset = args.preset if args.preset in cls.presets else cls.presets[0]
    opts = {"seed": args.seed, **options}
    print(f"\n== {name} on {args.field} (preset {preset}, options {opts}) ==", flush=True)
    t0, c0 = time.perf_counter(), time.process_time()
    solver = cls(base, preset, opts)
    train_s, train_cpu = time.perf_counter() - t0, time.process_time() - c0
    info = next(iter(solver.models.values()))[1]
    cfg = solver.cfg
    pmp = (f"PMP stage {cfg.epochs} Adam steps of {cfg.batch} x {cfg.n_tau} tau (w_costate {cfg.w_costate:g}), "
           f"{info['physics_s']:.1f} s wall / {info['physics_cpu_s']:.1f} s CPU" if "pmp" in cfg.stages
           else "no PMP stage")
    warm = (f"fast-marching fit {cfg.warm_epochs} steps, {info['warm_s']:.1f} s wall / "
            f"{info['warm_cpu_s']:.1f} s CPU" if "warm_s" in info else "no fast-marching fit")
    print(f"training: {train_s:.1f} s wall, {train_cpu:.1f} s CPU ({warm}; {pmp}; device {info['device']})",
          flush=True)
    if info.get("pmp_unchanged"):
        print(f"  parameters the PMP stage left unchanged: {', '.join(info['pmp_unchanged'])}", flush=True)
    if args.checkpoint_dir:
        solver.save(Path(args.checkpoint_dir) / f"{name}-{args.field.replace(':', '_')}.pt")
    starts, goals = queries(name, base, args.trials, args.pair_seed)

    t0 = time.perf_counter()
    trajs = solver.solve_batch(starts, goals)
    batch_s = time.perf_counter() - t0
    single = []
    for s, g in zip(starts, goals):
        t0 = time.perf_counter()
        solver.solve(base.with_endpoints(s, g))
        single.append(time.perf_counter() - t0)
    rng = np.random.default_rng(1)
    (a, b), (c, d) = base.workspace
    many = rng.uniform([a, c], [b, d], (THROUGHPUT_BATCH, 2))
    many_goals = (rng.uniform([a, c], [b, d], (THROUGHPUT_BATCH, 2)) if name.endswith("-pair")
                  else np.broadcast_to(base.xf, many.shape))
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        solver.solve_batch(many, many_goals)
        best = min(best, time.perf_counter() - t0)
    throughput = THROUGHPUT_BATCH / best

    evs = [evaluate(base.with_endpoints(s, g), tr) for s, g, tr in zip(starts, goals, trajs)]
    cost = np.array([e.credited_cost for e in evs])  # deltas on credited costs, as in the runner
    miss = np.array([e.terminal_miss for e in evs])
    resid = {k: float(np.mean([e.residuals[k] for e in evs])) for k in ("L1", "L5", "L6", "L7")}
    resid.update({f"{k}_median": float(np.median([e.residuals[k] for e in evs])) for k in ("L5", "L6")})
    (a, b), (c, d) = base.workspace
    lo, hi = np.array([a, c]), np.array([b, d])
    outside = np.array([float(np.max(np.maximum(tr.x - hi, lo - tr.x).clip(0))) for tr in trajs])
    print(f"reference: {ref_name} on {len(starts)} queries (timeout {args.timeout:g} s)", flush=True)
    refs = reference_results(ref_name, base, starts, goals, args.timeout, args.reference_cache,
                             exit_on_build_error=False, progress=True)
    ref_costs = np.array([ref_cost(r) if r["feasible"] else np.nan for r in refs])
    ref_wall = np.array([r["wall_s"] for r in refs])
    delta = (cost - ref_costs) / ref_costs
    query_s = batch_s / len(starts)
    ref_med = float(np.median(ref_wall))
    gain = ref_med - query_s
    breakeven = train_s / gain if gain > 0 else float("inf")
    res = {
        "solver": name, "label": args.label, "field": args.field, "preset": preset, "seed": args.seed,
        "options": options, "trials": len(starts), "config": solver.config(), "train_time_s": train_s,
        "train_cpu_s": train_cpu, "warm_s": info.get("warm_s"), "warm_cpu_s": info.get("warm_cpu_s"),
        "physics_s": info["physics_s"], "physics_cpu_s": info.get("physics_cpu_s"),
        "pmp_unchanged": info.get("pmp_unchanged"), "batch_query_s_per_traj": query_s,
        "single_query_s_median": float(np.median(single)), "throughput_traj_per_s": throughput,
        "reference": ref_name, "reference_solved": int(np.isfinite(ref_costs).sum()),
        "reference_time_s_median": ref_med, "delta": quantiles(delta),
        "delta_le_0.05": float(np.nanmean(delta[np.isfinite(delta)] <= 0.05)) if np.isfinite(delta).any()
        else float("nan"),
        "miss": quantiles(miss), "miss_le_0.05": float(np.mean(miss <= 0.05)), "residuals_mean": resid,
        "outside_workspace_m": quantiles(outside), "breakeven_queries": breakeven,
        "torch_threads": torch.get_num_threads(),
        "per_query": [{"start": list(s), "goal": list(g), "cost": float(j), "ref_cost": float(r),
                       "miss": float(m)} for s, g, j, r, m in zip(starts, goals, cost, ref_costs, miss)],
    }
    print(f"training time            {train_s:.1f} s wall, {train_cpu:.1f} s CPU")
    print(f"query time (batched)     {1e3 * query_s:.3f} ms/trajectory; single query median "
          f"{1e3 * res['single_query_s_median']:.2f} ms")
    print(f"throughput (batch {THROUGHPUT_BATCH}) {throughput:.0f} trajectories/s  (target >= 1000)")
    print(f"delta vs {ref_name} ({res['reference_solved']}/{len(starts)} solved): {fmt(res['delta'])}; "
          f"share <= 0.05: {res['delta_le_0.05']:.2f}  (aim: median <= 0.05)")
    print(f"terminal miss [m]        {fmt(res['miss'], ('median', 'p90', 'max'))}; "
          f"share <= 0.05 m: {res['miss_le_0.05']:.2f}")
    print("residuals of the answers  " + "  ".join(f"{k} {v:.3g}" for k, v in resid.items()))
    print("outside the workspace [m] (max over each path) "
          f"{fmt(res['outside_workspace_m'], ('median', 'p90', 'max'))}")
    print(f"{ref_name} time per pair  median {ref_med:.2f} s -> break-even after {breakeven:.0f} queries")
    return res


def solver_options(items, names) -> dict[str, dict]:
    """``SOLVER.KEY=VALUE`` items as {solver: {key: value}} (SystemExit for another solver)."""
    out: dict[str, dict] = {n: {} for n in names}
    for item in items or []:
        solver, _, rest = item.partition(".")
        if solver not in out or "=" not in rest:
            raise SystemExit(f"--option {item!r}: expected SOLVER.KEY=VALUE with SOLVER in {', '.join(names)}")
        out[solver].update(parse_options([rest]))
    return out


def print_summary(results: list[dict], load_end: float) -> None:
    """One line per solver: training wall / CPU seconds, delta, miss and co-state residuals."""
    print(f"\n== summary (load average {load_end:.2f} at the end) ==")
    print(f"{'solver':<10} {'label':<12} {'train wall s':>12} {'CPU s':>7} {'d median':>9} {'d mean':>8} "
          f"{'d p90':>7} {'<=0.05':>6} {'miss max':>8} {'L5 mean':>8} {'L6 mean':>8} {'L5 med':>8} {'L6 med':>8} "
          f"{'traj/s':>7}")
    for r in results:
        d = r["delta"]
        print(f"{r['solver']:<10} {r['label'] or r['preset']:<12} {r['train_time_s']:>12.1f} "
              f"{r['train_cpu_s']:>7.1f} {d.get('median', np.nan):>9.4f} {d.get('mean', np.nan):>8.4f} "
              f"{d.get('p90', np.nan):>7.4f} {r['delta_le_0.05']:>6.2f} {r['miss']['max']:>8.4f} "
              f"{r['residuals_mean']['L5']:>8.3g} {r['residuals_mean']['L6']:>8.3g} "
              f"{r['residuals_mean']['L5_median']:>8.3g} {r['residuals_mean']['L6_median']:>8.3g} "
              f"{r['throughput_traj_per_s']:>7.0f}")


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    base = paper_problem(args.field)
    ref_name = pick_reference(args.reference)
    names = [n.strip() for n in args.solvers.split(",") if n.strip()]
    for n in names:
        if n not in CONDITIONED:
            raise SystemExit(f"--solvers: {n!r} is not a conditioned solver ({', '.join(CONDITIONED)})")
    options = solver_options(args.option, names)
    for n in names:  # every option checked before the first (minutes-long) training
        cls = solvers.get(n)
        try:
            cls.check_options(args.preset if args.preset in cls.presets else None, options[n])
        except ValueError as exc:
            raise SystemExit(f"--option {n}: {exc}") from None
    info = machine_info()
    print(f"machine: {info.get('cpu_model', info['processor'])}, {info['cpu_count']} cores, "
          f"cuda {info['cuda']}; load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    results = [bench_one(n, args, base, ref_name, options[n]) for n in names]
    print_summary(results, os.getloadavg()[0])
    if args.json:
        atomic_write_json(args.json, {"machine": info, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
