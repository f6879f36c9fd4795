"""Train a conditioned PINN (``pinn-x0`` or ``pinn-pair``) once and save a checkpoint.

    python -m mintex.train --solver pinn-x0 --field paper-static [--goal X Y] --out FILE
        [--preset fast|physics|smoke] [--seed S] [--epochs N] [--option KEY=VALUE ...]
    python -m mintex.train --solver pinn-pair --field paper-static --out FILE

``--field`` is a field preset (paper-static, paper-time-varying, random:SEED,
random-tv:SEED; workspace, speed and lam are the paper's) or a problem JSON file
(its field, workspace, speed and lam are used; its goal is the default goal).
``pinn-x0`` trains for one goal (``--goal``, default the problem's goal); the
checkpoint then answers any start:

    python -m mintex.solve PROBLEM.json --solver pinn-x0 --checkpoint FILE

Prints one JSON line (checkpoint, training time, final losses); exit 2 on invalid input.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from mintex.cli import EXIT_OK, ArgumentParser, UsageError, parse_options, run_main
from mintex.problem import ProblemError, load_problem

SOLVERS = ("pinn-x0", "pinn-pair")


def build_parser() -> ArgumentParser:
    from mintex.pinn.conditioned import PRESETS

    ap = ArgumentParser(prog="python -m mintex.train", description=__doc__.split("\n")[0])
    ap.add_argument("--solver", required=True, choices=SOLVERS, help="which conditioned PINN")
    ap.add_argument("--field", required=True, help="field preset name or problem JSON file")
    ap.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="goal of a pinn-x0 model")
    ap.add_argument("--out", required=True, help="checkpoint file to write")
    ap.add_argument("--preset", default="fast", choices=tuple(PRESETS), help="training preset (default fast)")
    ap.add_argument("--seed", type=int, help="random seed (default 0)")
    ap.add_argument("--epochs", type=int, help="Adam steps (default: the preset's)")
    ap.add_argument("--option", action="append", metavar="KEY=VALUE", help="config override")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def base_problem(spec: str, goal):
    """The problem template for a field preset or problem file, with the goal applied."""
    from mintex.presets import paper_problem

    if spec.endswith(".json") or Path(spec).is_file():
        problem = load_problem(spec)
    else:
        problem = paper_problem(spec)  # ProblemError names an unknown preset
    if goal is not None:
        start = problem.start
        if abs(start[0] - goal[0]) + abs(start[1] - goal[1]) < 1e-9:  # the template start is arbitrary
            (a, b), (c, d) = problem.workspace
            start = (a, c) if (a, c) != tuple(goal) else (b, d)
        try:
            problem = problem.with_endpoints(start, goal)
        except ProblemError as exc:
            raise UsageError(f"--goal {goal[0]:g} {goal[1]:g}: {str(exc).split(': ', 1)[-1]}") from None
    return problem


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.solver == "pinn-pair" and args.goal is not None:
        raise UsageError("--goal: pinn-pair is conditioned on the goal; do not pass one")
    if args.epochs is not None and args.epochs < 0:
        raise UsageError(f"--epochs {args.epochs}: must be >= 0")
    options = parse_options(args.option)
    if args.seed is not None:
        options["seed"] = args.seed
    if args.epochs is not None:
        options["epochs"] = args.epochs
    problem = base_problem(args.field, args.goal)

    from mintex import solvers
    from mintex.pinn import conditioned as C

    cls = solvers.get(args.solver)
    reason = cls.skip(problem)
    if reason:
        raise UsageError(f"--field: {reason}")
    try:
        cfg = C.resolve_config(args.preset, options)
    except ValueError as exc:
        raise UsageError(f"--option: {exc}") from None
    if "checkpoint" in options:
        raise UsageError("--option checkpoint: not a training option")

    bar = None
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=cfg.epochs, desc=f"train {args.solver}", unit="step", file=sys.stderr)

        def progress(step, log):
            bar.n = step + 1
            bar.set_postfix(loss=f"{log['loss']:.4g}", cost=f"{log['cost_n']:.4g}", refresh=False)
            bar.refresh()

    kind = "x0" if args.solver == "pinn-x0" else "pair"
    goal = problem.goal if kind == "x0" else None
    try:
        model, info = C.train_model(kind, problem, cfg, goal=goal, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    C.save_checkpoint(args.out, args.solver, model, cfg, problem, goal, info)
    print(json.dumps({"checkpoint": str(args.out), "solver": args.solver, "goal": goal and list(goal),
                      "preset": args.preset, "epochs": cfg.epochs, "seed": cfg.seed,
                      "train_time_s": round(info["train_time_s"], 3), "device": info["device"],
                      "final": {k: float(f"{v:.6g}") for k, v in info["final"].items()}}))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(run_main(main, prog="mintex.train"))
