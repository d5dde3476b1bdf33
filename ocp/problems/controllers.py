"""Deployment controllers behind one interface, and the sensor and actuator models they work through.

A controller maps the estimate to a tension command:
``command(stage, k, t, x_hat, running) -> T`` (N), called at every control step ``k`` of the
law's payout ``stage`` (the relay's: 0 its T1 stage, 1 its T2 stage) at time ``t`` (s from the
start; ``running`` 0 once the reel has stopped).  ``x_hat`` is the estimate of
:mod:`ocp.problems.closed_loop_chain`: the five states (length and rate measured, the in-plane angle
and its rate *estimated* by the model from them), then the stage's relative tension bias.  The open loop
commands a set point; a feedback controller the mean tension over the step (the
simulation leads the brake's lag, :meth:`Actuator.lead`).  Three controllers:

* :class:`OpenLoop`: the law's program (the relay's: T1, then T2; a switch fires on the length
  counter, ahead of its length by the brake's known delay, :meth:`Actuator.impulse_lead_s`) flown
  unchanged, the baseline of :mod:`ocp.problems.monte_carlo`;
* :class:`Tracking`: time-varying LQR about the law's nominal trajectory, gains from
  the CasADi Jacobians of the RK4 step along it (finite-horizon discrete Riccati
  recursion, :func:`lqr_gains`), the nominal tension divided by ``1 + b`` (the
  estimated bias) as feed-forward.  Two terminal designs (:data:`TRACKING_DESIGNS`):
  ``"terminal"`` (default) weighs the linearised entry-angle error (:func:`entry_sensitivity`),
  V_r and V_theta at the nominal lock; ``"entry"`` (the earlier design, for comparison) the entry
  angle and, weakly, the four states.  Beyond its horizon (the reel still paying out at the
  nominal lock time) the law holds its last tension / (1 + b) until the reel stops (braking at Tmax instead
  put the entry-only design's lock tension above Tmax in 24 % of the samples at 400 km);
* :class:`NMPC`: shrinking-horizon NMPC, re-solving at every ``period_s`` (every
  ``hold_period_s`` while its plan holds T1 far from the switch) the tension OCP
  from the estimate to a free lock time with
  :func:`ocp.shooting.multiple_shooting`, warm-started from its previous solution,
  the model's tension scaled by the estimated ``1 + b``: terminal conditions V_r = 0
  and r <= L + :data:`LENGTH_RESERVE_M` (the reel's reserve), objective the linearised
  entry angle's error about the nominal lock and, weakly, r - L (:func:`nmpc_problem`),
  i.e. the nominal's entry angle, not the largest theta_K.

Documented choices (not from the papers): :class:`Actuator` (set point rate limit 0.2 N/s, brake lag 1 s),
the same for every controller, and :class:`Sensors`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from models.tether import THETA, V_R, V_THETA, R, TetherModel, reel_at_rest
from ocp.integrators import rk4
from ocp.problem import Guess, OptimalControlProblem
from ocp.problems.relay import LENGTH_SCALE
from ocp.problems.release import STEPS, cut_entry
from ocp.problems.tether_ocp import TetherOCPOptions, tether_data
from ocp.shooting import ShootingResult, multiple_shooting

CONTROLLERS = ("open_loop", "tracking", "tracking_entry", "nmpc_rti", "nmpc")
"""``tracking_entry``: the tracking law's earlier terminal design; ``nmpc_rti``: the studies' NMPC (compiled,
:mod:`ocp.problems.nmpc_rti`); ``nmpc``: the one below (Ipopt, marched in Python: the reference)."""


def biased(p, b):
    """The model's parameters with the tension scaled by 1 + b: the inverse reduced mass p[3] carries it."""
    return ca.vertcat(p[0], p[1], p[2], p[3] * (1 + b))


