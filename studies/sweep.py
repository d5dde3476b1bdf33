"""The circular-orbit grid shared by ``circular_sweep``, ``fits`` and ``analytic_chain`` (not a study).

A grid is solved as independent *paths*: a path is a list of points (altitude, L,
scenario overrides) solved in order by :func:`ocp.continuation.solve_path`, the
first from :func:`ocp.problems.relay.cold_guess` (about 9 Newton iterations) and
each later one warm-started from the previous converged point (about 4), with that
function's one retry policy.  Each path is one case of the case engine (stored as
soon as it is done); the sweep's paths are its altitude rows continued along L and
the k families' paths run along the family value, so all paths of a study go to the
engine in one call and run in parallel, longest first.  No path depends on another,
so the tables do not depend on the executor, the number of workers or the order of
completion.

k variation (fits (12), (13), fig. 7).  With T1 and r0 fixed the relay BVP has one
solution per (altitude, L), so k = (r_n - L_first)/(L - L_first) only moves with L.
The paper gives T against k at fixed L, so another scenario parameter must move:
the friction tension T1 (family ``T1_N``) or the first-stage length L_first = r0
(family ``r0_m``), each varied with the other kept at the scenario's value.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.ishkov2009 import theta_max_fit_deg
from models.scenario import Scenario
from ocp.continuation import solve_path
from ocp.problems.relay import RelayOptions, solve_relay
from studies.runner.registry import StudyContext, converged, records_table, time_histories

ALTITUDES_KM = tuple(float(h) for h in range(250, 551, 50))
LENGTHS_M = tuple(float(L) for L in range(25000, 37001, 1000))
FINE_ALTITUDES_KM = tuple(float(h) for h in range(250, 551, 25))
FINE_LENGTHS_M = tuple(float(L) for L in range(25000, 37001, 500))
QUICK_ALTITUDES_KM = (300.0, 400.0, 500.0)
QUICK_LENGTHS_M = (27000.0, 31000.0, 35000.0)

FAMILY_LENGTHS_M = (25000.0, 28000.0, 31000.0, 34000.0, 37000.0)
"""Tether lengths of the k-variation families ("several L" of fig. 7)."""
QUICK_FAMILY_LENGTHS_M = (27000.0, 35000.0)
K_FAMILIES = {
    # T1 up to 0.10 N: beyond about 0.12 N k(T1) turns back and T1 approaches the
    # 3 w^2 r0 / M2 ceiling above which phase 1 cannot start from rest.
    "T1_N": (0.0, 0.02, 0.04, 0.06, 0.08, 0.10),
    "r0_m": (2000.0, 2500.0, 3000.0, 4000.0, 5000.0, 6000.0),
}
QUICK_K_FAMILIES = {"T1_N": (0.0, 0.05, 0.10), "r0_m": (2500.0, 3500.0, 5000.0)}
FIT12_ALTITUDE_KM = 400.0
PAPER_BVP = RelayOptions(brake_limit=False)
"""The paper's BVP has no brake limit: its fig. 7 families reach T2 = 2.75 N, above the default Tmax_N."""

FAMILY_COLUMNS = ["family", "family_value", "altitude_km", "length_m", "status", "k", "r_n_m",
                  "T2_N", "theta_K_deg", "entry_reached", "entry_angle_deg", "reason",
                  "solver_method", "iterations", "residual_norm", "start", "attempts",
                  "wall_time_s", "case_wall_time_s"]
"""Columns of a k-family table (fig. 7, fits (12) and (13))."""

POINT_COLUMNS = ["length_m", "r_n_m", "T2_N", "k", "theta_K_deg", "deployment_time_s", "swing_time_s",
                 "delta_v_m_s", "max_tension_N", "entry_reached", "entry_angle_deg", "entry_speed_km_s",
                 "time_to_interface_s", "downrange_deg", "release_altitude_km", "status", "reason",
                 "solver_status", "solver_method", "iterations", "residual_norm", "wall_time_s", "start",
                 "attempts", "case_wall_time_s"]
"""The columns of a point's record (:meth:`ocp.problems.relay.RelaySolution.summary` of the relay law, and
:func:`ocp.continuation.solve_path`'s start, attempts, case_wall_time_s): a failed path's rows hold them as
NaN."""

