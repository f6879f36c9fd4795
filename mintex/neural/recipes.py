"""The per-pair network recipes by method and preset: configs, option checks, training.

    cfg = make_config("fast", {"width": 32})             # pinn presets: fast | paper | smoke
    res = train(problem, "fast", cfg)                    # -> common.TrainResult
    cfg = make_config("default", {}, method="neural-direct")

``pinn`` (a network trained on the PMP conditions): ``fast`` (:mod:`mintex.neural.pinn.fast`, ours),
``paper`` (:mod:`mintex.neural.pinn.paper`, the seed paper's recipe), ``smoke`` (a few seconds).
``neural-direct`` (a direct method with a neural path, :mod:`mintex.neural.direct`):
``default``, ``smoke``.  Invalid options raise :class:`mintex.run.options.OptionError`.  :func:`keep_best`
(:mod:`mintex.neural.pinn.keep`) picks a training's answer among its checkpoints by the evaluator's replay
(the fast preset's ``keep_best``, applied inside its training).
"""

from __future__ import annotations

from typing import NamedTuple

from mintex.neural import direct
from mintex.neural.direct import DirectConfig, train_direct
from mintex.neural.pinn import fast
from mintex.neural.pinn.common import TrainResult, device_of
from mintex.neural.pinn.fast import FastPinnConfig, train_fast_pinn
from mintex.neural.pinn.keep import TIE, UNTRAINED, keep_best  # noqa: F401  (re-exported)
from mintex.neural.pinn.losses import TERM_NAMES
from mintex.neural.pinn.networks import cpu_threads
from mintex.neural.pinn.paper import PaperConfig, annealed_terms, train_paper
from mintex.problem.spec import Problem
from mintex.run.options import OptionError, build_config, check_choice


class Recipe(NamedTuple):
    config_class: type  # the options dataclass (its defaults)
    overrides: dict  # the preset: overrides of those defaults
    trainer: object  # train(problem, cfg) -> TrainResult


RECIPES = {
    "pinn": {"fast": Recipe(FastPinnConfig, {}, train_fast_pinn), "paper": Recipe(PaperConfig, {}, train_paper),
             "smoke": Recipe(FastPinnConfig, fast.SMOKE, train_fast_pinn)},
    "neural-direct": {"default": Recipe(DirectConfig, {}, train_direct),
                      "smoke": Recipe(DirectConfig, direct.SMOKE, train_direct)},
}

# Smallest allowed value of the size and count options (those a config has).
_AT_LEAST = {"n_points": 2, "n_out": 2, "width": 1, "depth": 1, "state_width": 1, "state_depth": 1,
             "costate_width": 1, "costate_depth": 1, "epochs": 0, "decay_epoch": 0, "path_iters": 0,
             "path_points": 0, "refine_iters": 0, "fit_iters": 0, "adam_epochs": 0, "head_iters": 0,
             "pmp_iters": 0, "threads": 0, "candidate_points": 2, "candidate_iters": 0, "init_iters": 0,
             "anneal_every": 1, "checkpoint_every": 0, "refine_fallbacks": 0, "tf_delay": 0}


def make_config(preset: str, options: dict | None = None, method: str = "pinn"):
    """The preset's config with ``options`` applied; unknown keys, bad types or values out of
    range raise OptionError."""
    recipes = RECIPES[method]
    if preset not in recipes:
        raise OptionError(f"preset {preset!r}: choose from {', '.join(recipes)}")
    recipe = recipes[preset]
    cfg = build_config(recipe.config_class, {preset: recipe.overrides}, preset, options, bounds=_AT_LEAST,
                       context=f" for preset {preset}")
    check_choice("device", cfg.device, ("auto", "cpu", "cuda"))
    if cfg.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise OptionError("option device='cuda': CUDA is not available (use auto or cpu)")
    check_choice("dtype", cfg.dtype, ("float32", "float64"))
    check_choice("derivatives", cfg.derivatives, ("tangent", "autograd") if isinstance(cfg, PaperConfig)
                 else ("tangent", "jvp"))
    if getattr(cfg, "path_points", 0) == 1:
        raise OptionError("option path_points = 1: must be 0 (= n_points) or >= 2")
    if isinstance(cfg, FastPinnConfig):
        check_choice("costate", cfg.costate, ("free", "polar"))
        check_choice("tf", cfg.tf, ("free", "arclength"))
        if not (cfg.detours or cfg.s_detours):
            raise OptionError("options detours, s_detours: give at least one initial guess")
    if isinstance(cfg, PaperConfig):
        check_choice("anneal_ref", cfg.anneal_ref, (*TERM_NAMES[:9], "heaviest"))
        try:
            annealed_terms(cfg.anneal_terms)
        except ValueError:
            raise OptionError(f"option anneal_terms = {cfg.anneal_terms!r}: 'all' or a comma list of L1..L10 "
                              "and ranges such as L1-L9") from None
        if not 0.0 <= cfg.anneal_alpha <= 1.0:
            raise OptionError(f"option anneal_alpha = {cfg.anneal_alpha!r}: must be in [0, 1]")
        check_choice("anneal_mode", cfg.anneal_mode, ("replace", "multiply"))
        check_choice("tf", cfg.tf, ("head", "scalar", "output"))
        for key in ("anneal_cap", "tol", "tf_start", "tf_lr"):
            if not getattr(cfg, key) >= 0.0:
                raise OptionError(f"option {key} = {getattr(cfg, key)!r}: must be >= 0")
        for key in ("p_scale", "huber_delta", "lr_gamma"):
            if not getattr(cfg, key) > 0.0:
                raise OptionError(f"option {key} = {getattr(cfg, key)!r}: must be > 0")
        check_choice("out_scale", cfg.out_scale, ("workspace", "metres"))
        check_choice("in_scale", cfg.in_scale, ("workspace", "metres"))
        check_choice("residual", cfg.residual, ("time", "tau"))
        check_choice("loss", cfg.loss, ("mse", "huber"))
        if not all(e.strip().isdigit() for e in cfg.lr_steps.split(",")) and cfg.lr_steps.strip():
            raise OptionError(f"option lr_steps = {cfg.lr_steps!r}: a comma list of epochs, e.g. 5000,10000")
    return cfg


def train(problem: Problem, preset: str, cfg, method: str = "pinn") -> TrainResult:
    """Train with the preset's recipe (CPU threads set to ``cfg.threads`` for the duration)."""
    trainer = RECIPES[method][preset].trainer
    with cpu_threads(cfg.threads, device_of(cfg)):
        return trainer(problem, cfg)
