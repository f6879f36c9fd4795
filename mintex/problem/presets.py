"""Named threat fields and the paper's problem settings.

Presets usable wherever a field is expected (``"field": "<name>"`` in a problem
file, ``--field <name>`` on the command line; :mod:`mintex.problem.loader` resolves the name):

- ``paper-static`` / ``paper-time-varying``: the 11-peak field published by the
  seed paper's authors (``mintex/problem/data/paper_field.json``), Lambda_i =
  diag(1/sigma_x^2, 1/sigma_y^2), base 1, scale 5.
- ``random:SEED`` / ``random-tv:SEED``: a seeded random field on the paper's
  workspace [-15, 15]^2. Distribution (numpy ``default_rng(SEED)``): K ~ U{6..12}
  peaks; a0 ~ U(0.2, 2.0); centers ~ U(-12, 12)^2; sigma_x, sigma_y ~ U(0.5, 3.5);
  rotation theta ~ U(0, pi); Lambda = R(theta) diag(1/sigma_x^2, 1/sigma_y^2) R(theta)^T;
  base 1, scale 5. The same seed always gives the same field.
- ``drift-9``: the moving threat of the authors' follow-up study (aeballentine/hybrid_optimal_control_methods,
  ``minimum_threat/utils_threat.py``): 9 axis-aligned peaks of a0 = 1, weights 1 + 0.6 sin(0.312 t + 2m) +
  0.4 cos(1.75 t + 3m) and centres drifting by 2 (0.2, 0.6) sin(t + m) + 2 (0.3, 0.1) sin(1.414 t + 3m) +
  2 (0.5, 0.3) cos(1.732 t + 2m), m = 0..8; base 0, scale 1.  As ``--field`` it is the follow-up's problem
  (:func:`drift_problem`): v = 3, lam = 0, goal (0, 0), no box constraint; its 48 starts are the pair set
  ``drift-9`` (:func:`drift_pairs`).
- gridded fields (:mod:`mintex.problem.gridmaps`): ``grid:<field>@N`` (any preset above sampled on an
  N x N grid of [-22.5, 22.5]^2, the workspace grown as the unconstrained solvers grow it;
  time-varying: 41 frames over [0, 8] s), ``random-grid:SEED`` /
  ``random-grid-tv:SEED`` (smoothed noise with ridges) and ``radar`` (the example map of radar sites).
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

import numpy as np

from mintex.problem.spec import RBF, Field, Problem, ProblemError

FIELD_PRESETS = ("paper-static", "paper-time-varying", "random:SEED", "random-tv:SEED", "drift-9",
                 "random-grid:SEED", "random-grid-tv:SEED", "radar", "grid:<field>@N")
# Presets that also fix the problem around the field (speed, lam, box) when named as --field.
PROBLEM_PRESETS = ("drift-9",)
PAIR_SETS = ("drift-9",)

# The follow-up's peaks: centre x, centre y, sigma x, sigma y (utils_threat.py, coeff_peaks rows 1-4).
DRIFT_PEAKS = ((-13.86, -12.28, 2.57, 3.45), (-3.43, -8.35, 4.92, 2.64), (11.3, -10.04, 4.29, 1.76),
               (-11.71, -3.88, 1.3, 2.51), (-2.42, 4.29, 3.7, 2.93), (11.6, -13.34, 3.38, 2.72),
               (-10.76, 10.17, 6.56, 2.91), (4.87, 11.58, 3.21, 0.67), (11.45, 8.24, 2.84, 1.26))


def data_json(name: str) -> dict:
    """A JSON file shipped in mintex/problem/data."""
    return json.loads(resources.files("mintex.problem").joinpath("data", name).read_text())


@cache
def _paper_field() -> dict:
    return data_json("paper_field.json")


def paper_field(kind: str = "static") -> Field:
    raw = _paper_field()
    rbf = tuple(
        RBF(float(p["a0"]), (float(p["center"][0]), float(p["center"][1])),
            ((1.0 / p["sigma"][0] ** 2, 0.0), (0.0, 1.0 / p["sigma"][1] ** 2)))
        for p in raw["peaks"])
    return Field(kind, rbf, float(raw["base"]), float(raw["scale"]))


def random_field(seed: int, kind: str = "static") -> Field:
    rng = np.random.default_rng(seed)
    peaks = []
    for _ in range(int(rng.integers(6, 13))):
        a0 = float(rng.uniform(0.2, 2.0))
        center = (float(rng.uniform(-12, 12)), float(rng.uniform(-12, 12)))
        sx, sy = rng.uniform(0.5, 3.5, size=2)
        th = rng.uniform(0, np.pi)
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        L = R @ np.diag([1 / sx**2, 1 / sy**2]) @ R.T
        L = 0.5 * (L + L.T)
        peaks.append(RBF(a0, center, ((float(L[0, 0]), float(L[0, 1])), (float(L[0, 1]), float(L[1, 1])))))
    return Field(kind, tuple(peaks), 1.0, 5.0)


def drift_field() -> Field:
    """The follow-up's moving 9-peak field (module docstring); its offsets 2 (a, b, c) are written as 2a, 2b, 2c
    (exact in binary: doubling is), its cosines as the motion's cos terms."""
    from mintex.problem.motion import Motion

    peaks = []
    for m, (cx, cy, sx, sy) in enumerate(DRIFT_PEAKS):
        motion = Motion(amplitude=(("sin", 0.6, 0.312, 2.0 * m), ("cos", 0.4, 1.75, 3.0 * m)),
                        x1=(("sin", 2.0 * 0.2, 1.0, float(m)), ("sin", 2.0 * 0.3, 1.414, 3.0 * m),
                            ("cos", 2.0 * 0.5, 1.732, 2.0 * m)),
                        x2=(("sin", 2.0 * 0.6, 1.0, float(m)), ("sin", 2.0 * 0.1, 1.414, 3.0 * m),
                            ("cos", 2.0 * 0.3, 1.732, 2.0 * m)))
        peaks.append(RBF(1.0, (cx, cy), ((1.0 / sx ** 2, 0.0), (0.0, 1.0 / sy ** 2)), motion))
    return Field("time_varying", tuple(peaks), 0.0, 1.0)


