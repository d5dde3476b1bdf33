"""Why Table 1's entry angles are 0.07-0.09 deg steeper than the package's: the readings tested.

Reference: Ishkov & Sheynikov (2009), Table 1 and section 1.3.  At the paper's lengths the
package's inertial two-body entry is 0.070-0.089 deg shallower than every printed angle while
its speeds match within 2.3 m/s.  Each hypothesis below changes how the printed angle and speed
may have been measured; its unknowns are fitted by Gauss-Newton least squares to the five
printed angles AND five printed speeds together, each weighted by the scale of its agreement
(:data:`SIGMA_ANGLE_DEG`, :data:`SIGMA_SPEED_M_S`).  The readings are scenario keys
(``earth_rotation_rad_s``, ``orbit_inclination_deg``, ``entry_latitude_deg``, ``earth_flattening``,
``entry_angle_geodetic``; ``interface_altitude_km``, ``earth_radius_km``), all off by default.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models import entry
from models.deorbit import DeorbitProblem
from models.ishkov2009 import TABLE1, paper_entry
from models.scenario import Scenario
from ocp.fitting import least_squares
from ocp.problems.relay import solve_relay
from studies.runner.plotting import FAILED_STYLE, axis_label, caption, figure, legend_below, off_scale
from studies.runner.registry import StudyContext, StudyOutput, study

SIGMA_ANGLE_DEG = 0.01
"""Angle weight, deg: the row-to-row scatter of the inertial miss (0.070-0.089 deg) is 0.02 deg."""

SIGMA_SPEED_M_S = 2.5
"""Speed weight, m/s: the inertial speeds' largest miss (2.3 m/s) rounded up."""

W = entry.EARTH_ROTATION_RAD_S
F = entry.WGS84_FLATTENING


def _solve_rows(scen: Scenario) -> list:
    """Relay solutions of the five Table 1 rows at the paper's lengths under ``scen``."""
    sols = []
    for row in TABLE1.itertuples():
        problem = DeorbitProblem.circular(scen, float(row.altitude_km))
        sols.append((problem, solve_relay(problem, float(row.length_m))))
    return sols


def _read(scen: Scenario, sols, reading: entry.EntryReading, *, fraction=None, speed_inertial=False):
    """(angles deg, speeds m/s, converged) of the rows read with ``reading`` (and capsule fraction)."""
    out = []
    for problem, sol in sols:
        x = sol.cut.state
        s = scen.capsule_fraction if fraction is None else fraction
        radius, speed, gamma = (float(v) for v in problem.model.capsule_state(x, problem.params, s))
        r_e = reading.interface_radius(scen.earth_radius, scen.interface_altitude_km * 1e3)
        cond = entry.entry_conditions(radius, speed, gamma, scen.mu_earth_m3_s2, r_e)
        angle, v = reading.read(cond, r_e)
        out.append((np.degrees(angle), cond.speed if speed_inertial else v, sol.converged))
    a, v, ok = zip(*out)
    return np.array(a), np.array(v), bool(all(ok))


def _paper_chain(scen: Scenario, sols):
    """The paper's own chain (7)-(11) at the BVP's lock angle, release-radius reading (no unknowns)."""
    rows = [paper_entry(p.orbit.semi_major_axis, s.length_m, s.theta_K, scen.mu_earth_m3_s2,
                        scen.interface_radius, release_radius_reading=True) for p, s in sols]
    return (np.degrees([r[0] for r in rows]), np.array([r[1] for r in rows]),
            all(s.converged for _, s in sols))


def _shift(pred, offset_deg):
    """A prediction with ``offset_deg`` added to every angle."""
    return pred[0] + offset_deg, pred[1], pred[2]


def _rotating(inclination_deg, **kw):
    """Rotating atmosphere, entry at the orbit's highest latitude (no across-track wind: the steepest)."""
    lat = min(inclination_deg, 180.0 - inclination_deg)
    return entry.EntryReading(W, np.radians(inclination_deg), np.radians(lat), **kw)


