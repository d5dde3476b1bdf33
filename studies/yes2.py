"""Study ``yes2``: the YES2 flight (Foton-M3, 25 September 2007) on the shipped ``yes2`` mission.

The planned deployment: the two-stage law (:class:`ocp.problems.laws.TwoStage`) solved for the
planned 30 km, stopping at the swing's extreme and cut at the vertical.  The flown one: the same
program (the same first stage, hold and switch length r_n) with the brake weaker than planned, so
that the reel runs on to the reconstructed 31.7 km before it stops (T2 solved for that stop,
``TwoStage(switch_length_m=r_n)``), locked there and cut at the vertical by the same rule.  Both are
flown from the cut to the ground (:mod:`ocp.problems.landing_chain`: the 3-DOF descent of Fotino, 6 kg,
released from MASS, with its parachute at 5 km) on the paper's massless tether, and the same two
laws (designed on eq. (1)) are flown on the massive tether plant (:mod:`ocp.problems.massive_flight`:
0.5 mm Dyneema with its drag and J2, :data:`ocp.problems.massive_dispersion.PLANT`, at the mission's
inclination, F10.7 and Ap; the brake hold holds the reel at the first stage's length, the line locks
where the payout rate reaches zero in the last stage, the cut at the vertical), each to the ground.  The
study predicts the shift between the two landings on each tether; it tunes nothing to a flown landing
point (none was measured: the capsule was not recovered).  Every input is tabulated with its source;
chosen values say so.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from models.massive import PlantOptions
from ocp.problems import landing_chain as ld
from ocp.problems import landing_design as lg
from ocp.problems import massive_flight as mf
from ocp.problems import mission as missions
from ocp.problems.massive_dispersion import PLANT
from ocp.problems.massive_step import REEL_RESERVE
from ocp.problems.relay import RelaySolution, solve_relay
from studies.runner.plotting import FAILED_STYLE, caption, figure, legend_outside
from studies.runner.registry import StudyContext, StudyOutput, study, time_histories

FLOWN_LENGTH_M = 31700.0
"""The flown deployment, m: 'the second stage overdeployed by 1.7 km' (the flight's reconstruction,
summarised in the Young Engineers' Satellite 2 article; 100-150 m accuracy)."""


def _landing(problem, sol: RelaySolution, setup) -> dict:
    """The cut state of a solution flown to the ground: the landing record and its ECEF point."""
    x_cut, t = sol.trajectory["x"][-1], sol.trajectory["t"][-1]
    res = ld.land_cut_states(x_cut, problem.params, problem.scenario.capsule_fraction, problem.nu0, t, setup)
    return {**res.record(0), "ecef": res.landing_ecef_m[0].tolist()}


def _row(name: str, sol: RelaySolution, landing: dict) -> dict:
    e = sol.entry
    return {"case": name, "length_m": sol.length_m, "T2_N": sol.T2_N, "r_n_m": sol.r_n_m,
            "theta_K_deg": float(np.degrees(sol.theta_K)),
            "lock_V_theta_rad_s": sol.lock_miss.get("lock_miss_V_theta_rad_s", 0.0),
            "deployment_time_s": sol.deployment_time_s, "entry_angle_deg": e.flight_path_angle_deg,
            "entry_speed_km_s": e.speed / 1e3, **{k: v for k, v in landing.items() if k != "ecef"},
            "solve_status": sol.solve.status, "iterations": sol.solve.iterations,
            "residual_norm": sol.solve.residual_norm}


def _shift(landings: list[dict], setup) -> dict:
    """The flown landing's offset from the planned one: great-circle, along and across the track, km."""
    p0, p1 = (np.asarray(w["ecef"]) for w in landings)
    frame = lg.track_frame(p0, p1 if np.linalg.norm(p1 - p0) > 1.0 else p0 + 1.0)
    along, cross = lg.along_cross_km(p1[None, :], *frame, setup.earth.equatorial_radius)
    return {"shift_km": float(np.hypot(along[0], cross[0])), "along_km": float(along[0]),
            "cross_km": float(cross[0])}


def _massive_landing(problem, flight: mf.MassiveFlight, setup) -> dict:
    """The massive plant's cut state flown to the ground.  The plant's ECI frame has its node on the x
    axis and the start's argument of latitude nu0, the descent's the mission's node and argument of
    latitude: a turn about the pole by the node maps one on the other when the arguments agree."""
    o = setup.orientation
    if not np.isclose(np.angle(np.exp(1j * (o.argument_of_latitude - problem.nu0))), 0.0, atol=1e-12):
        raise ValueError("descent.argument_of_latitude_deg must equal the start's true anomaly for the "
                         "massive plant (argument of perigee 0)")
    c, s = np.cos(o.node), np.sin(o.node)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    eci = np.r_[turn @ flight.cut_position, turn @ flight.cut_velocity][None, :]
    mass = setup.capsule.mass_kg if not setup.mass_from_tether else problem.scenario.capsule_mass_kg
    res = ld.land_eci_states(eci, np.array([mass]), np.array([flight.cut_time_s]), setup)
    return {**res.record(0), "ecef": res.landing_ecef_m[0].tolist()}


def _massive_row(name: str, sol: RelaySolution, flight: mf.MassiveFlight, landing: dict | None,
                 massless: dict, radius_m: float) -> dict:
    """A deployment flown on the massive plant: its flight, its landing, and both against eq. (1)'s."""
    e, rec = flight.entry, flight.summary()
    keys = ("lock_length_m", "lock_rate_m_s", "hold_start_s", "hold_end_s", "hold_length_m", "hold_rate_m_s",
            "deployment_time_s", "theta_K_deg", "swing_rate_at_lock_rad_s", "cut_time_s", "peak_tension_N",
            "beads_born", "step_s", "steps", "cpu_time_s", "atmosphere", "native")
    row = {"case": name, "length_m": sol.length_m, **{k: rec[k] for k in keys},
           "entry_angle_deg": e.flight_path_angle_deg, "entry_speed_km_s": e.speed / 1e3,
           "d_entry_angle_vs_eq1_deg": e.flight_path_angle_deg - massless["entry_angle_deg"]}
    if flight.status != "converged":
        return {**row, "status": "not_converged", "reason": f"massive plant: {flight.reason}"}
    if landing["status"] != "landed":
        return {**row, "status": "not_converged", "reason": f"descent: {landing['status']}"}
    p0, p1 = np.asarray(massless["ecef"]), np.asarray(landing["ecef"])
    cosang = np.clip(p0 @ p1 / (np.linalg.norm(p0) * np.linalg.norm(p1)), -1, 1)
    return {**row, **{k: v for k, v in landing.items() if k not in ("ecef", "status", "cut_time_s")},
            "d_landing_vs_eq1_km": float(radius_m * np.arccos(cosang) / 1e3),
            "status": "converged", "reason": "converged"}


def _fly_massive(problem, mission, sols: list, massless: list[dict], setup) -> tuple[list[dict], dict | None]:
    """The planned and the flown law on the massive plant, to the ground: rows and the shift (None unless
    both landed).  ``massless``: the massless rows with their landing's ECEF point."""
    options = PlantOptions(**PLANT, inclination_deg=mission.orbit.inclination_deg, f107=mission.descent.f107,
                           ap=mission.descent.ap)
    rows, ground = [], []
    for name, sol, ref in zip(("planned", "flown"), sols, massless):
        flight = mf.fly(problem, mf.relay_schedule(sol), options)
        landing = _massive_landing(problem, flight, setup) if flight.status == "converged" else None
        rows.append(_massive_row(name, sol, flight, landing, ref, setup.earth.equatorial_radius))
        ground.append(landing)
    if any(r["status"] != "converged" for r in rows):
        return rows, None
    return rows, {**_shift(ground, setup),
                  "d_entry_angle_deg": rows[1]["entry_angle_deg"] - rows[0]["entry_angle_deg"]}


def _yes2_case(scenario: dict, case: dict) -> dict:
    """The planned and the flown deployment of the echoed mission, both to the ground."""
    mission = missions.from_dict(case["mission"])
    problem = mission.problem()
    planned = solve_relay(problem, mission.length_m, law=mission.law)
    if not planned.converged:
        return {"status": "not_converged", "reason": f"planned deployment: {planned.reason}"}
    flown_law = dataclasses.replace(mission.law, switch_length_m=planned.r_n_m)
    flown = solve_relay(problem, case["flown_length_m"], law=flown_law, guess=planned)
    if not flown.converged:
        return {"status": "not_converged", "reason": f"flown deployment: {flown.reason}"}
    setup = mission.descent.setup(mission.orbit.inclination_deg)
    landings = [_landing(problem, sol, setup) for sol in (planned, flown)]
    bad = [f"{n}: {w['status']}" for n, w in zip(("planned", "flown"), landings) if w["status"] != "landed"]
    if bad:
        return {"status": "not_converged", "reason": "descent " + "; ".join(bad)}
    rows = [_row("planned", planned, landings[0]), _row("flown", flown, landings[1])]
    massless = [{**r, "ecef": w["ecef"]} for r, w in zip(rows, landings)]
    massive_rows, massive_shift = _fly_massive(problem, mission, [planned, flown], massless, setup)
    return {"status": "converged", "reason": "converged", "rows": rows, **_shift(landings, setup),
            "d_entry_angle_deg": rows[1]["entry_angle_deg"] - rows[0]["entry_angle_deg"],
            "massive_rows": massive_rows, "massive_shift": massive_shift,
            "timeseries": time_histories(planned=planned, flown=flown)}


def _inputs(mission) -> pd.DataFrame:
    """Every number the mission file sets, with its source; 'chosen' where no source gives it."""
    data = mission.to_dict()
    rows = []
    for section in ("orbit", "scenario", "tether", "law", "descent"):
        for key, value in data[section].items():
            name = f"{section}.{key}"
            source = mission.sources.get(name) or mission.sources.get(section)
            if source is None or value is None or key == "design":
                continue
            rows.append({"section": section, "key": key, "value": str(value), "source": source,
                         "chosen": source.startswith("chosen")})
    return pd.DataFrame(rows)


def _figure(rows: list[dict], massive_rows: list[dict]):
    """Both tethers' landings on longitude/latitude axes; a failed massive flight is a red cross at its
    massless landing, named in the legend."""
    fig, ax = figure(width=6.5)
    for tether, group, color in (("massless", rows, "C0"), ("massive", massive_rows, "C1")):
        for row, ref, marker in zip(group, rows, ("o", "s")):
            length = row["length_m"] if tether == "massless" else row["lock_length_m"]
            label = f"{tether}, {row['case']}: {'L =' if tether == 'massless' else 'locked at'} " \
                    f"{length / 1e3:.2f} km"
            if row["status"] != "converged":
                ax.plot(ref["longitude_deg"], ref["latitude_deg"], **FAILED_STYLE,
                        label=f"{tether}, {row['case']}: failed ({row['reason']})")
                continue
            ax.plot(row["longitude_deg"], row["latitude_deg"], marker, ms=7, color=color,
                    mfc=color if tether == "massless" else "none",
                    label=f"{label}, entry {row['entry_angle_deg']:.3f} deg")
    ax.set(xlabel="east longitude, deg", ylabel="geodetic latitude, deg",
           title="YES2: planned and flown landings, both tethers")
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.margins(0.25)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    return caption(fig, "YES2: the landings of the planned (30 km) and the flown, over-deployed (31.7 km) "
                        "deployment, each cut at the vertical and flown to the ground, on the massless "
                        "tether (eq. (1), filled) and on the massive tether plant (open; the same laws)")


def _massive_text(heavy: list[dict], shift: dict | None, failures: str) -> str:
    """The summary's sentences on the massive tether."""
    if shift is None:
        return f"On the massive tether: not converged ({failures})."
    planned, flown = heavy
    still = [f"the {r['case']} line still paid out at {r['lock_rate_m_s']:.1f} m/s where it locked (the "
             f"reel's reserve, L + {REEL_RESERVE:.0%}, a choice, ran out)" for r in heavy
             if r["lock_rate_m_s"] > 0]
    return (f"On the massive tether (0.5 mm Dyneema, drag, J2) the same laws hold the reel "
            f"{planned['hold_end_s'] - planned['hold_start_s']:.0f} s at {planned['hold_length_m']:.0f} m "
            f"and lock it at {planned['lock_length_m'] / 1e3:.2f} km (planned) and "
            f"{flown['lock_length_m'] / 1e3:.2f} km (flown){'; ' + '; '.join(still) if still else ''}.  "
            f"Entry at {planned['entry_angle_deg']:.3f} and {flown['entry_angle_deg']:.3f} deg; the landings "
            f"lie {planned['d_landing_vs_eq1_km']:.0f} and {flown['d_landing_vs_eq1_km']:.0f} km from the "
            f"massless ones.  Predicted shift on the massive tether: {shift['shift_km']:.0f} km "
            f"({shift['along_km']:+.0f} km along, {shift['cross_km']:+.1f} km across).")


@study("yes2", "The YES2 flight: planned 30 km against the flown 31.7 km over-deployment, to the ground",
       "YES2 / Foton-M3 (2007): the one flown tether deorbit of a capsule (beyond the papers)")
def yes2(ctx: StudyContext) -> StudyOutput:
    mission = missions.load("yes2")
    case = {"mission": mission.to_dict(), "flown_length_m": FLOWN_LENGTH_M}
    [rec] = ctx.map(_yes2_case, [case], desc="yes2")
    inputs = _inputs(mission)
    if rec.get("status") != "converged":  # both rows say so, and the figure marks the failure
        failed = pd.DataFrame([{"case": name, "status": rec.get("status", "failed"),
                                "reason": rec.get("reason")} for name in ("planned", "flown")])
        fig, ax = figure()
        ax.plot([0.5], [0.5], transform=ax.transAxes, **FAILED_STYLE)
        ax.set(title=f"YES2: no landing ({rec.get('status', 'failed')})", xticks=[], yticks=[])
        return StudyOutput(tables={"yes2_cases": failed, "yes2_inputs": inputs}, cases=[rec],
                           figures={"yes2_landings": fig}, verdict=f"not converged: {rec.get('reason')}",
                           summary=f"The YES2 cases did not converge: {rec.get('reason')}.")
    cases = pd.DataFrame(rec["rows"]).assign(status="converged")
    shift_keys = ("shift_km", "along_km", "cross_km", "d_entry_angle_deg")
    heavy, heavy_shift = rec["massive_rows"], rec["massive_shift"]
    failures = "; ".join(f"{r['case']}: {r['reason']}" for r in heavy if r["status"] != "converged")
    shift = pd.DataFrame([
        {"tether": "massless", **{k: rec[k] for k in shift_keys}, "status": "converged",
         "reason": "converged"},
        {"tether": "massive", **(heavy_shift or dict.fromkeys(shift_keys, np.nan)),
         "status": "converged" if heavy_shift else "not_converged", "reason": failures or "converged"}])
    planned, flown = rec["rows"]
    summary = "\n".join([
        f"Planned: the two-stage law at L = {planned['length_m'] / 1e3:.1f} km needs "
        f"T2 = {planned['T2_N']:.3f} N after the switch at r_n = {planned['r_n_m']:.0f} m; entry at "
        f"{planned['entry_angle_deg']:.3f} deg.",
        f"Flown: the same program with the brake weaker (T2 = {flown['T2_N']:.3f} N) runs on to "
        f"{flown['length_m'] / 1e3:.1f} km, locked while the swing still moves "
        f"(V_theta = {flown['lock_V_theta_rad_s']:.2e} rad/s), cut at the vertical: entry at "
        f"{flown['entry_angle_deg']:.3f} deg ({rec['d_entry_angle_deg']:+.3f} deg).",
        f"Predicted landing shift: {rec['shift_km']:.0f} km ({rec['along_km']:+.0f} km along the track, "
        f"{rec['cross_km']:+.1f} km across), on the paper's massless tether.",
        _massive_text(heavy, heavy_shift, failures),
        "",
        "What the mission reports say: the tether deployed to 31.7 km and Fotino was released near the "
        "vertical; it was calculated to be on a trajectory towards Kazakhstan but was not recovered "
        "(Delta-Utec, YES2 project page), so no measured landing point exists to compare these shifts with.",
        "",
        f"{int(inputs.chosen.sum())} of the {len(inputs)} inputs had to be chosen (table yes2_inputs).",
    ])
    heavy_km = f"{heavy_shift['shift_km']:.0f} km" if heavy_shift else "not converged"
    return StudyOutput(
        tables={"yes2_cases": cases, "yes2_massive": pd.DataFrame(heavy), "yes2_shift": shift,
                "yes2_inputs": inputs},
        figures={"yes2_landings": _figure(cases.to_dict("records"), heavy)}, cases=[rec], summary=summary,
        verdict=(f"flown 31.7 km lands {rec['shift_km']:.0f} km from the planned 30 km "
                 f"(entry {rec['d_entry_angle_deg']:+.3f} deg) on the massless tether, {heavy_km} on the "
                 "massive one"),
        key_numbers=[("landing shift, flown - planned, massless tether", f"{rec['shift_km']:.0f} km",
                      "not measured"),
                     ("landing shift, flown - planned, massive tether", heavy_km, "not measured")])
