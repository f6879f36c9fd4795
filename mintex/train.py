"""Train a conditioned solver (``pinn-x0``, ``pinn-pair``, ``nn-x0``, ``nn-pair``) once and save a checkpoint.

    python -m mintex.train --solver pinn-x0 --field paper-static [--goal X Y] --out FILE
        [--preset fast|line|smoke] [--seed S] [--epochs N] [--option KEY=VALUE ...]
    python -m mintex.train --solver nn-pair --field paper-static --out FILE [--preset fast|smoke]
    python -m mintex.solve PROBLEM.json --solver pinn-x0 --checkpoint FILE

``--field`` is a field preset, a problem JSON file or a field JSON file; ``--epochs`` sets the
PMP-stage steps (``pinn-*``) or the supervised steps (``nn-*``).  Prints one JSON line (checkpoint,
training time, final losses); exit 2 on invalid input.

See docs/conditioned.md (How to run).
"""

from __future__ import annotations

import json
import sys

from mintex.problem.loader import load_field_spec
from mintex.problem.spec import ProblemError
from mintex.run.cli import EXIT_OK, ArgumentParser, UsageError, parse_options, run_main


def build_parser() -> ArgumentParser:
    from mintex.neural.conditioned import SOLVERS as CLASSES

    presets = tuple(dict.fromkeys(p for cls in CLASSES.values() for p in cls.presets))
    ap = ArgumentParser(prog="python -m mintex.train", description=__doc__.split("\n")[0])
    ap.add_argument("--solver", required=True, choices=tuple(CLASSES), help="which conditioned solver")
    ap.add_argument("--field", required=True, help="field preset name, problem JSON file or field JSON file")
    ap.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="goal of an -x0 model")
    ap.add_argument("--box-constraint", choices=("true", "false"), default=None,
                    help="false: train for the paper's formulation, no state constraint (default: the "
                         "problem file's box_constraint, true for presets)")
    ap.add_argument("--out", required=True, help="checkpoint file to write")
    ap.add_argument("--preset", default="fast", choices=presets,
                    help="training preset (default fast; line: pinn-* only)")
    ap.add_argument("--seed", type=int, help="random seed (default 0)")
    ap.add_argument("--epochs", type=int, help="Adam steps of the PMP stage (pinn-*) or of the supervised fit "
                                               "(nn-*) (default: the preset's)")
    ap.add_argument("--option", action="append", metavar="KEY=VALUE", help="config override")
    bar = ap.add_mutually_exclusive_group()
    bar.add_argument("--progress", action="store_true",
                     help="draw the progress bar even when stderr is not a terminal")
    bar.add_argument("--quiet", action="store_true",
                     help="no progress bar (default: a bar only when stderr is a terminal)")
    return ap


def base_problem(spec: str, goal):
    """The problem template for a field preset, problem file or field file, with the goal applied."""
    problem, _ = load_field_spec(spec, "--field")  # ProblemError names the preset or file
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
    if args.solver.endswith("-pair") and args.goal is not None:
        raise UsageError(f"--goal: {args.solver} is conditioned on the goal; do not pass one")
    if args.epochs is not None and args.epochs < 0:
        raise UsageError(f"--epochs {args.epochs}: must be >= 0")
    options = parse_options(args.option)
    if args.seed is not None:
        options["seed"] = args.seed
    problem = base_problem(args.field, args.goal)
    if args.box_constraint is not None:
        problem = problem.with_box_constraint(args.box_constraint == "true")

    from mintex.neural.pinn.conditioned_model import save_checkpoint
    from mintex.neural.pinn.conditioned_train import train_model
    from mintex.run import solvers

    try:
        cls = solvers.get(args.solver)
    except KeyError as exc:
        raise UsageError(f"--solver: {exc.args[0]}") from None
    if args.preset not in cls.presets:
        raise UsageError(f"--preset {args.preset}: {args.solver} has presets {', '.join(cls.presets)}")
    if args.epochs is not None:
        options["epochs" if hasattr(cls.config_class, "epochs") else "warm_epochs"] = args.epochs
    reason = cls.skip(problem)
    if reason:
        raise UsageError(f"--field: {reason}")
    if "checkpoint" in options:
        raise UsageError("--option checkpoint: not a training option")
    try:
        cfg = cls.check_options(args.preset, options)
    except ValueError as exc:
        raise UsageError(f"--option: {exc}") from None

    bar = None
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        total = (cfg.warm_epochs if "fmm" in cfg.stages else 0) + getattr(cfg, "epochs", 0)
        bar = tqdm(total=total, desc=f"train {args.solver}", unit="step", file=sys.stderr,
                   disable=False if args.progress else None)  # None: a bar only on a terminal

        def progress(step, log):
            bar.n = step + 1
            post = {"stage": log["stage"], "loss": f"{log['loss']:.4g}"}
            if "cost_n" in log:
                post["cost"] = f"{log['cost_n']:.4g}"
            bar.set_postfix(post, refresh=False)
            bar.refresh()

    goal = problem.goal if cls.kind == "x0" else None
    try:
        model, info = train_model(cls.kind, problem, cfg, goal=goal, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    save_checkpoint(args.out, args.solver, model, cfg, problem, goal, info)
    print(json.dumps({"checkpoint": str(args.out), "solver": args.solver, "goal": goal and list(goal),
                      "preset": args.preset, "stages": info["stages"], "warm_epochs": info["warm_epochs"],
                      "epochs": info["epochs"], "seed": cfg.seed,
                      "train_time_s": round(info["train_time_s"], 3), "device": info["device"],
                      "final": {k: float(f"{v:.6g}") for k, v in info["final"].items()}}))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(run_main(main, prog="mintex.train"))
