"""``shooting-scipy``: indirect shooting on the PMP conditions with scipy.

Static fields use the paper's reduced heading ODE, unknowns (psi0, tf): a heading sweep,
graph-seeded multiple shooting, batched Newton and a ``least_squares`` polish, then a search for
wall-riding extremals (``boundary_arcs``; only where the box constrains the problem).  Time-varying
fields use co-state shooting on the full system, unknowns (p(0), tf), then (``wall_bvp``) the
multi-phase PMP boundary value problem (:mod:`mintex.methods.shooting.wall_bvp`: interior arcs and,
where the box constrains, tangential wall arcs with the junction times as unknowns) from guesses: the
fast-marching path of the mean field, bulged lines and the sweep's extremals.  The methods live in
:mod:`mintex.methods.shooting`; this module is the solver adapter (options:
:class:`mintex.methods.shooting.options.ShootingOptions`).

    python -m mintex.solve problem.json --solver shooting-scipy [--option headings=36]
        [--option boundary_arcs=false] [--option wall_rays=60]

See docs/shooting.md (``shooting-scipy``).
"""

from __future__ import annotations

import numpy as np

from mintex.methods.shooting.costate import CostateShooting
from mintex.methods.shooting.interior import Extremal, interior_extremal
from mintex.methods.shooting.options import ShootingOptions
from mintex.methods.shooting.static import StaticShooting
from mintex.methods.shooting.wall_arcs import wall_extremal
from mintex.methods.shooting.wall_bvp import ChainOptions, bulge_guess, path_guess, wall_chains
from mintex.physics.eikonal import mean_field, seed_path
from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder, SolverOutput
from mintex.run.solvers import Solver, register


@register
class ShootingScipy(Solver):
    name = "shooting-scipy"
    order, paper_baseline_rank, plot_rank = 1, 2, 7  # ranks: see mintex.run.solvers.Solver
    handles = ("static", "time_varying")
    pontryagin, box_kinds = True, ("static", "time_varying")  # wall sweep (static), wall-arc BVP (time-varying)
    requires = ("scipy", "casadi", "skfmm")
    description = ("indirect PMP shooting: heading sweep + graph-seeded multiple shooting, Newton, least_squares; "
                   "time-varying: also solve_bvp on interior / wall-arc chains seeded by fast marching and bulges")
    config_class = ShootingOptions

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        kind = CostateShooting if problem.field.time_varying else StaticShooting
        self.method = kind(problem, self.cfg)  # compiles the field's right-hand side once

    def solve(self, problem: Problem) -> SolverOutput:
        """The interior search (:func:`mintex.methods.shooting.interior.interior_extremal`), then on
        static fields the wall-riding one (:func:`mintex.methods.shooting.wall_arcs.wall_extremal`);
        the cheaper wins."""
        o, m = self.cfg, self.method
        rec = CheckpointRecorder(o.checkpoints)
        interior = interior_extremal(m, problem, o, rec if rec.enabled else None)
        best, iters, info, why = interior.best, interior.steps, interior.info, interior.why
        walls = o.boundary_arcs and isinstance(m, StaticShooting) and problem.box_constraint
        if walls:
            info["boundary_arc"] = False
            search = wall_extremal(m.ode.at(problem), m.graph, o, np.inf if best is None else best.cost)
            info.update(search.info)
            iters += info.get("wall_newton_steps", 0)
            info["wall_candidates"] = int(info.get("n_boundary_extremals", 0))
            if search.best is not None and (best is None or search.best.cost < best.cost):
                best = search.best
                info["boundary_arc"] = True
            why += "; no wall-riding extremal either" if best is None else ""
        if o.wall_bvp and problem.field.time_varying:
            best, why = self._bvp(problem, interior, best, why, info)
        if problem.box_constraint and not (o.boundary_arcs and (walls or o.wall_bvp)):
            info["wall_search"] = False  # turned off by the options
        if best is None:
            return SolverOutput("failed", why, None, iters, info, checkpoints=rec.checkpoints)
        cost, traj, res = best
        rec.drop_answer(traj)  # the answer itself is SolverOutput.trajectory
        info.update(cost=cost, residual=res)
        found = f"{info.get('n_in_workspace', 0)} extremal(s)" + (" in the workspace" if problem.box_constraint
                                                                   else " (no box constraint)")
        if walls:
            found += f", {info.get('n_boundary_extremals', 0)} with a boundary arc"
        if "bvp_chains" in info:
            found += f"; {info['bvp_extremals']} of {info['bvp_chains']} guessed chains converged"
        answer = str(info.get("answer"))
        which = (f" (solve_bvp from the {answer[len('bvp from '):]} guess)" if answer.startswith("bvp from ") else
                 f" (multiple shooting, {o.segments} arcs joined)" if answer == "multiple shooting" else
                 f" (polished only to accept_tol = {o.accept_tol:g}: no extremal reached tol = {o.tol:g})"
                 if answer == "loose polish" else "")
        which += " (rides the wall)" if info.get("boundary_arc") else ""
        return SolverOutput("ok", f"{found}; cheapest J = {cost:.6g}{which} (residual {res:.1e})", traj, iters,
                            info, checkpoints=rec.checkpoints)

    def _bvp(self, problem: Problem, interior, best, why: str, info: dict):
        """The chains of :func:`mintex.methods.shooting.wall_bvp.wall_chains` from the fast-marching path, the
        bulges and the sweep's cheapest extremals; the cheapest converged one replaces ``best`` when cheaper."""
        o, m = self.cfg, self.method
        guesses = []
        if o.bvp_fmm_grid > 1:
            x, _ = seed_path(problem, o.bvp_fmm_grid, field=mean_field(problem.field))
            guesses.append(("fast-marching", path_guess(problem, x), True))
        for _, z, _ in sorted(interior.extremals, key=lambda e: e[0])[:o.bvp_extremals]:
            guesses.append(("sweep extremal", m.trajectory(problem, z, o.newton_rtol, 401)[0], False))
        guesses += [(f"bulge {a:+g}", bulge_guess(problem, a), True) for a in o.bvp_detours]
        walls = o.wall_chain if problem.box_constraint and o.boundary_arcs else 0
        chain_options = ChainOptions(max_walls=walls, max_chains=o.bvp_chains, n_out=o.n_out)
        found, n = wall_chains(problem, guesses, chain_options)
        info.update(bvp_chains=n, bvp_extremals=len(found))
        if walls:
            info["wall_candidates"] = sum(bool(f.chain.walls) for f in found)
        if found and (best is None or found[0].cost < best.cost * (1.0 - 1e-9)):
            f = found[0]
            info.update(answer=f"bvp from {f.label}", boundary_arc=bool(f.chain.walls),
                        bvp_walls=list(f.chain.walls))
            return Extremal(f.cost, f.trajectory, f.residual), ""
        return best, why + (f"; nor from {n} guessed chains" if best is None else "")
