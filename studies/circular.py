"""Circular-orbit parametric studies: Ishkov & Sheynikov 2009, sections 1.4-1.5.

Three studies over circular base orbits of 250-550 km and tethers of 25-37 km:

``circular_sweep``
    For every (altitude, L) the relay boundary value problem, the swing, the cut and
    the two-body flight to the interface (:func:`ocp.relay.solve_relay`); figures 4-7.
``fits``
    The paper's analytic fits refitted from this package's own numbers: (7)
    theta_max = a L + b, (12) T = c2 k^2 + c1 k + c0 at 400 km and (13)
    T = c2 k^2 + c1 k + cR R_op + c0, with standard errors and maximum deviations
    beside the printed coefficients and claimed accuracies.
``analytic_chain``
    Entry angle and speed from the exact chain against the paper's analytic formula
    (10) with (11), read as printed (R_op in (7) and (8) of 1.3) and with the
    capsule's release radius R_op - L.

Continuation.  A grid is solved as independent *paths*: a path is a list of points
(altitude, L, scenario overrides) solved in order, the first from
:func:`ocp.relay.cold_guess` (about 9 Newton iterations) and each later one
warm-started from the previous converged point (about 4).  A point that fails is
retried cold, and after the forward pass once more from the next point's solution,
before it is reported failed.  Each path is one case of the case engine (stored as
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

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.entry import paper_entry, theta_max_fit_deg
from models.scenario import Scenario
from ocp.relay import solve_relay
from studies.plotting import FAILED_STYLE, figure, mark_failed_at_floor
from studies.registry import StudyContext, StudyOutput, study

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
BAND_DEG = (-1.8, -1.3)
"""Acceptable entry angles for small capsules, deg (the paper, section 1.3)."""

PRINTED = {
    "7": {"a_deg_per_m": -0.0005887, "b_deg": -39.072},
    "12": {"c2_N": 72.451, "c1_N": -113.23, "c0_N": 45.217},
    "13": {"c2_N": 72.451, "c1_N": -113.23, "cR_N_per_km": -0.000623, "c0_N": 45.45},
}
"""The paper's printed coefficients (section 1.5, eqs. (7), (12), (13))."""
CLAIMED = {"7": "max 0.5 % of theta_max", "12": "not stated", "13": "+0.04 / -0.06 N"}

NO_ENTRY_STYLE = dict(marker="o", markerfacecolor="none", color="black", linestyle="none")


# --- grid and domain ----------------------------------------------------------------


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


# --- continuation along a path (the case function) ------------------------------------


def solve_path(scenario: Scenario, points: list[dict], *, continuation: bool = True) -> list[dict]:
    """Solve the relay cases of one path in order, with continuation and retries.

    Parameters
    ----------
    scenario : Scenario
        Base scenario; a point's extra keys (besides ``altitude_km`` and ``length_m``,
        km and m) are scenario overrides for that point.
    points : list of dict
        The path.
    continuation : bool
        False solves every point from :func:`ocp.relay.cold_guess` (the baseline of
        the benchmark); retries still apply.

    Returns
    -------
    One flat record per point: the relay summary, the point, ``start`` (the guess
    that converged: left, cold or right), ``attempts``, ``z`` and
    ``case_wall_time_s`` (all attempts, s).
    """
    records: list[dict] = [{} for _ in points]
    solutions: list = [None] * len(points)

    def attempt(i, guesses, prior_attempts=0, prior_time=0.0):
        point = points[i]
        overrides = {k: v for k, v in point.items() if k not in ("altitude_km", "length_m")}
        scen = scenario.replace(**overrides) if overrides else scenario
        problem = DeorbitProblem.circular(scen, point["altitude_km"])
        start, n = time.perf_counter(), prior_attempts
        sol, source = None, None
        for source, guess in guesses:
            n += 1
            sol = solve_relay(problem, point["length_m"], guess=guess)
            if sol.converged:
                break
        rec = {**point, **sol.summary(), "start": source, "attempts": n, "z": [float(v) for v in sol.z],
               "case_wall_time_s": prior_time + time.perf_counter() - start}
        rec["release_altitude_km"] = (sol.release_radius_m - scen.earth_radius) / 1e3
        rec = {k: (float(v) if isinstance(v, np.floating) else v) for k, v in rec.items()}
        records[i] = rec
        solutions[i] = sol if sol.converged else None

    for i in range(len(points)):
        left = solutions[i - 1] if (continuation and i > 0) else None
        attempt(i, ([("left", left)] if left is not None else []) + [("cold", None)])
    for i in range(len(points) - 2, -1, -1):  # failed points: once more from the right
        if solutions[i] is None and solutions[i + 1] is not None:
            attempt(i, [("right", solutions[i + 1])], records[i]["attempts"],
                    records[i]["case_wall_time_s"])
    return records


