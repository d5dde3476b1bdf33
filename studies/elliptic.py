"""Elliptic base orbits and the elastic tether: section 2 of Ishkov & Sheynikov 2009.

``elliptic_sma`` (fig. 8)
    Entry angle against the semi-major-axis altitude for e = 0.13, 0.23, 0.30, a
    30 km tether and the true anomaly at the start of deployment 150 and 330 deg,
    beside the circular orbit of radius equal to the semi-minor axis (dashed).  An
    orbit whose perigee lies inside the interface (or the Earth) is refused by the
    model: its row is kept and says so.
``elliptic_anomaly`` (fig. 9)
    Entry angle against the true anomaly at the start, 0-360 deg, for the orbit of
    400 km apogee and 382 km perigee and several L, each L one path continued from
    neighbour to neighbour along the anomaly; with the deployment time beside half
    the orbital period and the base's state at the cut, to test the paper's
    explanation of the dip near 180 deg.
``elastic_effect``
    Inextensible against elastic tether (:mod:`models.elastic`) for the Table 1
    cases at the paper's lengths: theta_K, the entry angle and speed, the stretch.

:func:`orbit_problem` builds the problem of one case from the command line's
orbit options; :func:`cut_state` gives the base's state at the cut.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from models import orbits
from models.deorbit import DeorbitProblem
from models.elastic import ElasticDeorbitProblem, frequency, tension
from models.orbits import KeplerOrbit
from models.scenario import Scenario
from ocp.relay import RelayOptions, solve_relay
from studies.deorbit import TABLE1
from studies.plotting import figure, mark_failed
from studies.registry import StudyContext, StudyOutput, study

TETHERS = ("rigid", "elastic")

ELASTIC_OPTIONS = RelayOptions(steps_per_phase=1200)
"""RK4 steps for the elastic tether: h sigma <= about 1 at r0 (sigma = 0.64 rad/s for the
default E S at r0 = 3 km, phase 1 about 1900 s); 600 steps give the same theta_K to 1e-9 deg,
300 are unstable (h sigma > 2.8)."""

SMA_ECCENTRICITIES = (0.13, 0.23, 0.30)
SMA_ANOMALIES_DEG = (150.0, 330.0)
SMA_LENGTH_M = 30000.0
SMA_ALTITUDES_KM = tuple(float(h) for h in range(250, 3501, 50))
QUICK_SMA = {"eccentricities": (0.13,), "altitudes_km": (300.0, 1150.0, 1200.0, 1250.0)}

ANOMALY_PERIGEE_KM, ANOMALY_APOGEE_KM = 382.0, 400.0
ANOMALY_LENGTHS_M = (28000.0, 30000.0, 31200.0, 34000.0)
ANOMALIES_DEG = tuple(float(v) for v in range(0, 361, 10))
QUICK_ANOMALY = {"lengths_m": (31200.0,), "anomalies_deg": (0.0, 90.0, 180.0, 270.0, 360.0)}


# --- one case ------------------------------------------------------------------------


def orbit_problem(scenario: Scenario, *, altitude_km=None, perigee_km=None, apogee_km=None,
                  true_anomaly_deg=0.0, tether="rigid") -> DeorbitProblem:
    """The deorbit problem of a circular (``altitude_km``) or elliptic (perigee, apogee) base orbit.

    Parameters
    ----------
    scenario : Scenario
    altitude_km : float, optional
        Circular orbit altitude, km; give either it or both ``perigee_km`` and ``apogee_km``.
    perigee_km, apogee_km : float, optional
        Perigee and apogee altitudes above the scenario's Earth radius, km.
    true_anomaly_deg : float
        True anomaly of the base at the start of deployment, deg, in [-360, 360].
    tether : {"rigid", "elastic"}
        Inextensible tether (:mod:`models.tether`) or elastic (:mod:`models.elastic`).

    Raises
    ------
    ValueError
        naming the parameter: both or neither orbit forms, a non-finite value, apogee
        below perigee, an unknown tether, or a perigee inside the interface.
    """
    if tether not in TETHERS:
        raise ValueError(f"tether must be one of {TETHERS}, got {tether!r}")
    if not (np.isfinite(true_anomaly_deg) and -360.0 <= true_anomaly_deg <= 360.0):
        raise ValueError(f"true_anomaly_deg must lie in [-360, 360], got {true_anomaly_deg}")
    elliptic = perigee_km is not None or apogee_km is not None
    if (altitude_km is None) == (not elliptic) or (elliptic and (perigee_km is None or apogee_km is None)):
        raise ValueError("give either altitude_km (circular orbit) or both perigee_km and apogee_km")
    for name, value in (("altitude_km", altitude_km), ("perigee_km", perigee_km), ("apogee_km", apogee_km)):
        if value is not None and not np.isfinite(value):
            raise ValueError(f"{name} must be a finite altitude in km, got {value}")
    if elliptic and apogee_km < perigee_km:
        raise ValueError(f"apogee_km = {apogee_km} must be >= perigee_km = {perigee_km}")
    cls = ElasticDeorbitProblem if tether == "elastic" else DeorbitProblem
    if not elliptic:
        problem = cls.circular(scenario, float(altitude_km))
        return cls(problem.scenario, problem.orbit, float(np.radians(true_anomaly_deg)))
    orbit = KeplerOrbit(scenario.earth_radius + 1e3 * perigee_km, scenario.earth_radius + 1e3 * apogee_km,
                        scenario.mu_earth_m3_s2)
    return cls(scenario, orbit, float(np.radians(true_anomaly_deg)))


def cut_state(problem: DeorbitProblem, solution) -> dict:
    """The base's true anomaly, radius, altitude and flight-path angle at the cut (and the anomaly at the lock)."""
    o = problem.orbit
    e, p, mu = o.eccentricity, o.focal_parameter, problem.scenario.mu_earth_m3_s2
    nu = solution.trajectory["nu"]
    nu_cut = float(nu[-1])
    radius = float(orbits.radius(nu_cut, e, p))
    gamma = float(np.arctan2(float(orbits.radial_speed(nu_cut, e, p, mu)),
                             radius * float(orbits.orbital_rate(nu_cut, e, p, mu))))
    i_lock = 2 * (len(nu) - 1) // 3  # the three phases have equally many RK4 steps
    return {"true_anomaly_at_lock_deg": float(np.degrees(nu[i_lock]) % 360),
            "true_anomaly_at_cut_deg": float(np.degrees(nu_cut) % 360),
            "base_radius_at_cut_km": radius / 1e3,
            "base_altitude_at_cut_km": (radius - problem.scenario.earth_radius) / 1e3,
            "base_flight_path_angle_at_cut_deg": float(np.degrees(gamma))}


