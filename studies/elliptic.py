"""Elliptic base orbits and the elastic tether: section 2 of Ishkov & Sheynikov 2009.

``elliptic_sma`` (fig. 8)
    Entry angle against the semi-major-axis altitude for e = 0.13, 0.23, 0.30, a
    30 km tether and the true anomaly at the start of deployment 150 and 330 deg,
    beside the circular orbit of radius equal to the semi-minor axis (dashed, as the
    caption says).  Both readings of the caption's e are run: as printed, and in percent
    (0.0013, 0.0023, 0.0030; fig. 9's orbit, 400 x 382 km, has e = 0.00133 = 0.13 %).  An
    orbit whose perigee lies inside the interface (or the Earth) is refused by the
    model: its row is kept and says so.
``elliptic_anomaly`` (fig. 9)
    Entry angle against the true anomaly at the start, 0-360 deg, for the orbit of
    400 km apogee and 382 km perigee and several L, each L one path continued from
    neighbour to neighbour along the anomaly; with the deployment time beside half
    the orbital period and the base's state at the cut, to test the paper's
    explanation of the dip near 180 deg.

Paths along the semi-major axis or the anomaly are continued by
:func:`ocp.continuation.solve_path`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.continuation import Refused, solve_path
from ocp.fitting import least_squares
from ocp.problems.relay import base_at_lock_and_cut, options_for, solve_relay
from studies.runner.plotting import (
    LENGTH_COLORS,
    axis_label,
    caption,
    figure,
    legend_below,
    legend_outside,
    mark_failed,
)
from studies.runner.registry import (
    StudyContext,
    StudyOutput,
    converged,
    study,
    time_histories,
)

SMA_ECCENTRICITIES = (0.13, 0.23, 0.30)
SMA_READINGS = {"as printed": 1.0, "percent": 0.01}
"""Readings of fig. 8's caption 'e = 0.13, 0.23 and 0.3': the factor applied to the printed e
(``elliptic_sma(ctx, readings=("percent",))`` runs one reading only; the study runs both)."""
SMA_ANOMALIES_DEG = (150.0, 330.0)
SMA_LENGTH_M = 30000.0
SMA_ALTITUDES_KM = tuple(float(h) for h in range(250, 3501, 50))
QUICK_SMA = {"eccentricities": (0.13,), "altitudes_km": (300.0, 400.0, 1150.0, 1200.0)}

ANOMALY_PERIGEE_KM, ANOMALY_APOGEE_KM = 382.0, 400.0
ANOMALY_LENGTHS_M = (28000.0, 30000.0, 31200.0, 34000.0)
ANOMALIES_DEG = tuple(float(v) for v in range(0, 361, 10))
QUICK_ANOMALY = {"lengths_m": (31200.0,), "anomalies_deg": (0.0, 90.0, 180.0, 270.0, 360.0)}


# --- one case ------------------------------------------------------------------------


def _record(problem, length_m, guess=None) -> tuple[dict, object, bool]:
    """Relay solve of one case, flattened with the orbit and the cut; (record, solution, converged)."""
    sol = solve_relay(problem, length_m, guess=guess, options=options_for(problem.model))
    rec = {k: (float(v) if isinstance(v, np.floating) else v) for k, v in sol.summary().items()}
    rec.update(base_at_lock_and_cut(problem, sol))
    rec["half_period_s"] = problem.orbit.period / 2
    rec.update(time_histories(timeseries=sol))
    return rec, sol, sol.converged


def _path(problem_of, length_m, keys, *, continuation=True) -> list[dict]:
    """Relay records of the problems ``problem_of(key)`` along ``keys`` (:func:`ocp.continuation.solve_path`).

    A problem outside the model's domain (``problem_of`` or the length check raise
    ValueError) is a refused row that says why.
    """
    def solve(key, guess):
        try:
            problem = problem_of(key)
            problem.check_length(length_m)
        except ValueError as exc:
            raise Refused(f"orbit refused: {exc}") from None
        return _record(problem, length_m, guess)

    return solve_path(keys, solve, continuation=continuation)


def _path_status(rows) -> str:
    """A path's status: converged when every row it solved (not refused) converged."""
    return "converged" if all(converged(r) for r in rows if r["status"] != "refused") else "not_converged"


