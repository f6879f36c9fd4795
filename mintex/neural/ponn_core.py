"""The numerics of the ``ponn`` solver: fixed bases on tau elements, constrained expressions, the PMP
residuals of one pair, their exact Jacobian (element blocks) and a damped Gauss-Newton (Levenberg-Marquardt).

tau in [0, 1] (t = tau tf, tf = tf0 exp(q)) is split into elements [tau_e, tau_e+1] of widths h_e, with
sigma in [0, 1] inside each.  Every field f (x1, x2, p1, p2; and H_d on time-varying fields) is, on
element e, the constrained expression of the Theory of Functional Connections

    f(sigma) = Xc(sigma) a_fe + (1 - sigma) F_e + sigma F_e+1,   Xc = phi - (1 - sigma) phi(0) - sigma phi(1)

with phi the fixed features (:class:`Basis`) and F_e the field's values at the element edges, shared by
neighbouring elements: every field is continuous by construction, and the end values x(0) = x0,
x(1) = xf (and H_d(1) = 0) are fixed, not unknowns.  The heading is eliminated by stationarity
(u = -p / |p|), and at the n points of each element the residuals are

    kinematics   (dx/dtau + tf v p / |p|) / S                    co-states  (dp/dtau + tf grad c) / (P / v)
    Hamiltonian  (lam + c - v |p| - H_d) / P                     time-varying only: (dH_d/dtau - tf dc/dt) / P

with S = |xf - x0| and P = lam + base.  H_d is 0 on static fields (H = 0 at every point); on
time-varying ones it is the transversality condition H(tf) = 0 carried back along dH/dt = dc/dt, as
an extra state with H_d(1) = 0 built in (local, so the Jacobian stays sparse).  The unknowns enter
linearly through the basis matrices, so the Jacobian is assembled by the chain rule through c, grad c
and the Hessian of c (:func:`mintex.problem.threat.second_derivatives`), one dense block per element.  Each LM
step eliminates every element's weights (batched small solves, static condensation) and solves the
banded system of the edge values left, bordered by q: a few milliseconds per step, no large dense
factorization.

See docs/pinn.md (``ponn``: Pontryagin neural network).
"""

from __future__ import annotations

import numpy as np

from mintex.problem import threat

Q_CLIP = 8.0  # |log(tf / tf0)| is clipped inside the residual (a wild step cannot overflow exp)


def cgl_points(n: int) -> np.ndarray:
    """n Chebyshev-Gauss-Lobatto points on [0, 1], ascending (0 and 1 included)."""
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(n) / (n - 1)))


def clenshaw_curtis(n: int) -> np.ndarray:
    """Weights of int_0^1 f on :func:`cgl_points` (exact integral of the Chebyshev interpolant)."""
    from numpy.polynomial import chebyshev as C

    s = 2.0 * cgl_points(n) - 1.0
    anti = C.chebint(np.linalg.inv(C.chebvander(s, n - 1)), axis=0)
    return 0.5 * (C.chebval(1.0, anti) - C.chebval(-1.0, anti))


class Basis:
    """The fixed features phi of a field's free function on sigma in [0, 1], z = 2 sigma - 1: Chebyshev
    polynomials T_2 ... T_{m+1} (T_0, T_1 vanish in the constrained expression: they would leave null
    directions), or X-TFC random features tanh(w z + b) (w uniform in [-scale, scale], centres -b/w
    uniform in [-1, 1]; fixed by ``seed``)."""

    def __init__(self, kind: str, m: int, seed: int = 0, scale: float = 1.0):
        self.kind, self.m = kind, m
        if kind == "random":
            rng = np.random.default_rng(seed)
            self.w = rng.uniform(-scale, scale, m)
            self.b = -self.w * rng.uniform(-1.0, 1.0, m)

    def raw(self, sigma):
        """(phi, dphi/dsigma) at ``sigma`` (N,) -> (N, m) each."""
        z = 2.0 * np.asarray(sigma, float) - 1.0
        if self.kind == "random":
            h = np.tanh(np.outer(z, self.w) + self.b)
            return h, 2.0 * (1.0 - h * h) * self.w
        n = self.m + 2
        T, dT = np.zeros((z.size, n)), np.zeros((z.size, n))
        T[:, 0], T[:, 1], dT[:, 1] = 1.0, z, 1.0
        for k in range(1, n - 1):
            T[:, k + 1] = 2 * z * T[:, k] - T[:, k - 1]
            dT[:, k + 1] = 2 * T[:, k] + 2 * z * dT[:, k] - dT[:, k - 1]
        return T[:, 2:], 2.0 * dT[:, 2:]

    def local(self, sigma):
        """(B, dB/dsigma) (N, m + 2): the constrained expression's matrix [Xc, 1 - sigma, sigma]."""
        sigma = np.asarray(sigma, float)
        phi, dphi = self.raw(sigma)
        ends = self.raw(np.array([0.0, 1.0]))[0]
        Xc = phi - np.outer(1.0 - sigma, ends[0]) - np.outer(sigma, ends[1])
        one = np.ones((sigma.size, 1))
        return (np.hstack([Xc, 1.0 - sigma[:, None], sigma[:, None]]),
                np.hstack([dphi + ends[0] - ends[1], -one, one]))


