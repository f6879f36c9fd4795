"""What scoring costs: the evaluator's CPU per answer, and the harness's own time per row (make bench-evaluate).

    python benchmarks/evaluate_speed.py [--pairs 5] [--trials 10] [--tree OTHER_CHECKOUT] [--out FILE.md]
                                        [--answers DIR]

1. Every registered solver (its cheapest preset: smoke, else fast, else the default; ``reference`` and
   ``shooting-gekko`` with small options) answers ``--pairs`` pairs on paper-static, paper-time-varying and the
   gridded radar map.  Each answer is scored by ``mintex.physics.evaluate.evaluate`` three times; the least
   CPU time counts.  Printed: median and p90 per field and solver.  With ``--tree``, the same answers are
   scored by that checkout's evaluator too (e.g. a worktree of an older commit), in a child process.
2. ``python -m mintex.compare --solvers collocation,ponn --workers 1`` on 2 and on ``--trials`` pairs per paper
   field: the harness's time beyond the solves, the builds and the rows' scoring (part 1's medians for that
   field and solver); its slope between the two runs is the overhead per row, its intercept the start-up.

3. With ``--benchmark-trials N`` (and ``--tree``): ``make benchmark``'s runs (``--preset fast``, its solvers, the
   paper's formulation, both paper fields) on N pairs, ``--workers 1``, in this tree and in the other: the CPU of
   the whole run (the runner and every solver process), the solvers' own (the rows' ``cpu_s``) and the rest
   (scoring, start-up, builds).

CPU seconds are load-independent enough to compare; wall times are not (the load is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"reference": {"N": 40, "N_fine": 80, "fmm_grid": 201, "polish": 1},
         "shooting-gekko": {"guesses": 2, "fallback": 0, "per_guess_time": 60}}
FIELDS = ("paper-static", "paper-time-varying", "radar")

TIMER = r'''
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from mintex.physics.evaluate import evaluate
from mintex.problem.loader import load_problem
from mintex.problem.presets import paper_problem
from mintex.problem.trajectory import Trajectory
jobs = json.load(open(sys.argv[2]))
out = {}
for key, job in jobs.items():
    f = job["field"]
    base = load_problem(job["radar"]) if f == "radar" else paper_problem(f)
    prob = base.with_endpoints(job["start"], job["goal"])
    z = np.load(job["npz"])
    tr = Trajectory(z["t"], z["x"], z["psi"], z["p"] if "p" in z.files else None)
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        ev = evaluate(prob, tr)
        best = min(best, time.process_time() - t0)
    out[key] = {"cpu_s": best, "cost": ev.cost, "replay_cost": ev.replay_cost, "miss": ev.terminal_miss}
json.dump(out, open(sys.argv[3], "w"))
'''


def problem(field: str):
    from mintex.problem.loader import load_problem
    from mintex.problem.presets import paper_problem

    return load_problem(ROOT / "examples" / "radar.json") if field == "radar" else paper_problem(field)


def answers(pairs: int, work: Path) -> dict:
    """Solve and store every solver's answers; returns the timing jobs."""
    from mintex.problem.pairs import sample_pairs
    from mintex.run import solvers

    jobs = {}
    for e in solvers.entries():
        if e.module.startswith("tests.") or not e.available:
            continue
        cls = e.cls
        preset = next((p for p in ("smoke", "fast") if p in cls.presets), None)
        for field in FIELDS:
            base = problem(field)
            built = None
            drawn = sample_pairs(base.workspace, pairs + 1, 11)
            if cls.conditioned:  # one goal for all its pairs: it trains once per goal
                drawn = [(s, drawn[0][1]) for s, _ in drawn[1:]]
            for k, (s, g) in enumerate(drawn[:pairs]):
                prob = base.with_endpoints(s, g)
                if cls.skip(prob):
                    break
                try:
                    built = built or cls(prob, preset, SMALL.get(e.name, {}))  # built once per field
                    out = built.run(prob)
                except Exception as exc:  # noqa: BLE001 - a solver that cannot build here is left out
                    print(f"  {e.name} on {field}: not measured ({type(exc).__name__})", flush=True)
                    break
                if out.trajectory is None or out.trajectory.check() is not None:
                    continue
                tr = out.trajectory
                npz = work / f"{e.name}-{field}-{k}.npz"
                arrays = {"t": tr.t, "x": tr.x, "psi": tr.psi, **({"p": tr.p} if tr.p is not None else {})}
                np.savez(npz, **arrays)
                jobs[f"{e.name}|{field}|{k}"] = {"field": field, "start": list(map(float, s)),
                                                 "goal": list(map(float, g)), "npz": str(npz),
                                                 "radar": str(ROOT / "examples" / "radar.json"),
                                                 "samples": int(tr.t.size)}
            print(f"  {e.name} on {field}: {sum(1 for j in jobs if j.startswith(e.name + '|' + field))} answers",
                  flush=True)
    return jobs


