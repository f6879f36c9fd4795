"""The interior-extremal search of ``shooting-scipy``, for either shooting method.

:func:`interior_extremal` takes the candidates of a :class:`ShootingMethod`
(:class:`mintex.methods.shooting.static.StaticShooting` or
:class:`mintex.methods.shooting.costate.CostateShooting`), refines them all by batched Newton, adds
the multiple-shooting seed, ranks the distinct converged extremals that stay in the box by cost
and polishes the cheapest with ``least_squares``; the multiple-shooting solution itself, its arcs
joined, is the answer when it is cheaper than every polished one (single shooting cannot hold an
extremal whose end moves metres per 1e-4 rad of psi0).  When neither reaches ``tol``, the cheapest
extremal polished to ``accept_tol`` is the answer (``info["answer"] = "loose polish"``).
See docs/shooting.md (steps 1-4).
Given a :class:`mintex.problem.trajectory.CheckpointRecorder` it records the cheapest Newton extremal
("newton", integrated at ``newton_rtol``) and each polished extremal that is the cheapest so far
("polish k"); neither changes the search.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from mintex.methods.shooting.newton import batched_newton, polish
from mintex.physics.evaluate import box_tolerance, wall_clearance
from mintex.problem.trajectory import Trajectory

if TYPE_CHECKING:
    from mintex.methods.shooting.heading_sweep import Candidates
    from mintex.methods.shooting.options import ShootingOptions
    from mintex.problem.spec import Problem


class ShootingMethod(Protocol):
    """What the search needs of a shooting method (z: the rows of unknowns, tf last)."""

    def candidates(self, problem: Problem) -> Candidates: ...
    def start(self, cands: Candidates) -> np.ndarray: ...
    def endpoint(self, problem: Problem, z: np.ndarray, rtol: float, h: float = ...) -> tuple: ...
    def step_limit(self, z: np.ndarray) -> np.ndarray: ...
    def multiple_shooting(self, problem: Problem) -> np.ndarray | None: ...
    def multiple_shooting_extremal(self, problem: Problem, rtol: float, tol: float, n_out: int) -> tuple | None:
        ...  # (Trajectory, cost, residual) of its joined arcs, or None
    def same(self, a: np.ndarray, b: np.ndarray) -> bool: ...
    def paths(self, problem: Problem, z: np.ndarray, rtol: float, n: int = ...) -> list: ...
    def trajectory(self, problem: Problem, z: np.ndarray, rtol: float, n_out: int) -> tuple[Trajectory, float]: ...


class Extremal(NamedTuple):
    """A converged extremal: its cost, its returned trajectory and its shooting residual."""

    cost: float
    trajectory: Trajectory
    residual: float


@dataclass
class Interior:
    """The outcome of :func:`interior_extremal`."""

    best: Extremal | None  # the cheapest converged interior extremal
    steps: int  # batched Newton steps
    info: dict = field(default_factory=dict)  # counts for SolverOutput.info
    why: str = ""  # why there is none
    extremals: list = field(default_factory=list)  # (coarse cost, z, stays in the box) of each distinct one


def in_workspace(problem: Problem, x) -> bool:
    """The path x (n, 2) keeps to the problem's state constraint: it stays in the workspace box, up to
    :func:`box_tolerance`, where the box constrains the problem (always true without the box constraint)."""
    return not problem.box_constraint or wall_clearance(problem.workspace, x) >= -box_tolerance(problem.workspace)


def interior_extremal(method: ShootingMethod, problem: Problem, o: ShootingOptions, record=None) -> Interior:
    """The cheapest converged interior extremal of ``problem`` (see the module docstring)."""
    cands = method.candidates(problem)
    if cands.psi0.size == 0:
        return Interior(None, 0, {"n_candidates": 0}, (
            f"heading sweep found no close approach to the goal within {o.near:g} x "
            f"distance over {o.horizon:g} travel times"))
    z, r, conv, iters = batched_newton(lambda zz: method.endpoint(problem, zz, o.newton_rtol)[:2],
                                       method.start(cands), o.max_iter, o.newton_tol, method.step_limit)
    seeds = list(z[conv])
    zm = method.multiple_shooting(problem)
    if zm is not None:
        seeds.insert(0, zm)
    distinct: list[np.ndarray] = []
    for zi in seeds:
        if not any(method.same(zi, d) for d in distinct):
            distinct.append(zi.copy())
    info = {"n_candidates": int(cands.psi0.size), "n_converged": int(conv.sum()),
            "multiple_shooting": zm is not None,
            "n_extremals": len(distinct)}
    if not distinct:
        best = np.nanmin(np.abs(r).max(axis=1)) if np.isfinite(r).any() else float("nan")
        return Interior(None, iters, info, (f"no shooting candidate converged after {iters} Newton step(s) "
                                            f"(best residual {best:.3g})"))
    # Coarse costs of the distinct extremals (one stacked integration); drop those leaving the box.
    coarse = method.paths(problem, np.array(distinct), o.newton_rtol)
    every = [(cost, zi, in_workspace(problem, x)) for zi, (x, cost) in zip(distinct, coarse)]
    ranked = [(cost, zi) for cost, zi, inside in every if inside or not o.stay_in_workspace]
    info["n_outside_workspace"] = len(distinct) - len(ranked)
    info["n_in_workspace"] = len(ranked)
    if not ranked:
        return Interior(None, iters, info, f"all {len(distinct)} converged extremal(s) leave the workspace",
                        every)
    ranked.sort(key=lambda cz: cz[0])
    if record is not None:
        record.add("newton", lambda: method.trajectory(problem, ranked[0][1], o.newton_rtol, o.n_out)[0])
    best, loose, fails = _polished_best(method, problem, o, ranked, record)
    joined = _joined_extremal(method, problem, o) if zm is not None else None
    if joined is not None and (best is None or joined.cost < best.cost * (1 - 1e-6)):
        best = joined
        info["answer"] = "multiple shooting"
        if record is not None:
            record.add("multiple shooting", lambda: joined.trajectory)
    if best is None and loose is not None:
        best = loose  # LM stopped on xtol short of tol (seen on gridded time-varying fields)
        info["answer"] = "loose polish"
    if best is None:
        return Interior(None, iters, info, f"polish failed on every converged extremal: {'; '.join(fails)}",
                        every)
    return Interior(best, iters, info, "", every)


def _joined_extremal(method: ShootingMethod, problem: Problem, o: ShootingOptions) -> Extremal | None:
    """The multiple-shooting solution as one extremal of joined arcs, kept when it stays in the box: it
    is the answer where single shooting cannot hold that extremal."""
    out = method.multiple_shooting_extremal(problem, o.rtol, o.tol, o.n_out)
    if out is None or (o.stay_in_workspace and not in_workspace(problem, out[0].x)):
        return None
    traj, cost, residual = out
    return Extremal(cost, traj, residual)


def _polished_best(method: ShootingMethod, problem: Problem, o: ShootingOptions, ranked, record=None):
    """Polish the cheapest of ``ranked`` [(coarse cost, z)] (at most ``polish``, none far dearer than
    a polished one): (the cheapest :class:`Extremal` in the box polished to ``tol`` or None, the
    cheapest polished only to ``accept_tol`` or None, why each failed ``tol``)."""
    best, loose, fails = None, None, []
    for i, (cost0, zi) in enumerate(ranked[:max(1, o.polish)]):
        if best is not None and cost0 > best.cost * (1 + 1e-2):
            break  # far dearer than a polished extremal: polishing cannot make it the cheapest
        pol = polish(method.endpoint, problem, zi, o.rtol, o.polish_iter)
        if pol.residual > o.tol:
            fails.append(pol.message)
            if pol.residual > o.accept_tol:
                continue
        traj, cost = method.trajectory(problem, pol.z, o.rtol, o.n_out)
        if o.stay_in_workspace and not in_workspace(problem, traj.x):
            fails.append("polished extremal leaves the workspace")
            continue
        if pol.residual > o.tol:
            if loose is None or cost < loose.cost:
                loose = Extremal(cost, traj, pol.residual)
            continue
        if best is None or cost < best.cost:
            best = Extremal(cost, traj, pol.residual)
            if record is not None:
                record.add(f"polish {i + 1}", lambda traj=traj: traj)
    return best, loose, fails
