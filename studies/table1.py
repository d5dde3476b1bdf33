"""Table 1 and the calibration of the open scenario values; the ``case deorbit`` command.

Reference: Ishkov S.A., Sheynikov I.V. (2009), "Determination of the parameters of
an orbital tether system for the descent of small capsules from orbit", Table 1
and sections 1.3-1.5.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models import entry
from models.deorbit import DeorbitProblem
from models.ishkov2009 import CALIBRATION_ROW, TABLE1, theta_max_fit_deg
from models.scenario import Scenario
from ocp.problems.calibration import calibrate
from ocp.problems.relay import (
    RelayOptions,
    RelaySolution,
    design_length,
    solve_relay,
)
from studies.runner.plotting import axis_label, caption, figure, legend_below, mark_failed
from studies.runner.registry import StudyContext, StudyOutput, converged, records_table, study, time_histories


def deorbit_record(problem: DeorbitProblem, length_m: float | None, guess=None, *,
                   options: RelayOptions = RelayOptions()) -> tuple[dict, RelaySolution]:
    """Solve one case (design mode when ``length_m`` is None); (flat record, solution)."""
    if length_m is None:
        sol = design_length(problem, guess=guess, options=options)
    else:
        sol = solve_relay(problem, length_m, guess=guess, options=options)
    record = sol.summary()
    record["altitude_km"] = (problem.orbit.semi_major_axis - problem.scenario.earth_radius) / 1e3
    return record, sol


def _table1_case(scenario: dict, case: dict) -> dict:
    """One Table 1 row: paper's L, design mode, and the row's own (T1, r0) calibration."""
    scen = Scenario(**scenario)
    problem = DeorbitProblem.circular(scen, case["altitude_km"])
    at_l, sol = deorbit_record(problem, case["length_m"])
    at_l.update(_read_entry(problem, sol))
    design, design_sol = deorbit_record(problem, None)
    cal = calibrate(problem, case["length_m"], case["r_n_m"], case["T2_N"])
    row_cal = {"T1_N": cal.T1_N, "r0_m": cal.r0_m, "status": "converged" if cal.success else "not_converged",
               "reason": cal.reason,
               "solver_status": cal.solve.status, "iterations": cal.solve.iterations,
               "residual_norm": cal.solve.residual_norm}
    if cal.success:  # what the row's own parameter set gives
        own_scen = scen.replace(T1_N=cal.T1_N, r0_m=cal.r0_m)
        own, _ = deorbit_record(DeorbitProblem.circular(own_scen, case["altitude_km"]), case["length_m"])
        if converged(own):
            row_cal.update(theta_K_deg=own["theta_K_deg"], entry_angle_deg=own["entry_angle_deg"],
                           entry_speed_km_s=own["entry_speed_km_s"])
        else:
            row_cal.update(status=own["status"], reason=f"the row's own parameter set: {own['reason']}")
    reasons = [f"{name}: {r['reason']}" for name, r in (("at L", at_l), ("design",
                                                                         design)) if not converged(r)]
    return {"status": "converged" if converged(at_l) and converged(design) else "not_converged",
            "reason": "; ".join(reasons) or "converged", "at_L": at_l, "design": design,
            "calibration": row_cal, "timeseries": time_histories(at_L=sol, design=design_sol)}


def _read_entry(problem: DeorbitProblem, sol: RelaySolution) -> dict:
    """Entry angle and speed under the scenario's reading (models.entry.EntryReading; inertial by default)."""
    if not sol.converged:
        return {"entry_angle_read_deg": np.nan, "entry_speed_read_km_s": np.nan}
    scen, c = problem.scenario, sol.cut
    reading = entry.EntryReading.from_scenario(scen)
    r_e = reading.interface_radius(scen.earth_radius, scen.interface_altitude_km * 1e3)
    cond = entry.entry_conditions(c.radius_m, c.speed_m_s, c.flight_path_angle, scen.mu_earth_m3_s2, r_e)
    angle, speed = reading.read(cond, r_e)
    return {"entry_angle_read_deg": float(np.degrees(angle)), "entry_speed_read_km_s": speed / 1e3}


