"""Seeded endpoint-pair sampling shared by the runner and every benchmark script.

Pairs are drawn with ``numpy.random.default_rng(seed)``: start and goal uniform in
the workspace shrunk by ``margin`` on every side, redrawn (as a pair) until
||goal - start|| >= ``min_separation``.  Both default to fractions of the workspace's longer
side (a third and a thirtieth: 10 m and 1 m on the paper's 30 m workspace), so the same problem
in other units gets the same pairs in those units.  The same (workspace, n, seed,
min_separation, margin) always gives the same pairs, and the first k pairs of a
longer draw equal a shorter draw's.
"""

from __future__ import annotations

import numpy as np

MIN_SEPARATION_DIVISOR = 3  # default min_separation = longer workspace side / 3 (10 m on the paper's)
MARGIN_DIVISOR = 30  # default margin kept clear of the boundary = longer side / 30 (1 m on the paper's)


def _side(workspace) -> float:
    (a, b), (c, d) = workspace
    return float(max(b - a, d - c))


def default_min_separation(workspace) -> float:
    """The default minimum start-goal distance: the workspace's longer side / 3."""
    return _side(workspace) / MIN_SEPARATION_DIVISOR


def default_margin(workspace) -> float:
    """The default clearance of the endpoints from the workspace boundary: longer side / 30."""
    return _side(workspace) / MARGIN_DIVISOR


def sample_pairs(workspace, n: int, seed: int = 0, min_separation: float | None = None,
                 margin: float | None = None, max_tries: int = 100_000) -> np.ndarray:
    """(n, 2, 2) array: pairs[k, 0] is the start, pairs[k, 1] the goal (None: the defaults)."""
    min_separation = default_min_separation(workspace) if min_separation is None else min_separation
    margin = default_margin(workspace) if margin is None else margin
    (a, b), (c, d) = workspace
    lo = np.array([a + margin, c + margin])
    hi = np.array([b - margin, d - margin])
    if np.any(hi <= lo):
        raise ValueError(f"margin {margin} leaves no room in workspace {workspace}")
    if min_separation >= float(np.hypot(*(hi - lo))):
        raise ValueError(f"min_separation {min_separation} is larger than the workspace diagonal")
    rng = np.random.default_rng(seed)
    out = np.empty((n, 2, 2))
    k = tries = 0
    while k < n:
        tries += 1
        if tries > max_tries:
            raise ValueError("could not sample pairs with that min_separation")
        pair = rng.uniform(lo, hi, size=(2, 2))
        if np.linalg.norm(pair[1] - pair[0]) >= min_separation:
            out[k] = pair
            k += 1
    return out
