"""Writing a study's results: tables, figures, manifest, all or nothing.

A study's folder is first written in full next to its final place and then
swapped in with ``os.replace``, so a reader never sees a half-written folder
that looks complete, and an interrupted run leaves the previous results intact.
Single files (the index) are written to a temporary name and replaced likewise.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import re
import shutil
import subprocess
import tempfile
from collections import Counter
from importlib import metadata
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from models.scenario import Scenario  # noqa: E402
from studies.runner import report  # noqa: E402
from studies.runner.columns import unit_of  # noqa: E402
from studies.runner.engine import json_ready  # noqa: E402
from studies.runner.latex import latex_table  # noqa: E402
from studies.runner.plotting import bare_identifiers, min_font, save  # noqa: E402
from studies.runner.registry import STUDIES, Study, StudyOutput, get_study  # noqa: E402
from studies.runner.registry import meaning as registry_meaning  # noqa: E402
from studies.runner.timeseries import write_timeseries  # noqa: E402

DEPENDENCIES = ("casadi", "numpy", "pandas", "matplotlib", "scipy", "tqdm")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder (mode as the umask
    gives a new file, 0644 by default)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@functools.lru_cache(maxsize=None)
def versions() -> dict[str, str]:
    """Python, this package and its dependencies' versions."""
    found = {"python": platform.python_version()}
    for name in ("tether-lowthrust-ocp", *DEPENDENCIES):
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


@functools.lru_cache(maxsize=None)
def git_revision() -> str:
    """The working tree's git revision (with '+dirty' when modified), or 'unknown'; asked once per
    process (a run's manifests all give the revision the run started from)."""
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (rev + ("+dirty" if dirty else "")) if rev else "unknown"


def write_study(out_dir: Path, study: Study, output: StudyOutput, manifest: dict) -> Path:
    """Write every table and figure of one study, then swap the folder into place."""
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / study.name
    tmp = Path(tempfile.mkdtemp(prefix=f".{study.name}.partial.{os.getpid()}.", dir=out_dir))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700
        files = []
        for name, table in output.tables.items():
            table = csv_ready(explain_verdicts(table), name)
            table.to_csv(tmp / f"{name}.csv", index=False)
            (tmp / f"{name}.md").write_text(table.to_markdown(index=False, floatfmt=".6g") + "\n")
            (tmp / f"{name}.tex").write_text(latex_table(
                table, caption=caption(study, name, len(output.tables)), label=f"tab:{study.name}:{name}"))
            files += [f"{name}.csv", f"{name}.md", f"{name}.tex"]
        figures = []
        for name, fig in output.figures.items():
            if isinstance(fig, Figure):
                min_font(fig)
            axes = fig.axes if isinstance(fig, Figure) else []
            figures.append({"name": name, "caption": figure_caption(study, name, fig),
                            "axis_labels": [t for ax in axes for t in (ax.get_xlabel(), ax.get_ylabel())
                                            if t],
                            "bare_identifiers": bare_identifiers(fig) if axes else []})
            files += save(fig, tmp / name)
            plt.close(fig)
        cases, series = write_timeseries(tmp, output.cases, previous=final)
        files += [f for entry in series for f in (entry["parquet"], entry.get("csv")) if f]
        (tmp / "README.md").write_text(study_readme(study, output, manifest.get("scenario")))
        manifest = {**manifest, "files": files + ["README.md", "manifest.json"], "cases": cases,
                    "timeseries": series, "figures": figures,
                    "summary": output.summary, "verdict": output.verdict, "key_numbers": output.key_numbers}
        (tmp / "manifest.json").write_text(json.dumps(json_ready(manifest), indent=2, allow_nan=False))
        old = None
        if final.exists():
            old = out_dir / f".{study.name}.old"
            shutil.rmtree(old, ignore_errors=True)
            os.replace(final, old)
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


SOLVER_STATUS_COLUMNS = ("ipopt_status", "solver_status")
"""Columns that hold a solver's own return status, beside a row's verdict (``status``)."""
SOLVER_SUCCESS = ("Solve_Succeeded", "success")
"""The solver statuses that agree with ``status = converged``."""
VERDICT_WORDS = {
    "degenerate-unique": "Tmax is at the relay family's min-max bound, where the relay law is the only "
                         "feasible control: the solver's infeasibility is that of a feasible set of one "
                         "point, and the relay law is the answer"}
"""Why a verdict column's value overrides the solver, in words."""


