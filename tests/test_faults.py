"""Fault injection (issue 13): every fault ends with its exit status and one line on stderr,
nothing wrong is stored, no process outlives the run, and tables equal a clean run's.

Exit statuses: 0 done, 1 not converged, 2 bad input, 3 environment or I/O, 130 interrupted.
"""

import json
import os
import resource
import signal
import socket
import sqlite3
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd
import pytest

from models.scenario import Scenario
from ocp import jit
from studies.runner import lifecycle
from studies.runner.engine import CaseEngine, CaseStore, EnvironmentFault
from studies.runner.store import read_record

ROOT = Path(__file__).resolve().parent.parent
TIMING = ("wall_time_s", "samples_per_s", "mc_wall_time_s", "build_time_s")


def _cli(*args, env=None, timeout=300, cwd=ROOT, **kw):
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-m", "studies", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, **kw)


def _one_line(run, code: int, *needles: str) -> str:
    """The run ended with ``code`` and exactly one stderr line holding every needle."""
    lines = run.stderr.strip().splitlines()
    assert run.returncode == code, run.stderr[-2000:]
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr[-2000:]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of every child waited for so far: a difference of two calls bounds
    the work of a child on a loaded machine, where its wall time does not."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _records(db: Path) -> list[dict]:
    """The stored records; none while the store's file exists but its table is not created yet."""
    with sqlite3.connect(str(db)) as con:
        try:
            return [read_record(r)[0] for (r,) in con.execute("SELECT record FROM cases")]
        except sqlite3.OperationalError:
            return []


def _table(folder: Path, name: str) -> pd.DataFrame:
    frame = pd.read_csv(folder / f"{name}.csv")
    return frame.drop(columns=[c for c in frame.columns if c.endswith(TIMING)])


# --- interruptions ------------------------------------------------------------------------
def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has installed a handler for ``sig`` (its SigCgt mask, Linux /proc)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next(line for line in status.splitlines() if line.startswith("SigCgt:")).split()[1]
    return bool(int(mask, 16) >> (sig - 1) & 1)


