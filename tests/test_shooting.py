"""shooting-scipy and shooting-gekko on problems with known answers, failures, and the CLI."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mintex.physics.evaluate import score
from mintex.problem.presets import paper_problem
from mintex.problem.spec import RBF, Field, Problem

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WS = ((-8.0, 8.0), (-8.0, 8.0))
# Uniform field: c = base everywhere, so the optimum is the straight line at (lam + base) |xf - x0| / v.
UNIFORM = Problem(WS, 2.0, 0.5, Field("static", (), 1.5, 5.0), (-3.0, -1.0), (4.0, 2.0))
# One isotropic peak centred on the start-goal line: two mirror-image detours of equal cost.
PEAK = Problem(WS, 10.0, 0.0, Field("static", (RBF(1.0, (0.0, 0.0), ((1.0, 0.0), (0.0, 1.0))),), 1.0, 5.0),
               (-4.0, 0.0), (4.0, 0.0))
GEKKO_FAST = {"guesses": 2, "nodes": 81}


def solver(name, problem, **options):
    from mintex.run import solvers

    return solvers.get(name)(problem, None, options)


def line_deviation(problem, x):
    d = (problem.xf - problem.x0) / problem.distance
    rel = x - problem.x0
    return float(np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max())


@pytest.mark.parametrize("name,tol", [("shooting-scipy", 1e-9), ("shooting-gekko", 1e-5)])
def test_uniform_field_gives_the_straight_line_at_the_exact_cost(name, tol):
    opts = GEKKO_FAST if name == "shooting-gekko" else {}
    out = solver(name, UNIFORM, **opts).solve(UNIFORM)
    assert out.status == "ok", out.message
    ev = score(UNIFORM, out)
    exact = (UNIFORM.lam + UNIFORM.field.base) * UNIFORM.distance / UNIFORM.speed
    assert abs(ev.cost - exact) <= tol * exact
    assert abs(out.trajectory.tf - UNIFORM.distance / UNIFORM.speed) <= 1e-6
    assert line_deviation(UNIFORM, out.trajectory.x) <= 1e-6
    assert ev.terminal_miss <= 1e-5
    # Static co-states: H = lam + c + v p.(cos psi, sin psi) = 0 along the path.
    p, psi = out.trajectory.p, out.trajectory.psi
    ham = UNIFORM.lam + UNIFORM.field.base + UNIFORM.speed * (p[:, 0] * np.cos(psi) + p[:, 1] * np.sin(psi))
    assert np.abs(ham).max() <= 1e-9


@pytest.fixture(scope="module")
def peak_results():
    return {name: solver(name, PEAK, **(GEKKO_FAST if name == "shooting-gekko" else {})).solve(PEAK)
            for name in ("shooting-scipy", "shooting-gekko")}


@pytest.mark.parametrize("name", ["shooting-scipy", "shooting-gekko"])
def test_symmetric_peak_gives_a_symmetric_detour(peak_results, name):
    out = peak_results[name]
    assert out.status == "ok", out.message
    tr = out.trajectory
    assert np.abs(tr.x[:, 1]).max() > 1.0  # goes around the peak, not over it
    assert np.all(np.sign(tr.x[1:-1, 1]) == np.sign(tr.x[len(tr.t) // 2, 1]))  # on one side only
    # Mirror symmetry about x1 = 0: the path run backwards is its own reflection.
    back = np.interp(tr.tf - tr.t, tr.t, tr.x[:, 1])
    assert np.abs(back - tr.x[:, 1]).max() <= 2e-3
    fwd1 = np.interp(tr.tf - tr.t, tr.t, tr.x[:, 0])
    assert np.abs(fwd1 + tr.x[:, 0]).max() <= 2e-3


def test_both_shooting_solvers_agree_on_the_symmetric_detour_cost(peak_results):
    costs = [score(PEAK, peak_results[n]).cost for n in ("shooting-scipy", "shooting-gekko")]
    assert abs(costs[0] - costs[1]) <= 1e-4 * costs[0]
    # and the detour beats going straight over the peak
    straight = Problem(WS, 10.0, 0.0, PEAK.field, PEAK.start, PEAK.goal)
    from mintex.physics.evaluate import trajectory_cost
    from mintex.problem.trajectory import Trajectory

    t = np.linspace(0, PEAK.distance / PEAK.speed, 401)
    line = Trajectory(t, np.column_stack([-4 + PEAK.speed * t, 0 * t]), 0 * t)
    assert costs[0] < trajectory_cost(straight, line)


def test_shooting_scipy_forced_failure_is_reported_not_raised():
    out = solver("shooting-scipy", PEAK, max_iter=0, segments=0).solve(PEAK)  # no Newton step, no seed
    assert out.status == "failed"
    assert "no shooting candidate converged" in out.message
    assert out.trajectory is None


def test_shooting_scipy_takes_a_loosely_polished_extremal_only_when_none_reaches_tol():
    """tol = 1e-16 m is out of reach: no polish and no joined multiple shooting passes it.  Below
    accept_tol the cheapest polished extremal is the answer, and says so; with accept_tol as tight, none."""
    strict = solver("shooting-scipy", PEAK, tol=1e-16, accept_tol=1e-16).solve(PEAK)
    assert strict.status == "failed" and "polish failed on every converged extremal" in strict.message
    out = solver("shooting-scipy", PEAK, tol=1e-16).solve(PEAK)
    assert out.status == "ok", out.message
    assert out.info["answer"] == "loose polish" and 1e-16 < out.info["residual"] <= 1e-4
    assert "polished only to accept_tol" in out.message
    tight = solver("shooting-scipy", PEAK).solve(PEAK)
    assert tight.info.get("answer") != "loose polish"
    peak_detour_cost = score(PEAK, tight).cost
    assert abs(score(PEAK, out).cost - peak_detour_cost) <= 1e-9 * peak_detour_cost


def test_shooting_gekko_forced_failure_carries_gekkos_message():
    out = solver("shooting-gekko", PEAK, guesses=1, max_iter=1).solve(PEAK)
    assert out.status == "failed"
    assert "Gekko" in out.message and "no guess converged" in out.message


def test_unknown_option_is_a_build_error():
    with pytest.raises(ValueError, match="unknown"):
        solver("shooting-scipy", PEAK, no_such_option=1)


def test_shooting_scipy_time_varying_satisfies_the_transversality_condition():
    prob = paper_problem("paper-time-varying", start=(3.8349, -6.4460), goal=(-12.8527, -13.5372))
    out = solver("shooting-scipy", prob).solve(prob)
    assert out.status == "ok", out.message
    ev = score(prob, out)
    assert ev.feasible and ev.terminal_miss <= 1e-4
    tr = out.trajectory
    c = prob.field.threat(tr.x[-1], tr.tf)
    ham = prob.lam + c + prob.speed * (tr.p[-1, 0] * np.cos(tr.psi[-1]) + tr.p[-1, 1] * np.sin(tr.psi[-1]))
    assert abs(ham) <= 1e-6


def test_shooting_scipy_time_varying_multiple_shooting_finds_what_the_sweep_misses():
    """make-benchmark time-varying pair 4 (the paper's problem): no sweep candidate converges; the
    graph-seeded multiple shooting on the full system does, at collocation's cost, and so does the
    guessed-chain BVP (``wall_bvp``) on its own."""
    from mintex.compare import make_pairs

    field = paper_problem("paper-time-varying").with_box_constraint(False)
    prob = field.with_endpoints(*make_pairs(field, 5, 0, 10.0, None)[4])
    alone = solver("shooting-scipy", prob, segments=0, wall_bvp=False).solve(prob)
    assert alone.status == "failed" and "no shooting candidate converged" in alone.message
    ref = score(prob, solver("collocation", prob).solve(prob))
    for options in ({"wall_bvp": False}, {"segments": 0}):
        out = solver("shooting-scipy", prob, **options).solve(prob)
        assert out.status == "ok", out.message
        by = out.info["multiple_shooting"] if "wall_bvp" in options else out.info["answer"].startswith("bvp from")
        assert by
        ev = score(prob, out)
        assert ev.feasible and abs(max(ev.cost, ev.flown_cost) - ref.cost) <= 1e-5 * ref.cost


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mintex.solve", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


@pytest.mark.parametrize("field,start,goal", [
    ("paper-static", (-10.0, -10.0), (10.0, 8.0)),
    ("paper-time-varying", (3.8349, -6.4460), (-12.8527, -13.5372)),
])
def test_cli_shooting_scipy_on_paper_problems(tmp_path, field, start, goal):
    path = tmp_path / "problem.json"
    obj = paper_problem(field, start, goal).to_json()
    obj["field"] = field  # the preset name, as a user would write it
    path.write_text(json.dumps(obj))
    r = run_cli(str(path), "--solver", "shooting-scipy")
    assert r.returncode == 0, r.stdout + r.stderr
    rec = json.loads(r.stdout)
    assert rec["status"] == "ok" and rec["feasible"] and rec["costate_source"] == "solver"


def test_cli_shooting_gekko_on_a_time_varying_problem_exits_1_with_the_skip_reason(tmp_path):
    path = tmp_path / "problem.json"
    obj = paper_problem("paper-time-varying").to_json()
    path.write_text(json.dumps(obj))
    r = run_cli(str(path), "--solver", "shooting-gekko")
    assert r.returncode == 1, r.stdout + r.stderr
    rec = json.loads(r.stdout)
    assert rec["status"] == "failed" and "static fields only" in rec["message"]


def test_gekko_fallback_guesses_come_only_when_needed_and_are_new():
    g = solver("shooting-gekko", PEAK, guesses=2, fallback=3)
    first = g._guesses(PEAK, 2, g.cfg.spread)
    plain = [(x[0], False) for x in first]
    assert [(x[0], x[3]) for x in g._with_fallback(PEAK, first, lambda: False)] == plain
    every = [(x[0], x[3]) for x in g._with_fallback(PEAK, first, lambda: True)]
    assert every[:len(first)] == plain and len(every) == len(first) + 3
    assert all(init for _h, init in every[len(first):])  # the fallback's sweep guesses are initialized
    same = [abs((a - b + np.pi) % (2 * np.pi) - np.pi) < 1e-3 and i == j
            for k, (a, i) in enumerate(every) for b, j in every[:k]]
    assert not any(same)  # no guess is tried twice the same way


def test_gekko_failed_initialization_falls_back_to_the_plain_solve(monkeypatch):
    """When the COLDSTART = 2 initialization raises, the guess is still solved from the profile
    as given; when that fails too, the message says the initialization failed."""
    from gekko import GEKKO

    real = GEKKO.solve
    calls = []

    def solve(self, *args, fail_plain=False, **kwargs):
        calls.append(self.options.COLDSTART)
        if self.options.COLDSTART == 2 or fail_plain:
            raise Exception("@error: Solution Not Found (simulated)")
        return real(self, *args, **kwargs)

    g = solver("shooting-gekko", UNIFORM, **GEKKO_FAST)
    tf = UNIFORM.distance / UNIFORM.speed
    tau = np.linspace(0.0, 1.0, g.cfg.nodes)
    line = UNIFORM.x0 + tau[:, None] * (UNIFORM.xf - UNIFORM.x0)
    psi0 = float(np.arctan2(*(UNIFORM.xf - UNIFORM.x0)[::-1]))
    prof = np.column_stack([line, np.full(tau.size, psi0), tau * tf * (UNIFORM.lam + UNIFORM.field.base)])
    monkeypatch.setattr(GEKKO, "solve", solve)
    status, msg, traj, cost, _ = g._solve_one(UNIFORM, psi0, tf, prof, initialize=True)
    assert calls == [2, 0]
    exact = (UNIFORM.lam + UNIFORM.field.base) * UNIFORM.distance / UNIFORM.speed
    assert status == "ok" and abs(cost - exact) <= 1e-5 * exact
    monkeypatch.setattr(GEKKO, "solve", lambda self, *a, **k: solve(self, *a, fail_plain=True, **k))
    status, msg, traj, cost, _ = g._solve_one(UNIFORM, psi0, tf, prof, initialize=True)
    assert status == "failed" and "initialization failed" in msg and traj is None


def test_gekko_sequential_initialization_keeps_the_seeded_extremal():
    """Pair 13 of sample_pairs(seed=0) on the paper field: seeded with an exact interior extremal
    of the heading ODE (J = 12.078), Gekko's plain start (derivative variables at 0) wanders off to
    a wall-pressed path 0.43 m short of the goal; with the COLDSTART = 2 initialization it converges
    on the seeded extremal."""
    from scipy.optimize import least_squares

    prob = paper_problem("paper-static", (3.365976656430579, 13.862702146589076),
                         (12.57042289825743, -1.118736099345309))
    g = solver("shooting-gekko", prob)

    def miss(z):
        return g.ode.integrate(z[0], z[1], 1e-10).y[:2, -1] - prob.xf

    z = least_squares(miss, [0.202, 2.82]).x
    tau = np.linspace(0.0, 1.0, g.cfg.nodes)
    prof = g.ode.integrate(z[0], z[1], 1e-10, t_eval=tau * z[1]).y.T.copy()
    plain = g._solve_one(prob, z[0], z[1], prof, initialize=False)
    seeded = g._solve_one(prob, z[0], z[1], prof, initialize=True)
    assert plain[0] == "failed" and "from the goal" in plain[1]
    assert seeded[0] == "ok" and abs(seeded[3] - 12.078) < 1e-2
