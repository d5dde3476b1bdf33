"""The relay-law boundary value problem (Ishkov & Sheynikov 2009, sections 1.2-1.4).

Relay law (6): ``T = T1`` while ``r < r_n``, ``T = T2`` after.  From the start
state x0 (theta = 0, r = r0, V_r = V_r0, V_theta = 0) the tether pays out with
T1 for a time t1 (so r_n = r(t1)), then with T2 for t2, and must stop exactly at
the extreme of the swing:

    r(t1 + t2) = L,   V_r(t1 + t2) = 0,   V_theta(t1 + t2) = 0.

It is then locked and swings back to the vertical for ts, where ``theta = 0``
and the tether is cut.  Phase durations are unknowns, so no event detection is
needed: the unknowns are ``z = (T2, t1, t2, ts)`` and, in design mode, also L,
with one more equation: the entry angle at the interface equals a target.  The
residual is scaled (lengths by 10 km, times by the mean motion) so the solver
sees numbers near 1.  Each phase is integrated by fixed-step RK4
(:mod:`ocp.integrators`); the problem object (:class:`models.deorbit.DeorbitProblem`)
hands over the numbers and its tether model: ``dynamics()``, ``locked_dynamics()``,
``locked_tension()`` and ``capsule_inertial_state`` (the inextensible tether of
:mod:`models.tether`, or the elastic one of :mod:`models.elastic`).  Indices 0-4 of
every model's state are (theta, V_theta, r, V_r, nu).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from models import entry, tether
from models.tether import NU, R, THETA, V_R, V_THETA
from ocp.integrators import rk4
from ocp.roots import RootResult, RootSolver

LENGTH_SCALE = 1e4
"""Length unit of the scaled residuals, m."""


def _layout(nx: int, n_p: int) -> tuple[dict, int]:
    """Layout of the numeric vector q handed to the residual: p, x0, then the scalars."""
    q = {"p": slice(0, n_p), "x0": slice(n_p, n_p + nx)}
    scalars = ("T1", "L", "s", "r_e", "cos_t", "sin_t", "w_ref")
    q.update({name: n_p + nx + i for i, name in enumerate(scalars)})
    return q, n_p + nx + len(scalars)


_Q, _NQ = _layout(5, 4)  # the inextensible model's layout (used by the calibration)
_RIGID = (tether.deployment_dynamics(), tether.locked_dynamics(), tether.capsule_inertial_state)


def _model(problem) -> tuple:
    """(deployment dynamics, locked dynamics, capsule state function) of the problem's tether model."""
    return problem.dynamics(), problem.locked_dynamics(), problem.capsule_inertial_state


@dataclass(frozen=True)
class RelayOptions:
    """Method settings: RK4 steps per phase, residual tolerance, iteration limit."""

    steps_per_phase: int = 60
    tol: float = 1e-10
    max_iter: int = 30

    def __post_init__(self) -> None:
        if self.steps_per_phase < 4:
            raise ValueError(f"steps_per_phase must be >= 4, got {self.steps_per_phase}")
        if not 0 < self.tol < 1e-3:
            raise ValueError(f"tol must be in (0, 1e-3), got {self.tol}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {self.max_iter}")


def _phases(z, q, steps, model=_RIGID):
    """Symbolic chain: end states and trajectories of deployment 1, 2 and the swing."""
    Q, _ = _layout(model[0].size1_in(0), model[0].size1_in(2))
    p, x0, w_ref = q[Q["p"]], q[Q["x0"]], q[Q["w_ref"]]
    deploy = rk4(model[0], steps)
    swing = rk4(model[1], steps)
    x1, traj1 = deploy(x0, q[Q["T1"]], p, z[1] / w_ref)
    x2, traj2 = deploy(x1, z[0], p, z[2] / w_ref)
    x3, traj3 = swing(x2, 0, p, z[3] / w_ref)
    return (x1, x2, x3), (traj1, traj2, traj3)


