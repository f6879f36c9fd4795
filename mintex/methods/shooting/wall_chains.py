"""Chains of wall arcs: start -> entry arc -> (boundary arc -> wall-to-wall arc ->)* boundary arc -> exit
arc -> goal.

Every boundary arc runs forwards along its wall and costs int (lam + c)/v ds along it.
:func:`wall_forms` gives the wall-form arcs (:class:`Form`) a sweep arc stands for; :func:`through` the
cheapest approximate chain through each arc or seed (a dynamic programme over the riding states), which
chooses the seeds to refine (:func:`select`); :func:`chains` and :func:`paths` every chain of the converged
arcs (:class:`WallArc`) with exact wall costs, as :class:`WallPath` s.

See docs/shooting.md (Wall arcs, step 7).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from mintex.methods.shooting.wall_geometry import (
    Fan,
    Target,
    Wall,
    WallTable,
    fan_of,
    fan_wall_sign,
    geometry,
    is_wall_fan,
    target_wall,
    wall_cost,
    wall_target,
)
from mintex.problem.spec import Problem

if TYPE_CHECKING:
    from mintex.methods.shooting.options import ShootingOptions


@dataclass
class Seed:
    """An interior arc that leaves a wall tangentially, as the wall sweep finds it (approximate).

    It is integrated forward from the wall point P(s) of ``fan`` (a wall fan) for ``t`` seconds
    and ends on ``target``: the start (an entry arc, flown backwards), the goal (an exit arc) or a
    tangential arrival on a wall (a wall-to-wall arc) at position ``s2`` along it, heading
    ``sign2`` times its e; ``cost`` is its J."""

    fan: int
    target: int
    s: float
    t: float
    cost: float
    s2: float = float("nan")
    sign2: int = 0


@dataclass
class WallArc(Seed):
    """Such an arc converged (its shooting conditions polished)."""

    orig: WallArc | None = None  # a reversed wall-to-wall arc: the arc it is, flown backwards
    residual: float = 0.0  # of its polished shooting conditions


class LegKind(Enum):
    ENTRY = "entry"
    ARC = "arc"
    EXIT = "exit"


@dataclass(frozen=True)
class ArcLeg:
    """An interior arc of a chain: the entry arc, a wall-to-wall arc or the exit arc."""

    kind: LegKind
    arc: WallArc


@dataclass(frozen=True)
class RideLeg:
    """A boundary arc: along ``wall`` in the direction ``sign`` e from s_from to s_to."""

    wall: int
    sign: int
    s_from: float
    s_to: float
    cost: float


@dataclass
class WallPath:
    """A complete chain: ArcLeg(ENTRY), then (RideLeg, ArcLeg(ARC))*, RideLeg, ArcLeg(EXIT)."""

    legs: list
    cost: float

    @property
    def walls(self) -> list[str]:
        return [Wall(leg.wall).label for leg in self.legs if isinstance(leg, RideLeg)]

    @property
    def length(self) -> float:
        return float(sum(abs(leg.s_to - leg.s_from) for leg in self.legs if isinstance(leg, RideLeg)))


class Form(NamedTuple):
    """An arc in wall form: from ``fan`` (a wall fan) at s to ``target`` (s2, sign2: the arrival
    of a wall-to-wall arc).  A *riding state* is a wall and a direction, coded like the wall fans
    (:class:`mintex.methods.shooting.wall_geometry.Fan`): an entry arc flown backwards arrives in
    the opposite state of its fan; an exit or a wall-to-wall arc departs from its fan's state."""

    fan: int
    target: int
    s: float
    s2: float
    sign2: int


class Item(NamedTuple):
    """A wall-form arc or seed in a chain search, with its cost, a reference (what it stands for)
    and how far its positions may be off (an unresolved sweep event: its interval)."""

    fan: int
    target: int
    s: float
    s2: float
    sign2: int
    cost: float
    ref: object
    width: float = 0.0


class Chain(NamedTuple):
    cost: float
    items: list  # the chain's items, entry first
    legs: list  # the RideLeg between each two of them


