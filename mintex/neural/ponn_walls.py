"""``ponn``'s wall-riding extremals: the path split at its tangential junctions into constrained-expression arcs.

A path that rides walls w_1 .. w_K of the box (K <= 2) is a chain: interior arc -> boundary arc on w_1 ->
interior arc -> ... -> boundary arc on w_K -> interior arc; a start (goal) on w_1 (w_K) begins (ends) the chain
with its boundary arc.  The junctions are tangential (a first-order state constraint with a continuous
heading).  Each interior arc is its own ponn problem, its ends fixed by the constrained expressions at the
start, the goal or a wall point P_k(s); boundary arc k is flown along its wall at v, heading sigma_k e_k,
from s_in_k to s_out_k.  The junction unknowns z solve the junction conditions F(z) = 0:

- static fields (z = the free s_in_k, s_out_k): H = 0 along the whole path, so each interior arc is ponn's
  free-time problem between its ends, and F = n . u at each end of an interior arc on a wall (the heading
  along the wall there);
- time-varying fields (z adds H_in_k, H at each boundary arc's start): interior arc j starts where the
  chain has got to in time (t0 = the previous boundary arc's exit time) and ends with H_d(1) = the next
  H_in (H(tf) = 0 for the last); along a wall dH/dt = dc/dt, so F adds, per boundary arc, H's continuity
  at its exit: (H_d(0) of the next arc - H_in - int dc/dt along the wall) / (lam + level), or, where
  the chain ends on the wall at the goal, (H_in + int dc/dt) / (lam + level) = H(tf) = 0.

F is solved by Newton's method with a finite-difference Jacobian updated by Broyden's rule; every
evaluation solves the chain's arcs by ponn's Levenberg-Marquardt, warm-started from the last ones (same
mesh, new ends).  The arcs are the multi-segment route of the Theory of Functional Connections with the
junctions as an outer root-find, not one stacked least squares: each arc keeps ponn's banded solver.
Seeds: the wall stretches (:func:`mintex.methods.shooting.wall_seeded.stretches`) of the fast-marching path
in the box and of ponn's converged starts that leave it; chains over more than two walls are not sought.
See docs/pinn.md (``ponn``, wall arcs).
"""

from __future__ import annotations

import math

import numpy as np

from mintex.methods.shooting.wall_geometry import geometry, joined, ride, ride_samples
from mintex.methods.shooting.wall_seeded import stretches

MARGINS = (0.01, 0.04)  # a path's wall stretches: within these fractions of the box's longer side


def seeds(problem, x: np.ndarray, max_walls: int = 2) -> list[dict]:
    """The chains the path x (m, 2) seeds: every run of 1 .. ``max_walls`` consecutive wall stretches of it
    (per margin), a stretch at the path's start (end) only where the start (goal) lies on that wall; each
    with the path's pieces between the stretches as its interior arcs' initial polylines."""
    box = geometry(problem)
    tol = 1e-9 * box.size
    m, out = len(x), []
    for frac in MARGINS:
        runs = []
        for w, i, j in stretches(problem, x, frac * box.size):
            e, org, n = box.e[w], box.org[w], box.inward[w]
            off_start, off_goal = abs(n @ (problem.x0 - org)) > tol, abs(n @ (problem.xf - org)) > tol
            if (i == 0 and off_start) or (j == m - 1 and off_goal):
                continue
            s_in, s_out = (float(np.clip(e @ (x[k] - org), *box.span[w])) for k in (i, j))
            along = s_out - s_in if s_out != s_in else float(e @ (x[min(j + 1, m - 1)] - x[max(i - 1, 0)]))
            runs.append((w, 1 if along >= 0 else -1, s_in, s_out, i, j))
        for a in range(len(runs)):
            for b in range(a + 1, min(a + max_walls, len(runs)) + 1):
                part = runs[a:b]
                if not all(part[k + 1][4] > part[k][5] for k in range(len(part) - 1)):
                    continue
                pts = [box.org[r[0]] + r[2] * box.e[r[0]] for r in part], \
                    [box.org[r[0]] + r[3] * box.e[r[0]] for r in part]
                polys = []
                if part[0][4] > 0:
                    polys.append(np.vstack([x[:part[0][4]], pts[0][0]]))
                for k in range(len(part) - 1):
                    polys.append(np.vstack([pts[1][k], x[part[k][5] + 1:part[k + 1][4]], pts[0][k + 1]]))
                if part[-1][5] < m - 1:
                    polys.append(np.vstack([pts[1][-1], x[part[-1][5] + 1:]]))
                out.append({"walls": [r[0] for r in part], "sigma": [r[1] for r in part],
                            "s_in": [r[2] for r in part], "s_out": [r[3] for r in part],
                            "start_on": part[0][4] == 0, "goal_on": part[-1][5] == m - 1, "polys": polys})
    return out


