"""The case engine: run a study's cases on an executor, store each at once.

Every finished case is recorded immediately in an SQLite case store
(:mod:`studies.runner.store`) keyed by study, scenario, case parameters and the code the case runs
(:func:`case_code_version`: models/, ocp/ and the case function with what it calls), so an
interrupted sweep resumes from what it already computed, and running a study
again reuses its cases (``fresh=True`` ignores the store).  A case that raises
is recorded as failed with its reason; it never stops the sweep.

Only a case's own outcome is stored.  An interruption (SIGINT, SIGTERM, or an
Ipopt solve that ended as interrupted: :data:`INTERRUPT_STATUSES`) raises
``KeyboardInterrupt`` and stores nothing; a lost worker is retried once on a
fresh pool and then raises :class:`EnvironmentFault`; an unreadable or locked
store raises :class:`EnvironmentFault` naming the file and the remedy.  Local
workers die with the runner, even when it is killed (``PR_SET_PDEATHSIG`` on
Linux and a watchdog on the runner's pid).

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

import os
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from typing import Callable

import numpy as np

from models.scenario import Scenario
from studies.runner.codehash import case_code_version, source_hash
from studies.runner.lifecycle import POLL_S, case_running, check_interrupt, worker_init
from studies.runner.store import CaseStore, EnvironmentFault, json_ready  # noqa: F401 (re-exported)


def code_version() -> str:
    """Hash of the whole package's sources (the manifest's ``code_version``).  A case's key has
    :func:`studies.runner.codehash.case_code_version` instead: only the code the case runs."""
    return source_hash(("models", "ocp", "studies"))


def _run_case(fn: Callable[[dict, dict], dict], scenario: dict, case: dict) -> dict:
    """Run one case; an exception becomes a failed record with its reason and the case's own keys
    (its results are absent: study code reads them through :func:`studies.runner.registry.records_table`).

    An interruption (see :func:`check_interrupt`) raises ``KeyboardInterrupt`` instead,
    so it never becomes a record.
    """
    start = time.perf_counter()
    try:
        with case_running():
            record = dict(fn(scenario, case))
    except Exception as exc:  # a failed case is data, not a crash of the sweep
        check_interrupt(None)
        record = {**case, "status": "failed", "reason": f"{type(exc).__name__}: {exc}",
                  "traceback": traceback.format_exc(limit=3)}
    check_interrupt(record)
    record.setdefault("case_wall_time_s", time.perf_counter() - start)
    return record


def _run_batch(fn: Callable[[dict, dict], dict], scenario: dict, cases: list[dict]) -> list[dict]:
    """Run several cases in one task (:func:`_run_case` each): fewer scheduler round trips."""
    return [_run_case(fn, scenario, case) for case in cases]


TASK_S = 0.5
"""Target duration of one executor task, s: cases shorter than this are batched so that a
scheduler's round trip (milliseconds for Dask) is a small part of each task."""


