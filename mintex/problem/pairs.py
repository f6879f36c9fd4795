"""Seeded endpoint-pair sampling shared by the runner and every benchmark script.

Pairs are drawn with ``numpy.random.default_rng(seed)``: start and goal uniform in
the workspace shrunk by ``margin`` on every side, redrawn (as a pair) until
||goal - start|| >= ``min_separation``.  Both default to fractions of the workspace's longer
side (a third and a thirtieth: 10 m and 1 m on the paper's 30 m workspace), so the same problem
in other units gets the same pairs in those units.  The same (workspace, n, seed,
min_separation, margin) always gives the same pairs, and the first k pairs of a
longer draw equal a shorter draw's.  :func:`make_pairs` adds a fixed goal; :func:`load_pairs` reads given
pairs (a JSON file or a named set, :data:`mintex.problem.presets.PAIR_SETS`), each checked by the problem.
"""

from __future__ import annotations

from pathlib import Path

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


def make_pairs(problem, trials: int, seed: int, min_sep: float, goal) -> np.ndarray:
    """Seeded pairs (mintex.problem.pairs.sample_pairs); with a fixed goal, the starts of the seeded
    draw that lie at least min_sep from it (prefix-stable in the number of trials)."""
    if goal is None:
        return sample_pairs(problem.workspace, trials, seed, min_sep)
    g = np.asarray(goal, dtype=float)
    m = max(16, 4 * trials)
    while True:
        draw = sample_pairs(problem.workspace, m, seed, min_sep)
        starts = [p[0] for p in draw if np.linalg.norm(p[0] - g) >= min_sep]
        if len(starts) >= trials:
            return np.array([[s, g] for s in starts[:trials]]).reshape(trials, 2, 2)
        if m > 1_000_000:
            raise ValueError(f"too few starts at least {min_sep:g} m from the goal")
        m *= 4


def load_pairs(spec: str, problem) -> np.ndarray:
    """The pairs (N, 2, 2) of a named set or a JSON file of [[start, goal], ...], every pair a valid problem
    with ``problem``'s field (ProblemError naming the file or set, and the pair's index, otherwise)."""
    from mintex.problem.loader import read_json
    from mintex.problem.presets import PAIR_SETS, pair_set
    from mintex.problem.spec import ProblemError

    named = pair_set(spec)
    if named is None and not (spec.endswith(".json") or Path(spec).exists()):
        raise ProblemError(f"{spec}: neither a JSON file nor a named pair set ({', '.join(PAIR_SETS)})")
    raw = named.tolist() if named is not None else read_json(spec)
    if not isinstance(raw, list) or not raw:
        raise ProblemError(f"{spec}: expected a non-empty JSON array of [start, goal] pairs")
    out = []
    for k, pair in enumerate(raw):
        ok = isinstance(pair, list) and len(pair) == 2 and all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                        for v in p) for p in pair)
        if not ok:
            raise ProblemError(f"{spec}: pair [{k}] = {str(pair)[:60]}: expected [[x1, x2], [y1, y2]]")
        try:
            problem.with_endpoints(*pair)
        except ProblemError as exc:
            raise ProblemError(f"{spec}: pair [{k}]: {exc}") from None
        out.append(pair)
    return np.array(out, dtype=float).reshape(-1, 2, 2)