def path_case(scenario_dict: dict, case: dict) -> dict:
    """Case-engine function: one path, ``case = {"points": [...]}``."""
    records = solve_path(Scenario(**scenario_dict), case["points"])
    return {"converged": all(r["converged"] for r in records), "points": records}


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
        if "points" not in record:
            rows += [{**p, "converged": False, "entry_reached": False, "path": index,
                      "reason": record.get("reason", "case failed")} for p in points]
        else:
            rows += [{**r, "path": index} for r in record["points"]]
    frame = pd.DataFrame(rows)
    frame["converged"] = frame["converged"].astype(bool)
    frame["entry_reached"] = frame["entry_reached"].fillna(False).astype(bool)
    return frame


def _sweep_paths(altitudes_km, lengths_m) -> list[list[dict]]:
    """One path along L per altitude."""
    return [[{"altitude_km": float(h), "length_m": float(L)} for L in lengths_m] for h in altitudes_km]


def _family_paths(altitudes_km, lengths_m, key, values) -> list[list[dict]]:
    """For each (altitude, L) a path along the family value."""
    return [[{"altitude_km": float(h), "length_m": float(L), key: float(v)} for v in values]
            for h in altitudes_km for L in lengths_m]


def _finish_sweep(frame: pd.DataFrame, scenario: Scenario) -> pd.DataFrame:
    frame["theta_max_fit7_deg"] = theta_max_fit_deg(frame["length_m"])
    frame["max_deploy_tension_N"] = np.maximum(frame["T2_N"], scenario.T1_N)
    return frame


def _finish_family(frame: pd.DataFrame, key: str) -> pd.DataFrame:
    frame["family"], frame["family_value"] = key, frame[key]
    return frame.drop(columns=[key])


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
    sweep = _finish_sweep(parts.pop("sweep"), ctx.scenario)
    if not families:
        return sweep, None
    family = pd.concat([_finish_family(parts[key], key) for key in families], ignore_index=True)
    return sweep, family


# --- least squares -------------------------------------------------------------------


@dataclass(frozen=True)
class LinearFit:
    """Ordinary least squares y ~ A c: coefficients, standard errors, residuals.

    Standard errors from cov = s^2 (A^T A)^-1 with s^2 = RSS / (n - p); ``residuals``
    are data minus fit.
    """

    names: tuple
    coefficients: np.ndarray
    standard_errors: np.ndarray
    residuals: np.ndarray

    def __post_init__(self) -> None:
        if not len(self.names) == len(self.coefficients) == len(self.standard_errors):
            raise ValueError("names, coefficients and standard_errors must have one entry per term")

    def as_dict(self) -> dict:
        """name -> coefficient."""
        return dict(zip(self.names, self.coefficients))


def least_squares(design: np.ndarray, y: np.ndarray, names) -> LinearFit:
    """Fit y ~ design @ c by numpy's lstsq, with the covariance of the coefficients.

    Parameters
    ----------
    design : (n, p) array
        Columns are the terms (regressors); needs n > p and full column rank.
    y : (n,) array
        Data.
    names : sequence of str
        One name per column.
    """
    design, y = np.asarray(design, dtype=float), np.asarray(y, dtype=float)
    n, p = design.shape
    if not n > p:
        raise ValueError(f"a fit of {p} terms needs more than {p} data points, got {n}")
    if not (np.all(np.isfinite(design)) and np.all(np.isfinite(y))):
        raise ValueError("the fit data must be finite (drop failed cases first)")
    coef, _, rank, _ = np.linalg.lstsq(design, y, rcond=None)
    if rank < p:
        raise ValueError(f"the design matrix has rank {rank} < {p} terms: a term does not vary")
    residuals = y - design @ coef
    s2 = float(residuals @ residuals) / (n - p)
    cov = s2 * np.linalg.inv(design.T @ design)
    return LinearFit(tuple(names), coef, np.sqrt(np.diag(cov)), residuals)


