"""``pinn-shooting``: the per-pair PINN's answers polished into extremals, never worse than the PINN.

The PINN of :mod:`mintex.neural.recipes` (preset ``fast`` or ``smoke``, the solver's preset) is trained
on the pair.  Its answer (its cheapest feasible checkpoint, :mod:`mintex.neural.pinn.keep`, as ``pinn``
returns it) and, with ``polish_from=checkpoints`` (default), every other checkpoint of its PMP
training are polished on the PMP system, and the cheapest feasible extremal is kept:

- ``polish=bvp`` (default): its whole trajectory (x, p, tf) seeds a collocation solve of the boundary
  value problem (:mod:`mintex.methods.shooting.bvp`, ``scipy.integrate.solve_bvp``);
- ``polish=lm``: its p(0) and tf seed a Levenberg-Marquardt polish of the co-state single-shooting
  residual (:mod:`mintex.methods.shooting.costate`), the authors' follow-up.

Where the box constrains, ``wall_arcs=true`` (default) also turns the guesses' stretches along a wall into
wall-riding extremals (tangential junctions): on static fields by the 2 x 2 arc problems with exact wall
costs (:mod:`mintex.methods.shooting.wall_seeded`), on time-varying ones by the multi-phase boundary value
problem with the junction times as unknowns (:mod:`mintex.methods.shooting.wall_bvp`), seeded by the guesses
and by their polished extremals that leave the box; an interior polish cannot ride a wall.
When every polish fails, is
infeasible (the evaluator's replay) or leaves the box where the box constrains, or the best costs more,
the PINN's own answer is returned and the message and ``info["answer"]`` say so (``fallback=false``: a
failure row instead, to measure the polish alone).  ``guess=line`` starts from the flat-field straight
line instead (no PINN, no fallback); options ``pinn_<name>`` go to the PINN's config.

    python -m mintex.solve problem.json --solver pinn-shooting [--preset fast|smoke]
        [--option polish=lm] [--option polish_from=answer] [--option wall_arcs=false] [--option guess=line]
        [--option pinn_width=32]

See docs/shooting.md (``pinn-shooting``).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass

import numpy as np

from mintex.methods.shooting.bvp import polish_bvp
from mintex.methods.shooting.costate import CostateSystem
from mintex.methods.shooting.newton import polish
from mintex.methods.shooting.ode import HeadingODE
from mintex.methods.shooting.wall_bvp import ChainOptions, wall_chains
from mintex.methods.shooting.wall_seeded import WallOptions, wall_polish
from mintex.neural.pinn.keep import trained
from mintex.physics.evaluate import box_tolerance, replay_check, wall_clearance
from mintex.physics.pmp import analytic_costate
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run.options import OptionError, build_config, check_choice
from mintex.run.solvers import Solver, register

PREFIX = "pinn_"
TIE = 1e-7  # relative: a later guess's extremal replaces an earlier one only when cheaper by more (polishes of
#   one extremal from different guesses agree to about 1e-9 in cost: paper-static pair 10, 2026-12-24)


@dataclass
class PinnShootingOptions:
    guess: str = "pinn"  # "pinn" (train the per-pair PINN) or "line" (the straight line, flat-field co-states)
    polish: str = "bvp"  # "bvp": collocation of the whole guess (solve_bvp); "lm": single shooting from p(0), tf
    polish_from: str = "checkpoints"  # "checkpoints": the PINN's answer and its other PMP-trained checkpoints
    #   (the cheapest feasible extremal); "answer": its answer alone.  Measured on the paper-static pairs: the
    #   refinement can wreck a candidate whose checkpoints still polish into the best extremal (docs/shooting.md)
    fallback: bool = True  # return the PINN's answer when the polish fails, is infeasible or costs more
    bvp_nodes: int = 101  # bvp: initial mesh nodes (the guess sampled evenly in t / tf)
    bvp_tol: float = 1e-6  # bvp: solve_bvp's tol and bc_tol
    bvp_max_nodes: int = 20000  # bvp: mesh nodes at most
    max_nfev: int = 50  # lm: least_squares residual evaluations at most
    tol: float = 1e-6  # lm: converged when max |residual| (terminal miss [m], scaled H(tf)) is below this
    rtol: float = 1e-10  # integration tolerance of the shooting and of the returned trajectory
    n_out: int = 501  # samples of the returned trajectory
    stay_in_workspace: bool = True  # fail an extremal that leaves the workspace box (where the box constrains)
    wall_arcs: bool = True  # box-constrained: also solve the wall-riding extremals that the guesses' wall
    #   stretches seed (static: mintex.methods.shooting.wall_seeded, time-varying: .wall_bvp); the cheapest wins
    wall_chains: int = 16  # time-varying: most distinct wall chains solved per pair


def _prefixed(exc: OptionError) -> OptionError:
    """The PINN config's message with the options named as the user wrote them (pinn_width)."""
    msg = str(exc)
    m = re.match(r"(options? '?)(\w+(?:, \w+)*)", msg)
    if m is None:
        return OptionError(msg)
    names = ", ".join(PREFIX + n.strip() for n in m.group(2).split(","))
    return OptionError(m.group(1) + names + msg[m.end():])


