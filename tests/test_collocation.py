"""`collocation` (CasADi/Ipopt Hermite-Simpson) on problems with known answers, and its CLI behaviour."""

import json
import subprocess
import sys

import casadi  # noqa: E402,F401 - a declared dependency: missing fails
import numpy as np
import pytest
import skfmm  # noqa: E402,F401 - a declared dependency: missing fails

from mintex.physics.evaluate import recover_costates, score
from mintex.problem.presets import paper_problem
from mintex.run import solvers
from tests.known_problems import PEAK, ROOT, UNIFORM  # noqa: E402


def collocation(problem, **options):
    return solvers.get("collocation")(problem, None, options)


@pytest.fixture(scope="module")
def peak_solution():
    out = collocation(PEAK).solve(PEAK)
    return out, score(PEAK, out)


def test_uniform_field_gives_the_straight_line_at_the_exact_cost():
    out = collocation(UNIFORM).solve(UNIFORM)
    ev = score(UNIFORM, out)
    assert out.status == "ok", out.message
    exact = (UNIFORM.lam + 1.0) * UNIFORM.distance / UNIFORM.speed
    assert ev.cost == pytest.approx(exact, rel=1e-7)
    assert out.trajectory.tf == pytest.approx(UNIFORM.distance / UNIFORM.speed, rel=1e-7)
    d = (UNIFORM.xf - UNIFORM.x0) / UNIFORM.distance
    rel = out.trajectory.x - UNIFORM.x0
    assert np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() < 1e-6  # no lateral deviation
    assert np.allclose(np.cos(out.trajectory.psi), d[0], atol=1e-6)
    # Co-states from the NLP multipliers: p = -(lam + c)/v * (cos psi, sin psi), constant.
    assert np.allclose(out.trajectory.p, -(UNIFORM.lam + 1.0) / UNIFORM.speed * d, atol=1e-5)
    assert ev.feasible and ev.terminal_miss < 1e-6


def test_symmetric_peak_gives_a_symmetric_detour(peak_solution):
    out, ev = peak_solution
    assert out.status == "ok" and ev.feasible, out.message
    tr = out.trajectory
    assert np.abs(tr.x[:, 1]).max() > 1.0  # it goes around the peak, not over it
    # Mirror symmetry about the perpendicular bisector: x1(t) = -x1(tf - t), x2(t) = x2(tf - t).
    ts = np.linspace(0.0, tr.tf, 41)
    x1 = np.interp(ts, tr.t, tr.x[:, 0])
    x2 = np.interp(ts, tr.t, tr.x[:, 1])
    assert np.abs(x1 + x1[::-1]).max() < 1e-3
    assert np.abs(x2 - x2[::-1]).max() < 1e-3
    straight = (1.0 * 16.0 + 5.0 * np.sqrt(2 * np.pi) * 2.0) / 10.0  # int of c along x2 = 0 (erf ~ 1)
    assert ev.cost < straight - 0.1


def test_costates_from_multipliers_satisfy_the_pmp(peak_solution):
    out, ev = peak_solution
    assert ev.costate_source == "solver"
    p_rec = recover_costates(PEAK, out.trajectory, out.trajectory.t)
    assert np.abs(out.trajectory.p - p_rec).max() < 1e-3 * np.abs(p_rec).max() + 1e-4
    for k in ("L1", "L3", "L4", "L5", "L6", "L7"):
        assert ev.residuals[k] < 1e-4, (k, ev.residuals)


def test_mesh_check_on_the_paper_field():
    prob = paper_problem("paper-static")
    out = collocation(prob, mesh_check=True, bends=[]).solve(prob)
    assert out.status == "ok", out.message
    mc = out.info["mesh_check"]
    assert mc["converged_2N"] and abs(mc["rel_change"]) < 1e-4, mc


def test_time_varying_paper_field():
    prob = paper_problem("paper-time-varying", (-10.0, 0.0), (10.0, 5.0))
    out = collocation(prob).solve(prob)
    ev = score(prob, out)
    assert out.status == "ok" and ev.feasible, out.message
    assert ev.costate_source == "solver" and ev.residuals["L7"] < 1e-3


def test_forced_failure_is_failed_with_a_message():
    out = collocation(PEAK, max_iter=1).solve(PEAK)
    assert out.status == "failed"
    assert "no start converged" in out.message and "Maximum_Iterations_Exceeded" in out.message
    assert not score(PEAK, out).feasible


def test_unknown_option_is_rejected():
    with pytest.raises(ValueError, match="unknown"):
        collocation(PEAK, mesh=3)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mintex.solve", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


@pytest.mark.parametrize("field", ["paper-static", "paper-time-varying"])
def test_cli_on_paper_problems(tmp_path, field):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(paper_problem(field).to_json()))
    r = run_cli(str(path), "--solver", "collocation", "--preset", "fast")
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)
    assert rec["status"] == "ok" and rec["feasible"] and rec["costate_source"] == "solver"


def test_cli_failure_exits_1(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(PEAK.dumps())
    r = run_cli(str(path), "--solver", "collocation", "--option", "max_iter=1")
    assert r.returncode == 1, r.stderr
    rec = json.loads(r.stdout)
    assert rec["status"] == "failed" and "no start converged" in rec["message"]


def test_replay_check_rejects_chattering_headings():
    from mintex.methods.transcription import kinematic_miss
    from mintex.problem.trajectory import Trajectory

    start, goal = np.array([0.0, 0.0]), np.array([4.0, 0.0])  # v = 2: 2 s along x1
    t = np.linspace(0.0, 2.0, 201)
    x = np.column_stack([2.0 * t, 0 * t])
    assert kinematic_miss(UNIFORM, Trajectory(t, x, 0 * t), start, goal) < 1e-9
    # Node/midpoint headings alternating +-1 rad move the vehicle slower than v along x1.
    chatter = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    assert kinematic_miss(UNIFORM, Trajectory(t, x, chatter), start, goal) > 0.5  # tolerance: 0.01 m


def test_a_start_rejected_by_the_replay_is_solved_again_on_a_finer_mesh():
    """Trial 33 of the box-constrained time-varying benchmark: on N = 100 the cheapest extremal (J 4.7126) fails
    the heading replay by 2.9 cm and was rejected, leaving an extremal of 8.557; solved again on 4N from its
    own solution it replays to the goal.  reference polishes such a start on its fine mesh."""
    from mintex.physics.evaluate import score
    from mintex.problem.presets import paper_problem
    from mintex.run import solvers

    prob = paper_problem("paper-time-varying", (10.09963947, -7.07989127), (-10.04509641, 4.76173178))
    for name in ("collocation", "reference"):
        out = solvers.get(name)(prob, "fast" if name == "collocation" else None).run(prob)
        ev = score(prob, out)
        assert ev.feasible and ev.credited_cost == pytest.approx(4.71264, rel=1e-4), (name, out.message)
    off = solvers.get("collocation")(prob, "fast", {"refine": 0}).run(prob)
    assert score(prob, off).credited_cost > 8.5
