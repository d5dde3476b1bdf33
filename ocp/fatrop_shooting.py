"""The multiple-shooting NLP of :mod:`ocp.shooting` solved by fatrop, the structure-exploiting interior point.

fatrop (bundled with CasADi 3.8) factorises the KKT system of an optimal control problem stage by
stage (a Riccati recursion) instead of as one sparse matrix (Ipopt's MUMPS).  Its automatic structure
detection needs the NLP in stage order: the decision vector ``x_0, u_0, x_1, u_1, ..., x_N`` and, for
each stage k, the gap-closing constraint ``x_{k+1} - F(x_k, u_k) = 0`` with ``F`` the same RK4
continuity function (same scaling, same code) as the Ipopt transcription.  The free final time is not
a stage variable: it becomes a state of every stage (``t_f,k+1 = t_f,k``), so the stage state is
(x, t_f) and N more equalities are posed than in the Ipopt NLP.  The answer is mapped back to the
Ipopt layout and returned as the same :class:`~ocp.shooting.ShootingResult` (costates from the
continuity multipliers, as there), so structure analysis, refinement and certificate apply unchanged;
Ipopt stays the reference and the cross-check (``benchmarks/bench_fatrop.py``).

Handled: problems without static parameters, path or terminal functions (the tether OCP); another is
refused.  Warm starts reuse the built solver with the previous primal point (fatrop's
``warm_start_init_point`` with its multipliers).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from ocp.blocks import continuity
from ocp.problem import Guess, OptimalControlProblem, ProblemData, split_parameters
from ocp.shooting import ShootingOptions, ShootingResult, multiple_shooting

FATROP_OPTIONS = {"tol": 1e-8, "max_iter": 500, "print_level": 0}
"""fatrop's own options (Ipopt's names and meaning): the Ipopt transcription's defaults; a ``tol`` or
``max_iter`` in the options' ``ipopt`` pairs applies to fatrop too."""
WARM_OPTIONS = {"mu_init": 1e-8, "bound_push": 1e-12, "bound_frac": 1e-12}
"""A warm re-solve starts at the previous primal point with a tiny barrier and bound push (this fatrop
has no ``warm_start_init_point``: its multipliers start afresh): 3 iterations at N = 100 from the
converged point, against 20 with fatrop's defaults and 15 from mu 1e-4 (measured)."""


@dataclass(frozen=True)
class FatropResult(ShootingResult):
    """A :class:`~ocp.shooting.ShootingResult` from fatrop, with fatrop's own multipliers (stage order)
    for a warm start of the same solver."""

    stage_lam_x: np.ndarray = None
    stage_lam_g: np.ndarray = None


EXPAND = False
"""The stage NLP stays MX (a map of the SX continuity function, as in :mod:`ocp.shooting`): at N = 200
it builds in 0.3 s and its Hessian (CasADi's AD through the map; fatrop takes no user Hessian, so not
the compiled blocks of :mod:`ocp.blocks`) costs about 30 ms an evaluation; expanded to SX, 4 s and 12 ms."""


