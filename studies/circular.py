"""Circular-orbit parametric study ``circular_sweep``: Ishkov & Sheynikov 2009, section 1.4, figs. 4-7.

For every (altitude 250-550 km, L 25-37 km) the relay boundary value problem, the
swing, the cut and the two-body flight to the interface
(:func:`ocp.problems.relay.solve_relay`), solved along paths with continuation
(:mod:`studies.sweep`); with the k-variation families at 400 km for fig. 7.
"""

from __future__ import annotations

import numpy as np

from models.ishkov2009 import ACCEPTABLE_BAND_DEG, tension_fit_N, theta_max_fit_deg
from studies.runner.plotting import (
    ALTITUDE_COLORS,
    FAILED_STYLE,
    LENGTH_COLORS,
    axis_label,
    caption,
    figure,
    legend_outside,
    mark_failed_at_floor,
    mark_no_entry,
)
from studies.runner.registry import StudyContext, StudyOutput, converged, study
from studies.sweep import (
    ALTITUDES_KM,
    FAMILY_COLUMNS,
    FIT12_ALTITUDE_KM,
    case_records,
    grids,
    status_line,
    sweep_and_families,
)

COINCIDE_DEG = 0.1
"""Fig. 6 says so when the altitudes' theta_max curves lie within this of each other at every L."""


def _by_altitude(ax, frame, y, ok_mask=None):
    """One line per altitude (its fixed colour) through the good points; failed points as red crosses
    on the lower edge (their values are meaningless)."""
    ok_mask = converged(frame) if ok_mask is None else ok_mask
    for h, group in frame.groupby("altitude_km"):
        good = group[ok_mask.loc[group.index]]
        ax.plot(good["length_m"] / 1e3, good[y], marker=".", color=ALTITUDE_COLORS(h), label=f"{h:.0f} km")
    mark_failed_at_floor(ax, frame.loc[~converged(frame), "length_m"] / 1e3)


FAMILY_WORDS = {"T1_N": "$T_1$ varied", "r0_m": "$r_0$ varied"}
"""How the legends name a k family."""


def _fig4(frame, scenario):
    fig, ax = figure(width=7.5, height=4.5)
    reached = converged(frame) & frame["entry_reached"]
    _by_altitude(ax, frame, "entry_angle_deg", ok_mask=reached)
    miss = frame[converged(frame) & ~frame["entry_reached"]]
    row = miss["altitude_km"].rank(method="dense") - 1  # one row per altitude, so none hides another
    mark_no_entry(ax, miss["length_m"] / 1e3, 0.06 * row, map(ALTITUDE_COLORS, miss["altitude_km"]),
                  label="no entry (perigee above\ninterface), drawn at 0\nand up, a row per altitude")
    ax.axhspan(*ACCEPTABLE_BAND_DEG, color="0.9", zorder=0, label="acceptable band\n-1.3..-1.8 deg")
    ax.axhline(scenario.entry_angle_target_deg, color="0.5", lw=0.8, ls=":")
    ax.set(xlabel=axis_label("length_m", "km"), ylabel=axis_label("entry_angle_deg"),
           title=f"Fig. 4: entry angle at {scenario.interface_altitude_km:.0f} km (exact chain)")
    legend_outside(ax)
    return caption(fig, f"Entry angle at the {scenario.interface_altitude_km:.0f} km interface by tether "
                        f"length "
                        "and orbit altitude (fig. 4), from the relay solution, the locked swing, the cut and "
                        "the exact two-body flight")


def _altitude_panels(frame, panels, title, fit=None):
    """Panels of ``(column, ylabel, panel title)`` against L, one line per altitude, one legend
    outside; optionally a reference curve ``fit = (label, f(L))`` on every panel."""
    fig, axes = figure(ncols=len(panels), width=5.0 * len(panels) + 1.5, height=4.2)
    axes = np.atleast_1d(axes)
    for ax, (column, ylabel, sub) in zip(axes, panels):
        _by_altitude(ax, frame, column)
        if fit is not None:
            L = np.linspace(frame["length_m"].min(), frame["length_m"].max(), 50)
            ax.plot(L / 1e3, fit[1](L), "k--", label=fit[0])
        ax.set(xlabel=axis_label("length_m", "km"), ylabel=ylabel, title=sub)
        ax.grid(alpha=0.3)
    legend_outside(axes[-1])
    return caption(fig, title), axes


def _fig5(frame):
    panels = [("max_deploy_tension_N", r"$\max T$ (N)", "Fig. 5: deployment, $\\max(T_1, T_2)$"),
              ("max_tension_N", r"$\max T$ (N)", "Fig. 5: with the locked swing")]
    fig, _ = _altitude_panels(frame, panels, "Largest tether tension by tether length and orbit altitude "
                                             "(fig. 5), during the deployment and with the locked swing")
    return fig


