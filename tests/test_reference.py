"""`reference`: fast-marching seed + collocation polish; agrees with `collocation` on known answers;
its lower bound (mintex.physics.lower_bound) stays below known and found costs."""

import json
import subprocess
import sys

import casadi  # noqa: E402,F401 - a declared dependency: missing fails
import numpy as np
import pytest
import skfmm  # noqa: E402,F401 - a declared dependency: missing fails

from mintex.physics import eikonal
from mintex.physics.evaluate import score
from mintex.physics.lower_bound import bound_from, hessian_bound, interpolant, lower_bound, triangle_rates
from mintex.problem.presets import paper_problem
from mintex.problem.spec import RBF, Field, Problem
from mintex.run import solvers
from tests.known_problems import PEAK, ROOT, UNIFORM, WS  # noqa: E402

SMALL = {"N_fine": 200, "fmm_grid": 301}  # lighter than the defaults, to keep the tests fast


def reference(problem, **options):
    return solvers.get("reference")(problem, None, {**SMALL, **options})


def test_eikonal_travel_time_is_exact_on_a_uniform_field():
    from mintex.physics.eikonal import seed_path

    path, cost = seed_path(UNIFORM, 201)
    exact = (UNIFORM.lam + 1.0) * UNIFORM.distance / UNIFORM.speed
    assert cost == pytest.approx(exact, rel=2e-3)
    d = (UNIFORM.xf - UNIFORM.x0) / UNIFORM.distance
    rel = path - UNIFORM.x0
    assert np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() < 0.1


def test_uniform_field_exact_cost_and_certificate():
    out = reference(UNIFORM).solve(UNIFORM)
    ev = score(UNIFORM, out)
    exact = (UNIFORM.lam + 1.0) * UNIFORM.distance / UNIFORM.speed
    assert out.status == "ok", out.message
    assert ev.cost == pytest.approx(exact, rel=1e-7)
    assert abs(out.info["fmm_gap"]) < 5e-3
    # The bound reaches the exact optimum here (the straight-line bound is exact on a uniform field).
    assert out.info["lower_bound"] <= exact and abs(out.info["certified_gap"]) < 1e-6
    assert "certified within" in out.message


def test_symmetric_peak_agrees_with_collocation():
    ref = reference(PEAK).solve(PEAK)
    col = solvers.get("collocation")(PEAK, None, {}).solve(PEAK)
    er, ec = score(PEAK, ref), score(PEAK, col)
    assert ref.status == "ok" and er.feasible, ref.message
    assert ec.cost == pytest.approx(er.cost, rel=1e-4)
    assert er.cost <= ec.cost * (1 + 1e-5)  # the reference is never beaten
    x2 = ref.trajectory.x[:, 1]
    assert np.abs(x2).max() > 1.0 and abs(x2.max() + x2.min()) > 1.0  # a one-sided detour
    assert abs(ref.info["fmm_gap"]) < 1e-2  # grid estimate of the optimum matches the polish


def test_time_varying_is_best_known_without_a_bound():
    prob = paper_problem("paper-time-varying", (-10.0, 0.0), (10.0, 5.0))
    out = reference(prob, bends=[0.3, -0.3]).solve(prob)
    assert out.status == "ok" and score(prob, out).feasible, out.message
    assert out.info["lower_bound"] is None and "best-known" in out.message and "certified" not in out.message
    with pytest.raises(ValueError, match="static fields only"):
        lower_bound(prob, n=51)


def _grid_bound(problem, n):
    """(the grid part of the bound, T_I(start) - T_I(goal)) from plain fast marching on n x n."""
    tt = eikonal.travel_time(problem, n)
    c = problem.field.threat(np.stack(np.meshgrid(tt.g1, tt.g2), -1))
    value, _, _ = bound_from(problem, tt.T, tt.g1, tt.g2, triangle_rates(problem, tt.g1, tt.g2, c))
    main = np.zeros((n - 1, n - 1), bool)
    raw = interpolant(tt.T, tt.g1, tt.g2, main, problem.x0) - interpolant(tt.T, tt.g1, tt.g2, main, problem.xf)
    return value, raw