def _fit7(frame):
    ok = frame[frame["converged"]]
    L, th = ok["length_m"].to_numpy(), ok["theta_K_deg"].to_numpy()
    return least_squares(np.column_stack([L, np.ones_like(L)]), th, ("a_deg_per_m", "b_deg")), L, th


def _design_k(k, h_km=None):
    cols = [k**2, k] + ([h_km] if h_km is not None else []) + [np.ones_like(k)]
    return np.column_stack(cols)


def _paper_T(k, h_km=None):
    if h_km is None:
        c = PRINTED["12"]
        return c["c2_N"] * k**2 + c["c1_N"] * k + c["c0_N"]
    c = PRINTED["13"]
    return c["c2_N"] * k**2 + c["c1_N"] * k + c["cR_N_per_km"] * h_km + c["c0_N"]


# --- plotting helpers ------------------------------------------------------------------


def _by_altitude(ax, frame, y, label_fmt="{:.0f} km", ok_mask=None, line_kw=None):
    """One line per altitude through the good points; failed points as red crosses
    on the lower edge (their values are meaningless)."""
    ok_mask = frame["converged"] if ok_mask is None else ok_mask
    for h, group in frame.groupby("altitude_km"):
        good = group[ok_mask.loc[group.index]]
        ax.plot(good["length_m"] / 1e3, good[y], marker=".", label=label_fmt.format(h), **(line_kw or {}))
    mark_failed_at_floor(ax, frame.loc[~frame["converged"], "length_m"] / 1e3)


# --- study: circular sweep -------------------------------------------------------------


def _fig4(frame, scenario):
    fig, ax = figure(width=7, height=4.5)
    reached = frame["converged"] & frame["entry_reached"]
    _by_altitude(ax, frame, "entry_angle_deg", ok_mask=reached)
    miss = frame[frame["converged"] & ~frame["entry_reached"]]
    if len(miss):
        ax.plot(miss["length_m"] / 1e3, np.zeros(len(miss)), label="no entry (perigee above interface)",
                **NO_ENTRY_STYLE)
    ax.axhspan(*BAND_DEG, color="0.9", zorder=0, label="acceptable band -1.3..-1.8 deg")
    ax.axhline(scenario.entry_angle_target_deg, color="0.5", lw=0.8, ls=":")
    ax.set(xlabel="tether length L, km", ylabel="entry angle at interface, deg",
           title=f"Fig. 4: entry angle at {scenario.interface_altitude_km:.0f} km vs L (exact chain)")
    ax.legend(fontsize=7, ncol=2)
    return fig


def _altitude_figure(frame, columns, ylabel, title, fit=None):
    """One panel of ``columns`` (name -> (label format, line style)) against L per altitude,
    optionally with a reference curve ``fit(L)`` (label, function)."""
    fig, ax = figure(width=7, height=4.5)
    for column, (label_fmt, ls) in columns.items():
        ax.set_prop_cycle(None)
        _by_altitude(ax, frame, column, label_fmt=label_fmt, line_kw={"ls": ls})
    if fit is not None:
        L = np.linspace(frame["length_m"].min(), frame["length_m"].max(), 50)
        ax.plot(L / 1e3, fit[1](L), "k--", label=fit[0])
    ax.set(xlabel="tether length L, km", ylabel=ylabel, title=title)
    ax.legend(fontsize=6, ncol=2)
    return fig