def _loaded(pid: int, library: str) -> bool:
    """Whether process ``pid`` has mapped a shared library whose name holds ``library``."""
    try:
        return library in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _interrupt(args, sig, delay, started=lambda pid: True):
    """Send ``sig`` ``delay`` s after ``started(pid)`` holds and the run catches ``sig`` (an event, not a
    time: a loaded machine may take seconds to start Python); the run and the seconds it took to end."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "studies", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not (_catches(proc.pid, sig) and started(proc.pid)) and proc.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(delay)
    sent = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(args, proc.returncode, out, err), time.monotonic() - sent


@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_case_optimal_interrupted_exits_130_promptly(sig):
    """Ctrl-C in the Ipopt solve (signalled once Ipopt's plugin is loaded, so never before Python installed
    its handler: the -2 of issue 28 was a test signalling during the interpreter's start, whose default
    SIGINT action kills): 130 within the grace time, no JSON."""
    run, took = _interrupt(["case", "optimal", "--intervals", "2000"], sig, 0.0,
                           lambda pid: _loaded(pid, "nlpsol_ipopt"))  # the solve: about 3.5 s unloaded
    _one_line(run, 130, "interrupted", "not finished")
    assert run.stdout == "" and took < lifecycle.GRACE_S + 12.0  # 12 s: the unwinding at load 16


def test_an_interrupted_command_exits_without_the_interpreters_finalization():
    """Issue 28: `run --jobs 2` took 10-17 s from SIGINT to its exit beside 13 spinning processes
    (benchmarks/bench_interrupt.py), all of it in the interpreter's finalization after the run had
    reported and stored everything: the console script now leaves with os._exit(130)."""
    code = ("import atexit, studies.runner.cli as c; atexit.register(lambda: print('finalized')); "
            "c.main = lambda: 130; c.cli()")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 130 and "finalized" not in run.stdout


def _swallowing_case(scenario: dict, case: dict) -> dict:
    """A case whose solver swallows Ctrl-C, as CasADi does: it returns a 'result' anyway."""
    if case["x"] == 1:
        os.kill(os.getpid(), signal.SIGINT)
        try:
            time.sleep(1.0)
        except KeyboardInterrupt:
            pass  # swallowed
    return {"status": "not_converged", "ipopt_status": "Solve_Succeeded", "x": case["x"]}


def _interrupted_status_case(scenario: dict, case: dict) -> dict:
    status = "NonIpopt_Exception_Thrown" if case["x"] == 1 else "Solve_Succeeded"
    return {"status": "not_converged", "ipopt_status": status}


@pytest.mark.parametrize("fn", [_swallowing_case, _interrupted_status_case])
def test_an_interrupted_solve_is_never_stored(tmp_path, fn):
    store = CaseStore(tmp_path / "cases.sqlite")
    previous = lifecycle.install_interrupt_handlers("interrupted")
    try:
        with pytest.raises(KeyboardInterrupt):
            CaseEngine(store, jobs=1, quiet=True).map("s", fn, Scenario(), [{"x": 0}, {"x": 1}, {"x": 2}])
    finally:
        lifecycle.restore_interrupt_handlers(previous)
    assert [r["status"] for r in _records(tmp_path / "cases.sqlite")] == ["not_converged"]  # x = 0 only


@pytest.mark.slow
def test_interrupted_run_resumes_to_the_clean_tables(tmp_path):
    """`run relay_vs_optimal --jobs 1` under Ctrl-C: 130, no interrupted record, and the resumed
    run's tables equal a clean run's."""
    args = ["run", "relay_vs_optimal", "--quick", "--quiet", "--jobs", "1"]
    assert _cli(*args, "--out", str(tmp_path / "clean")).returncode == 0
    db = tmp_path / "cut" / ".cases.sqlite"
    for delay in (0.5, 2.0, 4.0):  # after the store opened: in the middle of the cases
        run, _ = _interrupt([*args, "--out", str(tmp_path / "cut")], signal.SIGINT, delay,
                            lambda pid: db.exists())
        if run.returncode == 130:
            break
    _one_line(run, 130, "interrupted", "run again to resume")
    for record in _records(db):
        assert record.get("ipopt_status") not in lifecycle.INTERRUPT_STATUSES
    assert _cli(*args, "--out", str(tmp_path / "cut")).returncode == 0
    for name in ("relay_vs_optimal",):
        pd.testing.assert_frame_equal(_table(tmp_path / "cut" / "relay_vs_optimal", name),
                                      _table(tmp_path / "clean" / "relay_vs_optimal", name))


# --- lost workers -------------------------------------------------------------------------
def _dies_once(scenario: dict, case: dict) -> dict:
    marker = Path(case["marker"])
    if case["x"] == 1 and not marker.exists():
        marker.touch()
        os._exit(9)  # the worker is lost, as by the OOM killer
    return {"status": "converged", "value": case["x"] ** 2}


def _always_dies(scenario: dict, case: dict) -> dict:
    os._exit(9)


def test_a_lost_worker_is_retried_and_never_stored(tmp_path):
    cases = [{"x": x, "marker": str(tmp_path / "died")} for x in range(4)]
    with CaseEngine(CaseStore(tmp_path / "c.sqlite"), jobs=2, quiet=True) as engine:
        records = engine.map("s", _dies_once, Scenario(), cases)
    assert (tmp_path / "died").exists()
    assert [r["value"] for r in records] == [0, 1, 4, 9]
    assert sorted(r["value"] for r in _records(tmp_path / "c.sqlite")) == [0, 1, 4, 9]
    with pytest.raises(EnvironmentFault, match="lost their worker"):
        with CaseEngine(CaseStore(tmp_path / "d.sqlite"), jobs=2, quiet=True) as engine:
            engine.map("s", _always_dies, Scenario(), [{"x": 0}, {"x": 1}])
    assert _records(tmp_path / "d.sqlite") == []


@pytest.mark.slow
def test_dask_worker_killed_mid_run_gives_the_clean_tables(tmp_path):
    distributed = pytest.importorskip("distributed")
    cases = [{"x": x, "marker": str(tmp_path / "died")} for x in range(6)]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        engine = CaseEngine(None, quiet=True, executor=client.get_executor(pure=False))
        records = engine.map("s", _dies_once, Scenario(), cases)
    assert (tmp_path / "died").exists()
    assert records == [{"status": "converged", "value": x ** 2, "case_wall_time_s": r["case_wall_time_s"]}
                       for x, r in zip(range(6), records)]


def test_closed_scheduler_exits_3_naming_it():
    pytest.importorskip("distributed")
    run = _cli("run", "calibration", "--quick", "--out", "unused", "--scheduler", "tcp://127.0.0.1:9")
    _one_line(run, 3, "cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'", "--scheduler")


def test_silent_scheduler_exits_3_within_the_connect_timeout(tmp_path):
    """A scheduler that accepts and never answers hung the run (Client's own timeout does not bound the
    handshake).  Timed from the event of the connection (not from the start of Python, which at load 16
    takes many seconds): the run ends with 3 within DASK_TIMEOUT_S + 1 s and its exit."""
    pytest.importorskip("distributed")
    from studies.runner.executors import DASK_TIMEOUT_S

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(8)
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        proc = subprocess.Popen([sys.executable, "-m", "studies", "run", "calibration", "--quick", "--out",
                                 str(tmp_path), "--scheduler", address], cwd=ROOT, text=True,
                                env={**os.environ, "MPLBACKEND": "Agg"}, stderr=subprocess.PIPE)
        server.settimeout(300)
        conn, _ = server.accept()  # the event: Dask is imported and the client is connecting
        connected = time.monotonic()
        _, err = proc.communicate(timeout=120)
        took = time.monotonic() - connected
        conn.close()
    _one_line(subprocess.CompletedProcess([], proc.returncode, "", err), 3, address, "--scheduler")
    assert took < DASK_TIMEOUT_S + 1 + 10.0  # 10 s: the exit at load 16


def _echo(scenario, case):
    return {"status": "converged", "reason": "converged", **case}


class _StrandedExecutor:
    """A Dask-like executor whose client has closed (its scheduler lost) and whose futures never finish: the
    race that left `run --scheduler` waiting forever when every case was already sent before the loss."""

    _client = type("Client", (), {"status": "closed", "nthreads": lambda self: {"w": 1}})()

    def submit(self, *args, **kwargs):
        from concurrent.futures import Future

        return Future()


class _ClosedClientError(Exception):
    """Stands in for distributed's ClosedClientError, which is not an OSError."""


