"""The benchmark runner: known-answer rows, failures as rows, crash + resume, parallel = serial,
invalid input exits 2 and writes nothing.  Fake solvers: tests/fake_solvers.py."""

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
from mintex import compare  # noqa: E402
from mintex.run import (  # noqa: E402
    solvers,  # noqa: E402
    variants,
)
from mintex.run.cli import UsageError, run_main  # noqa: E402
from mintex.run.rows import derive_seed  # noqa: E402
from mintex.run.runstore import ROW_KEYS, RunStore, add_deltas, strip_timings  # noqa: E402
from tests.fake_solvers import ARC_HALF_ANGLE  # noqa: E402

LAM, BASE, SPEED = 0.0, 1.0, 10.0
REAL = [s for s in ("collocation",) if s in solvers.available()]  # a fast classical solver, if landed
SOLVERS = ["fake-line", "fake-arc", "fake-slow", *REAL]
TRIALS = 3


def env():
    e = dict(os.environ)
    e["MINTEX_SOLVERS"] = "tests.fake_solvers"
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.setdefault("MINTEX_FAKE_SLEEP", "0.3")
    e["OMP_NUM_THREADS"] = "1"
    e["MINTEX_FAKE_CONDITIONED"] = "1"  # registers fake-trained in the runs' processes
    return e


def compare_cmd(*args):
    return [sys.executable, "-m", "mintex.compare", "--no-progress", *map(str, args)]


def run_compare(*args, timeout=240):
    p = subprocess.run(compare_cmd(*args), cwd=ROOT, env=env(), capture_output=True, text=True,
                       timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def rows_of(path):
    return [json.loads(line) for line in (Path(path) / "results.jsonl").read_text().splitlines()]


def comparable(rows):
    return sorted((strip_timings(r) for r in rows), key=lambda r: (r["trial"], r["solver"], r.get("repeat", 0)))


@pytest.fixture(scope="module")
def uniform(tmp_path_factory):
    d = tmp_path_factory.mktemp("fields")
    (d / "uniform.json").write_text(json.dumps({"kind": "static", "rbf": [], "base": BASE, "scale": 5.0}))
    (d / "uniform-tv.json").write_text(json.dumps({"kind": "time_varying", "rbf": [], "base": BASE,
                                                    "scale": 5.0}))
    return d


def common_args(uniform):
    """The crash/resume run: the fakes plus a real classical solver when one has landed."""
    field = uniform / "uniform.json" if not REAL else "paper-static"
    return ["--field", field, "--trials", TRIALS, "--solvers", ",".join(SOLVERS), "--preset", "smoke",
            "--seed", 3, "--timeout", 120, "--paper-baseline", REAL[0] if REAL else "fake-line"]


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory, uniform):
    out = tmp_path_factory.mktemp("runs") / "serial"
    run_compare(*common_args(uniform), "--out", out)
    return out


FAKES = "fake-line,fake-arc,fake-slow"


def fake_args(uniform):
    return ["--field", uniform / "uniform.json", "--trials", TRIALS, "--solvers", FAKES, "--seed", 1,
            "--paper-baseline", "fake-line"]


@pytest.fixture(scope="module")
def fake_run(tmp_path_factory, uniform):
    """Serial run of the fake solvers on a uniform field (known answers; baseline for parallel runs)."""
    out = tmp_path_factory.mktemp("runs") / "fake"
    run_compare(*fake_args(uniform), "--out", out)
    return out


