"""The one evaluator: scores every solver's trajectory with the same code.

:func:`evaluate` (a :class:`~mintex.problem.trajectory.Trajectory`) and :func:`score` (a solver's output) give
an :class:`Evaluation`: ``cost`` on the solver's own trajectory, the paper's ``cost_paper`` (its right Riemann
sum on one 512-point grid of the replayed path), the
replay's ``terminal_miss``, ``replay_cost`` and ``flown_cost`` (the heading flown by quadrature:
:mod:`mintex.physics.flight`), ``workspace_excursion``, ``feasible``
(the miss, and the excursion when the box constrains the problem, within ``miss_tol``, default
:func:`miss_tolerance`) and the unweighted residuals L1-L9 (missing
co-states recovered: :func:`recover_costates`).  Every delta is computed on the credited cost
max(``cost``, ``flown_cost``) (:func:`credited_cost`, :func:`relative_gaps`);
:func:`score_checkpoints` scores intermediate answers the same way.

See docs/evaluator.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline, PchipInterpolator, make_interp_spline

from mintex.physics import flight
from mintex.physics.pmp import (
    analytic_costate,
    box_excursion,
    costate_rate,
    hamiltonian_rate,
    interval_rule,
    segment_exposure,
)
from mintex.physics.residuals import LOSS_NAMES, hamiltonian, residual_terms
from mintex.physics.scaling import length_scale, rate_scale, time_scale, units
from mintex.problem import threat
from mintex.problem.spec import Problem, min_pair_distance
from mintex.problem.trajectory import SolverOutput, Trajectory

N_RESIDUAL_POINTS = 512  # the paper's collocation count
# A replayed path ending farther than side / mintex.problem.spec.MISS_TOL_DIVISOR from the goal (or leaving the
# box by more) is infeasible: 0.05 m on the paper's 30 m workspace, the same fraction on any other.
# An answer whose own samples leave a constraining box by more than this fraction of its longer side may still
# be feasible (the miss tolerance bounds its excursion), but it cannot set a trial's best (:func:`may_set_best`):
# a path allowed out of the box by up to the tolerance is cheaper than the box's optimum, so a solver solving a
# grown box would otherwise define everyone's delta.  Exact answers keep their samples in the box to round-off.
BEST_EXCURSION = 1e-6
# rtol of the co-state recovery (DOP853), and its atol in the paper's units: scaled by the problem's units
# (mintex.physics.scaling.units), so exactly this on the paper's problems.
ODE_TOL = 1e-10
# Scoring's budget: quadrature nodes of the replay (a smooth answer of 201 samples takes about 2,000 on the
# paper field) and right-hand-side evaluations of the co-state recovery (a few thousand).  An answer that needs
# more is pathological, and scoring it would stall the run: it fails instead (ScoringBudgetExceeded).  A count,
# not a clock, so that the same answer fails on every machine.
MAX_FLIGHT_NODES = 4_000_000
MAX_RHS_CALLS = 400_000


class ScoringBudgetExceeded(RuntimeError):
    """The replay took more than MAX_FLIGHT_NODES nodes, or the co-state recovery more than MAX_RHS_CALLS."""


def _budgeted(rhs, what: str):
    """``rhs`` that raises ScoringBudgetExceeded after MAX_RHS_CALLS calls."""
    calls = [0]

    def counted(t, y):
        calls[0] += 1
        if calls[0] > MAX_RHS_CALLS:
            raise ScoringBudgetExceeded(f"the {what} took more than {MAX_RHS_CALLS} steps: not scored")
        return rhs(t, y)

    return counted


@dataclass
class Evaluation:
    """Scores of one trajectory (NaN where a number could not be computed)."""

    cost: float = float("nan")
    cost_paper: float = float("nan")
    replay_cost: float = float("nan")
    flown_cost: float = float("nan")
    terminal_miss: float = float("nan")
    tf: float = float("nan")
    workspace_excursion: float = float("nan")
    sample_excursion: float = float("nan")  # metres: how far the solver's own samples leave the box
    feasible: bool = False
    best_eligible: bool = False  # feasible, and (with the box) its samples within BEST_EXCURSION of it
    miss_tol: float = float("nan")  # metres: the tolerance ``feasible`` was decided with
    residuals: dict = field(default_factory=lambda: {k: float("nan") for k in LOSS_NAMES})
    costate_source: str = ""  # "solver" or "recovered"

    @property
    def credited_cost(self) -> float:
        """max(cost, flown_cost), the cost every delta is computed on."""
        c = credited_cost(self.cost, self.flown_cost)
        return float("nan") if c is None else c

    def to_dict(self) -> dict:
        return asdict(self)


def _spline(t, y):
    if t.size >= 4:
        return CubicSpline(t, y, axis=0)
    return make_interp_spline(t, y, k=min(3, t.size - 1), axis=0)


def _monotone(t, y):
    """The shape-preserving (PCHIP) interpolant: it never overshoots its samples, so a heading that jumps at a
    corner does not ring, and a path between samples in the box stays in the box."""
    return PchipInterpolator(t, y, axis=0)


def running_cost(problem: Problem, x1, x2, t):
    return problem.lam + threat.value(problem.field, x1, x2, t)


def trajectory_cost(problem: Problem, traj: Trajectory) -> float:
    """J on the cubic-spline interpolant of the trajectory, Gauss-Legendre per interval."""
    xs = _spline(traj.t, traj.x)
    tq, wq = (q.ravel() for q in interval_rule(traj.t[:-1], traj.t[1:]))
    xq = xs(tq)
    return float(np.sum(wq * running_cost(problem, xq[:, 0], xq[:, 1], tq)))


def paper_cost_flown(problem: Problem, flown: np.ndarray) -> float:
    """The paper's right Riemann sum on the replayed path sampled at N_RESIDUAL_POINTS uniform times
    (``flown``: (N, 3) of t, x1, x2): one grid for every solver, whatever its own sampling."""
    t, x = flown[:, 0], flown[:, 1:]
    return float(np.sum(np.diff(t) * running_cost(problem, x[1:, 0], x[1:, 1], t[1:])))


def replay(problem: Problem, traj: Trajectory, dense: int = 0):
    """Integrate the solver's heading (its samples' PCHIP interpolant) through the true kinematics.

    Returns (terminal_miss, replay_cost, samples) where samples is (dense, 3) of
    (t, x1, x2) when ``dense`` > 0, else None."""
    miss, cost, sol = _flown(problem, traj, dense > 0)
    if sol is None or not dense:
        return miss, cost, None
    return miss, cost, _sampled(sol, traj.tf, dense)


def _flown(problem: Problem, traj: Trajectory, dense: bool):
    """(terminal_miss, replay_cost, the flight or None) of the flown heading (:func:`flight.fly`)."""
    psi = _monotone(traj.t, np.unwrap(traj.psi))
    try:
        fl = flight.fly(problem, psi, traj.t, MAX_FLIGHT_NODES, flight.REL_TOL * length_scale(problem.workspace),
                        flight.REL_TOL * time_scale(problem) * rate_scale(problem))
    except flight.BudgetExceeded:
        raise ScoringBudgetExceeded(f"the replay took more than {MAX_FLIGHT_NODES} quadrature nodes: "
                                    "not scored") from None
    if not (np.all(np.isfinite(fl.end)) and np.isfinite(fl.cost)):
        return float("nan"), float("nan"), None
    miss = float(np.hypot(fl.end[0] - problem.goal[0], fl.end[1] - problem.goal[1]))
    return miss, fl.cost, fl if dense else None


def _sampled(fl, tf: float, n: int) -> np.ndarray:
    """(n, 3) of t, x1, x2: the flown path at n uniform times."""
    ts = np.linspace(0.0, tf, n)
    return np.column_stack([ts, fl.positions(ts)])


def completion_cost(problem: Problem, end, t_end: float) -> float:
    """J of the straight flight at speed v from ``end`` (reached at time ``t_end``) to the goal."""
    return float(segment_exposure(problem, end, problem.xf, t_end))


def workspace_excursion(problem: Problem, points: np.ndarray) -> float:
    """Largest distance of the (k, 2) points outside the workspace box (0 when all are inside)."""
    return float(box_excursion(problem.workspace, points[:, 0], points[:, 1])) if points.size else 0.0


def box_tolerance(workspace) -> float:
    """How far [m] a path's own samples may leave a constraining box and still count as inside it:
    BEST_EXCURSION x the longer side (3e-5 m on the paper's 30 m).  One rule for the evaluator's
    ``best_eligible`` and for every solver's own in-box check (a path that rides a wall, or a pair on one
    wall, keeps its extremal although round-off puts it a few micrometres outside)."""
    return BEST_EXCURSION * length_scale(workspace)


def wall_clearance(workspace, points: np.ndarray) -> float:
    """Least distance of the (k, 2) points from the edges of the workspace box (negative outside).
    A best path with clearance ~0 rides a wall: there the unconstrained co-state equations
    (residuals L5, L6) do not hold, even for the optimum (see :func:`mintex.report.build.interior_trials`).
    NaN for no points."""
    (a, b), (c, d) = workspace
    x = np.asarray(points, float).reshape(-1, 2)
    if not x.size:
        return float("nan")
    return float(np.min([x[:, 0] - a, b - x[:, 0], x[:, 1] - c, d - x[:, 1]]))  # NaN if any point is NaN


def recover_costates(problem: Problem, traj: Trajectory, t: np.ndarray) -> np.ndarray:
    """Co-states at times t for a trajectory that has none: static fields from H = 0 and dH/dpsi = 0,
    p = -(lam + c)/v (cos psi, sin psi); time-varying fields by integrating dp/dt = -grad c backward from
    the same transversality value at tf."""
    v, lam, f = problem.speed, problem.lam, problem.field
    xs, psi = _spline(traj.t, traj.x), _spline(traj.t, np.unwrap(traj.psi))
    if not f.time_varying:
        x, h = xs(t), psi(t)
        return np.column_stack(analytic_costate(lam, v, threat.value(f, x[:, 0], x[:, 1], t), h))
    tf = traj.tf
    xe, he = xs(tf), psi(tf)
    pf = np.array(analytic_costate(lam, v, threat.value(f, xe[0], xe[1], tf), he))

    def rhs(s, p):
        x = xs(s)
        g1, g2 = threat.gradient(f, x[0], x[1], s)
        return list(costate_rate(g1, g2))

    u = units(problem)
    sol = solve_ivp(_budgeted(rhs, "co-state recovery"), (tf, 0.0), pf, method="DOP853", rtol=ODE_TOL,
                    atol=ODE_TOL * u.cost / u.length,
                    t_eval=t[::-1], dense_output=False)
    if not sol.success or sol.y.shape[1] != t.size:
        return np.full((t.size, 2), np.nan)
    return sol.y[:, ::-1].T


def residuals(problem: Problem, traj: Trajectory, n: int = N_RESIDUAL_POINTS):
    """Unweighted L1-L9 on n uniform tau points, and where the co-states came from."""
    tf = traj.tf
    tau = np.linspace(0.0, 1.0, n)
    t = tau * tf
    xs, psi_s = _spline(traj.t, traj.x), _spline(traj.t, np.unwrap(traj.psi))
    if traj.p is not None:
        ps, source = _spline(traj.t, traj.p), "solver"
    else:
        # Recover on a fine grid, then spline it for the derivatives.
        tt = np.linspace(0.0, tf, max(4 * n, traj.t.size))
        ps, source = _spline(tt, recover_costates(problem, traj, tt)), "recovered"
    x, dx = xs(t), xs(t, 1) * tf
    p, dp = ps(t), ps(t, 1) * tf
    psi, dpsi = psi_s(t), psi_s(t, 1) * tf
    f, v = problem.field, problem.speed
    c = threat.value(f, x[:, 0], x[:, 1], t)
    c1, c2 = threat.gradient(f, x[:, 0], x[:, 1], t)
    ct = threat.time_derivative(f, x[:, 0], x[:, 1], t)
    # dH/dtau by the chain rule on the interpolants (exact for the interpolated trajectory).
    dH = hamiltonian_rate(speed=v, tf=tf, c1=c1, c2=c2, ct=ct, dx1=dx[:, 0], dx2=dx[:, 1], p1=p[:, 0],
                          p2=p[:, 1], dp1=dp[:, 0], dp2=dp[:, 1], dpsi=dpsi, u1=np.cos(psi), u2=np.sin(psi))
    terms = residual_terms(
        lam=problem.lam, speed=v, time_varying=f.time_varying, tau=tau, tf=tf,
        x1=x[:, 0], x2=x[:, 1], psi=psi, p1=p[:, 0], p2=p[:, 1], dx1=dx[:, 0], dx2=dx[:, 1],
        dp1=dp[:, 0], dp2=dp[:, 1], dH=dH, c=c, c1=c1, c2=c2, ct=ct,
        x0=problem.x0, xf=problem.xf)
    # L8/L9 on the solver's own end points, not on the interpolant's.
    terms["L8"] = float(np.sum((traj.x[0] - problem.x0) ** 2))
    terms["L9"] = float(np.sum((traj.x[-1] - problem.xf) ** 2))
    return {k: float(terms[k]) for k in LOSS_NAMES}, source


def miss_tolerance(workspace) -> float:
    """The default feasibility tolerance [m]: the workspace's longer side / MISS_TOL_DIVISOR (exactly 0.05 for
    the paper's [-15, 15]^2), which is also the least start-goal distance the spec accepts."""
    return min_pair_distance(workspace)


