"""The answer of a tension law's boundary value problem (:mod:`ocp.problems.relay`): the solution, its
physical checks, and its assembly from the Newton function's outputs at the root.

The compiled function returns the states and tensions of every stage and of the swing in time order,
their times, the brake's highest set point and the capsule's state at the cut with the residual and
its Jacobian (:func:`ocp.problems.relay._residual`), so a solution is numpy views of them plus the
checks, the flight to the interface (:func:`ocp.problems.release.release`) and the tangent dz/dL.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from models.entry import EntryConditions
from models.tether import NU, THETA, V_R, V_THETA, R
from ocp.problems.laws import LENGTH_SCALE, Relay, TensionLaw, stage_duration
from ocp.problems.release import Release, entry_reason, release, swing_reason
from ocp.problems.results import TimeHistory
from ocp.roots import RootResult


@dataclass(frozen=True, repr=False)
class RelaySolution(TimeHistory):
    """A tension law's BVP, swing and cut for one case; SI units, angles in rad.

    ``converged`` is True only if the root solve succeeded and the answer is
    physical (positive durations and T2, the tether paying out throughout, the cut
    at the first return to the vertical, L inside the orbit's range, the brake's set points
    within Tmax); otherwise ``reason`` says why not.  ``cut`` is the capsule at the cut and at the
    interface (:class:`ocp.problems.release.Release`).  ``trajectory`` holds the times ``t``,
    states ``x`` (rows), tensions ``T`` and anomalies ``nu`` of all stages and the swing, and
    ``lock_index``, the row of the lock.  ``z`` are the scaled unknowns and ``dz_dL`` their
    derivative along the fixed-length family, per metre (NaN unless the solve converged).
    ``T2_N`` is the brake's last set point (the tension at the lock), ``r_n_m`` the switch length
    (NaN for a law without one), ``phase1_time_s`` and ``phase2_time_s`` the times to the switch and
    from it to the lock, ``lock_miss`` the lock's r - L, V_r, V_theta where the law imposes none.
    """

    length_m: float
    T2_N: float
    r_n_m: float
    phase1_time_s: float
    phase2_time_s: float
    swing_time_s: float
    theta_K: float
    max_tension_N: float
    cut: Release
    solve: RootResult
    converged: bool
    reason: str
    z: np.ndarray
    trajectory: dict
    dz_dL: np.ndarray
    law: TensionLaw = Relay()
    stage_times_s: tuple = ()
    lock_miss: dict = field(default_factory=dict)

    @property
    def entry(self) -> EntryConditions:
        """The capsule at the entry interface."""
        return self.cut.entry

    @property
    def deployment_time_s(self) -> float:
        """Duration of the controlled deployment (every stage), s."""
        return self.phase1_time_s + self.phase2_time_s

    @property
    def k_ratio(self) -> float:
        """The paper's k = (r_n - r0) / (L - r0)."""
        r0 = self.trajectory["x"][0, R]
        return (self.r_n_m - r0) / (self.length_m - r0)

    def summary(self) -> dict:
        """Flat dict with units in the keys (JSON- and DataFrame-ready)."""
        e = self.entry
        record = {
            "length_m": self.length_m, "r_n_m": self.r_n_m, "T2_N": self.T2_N,
            "k": self.k_ratio, "theta_K_deg": float(np.degrees(self.theta_K)),
            "deployment_time_s": self.deployment_time_s, "swing_time_s": self.swing_time_s,
            "delta_v_m_s": self.cut.delta_v_m_s, "max_tension_N": self.max_tension_N,
            "entry_reached": e.reaches, "entry_angle_deg": e.flight_path_angle_deg,
            "entry_speed_km_s": e.speed / 1e3, "time_to_interface_s": e.time_to_interface,
            "downrange_deg": float(np.degrees(e.downrange_angle)),
            "release_altitude_km": self.cut.altitude_km,
            "status": "converged" if self.converged else "not_converged", "reason": self.reason,
            "solver_status": self.solve.status, "solver_method": self.solve.method,
            "iterations": self.solve.iterations, "residual_norm": self.solve.residual_norm,
            "wall_time_s": self.solve.wall_time_s,
        }
        if self.law.name != "relay":
            record.update(law=self.law.name, stage_times_s=list(self.stage_times_s), **self.lock_miss)
        return record