class WallArcs:
    """The junction conditions of the wall-riding chains of ``problem`` solved with ``solver``'s arcs (``core``
    is :mod:`mintex.neural.ponn_core`)."""

    def __init__(self, solver, core, problem, basis):
        self.solver, self.core, self.pb, self.basis = solver, core, problem, basis
        self.free = problem.with_box_constraint(False)
        self.box = geometry(problem)
        self.tv = problem.field.time_varying
        self.P = problem.lam + problem.field.level
        self.solves = 0

    def _arc(self, a, b, polyline, warm, t0: float, h_end: float):
        """ponn's arc from a to b (starting at t0, ending at H_d = h_end): its run record, or None."""
        from mintex.neural.ponn_starts import initial_fields, polyline_path
        from mintex.problem.values import ProblemError

        core, cfg = self.core, self.solver.cfg
        try:
            pb = self.free.with_endpoints(a, b)
        except ProblemError:  # a junction stepped past the box's corner
            return None
        if warm is None:
            res = core.PairResidual(pb, self.basis, np.linspace(0.0, 1.0, cfg.elements + 1), cfg.points,
                                    self.solver.weights, t0, h_end)
            theta = res.fit(*initial_fields(core, pb, polyline_path(polyline), t0=t0, h_end=h_end))
        else:
            res, theta = warm["residual"].with_problem(pb, t0, h_end), warm["theta"]
        self.solves += 1
        run = self.solver.converge(core, pb, self.basis, res, theta, refined=warm is not None)
        return run if run["converged"] else None

    def _ends(self, run):
        """(u at tau = 0, u at tau = 1, H_d at tau = 0) of an arc."""
        val, _, _ = run["residual"].sample(run["theta"], np.array([0.0, 1.0]))
        u = -val[2:4] / np.hypot(val[2], val[3])
        return u[:, 0], u[:, 1], float(val[4, 0]) if self.tv else 0.0

    def initial(self, seed) -> np.ndarray:
        K = len(seed["walls"])
        z = [s for k in range(K) for s, free in ((seed["s_in"][k], not (k == 0 and seed["start_on"])),
                                                 (seed["s_out"][k], not (k == K - 1 and seed["goal_on"]))) if free]
        return np.array(z + ([0.0] * K if self.tv else []))

    def _point(self, w, s):
        return self.box.org[w] + s * self.box.e[w]

    def evaluate(self, seed, z, warm):
        """(F, pieces) at z, or None where an arc fails; pieces: ("arc", run, t0) and ("wall", w, sigma, s_in,
        T, S, H_in) in the chain's order."""
        K, box, v = len(seed["walls"]), self.box, self.pb.speed
        spans = [self.box.span[w] for w in seed["walls"]]
        zi = iter(z[:z.size - (K if self.tv else 0)])
        h_in = list(z[z.size - K:]) if self.tv else [0.0] * K
        s_in = [seed["s_in"][k] if k == 0 and seed["start_on"] else next(zi) for k in range(1)] + [None] * (K - 1)
        s_out = [None] * K
        for k in range(K):
            if k > 0:
                s_in[k] = next(zi)
            s_out[k] = seed["s_out"][k] if k == K - 1 and seed["goal_on"] else next(zi)
            s_in[k], s_out[k] = (float(np.clip(q, *spans[k])) for q in (s_in[k], s_out[k]))
        f, pieces, t, arc_no, h_out = [], [], 0.0, 0, 0.0
        pos, pos_wall = self.pb.x0, None
        for k in range(K + 1):
            last = k == K
            if last and seed["goal_on"]:
                if self.tv:
                    f.append(h_out / self.P)  # H(tf) = 0 where the chain ends on the wall at the goal
                break
            if k == 0 and seed["start_on"]:
                T = 0.0
            else:
                target = self.pb.xf if last else self._point(seed["walls"][k], s_in[k])
                run = self._arc(pos, target, seed["polys"][arc_no], warm[arc_no] if warm else None, t,
                                0.0 if last else h_in[k])
                if run is None:
                    return None
                arc_no += 1
                u0, u1, h0 = self._ends(run)
                if pos_wall is not None:
                    f.append(float(box.inward[pos_wall] @ u0))
                    if self.tv:
                        f.append((h0 - h_out) / self.P)
                if not last:
                    f.append(float(box.inward[seed["walls"][k]] @ u1))
                pieces.append(("arc", run, t))
                T = t + run["tf"]
            if last:
                break
            w, sg = seed["walls"][k], seed["sigma"][k]
            S = T + sg * (s_out[k] - s_in[k]) / v
            h_out = h_in[k] + ride(self.pb, w, sg, self._point(w, s_in[k]), T, S)[1]
            pieces.append(("wall", w, sg, s_in[k], T, S, h_in[k]))
            t, pos, pos_wall = S, self._point(w, s_out[k]), w
        return np.array(f), pieces

    def solve(self, seed, tol: float = 1e-8, max_iter: int = 16):
        """The chain's extremal: (cost, trajectory, record) or None."""
        z = self.initial(seed)
        if z.size == 0:  # static, from the start along one wall to the goal: nothing to solve
            got = self.evaluate(seed, z, None)
            return None if got is None else self._assemble(got[1])
        n_s = z.size - (len(seed["walls"]) if self.tv else 0)
        steps = np.r_[np.full(n_s, 1e-5 * self.box.size), np.full(z.size - n_s, 1e-5 * self.P)]
        got = self.evaluate(seed, z, None)
        if got is None or got[0].size != z.size:
            return None
        f, pieces = got
        warm = lambda ps: [p[1] for p in ps if p[0] == "arc"]  # noqa: E731
        jac = None
        for _ in range(max_iter):
            if np.abs(f).max() <= tol:
                break
            if jac is None:  # finite differences from the current arcs
                cols = []
                for k in range(z.size):
                    dz = np.zeros(z.size)
                    dz[k] = steps[k]
                    g = self.evaluate(seed, z + dz, warm(pieces))
                    if g is None:
                        return None
                    cols.append((g[0] - f) / steps[k])
                jac = np.column_stack(cols)
            try:
                dz = -np.linalg.solve(jac, f)
            except np.linalg.LinAlgError:
                return None
            if n_s:
                dz *= min(1.0, 0.1 * self.box.size / max(np.abs(dz[:n_s]).max(), 1e-300))
            for _ in range(4):  # halve a step whose arcs fail or whose residual grows
                g = self.evaluate(seed, z + dz, warm(pieces))
                if g is not None and np.abs(g[0]).max() < 2.0 * np.abs(f).max():
                    break
                dz *= 0.5
            else:
                break  # the last arcs stand if they meet the conditions (below)
            step, df = dz, g[0] - f
            jac = jac + np.outer(df - jac @ step, step) / max(step @ step, 1e-300)  # Broyden's update
            z, (f, pieces) = z + dz, g
        if not np.abs(f).max() <= max(tol, 1e-7):
            return None
        return self._assemble(pieces)

    def _assemble(self, pieces):
        """(cost, trajectory, record) of a solved chain, or None where a wall is ridden backwards or entered
        heading the other way."""
        pb, box, n_out = self.pb, self.box, self.solver.cfg.n_out
        end = pieces[-1]
        tf = end[2] + end[1]["tf"] if end[0] == "arc" else end[5]
        parts, cost, walls, prev = [], 0.0, [], None
        for pc in pieces:
            if pc[0] == "arc":
                run, t0 = pc[1], pc[2]
                tau = np.linspace(0.0, 1.0, max(32, int(n_out * run["tf"] / tf)))
                val, _, d = run["residual"].sample(run["theta"], tau)
                parts.append((t0 + tau * d, val[:2].T, val[2:4].T))
                cost += run["cost"]
                prev = run
                continue
            _, w, sg, s0, T, S, h0 = pc
            if S < T - 1e-9 * tf:
                return None  # the wall would be ridden backwards
            if prev is not None and sg * float(box.e[w] @ self._ends(prev)[1]) <= 0:
                return None  # entered heading the other way
            S = max(S, T)
            x_in = self._point(w, s0)
            parts.append(ride_samples(pb, w, sg, x_in, T, S, h0, max(8, int(n_out * (S - T) / tf))))
            cost += ride(pb, w, sg, x_in, T, S)[0]
            walls.append({"wall": int(w), "sigma": int(sg), "entry_time": float(T), "exit_time": float(S)})
            prev = None
        traj = joined(parts, tf)
        runs = [pc[1] for pc in pieces if pc[0] == "arc"]
        record = {"walls": walls, "elements": sum(r["elements"] for r in runs),
                  "check_residual": max([r["check_residual"] for r in runs], default=0.0)}
        return (cost if math.isfinite(cost) else math.inf), traj, record
