"""The shared direct transcription: CasADi Opti + Ipopt, Hermite-Simpson, free final time.

:class:`Transcription` declares the NLP once per field (compressed Hermite-Simpson on N equal
intervals of scaled time, headings at the nodes and midpoints as controls, co-states from the defect
multipliers); a solve only changes the start/goal bounds and the initial guess.  :func:`start_paths`,
:func:`multistart` and :func:`mesh_sweep` are the multi-start of ``collocation`` and ``reference``.

    tr = Transcription(problem, N=100)
    res = tr.solve(start, goal, tr.guess_from_path(start, goal, path))
    res.trajectory, res.cost, res.success, res.message

See docs/classical.md (the shared helpers, Co-states).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mintex.physics.pmp import velocity
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory

IPOPT_DEFAULTS = {  # why each: quiet, MUMPS, and tolerances tight enough for a 1e-6 relative cost
    "print_level": 0,
    "sb": "yes",
    "linear_solver": "mumps",
    "tol": 1e-8,
    "acceptable_tol": 1e-6,
    "acceptable_iter": 5,
    "max_iter": 300,
    "mu_strategy": "monotone",  # measured: 5-10x fewer iterations than "adaptive" from bent guesses
    "mu_init": 1e-3,  # guesses are near-feasible paths: a small barrier keeps a good seed in its basin
}
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
REPLAY_TOL = 0.01  # metres; a converged NLP whose headings replay farther from the goal is rejected


def kinematic_miss(problem: Problem, traj: Trajectory, start, goal, refine: int = 8) -> float:
    """||x(tf) - goal|| when the sampled headings (cubic interpolant of the unwrapped psi) are integrated
    through dx/dt = v (cos psi, sin psi) from the start: a cheap version of the evaluator's replay test."""
    from scipy.integrate import simpson
    from scipy.interpolate import CubicSpline

    t = np.linspace(0.0, traj.tf, refine * (traj.t.size - 1) + 1)
    psi = CubicSpline(traj.t, np.unwrap(traj.psi))(t)
    step = np.array([simpson(np.cos(psi), x=t), simpson(np.sin(psi), x=t)])
    end = np.asarray(start, float) + problem.speed * step
    return float(np.hypot(*(end - np.asarray(goal, float))))


@dataclass
class Guess:
    """Initial values: nodes x (N+1, 2), node headings psi (N+1,), midpoint headings psim (N,), tf."""

    x: np.ndarray
    psi: np.ndarray
    psim: np.ndarray
    tf: float


@dataclass
class NLPResult:
    success: bool
    message: str
    cost: float  # the NLP's Simpson objective (the evaluator recomputes its own)
    trajectory: Trajectory | None
    iterations: int
    guess: Guess | None = None  # the solution as a guess (for warm starts / mesh refinement)
    info: dict = field(default_factory=dict)


