"""Shared timing of a sweep continued from neighbour to neighbour against the same sweep cold."""

from __future__ import annotations

from typing import Callable


def compare_continuation(sweep: Callable[[bool], tuple[float, list[dict]]], repeat: int) -> dict[str, float]:
    """Run ``sweep(continuation)`` ``repeat`` times each way; print and return the best wall times, s.

    ``sweep`` returns (wall time s, records with ``status``, ``iterations`` and,
    where the study retries, ``attempts``).
    """
    if repeat < 1:
        raise SystemExit(f"--repeat must be >= 1, got {repeat}")
    best = {}
    for name, continuation in (("continued", True), ("cold", False)):
        wall, records = min((sweep(continuation) for _ in range(repeat)), key=lambda run: run[0])
        best[name] = wall
        ok = sum(r["status"] == "converged" for r in records)
        iterations = sum(r["iterations"] for r in records)
        retried = sum(r.get("attempts", 1) > 1 for r in records)
        print(f"{name:>9}: {wall:.3f} s for {len(records)} cases (best of {repeat}), {ok} converged, "
              f"{retried} retried, {iterations} Newton/Ipopt iterations")
    print(f"ratio cold / continued: {best['cold'] / best['continued']:.2f}")
    return best
