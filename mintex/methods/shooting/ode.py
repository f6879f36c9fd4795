"""The two ODEs of the shooting solvers, compiled once per field.

The paper's reduced heading ODE of static fields and the full PMP system of any field:

    x1' = v cos psi,  x2' = v sin psi,  psi' = v (cos psi dc/dx2 - sin psi dc/dx1) / (lam + c),  J' = lam + c
    x' = v (cos psi, sin psi),  p' = -grad c(x, t),  J' = lam + c,  psi = atan2(-p2, -p1)

Both are :mod:`mintex.physics.pmp`'s right-hand sides (``heading_rhs``, ``costate_rhs``) on CasADi symbols,
compiled into one :class:`BatchFunction` that evaluates a whole stack of trajectories per call;
:class:`HeadingODE` and :class:`CostateODE` bind them to one endpoint pair (``at(problem)`` rebinds).

See docs/shooting.md (``shooting-scipy``, Implementation notes).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.integrate import solve_ivp

from mintex.physics.pmp import analytic_costate, costate_rhs, heading_rhs
from mintex.problem import threat
from mintex.problem.spec import Problem


def _symbol(problem: Problem):
    """SX symbols (scalar expressions, fastest), or MX for a gridded field (its casadi.bspline nodes)."""
    import casadi as ca

    return ca.MX.sym if problem.field.grid is not None else ca.SX.sym


def compile_static_rhs(problem: Problem):
    """CasADi function y (4,) -> y' (4,) for y = (x1, x2, psi, J)."""
    import casadi as ca

    y = _symbol(problem)("y", 4)
    return ca.Function("mintex_heading_rhs", [y], [ca.vertcat(*heading_rhs(problem, y[0], y[1], y[2]))])


def compile_costate_rhs(problem: Problem):
    """CasADi function (t, y) (6,) -> y' (5,) for y = (x1, x2, p1, p2, J)."""
    import casadi as ca

    z = _symbol(problem)("z", 6)
    rhs = costate_rhs(problem, z[0], z[1], z[2], z[3], z[4])
    return ca.Function("mintex_costate_rhs", [z], [ca.vertcat(*rhs)])


class BatchFunction:
    """Evaluate a one-input, one-output CasADi function on many columns at once.

    The function is compiled to C with CasADi's code generator and a 6-line loop
    (gcc, when present; the build is done once per field), which removes the
    per-call overhead that dominates ``solve_ivp`` with a Python right-hand side.
    Without a C compiler it falls back to calling the CasADi function."""

    def __init__(self, fun):
        self.fun, self.n_in, self.n_out = fun, fun.size1_in(0), fun.size1_out(0)
        self._lib = None
        try:
            self._lib = self._compile(fun)
        except Exception:  # noqa: BLE001 - no compiler: the CasADi virtual machine is the fallback
            self._lib = None

    @property
    def compiled(self) -> bool:
        return self._lib is not None

    def _compile(self, fun):
        import ctypes
        import shutil
        import subprocess
        import tempfile

        import casadi as ca

        cc = shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            return None
        name = fun.name()
        tmp = tempfile.mkdtemp(prefix="mintex_rhs_")
        try:
            gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            gen.add(fun)
            gen.generate(tmp + os.sep)
            src = os.path.join(tmp, f"{name}.c")
            with open(src, "a") as fh:
                fh.write(f"""
int mintex_batch(const casadi_real* z, casadi_real* out, long m) {{
  const casadi_real* arg[{max(1, fun.sz_arg())}]; casadi_real* res[{max(1, fun.sz_res())}];
  casadi_int iw[{max(1, fun.sz_iw())}]; casadi_real w[{max(1, fun.sz_w())}];
  for (long j = 0; j < m; ++j) {{
    arg[0] = z + j * {self.n_in}; res[0] = out + j * {self.n_out};
    if ({name}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}
""")
            lib_path = os.path.join(tmp, f"{name}.so")
            subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", lib_path, src, "-lm"], check=True,
                           capture_output=True, timeout=120)
            lib = ctypes.CDLL(lib_path)  # stays mapped after the folder is removed
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        lib.mintex_batch.restype = ctypes.c_int
        lib.mintex_batch.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long]
        return lib

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """z (m, n_in) -> (m, n_out)."""
        z = np.ascontiguousarray(z, dtype=float)
        m = z.shape[0]
        if self._lib is None:
            return np.asarray(self.fun(z.T)).T.reshape(m, self.n_out)
        out = np.empty((m, self.n_out))
        if self._lib.mintex_batch(z.ctypes.data, out.ctypes.data, m):
            out[:] = np.nan
        return out


