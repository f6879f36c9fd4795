"""The JSON value checks every part of the problem spec shares: each failure is one :class:`ProblemError`
line naming the offending key path (``field.rbf[2].Lambda``).  Kept apart from :mod:`mintex.problem.spec` so
that the spec's parts (:mod:`mintex.problem.motion`) use the same checks without importing the spec."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

# Largest magnitude of any number, and of any scale derived from them: products of two such
# scales (as solvers and residuals form) stay far below the float range (1.8e308).
MAX_MAGNITUDE = 1e100


class ProblemError(ValueError):
    """Invalid problem input; the message is one line and names the offending key."""


def _fmt(value: Any) -> str:
    """A short one-line rendering of a (JSON) value for an error message."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**100:
        return f"{'-' if value < 0 else ''}~1e+{int(math.log10(abs(value)))}"
    try:
        text = json.dumps(value.tolist() if isinstance(value, np.ndarray) else value)
    except (TypeError, ValueError, RecursionError):  # not JSON, an int too long to print, too deep
        text = f"<{type(value).__name__}>"
    return text if len(text) <= 60 else text[:57] + "..."


def _name(key: str) -> str:
    """A JSON object key as it appears in a key path (quoted unless a plain short name)."""
    return key if key.isidentifier() and len(key) <= 40 else _fmt(key)


def _number(value: Any, key: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(f"{key} = {_fmt(value)}: expected a number")
    if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:  # also those too large for a float
        raise ProblemError(f"{key} = {_fmt(value)}: magnitude must be <= {MAX_MAGNITUDE:g}")
    value = float(value)
    if not math.isfinite(value):
        raise ProblemError(f"{key} = {value}: must be finite")
    if abs(value) > MAX_MAGNITUDE:
        raise ProblemError(f"{key} = {value:g}: magnitude must be <= {MAX_MAGNITUDE:g}")
    if positive and value <= 0:
        raise ProblemError(f"{key} = {value}: must be > 0")
    if nonneg and value < 0:
        raise ProblemError(f"{key} = {value}: must be >= 0")
    return value


def _vector(value: Any, key: str, n: int = 2) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ProblemError(f"{key} = {_fmt(value)}: expected a list of {n} numbers")
    return tuple(_number(v, f"{key}[{i}]") for i, v in enumerate(value))


def _keys(obj: Any, key: str, required: set[str], optional: set[str] = frozenset()) -> None:
    if not isinstance(obj, dict):
        raise ProblemError(f"{key or 'problem'} = {_fmt(obj)}: expected a JSON object")
    prefix = f"{key}." if key else ""
    for k in sorted(required - obj.keys()):
        raise ProblemError(f"{prefix}{k}: missing key")
    for k in sorted(obj.keys() - required - optional):
        raise ProblemError(f"{prefix}{_name(k)}: unknown key")