PART_COLUMNS = {
    "at_L": ("r_n_m", "T2_N", "theta_K_deg", "entry_angle_deg", "entry_speed_km_s", "entry_angle_read_deg",
             "entry_speed_read_km_s", "entry_reached", "status", "reason"),
    "design": ("length_m", "r_n_m", "T2_N", "k", "entry_angle_deg", "entry_speed_km_s", "deployment_time_s",
               "status", "reason"),
    "calibration": ("T1_N", "r0_m", "theta_K_deg", "entry_angle_deg", "status", "reason"),
}
"""The columns the study reads from each part of a Table 1 record (NaN in a failed case's row)."""

CALIBRATION_COLUMNS = ["start_mass_kg", "start_T1_N", "start_r0_m", "capsule_mass_kg", "T1_N", "r0_m",
                       "check_r_n_m", "check_T2_N", "check_theta_K_deg", "check_entry_angle_deg",
                       "check_entry_speed_km_s", "iterations", "residual_norm", "status"]
"""The calibration table's columns (NaN where a start failed)."""


def _part(records: list[dict], key: str) -> pd.DataFrame:
    """One sub-record per case; a case that raised becomes a row marked failed, NaN in its results."""
    return records_table([r.get(key) or {"status": "failed", "reason": r.get("reason", "failed")}
                          for r in records], PART_COLUMNS[key])


def _row_calibration_verdict(per_row: pd.DataFrame) -> str:
    """What the per-row (T1, r0) calibration shows, read off its table."""
    ok = per_row[converged(per_row)]
    bad = per_row[~converged(per_row)]
    text = ("Per-row calibration ((T1, r0) solved for each row's r_n and T2 at the default capsule "
            f"mass): physical for the rows at {ok.altitude_km.tolist()} km")
    if len(bad):
        text += "; not for " + "; ".join(f"{int(r.altitude_km)} km ({r.reason})" for r in bad.itertuples())
    text += (". One parameter set reproduces every row." if per_row_one_set(per_row) else
             ". No single parameter set reproduces every row" + (
                 f" (physical rows: T1 {_span(ok.T1_N, '.4f')} N, r0 {_span(ok.r0_m, '.0f')} m)." if len(ok)
                 else "."))
    return text


def per_row_one_set(per_row: pd.DataFrame) -> bool:
    """Whether every row calibrates to a physical (T1, r0) and they agree within 1 %."""
    ok = per_row[converged(per_row)]
    if len(ok) < len(per_row) or not len(ok):
        return False
    return all((ok[k].max() - ok[k].min()) / abs(ok[k].mean()) < 0.01 for k in ("T1_N", "r0_m"))


@study("table1", "Table 1: relay solutions at the paper's lengths, design mode, per-row calibration",
       "Ishkov & Sheynikov 2009, Table 1",
       lowest_orbit_km=float(TABLE1.altitude_km.min()))
