"""Relay BVP: this package (RK4 in CasADi + Newton) against a plain scipy implementation.

Baseline: the same equations (1) written in numpy, solve_ivp(DOP853) for each phase
and scipy.optimize.fsolve on (T2, t1, t2) for the terminal conditions.  Accuracy of
both is measured against a reference (this package with 2000 RK4 steps a phase), and
the baseline is timed at the loosest tolerance that is at least as accurate as the
package's default (60 steps a phase).  Same cases, same run, interleaved: each of ``ROUNDS``
rounds times ``PACKAGE_PER_ROUND`` package solves and one scipy solve of every start, so a slow
spell of the shared machine falls on both; medians with bootstrap 95 % intervals (of the
medians and of their ratio).  Starts: cold (from the Coriolis-free guess), warm (both from the
solution at a neighbouring length, 100 m away, moved along its tangent dz/dL) and "warm z" (from
that solution's unknowns alone).  The package's Newton runs on one compiled function of
residual, Jacobian (carried through the steps, :mod:`ocp.tangent`) and trajectories; its
compile time is printed apart.  Also times the
whole ``table1`` study in process, and the elastic tether's relay (1200 RK4 steps a
phase) in its first call (build of the functions and the solve) and warm, three ways: in the VM
with the tangent carried through a mapaccum of one RK4 step (:mod:`ocp.tangent`, the package's way
above ``UNROLLED_STEPS``), in the VM unrolled into one SX expression differentiated by CasADi, and
the tangent compiled to C (the package's way up to ``NATIVE_STEPS``).

Times are CPU times (``time.process_time``).  The ``ROW |`` lines at the end are the summary
``python -m benchmarks`` tabulates.

Run: python benchmarks/bench_relay.py
"""

import argparse
import os
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.problems import relay
from ocp.problems.relay import RelayOptions, cold_guess, solve_relay

REPEATS = 5
"""Repeats of the elastic relay's warm solve (each about 0.1 s)."""

ROUNDS = 40
PACKAGE_PER_ROUND = 8
"""Interleaved rounds, and the package's solves in each (a few tenths of a millisecond each, against
scipy's several milliseconds): n = 40 scipy and 320 package times a start."""


def _rhs(t, x, tension, mu, radius, m2):
    theta, v_theta, r, v_r = x[:4]
    w = np.sqrt(mu / radius**3)
    return [v_theta,
            -2 * (v_theta + w) * v_r / r - 3 * w**2 * np.sin(theta) * np.cos(theta),
            v_r,
            r * ((v_theta + w) ** 2 + w**2 * (3 * np.cos(theta) ** 2 - 1)) - m2 * tension]


def scipy_relay(problem, length, guess, rtol=1e-10):
    """(T2, t1, t2) by fsolve over DOP853 shooting; returns (solution, converged)."""
    s = problem.scenario
    args = (s.mu_earth_m3_s2, problem.orbit.semi_major_axis, s.inverse_reduced_mass)
    x0 = problem.x0[:4]
    w = problem.mean_motion

    def residual(z):
        t2_n, t1, t2 = z[0], z[1] / w, z[2] / w
        x1 = solve_ivp(_rhs, (0, t1), x0, "DOP853", args=(s.T1_N, *args), rtol=rtol, atol=rtol).y[:, -1]
        x2 = solve_ivp(_rhs, (0, t2), x1, "DOP853", args=(t2_n, *args), rtol=rtol, atol=rtol).y[:, -1]
        return [(x2[2] - length) / 1e4, x2[3] / (w * 1e4), x2[1] / w]

    z, info, ier, _ = fsolve(residual, guess, full_output=True, xtol=min(1e-10, rtol))
    return z, ier == 1


def cpu_time(fn) -> float:
    """CPU time of one call ``fn()``, s (``time.process_time``: on a shared machine wall time grows with
    the load, CPU time barely)."""
    start = time.process_time()
    fn()
    return time.process_time() - start


def median_time(fn, repeats=REPEATS):
    """Median CPU time of ``fn()`` over ``repeats`` calls, s."""
    return statistics.median(cpu_time(fn) for _ in range(repeats))


def medians(rng, package: np.ndarray, peer: np.ndarray, draws: int = 2000):
    """((median, 95 % interval) of the package's times, of the peer's, and of the ratio peer / package):
    bootstrap, each sample resampled with replacement ``draws`` times."""
    boot = [np.median(rng.choice(v, (draws, v.size)), axis=1) for v in (package, peer)]
    ci = [tuple(np.quantile(d, [0.025, 0.975])) for d in (*boot, boot[1] / boot[0])]
    mid = float(np.median(package)), float(np.median(peer))
    return (mid[0], ci[0]), (mid[1], ci[1]), (mid[1] / mid[0], ci[2])


def elastic_relay(unrolled_steps, native_steps):
    """(first call s, warm median s, T2) of the elastic relay with phases unrolled up to this many steps
    and Newton compiled up to that many (the first call then includes a compile on a disk-cache miss)."""
    relay.UNROLLED_STEPS, relay.NATIVE_STEPS = unrolled_steps, native_steps
    relay._residual.cache_clear()
    relay._solver.cache_clear()
    problem = DeorbitProblem.circular(Scenario(), 400.0, tether="elastic")
    options = relay.options_for(problem.model)
    start = time.perf_counter()
    sol = solve_relay(problem, 31200.0, options=options)
    first = time.perf_counter() - start
    near = solve_relay(problem, 31100.0, options=options)
    warm = median_time(lambda: solve_relay(problem, 31200.0, guess=near, options=options), repeats=5)
    assert sol.converged, sol.reason
    return first, warm, sol.T2_N


