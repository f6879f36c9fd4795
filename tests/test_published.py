"""The authors' published PINN answer (tests/data/published, MIT) scored by mintex's evaluator.

The CSV holds the network's samples (x, psi, p at 512 uniform tau points), its exact derivatives and,
beside each, the PMP target it was trained towards.  Quantities both define the same way:

- the targets from the samples alone: the running cost (``cost`` = c(x, t)), v cos psi, v sin psi
  (``x*_desired``), -grad c (``p*_desired``), dc/dt (``h_dot_desired``), H (``hamiltonian``), H_d
  (``hamiltonian_desired``, the backward midpoint integral of dc/dt with H(tf) = 0) and dH/dpsi
  (``control_constraint``): mintex's threat field, Hamiltonian and H_d give them to float32 precision;
- L1-L9: the CSV's own residual columns (derivative column against target column, mean square) equal
  mintex's L-terms fed those columns (``residual_terms``), and the evaluator's L-terms on the samples alone
  (spline derivatives in place of the network's) match them within 1e-3;
- the cost: the evaluator's J against the trapezoid of the CSV's running-cost column.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mintex.physics.evaluate import evaluate
from mintex.physics.residuals import desired_hamiltonian, hamiltonian, residual_terms
from mintex.problem import threat
from mintex.problem.loader import loads_problem
from mintex.problem.trajectory import Trajectory

CSV = Path(__file__).parent / "data" / "published" / "00-57-40-dynamic.csv"
PAIR = {"workspace": [[-15, 15], [-15, 15]], "speed": 10.0, "lam": 0.0, "field": "paper-time-varying",
        "start": [-4.2610054, 11.437855], "goal": [8.628517, -1.378726], "box_constraint": False}
BEST_KNOWN = 5.103307  # ponn, collocation and reference agree to 1e-8 on this pair (benchmarks/published.py)
F32 = 2e-6  # relative: the CSV is float32


@pytest.fixture(scope="module")
def published():
    d = pd.read_csv(CSV)
    problem = loads_problem(json.dumps(PAIR))
    col = {k: d[k].to_numpy(float) for k in d.columns}
    return problem, col


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _csv_terms(col) -> dict:
    """The CSV's L1-L9 from its own columns (the paper's definitions)."""
    sq = lambda a, b: float(np.mean((col[a] - col[b]) ** 2))  # noqa: E731
    return {"L1": sq("hamiltonian", "hamiltonian_desired"), "L2": sq("h_dot", "h_dot_desired"),
            "L3": sq("x1_dot", "x1_desired"), "L4": sq("x2_dot", "x2_desired"),
            "L5": sq("p1_dot", "p1_desired"), "L6": sq("p2_dot", "p2_desired"),
            "L7": float(np.mean(col["control_constraint"] ** 2)),
            "L8": float((col["x1"][0] - col["x0"][0]) ** 2 + (col["x2"][0] - col["y0"][0]) ** 2),
            "L9": float((col["x1"][-1] - col["xf"][0]) ** 2 + (col["x2"][-1] - col["yf"][0]) ** 2)}


def test_the_pair_is_the_csvs(published):
    problem, col = published
    assert np.allclose(problem.x0, (col["x0"][0], col["y0"][0]), atol=1e-6)
    assert np.allclose(problem.xf, (col["xf"][0], col["yf"][0]), atol=1e-6)
    assert np.ptp(np.diff(col["time"])) < 1e-6 and col["time"][0] == 0.0  # uniform in tau from t = 0


def test_targets_from_the_samples_are_mintexs(published):
    problem, col = published
    t, x1, x2, psi, p1, p2 = (col[k] for k in ("time", "x1", "x2", "psi", "p1", "p2"))
    c, c1, c2, ct = threat.derivatives(problem.field, x1, x2, t)
    v = problem.speed
    assert _rel(c, col["cost"]) < F32  # the authors' field is mintex's paper-time-varying
    assert _rel(-c1, col["p1_desired"]) < F32 and _rel(-c2, col["p2_desired"]) < F32
    assert _rel(ct, col["h_dot_desired"]) < F32
    assert _rel(v * np.cos(psi), col["x1_desired"]) < F32 and _rel(v * np.sin(psi), col["x2_desired"]) < F32
    assert _rel(hamiltonian(problem.lam, v, c, p1, p2, psi), col["hamiltonian"]) < F32
    assert _rel(desired_hamiltonian(t / t[-1], ct, t[-1]), col["hamiltonian_desired"]) < F32
    # dH/dpsi is small (1e-3): its float32 cancellation leaves 3e-5 relative
    assert _rel(v * (-p1 * np.sin(psi) + p2 * np.cos(psi)), col["control_constraint"]) < 1e-4


def test_csv_residual_columns_are_mintexs_terms(published):
    problem, col = published
    t = col["time"]
    tf = t[-1]
    c, c1, c2, ct = threat.derivatives(problem.field, col["x1"], col["x2"], t)
    ours = residual_terms(lam=problem.lam, speed=problem.speed, time_varying=True, tau=t / tf, tf=tf,
                          x1=col["x1"], x2=col["x2"], psi=col["psi"], p1=col["p1"], p2=col["p2"],
                          dx1=tf * col["x1_dot"], dx2=tf * col["x2_dot"], dp1=tf * col["p1_dot"],
                          dp2=tf * col["p2_dot"], dH=tf * col["h_dot"], c=c, c1=c1, c2=c2, ct=ct,
                          x0=np.asarray(problem.x0), xf=np.asarray(problem.xf))
    theirs = _csv_terms(col)
    for k, v in theirs.items():
        assert float(ours[k]) == pytest.approx(v, rel=1e-4), k
    # the figures of the CSV (two digits)
    for k, v in {"L1": 1.2e-4, "L3": 5.1e-4, "L4": 4.7e-4, "L5": 1.6e-5, "L6": 1.6e-4, "L7": 1.1e-5,
                 "L8": 6.4e-5, "L9": 3.8e-5}.items():
        assert theirs[k] == pytest.approx(v, rel=0.05), k


def test_the_evaluator_reproduces_the_csvs_cost_and_terms(published):
    problem, col = published
    traj = Trajectory(col["time"], np.c_[col["x1"], col["x2"]], col["psi"], np.c_[col["p1"], col["p2"]])
    ev = evaluate(problem, traj)
    t, c = col["time"], col["cost"]
    trapezoid = float(np.sum(0.5 * (c[1:] + c[:-1]) * np.diff(t)))
    assert ev.cost == pytest.approx(trapezoid, rel=2e-5)
    assert ev.costate_source == "solver"
    for k, v in _csv_terms(col).items():  # spline derivatives of the samples against the network's own
        assert ev.residuals[k] == pytest.approx(v, rel=1e-3), k
    # the authors' answer is feasible (1.6 cm off the goal when flown) and within 1e-3 of the best known
    assert ev.feasible and 0.01 < ev.terminal_miss < 0.02
    assert max(ev.cost, ev.flown_cost) / BEST_KNOWN - 1 < 1e-3
    assert ev.tf == pytest.approx(2.2246, abs=1e-4)
