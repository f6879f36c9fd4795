"""The common problem spec: a frozen, typed value every solver and the evaluator share.

A :class:`Problem` (workspace box and whether it constrains the paths, constant speed v,
running-cost constant lam, a threat :class:`Field` of Gaussian radial basis functions, start and
goal) is built from and written to a JSON object in exactly one form (README, "File format"; files,
text and field presets: :mod:`mintex.problem.loader`). A malformed value, or one past :data:`MAX_MAGNITUDE`
or :data:`MAX_PEAKS`, raises :class:`ProblemError` naming the key (``field.rbf[2].Lambda``); the
checks: docs/benchmark.md (Invalid problem files).

    >>> from mintex.problem.loader import load_problem
    >>> prob = load_problem("problem.json")
    >>> prob.field.threat(prob.start, 0.0)
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from mintex.problem import threat
from mintex.problem.gridfield import Grid, GridError, grid_from_json
from mintex.problem.motion import Motion
from mintex.problem.values import MAX_MAGNITUDE, ProblemError, _fmt, _keys, _number, _vector

FIELD_KINDS = ("static", "time_varying")
# Peak-amplitude multiplier range of the time-varying form (a0/2)(1.5 + cos(a0 t)) / a0.
TV_AMPLITUDE_RANGE = (0.25, 1.25)
# Most peaks in a field. Measured on the paper problem (one solve, 2 busy cores): 100 peaks take
# collocation 32 s / 0.55 GB and reference 82 s / 1.8 GB; 1000 peaks take collocation over 300 s / 4.5 GB.
MAX_PEAKS = 100


# The default miss tolerance is the workspace's longer side / MISS_TOL_DIVISOR (0.05 m on the paper's 30 m).
# A goal that close to the start is a degenerate pair (the path of zero length already arrives, tf -> 0), so
# the spec refuses start and goal closer than that: one rule for every solver and the evaluator.
MISS_TOL_DIVISOR = 600


@dataclass(frozen=True)
class RBF:
    """One Gaussian peak a0 * exp(-1/2 (x-center)^T Lambda (x-center)); with a ``motion``
    (:mod:`mintex.problem.motion`, time-varying fields only) its weight and centre follow given series of t."""

    a0: float
    center: tuple[float, float]
    Lambda: tuple[tuple[float, float], tuple[float, float]]
    motion: Motion | None = None

    def to_json(self) -> dict:
        obj = {"a0": self.a0, "center": list(self.center), "Lambda": [list(r) for r in self.Lambda]}
        return obj if self.motion is None else {**obj, "motion": self.motion.to_json()}

    def weight_range(self, kind: str) -> tuple[float, float]:
        """Bounds of w(t) / a0: 1 (static), the paper's TV_AMPLITUDE_RANGE, or the motion's."""
        if self.motion is not None:
            return self.motion.weight_range()
        return TV_AMPLITUDE_RANGE if kind == "time_varying" else (1.0, 1.0)

    @staticmethod
    def from_json(obj: Any, key: str) -> RBF:
        _keys(obj, key, {"a0", "center", "Lambda"}, {"motion"})
        a0 = _number(obj["a0"], f"{key}.a0")
        center = _vector(obj["center"], f"{key}.center")
        lam = obj["Lambda"]
        if not isinstance(lam, (list, tuple)) or len(lam) != 2:
            raise ProblemError(f"{key}.Lambda = {_fmt(lam)}: expected a 2x2 matrix")
        rows = tuple(_vector(r, f"{key}.Lambda[{i}]") for i, r in enumerate(lam))
        m = np.array(rows)
        if abs(m[0, 1] - m[1, 0]) > 1e-12 * max(1.0, abs(m).max()):
            raise ProblemError(f"{key}.Lambda = {_fmt(lam)}: must be symmetric")
        if np.linalg.eigvalsh(m).min() <= 0:
            raise ProblemError(f"{key}.Lambda = {_fmt(lam)}: must be positive definite")
        motion = Motion.from_json(obj["motion"], f"{key}.motion") if "motion" in obj else None
        return RBF(a0, center, rows, motion)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Field:
    """A threat field c(x, t) = base + scale * sum_i w_i(t) a0_i exp(-1/2 (x-a_i)^T L_i (x-a_i)).

    Static: w_i = 1.  Time-varying: w_i(t) = (1.5 + cos(a0_i t)) / 2, or, for moving peaks (every peak
    has a ``motion``, :mod:`mintex.problem.motion`), 1 + S_a(t) with a drifting centre.  Or, with ``grid`` (and no
    peaks), c = base + scale * s(x, t), s the spline of the grid's values (:mod:`mintex.problem.gridfield`).
    Evaluation (value, gradient, time derivative) lives in :mod:`mintex.problem.threat`, written once
    for numpy, torch and CasADi; the methods here are numpy conveniences.
    """

    kind: str
    rbf: tuple[RBF, ...]
    base: float = 1.0
    scale: float = 5.0
    grid: Grid | None = None

    @property
    def level(self) -> float:
        """The threat level solvers scale by (their unit of lam + c): ``base`` for peaks (the flat
        field; with no positive base, the highest peak's |scale * a0|), base + scale * the mean grid value
        for a gridded field."""
        if self.grid is None:  # a field of positive peaks on no base: its highest peak
            return self.base if self.base > 0 or not self.rbf else max(abs(self.scale * r.a0) for r in self.rbf)
        return self.base + self.scale * float(self.grid.values.mean())

    @property
    def time_varying(self) -> bool:
        return self.kind == "time_varying"

    @property
    def moving(self) -> bool:
        """Its peaks carry motions (then every peak does)."""
        return any(r.motion is not None for r in self.rbf)

    @cached_property
    def arrays(self) -> dict[str, np.ndarray]:
        """Stacked parameters: a0 (K,), center (K,2), Lambda (K,2,2)."""
        return {
            "a0": np.array([r.a0 for r in self.rbf], dtype=float).reshape(-1),
            "center": np.array([r.center for r in self.rbf], dtype=float).reshape(-1, 2),
            "Lambda": np.array([r.Lambda for r in self.rbf], dtype=float).reshape(-1, 2, 2),
        }

    def lower_bound(self) -> float:
        """A guaranteed lower bound of c over space and time (a grid's: the least coefficient of its
        spline on refined knots, :meth:`mintex.problem.gridfield.Spline.refined_min`)."""
        if self.grid is not None:
            if self.scale >= 0:
                return self.base + self.scale * self.grid.spline.refined_min()
            return self.base + self.scale * float(self.grid.spline.coef.max())
        return self.base + sum(min(0.0, *(self.scale * r.a0 * m for m in r.weight_range(self.kind)))
                               for r in self.rbf)

    def positive_peaks(self) -> bool:
        """c > 0 at every point and time, though perhaps not bounded away from 0: base >= 0 and peaks (no
        grid) whose weights scale * a0 * w(t) / a0 never go negative, one at least positive.  Gaussians are
        positive everywhere, so c vanishes only where every peak's weight does at the same instant; the
        spec accepts lam = 0 with such a field (README, "File format": the running cost)."""
        if self.grid is not None or not self.rbf or self.base < 0:
            return False
        lows = [min(self.scale * r.a0 * m for m in r.weight_range(self.kind)) for r in self.rbf]
        return min(lows) >= 0 and any(self.scale * r.a0 > 0 for r in self.rbf)

    def threat(self, x, t=0.0):
        return threat.value(self, np.asarray(x, float)[..., 0], np.asarray(x, float)[..., 1], t)

    def gradient(self, x, t=0.0):
        x = np.asarray(x, float)
        g1, g2 = threat.gradient(self, x[..., 0], x[..., 1], t)
        return np.stack(np.broadcast_arrays(g1, g2), axis=-1)

    def dt(self, x, t=0.0):
        x = np.asarray(x, float)
        return threat.time_derivative(self, x[..., 0], x[..., 1], t)

    def to_json(self) -> dict:
        if self.grid is not None:
            return {"kind": self.kind, "base": self.base, "scale": self.scale, "grid": self.grid.to_json()}
        return {"kind": self.kind, "base": self.base, "scale": self.scale,
                "rbf": [r.to_json() for r in self.rbf]}

    @staticmethod
    def from_json(obj: Any, key: str = "field") -> Field:
        """The field of a JSON object (a preset name is resolved by :mod:`mintex.problem.loader`)."""
        if isinstance(obj, dict) and "grid" in obj and "rbf" not in obj:
            _keys(obj, key, {"kind", "grid"}, {"base", "scale"})
            kind = obj["kind"]
            if kind not in FIELD_KINDS:
                raise ProblemError(f"{key}.kind = {_fmt(kind)}: must be one of {', '.join(FIELD_KINDS)}")
            try:
                grid = grid_from_json(obj["grid"], f"{key}.grid", kind == "time_varying")
            except GridError as exc:
                raise ProblemError(str(exc)) from None
            return Field(kind, (), _number(obj.get("base", 0.0), f"{key}.base"),
                         _number(obj.get("scale", 1.0), f"{key}.scale"), grid)
        _keys(obj, key, {"kind", "rbf"}, {"base", "scale"})
        kind = obj["kind"]
        if kind not in FIELD_KINDS:
            raise ProblemError(f"{key}.kind = {_fmt(kind)}: must be one of {', '.join(FIELD_KINDS)}")
        if not isinstance(obj["rbf"], list):
            raise ProblemError(f"{key}.rbf = {_fmt(obj['rbf'])}: expected a list of peaks")
        if len(obj["rbf"]) > MAX_PEAKS:
            raise ProblemError(f"{key}.rbf: {len(obj['rbf'])} peaks; at most {MAX_PEAKS} are supported")
        rbf = tuple(RBF.from_json(r, f"{key}.rbf[{i}]") for i, r in enumerate(obj["rbf"]))
        moving = [r.motion is not None for r in rbf]
        if any(moving) and kind != "time_varying":
            raise ProblemError(f"{key}.rbf[{moving.index(True)}].motion: moving peaks need "
                               f"kind time_varying, not {kind}")
        if any(moving) and not all(moving):
            raise ProblemError(f"{key}.rbf[{moving.index(False)}]: every peak of a field with moving peaks "
                               "needs a motion (\"motion\": {} keeps it fixed)")
        base = _number(obj.get("base", 1.0), f"{key}.base")
        scale = _number(obj.get("scale", 5.0), f"{key}.scale")
        field = Field(kind, rbf, base, scale)
        if field.lower_bound() < 0:
            raise ProblemError(
                f"{key} can go negative (lower bound {field.lower_bound():.4g}): "
                "raise base, or keep the peaks' weights scale*a0*w(t) non-negative")
        return field


@dataclass(frozen=True)
class Problem:
    """One minimum-threat-exposure problem: minimize J = int_0^tf (lam + c(x,t)) dt, tf free."""

    workspace: tuple[tuple[float, float], tuple[float, float]]
    speed: float
    lam: float
    field: Field
    start: tuple[float, float]
    goal: tuple[float, float]
    # True: the workspace box is a state constraint (paths must stay in it). False: the paper's
    # formulation, no state constraint; the box only frames where pairs are drawn and figures are drawn.
    box_constraint: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.box_constraint, bool):
            raise ProblemError(f"box_constraint = {_fmt(self.box_constraint)}: expected true or false")
        if self.field.grid is not None:
            self._check_grid()
        if not (self.lam + self.field.lower_bound() > 0 or self.field.positive_peaks()):
            raise ProblemError(
                f"lam = {self.lam}: lam + (lower bound of the field) must be > 0, or the field a base >= 0 plus "
                "peaks of positive weight (c > 0 everywhere), otherwise the running cost can vanish")
        for name in ("start", "goal"):
            pt = getattr(self, name)
            for i, (lo, hi) in enumerate(self.workspace):
                if not lo <= pt[i] <= hi:
                    raise ProblemError(f"{name} = {list(pt)}: outside the workspace {list(self.workspace)}")
        gap, least = self.distance, min_pair_distance(self.workspace)
        if not gap > least:
            raise ProblemError(
                f"goal = {list(self.goal)}: {gap:.3g} m from start {list(self.start)}, not farther than the "
                f"workspace's longer side / {MISS_TOL_DIVISOR} = {least:.3g} m (the default miss tolerance): "
                "a degenerate pair, already at its goal")
        self._check_scales()

    def _check_grid(self) -> None:
        """A gridded field's rectangle covers the workspace and lam + c > 0 everywhere (shown by the
        spline's least coefficient: the convex hull property)."""
        g = self.field.grid
        for name, (lo, hi), (a, b) in (("x1", g.x1, self.workspace[0]), ("x2", g.x2, self.workspace[1])):
            if lo > a or hi < b:
                raise ProblemError(f"field.grid.{name} = {[lo, hi]}: does not cover the workspace's {[a, b]}")
        low = self.lam + self.field.lower_bound()
        if not low > 0:
            raise ProblemError(f"field.grid.values: lam + c can reach {low:.4g} <= 0 (by the spline's "
                               "coefficients); the cost per metre must stay positive")

    def _check_scales(self) -> None:
        """ProblemError unless every scale the physics forms is at most MAX_MAGNITUDE (so none overflows)."""
        f = self.field
        if f.grid is not None:  # bounds: the coefficients of the spline and its derivatives
            sp = f.grid.spline
            big = {o: abs(f.scale) * float(np.abs(sp.part(o)[2]).max())
                   for o in ((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)) if o[2] == 0 or f.time_varying}
            c_max = abs(f.base) + big[0, 0, 0]
            grad, rate = big[1, 0, 0] + big[0, 1, 0], big.get((0, 0, 1), 0.0)
        else:
            # largest |scale * w_i(t)|
            weights = [abs(f.scale * r.a0) * max(map(abs, r.weight_range(f.kind))) for r in f.rbf]
            c_max = abs(f.base) + sum(weights)
            # |grad exp(-q/2)| <= sqrt(largest eigenvalue of Lambda) <= sqrt(trace Lambda)
            sharp = [math.sqrt(abs(r.Lambda[0][0]) + abs(r.Lambda[1][1])) for r in f.rbf]
            grad = sum(w * s for w, s in zip(weights, sharp))
            if f.moving:  # |dw/dt| g + w |grad g| |centre'|
                rate = sum(abs(f.scale * r.a0) * r.motion.weight_rate() + w * s * r.motion.centre_speed()
                           for w, s, r in zip(weights, sharp, f.rbf))
            else:
                rate = sum(w * abs(r.a0) for w, r in zip(weights, f.rbf)) if f.time_varying else 0.0
        diagonal = math.hypot(*(hi - lo for lo, hi in self.workspace))
        crossing = diagonal / self.speed if self.speed > 0 else math.inf
        scales = [
            ("workspace", "its diagonal", diagonal),
            ("field", "the threat, |base| + sum |scale*a0|,", c_max),
            ("field", "the threat gradient", grad),
            ("field", "the threat rate dc/dt", rate),
            ("speed", "the time to cross the workspace diagonal", crossing),
            ("speed", "the cost to cross the workspace diagonal, (lam + max c) * diagonal / speed,",
             (self.lam + c_max) * crossing),
        ]
        for key, what, value in scales:
            if not value <= MAX_MAGNITUDE:  # also catches inf and nan
                shown = f"{key} = {getattr(self, key):g}: " if key == "speed" else f"{key}: "
                raise ProblemError(f"{shown}{what} reaches {value:.3g}, above the limit {MAX_MAGNITUDE:g}")

    # -- convenience ---------------------------------------------------------------
    @property
    def x0(self) -> np.ndarray:
        return np.array(self.start, dtype=float)

    @property
    def xf(self) -> np.ndarray:
        return np.array(self.goal, dtype=float)

    @property
    def distance(self) -> float:
        return float(np.linalg.norm(self.xf - self.x0))

    def with_endpoints(self, start, goal) -> Problem:
        """The same field and vehicle with other endpoints (validated)."""
        return dataclasses.replace(self, start=tuple(float(v) for v in start),
                                   goal=tuple(float(v) for v in goal))

    def with_box_constraint(self, box_constraint: bool) -> Problem:
        """The same problem with the workspace a state constraint (True) or only the pairs' region (False)."""
        return dataclasses.replace(self, box_constraint=box_constraint)

    def to_json(self) -> dict:
        """The problem's JSON object; ``box_constraint`` appears only when false (the default, true,
        is left out so that files and stored runs of the constrained problem read as before)."""
        obj = {"workspace": [list(w) for w in self.workspace], "speed": self.speed, "lam": self.lam,
               "field": self.field.to_json(), "start": list(self.start), "goal": list(self.goal)}
        if not self.box_constraint:
            obj["box_constraint"] = False
        return obj

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=1)

    @staticmethod
    def from_json(obj: Any) -> Problem:
        """The problem of a JSON object whose field is an object (:mod:`mintex.problem.loader` resolves
        presets)."""
        _keys(obj, "", {"workspace", "speed", "lam", "field", "start", "goal"}, {"box_constraint"})
        workspace = parse_workspace(obj["workspace"])
        speed = _number(obj["speed"], "speed", positive=True)
        lam = _number(obj["lam"], "lam", nonneg=True)
        field = Field.from_json(obj["field"], "field")
        box = obj.get("box_constraint", True)
        if not isinstance(box, bool):
            raise ProblemError(f"box_constraint = {_fmt(box)}: expected true or false")
        return Problem(workspace, speed, lam, field, _vector(obj["start"], "start"),
                       _vector(obj["goal"], "goal"), box)


def min_pair_distance(workspace) -> float:
    """The least distance between start and goal the spec accepts (exclusive) [m]: the workspace's
    longer side / MISS_TOL_DIVISOR, the default miss tolerance (0.05 m on the paper's workspace)."""
    (a, b), (c, d) = workspace
    return float(max(b - a, d - c)) / MISS_TOL_DIVISOR


def parse_workspace(ws: Any, key: str = "workspace") -> tuple[tuple[float, float], tuple[float, float]]:
    if not isinstance(ws, (list, tuple)) or len(ws) != 2:
        raise ProblemError(f"{key} = {_fmt(ws)}: expected [[x1min, x1max], [x2min, x2max]]")
    box = tuple(_vector(r, f"{key}[{i}]") for i, r in enumerate(ws))
    for i, (lo, hi) in enumerate(box):
        if not lo < hi:
            raise ProblemError(f"{key}[{i}] = {list(box[i])}: min must be < max")
    return box  # type: ignore[return-value]

