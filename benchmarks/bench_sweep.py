"""Benchmark: the 7 x 13 circular sweep with continuation against the same sweep cold.

Both are solved in this run, after one warm-up solve that builds the CasADi
functions, with the study's own path solver (:func:`studies.sweep.relay_path`):
continued = each altitude row warm-started point to point along L (as the study
does; rows are independent so they can run in parallel); cold = every point from
:func:`ocp.problems.relay.cold_guess`.  Target: the continued
sweep under 5 s.  Run: ``python benchmarks/bench_sweep.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time

from continuation import compare_continuation

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.problems.relay import solve_relay
from studies.sweep import ALTITUDES_KM, LENGTHS_M, check_grid, relay_path


def sweep(scenario: Scenario, continuation: bool) -> tuple[float, list[dict]]:
    """Wall time (s) and records of the whole grid."""
    start, records = time.perf_counter(), []
    for h in ALTITUDES_KM:
        records += relay_path(scenario, [{"altitude_km": h, "length_m": L} for L in LENGTHS_M],
                              continuation=continuation)
    return time.perf_counter() - start, records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of each sweep; the fastest counts")
    args = parser.parse_args()
    scenario = Scenario()
    check_grid(scenario, ALTITUDES_KM, LENGTHS_M)
    t = time.perf_counter()
    solve_relay(DeorbitProblem.circular(scenario, 400.0), 31200.0)
    print(f"warm-up (CasADi build + one solve): {time.perf_counter() - t:.2f} s")
    best = compare_continuation(lambda continuation: sweep(scenario, continuation), args.repeat)
    print(f"continued sweep {'meets' if best['continued'] < 5 else 'MISSES'} the 5 s target")

if __name__ == "__main__":
    main()