class _BrokenFuture:
    """A Dask future of a lost scheduler: done, its result a closed stream, and its cancel refused."""

    def __init__(self):
        from concurrent.futures import Future

        self.inner = Future()
        self.inner.set_exception(ConnectionResetError("Stream is closed"))

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def cancel(self):
        raise _ClosedClientError("Client is closed. Can't send cancel-keys message.")


class _LostMidGatherExecutor(_StrandedExecutor):
    """The race CI met: the scheduler died while a result was being gathered; a retry cannot submit."""

    def __init__(self):
        self.sent = 0

    def submit(self, *args, **kwargs):
        self.sent += 1
        if self.sent > 1:
            raise _ClosedClientError("Client is closed")
        return _BrokenFuture()


@pytest.mark.parametrize("executor", [_StrandedExecutor, _LostMidGatherExecutor])
def test_futures_of_a_lost_scheduler_are_an_environment_fault(executor):
    with CaseEngine(None, executor=executor(), quiet=True) as eng:
        with pytest.raises(EnvironmentFault, match="the executor was lost.*resume"):
            eng.map("echo", _echo, Scenario(), [{"i": 0}, {"i": 1}])


@pytest.mark.slow
def test_a_lost_dask_scheduler_exits_3_with_one_line_naming_it(tmp_path):
    """Issue 28: it said "cannot use ''" (check it is writable), and Dask's client logged a second line."""
    pytest.importorskip("distributed")
    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    dask = [str(Path(sys.executable).parent / "dask")]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen([*dask, "scheduler", "--port", str(port), "--no-dashboard"], **quiet)
    worker = subprocess.Popen([*dask, "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                               "--no-dashboard"], **quiet)
    try:
        # the whole sweep (151 cases, not --quick's 9): its rest cannot finish before the kill lands
        run = subprocess.Popen([sys.executable, "-m", "studies", "run", "circular_sweep",
                                "--quiet", "--out", str(tmp_path), "--scheduler", f"tcp://127.0.0.1:{port}"],
                               cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"}, stderr=subprocess.PIPE,
                               text=True)
        db = tmp_path / ".cases.sqlite"
        deadline = time.monotonic() + 300
        while run.poll() is None and time.monotonic() < deadline and not (db.exists() and _records(db)):
            time.sleep(0.1)  # the event: the first case is stored, so the cluster is at work
        scheduler.kill()
        _, err = run.communicate(timeout=120)
    finally:
        for proc in (scheduler, worker, run):  # no run left behind if it did not exit
            proc.kill()
            proc.wait()
    _one_line(subprocess.CompletedProcess([], run.returncode, "", err), 3, "the executor was lost",
              f"127.0.0.1:{port}", "--scheduler", "run again to resume")


# --- the compiled-code cache --------------------------------------------------------------
def _function(name="h13_square"):
    x = ca.SX.sym("x", 2)
    return ca.Function(name, [x], [x * x + 1.0])


def test_junk_library_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("TLO_JIT_CACHE", str(tmp_path))
    first = jit.compiled(_function())
    assert first.native
    Path(first.library).unlink()  # a new junk file (rewriting the loaded one in place would crash us)
    Path(first.library).write_bytes(b"junk")
    again = jit.compiled(_function())
    assert again.native and again.compile_time_s > 0 and float(again.function([2, 3])[1]) == 10.0
    Path(first.library).with_suffix(".sha256").unlink()  # no checksum: not trusted, rebuilt
    assert jit.compiled(_function()).compile_time_s > 0


def test_unwritable_cache_or_hanging_compiler_falls_back_with_one_warning(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("TLO_JIT_CACHE", str(tmp_path / "file" / "cache"))  # a folder under a file
    monkeypatch.setattr(jit, "_warned", set())
    with pytest.warns(RuntimeWarning, match="not writable") as seen:
        fallbacks = [jit.compiled(_function(f"h13_ro_{i}")) for i in range(3)]
    assert len(seen) == 1 and not any(c.native for c in fallbacks)
    assert float(fallbacks[0].function([2, 3])[0][0]) == 5.0  # the VM: same results
    slow = tmp_path / "bin" / "gcc"
    slow.parent.mkdir()
    slow.write_text("#!/bin/sh\nsleep 120\n")
    slow.chmod(0o755)
    monkeypatch.setenv("TLO_JIT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PATH", f"{slow.parent}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setattr(jit, "COMPILE_TIMEOUT_S", 1.0)
    start = time.monotonic()
    with pytest.warns(RuntimeWarning, match="longer than"):
        hung = jit.compiled(_function("h13_hang"))
    assert not hung.native and time.monotonic() - start < 60  # not the compiler's 120 s (60: load 16)


def test_a_hanging_compiler_is_killed_whole_and_remembered_across_processes(tmp_path, monkeypatch):
    """Issue 28: on timeout only the compiler was killed (its children orphaned), and every new process
    waited COMPILE_TIMEOUT_S again for every library.  The fake gcc starts a child and hangs; neither
    holds the compiler's pipes, so killing the compiler alone returns at once and leaves the child alive
    (with the pipes held, that mutant waited the child's 300 s and then passed)."""
    child = tmp_path / "child.pid"
    fake = tmp_path / "bin" / "gcc"
    fake.parent.mkdir()
    quiet = "</dev/null >/dev/null 2>&1"
    fake.write_text(f"#!/bin/sh\nsleep 300 {quiet} &\necho $! > {child}\nexec {quiet}\nsleep 300\n")
    fake.chmod(0o755)
    env = {"TLO_JIT_CACHE": str(tmp_path / "cache"), "PATH": f"{fake.parent}{os.pathsep}{os.environ['PATH']}"}
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setattr(jit, "COMPILE_TIMEOUT_S", 1.0)
    monkeypatch.setattr(jit, "_warned", set())
    with pytest.warns(RuntimeWarning, match="longer than 1 s"):
        assert not jit.compiled(_function("h28_hang")).native
    pid = int(child.read_text())
    deadline = time.monotonic() + 60  # an event: the child is reaped (at once, unless the machine is loaded)
    while time.monotonic() < deadline and _process_alive(pid):
        time.sleep(0.05)
    if _process_alive(pid):
        os.kill(pid, signal.SIGKILL)  # no orphan left behind by a failing run
        pytest.fail("the compiler's child outlived the timeout")
    # a new process (default timeout 300 s) does not wait: the failure is remembered next to the library
    code = ("import time, warnings, casadi as ca; from ocp import jit; x = ca.SX.sym('x', 2); "
            "f = ca.Function('h28_hang', [x], [x * x + 1.0]); t = time.monotonic(); "
            "warnings.simplefilter('always'); c = jit.compiled(f); print(c.native, time.monotonic() - t); "
            "print(c.message)")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, **env},
                         capture_output=True,
                         text=True, timeout=120)
    native, took = run.stdout.split("\n")[0].split()
    # not the 300 s timeout again (60 s: a load-16 bound on generating the C of one tiny function)
    assert native == "False" and float(took) < 60.0 and "remembered for 24 h" in run.stdout, run.stdout
    marker = next((tmp_path / "cache").glob("h28_hang_*.failed"))
    old = time.time() - jit.FAILURE_EXPIRY_S - 1
    os.utime(marker, (old, old))  # expired: tried again (and times out again, 1 s here)
    with pytest.warns(RuntimeWarning, match="longer than 1 s"):
        monkeypatch.setattr(jit, "_warned", set())
        jit.compiled(_function("h28_hang"))


def _process_alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_two_compiles_of_one_library_do_not_race(tmp_path, monkeypatch):
    monkeypatch.setenv("TLO_JIT_CACHE", str(tmp_path))
    results = []
    threads = [threading.Thread(target=lambda: results.append(jit.compiled(_function("h13_race"))))
               for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 3 and all(r.native for r in results)
    assert len(list(tmp_path.glob("*.so"))) == 1 and not [p for p in tmp_path.iterdir() if p.is_dir()]


def test_junk_cache_case_raise_converges_and_stores_nothing_wrong(tmp_path):
    cache = tmp_path / "cache"
    env = {"TLO_JIT_CACHE": str(cache)}
    args = ["case", "raise", "--thrust-to-weight", "1e-4", "--isp-s", "3000", "--altitude-km", "600"]
    clean = _cli(*args, env=env)
    assert clean.returncode == 0
    for lib in cache.glob("*.so"):
        lib.write_bytes(b"junk")
    junk = _cli(*args, env=env)
    assert junk.returncode == 0 and json.loads(junk.stdout)["status"] == "converged", junk.stderr
    (tmp_path / "file").write_text("")
    ro = _cli(*args, env={"TLO_JIT_CACHE": str(tmp_path / "file" / "cache")})
    _one_line(ro, 0, "warning", "virtual machine", "TLO_JIT_CACHE")
    strip = lambda out: {k: v for k, v in json.loads(out).items() if "time" not in k}  # noqa: E731
    assert strip(junk.stdout) == strip(clean.stdout)
    assert strip(ro.stdout).keys() == strip(clean.stdout).keys()


# --- the case store -----------------------------------------------------------------------
RUN = ("run", "calibration", "--quick", "--quiet", "--jobs", "1")


def test_corrupted_or_foreign_store_exit_3_and_fresh_moves_it_aside(tmp_path):
    db = tmp_path / ".cases.sqlite"
    db.write_text("junk, not SQLite")
    _one_line(_cli(*RUN, "--out", str(tmp_path)), 3, str(db), "--fresh")
    assert not (tmp_path / "calibration").exists()
    fresh = _cli(*RUN, "--out", str(tmp_path), "--fresh")
    _one_line(fresh, 0, "moved aside", ".cases.sqlite.corrupt-")
    assert len(list(tmp_path.glob(".cases.sqlite.corrupt-*"))) == 1
    assert (tmp_path / "calibration" / "manifest.json").exists()
    other = tmp_path / "foreign"
    other.mkdir()
    with sqlite3.connect(str(other / ".cases.sqlite")) as con:
        con.execute("CREATE TABLE cases (a, b)")
    _one_line(_cli(*RUN, "--out", str(other)), 3, "not a case store")


@pytest.mark.parametrize("junk", ["not JSON {", '{"x": 1}', "[1, 2]"])  # not JSON; JSON without a status
def test_unreadable_record_is_recomputed_and_a_locked_store_waits(tmp_path, junk):
    assert _cli(*RUN, "--out", str(tmp_path)).returncode == 0
    before = _table(tmp_path / "calibration", "calibration")
    with sqlite3.connect(str(tmp_path / ".cases.sqlite")) as con:
        con.execute("UPDATE cases SET record = ?", (junk,))
    holder = sqlite3.connect(str(tmp_path / ".cases.sqlite"), isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN EXCLUSIVE")  # another run holds the store for 2 s
    threading.Timer(2.0, lambda: holder.execute("COMMIT")).start()
    run = _cli(*RUN, "--out", str(tmp_path))
    holder.close()
    assert run.returncode == 0 and run.stderr == "", run.stderr
    pd.testing.assert_frame_equal(_table(tmp_path / "calibration", "calibration"), before)
    assert all(r["status"] for r in _records(tmp_path / ".cases.sqlite"))


@pytest.mark.parametrize("jobs", ["1", "2"])  # written here, or by the writer process
def test_full_disk_exit_3_one_line(tmp_path, jobs):
    limit = lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (50_000, 50_000))  # noqa: E731
    run = _cli(*RUN[:-1], jobs, "--out", str(tmp_path), preexec_fn=limit)
    _one_line(run, 3, "File too large", f"cannot write study 'calibration' into {tmp_path / 'calibration'}",
              "free disk space")  # issue 28: it said "cannot use ''" and to check it is writable
    assert not (tmp_path / "calibration").exists()


# --- bad input, sizes, messages -----------------------------------------------------------
@pytest.mark.parametrize("args,needle", [
    (("case", "optimal", "--intervals", "100000"), "--intervals"),
    (("case", "optimal", "--intervals", "1e9"), "--intervals"),
    (("case", "optimal", "--intervals", "1"), "--intervals must be in [2, 2000]"),
    (("case", "raise", "--thrust-to-weight", "1e-4", "--isp-s", "3000", "--altitude-km", "600",
      "--steps-per-revolution", "100000000"), "--steps-per-revolution"),
    (("run", "calibration", "--jobs", "1000"), "--jobs"),
    (("case", "raise", "--thrust-to-weight", "1e-4", "--isp-s", "1e308", "--altitude-km", "600"), "isp_s"),
    (("case", "raise", "--thrust-to-weight", "1e-300", "--isp-s", "3000", "--altitude-km", "600"),
     "thrust_to_weight"),
    (("case", "raise", "--thrust-to-weight", "1e-4", "--isp-s", "3000", "--altitude-km", "600",
      "--inclination-deg", "200"), "[0, 180) deg"),
    (("case", "deorbit", "--altitude-km", "121", "--design"), "no tether length fits"),
    (("case", "deorbit", "--altitude-km", "nan", "--length-m", "31200"), "--altitude-km"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--scenario", ""), "--scenario"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--scenario", "/"), "directory"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "Vr0_m_s=true"), "Vr0_m_s"),
    (("run", "calibration", "--out", ""), "--out"),
    (("case", "optimal", "--guess", "bogus"), "--guess"),
    # issue 28: every size bounded, every message naming its key
    (("case", "closed-loop", "--sample", "1000000000"), "--sample"),
    (("case", "closed-loop", "--seed", "-1"), "--seed"),
    (("case", "optimal", "--tmax-N", "1e6"), "'Tmax_N' = 1000000.0 is outside its valid range"),
    (("case", "deorbit", "--altitude-km", "1e300", "--length-m", "31200"), "altitude_km = 1e+300 must be"),
    (("case", "deorbit", "--altitude-km", "1e6", "--length-m", "31200"), "altitude_km = 1e+06 must be"),
    (("case", "deorbit", "--perigee-km", "400", "--apogee-km", "1e6", "--length-m", "31200"), "apogee_km"),
    (("case", "raise", "--thrust-to-weight", "1e-4", "--isp-s", "3000", "--altitude-km", "1e300"),
     "perigee_altitude must be in"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "self=1"),
     "unknown scenario key(s) self"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "interface_altitude_km=399"),
     "interface_altitude_km = 399"),
    (("case", "deorbit", "--altitude-km", "300", "--length-m", "31200", "--set", "interface_altitude_km=350"),
     "interface_altitude_km = 350"),
    # an interface above a grid's lowest orbit: refused before the first study, not when circular_sweep
    # starts (table1 and calibration were written then); a mission's own orbit before its study runs
    (("all", "--set", "interface_altitude_km=399"), "lowest base orbit the studies fly (250 km: table1"),
    (("run", "elliptic_anomaly", "--set", "interface_altitude_km=390"), "< 382 km"),
    (("run", "dispersion", "--mission", "yes2", "--set", "interface_altitude_km=300"),
     "perigee altitude 260.0"),
])
def test_bad_input_and_sizes_exit_2_one_line_in_seconds(args, needle, tmp_path):
    """Refused before any work: the child's CPU time (not its wall time, which a loaded machine inflates
    many times) stays under 30 s; `--tmax-N 1e6` used to solve for 81 s."""
    before = _children_cpu_s()
    line = _one_line(_cli(*args, cwd=tmp_path, timeout=600), 2, needle)
    assert _children_cpu_s() - before < 30 and "31000" not in line and "pi) rad" not in line
    assert not list(tmp_path.iterdir())  # nothing written, not even into the working folder


