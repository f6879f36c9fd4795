"""The wall sweep: seeds of the interior arcs of wall-riding extremals.

Fans of rays start on every wall with the heading +-e, and at the start and the goal with
headings round the circle (:mod:`mintex.methods.shooting.wall_geometry`); all are integrated in one
stacked integration.  The reduced heading ODE is reversible, so a wall ray through the goal is
an exit arc, one through the start (flown backwards) an entry arc, one that touches another wall
tangentially a wall-to-wall arc, and a start / goal ray that touches a wall an entry / exit arc.
:func:`sweep` finds the ray intervals where the wavefront passes over the start or the goal or
where the closest approach to a wall changes from staying inside to crossing it
(:func:`events`), refines those that can be part of a chain cheaper than the cap
(:func:`rank_pending`, by the chains of :mod:`mintex.methods.shooting.wall_chains`) and returns the
:class:`Seed` s.  The sweep primitives are :mod:`mintex.methods.shooting.sweep`'s.  See docs/shooting.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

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
from mintex.methods.shooting.wall_chains import Item, Seed, through, wall_forms
from mintex.methods.shooting.wall_geometry import (
    WALL_FANS,
    Fan,
    Target,
    WallTable,
    fan_wall_sign,
    geometry,
    inside,
    is_wall_fan,
    start_states,
    wall_target,
)
from mintex.problem.spec import Problem

if TYPE_CHECKING:
    from mintex.methods.shooting.options import ShootingOptions


@dataclass(eq=False)
class Ray:
    """One ray of the sweep: its fan and parameter s, its samples and its closest wall approaches."""

    fan: int
    s: float
    y: np.ndarray  # (4, G) x1, x2, psi, J; NaN where not followed
    inbox: np.ndarray  # (G,) in the box up to the first sample outside it (that one included)
    g: np.ndarray  # (4,) least distance to each wall while in the box (see features)
    k: np.ndarray  # (4,) its sample


class Event(NamedTuple):
    """An event between two neighbouring rays: an arc to ``target`` at about s, t."""

    target: int
    s: float
    t: float
    cost: float  # approximate J
    resolved: bool  # the rays are within ``stop`` of each other there
    k: int  # the sample index (how far new rays must go)
    s2: float = float("nan")  # wall targets: approximate arrival on the wall,
    sign2: int = 0  # and the heading there (sign of e)


class Pending(NamedTuple):
    """An unresolved event and its interval."""

    cost: float
    key: tuple  # (fan, target)
    lo: Ray
    hi: Ray
    k: int
    s: float
    s2: float
    sign2: int


def rays(ode: HeadingODE, fan, s, tg, jmax, rtol=1e-6, chunks=4):
    """Rays from (fan, s) of ``ode.problem``, sampled at tg: y (4, M, G), NaN after the first
    sample past J > jmax, and inbox (M, G), True up to the first sample outside the box (that
    one included).  The rays go on outside the box, so that the wavefront stays continuous
    across the rays that only just leave it.  Integrated in ``chunks`` pieces; a ray that is
    done is not carried into the next piece."""
    problem = ode.problem
    m, g = len(s), len(tg)
    y = np.full((4, m, g), np.nan)
    y[:, :, 0] = start_states(problem, fan, s)
    live, k0 = np.arange(m), 0
    for part in np.array_split(np.arange(1, g), chunks):
        if live.size == 0 or part.size == 0:
            break
        t0 = tg[k0]
        sol = ode.integrate_from(y[:, live, k0], tg[part[-1]] - t0, rtol, t_eval=tg[part] - t0)
        if not sol.success or sol.y.shape[1] != part.size:
            break
        y[:, live[:, None], part[None, :]] = sol.y.reshape(4, live.size, part.size)
        live, k0 = live[(y[3, live][:, part] <= jmax).all(axis=1)], part[-1]

    def prefix(ok):
        alive = np.cumprod(ok, axis=1).astype(bool)
        alive[:, 1:] |= alive[:, :-1]
        return alive

    with np.errstate(invalid="ignore"):
        y[:, ~prefix(y[3] <= jmax)] = np.nan
    return y, prefix(inside(problem, y[0], y[1]))


def features(problem: Problem, fan, y, inbox, near):
    """Closest approach of each ray to each wall while in the box: (4 walls, M) arrays g (the
    least distance to the wall, < 0 at the sample just past it when the ray leaves the box
    through it; NaN where never closer than ``near``, and for the ray's own wall) and the
    sample index k of it.  A tangential arrival lies where g changes sign between two rays."""
    box = geometry(problem)
    org, inward = box.org, box.inward
    w_own, _ = fan_wall_sign(fan)
    m = y.shape[1]
    gs, ks = np.full((4, m), np.nan), np.zeros((4, m), dtype=int)
    for w in range(4):
        dn = (y[0] - org[w, 0]) * inward[w, 0] + (y[1] - org[w, 1]) * inward[w, 1]
        dn = np.where(inbox & np.isfinite(dn), dn, np.inf)
        k = np.argmin(dn, axis=1)
        g = dn[np.arange(m), k]
        ks[w] = k
        gs[w] = np.where((g < near) & (w_own != w), g, np.nan)
    return gs, ks


class _Stack(NamedTuple):
    """The rays of B intervals stacked: ya, yb (B, 4, G), either in the box (B, G), sa, sb (B,)."""

    ya: np.ndarray
    yb: np.ndarray
    inb: np.ndarray
    sa: np.ndarray
    sb: np.ndarray


def events(problem: Problem, pairs: list[tuple[Ray, Ray]], tg, stop, wide, near) -> list[list[Event]]:
    """The :class:`Event` s between the neighbouring rays of each (lo, hi) in ``pairs``, per pair.

    Start / goal (:func:`_point_events`): the wavefront segment between the rays sweeps over the
    point, or, failing that, the loop ray lo - segment - ray hi winds around it or the far-apart
    rays pass on opposite sides of it, within ``near``: an unresolved event.  Wall
    (:func:`_wall_events`): one ray's closest approach to the wall stays inside, the other's
    crosses it.  An event is resolved once the rays are within ``stop`` of each other there."""
    out: list[list[Event]] = [[] for _ in pairs]
    if not pairs:
        return out
    st = _Stack(np.stack([lo.y for lo, _ in pairs]), np.stack([hi.y for _, hi in pairs]),
                np.stack([lo.inbox for lo, _ in pairs]) | np.stack([hi.inbox for _, hi in pairs]),
                np.array([lo.s for lo, _ in pairs]), np.array([hi.s for _, hi in pairs]))
    wall_fan = np.array([is_wall_fan(lo.fan) for lo, _ in pairs])  # the start / goal fans: walls only
    for target, pt in ((Target.START, problem.x0), (Target.GOAL, problem.xf)):
        _point_events(st, wall_fan, target, pt, tg, stop, wide, near, out)
    _wall_events(problem, pairs, st, tg, stop, out)
    return out


def _point_events(st: _Stack, wall_fan, target, pt, tg, stop, wide, near, out) -> None:
    """The start / goal events of :func:`events` (appended to ``out``)."""
    ya, yb, inb, sa, sb = st
    seg = segments(ya[:, 0], ya[:, 1], yb[:, 0], yb[:, 1], pt)
    side, along, ee = seg
    hit = crossings(seg, wide) & inb[:, 1:] & wall_fan[:, None]
    for i, k in zip(*np.nonzero(hit)):
        q = side[i, k] / (side[i, k] - side[i, k + 1]) if side[i, k] != side[i, k + 1] else 0.0
        al = float(np.clip((1 - q) * along[i, k] + q * along[i, k + 1], 0.0, 1.0))
        cost = (1 - al) * ya[i, 3, k] + al * yb[i, 3, k]
        out[i].append(Event(target, sa[i] + al * (sb[i] - sa[i]), tg[k] + q * (tg[k + 1] - tg[k]),
                            float(cost), bool(np.sqrt(ee[i, k]) <= stop), k + 1))
    quiet = ~hit.any(axis=1) & wall_fan  # winding test where the segment test found nothing
    if not quiet.any():
        return
    qa, qb = ya[quiet], yb[quiet]
    wind, angle = winding(qa[:, 0], qa[:, 1], qb[:, 0], qb[:, 1], pt)
    # or the two far-apart rays pass on opposite sides of the point, near it
    gap = np.hypot(*(pt[:, None, None] - 0.5 * (qa[:, :2] + qb[:, :2]).transpose(1, 0, 2)))
    with np.errstate(invalid="ignore"):
        enc = ((np.abs(wind) > np.pi) | ((np.abs(angle) > 0.5 * np.pi) & (ee[quiet] > wide * wide)
                                         & (gap < near))) & inb[quiet]
    rows = np.arange(len(out))[quiet]
    for j in np.flatnonzero(enc.any(axis=1)):
        i = rows[j]
        k = int(np.argmax(enc[j]))
        cost = min(ya[i, 3, k], yb[i, 3, k])
        out[i].append(Event(target, 0.5 * (sa[i] + sb[i]), tg[k], float(cost), False, k))


def _wall_events(problem: Problem, pairs, st: _Stack, tg, stop, out) -> None:
    """The tangential wall arrivals of :func:`events` (appended to ``out``)."""
    ya, yb, _, sa, sb = st
    box = geometry(problem)
    ga = np.stack([lo.g for lo, _ in pairs])  # (B, 4)
    gb = np.stack([hi.g for _, hi in pairs])
    ka = np.stack([lo.k for lo, _ in pairs])
    kb = np.stack([hi.k for _, hi in pairs])
    with np.errstate(invalid="ignore"):
        flip = np.isfinite(ga) & np.isfinite(gb) & (ga * gb <= 0)
    for i, w in zip(*np.nonzero(flip)):
        g0, g1, k0, k1 = ga[i, w], gb[i, w], ka[i, w], kb[i, w]
        q = g0 / (g0 - g1) if g0 != g1 else 0.5
        xa, xb = ya[i, :2, k0], yb[i, :2, k1]
        near_ray, kn = (ya[i], k0) if abs(g0) <= abs(g1) else (yb[i], k1)  # the closer to tangency
        head = float(box.e[w] @ np.array([np.cos(near_ray[2, kn]), np.sin(near_ray[2, kn])]))
        if abs(head) < 0.1:
            continue  # (nearly) square to the wall: no tangential arrival nearby
        cost = (1 - q) * ya[i, 3, k0] + q * yb[i, 3, k1]
        s2 = float(box.e[w] @ (near_ray[:2, kn] - box.org[w]))
        out[i].append(Event(wall_target(w), sa[i] + q * (sb[i] - sa[i]), (1 - q) * tg[k0] + q * tg[k1],
                            float(cost), bool(np.hypot(*(xa - xb)) <= stop), max(k0, k1), s2, int(np.sign(head))))


def _initial_rays(ode: HeadingODE, o: ShootingOptions):
    """(fan, s, turns in) of the first rays: ``wall_rays`` per wall fan (those that do not turn
    into the box leave it at once), then ``wall_headings`` + 1 each from the start and the goal."""
    problem, n = ode.problem, o.wall_rays
    box = geometry(problem)
    fans = np.repeat(np.arange(WALL_FANS), n)
    w, _ = fan_wall_sign(fans)
    s = box.span[w, 0] + (np.tile(np.arange(n), WALL_FANS) + 0.5) / n * (box.span[w, 1] - box.span[w, 0])
    y0 = start_states(problem, fans, s)
    dpsi = ode.rhs(0.0, y0.ravel()).reshape(4, -1)[2]
    perp = np.column_stack([-np.sin(y0[2]), np.cos(y0[2])])
    turn_in = dpsi * (perp * box.inward[w]).sum(axis=1) > -1e-12
    nh = o.wall_headings  # the start and the goal fans: headings around the circle (first one repeated)
    if nh >= 3:
        heads = np.arctan2(*(problem.xf - problem.x0)[::-1]) + 2 * np.pi * np.arange(nh + 1) / nh
        fans = np.concatenate([fans, np.full(nh + 1, int(Fan.START)), np.full(nh + 1, int(Fan.GOAL))])
        s = np.concatenate([s, heads, heads + np.pi])
        turn_in = np.concatenate([turn_in, np.ones(2 * nh + 2, dtype=bool)])
    return fans, s, turn_in


def rank_pending(problem: Problem, o: ShootingOptions, table: WallTable, tg, seeds: list[Seed],
                 pending: list[Pending], cap) -> list[Pending]:
    """The unresolved events that can take part in a chain (with the resolved seeds and the
    other unresolved events) no dearer than ``cap``, most promising first.  An unresolved
    event is only known to within its interval, and for the cut its cost is counted at the
    lower bound (lam + min c) t (between far-apart rays the interpolated cost means little);
    the order is that of the cheapest chain with the events' interpolated costs."""
    floor = problem.lam + problem.field.lower_bound()
    items = []
    for q in seeds:
        items += [Item(*f, q.cost, None, 0.0) for f in wall_forms(q.fan, q.target, q.s, q.s2, q.sign2)]
    n_seeds = len(items)
    size = geometry(problem).size
    low = []  # the lower-bound costs of the unresolved items
    for j, p_ in enumerate(pending):
        (fan, target), cost = p_.key, p_.cost
        if target < Target.BOTTOM:
            width = abs(p_.hi.s - p_.lo.s)
            forms = [Item(*f, cost, j, width) for f in wall_forms(fan, target, p_.s, p_.s2, p_.sign2)]
        else:  # where and which way an unresolved tangency arrives is a guess: any place, either way
            s2 = p_.s2 if np.isfinite(p_.s2) else 0.0
            forms = [Item(*f, cost, j, size) for sign2 in (1, -1)
                     for f in wall_forms(fan, target, p_.s, s2, sign2)]
        items += forms
        low += [min(cost, floor * tg[min(p_.k, len(tg) - 1)])] * len(forms)
    lows = items[:n_seeds] + [it._replace(cost=c) for it, c in zip(items[n_seeds:], low)]
    cut = through(problem, o, table, lows, cap)
    order = through(problem, o, table, items, np.inf)
    rank: dict = {}
    for i in range(n_seeds, len(items)):
        if cut[i] <= cap:
            j = items[i].ref
            rank[j] = min(rank.get(j, np.inf), order[i])
    return [pending[j] for j in sorted(rank, key=lambda j_: (rank[j_], pending[j_].cost))]


def _choose(pending: list[Pending], quota: int, max_rays: int) -> list[Pending]:
    """The most promising first, at most ``quota`` intervals per fan and target, ``max_rays`` in all."""
    chosen, per, seen = [], {}, set()
    for p_ in pending:
        key = (id(p_.lo), id(p_.hi))
        if per.get(p_.key, 0) >= quota or key in seen:
            continue
        per[p_.key] = per.get(p_.key, 0) + 1
        seen.add(key)
        chosen.append(p_)
        if len(chosen) >= max_rays:
            break
    return chosen


def sweep(ode: HeadingODE, o: ShootingOptions, table: WallTable, jmax) -> list[Seed]:
    """Seeds of the wall arcs of the chains of ``ode.problem`` costing at most jmax.  The rays
    themselves are followed up to wall_ray_cost x jmax: their neighbours in a sensitive stretch
    of a fan can cost far more than the extremal between them."""
    problem = ode.problem
    dist = problem.distance
    stop, near, wide = 0.03 * dist, 0.35 * dist, 0.2 * dist
    tg = np.linspace(0.0, o.horizon * dist / problem.speed, o.wall_grid)
    fans, s, turn_in = _initial_rays(ode, o)
    idx = np.flatnonzero(turn_in)
    if idx.size == 0:
        return []
    jray = o.wall_ray_cost * jmax
    y, inbox = rays(ode, fans[idx], s[idx], tg, jray, o.wall_rtol)
    gs, ks = features(problem, fans[idx], y, inbox, near)
    first: list = [None] * fans.size
    for j, i in enumerate(idx):
        first[i] = Ray(int(fans[i]), float(s[i]), y[:, j], inbox[j], gs[:, j], ks[:, j])
    seeds: list[Seed] = []

    def scan(intervals, level) -> list[Split]:
        pending = []
        last = level == o.wall_depth
        for (lo, hi), evs in zip(intervals, events(problem, intervals, tg, stop, wide, near)):
            # resolved events are seeds; so are the unresolved ones after the last level (their
            # interval is then wall_split^-wall_depth of the ray spacing: Newton may still get them)
            seeds.extend(Seed(lo.fan, ev.target, ev.s, ev.t, ev.cost, ev.s2, ev.sign2)
                         for ev in evs if ev.resolved or (last and level > 0))
            pending += [Pending(ev.cost, (lo.fan, ev.target), lo, hi, ev.k, ev.s, ev.s2, ev.sign2)
                        for ev in evs if not ev.resolved]
        if not pending or last:
            return []
        chosen = _choose(rank_pending(problem, o, table, tg, seeds, pending, jmax), o.wall_quota, o.wall_max_rays)
        return [Split(p_.cost, p_, samples_needed(p_.k)) for p_ in chosen]

    def split(chosen: list[Split], k_need: int):
        parts = max(2, o.wall_split)  # each interval into this many
        frac = np.arange(1, parts) / parts
        fan_m = np.repeat([c.interval.lo.fan for c in chosen], parts - 1)
        s_m = np.concatenate([c.interval.lo.s + frac * (c.interval.hi.s - c.interval.lo.s) for c in chosen])
        ym, inm = rays(ode, fan_m, s_m, tg[:k_need], jray, o.wall_rtol, 1)
        ym, inm = pad_samples(ym, len(tg)), pad_samples(inm, len(tg), False)  # no event past k_need
        gm, km = features(problem, fan_m, ym, inm, near)
        intervals = []
        for j, c in enumerate(chosen):
            chain = [c.interval.lo] + [Ray(int(fan_m[i]), float(s_m[i]), ym[:, i], inm[i], gm[:, i], km[:, i])
                                       for i in range(j * (parts - 1), (j + 1) * (parts - 1))] + [c.interval.hi]
            intervals += list(zip(chain[:-1], chain[1:]))
        return intervals

    intervals = [(first[i], first[i + 1]) for i in range(fans.size - 1)
                 if fans[i] == fans[i + 1] and first[i] is not None and first[i + 1] is not None]
    refine_levels(intervals, scan, split, o.wall_depth, len(tg))
    return seeds + _close_seeds(problem, fans, s, idx, y, inbox, tg, o.wall_rays)


def _close_seeds(problem: Problem, fans, s, idx, y, inbox, tg, n) -> list[Seed]:
    """Close approaches of the first wall rays to the start and the goal, closer than their
    neighbours' (:func:`mintex.methods.shooting.sweep.close_approach_mask`)."""
    full = np.full((2, fans.size, len(tg)), np.inf)
    full[:, idx] = np.where(np.isfinite(y[:2]) & inbox, y[:2], np.inf)
    full = full[:, :WALL_FANS * n]
    where = {int(i): j for j, i in enumerate(idx)}
    out = []
    for target, pt in ((Target.START, problem.x0), (Target.GOAL, problem.xf)):
        d = np.hypot(full[0] - pt[0], full[1] - pt[1]).reshape(WALL_FANS, n, -1)
        for f_, i_, k in zip(*np.nonzero(close_approach_mask(d, 0.1 * problem.distance, circular=False))):
            j = where[int(f_ * n + i_)]
            out.append(Seed(int(fans[idx[j]]), target, float(s[idx[j]]), tg[k], float(y[3, j, k])))
    return out
