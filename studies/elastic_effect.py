"""Study ``elastic_effect``: the rigid tether against the elastic one of eq. (1), for the Table 1 cases.

Ishkov & Sheynikov 2009, eq. (1) lines 5-6 (:mod:`models.elastic`): at the paper's
lengths, theta_K, the entry angle and speed with each tether model, the stretch, the
intervals in which the tether is slack (and the check that its tension is zero there), and
the elastic solve at half its RK4 steps as an estimate of its integration error.  The elastic
results are judged against the package's own rigid results, not the paper's printed digits.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.elastic import frequency, locked_tension, tension
from models.ishkov2009 import CALIBRATION_ROW, TABLE1
from models.scenario import Scenario
from ocp.problems import mission as missions
from ocp.problems.relay import (
    ELASTIC_STEPS_PER_PHASE,
    RELAY,
    RelayOptions,
    design_length,
    options_for,
    solve_relay,
)
from studies.runner.plotting import ALTITUDE_COLORS, figure, legend_outside
from studies.runner.registry import StudyContext, StudyOutput, converged, study, time_histories

DIFF_COLUMNS = {"d_theta_K_deg": "d_theta_K_elastic_deg", "d_entry_angle_deg": "d_entry_angle_elastic_deg",
                "d_entry_speed_m_s": "d_entry_speed_elastic_m_s", "d_T2_N": "d_T2_elastic_N"}
"""Written names of the elastic-minus-rigid columns (d_entry_angle_deg elsewhere is minus Table 1's)."""
PLOT_EVERY = 4
"""Keep every 4th trajectory sample for the figure (the slack intervals use all of them)."""


def _record(problem, length_m, guess=None, law=RELAY) -> tuple[dict, object]:
    """The law's BVP of one case with the problem's tether model; (summary, solution)."""
    sol = solve_relay(problem, length_m, guess=guess, options=options_for(problem.model), law=law)
    return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in sol.summary().items()}, sol


def _tether_state(problem, sol, rigid_sol) -> dict:
    """Stretch, the tether's own tension (models.elastic.tension before the lock, locked_tension after),
    the slack intervals (start, end at the next taut sample, s) and the series for the figure."""
    x, t, lock = sol.trajectory["x"], sol.trajectory["t"], sol.trajectory["lock_index"]
    stretch = x[:, 5] - x[:, 2]
    force = np.concatenate([np.asarray(tension()(x[:lock].T, problem.params)).ravel(),
                            np.asarray(locked_tension()(x[lock:].T, problem.params)).ravel()])
    slack = stretch <= 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], slack.astype(int), [0]])))
    intervals = [{"start_s": float(t[a]), "end_s": float(t[min(b, len(t) - 1)]),
                  "duration_s": float(t[min(b, len(t) - 1)] - t[a]),
                  "slack_samples": int(b - a),
                  "phase": "swing" if a >= lock else "deployment"} for a, b in zip(edges[::2], edges[1::2])]
    k = slice(None, None, PLOT_EVERY)
    return {"min_stretch_m": float(stretch.min()), "stretch_at_cut_m": float(stretch[-1]),
            "max_elastic_tension_N": float(force.max()), "slack_fraction": float(np.mean(slack)),
            "max_tension_while_slack_N": float(np.abs(force[slack]).max()) if slack.any() else 0.0,
            "min_tension_N": float(force.min()), "sample_spacing_max_s": float(np.diff(t).max()),
            "slack_intervals": intervals,
            "series": {"t": t[k].tolist(), "stretch": stretch[k].tolist(), "F": force[k].tolist(),
                       "t_rigid": rigid_sol.trajectory["t"].tolist(),
                       "T_rigid": rigid_sol.trajectory["T"].tolist()}}


