"""The local solves of shooting conditions: a batched damped Newton and the ``least_squares`` polish.

- :func:`batched_newton` refines a whole batch of square systems (one candidate per row) at
  once; the interior search and the wall-arc search use it;
- :func:`polish` runs ``scipy.optimize.least_squares`` (Levenberg-Marquardt) on one candidate
  at tight tolerances (``shooting-scipy``'s polish and ``pinn-shooting``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class NewtonResult(NamedTuple):
    """The outcome of :func:`batched_newton`."""

    z: np.ndarray  # (N, k) the unknowns reached
    r: np.ndarray  # (N, k) their last residuals (NaN where never evaluated)
    converged: np.ndarray  # (N,) bool
    steps: int  # Newton steps taken (by any row)


def batched_newton(evaluate, z, max_iter: int, tol: float, step_limit, patience: int = 4,
                   indexed: bool = False) -> NewtonResult:
    """Damped Newton on a batch of square systems.  evaluate(z (N,k)) -> (r (N,k), jac (N,k,k))
    (``indexed``: evaluate(z, rows) and step_limit(z, rows) with the row numbers of z in the batch);
    a candidate whose residual has not halved in ``patience`` steps is abandoned.
    Returns a :class:`NewtonResult`."""
    n = z.shape[0]
    r = np.full(z.shape, np.nan)
    conv = np.zeros(n, dtype=bool)
    alive = np.ones(n, dtype=bool)
    best = np.full(n, np.inf)
    stale = np.zeros(n, dtype=int)
    iters = 0
    for it in range(max_iter + 1):
        idx = np.nonzero(alive & ~conv)[0]
        if idx.size == 0:
            break
        ri, ji = evaluate(z[idx], idx) if indexed else evaluate(z[idx])
        r[idx] = ri
        ok = np.isfinite(ri).all(axis=1) & np.isfinite(ji).all(axis=(1, 2)) & (z[idx, -1] > 0)
        size = np.where(ok, np.abs(np.nan_to_num(ri, nan=np.inf)).max(axis=1), np.inf)
        improved = size < 0.5 * best[idx]
        stale[idx] = np.where(improved, 0, stale[idx] + 1)
        best[idx] = np.minimum(best[idx], size)
        ok &= stale[idx] < patience
        alive[idx[~ok]] = False
        done = ok & (size < tol)
        conv[idx[done]] = True
        step_idx = ok & ~done
        if it == max_iter or not step_idx.any():
            break
        iters += 1
        sel = idx[step_idx]
        jac, res = ji[step_idx], ri[step_idx]
        dz = np.zeros_like(res)
        good = np.abs(np.linalg.det(jac)) > 1e-300
        if good.any():
            dz[good] = -np.linalg.solve(jac[good], res[good][..., None])[..., 0]
        alive[sel[~good]] = False
        limit = step_limit(z[sel], sel) if indexed else step_limit(z[sel])
        factor = np.minimum(1.0, np.min(limit / np.maximum(np.abs(dz), 1e-300), axis=1))
        z[sel] = z[sel] + factor[:, None] * dz
    return NewtonResult(z, r, conv, iters)


@dataclass
class Polished:
    """The outcome of :func:`polish`."""

    z: np.ndarray  # the unknowns reached (z0 when least_squares raised)
    residual: float  # max |residual| there (inf when not finite or when least_squares raised)
    message: str  # why it stopped, one line
    nfev: int  # residual evaluations of least_squares (each also gives the Jacobian)


def polish(endpoint, problem, z0, rtol, max_nfev, h=1e-7) -> Polished:
    """``scipy.optimize.least_squares`` (method "lm", xtol = ftol = gtol = 1e-15, at most
    ``max_nfev`` evaluations) from ``z0`` on ``endpoint(problem, z (1, k), rtol, h) ->
    (r (1, k), jac (1, k, k), aux)``, whose last unknown is tf (tf <= 0 gets a large residual)."""
    from scipy.optimize import least_squares

    cache: dict = {}

    def ev(zz):
        key = tuple(zz)
        if key not in cache:
            if zz[-1] <= 0:
                cache[key] = (np.full(zz.size, 1e6), np.eye(zz.size))
            else:
                rr, jj, _ = endpoint(problem, np.atleast_2d(np.array(zz, float)), rtol, h=h)
                cache[key] = (rr[0], jj[0])
        return cache[key]

    try:
        ls = least_squares(lambda zz: ev(zz)[0], z0, jac=lambda zz: ev(zz)[1], method="lm",
                           xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=max_nfev)
    except Exception as exc:  # noqa: BLE001 - a broken polish is a failed extremal, not a crash
        return Polished(np.asarray(z0, float), float("inf"),
                        f"least_squares raised {type(exc).__name__}", len(cache))
    res = float(np.abs(ls.fun).max()) if np.all(np.isfinite(ls.fun)) else float("inf")
    return Polished(ls.x, res, f"least_squares stopped at residual {res:.2g} ({ls.message})", int(ls.nfev))