# --- elliptic_sma (fig. 8) ------------------------------------------------------------


def _sma_case(scenario_dict: dict, case: dict) -> dict:
    """One path along the semi-major-axis altitude: elliptic (e, nu0) or circular of radius b."""
    s = Scenario(**scenario_dict)
    e = case["eccentricity"]

    def elliptic(h_km):
        a = s.earth_radius + 1e3 * h_km
        perigee_km, apogee_km = (a * (1 - e) - s.earth_radius) / 1e3, (a * (1 + e) - s.earth_radius) / 1e3
        if perigee_km <= 0:
            raise ValueError(f"perigee altitude {perigee_km:.0f} km: the orbit intersects the Earth")
        return DeorbitProblem.elliptic(s, perigee_km, apogee_km, true_anomaly_deg=case["nu0_deg"])

    def circular(h_km):
        b_km = ((s.earth_radius + 1e3 * h_km) * np.sqrt(1 - e**2) - s.earth_radius) / 1e3
        if b_km <= s.interface_altitude_km:
            raise ValueError(f"circular orbit of radius b at {b_km:.0f} km is not above the interface "
                             f"({s.interface_altitude_km} km)")
        return DeorbitProblem.circular(s, b_km)

    rows = _path(circular if case["nu0_deg"] is None else elliptic, SMA_LENGTH_M, case["altitudes_km"])
    for h, r in zip(case["altitudes_km"], rows):
        r["sma_altitude_km"] = h
    return {"status": _path_status(rows), "rows": rows}


def _rows(record: dict, keys: dict, point_key: str, points) -> list[dict]:
    """The rows of a path record, each with the path's keys; a raised case (the engine's failed record,
    which has no rows) gives one failed row per point of the path (``point_key`` = each of ``points``)
    with its reason."""
    if record.get("status") == "failed" or "rows" not in record:
        return [{**keys, point_key: p, "status": "failed", "entry_reached": False,
                 "reason": record.get("reason", "case failed")} for p in points]
    return [{**keys, **r} for r in record["rows"]]


_SMA_COLUMNS = ["e_reading", "eccentricity", "nu0_deg", "sma_altitude_km", "status", "entry_reached",
                "entry_angle_deg", "entry_speed_km_s", "theta_K_deg", "T2_N", "r_n_m",
                "deployment_time_s", "half_period_s", "true_anomaly_at_cut_deg",
                "base_altitude_at_cut_km", "base_flight_path_angle_at_cut_deg",
                "iterations", "residual_norm", "start", "reason"]


def _table(rows: list[dict], columns: list[str]) -> pd.DataFrame:
    """The rows as a table; a refused or failed row never reached the interface."""
    table = pd.DataFrame(rows).reindex(columns=columns)
    table["entry_reached"] = table["entry_reached"].astype("boolean").fillna(False).astype(bool)
    return table


def perigee_limit_km(scenario: Scenario, eccentricity: float, radius_m: float) -> float:
    """Semi-major-axis altitude (km) above which the perigee a (1 - e) lies above ``radius_m``."""
    return (radius_m / (1 - eccentricity) - scenario.earth_radius) / 1e3


def _converged_only(part: pd.DataFrame, column) -> pd.Series:
    """The column (name or Series) where the row converged, NaN elsewhere (a gap in a line plot)."""
    values = part[column] if isinstance(column, str) else column
    return values.astype(float).where(converged(part))


@study("elliptic_sma", "Entry angle vs semi-major-axis altitude on elliptic orbits (fig. 8)",
       "Ishkov & Sheynikov 2009, section 2, fig. 8")
