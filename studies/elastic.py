"""Study ``elastic_effect``: the rigid tether against the elastic one of eq. (1), for the Table 1 cases.

Ishkov & Sheynikov 2009, eq. (1) lines 5-6 (:mod:`models.elastic`): at the paper's
lengths, theta_K, the entry angle and speed with each tether model, the stretch, and
the elastic solve at half its RK4 steps as an estimate of its integration error.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.elastic import frequency, tension
from models.ishkov2009 import CALIBRATION_ROW, TABLE1
from models.scenario import Scenario
from ocp.problems.relay import ELASTIC_STEPS_PER_PHASE, RelayOptions, options_for, solve_relay
from studies.registry import StudyContext, StudyOutput, converged, study


def _record(problem, length_m, guess=None) -> tuple[dict, object]:
    """Relay solve of one case with the problem's tether model; (summary, solution)."""
    sol = solve_relay(problem, length_m, guess=guess, options=options_for(problem.model))
    return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in sol.summary().items()}, sol


def _elastic_case(scenario_dict: dict, case: dict) -> dict:
    """One Table 1 row with the rigid and the elastic tether (and the elastic one at half the steps)."""
    s = Scenario(**scenario_dict)
    rigid = DeorbitProblem.circular(s, case["altitude_km"])
    elastic = DeorbitProblem.circular(s, case["altitude_km"], tether="elastic")
    rec_r, sol_r = _record(rigid, case["length_m"])
    rec_e, sol_e = _record(elastic, case["length_m"], guess=sol_r if sol_r.converged else None)
    coarse = solve_relay(elastic, case["length_m"], guess=sol_e if sol_e.converged else None,
                         options=RelayOptions(steps_per_phase=ELASTIC_STEPS_PER_PHASE // 2))
    nan = float("nan")
    if sol_e.converged:
        x = sol_e.trajectory["x"]
        stretch = x[:, 5] - x[:, 2]
        force = np.asarray(tension()(x.T, elastic.params)).ravel()
        tether_state = {"min_stretch_m": float(stretch.min()), "stretch_at_cut_m": float(stretch[-1]),
                        "max_elastic_tension_N": float(force.max()),
                        "slack_fraction": float(np.mean(stretch <= 0))}
    else:
        tether_state = dict.fromkeys(("min_stretch_m", "stretch_at_cut_m", "max_elastic_tension_N",
                                      "slack_fraction"), nan)
    step_ok = sol_e.converged and coarse.converged
    return {
        **case, "status": "converged" if sol_r.converged and step_ok else "not_converged",
        "reason": f"rigid: {rec_r['reason']}; elastic: {rec_e['reason']}; "
                  f"elastic at half the steps: {coarse.reason}",
        "rigid": rec_r, "elastic": rec_e, **tether_state,
        "sigma_at_r0_rad_s": frequency(s.r0_m, s),
        "step_check_converged": bool(coarse.converged),
        "step_check_theta_K_deg": float(np.degrees(coarse.theta_K - sol_e.theta_K)) if step_ok else nan,
        "step_check_entry_deg": (coarse.entry.flight_path_angle_deg - sol_e.entry.flight_path_angle_deg
                                 if step_ok else nan),
    }


@study("elastic_effect", "Rigid vs elastic tether for the Table 1 cases",
       "Ishkov & Sheynikov 2009, eq. (1) lines 5-6, Table 1")
def elastic_effect(ctx: StudyContext) -> StudyOutput:
    rows = TABLE1.iloc[[CALIBRATION_ROW]] if ctx.quick else TABLE1
    cases = [{"length_m": float(r.length_m), "altitude_km": float(r.altitude_km)} for r in rows.itertuples()]
    records = ctx.map(_elastic_case, cases, desc="elastic_effect")
    out = []
    for c, rec in zip(cases, records):
        r, e = rec.get("rigid", {}), rec.get("elastic", {})
        out.append({
            **c, "theta_K_rigid_deg": r.get("theta_K_deg"), "theta_K_elastic_deg": e.get("theta_K_deg"),
            "d_theta_K_deg": _diff(e, r, "theta_K_deg"),
            "entry_angle_rigid_deg": r.get("entry_angle_deg"),
            "entry_angle_elastic_deg": e.get("entry_angle_deg"),
            "d_entry_angle_deg": _diff(e, r, "entry_angle_deg"),
            "d_entry_speed_m_s": None if _diff(e, r, "entry_speed_km_s") is None
            else 1e3 * _diff(e, r, "entry_speed_km_s"),
            "d_T2_N": _diff(e, r, "T2_N"), "stretch_at_cut_m": rec.get("stretch_at_cut_m"),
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
    summary = "\n".join([
        f"Elastic tether: E S = {s.tether_axial_stiffness_N:g} N, zeta = {s.tether_damping_ratio:g}; "
        f"{ELASTIC_STEPS_PER_PHASE} RK4 steps per phase (step_check_*: the change at half of them).",
        f"Over {len(ok)} converged of {len(table)} cases: max |d theta_K| = "
        f"{ok.d_theta_K_deg.abs().max():.2e} deg, max |d entry angle| = "
        f"{ok.d_entry_angle_deg.abs().max():.2e} "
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
    verdict = ("below half the last digit Table 1 prints, so the rigid model is accurate to the "
               "paper's digits" if not visible else
               f"visible in the digits Table 1 prints ({', '.join(visible)}), so the rigid model is "
               "not accurate to the paper's digits")
    return "Elastic minus rigid, max over the converged cases: " + "; ".join(parts) + f": {verdict}."


def _diff(a: dict, b: dict, key: str):
    va, vb = a.get(key), b.get(key)
    return None if va is None or vb is None else float(va) - float(vb)
