"""Continuation along a path of related problems: each solved from its neighbour's answer.

A *path* is a list of points (any objects) whose problems change a little from one
point to the next: an orbit altitude, a tether length, a start anomaly.
:func:`solve_path` solves them in order with one retry policy:

1. forward pass: each point from the last converged solution before it (when
   ``continuation`` is on), and cold (``guess=None``) if that fails or there is none;
2. backward pass: a point that still failed is tried once more from the next
   point's converged solution.

The caller's ``solve(point, guess) -> (record, solution, converged)`` does the work;
a point outside the problem's domain raises :class:`Refused` and is kept as a
refused record, never a neighbour.  Every record gets ``status`` (``converged``,
``not_converged`` or ``refused``), ``start`` (``left``, ``cold`` or ``right``: the
guess of the last attempt), ``attempts`` and ``case_wall_time_s`` (all attempts, s).
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence


class Refused(ValueError):
    """A point outside the problem's domain: recorded with its reason, not solved."""


def solve_path(points: Sequence, solve: Callable[[Any, Any], tuple[dict, Any, bool]], *,
               continuation: bool = True) -> list[dict]:
    """Records of ``solve`` along ``points`` with continuation and retries (see module doc)."""
    records: list[dict] = [{} for _ in points]
    solutions: list = [None] * len(points)

    def attempt(i, guesses, prior_attempts=0, prior_time=0.0):
        start, n = time.perf_counter(), prior_attempts
        for source, guess in guesses:
            n += 1
            record, solution, converged = solve(points[i], guess)
            if converged:
                break
        records[i] = {**record, "status": "converged" if converged else "not_converged", "start": source,
                      "attempts": n, "case_wall_time_s": prior_time + time.perf_counter() - start}
        solutions[i] = solution if converged else None

    for i in range(len(points)):
        left = next((s for s in reversed(solutions[:i]) if s is not None), None) if continuation else None
        try:
            attempt(i, ([("left", left)] if left is not None else []) + [("cold", None)])
        except Refused as exc:
            records[i] = {"status": "refused", "reason": str(exc), "attempts": 0, "case_wall_time_s": 0.0}
    for i in range(len(points) - 2, -1, -1):
        if records[i]["status"] == "not_converged" and solutions[i + 1] is not None:
            attempt(i, [("right", solutions[i + 1])], records[i]["attempts"], records[i]["case_wall_time_s"])
    return records
