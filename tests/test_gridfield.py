"""Gridded threat fields (mintex.problem.gridfield, mintex.problem.gridmaps): the spline's backends against each
other and
finite differences, interpolation and clamping, the coefficient lower bound, bad maps refused in one
line (and a fuzz of the grid object), the sampled paper field solved at the analytic cost, the
invariances, the example map end to end."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mintex.physics.evaluate import score
from mintex.physics.scaling import Symmetry
from mintex.problem import threat
from mintex.problem.gridfield import Grid
from mintex.problem.loader import load_problem, problem_from_json
from mintex.problem.presets import field_preset, paper_problem
from mintex.problem.spec import Field, Problem, ProblemError
from mintex.run import solvers
from tests.known_problems import ROOT, WS

RNG = np.random.default_rng(7)


def wavy(n1=13, n2=11, frames=None):
    """A smooth static or time-varying test grid slightly larger than the workspace."""
    g1, g2 = np.linspace(-16, 16, n1), np.linspace(-16, 17, n2)
    X1, X2 = np.meshgrid(g1, g2)
    base = 2.0 + np.sin(X1 / 4.0) * np.cos(X2 / 5.0) + 0.5 * np.exp(-((X1 - 3) ** 2 + X2 ** 2) / 30)
    if frames is None:
        return Field("static", (), 0.5, 1.5, Grid((-16.0, 16.0), (-16.0, 17.0), base))
    ts = np.linspace(0.0, 4.0, frames)
    vals = np.stack([base * (1.0 + 0.3 * np.sin(1.3 * t + X1 / 7.0)) for t in ts])
    return Field("time_varying", (), 0.5, 1.5, Grid((-16.0, 16.0), (-16.0, 17.0), vals, tuple(ts)))


FIELDS = {"static": wavy(), "time_varying": wavy(frames=7)}


def points(n=60):
    p = RNG.uniform([-15, -15], [15, 15], (n, 2))
    return p[:, 0], p[:, 1], RNG.uniform(0.0, 4.0, n)


@pytest.mark.parametrize("kind", ["static", "time_varying"])
def test_numpy_torch_and_casadi_give_the_same_values_and_derivatives(kind):
    import casadi as ca
    import torch

    f = FIELDS[kind]
    x1, x2, t = points()
    want = [threat.value(f, x1, x2, t), *threat.gradient(f, x1, x2, t), threat.time_derivative(f, x1, x2, t)]
    tx = [torch.tensor(v, dtype=torch.float64) for v in (x1, x2, t)]
    got = [threat.value(f, *tx), *threat.gradient(f, *tx), threat.time_derivative(f, *tx)]
    assert max(np.abs(g.numpy() - w).max() for g, w in zip(got, want)) <= 1e-10
    c, g1, g2, ct = threat.derivatives(f, *tx)  # the PINN losses' entry point
    assert np.abs(g1.numpy() - want[1]).max() <= 1e-10 and np.abs(ct.numpy() - want[3]).max() <= 1e-10
    X = ca.MX.sym("X", 3, x1.size)
    fun = ca.Function("f", [X], [threat.value(f, X[0, :], X[1, :], X[2, :]),
                                 *threat.gradient(f, X[0, :], X[1, :], X[2, :]),
                                 threat.time_derivative(f, X[0, :], X[1, :], X[2, :])])
    out = fun(np.vstack([x1, x2, t]))
    assert max(np.abs(np.asarray(o).ravel() - w).max() for o, w in zip(out, want)) <= 1e-10
    # torch's autograd of the value agrees with the explicit gradient
    p = [v.clone().requires_grad_(True) for v in tx]
    d = torch.autograd.grad(threat.value(f, *p).sum(), p[:2])
    assert max(np.abs(d[i].numpy() - want[1 + i]).max() for i in (0, 1)) <= 1e-10


@pytest.mark.parametrize("kind", ["static", "time_varying"])
def test_every_derivative_of_the_fused_evaluation_matches_casadis_derivative_spline(kind):
    """evaluate_many differentiates the B-spline basis; casadi.bspline evaluates the derivative spline
    (differenced coefficients, one degree lower): two constructions, one answer, up to order 2 per axis."""
    import casadi as ca
    import torch

    sp = FIELDS[kind].grid.spline
    x1, x2, t = points()
    orders = [o for o in np.ndindex(3, 3, 3) if sum(o) <= 3 and (kind == "time_varying" or not o[2])]
    got = sp.evaluate_many(x1, x2, t, orders)
    tgot = sp.evaluate_many(*(torch.tensor(v) for v in (x1, x2, t)), orders)
    X = ca.MX.sym("X", 3, x1.size)
    fun = ca.Function("f", [X], [sp.casadi(X[0, :], X[1, :], X[2, :], o) for o in orders])
    for o, g, tg, w in zip(orders, got, tgot, fun(np.vstack([x1, x2, t]))):
        w = np.asarray(w).ravel()
        scale = max(1.0, np.abs(w).max())
        assert np.abs(g - w).max() <= 1e-10 * scale and np.abs(tg.numpy() - w).max() <= 1e-10 * scale, o


@pytest.mark.parametrize("kind", ["static", "time_varying"])
def test_derivatives_agree_with_finite_differences(kind):
    f = FIELDS[kind]
    x1, x2, t = points()
    h = 1e-5
    c, (c1, c2), (c11, c12, c22), ct, (ct1, ct2), ctt = threat.second_derivatives(f, x1, x2, t)
    fd = lambda fn, dx, dy, dt: (fn(x1 + dx, x2 + dy, t + dt) - fn(x1 - dx, x2 - dy, t - dt)) / (2 * h)  # noqa: E731
    val = lambda a, b, s: threat.value(f, a, b, s)  # noqa: E731
    g1 = lambda a, b, s: threat.gradient(f, a, b, s)[0]  # noqa: E731
    g2 = lambda a, b, s: threat.gradient(f, a, b, s)[1]  # noqa: E731
    checks = [(c1, fd(val, h, 0, 0)), (c2, fd(val, 0, h, 0)), (c11, fd(g1, h, 0, 0)), (c12, fd(g1, 0, h, 0)),
              (c22, fd(g2, 0, h, 0))]
    if kind == "time_varying":
        dc = lambda a, b, s: threat.time_derivative(f, a, b, s)  # noqa: E731
        checks += [(ct, fd(val, 0, 0, h)), (ct1, fd(g1, 0, 0, h)), (ct2, fd(g2, 0, 0, h)), (ctt, fd(dc, 0, 0, h))]
    for exact, approx in checks:
        assert np.abs(exact - approx).max() <= 1e-6 * max(1.0, np.abs(exact).max())


def test_the_spline_interpolates_the_values_and_is_clamped_outside():
    f = FIELDS["static"]
    g1, g2 = f.grid.axes()
    X1, X2 = np.meshgrid(g1, g2)
    assert np.abs(threat.value(f, X1, X2) - (0.5 + 1.5 * f.grid.values)).max() <= 1e-12
    inside = threat.value(f, np.array([16.0, -16.0]), np.array([3.0, 17.0]))
    outside = threat.value(f, np.array([40.0, -99.0]), np.array([3.0, 50.0]))
    assert np.array_equal(inside, outside)
    g1o, g2o = threat.gradient(f, np.array([40.0]), np.array([3.0]))
    assert g1o[0] == 0.0 and g2o[0] != 0.0  # along the clamped coordinate only
    ft = FIELDS["time_varying"]
    assert threat.value(ft, 1.0, 2.0, 9.0) == threat.value(ft, 1.0, 2.0, 4.0)  # held after the last frame
    assert threat.time_derivative(ft, 1.0, 2.0, 9.0) == 0.0


def test_the_coefficient_bound_lies_below_the_field_on_every_square():
    from mintex.physics.lower_bound import grid_square_rates

    prob = Problem(WS, 10.0, 0.1, FIELDS["static"], (-10.0, -10.0), (10.0, 8.0))
    g = np.linspace(-15, 15, 47)
    rates = grid_square_rates(prob, g, g)
    assert rates.shape == (46, 46)
    fine = np.linspace(0, 1, 9)
    for j, i in [(0, 0), (10, 20), (45, 45), (30, 3)]:
        u1, u2 = np.meshgrid(g[i] + fine * (g[i + 1] - g[i]), g[j] + fine * (g[j + 1] - g[j]))
        true = (prob.lam + threat.value(prob.field, u1, u2)) / prob.speed
        assert rates[j, i] <= true.min() + 1e-15
    assert prob.field.lower_bound() <= threat.value(prob.field, *np.meshgrid(g, g)).min()


# ----------------------------------------------------------------- bad maps
def grid_problem(**grid):
    g = {"x1": [-15, 15], "x2": [-15, 15], "values": (np.ones((5, 6)) + 1).tolist(), **grid}
    return {"workspace": [[-15, 15], [-15, 15]], "speed": 10, "lam": 0.0,
            "field": {"kind": "static", "grid": g}, "start": [-10, -10], "goal": [10, 8]}


ONES = [[1.0] * 6] * 4
BAD = {
    "nan": (grid_problem(values=ONES + [[1.0, float("nan"), 1, 1, 1, 1]]), r"field.grid.values: NaN at"),
    "inf": (grid_problem(values=ONES + [[1.0, float("inf"), 1, 1, 1, 1]]), r"field.grid.values: inf at"),
    "non-positive": (grid_problem(values=(np.zeros((5, 6))).tolist()), r"lam \+ c can reach 0 <= 0"),
    "shape": (grid_problem(x1=np.linspace(-15, 15, 7).tolist()), r"grid.x1: 7 points, but the values have 6"),
    "not increasing": (grid_problem(x2=[15, -15]), r"field.grid.x2: not increasing"),
    "not uniform": (grid_problem(x1=[-15, -10, -5, 0, 10, 15]), r"field.grid.x1: not uniform"),
    "few points": (grid_problem(values=ONES[:3]), r"3 points along x2 \(rows\); at least 4"),
    "not covering": (grid_problem(x1=[-14, 15]), r"field.grid.x1 = \[-14.0, 15.0\]: does not cover"),
    "ragged": (grid_problem(values=ONES + [[1.0] * 5]), r"rows of unequal length"),
    "times": ({**grid_problem(), "field": {"kind": "time_varying", "grid": {
        "x1": [-15, 15], "x2": [-15, 15], "values": np.ones((4, 5, 5)).tolist(), "times": [0, 1, 1, 2]}}},
              r"field.grid.times: not increasing"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_map_is_refused_in_one_line_naming_the_defect(case):
    obj, pattern = BAD[case]
    with pytest.raises(ProblemError, match=pattern) as exc:
        problem_from_json(json.loads(json.dumps(obj)), "map.json")
    assert str(exc.value).startswith("map.json: ") and "\n" not in str(exc.value)


def test_bad_map_files_exit_2_with_one_line_and_write_nothing(tmp_path, monkeypatch):
    from mintex.problem import gridmaps

    def run(problem, *files):
        path = tmp_path / "p.json"
        path.write_text(json.dumps(problem))
        for name, data in files:
            (tmp_path / name).write_bytes(data)
        out = tmp_path / "plot.png"
        r = subprocess.run([sys.executable, "-m", "mintex.solve", str(path), "--solver", "collocation",
                            "--plot", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
        assert not out.exists()
        return r.stderr

    nan = np.ones((5, 6))
    nan[2, 3] = np.nan
    import io
    buf = io.BytesIO()
    np.save(buf, nan)
    assert "field.grid.values: NaN at index [2, 3]" in run(grid_problem(values="v.npy"), ("v.npy", buf.getvalue()))
    assert "values file v.txt: must end in .npy or .csv" in run(grid_problem(values="v.txt"), ("v.txt", b"1"))
    assert "values file w.csv: cannot read" in run(grid_problem(values="w.csv"))
    assert "must be a path inside the problem file's folder" in run(grid_problem(values="../v.npy"))
    monkeypatch.setattr(gridmaps, "MAX_VALUES_BYTES", 10)
    with pytest.raises(ProblemError, match=r"values file big.csv: larger than"):
        (tmp_path / "big.csv").write_text("1,2,3,4\n" * 4)
        (tmp_path / "q.json").write_text(json.dumps(grid_problem(values="big.csv")))
        load_problem(tmp_path / "q.json")


def test_a_values_file_beside_the_problem_loads_as_inline_values(tmp_path):
    vals = 1.0 + RNG.uniform(size=(6, 7))
    np.savetxt(tmp_path / "v.csv", vals, delimiter=",")
    np.save(tmp_path / "v.npy", vals)
    inline = problem_from_json(grid_problem(values=vals.tolist()))
    for name in ("v.csv", "v.npy"):
        (tmp_path / "p.json").write_text(json.dumps(grid_problem(values=name)))
        prob = load_problem(tmp_path / "p.json")
        assert np.allclose(prob.field.grid.values, inline.field.grid.values, rtol=1e-15, atol=0)
        assert problem_from_json(prob.to_json()) == prob  # written back inline, read back equal


GRID_PATHS = [("x1",), ("x1", 0), ("x2",), ("x2", 1), ("values",), ("values", 0), ("values", 0, 0)]


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(GRID_PATHS), st.none() | st.booleans() | st.integers(-3, 3) | st.floats()
       | st.text(max_size=6) | st.lists(st.floats(), max_size=5) | st.sampled_from([[], {}, [[1.0]], "v.npy"]))
def test_an_arbitrary_value_anywhere_in_a_grid_raises_only_problem_error(path, value):
    obj = copy.deepcopy(grid_problem())
    node = obj["field"]["grid"]
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    try:
        prob = problem_from_json(obj, "f.json")
    except ProblemError as exc:
        assert "\n" not in str(exc)
        return
    assert problem_from_json(prob.to_json()) == prob


# ----------------------------------------------------------------- solvers on gridded fields
def test_collocation_and_reference_give_the_analytic_cost_on_the_sampled_paper_field():
    """The analytic optimum is collocation's on the peaks (reference agrees with it to 1e-6 there:
    tests/test_box_constraint.py)."""
    analytic = paper_problem("paper-static").with_box_constraint(False)
    gridded = paper_problem(field_preset("grid:paper-static@181")).with_box_constraint(False)
    best = score(analytic, solvers.get("collocation")(analytic, None, {}).run(analytic)).cost
    for name in ("collocation", "reference"):
        out = solvers.get(name)(gridded, None, {}).run(gridded)
        ev = score(gridded, out)
        assert out.status == "ok" and ev.feasible, (name, out.message)
        assert abs(ev.cost - best) <= 1e-3 * best, name
        if name == "reference":
            assert out.info["lower_bound"] <= ev.cost


def test_collocation_gives_the_analytic_cost_on_the_sampled_time_varying_field():
    analytic = paper_problem("paper-time-varying", (-10.0, 5.0), (9.0, -6.0)).with_box_constraint(False)
    gridded = paper_problem(field_preset("grid:paper-time-varying@121"), (-10.0, 5.0),
                            (9.0, -6.0)).with_box_constraint(False)
    a, g = (score(p, solvers.get("collocation")(p, None, {}).run(p)) for p in (analytic, gridded))
    assert a.feasible and g.feasible
    assert abs(g.cost - a.cost) <= 1e-3 * a.cost


def test_gekko_skips_a_gridded_field_with_its_reason():
    prob = paper_problem(FIELDS["static"])
    assert "Gekko's bspline" in solvers.get("shooting-gekko").skip(prob)


@pytest.mark.parametrize("sym", [Symmetry(k=4.0), Symmetry(turns=1), Symmetry(turns=2, mirror=True),
                                 Symmetry(k=0.25, turns=3, reverse=True)], ids=str)
def test_collocation_is_invariant_under_units_turns_and_mirrors_on_a_gridded_field(sym):
    prob = Problem(WS, 10.0, 0.2, FIELDS["static"], (-9.0, -7.0), (8.0, 9.0), False)
    base = score(prob, solvers.get("collocation")(prob, None, {}).run(prob)).cost
    moved = sym(prob)
    here, there = threat.value(moved.field, *moved.start), threat.value(prob.field, *prob.start)
    assert sym.reverse or np.isclose(here, there, rtol=1e-12)
    cost = score(moved, solvers.get("collocation")(moved, None, {}).run(moved)).cost
    assert abs(cost - base) <= 1e-6 * base


def test_the_example_map_solves_from_a_fresh_clone(tmp_path):
    out = tmp_path / "radar.png"
    r = subprocess.run([sys.executable, "-m", "mintex.solve", "examples/radar.json", "--solver", "collocation",
                        "--plot", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout)
    assert row["status"] == "ok" and row["feasible"] and out.stat().st_size > 1000
    from mintex.problem.gridmaps import radar_map

    # The stored map is radar_map()'s, to an ulp: numpy's vectorized exp rounds differently on some CPUs
    # (1 ulp on 169 of 32,761 values on an AMD EPYC, 2026-12-24).
    stored = load_problem(f"{ROOT}/examples/radar.json").field.grid.values
    np.testing.assert_allclose(stored, radar_map().grid.values, rtol=1e-14, atol=0)


@pytest.mark.parametrize("kind", ["static", "time_varying"])
def test_the_pinn_and_its_polish_train_and_solve_on_a_gridded_field(kind):
    """The torch spline carries the PINN's gradients; the polished extremal matches collocation."""
    prob = Problem(WS, 10.0, 0.2, FIELDS[kind], (-9.0, -7.0), (8.0, 9.0), False)
    out = solvers.get("pinn-shooting")(prob, "smoke", {}).run(prob)
    assert out.status == "ok" and out.info["answer"] == "polished", out.message
    ev = score(prob, out)
    ref = score(prob, solvers.get("collocation")(prob, None, {}).run(prob))
    assert ev.feasible and abs(ev.cost - ref.cost) <= 1e-4 * ref.cost