@lru_cache(maxsize=None)
def _chain_functions(steps: int, design: bool, model=_RIGID) -> tuple[ca.Function, ca.Function]:
    """(residual(z, q), chain(z, q) -> x1, x2, x3, X1, X2, X3), built once per setting."""
    layout, nq = _layout(model[0].size1_in(0), model[0].size1_in(2))
    z = ca.SX.sym("z", 5 if design else 4)
    q = ca.SX.sym("q", nq)
    (x1, x2, x3), trajs = _phases(z, q, steps, model)
    length = z[4] * LENGTH_SCALE if design else q[layout["L"]]
    w_ref = q[layout["w_ref"]]
    res = [
        (x2[R] - length) / LENGTH_SCALE,
        x2[V_R] / (w_ref * LENGTH_SCALE),
        x2[V_THETA] / w_ref,
        x3[THETA],
    ]
    if design:
        p = q[layout["p"]]
        radius, speed, gamma = model[2](x3, p, q[layout["s"]])
        cos_e = entry.entry_cosine(radius, speed, gamma, p[0], q[layout["r_e"]])
        # (cos gamma_e - cos gamma_t) / sin|gamma_t| ~ gamma_e - gamma_t in rad near the target
        res.append((cos_e - q[layout["cos_t"]]) / q[layout["sin_t"]])
    mode = "design" if design else "fixed"
    residual = ca.Function(f"relay_residual_{mode}_{steps}", [z, q], [ca.vertcat(*res)],
                           ["z", "q"], ["res"])
    chain = ca.Function(f"relay_chain_{mode}_{steps}", [z, q], [x1, x2, x3, *trajs],
                        ["z", "q"], ["x1", "x2", "x3", "X1", "X2", "X3"])
    return residual, chain


@lru_cache(maxsize=None)
def _solver(options: RelayOptions, design: bool, model=_RIGID) -> RootSolver:
    residual, _ = _chain_functions(options.steps_per_phase, design, model)
    n = 5 if design else 4
    lower = np.zeros(n)
    upper = np.full(n, np.inf)
    return RootSolver(residual, lower, upper, options.tol, options.max_iter)


@dataclass(frozen=True)
class RelaySolution:
    """Relay BVP, swing and cut for one case; SI units, angles in rad.

    ``converged`` is True only if the root solve succeeded and the answer is
    physical (positive durations and T2, the tether paying out throughout, the cut
    at the first return to the vertical, L inside the orbit's range); otherwise
    ``reason`` says why not.  ``delta_v_m_s`` is the paper's pendulum speed at the
    cut: the capsule's speed relative to the point of the tether line co-rotating
    with the orbit, ``s r |V_theta|`` (s = M_s / (M_s + m_A)); the release speed
    itself is ``release_speed_m_s``.
    """

    length_m: float
    T2_N: float
    r_n_m: float
    phase1_time_s: float
    phase2_time_s: float
    swing_time_s: float
    theta_K: float
    delta_v_m_s: float
    max_tension_N: float
    release_radius_m: float
    release_speed_m_s: float
    release_flight_path_angle: float
    entry: entry.EntryConditions
    solve: RootResult
    converged: bool
    reason: str
    z: np.ndarray
    trajectory: dict

    @property
    def deployment_time_s(self) -> float:
        """Duration of the controlled deployment (both relay phases), s."""
        return self.phase1_time_s + self.phase2_time_s

    @property
    def k_ratio(self) -> float:
        """The paper's k = (r_n - r0) / (L - r0)."""
        r0 = self.trajectory["x"][0, R]
        return (self.r_n_m - r0) / (self.length_m - r0)

    def summary(self) -> dict:
        """Flat dict with units in the keys (JSON- and DataFrame-ready)."""
        e = self.entry
        return {
            "length_m": self.length_m, "r_n_m": self.r_n_m, "T2_N": self.T2_N,
            "k": self.k_ratio, "theta_K_deg": float(np.degrees(self.theta_K)),
            "deployment_time_s": self.deployment_time_s, "swing_time_s": self.swing_time_s,
            "delta_v_m_s": self.delta_v_m_s, "max_tension_N": self.max_tension_N,
            "entry_reached": e.reaches, "entry_angle_deg": e.flight_path_angle_deg,
            "entry_speed_km_s": e.speed / 1e3, "time_to_interface_s": e.time_to_interface,
            "downrange_deg": float(np.degrees(e.downrange_angle)),
            "converged": self.converged, "reason": self.reason,
            "solver_status": self.solve.status, "solver_method": self.solve.method,
            "iterations": self.solve.iterations, "residual_norm": self.solve.residual_norm,
            "wall_time_s": self.solve.wall_time_s,
        }


