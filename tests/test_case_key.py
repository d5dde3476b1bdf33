"""The case key follows the code a case runs (studies/runner/codehash.py): figure, table, report and LaTeX
edits keep every stored case; an edit of what a case computes recomputes it, and only it.

Each check works on a copy of models/, ocp/ and studies/ in a fresh interpreter, so the edits
never touch the working tree and the modules are imported as edited.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

KEYS = """
import inspect, json
from studies import STUDY_MODULES, load_all, sweep
from studies.runner.codehash import case_code_version
load_all()
found = {}
for name in (*STUDY_MODULES, "studies.sweep"):
    module = __import__(name, fromlist=["x"])
    for attr, fn in vars(module).items():
        if inspect.isfunction(fn) and fn.__module__ == name and list(inspect.signature(fn).parameters)[1:] \\
                == ["case"]:
            found[f"{name}.{attr}"] = case_code_version(fn)
print(json.dumps(found))
"""

ENGINE = """
import json, sys
from pathlib import Path
from models.scenario import Scenario
from studies.runner.engine import CaseEngine, CaseStore
from studies.toy_case import CALLS, toy_case
with CaseEngine(CaseStore(Path(sys.argv[1])), jobs=1, quiet=True) as eng:
    eng.map("toy", toy_case, Scenario(), [{"x": 1.0}, {"x": 2.0}])
print(len(CALLS))
"""

TOY = '''"""A case function of the kind the studies register, and a figure beside it."""
from studies.runner.plotting import figure
from studies.runner.registry import converged

CALLS = []
GAIN = 2.0


def _helper(x):
    return GAIN * x


def toy_case(scenario, case):
    CALLS.append(case)
    return {"status": "converged", "y": _helper(case["x"])}


def toy_figure(records):
    fig, ax = figure()
    ax.plot([r["y"] for r in records if converged(r)])
    return fig
'''


def _tree(tmp_path: Path) -> Path:
    copy = tmp_path / "tree"
    for folder in ("models", "ocp", "studies"):
        shutil.copytree(ROOT / folder, copy / folder, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "studies" / "toy_case.py").write_text(TOY)
    return copy


def _python(tree: Path, code: str, *args: str) -> str:
    run = subprocess.run([sys.executable, "-c", code, *args], cwd=tree, capture_output=True, text=True,
                         timeout=300, env={"PYTHONPATH": str(tree), "MPLBACKEND": "Agg", "PATH": "/usr/bin"})
    assert run.returncode == 0, run.stderr[-2000:]
    return run.stdout.strip().splitlines()[-1]


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"{path.name} no longer has {old!r}"
    path.write_text(text.replace(old, new, 1))


def test_a_plotting_edit_recomputes_no_case_and_a_model_edit_recomputes_every_one(tmp_path):
    tree = _tree(tmp_path)
    store = str(tmp_path / "cases.sqlite")
    first = _python(tree, ENGINE, store)
    with open(tree / "studies" / "runner" / "plotting.py", "a") as fh:  # a relabelled axis, a new helper
        fh.write("\n\ndef another_helper():\n    return 'a new look'\n")
    _edit(tree / "studies" / "toy_case.py", "ax.plot(", "ax.semilogy(")
    _edit(tree / "studies" / "runner" / "latex.py", "LONG_ROWS = ", "UNUSED = 1\nLONG_ROWS = ")
    after_plotting = _python(tree, ENGINE, store)
    _edit(tree / "studies" / "toy_case.py", "GAIN = 2.0", "GAIN = 3.0")  # what the case computes
    after_constant = _python(tree, ENGINE, store)
    with open(tree / "models" / "tether.py", "a") as fh:
        fh.write("\n# a change of the physics\n")
    after_model = _python(tree, ENGINE, store)
    assert (first, after_plotting, after_constant, after_model) == ("2", "0", "2", "2")


def test_every_study_keeps_its_cases_through_a_figure_edit_and_only_table1_loses_them_to_its_own(tmp_path):
    tree = _tree(tmp_path)
    before = json.loads(_python(tree, KEYS))
    assert {"studies.table1._table1_case", "studies.sweep.path_case"} <= set(before)
    with open(tree / "studies" / "runner" / "plotting.py", "a") as fh:
        fh.write("\n# relabelled\n")
    _edit(tree / "studies" / "table1.py", "def _table1_figure(", "def _unused():\n    return 1\n\n\n"
          "def _table1_figure(")
    _edit(tree / "studies" / "runner" / "report.py", "INLINE_ROWS = 30", "INLINE_ROWS = 31")
    assert json.loads(_python(tree, KEYS)) == before
    head = "def _read_entry(problem: DeorbitProblem, sol: RelaySolution) -> dict:"
    _edit(tree / "studies" / "table1.py", head, head + "  # edited")
    after = json.loads(_python(tree, KEYS))
    changed = sorted(k for k in before if after[k] != before[k])
    assert changed == ["studies.table1._table1_case"]


MID_RUN = """
import json
from pathlib import Path
from studies import load_all, table1
from studies.runner import codehash
load_all()
def keys():
    getattr(codehash.source_hash, "cache_clear", lambda: None)()  # the snapshot holds the code, not a memo
    return codehash.case_code_version(table1._table1_case), codehash.source_hash(("models", "ocp", "studies"))
before = keys()
with open("models/tether.py", "a") as fh:
    fh.write("# a change of the physics\\n")
study = Path("studies/table1.py")
study.write_text(study.read_text().replace("def _read_entry(", "def _edited():\\n    return 1\\n\\n\\n"
                                           "def _read_entry(", 1))
print(json.dumps([before, keys()]))
"""


def test_an_edit_during_a_run_keys_no_case_on_code_the_run_did_not_import(tmp_path):
    """The keys of one process stay those of the code it imported, whatever is edited on disk meanwhile
    (a case stored mid-run under the edited code's key would be reused by the next run, computed by the
    old code); the next process keys on the edit."""
    tree = _tree(tmp_path)
    before, after = json.loads(_python(tree, MID_RUN))
    assert after == before
    again = json.loads(_python(tree, KEYS))
    assert again["studies.table1._table1_case"] != before[0]


@pytest.mark.parametrize("jobs", ["1", "2"])  # in the main process, and in the writers (each its study)
def test_replot_computes_nothing_a_case_not_stored_is_exit_3(tmp_path, jobs):
    run = subprocess.run([sys.executable, "-m", "studies", "run", "entry_hypotheses", "--quick", "--quiet",
                          "--replot", "--jobs", jobs, "--out", str(tmp_path)], cwd=ROOT, capture_output=True,
                         text=True,
                         timeout=300, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin"})
    assert run.returncode == 3, run.stderr
    assert "--replot: a case is not in the case store" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "entry_hypotheses").exists()
