"""The command line (python -m studies): exit codes, messages, outputs, atomicity."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from models.scenario import Scenario
from studies import load_all
from studies.runner.engine import CaseEngine
from studies.runner.output import write_study
from studies.runner.registry import STUDIES, StudyContext, StudyOutput, get_study

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args, cwd=None):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "studies", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=env, timeout=600)


def test_case_deorbit_json_and_exit_zero():
    run = _cli("case", "deorbit", "--altitude-km", "400", "--length-m", "31200")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    for key in ("r_n_m", "T2_N", "theta_K_deg", "deployment_time_s", "swing_time_s", "delta_v_m_s",
                "entry_angle_deg", "entry_speed_km_s", "status"):
        assert key in out
    assert out["status"] == "converged" and abs(out["r_n_m"] - 26034) < 1.0


def test_case_deorbit_elliptic_reports_the_base_at_the_cut():
    run = _cli("case", "deorbit", "--perigee-km", "382", "--apogee-km", "400", "--true-anomaly-deg", "150",
               "--length-m", "30000")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["status"] == "converged" and 382 <= out["base_altitude_at_cut_km"] <= 400
    assert abs(out["base_flight_path_angle_at_cut_deg"]) < 0.2  # e = 0.0013: |gamma| <= e rad


def test_case_not_converged_exit_one():
    run = _cli("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "T1_N=2")
    assert run.returncode == 1
    assert json.loads(run.stdout)["status"] == "not_converged"
    assert run.stderr.startswith("not converged") and "Traceback" not in run.stderr


@pytest.mark.parametrize("args,needle", [
    (("case", "deorbit", "--altitude-km", "100", "--length-m", "31200"), "altitude_km"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "500000"), "length_m"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "bogus=1"), "bogus"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "capsule_mass_kg=-1"),
     "capsule_mass_kg"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "Tmax_N=0.01"), "Tmax_N"),
    (("case", "deorbit", "--altitude-km", "400", "--length-m", "31200", "--scenario", "/nonexistent.toml"),
     "does not exist"),
    (("case", "deorbit", "--tether", "elastic", "--set", "tether_axial_stiffness_N=1e7"),
     "tether_axial_stiffness_N"),
    (("run", "no_such_study"), "unknown study"),
    (("case", "deorbit", "--perigee-km", "382", "--length-m", "30000"), "--apogee-km"),
    (("case", "deorbit", "--perigee-km", "50", "--apogee-km", "400", "--length-m", "30000"), "perigee"),
])
def test_bad_input_exit_two_one_line(args, needle, tmp_path):
    run = _cli(*args, "--out", str(tmp_path)) if args[0] == "run" else _cli(*args)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in run.stderr
    assert not list(tmp_path.iterdir())  # nothing written


def test_list_names_every_study():
    run = _cli("list")
    assert run.returncode == 0
    load_all()
    for name in STUDIES:
        assert name in run.stdout


def test_interrupted_write_keeps_previous_results(tmp_path):
    """A failure while writing a study leaves the earlier folder intact and no partial one."""
    load_all()
    study = get_study("calibration")
    ctx = StudyContext(Scenario(), True, CaseEngine(None, quiet=True), study.name)
    output = study.run(ctx)
    write_study(tmp_path, study, output, {"study": study.name})
    before = (tmp_path / study.name / "calibration.csv").read_text()

    class Broken:
        def savefig(self, *a, **k):
            raise OSError("disk full")

    broken = StudyOutput(tables=output.tables, figures={"bad": Broken()}, cases=output.cases)
    with pytest.raises(OSError):
        write_study(tmp_path, study, broken, {"study": study.name})
    assert (tmp_path / study.name / "calibration.csv").read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == [study.name]


def test_console_script_entry_is_the_same_command():
    """``tether-studies`` (studies.runner.cli:cli) runs main and exits with its status."""
    run = subprocess.run([sys.executable, "-c", "from studies.runner.cli import cli; cli()", "list"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert run.returncode == 0 and "table1" in run.stdout
    bad = subprocess.run([sys.executable, "-c", "from studies.runner.cli import cli; cli()", "run", "nope"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert bad.returncode == 2 and "unknown study" in bad.stderr


def test_case_optimal_imports_neither_pandas_nor_matplotlib():
    """Issue 26/28: ``case optimal`` spent seconds importing every study's tables and figures.  It imports
    the module of its case only (studies.CASE_MODULES), and that one makes tables and figures lazily."""
    code = ("import sys; from studies.runner.cli import main; "
            "code = main(['case', 'optimal', '--intervals', '20']); "
            "print(code, sorted({m.split('.')[0] for m in sys.modules} & {'pandas', 'matplotlib'}))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert run.stdout.strip().splitlines()[-1] in ("0 []", "1 []"), run.stdout[-500:] + run.stderr[-500:]


def test_every_case_command_is_registered_by_the_module_case_mapping_names():
    from studies import CASE_MODULES
    from studies.runner.registry import CASE_COMMANDS

    load_all()
    assert {name: cmd.run.__module__ for name, cmd in CASE_COMMANDS.items()} == CASE_MODULES


def test_benchmark_table_takes_each_benchmarks_median_and_load_range():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_runner", ROOT / "benchmarks" / "__main__.py")
    runner = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(runner)
    assert "bench_relay" in runner.BENCHMARKS and "bench_lowthrust" in runner.BENCHMARKS
    runs = [{"name": "a", "status": 0, "cpu_s": c, "wall_s": 2 * c, "load_before": lb, "load_after": la}
            for c, lb, la in ((1.0, 3.0, 4.0), (5.0, 9.0, 2.0), (2.0, 5.0, 5.0))]
    rows = runner.table(runs + [{**runs[0], "name": "b", "status": "timeout"}]).splitlines()
    assert rows[2] == "| `a` | 3 | 0 | 2.0 | 4.0 | 2.0-9.0 |" and rows[3].startswith("| `b` | 1 | timeout |")
    # the comparison: every 'ROW |' line a benchmark printed, with its benchmark and round
    printed = "noise\nROW | spiral | 20 ms | heyoka | 50 ms | 2.5x |\nROW not a row\n"
    lines = runner.comparison([{**runs[0], "output": printed, "round": 2}]).splitlines()
    assert lines[2:] == ["| spiral | 20 ms | heyoka | 50 ms | 2.5x | `a` (2) |"]
    assert runner.comparison([{**runs[0], "output": "no rows", "round": 1}]).startswith("(no benchmark")


@pytest.mark.parametrize("path", sorted((ROOT / "benchmarks").glob("bench_*.py")), ids=lambda p: p.name)
def test_every_benchmark_says_what_it_times_on_help(path):
    """``python benchmarks/X.py --help`` prints its usage and exits 0 without running the benchmark
    (issue 27: a fresh venv gave a traceback)."""
    run = subprocess.run([sys.executable, str(path), "--help"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0 and run.stdout.startswith("usage:"), run.stderr[-500:]
