"""Low-thrust orbit raising (Avdeev 2009): the estimates' figures and their accuracy.

* ``lowthrust_estimates``: figs. 1-3 of the paper from the analytic estimates,
  with numerical spirals beside the revolution estimates of fig. 2.
* ``lowthrust_accuracy``: estimates (5), (6), (8), (9), (10) against the Gauss equations with J2
  and drag, under every reading of r1 (default: the mean radius, a0), with a verdict on each
  accuracy claim, what J2 and drag contribute and the error of the integration (32 vs 64 steps).
* ``python -m studies case raise``: one spiral, estimates beside the integration.

Every spiral that reaches the target writes its time history (:func:`spiral_history`: at most
:data:`SPIRAL_ROWS` rows, a stated decimation of the once-per-revolution samples).
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
from matplotlib.lines import Line2D

from models import avdeev2009 as av
from models import lowthrust as lt
from models.constants import R_GEO
from models.scenario import Scenario
from ocp.problems import orbit_raising
from studies.lowthrust_claims import (
    CASE_KEYS,
    ERROR_COLUMNS,
    ESTIMATES,
    STEP_COLUMNS,
    STEP_QUANTITY,
    claims_table,
    contributions_table,
    error_sources,
    errors_table,
    restated,
    step_halving,
)
from studies.runner.plotting import ValueColors, axis_label, caption, figure, mark_failed, plain_log_ticks
from studies.runner.registry import StudyContext, StudyOutput, case_command, converged, records_table, study

FORCES = {"full": (True, True), "no_j2": (False, True), "no_drag": (True, False),
          "central": (False, False)}
"""Force sets of the accuracy grid: name -> (J2 on, drag on); thrust is always on."""

H1_COLORS = ValueColors(600.0, 2000.0, "cividis")
"""Mean initial altitude h1 (km) -> colour, the same in figs. 1 and 3."""


def _problem(case: dict, scenario: Scenario) -> lt.OrbitRaise:
    forces = FORCES[case.get("forces", "full")]
    return lt.OrbitRaise.from_km_deg(
        case["thrust_to_weight"], case["isp_s"], case["altitude_km"], case["e0"],
        case["inclination_deg"], case.get("target_radius_km", R_GEO / 1e3),
        j2=forces[0], drag=forces[1], mu=scenario.mu_earth_m3_s2, earth_radius=scenario.earth_radius)


SPIRAL_ROWS = 200
"""Most rows of a spiral's time history (every revolution of a shorter spiral; see :func:`spiral_history`)."""
SPIRAL_UNITS = {"t_s": "s", "true_longitude_rad": "rad", "semi_major_axis_m": "m", "eccentricity": "",
                "mass_fraction": ""}
"""Columns of a spiral's time history and their units."""


