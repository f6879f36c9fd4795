"""The threat field formula, written once for numpy, torch and CasADi.

c(x, t)   = base + scale * sum_i w_i(t) * g_i(x)
g_i(x)    = exp(-1/2 (x - a_i)^T Lambda_i (x - a_i))
w_i(t)    = a0_i                                  (static)
          = (a0_i / 2) * (1.5 + cos(a0_i t))      (time-varying)
          = a0_i * (1 + S_a(t)), centre a_i + S(t)  (time-varying, moving peaks: mintex.problem.motion)

Each function takes the two coordinates separately (``x1``, ``x2``: numpy arrays,
torch tensors or CasADi SX/MX expressions, broadcastable with each other and with
``t``) and dispatches ``exp``/``sin``/``cos`` to the matching backend, so the three
backends evaluate literally the same expression (:func:`_peak`) and cannot drift
apart.  Numpy and torch inputs evaluate every peak at once on a trailing peak axis (one array
expression: the evaluator's quadrature and the PINN losses call it on thousands of points); CasADi and
Gekko inputs, which build an expression graph once, loop over the peaks.  :func:`derivatives` gives c, its
gradient and dc/dt in one pass; :func:`second_derivatives` (numpy) adds the Hessian and the
time derivatives of the gradient.  A gridded field (``field.grid``, :mod:`mintex.problem.gridfield`) is
base + scale * its spline, on numpy, torch and CasADi MX inputs alike (no Gekko form).
"""

from __future__ import annotations

import functools
import importlib
from typing import Any, Protocol

import numpy as np


class Field(Protocol):
    """What this module reads of a field (:class:`mintex.problem.spec.Field` is the one implementation): the
    peaks' stacked parameters, the base and scale, and a gridded field's grid.  Declared here so that the
    formula does not import the spec that uses it."""

    kind: str
    base: float
    scale: float
    grid: Any  # mintex.problem.gridfield.Grid or None

    @property
    def time_varying(self) -> bool: ...

    @property
    def arrays(self) -> dict[str, np.ndarray]: ...


def _backend(*values):
    """The math module (numpy, torch, casadi, or Gekko's functions) that matches the inputs."""
    for v in values:
        mod = type(v).__module__
        if mod.startswith("casadi"):
            return importlib.import_module("casadi")
        if mod.startswith("torch"):
            return importlib.import_module("torch")
        if mod.startswith("gekko"):
            return _gekko_math()
    return np


def _gekko_math():
    """exp/sin/cos of Gekko expressions (GEKKO's own functions; they do not use the model)."""
    from types import SimpleNamespace

    from gekko import GEKKO

    return SimpleNamespace(exp=lambda x: GEKKO.exp(None, x), sin=lambda x: GEKKO.sin(None, x),
                           cos=lambda x: GEKKO.cos(None, x))


def _peak(field: Field, xp, a0, cx, cy, l11, l12, l22, x1, x2, t, motion=None):
    """One peak's (scale * w(t), scale * dw/dt, g, d1, d2, u1, u2): the formula, written once.

    (d1, d2) = x - centre(t) and (u1, u2) the centre's velocity (0.0 for a fixed centre).  The peak
    parameters are numbers (one peak) or tensors over a trailing peak axis (all peaks at once, with
    x1, x2, t given that axis).  ``motion``: a moving peak's (S_a, S_a', S_1, S_1', S_2, S_2') at t."""
    u1 = u2 = 0.0
    if motion is not None:
        sa, dsa, s1, u1, s2, u2 = motion
        cx, cy = cx + s1, cy + s2
    d1 = x1 - cx
    d2 = x2 - cy
    g = xp.exp(-0.5 * (l11 * d1 * d1 + 2.0 * l12 * d1 * d2 + l22 * d2 * d2))
    if motion is not None:
        w, dw = field.scale * a0 * (1.0 + sa), field.scale * a0 * dsa
    elif field.time_varying:
        w = field.scale * 0.5 * a0 * (1.5 + xp.cos(a0 * t))
        dw = -field.scale * 0.5 * a0 * a0 * xp.sin(a0 * t)
    else:
        w, dw = field.scale * a0, 0.0
    return w, dw, g, d1, d2, u1, u2


def _series_terms(xp, rows, t):
    """(S, S') of one series given as rows (A, omega, phi') in sine form, term by term (graph backends)."""
    s = ds = 0.0
    for a, w, p in rows:
        s = s + a * xp.sin(w * t + p)
        ds = ds + a * w * xp.cos(w * t + p)
    return s, ds


