"""``shooting-gekko``: the paper's baseline, the reduced heading TPBVP solved with Gekko.

Static fields only.  The heading ODE (:func:`mintex.physics.pmp.heading_system`) on tau in [0, 1], with tf a
Gekko FV, is solved by Gekko's local IPOPT (``GEKKO(remote=False)``, IMODE 6) minimizing the terminal
miss, from several initial guesses (``seeds``: ``sweep`` or ``uniform``; ``fallback`` guesses when
none converges); the least-cost converged path wins, as in the paper.

    python -m mintex.solve problem.json --solver shooting-gekko [--option guesses=4]

See docs/shooting.md (``shooting-gekko``).
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass

import numpy as np

from mintex.methods.shooting.heading_sweep import heading_sweep
from mintex.methods.shooting.ode import HeadingODE, static_costates
from mintex.physics.evaluate import wall_clearance
from mintex.physics.pmp import heading_system
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import CheckpointRecorder, SolverOutput, Trajectory
from mintex.run.options import check_choice
from mintex.run.solvers import Solver, register


@dataclass
class GekkoOptions:
    guesses: int = 4  # initial guesses for psi0 (each one Gekko solve), cheapest sweep candidates first
    fallback: int = 4  # further guesses, tried only when none of the first ``guesses`` converged
    seeds: str = "sweep"  # "sweep": guesses from the heading sweep; "uniform": headings around the goal direction
    nodes: int = 61  # time points on tau in [0, 1]
    collocation_nodes: int = 3  # Gekko NODES per interval (2 is first order: 1e-2 symmetry errors at 101 points)
    refine_nodes: int = 0  # > 0: re-solve the winner from its own path with this many NODES (4); see docstring
    per_guess_time: float = 20.0  # seconds Gekko may spend on one guess (its MAX_TIME, initialization included)
    initialize: bool = True  # fallback: sweep guesses get a sequential initialization (COLDSTART = 2) first
    max_iter: int = 500  # IPOPT iterations per guess
    headings: int = 72  # heading sweep used for the seeds
    sweep_candidates: int = 16  # fallback: sweep candidates examined; those whose path stays in the box go first
    spread: float = 1.0  # uniform seeds: +-spread rad around the start-goal direction
    miss_tol: float = 1e-4  # converged only if Gekko's path ends this close to the goal [m]
    disp: bool = False  # print Gekko's own solver output
    checkpoints: bool = True  # record the cheapest converged guess after each guess (SolverOutput.checkpoints)


def _gekko_message(exc: Exception) -> str:
    """Gekko's error, on one line (at most 300 characters)."""
    return " ".join(str(exc).split())[:300] or type(exc).__name__