def explain_verdicts(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with a ``reason`` for every row whose solver status and verdict disagree (e.g.
    ``ipopt_status = Infeasible_Problem_Detected`` beside ``status = converged``), where it has none:
    what the solver said, the verdict and which column decided it, with that column's reason."""
    solver = [c for c in SOLVER_STATUS_COLUMNS if c in table.columns]
    if "status" not in table.columns or not solver:
        return table
    said = table[solver[0]].astype(str)
    disagree = table["status"].eq("converged") != said.isin(SOLVER_SUCCESS)
    has = table["reason"].fillna("").astype(str).str.strip().ne("") if "reason" in table.columns else False
    todo = disagree & ~has
    if not todo.any():
        return table
    table = table.copy()
    if "reason" not in table.columns:
        table["reason"] = ""
    for i in table.index[todo]:
        deciders = [f"{c} = {table.at[i, c]}" for c in ("ocp_status", "certificate") if c in table.columns]
        words = [VERDICT_WORDS[table.at[i, c]] for c in ("ocp_status", "certificate")
                 if c in table.columns and table.at[i, c] in VERDICT_WORDS]
        table.at[i, "reason"] = (f"{solver[0]} {said[i]} but the verdict is {table.at[i, 'status']}"
                                 + (f" by {', '.join(deciders)}" if deciders else "")
                                 + (f": {'; '.join(words)}" if words else ""))
    return table


def figure_caption(study: Study, name: str, fig) -> str:
    """A figure's caption, a sentence: the one the study gave (:func:`studies.runner.plotting.caption`), else
    the study's title and the figure's name in words."""
    given = fig.get_label() if isinstance(fig, Figure) else ""
    if given and not given.startswith("_"):
        return given if given.endswith(".") else given + "."
    title = re.sub(r"^Table \d+: ", "", study.title)
    return f"{title[:1].upper()}{title[1:]}: {name.replace('_', ' ')}."


def caption(study: Study, table: str, n_tables: int = 1) -> str:
    """A table's caption, written once: the study's title (without a leading "Table N:", which LaTeX
    writes itself), the table's name when the study has several, and the source."""
    title = re.sub(r"^Table \d+: ", "", study.title)
    title = title[:1].upper() + title[1:]
    which = f" ({table.replace('_', ' ')})" if n_tables > 1 else ""
    return f"{title}{which}. After {study.reproduces}."


def csv_ready(table: pd.DataFrame, name: str) -> pd.DataFrame:
    """``table`` with list cells written as JSON arrays; a dict or set cell is refused (ValueError)."""
    table = table.copy()
    for col in [c for c in table.columns if table[c].dtype == object]:
        kinds = {type(v) for v in table[col] if not isinstance(v, (str, bool, int, float, type(None)))}
        if kinds & {dict, set, frozenset}:
            raise ValueError(f"table {name}, column {col}: dict or set cells; give them columns or rows")
        if kinds:
            table[col] = [json.dumps(json_ready(list(v))) if isinstance(v, (list, tuple, np.ndarray)) else v
                          for v in table[col]]
    return table


def scenario_line(scenario: dict | None) -> str:
    """'Scenario: default.' or the keys that differ from :class:`Scenario`'s defaults."""
    if scenario is None:
        return "Scenario: not recorded."
    default = Scenario().to_dict()
    changed = [f"{k} = {v:g} (default {default[k]:g})" for k, v in scenario.items() if default.get(k) != v]
    return "Scenario: " + ("default (no key overridden)." if not changed else
                           "default except " + ", ".join(changed) + ".")


def glossary(tables: dict[str, pd.DataFrame], study_name: str | None = None) -> list[str]:
    """The README's column glossary (Markdown), from the column declarations (and the study's own
    meanings, :func:`studies.runner.registry.declare_study_meanings`)."""
    lines = ["## Columns", "", "| column | unit | meaning | tables |", "|---|---|---|---|"]
    seen: dict[str, list[str]] = {}
    for name, table in tables.items():
        for col in table.columns:
            seen.setdefault(col, []).append(name)
    for col, where in seen.items():
        meaning = registry_meaning(col, study_name).replace("|", "/")
        lines.append(f"| `{col}` | {unit_of(col) or '-'} | {meaning} | {', '.join(where)} |")
    return lines + [""]


def study_readme(study: Study, output: StudyOutput, scenario: dict | None) -> str:
    """A study folder's README: title, source, scenario overrides, verdict, summary, column glossary."""
    lines = [f"# {study.name}: {study.title}", "", f"Reproduces: {study.reproduces}", "",
             scenario_line(scenario), ""]
    if output.verdict:
        lines += [f"Verdict: {output.verdict}", ""]
    if output.summary:
        lines += [output.summary, ""]
    if any(isinstance(c, dict) and "timeseries" in c for c in output.cases):
        lines += ["Time histories: `timeseries/case_NNN*.parquet` (and `.csv` when small), one per solved "
                  "case (or per part of it), named in `manifest.json` under `timeseries` with their columns' "
                  "units; columns `t_s` and the case's states, controls and costates (a relay or optimal "
                  "solution's: see `ocp.problems.results`; others: the study's module documentation).", ""]
    if output.tables:
        lines += glossary(output.tables, study.name)
    return "\n".join(lines)


def remove_stale(out_dir: Path) -> list[Path]:
    """Remove the ``.NAME.partial.PID.*`` folders of runs that are no longer alive (killed ones)."""
    removed = []
    for folder in out_dir.glob(".*.partial.*") if out_dir.is_dir() else ():
        pid = folder.name.split(".partial.", 1)[1].split(".", 1)[0]
        if folder.is_dir() and not (pid.isdigit() and _alive(int(pid))):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return pid != 0


def case_counts(cases: list[dict]) -> str:
    """'N cases (k not converged[, j refused][, f failed])' from the records' ``status``.

    Refused records are inputs outside the model's domain, kept as rows that say so;
    failed ones raised or have no status.  Neither is a solver's non-convergence.
    """
    counts = Counter(c.get("status", "failed") for c in cases)
    extra = "".join(f", {counts[s]} {s}" for s in ("refused", "failed") if counts[s])
    return f"{len(cases)} cases ({counts['not_converged']} not converged{extra})"


def write_study_and_index(out_dir: Path, name: str, output: StudyOutput, manifest: dict,
                          index: bool = True) -> Path:
    """:func:`write_study` for the registered study ``name``, then (``index``) the index; the folder."""
    folder = write_study(out_dir, get_study(name), output, manifest)
    if index:
        write_index(out_dir)  # after every study: the index never lags behind the folders
    return folder


def write_index(out_dir: Path) -> Path:
    """``index.md`` and the self-contained ``index.html`` over every study folder
    (:mod:`studies.runner.report`)."""
    secs = report.sections(out_dir, list(STUDIES))
    atomic_write_text(out_dir / "index.html", report.html(secs, case_counts))
    path = out_dir / "index.md"
    atomic_write_text(path, report.markdown(secs, case_counts))
    return path
