"""Fly a deployment on the massive tether plant (:mod:`models.massive`) to the cut and the interface.

Method: blocks of :data:`~ocp.problems.massive_step.BLOCK` compiled leapfrog steps, called until the
cut (:func:`_advance`): to the final lock the general step of :mod:`ocp.problems.massive_step` (a
leapfrog step, then the release at a hold's end, the lock and the birth of beads), with as few beads as
are out plus two while few are (:func:`levels`); after it the locked block of
:mod:`ocp.problems.massive_locked` (the fixed chain's swing and the cut at the vertical).
:func:`fly_batch` maps each block over the samples still flying (threads).  The cut is finished by a
leapfrog step back from the step after the crossing, to the interpolated fraction of it; the capsule
then flies its two-body orbit to the interface (:func:`models.entry.entry_conditions`, as
:mod:`ocp.problems.release` does).

The start (:func:`start_state`): the line of length r0 on the vertical, every body co-rotating with
the orbital frame, plus the scenario's Vr0 along the line (YES2's springs eject at 3 m/s; the paper's
V_r0 = 0 adds nothing).

The tension schedule: ``tension(t_s, deployed_length_m, payout_rate_m_s, q) -> T_N`` with numbers
``q`` and at most one brake hold (:class:`Schedule`); :func:`relay_schedule` makes one of a relay or
two-stage solution.  The lock rule with a hold: in the stage before it the brake stops the reel where
the deployed length reaches the hold's length and holds the line at rest at the deployer for
``hold_s`` (the swing goes on, no cut); then the reel is let go and the last stage pays out; the final
lock (where the payout rate reaches zero in the last stage, at the lock time, or where the reel runs
out) and the cut at the vertical are those of a law without a hold.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from models import entry, massive, orbits
from models.massive import P, PlantOptions
from ocp.problems.massive_advance import advance, build
from ocp.problems.massive_step import (
    AUX,
    BLOCK,
    EXTRA,
    REEL_RESERVE,
    block,
    functions,
    layout,
    locked_worst_step,
    step_size,
)

SWING_MARGIN_S = 3000.0
"""Time allowed after the lock for the swing to the vertical, s (a quarter libration is about 900 s)."""


@dataclass(frozen=True)
class Schedule:
    """A tension law ``(t_s, deployed_length_m, payout_rate_m_s, q) -> T_N`` (CasADi, scalars, q a vector)
    with its numbers q, the length it deploys (sets the segment length), a lock time (``inf``: the
    lock where the payout rate reaches zero or the reel runs out, always on too) and a brake hold:
    the reel stopped where the deployed length reaches ``hold_length_m`` (m; ``inf``: no hold) for
    ``hold_s`` (s), then let go (module doc)."""

    name: str
    tension: ca.Function
    q: np.ndarray
    length_m: float
    lock_time_s: float = float("inf")
    hold_length_m: float = float("inf")
    hold_s: float = 0.0

    @property
    def has_hold(self) -> bool:
        return bool(np.isfinite(self.hold_length_m))


@lru_cache(maxsize=None)
def _relay_law() -> ca.Function:
    t, length, v, q = ca.SX.sym("t"), ca.SX.sym("l"), ca.SX.sym("v"), ca.SX.sym("q", 3)
    return ca.Function("relay_law", [t, length, v, q], [ca.if_else(length >= q[2], q[1], q[0])],
                       ["t_s", "deployed_length_m", "payout_rate_m_s", "q"], ["T_N"])


def _hold(law) -> tuple[float, float]:
    """(the deployed length where the law's brake hold begins, m; its duration, s); (inf, 0) without one.

    A hold follows a stage ended on the length counter: the two-stage law's first stage, to
    ``first_stage_length_m``.  One hold at most (the step carries one)."""
    stages = law.stages()
    holds = [i for i, st in enumerate(stages) if st.tension is None]
    if not holds:
        return float("inf"), 0.0
    params = law.params()
    if len(holds) > 1 or holds[0] == 0 or "first_stage_length_m" not in params:
        raise ValueError(f"the massive plant flies one brake hold after a first stage to "
                         f"first_stage_length_m; law {law.name!r} has stages "
                         f"{', '.join(st.name for st in stages)}")
    return params["first_stage_length_m"], params[stages[holds[0]].duration]


def relay_schedule(solution, T1_N: float | None = None, lock: str = "rate") -> Schedule:
    """The relay law of a relay solution: T1 until the deployed length reaches r_n, then T2; a two-stage
    solution's law adds its brake hold at its first stage's length (:func:`_hold`).

    ``lock``: 'rate' (default) locks where the payout rate reaches zero, the paper's own terminal
    condition V_r(t_K) = 0 (the passive stop); 'clock' at the solution's t_K (phase 1 + phase 2 time),
    where on the massive plant the line still pays out at about 11 m/s and the lock snatches.
    ``T1_N`` defaults to the solution's first-phase tension."""
    if lock not in ("rate", "clock"):
        raise ValueError(f"lock must be 'rate' or 'clock', got {lock!r}")
    t1 = float(solution.trajectory["T"][0]) if T1_N is None else T1_N
    hold_length, hold_s = _hold(solution.law)
    return Schedule("relay", _relay_law(), np.array([t1, solution.T2_N, solution.r_n_m]), solution.length_m,
                    solution.deployment_time_s if lock == "clock" else float("inf"), hold_length, hold_s)


@dataclass
class MassiveFlight:
    """A deployment flown on the massive plant: lock, cut, release and interface (SI, angles rad).

    ``status`` is 'converged' when the line locked, the chord passed the vertical and the capsule
    reaches the interface; otherwise 'not_converged' with ``reason``.  ``step_s`` is the pay-out step
    (the locked swing's, at the exit segment's length, is 0.69 to 1 of it); ``steps`` counts the blocks'
    steps, the ones a column stood still after its final lock or the cut included.
    """

    status: str
    reason: str
    entry: entry.EntryConditions
    deployment_time_s: float
    lock_length_m: float
    lock_rate_m_s: float
    theta_K: float
    swing_rate_at_lock_rad_s: float
    cut_time_s: float
    peak_tension_N: float
    beads_born: int
    release_radius_m: float
    cut_position: np.ndarray
    cut_velocity: np.ndarray
    step_s: float
    steps: int
    build_time_s: float
    run_time_s: float
    atmosphere: str
    native: bool
    history: dict = field(default_factory=dict)
    cpu_time_s: float = float("nan")
    hold: dict = field(default_factory=dict)
    """A schedule with a hold: ``hold_start_s``, ``hold_end_s`` (the reel let go), ``hold_length_m`` (the
    deployed length held) and ``hold_rate_m_s`` (the payout rate the brake stopped); NaN where the
    flight never got there.  Empty without a hold."""

    def summary(self) -> dict:
        """Flat dict with units in the keys."""
        e = self.entry
        return {"status": self.status, "reason": self.reason, "entry_angle_deg": e.flight_path_angle_deg,
                "entry_speed_km_s": e.speed / 1e3, "deployment_time_s": self.deployment_time_s,
                "lock_length_m": self.lock_length_m, "lock_rate_m_s": self.lock_rate_m_s,
                "theta_K_deg": float(np.degrees(self.theta_K)),
                "swing_rate_at_lock_rad_s": self.swing_rate_at_lock_rad_s, "cut_time_s": self.cut_time_s,
                "peak_tension_N": self.peak_tension_N, "beads_born": self.beads_born,
                "downrange_deg": float(np.degrees(e.downrange_angle)), "step_s": self.step_s,
                "steps": self.steps, "build_time_s": self.build_time_s, "run_time_s": self.run_time_s,
                "cpu_time_s": self.cpu_time_s, "atmosphere": self.atmosphere, "native": self.native,
                **self.hold}


def start_state(problem, p: np.ndarray, options: PlantOptions, r0_m: float, in_plane_rad: float,
                vr0_m_s: float, v_theta0_rad_s: float) -> tuple[np.ndarray, int]:
    """(x0, k0): :func:`models.massive.initial_state` with the line of length ``r0_m`` at ``in_plane_rad``
    from the vertical, plus relative velocities of ``vr0_m_s`` along the line (every line element moving
    out at it) and of ``v_theta0_rad_s`` (the chord turning about the base), less their mass-weighted
    mean (the centre of mass kept on its orbit).

    An elliptic base orbit (eccentricity e, focal parameter p_f): the centre of mass at the start's
    true anomaly nu0 (radius ``p_f / (1 + e cos nu0)``, argument of perigee 0) with its Kepler velocity
    (radial ``sqrt(mu / p_f) e sin nu0``, transverse ``R nu0'``), every body co-rotating with the orbital
    frame at ``nu0' = sqrt(mu / p_f^3) (1 + e cos nu0)^2`` (:mod:`models.orbits`)."""
    n, orbit, nu0 = options.n_beads, problem.orbit, problem.nu0
    e_orb = orbit.eccentricity
    radius = orbit.perigee_radius_m if e_orb == 0 else float(orbits.radius(nu0, e_orb, orbit.focal_parameter))
    x0, k0 = massive.initial_state(n, p, radius, np.radians(options.inclination_deg), nu0,
                                   np.radians(options.out_of_plane_deg), r0_m, in_plane_rad)
    b = n + 2
    pos, vel = x0[:3 * b].reshape(b, 3), x0[3 * b:6 * b].reshape(b, 3)
    rel = pos - pos[0]
    dist = np.linalg.norm(rel, axis=1)
    out = dist > 1e-6
    e = rel[-1] / dist[-1]
    hh = np.cross(pos[0], vel[0])
    hh /= np.linalg.norm(hh)
    add = out[:, None] * (vr0_m_s * e + v_theta0_rad_s * np.cross(hh, rel))
    m = np.asarray(massive.body_masses(n, ca.DM(x0), k0, 1.0, p)).ravel()
    vel = vel + add - (m @ add) / m.sum()
    if e_orb > 0:  # from the circular orbit's speed and rate at that radius to the ellipse's
        mu, r_cm = p[P["mu"]], m @ pos / m.sum()
        xh = r_cm / np.linalg.norm(r_cm)
        yh = np.cross(hh, xh)
        rate = float(orbits.orbital_rate(nu0, e_orb, orbit.focal_parameter, mu))
        v_r = float(orbits.radial_speed(nu0, e_orb, orbit.focal_parameter, mu))
        vel = vel + v_r * xh + (radius * rate - np.sqrt(mu / radius)) * yh \
            + (rate - np.sqrt(mu / radius**3)) * np.cross(hh, pos - r_cm)
    return np.r_[pos.ravel(), vel.ravel(), x0[-1]], k0


def _setup(problem, schedule: Schedule, options: PlantOptions, omega_earth: float | None,
           duration_s: float | None = None):
    s = problem.scenario
    w_e = entry.EARTH_ROTATION_RAD_S if omega_earth is None else omega_earth
    p = massive.parameters(s, options, schedule.length_m, w_e)
    n = options.n_beads
    h = step_size(p, n)
    x0, k0 = start_state(problem, p, options, s.r0_m, np.radians(options.in_plane_deg), s.Vr0_m_s, 0.0)
    timed = np.isfinite(schedule.lock_time_s)
    horizon = (schedule.lock_time_s if timed else 2 * np.pi / problem.mean_motion) + SWING_MARGIN_S \
        + schedule.hold_s
    if duration_s is not None:
        horizon = duration_s
    pa = np.r_[p, schedule.q, h, locked_worst_step(p, n), schedule.lock_time_s if timed else 1e30,
               float(duration_s is None),
               schedule.hold_length_m if schedule.has_hold else 1e30, schedule.hold_s,
               (1 + REEL_RESERVE) * (n + 1) * p[P["l_seg"]]]
    # a law without a hold starts in its last stage (massive_step.AUX)
    aux = {**dict.fromkeys(AUX, 0.0), "k": k0, "stage": 0.0 if schedule.has_hold else 2.0,
           "l_stage": p[P["r0"]],
           **dict.fromkeys(("t_lock", "theta_K", "l_lock", "v_lock", "dtheta_lock"), np.nan)}
    atm = (options.f107, options.ap, options.atmosphere)
    rate0 = _start_rate(n, schedule.tension, atm, x0[:, None], np.array([k0]), pa[:, None])[:, 0]
    X0 = np.r_[x0, [aux[a] for a in AUX], rate0]
    return n, p, h, X0, pa, horizon, atm


def _start_rate(n, law, atm, x0, k0, pa) -> np.ndarray:
    """The leapfrog's rate ``(a, l0')`` at the start, a column per sample (paying out, not locked)."""
    ode = functions(n, law, atm)[0]
    if x0.shape[1] > 1:
        ode = ode.map(x0.shape[1])
    return np.asarray(ode(x0, 0.0, k0[None, :], 0.0, pa))[3 * (n + 2):, :].reshape(3 * (n + 2) + 1, -1)


def _finish(problem, n, p, h, X, pa, law, atm, blocks_run, build_s, run_s, native, history,
            has_hold: bool) -> MassiveFlight:
    s = problem.scenario
    nphys, _, _ = layout(n, law.size1_in(3))
    at, nrate = nphys + len(AUX), 3 * (n + 2) + 1
    aux = dict(zip(AUX, X[nphys:at]))
    _, _, _, cut, label = functions(n, law, atm)
    nan = float("nan")
    done = aux["done"] > 0.5
    if done:  # the locked block stopped after the step of h_locked where theta crossed zero: step back
        frac = aux["th_a"] / (aux["th_a"] - aux["th_b"]) if aux["th_a"] != aux["th_b"] else 1.0
        back = -(1 - frac) * pa[len(massive.PARAM_NAMES) + law.size1_in(3) + EXTRA.index("h_locked")]
        x_cut = np.asarray(cut(X[:nphys], X[at:at + nrate], aux["t"], aux["k"], pa, back,
                               aux["t_slow"])).ravel()
        cut_t = aux["t"] + back
    else:
        x_cut, cut_t = X[:nphys], nan
    b = n + 2
    r_c, v_c = x_cut[3 * (b - 1):3 * b], x_cut[3 * b + 3 * (b - 1):3 * b + 3 * b]
    radius, speed = float(np.linalg.norm(r_c)), float(np.linalg.norm(v_c))
    gamma = float(np.arcsin(np.dot(r_c, v_c) / (radius * speed)))
    if not np.all(np.isfinite(X)):
        status, reason, cond = "not_converged", "the integration diverged (non-finite state)", \
            entry.EntryConditions.missing()
    elif not done:
        status, reason, cond = "not_converged", "the chord never passed the vertical after the lock", \
            entry.EntryConditions.missing()
    elif radius <= s.interface_radius:
        status, reason, cond = "not_converged", "the capsule is below the interface at the cut", \
            entry.EntryConditions.missing()
    else:
        cond = entry.entry_conditions(radius, speed, gamma, s.mu_earth_m3_s2, s.interface_radius)
        status, reason = ("converged", "converged") if cond.reaches else \
            ("not_converged", "the released capsule's perigee is above the interface")
    return MassiveFlight(status, reason, cond, float(aux["t_lock"]), float(aux["l_lock"]),
                         float(aux["v_lock"]), float(aux["theta_K"]), float(aux["dtheta_lock"]), float(cut_t),
                         float(aux["peak_T"]), int(round(aux["k"])),
                         radius, r_c, v_c, h, blocks_run * BLOCK, build_s, run_s, label, native, history,
                         hold=_hold_record(aux) if has_hold else {})


def _hold_record(aux: dict) -> dict:
    """The hold's numbers from the step's AUX (NaN where the flight never reached it or never let go)."""
    held, let_go = aux["t_hold"] > 0, aux["t_release"] > 0
    nan = float("nan")
    return {"hold_start_s": float(aux["t_hold"]) if held else nan,
            "hold_end_s": float(aux["t_release"]) if let_go else nan,
            "hold_length_m": float(aux["l_hold"]) if held else nan,
            "hold_rate_m_s": float(aux["v_hold"]) if held else nan}


def fly(problem, schedule: Schedule, plant_options: PlantOptions = PlantOptions(), *,
        omega_earth: float | None = None, keep_history: bool = False,
        duration_s: float | None = None) -> MassiveFlight:
    """Fly ``schedule`` on the massive plant from ``problem``'s start to the cut and the interface.

    ``omega_earth`` (rad/s) is the atmosphere's rotation, Earth's by default.  ``duration_s``: fly
    that long with no cut instead (for checks; ``history['X']`` then holds the block ends).  Never
    raises on a failed flight: see ``status`` and ``reason``.
    """
    t_start = time.perf_counter()
    n, p, h, X, pa, horizon, atm = _setup(problem, schedule, plant_options, omega_earth, duration_s)
    _, _, native = block(n, schedule.tension, atm)
    build(n, schedule.tension, atm)
    build_s = time.perf_counter() - t_start
    t_run, c_run = time.perf_counter(), time.process_time()
    nphys = layout(n, schedule.tension.size1_in(3))[0]
    done_i, t_i = nphys + AUX.index("done"), nphys + AUX.index("t")
    history, blocks = [], 0
    X, pa, switched = X[:, None], pa[:, None], np.zeros(1, dtype=bool)
    while X[t_i, 0] < horizon:
        advance(n, schedule.tension, atm, X, pa, switched, 1)
        blocks += 1
        if keep_history:
            history.append(X[:nphys + len(AUX), 0].copy())
        if X[done_i, 0] > 0.5 or not np.all(np.isfinite(X[:nphys])):
            break
    hist = {"X": np.array(history)} if keep_history else {}
    X, pa = X[:, 0], pa[:, 0]
    out = _finish(problem, n, p, h, X, pa, schedule.tension, atm, blocks, build_s,
                  time.perf_counter() - t_run, native, hist, schedule.has_hold)
    out.cpu_time_s = time.process_time() - c_run
    return out


def fly_batch(problem, schedule: Schedule, qs: np.ndarray, plant_options: PlantOptions = PlantOptions(), *,
              omega_earth: float | None = None, threads: int = 2, starts: np.ndarray | None = None,
              plant_columns: dict | None = None) -> list[MassiveFlight]:
    """Monte Carlo: one flight per row of ``qs`` (the schedule's numbers), mapped over threads.

    ``starts``: ``(x0, k0)`` per row (:func:`models.massive.initial_state`; default the problem's);
    ``plant_columns``: ``{name in PARAM_NAMES: values per row}``.  Each block is mapped over the rows
    still flying only (a row that has cut or diverged leaves the batch).  Times are the batch's per
    sample."""
    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    n, p, h, X0, pa0, horizon, atm = _setup(problem, schedule, plant_options, omega_earth)
    nq, batch = schedule.q.size, qs.shape[0]
    t0 = time.perf_counter()
    _, _, native = block(n, schedule.tension, atm)
    build(n, schedule.tension, atm)
    build_s = time.perf_counter() - t0
    t_run, c_run = time.perf_counter(), time.process_time()
    pa = np.repeat(pa0[:, None], batch, axis=1)
    pa[len(massive.PARAM_NAMES):len(massive.PARAM_NAMES) + nq, :] = qs.T
    for name, values in (plant_columns or {}).items():
        pa[P[name], :] = values
    X = np.repeat(X0[:, None], batch, axis=1)
    nphys = layout(n, nq)[0]
    done_i, t_i = nphys + AUX.index("done"), nphys + AUX.index("t")
    at, nrate = nphys + len(AUX), 3 * (n + 2) + 1
    X[nphys + AUX.index("l_stage")] = pa[P["r0"]]  # the first stage begins at each row's r0
    if starts is not None:
        X[:nphys] = np.array([x for x, _ in starts]).T
        X[nphys + AUX.index("k")] = [k for _, k in starts]
    if starts is not None or plant_columns:
        X[at:at + nrate] = _start_rate(n, schedule.tension, atm, X[:nphys], X[nphys + AUX.index("k")], pa)
    blocks = np.zeros(batch, dtype=int)
    live, switched = np.arange(batch), np.zeros(batch, dtype=bool)
    while live.size:
        Xl, pl, sl = X[:, live], pa[:, live], switched[live]
        advance(n, schedule.tension, atm, Xl, pl, sl, threads)
        X[:, live], pa[:, live], switched[live] = Xl, pl, sl
        blocks[live] += 1
        flying = ((X[done_i, live] < 0.5) & (X[t_i, live] < horizon)
                  & np.all(np.isfinite(X[:nphys, live]), axis=0))
        live = live[flying]
    run_s, cpu_s = (time.perf_counter() - t_run) / batch, (time.process_time() - c_run) / batch
    flights = [_finish(problem, n, pa[:len(massive.PARAM_NAMES), j], h, X[:, j], pa[:, j], schedule.tension,
                       atm, blocks[j], build_s, run_s, native, {}, schedule.has_hold) for j in range(batch)]
    for f in flights:
        f.cpu_time_s = cpu_s
    return flights