CASE_KEYS = ["status", "reason", "solver_status", "solver_method", "iterations",
             "residual_norm", "wall_time_s", "case_wall_time_s", "start", "attempts"]


def grids(quick: bool, fine: bool = False):
    """(altitudes_km, lengths_m, family lengths, families) of the quick, default or fine run."""
    if quick:
        return QUICK_ALTITUDES_KM, QUICK_LENGTHS_M, QUICK_FAMILY_LENGTHS_M, QUICK_K_FAMILIES
    if fine:
        return FINE_ALTITUDES_KM, FINE_LENGTHS_M, FAMILY_LENGTHS_M, K_FAMILIES
    return ALTITUDES_KM, LENGTHS_M, FAMILY_LENGTHS_M, K_FAMILIES


def check_grid(scenario: Scenario, altitudes_km, lengths_m, family: dict | None = None) -> None:
    """Refuse, before any solve, a grid that leaves the model's domain.

    Every altitude must lie above the entry interface and every length between r0 and
    the longest tether the orbit allows above the interface
    (:meth:`models.deorbit.DeorbitProblem.check_length`), for every scenario of the
    family.  A friction tension must also let phase 1 start from rest on the vertical
    of a circular orbit, where the radial acceleration is 3 w^2 r0 - M2 T1:
    T1 < 3 w^2 r0 / M2.

    Raises
    ------
    ValueError
        naming the offending value and its valid range.
    """
    if len(altitudes_km) == 0 or len(lengths_m) == 0:
        raise ValueError("the grid needs at least one altitude_km and one length_m")
    for name, values in (("altitudes_km", altitudes_km), ("lengths_m", lengths_m)):
        if np.any(np.diff(values) <= 0):
            raise ValueError(f"{name} must be strictly increasing, got {list(values)}")
    key, values = next(iter(family.items())) if family else (None, (None,))
    for value in values:
        scen = scenario.replace(**{key: value}) if key else scenario
        for h in altitudes_km:
            problem = DeorbitProblem.circular(scen, float(h))
            for L in lengths_m:
                problem.check_length(float(L))
            ceiling = 3 * problem.mean_motion**2 * scen.r0_m / scen.inverse_reduced_mass
            if not scen.T1_N < ceiling:
                raise ValueError(
                    f"T1_N = {scen.T1_N} must be below 3 w^2 r0 / M2 = {ceiling:.4f} N at "
                    f"altitude_km = {h} (r0_m = {scen.r0_m}): phase 1 could not start from rest"
                )


def relay_path(scenario: Scenario, points: list[dict], *, continuation: bool = True) -> list[dict]:
    """Relay records along one path of points (``altitude_km``, ``length_m`` and scenario overrides).

    ``continuation=False`` solves every point cold (the benchmark's baseline); the
    retries of :func:`ocp.continuation.solve_path` still apply.  Each record is the
    point, the relay summary and the path's ``status``, ``start``, ``attempts``,
    ``case_wall_time_s``.
    """
    def solve(point, guess):
        overrides = {k: v for k, v in point.items() if k not in ("altitude_km", "length_m")}
        scen = scenario.replace(**overrides) if overrides else scenario
        sol = solve_relay(DeorbitProblem.circular(scen, point["altitude_km"]), point["length_m"], guess=guess,
                          options=PAPER_BVP)
        record = {**point, **{k: (float(v) if isinstance(v, np.floating) else v) for k,
                              v in sol.summary().items()}, **time_histories(timeseries=sol)}
        return record, sol, sol.converged

    return solve_path(points, solve, continuation=continuation)


def path_case(scenario_dict: dict, case: dict) -> dict:
    """Case-engine function: one path, ``case = {"points": [...]}``."""
    records = relay_path(Scenario(**scenario_dict), case["points"])
    return {"status": "converged" if all(map(converged, records)) else "not_converged", "points": records}


