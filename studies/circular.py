"""Circular-orbit parametric study ``circular_sweep``: Ishkov & Sheynikov 2009, section 1.4, figs. 4-7.

For every (altitude 250-550 km, L 25-37 km) the relay boundary value problem, the
swing, the cut and the two-body flight to the interface
(:func:`ocp.problems.relay.solve_relay`), solved along paths with continuation
(:mod:`studies.sweep`); with the k-variation families at 400 km for fig. 7.
"""

from __future__ import annotations

import numpy as np

from models.ishkov2009 import ACCEPTABLE_BAND_DEG, tension_fit_N, theta_max_fit_deg
from studies.plotting import FAILED_STYLE, figure, mark_failed_at_floor
from studies.registry import StudyContext, StudyOutput, converged, study
from studies.sweep import (
    FAMILY_COLUMNS,
    FIT12_ALTITUDE_KM,
    case_records,
    grids,
    status_line,
    sweep_and_families,
)

NO_ENTRY_STYLE = dict(marker="o", markerfacecolor="none", color="black", linestyle="none")

def _by_altitude(ax, frame, y, label_fmt="{:.0f} km", ok_mask=None, line_kw=None):
    """One line per altitude through the good points; failed points as red crosses
    on the lower edge (their values are meaningless)."""
    ok_mask = converged(frame) if ok_mask is None else ok_mask
    for h, group in frame.groupby("altitude_km"):
        good = group[ok_mask.loc[group.index]]
        ax.plot(good["length_m"] / 1e3, good[y], marker=".", label=label_fmt.format(h), **(line_kw or {}))
    mark_failed_at_floor(ax, frame.loc[~converged(frame), "length_m"] / 1e3)


def _fig4(frame, scenario):
    fig, ax = figure(width=7, height=4.5)
    reached = converged(frame) & frame["entry_reached"]
    _by_altitude(ax, frame, "entry_angle_deg", ok_mask=reached)
    miss = frame[converged(frame) & ~frame["entry_reached"]]
    if len(miss):
        ax.plot(miss["length_m"] / 1e3, np.zeros(len(miss)), label="no entry (perigee above interface)",
                **NO_ENTRY_STYLE)
    ax.axhspan(*ACCEPTABLE_BAND_DEG, color="0.9", zorder=0, label="acceptable band -1.3..-1.8 deg")
    ax.axhline(scenario.entry_angle_target_deg, color="0.5", lw=0.8, ls=":")
    ax.set(xlabel="tether length L, km", ylabel="entry angle at interface, deg",
           title=f"Fig. 4: entry angle at {scenario.interface_altitude_km:.0f} km vs L (exact chain)")
    ax.legend(fontsize=7, ncol=2)
    return fig


def _altitude_figure(frame, columns, ylabel, title, fit=None):
    """One panel of ``columns`` (name -> (label format, line style)) against L per altitude,
    optionally with a reference curve ``fit(L)`` (label, function)."""
    fig, ax = figure(width=7, height=4.5)
    for column, (label_fmt, ls) in columns.items():
        ax.set_prop_cycle(None)
        _by_altitude(ax, frame, column, label_fmt=label_fmt, line_kw={"ls": ls})
    if fit is not None:
        L = np.linspace(frame["length_m"].min(), frame["length_m"].max(), 50)
        ax.plot(L / 1e3, fit[1](L), "k--", label=fit[0])
    ax.set(xlabel="tether length L, km", ylabel=ylabel, title=title)
    ax.legend(fontsize=6, ncol=2)
    return fig


def _fig7(family, altitude_km):
    fig, ax = figure(width=7, height=4.5)
    sub = family[family["altitude_km"] == altitude_km]
    styles = {"T1_N": "-", "r0_m": "--"}
    for (key, L), group in sub.groupby(["family", "length_m"]):
        good = group[converged(group)].sort_values("k")
        ax.plot(good["k"], good["T2_N"], styles.get(key, ":"), marker=".",
                label=f"L = {L / 1e3:.0f} km, vary {key}")
    k = np.linspace(0.77, 0.94, 50)
    ax.plot(k, tension_fit_N(k), "k", lw=2, alpha=0.5, label="paper (12)")
    n_failed = int((~converged(sub)).sum())
    if n_failed:  # their k is unknown: one cross in the lower left corner, counted
        x0, y0 = ax.get_xlim()[0], ax.get_ylim()[0]
        ax.plot([x0], [y0], label=f"not converged: {n_failed} cases", clip_on=False, **FAILED_STYLE)
    ax.set(xlabel="k = (r_n - L_first) / (L - L_first)", ylabel="T2, N",
           title=f"Fig. 7: T2 vs k at {altitude_km:.0f} km (solid: T1 varied; dashed: r0 varied)")
    ax.legend(fontsize=6, ncol=2)
    return fig


