"""How fast a run honours Ctrl-C on a loaded machine: SIGINT to exit, s, beside busy processes.

Issue 28's target: an interrupt is honoured within 3 s at load 15.  The load is made here, not waited
for: ``--busy`` processes spin in pure Python (runnable all the time, like the load average's jobs),
so with the run's own processes the machine has about ``--busy`` + 3 runnable jobs.  Each trial starts
one command, waits for an event (the Ipopt plugin mapped for ``case optimal``; the first case stored for
``run``), sends SIGINT and times the exit; the exit status must be 130.  No peer: the ratio is against
the target.  ``python benchmarks/bench_interrupt.py [--busy 13] [--trials 5]``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 3.0
"""Issue 28: an interrupt is honoured within this at load 15, s."""


def _mapped(pid: int, library: str) -> bool:
    try:
        return library in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _stored(store: Path) -> bool:
    try:
        with sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=0.1) as con:
            return con.execute("SELECT count(*) FROM cases").fetchone()[0] > 0
    except sqlite3.Error:
        return False


def trial(kind: str) -> tuple[float, int]:
    """One run of ``kind`` ('case' or 'run') interrupted once started: (seconds to exit, exit status)."""
    with tempfile.TemporaryDirectory() as tmp:
        if kind == "case":
            args = ["case", "optimal", "--intervals", "2000"]
            started = lambda pid: _mapped(pid, "nlpsol_ipopt")  # noqa: E731
        else:
            args = ["run", "relay_vs_optimal", "--fresh", "--jobs", "2", "--quiet", "--out", tmp]
            started = lambda pid: _stored(Path(tmp) / ".cases.sqlite")  # noqa: E731
        proc = subprocess.Popen([sys.executable, "-m", "studies", *args], cwd=ROOT,
                                env={**os.environ, "MPLBACKEND": "Agg"},
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 600
        while proc.poll() is None and not started(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.02)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        status = proc.wait(timeout=120)
        return time.monotonic() - sent, status


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--busy", type=int, default=13, help="spinning processes beside the run (13)")
    parser.add_argument("--trials", type=int, default=5, help="trials of each command (5)")
    args = parser.parse_args()
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        time.sleep(2.0)
        for kind in ("case", "run"):
            results = [trial(kind) for _ in range(args.trials)]
            times = [t for t, _ in results]
            statuses = sorted({s for _, s in results})
            print(f"{kind}: SIGINT to exit {min(times):.2f}-{max(times):.2f} s (median "
                  f"{statistics.median(times):.2f}, n = {len(times)}), exit {statuses}, with {args.busy} "
                  f"spinning processes, load {os.getloadavg()[0]:.1f}; target {TARGET_S:g} s: "
                  f"{'met' if max(times) <= TARGET_S and statuses == [130] else 'NOT met'}")
    finally:
        for p in spinners:
            p.kill()
            p.wait()


if __name__ == "__main__":
    main()
