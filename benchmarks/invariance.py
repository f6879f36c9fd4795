"""The spread of every solver's answer under transformations that keep the optimum (mintex.physics.scaling).

    python benchmarks/invariance.py [--solvers collocation,reference,...] [--fields paper-static,...]
        [--transforms scale:1e2,turn:90,...] [--cases 4] [--seed 0] [--preset fast] [--lam-shift 0.5]
        [--timeout 300] [--option SOLVER.KEY=VALUE ...] [--json OUT.json]

For each field (paper fields: the pair (-10, -10) -> (10, 8); ``random:S`` / ``random-tv:S``: one pair
drawn with seed S), each solver solves the problem and its transformed copies, each built afresh in a
killable child process (:class:`mintex.run.isolation.SolverWorker`).  Transformations: every named one of
:data:`NAMED` (``--transforms`` picks some), then ``--cases`` random compositions of them (scale, turn,
mirror, static: reversal).  ``shift`` compares lam + ``--lam-shift`` against c + ``--lam-shift`` on
the same pair.  Printed per solve: status, feasibility, the evaluator's J and tf and their relative
differences from the untransformed problem; per solver the largest |dJ| / J and the failures.

Nothing is asserted: ``collocation``, ``reference`` and ``shooting-scipy`` (static) are expected within
1e-6 (and ``tests/test_invariance.py`` asserts it on a few cases; rows beyond it are marked ``!``); the
local ``shooting-gekko`` and the trained networks are measured (gekko and the conditioned networks work
on the problem as given, the others on a copy in units near the paper's: :mod:`mintex.physics.scaling`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mintex.physics.evaluate import score  # noqa: E402
from mintex.physics.scaling import Symmetry  # noqa: E402
from mintex.problem.pairs import sample_pairs  # noqa: E402
from mintex.problem.presets import field_preset, paper_problem  # noqa: E402
from mintex.problem.spec import ProblemError  # noqa: E402
from mintex.run import solvers  # noqa: E402
from mintex.run.isolation import SolverWorker  # noqa: E402

SCALES = (1e-3, 1e-2, 1e2, 1e3)
NAMED = {**{f"scale:{k:g}": Symmetry(k) for k in SCALES}, "turn:90": Symmetry(turns=1),
         "turn:180": Symmetry(turns=2), "mirror": Symmetry(mirror=True), "reverse": Symmetry(reverse=True),
         "shift": None}  # shift: built per problem from --lam-shift
EXPECTED = {"collocation": ("static", "time_varying"), "reference": ("static", "time_varying"),
            "shooting-scipy": ("static",)}  # solvers expected invariant, per field kind
REL = 1e-6
DEFAULT_SOLVERS = ("collocation", "reference", "shooting-scipy", "shooting-gekko", "nn-pair", "pinn-pair")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="benchmarks/invariance.py", description=__doc__.split("\n")[0])
    ap.add_argument("--solvers", default=",".join(DEFAULT_SOLVERS), help="comma-separated solver names")
    ap.add_argument("--fields", default="paper-static,paper-time-varying",
                    help="comma-separated field presets (paper-static, paper-time-varying, random:S, random-tv:S)")
    ap.add_argument("--transforms", default=",".join(NAMED), help=f"named ones to run ({', '.join(NAMED)})")
    ap.add_argument("--cases", type=int, default=4, help="random compositions per field (default 4)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random compositions")
    ap.add_argument("--preset", default="fast", help="solver preset where the solver has it (default fast)")
    ap.add_argument("--lam-shift", type=float, default=0.5, help="the constant the shift case moves (> 0)")
    ap.add_argument("--timeout", type=float, default=300.0, help="per-solve limit in seconds")
    ap.add_argument("--option", action="append", default=[], metavar="SOLVER.KEY=VALUE", help="solver option")
    ap.add_argument("--json", help="write every row here")
    args = ap.parse_args(argv)
    unknown = [t for t in args.transforms.split(",") if t and t not in NAMED]
    if unknown:
        ap.error(f"--transforms: unknown {', '.join(unknown)} (choose from {', '.join(NAMED)})")
    if args.cases < 0 or not args.lam_shift > 0 or not args.timeout > 0:
        ap.error("--cases must be >= 0, --lam-shift and --timeout > 0")
    args.options = {}
    for item in args.option:
        key, sep, value = item.partition("=")
        name, dot, opt = key.partition(".")
        if not sep or not dot:
            ap.error(f"--option {item!r}: expected SOLVER.KEY=VALUE")
        try:
            args.options.setdefault(name, {})[opt] = json.loads(value)
        except json.JSONDecodeError:
            args.options.setdefault(name, {})[opt] = value
    return ap, args


def base_problem(field: str):
    if field.startswith("paper-"):
        return paper_problem(field)
    prob = paper_problem(field_preset(field))
    start, goal = sample_pairs(prob.workspace, 1, seed=int(field.rpartition(":")[2]))[0]
    return prob.with_endpoints(start, goal)


def cases(base, names: list[str], n_random: int, rng, lam_shift: float):
    """(label, untransformed problem, transformed problem) for the named and the random transformations."""
    static = not base.field.time_varying
    out = []
    for name in names:
        if name == "shift":
            lifted = dataclasses.replace(base, lam=base.lam + lam_shift)
            out.append((f"shift {lam_shift:g}", lifted, Symmetry(shift=lam_shift)(lifted)))
        elif static or not NAMED[name].reverse:
            out.append((name, base, NAMED[name](base)))
    for _ in range(n_random):
        sym = Symmetry(float(rng.choice(SCALES)), int(rng.integers(0, 4)), bool(rng.integers(0, 2)),
                       static and bool(rng.integers(0, 2)))
        out.append((str(sym), base, sym(base)))
    return out


def solve(name, preset, options, prob, timeout):
    """Build for ``prob`` and solve it: (status, feasible, J, tf, wall s, message, miss / miss_tol)."""
    with SolverWorker(name, prob, preset, options, build_timeout=max(timeout, 600.0)) as w:
        if not w.start():
            return "failed", False, np.nan, np.nan, np.nan, (w.build_error or "build failed")[:120], np.nan
        out, wall = w.solve(prob, timeout)
    ev = score(prob, out)
    return (out.status, bool(ev.feasible), ev.cost, ev.tf, wall, (out.message or "")[:120],
            ev.terminal_miss / ev.miss_tol)


def line(flag, name, field, label, r, extra=""):
    return (f"{flag} {name:15s} {field:20s} {label:30s} {r[0]:7s} feas={int(r[1])} miss/tol={r[6]:.2g} "
            f"J={r[2]:.9f} {extra}wall={r[4]:.1f}s" + ("" if r[0] == "ok" and r[1] else f"  [{r[5]}]"))


def run_solver(name, args, fields):
    cls = solvers.get(name)
    preset = args.preset if args.preset in cls.presets else None
    rows, cache = [], {}
    for field, base in fields:
        if cls.skip(base):
            continue
        rng = np.random.default_rng(args.seed)
        for label, ref, prob in cases(base, [t for t in args.transforms.split(",") if t], args.cases, rng,
                                      args.lam_shift):
            if ref not in cache:
                cache[ref] = solve(name, preset, args.options.get(name, {}), ref, args.timeout)
                print(line(" ", name, field, "(untransformed)", cache[ref]), flush=True)
            r0, r1 = cache[ref], solve(name, preset, args.options.get(name, {}), prob, args.timeout)
            dj, dtf = (r1[2] - r0[2]) / r0[2], (r1[3] - r0[3]) / r0[3]
            ok = r0[0] == r1[0] == "ok" and r0[1] and r1[1]
            expected = base.field.kind in EXPECTED.get(name, ())
            flag = "!" if expected and not (ok and abs(dj) <= REL and abs(dtf) <= REL) else " "
            print(line(flag, name, field, label, r1, f"dJ/J={dj:+.2e} dtf/tf={dtf:+.2e} "), flush=True)
            rows.append({"solver": name, "field": field, "transform": label, "ok": bool(ok), "expected": expected,
                         "J0": r0[2], "J": r1[2], "tf0": r0[3], "tf": r1[3], "dJ_rel": dj, "dtf_rel": dtf,
                         "status": r1[0], "feasible": r1[1], "wall_s": r1[4], "message": r1[5],
                         "miss_over_tol": r1[6], "untransformed_ok": bool(r0[0] == "ok" and r0[1])})
    return rows


def summary(rows, names):
    print("\nsolver           cases  failed  max |dJ|/J  median |dJ|/J  max |dtf|/tf  beyond 1e-6 (expected)")
    for name in names:
        mine = [r for r in rows if r["solver"] == name]
        good = [r for r in mine if r["ok"]]
        dj = np.abs([r["dJ_rel"] for r in good]) if good else np.array([np.nan])
        dtf = np.abs([r["dtf_rel"] for r in good]) if good else np.array([np.nan])
        beyond = sum(1 for r in mine if r["expected"] and not (r["ok"] and abs(r["dJ_rel"]) <= REL
                                                               and abs(r["dtf_rel"]) <= REL))
        n_exp = sum(r["expected"] for r in mine)
        print(f"{name:16s} {len(mine):5d}  {len(mine) - len(good):6d}  {np.max(dj):10.2e}  {np.median(dj):13.2e}"
              f"  {np.max(dtf):12.2e}  {f'{beyond}/{n_exp}' if n_exp else '-':>10s}")


def main(argv=None) -> int:
    ap, args = parse_args(argv)
    names = [s.strip() for s in args.solvers.split(",") if s.strip()]
    for name in names:
        try:
            solvers.get(name)
        except KeyError as exc:
            ap.error(f"--solvers: {exc.args[0]}")
    try:
        fields = [(f.strip(), base_problem(f.strip())) for f in args.fields.split(",") if f.strip()]
    except (ProblemError, ValueError) as exc:
        ap.error(f"--fields: {exc}")
    t0 = time.perf_counter()
    rows = [r for name in names for r in run_solver(name, args, fields)]
    summary(rows, names)
    print(f"total {time.perf_counter() - t0:.1f} s")
    if args.json:
        from mintex.run.io import atomic_write_json, machine_info

        atomic_write_json(args.json, {"args": {k: v for k, v in vars(args).items()}, "rows": rows,
                                      "machine": machine_info()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