def elliptic_sma(ctx: StudyContext, readings=None) -> StudyOutput:
    """Fig. 8 under each reading of its e named in ``readings`` (keys of SMA_READINGS; default: all)."""
    readings = tuple(SMA_READINGS) if readings is None else tuple(readings)
    unknown = sorted(set(readings) - set(SMA_READINGS))
    if unknown or not readings:
        raise ValueError(f"readings must be a non-empty subset of {list(SMA_READINGS)}, got {list(readings)}")
    grid = QUICK_SMA if ctx.quick else {"eccentricities": SMA_ECCENTRICITIES,
                                        "altitudes_km": SMA_ALTITUDES_KM}
    heights = list(grid["altitudes_km"])
    cases = [{"e_reading": name, "eccentricity": round(e * scale, 6), "nu0_deg": nu0, "altitudes_km": heights}
             for name, scale in SMA_READINGS.items() if name in readings for e in grid["eccentricities"]
             for nu0 in (*SMA_ANOMALIES_DEG, None)]
    records = ctx.map(_sma_case, cases, desc="elliptic_sma")
    rows = [row for c, rec in zip(cases, records)
            for row in _rows(rec, {k: c[k] for k in ("e_reading", "eccentricity", "nu0_deg")},
                             "sma_altitude_km", c["altitudes_km"])]
    table = _table(rows, _SMA_COLUMNS)
    table["orbit"] = np.where(table.nu0_deg.isna(), "circular, radius b", "elliptic")
    fig, axes = figure(ncols=len(readings), width=8.0 * len(readings), height=4.5)
    lines = []
    for ax, (reading, sub) in zip(np.atleast_1d(axes), table.groupby("e_reading", sort=False)):
        lines += _sma_panel(ax, reading, sub, ctx.scenario)
    text, like, stats = _sma_verdict(table)
    key_numbers = [(f"elliptic curves reaching the interface, e {r}", f"{n} of {m}", "every curve (fig. 8)")
                   for r, (n, m, *_rest) in stats.items()]
    return StudyOutput(tables={"elliptic_sma": table}, figures={"elliptic_sma": fig}, verdict=like,
                       key_numbers=key_numbers, cases=rows, summary="\n".join(lines + [text, _ONE_READING]))


_ONE_READING = ("One reading alone, from Python: `elliptic_sma(ctx, readings=(\"percent\",))` "
                f"(readings: {', '.join(repr(r) for r in SMA_READINGS)}; e multiplied by "
                f"{', '.join(f'{v:g}' for v in SMA_READINGS.values())}).")


def _sma_panel(ax, reading: str, table: pd.DataFrame, s: Scenario) -> list[str]:
    """One reading's curves (elliptic solid, circular of radius b dashed) and its summary lines."""
    for j, ((e, nu0), part) in enumerate(table.groupby(["eccentricity", table.nu0_deg.fillna(-1)])):
        style = "d--" if nu0 < 0 else ("o-" if nu0 == SMA_ANOMALIES_DEG[0] else "s-")
        label = f"e = {e:g}, " + ("circular r = b" if nu0 < 0 else f"nu0 = {nu0:.0f} deg")
        ax.plot(part.sma_altitude_km, _converged_only(part, "entry_angle_deg"), style, ms=3, label=label,
                color=f"C{j // 3}", alpha=0.8)
    valid = table[table.status.ne("refused")]
    mark_failed(ax, valid.sma_altitude_km, valid.entry_angle_deg, converged(valid))  # after the curves
    entered = valid[valid.entry_reached.astype(bool)]
    if len(entered):  # the a-altitudes where any curve reaches the interface
        ax.set_xlim(entered.sma_altitude_km.min() - 50, entered.sma_altitude_km.max() + 50)
    ax.set(xlabel="semi-major-axis altitude, km", ylabel="entry angle, deg",
           title=f"e {reading}: L = {SMA_LENGTH_M / 1e3:.0f} km (missing: refused or no entry)")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    lines = [f"e {reading} ({', '.join(f'{e:g}' for e in sorted(table.eccentricity.unique()))}): rows "
             f"{len(table)}; orbit refused (perigee inside the interface or the Earth): "
             f"{int(table.status.eq('refused').sum())}; solved: {len(valid)}, "
             f"not converged: {int((~converged(valid)).sum())}; capsule reaches the interface: "
             f"{len(entered)}."]
    for (e, nu0), part in entered.groupby(["eccentricity", entered.nu0_deg.fillna(-1)]):
        what = "circular r = b" if nu0 < 0 else f"nu0 = {nu0:.0f} deg"
        lines.append(f"- e = {e:g}, {what}: entry at a-altitudes {part.sma_altitude_km.min():.0f}-"
                     f"{part.sma_altitude_km.max():.0f} km, angle {part.entry_angle_deg.min():.2f} to "
                     f"{part.entry_angle_deg.max():.2f} deg.")
    eccs = sorted(table.eccentricity.unique())
    interface_km = {e: perigee_limit_km(s, e, s.interface_radius) for e in eccs}
    lines.append(f"  The perigee a (1 - e) is above the {s.interface_altitude_km:g} km interface only from "
                 "a-altitudes of " + ", ".join(f"{interface_km[e]:.0f} km (e = {e:g})" for e in eccs) + ".")
    return lines


