"""Re-tune the relay law on the massive tether plant (:mod:`models.massive`).

The paper's relay law (T1 to r_n, then T2; :func:`ocp.problems.relay.solve_relay`) is designed on
eq. (1).  On the massive plant it stops short of the design length and misses the entry angle
(study ``fidelity``).  Here (T2, r_n) are solved on the massive plant itself so that it meets the
same terminal condition and the same target:

    R_1 = theta'(t_K) / 1e-5 rad/s = 0   (the line stops, V_r = 0, at the swing's extreme, V_theta = 0)
    R_2 = (gamma_E - gamma_target) / 0.01 deg = 0

with the lock where the payout rate reaches zero (:func:`ocp.problems.massive_flight.relay_schedule`)
and ``gamma_target`` the entry angle the paper-tuned law reaches on eq. (1): the paper's BVP and its
outcome.  The length at the stop is free (reported: the massive line must stop at another length to
reach the same angle), within the reel (L + 10 %, :data:`ocp.problems.massive_step.REEL_RESERVE`).
Holding the length at L instead leaves the two unknowns nearly one condition: T2 and r_n both move
(lock length, entry angle) along one line (columns of the Jacobian parallel within 2 % at 400 km).

A flight whose line locks still paying out (faster than :data:`STOP_RATE_M_S`) has run to the reel's
end: it did not stop (V_r != 0), so it has no residual (at 250 km the paper-tuned law does this on the
all-effects plant).  A start that does not stop is moved to the smallest T2 of
:data:`START_T2_FACTORS` times the paper's that stops (a harder brake stops the line sooner).

Method: Newton with a forward-difference Jacobian, the two perturbed neighbours flown as one mapped
batch (:func:`ocp.problems.massive_flight.fly_batch`), a step halved while it does not reduce |R| (a
trial that does not stop counts as no reduction); where no halving does, the differences are taken
again closer (:data:`SMALL_STEP`).  R_1 is resolved to a step's change of the swing rate: the stop
falls on a pay-out step of the plant (h = 0.036 s at 400 km, 20 beads), over which theta' changes by
about 3 n^2 |theta| h = 1.4e-7 rad/s (n = 1.13e-3 rad/s, |theta| = 1 rad), i.e. 0.014 in R_1; the differences
(:data:`STEP`) move R_1 by many times that.  R_1 also jumps, by about -27 (-2.7e-4 rad/s), where the
payout rate's dip first touches zero and the stop moves earlier in the swing (500 km, r_n = 36553 m in
table fidelity_retune_stop_curve), so a difference across the jump is no slope.  Where Newton from the
paper's law stalls but the stop curve's miss changes sign, study ``fidelity`` restarts it at the
crossing (:func:`curve_start`).

Converged: |R| < 0.1, i.e. the swing rate at the lock within 1e-6 rad/s (about 0.3 s of stop timing
against the swing's extreme) and the entry angle within 1e-3 deg (the issue's bound on the plant's
own discretisation error: bead doubling and E S x 10 move the entry angle by 1.9e-4 and 3.1e-4 deg
at 400 km, tables fidelity_convergence_*).  A failure says why (``reason``); where the conditions
cannot be met, :func:`stop_curve` shows it: along the curve R_1 = 0 (T2 solved for each r_n) it gives
R_2, so an R_2 of one sign over the whole curve, up to where the stop jumps or the reel runs out,
means no (T2, r_n) meets both.  Study ``fidelity`` (20 beads, every effect on): converged at 250-400
km (at 250 km from T2 x 1.25: the paper-tuned law runs to the reel's end); at 500 km the entry angle
along the stop curve is 0.19-0.71 deg shallower than the target: no (T2, r_n) meets both with this
law (T1 kept at the paper's).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from models.massive import PlantOptions
from ocp.problems import massive_flight as mf

RATE_SCALE_RAD_S = 1e-5
ANGLE_SCALE_DEG = 0.01
STEP = (2e-2, 200.0)
"""Forward-difference steps: T2 (relative), r_n (m) (1 % and 50 m stalled: too close to the stop's
step-to-step jitter)."""

MAX_STEP = (0.2, 1500.0)
"""Largest Newton step: T2 (relative), r_n (m)."""

HALVINGS = 6
"""Step halvings tried before the Newton iteration is declared stalled (after :data:`SMALL_STEP`)."""

SMALL_STEP = 0.25
"""Where no halving of the step reduces |R|, the differences are taken again at this fraction of
:data:`STEP` (the larger ones may straddle the jump where the stop moves earlier in the swing) and
kept so."""

STOP_RATE_M_S = 0.5
"""A final lock with the line paying out faster than this (m/s) is the reel running out, not a stop:
the rate lock fires at the first step with V_r <= 0 (|V_r| < 0.03 m/s in the fidelity flights), the
reel's end at 6-14 m/s."""