def _fig7(family, altitude_km):
    fig, ax = figure(width=7, height=4.5)
    sub = family[family["altitude_km"] == altitude_km]
    styles = {"T1_N": "-", "r0_m": "--"}
    for (key, L), group in sub.groupby(["family", "length_m"]):
        good = group[group["converged"]].sort_values("k")
        ax.plot(good["k"], good["T2_N"], styles.get(key, ":"), marker=".",
                label=f"L = {L / 1e3:.0f} km, vary {key}")
    k = np.linspace(0.77, 0.94, 50)
    ax.plot(k, _paper_T(k), "k", lw=2, alpha=0.5, label="paper (12)")
    n_failed = int((~sub["converged"]).sum())
    if n_failed:  # their k is unknown: one cross in the lower left corner, counted
        x0, y0 = ax.get_xlim()[0], ax.get_ylim()[0]
        ax.plot([x0], [y0], label=f"not converged: {n_failed} cases", clip_on=False, **FAILED_STYLE)
    ax.set(xlabel="k = (r_n - L_first) / (L - L_first)", ylabel="T2, N",
           title=f"Fig. 7: T2 vs k at {altitude_km:.0f} km (solid: T1 varied; dashed: r0 varied)")
    ax.legend(fontsize=6, ncol=2)
    return fig


SWEEP_COLUMNS = ["altitude_km", "length_m", "converged", "entry_reached", "entry_angle_deg",
                 "entry_speed_km_s", "theta_K_deg", "theta_max_fit7_deg", "T2_N", "r_n_m", "k",
                 "max_deploy_tension_N", "max_tension_N", "delta_v_m_s", "release_altitude_km",
                 "reason", "solver_method", "solver_status", "iterations", "residual_norm",
                 "start", "attempts", "wall_time_s", "case_wall_time_s"]
FAMILY_COLUMNS = ["family", "family_value", "altitude_km", "length_m", "converged", "k", "r_n_m",
                  "T2_N", "theta_K_deg", "entry_reached", "entry_angle_deg", "reason",
                  "solver_method", "iterations", "residual_norm", "start", "attempts",
                  "wall_time_s", "case_wall_time_s"]
CASE_KEYS = ["converged", "reason", "solver_status", "solver_method", "iterations",
             "residual_norm", "wall_time_s", "case_wall_time_s", "start", "attempts"]


def _cases(frame, keys):
    cols = [c for c in keys + CASE_KEYS if c in frame.columns]
    return frame[cols].to_dict("records")


def _status_line(frame, name):
    ok = int(frame["converged"].sum())
    retried = int((frame["attempts"].fillna(1) > 1).sum()) if "attempts" in frame else 0
    return (f"{name}: {ok}/{len(frame)} converged ({retried} needed a retry), "
            f"{int(frame['iterations'].fillna(0).sum())} Newton/Ipopt iterations, "
            f"{frame['case_wall_time_s'].fillna(0).sum():.2f} s solving.")


def grids(quick: bool, fine: bool = False):
    """(altitudes_km, lengths_m, family lengths, families) of the quick, default or fine run."""
    if quick:
        return QUICK_ALTITUDES_KM, QUICK_LENGTHS_M, QUICK_FAMILY_LENGTHS_M, QUICK_K_FAMILIES
    if fine:
        return FINE_ALTITUDES_KM, FINE_LENGTHS_M, FAMILY_LENGTHS_M, K_FAMILIES
    return ALTITUDES_KM, LENGTHS_M, FAMILY_LENGTHS_M, K_FAMILIES


@study("circular_sweep", "Circular orbits 250-550 km, L = 25-37 km: relay BVP, swing, cut, entry",
       "Ishkov & Sheynikov 2009, section 1.4, figs. 4-7")
