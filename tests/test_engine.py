"""Case engine: kill-and-resume, executor independence (jobs, Dask), failures as data,
progress; dispersion reproducibility.

The subprocess tests run the real CLI (``python -m studies run ...``).  Tables are
compared exactly, except the wall-time columns (timings are not results).
"""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import astuple
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from models.scenario import Scenario
from studies import circular, dispersion, load_all
from studies.dispersion import Dispersions, _dispersion_case, case_statistics, chunk_cases, sample
from studies.runner import engine as engine_module
from studies.runner.engine import CaseEngine, CaseStore
from studies.runner.registry import STUDIES, StudyContext

ROOT = Path(__file__).resolve().parent.parent
TIMING = ("wall_time_s", "samples_per_s", "mc_wall_time_s")


def _cli(*args, wait=True):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "studies", "run", *args, "--quiet"]
    if wait:
        return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _rows(db: Path, study: str) -> list[str]:
    if not db.exists():
        return []
    try:
        with sqlite3.connect(str(db), timeout=1) as con:
            return [k for (k,) in con.execute("SELECT key FROM cases WHERE study = ?", (study,))]
    except sqlite3.OperationalError:  # table not created yet
        return []


def _table(folder: Path, name: str) -> pd.DataFrame:
    frame = pd.read_csv(folder / f"{name}.csv")
    return frame.drop(columns=[c for c in frame.columns if c.endswith(TIMING)])