# -- known answers -----------------------------------------------------------------------
def test_uniform_field_rows_have_known_costs(fake_run):
    out = fake_run
    rows = rows_of(out)
    names = FAKES.split(",")
    assert [(r["trial"], r["solver"]) for r in rows] == [(t, s) for t in range(TRIALS) for s in names]
    pairs = np.array(json.loads((out / "pairs.json").read_text()))
    for r in rows:
        dist = float(np.linalg.norm(pairs[r["trial"], 1] - pairs[r["trial"], 0]))
        assert r["start"] == pairs[r["trial"], 0].tolist() and r["seed"] == 1
        assert r["status"] == "ok" and r["feasible"]
        if r["solver"] in ("fake-line", "fake-slow"):  # straight line: (lam + base) |xf - x0| / v, delta 0
            assert r["cost"] == pytest.approx((LAM + BASE) * dist / SPEED, rel=1e-9)
            assert r["delta"] == 0.0 and r["delta_paper"] == 0.0
        else:  # arc / chord = theta / sin(theta)
            gap = ARC_HALF_ANGLE / np.sin(ARC_HALF_ANGLE) - 1
            assert r["delta"] == pytest.approx(gap, rel=1e-6)
            assert r["delta_paper"] == pytest.approx(gap, rel=1e-6) and r["delta_paper_vs"] == "fake-line"
        assert r["flown_cost"] == pytest.approx(r["replay_cost"], rel=1e-9)  # these fakes arrive exactly
        for k in ("cost_paper", "replay_cost", "flown_cost", "terminal_miss", "tf", "wall_time_s", "cpu_s",
                  "build_time_s",
                  "iterations", *[f"L{i}" for i in range(1, 10)]):
            assert r[k] is not None, k
        assert list(r) == list(ROW_KEYS) and 0 <= r["cpu_s"] <= r["wall_time_s"] + 0.05
    assert min(r["wall_time_s"] for r in rows if r["solver"] == "fake-slow") >= 0.25
    store = RunStore(out)
    tr = store.load_trajectory(0, "fake-arc")
    assert tr is not None and tr.t[-1] == pytest.approx(rows[1]["tf"])
    assert not (out / "pending.jsonl").exists()
    for name in ("config.json", "problem.json", "environment.json", "solvers.json"):
        assert (out / name).is_file(), name
    env_ = json.loads((out / "environment.json").read_text())
    assert "cpu_count" in env_["machine"] and "numpy" in env_["packages"]


def test_add_deltas_uses_best_feasible_ok_row():
    rows = [{"solver": "a", "status": "ok", "feasible": True, "cost": 2.0, "cost_paper": 2.2},
            {"solver": "reference", "status": "ok", "feasible": True, "cost": 2.5, "cost_paper": 2.0},
            {"solver": "c", "status": "ok", "feasible": False, "cost": 1.0, "cost_paper": 1.0},
            {"solver": "d", "status": "failed", "feasible": False, "cost": None, "cost_paper": None}]
    add_deltas(rows, ["reference"])
    assert [r["delta"] for r in rows] == [0.0, 0.25, -0.5, None]
    assert rows[0]["delta_paper"] == pytest.approx(0.1) and rows[0]["delta_paper_vs"] == "reference"
    assert rows[3]["delta_paper"] is None


def test_add_deltas_is_on_credited_costs():
    # "a" claims 1.9 on its own points but flies 2.1; "b" claims 2.1 but its replay (drifting out
    # of the box within the tolerance) flies 1.8: each is credited with the larger of the two, so
    # the 2.0 of "reference" sets J_best.
    rows = [{"solver": "a", "status": "ok", "feasible": True, "cost": 1.9, "flown_cost": 2.1, "cost_paper": 1.9},
            {"solver": "b", "status": "ok", "feasible": True, "cost": 2.1, "flown_cost": 1.8, "cost_paper": 2.1},
            {"solver": "reference", "status": "ok", "feasible": True, "cost": 2.0, "flown_cost": 2.0,
             "cost_paper": 2.0}]
    add_deltas(rows)
    assert [r["delta"] for r in rows] == [pytest.approx(0.05), pytest.approx(0.05), 0.0]


