"""Gridded threat fields: values on a regular grid, a tensor-product natural cubic spline between them.

A :class:`Grid` holds values on a regular grid of the rectangle ``x1`` x ``x2`` (rows along x2,
columns along x1: ``values[j][i]`` at (x1_i, x2_j)), static, or as frames at increasing ``times``
(``values[k][j][i]``).  The field is c(x, t) = base + scale * s(x, t) with s the tensor-product
natural cubic spline that interpolates the values (``scipy.interpolate.make_interp_spline``, axis by
axis), so c has continuous first and second derivatives everywhere inside the rectangle and the
frame times.  Outside, every coordinate is clamped to the rectangle (c takes the nearest edge value,
its derivative along a clamped coordinate is 0), and t to [t_first, t_last] (the field holds still
before the first frame and after the last).

:class:`Spline` evaluates s and its derivatives (de Boor's recursion, written once for numpy and
torch inputs; CasADi MX inputs get ``casadi.bspline`` nodes with the same knots and coefficients).
A B-spline lies within the range of the coefficients of the basis functions that do not vanish
there (convex hull property): :mod:`mintex.lower_bound` bounds s on each cell by its 16 local
coefficients, and :meth:`Spline.refined_min` bounds it everywhere for the positivity check
(docs/classical.md).

:func:`grid_from_json` checks a field's ``"grid"`` object (:class:`GridError`, one line naming the key:
NaN or inf, a shape that does not match the axes, axes not increasing or not uniform, fewer than 4
points on an axis, frame times not increasing).

See docs/benchmark.md (Gridded fields).
"""

from __future__ import annotations

import hashlib
import importlib
import json
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

DEGREE = 3
MIN_POINTS = 4  # per axis (time included)
MAX_GRID_POINTS = 4 * 10**6  # values of one grid, frames included
UNIFORM_RTOL = 1e-6  # axis spacing tolerance, relative to the mean spacing
MAX_MAGNITUDE = 1e100  # mintex.problem.MAX_MAGNITUDE (which imports this module, so cannot be imported here)


class GridError(ValueError):
    """A bad ``"grid"`` object (mintex.problem turns it into its ProblemError line)."""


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
        return Spline(self)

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


def _interp_coefficients(axis_points: np.ndarray, values: np.ndarray, axis: int):
    """(knots, coefficients) of the natural cubic spline interpolating ``values`` along ``axis``
    (the coefficient axis replaces it, in place)."""
    from scipy.interpolate import make_interp_spline

    s = make_interp_spline(axis_points, values, k=DEGREE, bc_type="natural", axis=axis)
    return np.asarray(s.t, float), np.moveaxis(np.asarray(s.c, float), 0, axis)


def _derivative(knots: np.ndarray, degree: int, coef: np.ndarray, axis: int):
    """(knots, degree, coefficients) of the derivative along ``axis`` of a B-spline."""
    c = np.moveaxis(coef, axis, 0)
    m = c.shape[0]
    den = (knots[degree + 1:degree + m] - knots[1:m]).reshape((-1,) + (1,) * (c.ndim - 1))
    d = degree * (c[1:] - c[:-1]) / den
    return knots[1:-1], degree - 1, np.moveaxis(d, 0, axis)


def _basis(xp, knots, degree: int, u):
    """(first basis index (N,), [N_0..N_degree] values (N,) each) of the ``degree`` B-splines not
    vanishing at u (N,) (clamped into the knot range): de Boor's triangular recursion."""
    n_basis = len(knots) - degree - 1
    lo, hi = float(knots[degree]), float(knots[n_basis])
    if xp is np:
        u = np.clip(u, lo, hi)
        span = np.clip(np.searchsorted(knots, u, side="right") - 1, degree, n_basis - 1)
        kt = knots
    else:  # torch
        u = xp.clamp(u, lo, hi)
        kt = xp.as_tensor(knots, dtype=u.dtype, device=u.device)
        span = xp.clamp(xp.searchsorted(kt, u.detach().contiguous(), right=True) - 1, degree, n_basis - 1)
    N = [u * 0.0 + 1.0]
    left = [None] + [u - kt[span + 1 - j] for j in range(1, degree + 1)]
    right = [None] + [kt[span + j] - u for j in range(1, degree + 1)]
    for j in range(1, degree + 1):
        saved, new = 0.0, []
        for r in range(j):
            temp = N[r] / (right[r + 1] + left[j - r])
            new.append(saved + right[r + 1] * temp)
            saved = left[j - r] * temp
        N = new + [saved]
    return span - degree, N