def relay_options(problem) -> RelayOptions:
    """Relay method settings for the problem's tether model (the elastic one needs fine steps)."""
    return ELASTIC_OPTIONS if isinstance(problem, ElasticDeorbitProblem) else RelayOptions()


def _record(problem, length_m, guess=None) -> tuple[dict, object]:
    """Relay solve of one case, flattened with the orbit and the cut; (record, solution)."""
    s = problem.scenario
    sol = solve_relay(problem, length_m, guess=guess, options=relay_options(problem))
    rec = {k: (float(v) if isinstance(v, np.floating) else v) for k, v in sol.summary().items()}
    rec["release_altitude_km"] = (sol.release_radius_m - s.earth_radius) / 1e3
    rec.update(cut_state(problem, sol))
    rec["half_period_s"] = problem.orbit.period / 2
    return rec, sol


def _refused(reason: str) -> dict:
    return {"orbit_valid": False, "refused": True, "converged": False, "entry_reached": False,
            "reason": reason}


def _path(problem_of, length_m, keys, *, continuation=True) -> list[dict]:
    """Solve the problems ``problem_of(key)`` in order, each from its left neighbour's answer.

    A refused orbit gives a row saying why; a failed warm start is retried cold, and
    after the pass a failed point once more from its right neighbour.
    """
    rows, sols = [], []
    for key in keys:
        try:
            problem = problem_of(key)
            problem.check_length(length_m)
        except ValueError as exc:
            rows.append(_refused(f"orbit refused: {exc}"))
            sols.append(None)
            continue
        left = next((s for s in reversed(sols) if s is not None), None) if continuation else None
        start, attempts = time.perf_counter(), 0
        for source, guess in (("left", left), ("cold", None)):
            if source == "left" and guess is None:
                continue
            attempts += 1
            rec, sol = _record(problem, length_m, guess)
            if sol.converged:
                break
        rec.update(orbit_valid=True, start=source, attempts=attempts,
                   case_wall_time_s=time.perf_counter() - start)
        rows.append(rec)
        sols.append(sol if sol.converged else None)
    for i in range(len(keys) - 2, -1, -1):
        if rows[i]["orbit_valid"] and sols[i] is None and sols[i + 1] is not None:
            rec, sol = _record(problem_of(keys[i]), length_m, sols[i + 1])
            if sol.converged:
                rows[i] = {**rec, "orbit_valid": True, "start": "right", "attempts": rows[i]["attempts"] + 1,
                           "case_wall_time_s": rows[i]["case_wall_time_s"] + rec["wall_time_s"]}
                sols[i] = sol
    return rows