def drift_problem(start=(-15.0, -15.0), goal=(0.0, 0.0)) -> Problem:
    """The follow-up's problem on :func:`drift_field`: pairs framed by [-15, 15]^2 (no box constraint),
    v = 3 m/s, lam = 0."""
    return Problem(((-15.0, 15.0), (-15.0, 15.0)), 3.0, 0.0, drift_field(), tuple(map(float, start)),
                   tuple(map(float, goal)), box_constraint=False)


def drift_pairs() -> np.ndarray:
    """The follow-up's 48 pairs: the starts of a 7 x 7 grid on [-15, 15]^2 but the goal (0, 0), row by row
    in x1 then x2 (their file names' order: x from -15 to 15, for each x the y from -15 to 15)."""
    ticks = np.linspace(-15.0, 15.0, 7)
    starts = [(x, y) for x in ticks for y in ticks if (x, y) != (0.0, 0.0)]
    return np.array([[s, (0.0, 0.0)] for s in starts], dtype=float)


def problem_preset(name: str) -> Problem | None:
    """The problem a --field name fixes (PROBLEM_PRESETS), or None for a field-only preset."""
    return drift_problem() if name == "drift-9" else None


def pair_set(name: str) -> np.ndarray | None:
    """A named pair set (PAIR_SETS), (N, 2, 2), or None."""
    return drift_pairs() if name == "drift-9" else None


def field_preset(name: str, key: str = "field") -> Field:
    from mintex.problem import gridmaps

    gridded = gridmaps.grid_preset(name, key, field_preset)
    if gridded is not None:
        return gridded
    if name == "radar":
        return gridmaps.radar_map()
    if name == "paper-static":
        return paper_field("static")
    if name == "paper-time-varying":
        return paper_field("time_varying")
    if name == "drift-9":
        return drift_field()
    for prefix, kind in (("random:", "static"), ("random-tv:", "time_varying")):
        if name.startswith(prefix):
            try:
                seed = int(name[len(prefix):])
            except ValueError:
                raise ProblemError(f"{key} = {json.dumps(name)}: seed must be an integer") from None
            if seed < 0:
                raise ProblemError(f"{key} = {json.dumps(name)}: seed must be >= 0")
            return random_field(seed, kind)
    raise ProblemError(f"{key} = {json.dumps(name)}: unknown preset (choose from {', '.join(FIELD_PRESETS)})")


def paper_problem(field: str | Field = "paper-static", start=(-10.0, -10.0), goal=(10.0, 8.0)) -> Problem:
    """The paper's setting: workspace [-15, 15]^2, v = 10 m/s, lam = 0."""
    raw = _paper_field()
    if isinstance(field, str):
        field = field_preset(field)
    ws = tuple(tuple(float(v) for v in r) for r in raw["workspace"])
    return Problem(ws, float(raw["speed"]), float(raw["lam"]), field,
                   tuple(float(v) for v in start), tuple(float(v) for v in goal))


def paper_results() -> dict:
    """The paper's published numbers (Tables I-III, timings), for side-by-side reports."""
    return data_json("paper_results.json")
