"""Study and case-command registries: what ``python -m studies`` can run.

A study is a function ``run(ctx: StudyContext) -> StudyOutput`` registered with
:func:`study`; it declares its grid, calls library functions and returns tables
and figures.  It does not write files: the runner does (:mod:`studies.runner.output`).
A case command is a single-case CLI verb (``python -m studies case NAME``)
registered with :func:`case_command`; it returns one JSON-ready dict with a
``status`` key.

Every case record, table row and figure marker carries one ``status`` (:data:`STATUSES`):
``converged``; ``not_converged`` (the solver or a physical check said no);
``refused`` (an input outside the model's domain, kept as a row that says so); or
``failed`` (the case raised, or has no status).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Iterable

if TYPE_CHECKING:  # pandas is imported where a table is made: a ``case`` command needs none
    import pandas as pd

from models.scenario import DEORBIT_KEYS, ELASTIC_KEYS, LOWTHRUST_KEYS, READING_KEYS, Scenario


@dataclass
class StudyOutput:
    """What a study hands back to the runner.

    tables : name -> DataFrame, written as CSV, Markdown and LaTeX.
    figures : name -> matplotlib Figure, written as PNG and PDF.
    cases : one record per solved case (status, iterations, residual, wall time, ...),
        copied into the manifest.
    summary : Markdown text shown in the study's README and the index.
    verdict : one line for the index's summary table: what was reproduced and what was not.
    key_numbers : (quantity, this package, paper) for the summary table, as display text.
    """

    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    cases: list[dict] = field(default_factory=list)
    summary: str = ""
    verdict: str = ""
    key_numbers: list[tuple[str, str, str]] = field(default_factory=list)


@dataclass(frozen=True)
class Column:
    """One output column: its name, unit ('' for a dimensionless number or a text) and meaning.

    ``digits`` is how many significant digits a printed table (LaTeX) shows; ``key`` marks
    a column that identifies a row (altitude, length, ...) and is repeated in every part of a
    table split to fit a page.  ``symbol`` is how a paper writes the quantity, in LaTeX math
    (``r"$\\theta_K$"``), for table headers and axis labels; without one the name's words are shown
    (``entry_angle_deg``: "entry angle (deg)").
    """

    name: str
    unit: str
    meaning: str
    digits: int = 4
    key: bool = False
    symbol: str = ""


COLUMNS: dict[str, Column] = {}
"""Every declared output column, by name (see :func:`declare_columns`)."""


STUDY_MEANINGS: dict[tuple[str, str], str] = {}
"""(study, column) -> what the column means in that study, where it differs from its declaration."""


def declare_study_meanings(study_name: str, **meanings: str) -> None:
    """Say what declared columns mean in one study (the glossary of that study shows it)."""
    for name, text in meanings.items():
        if name not in COLUMNS:
            raise RuntimeError(f"column {name!r} has no package-wide declaration to refine")
        STUDY_MEANINGS[(study_name, name)] = text


def meaning(name: str, study_name: str | None = None) -> str:
    """A column's meaning in ``study_name`` (its own, else the package-wide one)."""
    if (study_name, name) in STUDY_MEANINGS:
        return STUDY_MEANINGS[(study_name, name)]
    return COLUMNS[name].meaning if name in COLUMNS else "not declared (unit from the name)"


def declare_columns(*columns: Column) -> None:
    """Register column declarations; a name declared twice must mean the same thing."""
    for col in columns:
        if COLUMNS.get(col.name, col) != col:
            raise RuntimeError(f"column {col.name!r} declared twice with different meanings")
        COLUMNS[col.name] = col


@dataclass(frozen=True)
class StudyContext:
    """What a running study may use: scenario, grid size, case engine, progress.

    ``quick`` asks for a small smoke-test grid, ``fine`` for a finer one than the
    default (studies without a finer grid use their default); ``tether`` the true system's
    tether model (one of the study's :attr:`Study.tethers`); ``plant`` the system that flies the
    deployments (one of :attr:`Study.plants`: 'paper', eq. (1), or 'massive', :mod:`models.massive`).
    """

    scenario: Scenario
    quick: bool
    engine: Any  # studies.runner.engine.CaseEngine
    study_name: str
    fine: bool = False
    tether: str = "rigid"
    plant: str = "paper"
    mission: Any = None  # ocp.problems.mission.Mission (the paper's by default)

    def map(self, fn: Callable[[dict, dict], dict], cases: Iterable[dict], *, desc: str = "") -> list[dict]:
        """Run ``fn(scenario_dict, case)`` for every case through the case engine.

        Results come back in the order of ``cases``; finished cases are stored and
        reused when the study is run again with the same scenario and code.
        """
        return self.engine.map(self.study_name, fn, self.scenario, list(cases), desc=desc or self.study_name)


@dataclass(frozen=True)
class Study:
    """A registered study: name, one-line title, what of the papers it reproduces, the tether models
    ``run --tether`` and the plants ``run --plant`` may give it, the scenario keys it uses
    (:mod:`models.scenario` key groups), for a study that has a meaning only on the paper's grid,
    why (``paper_only``: another mission is refused), and the lowest base-orbit perigee (km) its
    paper grid flies (``lowest_orbit_km``; None: no grid, or one that refuses its low orbits row by
    row): an entry interface not below it is refused before any study runs."""

    name: str
    title: str
    reproduces: str
    run: Callable[[StudyContext], StudyOutput]
    tethers: tuple = ("rigid",)
    keys: frozenset = DEORBIT_KEYS
    paper_only: str = ""
    plants: tuple = ("paper",)
    lowest_orbit_km: float | None = None