@dataclass(frozen=True)
class Actuator:
    """Brake: set point rate-limited to ``rate_limit_N_s`` and clipped to [T1, Tmax]; the tension
    follows it with a first-order lag ``lag_s`` (s).  ``Actuator.ideal()``: neither."""

    lag_s: float = 1.0
    rate_limit_N_s: float = 0.2

    def __post_init__(self) -> None:
        if not (self.lag_s >= 0 and np.isfinite(self.lag_s)):
            raise ValueError(f"lag_s must be finite and >= 0, got {self.lag_s}")
        if not self.rate_limit_N_s > 0:
            raise ValueError(f"rate_limit_N_s must be > 0, got {self.rate_limit_N_s}")

    @classmethod
    def ideal(cls) -> "Actuator":
        return cls(0.0, np.inf)

    def set_point(self, demand, previous, h, lower: float, upper: float):
        """The set point sent to the brake: rate limit over a step of h s, then the bounds."""
        if np.isfinite(self.rate_limit_N_s):
            step = self.rate_limit_N_s * h
            demand = ca.fmin(ca.fmax(demand, previous - step), previous + step)
        return ca.fmin(ca.fmax(demand, lower), upper)

    def _mean_weight(self, h):
        """a in mean = a T(0) + (1 - a) u: the weight of the brake's start tension in its mean over h s."""
        if self.lag_s == 0:
            return 0.0
        decay = np.exp(-h / self.lag_s) if isinstance(h, float) else ca.exp(-h / self.lag_s)
        return self.lag_s / h * (1 - decay)

    def impulse_lead_s(self, start: float, target: float, h: float, lower: float, upper: float) -> float:
        """How early a set-point step from ``start`` to ``target`` N must fire, s, for the brake's impulse to
        match the ideal step's: its impulse deficit over steps of h s divided by the step (0 for the ideal
        brake).  The open loop leads its switch by this."""
        tension = previous = start
        deficit = 0.0
        for _ in range(100000):
            u = float(self.set_point(target, previous, h, lower, upper))
            tension, mean = self.respond(tension, u, h)
            deficit, previous = deficit + (target - float(mean)) * h, u
            if abs(target - float(tension)) < 1e-12 * abs(target - start) and u == target:
                break
        return deficit / (target - start)

    def lead(self, mean_tension, tension, h):
        """The set point whose mean tension over h s is ``mean_tension`` from the brake's tension now, N
        (the lag's inverse: a controller knowing the brake asks for a mean tension)."""
        a = self._mean_weight(h)
        return (mean_tension - a * tension) / (1 - a)

    def respond(self, tension, set_point, h):
        """(tension at the step's end, mean tension over the step) for a constant set point, N."""
        if self.lag_s == 0:
            return set_point, set_point
        decay = np.exp(-h / self.lag_s) if isinstance(h, float) else ca.exp(-h / self.lag_s)
        mean = set_point + (tension - set_point) * self.lag_s / h * (1 - decay)
        return set_point + (tension - set_point) * decay, mean


@dataclass(frozen=True)
class Sensors:
    """Length and rate sensors sampled at ``rate_hz``; the controller takes the latest sample.
    The length counter's errors (offset, scale factor, random walk) are the dispersion's
    (:class:`ocp.problems.monte_carlo.Counter`).  The rate sensor has a per-sample noise
    ``rate_noise_m_s`` and a per-run bias of 1-sigma ``rate_bias_m_s``.  The tether exit-angle
    sensor at the deployer reads theta with ``angle_noise_rad`` per sample (0.5 deg: a documented
    choice for an optical or potentiometer guide-arm sensor).  All Gaussian, 1-sigma.
    """

    rate_noise_m_s: float = 0.01
    rate_bias_m_s: float = 0.005
    rate_hz: float = 1.0
    angle_noise_rad: float = 0.0087

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if not (np.isfinite(getattr(self, f.name)) and getattr(self, f.name) >= 0):
                raise ValueError(f"Sensors.{f.name} must be finite and >= 0, got {getattr(self, f.name)}")
        if self.rate_hz <= 0:
            raise ValueError(f"Sensors.rate_hz must be > 0, got {self.rate_hz}")

    def scaled(self, factor: float) -> "Sensors":  # the noises and the bias times factor (stress: 3)
        return Sensors(*(v * (1 if k == "rate_hz" else factor) for k, v in dataclasses.asdict(self).items()))