def _children(pid: int) -> set[int]:
    """Pids whose parent is ``pid`` (Linux /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(stat.parent.name))
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def test_killed_sweep_resumes_with_every_case_once(tmp_path):
    reference = tmp_path / "reference"
    assert _cli("circular_sweep", "--out", str(reference)).returncode == 0
    n_cases = len(_rows(reference / ".cases.sqlite", "circular_sweep"))
    assert n_cases > 2

    killed_midway = False
    for attempt in range(3):  # the sweep lasts ~2 s; a kill that comes too late is retried
        out = tmp_path / f"killed{attempt}"
        db = out / ".cases.sqlite"
        proc = _cli("circular_sweep", "--jobs", "2", "--out", str(out), wait=False)
        deadline = time.monotonic() + 120
        workers = set()
        while proc.poll() is None and not _rows(db, "circular_sweep") and time.monotonic() < deadline:
            workers |= _children(proc.pid)
            time.sleep(0.002)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5  # the workers die with the runner, even when it is killed
        while _alive(workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert workers and not _alive(workers), f"workers {_alive(workers)} outlived the runner"
        stored = len(_rows(db, "circular_sweep"))
        if proc.returncode == -signal.SIGKILL and 1 <= stored < n_cases:
            killed_midway = True
            break
    assert killed_midway, "could not kill the sweep between its first and last case"
    assert not (out / "circular_sweep" / "manifest.json").exists()

    assert _cli("circular_sweep", "--out", str(out)).returncode == 0
    keys = _rows(db, "circular_sweep")
    assert len(keys) == len(set(keys)) == n_cases
    for name in ("sweep", "k_families_400km"):
        pd.testing.assert_frame_equal(_table(out / "circular_sweep", name),
                                      _table(reference / "circular_sweep", name), check_exact=True)


def test_tables_do_not_depend_on_the_number_of_jobs(tmp_path):
    for jobs in (1, 2):
        run = _cli("dispersion", "circular_sweep", "--quick", "--fresh", "--jobs", str(jobs),
                   "--out", str(tmp_path / f"jobs{jobs}"))
        assert run.returncode == 0, run.stderr
    for study, name in (("dispersion", "dispersion_stats"), ("dispersion", "dispersion_sensitivity"),
                        ("circular_sweep", "sweep")):
        pd.testing.assert_frame_equal(_table(tmp_path / "jobs1" / study, name),
                                      _table(tmp_path / "jobs2" / study, name), check_exact=True)


def _case(seed=7, n=300):
    return {"altitude_km": 400.0, "length_m": 31200.0, "samples": n, "seed": seed, "case_index": 3,
            "sigmas": list(astuple(Dispersions()))}


def _stats(case):
    return case_statistics([_dispersion_case(Scenario().to_dict(), c) for c in chunk_cases(case, 120)])


def test_seeded_dispersion_is_reproducible_bit_for_bit():
    scen = Scenario().to_dict()
    first, again = _stats(_case()), _stats(_case())
    other = _stats(_case(seed=8))
    whole = case_statistics([_dispersion_case(scen, _case())])  # one chunk: same samples, same numbers
    drop = {"samples_per_s", "mc_wall_time_s", "case_wall_time_s"}
    strip = lambda r: {k: v for k, v in r.items() if k not in drop}  # noqa: E731
    assert strip(first) == strip(again) == strip(whole)
    assert first["entry_angle_mean_deg"] != other["entry_angle_mean_deg"]  # the seed matters
    assert np.array_equal(sample(50, 7, 3, Dispersions()), sample(50, 7, 3, Dispersions()))
    # the unperturbed open-loop chain flies the relay solution: same entry angle (RK4 steps identical)
    assert abs(first["chain_nominal_entry_angle_deg"] - first["nominal_entry_angle_deg"]) < 1e-9
    assert first["reached"] == 300


def test_zero_sigma_dispersion_collapses_to_the_nominal():
    case = {**_case(n=50), "sigmas": [0.0] * len(astuple(Dispersions()))}
    rec = case_statistics([_dispersion_case(Scenario().to_dict(), case)])
    assert rec["entry_angle_std_deg"] < 1e-9
    assert rec["corridor_fraction"] == (1.0 if -1.8 <= rec["nominal_entry_angle_deg"] <= -1.3 else 0.0)
    assert all(v < 1e-9 for v in rec["effects_deg"].values())


def _sometimes_raises(scenario: dict, case: dict) -> dict:
    if case["x"] == 2:
        raise RuntimeError("deliberate failure at x = 2")
    return {"status": "converged", "value": case["x"] ** 2}


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_raising_case_is_recorded_failed_and_the_sweep_continues(tmp_path, jobs):
    engine = CaseEngine(CaseStore(tmp_path / "cases.sqlite"), jobs=jobs, quiet=True)
    cases = [{"x": x} for x in range(5)]
    records = engine.map("boom", _sometimes_raises, Scenario(), cases)
    assert [r["status"] for r in records] == ["converged", "converged", "failed", "converged", "converged"]
    assert "RuntimeError: deliberate failure at x = 2" in records[2]["reason"]
    assert [r.get("value") for r in records] == [0, 1, None, 9, 16]
    assert len(_rows(tmp_path / "cases.sqlite", "boom")) == 5
    again = CaseEngine(CaseStore(tmp_path / "cases.sqlite"), jobs=1, quiet=True).map(
        "boom", _sometimes_raises, Scenario(), cases)
    assert [r["reason"] if r["status"] != "converged" else r["value"] for r in again] == \
        [0, 1, records[2]["reason"], 9, 16]


class _EveryCaseRaises:
    """An engine whose every case raised: the records are the engine's own failed records."""

    def map(self, study, fn, scenario, cases, desc=""):
        def boom(scenario, case):
            raise RuntimeError(f"injected failure of {study}")
        return [engine_module._run_case(boom, scenario.to_dict(), case) for case in cases]


CASE_KEY_PREFIXES = ("altitude_km", "L_", "start_", "iterations", "theta_max_fit7", "entry_angle_paper",
                     "entry_speed_paper", "r_n_paper", "T2_paper", "length_m", "path", "family_value",
                     "thrust_to_weight", "isp_s", "e0", "inclination_deg", "steps_per_revolution", "attempts",
                     "n_points", "n_failed", "true_anomaly", "eccentricity", "semi_major", "a_km", "perigee",
                     "apogee", "case_wall_time_s", "nu0_deg", "sma_altitude_km", "printed_",
                     "release_angle_deg", "release_speed_km_s", "tmax_", "intervals", "n_beads",
                     "axial_stiffness_N")
