"""Square nonlinear systems G(z, q) = 0: Newton first, Ipopt as the fallback.

Newton runs on one CasADi function returning the residual, its dense Jacobian and
any extra outputs of G together (one evaluation an iteration; compiled to C with
:func:`ocp.jit.compiled` on request), called through preallocated buffers.  Both
solvers are built once per residual function and reused for every call (only the
numbers z0 and q change).  Every solve returns its status, the method that produced
it, iterations, the residual's infinity norm evaluated at the answer, the wall time,
and the Jacobian and extra outputs at the answer; ``success`` is True only if the
solver said so *and* the residual is below the tolerance.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ocp.jit import compiled


@dataclass(frozen=True)
class RootResult:
    """Outcome of one root solve (z in the solver's scaled units).

    ``jacobian`` is dG/dz at z (dense, rows = residuals) and ``extra`` the residual
    function's further outputs at z (numpy arrays, CasADi's column-major shapes).
    """

    z: np.ndarray
    success: bool
    status: str
    method: str
    iterations: int
    residual_norm: float
    wall_time_s: float
    jacobian: np.ndarray | None = None
    extra: tuple = ()


class RootSolver:
    """Newton with an Ipopt feasibility fallback.

    Parameters
    ----------
    residual : casadi.Function
        ``G(z, q) -> (r, *extra)`` with as many residuals r as unknowns z, all scaled
        to about 1; the extra outputs (any shapes) are evaluated with r and returned
        at the answer.
    lower, upper : array
        Bounds on z used by the Ipopt fallback (Newton is unbounded).
    tol : float
        Infinity-norm tolerance on the scaled residual.
    max_iter : int
        Iteration limit of each method.
    native : bool
        Compile Newton's function to C (disk-cached, :mod:`ocp.jit`); without a
        compiler it runs in CasADi's virtual machine.  ``self.native`` says which.
    jacobian : bool
        ``residual``'s second output is already dG/dz (dense; e.g. carried through an
        integration, :mod:`ocp.tangent`), so it is taken as it is, not differentiated;
        the extra outputs follow it.
    """

    def __init__(self, residual: ca.Function, lower, upper, tol=1e-10, max_iter=30, *, native=False,
                 jacobian=False):
        self.residual = residual
        self.tol = tol
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.max_iter = max_iter
        if jacobian:
            fn = residual
        else:
            args = residual.sx_in() if residual.is_a("SXFunction") else residual.mx_in()
            r, *extra = residual.call(args)
            fn = ca.Function(f"{residual.name()}_newton", args,
                             [r, ca.densify(ca.jacobian(r, args[0])), *extra])
        build = compiled(fn) if native else None
        self._fn = build.function if build else fn
        self.native = bool(build and build.native)
        self.compile_time_s = build.compile_time_s if build else 0.0
        self._shapes = [self._fn.size_out(i) for i in range(self._fn.n_out())]
        self._ipopt_solver = None

    @property
    def _ipopt(self) -> ca.Function:
        """The Ipopt feasibility solver, built on first use (a quasi-Newton Hessian keeps it cheap)."""
        if self._ipopt_solver is None:
            z = ca.MX.sym("z", self.residual.size1_in(0))
            q = ca.MX.sym("q", self.residual.size1_in(1))
            nlp = {"x": z, "p": q, "f": 0, "g": self.residual.call([z, q])[0]}
            self._ipopt_solver = ca.nlpsol(
                f"{self.residual.name()}_ipopt", "ipopt", nlp,
                {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                 "ipopt.hessian_approximation": "limited-memory",
                 "ipopt.tol": self.tol, "ipopt.constr_viol_tol": self.tol,
                 "ipopt.max_iter": 10 * self.max_iter, "error_on_fail": False,
                 "show_eval_warnings": False, "calc_lam_p": False},
            )
        return self._ipopt_solver

    def _newton(self, z0, q, max_iter: int, t0: float) -> RootResult:
        """Newton from z0 with at most ``max_iter`` steps, each halved until the residual's 2-norm
        decreases (Armijo, down to 2^-10 of the step); the answer is the last point evaluated,
        with its residual, Jacobian and extras (in memory of this call's own), and the wall time
        since ``t0`` (``time.perf_counter``)."""
        q = np.ascontiguousarray(q, dtype=float).ravel()
        outs = [np.empty(rows * cols) for rows, cols in self._shapes]
        buf, evaluate = self._fn.buffer()
        z = np.array(z0, dtype=float).ravel()  # the point evaluated into outs
        buf.set_arg(0, memoryview(z))
        buf.set_arg(1, memoryview(q))
        for i, out in enumerate(outs):
            buf.set_res(i, memoryview(out))
        r, jac = outs[0], outs[1].reshape(self._shapes[1], order="F")
        evaluate()
        steps, status = 0, "max_iteration_reached"
        while True:
            norm = _norm(r)
            if norm <= self.tol or norm == math.inf or steps == max_iter:
                status = ("success" if norm <= self.tol else "nonfinite_residual" if norm == math.inf
                          else status)
                break
            try:
                step = np.linalg.solve(jac, r)
            except np.linalg.LinAlgError:
                status = "singular_jacobian"
                break
            start, merit, alpha = z.copy(), np.linalg.norm(r), 1.0
            while True:
                z[:] = start - alpha * step
                evaluate()
                if np.linalg.norm(r) <= (1 - 1e-4 * alpha) * merit:  # nan fails too
                    break
                alpha /= 2
                if alpha < 2**-10:
                    break
            if alpha < 2**-10:
                z[:] = start
                evaluate()
                status = "line_search_failed"
                break
            steps += 1
        extra = tuple(out.reshape(shape, order="F") for out, shape in zip(outs[2:], self._shapes[2:]))
        return RootResult(z, status == "success", status, "newton", steps, _norm(r),
                          time.perf_counter() - t0, jac, extra)

    def solve(self, z0, q, *, fallback=True) -> RootResult:
        """Solve G(z, q) = 0 from z0; Ipopt is tried when Newton does not converge."""
        start = time.perf_counter()
        result = self._newton(z0, q, self.max_iter, start)
        if not result.success and fallback:
            sol = self._ipopt(x0=z0, p=q, lbx=self.lower, ubx=self.upper, lbg=0, ubg=0)
            stats = self._ipopt.stats()
            # polish Ipopt's answer with Newton, which then converges quadratically (and, damped,
            # never ends at a larger |G|_2 than where it started)
            polished = self._newton(np.asarray(sol["x"]).ravel(), q, self.max_iter, start)
            result = RootResult(polished.z, bool(stats["success"]) and polished.residual_norm <= self.tol,
                                stats["return_status"], "ipopt",
                                int(stats["iter_count"]) + polished.iterations,
                                polished.residual_norm, polished.wall_time_s, polished.jacobian,
                                polished.extra)
        return result


def _norm(r: np.ndarray) -> float:
    """Infinity norm; inf when any entry is not finite (a NaN makes the maximum NaN)."""
    norm = float(np.abs(r).max())
    return norm if norm < math.inf else math.inf
