"""The runner's life cycle: interruptions (SIGINT, SIGTERM, interrupted Ipopt solves) and
workers that die with the runner.

Only the runner handles Ctrl-C: pool workers ignore SIGINT and are killed by it;
a worker also dies when the runner dies by any means (``PR_SET_PDEATHSIG`` on
Linux, and a watchdog thread on the runner's pid everywhere).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

INTERRUPT_STATUSES = ("NonIpopt_Exception_Thrown", "User_Requested_Stop")
"""Ipopt return statuses of a solve stopped from outside (CasADi turns a Ctrl-C into the first)."""

GRACE_S = 3.0
"""Seconds an interrupted run has to unwind before it exits 130 at once (a C call may not return)."""

_signal_state = {"signal": 0, "reported": False}


def interrupted() -> bool:
    """Whether SIGINT or SIGTERM arrived since :func:`install_interrupt_handlers`."""
    return bool(_signal_state["signal"])


def install_interrupt_handlers(message: str) -> None:
    """SIGINT and SIGTERM: remember the signal and raise ``KeyboardInterrupt``.

    CasADi may swallow the exception inside a solve (the solve then ends with a status
    of :data:`INTERRUPT_STATUSES`), so the engine checks :func:`interrupted` after every
    case.  If the run has not unwound ``GRACE_S`` s later, ``message`` is printed
    (unless :func:`report_interrupt` did) and the process exits 130 at once: everything
    stored so far is committed, and workers die with the runner.
    """
    def handler(signum, frame):
        if not _signal_state["signal"]:
            timer = threading.Timer(GRACE_S, _exit_interrupted, (message,))
            timer.daemon = True
            timer.start()
        _signal_state["signal"] = signum
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


def report_interrupt(message: str) -> None:
    """Print the one interruption line (once per process)."""
    if not _signal_state["reported"]:
        _signal_state["reported"] = True
        print(message, file=sys.stderr, flush=True)


def _exit_interrupted(message: str) -> None:
    report_interrupt(message)
    os._exit(130)


def check_interrupt(record: dict | None) -> None:
    """Raise ``KeyboardInterrupt`` if a signal came or the record is an interrupted solve."""
    if interrupted():
        raise KeyboardInterrupt
    for value in (record or {}).values():
        if isinstance(value, str) and any(s in value for s in INTERRUPT_STATUSES):
            raise KeyboardInterrupt


def worker_init(runner_pid: int) -> None:
    """Pool worker: the runner alone handles Ctrl-C; die when the runner dies (even by SIGKILL)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass  # the watchdog below still ends the worker

    def watchdog():
        while os.getppid() == runner_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watchdog, daemon=True, name="runner-watchdog").start()