def _q(problem, length_m, target_deg):
    """The numeric vector q of the residual for this problem, length and entry target."""
    s = problem.scenario
    layout, nq = _layout(problem.x0.size, problem.params.size)
    q = np.zeros(nq)
    q[layout["p"]] = problem.params
    q[layout["x0"]] = problem.x0
    q[layout["T1"]] = s.T1_N
    q[layout["L"]] = length_m if length_m is not None else np.nan
    q[layout["s"]] = s.capsule_fraction
    q[layout["r_e"]] = s.interface_radius
    target = np.radians(s.entry_angle_target_deg if target_deg is None else target_deg)
    q[layout["cos_t"]], q[layout["sin_t"]] = np.cos(target), np.abs(np.sin(target))
    q[layout["w_ref"]] = problem.mean_motion
    return q


def cold_guess(problem, length_m: float) -> np.ndarray:
    """Scaled unknowns (T2, t1, t2, ts) from a Coriolis-free estimate of the two phases.

    Phase 1: r'' = 3 w^2 r - M2 T1 from rest gives r(t) = r* + (r0 - r*) cosh(sqrt3 w t);
    the switch is put at k = 0.85 of the way to L (the middle of the paper's range).
    Phase 2: constant deceleration to rest at L.  The swing lasts a quarter of the
    gravity-gradient pendulum's period for an amplitude of 55 deg.
    """
    s = problem.scenario
    w = problem.mean_motion
    r0 = s.r0_m
    m2 = s.inverse_reduced_mass
    r_star = m2 * s.T1_N / (3 * w**2)
    r_n = r0 + 0.85 * (length_m - r0)
    growth = max((r_n - r_star) / max(r0 - r_star, 1e-3 * r0), 1.0 + 1e-9)
    t1 = np.arccosh(growth) / (np.sqrt(3) * w)
    v1 = max((r0 - r_star) * np.sqrt(3) * w * np.sinh(np.sqrt(3) * w * t1), 1.0)
    t2 = 2 * (length_m - r_n) / v1
    t2_guess = (v1**2 / (2 * (length_m - r_n)) + 3 * w**2 * 0.5 * (r_n + length_m)) / m2
    m = np.sin(np.radians(55.0)) ** 2
    ts = np.pi / 2 * (1 + m / 4 + 9 * m**2 / 64) / (np.sqrt(3) * w)
    return np.array([t2_guess, t1 * w, t2 * w, ts * w])


def _validate(problem, res: RootResult, traj, length) -> tuple[bool, str]:
    """Physical checks on top of the solver's word."""
    if not res.success:
        return False, f"root solve did not converge ({res.method}: {res.status}, |res| = {res.residual_norm:.2e})"
    if np.any(res.z[:4] <= 0):
        return False, "a phase duration or T2 is not positive"
    if not problem.scenario.r0_m < length < problem.max_length():
        return False, (f"the tether length {length:.0f} m is outside (r0, {problem.max_length():.0f} m), "
                       "the range this orbit allows")
    vr = np.concatenate([traj["X1"][V_R, 1:], traj["X2"][V_R, 1:-1]])
    if np.any(vr < 0):
        return False, "the tether would have to reel in (V_r < 0 during deployment)"
    theta_swing = traj["X3"][THETA, :-1]
    if np.any(np.sign(theta_swing) != np.sign(traj["X3"][THETA, 0])):
        return False, "the cut is not at the first return to the vertical"
    return True, "converged"


