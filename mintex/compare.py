"""Benchmark runner: every selected solver on the same seeded endpoint pairs of one field.

    python -m mintex.compare --field paper-static --trials 50 --preset fast --out runs/static
    python -m mintex.compare --field paper-time-varying --workers 2 --resume --out runs/tv
    python -m mintex.compare --solvers collocation:fast,collocation,pinn:paper,pinn:fast --repeats 3 \
        --option pinn:paper.anneal=false --out runs/variants

One flat row per (trial, solver label, repeat) in ``runs/NAME/results.jsonl``: rows by :mod:`mintex.run.rows`,
the folder by :mod:`mintex.run.runstore`, labels and repeats by :mod:`mintex.run.variants`, where the solves
run by :mod:`mintex.run.executors`.  Make the report with ``python -m mintex.report runs/NAME``.

See docs/benchmark.md (``python -m mintex.compare``).
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from mintex.problem.domain import grid_margin_warning
from mintex.problem.loader import load_field_spec
from mintex.problem.pairs import load_pairs, make_pairs
from mintex.problem.spec import MISS_TOL_DIVISOR, ProblemError, min_pair_distance
from mintex.run import executors
from mintex.run import solvers as registry
from mintex.run.cli import ArgumentParser, UsageError, run_main
from mintex.run.progress import Progress, print_summary
from mintex.run.provenance import code_changes, code_identity, new_session
from mintex.run.rows import add_deltas, clean
from mintex.run.runstore import CHECKPOINTS_FIELD, RunFolderBusy, RunLock, RunStore
from mintex.run.variants import select_solvers, solver_config, variant

PRESETS = ("fast", "paper", "smoke")
DEFAULT_TIMEOUT = 120.0  # seconds per solve; the paper's Gekko runs took 10-600 s on an M1
# Run-identity keys: --resume refuses a run folder whose stored values differ.
IDENTITY_KEYS = ("problem", "seed", "min_separation", "goal", "pairs", "solvers", "solver_presets", "options",
                 "timeout", "build_timeout", "paper_baselines", "repeats", "seeding")
# the value of a key a stored config.json lacks
IDENTITY_DEFAULTS = {"repeats": 1, "seeding": {}, "build_timeout": None, "pairs": None}


# ---------------------------------------------------------------------------------------
# Option parsing and validation (nothing is written before all of this has passed)
# ---------------------------------------------------------------------------------------
def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog="python -m mintex.compare", description=__doc__.split("\n")[0],
                        epilog="A row is feasible when its replayed terminal miss (and, with the box constraint, "
                               "its workspace excursion) is within the workspace's longer side / "
                               f"{MISS_TOL_DIVISOR} (0.05 m on the paper's 30 m workspace), recorded in metres "
                               "as the row's miss_tol.")
    ap.add_argument("--trials", type=int, default=None,
                    help="number of endpoint pairs (default 50, or every pair of --pairs)")
    ap.add_argument("--field", default="paper-static",
                    help="field preset (paper-static, paper-time-varying, random:SEED, random-tv:SEED) "
                         "or a problem/field JSON file (default paper-static)")
    ap.add_argument("--solvers", help="comma-separated solver names, NAME:PRESET for a labelled variant "
                                      "with its own preset (default: all available)")
    ap.add_argument("--exclude", help="comma-separated solver names to leave out of the default list")
    ap.add_argument("--preset", default="fast", choices=PRESETS,
                    help="solver preset, passed to solvers that have it (default fast)")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the endpoint pairs and of the repeats' derived solver seeds (default 0)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="solves per (trial, stochastic solver), each with its own derived seed; deterministic "
                         "solvers run once (default 1: every solver once, with its configured seed)")
    ap.add_argument("--min-separation", type=float, default=None, metavar="METRES",
                    help="minimum start-goal distance in metres (default: the workspace's longer side / 3, "
                         "10 m on the paper's)")
    ap.add_argument("--box-constraint", choices=("true", "false"), default=None,
                    help="true: the workspace box constrains the paths; false: the paper's formulation, the box "
                         "only frames the pairs (default: the problem file's box_constraint, true for presets)")
    ap.add_argument("--goal", type=float, nargs=2, metavar=("X1", "X2"),
                    help="fix the goal of every pair (only starts are sampled)")
    ap.add_argument("--pairs", metavar="FILE|NAME",
                    help="the endpoint pairs instead of sampled ones: a JSON file [[[x1, x2], [y1, y2]], ...] "
                         "(start, goal), or a named set (drift-9: the follow-up's 48 starts to (0, 0)); "
                         "--trials takes the first")
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                    help=f"hard limit per solve in seconds (default {DEFAULT_TIMEOUT:g})")
    ap.add_argument("--build-timeout", type=float, default=None,
                    help="hard limit on a solver's one-time build/training in seconds (default none)")
    ap.add_argument("--option", action="append", metavar="SOLVER.KEY=VALUE",
                    help="solver option, e.g. pinn.epochs=2000, or for one variant pinn:paper.anneal=false "
                         "(VALUE parsed as JSON when it parses)")
    ap.add_argument("--paper-baseline", metavar="SOLVER",
                    help="solver whose right-Riemann cost is the paper's analytic cost for delta_paper "
                         "(default: the first of reference, shooting-gekko, shooting-scipy, collocation "
                         "in the run)")
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (default 1: serial)")
    ap.add_argument("--dask", metavar="ADDRESS",
                    help="run on a Dask distributed scheduler (host:port), or local:N for a LocalCluster")
    ap.add_argument("--out", help="run folder (default runs/<field>-<preset>)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out (only missing solves); "
                    "refused when the code differs from the run's (mintex.run.provenance)")
    ap.add_argument("--resume-any-code", action="store_true",
                    help="with --resume: continue under other code too (each row records its session's code)")
    bar = ap.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_const", const=True, default=None,
                     help="draw the progress bar even when stderr is not a terminal")
    bar.add_argument("--no-progress", dest="progress", action="store_const", const=False,
                     help="no progress bar (default: a bar only when stderr is a terminal)")
    return ap


def check_dask(address: str) -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise UsageError("--dask: dask[distributed] is not installed (pip install 'mintex[dask]')") from None
    if address.startswith("local:"):
        n = address[len("local:"):]
        if not n.isdigit() or int(n) < 1:
            raise UsageError(f"--dask {address}: expected local:N with N >= 1")
    elif ":" not in address:
        raise UsageError(f"--dask {address}: expected HOST:PORT, tcp://HOST:PORT or local:N")


def check_numbers(args) -> None:
    """UsageError for an out-of-range count, seed or limit, or a conflicting executor choice."""
    if args.trials is not None and args.trials < 1:
        raise UsageError(f"--trials {args.trials}: must be >= 1")
    if args.repeats < 1:
        raise UsageError(f"--repeats {args.repeats}: must be >= 1")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    if not args.timeout > 0:
        raise UsageError(f"--timeout {args.timeout}: must be > 0")
    if args.build_timeout is not None and not args.build_timeout > 0:
        raise UsageError(f"--build-timeout {args.build_timeout}: must be > 0")
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be >= 1")
    if args.dask and args.workers > 1:
        raise UsageError("--dask and --workers: choose one")
    if args.dask:
        check_dask(args.dask)


def check_resume(store: RunStore, config: dict, resume: bool, code: dict, any_code: bool = False) -> None:
    """UsageError unless ``--out`` is new, or holds a run that ``--resume`` may continue: the same identity
    (IDENTITY_KEYS), no fewer trials (a run's pairs never shrink) and the same code as ``code`` (the running
    code's :func:`mintex.run.provenance.code_identity`), or ``any_code``."""
    out = store.path
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if store.exists():
        if not resume:
            raise UsageError(f"--out {out}: a run is already there; pass --resume to continue it "
                             "or choose another --out")
        try:
            old = store.config()
        except (OSError, json.JSONDecodeError):
            raise UsageError(f"--out {out}: config.json is unreadable; cannot resume") from None
        for key in IDENTITY_KEYS:
            stored = clean(old.get(key, IDENTITY_DEFAULTS.get(key)))
            if stored != clean(config[key]):
                raise UsageError(f"--resume: {key} differs from the run stored in {out} "
                                 f"(stored {json.dumps(stored)[:80]})")
        if config["trials"] < int(old.get("trials", 0)):
            raise UsageError(f"--resume --trials {config['trials']}: the run in {out} has {old['trials']} trials "
                             "and a run's pairs never shrink; ask for at least as many")
        sessions = old.get("sessions") or []
        changes = code_changes(sessions[-1]["code"] if sessions else None, code)
        if changes and not any_code:
            raise UsageError(f"--resume: the code differs from the run's in {out}: {'; '.join(changes)} "
                             "(pass --resume-any-code to continue with rows of both)")
    elif out.is_dir() and any(p.name in ("results.jsonl", "pending.jsonl") for p in out.iterdir()):
        raise UsageError(f"--out {out}: holds rows but no config.json; not a run folder")


def resolve(args) -> dict:
    """Validate every option and return the run configuration (raises UsageError)."""
    from mintex.problem.pairs import default_min_separation

    check_numbers(args)
    if args.min_separation is not None and not (np.isfinite(args.min_separation) and args.min_separation >= 0):
        raise UsageError(f"--min-separation {args.min_separation}: must be >= 0")
    problem, field_name = load_field_spec(args.field, "--field")  # a ProblemError names the preset or file
    if args.box_constraint is not None:
        problem = problem.with_box_constraint(args.box_constraint == "true")
    min_sep = default_min_separation(problem.workspace) if args.min_separation is None else args.min_separation
    least = min_pair_distance(problem.workspace)
    if not min_sep > least:
        raise UsageError(f"--min-separation {min_sep:g}: must exceed {least:.3g} m, the least distance between "
                         f"start and goal the problem accepts (the workspace's longer side / {MISS_TOL_DIVISOR})")
    goal = None
    if args.pairs is not None and (args.goal is not None or args.min_separation is not None):
        raise UsageError(f"--pairs and {'--goal' if args.goal is not None else '--min-separation'}: choose one")
    if args.goal is not None:
        goal = [float(v) for v in args.goal]
        try:  # the goal checked with whichever of the file's endpoints lies farther from it
            far = max((problem.start, problem.goal), key=lambda p: float(np.hypot(p[0] - goal[0], p[1] - goal[1])))
            problem.with_endpoints(far, goal)
        except ProblemError as exc:
            raise UsageError(f"--goal: {exc}") from None
    if args.pairs is not None:
        try:
            pairs = load_pairs(args.pairs, problem)
        except ProblemError as exc:
            raise UsageError(f"--pairs {exc}") from None
        if args.trials is not None and args.trials > len(pairs):
            raise UsageError(f"--trials {args.trials}: --pairs {args.pairs} holds {len(pairs)} pairs")
        given = {"source": args.pairs, "values": pairs.tolist()}  # the whole set: identity under --resume
        args.trials = len(pairs) if args.trials is None else args.trials
        pairs = pairs[:args.trials]
    else:
        given, args.trials = None, 50 if args.trials is None else args.trials
        try:
            pairs = make_pairs(problem, args.trials, args.seed, min_sep, goal)
        except ValueError as exc:
            raise UsageError(f"--min-separation {min_sep:g}: {exc}") from None
    names, options = select_solvers(args.solvers, args.option, args.exclude)
    solver_part, presets = solver_config(args, names, options)
    free = "" if problem.box_constraint else "-nobox"
    out = Path(args.out) if args.out else Path("runs") / f"{field_name}-{args.preset}{free}"
    config = {
        "field": args.field, "problem": problem.to_json(), "trials": args.trials, "seed": args.seed,
        "min_separation": min_sep, "goal": goal,
        "pairs": given, "preset": args.preset, **solver_part,
        "timeout": args.timeout,
        "build_timeout": args.build_timeout, "workers": args.workers, "dask": args.dask,
        "parallel": bool(args.workers > 1 or args.dask), "out": str(out),
    }
    store = RunStore(out)
    code = code_identity()
    check_resume(store, config, args.resume, code, args.resume_any_code)
    return {"config": config, "pairs": pairs, "problem": problem, "presets": presets, "store": store, "code": code}


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------
class Terminated(SystemExit):
    """Raised in the runner by SIGTERM (exit status 143), so that the run stops as on Ctrl-C:
    a local pool is stopped at once (workers and solver processes killed), finished rows are kept."""


def _raise_terminated(signum, frame):
    signal.signal(signum, signal.SIG_DFL)  # a second SIGTERM ends the runner at once
    raise Terminated(128 + signum)


def _stop_on_sigterm():
    """Make SIGTERM raise Terminated (main thread only); returns a function restoring the old handler."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    return lambda: signal.signal(signal.SIGTERM, old)


def take_folder(r: dict, resume: bool, any_code: bool = False) -> RunLock:
    """The run folder's writer lock (mintex.run.runstore.RunLock), after every check and before anything is
    written; a folder another process writes is refused (UsageError: exit 2, naming its pid).  Under the
    lock the folder is checked again: it may have changed between resolve() and now."""
    try:
        lock = r["store"].lock()
    except RunFolderBusy as exc:
        raise UsageError(f"--out {exc}") from None
    except OSError as exc:
        raise UsageError(f"--out {r['store'].path}: cannot take the run folder's lock ({exc})") from None
    try:
        check_resume(r["store"], r["config"], resume, r["code"], any_code)
    except BaseException:
        lock.release()
        raise
    return lock


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    r = resolve(args)
    lock = take_folder(r, args.resume, args.resume_any_code)
    warning = grid_margin_warning(r["problem"])  # after every check: a refused run prints its one line only
    if warning:
        print(f"mintex.compare: {warning}", file=sys.stderr)
    restore = _stop_on_sigterm()
    try:
        return _run(args, r, argv)
    except Terminated:
        print("mintex.compare: terminated; finished rows are kept (--resume continues the run)",
              file=sys.stderr)
        raise
    finally:
        restore()
        lock.release()


def write_run_files(store: RunStore, config: dict, pairs, problem, argv,
                    code: dict) -> tuple[dict, threading.Thread]:
    """The run folder before any solve: pairs first, then problem, solvers, config (with this session and its
    ``code``); the environment (machine info imports torch, seconds) is gathered in a thread while the first
    solves run."""
    from mintex.run.io import machine_info, package_versions

    store.path.mkdir(parents=True, exist_ok=True)
    store.write_json("pairs.json", pairs)
    store.write_json("problem.json", problem.with_endpoints(*pairs[0]).to_json())
    environment: dict = {"python_executable": sys.executable}
    env_thread = threading.Thread(target=lambda: environment.update(packages=package_versions(),
                                                                    machine=machine_info()), daemon=True)
    env_thread.start()
    for n in config["solvers"]:
        cls = registry.get(variant(n)[0])
        store.update_solver_info(n, {"module": cls.__module__, "description": cls.description,
                                     "handles": list(cls.handles), "presets": list(cls.presets),
                                     "solver": cls.name, "preset": config["solver_presets"][n],
                                     "options": config["options"][n], "repeats": config["solver_repeats"][n]})
    command = "python -m mintex.compare " + " ".join(sys.argv[1:] if argv is None else argv)
    old = store.config() if store.exists() else {}
    # the run's creation and command are its first session's; every session (resumes too) is recorded
    config["created"] = old.get("created") or time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    config["command"] = old.get("command") or command
    sessions = list(old.get("sessions") or [])
    sessions.append(new_session(sessions, command, code))
    config["sessions"] = sessions
    store.write_json("config.json", config)
    return environment, env_thread


def task_spec(store: RunStore, config: dict, pairs, problem, presets) -> dict:
    """What every task needs (sent to each worker).  Solvers are built on the first pair's problem
    (pinn-x0 and nn-x0 train for its goal: the --goal when fixed)."""
    return {"run_id": f"{store.path.resolve()}:{config['created']}",
            "problem": problem.with_endpoints(*pairs[0]).to_json(), "pairs": pairs.tolist(),
            "solver_of": config["solver_classes"], "presets": presets,
            "resolved_presets": config["solver_presets"], "options": config["options"],
            "seeding": config["seeding"], "timeout": config["timeout"], "build_timeout": config["build_timeout"],
            "seed": config["seed"], "parallel": config["parallel"]}


def _run(args, r, argv) -> int:
    config, pairs, problem, store = r["config"], r["pairs"], r["problem"], r["store"]
    names = config["solvers"]
    expected = [(n, k) for n in names for k in range(config["solver_repeats"][n])]  # a trial's solves
    environment, env_thread = write_run_files(store, config, pairs, problem, argv, r["code"])
    session = config["sessions"][-1]["session"]  # each new row names the session (the code) that made it
    complete, pending = store.load(expected)
    spec = task_spec(store, config, pairs, problem, r["presets"])

    def finish_trial(t):
        rows = [pending.pop((t, *k)) for k in expected]
        checkpoints = [c for row in rows for c in row.pop(CHECKPOINTS_FIELD, None) or []]
        add_deltas(rows, config["paper_baselines"])
        store.append_trial(rows, checkpoints)
        complete[t] = rows

    for t in range(config["trials"]):  # trials whose solves all finished before a crash
        if t not in complete and all((t, *k) in pending for k in expected):
            finish_trial(t)
    tasks = [(t, *k) for t in range(config["trials"]) if t not in complete
             for k in expected if (t, *k) not in pending]
    known = [row for t in complete if t < config["trials"] for row in complete[t]] + list(pending.values())
    progress = Progress(len(tasks), names, known, args.progress, store.path.name)
    seen_info: set[str] = set()
    if args.dask:
        results = executors.run_dask(spec, tasks, args.dask)
    elif args.workers > 1:
        results = executors.run_pool(spec, tasks, args.workers)
    else:
        results = executors.run_serial(spec, tasks, progress.now)
    interrupted = True
    try:
        for res in results:
            row = {**res["row"], "session": session}
            key = (row["trial"], row["solver"], row["repeat"])
            if res["trajectory"]:
                store.save_trajectory(key[0], key[1], res["trajectory"], key[2])
            store.append_pending(row, res["checkpoints"])
            pending[key] = {**row, CHECKPOINTS_FIELD: res["checkpoints"]} if res["checkpoints"] else row
            if res["info"] and row["solver"] not in seen_info:
                seen_info.add(row["solver"])
                store.update_solver_info(row["solver"], {"resolved_config": res["info"].get("config"),
                                                         "versions": res["info"].get("versions")})
            progress.update(row)
            if all((key[0], *k) in pending for k in expected):
                finish_trial(key[0])
        interrupted = False
    finally:
        progress.close()
        if hasattr(results, "close"):
            results.close()
        env_thread.join(1.0 if interrupted else 60)
        if "machine" in environment:
            store.write_json("environment.json", environment)
    rows = [row for row in store.finalize(expected) if row["trial"] < config["trials"]]
    print_summary(rows, names, store.path, config)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, prog="mintex.compare"))