def test_a_stiffness_the_elastic_model_cannot_step_is_refused_naming_the_key_and_its_range():
    """Issue 28: a stiffness of 1e9 N (inside the key's range) did not converge on the elastic tether,
    and the reason named no key.  The elastic relay's steps follow the line's axial frequency
    (models.elastic.steps_for) up to a bound: past it the case is refused before any work, exit 2, one
    line naming the key, the most this capsule and r0 allow, and the remedy (the rigid tether)."""
    run = _cli("case", "closed-loop", "--tether", "elastic", "--set", "tether_axial_stiffness_N=1e9",
               timeout=300)
    _one_line(run, 2, "tether_axial_stiffness_N = 1e+09", "at most 2.04e+06 N", "--tether rigid")


def test_scenario_fifo_refused_before_it_is_opened(tmp_path):
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)  # opening it would block for ever
    run = _cli("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--scenario", str(fifo),
               timeout=60)
    _one_line(run, 2, "--scenario", "not a regular file")


def test_out_a_file_is_bad_input_and_unwritable_out_is_environment(tmp_path):
    (tmp_path / "file").write_text("")
    _one_line(_cli(*RUN, "--out", str(tmp_path / "file")), 2, "--out", "is a file")
    _one_line(_cli(*RUN, "--out", str(tmp_path / "file" / "sub")), 3, str(tmp_path / "file"))