def timed(tree: Path, jobs: dict, work: Path, tag: str) -> dict:
    (work / "jobs.json").write_text(json.dumps(jobs))
    (work / "timer.py").write_text(TIMER)
    res = work / f"timed-{tag}.json"
    subprocess.run([sys.executable, str(work / "timer.py"), str(tree), str(work / "jobs.json"), str(res)],
                   check=True, env={**os.environ, "PYTHONPATH": str(tree)})
    return json.loads(res.read_text())


def table(jobs: dict, times: dict[str, dict]) -> tuple[list[str], dict]:
    groups: dict[tuple, list] = {}
    for key in jobs:
        name, field, _ = key.split("|")
        groups.setdefault((field, name), []).append(key)
    tags = list(times)
    head = " | ".join(f"evaluate CPU ms ({t}) median / p90" for t in tags)
    lines = [f"| field | solver | answers | samples | {head} |", "|---|---|---|---|" + "---|" * len(tags)]
    medians = {}
    for (field, name), keys in sorted(groups.items()):
        cells = []
        for t in tags:
            ms = np.array([times[t][k]["cpu_s"] for k in keys]) * 1e3
            cells.append(f"{np.median(ms):.1f} / {np.percentile(ms, 90):.1f}")
            if t == tags[0]:
                medians[field, name] = float(np.median(ms)) / 1e3
        samples = int(np.median([jobs[k]["samples"] for k in keys]))
        lines.append(f"| {field} | {name} | {len(keys)} | {samples} | " + " | ".join(cells) + " |")
    return lines, medians


def _compare(field: str, trials: int, out: Path) -> tuple[float, float, int, float]:
    """(run wall, solves' wall + builds, rows, scoring by part 1's medians) of one compare run."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mintex.compare", "--field", field, "--trials", str(trials),
                    "--solvers", "collocation,ponn", "--workers", "1", "--no-progress", "--out", str(out)],
                   check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    solves = sum(r["wall_time_s"] or 0.0 for r in rows) + sum({r["solver"]: r["build_time_s"] or 0.0
                                                                for r in rows}.values())
    return wall, solves, len(rows), sum(MEDIANS.get((field, r["solver"]), 0.0) for r in rows)


MEDIANS: dict = {}


def share(jobs: dict, times: dict[str, dict], pairs: int = 50) -> list[str]:
    """make benchmark's scoring of final answers, from the medians: its solvers x ``pairs`` per paper field."""
    skip = set(BENCH_EXCLUDE.split(","))
    out = []
    for tag, timing in times.items():
        total = 0.0
        for field in ("paper-static", "paper-time-varying"):
            names = {k.split("|")[0] for k in jobs if k.split("|")[1] == field} - skip
            for name in names:
                keys = [k for k in jobs if k.startswith(f"{name}|{field}|")]
                total += pairs * float(np.median([timing[k]["cpu_s"] for k in keys]))
        out.append(f"make benchmark's scoring of its final answers ({pairs} pairs per paper field, its solvers, "
                   f"by the medians above; checkpoints not counted), {tag}: {total:.0f} CPU s")
    return out