HYPOTHESES = {
    # name: (unknowns, start, lower, upper, what, predict(theta, scen, sols, resolve))
    "inertial": ((), (), (), (), "the package's reading: inertial angle and speed, 120 km above 6378.137 km",
                 lambda t, sc, so, rs: _read(sc, so, entry.EntryReading())),
    "interface_altitude": (("interface_km",), (120.0,), (60.0,), (200.0,),
                           "the interface altitude unknown",
                           lambda t, sc, so, rs: _read(sc.replace(interface_altitude_km=t[0]), so,
                                                       entry.EntryReading())),
    "rotating_atmosphere": (("inclination_deg",), (30.0,), (0.0,), (180.0,),
                            "angle and speed relative to the rotating atmosphere, inclination unknown",
                            lambda t, sc, so, rs: _read(sc, so, _rotating(t[0]))),
    "rotating_equatorial": ((), (), (), (), "angle and speed relative to the atmosphere, equatorial prograde",
                            lambda t, sc, so, rs: _read(sc, so, _rotating(0.0))),
    "rotating_angle_only": (("inclination_deg",), (60.0,), (0.0,), (180.0,),
                            "mixed: angle relative to the atmosphere, speed inertial",
                            lambda t, sc, so, rs: _read(sc, so, _rotating(t[0]), speed_inertial=True)),
    "wgs84_interface": (("latitude_deg",), (30.0,), (0.0,), (90.0,),
                        "interface 120 km above the WGS-84 ellipsoid at an unknown latitude",
                        lambda t, sc, so, rs: _read(sc, so, entry.EntryReading(0, np.pi / 2,
                                                                               np.radians(t[0]), F))),
    "wgs84_geodetic": (("latitude_deg",), (20.0,), (0.0,), (90.0,),
                       "WGS-84 interface and geodetic angle, polar pass toward the equator, latitude unknown",
                       lambda t, sc, so, rs: _read(sc, so, entry.EntryReading(0, np.pi / 2, np.radians(t[0]),
                                                                              F, True))),
    "earth_radius": (("earth_radius_km",), (6371.0,), (6300.0,), (6450.0,),
                     "spherical Earth of unknown radius; orbit and interface altitudes above it (re-solved)",
                     lambda t, sc, so, rs: _read(sc.replace(earth_radius_km=t[0]),
                                                 rs(sc.replace(earth_radius_km=t[0])), entry.EntryReading())),
    "capsule_fraction": (("s",), (0.998,), (0.9,), (1.0,),
                         "capsule at s L below the orbit point (masses give s = 0.99757; s = 1: the base "
                         "on the orbit, as eq. (11) takes it)",
                         lambda t, sc, so, rs: _read(sc, so, entry.EntryReading(), fraction=t[0])),
    "angle_offset": (("offset_deg",), (0.0,), (-1.0,), (1.0,),
                     "yardstick: the inertial angle plus one unexplained constant (any fixed-offset reading)",
                     lambda t, sc, so, rs: _shift(_read(sc, so, entry.EntryReading()), t[0])),
    "paper_chain": ((), (), (), (), "the paper's chain (7)-(11) at the BVP's theta_max, R_op - L",
                    lambda t, sc, so, rs: _paper_chain(sc, so)),
}
"""The tested readings: unknowns, start, bounds, description, prediction (angles deg, speeds m/s, ok)."""


def _residual(pred):
    a, v, _ = pred
    return np.concatenate([(a - TABLE1.entry_angle_deg.to_numpy()) / SIGMA_ANGLE_DEG,
                           (v - 1e3 * TABLE1.entry_speed_km_s.to_numpy()) / SIGMA_SPEED_M_S])


