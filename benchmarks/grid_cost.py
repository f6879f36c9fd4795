"""The cost of a gridded field against the RBF sum it samples: numpy, torch (value and gradient, the PINN
losses' pair) and CasADi (a collocation-sized NLP's function), on the same points.

    python benchmarks/grid_cost.py [--points 100000] [--n 181] [--repeats 5]

Prints a markdown table: per backend the median time of an evaluation of c and grad c for paper-static
and for grid:paper-static@N, and their ratio.  The "torch, PINN step" column is what a PINN's
training step asks of the field: c, grad c and dc/dt (:func:`mintex.problem.threat.derivatives`) at 8 x 200
points that carry gradients, and the backward pass of a loss built on them (milliseconds per step).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mintex.problem import threat  # noqa: E402
from mintex.problem.presets import field_preset  # noqa: E402


def median_time(fn, repeats):
    fn()
    out = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        out.append(time.process_time() - t)
    return float(np.median(out))


STEPS = 20  # PINN steps per timed call


def pinn_step(field, torch):
    """``STEPS`` forward and backward passes of c, grad c and dc/dt at 8 x 200 points with gradients."""
    x = torch.tensor(np.random.default_rng(1).uniform(-15, 15, (8, 200, 2)), requires_grad=True)
    t = torch.linspace(0.0, 2.0, 200).expand(8, 200)
    for _ in range(STEPS):
        c, c1, c2, ct = threat.derivatives(field, x[..., 0], x[..., 1], t)
        (c ** 2 + c1 ** 2 + c2 ** 2 + ct ** 2).sum().backward()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--n", type=int, default=181)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    import casadi as ca
    import torch

    torch.set_num_threads(1)
    fields = {"paper-static": field_preset("paper-static"), f"grid:paper-static@{args.n}":
              field_preset(f"grid:paper-static@{args.n}")}
    p = np.random.default_rng(0).uniform(-15, 15, (args.points, 2))
    tp = torch.tensor(p)
    rows = []
    for name, f in fields.items():
        both = lambda f=f: (threat.value(f, p[:, 0], p[:, 1]), threat.gradient(f, p[:, 0], p[:, 1]))  # noqa: E731
        tboth = lambda f=f: (threat.value(f, tp[:, 0], tp[:, 1]), threat.gradient(f, tp[:, 0], tp[:, 1]))  # noqa: E731
        X = ca.MX.sym("X", 2, 201)
        fun = ca.Function("f", [X], [threat.value(f, X[0, :], X[1, :]), *threat.gradient(f, X[0, :], X[1, :])])
        pts = p[:201].T
        cas = lambda fun=fun, pts=pts: [fun(pts) for _ in range(200)]  # noqa: E731
        rows.append((name, median_time(both, args.repeats), median_time(tboth, args.repeats),
                     median_time(cas, args.repeats), median_time(lambda f=f: pinn_step(f, torch), args.repeats)))
    print(f"c and grad c at {args.points} points (numpy, torch, CPU s, 1 thread); CasADi: 200 calls on "
          "201 points (a collocation mesh)\n")
    print("| field | numpy s | torch s | CasADi s | torch, PINN step ms |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.3f} | {r[2]:.3f} | {r[3]:.3f} | {r[4] * 1e3 / STEPS:.2f} |")
    g, a = rows[1], rows[0]
    print("| ratio grid / peaks | " + " | ".join(f"{g[k] / a[k]:.2f}" for k in range(1, 5)) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
