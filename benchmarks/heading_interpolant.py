"""The replay's heading interpolant, measured: cubic (not-a-knot), PCHIP and piecewise linear.

    python benchmarks/heading_interpolant.py [RUN ...]

First the exact corner path (20 m east along a wall, then 20 m north along the next, the heading jumping
0 -> pi/2 at a sample): each interpolant's replayed miss, how far the replay leaves the box and how far the
heading overshoots.  Then, for every stored answer of the given run folders: the median miss under each
interpolant, and the largest change of the miss and of the credited cost's gap to the own cost against the
cubic.  The evaluator uses PCHIP (mintex/physics/evaluate.py); docs/evaluator.md says why.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline, PchipInterpolator

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mintex.physics import evaluate as E  # noqa: E402
from mintex.run.runstore import RunStore  # noqa: E402

KINDS = {"cubic": lambda t, y: CubicSpline(t, y, axis=0), "pchip": lambda t, y: PchipInterpolator(t, y, axis=0),
         "linear": lambda t, y: (lambda s: np.interp(s, t, y))}
V = 10.0


def corner(n: int, kind: str) -> tuple[float, float, float]:
    t = np.linspace(0.0, 4.0, n)
    psi = np.where(t < 2.0, 0.0, np.pi / 2)
    f = KINDS[kind](t, psi)
    sol = solve_ivp(lambda s, y: [V * np.cos(f(s)), V * np.sin(f(s))], (0.0, 4.0), [0.0, 0.0], method="DOP853",
                    rtol=1e-10, atol=1e-10, dense_output=True, max_step=t[1] / 4)
    ts = np.linspace(0.0, 4.0, 20001)
    x, h = sol.sol(ts), f(ts)
    miss = float(np.hypot(x[0, -1] - 20.0, x[1, -1] - 20.0))
    return miss, max(float(np.max(-x[1])), float(np.max(x[0] - 20.0)), 0.0), max(float(np.max(h - np.pi / 2)),
                                                                                   float(np.max(-h)), 0.0)


def stored(runs: list[str]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    saved = E._monotone
    try:
        for run in runs:
            st = RunStore(run)
            for r in st.rows():
                tr = st.load_trajectory(r["trial"], r["solver"], r.get("repeat", 0))
                if tr is None:
                    continue
                pb = st.problem(r["trial"])
                cost = E.trajectory_cost(pb, tr)
                rec = {"n": tr.t.size}
                for k, f in KINDS.items():
                    E._monotone = f
                    miss, rc, dense = E.replay(pb, tr, dense=2048)
                    flown = rc + E.completion_cost(pb, dense[-1, 1:], tr.tf)
                    rec[k] = (miss, max(cost, flown) / cost - 1)
                out.setdefault(r["solver"], []).append(rec)
    finally:
        E._monotone = saved
    return out


def main(argv: list[str]) -> int:
    print("| corner path, samples | interpolant | miss (m) | excursion (m) | heading overshoot (rad) |")
    print("|---|---|---|---|---|")
    for n in (201, 1001):
        for k in KINDS:
            miss, exc, over = corner(n, k)
            print(f"| {n} | {k} | {miss:.4f} | {exc:.1e} | {over:.2f} |")
    if not argv:
        return 0
    print()
    print("| solver | samples | median miss: cubic / pchip / linear (m) | max miss change vs cubic: "
          "pchip / linear | median credit gap: cubic / pchip / linear |")
    print("|---|---|---|---|---|")
    for s, recs in sorted(stored(argv).items()):
        med = [np.median([r[k][0] for r in recs]) for k in KINDS]
        ch = [max(abs(r[k][0] - r["cubic"][0]) for r in recs) for k in ("pchip", "linear")]
        gap = [np.median([r[k][1] for r in recs]) for k in KINDS]
        print(f"| {s} | {recs[0]['n']} | " + " / ".join(f"{m:.1e}" for m in med) + " | "
              + " / ".join(f"{c:.1e}" for c in ch) + " | " + " / ".join(f"{g:.1e}" for g in gap) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