def gauss_newton(fun, x0, lower, upper, names, *, iterations=30, tol=1e-8):
    """Bounded Gauss-Newton on the residual vector ``fun(x)``: (x, standard errors, iterations, converged).

    Each step is the linear least-squares fit (:func:`ocp.fitting.least_squares`) of the
    forward-difference Jacobian (relative step 1e-4, above the solves' noise) to -r, clipped
    to the bounds and halved until the sum of squares falls.  A zero Jacobian (a stationary
    point, e.g. on a bound of symmetry) ends the search there with infinite standard errors.
    Standard errors come from that fit at the solution (RSS / (n - p) scaled covariance).
    """
    x, lo, hi = (np.asarray(v, dtype=float) for v in (x0, lower, upper))
    r = fun(x)
    for it in range(1, iterations + 1):
        h = 1e-4 * (np.abs(x) + 1.0)
        h = np.where(x + h > hi, -h, h)
        jac = np.column_stack([(fun(x + h[j] * np.eye(len(x))[j]) - r) / h[j] for j in range(len(x))])
        if not np.any(jac):
            return x, np.full(len(x), np.inf), it, True
        fit = least_squares(jac, -r, names)
        step = fit.coefficients
        for _ in range(20):
            x_new = np.clip(x + step, lo, hi)
            r_new = fun(x_new)
            if r_new @ r_new <= r @ r:
                break
            step = step / 2
        done = np.all(np.abs(x_new - x) <= tol * (np.abs(x) + 1.0))
        x, r = x_new, r_new
        if done:
            return x, fit.standard_errors, it, True
    return x, fit.standard_errors, iterations, False


def _fit_case(scenario: dict, case: dict) -> dict:
    """Fit one hypothesis's unknowns; its per-row residuals and the fit's statistics."""
    scen = Scenario(**scenario)
    sols = _solve_rows(scen)
    names, start, lo, hi, what, predict = HYPOTHESES[case["hypothesis"]]

    def run(theta):
        return predict(theta, scen, sols, _solve_rows)

    if names:
        theta, se, iterations, ok = gauss_newton(lambda t: _residual(run(t)), start, lo, hi, names)
    else:
        theta, se, iterations, ok = np.array([]), np.array([]), 0, True
    pred = run(theta)
    at_bound = bool(np.any(np.isclose(theta, lo) | np.isclose(theta, hi)))
    res = _residual(pred)
    ok = ok and pred[2] and bool(np.all(np.isfinite(res)))
    return {"hypothesis": case["hypothesis"], "what": what, "status": "converged" if ok else "not_converged",
            "reason": "converged" if ok else "fit or a row's solve did not converge",
            "unknown_names": list(names), "unknown_values": [float(v) for v in theta],
            "unknown_std_errors": [float(v) for v in se],
            "at_bound": at_bound, "iterations": iterations, "chi2": float(res @ res),
            "angles_deg": pred[0].tolist(), "speeds_m_s": pred[1].tolist()}


def _failed_fit(hypothesis: str) -> dict:
    """What a fit that raised reads as: its hypothesis, NaN angles, speeds, unknowns and chi2."""
    names, _, _, _, what, _ = HYPOTHESES[hypothesis]
    nan_rows = [np.nan] * len(TABLE1)
    return {"hypothesis": hypothesis, "what": what, "unknown_names": list(names),
            "unknown_values": [np.nan] * len(names), "unknown_std_errors": [np.nan] * len(names),
            "at_bound": False, "iterations": 0, "chi2": np.nan, "angles_deg": nan_rows,
            "speeds_m_s": nan_rows}


