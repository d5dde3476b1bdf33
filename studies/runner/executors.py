"""The executors ``run`` hands the case engine instead of its own process pool: a Dask cluster's
(:func:`dask_executor`, ``--scheduler``) and the replot's (:class:`StoredOnly`, ``--replot``)."""

from __future__ import annotations

import logging
import threading
from concurrent.futures import Executor, Future
from contextlib import contextmanager
from pathlib import Path

from studies.runner.store import EnvironmentFault

DASK_TIMEOUT_S = 5
"""Seconds to reach a Dask scheduler before giving up (exit 3)."""


def _within(seconds: float, fn, *args, **kw):
    """``fn(*args, **kw)`` in a daemon thread (left behind if it hangs); TimeoutError after ``seconds``."""
    done = Future()

    def call():
        try:
            done.set_result(fn(*args, **kw))
        except BaseException as exc:  # handed to the caller
            done.set_exception(exc)

    threading.Thread(target=call, daemon=True, name="dask-connect").start()
    return done.result(timeout=seconds)


@contextmanager
def dask_executor(address: str):
    """A concurrent.futures executor on the Dask scheduler at ``address``."""
    try:
        from distributed import Client
    except ImportError:
        raise EnvironmentFault("--scheduler needs Dask: pip install 'tether-lowthrust-ocp[dask]'") from None
    try:  # in a daemon thread: Client's own timeout does not bound a scheduler that accepts and never answers
        client = _within(DASK_TIMEOUT_S + 1, Client, address, timeout=DASK_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise EnvironmentFault(f"cannot reach the Dask scheduler at {address!r} within {DASK_TIMEOUT_S} s "
                               f"({str(exc) or 'no answer'}); start it, or check --scheduler") from None
    for name in ("distributed", "distributed.client", "tornado", "tornado.application"):
        logging.getLogger(name).setLevel(logging.CRITICAL)  # a lost scheduler: our one line, not theirs
    with client:
        executor = client.get_executor(pure=False)
        executor.address = address  # named by the engine's message if the scheduler is lost
        try:
            yield executor
        finally:
            try:
                executor.shutdown(wait=False)
            except Exception:  # noqa: BLE001 - a client that lost its scheduler cannot cancel its futures
                pass  # (ClosedClientError), and must not hide the fault that is unwinding


class StoredOnly(Executor):
    """The executor of ``run --replot``: every case must come from the store; a case to compute
    raises :class:`studies.runner.store.EnvironmentFault` (exit 3) naming the store and the remedy."""

    def __init__(self, store: Path):
        self.store = store

    def submit(self, fn, /, *args, **kwargs):
        raise EnvironmentFault(f"--replot: a case is not in the case store {self.store} (its inputs or the "
                               "code it runs changed, or it was never run); run without --replot")
