"""The tensor-product natural cubic spline of a gridded threat field, and its derivatives.

:class:`Spline` interpolates a :class:`mintex.problem.gridfield.Grid`'s values axis by axis
(``scipy.interpolate.make_interp_spline``, natural end conditions) and evaluates s and its partial
derivatives on numpy and torch inputs with one code path: per axis the 4 cubic B-splines that do not
vanish at a point and their derivatives (de Boor's triangle, The NURBS Book algorithm A2.3), one gather
of the 4 x 4 (x 4 in time) local coefficients, then a contraction per requested derivative
(:meth:`Spline.evaluate_many`: c and grad c, the pair the PINN losses and the PMP right-hand sides
need, share the bases and the gather).  CasADi MX inputs get ``casadi.bspline`` nodes with the same
knots and coefficients.  Every coordinate is clamped to its range; the derivative along a clamped
coordinate is 0.  :meth:`Spline.refined_min` and :meth:`Spline.coefficient_min` bound s from below
(convex hull property; docs/classical.md).
"""

from __future__ import annotations

import importlib

import numpy as np

DEGREE = 3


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


def _basis(xp, knots, degree: int, u, nder: int = 0):
    """(first basis index (M,), ders) for u (M,) clamped into the knot range: ``ders[k][r]`` (M,) is the
    k-th derivative of the r-th of the ``degree + 1`` B-splines that do not vanish at u, k = 0..nder
    (de Boor's triangle and its derivatives, The NURBS Book A2.3)."""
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
    p = degree
    left = [None] + [u - kt[span + 1 - j] for j in range(1, p + 1)]
    right = [None] + [kt[span + j] - u for j in range(1, p + 1)]
    ndu = {(0, 0): u * 0.0 + 1.0}  # (r, j): basis of degree j; (j, r) with j > r: knot differences
    for j in range(1, p + 1):
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    ders = [[ndu[r, p] for r in range(p + 1)]]
    ders += [[0.0 * u] * (p + 1) for _ in range(nder)]
    for r in range(p + 1):
        a = {(0, 0): 1.0}  # rows s1 = (k - 1) % 2 and s2 = k % 2 of the coefficient table
        for k in range(1, nder + 1):
            s1, s2, rk, pk = (k - 1) % 2, k % 2, r - k, p - k
            d = 0.0
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d = d + a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d = d + a[s2, k] * ndu[r, pk]
            ders[k][r] = d
    factor = p
    for k in range(1, nder + 1):
        ders[k] = [factor * d for d in ders[k]]
        factor *= p - k
    return span - degree, ders


class Spline:
    """The tensor-product natural cubic spline s through ``values`` ([t,] x2, x1) sampled at the axes ``g1``
    (x1, ascending), ``g2`` (x2) and, for a time-varying grid, the frame ``times``; and its derivatives.

    Axes: x1, x2 (and t); coefficients are indexed like the values.  A :class:`mintex.problem.gridfield.Grid`
    builds its own (``Grid.spline``)."""

    def __init__(self, g1: np.ndarray, g2: np.ndarray, values: np.ndarray, times=()):
        k1, c = _interp_coefficients(g1, values, axis=-1)
        k2, c = _interp_coefficients(g2, c, axis=-2)
        self.knots = [k1, k2]
        if len(times):
            kt, c = _interp_coefficients(np.asarray(times, float), c, axis=0)
            self.knots.append(kt)
        self.coef = c
        self.bounds = [(g1[0], g1[-1]), (g2[0], g2[-1])] + ([(times[0], times[-1])] if len(times) else [])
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
        return self.evaluate_many(x1, x2, t, (order,))[0]

    def evaluate_many(self, x1, x2, t=0.0, orders=((0, 0, 0),)) -> list:
        """:meth:`evaluate` for each of ``orders``, with one basis evaluation per axis and one gather
        of the local coefficients for all of them."""
        orders = [tuple(o[:self.dims]) + (0,) * max(0, self.dims - len(o)) for o in orders]
        xp = _array_module(x1, x2, t)
        coords = [x1, x2] + ([t] if self.dims == 3 else [])
        if xp is np:
            coords = np.broadcast_arrays(*(np.asarray(c, float) for c in coords))
        else:
            coords = xp.broadcast_tensors(*(xp.as_tensor(c, dtype=_dtype(xp, x1, x2)) for c in coords))
        shape = coords[0].shape
        flat = [c.reshape(-1) for c in coords]
        nder = [max(o[ax] for o in orders) for ax in range(self.dims)]
        stack = np.stack if xp is np else xp.stack
        first, bases = [], []  # per axis: (M,) first index; [(M, 4) per derivative order]
        for kn, u, n in zip(self.knots, flat, nder):
            i0, ders = _basis(xp, kn, DEGREE, u, min(n, DEGREE))
            first.append(i0)
            bases.append([stack(d, -1) for d in ders])
        C = self.coef if xp is np else xp.as_tensor(self.coef, dtype=flat[0].dtype, device=flat[0].device)
        n = self.coef.shape  # ([T,] n2, n1)
        ar = np.arange(DEGREE + 1)
        off = ar[:, None] * n[-1] + ar[None, :]  # (4 along x2, 4 along x1) flat offsets
        base = first[1] * n[-1] + first[0]
        if self.dims == 3:
            off = ar[:, None, None] * (n[-1] * n[-2]) + off[None]  # (t, x2, x1)
            base = base + first[2] * (n[-1] * n[-2])
        if xp is np:
            patch = np.take(C.ravel(), base.reshape((-1,) + (1,) * off.ndim) + off)
        else:
            patch = xp.take(C, base.reshape((-1,) + (1,) * off.ndim) + xp.as_tensor(off, device=base.device))
        einsum = np.einsum if xp is np else xp.einsum
        out, along_x1 = [], {}
        for order in orders:
            if self.dims == 2 and any(order[2:]):
                out.append((0.0 * x1 + 0.0 * x2) * (0.0 * flat[0].reshape(shape) + 1.0))
                continue
            if order[0] > DEGREE or order[1] > DEGREE or (self.dims == 3 and order[2] > DEGREE):
                out.append(0.0 * flat[0].reshape(shape))
                continue
            key = (order[0],) + tuple(order[2:])
            if key not in along_x1:  # contract x1 (and t) first: orders that differ in x2 share it
                along_x1[key] = einsum("mba,ma->mb", patch, bases[0][order[0]]) if self.dims == 2 else \
                    einsum("mtba,ma,mt->mb", patch, bases[0][order[0]], bases[2][order[2]])
            total = einsum("mb,mb->m", along_x1[key], bases[1][order[1]])
            for ax, n in enumerate(order):
                if n:  # outside its range the clamped coordinate does not move s
                    lo, hi = self.bounds[ax]
                    total = total * ((flat[ax] >= lo) & (flat[ax] <= hi))
            out.append(total.reshape(shape))
        return out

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
