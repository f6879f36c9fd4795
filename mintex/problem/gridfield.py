"""Gridded threat fields: values on a regular grid, a tensor-product natural cubic spline between them.

A :class:`Grid` holds values on a regular grid of the rectangle ``x1`` x ``x2`` (rows along x2,
columns along x1: ``values[j][i]`` at (x1_i, x2_j)), static, or as frames at increasing ``times``
(``values[k][j][i]``).  The field is c(x, t) = base + scale * s(x, t) with s the tensor-product
natural cubic spline that interpolates the values (``scipy.interpolate.make_interp_spline``, axis by
axis), so c has continuous first and second derivatives everywhere inside the rectangle and the
frame times.  Outside, every coordinate is clamped to the rectangle (c takes the nearest edge value,
its derivative along a clamped coordinate is 0), and t to [t_first, t_last] (the field holds still
before the first frame and after the last).

:class:`mintex.problem.spline.Spline` evaluates s and its derivatives (de Boor's recursion, written once for
numpy and torch inputs; CasADi MX inputs get ``casadi.bspline`` nodes with the same knots and
coefficients).
A B-spline lies within the range of the coefficients of the basis functions that do not vanish
there (convex hull property): :mod:`mintex.physics.lower_bound` bounds s on each cell by its 16 local
coefficients, and :meth:`Spline.refined_min` bounds it everywhere for the positivity check
(docs/classical.md).

:func:`grid_from_json` checks a field's ``"grid"`` object (:class:`GridError`, one line naming the key:
NaN or inf, a shape that does not match the axes, axes not increasing or not uniform, fewer than 4
points on an axis, frame times not increasing).

See docs/benchmark.md (Gridded fields).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from mintex.problem.spline import Spline

MIN_POINTS = 4  # per axis (time included)
MAX_GRID_POINTS = 4 * 10**6  # values of one grid, frames included
UNIFORM_RTOL = 1e-6  # axis spacing tolerance, relative to the mean spacing
MAX_MAGNITUDE = 1e100  # mintex.problem.spec.MAX_MAGNITUDE (which imports this module, so cannot be imported here)


class GridError(ValueError):
    """A bad ``"grid"`` object (mintex.problem.spec turns it into its ProblemError line)."""


@dataclass(frozen=True, eq=False)
class Grid:
    """Values (n2, n1) or frames (T, n2, n1) on the rectangle x1 x x2, frames at ``times``."""

    x1: tuple[float, float]
    x2: tuple[float, float]
    values: np.ndarray
    times: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        v = np.array(self.values, dtype=float)  # a private, read-only copy
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    @property
    def time_varying(self) -> bool:
        return len(self.times) > 0

    @cached_property
    def key(self) -> tuple:
        return (self.x1, self.x2, self.times, self.values.shape, hashlib.sha1(self.values.tobytes()).hexdigest())

    def __hash__(self) -> int:
        return hash(self.key)

    def __eq__(self, other) -> bool:
        return isinstance(other, Grid) and self.key == other.key

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        n2, n1 = self.values.shape[-2:]
        return np.linspace(*self.x1, n1), np.linspace(*self.x2, n2)

    @cached_property
    def spline(self) -> Spline:
        return Spline(*self.axes(), self.values, self.times if self.time_varying else ())

    def scaled(self, length: float, time: float = 1.0) -> Grid:
        """The same values on the rectangle times ``length``, frame times times ``time``."""
        return Grid((self.x1[0] * length, self.x1[1] * length), (self.x2[0] * length, self.x2[1] * length),
                    self.values, tuple(t * time for t in self.times))

    def mapped(self, matrix) -> Grid:
        """The grid under x -> matrix x, for a signed permutation matrix (quarter turns, mirror images:
        the maps that keep a grid on its axes); ValueError for any other."""
        m = np.asarray(matrix, float)
        v = self.values
        if m[0, 1] == 0 and m[1, 0] == 0 and abs(m[0, 0]) == 1 and abs(m[1, 1]) == 1:
            axes, signs = (self.x1, self.x2), (m[0, 0], m[1, 1])
        elif m[0, 0] == 0 and m[1, 1] == 0 and abs(m[0, 1]) == 1 and abs(m[1, 0]) == 1:
            axes, signs, v = (self.x2, self.x1), (m[0, 1], m[1, 0]), np.swapaxes(v, -1, -2)
        else:
            raise ValueError("a gridded field can be turned by quarter turns and mirrored only")
        new = []
        for k, ((lo, hi), s) in enumerate(zip(axes, signs)):
            if s < 0:
                lo, hi = -hi, -lo
                v = np.flip(v, axis=-1 - k)
            new.append((float(lo), float(hi)))
        return Grid(new[0], new[1], v, self.times)

    def to_json(self) -> dict:
        obj = {"x1": list(self.x1), "x2": list(self.x2), "values": self.values.tolist()}
        if self.times:
            obj["times"] = list(self.times)
        return obj



# -- the JSON object ------------------------------------------------------------------------------
def _axis(obj: Any, key: str, n: int) -> tuple[float, float]:
    """Bounds of an axis given as [lo, hi] or as its n increasing, uniform points."""
    if not isinstance(obj, (list, tuple)) or not obj or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in obj):
        raise GridError(f"{key}: expected [lo, hi] or the axis' points (numbers)")
    a = np.asarray(obj, float)
    if not np.all(np.isfinite(a)) or np.abs(a).max() > MAX_MAGNITUDE:
        raise GridError(f"{key}: not finite or too large")
    if a.size != 2 and a.size != n:
        raise GridError(f"{key}: {a.size} points, but the values have {n} along this axis")
    if not np.all(np.diff(a) > 0):
        raise GridError(f"{key}: not increasing")
    if a.size > 2:
        step = np.diff(a)
        if np.abs(step - step.mean()).max() > UNIFORM_RTOL * step.mean():
            raise GridError(f"{key}: not uniform (spacing from {step.min():.6g} to {step.max():.6g})")
    return float(a[0]), float(a[-1])


def _values(obj: Any, key: str, time_varying: bool) -> np.ndarray:
    if isinstance(obj, np.ndarray):
        v = obj
    else:
        if not isinstance(obj, list):
            raise GridError(f"{key}: expected a nested list of numbers or a file name (.npy or .csv)")
        try:
            v = np.array(obj, dtype=float)
        except (ValueError, TypeError):
            raise GridError(f"{key}: rows of unequal length or entries that are not numbers") from None
    want = 3 if time_varying else 2
    if v.ndim != want:
        what = "frames x rows x columns" if time_varying else "rows x columns"
        raise GridError(f"{key}: {v.ndim}-d values; a {'time-varying' if time_varying else 'static'} grid "
                     f"needs {want}-d ({what})")
    if v.size > MAX_GRID_POINTS:
        raise GridError(f"{key}: {v.size} values; at most {MAX_GRID_POINTS} are supported")
    if v.dtype.kind not in "fiu":
        raise GridError(f"{key}: values are not numbers")
    v = v.astype(float)
    bad = ~np.isfinite(v)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise GridError(f"{key}: {'NaN' if np.isnan(v[idx]) else 'inf'} at index {list(idx)}")
    if np.abs(v).max() > MAX_MAGNITUDE:
        raise GridError(f"{key}: a value is above the limit {MAX_MAGNITUDE:g}")
    for name, n in zip(("x2 (rows)", "x1 (columns)"), v.shape[-2:]):
        if n < MIN_POINTS:
            raise GridError(f"{key}: {n} points along {name}; at least {MIN_POINTS} are needed")
    return v


def grid_from_json(obj: Any, key: str, time_varying: bool) -> Grid:
    """The :class:`Grid` of a field's ``"grid"`` object (``values`` already loaded when it named a file)."""
    if not isinstance(obj, dict):
        raise GridError(f"{key}: expected an object with x1, x2, values" + (", times" if time_varying else ""))
    required = {"x1", "x2", "values"} | ({"times"} if time_varying else set())
    for k in sorted(required - set(obj)):
        raise GridError(f"{key}.{k}: missing")
    for k in sorted(set(obj) - required):
        extra = " (a static grid has no frame times)" if k == "times" else ""
        raise GridError(f"{key}.{k}: unknown key{extra}")
    if isinstance(obj["values"], str):
        raise GridError(f"{key}.values = {json.dumps(obj['values'])}: a file name is read from a problem "
                        "file only")
    v = _values(obj["values"], f"{key}.values", time_varying)
    x1 = _axis(obj["x1"], f"{key}.x1", v.shape[-1])
    x2 = _axis(obj["x2"], f"{key}.x2", v.shape[-2])
    times: tuple[float, ...] = ()
    if time_varying:
        t = obj["times"]
        if not isinstance(t, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in t):
            raise GridError(f"{key}.times: expected a list of numbers")
        ta = np.asarray(t, float)
        if ta.size != v.shape[0]:
            raise GridError(f"{key}.times: {ta.size} times for {v.shape[0]} frames")
        if not np.all(np.isfinite(ta)) or not np.all(np.diff(ta) > 0):
            raise GridError(f"{key}.times: not increasing")
        times = tuple(float(x) for x in ta)
    return Grid(x1, x2, v, times)