@dataclass(frozen=True, eq=False)
class _BoundODE:
    """A compiled right-hand side of one field bound to the endpoint pair ``problem``, whose start is
    where it integrates from; immutable (``Kind(problem)`` compiles it with the subclass's ``compile``;
    ``at`` rebinds it)."""

    problem: Problem
    f: BatchFunction | None = None  # the compiled right-hand side (built when not given)
    compile: ClassVar[Callable]

    def __post_init__(self):
        if self.f is None:
            object.__setattr__(self, "f", BatchFunction(type(self).compile(self.problem)))

    def at(self, problem: Problem):
        """The same compiled ODE bound to ``problem``, another endpoint pair of the field."""
        return type(self)(problem, self.f)


@dataclass(frozen=True, eq=False)
class HeadingODE(_BoundODE):
    """The reduced heading ODE of one static field, integrating stacks of trajectories."""

    compile = staticmethod(compile_static_rhs)

    def rhs(self, t, y):
        m = y.size // 4
        return self.f(y.reshape(4, m).T).T.ravel()

    def integrate_from(self, y0, t_end: float, rtol: float, t_eval=None, dense: bool = False):
        """Integrate M trajectories from the states y0 (4, M) = (x1, x2, psi, J) rows."""
        return solve_ivp(self.rhs, (0.0, float(t_end)), np.asarray(y0, float).ravel(), method="DOP853",
                         rtol=rtol, atol=rtol, t_eval=t_eval, dense_output=dense)

    def integrate(self, psi0, t_end: float, rtol: float, t_eval=None, dense: bool = False):
        """Integrate every heading in ``psi0`` from the start; solve_ivp's result
        (state rows x1[0:M], x2[M:2M], psi[2M:3M], J[3M:4M])."""
        psi0 = np.atleast_1d(np.asarray(psi0, float))
        m = psi0.size
        x0 = self.problem.x0
        y0 = np.stack([np.full(m, x0[0]), np.full(m, x0[1]), psi0, np.zeros(m)])  # (4, M)
        return self.integrate_from(y0, t_end, rtol, t_eval, dense)


@dataclass(frozen=True, eq=False)
class CostateODE(_BoundODE):
    """The state/co-state system of one field, integrating stacks of trajectories from the start."""

    compile = staticmethod(compile_costate_rhs)

    def integrate(self, p0, t_end, rtol, t_eval=None, dense=False):
        """Integrate every row of ``p0`` (m, 2) from the start to ``t_end`` (DOP853, atol = rtol);
        solve_ivp's result (state rows x1[0:m], x2[m:2m], p1[2m:3m], p2[3m:4m], J[4m:5m])."""
        p0 = np.atleast_2d(p0)
        m = p0.shape[0]
        x0 = self.problem.x0
        y0 = np.concatenate([np.full(m, x0[0]), np.full(m, x0[1]), p0[:, 0], p0[:, 1], np.zeros(m)])
        f = self.f

        z = np.empty((m, 6))

        def rhs(t, y):
            z[:, 0] = t
            z[:, 1:] = y.reshape(5, m).T
            return f(z).T.ravel()

        return solve_ivp(rhs, (0.0, float(t_end)), y0, method="DOP853", rtol=rtol, atol=rtol,
                         t_eval=t_eval, dense_output=dense)


def static_costates(problem: Problem, x, psi) -> np.ndarray:
    """p = -(lam + c)/v (cos psi, sin psi): the co-states of a static-field extremal (H = 0)."""
    x = np.asarray(x, float)
    c = threat.value(problem.field, x[:, 0], x[:, 1], 0.0)
    return np.column_stack(analytic_costate(problem.lam, problem.speed, c, np.asarray(psi, float)))


def stacked_paths(sol, tfs, n_vars: int, n: int):
    """[(x samples (n, 2), cost)] of each extremal of one stacked dense integration: ``n_vars``
    state rows per extremal (x1, x2 first, the running cost last), extremal j sampled on [0, tfs[j]]."""
    out = []
    for j, tf in enumerate(tfs):
        y = sol.sol(np.linspace(0.0, tf, n)).reshape(n_vars, len(tfs), n)[:, j]
        out.append((y[:2].T, float(y[-1, -1])))
    return out
