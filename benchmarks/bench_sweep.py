"""Benchmark: the 7 x 13 circular sweep with continuation against the same sweep cold.

Both are solved in this run, after one warm-up solve that builds the CasADi
functions, with the study's own path solver (:func:`studies.circular.solve_path`):
continued = each altitude row warm-started point to point along L (as the study
does; rows are independent so they can run in parallel); cold = every point from
:func:`ocp.relay.cold_guess`.  Target: the continued
sweep under 5 s.  Run: ``python benchmarks/bench_sweep.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.relay import solve_relay
from studies.circular import ALTITUDES_KM, LENGTHS_M, check_grid, solve_path


def sweep(scenario: Scenario, continuation: bool) -> tuple[float, list[dict]]:
    """Wall time (s) and records of the whole grid."""
    start, records = time.perf_counter(), []
    for h in ALTITUDES_KM:
        records += solve_path(scenario, [{"altitude_km": h, "length_m": L} for L in LENGTHS_M],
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
    results = {}
    for name, cont in (("continued", True), ("cold", False)):
        runs = [sweep(scenario, cont) for _ in range(args.repeat)]
        wall, recs = min(runs, key=lambda r: r[0])
        results[name] = wall
        ok = sum(r["converged"] for r in recs)
        iters = sum(r["iterations"] for r in recs)
        retried = sum(r["attempts"] > 1 for r in recs)
        print(f"{name:>9}: {wall:.3f} s for {len(recs)} cases (best of {args.repeat}), {ok} converged, "
              f"{retried} retried, {iters} iterations")
    print(f"ratio cold / continued: {results['cold'] / results['continued']:.2f}; "
          f"continued sweep {'meets' if results['continued'] < 5 else 'MISSES'} the 5 s target")


if __name__ == "__main__":
    main()