def _all_converged(rows) -> bool:
    return all(r["converged"] for r in rows if r["orbit_valid"])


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
        return orbit_problem(s, perigee_km=perigee_km, apogee_km=apogee_km, true_anomaly_deg=case["nu0_deg"])

    def circular(h_km):
        b_km = ((s.earth_radius + 1e3 * h_km) * np.sqrt(1 - e**2) - s.earth_radius) / 1e3
        if b_km <= s.interface_altitude_km:
            raise ValueError(f"circular orbit of radius b at {b_km:.0f} km is not above the interface "
                             f"({s.interface_altitude_km} km)")
        return orbit_problem(s, altitude_km=b_km)

    rows = _path(circular if case["nu0_deg"] is None else elliptic, SMA_LENGTH_M, case["altitudes_km"])
    for h, r in zip(case["altitudes_km"], rows):
        r["sma_altitude_km"] = h
    return {"converged": _all_converged(rows), "rows": rows}


def _rows(record: dict, keys: dict) -> list[dict]:
    """The rows of a path record, each with the path's keys; a raised case gives its reason."""
    rows = record.get("rows") or [{"orbit_valid": False, "converged": False, "entry_reached": False,
                                   "reason": record.get("reason", "case failed")}]
    return [{**keys, **r} for r in rows]


_SMA_COLUMNS = ["eccentricity", "nu0_deg", "sma_altitude_km", "orbit_valid", "entry_reached",
                "entry_angle_deg", "entry_speed_km_s", "theta_K_deg", "T2_N", "r_n_m",
                "deployment_time_s", "half_period_s", "true_anomaly_at_cut_deg",
                "base_altitude_at_cut_km", "base_flight_path_angle_at_cut_deg", "converged",
                "iterations", "residual_norm", "start", "reason"]


def _table(rows: list[dict], columns: list[str]) -> pd.DataFrame:
    return pd.DataFrame(rows).reindex(columns=columns)


def perigee_limit_km(scenario: Scenario, eccentricity: float, radius_m: float) -> float:
    """Semi-major-axis altitude (km) above which the perigee a (1 - e) lies above ``radius_m``."""
    return (radius_m / (1 - eccentricity) - scenario.earth_radius) / 1e3


def _converged_only(part: pd.DataFrame, column) -> pd.Series:
    """The column (name or Series) where the row converged, NaN elsewhere (a gap in a line plot)."""
    values = part[column] if isinstance(column, str) else column
    return values.astype(float).where(part.converged.astype(bool))


@study("elliptic_sma", "Entry angle vs semi-major-axis altitude on elliptic orbits (fig. 8)",
       "Ishkov & Sheynikov 2009, section 2, fig. 8")