def test_grid_bound_is_below_the_exact_optimum_on_a_uniform_field():
    exact = (UNIFORM.lam + 1.0) * UNIFORM.distance / UNIFORM.speed
    value, raw = _grid_bound(UNIFORM, 301)
    assert raw > exact  # fast marching overestimates: T itself is no bound, the scaling is needed
    assert exact * (1 - 1e-2) < value <= exact


def test_hessian_slack_is_needed_where_c_dips_between_grid_nodes():
    # Narrow peaks on every node of an 11 x 11 grid: c = 6 at the nodes, ~1 on the lines between.
    nodes = np.linspace(-15.0, 15.0, 11)
    peaks = tuple(RBF(1.0, (float(a), float(b)), ((1 / 0.09, 0.0), (0.0, 1 / 0.09))) for a in nodes for b in nodes)
    prob = Problem(WS, 10.0, 0.0, Field("static", peaks, 1.0, 5.0), (-13.5, 1.5), (13.5, 1.5))
    s = np.linspace(0.0, 27.0, 20001)  # the straight path along x2 = 1.5, between two rows of peaks
    line = np.stack([s - 13.5, np.full_like(s, 1.5)], -1)
    upper = float(np.trapezoid((prob.lam + prob.field.threat(line)) / prob.speed, s))
    assert upper < 2.71
    assert lower_bound(prob, n=11, iterations=0).value <= upper  # min of the vertex values alone: 13.7


def test_hessian_bound_holds_on_a_random_anisotropic_field():
    from mintex.problem.presets import random_field

    field = random_field(5)
    rng = np.random.default_rng(0)
    q = rng.uniform(-15, 15, size=(200, 2))
    bound = hessian_bound(field, q[:, 0], q[:, 1], 0.5)
    radius, angle = 0.5 * np.sqrt(rng.uniform(size=200)), rng.uniform(0, 2 * np.pi, size=200)
    x = q + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], -1)  # a point in each disc
    e = 1e-4  # central differences of the exact gradient
    cols = [(field.gradient(x + e * d) - field.gradient(x - e * d)) / (2 * e) for d in np.eye(2)]
    H = np.stack(cols, -1)
    norms = np.linalg.norm(0.5 * (H + np.swapaxes(H, 1, 2)), 2, axis=(1, 2))
    assert np.all(norms <= bound * (1 + 1e-6) + 1e-9)
    assert norms.max() > 1.0  # some points are near a peak: the check is not vacuous


@pytest.mark.parametrize("field", ["paper-static", "random:3"])
def test_bound_is_below_the_reference_cost(field):
    prob = paper_problem(field)
    out = reference(prob, N=60, N_fine=120, polish=1).solve(prob)
    ev = score(prob, out)
    assert out.status == "ok" and ev.feasible, out.message
    assert out.info["lower_bound"] <= ev.credited_cost
    assert 0.0 < out.info["certified_gap"] < 5e-2  # 301 x 301 grid: a few per cent (0.6 % at 601)
    assert "certified within" in out.message


def test_forced_failure_is_failed_with_a_message():
    out = reference(PEAK, max_iter=1).solve(PEAK)
    assert out.status == "failed" and "no start converged" in out.message


@pytest.mark.parametrize("field", ["paper-static", "paper-time-varying"])
def test_cli_on_paper_problems(tmp_path, field):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(paper_problem(field).to_json()))
    args = [str(path), "--solver", "reference", "--option", "N_fine=150", "--option", "fmm_grid=201",
            "--option", "bends=[0.3]"]
    r = subprocess.run([sys.executable, "-m", "mintex.solve", *args], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)
    assert rec["status"] == "ok" and rec["feasible"]