class PairResidual:
    """Residuals and Jacobian of one pair on one mesh (``edges`` of the tau elements, ``n`` CGL points per
    element; ``weights`` of the kinematic, co-state and Hamiltonian rows).  The unknown vector theta holds
    the edge values that are not fixed and the free-function weights of every field, element by element
    (left edge, then the element's weights: the order that makes the condensed system banded), then
    q = log(tf / tf0).  An arc of a longer path (``mintex.neural.ponn_walls``) starts at time ``t0``
    (t = t0 + tau tf) and, on time-varying fields, ends with H_d(1) = ``h_end`` instead of 0."""

    def __init__(self, problem, basis: Basis, edges, n: int, weights=(1.0, 1.0, 1.0), t0: float = 0.0,
                 h_end: float = 0.0):
        self.pr, self.basis, self.edges = problem, basis, np.asarray(edges, float)
        self.weights = tuple(float(w) for w in weights)
        self.t0, self.h_end = float(t0), float(h_end)
        self.E, self.m, self.n = self.edges.size - 1, basis.m, n
        self.h = np.diff(self.edges)
        self.sigma = cgl_points(n)
        self.B, dB = basis.local(self.sigma)
        self.dB = dB[None] / self.h[:, None, None]  # d/dtau, (E, n, m + 2)
        self.w = self.h[:, None] * clenshaw_curtis(n)  # quadrature of int_0^1 dtau, (E, n)
        self.tau = self.edges[:-1, None] + self.h[:, None] * self.sigma
        self.tv = problem.field.time_varying
        self.S, self.P = problem.distance, problem.lam + problem.field.level
        self.Pv, self.tf0 = self.P / problem.speed, problem.distance / problem.speed
        # row scales: kinematics / S, co-states / (P / v), Hamiltonian (and H_d's rate) / P, times the weights
        self.sk, self.sc, self.sh = (w / u for w, u in zip(self.weights, (self.S, self.Pv, self.P)))
        E, m, nf = self.E, self.m, 5 if self.tv else 4
        stride = nf + nf * m  # per element: the edge values of its left edge, then its weights (banded order)
        node = lambda e, f: e * stride + f  # noqa: E731
        self.gather = np.array([[np.r_[e * stride + nf + f * m + np.arange(m), node(e, f), node(e + 1, f)]
                                 for e in range(E)] for f in range(nf)])  # (fields, E, m + 2)
        self.full = np.zeros(E * stride + nf + 1)
        fixed = [node(0, 0), node(E, 0), node(0, 1), node(E, 1)] + ([node(E, 4)] if self.tv else [])
        self.full[fixed[:4]] = [problem.x0[0], problem.xf[0], problem.x0[1], problem.xf[1]]
        if self.tv:
            self.full[fixed[4]] = self.h_end
        self.free = np.setdiff1d(np.arange(self.full.size), fixed)
        colmap = -np.ones(self.full.size, int)
        colmap[self.free] = np.arange(self.free.size)
        self.lc = np.concatenate([colmap[self.gather[f]] for f in range(nf)], 1)  # (E, C) free index or -1
        self.nq = self.free.size - 1  # q is the last unknown, the border of the banded system
        inner = np.concatenate([np.arange(f * (m + 2), f * (m + 2) + m) for f in range(nf)])
        edge = np.r_[[f * (m + 2) + m for f in range(nf)], [f * (m + 2) + m + 1 for f in range(nf)]]
        self.local = inner, edge  # element block columns: the weights, then the left and right edge values
        full_inner = np.concatenate([self.gather[f][:, :m] for f in range(nf)], 1)  # (E, nf m)
        self.step_index = np.r_[full_inner.ravel(), (np.arange(E + 1)[:, None] * stride + np.arange(nf)).ravel()]
        pinned = np.array(fixed)  # the fixed edge values' rows in the condensed system of the edge values
        self.pinned = pinned // stride * nf + pinned % stride
        # the condensed system of the edge values: element e couples edges e and e + 1 (2 nf unknowns)
        self.node_count, self.node_bw = (E + 1) * nf, 2 * nf - 1
        self.node_index = np.arange(E)[:, None] * nf + np.arange(2 * nf)  # (E, 2 nf)
        self.node_pair = np.triu_indices(2 * nf)
        gi, gj = self.node_index[:, self.node_pair[0]], self.node_index[:, self.node_pair[1]]
        self.node_band = ((self.node_bw + gi - gj) * self.node_count + gj).ravel()  # upper band storage
        col = np.broadcast_to(np.arange(self.node_count), (self.node_bw + 1, self.node_count))
        row = col - (self.node_bw - np.arange(self.node_bw + 1))[:, None]
        self.node_pin_band = np.isin(row, self.pinned) | np.isin(col, self.pinned)

    @property
    def size(self) -> int:
        return self.free.size

    def with_edges(self, edges) -> PairResidual:
        """The same residual on other tau elements."""
        return PairResidual(self.pr, self.basis, edges, self.n, self.weights, self.t0, self.h_end)

    def with_points(self, n: int) -> PairResidual:
        """The unweighted residual at n points per element (the convergence check's)."""
        return PairResidual(self.pr, self.basis, self.edges, n, (1.0, 1.0, 1.0), self.t0, self.h_end)

    def with_problem(self, problem, t0: float | None = None, h_end: float | None = None) -> PairResidual:
        """The same mesh for other endpoints (and start time, end value of H_d): theta carries over."""
        return PairResidual(problem, self.basis, self.edges, self.n, self.weights,
                            self.t0 if t0 is None else t0, self.h_end if h_end is None else h_end)

    def coefficients(self, theta):
        """(fields, E, m + 2) local coefficients and tf."""
        full = self.full.copy()
        full[self.free] = theta
        return full[self.gather], self.tf0 * np.exp(np.clip(full[-1], -Q_CLIP, Q_CLIP))

    def evaluate(self, theta, jac: bool = True):
        """r (E * rows per element,) and the Jacobian's element blocks (E, rows, C + 1) or None: column c < C
        of element e is unknown ``lc[e, c]`` of theta (-1: a fixed end value), the last column is q."""
        pr, v, n, m = self.pr, self.pr.speed, self.n, self.m
        L, tf = self.coefficients(theta)
        val = np.einsum("fek,nk->fen", L, self.B)  # (fields, E, n)
        der = np.einsum("fek,enk->fen", L, self.dB)
        x, p = val[:2], val[2:4]
        t = self.tau * tf  # time since the arc's start: d t / d q
        c, grad, hess, ct, ctx, ctt = threat.second_derivatives(pr.field, x[0].ravel(), x[1].ravel(),
                                                                (self.t0 + t).ravel())
        c, ct, ctt = (a.reshape(t.shape) for a in (c, ct, ctt))
        grad, hess, ctx = (np.stack(a).reshape(-1, *t.shape) for a in (grad, hess, ctx))
        norm = np.sqrt(p[0] ** 2 + p[1] ** 2 + (1e-12 * self.Pv) ** 2)
        u = p / norm
        hd = val[4] if self.tv else 0.0
        res = [(der[:2] + tf * v * u) * self.sk, (der[2:4] + tf * grad) * self.sc,
               ((pr.lam + c - v * norm - hd) * self.sh)[None]]
        if self.tv:
            res.append(((der[4] - tf * ct) * self.sh)[None])
        r = np.concatenate(res, 0).transpose(1, 0, 2)  # (E, rows per element / n, n)
        if not jac:
            return r.ravel(), None
        E, k2 = self.E, m + 2
        nf = 5 if self.tv else 4
        Jl = np.zeros((E, r.shape[1], n, nf * k2 + 1))
        B, dB = self.B[None], self.dB
        col = [slice(f * k2, (f + 1) * k2) for f in range(nf)]
        H = ((hess[0], hess[1]), (hess[1], hess[2]))
        for k in range(2):
            Jl[:, k, :, col[k]] = dB * self.sk
            Jl[:, 2 + k, :, col[2 + k]] = dB * self.sc
            for j in range(2):
                du = ((1.0 if j == k else 0.0) - u[k] * u[j]) / norm
                Jl[:, k, :, col[2 + j]] = (tf * v * du * self.sk)[..., None] * B
                Jl[:, 2 + k, :, col[j]] = (tf * H[k][j] * self.sc)[..., None] * B
            Jl[:, k, :, -1] = tf * v * u[k] * self.sk
            Jl[:, 2 + k, :, -1] = tf * (grad[k] + t * ctx[k]) * self.sc
            Jl[:, 4, :, col[k]] = (grad[k] * self.sh)[..., None] * B
            Jl[:, 4, :, col[2 + k]] = (-v * u[k] * self.sh)[..., None] * B
        if self.tv:
            Jl[:, 4, :, col[4]] = -self.sh * B
            Jl[:, 4, :, -1] = t * ct * self.sh
            Jl[:, 5, :, col[4]] = self.sh * dB
            for j in range(2):
                Jl[:, 5, :, col[j]] = (-tf * ctx[j] * self.sh)[..., None] * B
            Jl[:, 5, :, -1] = -tf * (ct + t * ctt) * self.sh
        return r.ravel(), Jl.reshape(E, -1, Jl.shape[-1])

    def normal_equations(self, r, Jl):
        """The element blocks of J^T J and J^T r (``Jl`` (E, rows, C + 1), q last), split into the
        weights (private to an element), the edge values (shared by neighbours) and q."""
        inner, edge = self.local
        JI, JN, Jq, re = Jl[..., inner], Jl[..., edge], Jl[..., -1:], r.reshape(self.E, -1, 1)
        JIt, JNt = JI.transpose(0, 2, 1), JN.transpose(0, 2, 1)
        return {"II": JIt @ JI, "IN": JIt @ JN, "Iq": JIt @ Jq, "NN": JNt @ JN, "Nq": JNt @ Jq,
                "qq": float(np.sum(Jq * Jq)), "gI": JIt @ re, "gN": JNt @ re, "gq": float(np.sum(Jq * re))}

    def damped_step(self, ne, mu: float):
        """The LM step of (J^T J + mu diag(J^T J)) d = -J^T r, with diag(J^T J) and J^T r (theta order), or
        Nones when the system is singular.  The weights are eliminated element by element (static
        condensation), leaving a banded system of the edge values (bordered by q, eliminated last)."""
        from scipy.linalg import LinAlgError, solveh_banded

        nodes, size, bw = self.node_index, self.node_count, self.node_bw
        dI = np.diagonal(ne["II"], axis1=1, axis2=2)
        dN = np.bincount(nodes.ravel(), np.diagonal(ne["NN"], axis1=1, axis2=2).ravel(), size)
        floor = 1e-12 * max(dI.max(), dN.max(), ne["qq"], 1e-300)
        dI, dN, dq = np.maximum(dI, floor), np.maximum(dN, floor), max(ne["qq"], floor)
        try:
            X = np.linalg.solve(ne["II"] + mu * dI[:, :, None] * np.eye(dI.shape[1]),
                                np.concatenate([ne["IN"], ne["Iq"], ne["gI"]], 2))
        except np.linalg.LinAlgError:
            return None, None, None
        k = nodes.shape[1]
        XN, Xq, Xg = X[..., :k], X[..., k], X[..., k + 1]
        INt = ne["IN"].transpose(0, 2, 1)
        SNN = ne["NN"] - INt @ XN
        SNq = ne["Nq"][..., 0] - np.einsum("eij,ej->ei", INt, Xq)
        band = np.bincount(self.node_band, SNN[:, self.node_pair[0], self.node_pair[1]].ravel(),
                           (bw + 1) * size).reshape(bw + 1, size)
        band[bw] += mu * dN
        kq = np.bincount(nodes.ravel(), SNq.ravel(), size)
        kqq = ne["qq"] - np.sum(ne["Iq"][..., 0] * Xq) + mu * dq
        gN = np.bincount(nodes.ravel(), ne["gN"][..., 0].ravel(), size)
        bN = -(gN - np.bincount(nodes.ravel(), np.einsum("eij,ej->ei", INt, Xg).ravel(), size))
        bq = -(ne["gq"] - np.sum(ne["Iq"][..., 0] * Xg))
        band[self.node_pin_band] = 0.0
        band[bw, self.pinned] = 1.0
        kq[self.pinned] = bN[self.pinned] = 0.0
        try:
            yz = solveh_banded(band, np.column_stack([bN, kq]), check_finite=False)
        except (LinAlgError, ValueError):
            return None, None, None
        schur = kqq - kq @ yz[:, 1]
        if not schur > 0:
            return None, None, None
        xq = (bq - kq @ yz[:, 0]) / schur
        xn = yz[:, 0] - yz[:, 1] * xq
        xi = -(Xg + np.einsum("eij,ej->ei", XN, xn[nodes]) + Xq * xq)
        step, diag, grad = np.zeros((3, self.full.size))
        step[self.step_index] = np.r_[xi.ravel(), xn]
        diag[self.step_index] = np.r_[dI.ravel(), dN]
        grad[self.step_index] = np.r_[ne["gI"][..., 0].ravel(), gN]
        step[-1], diag[-1], grad[-1] = xq, dq, ne["gq"]
        return step[self.free], diag[self.free], grad[self.free]

    def sample(self, theta, tau):
        """Fields and their tau-derivatives at arbitrary ``tau`` (N,): (fields, N) twice, and tf."""
        L, tf = self.coefficients(theta)
        tau = np.clip(np.asarray(tau, float), 0.0, 1.0)
        e = np.clip(np.searchsorted(self.edges, tau, side="right") - 1, 0, self.E - 1)
        B, dB = self.basis.local((tau - self.edges[e]) / self.h[e])
        Le = L[:, e]  # (fields, N, m + 2)
        return np.einsum("fnk,nk->fn", Le, B), np.einsum("fnk,nk->fn", Le, dB) / self.h[e], tf

    def cost(self, theta) -> float:
        """J = tf int_0^1 (lam + c(x, tau tf)) dtau (Clenshaw-Curtis per element)."""
        L, tf = self.coefficients(theta)
        x = np.einsum("fek,nk->fen", L[:2], self.B)
        c = threat.value(self.pr.field, x[0].ravel(), x[1].ravel(), (self.t0 + self.tau * tf).ravel())
        return float(tf * self.w.ravel() @ (self.pr.lam + c))

    def fit(self, fields, tf: float):
        """theta whose fields match ``fields(tau) -> (fields, N)`` at the points and edges (least squares per
        element, edge values exact; fixed ends stay fixed) and whose tf is ``tf``."""
        full = self.full.copy()
        nf = self.gather.shape[0]
        at_edges, at_points = fields(self.edges), fields(self.tau.ravel()).reshape(nf, self.E, self.n)
        Xc, ends = self.B[:, :-2], self.B[:, -2:]
        for f in range(nf):
            node = at_edges[f]
            rest = at_points[f] - node[:-1, None] * ends[:, 0] - node[1:, None] * ends[:, 1]
            inner = np.linalg.lstsq(Xc, rest.T, rcond=None)[0].T  # (E, m)
            full[self.gather[f][:, :self.m]] = inner
            full[self.gather[f][:, self.m]] = node[:-1]
            full[self.gather[f][-1, self.m + 1]] = node[-1]
        full[-1] = np.log(tf / self.tf0)
        return full[self.free]

    def refit(self, other: PairResidual, theta):
        """``theta`` of ``other`` (another mesh of the same arc) carried to this one."""
        tf = other.coefficients(theta)[1]
        return self.fit(lambda tau: other.sample(theta, tau)[0], tf)