START_T2_FACTORS = (1.25, 1.5, 2.0)
"""T2 of a start that does not stop, times the paper's, tried in one batch (the smallest that stops)."""

JUMP_R1 = 1.0
"""|R_1| above this at the end of :func:`stop_curve`'s root search: R_1 changes sign without passing
zero (the stop jumps: the payout rate's dip touches zero earlier in the swing)."""

ON_CURVE = "stopped at the swing extreme"
""":func:`stop_curve`'s word for a point on the curve R_1 = 0."""


@dataclass
class Retuned:
    """The relay law re-tuned on the massive plant; ``status`` 'converged' when |R| < tol, else
    'not_converged' with ``reason``; the flight and residuals those of the best point found."""

    status: str
    reason: str
    T2_N: float
    r_n_m: float
    flight: mf.MassiveFlight
    residual_norm: float
    residuals: tuple
    iterations: int
    flights: int
    time_s: float

    def summary(self) -> dict:
        f = self.flight
        return {"retune_status": self.status, "retuned_T2_N": self.T2_N, "retuned_r_n_m": self.r_n_m,
                "retuned_entry_angle_deg": f.entry.flight_path_angle_deg,
                "retuned_lock_length_m": f.lock_length_m, "retuned_lock_rate_m_s": f.lock_rate_m_s,
                "retuned_swing_rate_at_lock_rad_s": self.residuals[0] * RATE_SCALE_RAD_S,
                "retuned_entry_angle_miss_deg": self.residuals[1] * ANGLE_SCALE_DEG,
                "retune_residual": self.residual_norm, "retune_iterations": self.iterations,
                "retune_flights": self.flights, "retune_time_s": self.time_s}


def stopped(flight: mf.MassiveFlight) -> bool:
    """The flight reached the interface and its line stopped (locked at V_r ~ 0, not at the reel's end)."""
    return flight.status == "converged" and abs(flight.lock_rate_m_s) < STOP_RATE_M_S


def residuals(flight: mf.MassiveFlight, target_deg: float) -> np.ndarray:
    """(R_1, R_2) of the module doc; NaN for a flight that failed or did not stop."""
    if not stopped(flight):
        return np.full(2, np.nan)
    return np.array([flight.swing_rate_at_lock_rad_s / RATE_SCALE_RAD_S,
                     (flight.entry.flight_path_angle_deg - target_deg) / ANGLE_SCALE_DEG])


def _why_not(flight: mf.MassiveFlight) -> str:
    if flight.status != "converged":
        return flight.reason
    return (f"the line ran to the reel's end ({flight.lock_length_m:.0f} m) still paying out at "
            f"{flight.lock_rate_m_s:.1f} m/s")


def _start(problem, sched: mf.Schedule, options: PlantOptions, target_deg: float, threads: int):
    """(q, its flight, flights flown, note): the schedule's (T2, r_n), or the smallest raised T2 that
    stops."""
    first = mf.fly_batch(problem, sched, sched.q[None, :], options, threads=1)[0]
    if stopped(first):
        return sched.q.copy(), first, 1, ""
    trial = np.repeat(sched.q[None, :], len(START_T2_FACTORS), axis=0)
    trial[:, 1] *= START_T2_FACTORS
    out = mf.fly_batch(problem, sched, trial, options, threads=threads)
    for q, f in zip(trial, out):
        if stopped(f):
            return q, f, 1 + len(trial), (f"started at T2 x {q[1] / sched.q[1]:g} (the paper's law: "
                                          f"{_why_not(first)})")
    return None, first, 1 + len(trial), (f"no start stops: the paper's law and T2 x "
                                         f"{START_T2_FACTORS[-1]:g}: {_why_not(out[-1])}")


def _jacobian(problem, sched, q, r0, options, target_deg, threads, flights, scale=1.0):
    """Forward differences (:data:`STEP` times ``scale``) in one batch; a column whose neighbour does not
    stop (the reel's end beyond it) is taken backwards instead.  (Jacobian, flights flown so far)."""
    steps = scale * np.array([q[1] * STEP[0], STEP[1]])
    trial = np.repeat(q[None, :], 2, axis=0)
    trial[[0, 1], [1, 2]] += steps
    res = [residuals(f, target_deg) for f in mf.fly_batch(problem, sched, trial, options, threads=threads)]
    flights += 2
    for j in range(2):
        if not np.all(np.isfinite(res[j])):
            back = q.copy()
            back[1 + j] -= steps[j]
            res[j] = residuals(mf.fly_batch(problem, sched, back[None, :], options, threads=1)[0], target_deg)
            steps[j] = -steps[j]
            flights += 1
    return np.column_stack([(res[j] - r0) / steps[j] for j in range(2)]), flights