class FatropShooting:
    """The stage-ordered NLP of one (problem, options) pair, built once: use :func:`fatrop_shooting`."""

    def __init__(self, problem: OptimalControlProblem, options: ShootingOptions):
        if problem.n_static or problem.path is not None or problem.terminal is not None:
            raise ValueError("fatrop_shooting handles problems without static parameters, path or terminal "
                             "functions (the tether OCP)")
        start = time.perf_counter()
        self.problem, self.options, self.reference = problem, options, multiple_shooting(problem, options)
        nx, nu, n = problem.nx, problem.nu, options.intervals
        par = ca.MX.sym("P", problem.n_parameters)
        c = continuity(problem, options.integrator, options.substeps, options.cvodes_tol)
        c_par = ca.vertcat(par, 1.0 / n)
        m = nx + 1 + nu
        w = ca.MX.sym("w", n * m + nx + 1)  # stages (x, t_f, u) scaled, then (x, t_f) at N
        stages = ca.reshape(w[:n * m], m, n)
        states = ca.horzcat(stages[:nx + 1, :], w[n * m:])
        z = ca.vertcat(stages[:nx, :], stages[nx + 1:, :], stages[nx, :])  # the continuity's (x, u, t_f)
        gap = states[:, 1:] - ca.vertcat(c.map(n)(z, ca.repmat(c_par, 1, n)), stages[nx, :])
        _, q, x_scale, _, t_scale, o_scale = split_parameters(par, ca.MX(0, 1), problem)[:6]
        f = problem.objective(w[n * m:n * m + nx] * x_scale, w[-1] * t_scale, q) / o_scale
        nlp = {"x": w, "p": par, "f": f, "g": ca.vec(gap)}  # column-major: stage by stage
        base = {"structure_detection": "auto", "equality": [True] * (n * (nx + 1)), "expand": EXPAND,
                "print_time": False, "error_on_fail": False}
        ipopt_nlp = self.reference._nlp
        self._g = ca.Function("g", [ipopt_nlp["x"], ipopt_nlp["p"]], [ipopt_nlp["g"]])
        own = {**FATROP_OPTIONS, **{k: v for k, v in options.ipopt if k in FATROP_OPTIONS}}
        self._solvers = {warm: ca.nlpsol("fatrop_shooting", "fatrop", nlp, {
            **base, "fatrop": {**own, **(WARM_OPTIONS if warm else {})}})
            for warm in (False, True)}
        self.build_time_s = time.perf_counter() - start

    def _to_stages(self, v: np.ndarray, tf: float) -> np.ndarray:
        """An Ipopt-layout vector (states and controls of w) in stage order, t_f appended to every state."""
        nx, nu, n = self.problem.nx, self.problem.nu, self.options.intervals
        xu = v[:n * (nx + nu)].reshape(n, nx + nu)
        stages = np.hstack([xu[:, :nx], np.full((n, 1), tf), xu[:, nx:]]).ravel()
        return np.concatenate([stages, v[n * (nx + nu):n * (nx + nu) + nx], [tf]])

    def _from_stages(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the Ipopt-layout w, every stage's t_f) from a stage-order vector."""
        nx, nu, n = self.problem.nx, self.problem.nu, self.options.intervals
        st = v[:n * (nx + 1 + nu)].reshape(n, nx + 1 + nu)
        last = v[n * (nx + 1 + nu):]
        w = np.concatenate([np.hstack([st[:, :nx], st[:, nx + 1:]]).ravel(), last[:nx], [last[nx]]])
        return w, np.append(st[:, nx], last[nx])

    def solve(self, data: ProblemData, guess: Guess | ShootingResult) -> ShootingResult:
        """As :meth:`ocp.shooting.MultipleShooting.solve`; a result of this solver warm-starts it."""
        ref, (nx, n) = self.reference, (self.problem.nx, self.options.intervals)
        lbx, ubx, lbg, ubg = ref._bounds(data)
        lo, hi = lbx[-1], ubx[-1]
        warm = isinstance(guess, FatropResult) and guess.options == self.options
        if isinstance(guess, ShootingResult) and not warm:
            guess = guess.as_guess()
        if warm:
            w0 = guess.w
        else:
            x_g, u_g = guess.on_grid(n)
            x_g[0] = np.clip(x_g[0], data.initial_lower, data.initial_upper)
            w0 = np.clip(ref._pack(x_g / data.state_scale, u_g / data.control_scale,
                                   guess.tf / data.time_scale, np.zeros(0)), lbx, ubx)
        args = {"x0": self._to_stages(w0, w0[-1]), "p": data.nlp_parameters(), "lbg": 0.0, "ubg": 0.0,
                "lbx": self._to_stages(lbx, lo), "ubx": self._to_stages(ubx, hi)}
        if warm:
            args.update(lam_x0=guess.stage_lam_x, lam_g0=guess.stage_lam_g)
        solver = self._solvers[warm]
        start = time.perf_counter()
        sol = solver(**args)
        wall = time.perf_counter() - start
        z = np.asarray(sol["x"]).ravel()
        w, _ = self._from_stages(z)
        lam_gs = np.asarray(sol["lam_g"]).ravel().reshape(n, nx + 1)
        lam_xs = np.asarray(sol["lam_x"]).ravel()
        lam_x, tf_lams = self._from_stages(lam_xs)
        lam_x[-1] = float(np.sum(tf_lams))  # the t_f bounds of every stage act on the one t_f
        g = np.asarray(self._g(w, data.nlp_parameters())).ravel()
        ipopt_like = {"x": w, "lam_g": np.concatenate([-lam_gs[:, :nx].ravel(), np.zeros(len(lbg) - n * nx)]),
                      "g": g, "lam_x": lam_x}
        stats = dict(solver.stats())  # fatrop's return flag 0 is Ipopt's Solve_Succeeded
        stats["return_status"] = "Solve_Succeeded" if stats.get("success") else \
            f"fatrop: {stats.get('unified_return_status', stats.get('return_status'))}"
        result = ref._result(data, ipopt_like, stats, wall, warm, lbx, ubx, lbg, ubg)
        return FatropResult(**{f.name: getattr(result, f.name) for f in fields(result)}, stage_lam_x=lam_xs,
                            stage_lam_g=np.asarray(sol["lam_g"]).ravel())


@lru_cache(maxsize=16)
def fatrop_shooting(problem: OptimalControlProblem,
                    options: ShootingOptions = ShootingOptions()) -> FatropShooting:
    """The cached :class:`FatropShooting` solver for (problem, options)."""
    return FatropShooting(problem, options)
