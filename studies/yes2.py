"""Study ``yes2``: the YES2 flight (Foton-M3, 25 September 2007) on the shipped ``yes2`` mission.

The planned deployment: the two-stage law (:class:`ocp.problems.laws.TwoStage`) solved for the
planned 30 km, stopping at the swing's extreme and cut at the vertical.  The flown one: the same
program (the same first stage, hold and switch length r_n) with the brake weaker than planned, so
that the reel runs on to the reconstructed 31.7 km before it stops (T2 solved for that stop,
``TwoStage(switch_length_m=r_n)``), locked there and cut at the vertical by the same rule.  Both are
flown from the cut to the ground (:mod:`ocp.problems.landing_chain`: the 3-DOF descent of Fotino, 6 kg,
released from MASS, with its parachute at 5 km) on the paper's massless tether.  The study predicts
the shift between the two landings; it tunes nothing to a flown landing point (none was measured:
the capsule was not recovered).  Every input is tabulated with its source; chosen values say so.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from ocp.problems import landing_chain as ld
from ocp.problems import landing_design as lg
from ocp.problems import mission as missions
from ocp.problems.relay import RelaySolution, solve_relay
from studies.runner.plotting import FAILED_STYLE, caption, figure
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
    p0, p1 = (np.asarray(w["ecef"]) for w in landings)
    frame = lg.track_frame(p0, p1 if np.linalg.norm(p1 - p0) > 1.0 else p0 + 1.0)
    along, cross = lg.along_cross_km(p1[None, :], *frame, setup.earth.equatorial_radius)
    rows = [_row("planned", planned, landings[0]), _row("flown", flown, landings[1])]
    return {"status": "converged", "reason": "converged", "rows": rows,
            "shift_km": float(np.hypot(along[0], cross[0])), "along_km": float(along[0]),
            "cross_km": float(cross[0]),
            "d_entry_angle_deg": rows[1]["entry_angle_deg"] - rows[0]["entry_angle_deg"],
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


def _figure(rows: list[dict]):
    fig, ax = figure()
    for row, marker in zip(rows, ("o", "s")):
        ax.plot(row["longitude_deg"], row["latitude_deg"], marker, ms=7,
                label=f"{row['case']}: L = {row['length_m'] / 1e3:.1f} km, "
                      f"entry {row['entry_angle_deg']:.3f} deg")
    ax.set(xlabel="east longitude, deg", ylabel="geodetic latitude, deg",
           title="YES2: planned and flown landings")
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.margins(0.25)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return caption(fig, "YES2: the landings of the planned (30 km) and the flown, over-deployed (31.7 km) "
                        "deployment, each cut at the vertical and flown to the ground on the massless tether")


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
    shift = pd.DataFrame([{k: rec[k] for k in ("shift_km", "along_km", "cross_km", "d_entry_angle_deg")}])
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
        "",
        "What the mission reports say: the tether deployed to 31.7 km and Fotino was released near the "
        "vertical; it was calculated to be on a trajectory towards Kazakhstan but was not recovered "
        "(Delta-Utec, YES2 project page), so no measured landing point exists to compare this shift with.  "
        "The massive-tether plant (study fidelity) is not yet flown here.",
        "",
        f"{int(inputs.chosen.sum())} of the {len(inputs)} inputs had to be chosen (table yes2_inputs).",
    ])
    return StudyOutput(
        tables={"yes2_cases": cases, "yes2_shift": shift, "yes2_inputs": inputs},
        figures={"yes2_landings": _figure(rec["rows"])}, cases=[rec], summary=summary,
        verdict=(f"flown 31.7 km lands {rec['shift_km']:.0f} km from the planned 30 km "
                 f"(entry {rec['d_entry_angle_deg']:+.3f} deg), massless tether"),
        key_numbers=[("landing shift, flown - planned", f"{rec['shift_km']:.0f} km", "not measured")])
