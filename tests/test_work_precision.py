"""Accuracy against time: checkpoint scoring (mintex.physics.evaluate.score_checkpoints), the checkpoints of the
PINN and of collocation, and the work-precision curves and time-to-delta table (mintex.report.work_precision)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from mintex.physics.evaluate import evaluate, score_checkpoints
from mintex.problem.trajectory import Checkpoint, CheckpointRecorder, SolverOutput, Trajectory
from mintex.report import work_precision
from mintex.run import solvers
from tests.known_problems import PEAK, UNIFORM

KEYS = ("cost", "flown_cost", "terminal_miss", "feasible")


def line(problem, bend=0.0, n=101) -> Trajectory:
    """A path from start to goal (a lateral sine bulge of ``bend`` m) flown at the problem's speed."""
    s = np.linspace(0.0, 1.0, 8 * n)
    d = problem.xf - problem.x0
    nrm = np.array([-d[1], d[0]]) / np.hypot(*d)
    x = problem.x0 + s[:, None] * d + bend * np.sin(np.pi * s)[:, None] * nrm
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(x, axis=0).T))])
    k = np.linspace(0, s.size - 1, n).astype(int)
    dx = np.gradient(x, axis=0)
    return Trajectory(arc[k] / problem.speed, x[k], np.unwrap(np.arctan2(dx[k, 1], dx[k, 0])))


def test_score_checkpoints_is_evaluate_on_each_answer_and_the_final_one_last():
    a, b = line(UNIFORM, 2.0), line(UNIFORM)
    out = SolverOutput("ok", "", b, info={"cpu_s": 3.0}, checkpoints=[Checkpoint(1.0, a, "early")])
    got = score_checkpoints(UNIFORM, out)
    assert [(g["label"], g["cpu_s"]) for g in got] == [("early", 1.0), ("final", 3.0)]
    for g, traj in zip(got, (a, b)):
        ev = evaluate(UNIFORM, traj)
        assert all(g[k] == getattr(ev, k) for k in KEYS)
    assert got[1]["feasible"] and not got[0]["cost"] == got[1]["cost"]
    failed = SolverOutput("failed", "", b, info={"cpu_s": 2.0})
    assert [g["feasible"] for g in score_checkpoints(UNIFORM, failed)] == [False]  # scored as a final answer
    assert score_checkpoints(UNIFORM, SolverOutput.failed("none")) == []
    back = pickle.loads(pickle.dumps(out))  # how a worker process returns it (mintex.run.isolation)
    assert back.checkpoints[0].label == "early" and np.array_equal(back.checkpoints[0].trajectory.x, a.x)
    assert SolverOutput("ok").checkpoints == []


def test_recorder_skips_unusable_answers_and_keeps_its_time_off_the_clock():
    rec = CheckpointRecorder()
    rec.add("none", lambda: None)
    rec.add("bad", lambda: Trajectory([0.0, 0.0], [[0, 0], [1, 1]], [0.0, 0.0]))
    rec.add("slow", lambda: (sum(i * i for i in range(300_000)), line(UNIFORM))[1])
    rec.add("next", lambda: line(UNIFORM))
    assert [c.label for c in rec.checkpoints] == ["slow", "next"]
    assert rec.checkpoints[1].cpu_s - rec.checkpoints[0].cpu_s < 0.01  # the slow recording is not counted
    off = CheckpointRecorder(False)
    off.add("x", lambda: pytest.fail("a disabled recorder must not call"))
    assert off.checkpoints == []


def test_recorder_reads_the_clock_it_is_given():
    ticks = iter([10.0, 12.0, 12.0, 12.5, 15.0, 15.0, 15.0])  # made; per add: now, before and after making
    rec = CheckpointRecorder(clock=lambda: next(ticks))
    rec.add("a", lambda: line(UNIFORM))
    rec.add("b", lambda: line(UNIFORM))
    assert [c.cpu_s for c in rec.checkpoints] == [2.0, 4.5]  # 15 - 10 less the 0.5 s spent recording "a"
    assert rec.drop_answer(rec.checkpoints[-1].trajectory) == rec.checkpoints and len(rec.checkpoints) == 1