def _fig6(frame):
    fig, (ax,) = _altitude_panels(frame, [("theta_K_deg", r"$\theta_\mathrm{max} = \theta_K$ (deg)",
                                           "Fig. 6: largest deflection")],
                                  "Largest tether deflection from the local vertical by tether length and "
                                  "orbit "
                                  "altitude (fig. 6), with the paper's fit "
                                  "(7)", ("paper fit (7)", theta_max_fit_deg))
    ok = frame[converged(frame)]
    spread = ok.groupby("length_m")["theta_K_deg"].agg(lambda v: v.max() - v.min())
    if ok["altitude_km"].nunique() > 1 and float(spread.max()) < COINCIDE_DEG:
        ax.text(0.03, 0.04, f"the {ok['altitude_km'].nunique()} altitudes' curves coincide: spread at most "
                f"{spread.max():.3f} deg", transform=ax.transAxes, fontsize=8,
                bbox=dict(facecolor="white", edgecolor="0.7"))
    return fig


def _fig7(family, altitude_km):
    fig, ax = figure(width=7.5, height=4.5)
    sub = family[family["altitude_km"] == altitude_km]
    styles = {"T1_N": "-", "r0_m": "--"}
    for (key, L), group in sub.groupby(["family", "length_m"]):
        good = group[converged(group)].sort_values("k")
        ax.plot(good["k"], good["T2_N"], styles.get(key, ":"), marker=".", color=LENGTH_COLORS(L / 1e3),
                label=f"$L$ = {L / 1e3:.0f} km, {FAMILY_WORDS.get(key, key)}")
    k = np.linspace(0.77, 0.94, 50)
    ax.plot(k, tension_fit_N(k), "k", lw=2, alpha=0.5, label="paper (12)")
    n_failed = int((~converged(sub)).sum())
    if n_failed:  # their k is unknown: one cross in the lower left corner, counted
        x0, y0 = ax.get_xlim()[0], ax.get_ylim()[0]
        ax.plot([x0], [y0], label=f"not converged: {n_failed} cases", clip_on=False, **FAILED_STYLE)
    ax.set(xlabel=r"$k = (r_n - r_0) / (L - r_0)$", ylabel=axis_label("T2_N"),
           title=f"Fig. 7: $T_2$ against $k$ at {altitude_km:.0f} km")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    return caption(fig, f"Second-stage tension T2 by the paper's k at {altitude_km:.0f} km (fig. 7), k "
                        f"varied by "
                        "the first-stage tension T1 (solid) or by the first-stage length r0 (dashed), with "
                        "the "
                        "paper's fit (12)")


SWEEP_COLUMNS = ["altitude_km", "length_m", "status", "entry_reached", "entry_angle_deg",
                 "entry_speed_km_s", "theta_K_deg", "theta_max_fit7_deg", "T2_N", "r_n_m", "k",
                 "max_deploy_tension_N", "max_tension_N", "delta_v_m_s", "release_altitude_km",
                 "reason", "solver_method", "solver_status", "iterations", "residual_norm",
                 "start", "attempts", "wall_time_s", "case_wall_time_s"]


@study("circular_sweep", "Circular orbits 250-550 km, L = 25-37 km: relay BVP, swing, cut, entry",
       "Ishkov & Sheynikov 2009, section 1.4, figs. 4-7",
       lowest_orbit_km=min(ALTITUDES_KM))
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
        "whose perigee stays above the interface (no entry; hollow circles at 0 in fig. 4).",
        "Fig. 7: with T1 and r0 fixed each L has one k, so k is varied by T1 (solid) or by "
        "the first-stage length r0 = L_first (dashed), the other parameter kept.",
        "Red crosses on the lower edge of a figure mark cases that did not converge.",
    ])
    fit_err = (ok["theta_K_deg"] - ok["theta_max_fit7_deg"]).abs().max()
    verdict = (f"{int(converged(frame).sum())}/{len(frame)} sweep cases converged; theta_max within "
               f"{fit_err:.2f} deg of fit (7); T2 {ok['T2_N'].min():.2f}..{ok['T2_N'].max():.2f} N and "
               f"k {ok['k'].min():.2f}..{ok['k'].max():.2f} against the paper's 0.9-2.5 N and 0.77-0.94")
    key_numbers = [("T2 range", f"{ok['T2_N'].min():.2f}-{ok['T2_N'].max():.2f} N", "0.9-2.5 N"),
                   ("k range", f"{ok['k'].min():.2f}-{ok['k'].max():.2f}", "0.77-0.94")]
    return StudyOutput(
        verdict=verdict, key_numbers=key_numbers,
        tables={"sweep": frame[SWEEP_COLUMNS], "k_families_400km": family[FAMILY_COLUMNS]},
        figures={"fig4_entry_angle": _fig4(frame, ctx.scenario), "fig5_max_tension": _fig5(frame),
                 "fig6_theta_max": _fig6(frame), "fig7_T2_vs_k": _fig7(family, FIT12_ALTITUDE_KM)},
        cases=case_records(frame, ["altitude_km", "length_m"])
        + case_records(family, ["family", "family_value", "altitude_km", "length_m"]),
        summary=summary,
    )
