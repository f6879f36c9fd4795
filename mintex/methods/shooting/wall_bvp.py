"""Wall-riding extremals of any field, time-varying ones included: one multi-phase boundary value problem.

A path that rides K walls of the workspace box is a chain

    interior arc 0 -> boundary arc 1 -> interior arc 1 -> ... -> boundary arc K -> interior arc K

- interior arc j on [a_j, b_j] (a_0 = 0, b_K = tf): the PMP system x' = -v p/|p|, p' = -grad c(x, t);
- boundary arc k on wall w_k from its entry time T_k to its exit time S_k: heading sigma_k e_k (along
  the wall at speed v), x(t) = x(T_k) + sigma_k v (t - T_k) e_k;
- the junctions are tangential (a first-order state constraint with a continuous control): at an entry
  x is on the wall and n . p = 0; at an exit the interior arc leaves along sigma_k e_k with
  |p| = (lam + c - H)/v;
- H = lam + c - v |p| is continuous at every junction, and along a boundary arc dH/dt = dc/dt (the
  constraint does not depend on t): H(S_k) = H(T_k) + int_T^S dc/dt (x(t), t) dt;
- x(0) = start, x(tf) = goal and H(tf) = 0 (free final time).

The K + 1 interior arcs are stacked on one normalised time tau in [0, 1]; the junction times and tf
are parameters: one ``scipy.integrate.solve_bvp`` of 4 (K + 1) states and 2 K + 1 parameters with
6 K + 5 boundary conditions (2 at the start, 6 per boundary arc, 3 at the goal), exact Jacobians of
the arcs' right-hand sides.  Collocation does not amplify an error of p(0) as single shooting does, so a
rough seed serves: a guessed path's stretches along the walls (:func:`chains`: an interior extremal that
crosses a wall, the fast-marching path in the box, a PINN's answer) give the walls, directions and
junction times.  On static fields H = 0 throughout and the conditions are those of
:mod:`mintex.methods.shooting.wall_arcs`' chains.

The returned trajectory's co-states are the interior arcs' and, on the boundary arcs,
p = -(lam + c - H)/v sigma e (H and dH/dpsi = 0 hold there; p' = -grad c does not: the constraint's
multiplier takes up its normal part).  See docs/shooting.md (wall-riding extremals of time-varying fields).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_bvp

from mintex.methods.shooting.bvp import unit_jacobian
from mintex.methods.shooting.wall_geometry import geometry, joined, ride, ride_samples
from mintex.methods.shooting.wall_seeded import stretches
from mintex.physics.evaluate import box_tolerance, replay_check, wall_clearance
from mintex.physics.pmp import analytic_costate, costate_velocity
from mintex.problem import threat
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory


@dataclass(frozen=True)
class ChainOptions:
    """The settings of the multi-phase solve (``shooting-scipy``'s and ``pinn-shooting``'s ``wall_bvp_*``)."""

    nodes: int = 41  # initial mesh nodes of each interior arc
    tol: float = 1e-6  # solve_bvp's tol and bc_tol
    max_nodes: int = 4000  # solve_bvp's mesh cap
    margins: tuple = (0.01, 0.04)  # a guess's wall stretches: within this fraction of the box's longer side
    max_walls: int = 2  # most boundary arcs of one chain
    max_chains: int = 8  # most distinct chains solved per pair
    n_out: int = 501  # samples of the returned trajectory


@dataclass(frozen=True)
class Chain:
    """The walls, directions (+1: along e) and junction times (T_1, S_1, ..., T_K, S_K) of a chain (K = 0:
    an interior extremal)."""

    walls: tuple
    sigma: tuple
    times: tuple

    def key(self, tf: float):
        return self.walls, self.sigma, tuple(np.round(np.asarray(self.times) / (0.05 * tf)).astype(int))


def chains(problem: Problem, guess: Trajectory, o: ChainOptions = ChainOptions(),
           interior: bool = True) -> list[tuple[Chain, Trajectory]]:
    """The chains a guess seeds, each with its own guess: the guess itself as the interior chain (K = 0;
    not with ``interior=False``, for a guess that is already an extremal), and every run of 1 .. ``max_walls``
    consecutive wall stretches of it (one set per margin), the
    stretches' samples snapped onto their walls and the whole path flown again at speed v
    (:func:`path_guess`), whose times at the stretches' ends are the junction times."""
    box = geometry(problem)
    x = np.asarray(guess.x, float)
    out = [(Chain((), (), ()), guess)] if interior else []
    for frac in (o.margins if o.max_walls > 0 else ()):
        runs = stretches(problem, x, frac * box.size)
        runs = [(w, i, j) for w, i, j in runs if 0 < i <= j < len(x) - 1]
        for a in range(len(runs)):
            for b in range(a + 1, min(a + o.max_walls, len(runs)) + 1):
                part = runs[a:b]
                if not all(part[k + 1][1] > part[k][2] for k in range(len(part) - 1)):
                    continue
                snapped = x.copy()
                for w, i, j in part:
                    d = (snapped[i:j + 1] - box.org[w]) @ box.inward[w]
                    snapped[i:j + 1] -= d[:, None] * box.inward[w][None, :]
                g = path_guess(problem, snapped)
                if g.t.size != x.shape[0]:  # samples merged by the snapping: keep the guess simple
                    continue
                sig = tuple(1 if box.e[w] @ (snapped[j] - snapped[i]) >= 0 else -1 for w, i, j in part)
                times = tuple(float(g.t[n]) for _, i, j in part for n in (i, j))
                out.append((Chain(tuple(r[0] for r in part), sig, times), g))
    return out


