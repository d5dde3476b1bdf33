"""Descent to the ground: this package (fixed-step RK4 in compiled CasADi, mapped over samples) against
scipy's solve_ivp (DOP853, adaptive, terminal events) of the same physics written in numpy.

Case: the 400 km Table 1 row at L = 31200 m (studies/landing.py's setup: WGS-84 with J2, rotating
NRLMSIS 2.0 / USSA 1976, sphere Cd(Mach), parachute at 5 km).  Accuracy: the landing point against a
reference (this package at a quarter of its default steps); scipy is timed at the loosest rtol whose
landing error is at most the package's default one.  Timed: one descent warm (median of 20), and
2000 footprint samples (the open-loop dispersion samples: cut chain, ECI states and descent, the
descent alone too; scipy's time for 2000 is 2000 x its median over 5 samples).

Run: python benchmarks/bench_descent.py
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.deorbit import DeorbitProblem  # noqa: E402
from models.scenario import Scenario  # noqa: E402
from ocp.problems import descent_march as dd  # noqa: E402
from ocp.problems import landing_chain as ld  # noqa: E402
from ocp.problems import monte_carlo as dp  # noqa: E402
from ocp.problems.relay import solve_relay  # noqa: E402
from studies.landing import setup_for  # noqa: E402
from tests.descent_reference import Reference  # noqa: E402


def _cut_states(problem, sol, setup, d):
    """The ECI states at the cut of perturbation rows ``d`` (the dispersion chain's, its law and lock
    rule) and their descent parameters."""
    cut = dp.run_chain(problem.model, d, dp.nominal_vector(problem, sol, 60), 60, law=sol.law)
    x_cut, p, s = (np.asarray(cut[k]) for k in ("x_cut", "p", "s"))
    n = d.shape[0]
    eci = np.asarray(ld.cut_to_eci(setup.orientation).map(n)(x_cut.T, p.T, s, np.full(n, problem.nu0))).T
    return eci, ld.descent_parameters(setup, 1.0 / (p[:, 3] * s))


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args()  # --help says what it times
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    sol = solve_relay(problem, 31200.0)
    setup = setup_for(problem.scenario)
    cap, atm = setup.capsule, setup.atmosphere
    eci, p = _cut_states(problem, sol, setup, np.zeros((1, dp.N_PERTURBATION)))
    fine = dd.DescentOptions(coast_step_s=2.5, entry_step_s=0.125, chute_step_s=0.125, opening_step_s=0.0125)
    ref = dd.descend(eci, p, cap, atm, fine).x_land[0, :3]
    ours = dd.descend(eci, p, cap, atm)
    error = float(np.linalg.norm(ours.x_land[0, :3] - ref))
    times, cpu = [], []
    for _ in range(20):
        start, start_cpu = time.perf_counter(), time.process_time()
        dd.descend(eci, p, cap, atm, threads=1)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    t_ours = statistics.median(times)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: with other work on the machine "
          "the wall times are longer than the CPU times")
    print(f"one descent (cut -> ground, {ours.steps[0]} RK4 steps): {1e3 * t_ours:.1f} ms warm (CPU "
          f"{1e3 * statistics.median(cpu):.1f} ms), "
          "landing error "
          f"{error:.3f} m against the quarter-step reference")
    reference = Reference(setup.earth, cap, atm)
    chosen = None
    for rtol in (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11):
        reference.t_deploy = np.inf
        start = time.perf_counter()
        t_land, y, _, _, nfev = reference.descend(eci[0], rtol=rtol, atol=rtol * 1e3)
        wall = time.perf_counter() - start
        err = float(np.linalg.norm(y[:3] - ref))
        print(f"  scipy DOP853 rtol {rtol:.0e}: landing error {err:.3f} m, {nfev} evaluations, {wall:.2f} s")
        if err <= max(error, 1e-3) and chosen is None:
            chosen = (rtol, wall)
    if chosen is None:
        print("  scipy never matched the package's accuracy in this range; ratio at rtol 1e-11")
        chosen = (1e-11, wall)
    print(f"one descent: scipy at rtol {chosen[0]:.0e} takes {chosen[1]:.2f} s = {chosen[1] / t_ours:.0f} x "
          "the package")
    d = dp.sample(2000, 1, 3, dp.Dispersions())
    start, start_cpu = time.perf_counter(), time.process_time()
    landings = ld.land(problem, sol, setup, d)
    t_chain, cpu_chain = time.perf_counter() - start, time.process_time() - start_cpu
    eci_n, p_n = _cut_states(problem, sol, setup, d)
    start, start_cpu = time.perf_counter(), time.process_time()
    dd.descend(eci_n, p_n, cap, atm)
    t_descent, cpu_descent = time.perf_counter() - start, time.process_time() - start_cpu
    per = []
    for i in range(5):
        reference.t_deploy = np.inf
        start = time.perf_counter()
        reference.descend(eci_n[i], rtol=chosen[0], atol=chosen[0] * 1e3)
        per.append(time.perf_counter() - start)
    t_scipy = 2000 * statistics.median(per)
    print(f"2000 footprint samples ({int((landings.status == 'landed').sum())} landed): whole chain "
          f"{t_chain:.2f} s (CPU {cpu_chain:.2f} s), descent alone {t_descent:.2f} s (2 threads; CPU "
          f"{cpu_descent:.2f} s, so "
          f"{cpu_descent / 2:.2f} s on 2 free cores); scipy about {t_scipy:.0f} s = "
          f"{t_scipy / t_descent:.0f} x the package's descent")


if __name__ == "__main__":
    main()
