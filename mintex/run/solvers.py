"""The solver contract and registry.

A solver is a class deriving :class:`Solver` (whose docstring has a skeleton), decorated with
:func:`register`, in its own module; :func:`discover` imports the solver modules, :func:`get`,
:func:`entries` and :func:`available` look solvers up (one whose dependency is missing is listed as
unavailable, with the reason).  Builds and solves see the problem in units close to the paper's
(:func:`mintex.physics.scaling.nondimensional`) and the answer is mapped back to the caller's units;
runners call :meth:`Solver.run`.

See docs/benchmark.md (The solver contract).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import pkgutil
import time
from dataclasses import asdict, dataclass, replace
from functools import wraps
from typing import ClassVar

from mintex.physics.scaling import nondimensional
from mintex.problem.spec import Problem
from mintex.problem.trajectory import SolverOutput
from mintex.run.options import build_config

# The neural and physics-informed solvers (mintex.neural); the classical ones are discovered in baselines/.
BUILTIN_MODULES = ("mintex.neural.per_pair", "mintex.neural.conditioned", "mintex.neural.ponn",
                   "mintex.neural.pinn_shooting")


class Solver:
    """Base class of every solver.

    A solver lives in its own module, declares its metadata as class attributes and imports its heavy
    dependencies lazily (inside methods), so that the registry can list it as *unavailable, with the
    reason* when a dependency is missing instead of breaking the listing::

        @dataclass
        class MyConfig:
            N: int = 100                     # every option, its default and why

        @register
        class MySolver(Solver):
            name = "my-solver"
            handles = ("static",)            # field kinds it can solve
            requires = ("casadi",)           # importable modules it needs
            description = "one line"
            config_class = MyConfig          # options: mintex.run.options.build_config, checked before any solve
            preset_overrides = {"default": {}, "fast": {"N": 30}}   # presets: overrides of the defaults
            option_bounds = {"N": 2}         # smallest allowed values

            def __init__(self, problem, preset=None, options=None):
                super().__init__(problem, preset, options)   # sets self.cfg; one-time build per field here
            def solve(self, problem) -> SolverOutput: ...   # one endpoint pair

    The construction is the one-time build (timed as ``build_time_s``); ``solve`` is the timed solve of
    one endpoint pair of the same field.  Both see the problem in the paper's units
    (:func:`mintex.physics.scaling.nondimensional`: the exact ratios to the paper's scales, 1 on its problems) and
    the answer is mapped back to the caller's units, however the solver is called; conditioned networks,
    and any solver with ``nondimensional = False`` (``shooting-gekko``), see the problem as given.
    Solvers never score themselves (:mod:`mintex.physics.evaluate` does); runners call :meth:`run`."""

    name: ClassVar[str] = ""
    handles: ClassVar[tuple[str, ...]] = ("static", "time_varying")
    requires: ClassVar[tuple[str, ...]] = ()
    presets: ClassVar[tuple[str, ...]] = ("default",)
    description: ClassVar[str] = ""
    needs_checkpoint: ClassVar[bool] = False
    # Metadata the runner and the report read (never lists of solver names):
    order: ClassVar[int] = 100  # position in --list and in the default solver list (then by name)
    paper_baseline_rank: ClassVar[int | None] = None  # delta_paper's "analytic" cost: lowest present wins
    conditioned: ClassVar[bool] = False  # trained once, answers many pairs (the report's break-even)
    plot_rank: ClassVar[int] = 100  # whose paths the multi-path figure (paper Fig. 3) shows: lowest first
    # Stochastic solvers name the option that takes their random seed (mintex.compare --repeats derives
    # one per repeat); None: deterministic, run once whatever --repeats asks.
    seed_option: ClassVar[str | None] = None
    # The seed only matters to solve (nothing random is built): a repeat's seed goes with each solve to one
    # build (:meth:`reseed`) instead of a build per seed.
    seed_at_solve: ClassVar[bool] = False
    # Build and solve on mintex.physics.scaling.nondimensional(problem), answers mapped back (module docstring).
    # Conditioned networks never do: a model is trained on, and a checkpoint must match, the problem as given.
    nondimensional: ClassVar[bool] = True
    # The box-constrained problem: the field kinds on which the solver solves it, wall-riding paths included
    # (None: every kind it handles; a direct method takes the box as bounds). An indirect (Pontryagin) method
    # sets ``pontryagin``: with the box on, :meth:`run` then says in its answer's message and ``info``
    # whether the path reaches a wall and, on a kind outside ``box_kinds``, that a wall-riding path may be
    # cheaper (its extremals are the unconstrained problem's, kept where they stay in the box).
    box_kinds: ClassVar[tuple[str, ...] | None] = None
    pontryagin: ClassVar[bool] = False

    # The options contract (mintex.run.options.build_config): a dataclass of the options and their defaults, the
    # presets as overrides of those defaults (``presets`` is then their names, in order), the smallest allowed
    # values, and option keys the solver handles itself. None: the solver takes options untyped (its build
    # checks them).
    config_class: ClassVar[type | None] = None
    preset_overrides: ClassVar[dict[str, dict]] = {}
    option_bounds: ClassVar[dict] = {}
    option_skip: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs):
        """Route the subclass's own ``__init__`` and ``solve`` through the non-dimensional copy; a class that
        writes its own ``preset_overrides`` gets its own copy of them and ``presets`` from their names."""
        super().__init_subclass__(**kwargs)
        if "preset_overrides" in cls.__dict__:
            cls.preset_overrides = {k: dict(v) for k, v in cls.preset_overrides.items()}
            cls.presets = tuple(cls.preset_overrides)
        if "__init__" in cls.__dict__:
            cls.__init__ = _built_nondimensional(cls.__dict__["__init__"])
        if "solve" in cls.__dict__:
            cls.solve = _solved_nondimensional(cls.__dict__["solve"])

    @property
    def scales_units(self) -> bool:
        """Whether this solver works on the non-dimensional copy of its problems."""
        return self.nondimensional and not self.conditioned

    def __init__(self, problem: Problem, preset: str | None = None, options: dict | None = None):
        self.problem = nondimensional(problem)[0] if self.scales_units else problem
        self.preset = preset or self.presets[0]
        if self.preset not in self.presets:
            raise ValueError(f"--preset {self.preset!r}: {self.name} has presets {', '.join(self.presets)}")
        self.options = dict(options or {})
        self.cfg = self.check_options(self.preset, self.options)

    @classmethod
    def check_options(cls, preset: str | None, options: dict):
        """The resolved config (``self.cfg``), or :class:`mintex.run.options.OptionError` for an invalid
        option, without building (the runner calls it for every solver before the first solve).
        With a ``config_class``: :func:`mintex.run.options.build_config` from the class's presets, bounds and
        skipped keys, then :meth:`validate`; without one, None (anything is accepted here)."""
        if cls.config_class is None:
            return None
        cfg = build_config(cls.config_class, cls.preset_overrides or dict.fromkeys(cls.presets, {}),
                           preset or cls.presets[0], options, bounds=cls.option_bounds, skip=cls.option_skip,
                           context=f" for {cls.name}", owner=cls.name)
        cls.validate(cfg)
        return cfg

    @classmethod
    def validate(cls, cfg) -> None:
        """OptionError for a value of ``cfg`` that ``option_bounds`` cannot express (a choice, a relation)."""

    @classmethod
    def seed_key(cls, options: dict) -> str | None:
        """The option that takes this configuration's random seed, None when nothing is random in it
        (``seed_option`` by default; a solver whose options can remove all randomness overrides this)."""
        return cls.seed_option

    def reseed(self, seed: int) -> None:
        """Solve from now on with ``seed`` as ``seed_option`` (a ``seed_at_solve`` solver; the config is
        resolved again, so it is as if built with that seed)."""
        self.options = {**self.options, self.seed_option: seed}
        self.cfg = self.check_options(self.preset, self.options)

    @classmethod
    def skip(cls, problem: Problem) -> str | None:
        """Why this solver cannot solve ``problem`` (None if it can)."""
        if problem.field.kind not in cls.handles:
            return f"{cls.name} handles {' and '.join(cls.handles)} fields only, not {problem.field.kind}"
        return None

    def solve(self, problem: Problem) -> SolverOutput:  # pragma: no cover - interface
        raise NotImplementedError

    def run(self, problem: Problem) -> SolverOutput:
        """``solve`` with the contract enforced, as every runner calls it: an exception becomes a
        ``failed`` output, and ``info["cpu_s"]`` records this process's CPU seconds for the solve
        (load-independent; a solver whose work runs in child processes may set its own)."""
        cpu = time.process_time()
        try:
            out = self.solve(problem)
        except Exception as exc:  # noqa: BLE001 - a raising solver is a failed row, never a crash
            out = SolverOutput.crashed(exc)
        out.info.setdefault("cpu_s", time.process_time() - cpu)
        return self.wall_label(problem, out) if self.pontryagin and problem.box_constraint else out

    @classmethod
    def solves_box(cls, kind: str) -> bool:
        """Whether this solver solves the box-constrained problem on ``kind`` fields (walls included)."""
        return kind in (cls.handles if cls.box_kinds is None else cls.box_kinds)

    def wall_label(self, problem: Problem, out: SolverOutput) -> SolverOutput:
        """A Pontryagin answer on the box-constrained problem, labelled: ``info["wall_contact"]`` (the path
        comes within the miss tolerance of a wall), ``info["wall_search"]`` (this solver seeks wall-riding
        paths on this field kind) and the message saying both; where the search ran (``info["wall_candidates"]``:
        the feasible wall-riding candidates it found) and the answer is not one (``info["boundary_arc"]``
        false), the message says that no candidate was found or that none was cheaper."""
        from mintex.physics.evaluate import miss_tolerance, wall_clearance

        if out.status != "ok" or out.trajectory is None:
            return out
        clear = wall_clearance(problem.workspace, out.trajectory.x)
        contact = bool(clear <= miss_tolerance(problem.workspace))
        # a solver whose options turned its wall search off says so with info["wall_search"] = False
        search = self.solves_box(problem.field.kind) and out.info.get("wall_search", True) is not False
        note = "reaches a wall of the box" if contact else f"interior: {clear:.3g} m from the nearest wall"
        if not search:
            note += (f"; no wall-riding search on {problem.field.kind} fields, so the box's optimum may be "
                     "cheaper")
        elif "wall_candidates" in out.info and not out.info.get("boundary_arc"):
            n = int(out.info["wall_candidates"])
            note += "; no wall-riding candidate found" if n == 0 else \
                f"; {n} wall-riding candidate{'s' if n > 1 else ''} found, none cheaper"
        return replace(out, message=f"{out.message}; {note}" if out.message else note,
                       info={**out.info, "wall_contact": contact, "wall_search": search})

    def config(self) -> dict:
        """The fully resolved configuration (stored next to results): the preset and ``self.cfg``'s fields,
        or the options as given when the solver has no ``config_class``."""
        if self.cfg is None:
            return {"preset": self.preset, **self.options}
        return {"preset": self.preset, **asdict(self.cfg)}  # stored through mintex.run.rows.clean

    def versions(self) -> dict:
        out = {}
        for mod in self.requires:
            try:
                out[mod] = getattr(importlib.import_module(mod), "__version__", None)
            except ImportError:
                out[mod] = None
        return out


def _built_nondimensional(init):
    """``__init__`` on the non-dimensional copy (idempotent: a copy's factors are exactly 1, so the
    ``super().__init__`` chain and nested solvers pass it on unchanged)."""
    @wraps(init)
    def build(self, problem, *args, **kwargs):
        init(self, nondimensional(problem)[0] if self.scales_units else problem, *args, **kwargs)

    return build


def _solved_nondimensional(solve):
    """``solve`` on the non-dimensional copy, its answer in the caller's units."""
    @wraps(solve)
    def solve_scaled(self, problem):
        if not self.scales_units:
            return solve(self, problem)
        copy, scale = nondimensional(problem)
        return scale.to_physical(solve(self, copy))

    return solve_scaled


@dataclass
class SolverEntry:
    name: str
    cls: type[Solver] | None
    module: str
    available: bool
    reason: str = ""

    @property
    def handles(self) -> tuple[str, ...]:
        return self.cls.handles if self.cls else ()


_REGISTRY: dict[str, SolverEntry] = {}
_BROKEN: dict[str, SolverEntry] = {}
_DISCOVERED = False


def register(cls: type[Solver]) -> type[Solver]:
    """Class decorator: add a solver to the registry, checking its requirements."""
    if not cls.name:
        raise ValueError(f"{cls.__qualname__} has no name")
    missing = [m for m in cls.requires if importlib.util.find_spec(m) is None]
    reason = f"missing dependency: {', '.join(missing)}" if missing else ""
    _REGISTRY[cls.name] = SolverEntry(cls.name, cls, cls.__module__, not missing, reason)
    return cls


def _modules() -> list[str]:
    mods = []
    try:
        import baselines

        mods += [f"baselines.{m.name}" for m in pkgutil.iter_modules(baselines.__path__)
                 if not m.name.startswith("_")]
    except ImportError:
        pass
    mods += list(BUILTIN_MODULES)
    try:
        from importlib.metadata import entry_points

        mods += [ep.value.split(":")[0] for ep in entry_points(group="mintex.solvers")]
    except Exception:  # pragma: no cover - broken metadata never breaks the listing
        pass
    mods += [m.strip() for m in os.environ.get("MINTEX_SOLVERS", "").split(",") if m.strip()]
    return mods


def discover() -> dict[str, SolverEntry]:
    """Import every solver module once; a module that fails to import is listed
    as unavailable with the error instead of raising."""
    global _DISCOVERED
    if not _DISCOVERED:
        _DISCOVERED = True
        for mod in _modules():
            try:
                importlib.import_module(mod)
            except Exception as exc:  # noqa: BLE001 - any import failure is reported, not raised
                _BROKEN[mod] = SolverEntry(mod, None, mod, False, f"import failed: {exc!r}"[:300])
    return dict(_REGISTRY)


def entries(include_broken: bool = False) -> list[SolverEntry]:
    reg = discover()
    out = sorted(reg.values(), key=lambda e: (e.cls.order, e.name))
    return out + (list(_BROKEN.values()) if include_broken else [])


def available() -> list[str]:
    return [e.name for e in entries() if e.available]


def attribute(name: str, attr: str, default=None):
    """A registered solver's class attribute, for a solver name or a run's ``NAME:PRESET`` label
    (``default`` for a name not registered here, e.g. a
    solver of an older run or one whose module is not importable on this machine)."""
    entry = discover().get(name.partition(":")[0])  # a run's label NAME:PRESET is a variant of NAME
    return getattr(entry.cls, attr, default) if entry is not None and entry.cls is not None else default


def paper_baselines(names) -> list[str]:
    """The solvers among ``names`` that can give delta_paper's "analytic" cost, best rank first."""
    ranked = [(attribute(n, "paper_baseline_rank"), n) for n in names]
    return [n for r, n in sorted((r, n) for r, n in ranked if r is not None)]


def get(name: str) -> type[Solver]:
    """The solver class for ``name``; KeyError with the known names otherwise."""
    reg = discover()
    if name not in reg:
        raise KeyError(f"unknown solver {name!r} (available: {', '.join(available()) or 'none'})")
    entry = reg[name]
    if not entry.available:
        raise KeyError(f"solver {name!r} is unavailable: {entry.reason}")
    return entry.cls  # type: ignore[return-value]