def main():
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args()
    defaults = relay.UNROLLED_STEPS, relay.NATIVE_STEPS
    rows = [("tangent, VM", *elastic_relay(*defaults)), ("unrolled SX", *elastic_relay(10**9, defaults[1])),
            ("compiled", *elastic_relay(defaults[0], 10**9))]
    relay.UNROLLED_STEPS, relay.NATIVE_STEPS = defaults
    relay._residual.cache_clear()
    relay._solver.cache_clear()
    print(f"elastic relay, {relay.ELASTIC_STEPS_PER_PHASE} RK4 steps a phase, 400 km, L = 31.2 km:")
    for label, first, warm, t2 in rows:
        print(f"  {label:<12} first call {first:6.2f} s, warm {1e3 * warm:7.1f} ms, T2 = {t2!r} N")
    print(f"  first call: tangent (VM) {rows[1][1] / rows[0][1]:.1f}x faster than unrolled SX; warm: "
          f"{rows[1][2] / rows[0][2]:.2f}x; compiled warm {rows[0][2] / rows[2][2]:.0f}x faster than the VM")

    problem = DeorbitProblem.circular(Scenario(), 400.0)
    build = time.perf_counter()
    ref = solve_relay(problem, 31200.0)  # first call builds the CasADi functions
    build = time.perf_counter() - build
    solver = relay._solver(RelayOptions(), False, problem.model)
    near = solve_relay(problem, 31100.0)
    cold_z = cold_guess(problem, 31200.0)
    exact = solve_relay(problem, 31200.0, options=RelayOptions(steps_per_phase=2000)).T2_N
    err_pkg = abs(ref.T2_N - exact)
    print(f"T2 error vs reference: package (60 RK4 steps a phase) {err_pkg:.1e} N")
    rtol = None
    for trial in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
        z_sc, ok = scipy_relay(problem, 31200.0, cold_z[:3], trial)
        err = abs(z_sc[0] - exact)
        print(f"T2 error vs reference: scipy rtol {trial:.0e}: {err:.1e} N (converged {ok})")
        if ok and err <= err_pkg and rtol is None:
            rtol = trial
    rtol = rtol or 1e-10
    print(f"baseline timed at rtol {rtol:.0e} (first at least as accurate as the package)")
    predicted = near.z + near.dz_dL * (31200.0 - near.length_m)  # what the package starts from
    starts = (("cold", None, cold_z[:3]), ("warm", near, predicted[:3]), ("warm z", near.z, near.z[:3]))
    times = {label: ([], []) for label, _, _ in starts}
    for _ in range(ROUNDS):
        for label, guess_pkg, guess_sc in starts:
            pkg, sc = times[label]
            for _ in range(PACKAGE_PER_ROUND):
                pkg.append(cpu_time(lambda: solve_relay(problem, 31200.0, guess=guess_pkg)))
            sc.append(cpu_time(lambda: scipy_relay(problem, 31200.0, guess_sc, rtol)))
    print(f"build of the CasADi functions (once per process): {build:.2f} s, of which compiling Newton's "
          f"function {solver.compile_time_s:.2f} s (0 on a disk-cache hit); compiled: {solver.native}")
    print(f"CPU time, median [bootstrap 95 %] of n = {ROUNDS * PACKAGE_PER_ROUND} (package) and {ROUNDS} "
          f"(scipy) solves, interleaved; load average {os.getloadavg()[0]:.2f}")
    print(f"{'start':<6} {'package ms':>22} {'scipy ms':>22} {'speed-up':>20}")
    rng = np.random.default_rng(0)
    rows = []
    for label, (pkg, sc) in times.items():
        (t_pkg, pkg_ci), (t_sc, sc_ci), (ratio, ratio_ci) = medians(rng, np.array(pkg), np.array(sc))
        rows.append((label, t_pkg, t_sc, ratio))
        print(f"{label:<6} {1e3 * t_pkg:>8.3f} [{1e3 * pkg_ci[0]:.3f}, {1e3 * pkg_ci[1]:.3f}] "
              f"{1e3 * t_sc:>8.2f} [{1e3 * sc_ci[0]:.2f}, {1e3 * sc_ci[1]:.2f}] "
              f"{ratio:>6.1f}x [{ratio_ci[0]:.1f}, {ratio_ci[1]:.1f}]")
    print("warm: both from the 31.1 km solution moved along its tangent dz/dL; warm z: from its unknowns")
    for label, t_pkg, t_sc, ratio in rows:  # the summary of python -m benchmarks
        print(f"ROW | relay BVP, 400 km, {label} | {1e3 * t_pkg:.3f} ms (T2 error {err_pkg:.0e} N) | "
              f"scipy DOP853 + fsolve, rtol {rtol:.0e} | {1e3 * t_sc:.2f} ms | {ratio:.0f}x |")

    from studies import load_all
    from studies.runner.engine import CaseEngine
    from studies.runner.registry import StudyContext, get_study

    load_all()
    start = time.perf_counter()
    get_study("table1").run(StudyContext(Scenario(), False, CaseEngine(None, quiet=True), "table1"))
    print(f"table1 study (5 rows, fixed L + design + row calibration), in process: "
          f"{time.perf_counter() - start:.2f} s")


if __name__ == "__main__":
    main()