def _validate(problem, res: RootResult, X: np.ndarray, steps: int, payout: list, length, set_point,
              brake_limit: bool) -> tuple[bool, str]:
    """Physical checks on top of the solver's word (``X``: the states, ``steps`` columns a stage)."""
    if not res.success:
        return False, (f"root solve did not converge ({res.method}: {res.status}, "
                       f"|res| = {res.residual_norm:.2e})")
    if (res.z <= 0).any():
        return False, "a stage duration or a tension is not positive"
    if not problem.scenario.r0_m < length < problem.max_length():
        return False, (f"the tether length {length:.0f} m is outside (r0, {problem.max_length():.0f} m), "
                       "the range this orbit allows")
    last = max(i for i, pays in enumerate(payout) if pays)  # its end is the lock: V_r = 0 imposed there
    if any((X[V_R, i * steps + 1:(i + 1) * steps + (i != last)] < 0).any() for i, pays in enumerate(payout)
           if pays):
        return False, "the tether would have to reel in (V_r < 0 during deployment)"
    tmax = problem.scenario.Tmax_N
    if brake_limit and set_point > tmax * (1 + 1e-12):
        return False, (f"the brake's set point reaches {set_point:.4g} N, above Tmax_N = {tmax:g} N "
                       "(the brake's limit)")
    bad = swing_reason(X[THETA, len(payout) * steps:])
    return (False, bad) if bad else (True, "converged")


def assemble(problem, res: RootResult, law: TensionLaw, steps: int, length: float, brake_limit: bool
             ) -> RelaySolution:
    """The solution of tether length ``length`` (m) from the outputs of the Newton function
    (:func:`ocp.problems.relay._residual`) at the root ``res``, ``steps`` RK4 steps a stage: numpy views
    of them and the physical checks."""
    X, T, times, set_point, capsule = res.extra
    z, w = res.z, problem.mean_motion
    nz = len(law.unknowns)
    q = list(law.params().values())
    stages = law.stages()
    lock = len(stages) * steps  # the lock's column
    durations = [float(stage_duration(law, st, z, q, w)) for st in stages]
    payout = [st.tension is not None for st in stages]
    ok, reason = _validate(problem, res, X, steps, payout, length, float(set_point[0, 0]), brake_limit)
    x_lock, x_cut = X[:, lock], X[:, -1]
    cut = release(problem, x_cut, capsule.ravel())
    reason = (entry_reason(cut) or reason) if ok else reason
    switch = law.switch_stage
    t_switch = float(times[0, (switch + 1) * steps if switch is not None else lock])
    states = X.T
    miss = {"r": ("lock_miss_r_m", x_lock[R] - length), "V_r": ("lock_miss_V_r_m_s", x_lock[V_R]),
            "V_theta": ("lock_miss_V_theta_rad_s", x_lock[V_THETA])}
    return RelaySolution(
        length_m=length, T2_N=float(T[0, lock]),
        r_n_m=float(X[R, (switch + 1) * steps]) if switch is not None else float("nan"),
        phase1_time_s=t_switch, phase2_time_s=float(times[0, lock]) - t_switch,
        swing_time_s=z[nz - 1] / w, theta_K=float(x_lock[THETA]), max_tension_N=float(np.max(T)), cut=cut,
        solve=res, converged=ok, reason=reason, z=z.copy(), dz_dL=_tangent(res, nz),
        trajectory={"t": times[0], "x": states, "T": T[0], "nu": states[:, NU], "lock_index": lock},
        law=law, stage_times_s=tuple(float(d) for d in durations),
        lock_miss={name: float(v) for cond, (name, v) in miss.items() if cond not in law.conditions},
    )


def _tangent(res: RootResult, nz: int) -> np.ndarray:
    """dz/dL of the fixed-length problem at a converged answer, per metre; NaN otherwise.

    Its residuals depend on L only through (r - L) / LENGTH_SCALE, the first one, so J dz/dL =
    e_0 / LENGTH_SCALE with J the Jacobian in the law's unknowns (the leading block in design mode too)."""
    if not res.success or res.jacobian is None:
        return np.full(nz, np.nan)
    try:
        e0 = np.zeros(nz)
        e0[0] = 1.0 / LENGTH_SCALE
        return np.linalg.solve(res.jacobian[:nz, :nz], e0)
    except np.linalg.LinAlgError:
        return np.full(nz, np.nan)


def base_at_lock_and_cut(problem, solution: RelaySolution) -> dict:
    """The base's true anomaly at the lock and at the cut (deg), and its radius, altitude and
    flight-path angle at the cut (km, km, deg)."""
    nu = solution.trajectory["nu"]
    base = problem.base_state(float(nu[-1]))
    return {"true_anomaly_at_lock_deg": float(np.degrees(nu[solution.trajectory["lock_index"]]) % 360),
            "true_anomaly_at_cut_deg": float(np.degrees(nu[-1]) % 360),
            "base_radius_at_cut_km": base["radius_km"], "base_altitude_at_cut_km": base["altitude_km"],
            "base_flight_path_angle_at_cut_deg": base["flight_path_angle_deg"]}
