"""Write tests/data/scored/: answers of several solvers on a few fields, with the evaluator's values for them.

    python benchmarks/scored_fixture.py [--out tests/data/scored]            # solve, store, score
    python benchmarks/scored_fixture.py --reference [--out tests/data/scored] # add the tight replay

Each answer is stored as ``<field>-<solver>-<k>.npz`` (t, x, psi and p when the solver gave co-states) and
its evaluation as one record of ``values.json`` (cost, cost_paper, replay_cost, flown_cost, terminal_miss,
workspace_excursion, sample_excursion, tf, feasible, L1-L9).  ``tests/test_scored_fixture.py`` scores the
stored answers again and holds the evaluator to those values: the evaluator may get faster, not different.
Run it only to add answers (its values are the evaluator's as it stood when it was run: the commit is kept).
``--reference`` adds, per answer, the heading replayed knot interval by knot interval (no derivative jump
inside a step) by DOP853 at rtol = atol = 1e-13: the replay's J and miss to about 1e-13, the yardstick that
the evaluator's own replay is held to.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np

from mintex.physics.evaluate import evaluate
from mintex.problem.loader import load_problem
from mintex.problem.pairs import sample_pairs
from mintex.problem.presets import paper_problem
from mintex.run import solvers

ROOT = Path(__file__).resolve().parents[1]
FIELDS = {"paper-static": lambda: paper_problem("paper-static"),
          "paper-time-varying": lambda: paper_problem("paper-time-varying"),
          "radar": lambda: load_problem(ROOT / "examples" / "radar.json")}
SOLVERS = (("collocation", None), ("ponn", None), ("shooting-scipy", None), ("neural-direct", "smoke"))
KEYS = ("cost", "cost_paper", "replay_cost", "flown_cost", "terminal_miss", "workspace_excursion",
        "sample_excursion", "tf", "feasible")


def values(ev) -> dict:
    out = {k: getattr(ev, k) for k in KEYS}
    out.update(ev.residuals)
    return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v)) for k, v in out.items()}


def problem_of(rec: dict):
    return FIELDS[rec["field"]]().with_endpoints(rec["start"], rec["goal"])


def answer_of(out: Path, key: str):
    from mintex.problem.trajectory import Trajectory

    z = np.load(out / f"{key}.npz")
    return Trajectory(z["t"], z["x"], z["psi"], z["p"] if "p" in z.files else None)


def tight_replay(problem, traj) -> tuple[float, float]:
    """(J, miss) of the flown heading, DOP853 at 1e-13 from knot to knot."""
    from scipy.integrate import solve_ivp

    from mintex.physics.evaluate import _monotone, running_cost

    psi = _monotone(traj.t, np.unwrap(traj.psi))

    def rhs(t, y):
        h = psi(t)
        return [problem.speed * np.cos(h), problem.speed * np.sin(h), running_cost(problem, y[0], y[1], t)]

    y = np.array([*problem.start, 0.0])
    for a, b in zip(traj.t[:-1], traj.t[1:]):
        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    return float(y[2]), float(np.hypot(*(y[:2] - problem.xf)))


def add_reference(out: Path) -> int:
    data = json.loads((out / "values.json").read_text())
    for key, rec in data["answers"].items():
        j, miss = tight_replay(problem_of(rec), answer_of(out, key))
        rec["reference"] = {"replay_cost": j, "terminal_miss": miss}
        print(key, j, miss, flush=True)
    (out / "values.json").write_text(json.dumps(data, indent=1) + "\n")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "tests" / "data" / "scored"))
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--reference", action="store_true", help="add the tight replay to values.json")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.reference:
        return add_reference(out)
    out.mkdir(parents=True, exist_ok=True)
    records = {}
    for field, make in FIELDS.items():
        base = make()
        for k, (start, goal) in enumerate(sample_pairs(base.workspace, args.pairs, 7)):
            prob = base.with_endpoints(start, goal)
            for name, preset in SOLVERS:
                cls = solvers.get(name)
                if cls.skip(prob):
                    continue
                o = cls(prob, preset, {}).run(prob)
                if o.trajectory is None:
                    continue
                tr = o.trajectory
                key = f"{field}-{name}-{k}"
                arrays = {"t": tr.t, "x": tr.x, "psi": tr.psi}
                if tr.p is not None:
                    arrays["p"] = tr.p
                np.savez_compressed(out / f"{key}.npz", **arrays)
                records[key] = {"field": field, "start": list(map(float, start)), "goal": list(map(float, goal)),
                                "solver": name, **values(evaluate(prob, tr))}
                print(key, records[key]["cost"], flush=True)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    (out / "values.json").write_text(json.dumps({"commit": commit, "answers": records}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
