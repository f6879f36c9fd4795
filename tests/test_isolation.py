"""Killable solver processes: a solver child (and its grandchildren) dies with its parent, and
its private temporary folder is removed however it ends.  Fake solvers: tests/fake_solvers.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import tests.fake_solvers  # noqa: E402,F401 - registers the fake solvers in this process
from mintex.problem.presets import paper_problem  # noqa: E402
from mintex.run.isolation import SolverWorker  # noqa: E402

pytestmark = pytest.mark.skipif(os.name != "posix", reason="process groups are POSIX")

# A runner-like parent: starts a SolverWorker (from the main thread or from another thread)
# whose solver hangs mid-solve with a grandchild process and a tempfile folder.
PARENT = r"""
import sys, threading
sys.path.insert(0, sys.argv[1])
from mintex.run.isolation import SolverWorker
from mintex.problem.presets import paper_problem

problem = paper_problem("paper-static")

def run():
    w = SolverWorker("fake-spawn", problem, None, {"record": sys.argv[2]})
    assert w.start(), w.build_error
    w.solve(problem, timeout=600)

if sys.argv[3] == "thread":
    threading.Thread(target=run).start()
else:
    run()
"""


def env(tmp: Path) -> dict:
    return {**os.environ, "MINTEX_SOLVERS": "tests.fake_solvers", "TMPDIR": str(tmp),
            "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), "OMP_NUM_THREADS": "1"}


def gone(pid: int) -> bool:
    """No such process, or only its zombie (an orphan's zombie may wait for a non-reaping init)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True
    except OSError:
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass
    return False


def wait_for(cond, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def read_record(path: Path, proc, timeout: float = 120.0) -> dict:
    assert wait_for(lambda: path.exists() or proc.poll() is not None, timeout), "solver never started"
    assert path.exists(), f"parent exited early: {proc.stderr.read().decode()[-2000:]}"
    return json.loads(path.read_text())


def kill_leftovers(info: dict) -> None:
    for pid in (info.get("pid"), info.get("grandchild")):
        if pid and not gone(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


@pytest.mark.parametrize("mode", ["main", "thread"], ids=["prctl", "getppid-watcher"])
def test_child_and_grandchild_die_with_sigkilled_parent(tmp_path, mode):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    record = tmp_path / "record.json"
    proc = subprocess.Popen([sys.executable, "-c", PARENT, str(ROOT), str(record), mode], cwd=ROOT,
                            env=env(tmp), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    info: dict = {}
    try:
        info = read_record(record, proc)
        assert Path(info["tmp"]).is_relative_to(tmp) and Path(info["tmp"]).exists()
        assert not gone(info["pid"]) and not gone(info["grandchild"])
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        assert wait_for(lambda: gone(info["pid"]), 5.0), "solver child outlived its parent"
        assert wait_for(lambda: gone(info["grandchild"]), 5.0), "grandchild outlived the solver child"
        assert wait_for(lambda: not any(tmp.iterdir()), 5.0), list(tmp.iterdir())
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        kill_leftovers(info)


def test_timeout_row_leaves_no_temp_folder(tmp_path):
    """A solve killed at --timeout (Gekko-like: tempfile folder + grandchild) leaves nothing in TMPDIR."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    field = tmp_path / "uniform.json"
    field.write_text(json.dumps({"kind": "static", "rbf": [], "base": 1.0, "scale": 5.0}))
    record, out = tmp_path / "record.json", tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "mintex.compare", "--no-progress", "--field", str(field),
                        "--trials", "1", "--solvers", "fake-spawn", "--option", f"fake-spawn.record={record}",
                        "--timeout", "2", "--out", str(out)],
                       cwd=ROOT, env=env(tmp), capture_output=True, text=True, timeout=240)
    info = json.loads(record.read_text()) if record.exists() else {}
    try:
        assert p.returncode == 0, p.stderr[-3000:]
        (row,) = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
        assert row["status"] == "timeout" and row["cpu_s"] is None
        made = Path(info["tmp"])
        assert made.name.endswith("gk_model0") and made.parent.parent == tmp  # tmp/mintex-fake-spawn-*/...
        assert not made.exists() and list(tmp.iterdir()) == []
        assert wait_for(lambda: gone(info["grandchild"]), 5.0)
    finally:
        kill_leftovers(info)


def test_private_tmpdir_removed_after_normal_stop(monkeypatch):
    monkeypatch.setenv("MINTEX_SOLVERS", "tests.fake_solvers")
    problem = paper_problem("paper-static")
    with SolverWorker("fake-line", problem) as w:
        assert w.start(), w.build_error
        tmpdir = w.tmpdir
        assert tmpdir and os.path.isdir(tmpdir)
        out, _ = w.solve(problem, timeout=60)
        assert out.status == "ok" and out.info["cpu_s"] >= 0
    assert w.tmpdir is None and not os.path.exists(tmpdir)


class _MarksClose:
    def __init__(self, path):
        self.path = path

    def close(self):
        Path(self.path).write_text("closed")


def _pool_worker_that_holds_a_solver(parent_pid, marker):
    from mintex.run import executors

    executors._pool_init(parent_pid)
    executors._CACHE[("run", "label", None)] = _MarksClose(marker)


def test_a_pool_worker_stops_its_solver_processes_when_it_exits(tmp_path):
    """Whichever worker took which task, each closes what it holds on its way out (its finalizer)."""
    import multiprocessing as mp

    marker = tmp_path / "closed"
    p = mp.get_context("spawn").Process(target=_pool_worker_that_holds_a_solver, args=(os.getpid(), str(marker)))
    p.start()
    p.join(60)
    assert p.exitcode == 0 and marker.read_text() == "closed"


def test_a_reseeded_solve_is_the_solve_of_a_build_with_that_seed(monkeypatch):
    monkeypatch.setenv("MINTEX_SOLVERS", "tests.fake_solvers")
    prob = paper_problem()
    with SolverWorker("fake-noisy", prob) as w:
        assert w.start(), w.build_error
        pid = w.proc.pid
        a, _ = w.solve(prob, 30, seed=5)
        b, _ = w.solve(prob, 30, seed=7)
        assert a.status == b.status == "ok" and w.proc.pid == pid  # one build answered both
    with SolverWorker("fake-noisy", prob, options={"seed": 7}) as fresh:
        c, _ = fresh.solve(prob, 30)
    assert not np.array_equal(a.trajectory.x, b.trajectory.x) and np.array_equal(b.trajectory.x, c.trajectory.x)
