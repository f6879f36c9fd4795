"""Merge benchmark runs of the same pairs into one run folder, so that solvers run apart (at different
times, on different machines, added later) are scored and reported together.

    python -m mintex.merge runs/A runs/B [...] --out runs/AB

The sources must pose the same problem (``problem.json``, box constraint included) on the same
endpoint pairs (``pairs.json``, compared on the trials they share), with rows scored by the same evaluator
code (each session's ``scoring_hash``, :mod:`mintex.run.provenance`) and no row twice.  The merged folder holds the
trials finished in every source, each with every source's rows; the per-trial deltas are computed
again over all of them (:func:`mintex.run.rows.add_deltas`: the best of a trial is the best of every
solver merged).  A solver label found in several sources is taken from the first that has it, and
only if its solver, preset, options and repeats are the same in each (otherwise the merge is
refused: give one of them a ``NAME:PRESET`` label).  Checkpoint records and trajectories come with
their rows; ``config.json`` lists the sources (``merged_from``) and ``environment.json`` keeps each
source's machine and packages.  The sources are only read, and the folder is built aside and moved
into place at the end, so a refused or failed merge leaves nothing behind.  Then
``python -m mintex.report runs/AB`` reports it as any run.

See docs/benchmark.md (Merging runs).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from mintex.run.cli import ArgumentParser, UsageError, run_main
from mintex.run.provenance import scoring_of
from mintex.run.rows import add_deltas, clean
from mintex.run.runstore import RunStore
from mintex.run.solvers import paper_baselines

SOLVER_KEYS = ("solver_classes", "solver_presets", "options", "solver_repeats")  # per label, must agree


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog="python -m mintex.merge", description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", help="run folders written by python -m mintex.compare (two or more)")
    ap.add_argument("--out", required=True, help="the merged run folder (must not exist)")
    return ap


def _json(path: Path, default=None):
    """A source's JSON file (``default`` when it is absent); UsageError naming it when unreadable."""
    if default is not None and not path.exists():
        return default
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path}: unreadable ({str(exc)[:80]})") from None


def _read(path: Path) -> dict:
    """One source: its config (the per-label keys of older runs filled in as compare reads them),
    problem, pairs, rows (finished trials) and checkpoint records."""
    store = RunStore(path)
    if not store.exists():
        raise UsageError(f"{path}: not a run folder (no config.json)")
    config, problem = _json(path / "config.json"), _json(path / "problem.json")
    try:
        pairs = store.pairs()
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path}/pairs.json: unreadable ({str(exc)[:80]})") from None
    labels = config.get("solvers") if isinstance(config, dict) else None
    if not isinstance(labels, list) or not labels or not all(isinstance(n, str) for n in labels):
        raise UsageError(f"{path}/config.json: solvers is not a list of solver labels")
    if not isinstance(problem, dict):
        raise UsageError(f"{path}/problem.json: not a problem")
    defaults = {"solver_classes": {n: n.partition(":")[0] for n in labels},
                "solver_presets": {n: config.get("preset") for n in labels},
                "options": {n: {} for n in labels}, "solver_repeats": {n: 1 for n in labels}}
    for key in SOLVER_KEYS:  # a run written before a key existed: compare's reading of it
        given = config.get(key)
        config[key] = {**defaults[key], **(given if isinstance(given, dict) else {})}
    try:
        repeats = {n: int(config["solver_repeats"][n]) for n in labels}
    except (TypeError, ValueError):
        raise UsageError(f"{path}/config.json: solver_repeats is not a count per label") from None
    rows, checkpoints = store.rows(), store.checkpoints()
    expected = {(n, k) for n in labels for k in range(repeats[n])}
    by_trial: dict[int, set] = {}
    for r in rows:
        by_trial.setdefault(int(r["trial"]), set()).add((r["solver"], int(r.get("repeat") or 0)))
    finished = {t for t, keys in by_trial.items() if keys >= expected and t < len(pairs)}
    env = _json(path / "environment.json", {})
    return {"path": path, "store": store, "config": config, "problem": problem, "pairs": pairs,
            "rows": rows, "checkpoints": checkpoints, "finished": finished,
            "environment": env if isinstance(env, dict) else {}, "solver_info": _json(path / "solvers.json", {})}