def _sma_verdict(table: pd.DataFrame) -> tuple[str, str, dict]:
    """Which reading of the caption's e gives a figure like fig. 8: every curve entering over one range;
    (summary text, one-line verdict, per-reading counts)."""
    stats = {}
    for reading, sub in table.groupby("e_reading", sort=False):
        ok = sub[converged(sub) & sub.entry_reached.astype(bool) & sub.nu0_deg.notna()]
        curves = ok.groupby(["eccentricity", "nu0_deg"]).size()
        circ = sub[converged(sub) & sub.entry_reached.astype(bool) & sub.nu0_deg.isna()]
        overlap = sum(bool(set(ok[ok.eccentricity == e].sma_altitude_km) & set(c.sma_altitude_km))
                      for e, c in circ.groupby("eccentricity"))
        stats[reading] = (len(curves), sub[sub.nu0_deg.notna()].groupby(["eccentricity", "nu0_deg"]).ngroups,
                          ok.entry_angle_deg.min(), ok.entry_angle_deg.max(), len(ok), overlap,
                          sub.eccentricity.nunique())
    text = "; ".join(f"e {r}: {n} of {m} elliptic curves reach the interface ({k} points, angles "
                     f"{lo:.2f} to {hi:.2f} deg), for {ov} of {ne} e at a-altitudes shared with the dashed "
                     "circular reference" for r, (n, m, lo, hi, k, ov, ne) in stats.items())
    full = [r for r, (n, m, *_rest) in stats.items() if n == m]
    like = (f"only the '{full[0]}' reading gives curves for every e and both nu0 on one axis, as fig. 8 "
            "draws them" if len(full) == 1 else "no reading gives every curve" if not full
            else "both readings give every curve")
    return (f"Fig. 8's caption reads 'eccentricity 0.13, 0.23 and 0.3', and 'dashed: circular orbits of "
            f"radius equal to the semi-minor axis' (drawn so). {text}: {like}.", like, stats)


# --- elliptic_anomaly (fig. 9) ----------------------------------------------------------


def anomaly_path(scenario: Scenario, length_m: float, anomalies_deg, *, continuation=True,
                 tether="rigid") -> list[dict]:
    """Relay cases along the true anomaly at the start on the 382 x 400 km orbit, in order."""
    def problem_of(nu0):
        return DeorbitProblem.elliptic(scenario, ANOMALY_PERIGEE_KM, ANOMALY_APOGEE_KM,
                                       true_anomaly_deg=nu0, tether=tether)
    rows = _path(problem_of, length_m, list(anomalies_deg), continuation=continuation)
    for nu0, r in zip(anomalies_deg, rows):
        r["nu0_deg"] = nu0
    return rows


def _anomaly_case(scenario_dict: dict, case: dict) -> dict:
    rows = anomaly_path(Scenario(**scenario_dict), case["length_m"], case["anomalies_deg"])
    return {"status": _path_status(rows), "rows": rows}


