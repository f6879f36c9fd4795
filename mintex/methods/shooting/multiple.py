"""The pieces the two multiple shootings share (static: :class:`mintex.methods.shooting.static.StaticShooting`,
time-varying: :class:`mintex.methods.shooting.costate.CostateShooting`): the nodes of the grid seed,
the Levenberg-Marquardt solve of the conditions and the joining of the solution's arcs into one path.
See docs/shooting.md (step 2 and time-varying fields)."""

from __future__ import annotations

import numpy as np


def path_nodes(graph, problem, K: int):
    """The K arc starts of the grid's least-cost path, equally spaced along it: (nodes (K, 2), the
    path's headings there (K,), its length)."""
    path = graph.path(problem.x0, problem.xf)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    s = np.linspace(0.0, arc[-1], 4 * K + 1)
    pts = np.column_stack([np.interp(s, arc, path[:, i]) for i in range(2)])
    head = np.arctan2(*np.gradient(pts, axis=0).T[::-1])
    return pts[::4][:K], head[::4][:K], float(arc[-1])


def solve_lm(evaluate, z0, max_nfev: int):
    """Levenberg-Marquardt on the conditions from z0, ``evaluate(z)`` giving (residual, Jacobian) together
    (computed once per z): (z, max |residual|) or None when it fails or ends non-finite."""
    from scipy.optimize import least_squares

    cache: dict = {}

    def cached(z):
        key = tuple(z)
        if key not in cache:
            cache.clear()
            cache[key] = evaluate(z)
        return cache[key]

    try:
        ls = least_squares(lambda z: cached(z)[0], z0, jac=lambda z: cached(z)[1], method="lm",
                           max_nfev=max_nfev, xtol=1e-12, ftol=1e-12)
    except Exception:  # noqa: BLE001 - a failed seed is just no candidate
        return None
    if not np.all(np.isfinite(ls.fun)):
        return None
    return ls.x, float(np.abs(ls.fun).max())


def join_arcs(y, times, cost_row: int):
    """One path from K arcs sampled at the same local points: ``y`` (states, K, per) in place, ``times``
    (K, per) their times.  The running cost (row ``cost_row``) is carried across the arcs, and every arc
    but the last drops its end (the next one's start).  Returns (t, states (states, samples))."""
    K, per = y.shape[1], y.shape[2]
    y[cost_row] += np.concatenate([[0.0], np.cumsum(y[cost_row, :-1, -1])])[:, None]
    keep = [slice(None) if j == K - 1 else slice(0, per - 1) for j in range(K)]
    t = np.concatenate([times[j, keep[j]] for j in range(K)])
    return t, np.concatenate([y[:, j, keep[j]] for j in range(K)], axis=1)
