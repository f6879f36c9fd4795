"""The threat field formula, written once for numpy, torch and CasADi.

c(x, t)   = base + scale * sum_i w_i(t) * g_i(x)
g_i(x)    = exp(-1/2 (x - a_i)^T Lambda_i (x - a_i))
w_i(t)    = a0_i                                  (static)
          = (a0_i / 2) * (1.5 + cos(a0_i t))      (time-varying)

Each function takes the two coordinates separately (``x1``, ``x2``: numpy arrays,
torch tensors or CasADi SX/MX expressions, broadcastable with each other and with
``t``) and dispatches ``exp``/``sin``/``cos`` to the matching backend, so the three
backends evaluate literally the same expression and cannot drift apart.
"""

from __future__ import annotations

import importlib

import numpy as np

from mintex.problem import Field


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


def _terms(field: Field, x1, x2, t):
    """Yield (scale * w_i(t), scale * dw_i/dt, g_i, d1, d2, Lambda_i) per peak."""
    xp = _backend(x1, x2, t)
    for r in field.rbf:
        d1 = x1 - r.center[0]
        d2 = x2 - r.center[1]
        (l11, l12), (_, l22) = r.Lambda
        g = xp.exp(-0.5 * (l11 * d1 * d1 + 2.0 * l12 * d1 * d2 + l22 * d2 * d2))
        if field.time_varying:
            w = field.scale * 0.5 * r.a0 * (1.5 + xp.cos(r.a0 * t))
            dw = -field.scale * 0.5 * r.a0 * r.a0 * xp.sin(r.a0 * t)
        else:
            w, dw = field.scale * r.a0, 0.0
        yield w, dw, g, d1, d2, (l11, l12, l22)


def value(field: Field, x1, x2, t=0.0):
    """c(x, t)."""
    total = 0.0 * x1 + field.base
    for w, _, g, *_ in _terms(field, x1, x2, t):
        total = total + w * g
    return total


def gradient(field: Field, x1, x2, t=0.0):
    """(dc/dx1, dc/dx2) at (x, t)."""
    g1 = 0.0 * x1
    g2 = 0.0 * x2
    for w, _, g, d1, d2, (l11, l12, l22) in _terms(field, x1, x2, t):
        g1 = g1 - w * g * (l11 * d1 + l12 * d2)
        g2 = g2 - w * g * (l12 * d1 + l22 * d2)
    return g1, g2


def time_derivative(field: Field, x1, x2, t=0.0):
    """dc/dt at (x, t); identically zero for static fields."""
    total = 0.0 * x1 + 0.0 * x2
    if not field.time_varying:
        return total
    for _, dw, g, *_ in _terms(field, x1, x2, t):
        total = total + dw * g
    return total


def grid(field: Field, workspace, n: int = 200, t: float = 0.0):
    """Sample c on an n x n grid of the workspace: (X1, X2, C), each (n, n), indexed [j, i] = (x2, x1)."""
    (a, b), (c, d) = workspace
    X1, X2 = np.meshgrid(np.linspace(a, b, n), np.linspace(c, d, n))
    return X1, X2, value(field, X1, X2, t)