@pytest.mark.parametrize("junk", ["not JSON", "[1, 2]"])
def test_a_foreign_folder_with_a_junk_manifest_is_named_and_left_out_of_the_index(tmp_path, junk):
    """Issue 28: a foreign folder's non-JSON manifest.json in --out gave exit 2, "Expecting value"."""
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "manifest.json").write_text(junk)
    _one_line(_cli(*RUN, "--out", str(tmp_path)), 0, "warning", str(tmp_path / "foreign" / "manifest.json"),
              "left out of the index")
    index = (tmp_path / "index.md").read_text()
    assert "calibration" in index and "foreign" not in index


def test_debug_shows_the_traceback(tmp_path):
    (tmp_path / "file").write_text("")
    run = _cli("--debug", *RUN, "--out", str(tmp_path / "file" / "sub"))
    assert run.returncode == 3 and "Traceback" in run.stderr


# --- leftovers, permissions, the index ----------------------------------------------------
def test_permissions_follow_the_umask_and_stale_partials_are_removed(tmp_path):
    dead = tmp_path / ".calibration.partial.999999999.x1"  # a killed run's (no such pid)
    legacy = tmp_path / ".table1.partial.abcd"
    live = tmp_path / f".table1.partial.{os.getpid()}.y2"  # a live run's: kept
    for folder in (dead, legacy, live):
        folder.mkdir(parents=True)
    run = _cli(*RUN, "--out", str(tmp_path), preexec_fn=lambda: os.umask(0o022))
    assert run.returncode == 0, run.stderr
    assert not dead.exists() and not legacy.exists() and live.exists()
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    assert mode(tmp_path / "calibration") == 0o755
    assert mode(tmp_path / "index.md") == mode(tmp_path / "calibration" / "calibration.csv") == 0o644


