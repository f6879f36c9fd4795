"""Gridded threat maps from user input and from code: validation, value files, presets, an example.

- :func:`load_values` reads a sibling ``.npy`` or ``.csv`` file named by ``"values"`` (at most
  :data:`MAX_VALUES_BYTES`); :mod:`mintex.problem.loader` resolves the name relative to the problem file;
- :func:`sampled` samples any field on a grid (``grid:<field>@N`` presets), :func:`random_grid` is
  the ``random-grid:SEED`` / ``random-grid-tv:SEED`` preset, :func:`radar_map` the documented
  example of radar sites with range-dependent coverage (examples/radar.json).

Positivity (lam + c > 0) and covering the workspace are problem-level checks
(:meth:`mintex.problem.spec.Problem._check_grid`).  See docs/benchmark.md (Gridded fields).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mintex.problem.gridfield import MIN_POINTS, Grid

MAX_VALUES_BYTES = 64 * 2**20  # a values file: 64 MiB (a 2000 x 2000 float64 grid is 32 MB)


def _error(msg: str):
    from mintex.problem.spec import ProblemError

    return ProblemError(msg)


def load_values(path: Path, source: str) -> np.ndarray:
    """The array of a ``.npy`` (2-d or 3-d) or ``.csv`` (2-d: rows along x2) values file; a one-line
    ProblemError naming the file otherwise."""
    name = f"{source}: values file {path.name}"
    if path.suffix.lower() not in (".npy", ".csv"):
        raise _error(f"{name}: must end in .npy or .csv")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise _error(f"{name}: cannot read ({exc.strerror or type(exc).__name__})") from None
    if size > MAX_VALUES_BYTES:
        raise _error(f"{name}: larger than {MAX_VALUES_BYTES // 2**20} MiB, the most a values file may be")
    try:
        if path.suffix.lower() == ".npy":
            v = np.load(path, allow_pickle=False)
        else:
            v = np.loadtxt(path, delimiter=",", dtype=float, ndmin=2)
    except (OSError, ValueError, EOFError) as exc:
        why = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise _error(f"{name}: unreadable ({why})") from None
    if not isinstance(v, np.ndarray) or v.dtype.kind not in "fiu":
        raise _error(f"{name}: not an array of numbers")
    return v


# -- grids made by code ----------------------------------------------------------------------------
def sampled(field, workspace, n: int, times=None):
    """``field`` (any :class:`~mintex.problem.spec.Field`) sampled on an n x n grid of ``workspace`` (and at
    ``times`` when it is time-varying, default 41 frames over [0, 8] s): a gridded field with base 0
    and scale 1."""
    from mintex.problem.spec import Field

    (a, b), (c, d) = workspace
    g1, g2 = np.linspace(a, b, n), np.linspace(c, d, n)
    X1, X2 = np.meshgrid(g1, g2)
    if field.time_varying:
        ts = tuple(float(t) for t in (np.linspace(0.0, 8.0, 41) if times is None else times))
        vals = np.stack([field.threat(np.stack([X1, X2], -1), t) for t in ts])
        return Field("time_varying", (), 0.0, 1.0, Grid((a, b), (c, d), vals, ts))
    return Field("static", (), 0.0, 1.0, Grid((a, b), (c, d), field.threat(np.stack([X1, X2], -1))))


# The rectangle of every grid preset (grid:<field>@N, random-grid, radar): the paper's workspace grown
# by mintex.problem.domain.DOMAIN_MARGIN of its side on every side, the domain solvers use without the box
# constraint.  Outside a grid the field is clamped to its edge values (its gradient jumps to 0 there), so
# a grid of the workspace alone would change the unconstrained problem: measured on a radar map of
# [-15, 15]^2, the cheapest routes ran just outside it, where collocation and reference did not converge.
SAMPLED_BOX = ((-22.5, 22.5), (-22.5, 22.5))


def random_grid(seed: int, time_varying: bool = False, n: int = 91):
    """``random-grid:SEED``: smoothed random noise with a few ridges over :data:`SAMPLED_BOX` (0.5 m
    spacing), values in [1, 6] (base 1 as the paper's field, threat up to 5 above it).  Noise:
    numpy ``default_rng(SEED)`` normal values on the n x n grid, smoothed by a Gaussian of 2 m; 2 to
    4 ridges: segments with random ends in [-12, 12]^2 and widths U(0.6, 1.5) m, height U(0.5, 1).
    Time-varying: 21 frames at t = 0, 0.4, ... 8 s, the ridges drifting at U(-1, 1) m/s each axis."""
    from scipy.ndimage import gaussian_filter

    from mintex.problem.spec import Field

    rng = np.random.default_rng(seed)
    (lo, hi), _ = SAMPLED_BOX
    g = np.linspace(lo, hi, n)
    X1, X2 = np.meshgrid(g, g)
    step = g[1] - g[0]
    noise = gaussian_filter(rng.normal(size=(n, n)), 2.0 / step, mode="reflect")
    noise = (noise - noise.min()) / max(np.ptp(noise), 1e-12)
    ridges = [(rng.uniform(-12, 12, 2), rng.uniform(-12, 12, 2), rng.uniform(0.6, 1.5), rng.uniform(0.5, 1.0),
               rng.uniform(-1, 1, 2)) for _ in range(int(rng.integers(2, 5)))]
    times = np.linspace(0.0, 8.0, 21) if time_varying else np.zeros(1)

    def frame(t):
        z = 0.5 * noise
        for p, q, w, h, vel in ridges:
            p, q = p + vel * t, q + vel * t
            d = q - p
            s = np.clip(((X1 - p[0]) * d[0] + (X2 - p[1]) * d[1]) / max(d @ d, 1e-12), 0.0, 1.0)
            dist2 = (X1 - p[0] - s * d[0]) ** 2 + (X2 - p[1] - s * d[1]) ** 2
            z = z + h * np.exp(-0.5 * dist2 / w ** 2)
        return 1.0 + 5.0 * np.clip(z, 0.0, None) / 1.5

    vals = np.stack([frame(t) for t in times])
    if time_varying:
        return Field("time_varying", (), 0.0, 1.0, Grid(*SAMPLED_BOX, vals, tuple(float(t) for t in times)))
    return Field("static", (), 0.0, 1.0, Grid(*SAMPLED_BOX, vals[0]))


# The example map (examples/radar.json): radar sites (x1, x2, range R [m], peak detection power).
RADARS = ((-8.0, 6.0, 9.0, 4.0), (6.0, 8.0, 7.0, 3.0), (2.0, -7.0, 10.0, 5.0), (-10.0, -9.0, 6.0, 2.5))


def radar_map(n: int = 181, sites=RADARS, floor: float = 1.0):
    """Radar coverage on the paper's workspace: per site, the detection power of the radar equation
    (received power falls as 1/r^4), p / (1 + (r / (R/2))^4) (about p within R/2 of the site, p (R/2r)^4
    beyond), faded smoothly to 0 at the range R (the quintic smoothstep over [0.6 R, R]: continuous
    second derivatives), summed over the sites, plus a ``floor`` everywhere (1, as the paper's base).
    A static n x n grid over :data:`SAMPLED_BOX` (the sites on the paper's workspace), base 0, scale 1."""
    from mintex.problem.spec import Field

    (lo, hi), _ = SAMPLED_BOX
    g = np.linspace(lo, hi, n)
    X1, X2 = np.meshgrid(g, g)
    total = np.full(X1.shape, float(floor))
    for x, y, R, p in sites:
        r = np.hypot(X1 - x, X2 - y)
        power = p / (1.0 + (r / (0.5 * R)) ** 4)
        s = np.clip((R - r) / (0.4 * R), 0.0, 1.0)
        total += power * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
    return Field("static", (), 0.0, 1.0, Grid(*SAMPLED_BOX, total))


def grid_preset(name: str, key: str, resolve):
    """``grid:<field>@N`` (any other preset sampled on N x N points of :data:`SAMPLED_BOX`, 4 <= N <= 2001) and
    ``random-grid:SEED`` / ``random-grid-tv:SEED``; None when ``name`` is neither.  ``resolve`` turns
    a preset name into its field."""
    if name.startswith("grid:"):
        inner, _, n_text = name[len("grid:"):].rpartition("@")
        if not inner or not n_text.isdigit() or not MIN_POINTS <= int(n_text) <= 2001:
            raise _error(f"{key} = {json.dumps(name)}: expected grid:<field>@N with 4 <= N <= 2001")
        return sampled(resolve(inner, key), SAMPLED_BOX, int(n_text))
    for prefix, tv in (("random-grid:", False), ("random-grid-tv:", True)):
        if name.startswith(prefix):
            text = name[len(prefix):]
            if not text.isdigit():
                raise _error(f"{key} = {json.dumps(name)}: seed must be an integer >= 0")
            return random_grid(int(text), tv)
    return None

