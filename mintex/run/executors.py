"""Executors of the benchmark runner: the (trial, solver, repeat) task and where it runs.

:func:`execute_task` builds (once per worker process, see :func:`_worker_for`) and runs one solver
in a killable child process (:class:`mintex.run.isolation.SolverWorker`), scores the answer and returns
its row (:mod:`mintex.run.rows`).  It runs in the runner (:func:`run_serial`), in a local process pool
(:func:`run_pool`) or on Dask workers (:func:`run_dask`); every executor yields the task results in
the order they finish.  A local pool worker dies with the runner however the runner dies
(:func:`_pool_init`: PR_SET_PDEATHSIG and a watch thread) and starts no trial after it.

A repeated stochastic solve gets its seed as the option its solver names in ``seed_option``
(:class:`mintex.run.solvers.Solver`; ``spec["seeding"]``:
"trial" derives it per trial and repeat: a ``seed_at_solve`` solver keeps one build and is reseeded
for each solve, any other is rebuilt for each; "build" derives it per repeat, for solvers that train
once and answer every pair, and keeps one build per repeat).
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.util
import os
import signal
import threading
import time

from mintex.problem.spec import Problem
from mintex.run import solvers as registry
from mintex.run.isolation import remove_tree
from mintex.run.rows import checkpoint_records, derive_seed, run_row, score_output, trajectory_arrays

_CACHE: dict[tuple[str, str, int | None], object] = {}  # (run id, label, seed) -> SolverWorker of this process
_LOCK = threading.Lock()
_RUNNER_PID: int | None = None  # in a local pool worker: the runner's pid (see _pool_init)
RUNNER_POLL_S = 0.5  # how often a local pool worker checks that the runner is still its parent


def _allow_children() -> None:
    """Pool and Dask workers may be daemonic; solver processes need a non-daemonic parent."""
    proc = mp.current_process()
    if proc.daemon:
        proc._config["daemon"] = False  # documented multiprocessing workaround


def close_all() -> None:
    """Stop every solver process this process holds."""
    for w in list(_CACHE.values()):
        w.close()
    _CACHE.clear()


def task_seed(spec: dict, trial: int, label: str, repeat: int) -> int | None:
    """The seed a repeated stochastic solve gets (None: the solver keeps its configured seed)."""
    how = spec["seeding"].get(label)
    if how is None:
        return None
    return derive_seed(spec["seed"], label, repeat, trial if how == "trial" else None)


def _worker_for(spec: dict, label: str, seed: int | None):
    """This process's built solver for (label, seed); other runs' workers are closed, and so are the
    label's workers of other seeds unless the label keeps one build per repeat."""
    from mintex.run.isolation import SolverWorker

    key = (spec["run_id"], label, seed)
    if key not in _CACHE:
        keep_builds = spec["seeding"].get(label) == "build"
        for k in [k for k in _CACHE if k[0] != spec["run_id"] or (k[1] == label and not keep_builds)]:
            _CACHE.pop(k).close()  # a Dask worker reused by another run, or a finished seed
        problem = Problem.from_json(spec["problem"])
        options = dict(spec["options"][label])
        if seed is not None:
            options[registry.get(spec["solver_of"][label]).seed_option] = seed
        w = SolverWorker(spec["solver_of"][label], problem, spec["presets"][label], options,
                         build_timeout=spec["build_timeout"])
        _CACHE[key] = w  # before the (possibly long) build, so that _exit_now() sees its process
        w.start()
    return _CACHE[key]


def _solve(spec: dict, problem: Problem, label: str, seed: int | None):
    """(output, build seconds, solve wall seconds, skipped, resolved config/versions) of one solve."""
    from mintex.problem.trajectory import SolverOutput, crash_message

    cls = registry.get(spec["solver_of"][label])
    try:
        reason = cls.skip(problem)
    except Exception as exc:  # noqa: BLE001 - a broken skip() must not stop the run
        reason = crash_message(exc, "skip()")
    if reason:
        return SolverOutput("failed", f"skipped: {reason}"), None, 0.0, True, {}
    at_solve = seed is not None and cls.seed_at_solve and spec["seeding"].get(label) == "trial"
    w = _worker_for(spec, label, None if at_solve else seed)  # a seed_at_solve solver: one build, reseeded
    if not w.alive and w.build_error:
        out, wall = w.build_failure(), 0.0
    else:
        out, wall = w.solve(problem, spec["timeout"], seed if at_solve else None)
    return out, w.build_time_s, wall, False, {"config": w.config, "versions": w.versions}


def execute_task(spec: dict, trial: int, label: str, repeat: int = 0) -> dict:
    """Solve and score one (trial, solver label, repeat); returns the row (without deltas), the
    trajectory arrays, the checkpoint records and the solver's resolved config/versions."""
    if _RUNNER_PID is not None and os.getppid() != _RUNNER_PID:
        _exit_now()  # a local pool worker whose runner died: start no new trial
    with _LOCK:
        _allow_children()
        start, goal = spec["pairs"][trial]
        problem = Problem.from_json(spec["problem"]).with_endpoints(start, goal)
        seed = task_seed(spec, trial, label, repeat)
        out, build, wall, skipped, info = _solve(spec, problem, label, seed)
        out, ev = score_output(problem, out)
        row = run_row(out, ev, trial=trial, solver=label, repeat=repeat, skipped=skipped, build=build, wall=wall,
                      seed=spec["seed"], solver_seed=seed, preset=spec["resolved_presets"][label],
                      start=start, goal=goal, parallel=spec["parallel"])
        return {"row": row, "trajectory": trajectory_arrays(out), "info": info,
                "checkpoints": checkpoint_records(problem, out, trial=trial, solver=label, repeat=repeat,
                                                  final=ev)}