@pytest.mark.parametrize("umask", [0o002, 0o022, 0o077])
def test_the_case_store_mode_follows_the_umask(tmp_path, umask):
    """Issue 28: the store was 0644 under umask 002 (SQLite's own mode), so a group could not resume."""
    previous = os.umask(umask)
    try:
        store = CaseStore(tmp_path / ".cases.sqlite")
        store.put("k", "s", {"status": "converged"})
        modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
        store.close()
    finally:
        os.umask(previous)
    assert modes[".cases.sqlite"] == modes[".cases.sqlite-wal"] == 0o666 & ~umask, modes


def test_index_follows_every_written_study_even_when_the_run_is_killed(tmp_path):
    assert _cli(*RUN, "--out", str(tmp_path)).returncode == 0
    index = (tmp_path / "index.md").read_text()
    # a second run with another scenario: killed by SIGKILL after it wrote its first study
    proc = subprocess.Popen([sys.executable, "-m", "studies", "run", "calibration", "circular_sweep",
                             "--quiet", "--jobs", "1", "--set", "interface_altitude_km=110", "--out",
                             str(tmp_path)], cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"},
                            stderr=subprocess.DEVNULL)
    manifest = tmp_path / "calibration" / "manifest.json"

    def altitude():
        try:
            return json.loads(manifest.read_text())["scenario"]["interface_altitude_km"]
        except (OSError, ValueError):
            return None

    deadline = time.monotonic() + 200
    while time.monotonic() < deadline and proc.poll() is None and altitude() != 110:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.kill()
    proc.wait()
    assert altitude() == 110 and not (tmp_path / "circular_sweep").exists()
    # the index was written after the new study, not left from the earlier run
    assert (tmp_path / "index.md").read_text() != index
    assert (tmp_path / "index.md").stat().st_mtime_ns >= manifest.stat().st_mtime_ns