def _mission_readings(mission) -> dict[str, tuple]:
    """A user's mission has no printed angles to fit: each physical reading at the mission's own
    geometry (its inclination, the orbit's highest latitude), no unknowns; (reading -> description,
    prediction)."""
    inc = mission.orbit.inclination_deg
    lat = np.radians(min(inc, 180.0 - inc))
    return {
        "inertial": ("inertial angle and speed (the package's reading)", dict(reading=entry.EntryReading())),
        "rotating_atmosphere": (f"relative to the atmosphere rotating under the {inc:g} deg orbit, at its "
                                "highest latitude", dict(reading=_rotating(inc))),
        "rotating_angle_only": ("angle relative to the atmosphere, speed inertial",
                                dict(reading=_rotating(inc), speed_inertial=True)),
        "wgs84_interface": ("interface 120 km above the WGS-84 ellipsoid at the orbit's highest latitude",
                            dict(reading=entry.EntryReading(0, np.pi / 2, lat, F))),
        "wgs84_geodetic": ("WGS-84 interface and geodetic angle there",
                           dict(reading=entry.EntryReading(0, np.pi / 2, lat, F, True))),
        "capsule_on_orbit": ("the capsule at the orbit point (s = 1, as eq. (11) takes it)",
                             dict(reading=entry.EntryReading(), fraction=1.0)),
    }


def _mission_case(scenario: dict, case: dict) -> dict:
    """A user's mission (its orbit, law and length, or design): its cut read by every reading."""
    from ocp.problems import mission as missions
    from ocp.problems.relay import design_length

    m = missions.from_dict(case["mission"])
    problem = m.problem()
    sol = (design_length(problem, law=m.law) if m.length_m is None
           else solve_relay(problem, m.length_m, law=m.law))
    if not sol.converged:
        return {"status": "not_converged", "reason": f"the mission's BVP: {sol.reason}"}
    rows = []
    for name, (what, kw) in _mission_readings(m).items():
        a, v, _ = _read(m.scenario, [(problem, sol)], **kw)
        rows.append({"reading": name, "what": what, "entry_angle_deg": float(a[0]),
                     "entry_speed_m_s": float(v[0])})
    return {"status": "converged", "reason": "converged", "length_m": sol.length_m, "readings": rows,
            "solver_status": sol.solve.status, "iterations": sol.solve.iterations,
            "residual_norm": sol.solve.residual_norm}


def _for_mission(ctx: StudyContext) -> StudyOutput:
    """``entry_hypotheses --mission M``: how much the entry angle's reading moves this mission's angle."""
    m = ctx.mission
    rec = ctx.map(_mission_case, [{"mission": m.to_dict()}], desc="entry readings")[0]
    rows = rec.get("readings") or [{"reading": r, "what": what, "entry_angle_deg": np.nan, "entry_speed_m_s":
                                    np.nan} for r, (what, _) in _mission_readings(m).items()]
    table = pd.DataFrame(rows).assign(status=rec["status"])
    base = table.set_index("reading").loc["inertial"]
    table["d_entry_angle_deg"] = table.entry_angle_deg - base.entry_angle_deg
    table["d_entry_speed_m_s"] = table.entry_speed_m_s - base.entry_speed_m_s
    spread = table.d_entry_angle_deg.abs().max()
    verdict = (f"mission {m.name!r}: the readings move its entry angle by up to {spread:.3f} deg from the "
               f"inertial {base.entry_angle_deg:.4f} deg" if rec["status"] == "converged" else
               f"mission {m.name!r}: {rec['status']} ({rec.get('reason')})")
    fig, ax = figure(width=7.0, height=2.4)
    ax.barh(table.reading.str.replace("_", " "), table.d_entry_angle_deg.fillna(0.0), color="C0")
    if rec["status"] != "converged":  # no bars to read: the failure is marked
        ax.plot([0.5], [0.5], transform=ax.transAxes, **FAILED_STYLE, label=rec["status"])
        ax.legend(loc="upper left")
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set(xlabel="entry angle minus the inertial reading (deg)")
    caption(fig, f"The entry angle of mission {m.name} read in each frame and Earth model, against the "
                 "inertial two-body reading.")
    summary = (f"Mission {m.name!r} (law {m.law.name}, L = {rec.get('length_m', float('nan')):.0f} m): no "
               "printed angles to fit, so each physical reading is taken at the mission's own geometry "
               "(no unknowns). " + "; ".join(f"{r.reading} {r.entry_angle_deg:.4f} deg" for r in
                                             table.itertuples()) + ".")
    return StudyOutput(tables={"entry_readings": table}, figures={"entry_readings": fig}, cases=[rec],
                       summary=summary, verdict=verdict,
                       key_numbers=[("largest reading effect", f"{spread:.3f} deg", "-")])