def test_reference_records_its_coarse_starts_and_keeps_the_answer():
    import casadi  # noqa: E402,F401 - a declared dependency: missing fails
    import skfmm  # noqa: E402,F401 - a declared dependency: missing fails
    solvers.discover()
    opts = {"N": 30, "N_fine": 60, "fmm_grid": 101, "bends": [0.3, -0.3], "bound": False}
    on = solvers.get("reference")(PEAK, None, opts).run(PEAK)
    off = solvers.get("reference")(PEAK, None, {**opts, "checkpoints": False}).run(PEAK)
    assert on.status == off.status == "ok" and off.checkpoints == []
    assert np.array_equal(on.trajectory.x, off.trajectory.x)  # recording changes nothing
    assert on.checkpoints and all(c.label.startswith("start ") for c in on.checkpoints)
    assert all(c.trajectory is not on.trajectory for c in on.checkpoints)
    times = [c.cpu_s for c in on.checkpoints]
    assert times == sorted(times) and times[-1] <= on.info["cpu_s"]
    scored = score_checkpoints(PEAK, on)
    costs = [s["cost"] for s in scored]
    assert costs[:-1] == sorted(costs[:-1], reverse=True)  # each checkpoint is the cheapest start so far


def _row(trial, solver, cost, status="ok", feasible=True, cpu=1.0, repeat=0):
    return {"trial": trial, "solver": solver, "repeat": repeat, "status": status, "feasible": feasible,
            "cost": cost, "flown_cost": cost, "cpu_s": cpu}


def _rec(trial, solver, cpu, cost, feasible=True, label=""):
    return {"trial": trial, "solver": solver, "repeat": 0, "label": label, "cpu_s": cpu, "cost": cost,
            "flown_cost": cost * 0.99, "terminal_miss": 0.0, "feasible": feasible}


def hand_made():
    """Trial 0 (best 10, from B) and trial 1 (best 20, from A); A has checkpoints, B none; C fails trial 0
    and never gets within 1e-2 on trial 1."""
    rows = [_row(0, "A", 10.05, cpu=4.0), _row(0, "B", 10.0, cpu=9.0), _row(0, "C", None, "failed", False, None),
            _row(1, "A", 20.0, cpu=6.0), _row(1, "B", 21.0, cpu=3.0), _row(1, "C", 21.0, cpu=1.0)]
    recs = [_rec(0, "A", 1.0, 12.0), _rec(0, "A", 2.0, 10.5), _rec(0, "A", 3.0, 9.0, feasible=False),
            _rec(0, "A", 4.0, 10.05, label="final"),
            _rec(1, "A", 2.0, 19.0, feasible=False), _rec(1, "A", 5.0, 21.0),
            _rec(1, "A", 6.0, 20.0, label="final")]
    return rows, recs


def test_time_to_delta_on_hand_made_records():
    rows, recs = hand_made()
    t = {r["solver"]: r for r in work_precision.time_to_delta(rows, recs, ["A", "B", "C"])}
    # A: trial 0 reaches 0.2 at 1 s, 0.05 at 2 s, 0.005 at 4 s (the cheaper 3 s answer is infeasible);
    #    trial 1 reaches 0.05 at 5 s and 0 at 6 s.
    assert t["A"]["runs"] == 2
    assert (t["A"]["t_0.1_s"], t["A"]["reached_0.1"]) == (3.5, 1.0)  # median of 2 and 5
    assert (t["A"]["t_0.01_s"], t["A"]["reached_0.01"]) == (5.0, 1.0)  # median of 4 and 6
    assert (t["A"]["t_0.001_s"], t["A"]["reached_0.001"]) == (6.0, 0.5)
    # B: its rows are its only points: delta 0 at 9 s, 0.05 at 3 s.
    assert (t["B"]["t_0.1_s"], t["B"]["t_0.01_s"], t["B"]["reached_0.01"]) == (6.0, 9.0, 0.5)
    # C: the failure counts as a run that never gets there.
    assert t["C"]["runs"] == 2 and t["C"]["reached_0.1"] == 0.5 and t["C"]["t_0.1_s"] == 1.0
    assert t["C"]["reached_0.01"] == 0.0 and math.isnan(t["C"]["t_0.01_s"])