def path_guess(problem: Problem, x: np.ndarray) -> Trajectory:
    """A polyline (m, 2) flown at speed v as a guess, with the co-states of H = 0 along it."""
    x = np.asarray(x, float)
    seg = np.linalg.norm(np.diff(x, axis=0), axis=1)
    t = np.r_[0.0, np.cumsum(seg)] / problem.speed
    keep = np.r_[True, seg > 1e-9 * max(1.0, float(seg.sum()))]
    t, x = t[keep], x[keep]
    d = np.gradient(x, t, axis=0)
    psi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    c = threat.value(problem.field, x[:, 0], x[:, 1], t)
    return Trajectory(t, x, psi, np.column_stack(analytic_costate(problem.lam, problem.speed, c, psi)))


class _System:
    """The BVP of one chain: right-hand sides, their Jacobians and the boundary conditions."""

    def __init__(self, problem: Problem, chain: Chain):
        self.pb, self.ch, self.K = problem, chain, len(chain.walls)
        self.box = geometry(problem)
        self.h_unit = problem.lam + problem.field.level
        self.p_unit = self.h_unit / problem.speed

    # The parameters q are the segments' durations: exp(q) of the interior arcs (so > 0), q^2 of the boundary
    # arcs (>= 0; 0 is a touch point): every solution has its junctions in order.
    @staticmethod
    def durations(q):
        q = np.asarray(q, float)
        return np.where(np.arange(q.size) % 2 == 0, np.exp(np.minimum(q, 50.0)), q * q)

    @staticmethod
    def duration_rates(q):
        q = np.asarray(q, float)
        return np.where(np.arange(q.size) % 2 == 0, np.exp(np.minimum(q, 50.0)), 2.0 * q)

    def edges(self, q):
        """(0, T_1, S_1, ..., T_K, S_K, tf)."""
        return np.r_[0.0, np.cumsum(self.durations(q))]

    @staticmethod
    def parameters(edges):
        """q of the edges (None where an interior arc has no positive duration)."""
        d = np.diff(np.asarray(edges, float))
        if np.any(d[0::2] <= 0):
            return None
        return np.where(np.arange(d.size) % 2 == 0, np.log(np.maximum(d, 1e-300)), np.sqrt(np.maximum(d, 0.0)))

    def fun(self, tau, y, prm):
        f, v, out = self.pb.field, self.pb.speed, np.empty_like(y)
        e = self.edges(prm)
        for j in range(self.K + 1):
            a, b = e[2 * j], e[2 * j + 1]
            r = slice(4 * j, 4 * j + 4)
            c1, c2 = threat.gradient(f, y[4 * j], y[4 * j + 1], a + tau * (b - a))
            out[r] = (b - a) * np.vstack([*costate_velocity(v, y[4 * j + 2], y[4 * j + 3]), -c1, -c2])
        return out

    def fun_jac(self, tau, y, prm):
        f, v, m, n = self.pb.field, self.pb.speed, tau.size, y.shape[0]
        dfdy, dfde = np.zeros((n, n, m)), np.zeros((n, prm.size, m))  # dfde[:, i - 1]: d/d edge i
        e = self.edges(prm)
        for j in range(self.K + 1):
            a, b = e[2 * j], e[2 * j + 1]
            d, r = b - a, slice(4 * j, 4 * j + 4)
            x1, x2, p1, p2 = y[4 * j:4 * j + 4]
            _, (c1, c2), (c11, c12, c22), _, (ct1, ct2), _ = threat.second_derivatives(f, x1, x2, a + tau * d)
            dfdy[4 * j:4 * j + 2, 4 * j + 2:4 * j + 4] = d * unit_jacobian(p1, p2, v)
            dfdy[4 * j + 2:4 * j + 4, 4 * j:4 * j + 2] = -d * np.array([[c11, c12], [c12, c22]])
            g = np.vstack([*costate_velocity(v, p1, p2), -c1, -c2])
            gt = np.vstack([0 * tau, 0 * tau, -ct1, -ct2])
            dfde[r, 2 * j] = g + d * tau * gt  # d/db_j
            if j > 0:
                dfde[r, 2 * j - 1] = -g + d * (1.0 - tau) * gt  # d/da_j
        # edge i = sum of the durations l < i: d/dq_l = rate_l * sum over the edges after l
        later = np.cumsum(dfde[:, ::-1], axis=1)[:, ::-1]
        return dfdy, later * self.duration_rates(prm)[None, :, None]

    def hamiltonian(self, x, p, t):
        c = float(threat.value(self.pb.field, x[0], x[1], t))
        return self.pb.lam + c - self.pb.speed * float(np.hypot(p[0], p[1]))

    def exit_state(self, k, xe, pe, T, S):
        """(x, p, H) at the exit of boundary arc k (0-based) entered at (xe, pe) at T and left at S."""
        w, s = self.ch.walls[k], self.ch.sigma[k]
        xo = xe + (S - T) * s * self.pb.speed * self.box.e[w]
        h = self.hamiltonian(xe, pe, T) + ride(self.pb, w, s, xe, T, S)[1]
        mag = (self.pb.lam + float(threat.value(self.pb.field, xo[0], xo[1], S)) - h) / self.pb.speed
        return xo, -mag * s * self.box.e[w], h

    def bc(self, ya, yb, q):
        pb, box = self.pb, self.box
        prm = self.edges(q)[1:]
        res = [ya[0] - pb.x0[0], ya[1] - pb.x0[1]]
        for k in range(self.K):
            w = self.ch.walls[k]
            xe, pe = yb[4 * k:4 * k + 2], yb[4 * k + 2:4 * k + 4]
            xo, po, _ = self.exit_state(k, xe, pe, prm[2 * k], prm[2 * k + 1])
            res += [(xe - box.org[w]) @ box.inward[w], (pe @ box.inward[w]) / self.p_unit]
            res += [*(ya[4 * k + 4:4 * k + 6] - xo), *((ya[4 * k + 6:4 * k + 8] - po) / self.p_unit)]
        K4 = 4 * self.K
        res += [yb[K4] - pb.xf[0], yb[K4 + 1] - pb.xf[1],
                self.hamiltonian(yb[K4:K4 + 2], yb[K4 + 2:K4 + 4], prm[-1]) / self.h_unit]
        return np.array(res)

    def initial(self, guess: Trajectory, nodes: int):
        """(tau, y (4 (K + 1), nodes), prm) from the guess: its positions (clipped into the box) and co-states
        at each interior arc's times."""
        tf = float(guess.t[-1])
        e = np.array([0.0, *self.ch.times, tf])
        prm = self.parameters(e)
        tau = np.linspace(0.0, 1.0, nodes)
        (a1, b1), (a2, b2) = self.pb.workspace
        p = guess.p
        if p is None:
            c = threat.value(self.pb.field, guess.x[:, 0], guess.x[:, 1], guess.t)
            p = np.column_stack(analytic_costate(self.pb.lam, self.pb.speed, c, guess.psi))
        y = []
        for j in range(self.K + 1):
            a, b = e[2 * j], e[2 * j + 1]
            t = a + tau * (b - a)
            y += [np.clip(np.interp(t, guess.t, guess.x[:, 0]), a1, b1),
                  np.clip(np.interp(t, guess.t, guess.x[:, 1]), a2, b2),
                  np.interp(t, guess.t, p[:, 0]), np.interp(t, guess.t, p[:, 1])]
        return tau, np.vstack(y), prm