def _solution(problem, options, design, res: RootResult, q) -> RelaySolution:
    model = _model(problem)
    layout, _ = _layout(problem.x0.size, problem.params.size)
    _, chain = _chain_functions(options.steps_per_phase, design, model)
    out = chain(res.z, q)
    x1, x2, x3 = (np.asarray(v).ravel() for v in out[:3])
    traj = {k: np.asarray(v) for k, v in zip(("X1", "X2", "X3"), out[3:6])}
    z = res.z
    w = problem.mean_motion
    t1, t2, ts = z[1] / w, z[2] / w, z[3] / w
    length = z[4] * LENGTH_SCALE if design else float(q[layout["L"]])
    n = options.steps_per_phase
    times = np.concatenate([np.linspace(0, t1, n + 1), t1 + np.linspace(0, t2, n + 1)[1:],
                            t1 + t2 + np.linspace(0, ts, n + 1)[1:]])
    states = np.hstack([traj["X1"], traj["X2"][:, 1:], traj["X3"][:, 1:]]).T
    locked_t = np.asarray(problem.locked_tension()(
        traj["X3"], problem.params)).ravel()
    tension = np.concatenate([np.full(n + 1, problem.scenario.T1_N), np.full(n, z[0]), locked_t[1:]])
    ok, reason = _validate(problem, res, traj, length)
    s = problem.scenario
    radius, speed, gamma, cond = problem.release(x3)
    if ok and not cond.reaches:
        reason = "converged, but the released capsule's perigee is above the interface"
    return RelaySolution(
        length_m=length, T2_N=float(z[0]), r_n_m=float(x1[R]), phase1_time_s=t1, phase2_time_s=t2,
        swing_time_s=ts, theta_K=float(x2[THETA]),
        delta_v_m_s=float(s.capsule_fraction * x3[R] * abs(x3[V_THETA])),
        max_tension_N=float(np.max(tension)), release_radius_m=radius, release_speed_m_s=speed,
        release_flight_path_angle=gamma, entry=cond, solve=res, converged=ok, reason=reason,
        z=z.copy(), trajectory={"t": times, "x": states, "T": tension, "nu": states[:, NU]},
    )


def solve_relay(problem, length_m: float, *, guess=None, options: RelayOptions = RelayOptions()) -> RelaySolution:
    """Relay BVP for a given tether length L (m): T2 and r_n, then swing, cut and entry.

    ``guess`` is a previous solution (or its ``z``) to warm-start from; by default
    :func:`cold_guess`.  Never raises on non-convergence: see ``converged``.
    """
    problem.check_length(length_m)
    q = _q(problem, length_m, None)
    z0 = _guess_z(guess, 4) if guess is not None else cold_guess(problem, length_m)
    res = _solver(options, False, _model(problem)).solve(z0, q)
    return _solution(problem, options, False, res, q)


def design_length(problem, *, target_deg: float | None = None, guess=None,
                  length_guess_m: float = 31000.0,
                  options: RelayOptions = RelayOptions()) -> RelaySolution:
    """Design mode: tether length L with T2 and r_n so that the entry angle hits a target.

    ``target_deg`` defaults to the scenario's ``entry_angle_target_deg``.  The cold
    start solves the fixed-length problem at ``length_guess_m`` first.
    """
    q = _q(problem, None, target_deg)
    if guess is None:
        problem.check_length(length_guess_m)
        base = solve_relay(problem, length_guess_m, options=options)
        guess = np.append(base.z, length_guess_m / LENGTH_SCALE)
    res = _solver(options, True, _model(problem)).solve(_guess_z(guess, 5, length_guess_m), q)
    return _solution(problem, options, True, res, q)


def _guess_z(guess, n: int, length_guess_m: float | None = None) -> np.ndarray:
    """Scaled unknowns from a solution or a vector; a 4-vector gets L appended for design mode."""
    z = np.asarray(guess.z if isinstance(guess, RelaySolution) else guess, dtype=float)
    if n == 5 and z.size == 4:
        length = guess.length_m if isinstance(guess, RelaySolution) else length_guess_m
        z = np.append(z, length / LENGTH_SCALE)
    return z[:n]


@dataclass(frozen=True)
class Calibration:
    """Scenario values that make one relay case hit a given (r_n, T2[, theta_K]).

    ``physical`` is False (with ``reason``) when the answer needs T1 < 0 or r0 <= 0.
    """

    capsule_mass_kg: float
    T1_N: float
    r0_m: float
    solve: RootResult
    physical: bool
    reason: str

    @property
    def success(self) -> bool:
        """Converged and physical."""
        return self.solve.success and self.physical