def circular_sweep(ctx: StudyContext, altitudes_km=None, lengths_m=None) -> StudyOutput:
    """The sweep; ``altitudes_km`` / ``lengths_m`` give a finer grid from Python."""
    alts, lens, fam_lens, families = grids(ctx.quick, ctx.fine)
    alts = tuple(altitudes_km) if altitudes_km is not None else alts
    lens = tuple(lengths_m) if lengths_m is not None else lens
    frame, family = sweep_and_families(ctx, alts, lens, (FIT12_ALTITUDE_KM,), fam_lens, families)
    ok = frame[frame["converged"]]
    summary = "\n".join([
        _status_line(frame, "Sweep"), _status_line(family, "k families at 400 km"), "",
        f"theta_max = {ok['theta_K_deg'].min():.2f} .. {ok['theta_K_deg'].max():.2f} deg; "
        f"T2 = {ok['T2_N'].min():.3f} .. {ok['T2_N'].max():.3f} N (paper: tensions 0.9-2.5 N); "
        f"maximum tension including the locked swing {ok['max_tension_N'].min():.2f} .. "
        f"{ok['max_tension_N'].max():.2f} N; k = {ok['k'].min():.3f} .. {ok['k'].max():.3f} "
        "(paper: 0.77-0.94).",
        f"{int((ok['entry_reached'] == False).sum())} converged cases release the capsule on an orbit "  # noqa: E712
        "whose perigee stays above the interface (no entry; hollow circles in fig. 4).",
        "Fig. 7: with T1 and r0 fixed each L has one k, so k is varied by T1 (solid) or by "
        "the first-stage length r0 = L_first (dashed), the other parameter kept.",
        "Red crosses on the lower edge of a figure mark cases that did not converge.",
    ])
    return StudyOutput(
        tables={"sweep": frame[SWEEP_COLUMNS], "k_families_400km": family[FAMILY_COLUMNS]},
        figures={"fig4_entry_angle": _fig4(frame, ctx.scenario), "fig5_max_tension": _altitude_figure(
                     frame, {"max_deploy_tension_N": ("{:.0f} km", "-"),
                             "max_tension_N": ("{:.0f} km, incl. swing", "--")}, "maximum tension, N",
                     "Fig. 5: maximum tension vs L (solid: deployment, max(T1, T2); dashed: incl. swing)"),
                 "fig6_theta_max": _altitude_figure(
                     frame, {"theta_K_deg": ("{:.0f} km", "-")}, "theta_max, deg",
                     "Fig. 6: maximum deflection theta_max vs L", ("paper fit (7)", theta_max_fit_deg)), "fig7_T2_vs_k": _fig7(family, FIT12_ALTITUDE_KM)},
        cases=_cases(frame, ["altitude_km", "length_m"])
        + _cases(family, ["family", "family_value", "altitude_km", "length_m"]),
        summary=summary,
    )


# --- study: fits -----------------------------------------------------------------------


def _coef_rows(fit_name, family, fit: LinearFit, printed: dict):
    return [{"fit": fit_name, "family": family, "term": n, "printed": printed.get(n, np.nan),
             "fitted": c, "std_error": e}
            for n, c, e in zip(fit.names, fit.coefficients, fit.standard_errors)]


def _accuracy_row(fit_name, family, fit: LinearFit, y, printed_pred, n_failed):
    dev_printed = y - printed_pred
    return {"fit": fit_name, "family": family, "n_points": len(y), "n_failed_excluded": n_failed,
            "refit_max_dev_plus": float(fit.residuals.max()),
            "refit_max_dev_minus": float(fit.residuals.min()),
            "refit_max_rel_dev_pct": float(100 * np.max(np.abs(fit.residuals / y))),
            "printed_max_dev_plus": float(dev_printed.max()),
            "printed_max_dev_minus": float(dev_printed.min()),
            "printed_max_rel_dev_pct": float(100 * np.max(np.abs(dev_printed / y))),
            "claimed": CLAIMED[fit_name]}


@study("fits", "The paper's analytic fits (7), (12), (13) refitted from this package's numbers",
       "Ishkov & Sheynikov 2009, section 1.5, eqs. (7), (12), (13)")
