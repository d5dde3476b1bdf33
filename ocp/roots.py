"""Square nonlinear systems G(z, q) = 0: Newton first, Ipopt as the fallback.

Both solvers are built once per residual function and reused for every call
(only the numbers z0 and q change).  Every solve returns its status, the method
that produced it, iterations, the residual's infinity norm re-evaluated at the
answer, and the wall time; ``success`` is True only if the solver said so *and*
the residual is below the tolerance.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class RootResult:
    """Outcome of one root solve (z in the solver's scaled units)."""

    z: np.ndarray
    success: bool
    status: str
    method: str
    iterations: int
    residual_norm: float
    wall_time_s: float


class RootSolver:
    """Newton (CasADi ``rootfinder``) with an Ipopt feasibility fallback.

    Parameters
    ----------
    residual : casadi.Function
        ``G(z, q) -> r`` with as many residuals as unknowns, all scaled to about 1.
    lower, upper : array
        Bounds on z used by the Ipopt fallback (Newton is unbounded).
    tol : float
        Infinity-norm tolerance on the scaled residual.
    max_iter : int
        Iteration limit of each method.
    """

    def __init__(self, residual: ca.Function, lower, upper, tol=1e-10, max_iter=30):
        self.residual = residual
        self.tol = tol
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self._newton = ca.rootfinder(
            f"{residual.name()}_newton", "newton", residual,
            {"abstol": tol, "max_iter": max_iter, "error_on_fail": False, "show_eval_warnings": False},
        )
        self.max_iter = max_iter
        self._ipopt_solver = None

    @property
    def _ipopt(self) -> ca.Function:
        """The Ipopt feasibility solver, built on first use (a quasi-Newton Hessian keeps it cheap)."""
        if self._ipopt_solver is None:
            z = ca.MX.sym("z", self.residual.size1_in(0))
            q = ca.MX.sym("q", self.residual.size1_in(1))
            nlp = {"x": z, "p": q, "f": 0, "g": self.residual(z, q)}
            self._ipopt_solver = ca.nlpsol(
                f"{self.residual.name()}_ipopt", "ipopt", nlp,
                {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                 "ipopt.hessian_approximation": "limited-memory",
                 "ipopt.tol": self.tol, "ipopt.constr_viol_tol": self.tol,
                 "ipopt.max_iter": 10 * self.max_iter, "error_on_fail": False,
                 "show_eval_warnings": False, "calc_lam_p": False},
            )
        return self._ipopt_solver

    def residual_norm(self, z, q) -> float:
        """Infinity norm of G(z, q); inf when it is not finite."""
        r = np.asarray(self.residual(z, q)).ravel()
        return float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else float("inf")

    def solve(self, z0, q, *, fallback=True) -> RootResult:
        """Solve G(z, q) = 0 from z0; Ipopt is tried when Newton does not converge."""
        start = time.perf_counter()
        z = np.asarray(self._newton(z0, q)).ravel()
        stats = self._newton.stats()
        norm = self.residual_norm(z, q)
        result = RootResult(z, bool(stats["success"]) and norm <= self.tol, stats["return_status"],
                            "newton", int(stats["iter_count"]), norm, 0.0)
        if not result.success and fallback:
            sol = self._ipopt(x0=z0, p=q, lbx=self.lower, ubx=self.upper, lbg=0, ubg=0)
            stats = self._ipopt.stats()
            z_ip = np.asarray(sol["x"]).ravel()
            norm_ip = self.residual_norm(z_ip, q)
            # polish Ipopt's answer with Newton, which then converges quadratically
            z_pol = np.asarray(self._newton(z_ip, q)).ravel()
            norm_pol = self.residual_norm(z_pol, q)
            if norm_pol < norm_ip:
                z_ip, norm_ip = z_pol, norm_pol
            result = RootResult(z_ip, bool(stats["success"]) and norm_ip <= self.tol,
                                stats["return_status"], "ipopt",
                                int(stats["iter_count"]) + int(self._newton.stats()["iter_count"]),
                                norm_ip, 0.0)
        return RootResult(result.z, result.success, result.status, result.method,
                          result.iterations, result.residual_norm, time.perf_counter() - start)