@study("entry_hypotheses", "Table 1's entry angles: which reading explains the 0.07-0.09 deg miss",
       "Ishkov & Sheynikov 2009, Table 1 and section 1.3",
       lowest_orbit_km=float(TABLE1.altitude_km.min()))
def entry_hypotheses(ctx: StudyContext) -> StudyOutput:
    if ctx.mission is not None and not ctx.mission.paper_grid:
        return _for_mission(ctx)
    records = ctx.map(_fit_case, [{"hypothesis": h} for h in HYPOTHESES], desc="entry_hypotheses")
    rows, fits = [], []
    for h, rec in zip(HYPOTHESES, records):
        rec = _failed_fit(h) | rec  # a case that raised holds only its status and reason
        d_a = np.array(rec["angles_deg"]) - TABLE1.entry_angle_deg.to_numpy()
        d_v = np.array(rec["speeds_m_s"]) - 1e3 * TABLE1.entry_speed_km_s.to_numpy()
        rows += [{"hypothesis": rec["hypothesis"], "altitude_km": int(alt), "entry_angle_deg": a,
                  "d_entry_angle_deg": da, "entry_speed_m_s": v, "d_entry_speed_m_s": dv,
                  "status": rec["status"]}
                 for alt, a, da, v, dv in zip(TABLE1.altitude_km, rec["angles_deg"], d_a,
                                              rec["speeds_m_s"], d_v)]
        fits.append({k: rec[k] for k in ("hypothesis", "unknown_names", "unknown_values",
                                          "unknown_std_errors", "at_bound", "chi2", "iterations", "status",
                                          "what")}
                    | {"max_abs_d_angle_deg": np.abs(d_a).max(), "max_abs_d_speed_m_s": np.abs(d_v).max()})
    per_row, table = pd.DataFrame(rows), pd.DataFrame(fits)
    fig = _residual_figure(per_row)
    summary, verdict = _verdict(table)
    t = table.set_index("hypothesis")
    key_numbers = [(f"chi2 over 10 printed numbers, {h}", f"{t.chi2[h]:.1f}", "-")
                   for h in ("inertial", "angle_offset", "paper_chain")]
    return StudyOutput(tables={"entry_hypotheses_fits": table, "entry_hypotheses_rows": per_row},
                       figures={"entry_hypotheses": fig}, cases=records, summary=summary, verdict=verdict,
                       key_numbers=key_numbers)


SPEED_SCALE_M_S = 8.0
"""Half-height of the speed panel, m/s: the readings that keep the speeds inertial sit within a few
m/s of Table 1; one beyond (the equatorial rotation, about -300 m/s) is drawn off scale."""