# -- failures are rows ---------------------------------------------------------------------
def test_hang_crash_die_skip_become_rows_and_run_goes_on(tmp_path, uniform):
    out = tmp_path / "fail"
    # the run ends (run_compare's own limit) although fake-hang never answers: its rows are timeouts
    run_compare("--field", uniform / "uniform-tv.json", "--trials", 2, "--timeout", 1.5,
                "--solvers", "fake-hang,fake-crash,fake-die,fake-buildfail,fake-static,fake-line", "--out", out)
    rows = {(r["trial"], r["solver"]): r for r in rows_of(out)}
    assert len(rows) == 12
    for t in range(2):
        assert rows[t, "fake-hang"]["status"] == "timeout"
        assert rows[t, "fake-hang"]["wall_time_s"] >= 1.4
        crash = rows[t, "fake-crash"]
        assert crash["status"] == "failed" and crash["message"].startswith("solve crashed: RuntimeError raised in")
        assert "raised on purpose" in crash["error"] and "raised on purpose" not in crash["message"]
        assert crash["cpu_s"] is not None  # Solver.run timed the solve that raised
        assert rows[t, "fake-die"]["status"] == "failed" and "died" in rows[t, "fake-die"]["message"]
        assert rows[t, "fake-buildfail"]["message"].startswith("build crashed: RuntimeError raised in")
        assert rows[t, "fake-buildfail"]["error"].startswith("RuntimeError")
        skip = rows[t, "fake-static"]
        assert skip["status"] == "failed" and skip["skipped"] and skip["message"].startswith("skipped:")
        for s in ("fake-hang", "fake-die", "fake-buildfail", "fake-static"):  # no solve finished: no CPU time
            assert rows[t, s]["cpu_s"] is None, s
        assert rows[t, "fake-line"]["status"] == "ok" and rows[t, "fake-line"]["delta"] == 0.0


