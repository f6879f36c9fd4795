"""Moving peaks (mintex.problem.motion) and the follow-up's drift-9 problem: the formula against an
independent transcription of the authors' code, its derivatives, the spec's checks, invariance, solvers
on it, the pair set and the yardstick's log reading (benchmarks/drift.py)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mintex.physics.scaling import rate_scale, rescaled, rotated
from mintex.problem import threat
from mintex.problem.loader import load_field_spec, loads_problem
from mintex.problem.pairs import load_pairs
from mintex.problem.presets import drift_field, drift_pairs, drift_problem
from mintex.problem.spec import Field, ProblemError

ROOT = Path(__file__).resolve().parent.parent
FAST = settings(max_examples=40, deadline=None, derandomize=True, database=None)
# The follow-up's utils_threat.py coefficient rows: centre x, centre y, spread x, spread y.
CX = [-13.86, -3.43, 11.3, -11.71, -2.42, 11.6, -10.76, 4.87, 11.45]
CY = [-12.28, -8.35, -10.04, -3.88, 4.29, -13.34, 10.17, 11.58, 8.24]
SX = [2.57, 4.92, 4.29, 1.3, 3.7, 3.38, 6.56, 3.21, 2.84]
SY = [3.45, 2.64, 1.76, 2.51, 2.93, 2.72, 2.91, 0.67, 1.26]


def authors_threat(x1, x2, t):
    """The follow-up's threat and gradient, transcribed term for term from their formula."""
    c = g1 = g2 = 0.0
    for m in range(9):
        a = 1.0 * (1 + 0.6 * np.sin(0.312 * t + 2 * m) + 0.4 * np.cos(1.75 * t + 3 * m))
        cx = CX[m] + 2.0 * (
            0.2 * np.sin(t + m) + 0.3 * np.sin(1.414 * t + 3 * m) + 0.5 * np.cos(1.732 * t + 2 * m)
        )
        cy = CY[m] + 2.0 * (
            0.6 * np.sin(t + m) + 0.1 * np.sin(1.414 * t + 3 * m) + 0.3 * np.cos(1.732 * t + 2 * m)
        )
        e = np.exp(-((x1 - cx) ** 2) / (2 * SX[m] ** 2) - ((x2 - cy) ** 2) / (2 * SY[m] ** 2))
        c, g1, g2 = c + a * e, g1 - (x1 - cx) / SX[m] ** 2 * a * e, g2 - (x2 - cy) / SY[m] ** 2 * a * e
    return c, g1, g2


rng = np.random.default_rng(3)
X = rng.uniform(-20, 20, size=(200, 2))
T = rng.uniform(0, 30, size=200)