def overhead(trials: int, medians: dict, work: Path) -> list[str]:
    """The harness's time per row beyond solving and scoring: the slope between a 2-trial and a
    ``trials``-trial run (start-up, imports and the solver processes' launch are the intercept)."""
    MEDIANS.update(medians)
    lines = ["| field | rows | run wall s | solves + builds wall s | scoring s (part 1) | start-up s | "
             "overhead per row ms |", "|---|---|---|---|---|---|---|"]
    for field in ("paper-static", "paper-time-varying"):
        w1, s1, n1, e1 = _compare(field, 2, work / f"small-{field}")
        w2, s2, n2, e2 = _compare(field, trials, work / f"run-{field}")
        per_row = ((w2 - s2 - e2) - (w1 - s1 - e1)) / (n2 - n1)
        start = (w1 - s1 - e1) - per_row * n1
        ms = per_row * 1e3
        lines.append(f"| {field} | {n2} | {w2:.1f} | {s2:.1f} | {e2:.2f} | {start:.1f} | {ms:.0f} |")
    lines.append("(Overhead per row includes scoring the solvers' checkpoints: collocation and ponn record one "
                 "per start.)")
    return lines


BENCH_EXCLUDE = "pinn-x0,nn-x0,neural-direct,pinn-shooting"  # as the Makefile's benchmark


def benchmark_cpu(tree: Path, trials: int, work: Path) -> dict:
    """{field: (run CPU s, the rows' solver CPU s, rows)} of make benchmark's runs on ``trials`` pairs."""
    import resource

    out = {}
    for field in ("paper-static", "paper-time-varying"):
        folder = work / f"bench-{tree.name}-{field}"
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, "-m", "mintex.compare", "--field", field, "--preset", "fast", "--exclude",
                        BENCH_EXCLUDE, "--box-constraint", "false", "--trials", str(trials), "--workers", "1",
                        "--timeout", "300", "--no-progress", "--out", str(folder)],
                       check=True, cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                       stdout=subprocess.DEVNULL)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        rows = [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()]
        out[field] = (cpu, sum(r.get("cpu_s") or 0.0 for r in rows), len(rows))
    return out


def benchmark_lines(trials: int, trees: dict[str, Path], work: Path) -> list[str]:
    lines = [f"make benchmark's runs on {trials} pairs per field (--workers 1):", "",
             "| tree | field | rows | run CPU s | solvers' CPU s | the rest s |", "|---|---|---|---|---|---|"]
    for tag, tree in trees.items():
        for field, (cpu, solvers, n) in benchmark_cpu(tree, trials, work).items():
            lines.append(f"| {tag} | {field} | {n} | {cpu:.1f} | {solvers:.1f} | {cpu - solvers:.1f} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--tree", default=None, help="another checkout whose evaluator scores the same answers")
    ap.add_argument("--out", default=None, help="also write the tables to this markdown file")
    ap.add_argument("--answers", default=None, help="keep the answers in this folder, and reuse them when there")
    ap.add_argument("--benchmark-trials", type=int, default=0, help="part 3 on this many pairs (with --tree)")
    ap.add_argument("--skip-overhead", action="store_true", help="leave out part 2")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        kept = Path(args.answers) if args.answers else None
        if kept is not None and (kept / "answers.json").is_file():
            jobs = json.loads((kept / "answers.json").read_text())
            print(f"reusing {len(jobs)} answers from {kept}", flush=True)
        else:
            print(f"solving ({os.cpu_count()} cores, load {load:.1f}) ...", flush=True)
            if kept is not None:
                kept.mkdir(parents=True, exist_ok=True)
            jobs = answers(args.pairs, kept or work)
            if kept is not None:
                (kept / "answers.json").write_text(json.dumps(jobs))
        times = {"this tree": timed(ROOT, jobs, work, "this")}
        if args.tree:
            times[Path(args.tree).name] = timed(Path(args.tree).resolve(), jobs, work, "other")
        lines, medians = table(jobs, times)
        lines += ["", *share(jobs, times)]
        if not args.skip_overhead:
            lines += ["", *overhead(args.trials, medians, work)]
        if args.benchmark_trials and args.tree:
            trees = {"this tree": ROOT, Path(args.tree).name: Path(args.tree).resolve()}
            lines += ["", *benchmark_lines(args.benchmark_trials, trees, work)]
    end = os.getloadavg()[0]
    lines.append(f"\n{os.cpu_count()} cores; load average {load:.1f} at the start, {end:.1f} at the end.")
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
