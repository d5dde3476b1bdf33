"""Benchmark: fig. 9's anomaly sweep continued from neighbour to neighbour against the same sweep cold.

Both run in this process after one warm-up solve that builds the CasADi functions,
with the study's own path solver (:func:`studies.elliptic.anomaly_path`) on the
382 x 400 km orbit: 0-360 deg every 10 deg for each of the study's tether lengths.
Continued = each start anomaly warm-started from the previous one's answer; cold =
every point from :func:`ocp.problems.relay.cold_guess`.  Run:
``python benchmarks/bench_anomaly.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time

from continuation import compare_continuation

from models.scenario import Scenario
from studies.elliptic import ANOMALIES_DEG, ANOMALY_LENGTHS_M, anomaly_path


def sweep(scenario: Scenario, continuation: bool) -> tuple[float, list[dict]]:
    """Wall time (s) and rows of the whole sweep."""
    start = time.perf_counter()
    rows = [r for L in ANOMALY_LENGTHS_M
            for r in anomaly_path(scenario, L, ANOMALIES_DEG, continuation=continuation)]
    return time.perf_counter() - start, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of each sweep; the fastest counts")
    args = parser.parse_args()
    scenario = Scenario()
    t = time.perf_counter()
    anomaly_path(scenario, ANOMALY_LENGTHS_M[0], ANOMALIES_DEG[:1])
    print(f"warm-up (CasADi build + one solve): {time.perf_counter() - t:.2f} s")
    compare_continuation(lambda continuation: sweep(scenario, continuation), args.repeat)

if __name__ == "__main__":
    main()
