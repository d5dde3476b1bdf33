"""The case engine: run a study's cases on an executor, store each at once.

Every finished case is recorded immediately in an SQLite case store (standard
library) keyed by study, scenario, case parameters and code version, so an
interrupted sweep resumes from what it already computed, and running a study
again reuses its cases (``fresh=True`` ignores the store).  A case that raises
is recorded as failed with its reason; it never stops the sweep.

Executors.  Cases run on any ``concurrent.futures.Executor``: in this process
(``jobs=1``), on a local ``ProcessPoolExecutor`` of ``jobs`` processes owned by
the engine and kept for its lifetime (workers keep their cached CasADi functions
from one study to the next), or on an executor handed in, such as
``distributed.Client(address).get_executor()`` for a Dask cluster.  Results are
put back in the order of the cases, so tables do not depend on the executor, the
number of workers or the order of completion.

CasADi objects do not pickle: case functions are plain top-level functions of
``(scenario_dict, case_dict)`` that build (and cache per process) what they need.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import sys
import time
import traceback
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable

import numpy as np

from models.scenario import Scenario


def code_version() -> str:
    """Hash of the package's sources (physics, methods and the studies' case functions).

    Any change to them invalidates the stored cases, so a record is never reused
    for code that would compute it differently.
    """
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for folder in ("models", "ocp", "studies"):
        for path in sorted((root / folder).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _run_case(fn: Callable[[dict, dict], dict], scenario: dict, case: dict) -> dict:
    """Run one case; an exception becomes a failed record with its reason."""
    start = time.perf_counter()
    try:
        record = dict(fn(scenario, case))
    except Exception as exc:  # a failed case is data, not a crash of the sweep
        record = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}",
                  "traceback": traceback.format_exc(limit=3)}
    record.setdefault("case_wall_time_s", time.perf_counter() - start)
    return record


class CaseStore:
    """SQLite table of finished cases: key -> JSON record."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path), timeout=60)
        self._db.execute("PRAGMA journal_mode=WAL")
        # WAL + NORMAL: a commit survives the process being killed (not a power cut)
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS cases (key TEXT PRIMARY KEY, study TEXT, record TEXT)"
        )
        self._db.commit()

    @staticmethod
    def key(study: str, scenario: dict, case: dict, version: str) -> str:
        """Stable key of one case."""
        blob = json.dumps([study, scenario, case, version], sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def get_many(self, keys: list[str]) -> dict[str, dict]:
        """Stored records among ``keys``."""
        found = {}
        for i in range(0, len(keys), 500):
            chunk = keys[i:i + 500]
            rows = self._db.execute(
                f"SELECT key, record FROM cases WHERE key IN ({','.join('?' * len(chunk))})", chunk
            )
            found.update({k: json.loads(r) for k, r in rows})
        return found

    def put(self, key: str, study: str, record: dict) -> None:
        """Store one finished case at once (committed)."""
        self._db.execute("INSERT OR REPLACE INTO cases VALUES (?, ?, ?)",
                         (key, study, json.dumps(json_ready(record, strict=False))))
        self._db.commit()


def json_ready(value, *, strict: bool = True):
    """Plain JSON data: numpy scalars to floats, other objects to strings.

    ``strict`` turns NaN and inf into None (strict JSON has neither: manifests,
    ``case`` output); otherwise they stay floats (the case store, read back by Python).
    """
    if isinstance(value, dict):
        return {str(k): json_ready(v, strict=strict) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v, strict=strict) for v in value]
    if isinstance(value, (bool, str)) or value is None:
        return value
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    if isinstance(value, int):
        return value
    return number if np.isfinite(number) or not strict else None


class CaseEngine:
    """Runs cases on an executor with a case store.

    Parameters
    ----------
    store : CaseStore or None
        Where finished cases are recorded (None: nothing stored, nothing reused).
    jobs : int
        Local worker processes when no ``executor`` is given; 1 runs in this process.
    executor : concurrent.futures.Executor or None
        Any executor (e.g. ``distributed.Client(...).get_executor()``); the caller
        owns it and shuts it down.
    fresh : bool
        Ignore stored cases (recompute and overwrite them).
    quiet : bool
        No progress display.  Otherwise one bar per study on stderr (count, failures,
        time left), switched off by tqdm itself when stderr is not a terminal.
    """

    def __init__(self, store: CaseStore | None, jobs: int = 1, fresh: bool = False, quiet: bool = False,
                 executor: Executor | None = None):
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        self.store, self.jobs, self.fresh, self.quiet = store, jobs, fresh, quiet
        self.executor = executor
        self.version = code_version()
        self._pool: ProcessPoolExecutor | None = None
        self._bar = None
        self._bar_study = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Close the progress bar and shut the engine's own process pool down."""
        self.end_study()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def end_study(self) -> None:
        """Close the current study's progress bar (the next ``map`` of another study opens one)."""
        if self._bar is not None:
            self._bar.close()
        self._bar, self._bar_study = None, None

    def _executor(self, n_todo: int) -> Executor | None:
        if self.executor is not None:
            return self.executor
        if self.jobs == 1 or n_todo <= 1:
            return None
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.jobs)
        return self._pool

    def map(self, study: str, fn, scenario: Scenario, cases: list[dict], desc: str = "") -> list[dict]:
        """Records of ``fn(scenario_dict, case)`` for all cases, in the order given.

        Cases are submitted in the order given (put long ones first for a balanced
        pool).  A case whose executor fails (a worker lost) is returned failed with
        the reason but not stored, so the next run retries it.
        """
        scen = scenario.to_dict()
        keys = [CaseStore.key(study, scen, c, self.version) for c in cases]
        done = {} if (self.store is None or self.fresh) else self.store.get_many(keys)
        todo = [i for i, k in enumerate(keys) if k not in done]
        results = {i: done[k] for i, k in enumerate(keys) if k in done}
        bar = self._progress(study, desc, len(cases), len(results))

        def finish(i, record, store=True):
            results[i] = record
            if store and self.store is not None:
                self.store.put(keys[i], study, record)
            bar.failures += record.get("status") != "converged"
            bar.set_postfix(failed=bar.failures, refresh=False)
            bar.update(1)

        executor = self._executor(len(todo))
        if executor is None:
            for i in todo:
                finish(i, _run_case(fn, scen, cases[i]))
        else:
            futures = {executor.submit(_run_case, fn, scen, cases[i]): i for i in todo}
            try:
                for fut in as_completed(futures):
                    try:
                        record, store = fut.result(), True
                    except Exception as exc:  # the executor, not the case, failed
                        record = {"status": "failed", "reason": f"executor: {type(exc).__name__}: {exc}"}
                        store = False
                    finish(futures[fut], record, store)
            finally:
                for fut in futures:
                    fut.cancel()
        return [results[i] for i in range(len(cases))]

    def _progress(self, study: str, desc: str, total: int, initial: int):
        """The study's bar, opened on its first ``map`` and extended by the later ones."""
        if self._bar is not None and self._bar_study == study:
            self._bar.total += total
            self._bar.update(initial)
            return self._bar
        self.end_study()
        from tqdm import tqdm

        self._bar = tqdm(total=total, initial=initial, desc=study or desc, file=sys.stderr,
                         disable=True if self.quiet else None, unit="case", dynamic_ncols=True)
        self._bar.failures = 0
        self._bar_study = study
        return self._bar