@dataclass
class OpenLoop:
    """The law's program (the nominal mean tension of each control step, stages K long; the last beyond it); a
    stage the law ends on its length ends when the counter reads that length less ``lead_m[i]``."""

    program: object
    steps: int
    lead_m: object = ()
    name: str = "open_loop"
    feedback: bool = False
    symbolic: bool = True

    def command(self, stage, k, t, x_hat, running=1):
        return self.program[stage * self.steps + min(k, self.steps - 1)]


@dataclass
class Tracking:
    """T = T_nom / (1 + b) + K_k (x_hat - x_nom,k) on the first four states; gains from :func:`lqr_gains`.

    ``T_nom`` the law's program (:class:`OpenLoop`).  Feedback acts in the last stage only: before it the
    law flies the friction floor T1 (the relay's T1 stage), where feedback can only add tension, so it
    saturates on every step that asks for less (measured at 400 km: entry-angle sigma 0.055 deg with it,
    0.0096 without, open loop 0.036); the last stage has authority both ways and corrects the state that
    the stages before it left.
    """

    nominal_x: object  # (4, stages K) casadi matrix: the nominal's first four states, column stage K + k
    program: object
    gains: object  # (4, stages K) casadi matrix, N per state unit
    steps: int
    name: str = "tracking"
    feedback: bool = True
    symbolic: bool = True

    def command(self, stage, k, t, x_hat, running=1):
        K = self.steps
        feed_forward = self.program[stage * K + min(k, K - 1)] / (1 + x_hat[5])
        if k >= K:  # beyond the horizon: hold the nominal (bias-corrected) until the reel stops
            return feed_forward
        err = x_hat[:4] - self.nominal_x[:, stage * K + k]
        return feed_forward + ca.dot(self.gains[:, stage * K + k], err)


@lru_cache(maxsize=None)
def _step_jacobians(model: TetherModel) -> ca.Function:
    x, u, p, h = ca.SX.sym("x", model.nx), ca.SX.sym("u"), ca.SX.sym("p", model.n_params), ca.SX.sym("h")
    xf = rk4(model.deployment, 1)(x, u, p, h)[0]
    return ca.Function("step_jacobians", [x, u, p, h], [ca.jacobian(xf, x), ca.jacobian(xf, u)])


TRACKING_DESIGNS = {
    # name: (entry weight per rad^2, state weight, V_r weight, V_theta weight), scaled units (lqr_gains)
    "terminal": (1e10, 1.0, 1e6, 1e4),
    "entry": (1e10, 1.0, 0.0, 0.0),
}
"""The tracking law's terminal weights.  ``terminal`` (chosen): a 1e-5 rad (6e-4 deg) entry miss, a payout
rate of 0.011 m/s (1e-3 in V_r / (10 km w)) and a swing rate of 1e-2 w at the lock each cost as much as
one control step at Tmax (control weight 1 on (T / Tmax)^2); ``entry``: the earlier design (entry angle
only, 1 on the four scaled states)."""


