"""Conditioned solvers: train once per field (and goal), then answer many queries.

Four solvers share one network (:mod:`mintex.neural.pinn.conditioned_model`) and differ in what it is
trained on (:mod:`mintex.neural.pinn.conditioned_train`): ``nn-x0``, ``nn-pair`` on fast-marching paths
(supervised), ``pinn-x0``, ``pinn-pair`` on the PMP losses (preset ``fast``: after the same
supervised fit).  ``-x0`` is conditioned on the start, for one goal; ``-pair`` on start and goal.
Configs: :class:`ConditionedConfig` (``nn-*``) and :class:`PMPConfig` (``pinn-*``); their presets:
``NN_PRESETS``, ``PINN_PRESETS``.

See docs/conditioned.md.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np

from mintex.neural.pinn.conditioned_model import answer, differing_key, load_checkpoint, save_checkpoint
from mintex.neural.pinn.conditioned_train import train_model
from mintex.problem.spec import Problem
from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run.options import OptionError, check_at_least, check_choice
from mintex.run.solvers import Solver, register

SOLVER_OPTIONS = ("checkpoint",)
QUERY_KEYS = ("n_out", "retime", "clip", "candidates", "candidate_radius", "candidate_n_tau")


@dataclass
class ConditionedConfig:
    """Network, supervised fit to fast-marching paths and answers (every field is an option)."""

    width: int = 64  # hidden units of the path network N_x (3 x 64 adaptive sine suffices here)
    depth: int = 3  # hidden layers of N_x
    warm_epochs: int = 1500  # supervised Adam steps on the teacher paths (forward only, cheap)
    warm_lr: float = 3e-3  # Adam learning rate of the supervised fit (constant)
    warm_batch: int = 256  # teacher paths per supervised step
    warm_goals: int = 64  # -pair: goals with one fast-marching solve each (-x0: 1)
    warm_paths: int = 1024  # traced teacher paths in all
    warm_grid: int = 201  # fast-marching grid points per axis
    min_separation: float = 1.0  # metres: training conditions closer than this are redrawn
    seed: int = 0
    threads: int = 1  # torch CPU threads (0 = torch default); more only contend on small networks
    dtype: str = "float32"  # float64 doubles the training time for no visible gain
    n_out: int = 101  # points per answered trajectory (the evaluator splines them)
    retime: bool = True  # re-time answers by arc length (exact kinematics)
    clip: bool = True  # project answered paths into the workspace box (before re-timing; box-constrained only)
    candidates: int = 16  # > 0: also answer from this many starts on a circle around each start,
    candidate_radius: float = 0.0  # re-anchor them to the start and keep the cheapest (cut loci); metres,
    #                                0 = per solver: 1 (-x0), 3 (-pair) - the measured best of each
    candidate_n_tau: int = 11  # tau points on which the candidates are ranked (the winner gets n_out)

    @property
    def stages(self) -> tuple[str, ...]:
        """Training stages: "fmm" (supervised fit to fast-marching paths) and/or "pmp"."""
        return ("fmm",)

    @property
    def costate_shape(self) -> tuple[int, int] | None:
        """(width, depth) of the co-state correction network N_p; None: analytic co-states only."""
        return None


@dataclass
class PMPConfig(ConditionedConfig):
    """:class:`ConditionedConfig` plus the co-state network and the PMP stage."""

    costate_width: int = 32  # the co-state network only corrects an analytic co-state
    costate_depth: int = 2
    warm_start: str = "fmm"  # "fmm": supervised warm start on fast-marching paths; "line": none
    epochs: int = 1500  # PMP-stage Adam steps (fresh conditions each)
    batch: int = 64  # conditions (starts or pairs) per step
    n_tau: int = 24  # stratified collocation tau per condition
    lr: float = 1e-4  # Adam learning rate, cosine-decayed to lr_final (after the warm start: small steps)
    lr_final: float = 1e-6
    w_cost: float = 1.0  # weight of the normalized trajectory cost
    w_kinematics: float = 10.0  # L3 + L4 (uniform speed along the path)
    w_costate: float = 0.02  # L5 + L6 (co-state dynamics); > 0 needs d2x/dtau2: about 3x per step
    w_hamiltonian: float = 1.0  # L1 + L7
    w_l2: float = 0.0  # L2 (dH/dtau); redundant with L1 and the others, off by default
    w_box: float = 100.0  # squared excursion [m^2] outside the workspace (paths must stay in the box)

    @property
    def stages(self) -> tuple[str, ...]:
        return (("fmm",) if self.warm_start == "fmm" and self.warm_epochs > 0 else ()) + ("pmp",)

    @property
    def costate_shape(self) -> tuple[int, int] | None:
        return (self.costate_width, self.costate_depth)


NN_SMOKE = {"width": 16, "depth": 2, "warm_epochs": 100, "warm_batch": 32, "warm_goals": 4, "warm_paths": 64,
            "warm_grid": 61, "n_out": 51}
PINN_SMOKE = {"width": 16, "depth": 2, "costate_width": 8, "costate_depth": 1, "warm_start": "line", "epochs": 40,
              "batch": 16, "n_tau": 12, "lr": 5e-3, "n_out": 51}
NN_PRESETS = {
    "fast": {},  # 1,500 supervised steps on 1,024 fast-marching paths
    "smoke": NN_SMOKE,
}
PINN_PRESETS = {
    "fast": {},  # fast-marching warm start, then 1,500 PMP steps at lr 1e-4 (w_costate 0.02)
    "line": {"warm_start": "line", "epochs": 2500, "lr": 1e-3, "lr_final": 1e-5},  # PMP stage only
    "smoke": PINN_SMOKE,
}


class _Conditioned(Solver):
    handles = ("static", "time_varying")
    conditioned = True
    seed_option = "seed"  # the training's seed: one training per repeat (mintex.run.solvers.Solver)
    requires = ("torch",)
    kind: ClassVar[str] = "pair"
    config_class = ConditionedConfig
    option_skip = SOLVER_OPTIONS  # handled by the solver (checkpoint file, ...), not fields of the config
    option_bounds = {"width": 1, "depth": 1, "warm_epochs": 1, "warm_batch": 1, "warm_goals": 1, "warm_paths": 1,
                     "warm_grid": 11, "min_separation": 0.0, "n_out": 2, "candidates": 0, "candidate_radius": 0.0,
                     "candidate_n_tau": 3}

    @classmethod
    def validate(cls, cfg) -> None:
        check_choice("dtype", cfg.dtype, ("float32", "float64"))

    @classmethod
    def config_from_dict(cls, stored: dict):
        """A stored (checkpoint) config as this solver's config, checked like options."""
        cfg = cls.config_class(**stored)
        check_at_least(cfg, cls.option_bounds)
        cls.validate(cfg)
        return cfg

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        super().__init__(problem, preset, options)
        self.models: dict = {}  # goal (or None for -pair) -> (model, train_info)
        ckpt = self.options.get("checkpoint")
        if ckpt:
            model, cfg, goal, info = load_checkpoint(ckpt, self.name, self.kind, self.config_from_dict, problem)
            # the checkpoint's own architecture; query-time settings may still be overridden
            overrides = {k: getattr(self.cfg, k) for k in self.options if k in QUERY_KEYS}
            self.cfg = dataclasses.replace(cfg, **overrides)
            self.models[goal] = (model, {**info, "checkpoint": str(ckpt)})
        if self.cfg.candidate_radius <= 0:
            self.cfg = dataclasses.replace(self.cfg, candidate_radius=1.0 if self.kind == "x0" else 3.0)
        if not ckpt:
            self._train(problem.goal if self.kind == "x0" else None)

    def _key(self, goal):
        return None if self.kind == "pair" else tuple(float(g) for g in goal)

    def _train(self, goal):
        key = self._key(goal) if goal is not None else None
        model, info = train_model(self.kind, self.problem, self.cfg, goal=key)
        self.models[key] = (model, info)
        return model, info

    def model_for(self, goal):
        """(model, info, trained_now) for queries to ``goal``."""
        key = self._key(goal)
        if key in self.models:
            return (*self.models[key], False)
        return (*self._train(goal), True)

    def save(self, path, goal=None) -> None:
        """Write the model (-x0: the one for ``goal``, default the build problem's goal) to ``path``."""
        key = None if self.kind == "pair" else self._key(goal if goal is not None else self.problem.goal)
        if key not in self.models:
            raise ValueError(f"no trained {self.name} model for goal {key}")
        model, info = self.models[key]
        save_checkpoint(path, self.name, model, self.cfg, self.problem, key, info)

    def solve_batch(self, starts, goals=None) -> list[Trajectory]:
        """Answer many queries with one forward pass (-x0: one goal for all; default the model's)."""
        starts = np.asarray(starts, float).reshape(-1, 2)
        if goals is None:
            goals = np.broadcast_to(self.problem.xf if self.kind == "pair" or not self.models
                                    else np.asarray(next(iter(self.models)), float), starts.shape)
        goals = np.broadcast_to(np.asarray(goals, float).reshape(-1, 2), starts.shape)
        if self.kind == "x0" and np.ptp(goals, axis=0).max() > 0:
            raise ValueError(f"{self.name} answers one goal per batch; split the queries by goal")
        model, _, _ = self.model_for(goals[0])
        return answer(model, self.problem, starts, goals, self.cfg)

    def solve(self, problem: Problem) -> SolverOutput:
        key = differing_key(self.problem.to_json(), problem.to_json())
        if key is not None:
            return SolverOutput.failed(f"{self.name} was built for another {key}; build it for this problem")
        try:
            model, info, trained_now = self.model_for(problem.goal)
            t0 = time.perf_counter()
            traj = answer(model, problem, problem.x0[None], problem.xf[None], self.cfg)[0]
            query = time.perf_counter() - t0
        except Exception as exc:  # noqa: BLE001 - a solver reports failures, it does not raise
            return SolverOutput.crashed(exc)
        out_info = {"query_time_s": query, "train_time_s": info.get("train_time_s"),
                    "trained_for_this_goal": trained_now}
        if "checkpoint" in info:
            out_info["checkpoint"] = info["checkpoint"]
        msg = "answered from the trained model"
        if trained_now:
            msg = f"trained a new {self.name} model for goal {list(problem.goal)}, then answered"
        return SolverOutput("ok", msg, traj, iterations=info.get("steps", info.get("epochs")), info=out_info)

    def config(self) -> dict:
        return {"preset": self.preset, **asdict(self.cfg),
                **({"checkpoint": self.options["checkpoint"]} if self.options.get("checkpoint") else {})}


