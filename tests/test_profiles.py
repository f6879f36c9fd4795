"""Performance profiles, shifted geometric means and bootstrap intervals on hand-made rows."""

import math

import numpy as np
import pytest

from mintex.report import profiles


def row(trial, solver, cpu, delta, feasible=True, status="ok", repeat=0):
    return {"trial": trial, "repeat": repeat, "solver": solver, "status": status, "feasible": feasible,
            "delta": delta, "cpu_s": cpu, "wall_time_s": cpu}


# three problems; "b" fails on problem 2 (status error), "a" is infeasible on problem 1
ROWS = [
    row(0, "a", 1.0, 0.0), row(0, "b", 2.0, 0.0),
    row(1, "a", 1.0, 0.5, feasible=False), row(1, "b", 4.0, 0.0),
    row(2, "a", 3.0, 0.0), row(2, "b", None, None, feasible=False, status="error"),
]


def test_time_profile_known_values():
    taus, rho = profiles.performance_profile(ROWS, ["a", "b"], "time", taus=np.array([1.0, 2.0, 10.0]))
    # problem 0: a 1 s, b 2 s -> ratios a 1, b 2; problem 1: only b solved -> b 1, a inf;
    # problem 2: only a solved -> a 1, b inf
    assert rho["a"].tolist() == pytest.approx([2 / 3, 2 / 3, 2 / 3])
    assert rho["b"].tolist() == pytest.approx([1 / 3, 2 / 3, 2 / 3])


def test_cost_profile_counts_failures_as_unsolved():
    rows = ROWS + [row(3, "a", 1.0, 0.02), row(3, "b", 1.0, 0.0)]
    taus, rho = profiles.performance_profile(rows, ["a", "b"], "cost", taus=np.array([1.0, 1.01, 1.05]))
    assert rho["a"].tolist() == pytest.approx([2 / 4, 2 / 4, 3 / 4])  # infeasible problem 1 never counts
    assert rho["b"].tolist() == pytest.approx([3 / 4, 3 / 4, 3 / 4])  # the error on problem 2 never counts


def test_unsolved_everywhere_never_reaches_one():
    rows = [row(0, "a", 1.0, 0.0), row(1, "a", 1.0, 0.0, feasible=False)]
    _, rho = profiles.performance_profile(rows, ["a"], "time")
    assert rho["a"].max() == pytest.approx(0.5)


def test_shifted_geometric_mean():
    assert profiles.shifted_geomean([1.0, 7.0]) == pytest.approx(math.sqrt(2 * 8) - 1)
    assert profiles.shifted_geomean([3.0], shift=1.0) == pytest.approx(3.0)
    with pytest.raises(ValueError):
        profiles.shifted_geomean([1.0, float("inf")])


def test_cpu_sgm_counts_unsolved_at_timeout():
    mine = [r for r in ROWS if r["solver"] == "a"]  # solved 1 s and 3 s, unsolved -> 10 s
    assert profiles.cpu_sgm(mine, timeout=10.0) == pytest.approx((2 * 4 * 11) ** (1 / 3) - 1)


def test_bootstrap_interval_brackets_the_median_and_is_reproducible():
    rng = np.random.default_rng(1)
    x = rng.normal(5.0, 1.0, 200)
    lo, hi = profiles.bootstrap_ci(x, np.median)
    assert lo < np.median(x) < hi and hi - lo < 0.6
    assert profiles.bootstrap_ci(x, np.median) == (lo, hi)
    assert all(math.isnan(v) for v in profiles.bootstrap_ci([1.0, None, float("nan")]))
    assert profiles.bootstrap_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)


def test_interval_columns_success_counts_failures():
    cols = profiles.interval_columns([r for r in ROWS if r["solver"] == "b"], timeout=10.0)
    assert cols["solved_rate"] == pytest.approx(2 / 3)
    assert cols["cpu_sgm_s"] == pytest.approx((3 * 5 * 11) ** (1 / 3) - 1)


def test_profile_kind_is_checked():
    with pytest.raises(ValueError, match="kind"):
        profiles.performance_profile(ROWS, ["a"], "speed")


def test_seed_table_counts_failures_per_pair_and_repeat():
    from mintex.report.tables import seed_table

    rows = [row(0, "a", 1.0, 0.0, repeat=0), row(0, "a", 3.0, 0.2, repeat=1),  # pair 0: both seeds solve
            row(1, "a", 2.0, 0.1, repeat=0), row(1, "a", 2.0, math.nan, status="timeout", repeat=1),  # one
            row(2, "a", 1.0, 0.5, feasible=False, repeat=0), row(2, "a", 1.0, 0.0, status="failed", repeat=1),
            row(0, "b", 1.0, 0.0)]  # one repeat: not in the table
    t = seed_table(rows, ["a", "b"])
    assert list(t["solver"]) == ["a"]
    r = t.iloc[0]
    assert (r["pairs"], r["repeats"], r["all_solved"], r["some_solved"], r["none_solved"]) == (3, 2, 1, 1, 1)
    assert r["success_mean"] == pytest.approx(0.5) and r["success_std"] == pytest.approx(1 / 6)  # 2/3, 1/3
    assert (r["delta_median_lo"], r["delta_median_hi"]) == pytest.approx((0.05, 0.2))  # medians of 0, 0.1 / 0.2
    assert r["delta_spread_median"] == pytest.approx(0.2)  # pair 0 only has two successes
    assert r["cpu_cv_median"] == pytest.approx(np.median([0.5, 0.0, 0.0]))  # (1, 3): std 1 / mean 2
    assert seed_table([row(0, "a", 1.0, 0.0)], ["a"]).empty
