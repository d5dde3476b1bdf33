"""Real-time-iteration NMPC: one Gauss-Newton QP per re-plan, a CasADi function end to end.

The plan is a tension program on ``N`` (:data:`INTERVALS`) equal intervals from the plan's
start ``t_s`` to its lock time ``tau`` (s from the start of deployment, free): ``plan = (u_1 ..
u_N, t_s, tau)`` [N, s, s].  A re-plan at time ``t`` from the estimate ``z`` (the
:mod:`ocp.problems.estimator` state: theta, V_theta, r, V_r, nu and the tension bias b):

1. **shift**: the old plan is resampled on the new grid from ``t`` to ``tau`` (each new interval
   takes the old tension at its midpoint);
2. **linearise**: single shooting of the rigid model (:mod:`models.tether`, tension scaled by
   ``1 + b``) from ``z`` over the ``N`` intervals, :data:`SUBSTEPS` RK4 steps each; the lock state
   ``x_N`` and the payout rates at the nodes, and their CasADi Jacobians in ``(u, tau)``;
3. **QP** (Gauss-Newton, dense, :func:`_qp_data`): minimise the squares of the NMPC's residuals (the same
   objective as :func:`ocp.problems.controllers.nmpc_problem`: the linearised entry miss
   ``g . (x_N - x_lock)``, ``TIME_WEIGHT``, ``SPIN_WEIGHT`` and ``LENGTH_WEIGHT`` terms), plus a step
   penalty :data:`STEP_WEIGHT` on ``(du / Tmax)^2`` and ``(w dtau)^2`` (the Levenberg-Marquardt term that
   makes the step unique: four residuals, ``N + 1`` unknowns), subject to the linearised
   ``0 <= V_r(tau) <= lock_rate_max``, ``r(tau) <= L + LENGTH_RESERVE_M``, ``V_r >= 0`` at the inner
   nodes (all soft: slacks with an exact-penalty weight, so the QP is feasible for any data), the trust
   region :data:`TRUST_REGION`, ``T1 <= u <= Tmax`` and ``t + MIN_HORIZON_S <= tau <= tau_max``; solved by
   a fixed number of interior-point iterations written in CasADi (:func:`ocp.problems.soft_qp.solve`), so a
   compiled sample has no solver that can fail;
4. **accept** the step unless its arithmetic broke down (a non-finite prediction or QP answer): then that
   iteration takes no step and the solve counts as failed.

Why the earlier version missed by 1 deg (10 samples at 400 km, 1-sigma errors): its step penalty was 1e-4,
so the QP's Hessian spanned 1e-4 .. 6e6, and CasADi's ``qrqp`` returned steps outside their own bounds
(tensions below T1 and above Tmax) while reporting success; the plans then diverged.  With the step
penalty 1.0 ``qrqp`` agreed with daqp but still stopped at its iteration limit on 35 of 461 re-plans at 3x
the errors, and a failed ``conic`` call aborts a whole generated C function, so the QP is now solved by
:mod:`ocp.problems.soft_qp` (30 interior-point iterations, each one LDL' written out in SX; with CasADi's
sparse ``ldl`` called twice in each, a re-plan cost 7x more).

This is not the shrinking-horizon NMPC of :class:`ocp.problems.controllers.NMPC` (Ipopt to
convergence on a multiple-shooting transcription): each re-plan takes one step of that problem's
Gauss-Newton iteration from the shifted previous plan (the first, from the nominal program,
:data:`FIRST_ITERATIONS`).  Its grid (12 intervals, the time scaled by the free lock time) and its
objective are the Ipopt NMPC's.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from models.tether import V_R, V_THETA, R, TetherModel
from ocp.integrators import rk4
from ocp.problems.controllers import (
    LENGTH_RESERVE_M,
    LENGTH_WEIGHT,
    SPIN_WEIGHT,
    TIME_WEIGHT,
    entry_sensitivity,
)
from ocp.problems.monte_carlo import REST_STRETCH
from ocp.problems.relay import LENGTH_SCALE
from ocp.problems.soft_qp import solve

INTERVALS = 12
"""Plan intervals (the Ipopt NMPC's)."""
SUBSTEPS = 2
"""RK4 steps per plan interval in the prediction."""
FIRST_ITERATIONS = 6
"""Gauss-Newton iterations of the first plan (from the nominal program); every later re-plan takes one."""
MIN_HORIZON_S = 45.0
"""No re-plan closer than this to the plan's lock (the Ipopt NMPC's min_horizon_s), s."""
STEP_WEIGHT = 1.0
"""Weight of the step penalty relative to the objective's unit (a 1e-4 rad entry miss squared): a step of 0.01
Tmax on one interval costs as much as a 1e-6 rad miss.  At 1e-4 (the earlier value) the QP's Hessian spanned
1e-4 .. 6e6 (10 samples at 400 km): qrqp then returned steps outside their own bounds while reporting success
(at t = 61 s of sample 0: cost -119 where the optimum, by daqp, HiGHS, OSQP and qpOASES alike, is -8.59), and
those plans drove the entry miss to 1 deg; at 1.0 the 10 samples fly the same with qrqp as with daqp (largest
miss 0.0016 deg)."""
ROW_SCALE = ca.DM([0.01, 1.0, *[0.01] * (INTERVALS - 1)])
"""Units of the constraint rows (V_r at the lock m/s, the lock length m, V_r at the inner nodes m/s)."""
TENSION_CEILING = 0.9
"""The plan's tensions are at most this times Tmax / (1 + b) (b the estimated bias): the true tension, the set
point times 1 + bias + noise, then stays below Tmax but for the noise (5 % per segment at 1 sigma).  With
the plan up to Tmax the lock's peak tension (the braking tension when the reel stops) was above Tmax in
18.5 % of 200 samples at 500 km (1 sigma)."""
TRUST_REGION = 0.2
"""Largest step of one Gauss-Newton iteration in the QP's units (0.2 Tmax on a tension, 0.2 / w on the lock
time: 180 s at 400 km)."""
MISS_SCALE_RAD = 1e-4
"""The objective's unit: residuals are divided by this (the QP sees O(1) numbers)."""
DATA = ("g", 5), ("x_lock", 5), ("t_lock", 1), ("w", 1), ("length", 1), ("T1", 1), ("tmax", 1), \
    ("p", 4), ("lock_rate_max", 1), ("tau_max", 1), ("brake", 1)
"""The re-plan's data vector ``qn``: entry gradient at the nominal lock (rad per state unit), the nominal
lock state, its time s, the mean motion rad/s, L m, T1 and Tmax N, the model's nominal parameters, the
largest payout rate at the lock m/s, the latest lock time s, the least tension beyond the planned lock N
(the nominal's T2, :func:`command`)."""
NQ = sum(n for _, n in DATA)


def split(qn) -> dict:
    """The named parts of ``qn`` (:data:`DATA`)."""
    out, at = {}, 0
    for name, size in DATA:
        out[name], at = qn[at:at + size], at + size
    return out


def plan_tension(plan, t, brake=0.0):
    """The plan's tension at time t (s): the interval holding t; beyond the planned lock the last one, at
    least ``brake`` N (the command that brings a reel still paying out to rest: :func:`command`)."""
    n = plan.shape[0] - 2
    t_s, tau = plan[n], plan[n + 1]
    i = ca.fmin(ca.fmax(ca.floor(n * (t - t_s) / (tau - t_s)), 0), n - 1)
    inside = sum(plan[j] * (i == j) for j in range(n))
    return ca.if_else(t < tau, inside, ca.fmax(inside, brake))


def command(plan, t, qn):
    """The NMPC's tension at time t: :func:`plan_tension`, braking beyond the planned lock at no less than the
    nominal's T2 (``qn``'s ``brake``).  A plan ends with the reel predicted at rest, often on a tension below
    the one that holds the locked line (sample 19 at 400 km, 1 sigma: 0.52 N where about 0.7 N holds it);
    the reel, a few cm/s short of rest at the plan's end, then paid out again under the plan's last tension
    and was still at 10 m/s when the stretch ran out (a 10 m/s snatch, 0.07 deg miss).  The T2 stage's
    tension stops it within seconds and stays below Tmax under the errors (the open loop brakes under it)."""
    return plan_tension(plan, t, split(qn)["brake"])


def nominal_plan(T1, T2, t1, t2, n: int = INTERVALS):
    """The relay program (T1 for t1, then T2 until t1 + t2) as a plan from t = 0."""
    tau = t1 + t2
    mids = [(j + 0.5) * tau / n for j in range(n)]
    return ca.vertcat(*[ca.if_else(m < t1, T1, T2) for m in mids], 0, tau)


@lru_cache(maxsize=None)
def _interval(model: TetherModel) -> ca.Function:
    """(x, u, p, h) -> (x after one plan interval of h s, its Jacobians in x, u and h): :data:`SUBSTEPS` RK4
    steps of the model (SX, differentiated by CasADi)."""
    x, u, p, h = ca.SX.sym("x", 5), ca.SX.sym("u"), ca.SX.sym("p", 4), ca.SX.sym("h")
    xf = rk4(model.deployment, SUBSTEPS)(x, u, p, h)[0]
    return ca.Function(f"rti_interval_{model.name}", [x, u, p, h],
                       [xf, ca.jacobian(xf, x), ca.jacobian(xf, u), ca.jacobian(xf, h)])


@lru_cache(maxsize=None)
def _linearisation(model: TetherModel) -> ca.Function:
    """(z, u, tau, t, qn) -> (residuals, their Jacobian, constraint rows, their Jacobian, lower, upper)
    of the QP about the plan ``u`` (N) locking at tau, from the estimate z at time t (module doc).  The
    sensitivities in ``v = (u, tau)`` are carried through the intervals by the chain rule on
    :func:`_interval`'s Jacobians (``dx_j+1/dv = A dx_j/dv + B e_j + C / N`` on tau: the small C code of
    one interval, called N times)."""
    n = INTERVALS
    z, u, tau, t, qn = (ca.MX.sym("z", 6), ca.MX.sym("u", n), ca.MX.sym("tau"), ca.MX.sym("t"),
                        ca.MX.sym("qn", NQ))
    q = split(qn)
    p = ca.vertcat(q["p"][:3], q["p"][3] * (1 + z[5]))
    interval = _interval(model)
    h = (tau - t) / n
    x, dx, rates, drates = z[:5], ca.MX.zeros(5, n + 1), [], []
    for j in range(n):
        x, A, B, C = interval(x, u[j], p, h)
        dx = A @ dx + ca.horzcat(ca.MX.zeros(5, j), B, ca.MX.zeros(5, n - j - 1), C / n)
        rates.append(x[V_R])
        drates.append(dx[V_R, :])
    w = q["w"]
    weights = ca.vertcat(1, ca.sqrt(TIME_WEIGHT) * w, ca.sqrt(SPIN_WEIGHT) / w,
                         ca.sqrt(LENGTH_WEIGHT) / LENGTH_SCALE) / MISS_SCALE_RAD
    res = weights * ca.vertcat(ca.dot(q["g"], x - q["x_lock"]), tau - q["t_lock"], x[V_THETA],
                               x[R] - q["length"])
    jres = weights * ca.vertcat(q["g"].T @ dx, ca.horzcat(ca.MX.zeros(1, n), 1), dx[V_THETA, :], dx[R, :])
    cons = ca.vertcat(x[V_R], x[R] - q["length"] - LENGTH_RESERVE_M, *rates[:-1])
    jcons = ca.vertcat(dx[V_R, :], dx[R, :], *drates[:-1])
    lower = ca.vertcat(0, -ca.inf, *[0] * (n - 1))
    upper = ca.vertcat(q["lock_rate_max"], 0, *[ca.inf] * (n - 1))
    return ca.Function(f"rti_linearisation_{model.name}", [z, u, tau, t, qn],
                       [res, jres, cons, jcons, lower, upper])


LOWER_ROWS = (0, *range(2, INTERVALS + 1))
"""Constraint rows with a lower side (V_r at the lock >= 0, V_r >= 0 at the inner nodes)."""
UPPER_ROWS = (0, 1)
"""Constraint rows with an upper side (V_r at the lock <= lock_rate_max, r at the lock <= L + the reserve)."""


@lru_cache(maxsize=None)
def _qp_data(model: TetherModel) -> ca.Function:
    """(z, u, tau, t, qn) -> (H, g, A, lower, upper, lbx, ubx, finite): the QP of one Gauss-Newton
    iteration about the plan ``u`` locking at ``tau`` (module doc, step 3; its variables ``du / Tmax`` and
    ``w dtau``, its rows in :data:`ROW_SCALE` units) as :func:`ocp.problems.soft_qp.solve` takes it; zero
    data and ``finite`` 0 where the prediction broke down (a NaN)."""
    n = INTERVALS
    z, u, tau, t, qn = (ca.MX.sym("z", 6), ca.MX.sym("u", n), ca.MX.sym("tau"), ca.MX.sym("t"),
                        ca.MX.sym("qn", NQ))
    q = split(qn)
    unit = ca.vertcat(q["tmax"] * ca.DM.ones(n), 1 / q["w"])  # the QP's variables: du / Tmax, w dtau
    res, jres, cons, jcons, lower, upper = _linearisation(model)(z, u, tau, t, qn)
    finite = ca.vertcat(ca.vec(res), ca.vec(jres), ca.vec(cons), ca.vec(jcons))
    finite = ca.mmin(ca.fabs(ca.densify(finite)) < ca.inf)
    res, jres, cons, jcons = (ca.if_else(finite, v, 0) for v in (res, jres, cons, jcons))
    scale = ca.diag(1 / ROW_SCALE)
    jres, jcons = jres @ ca.diag(unit), scale @ jcons @ ca.diag(unit)
    cons, lower, upper = (scale @ v for v in (cons, lower, upper))
    lbx = ca.fmax(ca.vertcat(q["T1"] - u, t + MIN_HORIZON_S - tau) / unit, -TRUST_REGION)
    ceiling = TENSION_CEILING * q["tmax"] / (1 + z[5])  # the estimated true tension's, N
    ubx = ca.fmin(ca.vertcat(ceiling - u, q["tau_max"] - tau) / unit, TRUST_REGION)
    lbx = ca.fmin(lbx, ubx)  # (only a plan already broken by a failed iteration has them crossed)
    data = (jres.T @ jres + STEP_WEIGHT * ca.MX.eye(n + 1), jres.T @ res, jcons, lower - cons, upper - cons,
            lbx, ubx)
    return ca.Function(f"rti_qp_data_{model.name}", [z, u, tau, t, qn], [*data, finite])


def _shift(plan, t):
    """The plan resampled on the grid from t to its lock time (module doc, step 1)."""
    n = INTERVALS
    tau = plan[n + 1]
    u = [plan_tension(plan, t + (j + 0.5) * (tau - t) / n) for j in range(n)]
    return ca.vertcat(*u, t, tau)


@lru_cache(maxsize=None)
def replan(model: TetherModel, iterations: int = 1) -> ca.Function:
    """(z, plan, t, qn) -> (plan, failed): ``iterations`` Gauss-Newton QP steps from the shifted plan (module
    doc); ``failed`` 1 where an iteration's prediction or QP answer was not finite (that iteration took no
    step)."""
    n = INTERVALS
    z, plan, t, qn = ca.MX.sym("z", 6), ca.MX.sym("plan", n + 2), ca.MX.sym("t"), ca.MX.sym("qn", NQ)
    q, qp_data = split(qn), _qp_data(model)
    current, failed = _shift(plan, t), 0
    for _ in range(iterations):
        u, tau = current[:n], current[n + 1]
        *data, finite = qp_data(z, u, tau, t, qn)
        dv, ok = solve(*data, LOWER_ROWS, UPPER_ROWS)
        ok = ok * finite
        failed = ca.fmax(failed, 1 - ok)
        step = ca.if_else(ok, dv * ca.vertcat(q["tmax"] * ca.DM.ones(n), 1 / q["w"]), 0)
        current = ca.vertcat(u + step[:n], t, tau + step[n])
    return ca.Function(f"rti_replan_{model.name}_{iterations}", [z, plan, t, qn], [current, failed],
                       ["z", "plan", "t", "qn"], ["plan_f", "failed"])


def data(nom, lock_rate_max_m_s: float = 0.0) -> np.ndarray:
    """The NMPC's data ``qn`` (:data:`DATA`) for the nominal ``nom``."""
    problem, sol = nom.internal, nom.solution
    gradient = entry_sensitivity(problem, nom.x_lock[:5], sol.swing_time_s)
    tau_max = sol.phase1_time_s + REST_STRETCH * sol.phase2_time_s - nom.h[1]
    return np.concatenate([gradient, nom.x_lock[:5], [sol.deployment_time_s, problem.mean_motion,
                                                      sol.length_m, problem.scenario.T1_N, nom.tmax_N],
                           np.asarray(problem.params[:4]).ravel(), [lock_rate_max_m_s, tau_max, sol.T2_N]])


PERIOD_S = 10.0
"""Re-plan period, s (the Ipopt NMPC's ``period_s``)."""
HOLD_PERIOD_S = 60.0
"""Re-plan period on the T1 stage until :data:`LOOKAHEAD_S` before the nominal switch, s (the Ipopt NMPC's
``hold_period_s``, there decided by its plan, here by the nominal clock)."""
LOOKAHEAD_S = 120.0


def schedule(h: tuple, steps: int, stretch: int, t1: float) -> tuple:
    """Which control steps re-plan, per phase ((steps,), (stretch steps,) arrays of 0/1): the first step, then
    the first step at least 0.9 of the period after the last re-plan, on the nominal clock (T1 stage: steps
    of h[0] s; T2 stage from t1, steps of h[1] s); the period :data:`HOLD_PERIOD_S` until :data:`LOOKAHEAD_S`
    before t1, :data:`PERIOD_S` after."""
    flags, last = ([], []), -float("inf")
    for phase, count in ((0, steps), (1, stretch * steps)):
        for k in range(count):
            t = k * h[0] if phase == 0 else t1 + k * h[1]
            period = HOLD_PERIOD_S if t < t1 - LOOKAHEAD_S else PERIOD_S
            due = t - last >= 0.9 * period
            flags[phase].append(1.0 if due else 0.0)
            last = t if due else last
    return tuple(flags)


class RTI:
    """The RTI NMPC as a controller of :func:`ocp.problems.closed_loop_chain.simulate` (numeric inputs
    only): the Python march of the algorithm that :mod:`ocp.problems.closed_loop_compiled` runs compiled.
    Re-plans where :func:`schedule` says, while the reel runs (``running``: a locked line needs no plan) and
    more than :data:`MIN_HORIZON_S` of the plan remain;
    ``solves`` records each (time, failed)."""

    name, feedback, symbolic = "nmpc_rti", True, True

    def __init__(self, model: TetherModel, qn, plan0, flags: tuple):
        self.model, self.qn, self.plan, self.flags = model, ca.DM(qn), ca.DM(plan0), flags
        self.solves: list[dict] = []

    def command(self, phase, k, t, x_hat, running=1):
        if self.flags[phase][k] and float(running) and float(self.plan[-1] - t) > MIN_HORIZON_S:
            plan, failed = replan(self.model, 1 if self.solves else FIRST_ITERATIONS)(x_hat, self.plan, t,
                                                                                        self.qn)
            self.plan = plan
            self.solves.append({"t_s": float(t), "success": not float(failed)})
        return command(self.plan, t, self.qn)
