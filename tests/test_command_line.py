"""Command-line manners (issue 22): no progress-bar frames in a log, quiet exit on a closed pipe,
skipped rows said to be skipped (and why), one writer per run folder.  Fake solvers: tests/fake_solvers.py."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import tests.fake_solvers  # noqa: E402,F401 - registers the fake solvers in this process
from mintex import compare  # noqa: E402
from mintex.report import tables  # noqa: E402
from mintex.run.cli import EXIT_PIPE, run_main  # noqa: E402
from mintex.run.runstore import LOCK_NAME, RunFolderBusy, RunLock, RunStore  # noqa: E402

SKIP_REASON = "fake-static handles static fields only, not time_varying"  # Solver.skip of fake-static


def env(**extra):
    e = dict(os.environ, MINTEX_SOLVERS="tests.fake_solvers", OMP_NUM_THREADS="1",
             PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    e.update(extra)
    return e


def compare_cmd(*args):
    return [sys.executable, "-m", "mintex.compare", *map(str, args)]


def run_raw(cmd, **kw):
    """subprocess.run with stdout/stderr decoded as they are (text=True would turn \\r into \\n)."""
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=240, **kw)
    p.stdout, p.stderr = p.stdout.decode(errors="replace"), p.stderr.decode(errors="replace")
    return p


@pytest.fixture(scope="module")
def fields(tmp_path_factory):
    d = tmp_path_factory.mktemp("fields")
    (d / "uniform.json").write_text(json.dumps({"kind": "static", "rbf": [], "base": 1.0, "scale": 5.0}))
    (d / "uniform-tv.json").write_text(json.dumps({"kind": "time_varying", "rbf": [], "base": 1.0, "scale": 5.0}))
    return d


def rows_of(path):
    return [json.loads(line) for line in (Path(path) / "results.jsonl").read_text().splitlines()]


# -- progress bars: only on a terminal ---------------------------------------------------------
@pytest.fixture(scope="module")
def tv_run(tmp_path_factory, fields):
    """A small run on a time-varying field, stderr a pipe (as `2> run.log`), no progress option."""
    out = tmp_path_factory.mktemp("runs") / "tv"
    p = run_raw(compare_cmd("--field", fields / "uniform-tv.json", "--trials", 2,
                            "--solvers", "fake-static,fake-line", "--out", out), env=env())
    assert p.returncode == 0, p.stderr[-3000:]
    return out, p


def test_no_progress_frames_when_stderr_is_not_a_terminal(tv_run):
    _, p = tv_run
    assert "\r" not in p.stderr and "solve/s" not in p.stderr and "it/s" not in p.stderr, p.stderr[-2000:]


def test_progress_forces_the_bar(tmp_path, fields):
    p = run_raw(compare_cmd("--field", fields / "uniform.json", "--trials", 1, "--solvers", "fake-line",
                            "--out", tmp_path / "run", "--progress"), env=env())
    assert p.returncode == 0, p.stderr[-3000:]
    assert "\r" in p.stderr and "fake-line 1/1" in p.stderr


def test_progress_options_conflict_and_default_to_the_terminal(tmp_path, capsys, monkeypatch):
    argv = ["--out", str(tmp_path / "run"), "--solvers", "fake-line", "--progress", "--no-progress"]
    assert run_main(compare.main, argv, prog="mintex.compare") == 2
    assert "not allowed with" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
    ap = compare.build_parser()
    assert [ap.parse_args(a).progress for a in ([], ["--progress"], ["--no-progress"])] == [None, True, False]
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal
    assert compare.Progress(3, ["a"], [], None, "run").bar is None
    assert compare.Progress(3, ["a"], [], False, "run").bar is None
    bar = compare.Progress(3, ["a"], [], True, "run")
    bar.update({"solver": "a", "status": "ok", "feasible": True})
    bar.close()
    assert "\r" in sys.stderr.getvalue() and "a 1/1" in sys.stderr.getvalue()


# -- closed pipes: exit quietly --------------------------------------------------------------
def _into_closed_pipe(cmd, stderr_closed=False):
    """Run cmd with stdout (or stderr) a pipe whose reader has already gone."""
    r, w = os.pipe()
    os.close(r)
    try:
        if stderr_closed:
            return subprocess.run(cmd, cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=w, text=True,
                                  timeout=120)
        return subprocess.run(cmd, cwd=ROOT, env=env(), stdout=w, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(w)


@pytest.mark.parametrize("cmd", [["mintex.solve", "--list"], ["mintex.compare", "--help"],
                                 ["mintex.report", "--help"]], ids=" ".join)
def test_closed_stdout_exits_quietly(cmd):
    p = _into_closed_pipe([sys.executable, "-m", *cmd])
    assert p.returncode in (0, EXIT_PIPE) and p.stderr == "", p.stderr[-2000:]


def test_closed_stderr_exits_quietly():
    p = _into_closed_pipe([sys.executable, "-m", "mintex.solve", "--bogus"], stderr_closed=True)
    assert p.returncode == EXIT_PIPE and p.stdout == ""


def test_list_into_head_exits_quietly():
    p = subprocess.run(["bash", "-c", f"set -o pipefail; '{sys.executable}' -m mintex.solve --list | head -c1"],
                       cwd=ROOT, env=env(), capture_output=True, text=True, timeout=120)
    assert p.returncode in (0, EXIT_PIPE) and len(p.stdout) == 1 and p.stderr == "", p.stderr[-2000:]


def test_broken_pipe_of_another_pipe_is_not_hidden():
    """A BrokenPipeError from a pipe other than stdout/stderr is a bug: its traceback stays."""
    code = ("import os, sys\nfrom mintex.run.cli import run_main\n"
            "def main(argv):\n    r, w = os.pipe()\n    os.close(r)\n    os.write(w, b'x')\n"
            "sys.exit(run_main(main))\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env(), capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 1 and "BrokenPipeError" in p.stderr


# -- skipped rows: said to be skipped, and why --------------------------------------------------
def test_summary_says_skipped_and_why(tv_run):
    _, p = tv_run
    lines = {ln.split()[0]: ln for ln in p.stdout.splitlines() if ln.startswith("  ")}
    assert lines["fake-static"].split(None, 1)[1] == f"skipped 2/2: {SKIP_REASON}"
    assert "ok+feasible 2/2" in lines["fake-line"] and "skipped" not in lines["fake-line"]


def test_summary_of_a_partly_skipped_solver(capsys):
    rows = [{"solver": "s", "status": "ok", "feasible": True, "wall_time_s": 1.0, "cpu_s": 1.0, "skipped": False},
            {"solver": "s", "status": "failed", "feasible": False, "wall_time_s": 0.0, "cpu_s": None,
             "skipped": True, "message": "skipped: too far"}]
    compare.print_summary(rows, ["s"], Path("runs/x"))
    line = capsys.readouterr().out.splitlines()[1]
    assert "ok+feasible 1/2" in line and line.endswith("; skipped 1/2: too far")


def test_solver_table_notes_skipped_rows(tv_run, tmp_path):
    run, _ = tv_run
    rows = RunStore(run).rows()
    t = tables.solver_table(rows, ["fake-static", "fake-line"]).set_index("solver")
    assert t.loc["fake-static", "note"] == f"skipped 2/2: {SKIP_REASON}" and t.loc["fake-static", "skipped"] == 2
    assert t.loc["fake-line", "note"] == ""
    from mintex.report import build as report

    out = report.make_report(run, tmp_path / "rep", figures=False)
    assert f"skipped 2/2: {SKIP_REASON}" in (out / "index.md").read_text()
    tex = (out / "table_solvers.tex").read_text()
    assert "Not failures: fake-static skipped 2/2" in tex and "note" not in tex.split(r"\midrule")[0]


# -- one writer per run folder ---------------------------------------------------------------
def _wait_for(cond, timeout=60.0, proc=None):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def _holder_pid(folder) -> str:
    try:
        return (Path(folder) / LOCK_NAME).read_text().strip()
    except OSError:
        return ""


def test_second_writer_is_refused_while_the_first_runs(tmp_path, fields, capsys):
    out = tmp_path / "run"
    args = ["--field", fields / "uniform.json", "--trials", 2, "--solvers", "fake-slow,fake-line", "--out", out,
            "--no-progress"]
    first = subprocess.Popen(compare_cmd(*args), cwd=ROOT, env=env(MINTEX_FAKE_SLEEP="1.0"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(lambda: _holder_pid(out) == str(first.pid) and (out / "config.json").exists(),
                         proc=first), first.communicate()[1][-2000:]
        before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
        argv = [str(a) for a in args] + ["--resume"]
        assert run_main(compare.main, argv, prog="mintex.compare") == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("mintex.compare: error: --out ")
        assert str(out) in err and f"pid {first.pid}" in err
        assert first.poll() is None, "the first run ended before the second was refused"
        now = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
        assert all(now.get(k) == v for k, v in before.items() if k != "pending.jsonl")  # nothing the 2nd wrote
        _, ferr = first.communicate(timeout=120)
        assert first.returncode == 0, ferr[-2000:]
    finally:
        if first.poll() is None:
            first.kill()
    assert len(rows_of(out)) == 4 and not (out / LOCK_NAME).exists()  # a clean end removes the lock file
    assert run_main(compare.main, [str(a) for a in args] + ["--resume"], prog="mintex.compare") == 0


def test_held_lock_refuses_a_new_run_and_writes_nothing(tmp_path, fields, capsys):
    out = tmp_path / "run"
    with RunStore(out).lock() as lock:
        assert _holder_pid(out) == str(os.getpid()) and not os.get_inheritable(lock.fd)  # close-on-exec
        with pytest.raises(RunFolderBusy, match=f"pid {os.getpid()}"):
            RunLock(out).acquire()
        argv = ["--field", str(fields / "uniform.json"), "--trials", "1", "--solvers", "fake-line",
                "--out", str(out)]
        assert run_main(compare.main, argv, prog="mintex.compare") == 2
        assert f"pid {os.getpid()}" in capsys.readouterr().err
        assert [p.name for p in out.iterdir()] == [LOCK_NAME]
    assert list(out.iterdir()) == []


def test_forked_child_neither_keeps_nor_drops_the_lock(tmp_path):
    out = tmp_path / "run"
    lock = RunStore(out).lock()
    try:
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child
            lock.release()  # must not drop the parent's lock
            os._exit(0)
        os.waitpid(pid, 0)
        with pytest.raises(RunFolderBusy):
            RunLock(out).acquire()
        assert _holder_pid(out) == str(os.getpid())
    finally:
        lock.release()
    RunLock(out).acquire().release()


def test_sigkilled_holder_is_taken_over_by_resume(tmp_path, fields):
    """SIGKILL a run mid-trial: the kernel drops its lock (the file stays, with the dead pid), and
    --resume takes the folder over and finishes the run."""
    out = tmp_path / "run"
    args = ["--field", fields / "uniform.json", "--trials", 3, "--solvers", "fake-slow,fake-line", "--out", out,
            "--no-progress"]
    proc = subprocess.Popen(compare_cmd(*args), cwd=ROOT, env=env(MINTEX_FAKE_SLEEP="0.5"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        assert _wait_for(lambda: (out / "pending.jsonl").exists(), proc=proc), proc.communicate()[1][-2000:]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert _holder_pid(out) == str(proc.pid)
    p = subprocess.run(compare_cmd(*args, "--resume"), cwd=ROOT, env=env(MINTEX_FAKE_SLEEP="0.01"),
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    assert len(rows_of(out)) == 6 and not (out / LOCK_NAME).exists()


def test_lock_of_a_holder_whose_forked_child_lives_on_is_released(tmp_path):
    """The holder forks a child that outlives it (as a forked worker would): once the holder is
    SIGKILLed the folder is free, though the child still runs."""
    out = tmp_path / "run"
    # The child tells the holder it runs (after its fork hooks) before the holder names it.
    code = ("import os, sys, time\nfrom mintex.run.runstore import RunStore\n"
            "lock = RunStore(sys.argv[1]).lock()\nr, w = os.pipe()\npid = os.fork()\n"
            "if pid == 0:\n    os.write(w, b'x')\n    time.sleep(120)\n    os._exit(0)\n"
            "os.read(r, 1)\nprint(pid, flush=True)\ntime.sleep(120)\n")
    holder = subprocess.Popen([sys.executable, "-c", code, str(out)], cwd=ROOT, env=env(), stdout=subprocess.PIPE,
                              text=True)
    child = None
    try:
        child = int(holder.stdout.readline())
        with pytest.raises(RunFolderBusy, match=f"pid {holder.pid}"):
            RunLock(out).acquire()
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=30)
        os.kill(child, 0)  # the child still runs
        RunLock(out).acquire().release()
    finally:
        if holder.poll() is None:
            holder.kill()
        if child:
            try:
                os.kill(child, signal.SIGKILL)
            except OSError:
                pass


def test_a_stale_lock_file_is_no_run(tmp_path, fields, monkeypatch):
    """A folder holding only the lock file of a dead writer takes a new run without --resume."""
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_NAME).write_text("999999\n")
    argv = ["--field", str(fields / "uniform.json"), "--trials", "1", "--solvers", "fake-line", "--out", str(out),
            "--no-progress"]
    monkeypatch.setenv("MINTEX_SOLVERS", "tests.fake_solvers")  # for the solver's child process
    assert run_main(compare.main, argv, prog="mintex.compare") == 0
    assert len(rows_of(out)) == 1


# -- the delta box plot: symlog, zero marked --------------------------------------------------
def test_box_delta_is_on_a_symlog_axis_with_the_zero_line(tmp_path, monkeypatch):
    from mintex.report import figures

    made = []

    def keep(fig, stem):
        made.append(fig)
        return ["fig.png", "fig.pdf"]

    monkeypatch.setattr(figures, "save", keep)
    figures.boxplots({"good": [0.0, 0.0, 1e-9], "outlier": [0.0, 1e-6, 5.0], "none": []}, tmp_path / "box",
                     "delta", "t", symlog=1e-10)
    ax = made[0].axes[0]
    assert ax.get_yscale() == "symlog"
    ticks = list(ax.get_yticks())
    assert 0.0 in ticks and max(ticks) >= 5.0 and len(ticks) <= 8
    assert any(list(line.get_ydata()) == [0.0, 0.0] and line.get_linestyle() == "--" for line in ax.get_lines())
    assert ax.get_ylim()[0] < 0.0  # the zero line is off the frame
