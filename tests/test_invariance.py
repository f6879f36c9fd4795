"""Answers that do not depend on units or orientation (metamorphic tests; see mintex.physics.scaling).

The same problem in other units, turned, mirrored, reversed (static fields) or with a constant moved
between c and lam has the same optimal J and tf.  The transformations themselves are checked exactly on
many hypothesis-drawn fields; the classical solvers are checked on a few drawn and named cases (more, and
the local / trained solvers' spread: ``make bench-invariance``)."""

import dataclasses
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from mintex.physics.evaluate import evaluate, miss_tolerance, score
from mintex.physics.scaling import (
    PAPER_LENGTH,
    PAPER_RATE,
    PAPER_TIME,
    Scale,
    Symmetry,
    length_scale,
    nondimensional,
    rate_scale,
    reflected,
    rescaled,
    reversed_endpoints,
    rotated,
    shifted,
    time_scale,
)
from mintex.problem.pairs import sample_pairs
from mintex.problem.presets import field_preset, paper_problem
from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run import solvers
from mintex.run.solvers import Solver

SCALES = (1e-3, 1e-2, 1e2, 1e3)
REL = 1e-6  # the agreement the classical solvers must reach
FAST = settings(max_examples=60, deadline=None, derandomize=True, database=None)
SOLVES = dict(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
PAPER = paper_problem("paper-static")
PAPER_TV = paper_problem("paper-time-varying")

# seeded random fields, static or time-varying, and the moving peaks on no base of drift-9 (mintex.problem.motion)
fields = st.builds(lambda seed, kind: field_preset(("random:", "random-tv:", "drift-9")[kind] + (
    str(seed) if kind < 2 else "")), st.integers(0, 10**6), st.integers(0, 2))
factors = st.floats(1e-6, 1e6)
points = st.tuples(st.floats(-15, 15), st.floats(-15, 15))


def problem_on(field, lam=0.5, speed=10.0, pair_seed=0):
    start, goal = sample_pairs(PAPER.workspace, 1, pair_seed)[0]
    return dataclasses.replace(PAPER, field=field, lam=lam, speed=speed).with_endpoints(start, goal)


# -- the transformations, exactly -----------------------------------------------------------------------
def test_the_paper_problems_are_solved_as_given_and_keep_a_0_05_m_tolerance():
    for prob in (PAPER, PAPER_TV):
        copy, scale = nondimensional(prob)
        assert copy is prob and scale == Scale() and scale.identity
        assert miss_tolerance(prob.workspace) == 0.05  # bit-equal: feasibility there is unchanged
    assert (length_scale(PAPER.workspace), time_scale(PAPER), rate_scale(PAPER)) == (
        PAPER_LENGTH, PAPER_TIME, PAPER_RATE)


@FAST
@given(st.integers(-30, 30), st.integers(-30, 30), st.integers(-30, 30), st.booleans())
def test_units_a_power_of_two_apart_give_the_paper_problem_bit_for_bit(i, j, m, tv):
    prob = PAPER_TV if tv else PAPER
    other = rescaled(prob, 2.0 ** i, 2.0 ** j, 2.0 ** m)
    copy, scale = nondimensional(other)
    assert copy == prob
    assert scale == Scale(2.0 ** i, 2.0 ** j, 2.0 ** m)


@FAST
@given(fields, factors, factors, factors)
def test_the_copy_is_at_the_paper_scales_and_copying_again_changes_nothing(field, k, tau, r):
    prob = rescaled(problem_on(field), k, tau, r)
    copy, scale = nondimensional(prob)
    for value, paper in ((length_scale(copy.workspace), PAPER_LENGTH), (time_scale(copy), PAPER_TIME),
                         (rate_scale(copy), PAPER_RATE)):
        assert value / paper == pytest.approx(1.0, abs=1e-12)
    again, scale2 = nondimensional(copy)
    assert again is copy and scale2.identity


@FAST
@given(fields, factors, factors, factors, points, st.floats(0, 20))
def test_a_rescaled_field_is_the_same_field_in_new_units(field, k, tau, r, x, t):
    prob = problem_on(field)
    new = rescaled(prob, k, tau, r)
    x = np.array(x)
    assert new.field.threat(k * x, tau * t) == pytest.approx(r * prob.field.threat(x, t), rel=1e-9, abs=1e-300)
    assert new.lam + new.field.lower_bound() == pytest.approx(r * rate_scale(prob), rel=1e-12)
    assert new.speed * tau / k == pytest.approx(prob.speed, rel=1e-12)


@FAST
@given(fields, st.integers(0, 3), st.booleans(), points, st.floats(0, 20))
def test_turns_and_mirror_images_map_the_field_point_for_point(field, turns, mirror, x, t):
    prob = problem_on(field)
    new = reflected(rotated(prob, turns)) if mirror else rotated(prob, turns)
    y = np.array(x)
    for _ in range(turns):
        y = np.array([-y[1], y[0]])
    if mirror:
        y = np.array([-y[0], y[1]])
    assert new.field.threat(y, t) == pytest.approx(prob.field.threat(np.array(x), t), rel=1e-13, abs=1e-300)
    assert new.workspace == PAPER.workspace  # the paper's box is symmetric
    assert rotated(prob, 4) == prob and reflected(reflected(prob)) == prob


def test_turning_a_box_that_is_not_centred_maps_its_corners():
    prob = dataclasses.replace(PAPER, workspace=((-5.0, 25.0), (-15.0, 0.0)), start=(0.0, -10.0),
                               goal=(20.0, -1.0))
    assert rotated(prob, 1).workspace == ((0.0, 15.0), (-5.0, 25.0))
    assert rotated(prob, 1).start == (10.0, 0.0)
    assert reflected(prob).workspace == ((-25.0, 5.0), (-15.0, 0.0))
    back = reversed_endpoints(prob)
    assert (back.start, back.goal, back.field) == (prob.goal, prob.start, prob.field)
    both = Symmetry(1e2, turns=1, mirror=True, reverse=True)
    assert both(prob) == reversed_endpoints(reflected(rotated(rescaled(prob, 1e2), 1)))
    assert str(both) == "x100, turn 90, mirror, reverse" and str(Symmetry()) == "identity"


@FAST
@given(fields, st.floats(0, 1), points)
def test_a_constant_moved_from_lam_into_c_keeps_the_running_cost(field, k, x):
    prob = problem_on(field, lam=1.0)
    new = shifted(prob, k)
    assert new.lam + new.field.threat(np.array(x)) == pytest.approx(prob.lam + prob.field.threat(np.array(x)))
    with pytest.raises(ValueError, match="shift"):
        shifted(prob, 1.5)


def test_answers_map_back_exactly_and_the_identity_returns_the_same_object():
    traj = Trajectory([0.0, 0.5, 1.0], [[0.0, 0.0], [1.0, 0.5], [2.0, 2.0]], [0.1, 0.2, 0.3],
                      [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    out = SolverOutput("ok", "m", traj, 3, {"a": 1})
    assert Scale().to_physical(out) is out
    back = Scale(8.0, 0.25, 4.0).to_physical(out)
    assert np.array_equal(back.trajectory.t, traj.t * 0.25) and np.array_equal(back.trajectory.x, traj.x * 8)
    assert np.array_equal(back.trajectory.psi, traj.psi)
    assert np.array_equal(back.trajectory.p, traj.p * (0.25 * 4.0 / 8.0))  # dJ/dx: cost / length
    assert back.info == {"a": 1, "nondimensional": {"length": 8.0, "time": 0.25, "rate": 4.0}}
    assert back.status == "ok" and back.iterations == 3


@pytest.mark.parametrize("k, tau, r", [(1e3, 1e-6, 1.0), (1e-3, 1e3, 1e-4), (2.0 ** 10, 0.5, 4.0)])
def test_the_evaluator_scores_the_same_path_alike_in_any_units(k, tau, r):
    from tests.fake_solvers import arc

    prob = PAPER_TV.with_endpoints((-10.0, -10.0), (10.0, 8.0))
    traj = arc(prob)
    new = rescaled(prob, k, tau, r)
    ev, ev2 = evaluate(prob, traj), evaluate(new, Trajectory(traj.t * tau, traj.x * k, traj.psi))
    for key in ("cost", "cost_paper", "replay_cost", "flown_cost"):
        assert getattr(ev2, key) == pytest.approx(getattr(ev, key) * tau * r, rel=1e-8), key
    assert ev2.miss_tol == pytest.approx(ev.miss_tol * k, rel=1e-12)
    assert ev2.terminal_miss == pytest.approx(ev.terminal_miss * k, abs=1e-9 * ev2.miss_tol)
    assert ev2.tf == pytest.approx(ev.tf * tau) and ev2.feasible == ev.feasible


# -- the solver hook ---------------------------------------------------------------------------------------
class _Recorder(Solver):
    """Answers the straight line, recording the problems it was built for and asked."""

    name = "test-recorder"

    def __init__(self, problem, preset=None, options=None):
        super().__init__(problem, preset, options)
        self.built_for = problem
        self.asked = []

    def solve(self, problem):
        self.asked.append(problem)
        d = problem.xf - problem.x0
        s = np.linspace(0.0, 1.0, 11)
        return SolverOutput("ok", "line", Trajectory(s * problem.distance / problem.speed,
                                                     problem.x0 + s[:, None] * d,
                                                     np.full(11, np.arctan2(d[1], d[0]))))


class _Child(_Recorder):
    name = "test-child"

    def __init__(self, problem, preset=None, options=None):
        self.child_saw = problem
        super().__init__(problem, preset, options)


class _Conditioned(_Recorder):
    name = "test-conditioned"
    conditioned = True


def test_solvers_build_and_solve_on_the_copy_and_answer_in_the_callers_units():
    prob = rescaled(PAPER, 1e3, 1e-2, 1e2)
    copy, scale = nondimensional(prob)
    s = _Child(prob)
    assert s.child_saw == copy and s.built_for == copy and s.problem == copy  # scaled once, not twice
    for out in (s.run(prob), s.solve(prob)):  # every way in
        assert out.trajectory.x[0] == pytest.approx(prob.x0, abs=1e-9)
        assert out.trajectory.x[-1] == pytest.approx(prob.xf, rel=1e-12)
        assert out.trajectory.tf == pytest.approx(prob.distance / prob.speed, rel=1e-12)
        assert out.info["nondimensional"] == dataclasses.asdict(scale)
    assert s.asked == [copy, copy]
    ev = score(prob, s.run(prob))
    assert ev.feasible and ev.miss_tol == pytest.approx(0.05 * 1e3)
    plain = _Recorder(PAPER)
    assert plain.built_for is PAPER and "nondimensional" not in plain.run(PAPER).info


def test_conditioned_networks_see_the_problem_as_given():
    prob = rescaled(PAPER, 1e3)
    s = _Conditioned(prob)
    s.run(prob)
    assert s.built_for is prob and s.asked == [prob] and s.problem is prob


def test_the_miss_tolerance_follows_the_problem_and_an_explicit_one_is_metres():
    prob = rescaled(PAPER, 1e2)
    traj = _Recorder(prob).run(prob).trajectory
    assert evaluate(prob, traj).miss_tol == 5.0
    assert evaluate(prob, traj, miss_tol=0.05).miss_tol == 0.05
    lifted = rescaled(dataclasses.replace(PAPER, start=(-10.0, 14.0), goal=(10.0, 14.0)), 1e2)
    line = _Recorder(lifted).run(lifted).trajectory
    for up, out in ((103.0, 3.0), (150.0, 50.0)):  # the path moved up, out of the 3 km box by `out` metres
        moved = Trajectory(line.t, line.x + [0.0, up], line.psi)
        ev = evaluate(lifted, moved)
        assert ev.workspace_excursion == pytest.approx(out) and ev.feasible == (out <= 5.0)
        assert not evaluate(lifted, moved, miss_tol=0.05).feasible


def test_solve_rows_and_help_state_the_tolerance_in_metres(tmp_path, capsys):
    import json

    import tests.fake_solvers  # noqa: F401 - registers fake-line (as tests/test_compare.py does)
    from mintex import solve as cli

    path = tmp_path / "p.json"
    path.write_text(rescaled(PAPER, 1e2).dumps())
    for extra, tol in (((), 5.0), (("--miss-tol", "0.05"), 0.05)):
        assert cli.main([str(path), "--solver", "fake-line", *extra]) == 0
        row = json.loads(capsys.readouterr().out)
        assert row["miss_tol"] == tol and row["feasible"]
    help_text = " ".join(cli.build_parser().format_help().split())
    assert "in metres (default: the workspace's longer side / 600, 0.05 m on the paper's 30 m" in help_text


# -- the classical solvers -----------------------------------------------------------------------------------
def transforms(static=True, shift=0.0):
    """Drawn transformations; the first one drawn (hypothesis tries the simplest first) does everything:
    scale by 1e-3, a quarter turn, the mirror image and (static) reversal and the shift."""
    flag = st.sampled_from((True, False))
    return st.builds(Symmetry, st.sampled_from(SCALES), st.sampled_from((1, 2, 3, 0)), flag,
                     flag if static else st.just(False), st.sampled_from((shift, 0.0)))


@lru_cache(maxsize=32)
def solve(name, prob, options=()):
    cls = solvers.get(name)
    out = cls(prob, "fast" if "fast" in cls.presets else None, dict(options)).run(prob)
    ev = score(prob, out)
    assert out.status == "ok" and ev.feasible, f"{name}: {out.status}: {out.message}"
    return ev.cost, ev.tf


def check_invariant(name, prob, transform, options=()):
    j0, tf0 = solve(name, prob, options)
    j1, tf1 = solve(name, transform(prob), options)
    assert j1 == pytest.approx(j0, rel=REL), f"{name} {transform}: J {j1!r} vs {j0!r}"
    assert tf1 == pytest.approx(tf0, rel=REL), f"{name} {transform}: tf {tf1!r} vs {tf0!r}"


def random_static(seed):
    return problem_on(field_preset(f"random:{seed % 1000}"), lam=0.5, pair_seed=seed)


REFERENCE_SMALL = (("N", 40), ("N_fine", 80), ("fmm_grid", 201), ("polish", 1))  # invariance, not accuracy


@settings(max_examples=1, **SOLVES)
@given(st.integers(0, 10**4), transforms(shift=0.5))
@example(-1, Symmetry(1e2, turns=1, reverse=True))
@example(7, Symmetry(1e-2, turns=2, mirror=True, shift=0.5))
def test_collocation_static(seed, transform):
    check_invariant("collocation", PAPER if seed < 0 else random_static(seed), transform)


@settings(max_examples=1, **SOLVES)
@given(transforms(static=False))
@example(Symmetry(1e2, turns=1))
@example(Symmetry(1e-2, mirror=True))
def test_collocation_time_varying(transform):
    check_invariant("collocation", PAPER_TV, transform)


def start_costs(prob):
    out = solvers.get("collocation")(prob).run(prob)  # the default preset: every start, not the first
    return {s["start"]: (s["converged"], s["cost"]) for s in out.info["starts"]}, score(prob, out).cost


@pytest.mark.parametrize("field", ["paper-static", "paper-time-varying"])
def test_collocation_lands_every_start_alike_in_any_units(field):
    """Each multi-start lands on the same extremal at x100 and x0.01 (lengths and speed together), not
    only the cheapest: the copy the solver sees is the same numbers, so no tolerance or start of Ipopt's
    can tell the units apart.  (With copies a power of two near the paper's scales, x0.01 was solved at
    x1.28: its bend-0.3 start fell to 6.16 instead of 5.73 here, and the fast preset, which stops at the
    first start, could not see it.)  A start that wanders for ~200 iterations (here the static field's
    straight line) can end either side of Ipopt's iteration limit on rounding alone, so starts are compared
    where both converge."""
    prob = paper_problem(field).with_endpoints((-10.0, -10.0), (10.0, 8.0))
    base, j0 = start_costs(prob)
    for s in (1e2, 1e-2):
        starts, j = start_costs(rescaled(prob, s))
        assert j == pytest.approx(j0, rel=REL)
        assert starts.keys() == base.keys()
        for label, (ok, cost) in starts.items():
            if ok and base[label][0]:  # converged in both units: the same extremal
                assert cost == pytest.approx(base[label][1], rel=1e-6), (s, label)


@settings(max_examples=1, **SOLVES)
@given(st.integers(0, 10**4), transforms(shift=0.5))
@example(-1, Symmetry(1e3, turns=3, mirror=True, reverse=True))
def test_shooting_scipy_static(seed, transform):
    check_invariant("shooting-scipy", PAPER if seed < 0 else random_static(seed), transform)


@settings(max_examples=1, **SOLVES)
@given(st.integers(0, 10**4), transforms(shift=0.5))
@example(-1, Symmetry(1e2, turns=2, reverse=True))
def test_reference_static(seed, transform):
    check_invariant("reference", PAPER if seed < 0 else random_static(seed), transform, REFERENCE_SMALL)


def test_pairs_and_message_follow_the_units():
    """Default pair sampling is relative to the workspace (the same pairs in other units) and a
    scaled solve's message says which units its numbers are in."""
    from mintex.physics.scaling import Scale
    from mintex.problem.pairs import default_min_separation, sample_pairs

    assert default_min_separation(PAPER.workspace) == 10.0
    big = rescaled(PAPER, 1024.0)
    np.testing.assert_array_equal(sample_pairs(big.workspace, 5, 3), 1024.0 * sample_pairs(PAPER.workspace, 5, 3))
    out = Scale(1024.0, 1.0, 1.0).to_physical(SolverOutput("ok", "J = 5.9", None))
    assert out.message.startswith("[numbers below in solver units: x1024 m") and out.message.endswith("J = 5.9")
    assert Scale().to_physical(SolverOutput("ok", "J = 5.9", None)).message == "J = 5.9"


# Without the box constraint (the paper's formulation): the default paper pair's optimum leaves the box by
# 2.9 m, so these check the unconstrained solves (grown search domains, no wall arcs) are invariant too.
FREE_CASES = [Symmetry(1e2, turns=1, reverse=True), Symmetry(1e-2, turns=2, mirror=True)]
FREE_SOLVERS = [("collocation", ()), ("shooting-scipy", ()), ("reference", REFERENCE_SMALL)]


@pytest.mark.parametrize("transform", FREE_CASES, ids=str)
@pytest.mark.parametrize("name, options", FREE_SOLVERS, ids=lambda v: v if isinstance(v, str) else "")
def test_unconstrained_static(name, options, transform):
    check_invariant(name, PAPER.with_box_constraint(False), transform, options)


def test_unconstrained_collocation_time_varying():
    check_invariant("collocation", PAPER_TV.with_box_constraint(False), Symmetry(1e2, turns=3, mirror=True))