def dip_explanation(table: pd.DataFrame) -> dict:
    """Where the entry is shallowest along the anomaly, and what explains the variation.

    Least squares of the entry angle on the base's flight-path angle and altitude at
    the cut (plus a constant) over one L's converged rows; ``r2`` near 1 says the
    variation is the base's state at the cut, carried there by the deployment.
    """
    ok = table[converged(table) & table.entry_reached.astype(bool)]
    y = ok.entry_angle_deg.to_numpy(float)
    a = np.column_stack([np.ones_like(y), ok.base_flight_path_angle_at_cut_deg.to_numpy(float),
                         ok.base_altitude_at_cut_km.to_numpy(float)])
    fit = least_squares(a, y, ("constant_deg", "d_entry_deg_per_fpa_deg", "d_entry_deg_per_km"))
    coef = fit.coefficients
    r2 = 1 - np.sum(fit.residuals**2) / np.sum((y - y.mean()) ** 2)
    dip = ok.loc[ok.entry_angle_deg.idxmax()]
    return {"dip_nu0_deg": float(dip.nu0_deg), "dip_entry_angle_deg": float(dip.entry_angle_deg),
            "dip_nu_cut_deg": float(dip.true_anomaly_at_cut_deg),
            "dip_nu_lock_deg": float(dip.true_anomaly_at_lock_deg),
            "deployment_over_half_period": float(dip.deployment_time_s / dip.half_period_s),
            "deployment_and_swing_over_half_period": float((dip.deployment_time_s + dip.swing_time_s)
                                                           / dip.half_period_s),
            "r2": float(r2), "d_entry_deg_per_fpa_deg": float(coef[1]), "d_entry_deg_per_km": float(coef[2]),
            "spread_deg": float(y.max() - y.min())}


_ANOMALY_COLUMNS = ["length_m", "nu0_deg", "entry_angle_deg", "entry_speed_km_s", "theta_K_deg",
                    "deployment_time_s", "half_period_s", "swing_time_s", "true_anomaly_at_lock_deg",
                    "true_anomaly_at_cut_deg", "base_altitude_at_cut_km",
                    "base_flight_path_angle_at_cut_deg", "T2_N", "r_n_m", "entry_reached", "status",
                    "iterations", "residual_norm", "start", "wall_time_s", "reason"]


@study("elliptic_anomaly", "Entry angle vs true anomaly at the start, 400 x 382 km orbit (fig. 9)",
       "Ishkov & Sheynikov 2009, section 2, fig. 9",
       lowest_orbit_km=ANOMALY_PERIGEE_KM)