def test_the_preset_is_the_follow_ups_field():
    f = drift_field()
    c, g1, g2 = authors_threat(X[:, 0], X[:, 1], T)
    np.testing.assert_allclose(threat.value(f, X[:, 0], X[:, 1], T), c, rtol=1e-12, atol=1e-15)
    mine = threat.gradient(f, X[:, 0], X[:, 1], T)
    np.testing.assert_allclose(mine[0], g1, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(mine[1], g2, rtol=1e-11, atol=1e-14)
    p = drift_problem()
    assert (p.speed, p.lam, p.box_constraint, p.goal) == (3.0, 0.0, False, (0.0, 0.0))
    assert load_field_spec("drift-9")[0] == p


def test_time_derivatives_and_hessian_match_finite_differences():
    """dc/dt carries the drift of the centres (the weights alone would miss it), and the Hessian and the
    time derivatives of the gradient that the PMP Jacobians use match differences of the first derivatives."""
    f, h = drift_field(), 1e-5
    x1, x2, t = X[:40, 0] / 2, X[:40, 1] / 2, T[:40]
    fd = (threat.value(f, x1, x2, t + h) - threat.value(f, x1, x2, t - h)) / (2 * h)
    ct = threat.time_derivative(f, x1, x2, t)
    np.testing.assert_allclose(ct, fd, rtol=1e-7, atol=1e-9)
    c, grad, hess, ct2, ctx, ctt = threat.second_derivatives(f, x1, x2, t)
    np.testing.assert_allclose(ct2, ct, rtol=1e-12, atol=1e-15)
    g = lambda a, b, s: np.array(threat.gradient(f, a, b, s))  # noqa: E731
    d = lambda a, b, s: threat.time_derivative(f, a, b, s)  # noqa: E731
    np.testing.assert_allclose(hess[0], (g(x1 + h, x2, t)[0] - g(x1 - h, x2, t)[0]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(hess[1], (g(x1, x2 + h, t)[0] - g(x1, x2 - h, t)[0]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(hess[2], (g(x1, x2 + h, t)[1] - g(x1, x2 - h, t)[1]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(ctx[0], (d(x1 + h, x2, t) - d(x1 - h, x2, t)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(ctx[1], (d(x1, x2 + h, t) - d(x1, x2 - h, t)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(ctt, (d(x1, x2, t + h) - d(x1, x2, t - h)) / (2 * h), atol=1e-7)


def _moving(terms=None, **peak):
    base = {
        "a0": 1.0,
        "center": [0.0, 0.0],
        "Lambda": [[1.0, 0.0], [0.0, 1.0]],
        "motion": {"amplitude": [["sin", 0.5, 1.0, 0.0]], "x1": [["cos", 1.0, 2.0, 0.5]]},
    }
    if terms is not None:
        base["motion"] = terms
    return {**base, **peak}


def _problem(field, lam=0.0):
    return {
        "workspace": [[-15, 15], [-15, 15]],
        "speed": 3.0,
        "lam": lam,
        "field": field,
        "start": [-10.0, 0.0],
        "goal": [10.0, 0.0],
    }


def test_a_moving_field_round_trips_through_json():
    p = loads_problem(
        json.dumps(
            _problem(
                {
                    "kind": "time_varying",
                    "base": 0.0,
                    "scale": 1.0,
                    "rbf": [_moving(), _moving(terms={}, center=[3.0, 1.0])],
                }
            )
        )
    )
    assert p.field.moving and p.field.rbf[1].motion.to_json() == {}
    assert loads_problem(p.dumps()) == p
    assert drift_problem().field == Field.from_json(drift_problem().field.to_json())
    # an empty motion is a fixed peak of weight a0
    fixed = loads_problem(
        json.dumps(
            _problem(
                {
                    "kind": "time_varying",
                    "base": 0.0,
                    "scale": 2.0,
                    "rbf": [_moving(terms={}, a0=1.5, center=[3.0, 1.0])],
                }
            )
        )
    )
    assert [fixed.field.threat([3.0, 1.0], t) for t in (0.0, 1.7, 9.0)] == [3.0, 3.0, 3.0]
    assert fixed.field.dt([4.0, 1.0], 2.0) == 0.0


@pytest.mark.parametrize(
    "field, key",
    [
        (
            {"kind": "static", "base": 1.0, "rbf": [_moving()]},
            "field.rbf[0].motion: moving peaks need kind time_varying",
        ),
        (
            {
                "kind": "time_varying",
                "base": 1.0,
                "rbf": [_moving(), {"a0": 1.0, "center": [1, 1], "Lambda": [[1, 0], [0, 1]]}],
            },
            "field.rbf[1]: every peak of a field with moving peaks needs a motion",
        ),
        (
            {"kind": "time_varying", "base": 1.0, "rbf": [_moving({"x2": [["tan", 1, 1, 0]]})]},
            "field.rbf[0].motion.x2[0]",
        ),
        (
            {"kind": "time_varying", "base": 1.0, "rbf": [_moving({"x1": [["sin", 1, float("nan"), 0]]})]},
            "field.rbf[0].motion.x1[0][2]",
        ),
        (
            {"kind": "time_varying", "base": 1.0, "rbf": [_moving({"x1": [["sin", 1, 1, 0]] * 17})]},
            "field.rbf[0].motion.x1: 17 terms; at most 16",
        ),
        (
            {"kind": "time_varying", "base": 1.0, "rbf": [_moving({"speed": []})]},
            "field.rbf[0].motion.speed: unknown key",
        ),
        ({"kind": "time_varying", "base": 1.0, "rbf": [_moving({"x1": {"sin": 1}})]}, "field.rbf[0].motion.x1"),
    ],
)
def test_malformed_motions_are_refused_by_key(field, key):
    with pytest.raises(ProblemError, match=key.replace("[", r"\[").replace("]", r"\]")):
        loads_problem(json.dumps(_problem(field, lam=1.0)))


def test_lam_zero_needs_a_field_that_stays_positive():
    """lam = 0 on base 0 is accepted for peaks whose weights never go negative (c > 0 everywhere, as
    drift-9's), refused where a weight can (1 - sum |A| < 0) and for a field of nothing but a base of 0."""
    ok = {"kind": "time_varying", "base": 0.0, "scale": 1.0, "rbf": [_moving()]}
    assert loads_problem(json.dumps(_problem(ok))).field.positive_peaks()
    negative = {**ok, "rbf": [_moving({"amplitude": [["sin", 1.5, 1.0, 0.0]]})]}
    with pytest.raises(ProblemError, match="field can go negative"):
        loads_problem(json.dumps(_problem(negative, lam=5.0)))
    with pytest.raises(ProblemError, match="lam = 0.0: lam \\+ \\(lower bound"):  # base 0.5: c >= 0, c = 0 reached
        loads_problem(json.dumps(_problem({**negative, "base": 0.5})))
    assert rate_scale(drift_problem()) == 1.0 and drift_problem().field.level == 1.0


points = st.tuples(st.floats(-15, 15), st.floats(-15, 15))


@FAST
@given(st.floats(1e-3, 1e3), st.floats(1e-3, 1e3), st.floats(1e-3, 1e3), points, st.floats(0, 30))
def test_the_drift_field_in_other_units_is_the_same_field(k, tau, r, x, t):
    prob = drift_problem((-10.0, 5.0))
    new = rescaled(prob, k, tau, r)
    assert new.field.threat(k * np.array(x), tau * t) == pytest.approx(
        r * prob.field.threat(np.array(x), t), rel=1e-9, abs=1e-300
    )
    assert rate_scale(new) == pytest.approx(r * rate_scale(prob), rel=1e-12)


def test_ponn_answers_alike_in_other_units_and_turned():
    """From (-10, -10) (the authors' best converged J = 2.1538): ponn's answer, in metres, in kilometres with
    minutes, and turned by a quarter, is one extremal, no dearer than theirs (its fast-marching start finds one
    that waits, J 1.3727)."""
    from mintex.physics.evaluate import score
    from mintex.run import solvers

    prob = drift_problem((-10.0, -10.0))
    costs = []
    for p in (prob, rescaled(prob, 1e-3, 1.0 / 60.0), rotated(prob, 1)):
        s = solvers.get("ponn")(p, "fast")
        ev = score(p, s.solve(p))
        assert ev.feasible
        costs.append(ev.credited_cost)
    assert costs[0] <= 2.1538 + 5e-5
    assert costs[1] == pytest.approx(costs[0] / 60.0, rel=1e-6) and costs[2] == pytest.approx(costs[0], rel=1e-6)


def test_gekko_skips_the_moving_field_with_a_reason():
    from mintex.run import solvers

    reason = solvers.get("shooting-gekko").skip(drift_problem())
    assert "static fields only" in reason


def test_the_pair_set_and_pair_files(tmp_path):
    pairs = drift_pairs()
    assert pairs.shape == (48, 2, 2) and not np.any(np.all(pairs[:, 0] == 0.0, axis=1))
    assert np.all(pairs[:, 1] == 0.0) and set(pairs[:, 0, 0]) == {-15.0, -10.0, -5.0, 0.0, 5.0, 10.0, 15.0}
    prob = drift_problem()
    assert np.array_equal(load_pairs("drift-9", prob), pairs)
    good = tmp_path / "pairs.json"
    good.write_text(json.dumps([[[-10, 0], [10, 0]], [[0, -5], [0, 5]]]))
    assert load_pairs(str(good), prob).shape == (2, 2, 2)
    for text, msg in (
        ("[]", "non-empty"),
        ("[[[0, 0], [20, 0]]]", r"pair \[0\]: goal = \[20.0, 0.0\]: outside"),
        ("[[[0, 0]]]", r"pair \[0\] = .*expected"),
        ("{", "malformed JSON"),
    ):
        good.write_text(text)
        with pytest.raises(ProblemError, match=msg):
            load_pairs(str(good), prob)
    with pytest.raises(ProblemError, match="neither a JSON file nor a named pair set"):
        load_pairs("no-such-set", prob)


def _compare_drift(out, *args, cwd=ROOT):
    """``python -m mintex.compare --field drift-9 --solvers ponn --out OUT ARGS`` in its own process."""
    cmd = [sys.executable, "-m", "mintex.compare", "--field", "drift-9", "--solvers", "ponn", "--out", str(out)]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--pairs", "missing.json"], "--pairs missing.json: cannot read"),
        (["--pairs", "drift-9", "--trials", "49"], "--trials 49: --pairs drift-9 holds 48 pairs"),
        (["--pairs", "drift-9", "--goal", "0", "0"], "--pairs and --goal: choose one"),
    ],
)
def test_compare_refuses_bad_pairs_in_one_line(tmp_path, extra, message):
    proc = _compare_drift(tmp_path / "run", *extra, cwd=tmp_path)
    assert proc.returncode == 2 and message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_compare_runs_given_pairs_and_resumes_only_the_same_set(tmp_path):
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps([[[-10, -10], [0, 0]], [[-15, -15], [0, 0]]]))
    out = tmp_path / "run"
    proc = _compare_drift(out, "--no-progress", "--pairs", str(pairs), "--trials", "1")
    assert proc.returncode == 0, proc.stderr
    stored = json.loads((out / "pairs.json").read_text())
    assert stored == [[[-10.0, -10.0], [0.0, 0.0]]]
    proc = _compare_drift(out, "--no-progress", "--pairs", str(pairs), "--resume")
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads((out / "pairs.json").read_text())) == 2
    pairs.write_text(json.dumps([[[-5, -10], [0, 0]], [[-15, -15], [0, 0]]]))
    proc = _compare_drift(out, "--no-progress", "--pairs", str(pairs), "--resume")
    assert proc.returncode == 2 and "--resume: pairs differs" in proc.stderr


LOG = """=== Solver Run: NN Initial Guess ===
Initial cost guess: 4.1835
Runtime: 1.7530 s
Number of iterations: 32
Initial guess:\t[5.1881 0.1028 0.1207]
Solution (ans):\t[-1.6747e-08  6.7805e-01  1.4310e-01]
Residual (integration(ans)):\t[-10.     -10.      -1.0927]
Final state:\t[-1.0000e+01 -1.0000e+01  6.7805e-01  1.4310e-01  1.6517e-08]

 ~~~~~~~~~~~~~~~~~~~

=== Solver Run: Random Initial Guess ===
Runtime: 22.9540 s
Number of iterations: 77
Initial guess:\t[ 8.1137 -0.3512  0.8402]
Solution (ans):\t[-5.8466 -0.1254 -0.3018]
Residual (integration(ans)):\t[ 1.6798e-08 -1.9867e-08  5.6720e-10]
Final state:\t[ 5.4482e-09 -7.4942e-09 -1.4903e-02 -4.1203e-02  2.1538e+00]

 ~~~~~~~~~~~~~~~~~~~

=== Solver Run: Random Initial Guess ===
Runtime: 158.9017 s
Number of iterations: 200
Initial guess:\t[ 7.7031  0.721  -0.5903]
Solution (ans):\t[ 9.2914  0.4804 -0.1538]
Residual (integration(ans)):\t[ 2e-05 -0.0058e-3 -0.1215e-4]
Final state:\t[ 0.0062 -0.0058 -0.0232 -0.0345  4.4624]

 ~~~~~~~~~~~~~~~~~~~

"""


def test_the_authors_logs_are_read_run_by_run():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import drift

    runs = drift.parse_log(LOG)
    assert [r["seed"] for r in runs] == ["network", "random", "random"]
    assert runs[0]["initial_cost"] == 4.1835 and math.isnan(runs[1]["initial_cost"])
    assert [r["converged"] for r in runs] == [False, True, False]  # the last stopped at their 200 limit
    assert runs[1]["negative_tf"] and runs[1]["J"] == 2.1538 and runs[1]["tf"] == -5.8466


def test_the_committed_table_of_their_runs():
    """authors_runs.csv, as committed: 14 runs per start, and on the 48 real starts (their goal excluded)
    34 with a converged run, none on (5, 0), (10, 0), (15, 15) or (-10, 0); the best J 0.1127 to 4.545."""
    import pandas as pd

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import drift

    runs = pd.read_csv(ROOT / "benchmarks" / "data" / "drift9" / "authors_runs.csv")
    assert set(runs.groupby(["x0", "y0"]).size()) == {14} and len(runs) == 49 * 14
    best = drift.authors_best(runs)
    best.pop((0.0, 0.0))
    converged = {k for k, v in best.items() if v["converged"]}
    assert len(converged) == 34 and not converged & {(5.0, 0.0), (10.0, 0.0), (15.0, 15.0), (-10.0, 0.0)}
    js = [best[k]["J"] for k in converged]
    assert min(js) == 0.11267 and max(js) == 4.5451


def test_fast_marching_stays_finite_on_a_field_without_a_base():
    """Far from every drift-9 peak c falls to 1e-10; the seed's running cost is floored, so the travel time is
    finite everywhere (scikit-fmm returned NaN at the far edge before) and the seed path reaches the goal."""
    from mintex.physics import eikonal
    from mintex.physics.scaling import nondimensional
    from mintex.problem.domain import grid_points, solve_domain

    prob = nondimensional(drift_problem((-15.0, -10.0)))[0]
    box = solve_domain(prob)
    tt = eikonal.travel_time(prob, grid_points(301, prob.workspace, box), box=box)
    assert np.isfinite(tt.T).all()
    path, cost = eikonal.seed_path(prob, 101)
    assert np.allclose(path[-1], prob.goal) and np.isfinite(cost)
    assert eikonal.mean_field(prob.field).kind == "static" and not eikonal.mean_field(prob.field).moving
