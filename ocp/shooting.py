"""Direct multiple shooting for any CasADi dynamics f(x, u, p) -> xdot.

The method (how) for a problem of :mod:`ocp.problem` (what): :class:`ShootingOptions`
is the method's settings (intervals N, integrator, Ipopt options),
:class:`MultipleShooting` the transcription built once, :class:`ShootingResult` one
solve's outcome.

Transcription.  Time is scaled, ``t = t_f tau`` with ``tau`` in [0, 1], so the
final time is one decision variable and every interval lasts ``h = t_f / N``.  The
control is constant on each interval; the state at node k+1 must equal the
integrator's image of node k (continuity constraints).  The solver sees scaled
variables ``x / x_scale``, ``u / u_scale``, ``t_f / t_scale``, a scaled objective
``phi / objective_scale`` and continuity residuals divided by ``x_scale``, so all
are near 1 when the scales are chosen from the problem's physics.  Decision
vector layout: ``[x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N, t_f, s]`` with the
static parameters ``s`` (scaled by ``static_scale``) last; ``x_0`` is bounded by
``initial_lower/upper`` (equal bounds: a fixed start).

Costates.  With the Lagrangian ``phi + sum_k lambda_{k+1}^T (F(x_k, u_k, h) - x_{k+1})
+ ...`` (CasADi's and Ipopt's convention, ``f + lam_g^T g``, with
``g_k = F_k - x_{k+1}``), stationarity in ``x_{k+1}`` is the discrete adjoint
equation ``lambda_{k+1} = (dF_{k+1}/dx)^T lambda_{k+2} + (bound and path terms)``
and at the last node ``lambda_N = d phi/dx + nu^T d psi/dx``.  So the multiplier of
continuity constraint k is the costate at t_{k+1} of Pontryagin's *minimum*
principle for the Mayer problem: ``H = lambda^T f``, ``lambda' = -H_x``,
``lambda(t_f) = phi_x + nu^T psi_x``, the optimal control minimises H, and
``H = -(phi_t + nu^T psi_t)`` (zero for a free final time that the objective and
terminal constraints do not contain).  Undoing the scaling gives
``lambda = objective_scale * lam_g / x_scale``.  The costate at t_0 is the discrete
adjoint ``(dF_0/dx_0)^T lambda_1`` (path-constraint terms at node 0 left out).

Derivatives: exact, the constraint Jacobian and the Lagrangian Hessian assembled
from one interval's blocks (:mod:`ocp.blocks`), mapped over the N intervals.

Built once: :func:`multiple_shooting` is cached by (problem, options); the warm
Ipopt instance (warm_start_init_point) is built on first use and cached too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from ocp.blocks import block_derivatives, continuity, interval_map, lagrangian_gradient
from ocp.buffered import Buffered
from ocp.jit import compiled
from ocp.problem import Guess, OptimalControlProblem, ProblemData, split_parameters

INTEGRATORS = ("rk4", "cvodes")
_FAILED_ACCEPTABLE = "Solved_To_Acceptable_Level"
_RESTORATION = ("Restoration_Failed", "Error_In_Step_Computation")
EXPAND_STEPS = 40
"""Largest RK4 step count (intervals x substeps) expanded by default: measured, the 12 x 3-step NMPC solves
1.6x faster expanded for a 0.2 s build; at N = 50 the expanded build (0.45 s) outweighs a one-off solve."""


MAX_INTERVALS = 2000  # the most control intervals N: the NLP's memory and time grow with N (190 MB at 2000)
WARM_MULT_PUSH = 1e-12
"""Smallest bound multiplier of a warm start (Ipopt's warm_start_mult_bound_push).  A converged point's
multipliers of far-from-bound variables are about mu / s (1e-11 at mu 3e-9): raised to 1e-9 they made
z s about 1e-7 > tol, so a warm re-solve from a solution took one step to mu 9e-10 that moved the
objective by 3e-7 (relative, N = 200 tether); at 1e-12 that solution passes the convergence test at
iteration 0, and the warm starts from other data take the same iterations (measured, 10-13)."""


@dataclass(frozen=True)
class ShootingOptions:
    """Method settings.

    Parameters
    ----------
    intervals : int
        Number N of control intervals (>= 2).
    integrator : {"rk4", "cvodes"}
        ``rk4``: :func:`ocp.integrators.rk4` with ``substeps`` steps per interval
        (SX), mapped over the intervals in an MX graph, with the exact constraint
        Jacobian and Lagrangian Hessian assembled from per-interval blocks
        (:mod:`ocp.blocks`; see ``expand``).  ``cvodes``: CasADi's CVODES with ``cvodes_tol``; the Hessian
        defaults to limited-memory (L-BFGS).
    substeps : int
        RK4 steps per interval (>= 1).
    cvodes_tol : float
        Relative and absolute tolerance of CVODES (scaled states), in (0, 1e-3).
    ipopt : dict or tuple of pairs
        Extra Ipopt options without the ``ipopt.`` prefix; they override the
        defaults (tol 1e-8, max_iter 500, silent, MUMPS ordering QAMD: the KKT
        matrix is banded with the dense column of t_f, which QAMD orders apart;
        measured, 2-3 ms less per solve at N = 200 than the automatic choice, same
        iterates).
    expand : bool or None
        Expand the rk4 NLP to one SX graph and let CasADi form its derivatives
        (not the blocks, unless ``native``): its build grows faster than N (0.2 s at
        12 x 3 steps, 1.9 s at N = 200 against 0.04 s unexpanded).  None (default):
        expand when ``intervals * substeps`` <= :data:`EXPAND_STEPS` (NMPC).
    native : bool or None
        Compile the two block functions (one interval's Jacobian and Hessian, whose
        code does not depend on N) to C (:func:`ocp.jit.compiled`, cached on disk
        across processes; the virtual machine, with one warning, without a compiler
        or a writable cache): the derivatives cost 3-10x less, a warm N = 200
        tether solve about 1.4x less; the first build on a machine pays the
        compilation (1-2.5 s for the tether's RK4 step, any N), later ones about
        0.03 s.  Same numbers to rounding.  None (default): native unless expanded."""

    intervals: int = 100
    integrator: str = "rk4"
    substeps: int = 2
    cvodes_tol: float = 1e-10
    ipopt: tuple = field(default=())
    expand: bool | None = None
    native: bool | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.intervals, (int, np.integer)) and 2 <= self.intervals <= MAX_INTERVALS):
            raise ValueError(f"intervals must be an integer in [2, {MAX_INTERVALS}], got {self.intervals!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if not (isinstance(self.substeps, (int, np.integer)) and self.substeps >= 1):
            raise ValueError(f"substeps must be an integer >= 1, got {self.substeps}")
        if not 0 < self.cvodes_tol < 1e-3:
            raise ValueError(f"cvodes_tol must be in (0, 1e-3), got {self.cvodes_tol}")
        for name in ("expand", "native"):
            if getattr(self, name) not in (None, True, False):
                raise ValueError(f"{name} must be None, True or False, got {getattr(self, name)!r}")
            if getattr(self, name) and self.integrator != "rk4":
                raise ValueError(f"{name} needs integrator='rk4' (CVODES has no SX graph or C code)")
        items = self.ipopt.items() if isinstance(self.ipopt, dict) else self.ipopt
        object.__setattr__(self, "ipopt", tuple(sorted((str(k), v) for k, v in items)))

    def nlpsol_options(self, warm: bool) -> dict:
        """CasADi ``nlpsol`` option dict (plugin prefix ``ipopt.``)."""
        ipopt = {"tol": 1e-8, "max_iter": 500, "print_level": 0, "sb": "yes", "mumps_pivot_order": 6}
        if self.integrator == "cvodes":
            ipopt["hessian_approximation"] = "limited-memory"
        if warm:
            ipopt.update({"warm_start_init_point": "yes", "mu_init": 1e-6,
                          "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
                          "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9,
                          "warm_start_mult_bound_push": WARM_MULT_PUSH})
        ipopt.update(dict(self.ipopt))
        opts = {f"ipopt.{k}": v for k, v in ipopt.items()}
        # lam_p (unused) would cost an evaluation of nlp_grad, through g's VM map, after every solve
        opts.update({"print_time": False, "error_on_fail": False, "expand": self.expanded,
                     "calc_lam_p": False})
        return opts

    @property
    def compiled(self) -> bool:
        """Whether the blocks are compiled (``native``, resolved)."""
        if self.integrator != "rk4":
            return False
        return not self.expanded if self.native is None else bool(self.native)

    @property
    def expanded(self) -> bool:
        """Whether the NLP is expanded to SX (``expand``, resolved)."""
        if self.integrator != "rk4":
            return False
        return self.intervals * self.substeps <= EXPAND_STEPS if self.expand is None else bool(self.expand)


@dataclass(frozen=True)
class ShootingResult:
    """Outcome of one multiple-shooting solve (SI).

    ``t`` (N+1,) node times, ``x`` (N+1, nx) states, ``u`` (N, nu) controls
    (constant on [t_k, t_{k+1})), ``costates`` (N+1, nx) in the minimum-principle
    convention of the module docstring.  ``success`` is True only for Ipopt's
    ``Solve_Succeeded``; ``acceptable_only`` flags ``Solved_To_Acceptable_Level``
    and ``restoration_failed`` a failed restoration phase, both with
    ``success=False``.  ``constraint_violation`` is the largest violation of the
    scaled constraints and bounds at the answer.  ``static`` holds the optimal static
    parameters (empty for a problem without).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    costates: np.ndarray
    tf: float
    objective: float
    status: str
    success: bool
    acceptable_only: bool
    restoration_failed: bool
    iterations: int
    wall_time_s: float
    constraint_violation: float
    warm: bool
    data: ProblemData = field(repr=False)
    options: ShootingOptions = field(repr=False)
    w: np.ndarray = field(repr=False)
    lam_x: np.ndarray = field(repr=False)
    lam_g: np.ndarray = field(repr=False)
    static: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def problem(self) -> OptimalControlProblem:
        return self.data.problem

    def as_guess(self) -> Guess:
        """This solution as a :class:`Guess` for another grid or problem."""
        return Guess(self.t, self.x, self.u)

    def stats(self) -> dict:
        """Solver statistics as a flat dict."""
        return {"ipopt_status": self.status, "converged": self.success,
                "acceptable_only": self.acceptable_only, "restoration_failed": self.restoration_failed,
                "iterations": self.iterations, "wall_time_s": self.wall_time_s,
                "constraint_violation": self.constraint_violation, "warm_start": self.warm,
                "intervals": self.options.intervals, "objective": self.objective, "tf_s": self.tf}


class MultipleShooting:
    """The NLP of one (problem, options) pair, built once and solved many times.

    Use :func:`multiple_shooting` to get the cached instance.
    """

    def __init__(self, problem: OptimalControlProblem, options: ShootingOptions):
        start = time.perf_counter()
        self.problem, self.options = problem, options
        pr, n = problem, options.intervals
        nx, nu, n_p, ns = pr.nx, pr.nu, pr.np_, pr.n_static
        self._sizes = (nx, nu, n)
        self.n_w = n * (nx + nu) + nx + 1 + ns
        w, par = ca.MX.sym("w", self.n_w), ca.MX.sym("P", pr.n_parameters)
        tf_s, s_s = w[self.n_w - ns - 1], w[self.n_w - ns:]
        p, q, xs, us, ts, os_, ps, cs = split_parameters(par, s_s, pr)
        xu = ca.reshape(w[:n * (nx + nu)], nx + nu, n)
        x_nodes = ca.horzcat(xu[:nx, :], w[n * (nx + nu):n * (nx + nu) + nx])  # scaled, (nx, n+1)
        z = ca.vertcat(xu, ca.repmat(tf_s, 1, n), ca.repmat(s_s, 1, n))  # each interval's arguments
        c = continuity(pr, options.integrator, options.substeps, options.cvodes_tol)
        c_par = ca.vertcat(par, 1.0 / n)  # so that c's code is independent of N
        # g compiled too, unless expanded: in the VM it was the largest evaluation of a warm call (perf)
        native = compiled(c) if options.compiled and not options.expanded else None
        self._compile_time = 0.0 if native is None else native.compile_time_s
        g_native, g_c = (ca.vec(fn.map(n)(z, ca.repmat(c_par, 1, n)) - x_nodes[:, 1:])
                         for fn in (c if native is None else native.function, c))
        g = [g_c]
        x_phys = x_nodes * ca.repmat(xs, 1, n + 1)
        u_phys = xu[nx:, :] * ca.repmat(us, 1, n)
        tf = tf_s * ts
        xf = x_phys[:, n]
        if pr.terminal is not None:
            g.append(pr.terminal(xf, tf, q) / ps)
        if pr.path is not None:
            u_nodes = ca.horzcat(u_phys, u_phys[:, n - 1])
            cp = pr.path.map(n + 1)(x_phys, u_nodes, ca.repmat(p, 1, n + 1))
            g.append(ca.vec(cp / ca.repmat(cs, 1, n + 1)))
        self._nlp_ad = {"x": w, "p": par, "f": pr.objective(xf, tf, q) / os_, "g": ca.vertcat(*g)}  # SX c
        nlp = self._nlp = {**self._nlp_ad, "g": ca.vertcat(g_native, *g[1:])}  # what Ipopt evaluates
        self._grad = None if native is None else lagrangian_gradient(nlp, self._nlp_ad["g"])
        self.blocks = None  # the block Jacobian and Hessian (ocp.blocks), shared by the cold and warm solver
        if options.integrator == "rk4" and (options.compiled or not options.expanded):
            k, m = np.arange(n), nx + nu
            z_index = np.vstack([k * m + np.arange(m)[:, None], np.full((1 + ns, n), self.n_w - ns - 1)
                                 + np.arange(1 + ns)[:, None]])
            next_index = (k + 1) * m + np.arange(nx)[:, None]
            self.blocks = block_derivatives(c, z, c_par, z_index, next_index, self._nlp_ad,
                                            nlp["g"].size1() - n * nx, options.compiled, nlp["g"])
        self._solvers = {False: Buffered(self._nlpsol(False))}
        xk, uk, pk, hk = (ca.MX.sym(s, k) for s, k in (("x", nx), ("u", nu), ("p", n_p), ("h", 1)))
        interval = interval_map(pr.dynamics, options.integrator, options.substeps, options.cvodes_tol)
        xf_, tf_, q_ = ca.MX.sym("xf", nx), ca.MX.sym("tf"), ca.MX.sym("q", pr.nq)
        self._finish = Buffered(ca.Function("finish", [xk, uk, pk, hk, xf_, tf_, q_], [
            ca.densify(ca.jacobian(interval(xk, uk, pk, hk), xk)), pr.objective(xf_, tf_, q_)],
            ["x0", "u0", "p", "h", "xf", "tf", "q"], ["jac0", "phi"]))  # the costate at t_0, the objective
        self.n_g = nlp["g"].size1()
        self.build_time_s = time.perf_counter() - start

    def _nlpsol(self, warm: bool) -> ca.Function:
        blocks = {} if self.blocks is None else {"jac_g": self.blocks.jac_g, "hess_lag": self.blocks.hess_lag}
        if self._grad is not None:
            blocks["cache"] = {"nlp_grad": self._grad}
        return ca.nlpsol("multiple_shooting_warm" if warm else "multiple_shooting", "ipopt", self._nlp,
                         {**self.options.nlpsol_options(warm), **blocks})

    @property
    def compile_time_s(self) -> float:
        """Compilation of the blocks and of g in this build, s (0 if loaded from the cache or not native)."""
        return self._compile_time + (0.0 if self.blocks is None else self.blocks.compile_time_s)

    def _solver(self, warm: bool) -> Buffered:
        if warm not in self._solvers:
            self._solvers[warm] = Buffered(self._nlpsol(warm))
        return self._solvers[warm]

    # --- packing ---------------------------------------------------------------------
    def _pack(self, x_nodes, u, tf, static) -> np.ndarray:
        nx, nu, n = self._sizes
        xu = np.vstack([x_nodes[:n].T, u.T])
        return np.concatenate([xu.T.ravel(), x_nodes[n], [tf], static])

    def _unpack(self, w) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        nx, nu, n = self._sizes
        xu = w[:n * (nx + nu)].reshape(n, nx + nu)
        end = n * (nx + nu) + nx
        x_nodes = np.vstack([xu[:, :nx], w[n * (nx + nu):end]])
        return x_nodes, xu[:, nx:], float(w[end]), w[end + 1:]

    def _bounds(self, d: ProblemData):
        nx, nu, n = self._sizes
        xs, us = d.state_scale, d.control_scale
        lo_nodes, hi_nodes = np.tile(d.state_lower, (n + 1, 1)), np.tile(d.state_upper, (n + 1, 1))
        lo_nodes[0], hi_nodes[0] = d.initial_lower, d.initial_upper
        lo_nodes[n] = np.maximum(lo_nodes[n], d.final_lower)
        hi_nodes[n] = np.minimum(hi_nodes[n], d.final_upper)
        if np.any(lo_nodes[n] > hi_nodes[n]):
            i = int(np.flatnonzero(lo_nodes[n] > hi_nodes[n])[0])
            raise ValueError(f"final_lower/upper[{i}] contradict state_lower/upper[{i}]")
        ulo, uhi = np.tile(d.control_lower, (n, 1)), np.tile(d.control_upper, (n, 1))
        lbx = self._pack(lo_nodes / xs, ulo / us, d.tf_lower / d.time_scale, d.static_lower / d.static_scale)
        ubx = self._pack(hi_nodes / xs, uhi / us, d.tf_upper / d.time_scale, d.static_upper / d.static_scale)
        lbg = np.concatenate([np.zeros(n * nx), d.terminal_lower / d.terminal_scale,
                              np.tile(d.path_lower / d.path_scale, n + 1)])
        ubg = np.concatenate([np.zeros(n * nx), d.terminal_upper / d.terminal_scale,
                              np.tile(d.path_upper / d.path_scale, n + 1)])
        return lbx, ubx, lbg, ubg

    # --- solving ---------------------------------------------------------------------
    def solve(self, data: ProblemData, guess: Guess | ShootingResult) -> ShootingResult:
        """Solve one case from a guess.

        A :class:`ShootingResult` of this same solver is a *warm start* (primal and
        dual, Ipopt's warm_start_init_point); any other result or :class:`Guess` is
        resampled onto this grid and used as a cold primal guess.
        """
        if data.problem is not self.problem and data.problem != self.problem:
            raise ValueError("data belongs to a different problem than this solver")
        nx, nu, n = self._sizes
        lbx, ubx, lbg, ubg = self._bounds(data)
        par = data.nlp_parameters()
        warm = isinstance(guess, ShootingResult) and guess.options == self.options \
            and guess.problem == self.problem
        args = {"p": par, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if warm:
            args.update(x0=guess.w, lam_x0=guess.lam_x, lam_g0=guess.lam_g)
        else:
            g = guess.as_guess() if isinstance(guess, ShootingResult) else guess
            if not isinstance(g, Guess):
                raise ValueError(f"guess must be a Guess or a ShootingResult, got {type(guess).__name__}")
            x_g, u_g = g.on_grid(n)
            x_g[0] = np.clip(x_g[0], data.initial_lower, data.initial_upper)
            w0 = self._pack(x_g / data.state_scale, u_g / data.control_scale, g.tf / data.time_scale,
                            data.static_guess / data.static_scale)
            args["x0"] = np.clip(w0, lbx, ubx)
        sol, stats, wall = self._solver(warm)(args)
        return self._result(data, sol, stats, wall, warm, lbx, ubx, lbg, ubg)

    def _result(self, d, sol, stats, wall, warm, lbx, ubx, lbg, ubg) -> ShootingResult:
        nx, nu, n = self._sizes
        w = np.asarray(sol["x"]).ravel()
        lam_g = np.asarray(sol["lam_g"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        xs_nodes, us_, tfs, ss = self._unpack(w)
        x = xs_nodes * d.state_scale
        u = us_ * d.control_scale
        tf = tfs * d.time_scale
        static = ss * d.static_scale
        params, q = d.with_static(static)
        lam = lam_g[:n * nx].reshape(n, nx) * d.objective_scale / d.state_scale
        fin = self._finish({"x0": x[0], "u0": u[0], "p": params, "h": tf / n, "xf": x[n], "tf": tf,
                            "q": q})[0]
        costates = np.vstack([fin["jac0"].reshape(nx, nx, order="F").T @ lam[0], lam])
        viol = float(np.max(np.concatenate([lbg - g, g - ubg, lbx - w, w - ubx]), initial=0.0))
        status = str(stats.get("return_status", "unknown"))
        obj = float(fin["phi"][0])
        return ShootingResult(
            t=np.linspace(0.0, tf, n + 1), x=x, u=u, costates=costates, tf=tf, objective=obj,
            status=status, success=bool(stats.get("success", False)) and status == "Solve_Succeeded",
            acceptable_only=status == _FAILED_ACCEPTABLE, restoration_failed=status in _RESTORATION,
            iterations=int(stats.get("iter_count", -1)), wall_time_s=wall, constraint_violation=viol,
            warm=warm, data=d, options=self.options, w=w, lam_x=np.asarray(sol["lam_x"]).ravel(),
            lam_g=lam_g, static=static,
        )


@lru_cache(maxsize=64)
def multiple_shooting(problem: OptimalControlProblem,
                      options: ShootingOptions = ShootingOptions()) -> MultipleShooting:
    """The cached :class:`MultipleShooting` solver for (problem, options)."""
    return MultipleShooting(problem, options)
