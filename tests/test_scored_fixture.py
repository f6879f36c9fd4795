"""The evaluator may get faster, not different: stored answers scored again (tests/data/scored).

``values.json`` holds, for 23 answers of four solvers on the paper's two fields and the gridded radar map,
what the evaluator gave when they were stored (commit in the file; its replay was DOP853 at rtol 1e-10
across the heading's knots) and a tight replay (DOP853 at 1e-13, knot interval by knot interval).  The
replay is held to the tight one; the rest to the stored values.  The stored replay's own error (up to
7e-8 in J and 1e-6 m in the miss, measured against the tight one) bounds how close it can be held to that.
Written by ``benchmarks/scored_fixture.py``."""

import json
from pathlib import Path

import numpy as np
import pytest

from mintex.physics.evaluate import evaluate
from mintex.problem.loader import load_problem
from mintex.problem.presets import paper_problem
from mintex.problem.trajectory import Trajectory

DATA = Path(__file__).parent / "data" / "scored"
ROOT = Path(__file__).resolve().parents[1]
STORED = json.loads((DATA / "values.json").read_text())["answers"]
FIELDS = {"paper-static": paper_problem("paper-static"), "paper-time-varying": paper_problem("paper-time-varying"),
          "radar": load_problem(ROOT / "examples" / "radar.json")}


def answer(key):
    z = np.load(DATA / f"{key}.npz")
    return Trajectory(z["t"], z["x"], z["psi"], z["p"] if "p" in z.files else None)


def test_the_fixture_covers_every_field_kind_and_four_solvers():
    assert {r["field"] for r in STORED.values()} == set(FIELDS)
    assert {r["solver"] for r in STORED.values()} == {"collocation", "ponn", "shooting-scipy", "neural-direct"}
    assert len(STORED) >= 20


@pytest.mark.parametrize("key", sorted(STORED))
def test_a_stored_answer_scores_as_it_did(key):
    rec = STORED[key]
    prob = FIELDS[rec["field"]].with_endpoints(rec["start"], rec["goal"])
    ev = evaluate(prob, answer(key))
    ref = rec["reference"]
    # the replay: the tight one's J to 1e-9 relative and its miss to 1e-9 m
    assert ev.replay_cost == pytest.approx(ref["replay_cost"], rel=1e-9)
    assert ev.terminal_miss == pytest.approx(ref["terminal_miss"], abs=1e-9)
    # and the stored values to within the stored replay's own error
    for k in ("replay_cost", "flown_cost", "cost_paper"):
        assert getattr(ev, k) == pytest.approx(rec[k], rel=2e-7), k
    assert ev.terminal_miss == pytest.approx(rec["terminal_miss"], abs=3e-6)
    # what does not fly the heading is unchanged: the cost on the answer's own path, the excursions, L1-L9
    assert ev.cost == pytest.approx(rec["cost"], rel=1e-9)
    assert ev.tf == rec["tf"] and ev.feasible == rec["feasible"]
    assert ev.sample_excursion == pytest.approx(rec["sample_excursion"], abs=1e-9)
    assert ev.workspace_excursion == pytest.approx(rec["workspace_excursion"], abs=3e-6)
    for name, value in ev.residuals.items():
        assert value == pytest.approx(rec[name], rel=1e-6, abs=1e-14), name