class _Supervised(_Conditioned):
    """``nn-*``: the supervised fit to fast-marching paths is the whole training."""

    requires = ("torch", "skfmm")
    config_class = ConditionedConfig
    preset_overrides = NN_PRESETS


class _PhysicsInformed(_Conditioned):
    """``pinn-*``: a PMP stage that trains every parameter (after an optional warm start)."""

    config_class = PMPConfig
    preset_overrides = PINN_PRESETS
    option_bounds = {**_Conditioned.option_bounds, "warm_epochs": 0, "costate_width": 1, "costate_depth": 1,
                     "batch": 1, "n_tau": 2,
                     **dict.fromkeys(("lr_final", "w_cost", "w_kinematics", "w_costate", "w_hamiltonian", "w_l2",
                                      "w_box"), 0.0)}

    @classmethod
    def validate(cls, cfg) -> None:
        super().validate(cfg)
        check_choice("warm_start", cfg.warm_start, ("fmm", "line"))
        if cfg.epochs < 1:  # without the PMP stage it would be an nn-* model under a pinn-* name
            raise OptionError(f"option epochs = {cfg.epochs!r}: must be >= 1 ({cls.name} is trained on the "
                              f"PMP conditions; nn-{cls.kind} is the fast-marching fit alone)")
        if cfg.lr <= 0:
            raise OptionError(f"option lr = {cfg.lr!r}: must be > 0")