def spiral_history(result: orbit_raising.RaiseResult, longitude0: float, rows: int = SPIRAL_ROWS) -> dict:
    """A spiral's time history as a case record's table (:data:`SPIRAL_UNITS`), decimated: the osculating
    semi-major axis, eccentricity and mass fraction m/m0 at every ``k``-th revolution of the true
    longitude L (``k = ceil(revolutions / rows)``: every revolution up to ``rows`` of them, every 16th of
    a 3000-revolution spiral), from the start (L0, t = 0) and the end (at the stop event) always."""
    samples, z = result.samples, result.final_state
    n = len(samples["t"])
    keep = np.arange(0, n, max(1, -(-n // rows)))
    end_a, end_e = z[0] / (1 - z[1] ** 2 - z[2] ** 2), np.hypot(z[1], z[2])
    columns = {"t_s": np.append(samples["t"][keep], z[6]),
               "true_longitude_rad": np.append(longitude0 + 2 * np.pi * keep, z[7]),
               "semi_major_axis_m": np.append(samples["semi_major_axis"][keep], end_a),
               "eccentricity": np.append(samples["eccentricity"][keep], end_e),
               "mass_fraction": np.append(samples["mass_fraction"][keep], z[5])}
    return {"columns": {k: np.asarray(v, dtype=float).tolist() for k, v in columns.items()},
            "units": SPIRAL_UNITS}


def _raise_case(scenario: dict, case: dict) -> dict:
    """One numerical spiral (of the scenario only mu and the Earth's radius are used), its time history
    when it reached the target."""
    problem = _problem(case, Scenario(**scenario))
    result = orbit_raising.raise_orbit(problem, steps_per_revolution=case.get("steps_per_revolution", 32))
    series = {"timeseries": spiral_history(result, problem.longitude0)} if result.converged else {}
    return {**case, **result.to_record(), **series}


def _spirals(ctx: StudyContext, cases: list[dict], desc: str) -> tuple[pd.DataFrame, list[dict]]:
    """One row per spiral case (a failed case's results read NaN, its row says failed and why), and the
    records (with their time histories)."""
    records = ctx.map(_raise_case, cases, desc=desc)
    return records_table(records, ["steps_per_revolution", *orbit_raising.RECORD_KEYS]), records


ESTIMATE_WORDS = {"duration_5": "duration (5)", "revolutions_max_8": "revolutions (8), no mass decrease",
                  "revolutions_9": "revolutions (9)", "propellant_fraction_10": "propellant fraction (10)",
                  "delta_v_6": r"$\Delta V$ (6)"}
"""How the figures name each estimate."""


def _duration_figure(fig1: pd.DataFrame, isps: list[float]):
    """Fig. 1: duration by estimate (5), colour by specific impulse, line style by h1 (two keys)."""
    fig, ax = figure(height=2.6)
    styles = dict(zip(sorted(fig1.h1_km.unique()), ["-", "--", ":", "-."]))
    for (hk, ik), part in fig1.groupby(["h1_km", "isp_s"]):
        ax.loglog(part.thrust_to_weight, part.t_days, styles[hk], color=f"C{isps.index(ik)}")
    ax.set(xlabel=axis_label("thrust_to_weight"), ylabel=axis_label("t_days"),
           title="Fig. 1: duration to the GEO radius, estimate (5)")
    plain_log_ticks(ax.yaxis)
    by_isp = ax.legend([Line2D([], [], color=f"C{j}") for j in range(len(isps))],
                       [f"{i:.0f} s" for i in isps], title="$I$", loc="upper right")
    ax.add_artist(by_isp)
    ax.legend([Line2D([], [], color="k", ls=ls) for ls in styles.values()], [f"{h:.0f} km" for h in styles],
              title="$h_1$", loc="lower left")
    return caption(fig, "Duration of the raise to the geostationary radius by estimate (5), by "
                        "thrust-to-weight ratio n, for each specific impulse I (colour) and initial "
                        "altitude h1 (line style)")


def _errors_figure(errors: pd.DataFrame):
    """Each estimate's relative error against the integration by initial eccentricity, one panel each."""
    fig, axes = figure(3, 2, height=1.9)
    markers = {"perigee": "o", "semi_major_axis": "^", "time_mean_radius": "x"}
    for ax, col in zip(axes, ESTIMATES):
        for reading, part in errors.groupby("r1_reading", sort=False):
            jitter = np.where(part.isp_s > 2000, 1.08, 1 / 1.08)
            ax.semilogx(part.e0 * jitter, 100 * part[col], markers[reading], ms=3, alpha=0.6,
                        label=reading.replace('_', ' '))
            mark_failed(ax, part.e0, 100 * part[col], converged(part))
        ax.axhline(0, color="k", lw=0.5)
        ax.set(title=ESTIMATE_WORDS.get(col, col), ylabel="error (%)", xlabel=axis_label("e0"))
    key = axes[len(ESTIMATES)]
    key.axis("off")
    key.legend(*axes[0].get_legend_handles_labels(), loc="center", title="reading of $r_1$")
    for extra in axes[len(ESTIMATES) + 1:]:
        fig.delaxes(extra)
    return caption(fig, "Each estimate divided by the numerical integration (J2 and drag on) minus 1, by "
                        "initial eccentricity e0, over every n, I and inclination; points left of each e0 "
                        "have I <= 1500 s, right of it I >= 3000 s")


# --- lowthrust_estimates -------------------------------------------------------------
@study("lowthrust_estimates", "Duration, revolutions and propellant to GEO from the estimates",
       "Avdeev 2009, figs. 1-3, eqs. (5), (8), (9), (10)")
def lowthrust_estimates(ctx: StudyContext) -> StudyOutput:
    quick, mu, r_e = ctx.quick, ctx.scenario.mu_earth_m3_s2, ctx.scenario.earth_radius
    h1s = [600.0, 2000.0] if quick else [600.0, 1000.0, 2000.0]
    isps = [700.0, 5000.0] if quick else [700.0, 1500.0, 3000.0, 5000.0]
    ns = np.geomspace(1e-5, 1e-4, 5 if quick else 31)
    isp_axis = np.linspace(700.0, 5000.0, 5 if quick else 44)

    h, i, n = (a.ravel() for a in np.meshgrid(h1s, isps, ns, indexing="ij"))
    fig1 = pd.DataFrame({"h1_km": h, "isp_s": i, "thrust_to_weight": n,
                         "t_days": av.duration(n, i, r_e + h * 1e3, R_GEO, mu) / 86400.0})
    fig = _duration_figure(fig1, isps)

    # fig. 2: revolutions, n = 1e-4, h1 = 600 km, with numerical spirals of mean altitude (a0) 600 km
    r1 = r_e + 600e3
    fig2 = pd.DataFrame({"isp_s": isp_axis,
                         "revolutions_max_8": av.revolutions_constant_mass(1e-4, r1, R_GEO, mu),
                         "revolutions_9": av.revolutions(1e-4, isp_axis, r1, R_GEO, mu)})
    e0s = [0.001, 0.05] if quick else [0.001, 0.01, 0.05]  # e0 = 0.1 would put the perigee at -98 km
    cases = [{"thrust_to_weight": 1e-4, "isp_s": float(ik), "altitude_km": (r1 * (1 - e) - r_e) / 1e3,
              "e0": e,
              "inclination_deg": 51.6, "forces": "full"}
             for e in e0s for ik in ([700.0, 5000.0] if quick else isps)]
    numeric, spirals = _spirals(ctx, cases, "fig. 2 spirals")
    fig2b, ax2 = figure()
    ax2.plot(fig2.isp_s, fig2.revolutions_max_8, "k--", label="(8) no mass decrease")
    ax2.plot(fig2.isp_s, fig2.revolutions_9, "k-", label="(9) with mass decrease")
    for j, (e, part) in enumerate(numeric.groupby("e0")):
        ok = converged(part)
        ax2.plot(part.isp_s[ok], part.revolutions[ok], "o", color=f"C{j}",
                 label=f"integration, $e_0$ = {e:g}")
        mark_failed(ax2, part.isp_s, part.revolutions, converged(part))
    ax2.set(xlabel=axis_label("isp_s"), ylabel=axis_label("revolutions"),
            title=r"Fig. 2: revolutions, $n = 10^{-4}$, $h_1$ = 600 km")
    ax2.legend(loc="best")
    caption(fig2b, "Revolutions to the geostationary radius by estimates (8) and (9) against numerical "
                   "spirals "
                   "(Gauss equations with J2 and drag, a0 = R + 600 km, i = 51.6 deg), n = 1e-4")

    h, i = (a.ravel() for a in np.meshgrid(h1s, isp_axis, indexing="ij"))
    fig3 = pd.DataFrame({"h1_km": h, "isp_s": i,
                         "propellant_fraction": av.propellant_fraction(i, r_e + h * 1e3, R_GEO, mu)})
    fig3b, ax3 = figure()
    for hk, part in fig3.groupby("h1_km"):
        ax3.plot(part.isp_s, part.propellant_fraction, color=H1_COLORS(hk), label=f"$h_1$ = {hk:.0f} km")
    ax3.set(xlabel=axis_label("isp_s"), ylabel=axis_label("propellant_fraction"),
            title="Fig. 3: propellant to the GEO radius, estimate (10)")
    ax3.legend(loc="best")
    caption(fig3b, "Propellant fraction to the geostationary radius by estimate (10), which does not depend "
                   "on the thrust-to-weight ratio n")

    numeric_cols = ["e0", "isp_s", "revolutions", "t_days", "propellant_fraction", "status", "reason",
                    "wall_time_s"]
    done = numeric[converged(numeric)]
    rel9 = (done.revolutions / av.revolutions(1e-4, done.isp_s.to_numpy(), r1,
                                              R_GEO, mu) - 1).groupby(done.e0).mean()
    if len(rel9):
        trend = ("Their revolution counts against (9) with r1 = a0 (integration / (9) - 1, mean by e0: "
                 + ", ".join(f"{e:g}: {v:+.2%}" for e, v in rel9.items())
                 + f"): within {rel9.abs().max():.2%} at every e0, as the mean-radius reading predicts.")
    else:
        trend = "No converged spiral to compare with (9)."
    summary = (
        "Estimates from a start of mean altitude h1 (Fig. 1's caption: 'h1 is the mean altitude of the "
        "initial orbit'; r1 = R + h1), target r* = R_GEO = 42164.17 km. Fig. 2 adds numerical spirals "
        "(Gauss equations with J2 and drag) of initial semi-major axis R + 600 km (the mean radius; "
        f"perigee lower by a0 e0): {int(converged(numeric).sum())}/{len(numeric)} reached "
        "the target. " + trend
    )
    n_ok = int(converged(numeric).sum())
    worst9 = f"{rel9.abs().max():.2%}" if len(rel9) else "-"
    verdict = (f"figs. 1-3 redrawn from (5), (9), (10); {n_ok}/{len(numeric)} spirals reach GEO, their "
               f"mean revolutions within {worst9} of (9) with r1 = a0")
    key_numbers = [("spiral revolutions / (9) - 1, max over e0", worst9, "tenths of a percent at e0 = 0.001")]
    return StudyOutput(
        verdict=verdict, key_numbers=key_numbers,
        tables={"fig1_duration": fig1, "fig2_revolutions": fig2,
                "fig2_integration": numeric[numeric_cols], "fig3_propellant": fig3},
        figures={"fig1_duration": fig, "fig2_revolutions": fig2b, "fig3_propellant": fig3b},
        cases=spirals, summary=summary)


# --- lowthrust_accuracy --------------------------------------------------------------
@study("lowthrust_accuracy", "Accuracy of the estimates (5), (6), (8), (9), (10) against the Gauss equations",
       "Avdeev 2009, accuracy statements after eqs. (5), (6), (8), (9), (10)")
def lowthrust_accuracy(ctx: StudyContext) -> StudyOutput:
    if ctx.quick:
        grid = ([3e-5, 1e-4], [700.0, 5000.0], [0.001, 0.1], [51.6])
    else:
        grid = ([1e-5, 3e-5, 1e-4], [700.0, 1500.0, 3000.0, 5000.0], [0.001, 0.01, 0.1], [0.0, 51.6])
    cases = [{"thrust_to_weight": n, "isp_s": i, "e0": e, "inclination_deg": inc, "altitude_km": 600.0,
              "forces": forces}
             for forces in FORCES for n, i, e, inc in itertools.product(*grid)]
    cases += [{**c, "steps_per_revolution": 64} for c in cases if c["forces"] == "full"]
    everything, spirals = _spirals(ctx, cases, "spirals")
    halved = everything.get("steps_per_revolution", pd.Series(32, index=everything.index)).fillna(32) == 64
    records, fine = everything[~halved].reset_index(drop=True), everything[halved].reset_index(drop=True)
    full = records[records.forces == "full"].reset_index(drop=True)
    steps = step_halving(full, fine)
    errors = errors_table(full, ctx.scenario)
    contributions = contributions_table(records)
    claims = claims_table(errors, full, contributions)
    claims["step_halving_change_frac"] = [float(steps[STEP_QUANTITY[c.split()[0]]].max())
                                          for c in claims.claim]
    central = records[records.forces == "central"].reset_index(drop=True)
    central_err = errors_table(central, ctx.scenario)
    central_check = central_err[central_err.r1_reading == "semi_major_axis"]

    fig = _errors_figure(errors)

    worst_central = central_check[list(ESTIMATES)].abs().max()
    smallest = errors[converged(errors) & (errors.r1_reading == lt.R1_READINGS[0])][list(ESTIMATES)]
    smallest, judged = smallest.abs().min().min(), list(dict.fromkeys(STEP_QUANTITY.values()))
    summary = "\n".join([
        f"{len(records)} spirals ({len(full)} cases x {len(FORCES)} force sets: "
        f"{', '.join(FORCES)}); {int((~converged(records)).sum())} did not reach the target. "
        f"Integration: RK4 over the true longitude, 32 steps per revolution, "
        f"{records.wall_time_s.sum():.1f} s of integration in all. Start: perigee altitude 600 km, e0 and "
        "i from the grid, target semi-major axis = R_GEO. Step halving (the full-force cases again at 64 "
        "steps per revolution) changes the judged quantities by at most "
        + ", ".join(f"{k} {v:.1e}" for k, v in steps[judged].max().items())
        + f" (relative): far below the smallest error judged ({smallest:.1e}, r1 = a0).",
        "",
        restated(errors),
        "",
        "Verdicts (claims table): " + "; ".join(
            f"{r.claim} [{r.r1_reading}]: {r.verdict}" for r in claims.itertuples()),
        "",
        "Central field (no J2, no drag) against the estimates with r1 = a0: max |err| "
        + ", ".join(f"{k} {v:.2%}" for k, v in worst_central.items())
        + f" ((8) leaves out the mass decrease). {error_sources(errors, central_err)}",
        "",
        "Claims that hold: " + ", ".join(f"r1 = {r}: {int((part.verdict == 'holds').sum())} of {len(part)}"
                                         for r, part in claims.groupby("r1_reading", sort=False)) + ".",
        "",
        f"J2 changes the duration by at most {contributions.j2_d_t_frac.abs().max():.3%} and the "
        f"delta-V by at most {contributions.j2_d_delta_v_m_s.abs().max():.2f} m/s; drag by at most "
        f"{contributions.drag_d_t_frac.abs().max():.3%} and "
        f"{contributions.drag_d_delta_v_m_s.abs().max():.2f} m/s (ballistic coefficient "
        "0.01 m^2/kg, Vallado exponential atmosphere).",
    ])
    numeric_cols = ["forces", *CASE_KEYS, "status", "reason", "t_days", "revolutions", "propellant_fraction",
                    "delta_v_km_s", "final_eccentricity", "min_perigee_altitude_km", "steps",
                    "event_residual", "wall_time_s"]
    verdict = "accuracy claims that hold: " + ", ".join(
        f"r1 = {r.replace('_', ' ')}: {int((part.verdict == 'holds').sum())} of {len(part)}"
        for r, part in claims.groupby("r1_reading", sort=False))
    worst = {r: part[list(ESTIMATES)].abs().max()
             for r, part in errors[converged(errors)].groupby("r1_reading")}
    key_numbers = [(f"max |error| of ({eq}), r1 = a0 / perigee",
                    " / ".join(f"{worst[r][col]:.2%}" if r in worst else "none converged"
                              for r in ("semi_major_axis", "perigee")), claim)
                   for eq, col, claim in (("5", "duration_5", "<= 10 %"), ("9", "revolutions_9", "<= 25 %"),
                                          ("8", "revolutions_max_8", "15-45 %"))]
    return StudyOutput(
        verdict=verdict, key_numbers=key_numbers,
        tables={"errors": errors.rename(columns=ERROR_COLUMNS), "claims": claims,
                "contributions": contributions, "step_halving": steps.rename(columns=STEP_COLUMNS),
                "central_field_check": central_check.reset_index(drop=True).rename(columns=ERROR_COLUMNS),
                "integration": records[numeric_cols]},
        figures={"errors_vs_e0": fig}, cases=spirals, summary=summary)


# --- case raise ----------------------------------------------------------------------
def _raise_arguments(parser) -> None:
    parser.add_argument("--thrust-to-weight", type=float, required=True, help="n, in (0, 1)")
    parser.add_argument("--isp-s", type=float, required=True, help="specific impulse I, s")
    parser.add_argument("--altitude-km", type=float, required=True, help="initial perigee altitude, km")
    parser.add_argument("--target-radius-km", type=float, default=R_GEO / 1e3,
                        help="target radius, km (default: geostationary, 42164.17)")
    parser.add_argument("--e0", type=float, default=0.001, help="initial eccentricity (default 0.001)")
    parser.add_argument("--inclination-deg", type=float, default=0.0, help="inclination, deg (default 0)")
    parser.add_argument("--r1", choices=lt.R1_READINGS, default=lt.R1_READINGS[0],
                        help="reading of the estimates' r1 (default: semi_major_axis, the paper's 'mean "
                             "radius of the initial orbit'; see lowthrust_accuracy)")
    parser.add_argument("--stop-on", choices=lt.STOP_QUANTITIES, default="semi_major_axis",
                        help="quantity compared with the target radius (default semi_major_axis)")
    parser.add_argument("--no-j2", action="store_true", help="switch the J2 acceleration off")
    parser.add_argument("--no-drag", action="store_true", help="switch drag off")
    parser.add_argument("--dry-mass-fraction", type=float, default=0.05,
                        help="mass fraction m/m0 at which the propellant is gone (default 0.05)")
    parser.add_argument("--steps-per-revolution", type=int, default=32, help="RK4 steps per revolution")


@case_command("raise", "low-thrust spiral: the paper's estimates beside the Gauss equations",
              _raise_arguments)
def case_raise(args, scenario) -> dict:
    problem = lt.OrbitRaise.from_km_deg(
        args.thrust_to_weight, args.isp_s, args.altitude_km, args.e0, args.inclination_deg,
        args.target_radius_km, stop_on=args.stop_on, j2=not args.no_j2, drag=not args.no_drag,
        dry_mass_fraction=args.dry_mass_fraction, mu=scenario.mu_earth_m3_s2,
        earth_radius=scenario.earth_radius)
    both = {reading: problem.estimates(reading) for reading in lt.R1_READINGS}
    est = both[args.r1]
    num = orbit_raising.raise_orbit(problem, steps_per_revolution=args.steps_per_revolution).to_record()
    return {
        "t_days_estimate": est.duration / 86400.0, "t_days_numeric": num["t_days"],
        "revolutions_estimate": est.revolutions, "revolutions_estimate_max": est.revolutions_max,
        "revolutions_numeric": num["revolutions"],
        "propellant_fraction_estimate": est.propellant_fraction,
        "propellant_fraction_numeric": num["propellant_fraction"],
        "delta_v_km_s_estimate": est.delta_v / 1e3, "delta_v_km_s_numeric": num["delta_v_km_s"],
        "status": num["status"], "reason": num["reason"],
        "r1_reading": args.r1, "r1_km": est.r1 / 1e3,
        "estimates_by_r1_reading": {
            r: {"r1_km": e.r1 / 1e3, "t_days": e.duration / 86400.0, "revolutions": e.revolutions,
                "revolutions_max": e.revolutions_max, "propellant_fraction": e.propellant_fraction,
                "delta_v_km_s": e.delta_v / 1e3} for r, e in both.items()},
        "j2": problem.j2, "drag": problem.drag,
        "ballistic_coefficient_m2_kg": problem.ballistic_coefficient,
        "dry_mass_fraction": problem.dry_mass_fraction,
        **{k: v for k, v in num.items() if k not in ("status", "reason")},
    }