def solve_chain(problem: Problem, guess: Trajectory, chain: Chain, o: ChainOptions = ChainOptions()):
    """(trajectory, why not, solve_bvp's largest relative residual): the chain's extremal from the guess, or
    None and the reason."""
    sysm = _System(problem, chain)
    tau, y0, prm0 = sysm.initial(guess, o.nodes)
    if prm0 is None:
        return None, "the guess's junction times are out of order", np.nan
    if not np.all(np.isfinite(y0)) or np.any(np.hypot(y0[2::4], y0[3::4]) == 0):
        return None, "the guess has non-finite or zero co-states", np.nan
    with np.errstate(all="ignore"):
        try:
            sol = solve_bvp(sysm.fun, sysm.bc, tau, y0, p=prm0, fun_jac=sysm.fun_jac, tol=o.tol, bc_tol=o.tol,
                            max_nodes=o.max_nodes)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            return None, f"solve_bvp raised: {exc}", np.nan
    if not sol.success:
        return None, f"solve_bvp: {sol.message}", np.nan
    edges = sysm.edges(sol.p)
    if not np.all(np.isfinite(edges)):
        return None, "the junction times are not finite", np.nan
    for k, (w, s) in enumerate(zip(chain.walls, chain.sigma)):  # arrives heading along sigma e, not against it
        pe = sol.sol(1.0)[4 * k + 2:4 * k + 4]
        if not -s * float(sysm.box.e[w] @ pe) > 0:
            return None, "a boundary arc is entered heading the other way", np.nan
    res = float(np.max(sol.rms_residuals)) if sol.rms_residuals.size else np.nan
    return _trajectory(sysm, sol, edges, o.n_out), "", res