@register
class ShootingGekko(Solver):
    name = "shooting-gekko"
    order, paper_baseline_rank, plot_rank = 2, 1, 8  # ranks: see mintex.run.solvers.Solver
    # Works in the problem's own units, as the paper ran it: which extremal this local solver converges to
    # changes with the units either way (a 16 m symmetric-peak problem scaled by 0.5 ... 3 flips between the
    # detour and the straight line over the peak), so a copy in the paper's units would not make it invariant.
    nondimensional = False
    handles = ("static",)
    pontryagin, box_kinds = True, ()
    requires = ("gekko", "casadi", "scipy")
    description = "the paper's baseline: reduced heading TPBVP in Gekko (local IPOPT), multiple psi0 guesses"
    config_class = GekkoOptions

    @classmethod
    def skip(cls, problem: Problem) -> str | None:
        if problem.field.time_varying:
            return ("shooting-gekko solves the paper's reduced heading ODE, which needs H = 0 along the path "
                    "and so holds for static fields only; use shooting-scipy or collocation for time-varying "
                    "fields")
        if problem.field.grid is not None:
            return ("shooting-gekko cannot take a gridded field: Gekko's bspline is a model object tied to one "
                    "variable, not an expression, and the reduced heading ODE needs c and grad c as expressions; "
                    "use shooting-scipy or collocation")
        return None

    @classmethod
    def validate(cls, cfg):
        check_choice("seeds", cfg.seeds, ("sweep", "uniform"))

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        self.ode = HeadingODE(problem)  # compiled once per field; only used for the seeds

    def _guesses(self, problem: Problem, count: int, spread: float, seeds: str | None = None,
                 in_box_first: bool = False) -> list[tuple[float, float, np.ndarray | None]]:
        """(psi0, tf, profile (n, 4) of x1, x2, psi, J or None) for up to ``count`` guesses.
        ``in_box_first``: examine ``sweep_candidates`` sweep candidates and put those whose path
        stays in the workspace box first (Gekko bounds x to the box) where the box constrains the problem."""
        o, n = self.cfg, self.cfg.nodes
        tau = np.linspace(0.0, 1.0, n)
        base = float(np.arctan2(*(problem.xf - problem.x0)[::-1]))
        if (seeds or o.seeds) == "uniform":
            offs = np.linspace(-spread, spread, count) if count > 1 else np.zeros(1)
            return [(base + d, problem.distance / problem.speed, None) for d in offs]
        ode = self.ode.at(problem)
        cands = heading_sweep(ode, o.headings,
                              max_candidates=max(count, o.sweep_candidates) if in_box_first else count)
        inside, outside = [], []
        for psi0, tc in zip(cands.psi0, cands.t):
            sol = ode.integrate(psi0, tc, 1e-8, t_eval=tau * tc)
            if sol.success and sol.y.shape[1] == n:
                ok = not (in_box_first and problem.box_constraint) or wall_clearance(
                    problem.workspace, sol.y[:2].T) >= 0.0
                (inside if ok else outside).append((float(psi0), float(tc), sol.y.T.copy()))
        out = (inside + outside)[:count]
        return out or [(base, problem.distance / problem.speed, None)]

    def _with_fallback(self, problem: Problem, first, still_needed):
        """The first guesses (psi0, tf, profile, initialize = False), then (while ``still_needed()``)
        up to ``fallback`` more: the sweep candidates whose path stays in the box, cheapest first,
        now with a sequential initialization (``initialize``; a guess tried without it counts
        as new), then the other sweep candidates and headings spread over twice ``spread``
        around the start-goal direction on a straight-line profile, skipping headings already
        tried."""
        o = self.cfg
        for g in first:
            yield (*g, False)
        if o.fallback <= 0 or not still_needed():
            return
        tried = [(g[0], False) for g in first]
        more = self._guesses(problem, o.guesses + o.fallback, 2 * o.spread, in_box_first=True)
        more += self._guesses(problem, o.fallback, 2 * o.spread, seeds="uniform")
        fresh = []
        for g in more:
            init = o.initialize and g[2] is not None
            if all(abs((g[0] - p + np.pi) % (2 * np.pi) - np.pi) > 1e-3 or i != init for p, i in tried):
                fresh.append((*g, init))
                tried.append((g[0], init))
        for g in fresh[:o.fallback]:
            if not still_needed():
                return
            yield g

    def _solve_one(self, problem: Problem, psi0: float, tf0: float, prof, nodes: int | None = None,
                   trust: float = 0.0, initialize: bool = False):
        """One Gekko solve: (status, message, trajectory, cost, profile (n, 4) or None).  ``trust`` > 0
        keeps tf within that fraction of tf0 (the refinement must stay on the same extremal)."""
        from gekko import GEKKO

        n = self.cfg.nodes
        tau = np.linspace(0.0, 1.0, n)
        if prof is None:  # straight line at constant heading psi0
            prof = np.column_stack([problem.x0[0] + tau * (problem.xf[0] - problem.x0[0]),
                                    problem.x0[1] + tau * (problem.xf[1] - problem.x0[1]),
                                    np.full(n, psi0), np.zeros(n)])
        m = GEKKO(remote=False)
        try:
            m.time = tau
            var = self._model(m, problem, prof, tf0, trust, nodes)
            failed = self._run(m, initialize)
            if failed:
                return "failed", failed, None, np.inf, None
            return self._answer(problem, tau, var)
        finally:
            path = getattr(m, "_path", None)
            try:
                m.cleanup()
            except Exception:  # noqa: BLE001 - cleanup must never hide the result
                pass
            if path:
                shutil.rmtree(path, ignore_errors=True)

    def _model(self, m, problem: Problem, prof, tf0: float, trust: float, nodes: int | None) -> dict:
        """The paper's reduced heading TPBVP in the Gekko model ``m`` (its variables by name, started
        from ``prof``) and its options."""
        from mintex.problem.domain import solve_domain

        o, v, lam, f = self.cfg, problem.speed, problem.lam, problem.field
        (a, b), (c, d) = solve_domain(problem)  # the box; a larger domain without the box constraint
        x1 = m.Var(value=prof[:, 0], lb=a, ub=b)
        x2 = m.Var(value=prof[:, 1], lb=c, ub=d)
        x1.value[0], x2.value[0] = problem.x0  # fixed initial state (Var's default fixed_initial)
        psi = m.Var(value=prof[:, 2], fixed_initial=False)  # psi(0) is the unknown
        cost = m.Var(value=prof[:, 3])
        cost.value[0] = 0.0
        if trust > 0:
            tf = m.FV(value=tf0, lb=(1 - trust) * tf0, ub=(1 + trust) * tf0)
        else:
            tf = m.FV(value=tf0, lb=1e-3 * tf0, ub=20.0 * tf0)
        tf.STATUS = 1
        c0 = m.Intermediate(threat.value(f, x1, x2, 0.0))
        g1, g2 = threat.gradient(f, x1, x2, 0.0)
        c1, c2 = m.Intermediate(g1), m.Intermediate(g2)
        # The reduced heading ODE on tau = t / tf: speed tf v, and the running cost times tf.
        dx1, dx2, dpsi, running = heading_system(lam, tf * v, c0, c1, c2, psi)
        m.Equation(x1.dt() == dx1)
        m.Equation(x2.dt() == dx2)
        m.Equation(psi.dt() == dpsi)
        m.Equation(cost.dt() == tf * running)
        # Shooting: psi(0) and tf must put x(tf) on the goal.  (Hard terminal constraints leave IPOPT a
        # square system it rejects, so the miss is minimized instead and checked against miss_tol.)
        last = np.zeros(len(m.time))
        last[-1] = 1.0
        final = m.Param(value=last)
        m.Minimize(final * ((x1 - problem.xf[0]) ** 2 + (x2 - problem.xf[1]) ** 2))
        m.options.IMODE = 6
        m.options.SOLVER = 3
        m.options.NODES = nodes or o.collocation_nodes
        m.options.MAX_TIME = o.per_guess_time
        m.options.MAX_ITER = o.max_iter
        return {"x1": x1, "x2": x2, "psi": psi, "cost": cost, "tf": tf}

    def _run(self, m, initialize: bool) -> str | None:
        """Solve ``m``; None when IPOPT converged, else why not.  ``initialize``: a sequential
        initialization first.  Gekko starts the derivative variables at 0, so even an exact extremal
        as the guess is ~tf v infeasible and IPOPT's first step leaves it; the initialization
        (COLDSTART = 2: psi0, tf held, the model integrated block by block) makes the guess consistent,
        then the simultaneous solve starts from it (TIME_SHIFT = 0: no shift of the initialized
        values).  If it fails, the solve starts from the profile as given."""
        o, note = self.cfg, ""
        if initialize:
            t_init = time.perf_counter()
            m.options.COLDSTART = 2
            try:
                m.solve(disp=o.disp)
            except Exception as exc:  # noqa: BLE001 - Gekko reports non-convergence by raising
                note = f" (initialization failed: {_gekko_message(exc)[:120]})"
            m.options.COLDSTART = 0
            m.options.TIME_SHIFT = 0
            m.options.MAX_TIME = max(1.0, o.per_guess_time - (time.perf_counter() - t_init))
        try:
            m.solve(disp=o.disp)
        except Exception as exc:  # noqa: BLE001 - Gekko reports non-convergence by raising
            return f"Gekko: {_gekko_message(exc)}{note}"
        if m.options.APPSTATUS != 1:
            return f"Gekko: APPSTATUS = {m.options.APPSTATUS}"
        return None

    def _answer(self, problem: Problem, tau, var: dict):
        """The converged model's path as ``_solve_one``'s result (failed if it misses the goal)."""
        t = tau * var["tf"].value[0]
        x = np.column_stack([list(var["x1"].value), list(var["x2"].value)])
        miss = float(np.hypot(*(x[-1] - problem.xf)))
        if miss > self.cfg.miss_tol:
            return "failed", f"Gekko converged to a path ending {miss:.3g} m from the goal", None, np.inf, None
        h = np.array(list(var["psi"].value), dtype=float)
        traj = Trajectory(t, x, h, static_costates(problem, x, h))
        profile = np.column_stack([x, h, np.array(list(var["cost"].value), dtype=float)])
        return "ok", "converged", traj, float(var["cost"].value[-1]), profile

    def solve(self, problem: Problem) -> SolverOutput:
        t0 = os.times()
        out = self._solve(problem)
        t1 = os.times()  # CPU of this process and of Gekko's apm children
        out.info["cpu_s"] = sum(t1[:4]) - sum(t0[:4])
        return out

    def _solve(self, problem: Problem) -> SolverOutput:
        if (why := self.skip(problem)) is not None:
            return SolverOutput.failed(why)
        o = self.cfg
        best, log = None, []
        # Gekko's work runs in its apm child processes: their CPU counts (as in solve's cpu_s)
        rec = CheckpointRecorder(o.checkpoints, clock=lambda: sum(os.times()[:4]))
        # the fallback guesses are only used if no first guess converges (a generator: computed lazily)
        guesses = self._with_fallback(problem, self._guesses(problem, o.guesses, o.spread),
                                      lambda: best is None)
        for i, (psi0, tf0, prof, init) in enumerate(guesses):
            t0 = time.perf_counter()
            status, msg, traj, cost, profile = self._solve_one(problem, psi0, tf0, prof, initialize=init)
            log.append({"psi0": psi0, "tf0": tf0, "initialized": init, "status": status, "message": msg,
                        "cost": cost, "wall_s": time.perf_counter() - t0})
            if status == "ok" and (best is None or cost < best[0]):
                best = (cost, traj, i, profile)
                rec.add(f"guess {i}", lambda traj=traj: traj)
        info = {"guesses": log, "n_converged": sum(g["status"] == "ok" for g in log)}
        if best is None:
            msgs = sorted({g["message"] for g in log})
            return SolverOutput("failed", f"no guess converged ({len(log)} tried): {'; '.join(msgs)}"[:500],
                                None, len(log), info)
        cost, traj, i, profile = best
        refined = ""
        if self.cfg.refine_nodes and self.cfg.refine_nodes != self.cfg.collocation_nodes:
            t0 = time.perf_counter()
            status, msg, traj_r, cost_r, _ = self._solve_one(problem, float(profile[0, 2]), traj.tf, profile,
                                                             nodes=self.cfg.refine_nodes, trust=0.05)
            # Same extremal, finer discretization: accept only a converged path close in cost.
            same = status == "ok" and abs(cost_r - cost) <= 1e-2 * abs(cost)
            info["refine"] = {"nodes": self.cfg.refine_nodes, "status": status, "message": msg,
                              "cost": cost_r, "accepted": same, "wall_s": time.perf_counter() - t0}
            if same:
                traj, cost = traj_r, cost_r
                refined = f", refined with NODES = {self.cfg.refine_nodes}"
            else:
                refined = f", refinement not accepted ({msg})"
        info["cost"] = cost
        return SolverOutput("ok", f"{info['n_converged']}/{len(log)} guesses converged; cheapest J = {cost:.6g} "
                            f"(guess {i}{refined})", traj, len(log) + ("refine" in info), info,
                            checkpoints=rec.drop_answer(traj))