@dataclass(frozen=True)
class CaseCommand:
    """A registered single-case command of ``python -m studies case``; ``run(args, scenario)`` finds
    the mission in ``args.mission`` (:class:`ocp.problems.mission.Mission`)."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Scenario], dict]
    keys: frozenset = DEORBIT_KEYS
    paper_only: str = ""


STATUSES = ("converged", "not_converged", "refused", "failed")
"""The outcome of one case (see module doc)."""


def converged(rows):
    """Whether the status is ``converged``: a bool for one record (dict), a boolean Series for a table."""
    if isinstance(rows, dict):
        return rows.get("status") == "converged"
    return rows["status"].eq("converged")


def records_table(records: list[dict], columns) -> pd.DataFrame:
    """The records as a table holding at least ``columns``: a failed record carries only its status and
    reason, so its result columns read NaN (never a KeyError on a result a failed case does not have)."""
    import pandas as pd

    frame = pd.DataFrame(records).drop(columns=["timeseries"], errors="ignore")  # files, not a column
    return frame.reindex(columns=list(dict.fromkeys([*frame.columns, *columns])))


def time_histories(**solutions) -> dict:
    """A case record's ``timeseries``: each converged solution's time history by name
    (:meth:`ocp.problems.results.TimeHistory.timeseries_record`; the writer makes them
    ``timeseries/case_NNN_NAME.parquet``). A solution that did not converge, or is None, has none."""
    return {name: sol.timeseries_record() for name, sol in solutions.items()
            if sol is not None and sol.converged}



STUDIES: dict[str, Study] = {}
CASE_COMMANDS: dict[str, CaseCommand] = {}

_SWEEP = "sweeps the paper's grid with the relay law; 'case deorbit --mission' solves the mission's own case"
_LOWTHRUST = "a tether mission means nothing to orbit raising; give mu_earth_m3_s2, earth_radius_km by --set"
PAPER_ONLY = {
    "table1": "compares with Table 1's printed rows", "calibration": "solves the scenario from Table 1's row",
    "fits": "refits the paper's fits (7), (12), (13) on its grid",
    "analytic_chain": "checks the paper's printed formulas on its grid",
    "circular_sweep": _SWEEP, "elliptic_sma": _SWEEP, "elliptic_anomaly": _SWEEP,
    "lowthrust_estimates": _LOWTHRUST, "lowthrust_accuracy": _LOWTHRUST, "raise": _LOWTHRUST,
    "fidelity": "flies Table 1's cases",
}
"""Studies (and case commands) whose meaning is the paper's grid: another mission is refused (the reason)."""
KEYS = {"circular_sweep": DEORBIT_KEYS - {"Tmax_N"}, "fits": DEORBIT_KEYS - {"Tmax_N"},
        "analytic_chain": DEORBIT_KEYS - {"Tmax_N"}, "table1": DEORBIT_KEYS | READING_KEYS,
        "entry_hypotheses": DEORBIT_KEYS | READING_KEYS,
        "elastic_effect": DEORBIT_KEYS | ELASTIC_KEYS, "lowthrust_estimates": LOWTHRUST_KEYS,
        "lowthrust_accuracy": LOWTHRUST_KEYS, "raise": LOWTHRUST_KEYS, "yes2": frozenset()}
"""The scenario keys a study or case command uses, where they are not the rigid deorbit's (DEORBIT_KEYS)."""


def study(name: str, title: str, reproduces: str, tethers: tuple = ("rigid",), plants: tuple = ("paper",),
          lowest_orbit_km: float | None = None):
    """Decorator registering ``run(ctx) -> StudyOutput`` as study ``name`` (``ctx.tether`` one of
    ``tethers``, ``ctx.plant`` one of ``plants``, ``lowest_orbit_km`` its grid's lowest perigee, km; its
    keys and paper-only reason from :data:`KEYS` and :data:`PAPER_ONLY`)."""

    def register(run):
        if name in STUDIES:
            raise RuntimeError(f"study {name!r} registered twice")
        STUDIES[name] = Study(name, title, reproduces, run, tuple(tethers), KEYS.get(name, DEORBIT_KEYS),
                              PAPER_ONLY.get(name, ""), tuple(plants),
                              None if lowest_orbit_km is None else float(lowest_orbit_km))
        return run

    return register


def case_command(name: str, help: str, add_arguments: Callable[[argparse.ArgumentParser], None]):
    """Decorator registering ``run(args, scenario) -> dict`` as ``case NAME`` (keys and paper-only
    reason as for :func:`study`)."""

    def register(run):
        CASE_COMMANDS[name] = CaseCommand(name, help, add_arguments, run, KEYS.get(name, DEORBIT_KEYS),
                                          PAPER_ONLY.get(name, ""))
        return run

    return register


def get_study(name: str) -> Study:
    """The study called ``name``; a ValueError lists the valid names otherwise."""
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; valid studies: {', '.join(sorted(STUDIES))}")
    return STUDIES[name]