def retune_relay(problem, solution, target_deg: float, options: PlantOptions = PlantOptions(), *,
                 tol: float = 0.1, max_iter: int = 15, threads: int = 2,
                 start: tuple | None = None) -> Retuned:
    """Solve (T2, r_n) of the relay law on the massive plant (module doc); starts at the paper's, or at
    ``start`` = (T2_N, r_n_m) (:func:`curve_start`).  ``tol`` on the scaled residual norm: 1e-6 rad/s
    of swing rate, 1e-3 deg of entry angle."""
    t0 = time.perf_counter()
    sched = mf.relay_schedule(solution)
    if start is not None:
        sched = replace(sched, q=np.array([sched.q[0], *start], dtype=float))
    q, flight, flights, note = _start(problem, sched, options, target_deg, threads)
    if q is None:
        return Retuned("not_converged", note, np.nan, np.nan, flight, np.nan, (np.nan, np.nan), 0, flights,
                       time.perf_counter() - t0)
    r0 = residuals(flight, target_deg)
    it, reason, reel_hits, scale = 0, "", 0, 1.0
    while float(np.linalg.norm(r0)) >= tol:
        if it == max_iter:
            reason = f"{max_iter} iterations"
            break
        jac, flights = _jacobian(problem, sched, q, r0, options, target_deg, threads, flights, scale)
        if not np.all(np.isfinite(jac)):
            reason = "neither finite-difference neighbour of a column stops"
            break
        dq = -np.linalg.solve(jac, r0)
        dq *= min(1.0, MAX_STEP[0] * q[1] / abs(dq[0]), MAX_STEP[1] / abs(dq[1]))
        for _ in range(HALVINGS):  # halve the step while it does not reduce |R|
            cand = q.copy()
            cand[1:] += dq
            f = mf.fly_batch(problem, sched, cand[None, :], options, threads=1)[0]
            flights += 1
            rc = residuals(f, target_deg)
            reel_hits += not stopped(f)
            if np.all(np.isfinite(rc)) and np.linalg.norm(rc) < np.linalg.norm(r0):
                q, flight, r0 = cand, f, rc
                break
            dq /= 2
        else:
            if scale == 1.0:  # the differences may straddle the stop's jump: once more, closer
                scale = SMALL_STEP
                continue
            reason = (f"stalled: no step along the Newton direction reduces |R| ({HALVINGS} halvings, "
                      f"differences of STEP and {SMALL_STEP:g} STEP; {reel_hits} trials did not stop)")
            break
        it += 1
    norm = float(np.linalg.norm(r0))
    status = "converged" if norm < tol else "not_converged"
    reason = "converged" if status == "converged" else f"|R| = {norm:.3g} >= {tol:g}: {reason}"
    if note:
        reason += f"; {note}"
    return Retuned(status, reason, float(q[1]), float(q[2]), flight, norm, tuple(r0), it, flights,
                   time.perf_counter() - t0)