def _trajectory(sysm: _System, sol, edges, n_out: int) -> Trajectory:
    pb, K = sysm.pb, sysm.K
    tf = edges[-1]
    pieces = []
    for j in range(K + 1):
        a, b = edges[2 * j], edges[2 * j + 1]
        tau = np.linspace(0.0, 1.0, max(20, int(n_out * (b - a) / tf)))
        y = sol.sol(tau)[4 * j:4 * j + 4]
        pieces.append((a + tau * (b - a), y[:2].T, y[2:].T))
        if j < K and edges[2 * j + 2] > b:  # the boundary arc k = j
            w, s = sysm.ch.walls[j], sysm.ch.sigma[j]
            S = edges[2 * j + 2]
            xe = y[:2, -1]
            pieces.append(ride_samples(pb, w, s, xe, b, S, sysm.hamiltonian(xe, y[2:, -1], b),
                                       max(10, int(n_out * (S - b) / tf))))
    return joined(pieces, tf)


@dataclass
class Found:
    """A converged extremal of :func:`wall_chains`."""

    cost: float  # the evaluator's credited cost
    trajectory: Trajectory
    chain: Chain
    label: str  # the guess it comes from
    residual: float  # solve_bvp's largest relative collocation residual


def wall_chains(problem: Problem, guesses: list, o: ChainOptions = ChainOptions()):
    """The extremals the guesses seed, interior (K = 0) and wall-riding: (list of :class:`Found`, cheapest
    first, each in the box to within :func:`mintex.physics.evaluate.box_tolerance` where the box constrains and
    feasible on the evaluator's replay; the number of chains solved).  ``guesses``: (label, trajectory,
    interior) triples, ``interior`` false for a guess that is already an extremal (its wall chains only);
    the first ``max_chains`` distinct chains in the guesses' order are solved."""
    seen, todo = set(), []
    for n, (label, guess, interior) in enumerate(guesses):
        for ch, g in chains(problem, guess, o, interior):
            k = ch.key(float(g.t[-1])) if ch.walls else n
            if k not in seen and len(todo) < o.max_chains:
                seen.add(k)
                todo.append((ch, g, label))
    found, eps = [], box_tolerance(problem.workspace)
    for ch, g, label in todo:
        traj, _, res = solve_chain(problem, g, ch, o)
        if traj is None or traj.check():
            continue
        if problem.box_constraint and not wall_clearance(problem.workspace, traj.x) >= -eps:
            continue
        ev = replay_check(problem, traj)
        if ev.feasible:
            found.append(Found(float(ev.credited_cost), traj, ch, label, res))
    found.sort(key=lambda r: r.cost)
    return found, len(todo)


def bulge_guess(problem: Problem, a: float, n: int = 101) -> Trajectory:
    """The parabolic bulge of height a |xf - x0| to the left of the start-goal line (a = 0: the line),
    flown at speed v (:func:`path_guess`)."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    d = problem.xf - problem.x0
    normal = np.array([-d[1], d[0]])
    return path_guess(problem, problem.x0 + s * d + a * 4.0 * s * (1.0 - s) * normal)