"""Columns that name a case, count its points or come from a printed formula alone (analytic_chain's
printed and release readings, with fit (7)): not results of a case, so a failed case keeps them."""


@pytest.mark.parametrize("name", ["table1", "calibration", "entry_hypotheses", "circular_sweep", "fits",
                                  "analytic_chain", "elliptic_sma", "elliptic_anomaly", "elastic_effect",
                                  "lowthrust_estimates", "lowthrust_accuracy", "relay_vs_optimal",
                                  "mesh_convergence", "tension_capacity", "dispersion", "landing",
                                  "fidelity", "yes2", "closed_loop"])
def test_a_study_whose_cases_all_failed_reports_them_failed(name):
    """Issue 28: study code read result keys from failed records (KeyError 'angles_deg', AttributeError
    'r_n_m', KeyError on the calibration columns).  Every table row of a failed case says failed, its
    numbers are NaN, and the case records keep the case's own keys."""
    load_all()
    out = STUDIES[name].run(StudyContext(Scenario(), False, _EveryCaseRaises(), name))
    assert out.cases and all(r["status"] == "failed" and "injected failure" in r["reason"] for r in out.cases)
    for table_name, table in out.tables.items():
        if "status" in table:
            assert table.status.eq("failed").all(), table_name
            numbers = table.drop(columns=[c for c in table if table[c].dtype == object or c.startswith(
                CASE_KEY_PREFIXES)])
            assert numbers.select_dtypes("number").isna().all().all(), (table_name, numbers.iloc[0])
    assert out.figures


def test_histogram_keeps_outliers_and_marks_failures():
    # a sample far outside the histogram's range lands in an edge bin (counted), a no-entry
    # sample (NaN) is counted apart; a failed case is a marker with a legend entry
    head = _dispersion_case(Scenario().to_dict(), _case(n=20))
    head["entry_angle_deg"] = [-5.0, float("nan")] + head["entry_angle_deg"][2:]
    st = case_statistics([head])
    assert sum(st["histogram"]) == 19 and st["histogram"][0] >= 1
    assert st["outside_histogram"] == 1 and st["no_entry"] == 1 and st["reached"] == 19
    cases = [{"altitude_km": 400.0, **st}, {"altitude_km": 300.0, "nominal_entry_angle_deg": -1.518}]
    fig = dispersion.histogram_figure(cases, [st, {"nominal_entry_angle_deg": -1.518}], 20)
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert "400 km, 1 no entry" in labels and "case failed: 300 km" in labels, labels
    assert "1 samples beyond" in ax.get_title()


def test_one_progress_bar_per_study(capsys):
    class Bars(CaseEngine):
        opened = 0

        def _progress(self, *args):
            bar = super()._progress(*args)
            if bar is not getattr(self, "_last", None):
                Bars.opened, self._last = Bars.opened + 1, bar
            return bar

    engine = Bars(None, quiet=False)
    for _ in range(3):  # three maps of one study: one bar, its total extended
        engine.map("one", _sometimes_raises, Scenario(), [{"x": 1}, {"x": 2}])
    assert Bars.opened == 1 and engine._bar.total == 6 and engine._bar.failures == 3
    engine.map("two", _sometimes_raises, Scenario(), [{"x": 1}])
    engine.close()
    assert Bars.opened == 2
    assert capsys.readouterr().err.count("\r") == 0  # not a terminal: tqdm switched itself off


def _strip(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in frame.columns if c.endswith(TIMING)]).reset_index(drop=True)


def _study_tables(engine) -> dict:
    tables = {}
    for name, run in (("circular_sweep", circular.circular_sweep), ("dispersion", dispersion.dispersion)):
        out = run(StudyContext(Scenario(), True, engine, name))
        tables.update({f"{name}/{t}": _strip(frame) for t, frame in out.tables.items()})
    return tables


