"""The starts of ``ponn`` (:mod:`mintex.neural.ponn`) and of its wall arcs (:mod:`mintex.neural.ponn_walls`):
the fast PINN's neutral shapes (line, bulges, S-curves), polylines such as the fast-marching path, and the
fields (x, p, H_d) and tf that a start path gives the constrained expressions."""

from __future__ import annotations

import numpy as np

from mintex.problem import threat
from mintex.problem.spec import Problem


def starts(cfg) -> list[tuple[str, float, float]]:
    """(label, bulge a, S-curve b) of each start, as the fast PINN's ``initial_shapes``."""
    return ([(f"bulge{a:+g}" if a else "line", float(a), 0.0) for a in cfg.detours]
            + [(f"s{b:+g}", 0.0, float(b)) for b in cfg.s_detours])


def polyline_path(points: np.ndarray, n: int = 48):
    """tau -> (x, dx/dtau) (2, N) of a polyline flown at constant speed: resampled to ``n`` points uniform in
    arc length (:func:`mintex.physics.eikonal.resample`) and interpolated by a cubic spline (the fast-marching
    path's grid-scale kinks smoothed out)."""
    from scipy.interpolate import CubicSpline

    from mintex.physics.eikonal import resample

    nodes = resample(np.asarray(points, float)[None], n)[0]
    spline = CubicSpline(np.linspace(0.0, 1.0, n), nodes, axis=0)

    def path(tau):
        return spline(tau).T, spline(tau, 1).T
    return path


def start_path(problem: Problem, a: float, b: float):
    """tau -> (x, dx/dtau) (2, N): x0 + tau d + tau (1 - tau) S (4 a + 10.4 b s) n, s = 2 tau - 1, n the unit
    normal left of the start-goal line (the fast PINN's ``detour_offsets``): a bulge of height a S or an
    S-curve of height about b S."""
    d = problem.xf - problem.x0
    S = problem.distance
    nrm = np.array([-d[1], d[0]]) / S

    def path(tau):
        s = 2.0 * tau - 1.0
        off, doff = 4 * a + 10.4 * b * s, 20.8 * b
        x = problem.x0[:, None] + np.outer(d, tau) + np.outer(nrm, tau * (1 - tau) * S * off)
        dx = d[:, None] + np.outer(nrm, S * ((1 - 2 * tau) * off + tau * (1 - tau) * doff))
        return x, dx
    return path


def initial_fields(core, problem: Problem, path, n: int = 1001, t0: float = 0.0, h_end: float = 0.0):
    """(fields(tau), tf) of a start path: x along it, p = -(lam + c - H_d)/v (cos psi, sin psi) with psi its
    heading (H = H_d, dH/dpsi = 0), H_d = h_end - tf int_tau^1 dc/dt along it (h_end on static fields),
    tf = length / v; an arc of a longer path starts at time t0 (t = t0 + tau tf) and ends at H_d = h_end."""
    tq = np.linspace(0.0, 1.0, n)
    x, dx = path(tq)
    speed = np.hypot(dx[0], dx[1])
    tf = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tq))) / problem.speed
    tv = problem.field.time_varying
    hd = np.zeros(n)
    if tv:
        ct = threat.time_derivative(problem.field, x[0], x[1], t0 + tq * tf)
        inc = 0.5 * (ct[1:] + ct[:-1]) * np.diff(tq)
        hd[:-1] = -tf * np.cumsum(inc[::-1])[::-1]
        hd += h_end

    def fields(tau):
        xs, dxs = path(tau)
        c = threat.value(problem.field, xs[0], xs[1], t0 + tau * tf)
        h = np.interp(tau, tq, hd)
        p = -(problem.lam + c - h) / problem.speed * dxs / np.maximum(np.hypot(dxs[0], dxs[1]), 1e-300)
        return np.vstack([xs, p] + ([h] if tv else []))
    return fields, tf