def _elastic_case(scenario_dict: dict, case: dict) -> dict:
    """One Table 1 row, or a user's mission (``case["mission"]``: its orbit, law and length), with the
    rigid and the elastic tether (and the elastic one at half the steps)."""
    if "mission" in case:
        m = missions.from_dict(case["mission"])
        s, law, rigid, elastic = m.scenario, m.law, m.problem(), m.problem("elastic")
    else:
        s, law = Scenario(**scenario_dict), RELAY
        rigid = DeorbitProblem.circular(s, case["altitude_km"])
        elastic = DeorbitProblem.circular(s, case["altitude_km"], tether="elastic")
    rec_r, sol_r = _record(rigid, case["length_m"], law=law)
    rec_e, sol_e = _record(elastic, case["length_m"], guess=sol_r if sol_r.converged else None, law=law)
    coarse = solve_relay(elastic, case["length_m"], guess=sol_e if sol_e.converged else None, law=law,
                         options=RelayOptions(steps_per_phase=ELASTIC_STEPS_PER_PHASE // 2))
    nan = float("nan")
    if sol_e.converged:
        tether_state = _tether_state(elastic, sol_e, sol_r)
    else:
        tether_state = dict.fromkeys(("min_stretch_m", "stretch_at_cut_m", "max_elastic_tension_N",
                                      "slack_fraction", "max_tension_while_slack_N"), nan)
    step_ok = sol_e.converged and coarse.converged
    return {
        **case, "status": "converged" if sol_r.converged and step_ok else "not_converged",
        "reason": f"rigid: {rec_r['reason']}; elastic: {rec_e['reason']}; "
                  f"elastic at half the steps: {coarse.reason}",
        "rigid": rec_r, "elastic": rec_e, **tether_state,
        "timeseries": time_histories(rigid=sol_r, elastic=sol_e),
        "sigma_at_r0_rad_s": frequency(s.r0_m, s),
        "step_check_converged": bool(coarse.converged),
        "step_check_theta_K_deg": float(np.degrees(coarse.theta_K - sol_e.theta_K)) if step_ok else nan,
        "step_check_entry_deg": (coarse.entry.flight_path_angle_deg - sol_e.entry.flight_path_angle_deg
                                 if step_ok else nan),
    }


@study("elastic_effect", "Rigid vs elastic tether for the Table 1 cases",
       "Ishkov & Sheynikov 2009, eq. (1) lines 5-6, Table 1",
       lowest_orbit_km=float(TABLE1.altitude_km.min()))
def elastic_effect(ctx: StudyContext) -> StudyOutput:
    rows = TABLE1.iloc[[CALIBRATION_ROW]] if ctx.quick else TABLE1
    cases = [{"length_m": float(r.length_m), "altitude_km": float(r.altitude_km)} for r in rows.itertuples()]
    if ctx.mission is not None and not ctx.mission.paper_grid:  # a user's mission at its own length
        m = ctx.mission
        length = m.length_m if m.length_m is not None else design_length(m.problem(), law=m.law).length_m
        cases = [{"length_m": float(length), "altitude_km": (m.problem().orbit.semi_major_axis
                                                             - m.scenario.earth_radius) / 1e3,
                  "mission": m.to_dict()}]
    records = ctx.map(_elastic_case, cases, desc="elastic_effect")
    out = []
    for c, rec in zip(cases, records):
        # a solve that did not converge gives no numbers (its last iterate is not an answer)
        r, e = (part if converged(part) else {} for part in (rec.get("rigid", {}), rec.get("elastic", {})))
        out.append({
            **{k: v for k, v in c.items() if k != "mission"}, "theta_K_rigid_deg": r.get("theta_K_deg"),
            "theta_K_elastic_deg": e.get("theta_K_deg"),
            "d_theta_K_deg": _diff(e, r, "theta_K_deg"),
            "entry_angle_rigid_deg": r.get("entry_angle_deg"),
            "entry_angle_elastic_deg": e.get("entry_angle_deg"),
            "d_entry_angle_deg": _diff(e, r, "entry_angle_deg"),
            "d_entry_speed_m_s": None if _diff(e, r, "entry_speed_km_s") is None
            else 1e3 * _diff(e, r, "entry_speed_km_s"),
            "T2_rigid_N": r.get("T2_N"), "d_T2_N": _diff(e, r, "T2_N"),
            "stretch_at_cut_m": rec.get("stretch_at_cut_m"),
            "max_tension_while_slack_N": rec.get("max_tension_while_slack_N"),
            "min_tension_N": rec.get("min_tension_N"),
            "n_slack_intervals": len(rec["slack_intervals"]) if "slack_intervals" in rec else None,
            "min_stretch_m": rec.get("min_stretch_m"), "slack_fraction": rec.get("slack_fraction"),
            "max_elastic_tension_N": rec.get("max_elastic_tension_N"),
            "step_check_theta_K_deg": rec.get("step_check_theta_K_deg"),
            "step_check_entry_deg": rec.get("step_check_entry_deg"),
            "step_check_converged": rec.get("step_check_converged"),
            "status": rec.get("status", "failed"), "reason": rec.get("reason"),
        })
    table = pd.DataFrame(out)
    s = ctx.scenario
    ok = table[converged(table)]
    spacing = max(r.get("sample_spacing_max_s", 0) for r in records)
    slack = pd.DataFrame([{"altitude_km": c["altitude_km"], "length_m": c["length_m"], **iv}
                          for c, rec in zip(cases, records) for iv in rec.get("slack_intervals", [])],
                         columns=["altitude_km", "length_m", "start_s", "end_s", "duration_s",
                                  "slack_samples", "phase"])
    summary = "\n".join([
        f"Elastic tether: E S = {s.tether_axial_stiffness_N:g} N, zeta = {s.tether_damping_ratio:g}; "
        f"{ELASTIC_STEPS_PER_PHASE} RK4 steps per phase (step_check_*: the change at half of them).",
        f"Over {len(ok)} converged of {len(table)} cases: max |d theta_K| = "
        f"{ok.d_theta_K_deg.abs().max():.2e} deg, max |d entry angle| = "
        f"{ok.d_entry_angle_deg.abs().max():.2e} "
        f"deg, max |d entry speed| = {ok.d_entry_speed_m_s.abs().max():.2e} m/s.",
        f"Stretch at the cut {ok.stretch_at_cut_m.min():.2f} to {ok.stretch_at_cut_m.max():.2f} m; "
        f"{int((ok.min_stretch_m < 0).sum())} of {len(ok)} cases go slack (min stretch "
        f"{ok.min_stretch_m.min():.2f} m; at most {ok.slack_fraction.max():.1%} of the samples) in "
        f"{len(slack)} intervals (table elastic_slack: "
        + ", ".join(f"{int(a)} km: {g.duration_s.sum():.0f} s in {len(g)} ({', '.join(sorted(set(g.phase)))})"
                    for a, g in slack.groupby("altitude_km"))
        + f"; start and end to the next taut sample, spacing at most {spacing:.1f} s). "
        f"The model's tension while slack is at most {ok.max_tension_while_slack_N.max():.1e} N and never "
        f"negative (min {ok.min_tension_N.min():.1e} N): F = max(0, ...) holds. Largest elastic tension "
        f"{ok.max_elastic_tension_N.max():.3f} N. Integrator-error estimate (step_check_*): max |d theta_K| "
        f"{ok.step_check_theta_K_deg.abs().max():.1e} deg, max |d entry angle| "
        f"{ok.step_check_entry_deg.abs().max():.1e} deg.",
        _rigid_verdict(ok),
    ]) if len(ok) else "No case converged."
    figures = {"elastic_stretch_tension": _figure(cases, records)}
    verdict, key_numbers = f"no case converged ({len(table)} run)", []
    if len(ok):
        gap = (ok.entry_angle_rigid_deg - ok.altitude_km.map(TABLE1.set_index("altitude_km").entry_angle_deg))
        d_angle = ok.d_entry_angle_deg.abs().max()
        verdict = (f"{len(ok)}/{len(table)} cases converged; elastic minus rigid at most {d_angle:.1e} "
                   f"deg in the entry angle, {d_angle / gap.abs().min():.1%} of the rigid model's smallest "
                   "gap to Table 1")
        stretch = ok.stretch_at_cut_m
        key_numbers = [("max |elastic - rigid| entry angle", f"{d_angle:.1e} deg", "rigid tether (paper)"),
                       ("stretch at the cut", f"{stretch.min():.2f}-{stretch.max():.2f} m", "-")]
    return StudyOutput(tables={"elastic_effect": table.rename(columns=DIFF_COLUMNS), "elastic_slack": slack},
                       figures=figures,
                       verdict=verdict, key_numbers=key_numbers,
                       cases=[{k: v for k, v in r.items() if k != "series"} for r in records],
                       summary=summary)


def _figure(cases, records):
    """Stretch and tension against time, elastic (own tension) against rigid (commanded, then locked)."""
    fig, (ax1, ax2) = figure(2, 1, width=9, height=3.2)
    for c, rec in zip(cases, records):
        ser = rec.get("series")
        if ser is None:
            continue
        color = ALTITUDE_COLORS(c["altitude_km"])
        label = f"{c['altitude_km']:.0f} km, L = {c['length_m'] / 1e3:.1f} km"
        ax1.plot(ser["t"], ser["stretch"], color=color, lw=0.8, label=label)
        ax2.plot(ser["t"], ser["F"], color=color, lw=0.6, alpha=0.7)
        ax2.plot(ser["t_rigid"], ser["T_rigid"], color=color, lw=1.5, ls="--")
    ax2.plot([], [], color="k", lw=0.6, label="elastic (own tension)")
    ax2.plot([], [], color="k", lw=1.5, ls="--", label="rigid")
    ax1.axhline(0, color="k", lw=0.8)
    ax1.set(ylabel="stretch rs - r, m", title="Elastic tether: stretch (below 0: slack; rigid: 0)")
    ax2.set(xlabel="time from the start of deployment, s", ylabel="tension, N",
            title="Tension: elastic tether's own (solid) against the rigid one's (dashed)")
    legend_outside(ax1)
    legend_outside(ax2)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    return fig


def _rigid_verdict(ok: pd.DataFrame) -> str:
    """Elastic minus rigid, judged against the rigid model's own results and its own gap to Table 1."""
    paper = TABLE1.set_index("altitude_km").entry_angle_deg
    gap = (ok.entry_angle_rigid_deg - ok.altitude_km.map(paper)).abs()
    d_angle, d_theta = ok.d_entry_angle_deg.abs(), ok.d_theta_K_deg.abs()
    rel_t2 = (ok.d_T2_N / ok.T2_rigid_N).abs()
    step = ok.step_check_entry_deg.abs().max()
    small = d_angle.max() < 0.1 * gap.min()
    return (
        f"Judged by the package's own rigid results: elastic minus rigid is at most {d_angle.max():.1e} deg "
        f"in the entry angle ({d_angle.max() / gap.min():.1%} of the rigid model's own smallest gap to "
        f"Table 1, {gap.min():.3f} deg; {d_angle.max() / max(step, 1e-300):.0f} times the elastic "
        f"integration-error estimate {step:.1e} deg), {d_theta.max():.1e} deg in theta_K and "
        f"{rel_t2.max():.1e} relative in T2: "
        + ("the tether's elasticity is negligible next to what separates the package from the paper."
           if small else "the tether's elasticity is not negligible next to the rigid model's gap to the "
           "paper."))


def _diff(a: dict, b: dict, key: str):
    va, vb = a.get(key), b.get(key)
    return None if va is None or vb is None else float(va) - float(vb)