def test_the_api_names_a_wrong_type_or_size_and_takes_numpy_scalars():
    """Issue 28: a string gave numpy's "ufunc 'isfinite' not supported" naming nothing (or was silently
    converted, ``tmax_N="2.5"``), np.float32 was refused, and the API had no bound on ``intervals`` or
    ``steps_per_revolution``: each refusal now names the argument, with the command line's range."""
    from models.deorbit import DeorbitProblem
    from models.lowthrust import OrbitRaise
    from ocp.problems.orbit_raising import raise_orbit
    from ocp.problems.relay import solve_relay
    from ocp.problems.tether_ocp import TetherOCPOptions, check_tmax
    from studies.runner.cli import SIZE_BOUNDS

    problem = DeorbitProblem.circular(Scenario(), np.float32(400.0))
    assert Scenario(capsule_mass_kg=np.float32(15.0)).capsule_mass_kg == 15.0
    check_tmax(problem, np.float32(2.0))
    refusals = [
        (TypeError, "altitude_km must be a number", lambda: DeorbitProblem.circular(Scenario(), "400")),
        (TypeError, "length_m must be a number, got str", lambda: solve_relay(problem, "31200")),
        (TypeError, "'Tmax_N' must be a number, got str", lambda: check_tmax(problem, "2.5")),
        (ValueError, "'Tmax_N' = 1000000.0 is outside", lambda: check_tmax(problem, 1e6)),
        (ValueError, "intervals must be an integer in [2, 2000], got '20'",
         lambda: TetherOCPOptions(intervals="20")),
        (ValueError, "intervals must be an integer in [2, 2000]", lambda: TetherOCPOptions(intervals=10**6)),
        (TypeError, "thrust_to_weight must be a", lambda: OrbitRaise.from_km_deg("1e-4", 3000.0, 600.0)),
        (ValueError, "steps_per_revolution must be in [8, 512]",
         lambda: raise_orbit(OrbitRaise.from_km_deg(1e-4, 3000.0, 600.0), steps_per_revolution=10**9)),
        (TypeError, "steps_per_revolution must be an integer",
         lambda: raise_orbit(OrbitRaise.from_km_deg(1e-4, 3000.0, 600.0), steps_per_revolution="32")),
    ]
    for kind, needle, call in refusals:
        with pytest.raises(kind) as caught:
            call()
        assert needle in str(caught.value), (needle, str(caught.value))
    assert SIZE_BOUNDS["intervals"][:2] == (2, 2000) and SIZE_BOUNDS["steps_per_revolution"][:2] == (8, 512)


