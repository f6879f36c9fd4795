"""Moving peaks: a time-varying field's peaks whose weight and centre are given trigonometric series of t.

A peak with a ``motion`` has, in place of the paper's time law (a0/2)(1.5 + cos(a0 t)),

    w(t)      = a0 (1 + S_a(t))                    its weight
    centre(t) = centre + (S_1(t), S_2(t))          its centre
    S(t)      = sum_k A_k f_k(omega_k t + phi_k),  f_k = sin or cos

JSON (README, "File format")::

    "motion": {"amplitude": [["sin", 0.6, 0.312, 2.0], ["cos", 0.4, 1.75, 3.0]],
               "x1": [["sin", 0.4, 1.0, 0.0]], "x2": []}

Each series is optional (an empty motion keeps the peak fixed at weight a0) and holds at most
:data:`MAX_TERMS` terms; A and phi are numbers, omega a number (rad/s).  The threat formula
(:mod:`mintex.problem.threat`) evaluates every term in sine form, A sin(omega t + phi'), phi' = phi + pi/2
for a cosine term, so that each backend runs one expression.  :meth:`Motion.scaled` and
:meth:`Motion.mapped` carry a motion into other units and through rotations and reflections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mintex.problem.values import ProblemError, _fmt, _keys, _number

SERIES = ("amplitude", "x1", "x2")
FUNCTIONS = ("sin", "cos")
MAX_TERMS = 16  # per series: a short series is what a drifting peak needs; the graphs stay small

Term = tuple[str, float, float, float]  # (function, A, omega, phi)


def _term(obj: Any, key: str) -> Term:
    if not isinstance(obj, (list, tuple)) or len(obj) != 4 or obj[0] not in FUNCTIONS:
        raise ProblemError(f"{key} = {_fmt(obj)}: expected [\"sin\" or \"cos\", amplitude, omega, phase]")
    return (str(obj[0]), _number(obj[1], f"{key}[1]"), _number(obj[2], f"{key}[2]"), _number(obj[3], f"{key}[3]"))


@dataclass(frozen=True)
class Motion:
    """A peak's weight modulation S_a and centre offsets (S_1, S_2), each a tuple of terms."""

    amplitude: tuple[Term, ...] = ()
    x1: tuple[Term, ...] = ()
    x2: tuple[Term, ...] = ()

    def to_json(self) -> dict:
        return {name: [list(t) for t in getattr(self, name)] for name in SERIES if getattr(self, name)}

    @staticmethod
    def from_json(obj: Any, key: str) -> Motion:
        _keys(obj, key, set(), set(SERIES))
        series = {}
        for name in SERIES:
            terms = obj.get(name, [])
            if not isinstance(terms, list):
                raise ProblemError(f"{key}.{name} = {_fmt(terms)}: expected a list of terms")
            if len(terms) > MAX_TERMS:
                raise ProblemError(f"{key}.{name}: {len(terms)} terms; at most {MAX_TERMS} are supported")
            series[name] = tuple(_term(t, f"{key}.{name}[{i}]") for i, t in enumerate(terms))
        return Motion(**series)

    def sine(self, name: str) -> np.ndarray:
        """The series ``name`` in sine form: rows (A, omega, phi'), (M, 3)."""
        rows = [(a, w, p + (0.5 * math.pi if f == "cos" else 0.0)) for f, a, w, p in getattr(self, name)]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def weight_range(self) -> tuple[float, float]:
        """Bounds of the weight multiplier 1 + S_a(t) (attained or not)."""
        total = sum(abs(a) for _, a, _, _ in self.amplitude)
        return 1.0 - total, 1.0 + total

    def weight_rate(self) -> float:
        """A bound on |dS_a/dt|."""
        return sum(abs(a * w) for _, a, w, _ in self.amplitude)

    def centre_speed(self) -> float:
        """A bound on the centre's speed |(S_1', S_2')|."""
        return math.hypot(*(sum(abs(a * w) for _, a, w, _ in getattr(self, n)) for n in ("x1", "x2")))

    def frequency(self) -> float:
        """The largest |omega| of any term (0 for a fixed peak)."""
        return max((abs(w) for n in SERIES for _, _, w, _ in getattr(self, n)), default=0.0)

    def scaled(self, length: float, time: float) -> Motion:
        """The same motion with lengths times ``length`` and times times ``time`` (omega / time)."""
        def terms(name, k):
            return tuple((f, float(a * k), float(w / time), p) for f, a, w, p in getattr(self, name))
        return Motion(terms("amplitude", 1.0), terms("x1", length), terms("x2", length))

    def mapped(self, matrix: np.ndarray) -> Motion:
        """The motion of the peak under x -> matrix x: each new offset series is the matrix's row applied to
        (S_1, S_2), terms with a zero coefficient left out (exact for quarter turns and mirrors)."""
        def row(i):
            out = []
            for j, name in enumerate(("x1", "x2")):
                k = float(matrix[i, j])
                out += [(f, float(k * a), w, p) for f, a, w, p in getattr(self, name)] if k else []
            return tuple(out)
        return Motion(self.amplitude, row(0), row(1))
