"""Wall-riding (state-constrained) extremals for ``shooting-scipy`` on static fields.

The workspace box is a first-order state constraint and the heading is continuous, so a
path that rides a wall is interior arc -> boundary arc -> interior arc with tangential
junctions (or a chain over two walls).  :class:`WallArcs` finds such chains for one
:class:`baselines.shooting_scipy._StaticShooting` (its problem, options and heading ODE):
sweeps of rays started along the walls and from the start and goal, 2 x 2 Newton solves
per arc, and the cheapest chain.  The method is described step by step in the docstring of
:mod:`baselines.shooting_scipy` (steps 5-7), whose options (``wall_*``) it reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from baselines._heading_ode import batched_newton, static_costates
from mintex import threat
from mintex.trajectory import Trajectory

if TYPE_CHECKING:
    from baselines.shooting_scipy import _StaticShooting

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
WALL_NAMES = ("bottom", "top", "left", "right")

@dataclass
class WallArc:
    """A converged interior arc that leaves a wall tangentially.

    It is integrated forward from the wall point P(s) of fan ``fan`` (wall ``fan // 2``, heading
    +e of that wall for an even fan, -e for an odd one) for ``t`` seconds and ends on ``target``:
    0 = the start (an entry arc, flown backwards), 1 = the goal (an exit arc), 2 + w = a tangential
    arrival on wall w (a wall-to-wall arc) at position ``s2`` along it, heading ``sign2`` times its e."""

    fan: int
    target: int
    s: float
    t: float
    cost: float
    s2: float = float("nan")
    sign2: int = 0
    orig: WallArc | None = None  # a reversed wall-to-wall arc: the arc it is, flown backwards
    residual: float = 0.0  # of its polished shooting conditions


@dataclass
class WallPath:
    """start -> entry arc -> (boundary arc -> wall-to-wall arc ->)* boundary arc -> exit arc -> goal.

    ``legs``: ("entry" | "arc" | "exit", WallArc) and ("wall", wall, sign, s_from, s_to, cost)."""

    legs: list
    cost: float

    @property
    def walls(self) -> list[str]:
        return [WALL_NAMES[leg[1]] for leg in self.legs if leg[0] == "wall"]

    @property
    def length(self) -> float:
        return float(sum(abs(leg[4] - leg[3]) for leg in self.legs if leg[0] == "wall"))


class WallArcs:
    """State-constrained extremals of a static field: interior arcs joined by boundary arcs.

    The workspace box is a first-order state constraint with a continuous control, so every
    junction is tangential: the path meets a wall with its heading along the wall, rides it, and
    leaves it with its heading along it.  The reduced heading ODE is reversible (x(-t) with heading
    psi + pi solves it too), so every interior arc of such a path is a forward integration from a
    wall point P(s) = origin + s e with heading +-e (a *fan* per wall and heading):

    - one that reaches the goal is an exit arc of the riding direction of its heading;
    - one that reaches the start is, flown backwards, an entry arc of the opposite direction;
    - one that touches another wall tangentially is a wall-to-wall arc (and so is its reverse);

    and a ray from the start (goal) that touches a wall tangentially is an entry (exit) arc.

    :meth:`sweep` integrates all ten fans in one stacked integration (in chunks, dropping rays
    that have grown too dear), finds the ray intervals where the wavefront sweeps over the start
    or the goal and where the closest approach to another wall changes from staying inside to
    crossing it, and refines them where the endpoint is sensitive to s; :meth:`select` keeps the
    seeds of the cheapest approximate chains (:meth:`through`, a dynamic programme over the
    riding states), :meth:`refine` solves each arc's 2 x 2 shooting problem in (s, t) by batched
    Newton (x(t) = start/goal, or distance to the other wall and normal heading component = 0)
    and polishes it, and :meth:`paths` chains the converged arcs, with forward boundary arcs
    between them (cost int (lam + c)/v ds along the wall, Gauss-Legendre), into complete paths
    (up to ``wall_chain`` walls)."""

    def __init__(self, shooting: _StaticShooting):
        self.sh = shooting

    # -- geometry ----------------------------------------------------------------------------
    @staticmethod
    def geometry(problem):
        """origin, along-wall unit e, inward normal, s range of the walls bottom, top, left, right."""
        (a, b), (c, d) = problem.workspace
        org = np.array([[0.0, c], [0.0, d], [a, 0.0], [b, 0.0]])
        e = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
        inward = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])
        span = np.array([[a, b], [a, b], [c, d], [c, d]])
        return org, e, inward, span

    @staticmethod
    def fan_wall_sign(fan):
        fan = np.asarray(fan)
        return fan // 2, 1 - 2 * (fan % 2)

    @staticmethod
    def fan_of(wall, sign):
        return int(2 * wall + (0 if sign > 0 else 1))

    def heading(self, problem, fan):
        _, e, _, _ = self.geometry(problem)
        w, sg = self.fan_wall_sign(fan)
        return np.arctan2(sg * e[w, 1], sg * e[w, 0])

    def point(self, problem, fan, s):
        org, e, _, _ = self.geometry(problem)
        w, _ = self.fan_wall_sign(fan)
        return org[w] + np.asarray(s, float)[..., None] * e[w]

    @staticmethod
    def inside(problem, x1, x2, eps=1e-6):
        (a, b), (c, d) = problem.workspace
        with np.errstate(invalid="ignore"):
            return (x1 >= a - eps) & (x1 <= b + eps) & (x2 >= c - eps) & (x2 <= d + eps)

    def start_states(self, problem, fan, s):
        """Initial states (4, M) of rays (fan, s): a wall fan (0-7) starts at P(s) with the fan's
        heading, the start fan (8) and the goal fan (9) at the start / goal with heading s."""
        fan, s = np.asarray(fan), np.asarray(s, float)
        y0 = np.zeros((4, s.size))
        wall = fan < 8
        if wall.any():
            p = self.point(problem, fan[wall], s[wall])
            y0[0, wall], y0[1, wall], y0[2, wall] = p[:, 0], p[:, 1], self.heading(problem, fan[wall])
        for f, pt in ((8, problem.x0), (9, problem.xf)):
            at = fan == f
            y0[0, at], y0[1, at], y0[2, at] = pt[0], pt[1], s[at]
        return y0

    def wall_cost(self, problem, wall, s0, s1, panel=0.1):
        """int (lam + c(P(s)))/v ds between s0 and s1 on ``wall`` (composite 8-point Gauss-Legendre)."""
        lo, hi = min(s0, s1), max(s0, s1)
        if hi <= lo:
            return 0.0
        org, e, _, _ = self.geometry(problem)
        n = max(2, int(np.ceil((hi - lo) / panel)))
        edges = np.linspace(lo, hi, n + 1)
        half = 0.5 * (edges[1:] - edges[:-1])
        sq = ((edges[:-1] + half)[:, None] + half[:, None] * _GL_X[None, :]).ravel()
        wq = (half[:, None] * _GL_W[None, :]).ravel()
        p = org[wall] + sq[:, None] * e[wall]
        c = threat.value(problem.field, p[:, 0], p[:, 1], 0.0)
        return float(np.sum(wq * (problem.lam + c)) / problem.speed)

    def wall_table(self, problem, n=600):
        """s (4, n+1) and the wall cost F (4, n+1) from the low end of each wall to s."""
        org, e, _, span = self.geometry(problem)
        s = np.linspace(span[:, 0], span[:, 1], n + 1).T
        half = 0.5 * np.diff(s, axis=1)
        sq = (s[:, :-1] + half)[..., None] + half[..., None] * _GL_X
        p = org[:, None, None, :] + sq[..., None] * e[:, None, None, :]
        c = threat.value(problem.field, p[..., 0], p[..., 1], 0.0)
        seg = (half[..., None] * _GL_W * (problem.lam + c)).sum(axis=-1) / problem.speed
        return s, np.concatenate([np.zeros((4, 1)), np.cumsum(seg, axis=1)], axis=1)

    def graph_cost(self, problem) -> float:
        """Cost of the grid's least-cost polyline (:class:`GraphSeed`, 3-point Gauss-Legendre per
        segment): a path in the box, so an upper bound of the optimum up to quadrature error
        (inf without a grid)."""
        graph = self.sh.graph
        if graph is None:
            return np.inf
        pts = graph.path(problem.x0, problem.xf)
        xg, wg = np.polynomial.legendre.leggauss(3)
        a, b = pts[:-1], pts[1:]
        q = 0.5 * (a + b)[:, None, :] + 0.5 * (b - a)[:, None, :] * xg[None, :, None]
        c = threat.value(problem.field, q[..., 0], q[..., 1], 0.0)
        seg = np.linalg.norm(b - a, axis=1)
        return float(np.sum(0.5 * seg[:, None] * wg[None, :] * (problem.lam + c)) / problem.speed)

    # -- sweep -------------------------------------------------------------------------------
    def rays(self, problem, fan, s, tg, jmax, rtol=1e-6, chunks=4):
        """Rays from the wall points (fan, s), sampled at tg: y (4, M, G), NaN after the first
        sample past J > jmax, and inbox (M, G), True up to the first sample outside the box (that
        one included).  The rays go on outside the box, so that the wavefront stays continuous
        across the rays that only just leave it.  Integrated in ``chunks`` pieces; a ray that is
        done is not carried into the next piece."""
        ode = self.sh.ode
        ode.problem = problem
        m, g = len(s), len(tg)
        y = np.full((4, m, g), np.nan)
        y[:, :, 0] = self.start_states(problem, fan, s)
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
        return y, prefix(self.inside(problem, y[0], y[1]))

    def features(self, problem, fan, y, inbox, near):
        """Closest approach of each ray to each wall while in the box: (4 walls, M) arrays g (the
        least distance to the wall, < 0 at the sample just past it when the ray leaves the box
        through it; NaN where never closer than ``near``, and for the ray's own wall) and the
        sample index k of it.  A tangential arrival lies where g changes sign between two rays."""
        org, _, inward, _ = self.geometry(problem)
        w_own, _ = self.fan_wall_sign(fan)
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

    def events(self, problem, pairs, stop, wide, near):
        """Events between the neighbouring rays of each (lo, hi) in ``pairs`` (ray dicts of fan, s,
        y (4, G), g, k): per pair a list of (target, s, t, J, resolved, k, s2, sign2) with target
        0 = start, 1 = goal, 2 + w = wall w (s2, sign2: approximate arrival on that wall).

        Start / goal: the wavefront segment between the rays sweeps over the point (where the rays
        are more than ``wide`` apart any crossing of their line counts: bisection sorts out false
        alarms), or, failing that, the loop ray lo - segment - ray hi - wall winds around it (the
        wavefront between far-apart rays is curved) or the far-apart rays pass on opposite sides
        of it, within ``near``: an unresolved event.  Wall: one ray's closest approach to the wall
        stays inside, the other's crosses it.  An event is resolved once the rays are within
        ``stop`` of each other there."""
        tg = self.tg
        out: list[list] = [[] for _ in pairs]
        if not pairs:
            return out
        ya = np.stack([lo["y"] for lo, _ in pairs])  # (B, 4, G)
        yb = np.stack([hi["y"] for _, hi in pairs])
        inb = np.stack([lo["in"] for lo, _ in pairs]) | np.stack([hi["in"] for _, hi in pairs])  # one in the box
        sa = np.array([lo["s"] for lo, _ in pairs])
        sb = np.array([hi["s"] for _, hi in pairs])
        ar = np.arange(len(pairs))
        ex, ey = yb[:, 0] - ya[:, 0], yb[:, 1] - ya[:, 1]
        ee = ex * ex + ey * ey
        wall_fan = np.array([lo["fan"] < 8 for lo, _ in pairs])  # the start / goal fans: walls only
        for target, pt in ((0, problem.x0), (1, problem.xf)):
            wx, wy = pt[0] - ya[:, 0], pt[1] - ya[:, 1]
            side = ex * wy - ey * wx
            along = (ex * wx + ey * wy) / np.maximum(ee, 1e-300)
            with np.errstate(invalid="ignore"):
                near_seg = ((along > -0.25) & (along < 1.25)) | (ee > wide * wide)
                hit = (side[:, :-1] * side[:, 1:] <= 0) & (near_seg[:, :-1] | near_seg[:, 1:]) & inb[:, 1:] \
                    & wall_fan[:, None]
            for i, k in zip(*np.nonzero(hit)):
                q = side[i, k] / (side[i, k] - side[i, k + 1]) if side[i, k] != side[i, k + 1] else 0.0
                al = float(np.clip((1 - q) * along[i, k] + q * along[i, k + 1], 0.0, 1.0))
                cost = (1 - al) * ya[i, 3, k] + al * yb[i, 3, k]
                out[i].append((target, sa[i] + al * (sb[i] - sa[i]), tg[k] + q * (tg[k + 1] - tg[k]),
                               float(cost), bool(np.sqrt(ee[i, k]) <= stop), k + 1, np.nan, 0))
            # winding test where the segment test found nothing
            quiet = ~hit.any(axis=1) & wall_fan
            if quiet.any():
                qa, qb = ya[quiet], yb[quiet]
                pa = np.unwrap(np.arctan2(qa[:, 1] - pt[1], qa[:, 0] - pt[0]), axis=1)
                pb = np.unwrap(np.arctan2(qb[:, 1] - pt[1], qb[:, 0] - pt[0]), axis=1)
                seg = np.angle(np.exp(1j * (pb - pa)))
                wind = (pa - pa[:, :1]) + seg - (pb - pb[:, :1]) - seg[:, :1]
                # or the two far-apart rays pass on opposite sides of the point, near it
                gap = np.hypot(*(pt[:, None, None] - 0.5 * (qa[:, :2] + qb[:, :2]).transpose(1, 0, 2)))
                with np.errstate(invalid="ignore"):
                    enc = ((np.abs(wind) > np.pi) | ((np.abs(seg) > 0.5 * np.pi) & (ee[quiet] > wide * wide)
                                                     & (gap < near))) & inb[quiet]
                for j in np.flatnonzero(enc.any(axis=1)):
                    i = ar[quiet][j]
                    k = int(np.argmax(enc[j]))
                    cost = min(ya[i, 3, k], yb[i, 3, k])
                    out[i].append((target, 0.5 * (sa[i] + sb[i]), tg[k], float(cost), False, k, np.nan, 0))
        org, e_w, _, _ = self.geometry(problem)
        ga = np.stack([lo["g"] for lo, _ in pairs])  # (B, 4)
        gb = np.stack([hi["g"] for _, hi in pairs])
        ka = np.stack([lo["k"] for lo, _ in pairs])
        kb = np.stack([hi["k"] for _, hi in pairs])
        with np.errstate(invalid="ignore"):
            flip = np.isfinite(ga) & np.isfinite(gb) & (ga * gb <= 0)
        for i, w in zip(*np.nonzero(flip)):
            g0, g1, k0, k1 = ga[i, w], gb[i, w], ka[i, w], kb[i, w]
            q = g0 / (g0 - g1) if g0 != g1 else 0.5
            xa, xb = ya[i, :2, k0], yb[i, :2, k1]
            near_ray, kn = (ya[i], k0) if abs(g0) <= abs(g1) else (yb[i], k1)  # the closer to tangency
            head = float(e_w[w] @ np.array([np.cos(near_ray[2, kn]), np.sin(near_ray[2, kn])]))
            if abs(head) < 0.1:
                continue  # (nearly) square to the wall: no tangential arrival nearby
            cost = (1 - q) * ya[i, 3, k0] + q * yb[i, 3, k1]
            s2 = float(e_w[w] @ (near_ray[:2, kn] - org[w]))
            out[i].append((2 + w, sa[i] + q * (sb[i] - sa[i]), (1 - q) * tg[k0] + q * tg[k1], float(cost),
                           bool(np.hypot(*(xa - xb)) <= stop), max(k0, k1), s2, int(np.sign(head))))
        return out

    def sweep(self, problem, jmax):
        """Seeds [(fan, target, s, t, approximate J, s2, sign2)] of the wall arcs of the chains
        costing at most jmax (s2, sign2: approximate arrival of a wall-to-wall arc).  The rays
        themselves are followed up to wall_ray_cost x jmax: their neighbours in a sensitive
        stretch of a fan can cost far more than the extremal between them."""
        o = self.sh.opt
        n = o.wall_rays
        _, _, inward, span = self.geometry(problem)
        dist = problem.distance
        stop, near, wide = 0.03 * dist, 0.35 * dist, 0.2 * dist
        t_end = o.horizon * dist / problem.speed
        self.tg = tg = np.linspace(0.0, t_end, o.wall_grid)
        self.table = self.wall_table(problem)
        fans = np.repeat(np.arange(8), n)
        w, sg = self.fan_wall_sign(fans)
        s = span[w, 0] + (np.tile(np.arange(n), 8) + 0.5) / n * (span[w, 1] - span[w, 0])
        y0 = self.start_states(problem, fans, s)
        dpsi = self.sh.ode.rhs(0.0, y0.ravel()).reshape(4, -1)[2]
        perp = np.column_stack([-np.sin(y0[2]), np.cos(y0[2])])
        turn_in = dpsi * (perp * inward[w]).sum(axis=1) > -1e-12  # the others leave the box at once
        nh = o.wall_headings  # the start and the goal fans: headings around the circle (first one repeated)
        if nh >= 3:
            heads = np.arctan2(*(problem.xf - problem.x0)[::-1]) + 2 * np.pi * np.arange(nh + 1) / nh
            fans = np.concatenate([fans, np.full(nh + 1, 8), np.full(nh + 1, 9)])
            s = np.concatenate([s, heads, heads + np.pi])
            turn_in = np.concatenate([turn_in, np.ones(2 * nh + 2, dtype=bool)])
        idx = np.flatnonzero(turn_in)
        if idx.size == 0:
            return []
        jray = o.wall_ray_cost * jmax
        y, inbox = self.rays(problem, fans[idx], s[idx], tg, jray, o.wall_rtol)
        gs, ks = self.features(problem, fans[idx], y, inbox, near)
        rays: list = [None] * fans.size
        for j, i in enumerate(idx):
            rays[i] = {"fan": int(fans[i]), "s": float(s[i]), "y": y[:, j], "in": inbox[j], "g": gs[:, j],
                       "k": ks[:, j]}
        intervals = [(rays[i], rays[i + 1]) for i in range(fans.size - 1)
                     if fans[i] == fans[i + 1] and rays[i] is not None and rays[i + 1] is not None]
        seeds = []
        for level in range(o.wall_depth + 1):
            pending = []
            last = level == o.wall_depth
            for (lo, hi), evs in zip(intervals, self.events(problem, intervals, stop, wide, near)):
                # resolved events are seeds; so are the unresolved ones after the last level (their
                # interval is then wall_split^-wall_depth of the ray spacing: Newton may still get them)
                seeds += [(lo["fan"], *ev[:4], *ev[6:]) for ev in evs if ev[4] or (last and level > 0)]
                for ev in evs:
                    if not ev[4]:
                        pending.append((ev[3], (lo["fan"], ev[0]), lo, hi, ev[5], ev[1], ev[6], ev[7]))
            if not pending or last:
                break
            pending = self.rank_pending(problem, seeds, pending, jmax)
            if not pending:
                break
            chosen, per, seen = [], {}, set()
            for p_ in pending:  # most promising first, at most wall_quota intervals per fan and target
                key = (id(p_[2]), id(p_[3]))
                if per.get(p_[1], 0) >= o.wall_quota or key in seen:
                    continue
                per[p_[1]] = per.get(p_[1], 0) + 1
                seen.add(key)
                chosen.append(p_)
                if len(chosen) >= o.wall_max_rays:
                    break
            k_need = min(len(tg), max(int(1.2 * p_[4]) + 8 for p_ in chosen))
            split = max(2, o.wall_split)  # each interval into this many
            frac = np.arange(1, split) / split
            fan_m = np.repeat([p_[2]["fan"] for p_ in chosen], split - 1)
            s_m = np.concatenate([p_[2]["s"] + frac * (p_[3]["s"] - p_[2]["s"]) for p_ in chosen])
            ym = np.full((4, fan_m.size, len(tg)), np.nan)  # NaN past k_need: no event there
            inm = np.zeros((fan_m.size, len(tg)), dtype=bool)
            ym[:, :, :k_need], inm[:, :k_need] = self.rays(problem, fan_m, s_m, tg[:k_need], jray, o.wall_rtol, 1)
            gm, km = self.features(problem, fan_m, ym, inm, near)
            intervals = []
            for j, (_c, _key, lo, hi, *_rest) in enumerate(chosen):
                chain = [lo] + [{"fan": int(fan_m[i]), "s": float(s_m[i]), "y": ym[:, i], "in": inm[i],
                                 "g": gm[:, i], "k": km[:, i]}
                                for i in range(j * (split - 1), (j + 1) * (split - 1))] + [hi]
                intervals += list(zip(chain[:-1], chain[1:]))
        # close approaches of the initial rays to the start and the goal, closer than their neighbours'
        from scipy.ndimage import minimum_filter1d

        full = np.full((2, fans.size, len(tg)), np.inf)
        full[:, idx] = np.where(np.isfinite(y[:2]) & inbox, y[:2], np.inf)
        full = full[:, :8 * n]
        for target, pt in ((0, problem.x0), (1, problem.xf)):
            d = np.hypot(full[0] - pt[0], full[1] - pt[1]).reshape(8, n, -1)
            d = np.where(np.isfinite(d), d, np.inf)
            win = minimum_filter1d(d, size=2 * max(2, len(tg) // 20) + 1, axis=2, mode="nearest")
            inf = np.full((8, 1, len(tg)), np.inf)
            nb = np.minimum(np.concatenate([win[:, 1:], inf], axis=1), np.concatenate([inf, win[:, :-1]], axis=1))
            loc = (d[..., 1:-1] <= d[..., :-2]) & (d[..., 1:-1] < d[..., 2:]) & (d[..., 1:-1] < 0.1 * dist) \
                & (d[..., 1:-1] <= nb[..., 1:-1])
            where = {int(i): j for j, i in enumerate(idx)}
            for f_, i_, k in zip(*np.nonzero(loc)):
                j = where[int(f_ * n + i_)]
                seeds.append((int(fans[idx[j]]), target, float(s[idx[j]]), tg[k + 1], float(y[3, j, k + 1]),
                              np.nan, 0))
        return seeds

    def wall_forms(self, fan, target, s, s2, sign2):
        """The wall arcs [(fan, target, s, s2, sign2)] that an arc of the sweep stands for.  A start /
        goal fan arc (fan 8 / 9, tangential arrival on wall target - 2 at s2 heading sign2 e) is the
        entry / exit arc it is flown backwards (none without an arrival); a wall-to-wall arc is
        itself and its reverse (the heading ODE is reversible); an entry or exit arc is itself."""
        if fan < 8:
            if target < 2:
                return [(fan, target, s, s2, sign2)]
            if sign2 == 0 or not np.isfinite(s2):
                return []
            w, sg = self.fan_wall_sign(fan)
            return [(fan, target, s, s2, sign2), (self.fan_of(target - 2, -sign2), 2 + int(w), s2, s, -int(sg))]
        if sign2 == 0 or not np.isfinite(s2):
            return []
        return [(self.fan_of(target - 2, -sign2), 0 if fan == 8 else 1, s2, np.nan, 0)]

    def rank_pending(self, problem, seeds, pending, cap):
        """The unresolved events that can take part in a chain (with the resolved seeds and the
        other unresolved events) no dearer than ``cap``, most promising first.  An unresolved
        event is only known to within its interval, and for the cut its cost is counted at the
        lower bound (lam + min c) t (between far-apart rays the interpolated cost means little);
        the order is that of the cheapest chain with the events' interpolated costs."""
        floor = problem.lam + problem.field.lower_bound()
        items = []
        for q in seeds:
            items += [(*f, q[4], None, 0.0) for f in self.wall_forms(q[0], q[1], q[2], q[5], q[6])]
        n_seeds = len(items)
        _, _, _, span = self.geometry(problem)
        size = float(np.max(span[:, 1] - span[:, 0]))
        low = []  # the lower-bound costs of the unresolved items
        for j, p_ in enumerate(pending):
            (fan, target), cost = p_[1], p_[0]
            if target < 2:
                forms = [(*f, cost, j, abs(p_[3]["s"] - p_[2]["s"]))
                         for f in self.wall_forms(fan, target, p_[5], p_[6], p_[7])]
            else:  # where and which way an unresolved tangency arrives is a guess: any place, either way
                s2 = p_[6] if np.isfinite(p_[6]) else 0.0
                forms = [(*f, cost, j, size) for sign2 in (1, -1)
                         for f in self.wall_forms(fan, target, p_[5], s2, sign2)]
            items += forms
            low += [min(cost, floor * self.tg[min(p_[4], len(self.tg) - 1)])] * len(forms)
        lows = items[:n_seeds] + [it[:5] + (c,) + it[6:] for it, c in zip(items[n_seeds:], low)]
        cut = self.through(problem, lows, cap)
        order = self.through(problem, items, np.inf)
        rank: dict = {}
        for i in range(n_seeds, len(items)):
            if cut[i] <= cap:
                j = items[i][6]
                rank[j] = min(rank.get(j, np.inf), order[i])
        return [pending[j] for j in sorted(rank, key=lambda j_: (rank[j_], pending[j_][0]))]

    def through(self, problem, items, cap):
        """The cheapest approximate chain cost through each item (fan, target, s, s2, sign2, cost,
        ref[, width]) in wall form, inf where none is below ``cap``: a dynamic programme over the
        eight riding states (wall, direction), up to wall_chain walls.  A boundary arc between an
        arrival at s_a and a departure at s_d of one state costs F(s_d) - F(s_a) (the wall table)
        and needs sign (s_d - s_a) >= -(slack + the widths: how far the items may be off)."""
        n = len(items)
        best = np.full(n, np.inf)
        if n == 0:
            return best
        s_tab, F = self.table
        _, _, _, span = self.geometry(problem)
        slack = float(np.max(span[:, 1] - span[:, 0])) / self.sh.opt.wall_rays
        fan = np.array([it[0] for it in items], dtype=int)
        tgt = np.array([it[1] for it in items], dtype=int)
        pos = np.array([it[2] for it in items], dtype=float)
        pos2 = np.array([it[3] for it in items], dtype=float)
        sign2 = np.array([it[4] for it in items], dtype=int)
        cost = np.array([it[5] for it in items], dtype=float)
        width = np.array([it[7] if len(it) > 7 else 0.0 for it in items], dtype=float)
        ent, ext, mid = np.flatnonzero(tgt == 0), np.flatnonzero(tgt == 1), np.flatnonzero(tgt >= 2)
        # arrivals: entries (on the opposite riding state of their fan) and wall-to-wall arrivals
        arr = np.concatenate([ent, mid])
        a_state = np.concatenate([fan[ent] ^ 1, 2 * (tgt[mid] - 2) + (sign2[mid] < 0)])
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
        for _ in range(max(1, self.sh.opt.wall_chain)):
            if arr.size and dep.size:
                d_val = np.min(a_val[:, None] + link, axis=0)
                r_val = np.min(link + b_val[None, :], axis=1)
            a_val[n_ent:] = d_val[n_ext:] + cost[mid]
            b_val[n_ext:] = cost[mid] + r_val[n_ent:]
        best[ent] = cost[ent] + r_val[:n_ent]
        best[ext] = d_val[:n_ext] + cost[ext]
        best[mid] = d_val[n_ext:] + cost[mid] + r_val[n_ent:]
        return np.where(best <= cap, best, np.inf)

    def select(self, problem, seeds, bound, margin):
        """The seeds whose cheapest approximate chain is within ``margin`` of the cheapest (and of
        ``bound``), cheapest first, at most wall_candidates."""
        if not seeds:
            return []
        o = self.sh.opt
        per: dict = {}
        for j, q in enumerate(seeds):  # the cheapest few seeds per fan and target
            per.setdefault((q[0], q[1]), []).append(j)
        items = []
        for js in per.values():
            for j in sorted(js, key=lambda j_: seeds[j_][4])[:o.wall_candidates]:
                fan, target, s, _t, cost, s2, sign2 = seeds[j]
                items += [(*f, cost, j) for f in self.wall_forms(fan, target, s, s2, sign2)]
        through = self.through(problem, items, bound * (1 + margin))
        if not np.isfinite(through).any():
            return []
        top = min(float(through.min()), bound) * (1 + margin)
        order: dict = {}
        for i in np.argsort(through, kind="stable"):
            if through[i] > top:
                break
            order.setdefault(items[i][6], through[i])
        return [seeds[j] for j in list(order)[:o.wall_candidates]]

    # -- Newton --------------------------------------------------------------------------------
    def endpoint(self, problem, fan, target, z, rtol, h=1e-6):
        """Residuals, Jacobians d/d(s, t), costs J(t) and end states of the arcs z = (s, t) rows:
        x(t) - start/goal, or (distance to wall w, normal heading component) for target 2 + w."""
        n, v = z.shape[0], problem.speed
        ode = self.sh.ode
        ode.problem = problem
        org, e, inward, span = self.geometry(problem)
        w = np.minimum(self.fan_wall_sign(fan)[0], 3)
        r, jac = np.full((n, 2), np.nan), np.full((n, 2, 2), np.nan)
        cost, end = np.full(n, np.nan), np.full((4, n), np.nan)
        with np.errstate(invalid="ignore"):
            on = (z[:, 0] >= span[w, 0]) & (z[:, 0] <= span[w, 1])
            ok = (z[:, 1] > 0) & (on | (fan >= 8)) & np.isfinite(z).all(axis=1)
        if not ok.any():
            return r, jac, cost, end
        zi, fi, ti = z[ok], fan[ok], target[ok]
        m = zi.shape[0]
        y0 = self.start_states(problem, fi, zi[:, 0])
        yp = self.start_states(problem, fi, zi[:, 0] + h)
        tu, inv = np.unique(zi[:, 1], return_inverse=True)
        sol = ode.integrate_from(np.hstack([y0, yp]), tu[-1], rtol, t_eval=tu)
        if not sol.success or sol.y.shape[1] != tu.size:
            return r, jac, cost, end
        y = sol.y[:, inv].reshape(4, 2 * m, m)
        ar = np.arange(m)
        base, pert = y[:, ar, ar], y[:, m + ar, ar]

        def resid(st):  # (4, m) -> (m, 2)
            out = np.empty((m, 2))
            pt = ti <= 1
            goal = np.where(ti[:, None] == 0, problem.x0[None, :], problem.xf[None, :])
            out[pt] = (st[:2].T - goal)[pt]
            ww = np.clip(ti - 2, 0, 3)
            nn = inward[ww]
            dn = (st[0] - org[ww, 0]) * nn[:, 0] + (st[1] - org[ww, 1]) * nn[:, 1]
            un = np.cos(st[2]) * nn[:, 0] + np.sin(st[2]) * nn[:, 1]
            out[~pt] = np.column_stack([dn, un])[~pt]
            return out

        rr = resid(base)
        jj = np.empty((m, 2, 2))
        jj[:, :, 0] = (resid(pert) - rr) / h
        dpsi = ode.rhs(0.0, base.ravel()).reshape(4, m)[2]
        u = np.vstack([np.cos(base[2]), np.sin(base[2])])
        up = np.vstack([-np.sin(base[2]), np.cos(base[2])])
        ww = np.clip(ti - 2, 0, 3)
        nn = inward[ww].T
        wall_t = np.column_stack([v * (nn * u).sum(axis=0), dpsi * (nn * up).sum(axis=0)])
        jj[:, :, 1] = np.where((ti <= 1)[:, None], v * u.T, wall_t)
        r[ok], jac[ok], cost[ok], end[:, ok] = rr, jj, base[3], base
        return r, jac, cost, end

    def refine(self, problem, seeds):
        """Newton (newton_rtol) then a tight Newton polish (rtol) of the seeds: the converged,
        distinct arcs that stay in the box, and the Newton steps taken."""
        o = self.sh.opt
        if not seeds:
            return [], 0
        fan = np.array([q[0] for q in seeds], dtype=int)
        tgt = np.array([q[1] for q in seeds], dtype=int)
        z = np.array([[q[2], q[3]] for q in seeds], dtype=float)
        _, e, _, span = self.geometry(problem)
        size = float(np.max(span[:, 1] - span[:, 0]))

        def step_limit(zz, rows):  # metres along a wall, radians of a start / goal heading
            return np.column_stack([np.where(fan[rows] < 8, 0.05 * size, 0.3), 0.5 * zz[:, 1]])

        def ev(rtol, h):
            return lambda zz, rows: self.endpoint(problem, fan[rows], tgt[rows], zz, rtol, h)[:2]

        z, _, conv, iters = batched_newton(ev(o.newton_rtol, 1e-6), z, o.max_iter, o.newton_tol, step_limit,
                                           indexed=True)
        keep = np.flatnonzero(conv)
        if keep.size == 0:
            return [], iters
        fan, tgt, z = fan[keep], tgt[keep], z[keep]
        pt = np.flatnonzero(fan >= 8)  # start / goal fan arcs: over to their wall form
        if pt.size:
            org, e, _, _ = self.geometry(problem)
            _, _, _, end = self.endpoint(problem, fan[pt], tgt[pt], z[pt], o.newton_rtol)
            for j, i in enumerate(pt):
                w2 = tgt[i] - 2
                s2 = float(e[w2] @ (end[:2, j] - org[w2]))
                sign2 = int(np.sign(e[w2] @ np.array([np.cos(end[2, j]), np.sin(end[2, j])])))
                f = self.wall_forms(int(fan[i]), int(tgt[i]), z[i, 0], s2, sign2)
                if not f or not np.isfinite(end[0, j]):
                    z[i] = np.nan
                    continue
                fan[i], tgt[i], z[i, 0] = f[0][0], f[0][1], f[0][2]
            good = np.isfinite(z).all(axis=1)
            fan, tgt, z = fan[good], tgt[good], z[good]
        order = np.lexsort((z[:, 1], z[:, 0], tgt, fan))  # drop the duplicates before the polish
        fan, tgt, z = fan[order], tgt[order], z[order]
        dup = np.zeros(len(z), dtype=bool)
        dup[1:] = (fan[1:] == fan[:-1]) & (tgt[1:] == tgt[:-1]) & (np.abs(np.diff(z[:, 0])) < 1e-5) & \
            (np.abs(np.diff(z[:, 1])) < 1e-5 * np.maximum(1.0, z[1:, 1]))
        fan, tgt, z = fan[~dup], tgt[~dup], z[~dup]
        zp, _, _, it2 = batched_newton(ev(o.rtol, 1e-7), z.copy(), 6, 1e-2 * o.tol, step_limit, indexed=True)
        r, _, cost, end = self.endpoint(problem, fan, tgt, zp, o.rtol, 1e-7)
        good = np.isfinite(r).all(axis=1) & (np.abs(np.nan_to_num(r, nan=np.inf)).max(axis=1) <= o.tol)
        arcs = []
        org, e, _, _ = self.geometry(problem)
        for j in np.flatnonzero(good):
            a = WallArc(int(fan[j]), int(tgt[j]), float(zp[j, 0]), float(zp[j, 1]), float(cost[j]),
                         residual=float(np.abs(r[j]).max()))
            if a.target >= 2:
                w2 = a.target - 2
                a.s2 = float(e[w2] @ (end[:2, j] - org[w2]))
                a.sign2 = int(np.sign(e[w2] @ np.array([np.cos(end[2, j]), np.sin(end[2, j])])))
                if a.sign2 == 0:
                    continue
            if not any(b.fan == a.fan and b.target == a.target and abs(a.s - b.s) < 1e-6
                       and abs(a.t - b.t) < 1e-6 * max(1.0, a.t) for b in arcs):
                arcs.append(a)
        if arcs:  # drop the arcs that leave the box (one stacked dense integration)
            y0 = self.start_states(problem, np.array([a.fan for a in arcs]), np.array([a.s for a in arcs]))
            sol = self.sh.ode.integrate_from(y0, max(a.t for a in arcs), o.rtol, dense=True)
            if not sol.success:
                return [], iters + it2
            inside = []
            for j, a in enumerate(arcs):  # a wall-to-wall arc ends on the wall: allow its residual
                yy = sol.sol(np.linspace(0.0, a.t, 201)).reshape(4, len(arcs), -1)[:, j]
                inside.append(bool(np.all(self.inside(problem, yy[0], yy[1], eps=max(1e-6, 10 * o.tol)))))
            arcs = [a for a, i in zip(arcs, inside) if i]
        return arcs, iters + it2

    def endpoint_arcs(self, problem, tol=1e-9):
        """Empty entry / exit arcs (t = 0) where the start / the goal lies on a wall: the path may
        ride that wall from the start, or to the goal, in either direction."""
        org, e, inward, span = self.geometry(problem)
        size = float(np.max(span[:, 1] - span[:, 0]))
        out = []
        for target, pt in ((0, problem.x0), (1, problem.xf)):
            for w in range(4):
                if abs(inward[w] @ (pt - org[w])) <= tol * size:
                    s = float(e[w] @ (pt - org[w]))
                    for sigma in (1, -1):  # entries leave the point riding sigma: fan of -sigma
                        out.append(WallArc(self.fan_of(w, -sigma if target == 0 else sigma), target, s, 0.0, 0.0))
        return out

    # -- chains ----------------------------------------------------------------------------
    def _links(self, items):
        """Arcs or seeds (fan, target, s, s2, sign2, cost) sorted into entries by riding state (w, sign)
        [(s, cost, item)], departures (exit or wall-to-wall) by the state they leave."""
        entries, departs = {}, {}
        for it in items:
            fan, target = it[0], it[1]
            w, sg = self.fan_wall_sign(fan)
            if target == 0:
                entries.setdefault((int(w), -int(sg)), []).append(it)
            else:
                departs.setdefault((int(w), int(sg)), []).append(it)
        return entries, departs

    def chains(self, items, wall_cost, slack, max_walls, cap=np.inf):
        """All chains entry -> (wall, wall-to-wall arc)* -> wall -> exit of the items
        (fan, target, s, s2, sign2, cost, ref), as (total cost, [items], [wall legs]); partial
        chains dearer than ``cap`` are not continued."""
        entries, departs = self._links(items)
        out = []

        def width(it):  # how far an item's positions may be off (unresolved sweep events)
            return it[7] if len(it) > 7 else 0.0

        def ride(state, s_in, cost, chain, legs, depth):
            if cost > cap:
                return
            w, sg = state
            for d in departs.get(state, []):
                if sg * (d[2] - s_in) < -(slack + width(d) + width(chain[-1])):
                    continue
                wc = wall_cost(w, s_in, d[2]) if sg * (d[2] - s_in) > 0 else 0.0
                leg = (w, sg, s_in, d[2] if sg * (d[2] - s_in) > 0 else s_in, wc)
                if d[1] == 1:
                    if cost + wc + d[5] <= cap:
                        out.append((cost + wc + d[5], chain + [d], legs + [leg]))
                elif depth < max_walls:
                    ride((d[1] - 2, d[4]), d[3], cost + wc + d[5], chain + [d], legs + [leg], depth + 1)

        for state, es in entries.items():
            for e_ in es:
                ride(state, e_[2], e_[5], [e_], [], 1)
        out.sort(key=lambda c: c[0])
        return out

    def paths(self, problem, arcs):
        """Every chain of the converged arcs (exact wall costs), cheapest first."""
        rev = []
        for a in arcs:  # every wall-to-wall arc flown backwards is one too
            if a.target >= 2:
                f = self.wall_forms(a.fan, a.target, a.s, a.s2, a.sign2)[1]
                rev.append(WallArc(f[0], f[1], f[2], a.t, a.cost, f[3], f[4], orig=a, residual=a.residual))
        arcs = arcs + rev
        items = [(a.fan, a.target, a.s, a.s2, a.sign2, a.cost, j) for j, a in enumerate(arcs)]
        out = []
        for total, chain, legs in self.chains(items, lambda w, a, b: self.wall_cost(problem, w, a, b), 1e-9,
                                              self.sh.opt.wall_chain):
            seq = []
            for k, it in enumerate(chain):
                a = arcs[it[6]]
                kind = "entry" if k == 0 else ("exit" if a.target == 1 else "arc")
                if k > 0:
                    seq.append(("wall", *legs[k - 1]))
                seq.append((kind, a))
            out.append(WallPath(seq, total))
        out.sort(key=lambda p_: p_.cost)
        return out

    def trajectory(self, problem, path: WallPath, rtol, n_out) -> tuple[Trajectory, float]:
        """Samples of the path's legs (entry arc flown backwards); the co-states are
        p = -(lam + c)/v (cos psi, sin psi) throughout (see the module docstring)."""
        ode, v = self.sh.ode, problem.speed
        ode.problem = problem
        _, e, _, _ = self.geometry(problem)
        dur = [leg[1].t if leg[0] != "wall" else abs(leg[4] - leg[3]) / v for leg in path.legs]
        ends = np.cumsum(dur)
        total = float(ends[-1])
        grid = np.linspace(0.0, total, n_out)
        junctions = np.unique(ends[:-1])
        gap = 0.25 * total / max(1, n_out - 1)
        if junctions.size:
            grid = grid[np.all(np.abs(grid[:, None] - junctions[None, :]) > gap, axis=1)]
        t = np.unique(np.concatenate([grid, junctions, [0.0, total]]))
        x, psi = np.empty((t.size, 2)), np.empty(t.size)
        start, cost = 0.0, 0.0
        taken = np.zeros(t.size, dtype=bool)
        for leg, d in zip(path.legs, dur):
            sel = ~taken & (t <= start + d + 1e-12 * max(1.0, total))
            taken |= sel
            local = np.clip(t[sel] - start, 0.0, d)
            if leg[0] == "wall":
                w, sg, s0, _s1, wc = leg[1:]
                x[sel] = self.point(problem, np.full(local.size, 2 * w), s0 + sg * v * local)
                psi[sel] = np.arctan2(sg * e[w, 1], sg * e[w, 0])
                cost += wc
            else:
                a = leg[1]
                back = leg[0] == "entry" or a.orig is not None  # flown backwards
                a = a.orig or a
                y0 = self.start_states(problem, np.array([a.fan]), np.array([a.s]))
                tau = np.clip(a.t - local[::-1] if back else local, 0.0, a.t)
                if a.t > 0:
                    sol = ode.integrate_from(y0, a.t, rtol, t_eval=np.unique(np.concatenate([tau, [a.t]])))
                    ys = sol.y[:, np.searchsorted(sol.t, tau)]
                    cost += float(sol.y[3, -1])
                else:  # the start or the goal on the wall: an empty arc
                    ys = np.repeat(y0, tau.size, axis=1)
                if back:
                    x[sel], psi[sel] = ys[:2, ::-1].T, ys[2, ::-1] + np.pi
                else:
                    x[sel], psi[sel] = ys[:2].T, ys[2]
            start += d
        psi = np.unwrap(psi)
        return Trajectory(t, x, psi, static_costates(problem, x, psi)), cost