def run_paths(ctx: StudyContext, paths: list[list[dict]], desc: str) -> pd.DataFrame:
    """Solve independent paths through the case engine (one call); one row per point.

    Paths are submitted longest first and come back in their given order, with a
    ``path`` column (index into ``paths``).  A path whose case raised (recorded
    failed by the engine) gives failed rows carrying its reason, so nothing is
    silently lost.
    """
    order = sorted(range(len(paths)), key=lambda i: -len(paths[i]))
    records = ctx.map(path_case, [{"points": paths[i]} for i in order], desc=desc)
    by_path = dict(zip(order, records))
    rows = []
    for index, points in enumerate(paths):
        record = by_path[index]
        if record.get("status") == "failed":  # the engine's failed record: the case's own points only
            rows += [{**p, "status": "failed", "entry_reached": False, "path": index,
                      "reason": record.get("reason", "case failed")} for p in points]
        else:  # each point with its time history (the manifest's case records carry it to the writer)
            rows += [{**r, "path": index} for r in record["points"]]
    frame = records_table(rows, POINT_COLUMNS)
    frame["timeseries"] = [r.get("timeseries") for r in rows]  # for case_records (never a table column)
    frame["entry_reached"] = frame["entry_reached"].eq(True)
    return frame


def _sweep_paths(altitudes_km, lengths_m) -> list[list[dict]]:
    """One path along L per altitude."""
    return [[{"altitude_km": float(h), "length_m": float(L)} for L in lengths_m] for h in altitudes_km]


def _family_paths(altitudes_km, lengths_m, key, values) -> list[list[dict]]:
    """For each (altitude, L) a path along the family value."""
    return [[{"altitude_km": float(h), "length_m": float(L), key: float(v)} for v in values]
            for h in altitudes_km for L in lengths_m]


def sweep_frame(ctx: StudyContext, altitudes_km, lengths_m) -> pd.DataFrame:
    """The (altitude, L) grid: one path along L per altitude."""
    return sweep_and_families(ctx, altitudes_km, lengths_m)[0]


def sweep_and_families(ctx: StudyContext, altitudes_km, lengths_m, family_altitudes_km=(),
                       family_lengths_m=(), families: dict | None = None):
    """The (altitude, L) sweep and the k-variation families, all paths in one engine call.

    Returns
    -------
    (sweep, family) : DataFrames; ``family`` is None without families.  A family
    row has ``family`` (the varied scenario key) and ``family_value``.
    """
    check_grid(ctx.scenario, altitudes_km, lengths_m)
    families = families or {}
    for key, values in families.items():
        check_grid(ctx.scenario, family_altitudes_km, family_lengths_m, {key: values})
    groups = [("sweep", _sweep_paths(altitudes_km, lengths_m))]
    groups += [(key, _family_paths(family_altitudes_km, family_lengths_m, key, values))
               for key, values in families.items()]
    paths = [p for _, group in groups for p in group]
    frame = run_paths(ctx, paths, "circular paths")
    parts, first = {}, 0
    for name, group in groups:
        rows = frame[frame["path"].between(first, first + len(group) - 1)]
        rows = rows.drop(columns=[k for k in families if k != name and k in rows.columns])
        rows["path"] -= first
        parts[name] = rows.reset_index(drop=True)
        first += len(group)
    sweep = parts.pop("sweep")
    sweep["theta_max_fit7_deg"] = theta_max_fit_deg(sweep["length_m"])
    sweep["max_deploy_tension_N"] = np.maximum(sweep["T2_N"], ctx.scenario.T1_N)
    if not families:
        return sweep, None
    family = pd.concat([parts[key].assign(family=key, family_value=parts[key][key]).drop(columns=[key])
                        for key in families], ignore_index=True)
    return sweep, family


def case_records(frame: pd.DataFrame, keys: list[str]) -> list[dict]:
    """The rows' case records for the manifest: their keys, solver statistics and time histories."""
    cols = [c for c in keys + CASE_KEYS + ["timeseries"] if c in frame.columns]
    records = frame[cols].to_dict("records")
    for record in records:
        if not isinstance(record.get("timeseries"), dict):  # a point that did not converge has none
            record.pop("timeseries", None)
    return records


def status_line(frame: pd.DataFrame, name: str) -> str:
    """'name: k/n converged (j needed a retry), iterations, time solving.'"""
    ok = int(converged(frame).sum())
    retried = int((frame["attempts"].fillna(1) > 1).sum()) if "attempts" in frame else 0
    return (f"{name}: {ok}/{len(frame)} converged ({retried} needed a retry), "
            f"{int(frame['iterations'].fillna(0).sum())} Newton/Ipopt iterations, "
            f"{frame['case_wall_time_s'].fillna(0).sum():.2f} s solving.")