def table1(ctx: StudyContext) -> StudyOutput:
    rows = TABLE1.iloc[[CALIBRATION_ROW]] if ctx.quick else TABLE1
    records = ctx.map(_table1_case, rows.to_dict("records"), desc="table1")
    paper = rows.reset_index(drop=True)
    at_l, design, cal = (_part(records, k) for k in ("at_L", "design", "calibration"))
    compare = pd.DataFrame({
        "altitude_km": paper.altitude_km, "L_m": paper.length_m,
        "r_n_paper_m": paper.r_n_m, "r_n_m": at_l.r_n_m, "d_r_n_m": at_l.r_n_m - paper.r_n_m,
        "d_r_n_pct": 100 * (at_l.r_n_m - paper.r_n_m) / paper.r_n_m,
        "T2_paper_N": paper.T2_N, "T2_N": at_l.T2_N, "d_T2_N": at_l.T2_N - paper.T2_N,
        "d_T2_pct": 100 * (at_l.T2_N - paper.T2_N) / paper.T2_N,
        "theta_K_deg": at_l.theta_K_deg, "theta_max_fit7_deg": theta_max_fit_deg(paper.length_m),
        "entry_angle_paper_deg": paper.entry_angle_deg, "entry_angle_deg": at_l.entry_angle_deg,
        "d_entry_angle_deg": at_l.entry_angle_deg - paper.entry_angle_deg,
        "entry_speed_paper_km_s": paper.entry_speed_km_s, "entry_speed_km_s": at_l.entry_speed_km_s,
        "d_entry_speed_m_s": 1e3 * (at_l.entry_speed_km_s - paper.entry_speed_km_s),
        "entry_angle_read_deg": at_l.entry_angle_read_deg,
        "d_entry_angle_read_deg": at_l.entry_angle_read_deg - paper.entry_angle_deg,
        "d_entry_speed_read_m_s": 1e3 * (at_l.entry_speed_read_km_s - paper.entry_speed_km_s),
        "entry_reached": at_l.entry_reached.eq(True), "status": at_l.status,
    })
    target = ctx.scenario.entry_angle_target_deg
    designed = pd.DataFrame({
        "altitude_km": paper.altitude_km, "L_paper_m": paper.length_m, "L_design_m": design.length_m,
        "d_L_m": design.length_m - paper.length_m, "r_n_m": design.r_n_m, "T2_N": design.T2_N,
        "k": design.k, "entry_angle_deg": design.entry_angle_deg,
        "entry_speed_km_s": design.entry_speed_km_s, "deployment_time_s": design.deployment_time_s,
        "status": design.status,
    })
    per_row = pd.DataFrame({
        "altitude_km": paper.altitude_km, "L_m": paper.length_m, "T1_N": cal.T1_N, "r0_m": cal.r0_m,
        "theta_K_deg": cal.get("theta_K_deg"), "theta_max_fit7_deg": theta_max_fit_deg(paper.length_m),
        "entry_angle_deg": cal.get("entry_angle_deg"), "entry_angle_paper_deg": paper.entry_angle_deg,
        "status": cal.status, "reason": cal.reason,
    })
    fig = _table1_figure(paper, compare, designed, at_l, design, per_row, target)
    n_bad = int((~converged(compare)).sum() + (~converged(designed)).sum())
    summary = "\n".join([
        _scenario_text(ctx.scenario),
        f"At the paper's lengths: max |d entry angle| = {compare.d_entry_angle_deg.abs().max():.3f} deg, "
        f"max |d entry speed| = {compare.d_entry_speed_m_s.abs().max():.1f} m/s, "
        f"max |d T2| = {compare.d_T2_N.abs().max():.3f} N ({compare.d_T2_pct.abs().max():.1f} %), "
        f"max |d r_n| = {compare.d_r_n_m.abs().max():.0f} m ({compare.d_r_n_pct.abs().max():.1f} %).",
        f"Under the scenario's entry reading (models.entry.EntryReading; inertial unless its keys are set): "
        f"d entry angle {compare.d_entry_angle_read_deg.min():.3f} to "
        f"{compare.d_entry_angle_read_deg.max():.3f} deg, max |d entry speed| "
        f"{compare.d_entry_speed_read_m_s.abs().max():.1f} m/s (study entry_hypotheses tests the readings).",
        f"Design mode ({target} deg): max |L_design - L_paper| = {designed.d_L_m.abs().max():.0f} m.",
        _row_calibration_verdict(per_row),
        f"At the paper's lengths the capsule reaches the interface in {int(compare.entry_reached.sum())} "
        f"of {len(compare)} rows.",
        f"Cases not converged: {n_bad}.",
    ])
    ok = compare[converged(compare)]
    at_400 = compare[compare.altitude_km == TABLE1.altitude_km[CALIBRATION_ROW]]
    verdict = (f"entry angle within {ok.d_entry_angle_deg.abs().max():.3f} deg and entry speed within "
               f"{ok.d_entry_speed_m_s.abs().max():.1f} m/s of Table 1 at the paper's lengths "
               f"({len(ok)}/{len(compare)} rows converged); design mode for {target} deg needs L up to "
               f"{designed.d_L_m.abs().max():.0f} m from the printed one; "
               + ("one (T1, r0) reproduces every row" if per_row_one_set(per_row) else
                  "no single (T1, r0) reproduces every row"))
    key_numbers = [(f"entry angle, {int(r.altitude_km)} km, L = {r.L_m:.0f} m",
                    f"{r.entry_angle_deg:.3f} deg", f"{r.entry_angle_paper_deg:.3f} deg")
                   for r in at_400.itertuples()]
    design_400 = designed[designed.altitude_km == TABLE1.altitude_km[CALIBRATION_ROW]]
    key_numbers += [(f"L for {target} deg, {int(r.altitude_km)} km", f"{r.L_design_m:.0f} m",
                     f"{r.L_paper_m:.0f} m") for r in design_400.itertuples()]
    return StudyOutput(
        tables={"table1_at_paper_length": compare, "table1_design": designed,
                "table1_row_calibration": per_row},
        figures={"table1": fig}, cases=records, summary=summary, verdict=verdict, key_numbers=key_numbers,
    )