def batches(todo: list[int], case_time_s: float, workers: int) -> list[list[int]]:
    """``todo`` in consecutive batches of at most :data:`TASK_S` of work that shrink as the work left
    does (guided self-scheduling: each takes half of the left work's share per worker), so the
    last tasks are single cases and the workers end together."""
    largest = max(1, round(TASK_S / max(case_time_s, 1e-6)))
    out, k = [], 0
    while k < len(todo):
        size = min(largest, max(1, (len(todo) - k) // (2 * workers)))
        out.append(todo[k:k + size])
        k += size
    return out


WORKER_RSS_MB = 300
"""Resident memory of a local worker, MB, above which it is replaced between studies.  A worker keeps
each study's CasADi functions (solvers, compiled code) cached for the next study's reuse, so over
``studies all`` they pile up (0.9 GB a worker at its end); a fresh worker is forked from the runner
at once and loads what it needs again from the compiled-code cache (:mod:`ocp.jit`)."""


def rss_mb(pid: int) -> float:
    """Resident set size of process ``pid``, MB (Linux's /proc; 0 where it cannot be read)."""
    try:
        with open(f"/proc/{pid}/statm") as statm:
            return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return 0.0


def _client_lost(executor) -> bool:
    """Whether ``executor`` is a Dask client's that lost its scheduler (closing, closed or failed)."""
    return getattr(getattr(executor, "_client", None), "status", "running") in ("closing", "closed", "failed")


def _completed(futures, executor=None):
    """``as_completed``, checking for a remembered signal every :data:`POLL_S` s (a safe point), and that a
    Dask ``client`` is still there: a client that lost its scheduler closes, and the futures it had sent
    may never complete (an OSError, the executor's fault)."""
    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
        check_interrupt(None)
        if not done and _client_lost(executor):
            raise OSError(f"the Dask client is {executor._client.status}: it lost its scheduler")
        yield from done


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

    def __exit__(self, exc_type, *exc):
        self.close(abort=exc_type is not None)

    def close(self, abort: bool = False) -> None:
        """Close the progress bar and shut the engine's own process pool down.

        ``abort`` (an exception or interruption is unwinding): kill the workers at once
        instead of waiting for their cases.
        """
        self.end_study()
        self._shutdown_pool(abort)

    def _shutdown_pool(self, abort: bool) -> None:
        if self._pool is not None:
            if abort:
                for process in list(getattr(self._pool, "_processes", {}).values()):
                    process.kill()
            self._pool.shutdown(wait=not abort, cancel_futures=True)
            self._pool = None

    def end_study(self) -> None:
        """Close the current study's progress bar (the next ``map`` of another study opens one), and
        replace the local workers if one holds more than :data:`WORKER_RSS_MB`."""
        if self._bar is not None:
            self._bar.close()
        self._bar, self._bar_study = None, None
        workers = getattr(self._pool, "_processes", None) or {}
        if max((rss_mb(pid) for pid in list(workers)), default=0.0) > WORKER_RSS_MB:
            self._shutdown_pool(abort=False)  # between studies: no case is running

    def _executor(self, n_todo: int) -> Executor | None:
        if self.executor is not None:
            return self.executor
        if self.jobs == 1 or n_todo <= 1:
            return None
        workers = min(self.jobs, n_todo)  # never more processes than cases (fork starts them all)
        if self._pool is not None and self._pool._max_workers < workers:
            self._shutdown_pool(abort=False)  # grow the pool for a larger map
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=workers, initializer=worker_init,
                                             initargs=(os.getpid(),))
        return self._pool

    def map(self, study: str, fn, scenario: Scenario, cases: list[dict], desc: str = "") -> list[dict]:
        """Records of ``fn(scenario_dict, case)`` for all cases, in the order given.

        Cases are submitted in the order given (put long ones first for a balanced
        pool).  A case whose executor fails (a worker lost) is never stored: it is run
        again once on a fresh pool, then :class:`EnvironmentFault` is raised.
        """
        scen = scenario.to_dict()
        version = case_code_version(fn)
        keys = [CaseStore.key(study, scen, c, version) for c in cases]
        done = {} if (self.store is None or self.fresh) else self.store.get_many(keys)
        todo = [i for i, k in enumerate(keys) if k not in done]
        results = {i: done[k] for i, k in enumerate(keys) if k in done}
        bar = self._progress(study, desc, len(cases), len(results))

        def finish(i, record):
            results[i] = record
            if self.store is not None:
                self.store.put(keys[i], study, record)
            bar.failures += record.get("status") != "converged"
            bar.set_postfix(failed=bar.failures, refresh=False)
            bar.update(1)

        executor = self._executor(len(todo))
        if executor is None:
            for i in todo:
                finish(i, _run_case(fn, scen, cases[i]))
        else:
            for attempt in range(2):  # a lost worker is retried once on a fresh pool
                todo, why = self._submit_or_fault(executor, fn, scen, cases, todo, finish)
                if not todo:
                    break
                if self._pool is not None:  # a fresh pool (never in-process: a lost case may crash us)
                    self._shutdown_pool(abort=True)
                    executor = self._executor(max(len(todo), 2))
            else:
                raise EnvironmentFault(
                    f"{len(todo)} case(s) of {study!r} lost their worker twice ({why}); " + (
                        "check the executor's workers (a Dask cluster's: the scheduler's log)"
                        if self.executor is not None else
                        "the machine may be out of memory: run again with fewer --jobs"))
        return [results[i] for i in range(len(cases))]

    def _submit_or_fault(self, executor, fn, scen, cases, todo, finish) -> tuple[list[int], str]:
        """:meth:`_submit`; an executor handed in that breaks (a lost Dask scheduler): environment fault."""
        try:
            return self._submit(executor, fn, scen, cases, todo, finish)
        except Exception as exc:  # a closed Dask client raises its own ClosedClientError, not an OSError
            if executor is not self.executor or not (isinstance(exc, OSError) or _client_lost(executor)):
                raise
            where = f", scheduler {executor.address}" if getattr(executor, "address", "") else ""
            raise EnvironmentFault(f"the executor was lost ({type(exc).__name__}: {exc}{where}); with "
                                   "--scheduler, check the Dask scheduler is running; finished cases are "
                                   "stored, run again to resume") from None

    def _submit(self, executor, fn, scen, cases, todo, finish) -> tuple[list[int], str]:
        """Run ``todo`` on ``executor``; the indices whose executor (not case) failed, and why.

        The first case of each worker runs alone; its time sizes the batches of the rest
        (:func:`batches`), so short cases go to the executor a batch per task.
        """
        workers = self._workers(executor)
        lost, reason, times = [], "", []

        def run(groups):
            nonlocal reason
            futures = {executor.submit(_run_batch, fn, scen, [cases[i] for i in g]): g for g in groups}
            try:
                for fut in _completed(futures, executor):
                    try:
                        records = fut.result()
                    except Exception as exc:  # the executor, not the case, failed: never stored
                        lost.extend(futures[fut])
                        reason = f"{type(exc).__name__}: {exc}"
                        continue
                    for i, record in zip(futures[fut], records):
                        times.append(float(record.get("case_wall_time_s", TASK_S)))
                        finish(i, record)
            finally:
                for fut in futures:
                    try:
                        fut.cancel()
                    except Exception:  # noqa: BLE001 - a closed Dask client cannot cancel (ClosedClientError);
                        pass  # its futures are gone with it, and the fault that is unwinding must show

        run([[i] for i in todo[:workers]])
        if lost:  # the pool is broken: the rest go to a fresh one with the lost cases
            return sorted(lost + todo[workers:]), reason
        if todo[workers:]:
            run(batches(todo[workers:], float(np.median(times)) if times else TASK_S, workers))
        return sorted(lost), reason

    def _workers(self, executor) -> int:
        """Workers of ``executor``: the engine's own pool, or a Dask client's threads (else 2)."""
        if executor is self._pool and self._pool is not None:
            return self._pool._max_workers
        client = getattr(executor, "_client", None)
        try:
            return max(1, sum(client.nthreads().values()))
        except (AttributeError, TypeError, ValueError):
            return 2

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