def _series_stacked(xp, cols, t):
    """(S, S', S'') of every peak's series at once: ``cols`` = (A, omega, phi') arrays (K, M), t a number or
    an array with the peak axis (..., 1); the result has the peak axis last."""
    a, w, p = cols
    arg = w * (t[..., None] if getattr(t, "ndim", 0) else t) + p
    s, c = xp.sin(arg), xp.cos(arg)
    return (a * s).sum(-1), (a * w * c).sum(-1), -(a * w * w * s).sum(-1)


def _terms(field: Field, x1, x2, t):
    """Yield (scale * w_i(t), scale * dw_i/dt, g_i, d1, d2, u1, u2, Lambda_i) per peak."""
    xp = _backend(x1, x2, t)
    for r in field.rbf:
        (l11, l12), (_, l22) = r.Lambda
        motion = None
        if r.motion is not None:
            motion = tuple(v for name in ("amplitude", "x1", "x2")
                           for v in _series_terms(xp, r.motion.sine(name).tolist(), t))
        yield (*_peak(field, xp, r.a0, r.center[0], r.center[1], l11, l12, l22, x1, x2, t, motion),
               (l11, l12, l22))


@functools.lru_cache(maxsize=64)
def _peak_tensors(field: Field, dtype, device):
    """(a0, cx, cy, l11, l12, l22), each a (K,) tensor."""
    import torch

    return tuple(torch.tensor(col, dtype=dtype, device=device) for col in _peak_columns(field))


@functools.lru_cache(maxsize=64)
def _motion_columns(field: Field):
    """Moving peaks' series in sine form: for amplitude, x1, x2, (A, omega, phi') read-only arrays (K, M), M
    the most terms of any series (zero-padded); None for a field without motion."""
    if not field.moving:
        return None
    names = ("amplitude", "x1", "x2")
    m = max(1, max(len(getattr(r.motion, n)) for r in field.rbf for n in names))
    out = []
    for n in names:
        cols = np.zeros((3, len(field.rbf), m))
        for i, r in enumerate(field.rbf):
            rows = r.motion.sine(n)
            cols[:, i, :len(rows)] = rows.T
        cols.setflags(write=False)
        out.append(tuple(cols))
    return tuple(out)


@functools.lru_cache(maxsize=64)
def _motion_tensors(field: Field, dtype, device):
    import torch

    return tuple(tuple(torch.tensor(c, dtype=dtype, device=device) for c in s) for s in _motion_columns(field))


@functools.lru_cache(maxsize=64)
def _peak_columns(field: Field):
    """(a0, cx, cy, l11, l12, l22), each a read-only (K,) float array."""
    cols = np.array([(r.a0, r.center[0], r.center[1], r.Lambda[0][0], r.Lambda[0][1], r.Lambda[1][1])
                     for r in field.rbf], dtype=float).T
    cols.setflags(write=False)
    return tuple(cols)


def _stacked(field: Field, x1, x2, t):
    """Numpy or torch inputs: every peak at once on a trailing peak axis (a few large operations instead
    of a dozen small ones per peak).  Returns (w, dw, g, d1, d2, u1, u2, (l11, l12, l22)) with the peak
    axis last."""
    if getattr(_backend(x1, x2, t), "__name__", "") == "torch":
        import torch

        x1, x2 = torch.as_tensor(x1), torch.as_tensor(x2)
        like = x1 if x1.is_floating_point() else x2
        a0, cx, cy, l11, l12, l22 = _peak_tensors(field, like.dtype, like.device)
        xp = torch
        if torch.is_tensor(t):
            t = t[..., None]
        series = _motion_tensors(field, like.dtype, like.device) if field.moving else None
    else:
        x1, x2 = np.asarray(x1, dtype=float), np.asarray(x2, dtype=float)
        a0, cx, cy, l11, l12, l22 = _peak_columns(field)
        xp = np
        if np.ndim(t):
            t = np.asarray(t, dtype=float)[..., None]
        series = _motion_columns(field)
    motion = None
    if series is not None:
        motion = tuple(v for cols in series for v in _series_stacked(xp, cols, t)[:2])
    return (*_peak(field, xp, a0, cx, cy, l11, l12, l22, x1[..., None], x2[..., None], t, motion),
            (l11, l12, l22))