def lqr_gains(model: TetherModel, p, nominal_x, program, steps_h, w: float, tmax: float, gradient,
              entry_weight: float = 1e10, terminal_weight: float = 1.0,
              control_weight: float = 1.0, rate_weight: float = 0.0, spin_weight: float = 0.0) -> np.ndarray:
    """Finite-horizon discrete LQR gains (stages, K, 4) along the nominal's last stage (before it: zero), N
    per unit; ``program`` (stages, K) the nominal tension per step, N, ``steps_h`` each stage's step, s.

    Scaled states (theta, V_theta / w, r / 10 km, V_r / (10 km w)), tension / Tmax;
    no running state cost, control weight ``control_weight``; terminal cost ``entry_weight`` times the
    square of the entry angle's linearised error (``gradient``, :func:`entry_sensitivity`, rad) plus
    ``terminal_weight`` on (theta - theta_K, V_theta, r - L, V_r), plus ``rate_weight`` on the scaled V_r
    and ``spin_weight`` on the scaled V_theta at the lock.
    """
    scale = np.array([1.0, 1 / w, 1 / LENGTH_SCALE, 1 / (LENGTH_SCALE * w)])
    jac = _step_jacobians(model)
    g = np.asarray(gradient)[:4] / scale
    S = entry_weight * np.outer(g, g) + terminal_weight * np.eye(4)
    S = S + np.diag([0.0, spin_weight, 0.0, rate_weight])
    gains = np.zeros((*nominal_x.shape[:2], 4))
    for k in reversed(range(nominal_x.shape[1])):  # the stages before the last fly the floor T1 (Tracking)
        A, B = (np.asarray(m) for m in jac(nominal_x[-1, k], program[-1, k], p, steps_h[-1]))
        A = scale[:, None] * A[:4, :4] / scale[None, :]  # nu is not fed back
        B = scale[:, None] * B[:4] * tmax
        G = np.linalg.solve(control_weight + B.T @ S @ B, B.T @ S @ A)  # u_scaled = -G x_scaled
        S = A.T @ S @ (A - B @ G)
        S = 0.5 * (S + S.T)
        gains[-1, k] = -(G.ravel() * scale) * tmax
    return gains


TIME_WEIGHT = 1e-6
"""Weight of the lock-time term of the NMPC objective (rad^2 per (w dt)^2): a regulariser only."""
SPIN_WEIGHT = 1e-4
"""Weight of V_theta at the lock in the NMPC objective (rad^2 per (V_theta / w)^2): a regulariser only."""
LENGTH_WEIGHT = 1e-6
"""Weight of the lock length's departure from L in the NMPC objective (rad^2 per (10 km)^2): a regulariser
only (1 km weighs as a 0.006 deg miss)."""
LENGTH_RESERVE_M = 2000.0
"""Tether on the reel beyond the design length L, m (a documented choice, about 6 % of L at 400 km): the
NMPC may lock anywhere short of L + LENGTH_RESERVE_M.  With r = L imposed, 8 % of its re-plans were
infeasible at the 1-sigma errors (400 km, 20 samples); with the reserve none, and the entry-angle sigma
fell from 0.19 to 0.05 of the open loop's, because the lock length is a second lever on the entry angle
(the open loop and the tracking law lock where the clock finds them: within +-100 m of L at 1 sigma,
up to 7.6 km beyond it at 3 sigma)."""


def cut_time(model: TetherModel, x_lock, p, swing_time_guess_s, steps: int = STEPS):
    """The cut time on the locked swing from ``x_lock``: two Newton steps on theta(ts) = 0 from the
    guess, s (symbolic or numeric)."""
    swing, ts = rk4(model.locked, steps), swing_time_guess_s
    for _ in range(2):
        xs = swing(x_lock, 0, p, ts)[0]
        ts = ts - xs[THETA] / xs[V_THETA]
    return ts


def entry_sensitivity(problem, x_lock, swing_time_s: float) -> np.ndarray:
    """d(entry angle)/d(x at the lock), rad per state unit (5,), at ``x_lock``: the lock (V_r := 0), the
    swing to the vertical (:func:`cut_time`), the cut and the flight (:func:`ocp.problems.release.cut_entry`),
    differentiated by CasADi."""
    model, sc = problem.model, problem.scenario
    x = ca.SX.sym("x", model.nx)
    locked = reel_at_rest(x)
    x_cut = rk4(model.locked, STEPS)(locked, 0, problem.params, cut_time(model, locked, problem.params,
                                                                          swing_time_s))[0]
    gamma = -ca.acos(cut_entry(model)(x_cut, problem.params, sc.capsule_fraction, sc.interface_radius)[3])
    return np.asarray(ca.Function("entry_gradient", [x], [ca.gradient(gamma, x)])(x_lock)).ravel()


