"""The solver registry (generic test over every registered solver) and `python -m mintex.solve`."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mintex.physics.evaluate import score
from mintex.problem.spec import RBF, Field, Problem
from mintex.run import solvers

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WS = ((-15.0, 15.0), (-15.0, 15.0))
# A tiny problem: one peak beside the start-goal line.
TINY = Problem(WS, 10.0, 0.0, Field("static", (RBF(1.0, (0.0, 1.5), ((0.5, 0.0), (0.0, 0.5))),), 1.0, 5.0),
               (-5.0, 0.0), (5.0, 0.0))


def run_cli(*args, env_extra=None, timeout=600):
    env = {**os.environ, "MINTEX_SOLVERS": "tests.example_solvers", **(env_extra or {})}
    return subprocess.run([sys.executable, "-m", "mintex.solve", *args], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=timeout)


# Real solvers only: test-only solvers (tests/*.py, some broken on purpose) are registered by other tests.
REAL = [e.name for e in solvers.entries() if not e.module.startswith("tests.")]


@pytest.mark.timeout(600)
@pytest.mark.parametrize("box", [True, False], ids=["box", "nobox"])
@pytest.mark.parametrize("name", REAL)
def test_every_registered_solver_solves_a_tiny_problem(name, box):
    """Both formulations: the workspace as a state constraint, and the paper's (it only frames the pair)."""
    entry = solvers.discover()[name]
    assert entry.available, entry.reason  # every solver's dependencies are declared: a broken install fails
    cls = entry.cls
    assert cls.name and cls.description and cls.handles
    preset = "smoke" if "smoke" in cls.presets else None
    prob = TINY.with_box_constraint(box)
    solver = cls(prob, preset, {})
    out = solver.run(prob)  # what every runner calls: solve() with the contract enforced
    ev = score(prob, out)
    assert out.status == "ok", out.message
    assert np.isfinite(ev.cost) and np.isfinite(ev.terminal_miss)
    assert set(ev.residuals) == {f"L{k}" for k in range(1, 10)}
    assert out.info["cpu_s"] >= 0
    # Lower bound: no path is shorter than the straight line and c >= base everywhere.
    assert ev.cost >= prob.field.base * prob.distance / prob.speed - 1e-9


def test_unavailable_and_broken_solvers_are_listed_not_raised():
    r = run_cli("--list", env_extra={"MINTEX_SOLVERS": "tests.example_solvers,no_such_module_xyz"})
    assert r.returncode == 0, r.stderr
    assert "needs-missing-dep" in r.stdout and "missing dependency" in r.stdout
    assert "no_such_module_xyz" in r.stdout and "import failed" in r.stdout
    assert "straight-line" in r.stdout


def test_solve_cli_end_to_end(tmp_path):
    prob = tmp_path / "p.json"
    prob.write_text(TINY.dumps())
    r = run_cli(str(prob), "--solver", "straight-line", "--trajectory", str(tmp_path / "t.csv"),
                "--plot", str(tmp_path / "t.png"))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ["solver", "status", "message", "cost", "cost_paper", "replay_cost", "flown_cost", "terminal_miss",
                "tf", "wall_time_s", "cpu_s", "residuals"]:
        assert key in out
    assert 0 <= out["cpu_s"] <= out["wall_time_s"] + 0.05
    assert out["status"] == "ok" and set(out["residuals"]) == {f"L{k}" for k in range(1, 10)}
    assert (tmp_path / "t.csv").stat().st_size > 0 and (tmp_path / "t.png").stat().st_size > 0
    assert len(r.stdout.strip().splitlines()) == 1


def test_solve_cli_timeout_kills_and_exits_1(tmp_path):
    prob = tmp_path / "p.json"
    prob.write_text(TINY.dumps())
    # the solver sleeps 60 s; 15 s leaves its build (imports, a child process) room on a loaded machine
    r = run_cli(str(prob), "--solver", "straight-line", "--preset", "slow", "--timeout", "15")
    assert r.returncode == 1
    assert json.loads(r.stdout)["status"] == "timeout"