def elliptic_anomaly(ctx: StudyContext) -> StudyOutput:
    lengths = QUICK_ANOMALY["lengths_m"] if ctx.quick else ANOMALY_LENGTHS_M
    anomalies = list(QUICK_ANOMALY["anomalies_deg"] if ctx.quick else ANOMALIES_DEG)
    cases = [{"length_m": L, "anomalies_deg": anomalies} for L in lengths]
    records = ctx.map(_anomaly_case, cases, desc="elliptic_anomaly")
    rows = [row for c, rec in zip(cases, records)
            for row in _rows(rec, {"length_m": c["length_m"]}, "nu0_deg", c["anomalies_deg"])]
    table = _table(rows, _ANOMALY_COLUMNS)
    fig, (ax1, ax2) = figure(ncols=2, width=11)
    explain = []
    ratio = table.deployment_time_s / table.half_period_s
    for L, part in table.groupby("length_m"):
        ax1.plot(part.nu0_deg, _converged_only(part, "entry_angle_deg"), "o-", ms=3,
                 color=LENGTH_COLORS(L / 1e3), label=f"$L$ = {L / 1e3:g} km")
        ax2.plot(part.nu0_deg, _converged_only(part, ratio[part.index]), "o-", ms=3,
                 color=LENGTH_COLORS(L / 1e3), label=f"L = {L / 1e3:g} km")
        if converged(part).sum() >= 4:
            explain.append({"length_m": L, **dip_explanation(part)})
    ax2.axhline(1.0, color="k", lw=0.8)
    mark_failed(ax1, table.nu0_deg, table.entry_angle_deg, converged(table))  # after the curves
    mark_failed(ax2, table.nu0_deg, ratio, converged(table))
    ax1.set(xlabel=axis_label("nu0_deg"), ylabel=axis_label("entry_angle_deg"),
            title=f"Entry angle, orbit {ANOMALY_PERIGEE_KM:.0f} x {ANOMALY_APOGEE_KM:.0f} km")
    ax2.set(xlabel=axis_label("nu0_deg"), ylabel="deployment time / half period",
            title="Deployment time against the half period")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    legend_below(fig, [ax1], ncols=5)
    caption(fig, "Entry angle by the true anomaly at the start of deployment on a "
                 f"{ANOMALY_PERIGEE_KM:.0f} x {ANOMALY_APOGEE_KM:.0f} km orbit (fig. 9), and the deployment "
                 "time over half the orbital "
                 "period, the ratio near 1 the paper gives as the explanation of the dip, for each tether "
                 "length L")
    dips = pd.DataFrame(explain)
    lines = [f"Cases: {len(table)}, not converged: {int((~converged(table)).sum())}; "
             "each L is one path continued from neighbour to neighbour (0 and 360 deg solve the same "
             "orbit: their agreement is a check)."]
    for d in explain:
        lines.append(
            f"- L = {d['length_m'] / 1e3:g} km: shallowest entry {d['dip_entry_angle_deg']:.3f} deg at "
            f"nu0 = {d['dip_nu0_deg']:.0f} deg (lock at nu = {d['dip_nu_lock_deg']:.0f}, cut at "
            f"{d['dip_nu_cut_deg']:.0f} deg); deployment / half period = "
            f"{d['deployment_over_half_period']:.2f} (with the swing "
            f"{d['deployment_and_swing_over_half_period']:.2f}); spread {d['spread_deg']:.3f} deg, of "
            "which the "
            f"base's flight-path angle and altitude at the cut explain R^2 = {d['r2']:.4f}.")
    if explain:
        d = explain[0]
        from_perigee = abs((d["dip_nu_cut_deg"] + 180.0) % 360.0 - 180.0)
        alone, total = d["deployment_over_half_period"], d["deployment_and_swing_over_half_period"]
        closer = "deployment plus swing" if abs(total - 1) < abs(alone - 1) else "the deployment alone"
        lines.append(
            f"Reading (L = {d['length_m'] / 1e3:g} km): per km of base altitude at the cut the entry "
            f"angle changes by {d['d_entry_deg_per_km']:+.4f} deg, per deg of the base's flight-path angle "
            f"by {d['d_entry_deg_per_fpa_deg']:+.3f} deg. The shallowest entry "
            f"(nu0 = {d['dip_nu0_deg']:.0f} deg) "
            f"has its cut {from_perigee:.0f} deg of anomaly from perigee "
            f"(closer to {'perigee than to apogee' if from_perigee < 90 else 'apogee than to perigee'}). "
            f"There the deployment alone lasts {alone:.2f} half orbits and deployment plus swing "
            f"{total:.2f}: "
            f"{closer} is the nearer to the paper's 'deployment about half an orbit'. "
            "Expected from the paper, not checked here: the dip near nu0 = 180 deg.")
    tables = {"elliptic_anomaly": table}
    done = f"{int(converged(table).sum())}/{len(table)} cases converged"
    verdict, key_numbers = f"{done}; too few to find the dip", []
    if len(dips):
        tables["elliptic_anomaly_dip"] = dips
        d = explain[0]
        verdict = (f"{done}; shallowest entry at nu0 = "
                   f"{d['dip_nu0_deg']:.0f} deg (L = {d['length_m'] / 1e3:g} km), deployment / half period "
                   f"{d['deployment_over_half_period']:.2f} there; the base's state at the cut explains "
                   f"R^2 = {d['r2']:.3f} of the variation")
        key_numbers = [(f"shallowest entry, L = {d['length_m'] / 1e3:g} km",
                        f"nu0 = {d['dip_nu0_deg']:.0f} deg", "near 180 deg (fig. 9)"),
                       ("deployment / half period there", f"{d['deployment_over_half_period']:.2f}",
                        "about 1 ('half an orbit')")]
    return StudyOutput(tables=tables, figures={"elliptic_anomaly": fig}, cases=rows, verdict=verdict,
                       key_numbers=key_numbers, summary="\n".join(lines))