def wall_forms(fan, target, s, s2, sign2) -> list[Form]:
    """The wall arcs that an arc of the sweep stands for.  A start / goal fan arc (tangential
    arrival on wall target_wall(target) at s2 heading sign2 e) is the entry / exit arc it is
    flown backwards (none without an arrival); a wall-to-wall arc is itself and its reverse (the
    heading ODE is reversible); an entry or exit arc is itself."""
    if is_wall_fan(fan):
        if target < Target.BOTTOM:
            return [Form(fan, target, s, s2, sign2)]
        if sign2 == 0 or not np.isfinite(s2):
            return []
        w, sg = fan_wall_sign(fan)
        return [Form(fan, target, s, s2, sign2),
                Form(fan_of(target_wall(target), -sign2), wall_target(int(w)), s2, s, -int(sg))]
    if sign2 == 0 or not np.isfinite(s2):
        return []
    end = Target.START if fan == Fan.START else Target.GOAL
    return [Form(fan_of(target_wall(target), -sign2), end, s2, np.nan, 0)]


def through(problem: Problem, o: ShootingOptions, table: WallTable, items: list[Item], cap) -> np.ndarray:
    """The cheapest approximate chain cost through each item in wall form, inf where none is below
    ``cap``: a dynamic programme over the eight riding states, up to wall_chain walls.  A boundary
    arc between an arrival at s_a and a departure at s_d of one state costs F(s_d) - F(s_a) (the
    wall table) and needs sign (s_d - s_a) >= -(slack + the widths: how far the items may be off)."""
    n = len(items)
    best = np.full(n, np.inf)
    if n == 0:
        return best
    s_tab, F = table
    slack = geometry(problem).size / o.wall_rays
    fan = np.array([it.fan for it in items], dtype=int)
    tgt = np.array([it.target for it in items], dtype=int)
    pos = np.array([it.s for it in items], dtype=float)
    pos2 = np.array([it.s2 for it in items], dtype=float)
    sign2 = np.array([it.sign2 for it in items], dtype=int)
    cost = np.array([it.cost for it in items], dtype=float)
    width = np.array([it.width for it in items], dtype=float)
    ent = np.flatnonzero(tgt == Target.START)
    ext = np.flatnonzero(tgt == Target.GOAL)
    mid = np.flatnonzero(tgt >= Target.BOTTOM)
    # arrivals: entries (on the opposite riding state of their fan) and wall-to-wall arrivals
    arr = np.concatenate([ent, mid])
    a_state = np.concatenate([fan[ent] ^ 1, 2 * target_wall(tgt[mid]) + (sign2[mid] < 0)])
    a_pos = np.concatenate([pos[ent], pos2[mid]])
    dep = np.concatenate([ext, mid])  # departures: exits and wall-to-wall arcs, on their fan's state
    d_state, d_pos = fan[dep], pos[dep]

    def cum(state, x):
        out = np.empty(x.size)
        for w in range(4):
            on = state // 2 == w
            out[on] = np.interp(x[on], s_tab[w], F[w])
        return out

    sign = 1 - 2 * (d_state % 2)
    diff = sign[None, :] * (d_pos[None, :] - a_pos[:, None])
    tol = slack + width[arr][:, None] + width[dep][None, :]
    ok = (a_state[:, None] == d_state[None, :]) & (diff >= -tol)
    ride = np.abs(cum(d_state, d_pos)[None, :] - cum(a_state, a_pos)[:, None])
    link = np.where(ok, np.where(diff > 0, ride, 0.0), np.inf)  # (arrivals, departures)
    n_ent, n_ext = ent.size, ext.size
    a_val = np.concatenate([cost[ent], np.full(mid.size, np.inf)])  # best cost on arriving
    b_val = np.concatenate([cost[ext], np.full(mid.size, np.inf)])  # best cost from departing
    d_val = np.full(dep.size, np.inf)
    r_val = np.full(arr.size, np.inf)
    for _ in range(max(1, o.wall_chain)):
        if arr.size and dep.size:
            d_val = np.min(a_val[:, None] + link, axis=0)
            r_val = np.min(link + b_val[None, :], axis=1)
        a_val[n_ent:] = d_val[n_ext:] + cost[mid]
        b_val[n_ext:] = cost[mid] + r_val[n_ent:]
    best[ent] = cost[ent] + r_val[:n_ent]
    best[ext] = d_val[:n_ext] + cost[ext]
    best[mid] = d_val[n_ext:] + cost[mid] + r_val[n_ent:]
    return np.where(best <= cap, best, np.inf)


