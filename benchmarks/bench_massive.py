"""Massive tether plant: the package's compiled fixed-step leapfrog against scipy's solve_ivp, same model.

Case: the locked swing of the 31.2 km, 0.19 g/m line on 20 beads at 400 km (the phase every
deployment ends with), from 50 deg in plane, for 1100 s (about the swing to the vertical).  The same
right-hand side (``massive_flight``'s CasADi ODE, evaluated one state at a time) drives
``solve_ivp``.  Accuracy of both is measured against a reference (DOP853 at rtol 1e-12) on the
capsule's position; scipy is timed at the loosest rtol that is at least as accurate as the package
(RK45 and DOP853), the package at its default step (:func:`ocp.problems.massive_step.step_size`; the
locked block of :mod:`ocp.problems.massive_locked`).
Prints both times and their ratio.  First, the issue's speed case: the paper's 400 km relay law flown
on the default plant (20 beads, 31.2 km of 0.19 g/m line, E S 2e5 N) to the cut, processor time of
the warm run (target: at most 2 s on one core).  Last, the issue's Monte Carlo case: ``case dispersion
--plant massive --samples 500`` (the paper mission, every drag and J2 on: 500 samples and the 51
one-at-a-time rows, one batch on 2 threads), its processor and wall time in all and per flight (target:
at most 60 s on 2 cores; the processor time is both threads').

Run: python benchmarks/bench_massive.py [--dispersion-samples N]  (0 skips the Monte Carlo)
"""

import argparse
import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from models.deorbit import DeorbitProblem
from models.massive import PlantOptions
from models.scenario import Scenario
from ocp.problems import massive_flight as mf
from ocp.problems import mission as missions
from ocp.problems.massive_dispersion import PLANT
from ocp.problems.monte_carlo import N_PERTURBATION
from ocp.problems.relay import solve_relay

N, LENGTH_M, DURATION_S = 20, 31200.0, 1100.0


def deployment() -> None:
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    sched = mf.relay_schedule(solve_relay(problem, LENGTH_M))
    opts = PlantOptions(n_beads=N, inclination_deg=63.0, tether_linear_density_kg_m=0.19e-3)
    mf.fly(problem, sched, opts)  # compile / load once
    c0, t0 = time.process_time(), time.perf_counter()
    flight = mf.fly(problem, sched, opts)
    print(f"deployment to the cut: {N} beads, {flight.steps} steps (paying out {flight.step_s:.4f} s), "
          f"cpu {time.process_time() - c0:.2f} s, wall {time.perf_counter() - t0:.2f} s, "
          f"entry angle {flight.entry.flight_path_angle_deg:.5f} deg ({flight.status})")


def dispersion(samples: int) -> None:
    from studies.dispersion import _dispersion_case, chunk_cases, mission_case

    mission = missions.load("paper")
    case = {**mission_case(mission, samples), "plant": "massive"}
    chunks = chunk_cases(case)
    _dispersion_case(Scenario().to_dict(), {**chunks[0], "count": 1})  # compile / load once
    problem = mission.problem()  # a lone flight of the same plant: the nominal relay law, no perturbation
    sched = mf.relay_schedule(solve_relay(problem, mission.length_m, law=mission.law))
    opts = PlantOptions(**PLANT, inclination_deg=mission.orbit.inclination_deg)
    mf.fly(problem, sched, opts)
    c0 = time.process_time()
    lone = mf.fly(problem, sched, opts)
    lone_cpu = time.process_time() - c0
    c0, t0 = time.process_time(), time.perf_counter()
    records = [_dispersion_case(Scenario().to_dict(), ch) for ch in chunks]
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    flights = samples + 1 + 2 * N_PERTURBATION  # the one-at-a-time rows fly in the first chunk's batch
    ok = sum(s == "converged" for r in records for s in r["flight_status"])
    print(f"dispersion --plant massive: {samples} samples ({ok} converged) + {flights - samples} one-at-a-"
          f"time rows: cpu {cpu:.1f} s, wall {wall:.1f} s; per flight cpu "
          f"{cpu / flights:.3f} s, wall {wall / flights:.3f} s; a lone flight of that plant cpu "
          f"{lone_cpu:.3f} s ({lone.steps} steps, {lone.status}): batch per flight / lone = "
          f"{cpu / flights / lone_cpu:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])  # --help says what it times
    parser.add_argument("--dispersion-samples", type=int, default=500,
                        help="samples of the Monte Carlo case (default 500; 0 skips it)")
    args = parser.parse_args()
    if not 0 <= args.dispersion_samples <= 10**5:
        parser.error(f"--dispersion-samples must be in [0, 100000], got {args.dispersion_samples}")
    deployment()
    scen = Scenario().replace(r0_m=LENGTH_M)
    problem = DeorbitProblem.circular(scen, 400.0)
    opts = PlantOptions(n_beads=N, inclination_deg=0.0, tether_linear_density_kg_m=0.19e-3,
                        in_plane_deg=-50.0)
    law = ca.Function("zero_law", [ca.SX.sym(n) for n in "tlv"] + [ca.SX.sym("q", 1)], [ca.SX(0)])
    sched = mf.Schedule("zero", law, np.zeros(1), LENGTH_M, lock_time_s=1e-9)
    mf.fly(problem, sched, opts, omega_earth=0.0, duration_s=10.0)  # compile / load once
    t0 = time.perf_counter()
    flight = mf.fly(problem, sched, opts, omega_earth=0.0, keep_history=True, duration_s=DURATION_S)
    t_pkg = time.perf_counter() - t0
    n, p, h, X0, pa, _, atm = mf._setup(problem, sched, opts, 0.0, DURATION_S)
    nphys = 6 * (n + 2) + 1
    X1 = flight.history["X"][0]  # after the first block: locked, k fixed
    t_start, t_end = X1[nphys], flight.history["X"][-1][nphys]
    k = X1[nphys + 1]
    ode = mf.functions(n, law, atm)[0]
    f = ode.expand() if hasattr(ode, "expand") else ode

    def rhs(t, y):
        return np.asarray(f(y, t, k, 1.0, pa)).ravel()

    def capsule(y):
        return y[3 * (n + 1):3 * (n + 2)]

    ref = solve_ivp(rhs, (t_start, t_end), X1[:nphys], "DOP853", rtol=1e-12, atol=1e-9)
    err_pkg = np.linalg.norm(capsule(flight.history["X"][-1][:nphys]) - capsule(ref.y[:, -1]))
    print(f"package: leapfrog h = {h:.4f} s, {flight.steps} steps, {t_pkg:.3f} s, "
          f"capsule error {err_pkg:.2e} m (native: {flight.native})")
    for method in ("RK45", "DOP853"):
        for rtol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            t0 = time.perf_counter()
            sol = solve_ivp(rhs, (t_start, t_end), X1[:nphys], method, rtol=rtol, atol=rtol * 1e3)
            dt = time.perf_counter() - t0
            err = np.linalg.norm(capsule(sol.y[:, -1]) - capsule(ref.y[:, -1]))
            if err <= err_pkg:
                print(f"scipy {method} rtol {rtol:g}: {dt:.2f} s, {sol.nfev} evaluations, error {err:.2e} m; "
                      f"ratio scipy / package = {dt / t_pkg:.0f}")
                break
        else:
            print(f"scipy {method}: no rtol down to 1e-10 reached the package's accuracy")
    if args.dispersion_samples:
        dispersion(args.dispersion_samples)


if __name__ == "__main__":
    main()