def test_curves_follow_each_runs_last_answer(tmp_path):
    rows, recs = hand_made()
    grid, cs = work_precision.curves(rows, recs, ["A", "B", "C"], points=200)
    a = cs["A"]
    assert grid[0] == pytest.approx(1.0) and grid[-1] == pytest.approx(9.0)  # all points, 1 s to 9 s

    def at(t):  # index of the last grid time <= t
        return int(np.searchsorted(grid, t, side="right")) - 1

    assert 2.0 < grid[at(2.9)] < 2.9  # A's answers then: 10.5 (delta 0.05) and trial 1's infeasible 19
    assert a["feasible"][at(2.9)] == 0.5 and a["median"][at(2.9)] == pytest.approx(0.05)
    assert a["feasible"][at(3.5)] == 0.0 and np.isnan(a["median"][at(3.5)])  # both answers infeasible
    assert a["feasible"][at(5.5)] == 1.0  # trial 0's final (delta 0.005) and trial 1's 21 (delta 0.05)
    assert a["median"][at(5.5)] == pytest.approx(0.0275) and a["hi"][at(5.5)] == pytest.approx(0.03875)
    assert np.isnan(a["feasible"][-1])  # past A's last point
    assert cs["C"]["feasible"][0] == 0.5 and np.isnan(cs["C"]["feasible"][1])  # the failure never has an answer
    names = work_precision.figure(rows, recs, ["A", "B", "C"], tmp_path / "fig_work_precision")
    assert names == ["fig_work_precision.png", "fig_work_precision.pdf"]
    assert (tmp_path / "fig_work_precision.png").stat().st_size > 0


def test_pinn_smoke_checkpoints_are_cpu_ordered_and_change_nothing():
    import torch  # noqa: E402,F401 - a declared dependency: missing fails
    solvers.discover()
    small = {"checkpoint_every": 10, "candidate_iters": 8, "refine_iters": 15}
    outs = {on: solvers.get("pinn")(UNIFORM, "smoke", {**small, "checkpoints": on}).run(UNIFORM)
            for on in (False, True)}
    off, on = outs[False], outs[True]
    assert off.checkpoints == [] and len(on.checkpoints) >= 4
    assert all(np.array_equal(getattr(on.trajectory, k), getattr(off.trajectory, k))
               for k in ("t", "x", "psi", "p"))
    times = [c.cpu_s for c in on.checkpoints]
    assert times == sorted(times) and times[-1] <= on.info["cpu_s"]
    scored = score_checkpoints(UNIFORM, on)
    ev = evaluate(UNIFORM, on.trajectory)
    assert scored[-1]["label"] == "final" and all(scored[-1][k] == getattr(ev, k) for k in KEYS)
    assert len(scored) == len(on.checkpoints) + 1