def test_ponn_converges_on_the_radar_map_with_its_grid_check_tolerance():
    """Radar pair 0 of the benchmark: the spline's floor keeps every start's check residual above 1e-5
    (the analytic fields' check_tol), and check_tol_grid accepts the optimum (collocation's cost)."""
    from mintex.compare import make_pairs
    from mintex.problem.pairs import default_min_separation

    field = load_problem(f"{ROOT}/examples/radar.json").with_box_constraint(False)
    (start, goal), = make_pairs(field, 1, 0, default_min_separation(field.workspace), None)
    prob = field.with_endpoints(start, goal)
    ponn = solvers.get("ponn")
    tight = ponn(prob, "fast", {"check_tol_grid": 1e-5}).run(prob)
    assert tight.status == "failed" and "no start converged" in tight.message
    out = ponn(prob, "fast", {}).run(prob)
    ev, ref = score(prob, out), score(prob, solvers.get("collocation")(prob, None, {}).run(prob))
    assert out.status == "ok" and ev.feasible, out.message
    assert abs(ev.cost - ref.cost) <= 1e-4 * ref.cost


def test_shooting_scipy_returns_the_joined_multiple_shooting_extremal_where_single_shooting_cannot_hold_it():
    """Radar pair 1 of the benchmark: the single-arc polish of the multiple-shooting seed lands metres
    off the goal (a loop through both discs was the answer, J 11.6); the joined arcs are the optimum."""
    from mintex.compare import make_pairs
    from mintex.problem.pairs import default_min_separation

    field = load_problem(f"{ROOT}/examples/radar.json").with_box_constraint(False)
    start, goal = make_pairs(field, 2, 0, default_min_separation(field.workspace), None)[1]
    prob = field.with_endpoints(start, goal)
    out = solvers.get("shooting-scipy")(prob, None, {}).run(prob)
    assert out.status == "ok" and out.info["answer"] == "multiple shooting", out.message
    assert "arcs joined" in out.message
    ev, ref = score(prob, out), score(prob, solvers.get("collocation")(prob, None, {}).run(prob))
    assert ev.feasible and ev.terminal_miss < 1e-4
    assert abs(max(ev.cost, ev.flown_cost) - ref.cost) <= 1e-5 * ref.cost


