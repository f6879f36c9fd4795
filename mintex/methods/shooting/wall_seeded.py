"""Wall-riding extremals seeded by guessed paths (static fields, box-constrained): ``pinn-shooting``'s
polish where the best path rides a wall.

A guess (the PINN's answer or one of its checkpoints) that comes within a margin of a wall, or crosses
it, marks a stretch of that wall.  Each stretch gives the 2 x 2 shooting problems of the
wall arcs around it (:mod:`mintex.methods.shooting.wall_arcs`): the entry arc from the start to a
tangential arrival at the stretch, the exit arc from its end to the goal, and the wall-to-wall arc to the
next stretch, each in its wall form (from the wall point, in (s, t)) and its fan form (from the start or
the goal, in (heading, t)), seeded by the guess's positions, headings and times.  The converged arcs are
chained (:func:`mintex.methods.shooting.wall_chains.paths`) with exact wall costs, and the cheapest
chains that stay in the box are returned as trajectories.  No sweep: the guess stands in for it.

See docs/shooting.md (``pinn-shooting``, wall arcs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mintex.methods.shooting.ode import HeadingODE
from mintex.methods.shooting.wall_arcs import endpoint_arcs, refine, trajectory
from mintex.methods.shooting.wall_chains import Seed, paths
from mintex.methods.shooting.wall_geometry import Fan, Target, fan_of, geometry, inside, wall_target
from mintex.physics.evaluate import box_tolerance
from mintex.problem.trajectory import Trajectory

MARGINS = (0.01, 0.03, 0.08)  # contact: within this fraction of the box's size of a wall (or beyond it)


@dataclass(frozen=True)
class WallOptions:
    """The arc refinement's settings (the names and defaults of ``shooting-scipy``'s options)."""

    max_iter: int = 40  # damped Newton steps per arc
    newton_tol: float = 1e-4  # residual at which the Newton hands an arc to the tight polish
    newton_rtol: float = 1e-7  # integration tolerance of the Newton
    tol: float = 1e-6  # converged: the polished arc's residual [m, and heading components] below this
    rtol: float = 1e-10  # integration tolerance of the polish and the returned trajectory
    wall_chain: int = 2  # most walls ridden by one path
    n_out: int = 501  # samples of the returned trajectory
    keep: int = 3  # cheapest chains turned into trajectories


def stretches(problem, x: np.ndarray, margin: float) -> list[tuple[int, int, int]]:
    """(wall, first, last) sample indices of each maximal run of the path ``x`` (n, 2) within ``margin``
    [m] of a wall or beyond it, in the order of their first sample."""
    box = geometry(problem)
    out = []
    for w in range(4):
        d = (x - box.org[w]) @ box.inward[w]  # distance inside the wall (negative: beyond it)
        near = np.flatnonzero(d <= margin)
        if near.size == 0:
            continue
        breaks = np.flatnonzero(np.diff(near) > 1)
        for lo, hi in zip(np.r_[0, breaks + 1], np.r_[breaks, near.size - 1]):
            out.append((w, int(near[lo]), int(near[hi])))
    return sorted(out, key=lambda r: r[1])


def seeds(problem, guess: Trajectory, margins=MARGINS) -> list[Seed]:
    """The arcs' seeds from the guess's wall stretches (module docstring), for each margin."""
    box = geometry(problem)
    t, x, psi = np.asarray(guess.t, float), np.asarray(guess.x, float), np.asarray(guess.psi, float)
    tf = float(t[-1])
    out: list[Seed] = []
    for frac in margins:
        runs = stretches(problem, x, frac * box.size)
        for k, (w, i, j) in enumerate(runs):
            e = box.e[w]
            along = float(e @ (x[j] - x[i]))
            sigma = 1 if along > 0 else -1 if along < 0 else (1 if e @ (x[min(j + 1, len(x) - 1)] - x[i]) >= 0
                                                            else -1)
            si, sj = (float(np.clip(e @ (x[n] - box.org[w]), *box.span[w])) for n in (i, j))
            if t[i] > 0:  # entry arc: its wall form (back from P(si)) and its start-fan form
                out.append(Seed(fan_of(w, -sigma), int(Target.START), si, float(t[i]), np.nan))
                out.append(Seed(int(Fan.START), wall_target(w), float(psi[0]), float(t[i]), np.nan))
            if t[j] < tf:  # exit arc: its wall form (from P(sj)) and its goal-fan form (flown backwards)
                out.append(Seed(fan_of(w, sigma), int(Target.GOAL), sj, tf - float(t[j]), np.nan))
                out.append(Seed(int(Fan.GOAL), wall_target(w), float(psi[-1]) + np.pi, tf - float(t[j]), np.nan))
            if k + 1 < len(runs):  # wall-to-wall arc to the next stretch
                w2, i2, _ = runs[k + 1]
                if w2 != w and t[i2] > t[j]:
                    out.append(Seed(fan_of(w, sigma), wall_target(w2), sj, float(t[i2] - t[j]), np.nan))
    return out


def wall_polish(ode: HeadingODE, guesses: list[Trajectory], o: WallOptions = WallOptions()):
    """The wall-riding extremals seeded by ``guesses``: (list of (cost, trajectory), cheapest first,
    each in the box to within 10 tol; Newton steps; number of seeds)."""
    problem = ode.problem
    found = [s for g in guesses for s in seeds(problem, g)]
    if not found:
        return [], 0, 0
    arcs, steps = refine(ode, o, found)
    arcs += endpoint_arcs(problem)
    out = []
    eps = max(box_tolerance(problem.workspace), 10 * o.tol)  # on the wall to within the shooting tolerance
    for path in paths(problem, o, arcs)[:o.keep]:
        traj, cost = trajectory(ode, path, o.rtol, o.n_out)
        if np.all(inside(problem, traj.x[:, 0], traj.x[:, 1], eps)):
            out.append((float(cost), traj))
    return out, int(steps), len(found)