def test_collocation_sweep_records_coarse_meshes_and_keeps_the_answer():
    import casadi  # noqa: E402,F401 - a declared dependency: missing fails
    import skfmm  # noqa: E402,F401 - a declared dependency: missing fails
    solvers.discover()
    opts = {"N": 30, "fmm_grid": 0, "bends": [0.3, -0.3]}
    plain = solvers.get("collocation")(PEAK, None, opts).run(PEAK)
    swept = solvers.get("collocation")(PEAK, None, {**opts, "sweep": [8, 15]}).run(PEAK)
    assert plain.status == swept.status == "ok"
    assert all(np.array_equal(getattr(plain.trajectory, k), getattr(swept.trajectory, k))
               for k in ("t", "x", "psi", "p"))
    labels = [c.label for c in swept.checkpoints]
    assert labels[:2] == ["N=8", "N=15"] and all(lb.startswith("start ") for lb in labels[2:])
    assert all(c.trajectory is not swept.trajectory for c in swept.checkpoints)  # the answer comes last, once
    scored = score_checkpoints(PEAK, swept)
    assert scored[-1]["label"] == "final" and scored[-1]["cost"] == evaluate(PEAK, swept.trajectory).cost
    from mintex.run.options import OptionError
    with pytest.raises(OptionError, match="sweep"):
        solvers.get("collocation").check_options(None, {"N": 30, "sweep": [40]})


def test_report_adds_the_time_to_delta_table_when_the_run_has_checkpoints(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    import pandas as pd

    from mintex.report import build as report

    root = Path(__file__).resolve().parents[1]
    run = tmp_path / "run"
    env = dict(os.environ, MINTEX_SOLVERS="tests.fake_solvers",
               PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "mintex.compare", "--field", "paper-static", "--trials", "2",
                        "--solvers", "fake-line,fake-arc", "--out", str(run), "--no-progress"],
                       cwd=root, env=env, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-3000:]
    plain = report.make_report(run, tmp_path / "plain", figures=False)
    assert not (plain / "table_time_to_delta.csv").exists()
    rows = [json.loads(x) for x in (run / "results.jsonl").read_text().splitlines()]
    line = next(r for r in rows if r["solver"] == "fake-line" and r["trial"] == 0)
    recs = [{**{k: line[k] for k in ("trial", "solver", "cost", "flown_cost", "terminal_miss")}, "repeat": 0,
             "label": "early", "cpu_s": 0.0, "feasible": line["feasible"]},
            {**{k: line[k] for k in ("trial", "solver", "cost", "flown_cost", "terminal_miss", "cpu_s",
                                     "feasible")}, "repeat": 0, "label": "final"}]
    (run / "checkpoints.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    out = report.make_report(run, tmp_path / "rep", figures=False)  # figures: slow panels; see test_curves_...
    got = pd.read_csv(out / "table_time_to_delta.csv")
    want = work_precision.time_to_delta(rows, recs, ["fake-line", "fake-arc"])
    assert list(got["solver"]) == ["fake-line", "fake-arc"] and list(got["runs"]) == [2, 2]
    assert np.allclose(got["reached_0.1"], [w["reached_0.1"] for w in want])
    assert "table_time_to_delta.csv" in (out / "index.md").read_text()


def test_gekko_records_each_cheaper_guess_and_keeps_the_answer(monkeypatch):
    import gekko  # noqa: E402,F401 - a declared dependency: missing fails
    solvers.discover()
    g = solvers.get("shooting-gekko")(PEAK, None, {"guesses": 3, "fallback": 0, "seeds": "uniform"})
    first, better, dearer = line(PEAK, 0.3), line(PEAK, 0.1), line(PEAK, 0.5)
    profile = np.zeros((g.cfg.nodes, 4))
    results = iter([("ok", "converged", first, 5.0, profile), ("ok", "converged", better, 3.0, profile),
                    ("ok", "converged", dearer, 4.0, profile)])
    monkeypatch.setattr(g, "_solve_one", lambda *args, **kwargs: next(results))
    out = g.run(PEAK)
    assert out.status == "ok" and out.trajectory is better
    assert [c.label for c in out.checkpoints] == ["guess 0"] and out.checkpoints[0].trajectory is first
    off = solvers.get("shooting-gekko")(PEAK, None, {"guesses": 1, "fallback": 0, "seeds": "uniform",
                                                      "checkpoints": False})
    monkeypatch.setattr(off, "_solve_one", lambda *args, **kwargs: ("ok", "converged", first, 5.0, profile))
    assert off.run(PEAK).checkpoints == []