@lru_cache(maxsize=None)
def nmpc_problem(model: TetherModel) -> OptimalControlProblem:
    """The NMPC's OCP: the model's deployment dynamics and the objective
    ``miss^2 + TIME_WEIGHT (w (t_f - t_nom))^2 + SPIN_WEIGHT (V_theta(t_f) / w)^2 + LENGTH_WEIGHT ((r(t_f) -
    L) / 10 km)^2``, ``miss = g . (x(t_f) - x_lock)`` the entry angle's error (rad) linearised about the
    nominal lock (:func:`entry_sensitivity`; it holds the lock length's effect too), ``L`` the nominal lock's
    length; ``q = (g, x_lock, t_nom s, w rad/s)``.  V_r = 0 and r <= L + :data:`LENGTH_RESERVE_M` at the
    lock are bounds of the data."""
    nx = model.nx
    xf, tf, q = ca.SX.sym("xf", nx), ca.SX.sym("tf"), ca.SX.sym("q", 2 * nx + 2)
    w = q[-1]
    miss = ca.dot(q[:nx], xf - q[nx:2 * nx])
    phi = (miss**2 + TIME_WEIGHT * (w * (tf - q[-2])) ** 2 + SPIN_WEIGHT * (xf[V_THETA] / w) ** 2
           + LENGTH_WEIGHT * ((xf[R] - q[nx + R]) / LENGTH_SCALE) ** 2)
    objective = ca.Function("entry_miss", [xf, tf, q], [phi], ["xf", "tf", "q"], ["phi"])
    return OptimalControlProblem(model.deployment, objective)


def nmpc_data(problem, length_m: float, tmax_N: float, gradient, x_lock, x_hat, params,
              nominal_remaining_s: float, options: TetherOCPOptions, lock_rate_max_m_s: float = 0.0):
    """The free OCP's data (:func:`ocp.problems.tether_ocp.tether_data`: bounds, V_r = 0 at the free final
    time; there r <= L + :data:`LENGTH_RESERVE_M` instead of r = L, V_theta free, and V_r up to
    ``lock_rate_max_m_s`` if above 0: a snatch-lock) for the NMPC: start at the estimate ``x_hat`` with the
    model's ``params``, objective :func:`nmpc_problem` aiming at the nominal entry angle (its ``gradient``
    at the nominal ``x_lock``) and, weakly, at the nominal remaining time (s)."""
    base = tether_data(problem, length_m, tmax_N, options)
    q = [*gradient, *x_lock, max(nominal_remaining_s, 0.0), problem.mean_motion]
    x0 = np.asarray(x_hat, dtype=float).ravel()
    lower, upper = base.final_lower.copy(), base.final_upper.copy()
    lower[V_THETA], upper[V_THETA] = -np.inf, np.inf
    lower[R], upper[R] = base.state_lower[R], length_m + LENGTH_RESERVE_M
    upper[V_R] = lock_rate_max_m_s
    return dataclasses.replace(base, problem=nmpc_problem(problem.model), q=q, initial_state=x0,
                               initial_lower=x0, initial_upper=x0, params=np.asarray(params).ravel(),
                               final_lower=lower, final_upper=upper, objective_scale=1e-6)


HOLD_MARGIN = 0.05
"""A plan holds T1 while its tension is below T1 + HOLD_MARGIN (Tmax - T1) (plans creep above T1)."""


