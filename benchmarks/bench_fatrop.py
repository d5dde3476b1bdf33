"""Benchmark: the N = 200 tether OCP (400 km, L = 31200 m, Tmax = 2.5 N), Ipopt vs fatrop, same NLP.

Same run, same process, same NLP: :mod:`ocp.shooting` (Ipopt, its two derivative blocks compiled)
and :mod:`ocp.fatrop_shooting` (fatrop, the same scaled RK4 continuity in stage order, t_f a stage
state, derivatives by CasADi's AD), both from the relay guess at tol 1e-10 (so the objectives can be
compared to 1e-9).  Reported: build time, iterations, objective, the cold solve, and the fastest of
``REPEATS`` warm re-solves on one built solver (Ipopt: primal and dual of the cold answer with
``warm_start_init_point``; fatrop: its primal point and a small barrier, this fatrop build having no
dual warm start), in wall and process CPU time, with the load average.

    python benchmarks/bench_fatrop.py
"""

from __future__ import annotations

import argparse
import os
import time

N = 200
L = 31200.0
TMAX = 2.5
REPEATS = 5
TOL = 1e-10


def _timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args()  # --help says what it times
    import numpy as np

    from models.deorbit import DeorbitProblem
    from models.scenario import Scenario
    from ocp import fatrop_shooting as fs
    from ocp.problems.relay import solve_relay
    from ocp.problems.tether_ocp import relay_guess, tether_data, tether_problem
    from ocp.shooting import ShootingOptions, multiple_shooting

    problem = DeorbitProblem.circular(Scenario(), 400.0)
    data, guess = tether_data(problem, L, TMAX), relay_guess(solve_relay(problem, L))
    pr = tether_problem(problem.model)
    options = ShootingOptions(intervals=N, ipopt=(("tol", TOL),))
    rows = {}
    for name, make in (("ipopt", multiple_shooting), ("fatrop", fs.fatrop_shooting)):
        solver, build, _ = _timed(lambda: make(pr, options))
        cold, wall, cpu = _timed(lambda: solver.solve(data, guess))
        warm = [_timed(lambda: solver.solve(data, cold)) for _ in range(REPEATS)]
        rows[name] = {"build_s": build, "iterations": cold.iterations, "objective": cold.objective,
                      "status": cold.status, "cold_s": wall, "cold_cpu_s": cpu,
                      "warm_iterations": warm[-1][0].iterations, "warm_ms": 1e3 * min(w[1] for w in warm),
                      "warm_cpu_ms": 1e3 * min(w[2] for w in warm)}
    print(f"N = {N}, tol {TOL:g}, load average {os.getloadavg()[0]:.2f}")
    print("| solver | build s | iterations | objective (rad) | cold s (CPU) | warm iterations "
          "| warm ms (CPU) |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['build_s']:.2f} | {r['iterations']} ({r['status']}) | {r['objective']:.12f} | "
              f"{r['cold_s']:.3f} ({r['cold_cpu_s']:.3f}) | {r['warm_iterations']} | "
              f"{r['warm_ms']:.1f} ({r['warm_cpu_ms']:.1f}) |")
    diff = abs(rows["ipopt"]["objective"] - rows["fatrop"]["objective"])
    print(f"objectives differ by {diff:.1e} rad ({'within' if diff <= 1e-9 else 'NOT within'} 1e-9); "
          f"fatrop / Ipopt: cold {rows['fatrop']['cold_cpu_s'] / rows['ipopt']['cold_cpu_s']:.2f}x, warm "
          f"{rows['fatrop']['warm_cpu_ms'] / rows['ipopt']['warm_cpu_ms']:.2f}x CPU; target warm <= 2 ms "
          "CPU: "
          + ", ".join(f"{k} {'met' if v['warm_cpu_ms'] <= 2 else 'not met'}" for k, v in rows.items()))
    np.testing.assert_(rows["fatrop"]["status"] == "Solve_Succeeded", "fatrop did not converge")


if __name__ == "__main__":
    main()
