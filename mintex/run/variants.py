"""The solvers of a benchmark run: labels, variants, options and repeats, all checked before a run starts.

A run's solvers are *labels*: a registered solver name (``collocation``: the run's ``--preset`` when
the solver has it, else its first preset) or a variant ``name:preset`` (``pinn:paper``), each its own
column in every row, table and figure.  ``--option LABEL.KEY=VALUE`` sets an option of one label,
``--option NAME.KEY=VALUE`` of every label of solver NAME (a label's own options win).  With
``--repeats R`` every stochastic solver (class attribute ``seed_option``, :class:`mintex.run.solvers.Solver`)
runs R times per trial with derived seeds (:mod:`mintex.run.executors`); the others run once.
Every function raises :class:`mintex.run.cli.UsageError` with one line naming the offending value.
"""

from __future__ import annotations

from pathlib import Path

from mintex.run import solvers as registry
from mintex.run.cli import UsageError, parse_options
from mintex.run.options import OptionError


def variant(label: str) -> tuple[str, str | None]:
    """(solver name, preset named by the label or None) of a solver label ``name`` or ``name:preset``."""
    name, _, preset = label.partition(":")
    return name, preset or None


def check_label(label: str) -> None:
    """UsageError unless ``label`` names an available solver and, after a colon, one of its presets."""
    name, sep, preset = label.partition(":")
    try:
        cls = registry.get(name)
    except KeyError as exc:
        raise UsageError(f"--solvers: {exc.args[0]}") from None
    if sep and preset not in cls.presets:
        raise UsageError(f"--solvers {label}: {name} has presets {', '.join(cls.presets)}")


def parse_solver_options(items, labels) -> dict[str, dict]:
    """Per label, its --option values: ``NAME:PRESET.KEY=VALUE`` for that variant (``pinn:paper.anneal=false``),
    ``NAME.KEY=VALUE`` for every label of solver NAME (``pinn`` and ``pinn:paper``); a variant's own win."""
    shared: dict[str, dict] = {}
    own: dict[str, dict] = {}
    names = {variant(n)[0] for n in labels}
    for item in items or []:
        head, sep, _ = item.partition("=")
        target, dot, key = head.partition(".")
        if not sep or not dot or not key:
            raise UsageError(f"--option {item!r}: expected SOLVER.KEY=VALUE")
        if target not in labels and target not in names:
            raise UsageError(f"--option {item!r}: solver {target!r} is not in this run ({', '.join(labels)})")
        into = own if ":" in target else shared
        into.setdefault(target, {}).update(parse_options([item[len(target) + 1:]]))
    return {n: {**shared.get(variant(n)[0], {}), **own.get(n, {})} for n in labels}


def select_solvers(arg: str | None, options_arg, exclude: str | None = None) -> tuple[list[str], dict[str, dict]]:
    """The run's solver labels (``name`` or ``name:preset``) and each label's options."""
    if exclude is not None and arg is not None:
        raise UsageError("--exclude: only with the default solver list (not with --solvers)")
    dropped = [n.strip() for n in (exclude or "").split(",") if n.strip()]
    for n in dropped:
        if n not in registry.discover():
            raise UsageError(f"--exclude: unknown solver {n!r}")
    if arg is not None:
        names = list(dict.fromkeys(n.strip() for n in arg.split(",") if n.strip()))
        if not names:
            raise UsageError("--solvers: empty list")
        for n in names:
            check_label(n)
        options = parse_solver_options(options_arg, names)
        for n in names:
            if registry.get(variant(n)[0]).needs_checkpoint and not options[n].get("checkpoint"):
                raise UsageError(f"--solvers: {n} answers from a trained model; pass --option {n}.checkpoint=FILE")
    else:
        names = registry.available()
        # Solvers that answer from a trained model join the default list only with a checkpoint.
        given = {o.partition(".")[0] for o in (options_arg or []) if ".checkpoint=" in o}
        names = [n for n in names if (not registry.get(n).needs_checkpoint or n in given) and n not in dropped]
        if not names:
            raise UsageError("--solvers: no solver is available (see python -m mintex.solve --list)")
        options = parse_solver_options(options_arg, names)
    for n, opts in options.items():
        ckpt = opts.get("checkpoint")
        if ckpt is not None and not Path(str(ckpt)).is_file():
            raise UsageError(f"--option {n}.checkpoint={ckpt}: no such file")
    return names, options


def seeding(labels, options, repeats: int) -> dict[str, str]:
    """How each repeated stochastic label is seeded (mintex.run.executors): "trial" (a seed per trial and
    repeat) or "build" (a conditioned solver: a seed, and a training, per repeat).  Labels left out run
    once with their configured seed: every label when ``repeats`` is 1, deterministic solvers and
    networks answering from a checkpoint file always."""
    out = {}
    for n in labels:
        cls = registry.get(variant(n)[0])
        key = cls.seed_key(options[n])
        if repeats < 2 or key is None or options[n].get("checkpoint"):
            continue
        if key in options[n]:
            raise UsageError(f"--option {n}.{key}: with --repeats {repeats} each repeat gets a seed derived "
                             "from --seed; leave it out")
        out[n] = "build" if cls.conditioned else "trial"
    return out


def solver_config(args, names, options) -> tuple[dict, dict]:
    """(the solver part of the run configuration: labels, presets, baselines, repeats; the preset passed to
    each label, None for its default), every option checked against its preset."""
    if args.paper_baseline is not None and args.paper_baseline not in names:
        raise UsageError(f"--paper-baseline {args.paper_baseline}: not one of the run's solvers "
                         f"({', '.join(names)})")
    classes = {n: registry.get(variant(n)[0]) for n in names}
    presets = {n: variant(n)[1] or (args.preset if args.preset in classes[n].presets else None) for n in names}
    seeded = seeding(names, options, args.repeats)
    for n in names:  # every solver option checked before anything is written or solved
        try:
            seed = {classes[n].seed_option: 0} if n in seeded else {}
            classes[n].check_options(presets[n], {**options[n], **seed})
        except OptionError as exc:
            raise UsageError(f"--option {n}: {exc}") from None
    return {
        "solvers": names, "solver_classes": {n: cls.name for n, cls in classes.items()},
        "solver_presets": {n: presets[n] or classes[n].presets[0] for n in names}, "options": options,
        "paper_baselines": [args.paper_baseline] if args.paper_baseline else registry.paper_baselines(names),
        "repeats": args.repeats, "seeding": seeded,
        "solver_repeats": {n: args.repeats if n in seeded else 1 for n in names},
    }, presets