def fits(ctx: StudyContext) -> StudyOutput:
    alts, lens, fam_lens, families = grids(ctx.quick, ctx.fine)
    sweep, family = sweep_and_families(ctx, alts, lens, alts, fam_lens, families)

    fit7, L7, th7 = _fit7(sweep)
    coef = _coef_rows("7", "sweep", fit7, PRINTED["7"])
    acc = [_accuracy_row("7", "sweep", fit7, th7, theta_max_fit_deg(L7), int((~sweep["converged"]).sum()))]
    fig_data = {}
    for key in families:
        sub = family[(family["family"] == key) & family["converged"]]
        n_failed = int(((family["family"] == key) & ~family["converged"]).sum())
        at = sub[sub["altitude_km"] == FIT12_ALTITUDE_KM]
        k12, T12 = at["k"].to_numpy(), at["T2_N"].to_numpy()
        fit12 = least_squares(_design_k(k12), T12, ("c2_N", "c1_N", "c0_N"))
        k13, h13, T13 = sub["k"].to_numpy(), sub["altitude_km"].to_numpy(), sub["T2_N"].to_numpy()
        fit13 = least_squares(_design_k(k13, h13), T13, ("c2_N", "c1_N", "cR_N_per_km", "c0_N"))
        coef += _coef_rows("12", key, fit12, PRINTED["12"]) + _coef_rows("13", key, fit13, PRINTED["13"])
        acc += [_accuracy_row("12", key, fit12, T12, _paper_T(k12), n_failed),
                _accuracy_row("13", key, fit13, T13, _paper_T(k13, h13), n_failed)]
        fig_data[key] = (k12, T12, fit12, k13, fit13)
    coef_table, acc_table = pd.DataFrame(coef), pd.DataFrame(acc)

    fig, axes = figure(ncols=3, width=15, height=4.5)
    ok = sweep[sweep["converged"]]
    for h, group in ok.groupby("altitude_km"):
        axes[0].plot(group["length_m"] / 1e3, 100 * (theta_max_fit_deg(group["length_m"]) / group["theta_K_deg"] - 1),
                     marker=".", label=f"printed (7), {h:.0f} km")
    axes[0].plot(L7 / 1e3, -100 * fit7.residuals / th7, "k.", ms=3, label="refit")
    axes[0].axhspan(-0.5, 0.5, color="0.9", zorder=0, label="claimed 0.5 %")
    mark_failed_at_floor(axes[0], sweep.loc[~sweep["converged"], "length_m"] / 1e3)
    axes[0].set(xlabel="L, km", ylabel="fit - BVP, % of theta_max", title="(7): theta_max = a L + b")
    k = np.linspace(0.74, 0.96, 60)
    for key, (k12, T12, fit12, k13, fit13) in fig_data.items():
        line = axes[1].plot(k12, T12, ".", label=f"BVP, vary {key}")[0]
        axes[1].plot(k, _design_k(k) @ fit12.coefficients, color=line.get_color(), label=f"refit, {key}")
        axes[2].plot(k13, fit13.residuals, ".", label=f"vary {key}")
    axes[1].plot(k, _paper_T(k), "k", lw=2, alpha=0.5, label="printed (12)")
    axes[1].set(xlabel="k", ylabel="T2, N", title=f"(12) at {FIT12_ALTITUDE_KM:.0f} km", ylim=(0.8, 3.0))
    axes[2].axhspan(-0.06, 0.04, color="0.9", zorder=0, label="claimed +0.04/-0.06 N")
    axes[2].set(xlabel="k", ylabel="BVP - refit, N", title="(13) residuals, all altitudes")
    for ax in axes:
        ax.legend(fontsize=6)

    c7 = fit7.as_dict()
    a7 = acc_table.iloc[0]
    lines = [
        _status_line(sweep, "Sweep"), _status_line(family, "k families"), "",
        f"(7): a = {c7['a_deg_per_m']:.4e} +/- {fit7.standard_errors[0]:.1e} deg/m (printed -5.887e-04), "
        f"b = {c7['b_deg']:.3f} +/- {fit7.standard_errors[1]:.3f} deg (printed -39.072); refit max deviation "
        f"{a7['refit_max_rel_dev_pct']:.2f} %, printed formula against these BVP results "
        f"{a7['printed_max_rel_dev_pct']:.2f} % (claimed 0.5 %).",
        "k variation: at fixed T1 and r0 the BVP has one solution per (altitude, L), so k is varied "
        "(a) by the friction tension T1 (family T1_N, r0 kept) and (b) by the first-stage length "
        "r0 = L_first (family r0_m, T1 kept), at the lengths "
        f"{', '.join(f'{L / 1e3:.0f}' for L in fam_lens)} km; each family is fitted on its own.",
    ]
    for key in families:
        f12 = coef_table[(coef_table["fit"] == "12") & (coef_table["family"] == key)]
        r13 = acc_table[(acc_table["fit"] == "13") & (acc_table["family"] == key)].iloc[0]
        c13 = coef_table[(coef_table["fit"] == "13") & (coef_table["family"] == key)].set_index("term")
        within = bool(np.all(np.abs(f12["fitted"] - f12["printed"]) <= 2 * f12["std_error"]))
        lines.append(
            f"family {key}: (12) c2, c1, c0 = " + ", ".join(
                f"{v:.2f} +/- {e:.2f}" for v, e in zip(f12["fitted"], f12["std_error"]))
            + f" (printed 72.451, -113.23, 45.217: {'all' if within else 'not all'} within 2 standard "
            f"errors); (13) cR = {c13.loc['cR_N_per_km', 'fitted']:.2e} "
            f"+/- {c13.loc['cR_N_per_km', 'std_error']:.1e} N/km (printed -6.23e-04), max deviation "
            f"+{r13['refit_max_dev_plus']:.3f} / {r13['refit_max_dev_minus']:.3f} N (claimed +0.04/-0.06 N).")
    lines += [
        "Units of R_op in (13): orbit altitude in km.  Only then do (12) and (13) agree at 400 km: "
        "45.45 - 0.000623 * 400 = 45.201 against 45.217 in (12) (radius in km would give "
        f"{45.45 - 0.000623 * (ctx.scenario.earth_radius_km + 400):.2f}).  The refitted slope cR is per km "
        "as well; it is the same whether altitude or radius is used, only c0 shifts.",
    ]
    return StudyOutput(
        tables={"fit_coefficients": coef_table, "fit_accuracy": acc_table,
                "k_families": family[FAMILY_COLUMNS]},
        figures={"fits": fig},
        cases=_cases(sweep, ["altitude_km", "length_m"])
        + _cases(family, ["family", "family_value", "altitude_km", "length_m"]),
        summary="\n".join(lines),
    )


