"""The per-pair comparison solver of the PINN benchmarks and its results cache.

``benchmarks/conditioned.py`` measures the conditioned networks against a
per-pair solver (``reference`` when available, else ``collocation``) on the same endpoint
pairs.  This module picks that solver (:func:`pick_reference`) and solves the pairs with it
in a killable child process (:class:`mintex.run.isolation.SolverWorker`, built once on the first
pair that needs solving), scoring each output with :func:`mintex.physics.evaluate.score`
(:func:`reference_results`).

Results can be cached in a JSON file (``--reference-cache FILE``) so that a rerun solves only
new pairs.  The file maps ``"{solver}|{field id}|{x0},{y0}|{xf},{yf}"`` (field id: the first
10 hex digits of the SHA-1 of the field's sorted JSON; coordinates ``%.9g``) to
``{"cost", "flown_cost", "feasible", "wall_s", "status", "excursion", "clearance", "cpu_s"}``
(clearance: the least distance of the solver's path from the box edges,
:func:`mintex.physics.evaluate.wall_clearance`).  That is the key
``conditioned.py`` always wrote; the key the former per-pair PINN script wrote
(``"{solver}|{12-digit field id}|{x0},{y0},{xf},{yf}"``) is still read, so old cache files keep
working.  Entries from before the evaluator
checked the workspace have no ``excursion``; from before CPU timing, no ``cpu_s``; from
before clearances, no ``clearance`` (those pairs count as unknown in the interior statistics); from before
flown costs, no ``flown_cost`` (:func:`ref_cost`, max(cost, flown_cost), then uses ``cost``:
the reference's own cost is within 1e-5 of its flown cost on the pairs checked).  A build failure is never cached.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

from mintex.physics.evaluate import credited_cost, score, wall_clearance
from mintex.run import solvers
from mintex.run.io import atomic_write_json

CANDIDATES = ("reference", "collocation")  # the default comparison solver: the first available
MIN_BUILD_TIMEOUT = 300.0  # seconds allowed for the comparison solver's one-time build (at least)


def pick_reference(name: str = "") -> str:
    """``name`` when given (SystemExit if it is not available), else the first available of
    :data:`CANDIDATES` (SystemExit if none is)."""
    avail = solvers.available()
    if name:
        if name not in avail:
            raise SystemExit(f"--reference {name}: not available (available: {', '.join(avail) or 'none'})")
        return name
    for cand in CANDIDATES:
        if cand in avail:
            return cand
    raise SystemExit(f"no comparison solver available (need {' or '.join(CANDIDATES)})")


def field_hash(field) -> str:
    """SHA-1 (hex) of the field's JSON with sorted keys: what the cache keys are made from."""
    return hashlib.sha1(json.dumps(field.to_json(), sort_keys=True).encode()).hexdigest()


def cache_key(name: str, fhash: str, start, goal) -> str:
    """The cache key written for one (solver, field, pair)."""
    (s0, s1), (g0, g1) = start, goal
    return f"{name}|{fhash[:10]}|{s0:.9g},{s1:.9g}|{g0:.9g},{g1:.9g}"


def _legacy_key(name: str, fhash: str, start, goal) -> str:
    """The key the former per-pair PINN script wrote (read only)."""
    (s0, s1), (g0, g1) = start, goal
    return f"{name}|{fhash[:12]}|{s0:.9g},{s1:.9g},{g0:.9g},{g1:.9g}"


def load_cache(path) -> dict:
    """The cache file's entries ({} when there is no such file or no path)."""
    if path and Path(path).is_file():
        return json.loads(Path(path).read_text())
    return {}


def ref_cost(entry: dict) -> float:
    """The entry's credited cost max(cost, flown_cost) (what every delta is computed on), else
    its own cost (caches from before flown costs)."""
    flown = entry.get("flown_cost")
    return credited_cost(float(entry["cost"]), float(flown)) if flown is not None else float(entry["cost"])


def _failed(message: str) -> dict:
    nan = float("nan")
    return {"cost": nan, "flown_cost": nan, "feasible": False, "wall_s": nan, "status": "failed", "excursion": nan,
            "clearance": None, "cpu_s": None, "message": message}


def reference_results(name: str, base, starts, goals, timeout: float, cache_path="", *,
                      build_timeout: float | None = None, exit_on_build_error: bool = True,
                      progress: bool = False) -> list[dict]:
    """One result dict per (start, goal) from solver ``name`` on ``base``'s field.

    Each dict has ``cost``, ``feasible``, ``wall_s``, ``status`` and, unless it came from an old
    cache file, ``excursion`` and ``cpu_s``.  ``timeout`` limits each solve (the child is
    killed); the build gets ``build_timeout`` (default ``max(timeout, 300)``).  A build that
    fails exits (``exit_on_build_error``) or gives ``failed`` results for the uncached pairs.
    With ``cache_path`` the cache is read first and rewritten (atomically) after every new
    solve.  ``progress`` prints one line per new solve."""
    from mintex.run.isolation import SolverWorker

    cache = load_cache(cache_path)
    fhash = field_hash(base.field)
    build_timeout = max(timeout, MIN_BUILD_TIMEOUT) if build_timeout is None else build_timeout
    out, worker, build_error = [], None, None
    n = len(starts)
    try:
        for k, (s, g) in enumerate(zip(starts, goals)):
            s, g = (float(s[0]), float(s[1])), (float(g[0]), float(g[1]))
            key = cache_key(name, fhash, s, g)
            if key not in cache and (old := _legacy_key(name, fhash, s, g)) in cache:
                cache[key] = cache[old]
            if key in cache:
                out.append(cache[key])
                continue
            if build_error is not None:
                out.append(_failed(build_error))
                continue
            prob = base.with_endpoints(s, g)
            if worker is None:
                worker = SolverWorker(name, prob, None, {}, build_timeout=build_timeout)
                if not worker.start():
                    why = f" ({worker.build_exception})" if worker.build_exception else ""
                    build_error = f"{name}: build failed: {worker.build_error}{why}"
                    if exit_on_build_error:
                        raise SystemExit(build_error)
                    print(f"  {build_error}", flush=True)
                    out.append(_failed(build_error))
                    continue
            res, wall = worker.solve(prob, timeout)
            ev = score(prob, res)
            cpu = res.info.get("cpu_s") if res.info else None
            clear = wall_clearance(prob.workspace, res.trajectory.x) if res.trajectory is not None else None
            cache[key] = {"cost": ev.cost, "flown_cost": ev.flown_cost, "feasible": ev.feasible, "wall_s": wall,
                          "status": res.status,
                          "excursion": ev.workspace_excursion, "clearance": clear,
                          "cpu_s": cpu if isinstance(cpu, (int, float)) and math.isfinite(cpu) else None}
            if progress:
                print(f"  {name} {k + 1}/{n}: J = {ev.cost:.5g} ({res.status}, {wall:.1f} s)", flush=True)
            if cache_path:
                atomic_write_json(cache_path, cache)
            out.append(cache[key])
    finally:
        if worker is not None:
            worker.close()
    return out