def _scenario_text(scenario: Scenario) -> str:
    """The scenario's open values, and whether they are the defaults calibrated on Table 1's 400 km row."""
    keys = ("capsule_mass_kg", "T1_N", "r0_m", "interface_altitude_km")
    own = {k: getattr(scenario, k) for k in keys}
    default = {k: getattr(Scenario(), k) for k in keys}
    text = (f"Scenario: capsule {own['capsule_mass_kg']:g} kg, T1 {own['T1_N']:g} N, r0 {own['r0_m']:g} m, "
            f"interface {own['interface_altitude_km']:g} km")
    if own == default:
        return text + f" (the defaults, calibrated on the {int(TABLE1.altitude_km[CALIBRATION_ROW])} km row)."
    changed = ", ".join(k for k in keys if own[k] != default[k])
    return text + f" (overridden: {changed}; not the calibrated defaults)."


def _span(values: pd.Series, fmt: str) -> str:
    """'a-b' of a column, or 'a' when every value is the same."""
    lo, hi = format(values.min(), fmt), format(values.max(), fmt)
    return lo if lo == hi else f"{lo}-{hi}"


def _versus_paper(ax, x, paper, ours, failed_ok, ylabel, title, ours_label="this package at the paper's L"):
    ax.plot(x, paper, "ks--", label="paper, Table 1")
    ax.plot(x, ours, "o-", color="C0", label=ours_label)
    mark_failed(ax, x, ours, failed_ok)
    ax.set(xlabel=axis_label("altitude_km"), ylabel=ylabel, title=title)
    ax.grid(alpha=0.3)


def _table1_figure(paper, compare, designed, at_l, design, per_row, target):
    """Four panels against altitude: L for the target angle, entry angle, T2 and r_n, each beside Table 1."""
    fig, axes = figure(nrows=2, ncols=2, height=2.2)
    h = paper.altitude_km
    _versus_paper(axes[0], h, paper.length_m / 1e3, design.length_m / 1e3, converged(design),
                  axis_label("length_m", "km"), "Length for the target angle", f"design mode, {target} deg")
    _versus_paper(axes[1], h, paper.entry_angle_deg, at_l.entry_angle_deg, converged(at_l),
                  axis_label("entry_angle_deg"), "Entry angle at the interface")
    axes[1].plot(h, per_row.entry_angle_deg.astype(float), "v:", color="C2", label="per-row ($T_1$, $r_0$)")
    mark_failed(axes[1], h, per_row.entry_angle_deg.astype(float), converged(per_row),
                label="per-row: no physical ($T_1$, $r_0$)")
    _versus_paper(axes[2], h, paper.T2_N, at_l.T2_N, converged(at_l), axis_label("T2_N"),
                  "Second-stage tension")
    _versus_paper(axes[3], h, paper.r_n_m / 1e3, at_l.r_n_m / 1e3, converged(at_l), axis_label("r_n_m", "km"),
                  "Switch length")
    legend_below(fig, axes, ncols=3)
    return caption(fig, "Table 1 against this package by orbit altitude: the tether length that gives the "
                        "target "
                        "entry angle, and the entry angle, second-stage tension T2 and switch length r_n at "
                        "the "
                        "paper's lengths")


