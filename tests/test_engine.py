"""Case engine: kill-and-resume, executor independence, failures as data; dispersion reproducibility.

The subprocess tests run the real CLI (``python -m studies run ...``).  Tables are
compared exactly, except the wall-time columns (timings are not results).
"""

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
from studies.dispersion import Dispersions, _dispersion_case, sample
from studies.engine import CaseEngine, CaseStore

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


def test_killed_sweep_resumes_with_every_case_once(tmp_path):
    reference = tmp_path / "reference"
    assert _cli("circular_sweep", "--out", str(reference)).returncode == 0
    n_cases = len(_rows(reference / ".cases.sqlite", "circular_sweep"))
    assert n_cases > 2

    killed_midway = False
    for attempt in range(3):  # the sweep lasts ~2 s; a kill that comes too late is retried
        out = tmp_path / f"killed{attempt}"
        db = out / ".cases.sqlite"
        proc = _cli("circular_sweep", "--out", str(out), wait=False)
        deadline = time.monotonic() + 120
        while proc.poll() is None and not _rows(db, "circular_sweep") and time.monotonic() < deadline:
            time.sleep(0.002)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait()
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


def test_seeded_dispersion_is_reproducible_bit_for_bit():
    scen = Scenario().to_dict()
    first, again = _dispersion_case(scen, _case()), _dispersion_case(scen, _case())
    other = _dispersion_case(scen, _case(seed=8))
    drop = {"samples_per_s", "mc_wall_time_s", "case_wall_time_s"}
    strip = lambda r: {k: v for k, v in r.items() if k not in drop}  # noqa: E731
    assert strip(first) == strip(again)
    assert first["entry_angle_mean_deg"] != other["entry_angle_mean_deg"]  # the seed matters
    assert np.array_equal(sample(50, 7, 3, Dispersions()), sample(50, 7, 3, Dispersions()))
    # the unperturbed open-loop chain flies the relay solution: same entry angle (RK4 steps identical)
    assert abs(first["chain_nominal_entry_angle_deg"] - first["nominal_entry_angle_deg"]) < 1e-9
    assert first["reached"] == 300


def test_zero_sigma_dispersion_collapses_to_the_nominal():
    case = {**_case(n=50), "sigmas": [0.0] * len(astuple(Dispersions()))}
    rec = _dispersion_case(Scenario().to_dict(), case)
    assert rec["entry_angle_std_deg"] < 1e-9
    assert rec["corridor_fraction"] == (1.0 if -1.8 <= rec["nominal_entry_angle_deg"] <= -1.3 else 0.0)
    assert all(v < 1e-9 for v in rec["effects_deg"].values())


def _sometimes_raises(scenario: dict, case: dict) -> dict:
    if case["x"] == 2:
        raise RuntimeError("deliberate failure at x = 2")
    return {"converged": True, "value": case["x"] ** 2}


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_raising_case_is_recorded_failed_and_the_sweep_continues(tmp_path, jobs):
    engine = CaseEngine(CaseStore(tmp_path / "cases.sqlite"), jobs=jobs, quiet=True)
    cases = [{"x": x} for x in range(5)]
    records = engine.map("boom", _sometimes_raises, Scenario(), cases)
    assert [r["converged"] for r in records] == [True, True, False, True, True]
    assert "RuntimeError: deliberate failure at x = 2" in records[2]["reason"]
    assert [r.get("value") for r in records] == [0, 1, None, 9, 16]
    assert len(_rows(tmp_path / "cases.sqlite", "boom")) == 5
    again = CaseEngine(CaseStore(tmp_path / "cases.sqlite"), jobs=1, quiet=True).map(
        "boom", _sometimes_raises, Scenario(), cases)
    assert [r["reason"] if not r["converged"] else r["value"] for r in again] == \
        [0, 1, records[2]["reason"], 9, 16]