def levenberg_marquardt(res: PairResidual, theta, tol: float, max_iter: int, stall: int = 10, drop: float = 0.05,
                        mu: float = 1e-3):
    """Damped Gauss-Newton on ``res`` from ``theta``: steps (J^T J + mu diag(J^T J)) d = -J^T r, mu adapted
    by the gain ratio (Nielsen).  Stops at max |r| <= tol, after ``max_iter`` iterations, or when the sum of
    squares fell by less than the fraction ``drop`` over the last ``stall`` iterations or by less than 1e-4
    over the last 3: a floor (the mesh cannot resolve the extremal, or a local minimum of the least squares
    that is no extremal) or a start crawling far from any extremal.
    Returns (theta, r, iterations)."""
    r, Jl = res.evaluate(theta)
    f, nu, it, hist = float(r @ r), 2.0, 0, []
    while it < max_iter and np.isfinite(f) and np.abs(r).max() > tol:
        if len(hist) > stall and f > (1.0 - drop) * hist[-stall - 1] or len(hist) > 3 and f > 0.9999 * hist[-4]:
            break
        it += 1
        normal = res.normal_equations(r, Jl)
        while True:
            step, diag, grad = res.damped_step(normal, mu)
            if step is not None:
                r2 = res.evaluate(theta + step, jac=False)[0]
                f2 = float(r2 @ r2) if np.all(np.isfinite(r2)) else np.inf
                pred = float(step @ (mu * diag * step - grad))
                rho = (f - f2) / pred if pred > 0 else -1.0
                if rho > 0:
                    theta, f = theta + step, f2
                    mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                    nu = 2.0
                    r, Jl = res.evaluate(theta)
                    break
            mu *= nu
            nu *= 2.0
            if mu > 1e16:
                return theta, r, it
        hist.append(f)
    return theta, r, it
