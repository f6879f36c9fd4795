"""A resumed run that cannot mix: every identity key refuses --resume, other code refuses unless allowed (and is
then reported), a run's pairs never shrink, finished solves are never run again, and merge pools only rows
scored by one evaluator with no row twice (mintex/compare.py, mintex/run/provenance.py, mintex/merge.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import tests.fake_solvers  # noqa: F401 - registers the fake solvers in this process
from mintex import compare, merge
from mintex.report import build as report
from mintex.run import provenance
from mintex.run.cli import UsageError, run_main
from mintex.run.runstore import RunStore

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def field(tmp_path):
    path = tmp_path / "uniform.json"
    path.write_text(json.dumps({"kind": "static", "rbf": [], "base": 1.0, "scale": 5.0}))
    return path


def base_args(field, out, trials=2, solvers="fake-line"):
    return ["--field", str(field), "--trials", str(trials), "--solvers", solvers, "--out", str(out),
            "--no-progress"]


def rows_of(out):
    return [json.loads(x) for x in (Path(out) / "results.jsonl").read_text().splitlines()]


@pytest.fixture
def finished(field, tmp_path, monkeypatch):
    monkeypatch.setenv("MINTEX_SOLVERS", "tests.fake_solvers")
    out = tmp_path / "run"
    assert run_main(compare.main, base_args(field, out), prog="mintex.compare") == 0
    return out


CHANGED = {"problem": lambda v: {**v, "speed": v["speed"] * 2}, "seed": lambda v: v + 1,
           "min_separation": lambda v: v + 1.0, "goal": lambda v: [1.0, 2.0],
           "solvers": lambda v: v + ["fake-arc"],
           "solver_presets": lambda v: {**v, "x": "y"}, "options": lambda v: {**v, "fake-line": {"a": 1}},
           "timeout": lambda v: v + 1, "build_timeout": lambda v: 7.0, "paper_baselines": lambda v: ["fake-arc"],
           "repeats": lambda v: v + 1, "seeding": lambda v: {**v, "fake-line": "per-solve"},
           "pairs": lambda v: {"source": "pairs.json", "values": [[[-10.0, 0.0], [10.0, 0.0]]]}}


@pytest.mark.parametrize("key", compare.IDENTITY_KEYS)
def test_every_identity_key_refuses_resume(key, finished, field):
    assert set(CHANGED) == set(compare.IDENTITY_KEYS)  # a new key needs its case here
    args = compare.build_parser().parse_args([*base_args(field, finished), "--resume"])
    r = compare.resolve(args)
    config, code = r["config"], r["code"]
    compare.check_resume(RunStore(finished), config, True, code)  # unchanged: resumes
    config[key] = CHANGED[key](config[key])
    with pytest.raises(UsageError, match=f"{key} differs"):
        compare.check_resume(RunStore(finished), config, True, code)


def test_resume_under_other_code_refuses_unless_allowed(finished, field, monkeypatch, capsys, tmp_path):
    before = (finished / "results.jsonl").read_text()
    real = provenance.source_hash
    monkeypatch.setattr(provenance, "source_hash", lambda parts=(): "0" * 64 if not parts else real(parts))
    more = base_args(field, finished, trials=3)
    assert run_main(compare.main, [*more, "--resume"], prog="mintex.compare") == 2
    err = capsys.readouterr().err
    assert "the code differs" in err and "source differs" in err and "--resume-any-code" in err
    assert (finished / "results.jsonl").read_text() == before
    assert run_main(compare.main, [*more, "--resume", "--resume-any-code"], prog="mintex.compare") == 0
    config = json.loads((finished / "config.json").read_text())
    assert [s["session"] for s in config["sessions"]] == [0, 1]
    assert config["command"] == config["sessions"][0]["command"]  # the run's creation stays its first session's
    assert "--resume" in config["sessions"][1]["command"]
    assert sorted(r["session"] for r in rows_of(finished)) == [0, 0, 1]  # the new trial's row is session 1's
    out = tmp_path / "rep"
    assert report.main([str(finished), "--out", str(out), "--no-figures"]) == 0
    index = (out / "index.md").read_text()
    assert "**different code**" in index and "0: 2 rows" in index and "1: 1 rows" in index


def test_a_run_made_before_code_was_recorded_needs_resume_any_code(finished, field, capsys):
    path = finished / "config.json"
    config = json.loads(path.read_text())
    config.pop("sessions")
    path.write_text(json.dumps(config))
    assert run_main(compare.main, [*base_args(field, finished), "--resume"], prog="mintex.compare") == 2
    assert "records no code identity" in capsys.readouterr().err
    assert run_main(compare.main, [*base_args(field, finished), "--resume", "--resume-any-code"],
                    prog="mintex.compare") == 0


def test_a_resume_never_shrinks_the_pairs(finished, field, capsys):
    pairs = (finished / "pairs.json").read_text()
    assert run_main(compare.main, [*base_args(field, finished, trials=1), "--resume"], prog="mintex.compare") == 2
    assert "never shrink" in capsys.readouterr().err
    assert (finished / "pairs.json").read_text() == pairs and len(rows_of(finished)) == 2
    assert run_main(compare.main, [*base_args(field, finished, trials=3), "--resume"], prog="mintex.compare") == 0
    assert len(rows_of(finished)) == 3 and json.loads((finished / "config.json").read_text())["trials"] == 3


def test_sigkill_and_resume_never_solve_a_finished_pair_again(field, tmp_path):
    markers = tmp_path / "markers"
    markers.mkdir()
    env = dict(os.environ, MINTEX_SOLVERS="tests.fake_solvers", MINTEX_FAKE_MARKERS=str(markers),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "mintex.compare", *base_args(field, out, trials=6, solvers="fake-counted")]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 180
    while time.time() < deadline and len(list(markers.iterdir())) < 3 and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = {tuple(r["start"]) for r in rows_of(out)} if (out / "results.jsonl").exists() else set()
    solved_before = sorted(m.name for m in markers.iterdir())
    p = subprocess.run([*cmd, "--resume"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = rows_of(out)
    assert len(rows) == 6
    counts: dict[str, int] = {}
    for m in markers.iterdir():
        key = "_".join(m.name.split("_")[:2])
        counts[key] = counts.get(key, 0) + 1
    assert len(counts) == 6  # every pair solved
    for start in done:  # a pair finished before the kill was not solved again
        assert counts[f"{start[0]:.9g}_{start[1]:.9g}"] == 1, start
    # and every other pair at most twice (once if the kill found it unstarted)
    assert all(n <= 2 for n in counts.values()) and len(solved_before) >= 3


# ------------------------------------------------------------------ merge
def test_merge_refuses_rows_scored_by_other_evaluator_code(finished, field, tmp_path, monkeypatch, capsys):
    other = tmp_path / "other"
    assert run_main(compare.main, base_args(field, other, solvers="fake-arc"), prog="mintex.compare") == 0
    ab = [str(finished), str(other), "--out", str(tmp_path / "ab")]
    assert run_main(merge.main, ab, prog="mintex.merge") == 0
    path = other / "config.json"
    config = json.loads(path.read_text())
    config["sessions"][0]["code"]["scoring_hash"] = "f" * 64
    path.write_text(json.dumps(config))
    assert run_main(merge.main, [str(finished), str(other), "--out", str(tmp_path / "ab2")],
                    prog="mintex.merge") == 2
    assert "different evaluator code" in capsys.readouterr().err and not (tmp_path / "ab2").exists()


def test_merge_refuses_a_row_given_twice(finished, field, tmp_path, capsys):
    other = tmp_path / "other"
    assert run_main(compare.main, base_args(field, other, solvers="fake-arc"), prog="mintex.compare") == 0
    rows = (other / "results.jsonl").read_text().splitlines()
    (other / "results.jsonl").write_text("\n".join([*rows, rows[0]]) + "\n")
    ab = [str(finished), str(other), "--out", str(tmp_path / "ab")]
    assert run_main(merge.main, ab, prog="mintex.merge") == 2
    assert "appears more than once" in capsys.readouterr().err


def test_rows_so_far_reads_a_run_in_progress_without_touching_it(tmp_path):
    """Finished trials from results.jsonl, the open trials' solves from pending.jsonl (a finished trial's row
    wins, a cut last line is skipped) and the files left as they were (the benchmarks read running runs)."""
    store = RunStore(tmp_path)
    done = {"trial": 0, "solver": "a", "repeat": 0, "cost": 1.0}
    store.results_path.write_text(json.dumps(done) + "\n")
    pending = [{**done, "cost": 9.0}, {"trial": 1, "solver": "a", "cost": 2.0}, {"trial": 1, "solver": "a",
                                                                                  "repeat": 1, "cost": 3.0}]
    text = "".join(json.dumps(r) + "\n" for r in pending) + '{"trial": 2, "sol'
    store.pending_path.write_text(text)
    rows = store.rows_so_far()
    assert [(r["trial"], r.get("repeat", 0), r["cost"]) for r in rows] == [(0, 0, 1.0), (1, 0, 2.0), (1, 1, 3.0)]
    assert store.pending_path.read_text() == text
