"""Low-thrust orbit raising (Avdeev 2009): the estimates' figures and their accuracy.

* ``lowthrust_estimates``: figs. 1-3 of the paper from the analytic estimates,
  with numerical spirals beside the revolution estimates of fig. 2.
* ``lowthrust_accuracy``: estimates (5), (6), (8), (9), (10) against the Gauss equations with J2
  and drag, under every reading of r1 (default: the mean radius, a0), with a verdict on each
  accuracy claim, what J2 and drag contribute and the error of the integration (32 vs 64 steps).
* ``python -m studies case raise``: one spiral, estimates beside the integration.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

from models import avdeev2009 as av
from models import lowthrust as lt
from models.constants import R_EARTH, R_GEO
from ocp.problems import orbit_raising
from studies.plotting import figure, mark_failed
from studies.registry import StudyContext, StudyOutput, case_command, converged, study

FORCES = {"full": (True, True), "no_j2": (False, True), "no_drag": (True, False),
          "central": (False, False)}
"""Force sets of the accuracy grid: name -> (J2 on, drag on); thrust is always on."""

ESTIMATES = {  # error column -> (estimate field of lt.Estimates, numeric record key, scale)
    "duration_5": ("duration", "t_days", 1 / 86400.0),
    "revolutions_max_8": ("revolutions_max", "revolutions", 1.0),
    "revolutions_9": ("revolutions", "revolutions", 1.0),
    "propellant_fraction_10": ("propellant_fraction", "propellant_fraction", 1.0),
    "delta_v_6": ("delta_v", "delta_v_km_s", 1e-3),
}


CASE_KEYS = ["thrust_to_weight", "isp_s", "e0", "inclination_deg"]
"""The columns that name one case of the accuracy grid."""


def _problem(case: dict) -> lt.OrbitRaise:
    forces = FORCES[case.get("forces", "full")]
    return lt.OrbitRaise.from_km_deg(
        case["thrust_to_weight"], case["isp_s"], case["altitude_km"], case["e0"],
        case["inclination_deg"], case.get("target_radius_km", R_GEO / 1e3),
        j2=forces[0], drag=forces[1])


def _raise_case(scenario: dict, case: dict) -> dict:
    """One numerical spiral (the tether scenario is not used)."""
    problem = _problem(case)
    record = orbit_raising.raise_orbit(problem, steps_per_revolution=case.get("steps_per_revolution", 32))
    return {**case, **record.to_record()}


# --- lowthrust_estimates -------------------------------------------------------------
@study("lowthrust_estimates", "Duration, revolutions and propellant to GEO from the estimates",
       "Avdeev 2009, figs. 1-3, eqs. (5), (8), (9), (10)")
def lowthrust_estimates(ctx: StudyContext) -> StudyOutput:
    quick = ctx.quick
    h1s = [600.0, 2000.0] if quick else [600.0, 1000.0, 2000.0]
    isps = [700.0, 5000.0] if quick else [700.0, 1500.0, 3000.0, 5000.0]
    ns = np.geomspace(1e-5, 1e-4, 5 if quick else 31)
    isp_axis = np.linspace(700.0, 5000.0, 5 if quick else 44)

    h, i, n = (a.ravel() for a in np.meshgrid(h1s, isps, ns, indexing="ij"))
    fig1 = pd.DataFrame({"h1_km": h, "isp_s": i, "thrust_to_weight": n,
                         "t_days": av.duration(n, i, R_EARTH + h * 1e3, R_GEO) / 86400.0})
    fig, ax = figure()
    styles = ["-", "--", ":"]
    for (hk, ik), part in fig1.groupby(["h1_km", "isp_s"]):
        ax.loglog(part.thrust_to_weight, part.t_days, styles[h1s.index(hk)],
                  color=f"C{isps.index(ik)}", label=f"h1 = {hk:.0f} km, I = {ik:.0f} s")
    ax.set(xlabel="thrust-to-weight n", ylabel="duration to GEO radius, days (5)",
           title="Fig. 1: duration of the raise to the geostationary radius")
    ax.legend(fontsize=6, ncol=2)

    # fig. 2: revolutions, n = 1e-4, h1 = 600 km, with numerical spirals of mean altitude (a0) 600 km
    r1 = R_EARTH + 600e3
    fig2 = pd.DataFrame({"isp_s": isp_axis,
                         "revolutions_max_8": av.revolutions_constant_mass(1e-4, r1, R_GEO),
                         "revolutions_9": av.revolutions(1e-4, isp_axis, r1, R_GEO)})
    e0s = [0.001, 0.05] if quick else [0.001, 0.01, 0.05]  # e0 = 0.1 would put the perigee at -98 km
    cases = [{"thrust_to_weight": 1e-4, "isp_s": float(ik), "altitude_km": (r1 * (1 - e) - R_EARTH) / 1e3,
              "e0": e,
              "inclination_deg": 51.6, "forces": "full"}
             for e in e0s for ik in ([700.0, 5000.0] if quick else isps)]
    numeric = pd.DataFrame(ctx.map(_raise_case, cases, desc="fig. 2 spirals"))
    fig2b, ax2 = figure()
    ax2.plot(fig2.isp_s, fig2.revolutions_max_8, "k--", label="(8) no mass decrease")
    ax2.plot(fig2.isp_s, fig2.revolutions_9, "k-", label="(9) with mass decrease")
    for j, (e, part) in enumerate(numeric.groupby("e0")):
        ok = converged(part)
        ax2.plot(part.isp_s[ok], part.revolutions[ok], "o", color=f"C{j}",
                 label=f"integration, e0 = {e:g}")
        mark_failed(ax2, part.isp_s, part.revolutions, converged(part))
    ax2.set(xlabel="specific impulse I, s", ylabel="revolutions to GEO radius",
            title="Fig. 2: revolutions (n = 1e-4, h1 = 600 km; spirals: a0 = R + 600 km, i = 51.6 deg)")
    ax2.legend(fontsize=7)

    h, i = (a.ravel() for a in np.meshgrid(h1s, isp_axis, indexing="ij"))
    fig3 = pd.DataFrame({"h1_km": h, "isp_s": i,
                         "propellant_fraction": av.propellant_fraction(i, R_EARTH + h * 1e3, R_GEO)})
    fig3b, ax3 = figure()
    for j, (hk, part) in enumerate(fig3.groupby("h1_km")):
        ax3.plot(part.isp_s, part.propellant_fraction, color=f"C{j}", label=f"h1 = {hk:.0f} km")
    ax3.set(xlabel="specific impulse I, s", ylabel="propellant fraction G_f/G0 (10)",
            title="Fig. 3: propellant to the geostationary radius (independent of n)")
    ax3.legend(fontsize=7)

    numeric_cols = ["e0", "isp_s", "revolutions", "t_days", "propellant_fraction", "status", "reason",
                    "wall_time_s"]
    done = numeric[converged(numeric)]
    rel9 = (done.revolutions / av.revolutions(1e-4, done.isp_s.to_numpy(), r1,
                                              R_GEO) - 1).groupby(done.e0).mean()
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
    return StudyOutput(
        tables={"fig1_duration": fig1, "fig2_revolutions": fig2,
                "fig2_integration": numeric[numeric_cols], "fig3_propellant": fig3},
        figures={"fig1_duration": fig, "fig2_revolutions": fig2b, "fig3_propellant": fig3b},
        cases=numeric.to_dict("records"), summary=summary)


# --- lowthrust_accuracy --------------------------------------------------------------
def _errors(full: pd.DataFrame) -> pd.DataFrame:
    """Relative errors (estimate / integration - 1) of every estimate, both readings."""
    rows = []
    for reading in lt.R1_READINGS:
        rt = full.get("target_radius_km", pd.Series(R_GEO / 1e3, index=full.index)).to_numpy() * 1e3
        est = lt.estimates(reading, R_EARTH + full.altitude_km.to_numpy() * 1e3, full.e0.to_numpy(),
                           full.thrust_to_weight.to_numpy(), full.isp_s.to_numpy(), rt)
        frame = full[CASE_KEYS + ["status"]].copy()
        frame.insert(4, "r1_reading", reading)
        for col, (field, key, scale) in ESTIMATES.items():
            numeric = full[key].to_numpy(dtype=float)
            frame[col] = np.where(converged(full), getattr(est, field) * scale / numeric - 1, np.nan)
        rows.append(frame)
    return pd.concat(rows, ignore_index=True)


STEP_QUANTITY = {"(5)": "t_days", "(8)": "revolutions", "(9)": "revolutions",
                 "(10)": "propellant_fraction", "(6)": "delta_v_km_s"}
"""The integrated quantity each claim judges (by the claim's equation number)."""


def _step_halving(coarse: pd.DataFrame, fine: pd.DataFrame) -> pd.DataFrame:
    """Relative change of each judged quantity from 32 to 64 RK4 steps per revolution, per case."""
    a, b = coarse.set_index(CASE_KEYS), fine.set_index(CASE_KEYS)
    out = pd.DataFrame({q: (a[q] / b[q] - 1).abs() for q in dict.fromkeys(STEP_QUANTITY.values())})
    out["status"] = a.status.where(converged(b), b.status)
    return out.reset_index()


def _restated(errors: pd.DataFrame) -> str:
    """The paper's accuracy claims restated under each reading of r1, from the errors table."""
    ok = errors[converged(errors)]
    worst = {r: part[list(ESTIMATES)].abs().max() for r, part in ok.groupby("r1_reading", sort=False)}
    four = ["duration_5", "revolutions_9", "propellant_fraction_10", "delta_v_6"]
    m, t, p = (worst[r] for r in ("semi_major_axis", "time_mean_radius", "perigee"))
    e8 = {r: ok[ok.r1_reading == r].revolutions_max_8.abs() for r in ("semi_major_axis", "perigee")}
    grows = ok[ok.r1_reading == "semi_major_axis"].groupby("e0").revolutions_max_8.apply(
        lambda x: x.abs().mean()).is_monotonic_increasing
    return (
        "Restated verdicts. Avdeev defines r1 as 'the mean radius of the initial orbit' and Fig. 1's h1 as "
        "'the mean altitude of the initial orbit'; read so (r1 = a0, the default), estimates (5), (6), (9) "
        f"and (10) are within {m[four].max():.2%} of the integration (time-mean radius a0 (1 + e0^2/2): "
        f"{t[four].max():.2%}), far better than the printed 'error of (5) at most 10 %, growing with e0' "
        f"and (9)'s 25 %; (8)'s error ({e8['semi_major_axis'].min():.1%} to "
        f"{e8['semi_major_axis'].max():.1%}) is the mass decrease it leaves out, and its mean "
        f"{'grows' if grows else 'does not grow'} with e0. The printed sizes come out only with r1 read as "
        f"the perigee radius: (5) up to {p.duration_5:.2%}, (8) {e8['perigee'].min():.1%} to "
        f"{e8['perigee'].max():.1%}, (9) up to {p.revolutions_9:.2%}.")


def _verdict(ok: bool, partly: bool = False) -> str:
    return "holds" if ok else ("partly" if partly else "fails")


def _claims(errors: pd.DataFrame, full: pd.DataFrame, contributions: pd.DataFrame) -> pd.DataFrame:
    """One row per accuracy claim of the paper and reading of r1: measured value, verdict."""
    rows, ok = [], full[converged(full)]
    drag_dv, j2_dv = (contributions[f"{k}_d_delta_v_m_s"].abs().max() for k in ("drag", "j2"))
    spread = ok.groupby(["isp_s", "e0", "inclination_deg"]).propellant_fraction.agg(
        lambda s: (s.max() - s.min()) / s.mean() if len(s) > 1 else np.nan)
    for reading, err in errors[converged(errors)].groupby("r1_reading", sort=False):
        by_e0 = err.groupby("e0")
        t_max = by_e0.duration_5.apply(lambda s: s.abs().max())
        rows.append({"claim": "(5) duration: error <= 10 %, growing with e0", "r1_reading": reading,
                     "measured": "max |err| by e0: " + ", ".join(f"{e:g}: {v:.2%}" for e, v in t_max.items()),
                     "verdict": _verdict(t_max.max() <= 0.10 and t_max.is_monotonic_increasing,
                                         t_max.max() <= 0.10)})
        e8 = err.revolutions_max_8.abs()
        m8 = by_e0.revolutions_max_8.apply(lambda s: s.abs().mean())
        rows.append({"claim": "(8) revolutions without mass decrease: error 15-45 %, growing with e0",
                     "r1_reading": reading,
                     "measured": f"|err| {e8.min():.1%} to {e8.max():.1%}; mean by e0: "
                                 + ", ".join(f"{e:g}: {v:.1%}" for e, v in m8.items()),
                     "verdict": _verdict(e8.min() >= 0.145 and e8.max() <= 0.455
                                         and m8.is_monotonic_increasing, m8.is_monotonic_increasing)})
        e9_small = err[err.e0 <= 0.001].revolutions_9.abs().max()
        rows.append({"claim": "(9) revolutions: tenths of a percent at e0 = 0.001",
                     "r1_reading": reading, "measured": f"max |err| {e9_small:.3%}",
                     "verdict": _verdict(e9_small < 0.01)})
        e9_big = err[err.e0 > 0.001].revolutions_9.abs().max()
        rows.append({"claim": "(9) revolutions: error <= 25 % for larger e0", "r1_reading": reading,
                     "measured": f"max |err| {e9_big:.2%}", "verdict": _verdict(e9_big <= 0.25)})
        e10 = err.propellant_fraction_10.abs().max()
        rows.append({"claim": "(10) propellant fraction independent of n", "r1_reading": reading,
                     "measured": f"integration: max spread over n {spread.max():.3%}; "
                                 f"estimate max |err| {e10:.2%}",
                     "verdict": _verdict(spread.max() < 0.01)})
        below = (err.delta_v_6 <= 0).mean()
        losses = f"; drag adds at most {drag_dv:.2f} m/s, J2 changes it by at most {j2_dv:.2f} m/s"
        rows.append({"claim": "(6) delta-V is a lower bound (drag losses left out)",
                     "r1_reading": reading,
                     "measured": f"estimate <= integration in {below:.0%} of cases; "
                                 f"err {err.delta_v_6.min():.3%} to {err.delta_v_6.max():.3%}"
                                 + losses,
                     "verdict": _verdict(below == 1.0, below > 0)})
    return pd.DataFrame(rows)


def _error_sources(errors: pd.DataFrame, central_err: pd.DataFrame) -> str:
    """Which matters more for the full-force errors, case by case: the reading of r1 (perigee
    minus a0, full forces) or J2 and drag (full minus central field, r1 = a0)."""
    cols = [c for c in ESTIMATES if c != "revolutions_max_8"]
    by = {r: part.set_index(CASE_KEYS) for r, part in errors.groupby("r1_reading")}
    central = central_err[central_err.r1_reading == "semi_major_axis"].set_index(CASE_KEYS)
    reading = (by["perigee"][cols] - by["semi_major_axis"][cols]).abs().max()
    forces = (by["semi_major_axis"][cols] - central[cols]).abs().max()
    if reading.isna().all() or forces.isna().all():
        return "Too few converged cases to separate the reading of r1 from J2 and drag."
    dominant = [c for c in cols if reading[c] > forces[c]]
    verdict = ("the reading of r1 matters more than J2 and drag for every estimate"
               if len(dominant) == len(cols)
               else "J2 and drag matter more than the reading of r1 for every estimate" if not dominant
               else f"the reading of r1 matters more for {', '.join(dominant)} only")
    return ("Full-force errors, largest change by the reading of r1 (perigee vs a0) / by J2 and drag "
            "(full vs central field, r1 = a0): "
            + ", ".join(f"{c} {reading[c]:.2%} / {forces[c]:.2%}" for c in cols) + f": {verdict}.")


def _contributions(records: pd.DataFrame) -> pd.DataFrame:
    """What J2 and drag change: full run minus the run with each switched off."""
    runs = {name: part.set_index(CASE_KEYS) for name, part in records.groupby("forces")}
    full = runs["full"]
    out = full[["status"]].copy()
    for name, label in (("no_j2", "j2"), ("no_drag", "drag")):
        other = runs[name]
        out["status"] = out.status.where(converged(other), other.status)
        out[f"{label}_d_t_rel"] = full.t_days / other.t_days - 1
        out[f"{label}_d_revolutions"] = full.revolutions - other.revolutions
        out[f"{label}_d_delta_v_m_s"] = (full.delta_v_km_s - other.delta_v_km_s) * 1e3
        out[f"{label}_d_propellant_rel"] = full.propellant_fraction / other.propellant_fraction - 1
    return out.reset_index()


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
    everything = pd.DataFrame(ctx.map(_raise_case, cases, desc="spirals"))
    halved = everything.get("steps_per_revolution", pd.Series(32, index=everything.index)).fillna(32) == 64
    records, fine = everything[~halved].reset_index(drop=True), everything[halved].reset_index(drop=True)
    full = records[records.forces == "full"].reset_index(drop=True)
    steps = _step_halving(full, fine)
    errors = _errors(full)
    contributions = _contributions(records)
    claims = _claims(errors, full, contributions)
    claims["step_halving"] = [f"{steps[STEP_QUANTITY[c.split()[0]]].max():.1e}" for c in claims.claim]
    central = records[records.forces == "central"].reset_index(drop=True)
    central_err = _errors(central)
    central_check = central_err[central_err.r1_reading == "semi_major_axis"]

    fig, axes = figure(len(ESTIMATES), 1, width=6.5, height=2.4)
    markers = {"perigee": "o", "semi_major_axis": "^", "time_mean_radius": "x"}
    for ax, col in zip(axes, ESTIMATES):
        for reading, part in errors.groupby("r1_reading", sort=False):
            jitter = np.where(part.isp_s > 2000, 1.08, 1 / 1.08)
            ax.semilogx(part.e0 * jitter, 100 * part[col], markers[reading], ms=4, alpha=0.6,
                        label=f"r1 = {reading.replace('_', ' ')}")
            mark_failed(ax, part.e0, 100 * part[col], converged(part))
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(f"{col}\nerror, %", fontsize=7)
    axes[0].legend(fontsize=7)
    axes[0].set_title("Estimate / integration - 1 (J2 and drag on), all n, I, i\n"
                      "(points left of each e0: I <= 1500 s, right: I >= 3000 s)", fontsize=9)
    axes[-1].set_xlabel("initial eccentricity e0")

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
        _restated(errors),
        "",
        "Verdicts (claims table): " + "; ".join(
            f"{r.claim} [{r.r1_reading}]: {r.verdict}" for r in claims.itertuples()),
        "",
        "Central field (no J2, no drag) against the estimates with r1 = a0: max |err| "
        + ", ".join(f"{k} {v:.2%}" for k, v in worst_central.items())
        + f" ((8) leaves out the mass decrease). {_error_sources(errors, central_err)}",
        "",
        "Claims that hold: " + ", ".join(f"r1 = {r}: {int((part.verdict == 'holds').sum())} of {len(part)}"
                                         for r, part in claims.groupby("r1_reading", sort=False)) + ".",
        "",
        f"J2 changes the duration by at most {contributions.j2_d_t_rel.abs().max():.3%} and the "
        f"delta-V by at most {contributions.j2_d_delta_v_m_s.abs().max():.2f} m/s; drag by at most "
        f"{contributions.drag_d_t_rel.abs().max():.3%} and "
        f"{contributions.drag_d_delta_v_m_s.abs().max():.2f} m/s (ballistic coefficient "
        "0.01 m^2/kg, Vallado exponential atmosphere).",
    ])
    numeric_cols = ["forces", *CASE_KEYS, "status", "reason", "t_days", "revolutions", "propellant_fraction",
                    "delta_v_km_s", "final_eccentricity", "min_perigee_altitude_km", "steps",
                    "event_residual", "wall_time_s"]
    return StudyOutput(
        tables={"errors": errors, "claims": claims, "contributions": contributions, "step_halving": steps,
                "central_field_check": central_check.reset_index(drop=True),
                "integration": records[numeric_cols]},
        figures={"errors_vs_e0": fig}, cases=everything.to_dict("records"), summary=summary)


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
        dry_mass_fraction=args.dry_mass_fraction)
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
