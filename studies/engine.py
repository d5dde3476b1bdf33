"""The case engine: run a study's cases locally or in processes, store each at once.

Every finished case is recorded immediately in an SQLite case store (standard
library) keyed by study, scenario, case parameters and code version, so an
interrupted sweep resumes from what it already computed, and running a study
again reuses its cases (``fresh=True`` ignores the store).  A case that raises
is recorded as failed with its reason; it never stops the sweep.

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
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable

from models.scenario import Scenario


def code_version() -> str:
    """Hash of the package's physics and method sources: a change invalidates stored cases."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for folder in ("models", "ocp"):
        for path in sorted((root / folder).glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _run_case(fn: Callable[[dict, dict], dict], scenario: dict, case: dict) -> dict:
    """Run one case; an exception becomes a failed record with its reason."""
    start = time.perf_counter()
    try:
        record = dict(fn(scenario, case))
    except Exception as exc:  # a failed case is data, not a crash of the sweep
        record = {"converged": False, "reason": f"{type(exc).__name__}: {exc}",
                  "traceback": traceback.format_exc(limit=3)}
    record.setdefault("case_wall_time_s", time.perf_counter() - start)
    return record


class CaseStore:
    """SQLite table of finished cases: key -> JSON record."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path), timeout=60)
        self._db.execute("PRAGMA journal_mode=WAL")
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
                         (key, study, json.dumps(record, default=_json_default)))
        self._db.commit()


def _json_default(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)


class CaseEngine:
    """Runs cases with ``jobs`` local processes (1: in this process) and a case store."""

    def __init__(self, store: CaseStore | None, jobs: int = 1, fresh: bool = False, quiet: bool = False):
        self.store, self.jobs, self.fresh, self.quiet = store, max(1, jobs), fresh, quiet
        self.version = code_version()

    def map(self, study: str, fn, scenario: Scenario, cases: list[dict], desc: str = "") -> list[dict]:
        """Records of ``fn(scenario_dict, case)`` for all cases, in the order given."""
        scen = scenario.to_dict()
        keys = [CaseStore.key(study, scen, c, self.version) for c in cases]
        done = {} if (self.store is None or self.fresh) else self.store.get_many(keys)
        todo = [i for i, k in enumerate(keys) if k not in done]
        results = {i: done[k] for i, k in enumerate(keys) if k in done}
        progress = _progress(len(cases), len(results), desc, self.quiet)

        def finish(i, record):
            results[i] = record
            if self.store is not None:
                self.store.put(keys[i], study, record)
            progress.update(1)
            if not record.get("converged", False):
                progress.failures += 1
                progress.set_postfix(failed=progress.failures)

        if self.jobs == 1 or len(todo) <= 1:
            for i in todo:
                finish(i, _run_case(fn, scen, cases[i]))
        else:
            with ProcessPoolExecutor(max_workers=self.jobs) as pool:
                futures = {pool.submit(_run_case, fn, scen, cases[i]): i for i in todo}
                for fut in as_completed(futures):
                    finish(futures[fut], fut.result())
        progress.close()
        return [results[i] for i in range(len(cases))]


def _progress(total: int, initial: int, desc: str, quiet: bool):
    from tqdm import tqdm

    bar = tqdm(total=total, initial=initial, desc=desc, file=sys.stderr, disable=quiet,
               unit="case", leave=False)
    bar.failures = 0
    return bar