# -- crash safety ----------------------------------------------------------------------------
def sigkill_inside_trial_1(args, out) -> None:
    """Start a run in a subprocess and SIGKILL it inside trial 1, after trial 0 completed."""
    proc = subprocess.Popen(compare_cmd(*args, "--out", out), cwd=ROOT, env=env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    pending = out / "pending.jsonl"
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None:
        if pending.exists() and any(json.loads(x)["trial"] >= 1 for x in pending.read_text().splitlines()):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def test_sigkill_then_resume_equals_uninterrupted(tmp_path, uniform, serial_run):
    out = tmp_path / "killed"
    sigkill_inside_trial_1(common_args(uniform), out)
    partial = rows_of(out)
    assert len(partial) < len(SOLVERS) * TRIALS
    with open(out / "results.jsonl", "a") as fh:  # a crash can also leave a cut line
        fh.write('{"trial": 2, "solver": "fake-li')
    run_compare(*common_args(uniform), "--out", out, "--resume")
    resumed = rows_of(out)
    assert len(resumed) == len(SOLVERS) * TRIALS
    assert comparable(resumed) == comparable(rows_of(serial_run))
    # resuming a finished run runs nothing and keeps the rows (in process: no solver starts)
    argv = [str(a) for a in common_args(uniform)] + ["--out", str(out), "--resume", "--no-progress"]
    assert run_main(compare.main, argv, prog="mintex.compare") == 0
    assert rows_of(out) == resumed


def _run_processes(tag: str) -> dict[int, tuple[int, str]]:
    """Live processes of one run, {pid: (ppid, command line)}: every process the runner starts,
    down to the solvers' guardians, inherits MINTEX_TEST_RUN=tag (found even once reparented)."""
    key = f"MINTEX_TEST_RUN={tag}".encode()
    found = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/environ", "rb") as fh:
                if key not in fh.read().split(b"\0"):
                    continue
            with open(f"/proc/{d}/stat") as fh:
                stat = fh.read()
            with open(f"/proc/{d}/cmdline", "rb") as fh:
                cmd = fh.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        state, ppid = stat[stat.rfind(")") + 2:].split()[:2]
        if state != "Z":
            found[int(d)] = (int(ppid), cmd)
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_killed_runner_takes_its_pool_and_solvers_along(tmp_path, uniform, sig):
    """--workers 2: soon after the runner's death (20 s, for a loaded machine) no process of the run is
    left, and no trial starts after it (fake-hang outlives every --timeout, so each trial starts a new solver
    process)."""
    tag = f"{os.getpid()}-{int(sig)}-{time.time_ns()}"
    e = {**env(), "MINTEX_TEST_RUN": tag}
    out = tmp_path / "run"
    args = ["--field", uniform / "uniform.json", "--trials", 4, "--solvers", "fake-hang", "--timeout", 0.5,
            "--workers", 2, "--out", out]
    proc = subprocess.Popen(compare_cmd(*args), cwd=ROOT, env=e, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    pending = out / "pending.jsonl"
    try:
        deadline = time.time() + 60
        while time.time() < deadline and proc.poll() is None:  # both workers have solved at least once
            if pending.exists() and len(pending.read_text().splitlines()) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "run finished before it could be killed"
        workers = [pid for pid, (ppid, cmd) in _run_processes(tag).items()
                   if ppid == proc.pid and "multiprocessing.spawn" in cmd]
        assert len(workers) == 2
        os.kill(proc.pid, sig)
        err = proc.communicate(timeout=15)[1]
        died = time.monotonic()
        seen = set(_run_processes(tag))
        late, left = set(), seen
        while left and time.monotonic() - died < 20:
            time.sleep(0.05)
            now = _run_processes(tag)
            left = set(now)
            if time.monotonic() - died > 0.5:  # started after the runner died
                late |= left - seen
            seen |= left
        assert not left, f"alive 20 s after the runner died: {_run_processes(tag)}"
        assert not late, f"started after the runner died: {sorted(late)}"
        if sig == signal.SIGTERM:
            assert proc.returncode == 128 + signal.SIGTERM and "terminated" in err, err[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in _run_processes(tag):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
    if sig == signal.SIGTERM:  # the stopped run resumes to every row, each a timeout
        run_compare(*args, "--resume", timeout=120)
        rows = rows_of(out)
        assert sorted(r["trial"] for r in rows) == list(range(4))
        assert all(r["status"] == "timeout" for r in rows)


def test_store_repairs_cut_lines_and_partial_trials(tmp_path):
    store = RunStore(tmp_path)
    row = {"trial": 0, "solver": "a", "status": "ok", "feasible": True, "cost": 1.0, "cost_paper": 1.0}
    store.append_trial(add_deltas([dict(row), {**row, "solver": "b", "cost": 2.0}]))
    store.append_trial([{**row, "trial": 1}])  # trial 1 cut short: only 'a' made it
    with open(store.results_path, "a") as fh:
        fh.write('{"trial": 1, "sol')
    store.append_pending({**row, "trial": 1})
    store.append_pending({**row, "trial": 0, "solver": "b"})  # already complete: ignored
    with open(store.pending_path, "a") as fh:
        fh.write('{"trial": 1, "solver": "b", "sta')
    complete, pending = store.load(["a", "b"])
    assert sorted(complete) == [0] and sorted(pending) == [(1, "a", 0)]  # rows without repeat: repeat 0
    assert len(store.rows()) == 2 and store.results_path.read_text().endswith("\n")
    assert store.pending_path.read_text().endswith("\n")


def test_store_keeps_checkpoints_of_complete_trials_only(tmp_path):
    """checkpoints.jsonl: a trial's records are written just before its rows; a crash between the two
    (or a trial cut short) drops them on load, so finishing the trial again never duplicates them."""
    store = RunStore(tmp_path)
    row = {"trial": 0, "solver": "a", "repeat": 0, "status": "ok", "feasible": True, "cost": 1.0,
           "cost_paper": 1.0}
    cp = {"trial": 0, "solver": "a", "repeat": 0, "label": "epoch 10", "cpu_s": 0.1, "cost": 1.5,
          "flown_cost": 1.6, "terminal_miss": 0.2, "feasible": False}
    store.append_pending(row, [cp])
    complete, pending = store.load([("a", 0)])
    assert pending[(0, "a", 0)]["checkpoints"] == [cp]
    store.append_trial([pending[(0, "a", 0)]], [cp])
    assert "checkpoints" not in store.rows()[0] and store.checkpoints() == [cp]
    # trial 1: its checkpoints reached the file, its rows did not (crash in between)
    store.append_trial([], [{**cp, "trial": 1}])
    complete, pending = store.load([("a", 0)])
    assert sorted(complete) == [0] and store.checkpoints() == [cp]
    assert store.finalize([("a", 0)]) == store.rows() and store.checkpoints() == [cp]


# -- parallel = serial ---------------------------------------------------------------------
@pytest.mark.parametrize("mode", [["--workers", "2"], ["--dask", "local:2"]], ids=["workers", "dask"])
def test_parallel_rows_equal_serial(tmp_path, uniform, fake_run, mode):
    out = tmp_path / "par"
    run_compare(*fake_args(uniform), "--out", out, *mode)
    rows = rows_of(out)
    assert all(r["parallel"] for r in rows)
    assert not any(r["parallel"] for r in rows_of(fake_run))
    assert comparable(rows) == comparable(rows_of(fake_run))


# -- invalid input: exit 2, one line, nothing written ---------------------------------------
@pytest.mark.parametrize("bad", [
    ["--trials", "0"], ["--trials", "x"], ["--solvers", "nope"], ["--solvers", "fake-line,nope"],
    ["--preset", "huge"], ["--timeout", "-1"], ["--workers", "0"], ["--dask", "local:zero"],
    ["--workers", "2", "--dask", "local:2"], ["--field", "no-such-field"], ["--field", "missing.json"],
    ["--field", "BADJSON"], ["--field", "BADFIELD"], ["--goal", "99", "0"], ["--min-separation", "1000"],
    ["--min-separation", "0.05"],  # pairs may not come closer than the spec's least distance
    ["--option", "fake-line"], ["--option", "other.k=1"], ["--seed", "-1"], ["--paper-baseline", "fake-arc"],
    ["--bogus"], ["--exclude", "nope"], ["--solvers", "fake-line", "--exclude", "fake-arc"],
    ["--solvers", "collocation", "--option", "collocation.nodes=3"],  # checked before any build
    ["--solvers", "pinn", "--option", "pinn.width=0"],
    ["--solvers", "collocation", "--option", "collocation.N=1"],  # a value out of range, not a crash
    ["--solvers", "reference", "--option", "reference.N_fine=1"],
    ["--solvers", "pinn-shooting", "--option", "pinn-shooting.pinn_width=0"],
    ["--solvers", "shooting-gekko", "--option", "shooting-gekko.seeds=x"],
    ["--repeats", "0"], ["--solvers", "fake-line:huge"], ["--solvers", "fake-line:"],
    ["--solvers", "fake-line:smoke", "--option", "fake-line:default.k=1"],  # a variant not in the run
    ["--solvers", "nope:smoke"], ["--solvers", "pinn:fast,pinn:paper", "--option", "pinn:paper.width=0"],
    ["--solvers", "fake-noisy", "--repeats", "2", "--option", "fake-noisy.seed=3"],  # seeds are derived
    ["--solvers", "fake-line:smoke", "--paper-baseline", "fake-line"],
], ids=lambda b: " ".join(b))
def test_invalid_options_exit_2_and_write_nothing(tmp_path, capsys, bad):
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "badfield.json").write_text(json.dumps({"kind": "static", "rbf": [{"a0": 1}]}))
    bad = [str(tmp_path / "bad.json") if b == "BADJSON" else str(tmp_path / "badfield.json") if b == "BADFIELD"
           else str(tmp_path / b) if b == "missing.json" else b for b in bad]
    out = tmp_path / "run"
    argv = ["--out", str(out), "--solvers", "fake-line", "--no-progress", *bad]
    if "--solvers" in bad[:1]:
        argv = ["--out", str(out), "--no-progress", *bad]
    assert run_main(compare.main, argv, prog="mintex.compare") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mintex.compare: error:") and "\n" not in err
    assert not out.exists()


def test_existing_run_needs_resume_and_same_config(tmp_path, uniform, capsys, monkeypatch):
    monkeypatch.setenv("MINTEX_SOLVERS", "tests.fake_solvers")  # for the solver's child process
    out = tmp_path / "run"
    base = ["--field", str(uniform / "uniform.json"), "--trials", "1", "--solvers", "fake-line", "--out", str(out),
            "--no-progress"]
    assert run_main(compare.main, base, prog="mintex.compare") == 0
    before = (out / "results.jsonl").read_text()
    assert run_main(compare.main, base, prog="mintex.compare") == 2  # exists, no --resume
    assert run_main(compare.main, [*base, "--resume", "--seed", "5"], prog="mintex.compare") == 2
    assert "seed differs" in capsys.readouterr().err
    assert (out / "results.jsonl").read_text() == before


# -- repeats and variants --------------------------------------------------------------------
HAS_CHECKPOINTS = "fake-checkpoints" in solvers.available()
REPEATS = 2
STOCHASTIC = ("fake-noisy", "fake-noisy-built", "fake-trained")
REPEAT_TRIALS = 2  # kept small: fake-noisy-built is rebuilt (a new process) for every solve
REPEAT_SOLVERS = ["fake-noisy", "fake-noisy-built", "fake-trained", "fake-slow", "fake-line:smoke",
                  *(["fake-checkpoints"] if HAS_CHECKPOINTS else [])]


def repeat_args(uniform):
    return ["--field", uniform / "uniform.json", "--trials", REPEAT_TRIALS, "--solvers", ",".join(REPEAT_SOLVERS),
            "--repeats", REPEATS, "--seed", 4, "--paper-baseline", "fake-slow"]


@pytest.fixture(scope="module")
def repeat_run(tmp_path_factory, uniform):
    out = tmp_path_factory.mktemp("runs") / "repeats"
    run_compare(*repeat_args(uniform), "--out", out)
    return out


def test_derived_seeds_differ_across_repeats_and_are_stable():
    seeds = {(r, t): derive_seed(4, "pinn:paper", r, t) for r in range(3) for t in range(3)}
    assert len(set(seeds.values())) == 9 and all(0 <= v < 2 ** 31 for v in seeds.values())
    assert derive_seed(4, "pinn:paper", 0, 0) != derive_seed(4, "pinn", 0, 0) != derive_seed(5, "pinn", 0, 0)
    assert derive_seed(4, "nn-x0", 1) == derive_seed(4, "nn-x0", 1) != derive_seed(4, "nn-x0", 2)
    code = ("from mintex.run.rows import derive_seed; "
            "print([derive_seed(4, 'pinn:paper', r, t) for r in range(3) for t in range(3)])")
    for hash_seed in ("1", "2"):  # another process, another str-hash salt: the same seeds
        e = {**env(), "PYTHONHASHSEED": hash_seed}
        p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=e, capture_output=True, text=True)
        assert json.loads(p.stdout) == [seeds[r, t] for r in range(3) for t in range(3)]


def test_repeat_rows_seeds_and_deltas(repeat_run):
    rows = rows_of(repeat_run)
    keys = [(r["trial"], r["solver"], r["repeat"]) for r in rows]
    per_trial = [(s, k) for s in REPEAT_SOLVERS
                 for k in range(REPEATS if s in STOCHASTIC else 1)]
    assert keys == [(t, s, k) for t in range(REPEAT_TRIALS) for s, k in per_trial]  # deterministic: 1 repeat
    by = {(r["trial"], r["solver"], r["repeat"]): r for r in rows}
    for t in range(REPEAT_TRIALS):
        for k in range(REPEATS):
            for s in ("fake-noisy", "fake-noisy-built"):  # reseeded at each solve, or built per seed
                assert by[t, s, k]["solver_seed"] == derive_seed(4, s, k, t)
            assert by[t, "fake-trained", k]["solver_seed"] == derive_seed(4, "fake-trained", k)  # one per repeat
        assert by[t, "fake-noisy", 0]["cost"] != by[t, "fake-noisy", 1]["cost"]
        assert by[t, "fake-noisy-built", 0]["cost"] != by[t, "fake-noisy-built", 1]["cost"]
        assert by[t, "fake-slow", 0]["solver_seed"] is None and by[t, "fake-slow", 0]["delta"] == 0.0
        line = by[t, "fake-line:smoke", 0]
        assert line["preset"] == "smoke" and line["delta"] == 0.0 and line["delta_paper_vs"] == "fake-slow"
        best = min(r["cost"] for r in rows if r["trial"] == t)  # delta's best over every repeat
        for k in range(REPEATS):
            r = by[t, "fake-noisy", k]
            assert r["delta"] == pytest.approx((max(r["cost"], r["flown_cost"]) - best) / best, rel=1e-9)
    assert RunStore(repeat_run).load_trajectory(0, "fake-noisy", 1) is not None
    assert RunStore(repeat_run).load_trajectory(0, "fake-line:smoke") is not None
    names = {p.name for p in repeat_run.rglob("*") if p.is_file()}
    assert "fake-line@smoke.npz" in names and not any(":" in n for n in names)  # no ':' in a file name
    config = json.loads((repeat_run / "config.json").read_text())
    assert config["solver_repeats"] == {s: REPEATS if s in STOCHASTIC else 1
                                        for s in REPEAT_SOLVERS}


def test_checkpoints_are_stored_beside_the_rows(repeat_run):
    recs = RunStore(repeat_run).checkpoints()
    assert [(c["trial"], c["label"]) for c in recs] == [(t, lab) for t in range(REPEAT_TRIALS)
                                                         for lab in ("iter 1", "iter 2", "final")]
    assert all(c["solver"] == "fake-checkpoints" and c["repeat"] == 0 and c["feasible"] for c in recs)
    row0 = next(r for r in rows_of(repeat_run) if r["solver"] == "fake-checkpoints")
    assert recs[2]["cost"] == pytest.approx(row0["cost"]) and recs[0]["cost"] > recs[1]["cost"] > recs[2]["cost"]


def test_repeat_rows_equal_serial_under_workers_and_after_kill_resume(tmp_path, uniform, repeat_run):
    par = tmp_path / "par"
    run_compare(*repeat_args(uniform), "--out", par, "--workers", 2)
    assert comparable(rows_of(par)) == comparable(rows_of(repeat_run))
    out = tmp_path / "killed"
    sigkill_inside_trial_1(repeat_args(uniform), out)
    run_compare(*repeat_args(uniform), "--out", out, "--resume")
    assert comparable(rows_of(out)) == comparable(rows_of(repeat_run))
    if HAS_CHECKPOINTS:  # no checkpoint record lost or doubled by the crash
        def untimed(recs):
            return [{k: v for k, v in c.items() if k != "cpu_s"} for c in recs]

        assert untimed(RunStore(out).checkpoints()) == untimed(RunStore(repeat_run).checkpoints())


def test_variant_options_parse_per_label():
    labels = ["fake-line", "fake-line:smoke", "fake-arc"]
    opts = variants.parse_solver_options(["fake-line.a=1", "fake-line:smoke.a=2", "fake-line:smoke.b=x"], labels)
    assert opts == {"fake-line": {"a": 1}, "fake-line:smoke": {"a": 2, "b": "x"}, "fake-arc": {}}
    with pytest.raises(UsageError, match="fake-arc:smoke"):
        variants.parse_solver_options(["fake-arc:smoke.a=1"], labels)


def test_repeats_seed_only_what_is_random():
    from mintex.run import variants

    labels = ["pinn-shooting", "pinn-shooting:smoke", "collocation", "pinn"]
    options = {"pinn-shooting": {"guess": "line"}, "pinn-shooting:smoke": {}, "collocation": {}, "pinn": {}}
    assert variants.seeding(labels, options, 3) == {"pinn-shooting:smoke": "trial", "pinn": "trial"}
    assert variants.seeding(labels, options, 1) == {}


def test_variant_trajectory_files_have_no_colon_and_older_runs_keep_theirs(tmp_path):
    store = RunStore(tmp_path)
    assert store.trajectory_path(3, "pinn:paper", 2).name == "pinn@paper.repeat2.npz"
    assert store.trajectory_path(3, "pinn").name == "pinn.npz"
    old = tmp_path / "trajectories" / "trial_0003" / "pinn:paper.npz"  # a run written before
    old.parent.mkdir(parents=True)
    old.write_bytes(b"")
    assert store.trajectory_path(3, "pinn:paper") == old
