"""Benchmark: switch-time refinement plus the certificate after an N = 200 direct solve.

The default case (400 km, L = 31200 m, Tmax = 2.5 N).  One warm-up builds every CasADi
function; then, in the same run, the direct N = 200 solve from the relay guess (the peer:
what the refinement refines) and refinement + certificate at twice and at the default RK4
step count are timed, fastest of ``--repeat``.  Target: refinement + certificate <= 0.3 s.
Run (from the repository root, with it on the path): ``python benchmarks/bench_certificate.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.certificate import certify
from ocp.problems.relay import solve_relay
from ocp.problems.tether_ocp import TetherOCPOptions, relay_guess, solve_optimal, tether_data, tether_problem
from ocp.problems.tether_proof import REFINE_STEPS
from ocp.refine import refine
from ocp.shooting import multiple_shooting

L = 31200.0
TARGET_S = 0.3


def fastest(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs of each timing; the fastest counts")
    args = parser.parse_args()
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    rel = solve_relay(problem, L)
    t = time.perf_counter()
    opt = solve_optimal(problem, L, relay_solution=rel, options=TetherOCPOptions(intervals=200))
    print(f"warm-up (CasADi builds, direct solve, refinement, certificate): {time.perf_counter() - t:.2f} s; "
          f"certificate {opt.certificate.verdict}")
    data, phases = tether_data(problem, L, 2.5), opt.refined.phases
    solver = multiple_shooting(tether_problem(problem.model), TetherOCPOptions(intervals=200).shooting())
    t_direct, _ = fastest(lambda: solver.solve(data, relay_guess(rel)), args.repeat)
    print(f"direct N = 200 solve (peer): {t_direct:.3f} s")
    for steps in (2 * REFINE_STEPS, REFINE_STEPS):
        refine(data, phases, steps=steps)  # build for this step count
        t_ref, ref = fastest(lambda: refine(data, phases, steps=steps), args.repeat)
        t_cert, cert = fastest(lambda: certify(ref), args.repeat)
        total = t_ref + t_cert
        print(f"{steps} RK4 steps: refinement {t_ref:.3f} s ({ref.iterations} iterations) + certificate "
              f"{t_cert:.3f} s = {total:.3f} s ({total / t_direct:.2f} x the direct solve; target "
              f"{TARGET_S} s: {'met' if total <= TARGET_S else 'NOT met'}); {cert.verdict}")


if __name__ == "__main__":
    main()