def _stacked_input(field: Field, *values) -> bool:
    """Inputs that :func:`_stacked` takes: numpy (arrays or numbers) or torch, for a field with peaks."""
    return field.grid is None and bool(field.rbf) and getattr(_backend(*values), "__name__", "") in ("torch",
                                                                                                 "numpy")


def _sum_value(field: Field, w, g):
    return (w * g).sum(-1) + field.base


def _sum_gradient(w, g, d1, d2, lam):
    l11, l12, l22 = lam
    wg = w * g
    return -(wg * (l11 * d1 + l12 * d2)).sum(-1), -(wg * (l12 * d1 + l22 * d2)).sum(-1)


def _rate(w, dw, g, d1, d2, u1, u2, lam):
    """Each peak's dc_i/dt = g (dw + w (Lambda d) . u): its weight's change and its centre's drift."""
    if isinstance(u1, float) and u1 == 0.0 and isinstance(u2, float) and u2 == 0.0:
        return dw * g
    l11, l12, l22 = lam
    return g * (dw + w * ((l11 * d1 + l12 * d2) * u1 + (l12 * d1 + l22 * d2) * u2))


def _grid_part(field: Field, x1, x2, t, order):
    """base (order 0) + scale * the spline's derivative of ``order`` for a gridded field."""
    return _grid_parts(field, x1, x2, t, (order,))[0]


def _grid_parts(field: Field, x1, x2, t, orders):
    """:func:`_grid_part` for each of ``orders``, numpy and torch ones in one spline evaluation."""
    sp = field.grid.spline
    name = getattr(_backend(x1, x2, t), "__name__", "")
    if name not in ("numpy", "torch", "casadi"):
        raise TypeError("gridded fields have no Gekko form")
    s = [sp.casadi(x1, x2, t, o) for o in orders] if name == "casadi" else sp.evaluate_many(x1, x2, t, orders)
    return [field.scale * si + (field.base if not any(o) else 0.0) for si, o in zip(s, orders)]


def value(field: Field, x1, x2, t=0.0):
    """c(x, t)."""
    if field.grid is not None:
        return _grid_part(field, x1, x2, t, (0, 0, 0))
    if _stacked_input(field, x1, x2, t):
        w, _, g, *_ = _stacked(field, x1, x2, t)
        return _sum_value(field, w, g)
    total = 0.0 * x1 + field.base
    for w, _, g, *_ in _terms(field, x1, x2, t):
        total = total + w * g
    return total


def gradient(field: Field, x1, x2, t=0.0):
    """(dc/dx1, dc/dx2) at (x, t)."""
    if field.grid is not None:
        return tuple(_grid_parts(field, x1, x2, t, ((1, 0, 0), (0, 1, 0))))
    if _stacked_input(field, x1, x2, t):
        w, _, g, d1, d2, _, _, lam = _stacked(field, x1, x2, t)
        return _sum_gradient(w, g, d1, d2, lam)
    g1 = 0.0 * x1
    g2 = 0.0 * x2
    for w, _, g, d1, d2, _, _, (l11, l12, l22) in _terms(field, x1, x2, t):
        g1 = g1 - w * g * (l11 * d1 + l12 * d2)
        g2 = g2 - w * g * (l12 * d1 + l22 * d2)
    return g1, g2


def time_derivative(field: Field, x1, x2, t=0.0):
    """dc/dt at (x, t); identically zero for static fields."""
    if field.grid is not None:
        return _grid_part(field, x1, x2, t, (0, 0, 1))
    total = 0.0 * x1 + 0.0 * x2
    if not field.time_varying:
        return total
    if _stacked_input(field, x1, x2, t):
        return total + _rate(*_stacked(field, x1, x2, t)).sum(-1)
    for parts in _terms(field, x1, x2, t):
        total = total + _rate(*parts)
    return total


def derivatives(field: Field, x1, x2, t=0.0):
    """(c, dc/dx1, dc/dx2, dc/dt) in one pass over the peaks (the PINN losses need all four)."""
    if field.grid is not None:
        return tuple(_grid_parts(field, x1, x2, t, ((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1))))
    if not _stacked_input(field, x1, x2, t):
        return (value(field, x1, x2, t), *gradient(field, x1, x2, t), time_derivative(field, x1, x2, t))
    parts = _stacked(field, x1, x2, t)
    w, dw, g, d1, d2, _, _, lam = parts
    c = _sum_value(field, w, g)
    ct = _rate(*parts).sum(-1) if field.time_varying else 0.0 * c
    return (c, *_sum_gradient(w, g, d1, d2, lam), ct)