@pytest.mark.parametrize("orbit, key", [({"altitude_km": 6000.0}, "altitude_km"),
                                        ({"perigee_km": 6000.0, "apogee_km": 6000.0}, "perigee_km"),
                                        ({"perigee_km": 400.0, "apogee_km": 50000.0}, "apogee_km")])
def test_a_mission_orbit_takes_the_altitudes_the_model_takes(orbit, key):
    """The re-run audit of issue 28: `case optimal --altitude-km 6000` (its orbit goes through the mission)
    was refused as outside [0, 5000] km while `case deorbit --altitude-km 6000` converged; the model takes
    base orbits up to the Moon's distance (elliptic_sma's apogees reach 5700 km).  One range: the mission's
    orbit accepts what the model accepts, and refuses beyond it naming the mission key."""
    from models.deorbit import MAX_ALTITUDE_KM, DeorbitProblem
    from ocp.problems.mission import Orbit

    assert isinstance(Orbit(**orbit).problem(Scenario()), DeorbitProblem)
    bound = f"must be a number in \\[0.0, {MAX_ALTITUDE_KM}\\]"
    with pytest.raises(ValueError, match=f"'orbit.{key}' = .* {bound}"):
        Orbit(**{**orbit, key: 1.01 * MAX_ALTITUDE_KM})
    with pytest.raises(ValueError, match="must be at most"):  # the model's own refusal, the same bound
        DeorbitProblem.circular(Scenario(), 1.01 * MAX_ALTITUDE_KM)


def test_a_signal_only_sets_a_flag_and_the_runner_raises_at_its_safe_point(caplog):
    """Issue 28: SIGTERM during `all --jobs 2` raised the handler's KeyboardInterrupt inside logging's
    lock.  The handler now raises nowhere; check_interrupt (after a case, while waiting) does."""
    import logging

    previous = lifecycle.install_interrupt_handlers("interrupted")
    try:
        os.kill(os.getpid(), signal.SIGTERM)  # Python runs the handler at one of the calls below
        for _ in range(2000):
            logging.getLogger("h28").warning("library code: the handler must not raise in here")
        assert lifecycle.interrupted()
        with pytest.raises(KeyboardInterrupt):
            lifecycle.check_interrupt(None)
    finally:
        lifecycle.restore_interrupt_handlers(previous)  # before the watchdog's grace (1.5 s) ends
