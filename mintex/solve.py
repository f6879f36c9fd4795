"""Solve one problem with one solver and print one JSON object.

    python -m mintex.solve PROBLEM.json --solver collocation [--preset NAME]
        [--timeout SECONDS] [--miss-tol METRES] [--trajectory OUT.csv] [--plot OUT.png]
        [--checkpoint FILE] [--option KEY=VALUE ...]
    python -m mintex.solve --list

Exit status: 0 when the solve is ok, 1 when the solver failed or timed out, 2 on
invalid input. With ``--timeout`` the solver runs in a child process that is
killed at the limit (the limit applies to the one-time build as well: a conditioned network
trained here rather than loaded with ``--checkpoint`` needs a generous one); without it, in this
process.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from mintex.problem.domain import grid_margin_warning
from mintex.problem.loader import load_problem
from mintex.problem.spec import MISS_TOL_DIVISOR, Problem
from mintex.problem.trajectory import SolverOutput
from mintex.run import solvers
from mintex.run.cli import EXIT_FAILED, EXIT_OK, ArgumentParser, UsageError, parse_options, run_main
from mintex.run.options import OptionError
from mintex.run.rows import score_output, solve_record


def resolve_solver(name: str, preset: str | None, options: dict) -> type[solvers.Solver]:
    """The solver class, with invalid names, presets or checkpoints as UsageError."""
    try:
        cls = solvers.get(name)
    except KeyError as exc:
        raise UsageError(f"--solver: {exc.args[0]}") from None
    if preset is not None and preset not in cls.presets:
        raise UsageError(f"--preset {preset!r}: {name} has presets {', '.join(cls.presets)}")
    if cls.needs_checkpoint and not options.get("checkpoint"):
        raise UsageError(f"--checkpoint: {name} answers from a trained model; pass --checkpoint FILE")
    ckpt = options.get("checkpoint")
    if ckpt is not None and not Path(ckpt).is_file():
        raise UsageError(f"--checkpoint {ckpt}: no such file")
    return cls


def run_solver(cls, problem: Problem, preset, options, timeout=None):
    """Build and solve; returns (output, build_time_s, wall_time_s)."""
    reason = cls.skip(problem)
    if reason:
        return SolverOutput("failed", f"skipped: {reason}"), 0.0, 0.0
    if timeout is not None:
        from mintex.run.isolation import SolverWorker

        with SolverWorker(cls.name, problem, preset, options, build_timeout=timeout) as w:
            if not w.start():
                if w.invalid_option:
                    raise UsageError(f"--option: {w.invalid_option}")
                return w.build_failure(), 0.0, 0.0
            out, wall = w.solve(problem, timeout)
            return out, w.build_time_s or 0.0, wall
    t0 = time.perf_counter()
    try:
        solver = cls(problem, preset, options)
    except OptionError as exc:
        raise UsageError(f"--option: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a build failure is a failed solve
        return SolverOutput.crashed(exc, "build"), 0.0, 0.0
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = solver.run(problem)
    return out, build, time.perf_counter() - t0


result_record = solve_record  # the record this command prints (mintex.run.rows builds it)


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog="python -m mintex.solve", description=__doc__.split("\n")[0])
    ap.add_argument("problem", nargs="?", help="problem JSON file")
    ap.add_argument("--solver", help="solver name (see --list)")
    ap.add_argument("--preset", help="solver preset (e.g. fast|paper for pinn)")
    ap.add_argument("--timeout", type=float, help="hard limit in seconds (child process is killed)")
    ap.add_argument("--trajectory", help="write the trajectory CSV here")
    ap.add_argument("--plot", help="write a trajectory plot (PNG/PDF) here")
    ap.add_argument("--checkpoint", help="trained model for pinn-x0 / pinn-pair / nn-x0 / nn-pair")
    ap.add_argument("--option", action="append", metavar="KEY=VALUE", help="solver option")
    ap.add_argument("--miss-tol", type=float, metavar="METRES",
                    help="feasibility tolerance on the replayed terminal miss and the workspace excursion, "
                         f"in metres (default: the workspace's longer side / {MISS_TOL_DIVISOR}, 0.05 m on "
                         "the paper's 30 m workspace; the row's miss_tol says which applied)")
    ap.add_argument("--list", action="store_true", help="list solvers and exit")
    return ap


def list_solvers() -> None:
    """One line per solver: the field kinds it handles, those it solves with the box constraint (walls
    included; a Pontryagin method elsewhere keeps only extremals that stay inside), availability, description."""
    print(f"{'solver':16s} {'fields':22s} {'with the box':22s} state  description")
    for e in solvers.entries(include_broken=True):
        state = "available" if e.available else f"unavailable ({e.reason})"
        handles = ",".join(e.handles) or "-"
        box = ",".join(k for k in e.handles if e.cls.solves_box(k)) or "none" if e.cls else "-"
        desc = e.cls.description if e.cls else ""
        print(f"{e.name:16s} {handles:22s} {box:22s} {state}  {desc}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.list:
        list_solvers()
        return EXIT_OK
    if not args.problem:
        raise UsageError("PROBLEM: a problem JSON file is required")
    if not args.solver:
        raise UsageError("--solver: required (available: " + ", ".join(solvers.available()) + ")")
    if args.timeout is not None and not args.timeout > 0:
        raise UsageError(f"--timeout {args.timeout}: must be > 0")
    if args.miss_tol is not None and not (math.isfinite(args.miss_tol) and args.miss_tol > 0):
        raise UsageError(f"--miss-tol {args.miss_tol}: must be a finite number > 0")
    problem = load_problem(args.problem)
    if args.miss_tol is not None and not args.miss_tol < problem.distance:
        raise UsageError(f"--miss-tol {args.miss_tol:g}: must be below the pair's distance "
                         f"({problem.distance:.3g} m), or a path of zero length would count as arriving")
    options = parse_options(args.option)
    if args.checkpoint:
        options["checkpoint"] = args.checkpoint
    cls = resolve_solver(args.solver, args.preset, options)
    out, build, wall = run_solver(cls, problem, args.preset, options, args.timeout)  # checks the options
    warning = grid_margin_warning(problem)  # after every check: refused input prints its one line only
    if warning:
        print(f"mintex.solve: {warning}", file=sys.stderr)
    out, ev = score_output(problem, out, args.miss_tol)
    record = result_record(cls.name, args.preset or cls.presets[0], out, ev, build, wall)
    print(json.dumps(record))
    if out.trajectory is not None and out.trajectory.check() is None:
        if args.trajectory:
            from mintex.run.io import write_trajectory_csv

            write_trajectory_csv(args.trajectory, problem, out.trajectory)
        if args.plot:
            from mintex.report.plotting import plot_trajectories

            plot_trajectories(problem, {cls.name: out.trajectory}, args.plot,
                              title=f"{cls.name}: J = {ev.cost:.4f}")
    return EXIT_OK if out.status == "ok" else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(run_main(main, prog="mintex.solve"))