def evaluate(problem: Problem, traj: Trajectory | None, miss_tol: float | None = None) -> Evaluation:
    """Score one trajectory; an unusable one gives NaNs and ``feasible = False``.  ``miss_tol``
    [m] bounds the replay's terminal miss and, when ``problem.box_constraint``, the workspace
    excursion (default :func:`miss_tolerance`)."""
    ev = _blank(problem, miss_tol)
    if traj is None or traj.check() is not None:
        return ev
    sol = _flight(problem, traj, ev)
    if sol is not None:
        ev.cost_paper = paper_cost_flown(problem, _sampled(sol, traj.tf, N_RESIDUAL_POINTS))
    ev.residuals, ev.costate_source = residuals(problem, traj)
    return ev


def _blank(problem: Problem, miss_tol: float | None) -> Evaluation:
    """An empty Evaluation with its tolerance (default :func:`miss_tolerance`)."""
    return Evaluation(miss_tol=miss_tolerance(problem.workspace) if miss_tol is None else float(miss_tol))


def _flight(problem: Problem, traj: Trajectory, ev: Evaluation):
    """Fill ``ev``'s cost, replay, flown cost, excursion and feasibility (``ev.miss_tol`` set); returns the
    replay's dense solution (None where the integration failed)."""
    ev.tf = traj.tf
    ev.cost = trajectory_cost(problem, traj)
    ev.terminal_miss, ev.replay_cost, sol = _flown(problem, traj, dense=True)
    replayed = None if sol is None else _sampled(sol, traj.tf, 2048)
    if replayed is not None and np.isfinite(ev.replay_cost):
        ev.flown_cost = ev.replay_cost + completion_cost(problem, replayed[-1, 1:], traj.tf)
    dense = _monotone(traj.t, traj.x)(np.linspace(0.0, traj.tf, 2048))
    pts = [traj.x, dense] + ([replayed[:, 1:]] if replayed is not None else [])
    ev.workspace_excursion = workspace_excursion(problem, np.vstack(pts))
    ev.sample_excursion = workspace_excursion(problem, traj.x)
    # The box counts only where it constrains the problem; without it (the paper's formulation) the
    # excursion is still recorded but a path may leave the box.
    ev.feasible = bool(np.isfinite(ev.terminal_miss) and ev.terminal_miss <= ev.miss_tol
                       and (ev.workspace_excursion <= ev.miss_tol or not problem.box_constraint))
    ev.best_eligible = ev.feasible and (not problem.box_constraint
                                        or ev.sample_excursion <= box_tolerance(problem.workspace))
    return sol


