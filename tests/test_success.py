"""Success at every tolerance (mintex.report.success) on hand-made rows, and its figure and table in the report."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from mintex.physics.residuals import LOSS_NAMES
from mintex.report import build as report
from mintex.report import success

FIELD = {"kind": "static", "base": 1.0, "scale": 5.0,
         "rbf": [{"a0": 0.4, "center": [0.0, 0.0], "Lambda": [[0.5, 0.0], [0.0, 0.5]]}]}
PAIRS = [[[-10.0, -10.0], [10.0, 8.0]], [[-10.0, 8.0], [10.0, -10.0]]]


def row(trial, solver, miss=0.0, excursion=0.0, status="ok", feasible=True, cost=10.0, flown=None, end=0.0,
        start_err=0.0, delta=0.0, repeat=0, skipped=False):
    """One results.jsonl row; ``end`` and ``start_err`` are the own end-point errors in metres
    (stored squared, as L9 and L8)."""
    failed = status != "ok"
    r = {"trial": trial, "solver": solver, "repeat": repeat, "status": status, "message": "", "skipped": skipped,
         "cost": None if failed else cost, "cost_paper": None if failed else cost,
         "replay_cost": None if failed else cost,
         "flown_cost": None if failed else (cost if flown is None else flown),
         "terminal_miss": None if failed else miss, "workspace_excursion": None if failed else excursion,
         "tf": None if failed else 2.7, "feasible": feasible and not failed, "miss_tol": 0.05,
         "delta": None if failed else delta, "delta_paper": None if failed else delta, "delta_paper_vs": None,
         **{k: (None if failed else 1e-6) for k in LOSS_NAMES},
         "costate_source": None, "wall_time_s": 0.1, "cpu_s": None if failed else 0.1, "build_time_s": 0.0,
         "iterations": None, "seed": 0, "solver_seed": None, "preset": "smoke",
         "start": PAIRS[trial][0], "goal": PAIRS[trial][1], "parallel": False}
    if not failed:
        r["L8"], r["L9"] = start_err ** 2, end ** 2
    return r


# Two pairs, two repeats of "a"; "b" fails once and times out once; "c" (a static-only solver on
# this field, say) is skipped everywhere; "d" has a skipped repeat, left out of its denominator.
ROWS = [
    row(0, "a", miss=0.002, excursion=0.0, end=0.0005, cost=10.0, delta=0.0),
    row(0, "a", miss=0.03, excursion=0.2, end=0.02, cost=10.0, flown=10.001, delta=1e-4, repeat=1),
    row(1, "a", miss=0.3, excursion=0.0, feasible=False, end=0.004, cost=12.0, delta=0.2),
    row(1, "a", miss=0.008, excursion=0.0, end=0.008, start_err=0.7, cost=12.0, flown=12.24, delta=0.02, repeat=1),
    row(0, "b", status="failed"), row(1, "b", status="timeout"),
    row(0, "b", miss=None, feasible=False, end=0.0008, repeat=1),
    row(1, "b", miss=0.004, end=0.0008, cost=12.0, repeat=1, delta=0.0),
    row(0, "c", status="failed", skipped=True), row(1, "c", status="failed", skipped=True),
    row(0, "d", miss=0.01, end=0.01, cost=15.0, delta=0.5), row(0, "d", status="failed", skipped=True, repeat=1),
]
SOLVERS = ["a", "b", "c", "d"]


def at(tab, solver, col):
    return tab.set_index("solver").loc[solver, col]


def test_replayed_fractions_count_the_excursion_only_with_the_box():
    box = success.table(ROWS, SOLVERS, box=True)
    free = success.table(ROWS, SOLVERS, box=False)
    # a: errors 0.002, max(0.03, 0.2) = 0.2 (box) or 0.03 (free), 0.3, 0.008
    assert [at(box, "a", f"replayed_{n}") for n in ("1mm", "5mm", "1cm", "5cm", "10cm", "50cm", "1m")] == \
        [0.0, 0.25, 0.5, 0.5, 0.5, 1.0, 1.0]
    assert [at(free, "a", f"replayed_{n}") for n in ("1mm", "5mm", "1cm", "5cm", "10cm", "50cm", "1m")] == \
        [0.0, 0.25, 0.5, 0.75, 0.75, 1.0, 1.0]
    # an infeasible row still counts at a loose enough tolerance (replayed miss 0.3 <= 0.5)
    assert at(box, "a", "n") == 4 and at(box, "a", "skipped") == 0


def test_failures_timeouts_and_nan_count_as_unsolved():
    t = success.table(ROWS, SOLVERS, box=True)
    # b: failed, timeout, no replayed miss (NaN), 0.004 -> one of four at every tolerance from 5 mm
    assert at(t, "b", "n") == 4
    assert at(t, "b", "replayed_1mm") == 0.0 and at(t, "b", "replayed_5mm") == 0.25
    assert at(t, "b", "replayed_1m") == 0.25
    # own end point: the row without a replayed miss has its own end within 1 mm, so it counts there
    assert at(t, "b", "own_1mm") == 0.5 and at(t, "b", "own_1m") == 0.5
    e = success.errors(ROWS, ["b"], True)["b"]
    assert np.isinf(e["replayed"]).sum() == 3 and np.isinf(e["own"]).sum() == 2


def test_skipped_rows_leave_the_denominator():
    t = success.table(ROWS, SOLVERS, box=True)
    assert at(t, "c", "n") == 0 and at(t, "c", "skipped") == 2
    assert all(math.isnan(at(t, "c", c)) for c in t.columns if c.startswith(("replayed_", "own_", "delta_")))
    assert at(t, "d", "n") == 1 and at(t, "d", "skipped") == 1
    assert at(t, "d", "replayed_5mm") == 0.0 and at(t, "d", "replayed_1cm") == 1.0


def test_own_end_point_is_the_larger_of_start_and_goal_errors():
    t = success.table(ROWS, SOLVERS, box=True)
    # a: max(sqrt L8, sqrt L9) = 0.0005, 0.02, 0.004, max(0.008, 0.7) = 0.7
    assert [at(t, "a", f"own_{n}") for n in ("1mm", "5mm", "1cm", "5cm", "10cm", "50cm", "1m")] == \
        [0.25, 0.5, 0.5, 0.75, 0.75, 0.75, 1.0]
    assert success.own_error(row(0, "x", end=0.003, start_err=0.004)) == pytest.approx(0.004)
    assert success.own_error(row(0, "x", status="failed")) == math.inf


def test_accuracy_profile_counts_infeasible_rows_as_unsolved():
    t = success.table(ROWS, SOLVERS, box=True)
    # a: deltas 0, 1e-4, (infeasible), 0.02
    assert [at(t, "a", c) for c in ("delta_1e-06", "delta_1e-04", "delta_1e-02", "delta_1e-01")] == \
        [0.25, 0.5, 0.5, 0.75]
    # own path: the trial's best credited cost is 10 (pair 0) and 12 (pair 1, "b" repeat 1);
    # a's own costs 10, 10, (infeasible), 12 -> own deltas 0, 0, inf, 0 although a's credited ones are not
    e = success.errors(ROWS, ["a"], True)["a"]
    assert e["own_delta"].tolist() == [0.0, 0.0, math.inf, 0.0]
    assert success.fraction(e["own_delta"], [1e-8]).tolist() == [0.75]


def test_box_constraint_is_read_defensively():
    assert success.box_constrained({"workspace": []}) is True
    assert success.box_constrained({"box_constraint": False}) is False
    assert success.box_constrained(object()) is True
    assert "paper's problem" in success.mode_suffix(False) and success.mode_suffix(True) == "(box-constrained)"


def make_run(path, box: bool | None):
    """A run folder written by hand (no trajectories): config, problem, pairs and ROWS."""
    problem = {"workspace": [[-15, 15], [-15, 15]], "speed": 10.0, "lam": 0.0, "field": FIELD,
               "start": PAIRS[0][0], "goal": PAIRS[0][1]}
    if box is not None:
        problem["box_constraint"] = box
    path.mkdir(parents=True)
    config = {"field": "hand-made", "problem": problem, "trials": 2, "seed": 0, "min_separation": 10.0,
              "goal": None, "preset": "smoke", "solvers": SOLVERS, "timeout": 10.0, "created": "now",
              "command": "by hand", "paper_baselines": ["a"]}
    for name, obj in (("config.json", config), ("problem.json", problem), ("pairs.json", PAIRS)):
        (path / name).write_text(json.dumps(obj))
    (path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in ROWS))
    return path


@pytest.mark.parametrize("box", [None, False])
def test_report_writes_the_table_and_figure_and_names_the_problem(tmp_path, box):
    run = make_run(tmp_path / "run", box)
    out = report.make_report(run, tmp_path / "rep", figures=box is False)
    got = pd.read_csv(out / "table_success_vs_tolerance.csv")
    assert list(got["solver"]) == SOLVERS and list(got["n"]) == [4, 4, 0, 1]
    a = got.set_index("solver").loc["a"]
    assert a["replayed_5cm"] == (0.5 if box is None else 0.75)  # the excursion counts only with the box
    tex = (out / "table_success_vs_tolerance.tex").read_text()
    index = (out / "index.md").read_text()
    assert "table_success_vs_tolerance.csv" in index and "table_success_vs_tolerance.tex" in index
    want, other = ("(box-constrained)", "paper's problem") if box is None else \
        ("(no box constraint: the paper's problem)", "(box-constrained)")
    assert want in tex and other not in tex
    assert want in index and other not in index
    if box is False:
        assert all((out / f"fig_success_vs_tolerance.{ext}").is_file() for ext in ("png", "pdf"))
        assert "](fig_success_vs_tolerance.png)" in index
    else:
        assert not (out / "fig_success_vs_tolerance.png").exists()