def elliptic_sma(ctx: StudyContext) -> StudyOutput:
    grid = QUICK_SMA if ctx.quick else {"eccentricities": SMA_ECCENTRICITIES, "altitudes_km": SMA_ALTITUDES_KM}
    heights = list(grid["altitudes_km"])
    cases = [{"eccentricity": e, "nu0_deg": nu0, "altitudes_km": heights}
             for e in grid["eccentricities"] for nu0 in (*SMA_ANOMALIES_DEG, None)]
    records = ctx.map(_sma_case, cases, desc="elliptic_sma")
    rows = [row for c, rec in zip(cases, records)
            for row in _rows(rec, {"eccentricity": c["eccentricity"], "nu0_deg": c["nu0_deg"]})]
    table = _table(rows, _SMA_COLUMNS)
    table["orbit"] = np.where(table.nu0_deg.isna(), "circular, radius b", "elliptic")
    fig, ax = figure(width=7, height=4.5)
    for (e, nu0), part in table.groupby(["eccentricity", table.nu0_deg.fillna(-1)]):
        style = "d--" if nu0 < 0 else ("o-" if nu0 == SMA_ANOMALIES_DEG[0] else "s-")
        label = f"e = {e}, " + ("circular r = b" if nu0 < 0 else f"nu0 = {nu0:.0f} deg")
        ax.plot(part.sma_altitude_km, _converged_only(part, "entry_angle_deg"), style, ms=3, label=label)
    valid = table[table.orbit_valid.astype(bool)]
    mark_failed(ax, valid.sma_altitude_km, valid.entry_angle_deg, valid.converged)  # after the curves
    ax.set(xlabel="semi-major-axis altitude, km", ylabel="entry angle, deg",
           title=f"L = {SMA_LENGTH_M / 1e3:.0f} km (missing: orbit refused or no entry)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    valid = table[table.orbit_valid.astype(bool)]
    entered = valid[valid.entry_reached.astype(bool)]
    lines = [f"Rows: {len(table)}; orbit refused (perigee inside the interface or the Earth): "
             f"{int((~table.orbit_valid.astype(bool)).sum())}; solved: {len(valid)}, "
             f"not converged: {int((~valid.converged.astype(bool)).sum())}; capsule reaches the "
             f"interface: {len(entered)}."]
    for (e, nu0), part in entered.groupby(["eccentricity", entered.nu0_deg.fillna(-1)]):
        what = "circular r = b" if nu0 < 0 else f"nu0 = {nu0:.0f} deg"
        lines.append(f"- e = {e}, {what}: entry at a-altitudes {part.sma_altitude_km.min():.0f}-"
                     f"{part.sma_altitude_km.max():.0f} km, angle {part.entry_angle_deg.min():.2f} to "
                     f"{part.entry_angle_deg.max():.2f} deg.")
    s = ctx.scenario
    eccs = sorted(table.eccentricity.unique())
    interface_km = {e: perigee_limit_km(s, e, s.interface_radius) for e in eccs}
    earth_km = {e: perigee_limit_km(s, e, s.earth_radius) for e in eccs}
    lowest = {e: valid[(valid.eccentricity == e) & valid.nu0_deg.notna()].sma_altitude_km.min() for e in eccs}
    lines.append(
        f"The perigee a (1 - e) of an elliptic orbit is above the {s.interface_altitude_km:g} km interface only "
        "from a-altitudes of " + ", ".join(f"{interface_km[e]:.0f} km (e = {e:g})" for e in eccs)
        + " and above the Earth from " + ", ".join(f"{earth_km[e]:.0f} km" for e in eccs)
        + "; the lowest elliptic a-altitude solved on this grid: "
        + ", ".join(f"{lowest[e]:.0f} km" if np.isfinite(lowest[e]) else "none" for e in eccs)
        + ". The paper's curves at lower a-altitudes (expected from the paper, not checked here) would "
        "need base orbits whose perigee is inside the interface.")
    return StudyOutput(tables={"elliptic_sma": table}, figures={"elliptic_sma": fig},
                       cases=rows, summary="\n".join(lines))


# --- elliptic_anomaly (fig. 9) ----------------------------------------------------------


def anomaly_path(scenario: Scenario, length_m: float, anomalies_deg, *, continuation=True,
                 tether="rigid") -> list[dict]:
    """Relay cases along the true anomaly at the start on the 382 x 400 km orbit, in order."""
    def problem_of(nu0):
        return orbit_problem(scenario, perigee_km=ANOMALY_PERIGEE_KM, apogee_km=ANOMALY_APOGEE_KM,
                             true_anomaly_deg=nu0, tether=tether)
    rows = _path(problem_of, length_m, list(anomalies_deg), continuation=continuation)
    for nu0, r in zip(anomalies_deg, rows):
        r["nu0_deg"] = nu0
    return rows


def _anomaly_case(scenario_dict: dict, case: dict) -> dict:
    rows = anomaly_path(Scenario(**scenario_dict), case["length_m"], case["anomalies_deg"])
    return {"converged": _all_converged(rows), "rows": rows}


def dip_explanation(table: pd.DataFrame) -> dict:
    """Where the entry is shallowest along the anomaly, and what explains the variation.

    Least squares of the entry angle on the base's flight-path angle and altitude at
    the cut (plus a constant) over one L's converged rows; ``r2`` near 1 says the
    variation is the base's state at the cut, carried there by the deployment.
    """
    ok = table[table.converged.astype(bool) & table.entry_reached.astype(bool)]
    y = ok.entry_angle_deg.to_numpy(float)
    a = np.column_stack([np.ones_like(y), ok.base_flight_path_angle_at_cut_deg.to_numpy(float),
                         ok.base_altitude_at_cut_km.to_numpy(float)])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r2 = 1 - np.sum((y - a @ coef) ** 2) / np.sum((y - y.mean()) ** 2)
    dip = ok.loc[ok.entry_angle_deg.idxmax()]
    return {"dip_nu0_deg": float(dip.nu0_deg), "dip_entry_angle_deg": float(dip.entry_angle_deg),
            "dip_nu_cut_deg": float(dip.true_anomaly_at_cut_deg),
            "dip_nu_lock_deg": float(dip.true_anomaly_at_lock_deg),
            "deployment_over_half_period": float(dip.deployment_time_s / dip.half_period_s),
            "deployment_and_swing_over_half_period": float((dip.deployment_time_s + dip.swing_time_s)
                                                           / dip.half_period_s),
            "r2": float(r2), "d_entry_per_fpa": float(coef[1]), "d_entry_per_km": float(coef[2]),
            "spread_deg": float(y.max() - y.min())}


_ANOMALY_COLUMNS = ["length_m", "nu0_deg", "entry_angle_deg", "entry_speed_km_s", "theta_K_deg",
                    "deployment_time_s", "half_period_s", "swing_time_s", "true_anomaly_at_lock_deg",
                    "true_anomaly_at_cut_deg", "base_altitude_at_cut_km",
                    "base_flight_path_angle_at_cut_deg", "T2_N", "r_n_m", "entry_reached", "converged",
                    "iterations", "residual_norm", "start", "wall_time_s", "reason"]


@study("elliptic_anomaly", "Entry angle vs true anomaly at the start, 400 x 382 km orbit (fig. 9)",
       "Ishkov & Sheynikov 2009, section 2, fig. 9")
def elliptic_anomaly(ctx: StudyContext) -> StudyOutput:
    lengths = QUICK_ANOMALY["lengths_m"] if ctx.quick else ANOMALY_LENGTHS_M
    anomalies = list(QUICK_ANOMALY["anomalies_deg"] if ctx.quick else ANOMALIES_DEG)
    cases = [{"length_m": L, "anomalies_deg": anomalies} for L in lengths]
    records = ctx.map(_anomaly_case, cases, desc="elliptic_anomaly")
    rows = [row for c, rec in zip(cases, records) for row in _rows(rec, {"length_m": c["length_m"]})]
    table = _table(rows, _ANOMALY_COLUMNS)
    fig, (ax1, ax2) = figure(ncols=2, width=11)
    explain = []
    ratio = table.deployment_time_s / table.half_period_s
    for L, part in table.groupby("length_m"):
        ax1.plot(part.nu0_deg, _converged_only(part, "entry_angle_deg"), "o-", ms=3, label=f"L = {L / 1e3:g} km")
        ax2.plot(part.nu0_deg, _converged_only(part, ratio[part.index]), "o-", ms=3, label=f"L = {L / 1e3:g} km")
        if part.converged.astype(bool).sum() >= 4:
            explain.append({"length_m": L, **dip_explanation(part)})
    ax2.axhline(1.0, color="k", lw=0.8)
    mark_failed(ax1, table.nu0_deg, table.entry_angle_deg, table.converged)  # after the curves
    mark_failed(ax2, table.nu0_deg, ratio, table.converged)
    ax1.set(xlabel="true anomaly at the start of deployment, deg", ylabel="entry angle, deg",
            title=f"orbit {ANOMALY_PERIGEE_KM:.0f} x {ANOMALY_APOGEE_KM:.0f} km")
    ax2.set(xlabel="true anomaly at the start of deployment, deg",
            ylabel="deployment time / half orbital period", title="the paper's explanation: ratio near 1?")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    dips = pd.DataFrame(explain)
    lines = [f"Cases: {len(table)}, not converged: {int((~table.converged.astype(bool)).sum())}; "
             "each L is one path continued from neighbour to neighbour (0 and 360 deg solve the same "
             "orbit: their agreement is a check)."]
    for d in explain:
        lines.append(
            f"- L = {d['length_m'] / 1e3:g} km: shallowest entry {d['dip_entry_angle_deg']:.3f} deg at "
            f"nu0 = {d['dip_nu0_deg']:.0f} deg (lock at nu = {d['dip_nu_lock_deg']:.0f}, cut at "
            f"{d['dip_nu_cut_deg']:.0f} deg); deployment / half period = "
            f"{d['deployment_over_half_period']:.2f} (with the swing "
            f"{d['deployment_and_swing_over_half_period']:.2f}); spread {d['spread_deg']:.3f} deg, of which the "
            f"base's flight-path angle and altitude at the cut explain R^2 = {d['r2']:.4f}.")
    if explain:
        d = explain[0]
        from_perigee = abs((d["dip_nu_cut_deg"] + 180.0) % 360.0 - 180.0)
        alone, total = d["deployment_over_half_period"], d["deployment_and_swing_over_half_period"]
        closer = "deployment plus swing" if abs(total - 1) < abs(alone - 1) else "the deployment alone"
        lines.append(
            f"Reading (L = {d['length_m'] / 1e3:g} km): per km of base altitude at the cut the entry "
            f"angle changes by {d['d_entry_per_km']:+.4f} deg, per deg of the base's flight-path angle "
            f"by {d['d_entry_per_fpa']:+.3f} deg. The shallowest entry (nu0 = {d['dip_nu0_deg']:.0f} deg) "
            f"has its cut {from_perigee:.0f} deg of anomaly from perigee "
            f"({'closer to perigee than to apogee' if from_perigee < 90 else 'closer to apogee than to perigee'}). "
            f"There the deployment alone lasts {alone:.2f} half orbits and deployment plus swing {total:.2f}: "
            f"{closer} is the nearer to the paper's 'deployment about half an orbit'. "
            "Expected from the paper, not checked here: the dip near nu0 = 180 deg.")
    tables = {"elliptic_anomaly": table}
    if len(dips):
        tables["elliptic_anomaly_dip"] = dips
    return StudyOutput(tables=tables, figures={"elliptic_anomaly": fig}, cases=rows, summary="\n".join(lines))


# --- elastic_effect ---------------------------------------------------------------------


def _elastic_case(scenario_dict: dict, case: dict) -> dict:
    """One Table 1 row with the rigid and the elastic tether (and the elastic one at half the steps)."""
    s = Scenario(**scenario_dict)
    rigid = orbit_problem(s, altitude_km=case["altitude_km"])
    elastic = orbit_problem(s, altitude_km=case["altitude_km"], tether="elastic")
    rec_r, sol_r = _record(rigid, case["length_m"])
    rec_e, sol_e = _record(elastic, case["length_m"], guess=sol_r if sol_r.converged else None)
    coarse = solve_relay(elastic, case["length_m"], guess=sol_e if sol_e.converged else None,
                         options=RelayOptions(steps_per_phase=ELASTIC_OPTIONS.steps_per_phase // 2))
    nan = float("nan")
    if sol_e.converged:
        x = sol_e.trajectory["x"]
        stretch = x[:, 5] - x[:, 2]
        force = np.asarray(tension()(x.T, elastic.params)).ravel()
        tether_state = {"min_stretch_m": float(stretch.min()), "stretch_at_cut_m": float(stretch[-1]),
                        "max_elastic_tension_N": float(force.max()), "slack_fraction": float(np.mean(stretch <= 0))}
    else:
        tether_state = dict.fromkeys(("min_stretch_m", "stretch_at_cut_m", "max_elastic_tension_N",
                                      "slack_fraction"), nan)
    step_ok = sol_e.converged and coarse.converged
    return {
        **case, "converged": bool(sol_r.converged and step_ok),
        "reason": f"rigid: {rec_r['reason']}; elastic: {rec_e['reason']}; "
                  f"elastic at half the steps: {coarse.reason}",
        "rigid": rec_r, "elastic": rec_e, **tether_state,
        "sigma_at_r0_rad_s": frequency(s.r0_m, s),
        "step_check_converged": bool(coarse.converged),
        "step_check_theta_K_deg": float(np.degrees(coarse.theta_K - sol_e.theta_K)) if step_ok else nan,
        "step_check_entry_deg": (coarse.entry.flight_path_angle_deg - sol_e.entry.flight_path_angle_deg
                                 if step_ok else nan),
    }


@study("elastic_effect", "Inextensible vs elastic tether for the Table 1 cases",
       "Ishkov & Sheynikov 2009, eq. (1) lines 5-6, Table 1")
def elastic_effect(ctx: StudyContext) -> StudyOutput:
    rows = TABLE1.iloc[[3]] if ctx.quick else TABLE1
    cases = [{"length_m": float(r.length_m), "altitude_km": float(r.altitude_km)} for r in rows.itertuples()]
    records = ctx.map(_elastic_case, cases, desc="elastic_effect")
    out = []
    for c, rec in zip(cases, records):
        r, e = rec.get("rigid", {}), rec.get("elastic", {})
        out.append({
            **c, "theta_K_rigid_deg": r.get("theta_K_deg"), "theta_K_elastic_deg": e.get("theta_K_deg"),
            "d_theta_K_deg": _diff(e, r, "theta_K_deg"),
            "entry_angle_rigid_deg": r.get("entry_angle_deg"), "entry_angle_elastic_deg": e.get("entry_angle_deg"),
            "d_entry_angle_deg": _diff(e, r, "entry_angle_deg"),
            "d_entry_speed_m_s": None if _diff(e, r, "entry_speed_km_s") is None
            else 1e3 * _diff(e, r, "entry_speed_km_s"),
            "d_T2_N": _diff(e, r, "T2_N"), "stretch_at_cut_m": rec.get("stretch_at_cut_m"),
            "min_stretch_m": rec.get("min_stretch_m"), "slack_fraction": rec.get("slack_fraction"),
            "max_elastic_tension_N": rec.get("max_elastic_tension_N"),
            "step_check_theta_K_deg": rec.get("step_check_theta_K_deg"),
            "step_check_entry_deg": rec.get("step_check_entry_deg"),
            "step_check_converged": rec.get("step_check_converged"),
            "converged": bool(rec.get("converged")), "reason": rec.get("reason"),
        })
    table = pd.DataFrame(out)
    s = ctx.scenario
    ok = table[table.converged]
    summary = "\n".join([
        f"Elastic tether: E S = {s.tether_axial_stiffness_N:g} N, zeta = {s.tether_damping_ratio:g}; "
        f"{ELASTIC_OPTIONS.steps_per_phase} RK4 steps per phase (step_check_*: the change at half of them).",
        f"Over {len(ok)} converged of {len(table)} cases: max |d theta_K| = "
        f"{ok.d_theta_K_deg.abs().max():.2e} deg, max |d entry angle| = {ok.d_entry_angle_deg.abs().max():.2e} "
        f"deg, max |d entry speed| = {ok.d_entry_speed_m_s.abs().max():.2e} m/s.",
        f"Stretch at the cut {ok.stretch_at_cut_m.min():.2f} to {ok.stretch_at_cut_m.max():.2f} m; "
        f"{int((ok.min_stretch_m < 0).sum())} of {len(ok)} cases go slack at some sample (min_stretch_m < 0; "
        f"at most {ok.slack_fraction.max():.1%} of the samples); largest elastic tension "
        f"{ok.max_elastic_tension_N.max():.3f} N. Integrator-error estimate (step_check_*): max |d theta_K| "
        f"{ok.step_check_theta_K_deg.abs().max():.1e} deg, max |d entry angle| "
        f"{ok.step_check_entry_deg.abs().max():.1e} deg.",
        _printed_digits_verdict(ok),
    ]) if len(ok) else "No case converged."
    return StudyOutput(tables={"elastic_effect": table}, cases=records, summary=summary)


PRINTED_RESOLUTION = {"d_entry_angle_deg": 1e-5, "d_entry_speed_m_s": 0.1, "d_T2_N": 1e-5}
"""Last printed digit of Table 1 (entry angle -1.51100 deg, speed 7.7793 km/s, T2 1.60050 N)."""


def _printed_digits_verdict(ok: pd.DataFrame) -> str:
    """Whether the elastic tether changes any Table 1 quantity by half a printed digit or more."""
    parts, visible = [], []
    for col, unit in PRINTED_RESOLUTION.items():
        worst = ok[col].abs().max()
        parts.append(f"{col} {worst:.1e} (half a digit {unit / 2:g})")
        if not worst < unit / 2:
            visible.append(col)
    verdict = ("below half the last digit Table 1 prints, so the inextensible model is accurate to the "
               "paper's digits" if not visible else
               f"visible in the digits Table 1 prints ({', '.join(visible)}), so the inextensible model is "
               "not accurate to the paper's digits")
    return "Elastic minus rigid, max over the converged cases: " + "; ".join(parts) + f": {verdict}."


def _diff(a: dict, b: dict, key: str):
    va, vb = a.get(key), b.get(key)
    return None if va is None or vb is None else float(va) - float(vb)