@register
class NnX0(_Supervised):
    name = "nn-x0"
    order, plot_rank = 9, 4  # ranks: see mintex.run.solvers.Solver
    kind = "x0"
    description = ("network conditioned on the start (one field and goal), trained on fast-marching paths "
                   "(supervised), not on the PMP conditions")


@register
class NnPair(_Supervised):
    name = "nn-pair"
    order, plot_rank = 10, 3  # ranks: see mintex.run.solvers.Solver
    kind = "pair"
    description = ("network conditioned on start and goal (one field), trained on fast-marching paths "
                   "(supervised), not on the PMP conditions")


@register
class PinnX0(_PhysicsInformed):
    name = "pinn-x0"
    order, plot_rank = 7, 1  # ranks: see mintex.run.solvers.Solver
    pontryagin, box_kinds = True, ()
    kind = "x0"
    description = ("PINN conditioned on the start (one field and goal): fast-marching warm start (preset fast; "
                   "none in line), then every parameter trained on the PMP losses L1, L3-L7 and the path cost J "
                   "(the role of the paper's L10)")


@register
class PinnPair(_PhysicsInformed):
    name = "pinn-pair"
    order, plot_rank = 8, 0  # ranks: see mintex.run.solvers.Solver
    pontryagin, box_kinds = True, ()
    kind = "pair"
    description = ("PINN conditioned on start and goal (one field): fast-marching warm start (preset fast; "
                   "none in line), then every parameter trained on the PMP losses L1, L3-L7 and the path cost J "
                   "(the role of the paper's L10)")


SOLVERS = {cls.name: cls for cls in (NnX0, NnPair, PinnX0, PinnPair)}
