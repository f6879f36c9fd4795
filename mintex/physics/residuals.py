"""The paper's residuals L1-L10, written once for numpy arrays and torch tensors.

All quantities are sampled at N points of normalized time tau in [0, 1] (t = tau * tf), and
derivatives are with respect to tau, as in the paper.  :func:`residual_terms` gives the named
unweighted terms (their formulas are in its docstring), :func:`hamiltonian` H and
:func:`desired_hamiltonian` H_d.  The evaluator feeds them spline-derived samples of any solver's
output; the PINN feeds them autograd/jvp derivatives of its networks, so both are judged by the
same formulas.

See docs/evaluator.md (The residuals).
"""

from __future__ import annotations

import numpy as np

from mintex.problem.threat import _backend

LOSS_NAMES = tuple(f"L{k}" for k in range(1, 10))


def _reverse_cumsum(a, xp):
    """sum_{j>=i} a_j along the last axis."""
    if xp is np:
        return np.flip(np.cumsum(np.flip(a, -1), -1), -1)
    return xp.flip(xp.cumsum(xp.flip(a, [-1]), -1), [-1])


def hamiltonian(lam, speed, c, p1, p2, psi):
    xp = _backend(c, p1, psi)
    return lam + c + speed * (p1 * xp.cos(psi) + p2 * xp.sin(psi))


def desired_hamiltonian(tau, ct, tf):
    """H_d(tau_i) = -tf * sum_{j=i}^{N-1} (ct_{j+1} + ct_j)/2 * dtau_j  (so H_d(1) = 0).

    Backward midpoint integration of dH/dt = dc/dt from the transversality
    condition H(tf) = 0, exactly as the paper defines it.  ``tau`` and ``ct`` are
    (..., N); ``tf`` broadcasts against (..., 1)."""
    xp = _backend(tau, ct)
    incr = 0.5 * (ct[..., 1:] + ct[..., :-1]) * (tau[..., 1:] - tau[..., :-1])  # (..., N-1)
    cat = np.concatenate if xp is np else xp.cat
    tail = cat([_reverse_cumsum(incr, xp), 0.0 * ct[..., -1:]], -1)  # (..., N)
    return -tf * tail


def residual_terms(*, lam, speed, time_varying, tau, tf, x1, x2, psi, p1, p2,
                   dx1, dx2, dp1, dp2, dH, c, c1, c2, ct, x0, xf, reduce=True):
    """Unweighted L1-L10 as a dict of named terms:

      H      = lam + c + v (p1 cos psi + p2 sin psi)               (Hamiltonian)
      L1     = mean |H_d - H|^2        (H_d = 0 static; backward midpoint integral of dc/dt otherwise)
      L2     = mean |dc/dt - (1/tf) dH/dtau|^2
      L3, L4 = mean |(1/tf) dx_k/dtau - v (cos psi, sin psi)_k|^2
      L5, L6 = mean |(1/tf) dp_k/dtau + dc/dx_k|^2
      L7     = mean |-p1 v sin psi + p2 v cos psi|^2               (dH/dpsi = 0)
      L8     = ||x(0) - x0||^2,  L9 = ||x(tf) - xf||^2
      L10    = tf * sum_{i>=2} (lam + c_i) dtau                    (right Riemann cost)

    The paper writes H without lam because its lam = 0; lam is kept so the definitions stay right
    for lam > 0.

    Arrays are (..., N) over tau; ``dx1 = dx1/dtau`` etc., ``dH = dH/dtau``; ``c,
    c1, c2, ct`` are c, dc/dx1, dc/dx2, dc/dt at the samples; ``tf`` broadcasts
    against (..., 1); ``x0``, ``xf`` are (..., 2) targets.  With ``reduce`` the
    terms are means over the last axis (batched inputs give (...,) terms)."""
    xp = _backend(x1, psi, p1)
    cos, sin = xp.cos(psi), xp.sin(psi)
    H = lam + c + speed * (p1 * cos + p2 * sin)
    Hd = desired_hamiltonian(tau, ct, tf) if time_varying else 0.0 * H
    sq = {
        "L1": (Hd - H) ** 2,
        "L2": (ct - dH / tf) ** 2,
        "L3": (dx1 / tf - speed * cos) ** 2,
        "L4": (dx2 / tf - speed * sin) ** 2,
        "L5": (dp1 / tf + c1) ** 2,
        "L6": (dp2 / tf + c2) ** 2,
        "L7": (speed * (-p1 * sin + p2 * cos)) ** 2,
    }
    out = {k: (v.mean(-1) if reduce else v) for k, v in sq.items()}
    out["L8"] = (x1[..., 0] - x0[..., 0]) ** 2 + (x2[..., 0] - x0[..., 1]) ** 2
    out["L9"] = (x1[..., -1] - xf[..., 0]) ** 2 + (x2[..., -1] - xf[..., 1]) ** 2
    dtau = tau[..., 1:] - tau[..., :-1]
    out["L10"] = (tf * (lam + c[..., 1:]) * dtau).sum(-1)
    return out
