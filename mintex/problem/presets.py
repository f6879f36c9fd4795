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

FIELD_PRESETS = ("paper-static", "paper-time-varying", "random:SEED", "random-tv:SEED", "random-grid:SEED",
                 "random-grid-tv:SEED", "radar", "grid:<field>@N")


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
