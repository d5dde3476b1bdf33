"""Study ``fidelity``: what each of the paper's idealisations costs, on the massive tether plant.

The relay law solved on eq. (1) (:func:`ocp.problems.relay.solve_relay` at Table 1's lengths) is
flown unchanged on the massive plant (:mod:`models.massive`, :func:`ocp.problems.massive_flight.fly`),
with one assumption of the paper dropped at a time, then all together.  Columns compare each flight
with the paper's model (eq. (1), rigid, massless, Keplerian) and with the massive plant's massless
limit (the exact two-body model).  Convergence tables: the bead count doubled and the segment
stiffness times 10 at 400 km, at the defaults (20 beads, E S 2e5 N, the rate lock).  Time histories
(:func:`flight_history`): every converged flight of these tables, one row per compiled block of 250
steps (0.04-1 s each: 13 to 1007 rows a flight on the full grid).  Table
``fidelity_retuned``: the relay law re-tuned on the massive plant (every effect on,
:func:`ocp.problems.massive_tune.retune_relay`) against the paper-tuned law's miss, with its two
residuals (the swing rate at the stop, the entry-angle miss) and, where it fails, why.  Table
``fidelity_retune_stop_curve``, at each altitude where the re-tune fails (and at 400 km for
``--quick``): the curve where the line stops at the swing's extreme (T2 solved for each of
:data:`SCAN_R_N`'s r_n, :func:`ocp.problems.massive_tune.stop_curve`) and the entry-angle miss along
it: a miss of one sign over the whole curve says that no (T2, r_n) meets both conditions.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import pandas as pd

from models import massive
from models.deorbit import DeorbitProblem
from models.entry import EARTH_ROTATION_RAD_S
from models.ishkov2009 import CALIBRATION_ROW, TABLE1
from models.massive import PlantOptions
from models.scenario import Scenario
from ocp.problems import massive_flight as mf
from ocp.problems.massive_tune import ON_CURVE, curve_start, retune_relay, stop_curve
from ocp.problems.relay import solve_relay
from studies.runner.plotting import ALTITUDE_COLORS, figure, legend_outside, mark_failed_at_floor
from studies.runner.registry import StudyContext, StudyOutput, converged, records_table, study

PAPER_DENSITY_KG_M = 0.19e-3
"""0.5 mm Dyneema line: 0.19 g/m (the issue's paper scale)."""

OUT_OF_PLANE_DEG = 3.0
"""Initial out-of-plane libration for the row that drops the in-plane assumption, deg."""

STIFF_N = 2e7
"""E S of the massless-limit row (the rigid limit to 3e-5 deg: tests/test_massive.py)."""

LINE = {"tether_linear_density_kg_m": PAPER_DENSITY_KG_M}

SCAN_R_N = (0.94, 1.16, 6)
"""The stop curve's switch lengths where the re-tune fails: r_n from 0.94 to 1.16 times the paper's (6)."""
SCAN_T2 = (1.2, 3.0)
"""Its T2 bracket, times the paper's T2 (the re-tuned T2 is 1.3-2.1 times it at 250-500 km)."""

ROWS = {
    "two_body_rigid": ({"tether_linear_density_kg_m": 0.0, "axial_stiffness_N": STIFF_N}, {}),
    "two_body": ({"tether_linear_density_kg_m": 0.0}, {}),
    "line_mass": (LINE, {}),
    "line_mass_exit_tension": ({**LINE, "exit_flux": False}, {}),
    "line_mass_clock_lock": ({**LINE, "lock": "clock"}, {}),
    "elastic_line": ({**LINE, "axial_stiffness_N": None}, {}),
    "capsule_drag": ({"capsule_drag": True}, {}),
    "tether_drag": ({"tether_drag": True}, {}),
    "base_drag": ({"base_drag": True}, {}),
    "j2": ({"j2": True}, {}),
    "out_of_plane": ({"out_of_plane_deg": OUT_OF_PLANE_DEG}, {}),
    "heavy_base": ({}, {"base_mass_kg": 1e6}),
    "all": ({"tether_linear_density_kg_m": PAPER_DENSITY_KG_M, "capsule_drag": True, "tether_drag": True,
             "base_drag": True, "j2": True, "out_of_plane_deg": OUT_OF_PLANE_DEG}, {}),
}
"""Row -> (plant options, scenario changes) on top of a massless, drag-free, Keplerian, in-plane plant
(inclination 63 deg, NRLMSIS 2.0 at F10.7 = 150, Ap = 15, E S 2e5 N, the lock where the payout rate
reaches zero).  'heavy_base' is the printed T / m_A (an infinitely heavy base, 1e6 kg);
'line_mass_exit_tension' the other reading of the brake law; 'line_mass_clock_lock' locks at eq. (1)'s
t_K instead (the line still paying out: a snatch); 'elastic_line' the scenario's E S (2e4 N, 0.5 mm
Dyneema) instead of the stiff default."""


def _interface_angle_paper(problem, sol) -> float:
    """In-plane angle of the interface point from the start's centre-of-mass direction (eq. (1)), rad."""
    theta, _, r, _, nu = sol.trajectory["x"][-1]
    s = problem.scenario.capsule_fraction
    radius = problem.orbit.perigee_radius_m
    return float(nu - problem.nu0 + np.arctan2(-s * r * np.sin(theta), radius - s * r * np.cos(theta))
                 + sol.entry.downrange_angle)


def _interface_angle_massive(problem, flight, inclination) -> float:
    """The same angle on the massive plant (the capsule's cut position in the start's orbit plane)."""
    u0, ci, si = problem.nu0, np.cos(inclination), np.sin(inclination)
    xh = np.array([np.cos(u0), ci * np.sin(u0), si * np.sin(u0)])
    yh = np.array([-np.sin(u0), ci * np.cos(u0), si * np.cos(u0)])
    r = flight.cut_position
    return float(np.mod(np.arctan2(r @ yh, r @ xh), 2 * np.pi) + flight.entry.downrange_angle)


CURVE_COLUMNS = ("r_n_m", "T2_N", "swing_rate_at_lock_rad_s", "entry_angle_miss_deg", "lock_length_m",
                 "lock_rate_m_s", "entry_angle_deg", "stop_curve")
"""Columns of table fidelity_retune_stop_curve (:func:`ocp.problems.massive_tune.stop_curve`)."""

HISTORY_UNITS = {"t_s": "s", "deployed_length_m": "m", "chord_m": "m", "theta_rad": "rad", "beads": "",
                 "locked": ""}
"""Columns of a massive flight's time history and their units."""


@lru_cache(maxsize=None)
def _swing_angle(n: int) -> ca.Function:
    x, k, locked = ca.SX.sym("x", 6 * (n + 2) + 1), ca.SX.sym("k"), ca.SX.sym("locked")
    p = ca.SX.sym("p", len(massive.PARAM_NAMES))
    return ca.Function("swing_angle", [x, k, locked, p], [massive.swing_angle(n, x, k, locked, p)])


def flight_history(flight: mf.MassiveFlight, n: int, p: np.ndarray) -> dict:
    """A massive flight's time history (:data:`HISTORY_UNITS`) as a case record's table: one row per block of
    :data:`ocp.problems.massive_step.BLOCK` leapfrog steps, the last at the cut: steps of ``step_s`` (the
    flight's table column) while the line pays out, and of 0.69 to 1 times it after the final lock (the
    locked block's step is sized for the exit segment's length). ``t_s`` from the start of deployment;
    ``deployed_length_m`` the unstretched line out of the deployer, ``l0 + k l_seg``; ``chord_m`` the
    base-to-capsule distance; ``theta_rad`` the chord's in-plane angle from the centre of mass's local
    vertical (:func:`models.massive.swing_angle`, negative with the capsule ahead); ``beads`` the active
    beads k; ``locked`` 1 once the line is locked. Needs ``fly(..., keep_history=True)``."""
    X = flight.history["X"]
    nphys = 6 * (n + 2) + 1
    aux = {name: X[:, nphys + i] for i, name in enumerate(mf.AUX)}
    pos = X[:, :3 * (n + 2)].reshape(len(X), n + 2, 3)  # column per body: base first, capsule last
    theta = _swing_angle(n).map(len(X))(X[:, :nphys].T, aux["k"], aux["locked"], p)
    columns = {"t_s": aux["t"], "deployed_length_m": X[:, nphys - 1] + aux["k"] * p[massive.P["l_seg"]],
               "chord_m": np.linalg.norm(pos[:, -1] - pos[:, 0], axis=1),
               "theta_rad": np.asarray(theta).ravel(), "beads": aux["k"], "locked": aux["locked"]}
    return {"columns": {k: np.asarray(v, dtype=float).tolist() for k, v in columns.items()},
            "units": HISTORY_UNITS}


def _fidelity_case(scenario_dict: dict, case: dict) -> dict:
    """One row at one Table 1 case: the paper's relay solution, flown on the massive plant."""
    s = Scenario(**scenario_dict)
    problem = DeorbitProblem.circular(s, case["altitude_km"])
    sol = solve_relay(problem, case["length_m"])
    paper = {"entry_angle_eq1_deg": sol.entry.flight_path_angle_deg,
             "entry_speed_eq1_km_s": sol.entry.speed / 1e3}
    if not sol.converged:
        return {**case, **paper, "status": "not_converged", "reason": f"paper relay: {sol.reason}"}
    plant, changes = ROWS[case["row"]]
    plant = {"n_beads": case["n_beads"], "inclination_deg": 63.0, **plant}
    if "axial_stiffness_N" in case:
        plant["axial_stiffness_N"] = case["axial_stiffness_N"]
    lock = plant.pop("lock", "rate")
    options = PlantOptions(**plant)
    flown = DeorbitProblem.circular(s.replace(**changes), case["altitude_km"]) if changes else problem
    if case.get("scan"):
        rows = stop_curve(flown, sol, sol.entry.flight_path_angle_deg, options, r_n_m=sol.r_n_m
                          * np.linspace(*SCAN_R_N), t2_bracket_N=tuple(sol.T2_N * np.r_[SCAN_T2]))
        return {**case, **paper, "status": "converged", "reason": "converged", "curve": rows,
                "paper_T2_N": sol.T2_N, "paper_r_n_m": sol.r_n_m, "paper_length_m": sol.length_m}
    if case.get("retune"):
        tuned = retune_relay(flown, sol, sol.entry.flight_path_angle_deg, options,
                             start=tuple(case["start"]) if "start" in case else None)
        rec = tuned.summary()
        return {**case, **paper, **rec, "status": tuned.status, "reason": tuned.reason,
                "paper_T2_N": sol.T2_N, "paper_r_n_m": sol.r_n_m, "paper_length_m": sol.length_m,
                "d_entry_angle_vs_eq1_deg": rec["retuned_entry_angle_deg"] - paper["entry_angle_eq1_deg"]}
    schedule = mf.relay_schedule(sol, lock=lock)
    flight = mf.fly(flown, schedule, options, keep_history=True)
    rec = flight.summary()
    if flight.status == "converged":
        p = massive.parameters(flown.scenario, options, schedule.length_m, EARTH_ROTATION_RAD_S)
        rec["timeseries"] = {"flight": flight_history(flight, options.n_beads, p)}
    shift = np.nan
    if flight.status == "converged":
        shift = (s.interface_radius * (_interface_angle_massive(problem, flight, np.radians(63.0))
                                       - _interface_angle_paper(problem, sol)) / 1e3)
    return {**case, **paper, **rec, "downrange_shift_km": shift,
            "d_entry_angle_vs_eq1_deg": rec["entry_angle_deg"] - paper["entry_angle_eq1_deg"],
            "d_entry_speed_vs_eq1_m_s": 1e3 * (rec["entry_speed_km_s"] - paper["entry_speed_eq1_km_s"]),
            "deployment_time_eq1_s": sol.deployment_time_s, "wall_time_s": rec["run_time_s"]}


@study("fidelity", "The paper's idealisations, dropped one at a time on the massive tether plant",
       "Ishkov & Sheynikov 2009, Table 1 relay laws; beyond the paper (issue 23)",
       lowest_orbit_km=float(TABLE1.altitude_km.min()))
def fidelity(ctx: StudyContext) -> StudyOutput:
    n_beads = 8 if ctx.quick else 20
    rows = TABLE1.iloc[[CALIBRATION_ROW]] if ctx.quick else TABLE1
    cases = [{"row": name, "altitude_km": float(r.altitude_km), "length_m": float(r.length_m),
              "n_beads": n_beads} for r in rows.itertuples() for name in ROWS]
    ea = PlantOptions().axial_stiffness_N
    conv_beads = (4, 8) if ctx.quick else (10, 20, 40)
    calib = TABLE1.iloc[CALIBRATION_ROW]
    at = {"row": "line_mass", "altitude_km": float(calib.altitude_km), "length_m": float(calib.length_m)}
    conv = ([{**at, "n_beads": n, "axial_stiffness_N": ea, "table": "beads"} for n in conv_beads]
            + [{**at, "n_beads": n_beads, "axial_stiffness_N": ea * f, "table": "stiffness"}
               for f in (1.0, 10.0)])
    tune = [{"row": "all", "altitude_km": float(r.altitude_km), "length_m": float(r.length_m),
             "n_beads": n_beads, "retune": True} for r in rows.itertuples()]
    records = ctx.map(_fidelity_case, cases + conv + tune, desc="fidelity")
    # a failed flight keeps its case's keys and reads NaN in every result column (never a KeyError)
    rows = [{**c, **r} for c, r in zip(cases + conv + tune, records)]
    flown = ["entry_angle_deg", "d_entry_angle_vs_eq1_deg", "atmosphere", "lock_length_m", "lock_rate_m_s",
             "peak_tension_N", "step_s", "run_time_s", "status", "reason"]
    table = records_table(rows[:len(cases)], flown)
    two_body = table[table.row == "two_body_rigid"].set_index("altitude_km").entry_angle_deg
    elastic = table[table.row == "two_body"].set_index("altitude_km").entry_angle_deg
    table["d_entry_angle_vs_two_body_deg"] = table.entry_angle_deg - table.altitude_km.map(two_body)
    table["d_entry_angle_vs_two_body_elastic_deg"] = table.entry_angle_deg - table.altitude_km.map(elastic)
    conv_t = records_table(rows[len(cases):len(cases) + len(conv)], flown)
    tables = {"fidelity": table}
    for name, key in (("beads", "n_beads"), ("stiffness", "axial_stiffness_N")):
        part = conv_t[conv_t.table == name].copy()
        part["d_entry_angle_deg"] = part.entry_angle_deg.diff()
        tables[f"fidelity_convergence_{name}"] = part[[key, "entry_angle_deg", "d_entry_angle_deg",
                                                      "lock_length_m", "lock_rate_m_s", "peak_tension_N",
                                                      "step_s", "run_time_s", "status", "reason"]]
    tune_records = records[len(cases) + len(conv):]
    scan = [{k: c[k] for k in ("row", "altitude_km", "length_m", "n_beads")} | {"scan": True}
            for c, r in zip(tune, tune_records) if ctx.quick or not converged(r)]
    scanned = ctx.map(_fidelity_case, scan, desc="fidelity stop curve") if scan else []
    curve = pd.DataFrame([{"altitude_km": c["altitude_km"], **point, "status": r.get("status", "failed"),
                           "reason": r.get("reason", "failed")}
                          for c, r in zip(scan, scanned) for point in r.get("curve", [{}])],
                         columns=["altitude_km", *CURVE_COLUMNS, "status", "reason"])
    tables["fidelity_retune_stop_curve"] = curve
    # where Newton from the paper's law stalled but the stop curve changes sign: once more from its crossing
    starts = {c["altitude_km"]: curve_start(r.get("curve", [])) for c, r in zip(scan, scanned)}
    again = [{**c, "start": list(starts[c["altitude_km"]])} for c, r in zip(tune, tune_records)
             if not converged(r) and starts.get(c["altitude_km"])]
    redone = dict(zip([c["altitude_km"] for c in again],
                      ctx.map(_fidelity_case, again, desc="fidelity re-tune from the stop curve") if again
                      else []))
    tuned_rows = [{**c, **(_restarted(r, redone[c["altitude_km"]]) if c["altitude_km"] in redone else r)}
                  for c, r in zip(tune, tune_records)]
    tuned = records_table(tuned_rows, [
        "paper_length_m", "paper_T2_N", "paper_r_n_m", "entry_angle_eq1_deg", "retuned_T2_N", "retuned_r_n_m",
        "retuned_lock_length_m", "retuned_lock_rate_m_s", "retuned_entry_angle_deg",
        "retuned_swing_rate_at_lock_rad_s", "retuned_entry_angle_miss_deg", "retune_residual",
        "retune_iterations", "retune_flights", "retune_time_s", "status", "reason"])
    verdicts = {alt: _curve_verdict(g) for alt, g in curve.groupby("altitude_km")}
    tuned["reason"] = [f"{r}; {verdicts[a]}" if a in verdicts and st != "converged" else r
                       for a, r, st in zip(tuned.altitude_km, tuned.reason, tuned.status)]
    paper_all = table[table.row == "all"].set_index("altitude_km")
    tuned["paper_law_entry_angle_deg"] = tuned.altitude_km.map(paper_all.entry_angle_deg)
    tuned["paper_law_miss_deg"] = tuned.paper_law_entry_angle_deg - tuned.entry_angle_eq1_deg
    tables["fidelity_retuned"] = tuned[["altitude_km", "paper_length_m", "paper_T2_N", "paper_r_n_m",
                                        "entry_angle_eq1_deg", "paper_law_entry_angle_deg",
                                        "paper_law_miss_deg",
                                        "retuned_T2_N", "retuned_r_n_m", "retuned_lock_length_m",
                                        "retuned_lock_rate_m_s", "retuned_entry_angle_deg",
                                        "retuned_swing_rate_at_lock_rad_s", "retuned_entry_angle_miss_deg",
                                        "retune_residual", "retune_iterations", "retune_flights",
                                        "retune_time_s", "status", "reason"]]
    ok = table[converged(table)]
    lines = [f"{len(ok)} of {len(table)} flights converged ({n_beads} beads; E S = {ea:g} N except "
             f"two_body_rigid at {STIFF_N:g} N; atmosphere: {ok.atmosphere.iloc[0] if len(ok) else 'n/a'})."]
    for name in ROWS:
        g = ok[ok.row == name]
        if len(g):
            lines.append(f"{name}: entry angle minus the paper's "
                         f"{g.d_entry_angle_vs_eq1_deg.min():+.4f} to "
                         f"{g.d_entry_angle_vs_eq1_deg.max():+.4f} deg, minus the exact two-body model's "
                         f"{g.d_entry_angle_vs_two_body_deg.min():+.4f} to "
                         f"{g.d_entry_angle_vs_two_body_deg.max():+.4f} deg (n = {len(g)}).")
    for name in ("beads", "stiffness"):
        t = tables[f"fidelity_convergence_{name}"]
        lines.append(f"convergence ({name}, at {calib.altitude_km:.0f} km, line mass): entry angle changes "
                     + ", ".join(f"{v:+.2e}" for v in t.d_entry_angle_deg.dropna()) + " deg (check: < 1e-3).")
    for r in tuned.itertuples():
        lines.append(f"re-tuned at {r.altitude_km:.0f} km ({r.status}): T2 {r.paper_T2_N:.4f} -> "
                     f"{r.retuned_T2_N:.4f} N, r_n {r.paper_r_n_m:.0f} -> {r.retuned_r_n_m:.0f} m, stop at "
                     f"{r.retuned_lock_length_m:.0f} m (L = {r.paper_length_m:.0f} m); the paper-tuned law "
                     f"misses by {r.paper_law_miss_deg:+.4f} deg.")
    lines += [f"stop curve at {alt:.0f} km (theta' = 0 at the stop, T2 solved for each of {len(g)} r_n): "
              f"{verdicts[alt]}." for alt, g in curve.groupby("altitude_km")]
    worst = ok[ok.row == "all"].d_entry_angle_vs_eq1_deg.abs().max() if len(ok) else np.nan
    verdict = (f"all idealisations dropped: the paper-tuned relay law misses its entry angle by up to "
               f"{worst:.3f} deg" if np.isfinite(worst) else "no 'all' flight converged")
    return StudyOutput(tables=tables, figures={"fidelity_entry_angle": _figure(table)}, verdict=verdict,
                       key_numbers=[("entry angle, all effects minus paper", f"{worst:.3f} deg",
                                     "0 (eq. (1))")],
                       cases=records + scanned + list(redone.values()), summary="\n".join(lines))


def _restarted(first: dict, again: dict) -> dict:
    """The re-tune record restarted from the stop curve's crossing: its result, with the first attempt's
    iterations, flights and time added and its outcome in the reason."""
    counts = {k: first.get(k, 0) + again.get(k, 0) for k in ("retune_iterations", "retune_flights",
                                                             "retune_time_s")}
    start = again["start"]
    return {**again, **counts, "reason": f"{again['reason']}; restarted at the stop curve's crossing (T2 "
            f"{start[0]:.4f} N, r_n {start[1]:.0f} m); from the paper's law: {first['reason']}"}


def _curve_verdict(g: pd.DataFrame) -> str:
    """What one altitude's stop curve (table fidelity_retune_stop_curve) says: whether the entry-angle
    miss along theta' = 0 changes sign (a solution between two r_n) or keeps one (none in the scan)."""
    on = g[g.stop_curve == ON_CURVE].sort_values("r_n_m")
    others = "; ".join(sorted(set(g.stop_curve.dropna()) - {ON_CURVE}))
    rest = f" (the other r_n: {others})" if others else ""
    if not len(on):
        return f"no r_n of the scan has a point where the line stops at the swing's extreme{rest}"
    miss = on.entry_angle_miss_deg.to_numpy()
    flips = np.flatnonzero(np.diff(np.sign(miss)) != 0)
    span = f"{miss.min():+.4f} to {miss.max():+.4f} deg at r_n {on.r_n_m.min():.0f}-{on.r_n_m.max():.0f} m"
    if len(flips):
        lo, hi = on.r_n_m.iloc[flips[0]], on.r_n_m.iloc[flips[0] + 1]
        return (f"along the stop curve the entry angle minus the target is {span} (n = {len(on)}) and "
                f"changes sign between r_n {lo:.0f} and {hi:.0f} m: a solution there{rest}")
    return (f"along the stop curve the entry angle minus the target is {span} (n = {len(on)}), never "
            f"zero: no (T2, r_n) of the scan stops the line at the swing's extreme at the target{rest}")


def _figure(table: pd.DataFrame):
    """Entry angle minus eq. (1)'s, per row and altitude; flights that failed marked at the axis."""
    fig, ax = figure(1, 1, width=9, height=4)
    names = list(ROWS)
    alts = sorted(table.altitude_km.unique())
    width = 0.8 / len(alts)
    marked = False
    for j, alt in enumerate(alts):
        g = table[table.altitude_km == alt].set_index("row").reindex(names)
        x = np.arange(len(names)) + (j - (len(alts) - 1) / 2) * width
        ok = converged(g.reset_index()).to_numpy()
        ax.bar(x[ok], g.d_entry_angle_vs_eq1_deg.to_numpy()[ok], width, color=ALTITUDE_COLORS(alt),
               label=f"{alt:.0f} km")
        if not ok.all():
            mark_failed_at_floor(ax, x[~ok], label="_nolegend_" if marked else "flight failed")
            marked = True
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(names)), names, rotation=30, ha="right")
    ax.set(ylabel="entry angle minus eq. (1)'s, deg",
           title="The paper's relay law flown on the massive plant: one idealisation dropped at a time")
    ax.grid(alpha=0.3, axis="y")
    legend_outside(ax)
    return fig