# --- study: analytic chain -------------------------------------------------------------


def analytic_table(frame: pd.DataFrame, scenario: Scenario) -> pd.DataFrame:
    """Entry angle and speed of the paper's chain (10)-(11) against the exact chain.

    Readings: ``printed`` (R_op in (7), (8) of 1.3, theta_max from fit (7)),
    ``release`` (the capsule's release radius R_op - L there, fit (7)) and
    ``release_bvp`` (release radius, theta_max from this case's BVP: isolates the
    chain's own error from fit (7)'s).  R_op is the radius of the circular orbit.
    Errors are reading minus exact (deg, m/s); a reading has ``*_entry`` False where
    its arccos argument exceeds 1, and the exact side is only compared where the
    case converged and reached the interface (``compared``).
    """
    r_op = scenario.earth_radius + frame["altitude_km"].to_numpy() * 1e3
    L = frame["length_m"].to_numpy()
    theta_fit = np.radians(theta_max_fit_deg(L))
    theta_bvp = np.radians(frame["theta_K_deg"].to_numpy(dtype=float))
    out = frame[["altitude_km", "length_m", "converged", "entry_reached", "entry_angle_deg",
                 "entry_speed_km_s"]].copy()
    out["compared"] = out["converged"] & out["entry_reached"]
    exact_angle = out["entry_angle_deg"].to_numpy(dtype=float)
    exact_speed = 1e3 * out["entry_speed_km_s"].to_numpy(dtype=float)
    for name, reading, theta in (("printed", False, theta_fit), ("release", True, theta_fit),
                                 ("release_bvp", True, theta_bvp)):
        angle, speed, _ = paper_entry(r_op, L, theta, scenario.mu_earth_m3_s2, scenario.interface_radius,
                                      release_radius_reading=reading)
        angle_deg = np.degrees(angle)
        entry = np.isfinite(angle_deg)
        out[f"{name}_entry"] = entry
        out[f"{name}_angle_deg"] = angle_deg
        out[f"{name}_speed_km_s"] = speed / 1e3
        both = out["compared"].to_numpy() & entry
        out[f"{name}_angle_err_deg"] = np.where(both, angle_deg - exact_angle, np.nan)
        out[f"{name}_speed_err_m_s"] = np.where(out["compared"], speed - exact_speed, np.nan)
    return out


USABLE_ANGLE_ERROR_DEG = 0.05
"""A reading is usable if, inside the acceptable band -1.3..-1.8 deg, it always has an
entry and errs by at most a tenth of the band's 0.5 deg width."""
READINGS = {"printed": "printed (R_op in (7), (8) of 1.3)", "release": "release radius R_op - L",
            "release_bvp": "release radius, theta_max from the BVP"}