@pytest.mark.parametrize("name", ["pinn-pair", "nn-pair"])
def test_the_conditioned_networks_train_and_answer_on_a_gridded_field(name):
    """A small training (fast-marching teacher on the sampled field, the torch spline in the PMP
    losses): it runs and answers with a usable trajectory."""
    import torch

    torch.set_num_threads(1)
    prob = Problem(WS, 10.0, 0.2, FIELDS["static"], (-9.0, -7.0), (8.0, 9.0), False)
    small = {"warm_epochs": 30, "warm_batch": 16, "warm_goals": 2, "warm_paths": 32, "warm_grid": 41}
    opts = {**small, **({"epochs": 10} if name.startswith("pinn") else {})}
    out = solvers.get(name)(prob, "smoke", opts).run(prob)
    assert out.status == "ok", out.message
    assert out.trajectory.check() is None and np.isfinite(score(prob, out).cost)


def test_the_grid_limit_on_magnitudes_is_the_problems():
    from mintex.problem import gridfield
    from mintex.problem import spec as problem

    assert gridfield.MAX_MAGNITUDE == problem.MAX_MAGNITUDE


def test_a_map_smaller_than_the_unconstrained_domain_is_warned_about(tmp_path):
    from mintex.problem.domain import grid_margin_warning

    small = Field("static", (), 1.0, 1.0, Grid((-15.0, 15.0), (-15.0, 15.0), np.ones((8, 8))))
    prob = Problem(WS, 10.0, 0.0, small, (-10.0, -10.0), (10.0, 8.0), box_constraint=False)
    assert "field.grid covers [-15.0, 15.0] x [-15.0, 15.0]" in grid_margin_warning(prob)
    assert grid_margin_warning(prob.with_box_constraint(True)) is None  # the box: paths stay on the map
    assert grid_margin_warning(paper_problem(field_preset("radar")).with_box_constraint(False)) is None
    f = tmp_path / "small.json"
    f.write_text(json.dumps({**prob.to_json(), "field": {**small.to_json(), "grid": {
        "x1": [-15.0, 15.0], "x2": [-15.0, 15.0], "values": np.ones((8, 8)).tolist()}}}))
    r = subprocess.run([sys.executable, "-m", "mintex.solve", str(f), "--solver", "collocation"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0 and r.stderr.count("\n") == 1 and r.stderr.startswith("mintex.solve: warning: ")
    refused = subprocess.run([sys.executable, "-m", "mintex.solve", str(f), "--solver", "collocation", "--option",
                              "N=1"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "warning" not in refused.stderr