SWEEP_COLUMNS = ["altitude_km", "length_m", "status", "entry_reached", "entry_angle_deg",
                 "entry_speed_km_s", "theta_K_deg", "theta_max_fit7_deg", "T2_N", "r_n_m", "k",
                 "max_deploy_tension_N", "max_tension_N", "delta_v_m_s", "release_altitude_km",
                 "reason", "solver_method", "solver_status", "iterations", "residual_norm",
                 "start", "attempts", "wall_time_s", "case_wall_time_s"]


@study("circular_sweep", "Circular orbits 250-550 km, L = 25-37 km: relay BVP, swing, cut, entry",
       "Ishkov & Sheynikov 2009, section 1.4, figs. 4-7")
def circular_sweep(ctx: StudyContext, altitudes_km=None, lengths_m=None) -> StudyOutput:
    """The sweep; ``altitudes_km`` / ``lengths_m`` give a finer grid from Python."""
    alts, lens, fam_lens, families = grids(ctx.quick, ctx.fine)
    alts = tuple(altitudes_km) if altitudes_km is not None else alts
    lens = tuple(lengths_m) if lengths_m is not None else lens
    frame, family = sweep_and_families(ctx, alts, lens, (FIT12_ALTITUDE_KM,), fam_lens, families)
    ok = frame[converged(frame)]
    summary = "\n".join([
        status_line(frame, "Sweep"), status_line(family, "k families at 400 km"), "",
        f"theta_max = {ok['theta_K_deg'].min():.2f} .. {ok['theta_K_deg'].max():.2f} deg; "
        f"T2 = {ok['T2_N'].min():.3f} .. {ok['T2_N'].max():.3f} N (paper: tensions 0.9-2.5 N); "
        f"maximum tension including the locked swing {ok['max_tension_N'].min():.2f} .. "
        f"{ok['max_tension_N'].max():.2f} N; k = {ok['k'].min():.3f} .. {ok['k'].max():.3f} "
        "(paper: 0.77-0.94).",
        f"{int((ok['entry_reached'] == False).sum())} converged cases release the capsule on an orbit "  # noqa: E712
        "whose perigee stays above the interface (no entry; hollow circles in fig. 4).",
        "Fig. 7: with T1 and r0 fixed each L has one k, so k is varied by T1 (solid) or by "
        "the first-stage length r0 = L_first (dashed), the other parameter kept.",
        "Red crosses on the lower edge of a figure mark cases that did not converge.",
    ])
    return StudyOutput(
        tables={"sweep": frame[SWEEP_COLUMNS], "k_families_400km": family[FAMILY_COLUMNS]},
        figures={"fig4_entry_angle": _fig4(frame, ctx.scenario), "fig5_max_tension": _altitude_figure(
                     frame, {"max_deploy_tension_N": ("{:.0f} km", "-"),
                             "max_tension_N": ("{:.0f} km, incl. swing", "--")}, "maximum tension, N",
                     "Fig. 5: maximum tension vs L (solid: deployment, max(T1, T2); dashed: incl. swing)"),
                 "fig6_theta_max": _altitude_figure(
                     frame, {"theta_K_deg": ("{:.0f} km", "-")}, "theta_max, deg",
                     "Fig. 6: maximum deflection theta_max vs L", ("paper fit (7)", theta_max_fit_deg)),
                 "fig7_T2_vs_k": _fig7(family, FIT12_ALTITUDE_KM)},
        cases=case_records(frame, ["altitude_km", "length_m"])
        + case_records(family, ["family", "family_value", "altitude_km", "length_m"]),
        summary=summary,
    )