@lru_cache(maxsize=None)
def _calibration_solver(options: RelayOptions, with_theta: bool) -> RootSolver:
    """Unknowns y = ([m_A / 10 kg,] T1 / 0.1 N, r0 / 10 km, t1 w, t2 w, ts w).

    With ``with_theta`` the capsule mass is an unknown too and theta_K a target.
    """
    n = 6 if with_theta else 5
    y = ca.SX.sym("y", n)
    # c = (q, M_s, T2, r_n, theta_K); the calibrated entries of q are replaced by y
    c = ca.SX.sym("c", _NQ + 4)
    q = c[:_NQ]
    base_mass, t2_target, r_n_target, theta_target = c[_NQ], c[_NQ + 1], c[_NQ + 2], c[_NQ + 3]
    m2 = 1 / (10 * y[0]) + 1 / base_mass if with_theta else q[3]
    t1_n, r0_s, taus = (y[1], y[2], y[3:6]) if with_theta else (y[0], y[1], y[2:5])
    entries = [q[i] for i in range(_NQ)]
    entries[_Q["p"].start + 3] = m2  # M2
    entries[_Q["x0"].start + R] = LENGTH_SCALE * r0_s  # r0
    entries[_Q["T1"]] = 0.1 * t1_n
    q_sym = ca.vertcat(*entries)
    z = ca.vertcat(t2_target, taus)
    (x1, x2, x3), _ = _phases(z, q_sym, options.steps_per_phase)
    w_ref, length = q[_Q["w_ref"]], q[_Q["L"]]
    res = [(x2[R] - length) / LENGTH_SCALE, x2[V_R] / (w_ref * LENGTH_SCALE), x2[V_THETA] / w_ref,
           x3[THETA], (x1[R] - r_n_target) / LENGTH_SCALE]
    if with_theta:
        res.append(x2[THETA] - theta_target)
    residual = ca.Function(f"relay_calibration_{n}", [y, c], [ca.vertcat(*res)], ["y", "c"], ["res"])
    lower = np.zeros(n)
    lower[n - 4] = 1e-3  # r0 > 0
    return RootSolver(residual, lower, np.full(n, np.inf), options.tol, options.max_iter)


def calibrate(problem, length_m: float, r_n_m: float, T2_N: float, theta_K: float | None = None, *,
              options: RelayOptions = RelayOptions()) -> Calibration:
    """Inverse problem: scenario values that make the relay case (L, r_n, T2) come out.

    With ``theta_K`` (rad): the 3x3 problem in (capsule mass, T1, r0).  Without: the
    2x2 problem in (T1, r0) at the scenario's capsule mass.  The problem's scenario
    supplies the starting values; its relay solution warm-starts the phase durations.
    """
    s = problem.scenario
    start = solve_relay(problem, length_m, options=options)
    with_theta = theta_K is not None
    y0 = np.concatenate([[s.capsule_mass_kg / 10] if with_theta else [],
                         [s.T1_N / 0.1, s.r0_m / LENGTH_SCALE], start.z[1:4]])
    c = np.concatenate([_q(problem, length_m, None),
                        [s.base_mass_kg, T2_N, r_n_m, theta_K if with_theta else 0.0]])
    res = _calibration_solver(options, with_theta).solve(y0, c)
    mass = 10 * res.z[0] if with_theta else s.capsule_mass_kg
    t1_n, r0_s = res.z[-5], res.z[-4]
    physical = bool(t1_n >= 0 and r0_s > 0 and mass > 0)
    reason = "converged" if res.success and physical else (
        f"not converged ({res.method}: {res.status})" if not res.success
        else f"unphysical: needs T1 = {0.1 * t1_n:.4f} N, r0 = {LENGTH_SCALE * r0_s:.0f} m, m_A = {mass:.3f} kg")
    return Calibration(float(mass), float(0.1 * t1_n), float(LENGTH_SCALE * r0_s), res, physical, reason)