@dataclass
class NMPC:
    """Shrinking-horizon NMPC (module doc).  Numeric only: the simulation marches step by step.

    The final time is free, so the lock comes when the plan ends (:meth:`lock_time`):
    at the friction floor T1 a capsule that fell behind cannot catch up with a fixed
    lock time.  Re-solves at the first control step at least 0.9 ``period_s`` after the last solve
    while more than ``min_horizon_s`` of the plan remain; while the plan holds T1
    (:data:`HOLD_MARGIN`) for more than ``lookahead_s`` more (the long T1 stage, whose only decision
    is when it ends) only every ``hold_period_s``.  In between, after a failed solve (whose answer
    is discarded) and near the end it plays the last accepted plan.  ``solves`` records each solve's
    Ipopt status, iterations and wall time.  Its plan holds V_r >= 0 at its nodes only and knows
    neither the brake's lag nor its rate limit, so the flown payout can dip below zero after a
    tension drop (-0.78 m/s for 20 s on the 300 km case's first sample).  ``lock_rate_max_m_s`` > 0
    lets it lock with the reel still paying out (a snatch, as the open loop's clock lock does); the
    default 0 locks at rest.  Ipopt stops at 50 iterations: the successful re-plans of 60 samples at 3x
    the errors (400 km, 4290 solves) took at most 27, the failed ones up to 500 and 1.1 s; capped, the
    same 61 fail and the longest solve is 0.07 s.
    """

    problem: object  # models.deorbit.DeorbitProblem
    length_m: float
    tmax_N: float
    gradient: np.ndarray  # the nominal's entry sensitivity at its lock, rad per state unit
    x_lock: np.ndarray  # the nominal's state at the lock
    nominal_lock_s: float
    first_guess: Guess
    period_s: float = 10.0
    min_horizon_s: float = 45.0
    hold_period_s: float = 60.0
    lookahead_s: float = 120.0
    lock_rate_max_m_s: float = 0.0
    options: TetherOCPOptions = TetherOCPOptions(intervals=12, substeps=3,
                                                 ipopt={"tol": 1e-6, "max_iter": 50})
    name: str = "nmpc"
    feedback: bool = True
    symbolic: bool = False

    def __post_init__(self) -> None:
        if not (np.isfinite(self.lock_rate_max_m_s) and self.lock_rate_max_m_s >= 0):
            raise ValueError(f"lock_rate_max_m_s must be finite and >= 0, got {self.lock_rate_max_m_s}")
        self.solves: list[dict] = []
        self._plan: ShootingResult | None = None
        self._plan_start = 0.0
        self._last_solve = -np.inf
        self._hold_until = -np.inf  # when the accepted plan first leaves T1, s from the start

    def solve_from(self, x_hat, t: float) -> ShootingResult:
        """One NMPC solve from the estimate at time t (s) (state, then the tension bias), warm-started
        from the previous one."""
        params = np.asarray(biased(self.problem.params, x_hat[5])).ravel()
        data = nmpc_data(self.problem, self.length_m, self.tmax_N, self.gradient, self.x_lock, x_hat[:5],
                         params, self.nominal_lock_s - t, self.options, self.lock_rate_max_m_s)
        guess = self._plan if self._plan is not None else self.first_guess
        return multiple_shooting(data.problem, self.options.shooting()).solve(data, guess)

    def lock_time(self) -> float:
        """When the current plan ends (the lock), s from the start; the nominal before any plan."""
        return self.nominal_lock_s if self._plan is None else self._plan_start + self._plan.tf

    def command(self, phase, k, t, x_hat, running=1):
        t = float(t)
        holding = self._hold_until - t > self.lookahead_s
        due = t - self._last_solve >= 0.9 * (self.hold_period_s if holding else self.period_s)
        if due and self.lock_time() - t > self.min_horizon_s:
            res = self.solve_from(np.asarray(x_hat).ravel(), t)
            self._last_solve = t
            self.solves.append({"t_s": t, "status": res.status, "success": res.success,
                                "iterations": res.iterations, "wall_time_s": res.wall_time_s})
            if res.success:
                self._plan, self._plan_start = res, t
                t1 = self.problem.scenario.T1_N
                above = np.flatnonzero(res.u[:, 0] > t1 + HOLD_MARGIN * (self.tmax_N - t1))
                self._hold_until = t + (res.t[above[0]] if above.size else 0.0)
        if self._plan is None:
            raise RuntimeError("NMPC has no plan: the first solve failed")
        plan = self._plan
        i = int(np.clip(np.searchsorted(plan.t, t - self._plan_start, side="right") - 1, 0, len(plan.u) - 1))
        return float(plan.u[i, 0])