def select(problem: Problem, o: ShootingOptions, table: WallTable, seeds: list[Seed], bound, margin) -> list[Seed]:
    """The seeds whose cheapest approximate chain is within ``margin`` of the cheapest (and of
    ``bound``), cheapest first, at most wall_candidates."""
    if not seeds:
        return []
    per: dict = {}
    for j, q in enumerate(seeds):  # the cheapest few seeds per fan and target
        per.setdefault((q.fan, q.target), []).append(j)
    items = []
    for js in per.values():
        for j in sorted(js, key=lambda j_: seeds[j_].cost)[:o.wall_candidates]:
            q = seeds[j]
            items += [Item(*f, q.cost, j) for f in wall_forms(q.fan, q.target, q.s, q.s2, q.sign2)]
    cheapest = through(problem, o, table, items, bound * (1 + margin))
    if not np.isfinite(cheapest).any():
        return []
    top = min(float(cheapest.min()), bound) * (1 + margin)
    order: dict = {}
    for i in np.argsort(cheapest, kind="stable"):
        if cheapest[i] > top:
            break
        order.setdefault(items[i].ref, cheapest[i])
    return [seeds[j] for j in list(order)[:o.wall_candidates]]


def _links(items: list[Item]):
    """Items sorted into entries by the riding state (wall, sign) they arrive in, and departures
    (exits and wall-to-wall arcs) by the state they leave."""
    entries, departs = {}, {}
    for it in items:
        w, sg = fan_wall_sign(it.fan)
        if it.target == Target.START:
            entries.setdefault((int(w), -int(sg)), []).append(it)
        else:
            departs.setdefault((int(w), int(sg)), []).append(it)
    return entries, departs


def chains(items: list[Item], cost_along: Callable, slack: float, max_walls: int, cap=np.inf) -> list[Chain]:
    """All chains entry -> (wall, wall-to-wall arc)* -> wall -> exit of the items, cheapest first;
    ``cost_along(wall, s0, s1)`` prices a boundary arc; partial chains dearer than ``cap`` are not
    continued."""
    entries, departs = _links(items)
    out = []

    def ride(state, s_in, cost, chain, legs, depth):
        if cost > cap:
            return
        w, sg = state
        for d in departs.get(state, []):
            if sg * (d.s - s_in) < -(slack + d.width + chain[-1].width):
                continue
            forwards = sg * (d.s - s_in) > 0
            wc = cost_along(w, s_in, d.s) if forwards else 0.0
            leg = RideLeg(w, sg, s_in, d.s if forwards else s_in, wc)
            if d.target == Target.GOAL:
                if cost + wc + d.cost <= cap:
                    out.append(Chain(cost + wc + d.cost, chain + [d], legs + [leg]))
            elif depth < max_walls:
                ride((target_wall(d.target), d.sign2), d.s2, cost + wc + d.cost, chain + [d], legs + [leg],
                     depth + 1)

    for state, es in entries.items():
        for e_ in es:
            ride(state, e_.s, e_.cost, [e_], [], 1)
    out.sort(key=lambda c: c.cost)
    return out


def paths(problem: Problem, o: ShootingOptions, arcs: list[WallArc]) -> list[WallPath]:
    """Every chain of the converged arcs (exact wall costs), cheapest first."""
    rev = []
    for a in arcs:  # every wall-to-wall arc flown backwards is one too
        if a.target >= Target.BOTTOM:
            f = wall_forms(a.fan, a.target, a.s, a.s2, a.sign2)[1]
            rev.append(WallArc(f.fan, f.target, f.s, a.t, a.cost, f.s2, f.sign2, orig=a, residual=a.residual))
    arcs = arcs + rev
    items = [Item(a.fan, a.target, a.s, a.s2, a.sign2, a.cost, j) for j, a in enumerate(arcs)]
    out = []
    for total, chain, legs in chains(items, lambda w, a, b: wall_cost(problem, w, a, b), 1e-9, o.wall_chain):
        seq = []
        for k, it in enumerate(chain):
            a = arcs[it.ref]
            kind = LegKind.ENTRY if k == 0 else (LegKind.EXIT if a.target == Target.GOAL else LegKind.ARC)
            if k > 0:
                seq.append(legs[k - 1])
            seq.append(ArcLeg(kind, a))
        out.append(WallPath(seq, total))
    out.sort(key=lambda p_: p_.cost)
    return out
