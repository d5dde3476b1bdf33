"""Benchmark: reading a case store's records, packed (float lists as base64 float64) against JSON numbers.

``--replot`` reads every stored record of a study before it draws; the records hold the cases' time
histories, about 100 MB of floats for ``studies all``.  This times, in one process and interleaved over
``--rounds``, :func:`studies.runner.store.read_record` on each record's packed text (the store's form)
against ``json.loads`` on the same record as JSON numbers (the older form), CPU time
(``time.process_time``), the fastest round of each; and checks that both read back the same record.

Records: those of the store ``--store PATH`` (e.g. ``results/.cases.sqlite`` after ``studies all``), or
by default 200 synthetic records shaped like the ``fits`` study's (a 905-row time history of 13 float
columns and a text column each).  Run: ``python benchmarks/bench_store.py [--store PATH] [--rounds N]``.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import time

import numpy as np

from studies.runner.store import _packed, read_record


def synthetic(n: int = 200, rows: int = 905, seed: int = 0) -> list[dict]:
    """``n`` records, each with a time history of ``rows`` rows (13 float columns and a phase column)."""
    rng = np.random.default_rng(seed)
    names = ["t_s", "r_m", "v_mps", "theta_rad", "theta_dot_radps", "T_N"] + [f"lambda_{i}" for i in range(7)]
    phase = ["deploy"] * (rows // 2) + ["retrieve"] * (rows - rows // 2)
    return [{"status": "converged", "J": float(rng.normal()),
             "timeseries": {"columns": {**{c: rng.normal(size=rows).tolist() for c in names}, "phase": phase},
                            "units": {c: "-" for c in names}}} for _ in range(n)]


def stored(path: str) -> list[dict]:
    """Every readable record of the case store at ``path`` (either form)."""
    with sqlite3.connect(path) as db:
        return [r for r in (read_record(t)[0] for (t,) in db.execute("SELECT record FROM cases")) if r]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", help="a case store (.cases.sqlite) to read; default: synthetic records")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    args = parser.parse_args(argv)
    records = stored(args.store) if args.store else synthetic()
    plain = [json.dumps(r) for r in records]
    packed = [_packed(r) for r in records]
    same = [json.dumps(read_record(t)[0]) for t in packed] == [json.dumps(json.loads(t)) for t in plain]
    assert same, "a packed record does not read back as its JSON form"  # floats by repr: NaN, -0.0 too
    best = {"packed": np.inf, "json": np.inf}
    for _ in range(args.rounds):
        for name, read in (("packed", lambda: [read_record(t) for t in packed]),
                           ("json", lambda: [json.loads(t) for t in plain])):
            start = time.process_time()
            read()
            best[name] = min(best[name], time.process_time() - start)
    mb = {"packed": sum(map(len, packed)) / 1e6, "json": sum(map(len, plain)) / 1e6}
    print(f"{len(records)} records ({args.store or 'synthetic'}): packed {mb['packed']:.1f} MB read in "
          f"{best['packed']:.3f} s CPU; JSON numbers {mb['json']:.1f} MB in {best['json']:.3f} s CPU")
    print(f"ROW | read {len(records)} stored records | {best['packed']:.3f} s | JSON numbers | "
          f"{best['json']:.3f} s | {best['json'] / best['packed']:.2f}x")


if __name__ == "__main__":
    main()