def test_dask_local_cluster_gives_the_local_tables(tmp_path):
    """In process (Python API) and through the CLI's --scheduler: the local tables exactly."""
    distributed = pytest.importorskip("distributed")
    with CaseEngine(None, jobs=2, quiet=True) as local:
        reference = _study_tables(local)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        executor = client.get_executor(pure=False)
        tables = _study_tables(CaseEngine(None, quiet=True, executor=executor))
        n_workers = len(client.scheduler_info()["workers"])
        run = subprocess.run([sys.executable, "-m", "studies", "run", "dispersion", "--quick", "--quiet",
                              "--scheduler", cluster.scheduler_address, "--out", str(tmp_path)],
                             capture_output=True, text=True, timeout=300,
                             env={**os.environ, "MPLBACKEND": "Agg"})
    assert run.returncode == 0, run.stderr[-2000:]
    manifest = json.loads((tmp_path / "dispersion" / "manifest.json").read_text())
    assert manifest["scheduler"] == cluster.scheduler_address
    for name in ("dispersion_stats", "dispersion_sensitivity"):
        via_cli = _strip(pd.read_csv(tmp_path / "dispersion" / f"{name}.csv"))
        expected = reference[f"dispersion/{name}"]
        pd.testing.assert_frame_equal(via_cli, expected, check_dtype=False, rtol=1e-12, obj=name)
    assert n_workers == 2
    assert tables.keys() == reference.keys()
    for name, frame in tables.items():
        pd.testing.assert_frame_equal(frame, reference[name], check_exact=True, obj=name)


def test_batches_are_sized_from_the_case_time_and_keep_every_worker_busy():
    """Short cases go a batch of about TASK_S per task, long ones alone, never fewer than
    four tasks per worker, every index once and in order."""
    from studies.runner.engine import TASK_S, batches

    todo = list(range(1000))
    short = batches(todo, TASK_S / 10, workers=2)
    sizes = [len(b) for b in short]
    assert [i for b in short for i in b] == todo
    assert max(sizes) == 10 and sizes.count(10) > 80  # about TASK_S per task while much is left
    assert sizes == sorted(sizes, reverse=True) and sizes[-4:] == [1] * 4  # the tail is single cases
    assert len(batches(todo, 10 * TASK_S, workers=2)) == 1000
    few = batches(list(range(16)), TASK_S / 100, workers=2)
    assert len(few) >= 8 and [i for b in few for i in b] == list(range(16))


def _worker_pid(scenario: dict, case: dict) -> dict:
    return {"status": "converged", "pid": os.getpid(), "value": case["x"] ** 2}


@pytest.mark.parametrize("limit_mb,replaced", [(0.0, True), (1e6, False)])
def test_a_worker_above_the_memory_limit_is_replaced_between_studies(monkeypatch, limit_mb, replaced):
    """Issue 28: workers kept every study's cached functions (0.9 GB each by the end of ``all``).  Between
    studies a worker above WORKER_RSS_MB is replaced by a fresh one; below it the pool is kept."""
    monkeypatch.setattr(engine_module, "WORKER_RSS_MB", limit_mb)
    assert engine_module.rss_mb(os.getpid()) > 10 and engine_module.rss_mb(2**31) == 0.0  # no such pid
    with CaseEngine(None, jobs=2, quiet=True) as engine:
        cases = [{"x": x} for x in range(4)]
        first = engine.map("one", _worker_pid, Scenario(), cases)
        old = set(engine._pool._processes)
        engine.end_study()
        assert (engine._pool is None) == replaced
        second = engine.map("two", _worker_pid, Scenario(), cases)
    assert [r["value"] for r in second] == [r["value"] for r in first] == [0, 1, 4, 9]
    assert {r["pid"] for r in first} <= old
    assert not ({r["pid"] for r in second} & old) if replaced else {r["pid"] for r in second} <= old
