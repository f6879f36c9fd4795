"""Merging runs of the same pairs (mintex.merge): the merged folder equals one run of every solver,
deltas are computed over all of them, and mismatched or unfinished sources are refused with one line."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import tests.fake_solvers  # noqa: E402,F401 - registers the fake solvers in this process
from mintex import merge  # noqa: E402
from mintex.report import build as report  # noqa: E402
from mintex.run.cli import run_main  # noqa: E402
from mintex.run.runstore import RunStore  # noqa: E402
from tests.test_compare import comparable, rows_of, run_compare  # noqa: E402

WHOLE = "fake-line,fake-arc,fake-checkpoints"


def args(uniform, solvers, trials=3, seed=1):
    base = ["--paper-baseline", "fake-line"] if "fake-line" in solvers else []
    return ["--field", uniform / "uniform.json", "--trials", trials, "--solvers", solvers, "--seed", seed, *base]


@pytest.fixture(scope="module")
def uniform(tmp_path_factory):
    d = tmp_path_factory.mktemp("fields")
    (d / "uniform.json").write_text(json.dumps({"kind": "static", "rbf": [], "base": 1.0, "scale": 5.0}))
    return d


@pytest.fixture(scope="module")
def runs(tmp_path_factory, uniform):
    d = tmp_path_factory.mktemp("runs")
    run_compare(*args(uniform, WHOLE), "--out", d / "whole")
    run_compare(*args(uniform, "fake-arc"), "--out", d / "a")  # alone, the arc is its run's best
    run_compare(*args(uniform, "fake-line", trials=2), "--out", d / "b")
    run_compare(*args(uniform, "fake-line,fake-checkpoints"), "--out", d / "c")
    return d


def untimed(recs):
    return [{k: v for k, v in c.items() if k != "cpu_s"} for c in recs]


def test_merged_run_equals_one_run_of_every_solver(runs, tmp_path, capsys):
    out = tmp_path / "merged"
    assert run_main(merge.main, [str(runs / "a"), str(runs / "c"), "--out", str(out)], prog="mintex.merge") == 0
    assert "3 trials" in capsys.readouterr().out
    merged, whole = rows_of(out), rows_of(runs / "whole")
    assert all(r["delta"] == 0.0 for r in rows_of(runs / "a"))
    assert all(r["delta"] > 0.01 for r in merged if r["solver"] == "fake-arc")
    assert comparable(merged) == comparable(whole)  # deltas recomputed over every solver merged
    assert untimed(RunStore(out).checkpoints()) == untimed(RunStore(runs / "whole").checkpoints())
    assert RunStore(out).load_trajectory(2, "fake-checkpoints") is not None
    config = json.loads((out / "config.json").read_text())
    assert config["solvers"] == ["fake-arc", "fake-line", "fake-checkpoints"] and config["trials"] == 3
    assert [m["solvers"] for m in config["merged_from"]] == [["fake-arc"], ["fake-line", "fake-checkpoints"]]
    assert config["paper_baselines"] == ["fake-line"]
    assert sorted(json.loads((out / "solvers.json").read_text())) == sorted(config["solvers"])
    assert set(json.loads((out / "environment.json").read_text())["sources"]) == {str(runs / "a"), str(runs / "c")}
    assert (report.make_report(out, tmp_path / "report", figures=False) / "index.md").exists()


def test_shared_label_is_taken_from_the_first_run_and_only_common_trials_are_kept(runs, tmp_path, capsys):
    out = tmp_path / "merged"
    assert run_main(merge.main, [str(runs / "b"), str(runs / "c"), "--out", str(out)], prog="mintex.merge") == 0
    assert "fake-line taken from the first run" in capsys.readouterr().out
    rows = rows_of(out)
    assert sorted({r["trial"] for r in rows}) == [0, 1]  # b has two trials
    assert json.loads((out / "config.json").read_text())["merged_from"][0]["solvers"] == ["fake-line"]
    whole = [r for r in rows_of(runs / "whole") if r["trial"] < 2 and r["solver"] != "fake-arc"]
    assert comparable(rows) == comparable(whole)
    assert len(RunStore(out).pairs()) == 2


def _refused(argv, capsys, fragment):
    assert run_main(merge.main, argv, prog="mintex.merge") == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("mintex.merge: error:") and fragment in err, err


def test_mismatched_sources_are_refused_and_nothing_is_written(runs, tmp_path, uniform, capsys):
    out = tmp_path / "merged"
    other = tmp_path / "seed2"
    run_compare(*args(uniform, "fake-line", seed=2), "--out", other)
    _refused([str(runs / "a"), str(other), "--out", str(out)], capsys, "pairs.json")
    tv = tmp_path / "tv"
    (tmp_path / "tv.json").write_text(json.dumps({"kind": "static", "rbf": [], "base": 2.0, "scale": 5.0}))
    run_compare("--field", tmp_path / "tv.json", "--trials", 3, "--solvers", "fake-line", "--seed", 1,
                "--out", tv)
    _refused([str(runs / "a"), str(tv), "--out", str(out)], capsys, "problem.json")
    edited = tmp_path / "edited"
    shutil.copytree(runs / "b", edited)
    config = json.loads((edited / "config.json").read_text())
    config["options"]["fake-line"] = {"k": 1}
    (edited / "config.json").write_text(json.dumps(config))
    _refused([str(runs / "c"), str(edited), "--out", str(out)], capsys, "solver fake-line has other options")
    _refused([str(runs / "a"), "--out", str(out)], capsys, "two or more")
    _refused([str(runs / "a"), str(tmp_path), "--out", str(out)], capsys, "not a run folder")
    _refused([str(runs / "a"), str(runs / "c"), "--out", str(runs / "a")], capsys, "exists")
    assert not out.exists() and not list(tmp_path.glob(".merged*"))
    unfinished = tmp_path / "unfinished"
    shutil.copytree(runs / "b", unfinished)
    (unfinished / "results.jsonl").write_text("")
    _refused([str(runs / "a"), str(unfinished), "--out", str(out)], capsys, "no trial is finished")
    assert not out.exists()


def test_timeouts_stay_per_label_and_older_runs_merge(runs, tmp_path, uniform):
    slow = tmp_path / "slow"
    run_compare(*args(uniform, "fake-arc"), "--timeout", 50, "--out", slow)
    old = tmp_path / "old"
    shutil.copytree(runs / "c", old)
    config = json.loads((old / "config.json").read_text())
    for key in ("solver_repeats", "solver_classes", "seeding"):  # a run written before these keys
        config.pop(key)
    (old / "config.json").write_text(json.dumps(config))
    out = tmp_path / "merged"
    assert run_main(merge.main, [str(slow), str(old), "--out", str(out)], prog="mintex.merge") == 0
    config = json.loads((out / "config.json").read_text())
    assert config["solver_timeouts"] == {"fake-arc": 50.0, "fake-line": 120.0, "fake-checkpoints": 120.0}
    assert config["solver_repeats"] == {"fake-arc": 1, "fake-line": 1, "fake-checkpoints": 1}
    index = (report.make_report(out, tmp_path / "report", figures=False) / "index.md").read_text()
    assert "fake-arc 50 s, fake-line 120 s" in index


def test_broken_or_ambiguous_sources_are_refused_in_one_line(runs, tmp_path, uniform, capsys):
    out = tmp_path / "merged"
    _refused([str(runs / "a"), str(runs / "a"), "--out", str(out)], capsys, "given twice")
    _refused([str(runs / "a"), str(runs / "c"), "--out", str(tmp_path / "no" / "such")], capsys, "does not exist")
    other = tmp_path / "other-baseline"
    run_compare(*args(uniform, "fake-checkpoints,fake-line")[:-2], "--paper-baseline", "fake-checkpoints",
                "--out", other)
    _refused([str(runs / "c"), str(other), "--out", str(out)], capsys, "different --paper-baseline")
    for name, text in (("environment.json", "{cut"), ("solvers.json", "[1"), ("config.json", '{"solvers": "x"}')):
        broken = tmp_path / f"broken-{name}"
        shutil.copytree(runs / "a", broken)
        (broken / name).write_text(text)
        _refused([str(broken), str(runs / "c"), "--out", str(out)], capsys, str(broken))
    assert not out.exists()