@register
class PinnShooting(Solver):
    name = "pinn-shooting"
    order = 5  # ranks: see mintex.run.solvers.Solver
    handles = ("static", "time_varying")
    pontryagin, box_kinds = True, ("static", "time_varying")  # wall arcs: 2 x 2 arc problems, multi-phase BVP
    requires = ("torch", "scipy", "casadi")
    config_class = PinnShootingOptions
    preset_overrides = {"fast": {}, "smoke": {}}  # the PINN's presets (its own options are the same in both)
    option_bounds = {"max_nfev": 1, "n_out": 2, "bvp_nodes": 3, "bvp_max_nodes": 3, "wall_chains": 1}
    seed_option = "pinn_seed"  # the PINN guess's torch seed (mintex.run.solvers.Solver)
    seed_at_solve = True  # each solve trains its PINN from scratch
    description = ("per-pair PINN's answer and checkpoints polished on the PMP system (solve_bvp from each whole "
                   "trajectory, or LM shooting from its p(0); in a constraining box also wall-riding "
                   "arcs seeded by them: 2 x 2 arc problems on static fields, a multi-phase BVP on time-varying "
                   "ones); the PINN's answer when no polish is cheaper")

    @classmethod
    def seed_key(cls, options):
        """``guess=line`` trains no PINN: nothing random is left to seed."""
        return None if options.get("guess") == "line" else cls.seed_option

    @classmethod
    def check_options(cls, preset, options):
        """The own options (:func:`mintex.run.options.build_config`); those prefixed ``pinn_`` are checked by the
        PINN's config (:meth:`pinn_config`).  OptionError for an invalid one of either."""
        own = {k: v for k, v in options.items() if not k.startswith(PREFIX)}
        cfg = build_config(cls.config_class, cls.preset_overrides, preset or cls.presets[0], own,
                           bounds=cls.option_bounds, context=f" (PINN options take the prefix {PREFIX})",
                           owner=cls.name)
        check_choice("guess", cfg.guess, ("pinn", "line"))
        check_choice("polish", cfg.polish, ("bvp", "lm"))
        check_choice("polish_from", cfg.polish_from, ("checkpoints", "answer"))
        for key in ("tol", "rtol", "bvp_tol"):
            if not getattr(cfg, key) > 0:
                raise OptionError(f"option {key} = {getattr(cfg, key)!r}: must be > 0")
        cls.pinn_config(preset, options)
        return cfg

    @classmethod
    def pinn_config(cls, preset, options):
        """The PINN's config (:func:`mintex.neural.recipes.make_config`) from the options prefixed ``pinn_``."""
        from mintex.neural.recipes import make_config

        try:
            return make_config(preset or cls.presets[0],
                               {k[len(PREFIX):]: v for k, v in options.items() if k.startswith(PREFIX)})
        except OptionError as exc:
            raise _prefixed(exc) from None

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        self.pinn_cfg = self.pinn_config(self.preset, self.options)
        self.system = CostateSystem(problem)  # compiles the field's right-hand side once
        self._heading = None  # the static heading ODE of the wall arcs, compiled on first need
        if self._walls(problem):
            self._heading = HeadingODE(problem)

    def config(self) -> dict:
        return {**super().config(), **{PREFIX + k: v for k, v in asdict(self.pinn_cfg).items()}}

    def reseed(self, seed: int) -> None:
        super().reseed(seed)
        self.pinn_cfg = self.pinn_config(self.preset, self.options)

    def _walls(self, problem: Problem) -> bool:
        """Are wall-riding extremals sought on this pair (``wall_arcs``, the box constrains)?"""
        return self.cfg.wall_arcs and self.cfg.stay_in_workspace and problem.box_constraint

    def _wall_extremals(self, problem: Problem, guesses, info: dict, leaving=()):
        """[(label, trajectory, credited cost)] of the feasible wall-riding extremals the guesses (and, on
        time-varying fields, the polished extremals ``leaving`` the box) seed, and the Newton steps taken; the
        search's counts go into ``info``."""
        if problem.field.time_varying:
            o = self.cfg
            seeds = [(label, g, False) for label, g in guesses] + [(f"{label} polished", g, False)
                                                                   for label, g in leaving]
            found, n = wall_chains(problem, seeds, ChainOptions(max_chains=o.wall_chains, n_out=o.n_out))
            info.update(wall_seeds=n, wall_chains=len(found))
            return [(f"wall arcs {k + 1}", f.trajectory, f.cost) for k, f in enumerate(found[:3])], 0
        if self._heading is None:
            self._heading = HeadingODE(problem)
        o = self.cfg
        found, steps, n_seeds = wall_polish(self._heading.at(problem), [g for _, g in guesses],
                                            WallOptions(rtol=o.rtol, n_out=o.n_out))
        info.update(wall_seeds=n_seeds, wall_chains=len(found), wall_newton_steps=steps)
        out = []
        for k, (_, traj) in enumerate(found):
            ev = replay_check(problem, traj)
            if ev.feasible:
                out.append((f"wall arcs {k + 1}", traj, ev.credited_cost))
        return out, steps

    def _line(self, problem: Problem) -> Trajectory:
        """The straight line at speed v with its flat-field co-states p = -(lam + c)/v u (H = 0 along it)."""
        tf = problem.distance / problem.speed
        t = np.linspace(0.0, tf, 101)
        x = problem.x0 + np.outer(t / tf, problem.xf - problem.x0)
        psi = np.full(t.size, math.atan2(*(problem.xf - problem.x0)[::-1]))
        c = threat.value(problem.field, x[:, 0], x[:, 1], t)
        return Trajectory(t, x, psi, np.column_stack(analytic_costate(problem.lam, problem.speed, c, psi)))

    def _pinn(self, problem: Problem, info: dict):
        """(the PINN's answer as ``pinn`` returns it, its checkpoints), or (None, reason)."""
        from mintex.neural.recipes import train

        try:
            res = train(problem, self.preset, self.pinn_cfg)
        except (FloatingPointError, RuntimeError, ValueError) as exc:
            return None, f"PINN training failed: {exc}"
        info.update(pinn_train_time_s=float(res.train_time_s), pinn_epochs=int(res.epochs))
        traj = Trajectory(res.t, res.x, res.psi, res.p)
        why = traj.check()
        if why:
            return None, f"the PINN's trajectory is unusable: {why}"
        if "kept" in res.info:  # keep_best chose the answer in training (mintex.neural.pinn.fast)
            info["pinn_kept"] = res.info["kept"]
        info["pinn_terminal_gap"] = float(np.linalg.norm(traj.x[-1] - problem.xf))
        return traj, res.checkpoints

    def _polish(self, problem: Problem, guess: Trajectory, info: dict):
        """(the polished extremal or None, why not, iterations); the polish's record goes into ``info``."""
        o = self.cfg
        if o.polish == "bvp":
            r = polish_bvp(problem, guess, nodes=o.bvp_nodes, tol=o.bvp_tol, max_nodes=o.bvp_max_nodes,
                           n_out=o.n_out)
            info.update(bvp_nodes=r.nodes, bvp_iterations=r.iterations, bvp_max_residual=r.max_residual)
            return r.trajectory, ("" if r.ok else f"solve_bvp did not converge: {r.message}"), r.iterations
        p0, tf0 = np.asarray(guess.p[0], float), float(guess.tf)
        info.update(guess_p0=[float(p0[0]), float(p0[1])], guess_tf=tf0)
        if not (np.all(np.isfinite(p0)) and np.isfinite(tf0) and tf0 > 0 and np.linalg.norm(p0) > 0):
            return None, f"unusable guess p(0) = {p0}, tf = {tf0}", 0
        pol = polish(self.system.endpoint, problem, np.array([p0[0], p0[1], tf0]), o.rtol, o.max_nfev)
        info.update(nfev=pol.nfev, lm_residual=pol.residual)
        if not pol.residual <= o.tol:
            return None, f"LM did not converge: {pol.message}", pol.nfev
        traj, _ = self.system.trajectory(problem, pol.z, o.rtol, o.n_out)
        why = traj.check() or (None if traj.t.size == o.n_out else "integration stopped early")
        if why:
            return None, f"the converged extremal cannot be integrated: {why}", pol.nfev
        return traj, "", pol.nfev

    def _guesses(self, guess: Trajectory, checkpoints, info: dict) -> list:
        """(label, trajectory) pairs to polish: the PINN's answer first, then (``polish_from=checkpoints``) its
        other checkpoints trained by the PMP loss (:func:`mintex.neural.pinn.keep.trained`), latest first."""
        out = [(info.get("pinn_kept", "answer"), guess)]
        if self.cfg.polish_from == "checkpoints":
            out += [(c.label, c.trajectory) for c in reversed(trained(checkpoints))
                    if c.label != out[0][0] and c.trajectory.p is not None]
        return out

    def _polish_one(self, problem: Problem, guess: Trajectory):
        """One guess polished, kept in the box where the box constrains, replayed by the evaluator:
        (the extremal or None, why not, iterations, its credited cost, its record)."""
        o = self.cfg
        rec: dict = {}
        traj, why, iters = self._polish(problem, guess, rec)
        if traj is not None:
            clearance = wall_clearance(problem.workspace, traj.x)
            rec["wall_clearance"] = clearance
            # In the box, up to the evaluator's box_tolerance (as shooting-scipy), where the box constrains.
            tol = box_tolerance(problem.workspace)
            if o.stay_in_workspace and problem.box_constraint and not clearance >= -tol:
                rec["leaving"] = traj  # a seed of the wall chains (solve pops it)
                traj, why = None, f"the extremal leaves the workspace by {-clearance:.3g} m"
        cost = float("nan")
        if traj is not None:
            ev = replay_check(problem, traj)
            cost = rec["polished_cost"] = ev.credited_cost
            if not ev.feasible:
                traj, why = None, f"the extremal's replay is infeasible (miss {ev.terminal_miss:.3g} m)"
        return traj, why, iters, cost, rec

    def solve(self, problem: Problem) -> SolverOutput:
        o = self.cfg
        if math.dist(problem.x0, problem.xf) < 1e-9:
            return SolverOutput.failed("start and goal coincide")
        info: dict = {"guess": o.guess, "polish": o.polish, "pinn_train_time_s": 0.0}
        checkpoints: list = []
        if o.guess == "pinn":
            guess, checkpoints = self._pinn(problem, info)
            if guess is None:
                return SolverOutput("failed", checkpoints, None, 0, info)
            guesses = self._guesses(guess, checkpoints, info)
        else:
            guess = self._line(problem)
            guesses = [("line", guess)]
        best, first, iters, tried, leaving = None, None, 0, [], []
        for label, g in guesses:  # the cheapest feasible extremal; within TIE the earlier guess (the answer first)
            traj, why, n, cost, rec = self._polish_one(problem, g)
            if "leaving" in rec:
                leaving.append((label, rec.pop("leaving")))
            iters += n
            tried.append([label, why or "converged", cost if traj is not None else None])
            first = first or (why, rec)
            if traj is not None and (best is None or cost < best[0] * (1.0 - TIE)):
                best = (cost, label, traj, rec)
        if self._walls(problem):  # after the interior polishes: a wall-riding extremal must be cheaper
            walls, n = self._wall_extremals(problem, guesses, info, leaving)
            iters += n
            info["wall_candidates"] = len(walls)
            for label, traj, cost in walls:
                tried.append([label, "converged", cost])
                if best is None or cost < best[0] * (1.0 - TIE):
                    best = (cost, label, traj, {"wall_clearance": wall_clearance(problem.workspace, traj.x)})
        info["polishes"] = tried  # [label, outcome, credited cost of a feasible extremal] per guess
        if problem.box_constraint and not self._walls(problem):
            info["wall_search"] = False  # turned off by the options
        info.update(best[3] if best else first[1])
        what = f"{o.polish} from the {o.guess} guess"
        traj, why = (best[2], "") if best else (None, first[0])
        if best is None and len(guesses) > 1:
            why += f"; nor from its {len(guesses) - 1} other checkpoints"
        if best is None and info.get("wall_seeds"):
            why += f"; nor a wall-riding extremal from {info['wall_seeds']} wall seeds"
        if o.guess == "pinn" and o.fallback:
            own = replay_check(problem, guess)
            info["pinn_cost"], info["pinn_feasible"] = own.credited_cost, own.feasible
            # the PINN's own answer wins only where it may set a best (with the box: its samples in it)
            if traj is not None and own.feasible and own.best_eligible and not best[0] <= own.credited_cost:
                traj, why = None, f"the extremal costs more (J = {best[0]:.6g}) than the PINN's answer"
            if traj is None:
                info["answer"] = "pinn"
                return SolverOutput("ok", f"the PINN's answer ({what}: {why})", guess, iters, info, checkpoints)
        if traj is None:
            return SolverOutput("failed", f"{what}: {why}", None, iters, info, checkpoints)
        info["answer"], info["polished_from"] = "polished", best[1]
        info["boundary_arc"] = best[1].startswith("wall arcs")
        src = "" if best[1] == guesses[0][0] else (
            ", rides the wall: seeded by the guesses' wall stretches" if info["boundary_arc"] else
            f", from the PINN's checkpoint '{best[1]}'")
        feasible = sum(t[2] is not None for t in tried)
        of = f"; {feasible} of {len(tried)} polishes feasible" if len(tried) > 1 else ""
        return SolverOutput("ok", f"{what} converged ({iters} iterations{src}): J = {best[0]:.6g}{of}", traj,
                            iters, info, checkpoints)