def _check(sources: list[dict]) -> tuple[list[int], dict[str, dict]]:
    """The trials to merge and, per label, the source it comes from (raises UsageError)."""
    first = sources[0]

    def posed(s):  # problem.json carries trial 0's endpoints: those are compared as pairs
        return clean({k: v for k, v in s["problem"].items() if k not in ("start", "goal")})

    for s in sources[1:]:
        if posed(s) != posed(first):
            raise UsageError(f"{s['path']}/problem.json: not the problem of {first['path']}")
        n = min(len(s["pairs"]), len(first["pairs"]))
        if not np.array_equal(s["pairs"][:n], first["pairs"][:n]):
            raise UsageError(f"{s['path']}/pairs.json: not the endpoint pairs of {first['path']}")
    scoring = {s["path"]: scoring_of(s["config"]) for s in sources}
    if len(set.union(*scoring.values())) > 1 or None in set.union(*scoring.values()):
        unknown = [str(p) for p, h in scoring.items() if None in h]
        raise UsageError("the runs' rows were scored by different evaluator code" if not unknown else
                         f"{', '.join(unknown)}: no record of the evaluator code that scored the rows")
    for s in sources:
        keys = [(r["trial"], r["solver"], int(r.get("repeat") or 0)) for r in s["rows"]]
        if len(keys) != len(set(keys)):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise UsageError(f"{s['path']}/results.jsonl: the row {dup} appears more than once")
    trials = sorted(set.intersection(*(s["finished"] for s in sources)))
    if not trials:
        raise UsageError(f"{', '.join(str(s['path']) for s in sources)}: no trial is finished in every run")
    owner: dict[str, dict] = {}
    for s in sources:
        for label in s["config"]["solvers"]:
            if label not in owner:
                owner[label] = s
                continue
            for key in SOLVER_KEYS:
                a, b = owner[label]["config"][key].get(label), s["config"][key].get(label)
                if clean(a) != clean(b):
                    raise UsageError(f"{s['path']}: solver {label} has other {key} than in "
                                     f"{owner[label]['path']} ({json.dumps(b)[:60]} against {json.dumps(a)[:60]})")
    return trials, owner


def _baselines(sources: list[dict], labels: list[str]) -> list[str]:
    """The delta_paper baselines: the registry's order over every label, unless a source chose its own
    with --paper-baseline (then that one; two sources that chose differently are refused)."""
    chosen = {tuple(s["config"].get("paper_baselines") or []) for s in sources
              if (s["config"].get("paper_baselines") or []) != paper_baselines(s["config"]["solvers"])}
    if len(chosen) > 1:
        raise UsageError("the runs chose different --paper-baseline solvers "
                         f"({'; '.join(', '.join(c) or '-' for c in sorted(chosen))}); merge runs that agree")
    return list(chosen.pop()) if chosen else paper_baselines(labels)


