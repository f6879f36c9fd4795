"""The heading sweep of a static field: candidate (psi0, tf) of the extremals to the goal.

:func:`heading_sweep` fans out initial headings from the start, integrates them to a generous
horizon, bisects the heading intervals whose wavefront sweeps over (or winds around) the goal
and returns the crossings and close approaches found (:class:`Candidates`), the candidate
extremals that shooting then refines.  ``shooting-scipy`` and ``shooting-gekko`` use it; the
sweep primitives are :mod:`mintex.methods.shooting.sweep`'s.  See docs/shooting.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mintex.methods.shooting.ode import HeadingODE
from mintex.methods.shooting.sweep import (
    Split,
    close_approach_mask,
    crossings,
    pad_samples,
    refine_levels,
    samples_needed,
    segments,
    winding,
)


@dataclass
class Candidates:
    """Close approaches to the goal found by a sweep, best (smallest miss) first."""

    psi0: np.ndarray  # (k,) initial heading [rad]
    t: np.ndarray  # (k,) time of the close approach [s]
    miss: np.ndarray  # (k,) distance to the goal there [m]
    extra: np.ndarray | None = None  # (k,) any per-start parameter (e.g. the co-state norm)


def close_approaches(t, x1, x2, goal, params, near: float, max_candidates: int, extra=None) -> Candidates:
    """Time-local minima of the distance to the goal that are also not beaten by the
    neighbouring starts of the sweep at about the same time (:func:`close_approach_mask`).

    t (G,), x1/x2 (M, G) sampled trajectories of M starts ordered around the circle."""
    d = np.hypot(x1 - goal[0], x2 - goal[1])  # (M, G)
    rows, cols = np.nonzero(close_approach_mask(d, near, circular=True))
    keep = sorted((d[i, k], i, k) for i, k in zip(rows, cols))[:max_candidates]
    idx = np.array([i for _, i, _ in keep], dtype=int)
    tk = np.array([t[k] for _, _, k in keep], dtype=float)
    miss = np.array([dd for dd, _, _ in keep], dtype=float)
    return Candidates(np.asarray(params)[idx], tk, miss, None if extra is None else np.asarray(extra)[idx])


class Crossing(NamedTuple):
    """The wavefront between the rays of headings lo and hi passes the goal after sample k."""

    lo: float
    hi: float
    k: int


def heading_sweep(ode: HeadingODE, n_headings: int = 72, horizon: float = 3.0, rtol: float = 1e-6,
                  near: float = 0.35, max_candidates: int = 16, n_grid: int = 600, depth: int = 12,
                  max_rays: int = 16, cost_margin: float = 1.5,
                  fan: tuple[float, float] | None = None) -> Candidates:
    """Candidate (psi0, tf) of the extremals from the start to the goal of ``ode.problem``.

    Fans out ``n_headings`` initial headings, integrates them to ``horizon`` times
    the straight-line travel time and finds every place where the wavefront (the
    segment between two neighbouring rays at one time) sweeps over the goal: an
    extremal reaches the goal between those two rays at about that time.  Each such
    heading interval is bisected (new rays, all integrated together) until its two
    rays pass within 3% of the start-goal distance of each other, up to ``depth``
    times; so is every sector whose swept region encloses the goal (winding test),
    so extremals threading narrow gaps between peaks, where the endpoint is
    extremely sensitive to psi0, are found too.  Crossings whose cost so far
    exceeds ``cost_margin`` times the cheapest one are dropped; the rest are
    returned cheapest first.  With ``fan = (centre, half_width)`` only that range of
    headings is swept.  Close approaches (within ``near`` times the distance) fill the
    remaining slots up to ``max_candidates``."""
    prob = ode.problem
    goal = prob.xf
    if fan is None:  # the full circle, starting opposite the goal
        step = 2 * np.pi / n_headings
        psi0 = np.arctan2(*(goal - prob.x0)[::-1]) - np.pi + step * np.arange(n_headings)
    else:  # a local fan (centre, half-width)
        psi0 = fan[0] + np.linspace(-fan[1], fan[1], n_headings)
    t_end = horizon * prob.distance / prob.speed
    tg = np.linspace(0.0, t_end, n_grid)
    sol = ode.integrate(psi0, t_end, rtol, t_eval=tg)
    if not sol.success:
        return Candidates(np.empty(0), np.empty(0), np.empty(0))
    y = sol.y.reshape(4, n_headings, -1)
    close = close_approaches(sol.t, y[0], y[1], goal, psi0, near * prob.distance, max_candidates)
    rays = {float(h): y[[0, 1, 3], i].T for i, h in enumerate(psi0)}  # heading -> (G, 3) of x1, x2, J
    heads = list(psi0)
    if fan is None:
        rays[float(psi0[0] + 2 * np.pi)] = rays[float(psi0[0])]
        heads.append(psi0[0] + 2 * np.pi)
    stop, wide = 0.03 * prob.distance, 0.2 * prob.distance
    found: list[Crossing] = []

    def approx_cost(c: Crossing):
        return min(rays[float(c.lo)][c.k, 2], rays[float(c.hi)][c.k, 2])

    def scan(sectors, _level) -> list[Split]:
        bound = cost_margin * min((approx_cost(c) for c in found), default=np.inf)
        split = []
        for lo, hi in sectors:
            pending = []
            for c in _crossings(rays, lo, hi, goal, wide):
                if approx_cost(c) > bound:
                    continue  # already far dearer than a resolved crossing
                gap = np.linalg.norm(rays[float(hi)][c.k, :2] - rays[float(lo)][c.k, :2])
                (pending if gap > stop else found).append(c)
            if pending:
                split.append(Split(min(approx_cost(c) for c in pending), (lo, hi),
                                   samples_needed(max(c.k for c in pending))))
            elif _encloses(rays, lo, hi, goal):
                split.append(Split(np.inf, (lo, hi), n_grid))
        return sorted(split, key=lambda s_: s_.priority)[:max_rays]

    def bisect(chosen: list[Split], n_need: int):
        mids = np.array([0.5 * (c.interval[0] + c.interval[1]) for c in chosen])
        sol = ode.integrate(mids, tg[n_need - 1], rtol, t_eval=tg[:n_need])  # only as far as needed
        if not sol.success:
            return None
        ym = pad_samples(sol.y.reshape(4, mids.size, -1), n_grid)  # NaN past the end: no crossing there
        sectors = []
        for i, c in enumerate(chosen):
            lo, hi = c.interval
            rays[float(mids[i])] = ym[[0, 1, 3], i].T
            sectors += [(lo, float(mids[i])), (float(mids[i]), hi)]
        return sectors

    refine_levels([(heads[i], heads[i + 1]) for i in range(len(heads) - 1)], scan, bisect, depth, n_grid)
    return _ranked(sorted(found, key=approx_cost), rays, tg, goal, stop, close, t_end, max_candidates)


def _crossings(rays: dict, lo, hi, goal, wide: float) -> list[Crossing]:
    """Where the wavefront between the rays of headings lo and hi sweeps over the goal."""
    a, b = rays[float(lo)], rays[float(hi)]
    hit = crossings(segments(a[:, 0], a[:, 1], b[:, 0], b[:, 1], goal), wide, wide_at_both_samples=False)
    return [Crossing(lo, hi, k) for k in np.nonzero(hit)[0]]


def _encloses(rays: dict, lo, hi, goal) -> bool:
    """Does the loop ray lo - segment - ray hi wind around the goal at some time?  Then an
    extremal of this sector reaches the goal, even where no segment test fires."""
    a, b = rays[float(lo)], rays[float(hi)]
    wind, _ = winding(a[:, 0], a[:, 1], b[:, 0], b[:, 1], goal)
    with np.errstate(invalid="ignore"):
        return bool(np.any(np.abs(wind) > np.pi))


def _ranked(found: list[Crossing], rays: dict, tg, goal, stop: float, close: Candidates, t_end: float,
            max_candidates: int) -> Candidates:
    """The resolved crossings (cheapest first), then the close approaches, each extremal once."""
    rows = []
    for lo, hi, k in found:
        a, b = rays[float(lo)][k, :2], rays[float(hi)][k, :2]
        da, db = np.linalg.norm(a - goal), np.linalg.norm(b - goal)
        if min(da, db) <= 3 * stop:  # a resolved crossing, not a leftover false alarm
            rows.append((float(np.angle(np.exp(1j * (lo if da <= db else hi)))), tg[k], min(da, db)))
    rows += list(zip(close.psi0, close.t, close.miss))
    kept: list[tuple] = []
    for r in rows:  # neighbouring intervals and samples report the same crossing: keep it once
        if not any(abs(np.angle(np.exp(1j * (r[0] - q[0])))) < 2e-3 and abs(r[1] - q[1]) < 0.02 * t_end
                   for q in kept):
            kept.append(r)
    rows = kept[:max_candidates]
    return Candidates(*(np.array([r[i] for r in rows], dtype=float) for i in range(3)))
