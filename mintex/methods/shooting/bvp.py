"""A collocation polish of a whole guessed extremal: ``scipy.integrate.solve_bvp`` on the PMP system.

The unknowns are the states and co-states y = (x1, x2, p1, p2) on the normalized time tau = t / tf
in [0, 1], with tf an unknown parameter:

    dx/dtau = tf v u,  u = -p / |p|   (psi = atan2(-p2, -p1), stationarity: dH/dpsi = 0)
    dp/dtau = -tf grad c(x, tau tf)
    x(0) = start,  x(1) = goal,  H(1) = (lam + c(goal, tf) - v |p(1)|) / (lam + level) = 0

(4 + 1 conditions for 4 states and 1 parameter; H(tf) = 0 is free final time's transversality, and
on static fields H stays 0 along any solution).  The guess is a trajectory's x, p and tf on its own
samples (``pinn-shooting`` passes its PINN's), so the whole path informs the solve, not p(0) alone:
collocation does not amplify an error of p(0) as single shooting does.  Jacobians are exact
(:func:`mintex.problem.threat.second_derivatives`).  The physics is :mod:`mintex.physics.pmp`'s.

See docs/shooting.md (``pinn-shooting``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_bvp

from mintex.physics.pmp import costate_hamiltonian, costate_rate, costate_velocity
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory


@dataclass
class BvpResult:
    ok: bool
    message: str
    trajectory: Trajectory | None = None
    tf: float = float("nan")
    nodes: int = 0  # mesh nodes at the end
    iterations: int = 0
    max_residual: float = float("nan")  # solve_bvp's largest relative collocation residual


def unit_jacobian(p1, p2, speed):
    """d(-v p/|p|)/dp per node: -v (I/|p| - p p^T/|p|^3) as (2, 2, m)."""
    r = np.hypot(p1, p2)
    r3 = r ** 3
    return -speed * np.array([[1.0 / r - p1 * p1 / r3, -p1 * p2 / r3],
                              [-p1 * p2 / r3, 1.0 / r - p2 * p2 / r3]])


def polish_bvp(problem: Problem, guess: Trajectory, *, nodes: int = 101, tol: float = 1e-6,
               max_nodes: int = 20000, n_out: int = 501) -> BvpResult:
    """Solve the PMP boundary value problem from ``guess`` (which must carry co-states): its samples
    at ``nodes`` times evenly spaced in tau, solve_bvp with relative tolerance ``tol`` (its ``bc_tol``
    too) and at most ``max_nodes`` nodes.  The answer is sampled at ``n_out`` points uniform in tau."""
    if guess.p is None:
        return BvpResult(False, "the guess has no co-states")
    f, v, lam = problem.field, problem.speed, problem.lam
    h_unit = lam + f.level  # H is scaled by the field's level of running cost
    tf0 = float(guess.tf)
    tau0 = np.linspace(0.0, 1.0, max(int(nodes), 3))
    t0 = tau0 * tf0
    y0 = np.vstack([np.interp(t0, guess.t, guess.x[:, 0]), np.interp(t0, guess.t, guess.x[:, 1]),
                    np.interp(t0, guess.t, guess.p[:, 0]), np.interp(t0, guess.t, guess.p[:, 1])])
    if not (np.all(np.isfinite(y0)) and np.all(np.hypot(y0[2], y0[3]) > 0) and tf0 > 0):
        return BvpResult(False, "the guess has non-finite or zero co-states, or tf <= 0")

    def fun(tau, y, prm):
        tf = prm[0]
        c1, c2 = threat.gradient(f, y[0], y[1], tau * tf)
        return tf * np.vstack([*costate_velocity(v, y[2], y[3]), *costate_rate(c1, c2)])

    def fun_jac(tau, y, prm):
        tf, m = prm[0], tau.size
        t = tau * tf
        _, (c1, c2), (c11, c12, c22), _, (ct1, ct2), _ = threat.second_derivatives(f, y[0], y[1], t)
        u1, u2 = costate_velocity(v, y[2], y[3])
        dfdy = np.zeros((4, 4, m))
        dfdy[0:2, 2:4] = tf * unit_jacobian(y[2], y[3], v)
        dfdy[2:4, 0:2] = -tf * np.array([[c11, c12], [c12, c22]])
        dfdp = np.empty((4, 1, m))
        dfdp[:, 0] = np.vstack([u1, u2, -c1 - t * ct1, -c2 - t * ct2])  # d/dtf of tf * rhs(x, tau tf)
        return dfdy, dfdp

    def bc(ya, yb, prm):
        tf = prm[0]
        c = threat.value(f, yb[0], yb[1], tf)
        return np.array([ya[0] - problem.x0[0], ya[1] - problem.x0[1], yb[0] - problem.xf[0],
                         yb[1] - problem.xf[1], costate_hamiltonian(lam, v, c, yb[2], yb[3]) / h_unit])

    def bc_jac(ya, yb, prm):
        tf = prm[0]
        c, (c1, c2), _, ct, _, _ = threat.second_derivatives(f, yb[:1], yb[1:2], np.array([tf]))
        r = np.hypot(yb[2], yb[3])
        dya, dyb, dp = np.zeros((5, 4)), np.zeros((5, 4)), np.zeros((5, 1))
        dya[0, 0] = dya[1, 1] = dyb[2, 0] = dyb[3, 1] = 1.0
        dyb[4] = np.array([c1[0], c2[0], -v * yb[2] / r, -v * yb[3] / r]) / h_unit
        dp[4, 0] = ct[0] / h_unit
        return dya, dyb, dp

    with np.errstate(all="ignore"):
        try:
            sol = solve_bvp(fun, bc, tau0, y0, p=[tf0], fun_jac=fun_jac, bc_jac=bc_jac, tol=tol,
                            bc_tol=tol, max_nodes=max_nodes)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            return BvpResult(False, f"solve_bvp raised: {exc}")
    tf = float(sol.p[0])
    res = BvpResult(bool(sol.success), sol.message, tf=tf, nodes=int(sol.x.size), iterations=int(sol.niter),
                    max_residual=float(np.max(sol.rms_residuals)) if sol.rms_residuals.size else float("nan"))
    if not sol.success:
        return res
    if not (np.isfinite(tf) and tf > 0):
        res.ok, res.message = False, f"solve_bvp converged to tf = {tf:g}"
        return res
    tau = np.linspace(0.0, 1.0, n_out)
    y = sol.sol(tau)
    psi = np.unwrap(np.arctan2(-y[3], -y[2]))
    res.trajectory = Trajectory(tau * tf, y[:2].T.copy(), psi, y[2:4].T.copy())
    return res