def resample(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arclength fractions s in [0, 1] along a polyline (m, 2)."""
    path = np.asarray(path, float)
    seg = np.hypot(*np.diff(path, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-12])
    path = path[keep]
    arc = np.concatenate([[0.0], np.cumsum(seg[seg > 1e-12])])
    if arc[-1] <= 0:
        return np.repeat(path[:1], s.size, axis=0)
    return np.column_stack([np.interp(s * arc[-1], arc, path[:, k]) for k in range(2)])


class Transcription:
    """One Hermite-Simpson NLP for a field; solve it for many endpoint pairs.

    Time t = tau tf (tf a decision variable), N equal intervals of length h = tf / N, compressed form::

        x_m,k   = (x_k + x_k+1)/2 + h/8 (f_k - f_k+1)              (midpoint state)
        x_k+1   = x_k + h/6 (f_k + 4 f_m,k + f_k+1)                (defect = 0)
        J       = sum_k h/6 (L_k + 4 L_m,k + L_k+1),  L = lam + c   (Simpson quadrature)

    Co-states: p(t_m,k) ~ -mu_k, mu_k the multiplier of the k-th defect."""

    def __init__(self, problem: Problem, N: int = 100, ipopt: dict | None = None,
                 replay_tol: float = REPLAY_TOL, box="problem"):
        import casadi as ca

        self.problem, self.N, self.replay_tol = problem, int(N), float(replay_tol)
        if self.N < 2:
            raise ValueError(f"N = {N}: need at least 2 mesh intervals")
        f, v, lam = problem.field, problem.speed, problem.lam
        (a, b), (c, d) = problem.workspace
        N = self.N
        opti = ca.Opti()
        X = opti.variable(2, N + 1)  # positions at the mesh nodes
        U = opti.variable(1, N + 1)  # headings at the nodes
        Um = opti.variable(1, N)  # headings at the interval midpoints
        T = opti.variable()  # final time tf
        h = T / N
        F = ca.vertcat(*velocity(v, U))  # velocity at nodes (2, N+1)
        Fm = ca.vertcat(*velocity(v, Um))  # velocity at midpoints (2, N)
        Xm = 0.5 * (X[:, :-1] + X[:, 1:]) + h / 8 * (F[:, :-1] - F[:, 1:])
        tau = np.linspace(0.0, 1.0, N + 1)
        t_nodes = T * ca.DM(tau).T
        t_mid = T * ca.DM(0.5 * (tau[:-1] + tau[1:])).T
        L = lam + threat.value(f, X[0, :], X[1, :], t_nodes)  # running cost at nodes (1, N+1)
        Lm = lam + threat.value(f, Xm[0, :], Xm[1, :], t_mid)  # at midpoints (1, N)
        # Objective: Simpson's rule on every interval.
        opti.minimize(h / 6 * (ca.sum2(L[:, :-1] + L[:, 1:]) + 4 * ca.sum2(Lm)))
        # Dynamics: the Hermite-Simpson defects (the first 2N constraints; their multipliers are -p).
        opti.subject_to(X[:, 1:] - X[:, :-1] - h / 6 * (F[:, :-1] + 4 * Fm + F[:, 1:]) == 0)
        # Workspace box on the midpoints (the nodes get it as simple variable bounds below).
        opti.subject_to(opti.bounded(a, Xm[0, :], b))
        opti.subject_to(opti.bounded(c, Xm[1, :], d))
        # Simple bounds, passed to Ipopt as variable bounds (cheaper than constraints): the box on the
        # nodes, and x(0) = start, x(tf) = goal, tf >= |goal - start| / (2 v) set per solve.
        self._lbx = np.concatenate([np.tile([a, c], N + 1), np.full(2 * N + 1, -np.inf), [0.0]])
        self._ubx = np.concatenate([np.tile([b, d], N + 1), np.full(2 * N + 1, np.inf),
                                    [10.0 * float(np.hypot(b - a, d - c)) / v]])  # tf: 10 diagonals
        # One Ipopt instance for every pair; the Opti declaration above is only read, never re-solved.
        opts = {**IPOPT_DEFAULTS, **(ipopt or {})}
        nlp = {"x": opti.x, "f": opti.f, "g": opti.g}
        self.solver = ca.nlpsol("hs", "ipopt", nlp, {"expand": f.grid is None, "print_time": False,
                                                     "error_on_fail": False, "ipopt": opts})
        self._lbg = np.asarray(ca.evalf(opti.lbg)).ravel()
        self._ubg = np.asarray(ca.evalf(opti.ubg)).ravel()
        self._unpack = ca.Function("unpack", [opti.x], [X, U, Um, T, Xm])
        self.ipopt_options = opts
        self.box = problem.workspace
        self.set_box(problem.workspace if box == "problem" and problem.box_constraint else
                     None if box == "problem" else box)

    def set_box(self, box) -> None:
        """Bound the path to ``box`` ((x1 min, max), (x2 min, max)) on the nodes and the midpoints, or
        leave it free (None): a change of the bounds only, the NLP is not rebuilt.  The default is
        the workspace where the problem's box constrains it, else free."""
        N = self.N
        (a, b), (c, d) = ((-np.inf, np.inf), (-np.inf, np.inf)) if box is None else box
        self._lbx[0: 2 * (N + 1)] = np.tile([a, c], N + 1)
        self._ubx[0: 2 * (N + 1)] = np.tile([b, d], N + 1)
        self._lbg[2 * N: 3 * N], self._ubg[2 * N: 3 * N] = a, b  # midpoint rows, in declaration order
        self._lbg[3 * N: 4 * N], self._ubg[3 * N: 4 * N] = c, d
        self.box = box

    def _pack(self, g: Guess) -> np.ndarray:
        """Decision vector in Opti's order: vec(X) (column-major), U, Um, tf."""
        return np.concatenate([np.asarray(g.x, float).ravel(), g.psi, g.psim, [g.tf]])

    # -- initial guesses --------------------------------------------------------------
    def guess_from_path(self, start, goal, path: np.ndarray | None = None, tf: float | None = None) -> Guess:
        """A guess that follows the polyline ``path`` (straight start-goal line when None) at speed v."""
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        if path is None:
            path = np.array([start, goal])
        path = np.vstack([start, np.asarray(path, float)[1:-1], goal]) if len(path) > 2 else np.array(
            [start, goal])
        s_nodes = np.linspace(0.0, 1.0, self.N + 1)
        s_all = np.linspace(0.0, 1.0, 2 * self.N + 1)
        pts = resample(path, s_all)
        d = np.gradient(pts, axis=0)
        psi_all = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
        x = resample(path, s_nodes)
        return Guess(x, psi_all[0::2], psi_all[1::2], tf or max(length, 1e-6) / self.problem.speed)

    def bent_path(self, start, goal, bend: float, m: int = 64) -> np.ndarray:
        """A sine-shaped detour: lateral offset bend * |goal - start| * sin(pi s), clipped to the NLP's box."""
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        d = goal - start
        n = np.array([-d[1], d[0]])
        s = np.linspace(0.0, 1.0, m)[:, None]
        pts = start + s * d + bend * np.sin(np.pi * s) * n
        if self.box is None:
            return pts
        (a, b), (c, e) = self.box
        return np.clip(pts, [a, c], [b, e])

    # -- solving ------------------------------------------------------------------------
    def solve(self, start, goal, guess: Guess) -> NLPResult:
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[0:2] = ubx[0:2] = start
        lbx[2 * self.N: 2 * self.N + 2] = ubx[2 * self.N: 2 * self.N + 2] = goal
        lbx[-1] = 0.5 * float(np.hypot(*(goal - start))) / self.problem.speed
        x_init = np.clip(self._pack(guess), lbx, ubx)
        try:
            sol = self.solver(x0=x_init, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg)
            stats = self.solver.stats()
        except RuntimeError as exc:  # Ipopt crashed (e.g. NaN in the evaluation)
            return NLPResult(False, f"ipopt error: {str(exc).splitlines()[0][:200]}", float("nan"), None, 0)
        status = str(stats.get("return_status", "unknown"))
        iters = int(stats.get("iter_count", 0))
        success = bool(stats.get("success", False)) or status in SUCCESS_STATUSES
        X, U, Um, T, Xm = (np.asarray(v) for v in self._unpack(sol["x"]))
        tf = float(np.asarray(T).ravel()[0])
        mu = np.asarray(sol["lam_g"]).ravel()[: 2 * self.N].reshape(self.N, 2).T  # (2, N)
        cost = float(sol["f"])
        traj = self._trajectory(X.reshape(2, -1), Xm.reshape(2, -1), U.ravel(), Um.ravel(), tf, mu)
        finite = traj.check() is None
        message = f"ipopt: {status}, {iters} iterations"
        miss = kinematic_miss(self.problem, traj, start, goal) if finite else float("nan")
        if not finite:
            success, message = False, message + ", non-finite trajectory"
        elif success and not miss <= self.replay_tol:
            # Converged, but the headings do not reproduce the path: chattering controls that fake a lower
            # speed (seen on time-varying fields, where waiting pays).  Rejected so another start is used.
            success = False
            message += f", rejected: heading replay misses the goal by {miss:.3g} m (chattering controls)"
        out_guess = Guess(X.reshape(2, -1).T.copy(), U.ravel().copy(), Um.ravel().copy(), tf)
        return NLPResult(success, message, cost, traj if finite else None, iters, out_guess,
                         {"return_status": status, "replay_miss": miss})

    def _trajectory(self, X, Xm, U, Um, tf, mu) -> Trajectory:
        """Nodes and midpoints interleaved (2N+1 samples) with co-state estimates p = -mu."""
        N = self.N
        t = np.linspace(0.0, tf, 2 * N + 1)
        x = np.empty((2 * N + 1, 2))
        x[0::2], x[1::2] = X.T, Xm.T
        psi = np.empty(2 * N + 1)
        psi[0::2], psi[1::2] = U, Um
        # p = -mu at the interval midpoints; node values from a cubic spline through them
        # (plain averaging of neighbours is only second order and shows as noise in dp/dt).
        from scipy.interpolate import make_interp_spline

        pm = -mu.T  # (N, 2)
        p = np.empty((2 * N + 1, 2))
        p[1::2] = pm
        p[0::2] = make_interp_spline(t[1::2], pm, k=min(3, N - 1), axis=0)(t[0::2])
        return Trajectory(t, x, np.unwrap(psi), p)

    def guess_from_trajectory(self, traj: Trajectory) -> Guess:
        """Resample a solution (any mesh) onto this mesh, e.g. to refine an N solution at 2N."""
        tau = traj.t / traj.tf
        nodes = np.linspace(0.0, 1.0, self.N + 1)
        mids = 0.5 * (nodes[:-1] + nodes[1:])
        psi = np.unwrap(traj.psi)
        x = np.column_stack([np.interp(nodes, tau, traj.x[:, k]) for k in range(2)])
        return Guess(x, np.interp(nodes, tau, psi), np.interp(mids, tau, psi), traj.tf)

    def warm_up(self) -> None:
        """One throw-away solve so the first timed solve does not pay CasADi's lazy set-up."""
        p = self.problem
        self.solve(p.start, p.goal, self.guess_from_path(p.start, p.goal))


# -- multi-start ----------------------------------------------------------------------------------
@dataclass
class Attempt:
    label: str
    result: NLPResult
    wall_s: float


def start_paths(tr: Transcription, problem: Problem, bends=(), fmm_grid: int = 0, straight: bool = True):
    """Labelled initial-guess polylines: the straight line, sine-shaped detours of relative lateral
    size ``bends`` (+ left, - right of start->goal), and the fast-marching path on an ``fmm_grid``
    grid (the field's time average for time-varying fields) when ``fmm_grid`` > 0."""
    out = []
    if fmm_grid:
        from mintex.physics.eikonal import seed_path

        out.append(("fmm", seed_path(problem, fmm_grid)[0]))
    if straight:
        out.append(("straight", None))
    for b in bends:
        out.append((f"bend{b:+g}", tr.bent_path(problem.start, problem.goal, b)))
    return out


def replay_rejected(res: NLPResult) -> bool:
    """Ipopt converged but the headings did not replay to the goal (:data:`REPLAY_TOL`): on a mesh too coarse
    for the path's turns (a heading that reverses, a wall-riding stretch) the same extremal passes on a finer
    mesh; on true chattering it does not."""
    return (not res.success and res.trajectory is not None
            and res.info.get("return_status") in SUCCESS_STATUSES and res.info.get("replay_miss", 0.0) > 0.0)


def _cheapest(attempts: list[Attempt]) -> Attempt | None:
    ok = [a for a in attempts if a.result.success and np.isfinite(a.result.cost)]
    return min(ok, key=lambda a: a.result.cost) if ok else None


def multistart(tr: Transcription, problem: Problem, paths, fallback_only: bool = False, record=None,
               refine=None):
    """Solve from every labelled path; returns (the cheapest converged Attempt or None, all attempts).
    With ``fallback_only`` a path is tried only while no earlier one has converged.  ``record``
    (a :class:`mintex.problem.trajectory.CheckpointRecorder`) gets the cheapest converged solution so far
    whenever a start changes it, labelled "start <label>".  ``refine`` (a callable giving a finer
    :class:`Transcription`): a start rejected by the heading replay (:func:`replay_rejected`) is solved again
    on that mesh from its own solution, and kept (labelled "<label> refined to N = <n>") if it passes there."""
    import time

    attempts, best = [], None
    for label, path in paths:
        if fallback_only and any(a.result.success for a in attempts):
            break
        t0 = time.perf_counter()
        res = tr.solve(problem.start, problem.goal, tr.guess_from_path(problem.start, problem.goal, path))
        if refine is not None and replay_rejected(res):
            fine = refine()
            again = fine.solve(problem.start, problem.goal, fine.guess_from_trajectory(res.trajectory))
            if again.success:
                label, res = f"{label} refined to N = {fine.N}", again
            else:
                res.message += f"; on N = {fine.N}: {again.message}"
        attempts.append(Attempt(label, res, time.perf_counter() - t0))
        now = _cheapest(attempts)
        if record is not None and now is not best:
            record.add(f"start {label}", lambda now=now: now.result.trajectory)
        best = now
    return best, attempts


def mesh_sweep(transcriptions, problem: Problem, path, record) -> None:
    """Solve the coarse meshes ``transcriptions`` in order, the first from the polyline ``path``, each
    next one from the previous converged solution; each converged solution goes to ``record``
    (a :class:`mintex.problem.trajectory.CheckpointRecorder`) labelled "N=<mesh intervals>".  Converged means
    Ipopt's status: the heading-replay test of :meth:`Transcription.solve` is not applied here (coarse
    meshes fail it by construction; the evaluator's replay scores each checkpoint)."""
    prev = None
    for tr in transcriptions:
        guess = (tr.guess_from_path(problem.start, problem.goal, path) if prev is None
                 else tr.guess_from_trajectory(prev))
        res = tr.solve(problem.start, problem.goal, guess)
        if res.info.get("return_status") in SUCCESS_STATUSES and res.trajectory is not None:
            prev = res.trajectory
            record.add(f"N={tr.N}", lambda traj=prev: traj)


def summary(attempts: list[Attempt]) -> list[dict]:
    """JSON-able one-line-per-start record (label, converged, NLP cost, iterations, wall)."""
    return [{"start": a.label, "converged": a.result.success, "cost": a.result.cost,
             "iterations": a.result.iterations, "wall_s": round(a.wall_s, 4),
             "status": (a.result.message if "rejected" in a.result.message
                        else a.result.info.get("return_status", a.result.message))} for a in attempts]


def failure_message(attempts: list[Attempt]) -> str:
    parts = [f"{a.label}: {a.result.message}" for a in attempts]
    return "no start converged (" + "; ".join(parts) + ")"