def merge(paths: list[Path], out: Path, command: str) -> dict:
    """Build the merged run folder ``out``; returns a summary (trials, solvers, taken-from-first labels)."""
    if len(paths) < 2:
        raise UsageError("give two or more run folders to merge")
    if out.exists():
        raise UsageError(f"--out {out}: exists; choose a new folder")
    seen = set()
    for p in paths:
        if p.resolve() == out.resolve():
            raise UsageError(f"--out {out}: is one of the sources")
        if p.resolve() in seen:
            raise UsageError(f"{p}: given twice")
        seen.add(p.resolve())
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: its folder {out.parent} does not exist")
    sources = [_read(p) for p in paths]
    trials, owner = _check(sources)
    labels = list(owner)
    shared = sorted(label for label in labels if sum(label in s["config"]["solvers"] for s in sources) > 1)
    config = {k: v for k, v in sources[0]["config"].items() if k not in ("merged_trials", "merged_from")}
    for key in SOLVER_KEYS:
        config[key] = {label: owner[label]["config"][key][label] for label in labels}
    seeding = {}
    for s in sources:
        seeding.update({k: v for k, v in (s["config"].get("seeding") or {}).items() if owner.get(k) is s})
    limits = {label: owner[label]["config"].get("timeout") for label in labels}
    timeouts = [float(v) for v in limits.values() if v is not None]
    presets = {s["config"].get("preset") for s in sources}
    config.update(
        solvers=labels, seeding=seeding, paper_baselines=_baselines(sources, labels),
        timeout=max(timeouts) if timeouts else None, solver_timeouts=limits, out=str(out), command=command,
        preset=presets.pop() if len(presets) == 1 else "mixed (solver_presets)",
        repeats=max(int(s["config"].get("repeats", 1)) for s in sources),
        parallel=any(bool(s["config"].get("parallel")) for s in sources),
        merged_from=[{"out": str(s["path"]), "created": s["config"].get("created"),
                      "command": s["config"].get("command"),
                      "solvers": [label for label in s["config"]["solvers"] if owner[label] is s]}
                     for s in sources])
    config["trials"] = trials[-1] + 1  # trials keep their numbers (and pairs)
    if len(trials) < config["trials"]:
        config["merged_trials"] = trials  # the trials held, when some were unfinished in a source
    tmp = out.with_name(f".{out.name}.merge-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        _write(tmp, sources, trials, owner, labels, config)
        if out.exists():  # made while the merge ran
            raise UsageError(f"--out {out}: exists; choose a new folder")
        os.replace(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise UsageError(f"--out {out}: cannot write the merged run ({str(exc)[:80]})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"trials": len(trials), "solvers": labels, "shared": shared}


def _write(tmp: Path, sources, trials, owner, labels, config) -> None:
    store = RunStore(tmp)
    tmp.mkdir(parents=True)
    pairs = sources[0]["pairs"]
    store.write_json("pairs.json", pairs[: trials[-1] + 1].tolist())
    store.write_json("problem.json", sources[0]["problem"])
    infos = {}
    for s in sources:
        data = s["solver_info"] if isinstance(s["solver_info"], dict) else {}
        infos.update({k: v for k, v in data.items() if owner.get(k) is s and k not in infos})
    store.write_json("solvers.json", infos)
    envs = {str(s["path"]): s["environment"] for s in sources}
    machines = {json.dumps(e["machine"], sort_keys=True) for e in envs.values() if e.get("machine")}
    env = {**sources[0]["environment"], "sources": envs}
    if len(machines) > 1:
        cpus = sorted({str(e["machine"].get("cpu_model", e["machine"].get("processor", "?")))
                       for e in envs.values() if e.get("machine")})
        env["machine"] = {**sources[0]["environment"].get("machine", {}),
                          "cpu_model": "several machines: " + " / ".join(cpus)}
    store.write_json("environment.json", env)
    order = {label: i for i, label in enumerate(labels)}
    for t in trials:
        rows, checkpoints = [], []
        for s in sources:
            rows += [r for r in s["rows"] if int(r["trial"]) == t and owner.get(r["solver"]) is s]
            checkpoints += [c for c in s["checkpoints"] if int(c["trial"]) == t and owner.get(c["solver"]) is s]
        rows.sort(key=lambda r: (order[r["solver"]], int(r.get("repeat") or 0)))
        add_deltas(rows, config["paper_baselines"])
        store.append_trial(rows, checkpoints)
        for r in rows:
            repeat = int(r.get("repeat") or 0)
            src = owner[r["solver"]]["store"].trajectory_path(t, r["solver"], repeat)
            if src.exists():
                dst = store.trajectory_path(t, r["solver"], repeat)
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)
    store.write_json("config.json", config)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    command = "python -m mintex.merge " + " ".join(sys.argv[1:] if argv is None else argv)
    res = merge([Path(p) for p in args.runs], Path(args.out), command)
    note = f"; {', '.join(res['shared'])} taken from the first run that has it" if res["shared"] else ""
    print(f"mintex.merge: {res['trials']} trials, solvers {', '.join(res['solvers'])}{note} -> {args.out}")
    print(f"report: python -m mintex.report {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, prog="mintex.merge"))
