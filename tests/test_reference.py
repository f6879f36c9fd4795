"""`reference`: fast-marching seed + collocation polish; agrees with `collocation` on known answers."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mintex import solvers
from mintex.evaluate import score
from mintex.presets import paper_problem

pytest.importorskip("casadi")
pytest.importorskip("skfmm")

from tests.known_problems import PEAK, ROOT, UNIFORM  # noqa: E402

SMALL = {"N_fine": 200, "fmm_grid": 301}  # lighter than the defaults, to keep the tests fast


def reference(problem, **options):
    return solvers.get("reference")(problem, None, {**SMALL, **options})


def test_eikonal_travel_time_is_exact_on_a_uniform_field():
    from mintex.eikonal import seed_path

    path, cost = seed_path(UNIFORM, 201)
    exact = (UNIFORM.lam + 1.0) * UNIFORM.distance / UNIFORM.speed
    assert cost == pytest.approx(exact, rel=2e-3)
    d = (UNIFORM.xf - UNIFORM.x0) / UNIFORM.distance
    rel = path - UNIFORM.x0
    assert np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() < 0.1


def test_uniform_field_exact_cost_and_certificate():
    out = reference(UNIFORM).solve(UNIFORM)
    ev = score(UNIFORM, out)
    assert out.status == "ok", out.message
    assert ev.cost == pytest.approx((UNIFORM.lam + 1.0) * UNIFORM.distance / UNIFORM.speed, rel=1e-7)
    assert out.info["certified"] and abs(out.info["fmm_gap"]) < 5e-3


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


def test_time_varying_is_best_known_not_certified():
    prob = paper_problem("paper-time-varying", (-10.0, 0.0), (10.0, 5.0))
    out = reference(prob, bends=[0.3, -0.3]).solve(prob)
    assert out.status == "ok" and score(prob, out).feasible, out.message
    assert out.info["certified"] is False and "best-known" in out.message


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