# ---------------------------------------------------------------------------------------
# Executors: serial, local processes, Dask
# ---------------------------------------------------------------------------------------
def _exit_now(code: int = 1) -> None:
    """Kill this process's solver processes and their groups, remove their temporary folders and
    exit at once.  Takes no lock and touches no SolverWorker state beyond reading pids, so it is
    safe from a signal handler or a thread while the main thread is inside a solve."""
    try:
        procs = []
        for w in list(_CACHE.values()):
            proc = getattr(w, "proc", None)
            pid = getattr(proc, "pid", None)
            if pid:
                procs.append((pid, getattr(w, "tmpdir", None)))
        for pid, _ in procs:
            for kill in (os.killpg, os.kill):
                try:
                    kill(pid, signal.SIGKILL)
                except OSError:
                    pass
        for _, tmpdir in procs:
            remove_tree(tmpdir, tries=3)  # retries: a just-killed process may still finish a write
    finally:
        os._exit(code)


def _watch_runner(parent_pid: int) -> None:
    while True:
        time.sleep(RUNNER_POLL_S)
        if os.getppid() != parent_pid:
            _exit_now()


def _pool_init(parent_pid: int, use_prctl: bool = False) -> None:
    """Local pool worker: die with the runner, however it dies, and start no trial after it.

    With ``use_prctl`` (the runner started this worker from its main thread; the kernel ties
    PR_SET_PDEATHSIG to the *thread* that started the process) the kernel SIGKILLs this worker
    the moment the runner exits; its solver processes then die with it (they hold PDEATHSIG and a
    guardian, see :mod:`mintex.run.isolation`).  In every case a daemon thread also polls
    ``os.getppid()`` and calls :func:`_exit_now`, which takes no lock (the main thread may be
    inside a solve), and :func:`execute_task` checks the parent before each trial.  SIGTERM (the
    runner stopping its pool) kills the solver processes and exits; SIGINT (Ctrl-C reaches the whole
    foreground process group) is left to the runner, which then stops the pool."""
    global _RUNNER_PID
    _allow_children()
    _RUNNER_PID = parent_pid
    # Python-level handlers (not SIG_IGN), so the solver processes started from here get the defaults.
    signal.signal(signal.SIGTERM, lambda signum, frame: _exit_now(128 + signum))
    signal.signal(signal.SIGINT, lambda signum, frame: None)
    # A worker that the pool shuts down normally stops its solver processes on the way out (multiprocessing
    # runs its finalizers when a worker's loop ends, whichever worker took which task).
    mp.util.Finalize(None, close_all, exitpriority=10)
    if use_prctl:
        from mintex.run.isolation import set_pdeathsig

        set_pdeathsig(signal.SIGKILL)
    threading.Thread(target=_watch_runner, args=(parent_pid,), daemon=True, name="mintex-runner-watch").start()
    if os.getppid() != parent_pid:  # the runner died before we could ask
        _exit_now()


def run_serial(spec, tasks, on_start=None):
    """Run the (trial, label, repeat) tasks one after another in this process."""
    try:
        for task in tasks:
            if on_start is not None:
                on_start(*task)
            yield execute_task(spec, *task)
    finally:
        close_all()


def _stop_pool(ex, grace: float = 2.0) -> None:
    """Stop a local pool now (the run was interrupted): cancel the queued trials and end the workers,
    with their solver processes, without waiting for the solves in flight."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:  # SIGTERM: the worker kills its solver processes and exits (see _pool_init)
        try:
            p.terminate()
        except (OSError, ValueError):
            pass
    deadline = time.monotonic() + grace
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.exitcode is None:
            p.kill()
            p.join(1.0)


def run_pool(spec, tasks, workers: int):
    """Run the tasks on ``workers`` local spawned processes (each dies with the runner)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # The executor starts its workers in submit(), i.e. in this thread: PR_SET_PDEATHSIG (which
    # fires when the starting *thread* ends) is sound only when that is the main thread.
    use_prctl = threading.current_thread() is threading.main_thread()
    ex = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_pool_init,
                             initargs=(os.getpid(), use_prctl))
    finished = False
    try:
        futures = [ex.submit(execute_task, spec, *task) for task in tasks]
        for f in as_completed(futures):
            yield f.result()
        finished = True  # shutdown ends each worker's loop; its finalizer stops its solver processes
    finally:
        if finished:
            ex.shutdown(wait=True, cancel_futures=True)
        else:  # an error, Ctrl-C, SIGTERM (see main) or the consumer stopped early
            _stop_pool(ex)


def run_dask(spec, tasks, address: str):
    """Run the tasks on a Dask scheduler (host:port) or a LocalCluster (local:N)."""
    import logging

    import dask
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if address.startswith("local:"):
        dask.config.set({"distributed.worker.daemon": False})
        cluster = LocalCluster(n_workers=int(address[6:]), threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        client = Client(address, timeout=30)
    try:
        futures = [client.submit(execute_task, spec, *task, pure=False) for task in tasks]
        for f in as_completed(futures):
            yield f.result()
        client.run(close_all)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