class Spline:
    """The tensor-product natural cubic spline s of a :class:`Grid`, and its derivatives.

    Axes: x1, x2 (and t); coefficients are indexed like the values ([t,] x2, x1)."""

    def __init__(self, grid: Grid):
        g1, g2 = grid.axes()
        k1, c = _interp_coefficients(g1, grid.values, axis=-1)
        k2, c = _interp_coefficients(g2, c, axis=-2)
        self.knots = [k1, k2]
        if grid.time_varying:
            kt, c = _interp_coefficients(np.asarray(grid.times, float), c, axis=0)
            self.knots.append(kt)
        self.coef = c
        self.bounds = [grid.x1, grid.x2] + ([(grid.times[0], grid.times[-1])] if grid.time_varying else [])
        self._parts: dict[tuple[int, ...], tuple] = {}
        self._mins: dict[int, float] = {}

    @property
    def dims(self) -> int:
        return len(self.knots)

    def part(self, order: tuple[int, ...]):
        """(knots per axis, degree per axis, coefficients) of the derivative of ``order`` per axis
        (x1, x2[, t])."""
        if order not in self._parts:
            knots, degrees, coef = list(self.knots), [DEGREE] * self.dims, self.coef
            for ax, n in enumerate(order):
                array_axis = {0: -1, 1: -2, 2: 0}[ax]
                for _ in range(n):
                    knots[ax], degrees[ax], coef = _derivative(knots[ax], degrees[ax], coef, array_axis)
            self._parts[order] = (knots, degrees, coef)
        return self._parts[order]

    def evaluate(self, x1, x2, t=0.0, order: tuple[int, ...] = (0, 0, 0)):
        """The derivative of ``order`` (d/dx1, d/dx2, d/dt counts) of s at the points, numpy or torch
        (shapes broadcast); 0 along a coordinate that is outside its range (clamped)."""
        order = tuple(order[:self.dims]) + (0,) * max(0, self.dims - len(order))
        if any(order[2:]) and self.dims == 2:
            return 0.0 * x1 + 0.0 * x2
        xp = _array_module(x1, x2, t)
        coords = [x1, x2] + ([t] if self.dims == 3 else [])
        if xp is np:
            coords = np.broadcast_arrays(*(np.asarray(c, float) for c in coords))
        else:
            coords = xp.broadcast_tensors(*(xp.as_tensor(c, dtype=_dtype(xp, x1, x2)) for c in coords))
        shape = coords[0].shape
        flat = [c.reshape(-1) for c in coords]
        knots, degrees, coef = self.part(order)
        bases = [_basis(xp, kn, dg, u) for kn, dg, u in zip(knots, degrees, flat)]
        C = coef if xp is np else xp.as_tensor(coef, dtype=flat[0].dtype, device=flat[0].device)
        total = 0.0
        (i1, n1), (i2, n2) = bases[0], bases[1]
        if self.dims == 2:
            for a, na in enumerate(n1):
                for b, nb in enumerate(n2):
                    total = total + na * nb * C[i2 + b, i1 + a]
        else:
            it, nt = bases[2]
            for a, na in enumerate(n1):
                for b, nb in enumerate(n2):
                    for e, ne in enumerate(nt):
                        total = total + na * nb * ne * C[it + e, i2 + b, i1 + a]
        for ax, n in enumerate(order):
            if n:  # outside its range the clamped coordinate does not move s
                lo, hi = self.bounds[ax]
                total = total * ((flat[ax] >= lo) & (flat[ax] <= hi))
        return total.reshape(shape)

    def casadi(self, x1, x2, t=0.0, order: tuple[int, ...] = (0, 0, 0)):
        """The same on CasADi MX expressions (rows or columns of points): ``casadi.bspline`` nodes."""
        import casadi as ca

        order = tuple(order[:self.dims]) + (0,) * max(0, self.dims - len(order))
        if any(order[2:]) and self.dims == 2:
            return 0.0 * x1 + 0.0 * x2
        knots, degrees, coef = self.part(order)
        coords = [ca.MX(c) for c in ([x1, x2] + ([t] if self.dims == 3 else []))]
        n = max(c.numel() for c in coords)
        shape = next((c.size1(), c.size2()) for c in coords if c.numel() == n)
        rows = [ca.repmat(c, 1, n) if c.numel() == 1 else ca.reshape(c, 1, n) for c in coords]
        clamped = [ca.fmin(ca.fmax(r, lo), hi) for r, (lo, hi) in zip(rows, self.bounds)]
        u = ca.MX.sym("u", self.dims)
        # casadi's coefficient vector is column-major over (x1, x2[, t]), x1 fastest: numpy's C order of
        # the ([t,] x2, x1) coefficient array.
        spline = ca.bspline(u, ca.DM(coef.ravel(order="C")), [list(k) for k in knots], degrees, 1, {})
        out = ca.Function("mintex_grid", [u], [spline]).map(n)(ca.vertcat(*clamped))
        for ax, m in enumerate(order):
            if m:
                lo, hi = self.bounds[ax]
                out = out * ca.logic_and(rows[ax] >= lo, rows[ax] <= hi)
        return ca.reshape(out, *shape)

    def refined_min(self, factor: int = 4) -> float:
        """A lower bound of s everywhere, tighter than the least coefficient: the coefficients of the
        same spline on knots refined ``factor`` times per data interval along each space axis (knot
        insertion; they converge to the spline's values as the knots refine), less a rounding margin.
        Time-varying: refined in space only, when the refined array stays under 8e6 coefficients."""
        if factor in self._mins:
            return self._mins[factor]
        from scipy.interpolate import BSpline, make_interp_spline

        c = self.coef
        if c.size * factor ** 2 > 8e6:
            return self.coefficient_min()
        for ax, array_axis in ((0, -1), (1, -2)):
            t = self.knots[ax]
            t = (t - t[0]) / (t[-1] - t[0])  # coefficients do not depend on the axis' units; [0, 1] rounds safely
            inner = t[DEGREE:-DEGREE]
            fine = np.concatenate([np.linspace(a, b, factor + 1)[:-1] for a, b in zip(inner[:-1], inner[1:])]
                                  + [inner[-1:]])
            tf = np.concatenate([[fine[0]] * DEGREE, fine, [fine[-1]] * DEGREE])
            greville = np.array([tf[i + 1:i + DEGREE + 1].mean() for i in range(tf.size - DEGREE - 1)])
            old = BSpline(t, np.moveaxis(c, array_axis, 0), DEGREE)
            c = np.moveaxis(make_interp_spline(greville, old(greville), k=DEGREE, t=tf).c, 0, array_axis)
        self._mins[factor] = float(c.min()) - 1e-12 * float(np.abs(c).max())
        return self._mins[factor]

    def coefficient_min(self) -> float:
        """A lower bound of s everywhere, all times: its least coefficient (convex hull property)."""
        return float(self.coef.min())


def _array_module(*values):
    for v in values:
        if type(v).__module__.startswith("torch"):
            return importlib.import_module("torch")
    return np


def _dtype(xp, *values):
    for v in values:
        if xp.is_tensor(v) and v.is_floating_point():
            return v.dtype
    return xp.float64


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