def second_derivatives(field: Field, x1, x2, t=0.0):
    """Numpy only, per point (x1, x2 arrays (N,); t an array (N,) or a scalar): c, its gradient
    (c1, c2), its Hessian (c11, c12, c22), ct, (ct1, ct2) and ctt, all peaks at once (the Jacobians of
    the PMP residuals need the Hessian; the formula is :func:`_peak`'s, differentiated by hand and
    tested against :func:`gradient` and finite differences; a gridded field's from its spline)."""
    if field.grid is not None:
        orders = ((0, 0, 0), (1, 0, 0), (0, 1, 0), (2, 0, 0), (1, 1, 0), (0, 2, 0), (0, 0, 1), (1, 0, 1),
                  (0, 1, 1), (0, 0, 2))
        d = dict(zip(orders, _grid_parts(field, x1, x2, t, orders)))
        return (d[0, 0, 0], (d[1, 0, 0], d[0, 1, 0]), (d[2, 0, 0], d[1, 1, 0], d[0, 2, 0]), d[0, 0, 1],
                (d[1, 0, 1], d[0, 1, 1]), d[0, 0, 2])
    arr = field.arrays
    a0, ctr, lam = arr["a0"], arr["center"], arr["Lambda"]
    l11, l12, l22 = lam[:, 0, 0], lam[:, 0, 1], lam[:, 1, 1]
    if field.moving:  # centres at t, their velocity u and acceleration v; the weights' series
        tt = np.broadcast_to(np.asarray(t, float), x1.shape)[:, None]
        (sa, dsa, ddsa), (s1, u1, v1), (s2, u2, v2) = (_series_stacked(np, c, tt) for c in _motion_columns(field))
        d1, d2 = x1[:, None] - (ctr[:, 0] + s1), x2[:, None] - (ctr[:, 1] + s2)
        w, dw, ddw = (field.scale * a0 * v for v in (1.0 + sa, dsa, ddsa))
    else:
        d1, d2 = x1[:, None] - ctr[:, 0], x2[:, None] - ctr[:, 1]  # (N, K)
        if field.time_varying:
            tt = np.broadcast_to(np.asarray(t, float), x1.shape)[:, None]
            cos, sin = np.cos(a0 * tt), np.sin(a0 * tt)
            w = field.scale * 0.5 * a0 * (1.5 + cos)
            dw, ddw = -field.scale * 0.5 * a0 ** 2 * sin, -field.scale * 0.5 * a0 ** 3 * cos
        else:
            w, dw, ddw = field.scale * a0, 0.0 * a0, 0.0 * a0
    q1, q2 = l11 * d1 + l12 * d2, l12 * d1 + l22 * d2  # L d
    g = np.exp(-0.5 * (d1 * q1 + d2 * q2))
    wg = w * g
    c = field.base + wg.sum(-1)
    grad = (-(wg * q1).sum(-1), -(wg * q2).sum(-1))
    hess = ((wg * (q1 * q1 - l11)).sum(-1), (wg * (q1 * q2 - l12)).sum(-1), (wg * (q2 * q2 - l22)).sum(-1))
    if not field.moving:  # fixed centres: dc_i/dt = g dw
        dg = dw * g
        return c, grad, hess, dg.sum(-1), (-(dg * q1).sum(-1), -(dg * q2).sum(-1)), (ddw * g).sum(-1)
    # dc_i/dt = g (dw + w s), s = (L d) . u; its x-gradient and t-derivative
    s = q1 * u1 + q2 * u2
    dg = g * (dw + w * s)
    ct_x = (-(dg * q1) + wg * (l11 * u1 + l12 * u2)).sum(-1), (-(dg * q2) + wg * (l12 * u1 + l22 * u2)).sum(-1)
    utlu = l11 * u1 * u1 + 2.0 * l12 * u1 * u2 + l22 * u2 * u2
    ctt = (g * (ddw + 2.0 * dw * s + w * (s * s - utlu + q1 * v1 + q2 * v2))).sum(-1)
    return c, grad, hess, dg.sum(-1), ct_x, ctt


def grid(field: Field, workspace, n: int = 200, t: float = 0.0):
    """Sample c on an n x n grid of the workspace: (X1, X2, C), each (n, n), indexed [j, i] = (x2, x1)."""
    (a, b), (c, d) = workspace
    X1, X2 = np.meshgrid(np.linspace(a, b, n), np.linspace(c, d, n))
    return X1, X2, value(field, X1, X2, t)