def _calibration_case(scenario: dict, case: dict) -> dict:
    scen = Scenario(**scenario)
    start = scen.replace(capsule_mass_kg=case["start_mass_kg"], T1_N=case["start_T1_N"],
                         r0_m=case["start_r0_m"])
    row = TABLE1.iloc[CALIBRATION_ROW]
    problem = DeorbitProblem.circular(start, float(row.altitude_km))
    theta_fit = float(np.radians(theta_max_fit_deg(row.length_m)))
    cal = calibrate(problem, float(row.length_m), float(row.r_n_m), float(row.T2_N), theta_fit)
    record = {"status": "converged" if cal.success else "not_converged", "reason": cal.reason,
              "method": cal.solve.method,
              "iterations": cal.solve.iterations, "residual_norm": cal.solve.residual_norm,
              "wall_time_s": cal.solve.wall_time_s, "capsule_mass_kg": cal.capsule_mass_kg,
              "T1_N": cal.T1_N, "r0_m": cal.r0_m, **case}
    if cal.success:
        check = solve_relay(DeorbitProblem.circular(
            scen.replace(capsule_mass_kg=cal.capsule_mass_kg, T1_N=cal.T1_N, r0_m=cal.r0_m),
            float(row.altitude_km)), float(row.length_m))
        record.update(check_r_n_m=check.r_n_m, check_T2_N=check.T2_N,
                      check_theta_K_deg=float(np.degrees(check.theta_K)),
                      check_entry_angle_deg=check.entry.flight_path_angle_deg,
                      check_entry_speed_km_s=check.entry.speed / 1e3)
    return record


@study("calibration", "Calibration of capsule mass, T1 and r0 on Table 1's 400 km row and fit (7)",
       "Ishkov & Sheynikov 2009, Table 1 row 400 km, eq. (7) of section 1.5",
       lowest_orbit_km=float(TABLE1.altitude_km[CALIBRATION_ROW]))
def calibration(ctx: StudyContext) -> StudyOutput:
    d = ctx.scenario
    starts = [(d.capsule_mass_kg, d.T1_N, d.r0_m), (10.0, 0.05, 4000.0), (25.0, 0.01, 2000.0)]
    cases = [{"start_mass_kg": m, "start_T1_N": t, "start_r0_m": r} for m, t,
             r in starts[: 1 if ctx.quick else 3]]
    records = ctx.map(_calibration_case, cases, desc="calibration")
    row = TABLE1.iloc[CALIBRATION_ROW]
    table = records_table(records, CALIBRATION_COLUMNS)[CALIBRATION_COLUMNS]
    target = {"r_n_m": float(row.r_n_m), "T2_N": float(row.T2_N),
              "theta_K_deg": float(theta_max_fit_deg(row.length_m))}
    targets = pd.DataFrame([
        {"source": "target: Table 1 400 km row (r_n, T2), fit (7) at L = 31200 m (theta_K); the printed "
                   "entry angle and speed are not targets (the miss left)", **target,
         "entry_angle_deg": float(row.entry_angle_deg), "entry_speed_km_s": float(row.entry_speed_km_s)},
        *({"source": f"start {i + 1}: fresh relay solve with the calibrated values",
           "r_n_m": r.check_r_n_m, "T2_N": r.check_T2_N, "theta_K_deg": r.check_theta_K_deg,
           "entry_angle_deg": r.check_entry_angle_deg, "entry_speed_km_s": r.check_entry_speed_km_s}
          for i, r in enumerate(table.itertuples())),
    ])
    miss_deg = table.check_entry_angle_deg[0] - row.entry_angle_deg
    miss_v = 1e3 * (table.check_entry_speed_km_s[0] - row.entry_speed_km_s)
    summary = (
        "Unknowns: capsule mass, T1, r0 (V_r0 = 0), with the relay phase durations; equations: "
        "the relay BVP's terminal conditions at L = 31200 m plus r_n = 26034 m, T2 = 1.5037 N and "
        "theta_K = fit (7). Solved from several starts; the same answer from each shows it is "
        "isolated. The dynamics see only T M2 with M2 = 1/m_A + 1/M_s, so mass and tensions are "
        "fixed together by T2. "
        f"Left after calibrating: the entry angle is {table.check_entry_angle_deg[0]:.4f} deg against the "
        f"printed {row.entry_angle_deg} deg ({miss_deg:+.4f} deg, shallower), the speed "
        f"{table.check_entry_speed_km_s[0]:.4f} km/s against {row.entry_speed_km_s} ({miss_v:+.1f} m/s); "
        "the angle is not among the calibration's targets (study entry_hypotheses tests its readings)."
    )
    ok = table[converged(table)]
    spread = {k: float(ok[k].max() - ok[k].min()) / abs(float(ok[k].mean())) if len(ok) else np.nan
              for k in ("capsule_mass_kg", "T1_N", "r0_m")}
    same = len(ok) == len(table) and all(v < 1e-6 for v in spread.values())
    answer = (f" to the same capsule mass {ok.capsule_mass_kg.iloc[0]:.4f} kg, T1 {ok.T1_N.iloc[0]:.6f} N, "
              f"r0 {ok.r0_m.iloc[0]:.1f} m (relative spread below 1e-6): an isolated solution") if same else (
        "; their answers differ (relative spread "
        + ", ".join(f"{k} {v:.2g}" for k, v in spread.items()) + ")")
    verdict = f"{len(ok)}/{len(table)} starts converge{answer}"
    first = ok.iloc[0] if len(ok) else None
    key_numbers = [] if first is None else [
        ("r_n of the calibrated case", f"{first.check_r_n_m:.1f} m", f"{target['r_n_m']:.0f} m"),
        ("T2 of the calibrated case", f"{first.check_T2_N:.4f} N", f"{target['T2_N']:.4f} N"),
        ("theta_K of the calibrated case", f"{first.check_theta_K_deg:.3f} deg",
         f"{target['theta_K_deg']:.3f} deg (fit 7)")]
    return StudyOutput(tables={"calibration": table, "calibration_targets": targets}, cases=records,
                       figures={"calibration": _calibration_figure(table, target)}, summary=summary,
                       verdict=verdict, key_numbers=key_numbers)