def replay_check(problem: Problem, traj: Trajectory | None, miss_tol: float | None = None) -> Evaluation:
    """:func:`evaluate` without the residuals and the paper's cost (they stay NaN): the feasibility
    and credited cost of an answer, for a solver choosing among its own answers (one past the scoring budget
    is infeasible)."""
    ev = _blank(problem, miss_tol)
    if traj is not None and traj.check() is None:
        try:
            _flight(problem, traj, ev)
        except ScoringBudgetExceeded:
            return _blank(problem, miss_tol)
    return ev


def score(problem: Problem, output: SolverOutput, miss_tol: float | None = None) -> Evaluation:
    """Evaluate a solver's output; a failed solve is never feasible."""
    ev = evaluate(problem, output.trajectory, miss_tol)
    if output.status != "ok":
        ev.feasible = False
    return ev


def score_checkpoints(problem: Problem, output: SolverOutput, miss_tol: float | None = None,
                      final: Evaluation | None = None) -> list[dict]:
    """Score a solver's intermediate answers (``output.checkpoints``) with :func:`replay_check` (the same
    flight, costs and feasibility as :func:`evaluate`; a record needs no residuals), then its final answer
    as the last one (label "final", at ``info["cpu_s"]``, never feasible unless the output is ``ok``; ``final``:
    the output's own evaluation, when the caller has it, instead of flying it again).
    Each: {label, cpu_s, cost, flown_cost, terminal_miss, feasible}; empty when it has no answer."""
    def record(label, cpu_s, ev):
        return {"label": label, "cpu_s": None if cpu_s is None else float(cpu_s), "cost": ev.cost,
                "flown_cost": ev.flown_cost, "terminal_miss": ev.terminal_miss, "feasible": ev.feasible}

    out = [record(c.label, c.cpu_s, replay_check(problem, c.trajectory, miss_tol))
           for c in getattr(output, "checkpoints", None) or []]
    if output.trajectory is not None:
        ev = final if final is not None else replay_check(problem, output.trajectory, miss_tol)
        out.append(record("final", (output.info or {}).get("cpu_s"), replace(
            ev, feasible=ev.feasible and output.status == "ok")))
    return out


