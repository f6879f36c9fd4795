"""Seeded endpoint-pair sampling shared by the runner and every benchmark script.

Pairs are drawn with ``numpy.random.default_rng(seed)``: start and goal uniform in
the workspace shrunk by ``margin`` metres on every side, redrawn (as a pair) until
||goal - start|| >= ``min_separation``.  The same (workspace, n, seed,
min_separation, margin) always gives the same pairs, and the first k pairs of a
longer draw equal a shorter draw's.
"""

from __future__ import annotations

import numpy as np

DEFAULT_MIN_SEPARATION = 10.0  # metres; a third of the paper's 30 m workspace
DEFAULT_MARGIN = 1.0  # metres kept clear of the workspace boundary


def sample_pairs(workspace, n: int, seed: int = 0, min_separation: float = DEFAULT_MIN_SEPARATION,
                 margin: float = DEFAULT_MARGIN, max_tries: int = 100_000) -> np.ndarray:
    """(n, 2, 2) array: pairs[k, 0] is the start, pairs[k, 1] the goal."""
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
