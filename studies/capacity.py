"""Study ``tension_capacity``: the free optimum against the brake's capacity Tmax.

Beyond Ishkov & Sheynikov 2009 (sec. 1.2 fixes Tmax): at 400 km, L = 31200 m, the free optimum
(:func:`ocp.problems.tether_ocp.solve_optimal`, refined and certified) for Tmax from the global
min-max bound (:mod:`ocp.problems.tether_minmax`, the smallest peak tension that deploys to L
and stops there within one orbit) up to 2.5 N: theta_K, the entry angle, the deployment time
and the arc structure.  It answers what a stronger brake buys and how small a brake can still
deorbit.  Below the relay law's T2 the relay law is infeasible and the optimum holds the tether
(V_r = 0) through the swing; at T2 the relay law is the locally unique control.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from models.tether import V_R
from ocp.problems.relay import solve_relay
from ocp.problems.tether_minmax import global_min_max
from ocp.problems.tether_ocp import TetherOCPOptions, solve_optimal, tether_data
from studies.runner.plotting import figure, legend_outside, mark_failed
from studies.runner.registry import StudyContext, StudyOutput, converged, study, time_histories

ALTITUDE_KM = 400.0
LENGTH_M = 31200.0
TMAX_N = (1.25, 1.3, 1.35, 1.4, 1.45, 1.5, 1.75, 2.0, 2.25, 2.5)
"""Tmax grid, N, beside the bound (+0.1 %) and T2 (the relay law's, at which it is the answer)."""
QUICK_TMAX_N = (1.4, 2.5)
INTERVALS = 100
"""Grid of the direct solves (the refined theta_K at 1.4 N is the same at N = 100 and 200 to 1e-8 deg)."""


def _setting(scenario: dict):
    problem = DeorbitProblem.circular(Scenario(**scenario), ALTITUDE_KM)
    return problem, solve_relay(problem, LENGTH_M)


def min_max_record(scenario: dict, case: dict) -> dict:
    """The min-max multi-start (a case, so it is stored like the others): the bound, every local
    optimum (peak, theta_K, entry angle, its starts) and the failed starts."""
    problem, rel = _setting(scenario)
    gm = global_min_max(problem, LENGTH_M, tether_data(problem, LENGTH_M, problem.scenario.Tmax_N), rel)
    return {"status": "converged" if gm.converged else "not_converged",
            "reason": "converged" if gm.converged else "the min-max multi-start found no feasible deployment "
                                                       "from any start",
            "bound_N": gm.bound_N, "optima": [o.to_dict() for o in gm.optima], "failed": list(gm.failed)}


def capacity_record(scenario: dict, case: dict) -> dict:
    """One Tmax: the certified free optimum's numbers (nan where the case failed)."""
    problem, rel = _setting(scenario)
    opt = solve_optimal(problem, LENGTH_M, tmax_N=case["tmax_N"], relay_solution=rel,
                        options=TetherOCPOptions(intervals=INTERVALS))
    s = opt.summary()
    keep = ("tmax_N", "guess", "theta_K_deg_optimal", "entry_angle_deg_optimal",
            "deployment_time_s_optimal", "sequence", "switch_count", "certificate", "certificate_margin",
            "certificate_sign_margin", "certificate_reason", "ocp_status", "theta_K_deg_relay", "T2_N_relay",
            "min_max_tmax_N",
            "max_tension_N_optimal", "ipopt_status", "iterations", "wall_time_s", "status", "reason")
    out = {k: s.get(k) for k in keep}
    out["hold_count"] = sum(V_R in a.state_bounds for a in opt.core_arcs)
    out["proven"] = s["certificate"] == "certified" or s["ocp_status"] == "degenerate-unique"
    out["timeseries"] = time_histories(optimal=opt)
    return out


@study("tension_capacity", "The free optimum against the brake's capacity Tmax, from the min-max bound",
       "beyond Ishkov & Sheynikov 2009, sec. 1.2: what a stronger brake buys, how small a brake "
       "still deorbits",
       lowest_orbit_km=ALTITUDE_KM)
def tension_capacity(ctx: StudyContext) -> StudyOutput:
    _, rel = _setting(ctx.scenario.to_dict())
    gm = ctx.map(min_max_record, [{}], desc="min-max multi-start")[0]
    bound = gm.get("bound_N", float("nan")) if converged(gm) else float("nan")
    optima_list = gm.get("optima", []) if converged(gm) else []
    grid = (QUICK_TMAX_N if ctx.quick else TMAX_N) + ((bound * 1.001,) if np.isfinite(bound) else ())
    if rel.converged and not ctx.quick:
        grid += (rel.T2_N,)
    cases = [{"tmax_N": float(t)} for t in sorted(grid)]
    records = ctx.map(capacity_record, cases, desc="tension capacity") if cases else []
    for r, c in zip(records, cases):
        r.setdefault("tmax_N", c["tmax_N"])
    table = pd.DataFrame(records, columns=[
        "tmax_N", "theta_K_deg_optimal", "entry_angle_deg_optimal", "deployment_time_s_optimal", "sequence",
        "hold_count", "switch_count", "guess", "certificate", "certificate_margin", "certificate_sign_margin",
        "ocp_status", "proven", "max_tension_N_optimal", "ipopt_status", "iterations", "wall_time_s",
        "status", "reason"])
    table["status"] = table["status"].fillna("failed")
    optima = pd.DataFrame([o | {"starts": ", ".join(o["starts"])} for o in optima_list],
                          columns=["peak_N", "theta_K_deg", "entry_angle_deg", "deployment_time_s", "starts",
                                   "method"])
    figures = {"tension_capacity": _figure(table, rel, bound)}
    proven = table[converged(table) & table["proven"].eq(True)]
    t2 = rel.T2_N if rel.converged else float("nan")
    summary = (
        f"{ALTITUDE_KM:.0f} km, L = {LENGTH_M:.0f} m, N = {INTERVALS}.  Min-max multi-start "
        f"({gm.get('status', 'failed')}; starts: "
        f"{', '.join(sorted({s for o in optima_list for s in o['starts']}))}; "
        f"failed: {', '.join(gm.get('failed', [])) or 'none'}): local optima "
        + ("; ".join(f"{o['peak_N']:.5g} N ({o['method']}; theta_K {o['theta_K_deg']:.3f} deg, entry "
                     f"{o['entry_angle_deg']:.4f} deg)" for o in optima_list) or gm.get("reason", "none"))
        + f".  No deployment needs less than {bound:.5g} N; the relay law needs T2 = {t2:.5g} N.\n\n"
        f"{len(proven)} of {len(table)} points proven (certified, or the relay law's degenerate point at "
        "T2); "
        "each row names its certificate.  theta_K against Tmax: "
        + ", ".join(f"{r.tmax_N:.4g} N: {r.theta_K_deg_optimal:.3f} deg ({r.certificate})"
                    for r in table.itertuples()) + ".")
    gain = (proven.theta_K_deg_optimal.max() - proven.theta_K_deg_optimal.min()) if len(proven) else np.nan
    verdict = (f"{len(proven)}/{len(table)} points proven; min-max bound {bound:.4g} N (relay T2 "
               f"{t2:.4g} N); |theta_K| grows by {gain:.2f} deg from the bound to 2.5 N")
    key_numbers = [("min-max bound", f"{bound:.4g} N" if optima_list else "not converged",
                    "T2 = 1.5037 N (relay law)"),
                   ("theta_K at the bound", f"{optima_list[0]['theta_K_deg']:.2f} deg" if optima_list
                    else "not converged", "-")]
    return StudyOutput(tables={"tension_capacity": table, "min_max_optima": optima}, figures=figures,
                       verdict=verdict, key_numbers=key_numbers, cases=[gm, *records], summary=summary)


def _figure(table: pd.DataFrame, rel, bound_N: float):
    fig, axes = figure(4, 1, width=7.0, height=2.2)
    ok = converged(table).to_numpy()
    proven = ok & table["proven"].eq(True).to_numpy()
    loose = ok & ~proven
    x = table["tmax_N"].to_numpy(dtype=float)
    columns = ("theta_K_deg_optimal", "entry_angle_deg_optimal", "deployment_time_s_optimal")
    labels = (r"$\theta_K$ (deg)", "entry angle (deg)", "deployment time (s)")
    relay = (np.degrees(rel.theta_K), rel.entry.flight_path_angle_deg if rel.entry.reaches else np.nan,
             rel.deployment_time_s) if rel.converged else (np.nan,) * 3
    for ax, col, lab, rv in zip(axes, columns, labels, relay):
        y = table[col].to_numpy(dtype=float)
        ax.plot(x[proven], y[proven], "o-", color="C0", label="free optimum, proven (certified; at T2 the\n"
                "relay law, the locally unique control)")
        if loose.any():
            ax.plot(x[loose], y[loose], "s", mfc="none", color="C1", label="converged, not certified")
        if rel.converged:
            ax.plot([rel.T2_N, x.max()], [rv, rv], "k--", lw=1.5,
                    label="relay law (feasible for Tmax >= T2)")
        ax.axvline(bound_N, color="grey", ls=":", lw=1, label="min-max bound")
        mark_failed(ax, x, y, ok)
        ax.set_ylabel(lab)
    ax = axes[3]  # the structure: holds on V_r = 0 and switches of each converged point
    for col, style, lab in (("hold_count", "o-", "holds (V_r = 0 arcs)"),
                            ("switch_count", "s--", "switches")):
        y = table[col].to_numpy(dtype=float)
        ax.plot(x[ok], y[ok], style, label=lab)
    ax.axvline(bound_N, color="grey", ls=":", lw=1)
    ax.set_ylabel("arcs")
    ax.yaxis.get_major_locator().set_params(integer=True)
    legend_outside(ax)
    axes[-1].set_xlabel(r"$T_{max}$ (N)")
    legend_outside(axes[0])
    return fig