def credited_cost(cost, flown_cost):
    """max(own cost, flown cost): what a delta is computed on (NaN/None when either is missing)."""
    if cost is None or flown_cost is None:
        return None
    return float(np.fmax(cost, flown_cost)) if np.isfinite(cost) and np.isfinite(flown_cost) else float("nan")


def may_set_best(row: dict) -> bool:
    """Whether a result row (or an :meth:`Evaluation.to_dict`) may set a trial's best: ok, feasible and
    best-eligible (:data:`BEST_EXCURSION`).  A row scored before that rule has no ``best_eligible``: its
    feasibility stands."""
    if row.get("status", "ok") != "ok" or not row.get("feasible"):
        return False
    eligible = row.get("best_eligible")
    return True if eligible is None else bool(eligible)


def relative_gaps(costs, feasible, reference: float | None = None) -> np.ndarray:
    """delta_k = (J_k - J_best) / J_best with J_best the least feasible cost (and
    ``reference`` when given); NaN where no feasible cost exists or J_k is NaN.
    Pass credited costs (:func:`credited_cost`): that is how every delta in mintex is defined."""
    costs = np.asarray(costs, dtype=float)
    ok = np.asarray(feasible, dtype=bool) & np.isfinite(costs)
    pool = list(costs[ok]) + ([reference] if reference is not None and np.isfinite(reference) else [])
    if not pool:
        return np.full(costs.shape, np.nan)
    best = min(pool)
    return (costs - best) / best


def trajectory_table(problem: Problem, traj: Trajectory) -> dict[str, np.ndarray]:
    """Columns for the trajectory CSV (the paper authors' analysis scripts read these names)."""
    p = traj.p if traj.p is not None else recover_costates(problem, traj, traj.t)
    c = threat.value(problem.field, traj.x[:, 0], traj.x[:, 1], traj.t)
    v, psi = problem.speed, traj.psi
    n = traj.t.size
    return {
        "time": traj.t, "tau": traj.t / traj.tf, "x1": traj.x[:, 0], "x2": traj.x[:, 1], "psi": psi,
        "p1": p[:, 0], "p2": p[:, 1],
        "hamiltonian": hamiltonian(problem.lam, v, c, p[:, 0], p[:, 1], psi),
        "control_constraint": v * (-p[:, 0] * np.sin(psi) + p[:, 1] * np.cos(psi)),
        "threat": c,
        "x0": np.full(n, problem.start[0]), "y0": np.full(n, problem.start[1]),
        "xf": np.full(n, problem.goal[0]), "yf": np.full(n, problem.goal[1]),
    }
