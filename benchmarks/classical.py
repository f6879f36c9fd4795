"""Benchmark the classical solvers on random endpoint pairs of one field.

    python benchmarks/classical.py --trials 50 [--field paper-static|paper-time-varying|random:S]
        [--solvers collocation,collocation:fast,reference,...] [--seed 0] [--timeout 120]
        [--option SOLVER.KEY=VALUE ...] [--json OUT.json]

Pairs come from :func:`mintex.problem.pairs.sample_pairs`.  Each solver is built once per
field in a killable child process (:class:`mintex.run.isolation.SolverWorker`; build
time printed separately), then solves every pair; a solve that outlives
``--timeout`` is killed and counted as a timeout.  Every output is scored by
:func:`mintex.physics.evaluate.score`; delta per pair is on the credited costs
max(cost, flown_cost) (as in the runner; see :mod:`mintex.physics.evaluate`), measured against
the least feasible one over all solvers run.  Printed per solver:

- success: status ok and feasible (replayed terminal miss <= 0.05 m);
- median / p90 wall time of one solve (build excluded);
- delta mean / median / max over the pairs where the solver succeeded, and the
  fraction of all pairs with delta <= 1e-3;
- median terminal miss;
- reference beaten: pairs where this solver's feasible cost is below the
  ``reference`` solver's by more than 1e-5 relative (only when ``reference`` runs);
- for solvers that report ``info["cpu_s"]``: median / p90 CPU seconds per solve
  (less sensitive than wall time to other load on a shared machine);
- for solvers that report ``info["mesh_check"]`` (``collocation`` with
  ``--option collocation.mesh_check=true``): the relative cost change of the 2N re-solve.

Default solvers: every available solver from the ``baselines`` package (the ``baselines/`` folder) that
handles the field's kind.  Solvers run one after another (never concurrently),
so their timings do not disturb each other.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mintex.physics.evaluate import score  # noqa: E402
from mintex.problem.pairs import sample_pairs  # noqa: E402
from mintex.problem.presets import paper_problem  # noqa: E402
from mintex.run import solvers  # noqa: E402
from mintex.run.isolation import SolverWorker  # noqa: E402

BEAT_TOL = 1e-5  # relative margin by which a cost must undercut the reference to count as beating it
DELTA_OK = 1e-3  # delta counted as "reached the best cost"


def classical_solvers(kind: str) -> list[str]:
    """Available solvers from the baselines package that handle fields of ``kind``."""
    return [e.name for e in solvers.entries()
            if e.available and e.module.startswith("baselines.") and kind in e.handles]


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=50, help="number of random endpoint pairs")
    ap.add_argument("--field", default="paper-static", help="field preset (paper-static, paper-time-varying, "
                                                              "random:S, random-tv:S)")
    ap.add_argument("--solvers", default="", help="comma-separated solver names, NAME:PRESET for a preset "
                                                  "(default: all classical, default presets)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the pair sampler")
    ap.add_argument("--timeout", type=float, default=120.0, help="per-solve limit in seconds")
    ap.add_argument("--option", action="append", default=[], metavar="SOLVER.KEY=VALUE",
                    help="solver option, e.g. collocation.N=200 (repeatable)")
    ap.add_argument("--json", help="write the per-pair rows and the summary here")
    return ap.parse_args(argv)


def parse_solver_options(items: list[str]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for item in items:
        key, sep, value = item.partition("=")
        name, dot, opt = key.partition(".")
        if not sep or not dot:
            raise SystemExit(f"classical.py: error: --option {item!r}: expected SOLVER.KEY=VALUE")
        try:
            out.setdefault(name, {})[opt] = json.loads(value)
        except json.JSONDecodeError:
            out.setdefault(name, {})[opt] = value
    return out


def run_solver(name, preset, base, pairs, options, timeout):
    """Build ``name`` once and solve every pair; returns (build_s, build_error, rows)."""
    rows = []
    with SolverWorker(name, base, preset, options, build_timeout=max(timeout, 600.0)) as worker:
        if not worker.start():
            err = worker.build_error or "build failed"
            print(f"  {name}: {err}", flush=True)
            return None, err, [dict(status="failed", message=err, cost=np.nan, credited=np.nan, feasible=False,
                                    miss=np.nan, wall=np.nan) for _ in pairs]
        build = worker.build_time_s
        print(f"  {name}: built in {build:.2f} s", flush=True)
        for k, (s, g) in enumerate(pairs):
            prob = base.with_endpoints(s, g)
            out, wall = worker.solve(prob, timeout)
            ev = score(prob, out)
            mesh = (out.info or {}).get("mesh_check") or {}
            rows.append(dict(status=out.status, message=out.message[:200], cost=ev.cost, credited=ev.credited_cost,
                             feasible=bool(ev.feasible), miss=ev.terminal_miss, wall=wall,
                             mesh_rel_change=mesh.get("rel_change"), cpu=(out.info or {}).get("cpu_s")))
            if out.status != "ok" or not ev.feasible:
                print(f"    pair {k}: {out.status}, feasible={ev.feasible}, miss={ev.terminal_miss:.3g}: "
                      f"{out.message[:120]}", flush=True)
    return build, None, rows


def summarize(names, results, n):
    """Per-solver summary dicts from the per-pair rows of every solver."""
    cost = np.array([[r["credited"] for r in results[m]["rows"]] for m in names], dtype=float)  # (S, n)
    ok = np.array([[r["status"] == "ok" and r["feasible"] for r in results[m]["rows"]] for m in names])
    pool = np.where(ok & np.isfinite(cost), cost, np.inf)
    best = pool.min(axis=0)  # (n,)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(ok, (cost - best) / best, np.nan)
    ref = names.index("reference") if "reference" in names else None
    summary = {}
    for i, m in enumerate(names):
        rows = results[m]["rows"]
        wall = np.array([r["wall"] for r in rows], dtype=float)
        miss = np.array([r["miss"] for r in rows], dtype=float)
        d = delta[i][ok[i]]
        s = {
            "build_s": results[m]["build"],
            "success": float(ok[i].mean()) if n else float("nan"),
            "n_success": int(ok[i].sum()),
            "wall_median": float(np.nanmedian(wall)) if np.isfinite(wall).any() else float("nan"),
            "wall_p90": float(np.nanpercentile(wall, 90)) if np.isfinite(wall).any() else float("nan"),
            "delta_mean": float(d.mean()) if d.size else float("nan"),
            "delta_median": float(np.median(d)) if d.size else float("nan"),
            "delta_max": float(d.max()) if d.size else float("nan"),
            "frac_delta_1e-3": float(np.mean(ok[i] & (np.nan_to_num(delta[i], nan=np.inf) <= DELTA_OK))),
            "miss_median": float(np.nanmedian(miss)) if np.isfinite(miss).any() else float("nan"),
        }
        if ref is not None and i != ref:
            beats = ok[i] & ok[ref] & (cost[i] < cost[ref] * (1.0 - BEAT_TOL))
            s["beats_reference"] = int(beats.sum())
            s["beats_reference_pairs"] = [int(k) for k in np.flatnonzero(beats)]
        summary[m] = s
    if ref is not None:
        others = [i for i in range(len(names)) if i != ref]
        beaten = np.zeros(n, bool)
        for i in others:
            beaten |= ok[i] & ok[ref] & (cost[i] < cost[ref] * (1.0 - BEAT_TOL))
        summary["reference"]["beaten_on_pairs"] = int(beaten.sum())
    return summary, delta


def print_table(names, summary, n, results):
    head = (f"{'solver':16s} {'build s':>8s} {'success':>9s} {'med s':>8s} {'p90 s':>8s} {'d mean':>9s} "
            f"{'d med':>9s} {'d max':>9s} {'d<=1e-3':>8s} {'miss med':>9s} {'beats ref':>9s}")
    print(head)
    print("-" * len(head))
    for m in names:
        s = summary[m]
        build = f"{s['build_s']:.2f}" if s["build_s"] is not None else "failed"
        beat = s.get("beats_reference", s.get("beaten_on_pairs", "-"))
        if m == "reference":
            beat = f"({beat})"
        print(f"{m:16s} {build:>8s} {s['n_success']:>4d}/{n:<4d} {s['wall_median']:8.3f} {s['wall_p90']:8.3f} "
              f"{s['delta_mean']:9.2e} {s['delta_median']:9.2e} {s['delta_max']:9.2e} "
              f"{s['frac_delta_1e-3']:8.0%} {s['miss_median']:9.2e} {beat!s:>9s}")
    for m in names:
        cpu = np.array([r["cpu"] for r in results[m]["rows"] if r.get("cpu") is not None], float)
        if cpu.size:
            print(f"{m}: CPU time per solve (reported by the solver) median {np.median(cpu):.3f} s, "
                  f"p90 {np.percentile(cpu, 90):.3f} s")
    for m in names:
        mesh = [r["mesh_rel_change"] for r in results[m]["rows"] if r.get("mesh_rel_change") is not None]
        if mesh:
            a = np.abs(np.array(mesh, float))
            print(f"{m}: mesh check (N vs 2N re-solve) |relative cost change| median {np.nanmedian(a):.2e}, "
                  f"max {np.nanmax(a):.2e}, <= 1e-4 on {np.mean(a <= 1e-4):.0%} of {a.size} pairs")
    if "reference" in names:
        print("beats ref: pairs where the solver's feasible cost is below the reference's by more than "
              f"{BEAT_TOL:g} relative; (n) on the reference row = pairs where any solver beat it.")


def main(argv=None) -> int:
    args = parse_args(argv)
    base = paper_problem(args.field)
    kind = base.field.kind
    names = [s.strip() for s in args.solvers.split(",") if s.strip()] or classical_solvers(kind)
    for m in names:
        try:
            cls = solvers.get(m.partition(":")[0])
        except KeyError as exc:
            raise SystemExit(f"classical.py: error: --solvers: {exc.args[0]}") from None
        preset = m.partition(":")[2] or None
        if preset is not None and preset not in cls.presets:
            raise SystemExit(f"classical.py: error: --solvers {m}: {cls.name} has presets "
                             f"{', '.join(cls.presets)}")
        reason = cls.skip(base)
        if reason:
            raise SystemExit(f"classical.py: error: --solvers: {reason}")
    if not names:
        raise SystemExit(f"classical.py: error: no available classical solver handles {kind} fields")
    opts = parse_solver_options(args.option)
    pairs = sample_pairs(base.workspace, args.trials, seed=args.seed)
    print(f"field {args.field} ({kind}), {args.trials} pairs (seed {args.seed}), solvers: {', '.join(names)}",
          flush=True)
    results = {}
    t0 = time.perf_counter()
    for m in names:
        name, _, preset = m.partition(":")
        build, err, rows = run_solver(name, preset or None, base, pairs, opts.get(m, opts.get(name, {})),
                                      args.timeout)
        results[m] = {"build": build, "build_error": err, "rows": rows}
    summary, delta = summarize(names, results, args.trials)
    print()
    print_table(names, summary, args.trials, results)
    print(f"total {time.perf_counter() - t0:.1f} s")
    if args.json:
        from mintex.run.io import atomic_write_json, machine_info

        atomic_write_json(args.json, {
            "field": args.field, "trials": args.trials, "seed": args.seed, "solvers": names,
            "options": opts, "pairs": pairs.tolist(), "summary": summary, "delta": delta.tolist(),
            "rows": {m: results[m]["rows"] for m in names}, "machine": machine_info()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