def stop_curve(problem, solution, target_deg: float, options: PlantOptions = PlantOptions(), *,
               r_n_m: np.ndarray, t2_bracket_N: tuple, iterations: int = 8, threads: int = 2) -> list[dict]:
    """The curve R_1 = 0 of the module doc: for each r_n (one batch row each), T2 in ``t2_bracket_N``
    solved on R_1 in ``iterations`` batches after the bracket's two: the Illinois method once R_1
    changes sign in the bracket, bisection before.  A T2 whose line does not stop (the reel's end:
    too weak a brake) raises the bracket's low end.  R_2 where it ends.

    One dict per r_n: ``r_n_m``, ``T2_N``, ``swing_rate_at_lock_rad_s`` (R_1), ``entry_angle_miss_deg``
    (R_2), the flight's lock length and rate and entry angle, and ``stop_curve``: :data:`ON_CURVE`
    (|R_1| < :data:`JUMP_R1`), 'the stop jumps (R_1 changes sign without passing zero)', or why there is
    no point on the curve at that r_n (R_1 of one sign, no T2 that stops, the top's flight failing)."""
    sched = mf.relay_schedule(solution)
    rn = np.asarray(r_n_m, dtype=float)

    def fly(t2):
        qs = np.column_stack([np.full(rn.size, sched.q[0]), t2, rn])
        out = mf.fly_batch(problem, sched, qs, options, threads=threads)
        reel = np.array([f.status == "converged" and not stopped(f) for f in out])
        return out, np.array([residuals(f, target_deg)[0] for f in out]), reel

    a, b = np.full(rn.size, t2_bracket_N[0], float), np.full(rn.size, t2_bracket_N[1], float)
    (flights, fa, _), (top, fb, _) = fly(a), fly(b)
    why = [_why_not(x) if not stopped(x) else _why_not(y) for x, y in zip(flights, top)]  # the last failure
    c = a.copy()
    for _ in range(iterations):
        bracketed = np.isfinite(fa) & np.isfinite(fb) & (np.sign(fa) != np.sign(fb))
        with np.errstate(invalid="ignore", divide="ignore"):
            c = np.where(bracketed, b - fb * (b - a) / (fb - fa), 0.5 * (a + b))
        flights, fc, reel = fly(c)
        why = [_why_not(f) if not stopped(f) else w for f, w in zip(flights, why)]
        # c replaces the low end where its line ran to the reel's end (too weak a brake) or R_1 has the
        # top's sign opposite; the top where it failed otherwise (too hard a brake: no entry)
        low = reel | (np.isfinite(fc) & np.isfinite(fb) & (np.sign(fc) != np.sign(fb))) | \
            (np.isfinite(fc) & ~np.isfinite(fb) & np.isfinite(fa) & (np.sign(fc) == np.sign(fa)))
        keep = np.where(bracketed, 0.5, 1.0)  # Illinois: the end kept has its R_1 halved
        a, fa, b, fb = (np.where(low, c, a), np.where(low, fc, keep * fa),
                        np.where(low, b, c), np.where(low, keep * fb, fc))
    bracketed = np.isfinite(fa) & np.isfinite(fb) & (np.sign(fa) != np.sign(fb))
    rows = []
    for j, f in enumerate(flights):
        r = residuals(f, target_deg)
        if not np.isfinite(fb[j]):
            curve = f"no T2 from {b[j]:.3f} N up has a residual: {why[j]}"
        elif not np.isfinite(fa[j]):
            curve = f"no T2 up to {a[j]:.3f} N has a residual: {why[j]}"
        elif not bracketed[j]:
            lo, hi = t2_bracket_N
            curve = f"R_1 has one sign ({np.sign(fb[j]):+.0f}) over the bracket T2 {lo:.3f}-{hi:.3f} N"
        elif not stopped(f):
            curve = f"the root search's flight did not stop: {_why_not(f)}"
        elif abs(r[0]) < JUMP_R1:
            curve = ON_CURVE
        else:
            curve = "the stop jumps (R_1 changes sign without passing zero)"
        ok = bracketed[j] and stopped(f)
        rows.append({"r_n_m": float(rn[j]), "T2_N": float(c[j]) if ok else np.nan,
                     "swing_rate_at_lock_rad_s": float(r[0]) * RATE_SCALE_RAD_S if ok else np.nan,
                     "entry_angle_miss_deg": float(r[1]) * ANGLE_SCALE_DEG if ok else np.nan,
                     "lock_length_m": f.lock_length_m if ok else np.nan,
                     "lock_rate_m_s": f.lock_rate_m_s if ok else np.nan,
                     "entry_angle_deg": f.entry.flight_path_angle_deg if ok else np.nan, "stop_curve": curve})
    return rows


def curve_start(rows: list[dict]) -> tuple | None:
    """(T2_N, r_n_m) where the entry-angle miss along :func:`stop_curve`'s points changes sign first in
    r_n, linearly interpolated between the two points (a start for :func:`retune_relay` where Newton
    from the paper's law stalled); None where it keeps one sign."""
    on = sorted((r for r in rows if r["stop_curve"] == ON_CURVE), key=lambda r: r["r_n_m"])
    for p, q in zip(on, on[1:]):
        if np.sign(p["entry_angle_miss_deg"]) != np.sign(q["entry_angle_miss_deg"]):
            w = p["entry_angle_miss_deg"] / (p["entry_angle_miss_deg"] - q["entry_angle_miss_deg"])
            return (p["T2_N"] + w * (q["T2_N"] - p["T2_N"]), p["r_n_m"] + w * (q["r_n_m"] - p["r_n_m"]))
    return None


def retuned_schedule(solution, tuned: Retuned) -> mf.Schedule:
    """The relay schedule with the re-tuned (T2, r_n) (to fly it again)."""
    sched = mf.relay_schedule(solution)
    return replace(sched, q=np.array([sched.q[0], tuned.T2_N, tuned.r_n_m]))