@pytest.mark.parametrize("args,message", [
    (["missing.json", "--solver", "straight-line"], "missing.json: cannot read"),
    (["{bad}", "--solver", "straight-line"], "malformed JSON"),
    (["{good}", "--solver", "nope"], "unknown solver 'nope'"),
    (["{good}", "--solver", "needs-missing-dep"], "missing dependency"),
    (["{good}", "--solver", "straight-line", "--preset", "turbo"], "--preset 'turbo'"),
    (["{good}", "--solver", "straight-line", "--timeout", "-1"], "--timeout -1.0: must be > 0"),
    (["{good}", "--solver", "straight-line", "--miss-tol", "inf"], "--miss-tol inf: must be a finite number > 0"),
    (["{good}", "--solver", "straight-line", "--miss-tol", "10"],
     "--miss-tol 10: must be below the pair's distance"),
    (["{good}", "--solver", "straight-line", "--bogus"], "unrecognized arguments: --bogus"),
    (["{neg}", "--solver", "straight-line"], "speed = -1.0: must be > 0"),
    (["{good}", "--solver", "collocation", "--option", "nodes=3"], "--option: option 'nodes': unknown"),
    (["{good}", "--solver", "collocation", "--option", "N=x", "--timeout", "60"],  # built in a child
     "--option: option N = 'x': expected int"),
    (["{good}", "--solver", "collocation", "--option", "N=1"], "option N = 1: must be >= 2"),
    (["{good}", "--solver", "reference", "--option", "N=1"], "option N = 1: must be >= 2"),
])
def test_invalid_input_exits_2_with_one_line(tmp_path, args, message):
    (tmp_path / "good.json").write_text(TINY.dumps())
    (tmp_path / "bad.json").write_text("{not json")
    neg = TINY.to_json()
    neg["speed"] = -1
    (tmp_path / "neg.json").write_text(json.dumps(neg))
    args = [a.format(good=tmp_path / "good.json", bad=tmp_path / "bad.json", neg=tmp_path / "neg.json")
            for a in args]
    r = run_cli(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert message in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert r.stdout == ""


def test_run_turns_an_exception_into_a_failed_output():
    from mintex.run.solvers import Solver

    class Raises(Solver):
        name = "raises"

        def solve(self, problem):
            raise RuntimeError("boom")

    out = Raises(TINY).run(TINY)
    assert out.status == "failed" and "cpu_s" in out.info
    # the message names the type and the place, never the raw text; the text and traceback stay in info
    assert out.message.startswith("solve crashed: RuntimeError raised in test_registry_and_cli.py:")
    assert "boom" not in out.message and out.info["error"] == "RuntimeError: boom"
    assert "boom" in out.info["traceback"]


def test_solver_metadata_is_class_attributes_not_name_lists():
    """Listing order, delta_paper baselines, break-even (conditioned) and the multi-path figure's
    choice come from class attributes, so a solver added the documented way can take any role."""
    names = [e.name for e in solvers.entries()]
    assert names[:4] == ["collocation", "shooting-scipy", "shooting-gekko", "reference"]
    assert solvers.paper_baselines(["collocation", "pinn", "shooting-scipy", "reference"]) == [
        "reference", "shooting-scipy", "collocation"]
    assert solvers.paper_baselines(["pinn", "neural-direct"]) == []
    conditioned = [n for n in names if solvers.attribute(n, "conditioned")]
    assert conditioned == ["pinn-x0", "pinn-pair", "nn-x0", "nn-pair"]
    assert solvers.attribute("no-such-solver", "plot_rank", 100) == 100

    class Mine(solvers.Solver):
        name = "mine-test-baseline"
        paper_baseline_rank = -1
        conditioned = True

        def solve(self, problem):  # pragma: no cover - never solved here
            raise AssertionError

    solvers.register(Mine)
    try:
        assert solvers.paper_baselines(["reference", "mine-test-baseline"])[0] == "mine-test-baseline"
        assert solvers.attribute("mine-test-baseline", "conditioned") is True
    finally:
        solvers._REGISTRY.pop("mine-test-baseline")


BUILTIN = [e.name for e in solvers.entries() if e.module.startswith(("baselines.", "mintex.neural.pinn."))]


@pytest.mark.parametrize("name", BUILTIN)
@pytest.mark.parametrize("option", ["no_such_option=1", "{first}=not-a-value-of-any-type"])
def test_every_builtin_solver_refuses_a_bad_option_from_both_clis(tmp_path, capsys, name, option):
    """The options contract: an unknown key or a mistyped value exits 2 with one line naming the
    option, from mintex.solve and mintex.compare, before anything is built or written."""
    from mintex import compare, solve
    from mintex.run.cli import run_main

    cls = solvers.get(name)
    known = list(getattr(cls.check_options(None, {}), "__dataclass_fields__", {}) or ["no_such_option"])
    first = next(k for k in known if k != "checkpoint")
    opt = option.format(first=first)
    problem = tmp_path / "p.json"
    problem.write_text(TINY.dumps())
    out = tmp_path / "run"
    codes = [run_main(solve.main, [str(problem), "--solver", name, "--option", opt], prog="mintex.solve"),
             run_main(compare.main, ["--field", str(problem), "--trials", "1", "--solvers", name, "--option",
                                     f"{name}.{opt}", "--out", str(out), "--no-progress"], prog="mintex.compare")]
    err = capsys.readouterr().err.strip().splitlines()
    assert codes == [2, 2] and len(err) == 2, (codes, err)
    key = opt.partition("=")[0]
    assert all(key in line and "Traceback" not in line for line in err), err
    assert not out.exists()
