"""Wall-riding (state-constrained) extremals of static fields for ``shooting-scipy``.

The workspace box is a first-order state constraint with a continuous control, so every
junction of a path that rides a wall is tangential: interior arc -> boundary arc -> interior arc,
or a chain of such pieces over several walls.  :func:`wall_extremal` runs the search: the wall
sweep (:mod:`mintex.methods.shooting.wall_sweep`) gives seeds, the cheapest approximate chains
(:mod:`mintex.methods.shooting.wall_chains`) choose which to refine, :func:`refine` solves each arc's
2 x 2 shooting problem in (s, t) (position along the wall, duration) by batched Newton and
polishes it, and the converged arcs are chained into complete paths, the cheapest of which is
returned (:func:`trajectory`).

The returned trajectory's co-states are p = -(lam + c)/v (cos psi, sin psi) throughout: on the
interior arcs that is exact (H = 0, dH/dpsi = 0), on the boundary arcs it keeps H = 0 and
dH/dpsi = 0 but not p' = -grad c, whose normal part the state constraint's multiplier takes up
there.  See docs/shooting.md (wall-riding extremals).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from mintex.methods.shooting.interior import Extremal
from mintex.methods.shooting.newton import batched_newton
from mintex.methods.shooting.ode import HeadingODE, static_costates
from mintex.methods.shooting.wall_chains import (
    ArcLeg,
    LegKind,
    RideLeg,
    WallArc,
    WallPath,
    paths,
    select,
    wall_forms,
)
from mintex.methods.shooting.wall_geometry import (
    Target,
    fan_of,
    fan_wall_sign,
    geometry,
    inside,
    is_wall_fan,
    path_cost,
    point,
    start_states,
    target_wall,
    wall_table,
)
from mintex.methods.shooting.wall_sweep import Seed, sweep
from mintex.physics.evaluate import box_tolerance
from mintex.problem.trajectory import Trajectory

if TYPE_CHECKING:
    from mintex.methods.shooting.options import ShootingOptions
    from mintex.methods.shooting.static import GraphSeed


class WallSearch(NamedTuple):
    """The outcome of :func:`wall_extremal`."""

    best: Extremal | None  # the cheapest wall-riding extremal in the box cheaper than the bound
    info: dict  # counts of the search (and boundary_walls, boundary_length of ``best``)


def wall_extremal(ode: HeadingODE, graph: GraphSeed | None, o: ShootingOptions, bound: float) -> WallSearch:
    """The cheapest converged wall-riding extremal of ``ode.problem`` cheaper than ``bound`` (the best
    interior extremal's cost).  The cost cap of the sweep is the cheaper of ``bound`` and the
    grid's least-cost path (both are costs of paths in the box) times 1 + ``wall_margin``."""
    problem = ode.problem
    cap = min(bound, np.inf if graph is None else path_cost(problem, graph.path(problem.x0, problem.xf)))
    jmax = cap * (1 + o.wall_margin) if np.isfinite(cap) else np.inf
    table = wall_table(problem)
    seeds = sweep(ode, o, table, jmax)
    chosen = select(problem, o, table, seeds, cap, o.wall_margin)
    arcs, steps = refine(ode, o, chosen)
    arcs += endpoint_arcs(problem)
    found = paths(problem, o, arcs)
    info = {"n_wall_seeds": len(seeds), "n_wall_refined": len(chosen), "n_wall_arcs": len(arcs),
            "n_boundary_extremals": len(found), "wall_newton_steps": int(steps)}
    for path in found[:2]:
        if path.cost >= bound:
            break
        traj, cost = trajectory(ode, path, o.rtol, o.n_out)
        eps = max(box_tolerance(problem.workspace), 10 * o.tol)  # on the wall to within the shooting tolerance
        if o.stay_in_workspace and not np.all(inside(problem, traj.x[:, 0], traj.x[:, 1], eps)):
            continue
        info.update(boundary_walls=path.walls, boundary_length=path.length)
        residual = max(leg.arc.residual for leg in path.legs if isinstance(leg, ArcLeg))
        return WallSearch(Extremal(cost, traj, residual), info)
    return WallSearch(None, info)


def endpoint(ode: HeadingODE, fan, target, z, rtol, h=1e-6):
    """Residuals, Jacobians d/d(s, t), costs J(t) and end states of the arcs z = (s, t) rows:
    x(t) - start/goal, or (distance to the target's wall, normal heading component) at t."""
    problem = ode.problem
    n, v = z.shape[0], problem.speed
    org, _, inward, span = geometry(problem)
    w = np.minimum(fan_wall_sign(fan)[0], 3)
    r, jac = np.full((n, 2), np.nan), np.full((n, 2, 2), np.nan)
    cost, end = np.full(n, np.nan), np.full((4, n), np.nan)
    with np.errstate(invalid="ignore"):
        on = (z[:, 0] >= span[w, 0]) & (z[:, 0] <= span[w, 1])
        ok = (z[:, 1] > 0) & (on | ~is_wall_fan(fan)) & np.isfinite(z).all(axis=1)
    if not ok.any():
        return r, jac, cost, end
    zi, fi, ti = z[ok], fan[ok], target[ok]
    m = zi.shape[0]
    y0 = start_states(problem, fi, zi[:, 0])
    yp = start_states(problem, fi, zi[:, 0] + h)
    tu, inv = np.unique(zi[:, 1], return_inverse=True)
    sol = ode.integrate_from(np.hstack([y0, yp]), tu[-1], rtol, t_eval=tu)
    if not sol.success or sol.y.shape[1] != tu.size:
        return r, jac, cost, end
    y = sol.y[:, inv].reshape(4, 2 * m, m)
    ar = np.arange(m)
    base, pert = y[:, ar, ar], y[:, m + ar, ar]
    at_point = ti <= Target.GOAL
    ww = np.clip(target_wall(ti), 0, 3)

    def resid(st):  # (4, m) -> (m, 2)
        out = np.empty((m, 2))
        goal = np.where(ti[:, None] == Target.START, problem.x0[None, :], problem.xf[None, :])
        out[at_point] = (st[:2].T - goal)[at_point]
        nn = inward[ww]
        dn = (st[0] - org[ww, 0]) * nn[:, 0] + (st[1] - org[ww, 1]) * nn[:, 1]
        un = np.cos(st[2]) * nn[:, 0] + np.sin(st[2]) * nn[:, 1]
        out[~at_point] = np.column_stack([dn, un])[~at_point]
        return out

    rr = resid(base)
    jj = np.empty((m, 2, 2))
    jj[:, :, 0] = (resid(pert) - rr) / h
    dpsi = ode.rhs(0.0, base.ravel()).reshape(4, m)[2]
    u = np.vstack([np.cos(base[2]), np.sin(base[2])])
    up = np.vstack([-np.sin(base[2]), np.cos(base[2])])
    nn = inward[ww].T
    wall_t = np.column_stack([v * (nn * u).sum(axis=0), dpsi * (nn * up).sum(axis=0)])
    jj[:, :, 1] = np.where(at_point[:, None], v * u.T, wall_t)
    r[ok], jac[ok], cost[ok], end[:, ok] = rr, jj, base[3], base
    return r, jac, cost, end


def _arrival(problem, target, end):
    """(s2, sign2): where along the target's wall the end state ``end`` (4,) lies, and the sign
    of its heading's component along the wall's e."""
    org, e, _, _ = geometry(problem)
    w2 = target_wall(target)
    return (float(e[w2] @ (end[:2] - org[w2])),
            int(np.sign(e[w2] @ np.array([np.cos(end[2]), np.sin(end[2])]))))


def refine(ode: HeadingODE, o: ShootingOptions, seeds: list[Seed]) -> tuple[list[WallArc], int]:
    """Newton (newton_rtol) then a tight Newton polish (rtol) of the seeds: the converged,
    distinct arcs that stay in the box, and the Newton steps taken."""
    problem = ode.problem
    if not seeds:
        return [], 0
    fan = np.array([q.fan for q in seeds], dtype=int)
    tgt = np.array([q.target for q in seeds], dtype=int)
    z = np.array([[q.s, q.t] for q in seeds], dtype=float)
    size = geometry(problem).size

    def step_limit(zz, rows):  # metres along a wall, radians of a start / goal heading
        return np.column_stack([np.where(is_wall_fan(fan[rows]), 0.05 * size, 0.3), 0.5 * zz[:, 1]])

    def ev(rtol, h):
        return lambda zz, rows: endpoint(ode, fan[rows], tgt[rows], zz, rtol, h)[:2]

    z, _, conv, iters = batched_newton(ev(o.newton_rtol, 1e-6), z, o.max_iter, o.newton_tol, step_limit,
                                       indexed=True)
    keep = np.flatnonzero(conv)
    if keep.size == 0:
        return [], iters
    fan, tgt, z = _distinct(*_in_wall_form(ode, o, fan[keep], tgt[keep], z[keep]))
    zp, _, _, it2 = batched_newton(ev(o.rtol, 1e-7), z.copy(), 6, 1e-2 * o.tol, step_limit, indexed=True)
    r, _, cost, end = endpoint(ode, fan, tgt, zp, o.rtol, 1e-7)
    good = np.isfinite(r).all(axis=1) & (np.abs(np.nan_to_num(r, nan=np.inf)).max(axis=1) <= o.tol)
    arcs = []
    for j in np.flatnonzero(good):
        a = WallArc(int(fan[j]), int(tgt[j]), float(zp[j, 0]), float(zp[j, 1]), float(cost[j]),
                    residual=float(np.abs(r[j]).max()))
        if a.target >= Target.BOTTOM:
            a.s2, a.sign2 = _arrival(problem, a.target, end[:, j])
            if a.sign2 == 0:
                continue
        if not any(b.fan == a.fan and b.target == a.target and abs(a.s - b.s) < 1e-6
                   and abs(a.t - b.t) < 1e-6 * max(1.0, a.t) for b in arcs):
            arcs.append(a)
    return _in_box(ode, o, arcs), iters + it2


def _in_wall_form(ode: HeadingODE, o: ShootingOptions, fan, tgt, z):
    """Converged start / goal fan arcs over to their wall form (the entry / exit arc from their
    wall arrival); those without one are dropped."""
    pt = np.flatnonzero(~is_wall_fan(fan))
    if not pt.size:
        return fan, tgt, z
    _, _, _, end = endpoint(ode, fan[pt], tgt[pt], z[pt], o.newton_rtol)
    for j, i in enumerate(pt):
        s2, sign2 = _arrival(ode.problem, tgt[i], end[:, j])
        f = wall_forms(int(fan[i]), int(tgt[i]), z[i, 0], s2, sign2)
        if not f or not np.isfinite(end[0, j]):
            z[i] = np.nan
            continue
        fan[i], tgt[i], z[i, 0] = f[0].fan, f[0].target, f[0].s
    good = np.isfinite(z).all(axis=1)
    return fan[good], tgt[good], z[good]


def _distinct(fan, tgt, z):
    """The arcs sorted, duplicates (same fan and target, s and t within 1e-5) dropped."""
    order = np.lexsort((z[:, 1], z[:, 0], tgt, fan))
    fan, tgt, z = fan[order], tgt[order], z[order]
    dup = np.zeros(len(z), dtype=bool)
    dup[1:] = (fan[1:] == fan[:-1]) & (tgt[1:] == tgt[:-1]) & (np.abs(np.diff(z[:, 0])) < 1e-5) & \
        (np.abs(np.diff(z[:, 1])) < 1e-5 * np.maximum(1.0, z[1:, 1]))
    return fan[~dup], tgt[~dup], z[~dup]


def _in_box(ode: HeadingODE, o: ShootingOptions, arcs: list[WallArc]) -> list[WallArc]:
    """The arcs that stay in the box (one stacked dense integration; a wall-to-wall arc ends on
    the wall, so its residual is allowed)."""
    if not arcs:
        return arcs
    y0 = start_states(ode.problem, np.array([a.fan for a in arcs]), np.array([a.s for a in arcs]))
    sol = ode.integrate_from(y0, max(a.t for a in arcs), o.rtol, dense=True)
    if not sol.success:
        return []
    keep, eps = [], max(box_tolerance(ode.problem.workspace), 10 * o.tol)
    for j, a in enumerate(arcs):
        yy = sol.sol(np.linspace(0.0, a.t, 201)).reshape(4, len(arcs), -1)[:, j]
        keep.append(bool(np.all(inside(ode.problem, yy[0], yy[1], eps=eps))))
    return [a for a, i in zip(arcs, keep) if i]


def endpoint_arcs(problem, tol=1e-9) -> list[WallArc]:
    """Empty entry / exit arcs (t = 0) where the start / the goal lies on a wall: the path may
    ride that wall from the start, or to the goal, in either direction."""
    box = geometry(problem)
    out = []
    for target, pt in ((Target.START, problem.x0), (Target.GOAL, problem.xf)):
        for w in range(4):
            if abs(box.inward[w] @ (pt - box.org[w])) <= tol * box.size:
                s = float(box.e[w] @ (pt - box.org[w]))
                for sigma in (1, -1):  # entries leave the point riding sigma: fan of -sigma
                    fan = fan_of(w, -sigma if target == Target.START else sigma)
                    out.append(WallArc(fan, target, s, 0.0, 0.0))
    return out


def trajectory(ode: HeadingODE, path: WallPath, rtol, n_out) -> tuple[Trajectory, float]:
    """Samples of the path's legs (entry arc flown backwards), ``n_out`` spread over them with the
    junctions included, psi along the wall on the boundary arcs; co-states as in the module
    docstring."""
    problem, v = ode.problem, ode.problem.speed
    e = geometry(problem).e
    dur = [leg.arc.t if isinstance(leg, ArcLeg) else abs(leg.s_to - leg.s_from) / v for leg in path.legs]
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
        if isinstance(leg, RideLeg):
            w, sg = leg.wall, leg.sign
            x[sel] = point(problem, np.full(local.size, fan_of(w, 1)), leg.s_from + sg * v * local)
            psi[sel] = np.arctan2(sg * e[w, 1], sg * e[w, 0])
            cost += leg.cost
        else:
            x[sel], psi[sel], c = _arc_samples(ode, leg, local, rtol)
            cost += c
        start += d
    psi = np.unwrap(psi)
    return Trajectory(t, x, psi, static_costates(problem, x, psi)), cost


def _arc_samples(ode: HeadingODE, leg: ArcLeg, local, rtol):
    """(x, psi, cost) of an interior leg at the times ``local`` from its start (an entry arc and a
    reversed wall-to-wall arc are their arc flown backwards)."""
    a = leg.arc
    back = leg.kind == LegKind.ENTRY or a.orig is not None  # flown backwards
    a = a.orig or a
    y0 = start_states(ode.problem, np.array([a.fan]), np.array([a.s]))
    tau = np.clip(a.t - local[::-1] if back else local, 0.0, a.t)
    cost = 0.0
    if a.t > 0:
        sol = ode.integrate_from(y0, a.t, rtol, t_eval=np.unique(np.concatenate([tau, [a.t]])))
        ys = sol.y[:, np.searchsorted(sol.t, tau)]
        cost = float(sol.y[3, -1])
    else:  # the start or the goal on the wall: an empty arc
        ys = np.repeat(y0, tau.size, axis=1)
    if back:
        return ys[:2, ::-1].T, ys[2, ::-1] + np.pi, cost
    return ys[:2].T, ys[2], cost