def _residual_figure(per_row: pd.DataFrame):
    """Angle and speed residuals against Table 1 by orbit altitude, one line per reading."""
    fig, (ax1, ax2) = figure(ncols=2, height=2.6)
    for i, (name, grp) in enumerate(per_row.groupby("hypothesis", sort=False)):
        style = {"color": f"C{i % 8}", "marker": "os^"[i // 8], "ls": "-:"[i // 8],
                 "label": name.replace("_", " ")}
        ax1.plot(grp.altitude_km, grp.d_entry_angle_deg, **style)
        inside = grp.d_entry_speed_m_s.abs() <= SPEED_SCALE_M_S
        ax2.plot(grp.altitude_km.where(inside), grp.d_entry_speed_m_s.where(inside), **style)
        off_scale(ax2, grp.altitude_km, grp.d_entry_speed_m_s, -SPEED_SCALE_M_S, SPEED_SCALE_M_S,
                  style["label"], style["color"])
    ax2.set_ylim(-SPEED_SCALE_M_S, SPEED_SCALE_M_S)
    ax1.set(xlabel=axis_label("altitude_km"), ylabel=axis_label("d_entry_angle_deg"),
            title="Entry angle minus Table 1")
    ax2.set(xlabel=axis_label("altitude_km"), ylabel=axis_label("d_entry_speed_m_s"),
            title="Entry speed minus Table 1")
    for ax in (ax1, ax2):
        ax.axhline(0, color="k", lw=0.6)
        ax.grid(alpha=0.3)
    legend_below(fig, [ax1], ncols=4)
    return caption(fig, "Each reading of how Table 1's entry angles and speeds were measured, fitted to the "
                        "printed values: residual angle and speed by orbit altitude (a reading beyond the "
                        "speed panel's range is marked at its edge with its value)")


def _unknowns(r) -> str:
    """A fit's unknowns as text: 'name = value +- standard error, ...' ('none' without unknowns)."""
    return ", ".join(f"{n} = {v:.4g} +- {e:.2g}" for n, v, e in zip(r.unknown_names, r.unknown_values,
                                                                    r.unknown_std_errors)) or "none"


def _verdict(table: pd.DataFrame) -> tuple[str, str]:
    """Which reading the fits support, read off the fit table: (summary text, one-line verdict)."""
    t = table.set_index("hypothesis")
    ok = t[(t.status == "converged") & ~t.at_bound.astype(bool)].sort_values("chi2")
    base = t.loc["inertial"]
    lines = ["The paper names no frame, Earth model or interface: section 1.3 says only 'using some "
             "approximations and the integrals of energy and areas, we write the relations for the entry "
             "speed V_ex and the entry angle theta_ex', eqs. (7)-(8), which are inertial two-body integrals.",
             f"Weights: {SIGMA_ANGLE_DEG} deg per angle, {SIGMA_SPEED_M_S} m/s per speed; chi2 over 10 "
             f"printed numbers (5 angles, 5 speeds)."]
    lines += [f"- {h}: {_unknowns(r)}; chi2 {r.chi2:.1f}; max |d angle| {r.max_abs_d_angle_deg:.3f} deg, "
              f"max |d speed| {r.max_abs_d_speed_m_s:.1f} m/s{' (at a bound)' if r.at_bound else ''}"
              for h, r in t.iterrows()]
    ok = ok.drop(index=["angle_offset", "inertial"], errors="ignore")
    off = t.loc["angle_offset"]
    if not len(ok):
        none = "No reading's fit converged inside its bounds: nothing is supported."
        return "\n".join(lines + [none]), none
    best, b = ok.index[0], ok.iloc[0]
    runner = (ok.index[1], ok.iloc[1].chi2) if len(ok) > 1 else ("none", np.inf)
    decisive = b.chi2 < 0.1 * base.chi2 and runner[1] > 3 * b.chi2
    lines.append(
        f"The miss is a near-constant steepening: one free offset of {_unknowns(off).split('= ')[1]} deg "
        f"leaves at most {off.max_abs_d_angle_deg:.3f} deg (chi2 {off.chi2:.1f} against {base.chi2:.1f} "
        f"inertial). Best physical reading: {best} (chi2 {b.chi2:.1f}, {_unknowns(b)}); next: {runner[0]} "
        f"(chi2 {runner[1]:.1f}). Readings that move the speeds too (all-relative rotation, interface "
        "altitude, Earth radius, capsule position, the paper's chain) stay near the inertial chi2: the "
        "printed speeds are inertial. "
        + (f"{best} is decisive (chi2 over 10 times below inertial and 3 times below the next reading)."
           if decisive else
           "Each fitting reading spends one free unknown on what a constant offset does as well, and they "
           "fit about equally: the evidence is not decisive, and the default stays the inertial angle."))
    verdict = (f"best physical reading {best} (chi2 {b.chi2:.1f} against {base.chi2:.1f} inertial, next "
               f"{runner[0]} {runner[1]:.1f}): " + ("decisive" if decisive else "not decisive; the default "
                                                     "stays the inertial angle"))
    return "\n".join(lines), verdict