def _calibration_figure(table: pd.DataFrame, target: dict):
    """Left: each start and where it converged, in (T1, r0), capsule mass written beside; right:
    the fresh relay solve's |value - target| / |target| per quantity and the solver's residual norm."""
    fig, (ax1, ax2) = figure(ncols=2, height=2.6)
    for i, r in enumerate(table.itertuples()):
        color = f"C{i}"
        ax1.plot([r.start_T1_N], [r.start_r0_m], "o", mfc="none", color=color,
                 label=f"start {i + 1}: {r.start_mass_kg:g} kg")
        ax1.annotate("", (r.T1_N, r.r0_m), (r.start_T1_N, r.start_r0_m),
                     arrowprops=dict(arrowstyle="->", color=color, lw=1))
    ok = table[converged(table)]
    ax1.plot(ok.T1_N, ok.r0_m, "k*", markersize=12, label="converged: " + (", ".join(
        dict.fromkeys(f"{m:.4f} kg" for m in ok.capsule_mass_kg)) or "none"))
    mark_failed(ax1, table.start_T1_N, table.start_r0_m, converged(table), label="start did not converge")
    ax1.set(xlabel=axis_label("T1_N"), ylabel=axis_label("r0_m"),
            title="Starts and the calibrated ($T_1$, $r_0$)")
    quantities = {"$r_n$": ("check_r_n_m", "r_n_m"), "$T_2$": ("check_T2_N", "T2_N"),
                  r"$\theta_K$": ("check_theta_K_deg", "theta_K_deg")}
    width = 0.8 / (len(quantities) + 1)
    x = np.arange(len(table))
    for j, (name, (col, key)) in enumerate(quantities.items()):
        rel = (table[col].astype(float) - target[key]).abs() / abs(target[key])
        ax2.bar(x + j * width, rel.clip(lower=1e-16), width, label=f"{name}: |value $-$ target| / target")
    ax2.bar(x + len(quantities) * width, table.residual_norm.astype(float).clip(lower=1e-16), width,
            color="0.4", label="solver residual norm (scaled)")
    ax2.set_yscale("log")
    ax2.set_xticks(x + 0.4 - width / 2, [f"start {i + 1}" for i in range(len(table))])
    ax2.set(ylabel="relative error (floor $10^{-16}$)", title="Residuals of the calibrated case")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    legend_below(fig, [ax1, ax2], ncols=2)
    return caption(fig, "Calibration of the capsule mass, T1 and r0 on Table 1's 400 km row and fit (7): "
                        "each start "
                        "and where it converged, and the residuals of a fresh relay solve with the "
                        "calibrated "
                        "values")