def verdict(table: pd.DataFrame) -> tuple[dict, list[str]]:
    """Per reading: usable or not, and where it fails, from :func:`analytic_table`'s errors."""
    cmp = table[table["compared"]]
    band = cmp[cmp["entry_angle_deg"].between(*BAND_DEG)]
    usable, lines = {}, []
    for name, text in READINGS.items():
        err = cmp[f"{name}_angle_err_deg"]
        missing = cmp[~cmp[f"{name}_entry"]]
        band_err = band[f"{name}_angle_err_deg"].abs()
        ok = bool(band[f"{name}_entry"].all()) and len(band) > 0 and float(band_err.max()) <= USABLE_ANGLE_ERROR_DEG
        usable[name] = ok
        where = ""
        if err.notna().any():
            worst = cmp.loc[err.abs().idxmax()]
            where = (f"; largest |error| {abs(worst[f'{name}_angle_err_deg']):.3f} deg at "
                     f"{worst['altitude_km']:.0f} km, L = {worst['length_m'] / 1e3:.0f} km "
                     f"(exact {worst['entry_angle_deg']:.2f} deg)")
        lines.append(
            f"- {text}: {'USABLE' if ok else 'NOT usable'}. No entry (arccos argument > 1) in "
            f"{len(missing)} of {len(cmp)} compared cases"
            + (f" (altitudes {', '.join(f'{h:.0f}' for h in sorted(missing['altitude_km'].unique()))} km)"
               if len(missing) else "")
            + (f"; inside the band max |error| {band_err.max():.3f} deg" if band_err.notna().any() else "")
            + f"{where}; speed error {cmp[f'{name}_speed_err_m_s'].min():+.1f} .. "
            f"{cmp[f'{name}_speed_err_m_s'].max():+.1f} m/s.")
    return usable, lines


@study("analytic_chain", "Entry angle and speed: exact chain vs the paper's analytic formulas (10), (11)",
       "Ishkov & Sheynikov 2009, section 1.3 eqs. (7)-(9) and section 1.5 eqs. (8)-(11)")
def analytic_chain(ctx: StudyContext) -> StudyOutput:
    alts, lens, _, _ = grids(ctx.quick, ctx.fine)
    check_grid(ctx.scenario, alts, lens)
    sweep = sweep_frame(ctx, alts, lens)
    table = analytic_table(sweep, ctx.scenario)
    fig, axes = figure(ncols=2, width=13, height=4.5)
    styles = {"printed": ":", "release": "-", "release_bvp": "--"}
    for name, ls in styles.items():
        for i, (h, group) in enumerate(table.groupby("altitude_km")):
            lab = f"{name}, {h:.0f} km"
            axes[0].plot(group["length_m"] / 1e3, group[f"{name}_angle_err_deg"], ls, color=f"C{i}", label=lab)
            axes[1].plot(group["length_m"] / 1e3, group[f"{name}_speed_err_m_s"], ls, color=f"C{i}")
    for ax in axes:
        mark_failed_at_floor(ax, table.loc[~table["converged"], "length_m"] / 1e3)
    axes[0].set(xlabel="L, km", ylabel="formula - exact, deg",
                title="entry angle error (dotted: printed; solid: release radius; dashed: + BVP theta_max)")
    axes[1].set(xlabel="L, km", ylabel="formula - exact, m/s", title="entry speed error")
    axes[0].legend(fontsize=5, ncol=3)
    usable, lines = verdict(table)
    good = [READINGS[n] for n, ok in usable.items() if ok]
    summary = [
        _status_line(sweep, "Sweep"), "",
        "Errors are formula minus exact chain (BVP, swing, cut, two-body flight), only where the exact "
        "case converged and reached the interface (column compared); theta_max from fit (7) unless said. "
        f"Usable means: always an entry and |angle error| <= {USABLE_ANGLE_ERROR_DEG} deg for exact "
        f"entry angles inside the band {BAND_DEG[0]}..{BAND_DEG[1]} deg.", *lines, "",
        "Verdict: " + ("usable reading(s): " + "; ".join(good) if good else "no reading is usable")
        + ". The errors of every reading grow towards the no-entry edge (short tethers on high orbits), "
        "where the entry is shallow.",
    ]
    return StudyOutput(tables={"analytic_chain": table}, figures={"analytic_chain_errors": fig},
                       cases=_cases(sweep, ["altitude_km", "length_m"]), summary="\n".join(summary))
