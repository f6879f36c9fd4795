"""``pinn-shooting``: the per-pair PINN's co-states as the guess of a co-state shooting.

The PINN of :mod:`mintex.pinn.recipes` (preset ``fast`` or ``smoke``, the solver's preset) is trained
on the pair; its p(0) and tf seed a Levenberg-Marquardt polish of the co-state shooting residual
(:mod:`mintex.baselines._shooting.costate`), on static and time-varying fields alike.  ``guess=line``
starts from the flat-field straight line instead; options ``pinn_<name>`` go to the PINN's config.

    python -m mintex.solve problem.json --solver pinn-shooting [--preset fast|smoke]
        [--option guess=line] [--option max_nfev=100] [--option pinn_width=32]

See docs/shooting.md (``pinn-shooting``).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass

import numpy as np
from mintex.baselines._shooting.costate import CostateSystem
from mintex.baselines._shooting.newton import polish

from mintex import threat
from mintex.evaluate import wall_clearance
from mintex.options import OptionError, build_config, check_choice
from mintex.problem import Problem
from mintex.solvers import Solver, register
from mintex.trajectory import SolverOutput, Trajectory

PREFIX = "pinn_"


@dataclass
class PinnShootingOptions:
    guess: str = "pinn"  # guess of z = (p(0), tf): "pinn" (train the per-pair PINN) or "line" (straight line)
    max_nfev: int = 50  # least_squares (LM) residual evaluations at most
    tol: float = 1e-6  # converged: max |residual| (terminal miss [m], scaled H(tf)) below this
    rtol: float = 1e-10  # integration tolerance of the shooting and of the returned trajectory
    n_out: int = 501  # samples of the returned trajectory
    stay_in_workspace: bool = True  # fail an extremal that leaves the workspace box (where the box constrains)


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
    order = 5  # ranks: see mintex.solvers.Solver
    handles = ("static", "time_varying")
    requires = ("torch", "scipy", "casadi")
    config_class = PinnShootingOptions
    preset_overrides = {"fast": {}, "smoke": {}}  # the PINN's presets (its own options are the same in both)
    option_bounds = {"max_nfev": 1, "n_out": 2}
    seed_option = "pinn_seed"  # the PINN guess's torch seed (mintex.solvers.Solver)
    seed_at_solve = True  # each solve trains its PINN from scratch
    description = "per-pair PINN guess of p(0), tf polished by co-state shooting (least_squares LM)"

    @classmethod
    def seed_key(cls, options):
        """``guess=line`` trains no PINN: nothing random is left to seed."""
        return None if options.get("guess") == "line" else cls.seed_option

    @classmethod
    def check_options(cls, preset, options):
        """The own options (:func:`mintex.options.build_config`); those prefixed ``pinn_`` are checked by the
        PINN's config (:meth:`pinn_config`).  OptionError for an invalid one of either."""
        own = {k: v for k, v in options.items() if not k.startswith(PREFIX)}
        cfg = build_config(cls.config_class, cls.preset_overrides, preset or cls.presets[0], own,
                           bounds=cls.option_bounds, context=f" (PINN options take the prefix {PREFIX})",
                           owner=cls.name)
        check_choice("guess", cfg.guess, ("pinn", "line"))
        for key in ("tol", "rtol"):
            if not getattr(cfg, key) > 0:
                raise OptionError(f"option {key} = {getattr(cfg, key)!r}: must be > 0")
        cls.pinn_config(preset, options)
        return cfg

    @classmethod
    def pinn_config(cls, preset, options):
        """The PINN's config (:func:`mintex.pinn.recipes.make_config`) from the options prefixed ``pinn_``."""
        from mintex.pinn.recipes import make_config

        try:
            return make_config(preset or cls.presets[0],
                               {k[len(PREFIX):]: v for k, v in options.items() if k.startswith(PREFIX)})
        except OptionError as exc:
            raise _prefixed(exc) from None

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        self.pinn_cfg = self.pinn_config(self.preset, self.options)
        self.system = CostateSystem(problem)  # compiles the field's right-hand side once

    def config(self) -> dict:
        return {**super().config(), **{PREFIX + k: v for k, v in asdict(self.pinn_cfg).items()}}

    def reseed(self, seed: int) -> None:
        super().reseed(seed)
        self.pinn_cfg = self.pinn_config(self.preset, self.options)

    def _line_guess(self, problem: Problem):
        c0 = float(threat.value(problem.field, problem.x0[0], problem.x0[1], 0.0))
        unit = (problem.xf - problem.x0) / problem.distance
        return -(problem.lam + c0) / problem.speed * unit, problem.distance / problem.speed

    def _pinn_guess(self, problem: Problem, info: dict):
        """(p(0), tf) of the trained PINN, or None with the reason in info["why"]."""
        from mintex.evaluate import trajectory_cost
        from mintex.pinn.recipes import train

        try:
            res = train(problem, self.preset, self.pinn_cfg)
        except (FloatingPointError, RuntimeError) as exc:
            info["why"] = f"PINN training failed: {exc}"
            return None
        info.update(pinn_train_time_s=float(res.train_time_s), pinn_epochs=int(res.epochs))
        traj = Trajectory(res.t, res.x, res.psi, res.p)
        if traj.check() is None:
            info["pinn_cost"] = float(trajectory_cost(problem, traj))
            info["pinn_terminal_gap"] = float(np.linalg.norm(res.x[-1] - problem.xf))
        return np.asarray(res.p[0], float), float(res.t[-1])

    def solve(self, problem: Problem) -> SolverOutput:
        o = self.cfg
        if math.dist(problem.x0, problem.xf) < 1e-9:
            return SolverOutput.failed("start and goal coincide")
        info: dict = {"guess": o.guess, "pinn_train_time_s": 0.0}
        guess = self._pinn_guess(problem, info) if o.guess == "pinn" else self._line_guess(problem)
        if guess is None:
            return SolverOutput("failed", info.pop("why"), None, 0, info)
        p0, tf0 = guess
        info.update(guess_p0=[float(p0[0]), float(p0[1])], guess_tf=float(tf0))
        if not (np.all(np.isfinite(p0)) and np.isfinite(tf0) and tf0 > 0 and np.linalg.norm(p0) > 0):
            return SolverOutput("failed", f"unusable {o.guess} guess p(0) = {p0}, tf = {tf0}", None, 0, info)
        pol = polish(self.system.endpoint, problem, np.array([p0[0], p0[1], tf0]), o.rtol, o.max_nfev)
        info.update(nfev=pol.nfev, lm_residual=pol.residual)
        if not pol.residual <= o.tol:
            return SolverOutput("failed", f"LM from the {o.guess} guess did not converge: {pol.message}", None,
                                pol.nfev, info)
        traj, cost = self.system.trajectory(problem, pol.z, o.rtol, o.n_out)
        why = traj.check() or (None if traj.t.size == o.n_out else "integration stopped early")
        if why:
            return SolverOutput("failed", f"converged extremal cannot be integrated: {why}", None, pol.nfev, info)
        clearance = wall_clearance(problem.workspace, traj.x)
        info.update(cost=cost, wall_clearance=clearance)
        # In the box, up to 1e-6 m (as shooting-scipy), where the box constrains the problem.
        if o.stay_in_workspace and problem.box_constraint and not clearance >= -1e-6:
            return SolverOutput("failed", f"converged extremal leaves the workspace by {-clearance:.3g} m", None,
                                pol.nfev, info)
        return SolverOutput("ok", f"LM from the {o.guess} guess converged in {pol.nfev} evaluations: "
                                  f"J = {cost:.6g} (residual {pol.residual:.1e})", traj, pol.nfev, info)
