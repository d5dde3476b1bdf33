"""Study ``analytic_chain``: the paper's printed entry formulas against the exact chain.

Ishkov & Sheynikov 2009, section 1.3 eqs. (7)-(9) and section 1.5 eqs. (8)-(11)
(:func:`models.ishkov2009.paper_entry`): entry angle and speed read as printed (R_op
in (7) and (8) of 1.3) and with the capsule's release radius R_op - L, against the
relay BVP, swing, cut and two-body flight on the circular grid (:mod:`studies.sweep`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models.ishkov2009 import ACCEPTABLE_BAND_DEG, paper_entry, theta_max_fit_deg
from models.scenario import Scenario
from studies.runner.plotting import (
    ALTITUDE_COLORS,
    axis_label,
    caption,
    figure,
    legend_below,
    mark_failed_at_floor,
    mark_no_entry,
    stagger_at_top,
)
from studies.runner.registry import StudyContext, StudyOutput, converged, study
from studies.sweep import ALTITUDES_KM, case_records, check_grid, grids, status_line, sweep_frame


def analytic_table(frame: pd.DataFrame, scenario: Scenario) -> pd.DataFrame:
    """Entry angle and speed of the paper's chain (10)-(11) against the exact chain.

    Readings: ``printed`` (R_op in (7), (8) of 1.3, theta_max from fit (7)),
    ``release`` (the capsule's release radius R_op - L there, fit (7)) and
    ``release_bvp`` (release radius, theta_max from this case's BVP: isolates the
    chain's own error from fit (7)'s).  R_op is the radius of the circular orbit.
    Errors are reading minus exact (deg, m/s); a reading has ``*_entry`` False where
    its arccos argument exceeds 1, and the exact side is only compared where the
    case converged and reached the interface (``compared``).
    """
    r_op = scenario.earth_radius + frame["altitude_km"].to_numpy() * 1e3
    L = frame["length_m"].to_numpy()
    theta_fit = np.radians(theta_max_fit_deg(L))
    theta_bvp = np.radians(frame["theta_K_deg"].to_numpy(dtype=float))
    out = frame[["altitude_km", "length_m", "status", "entry_reached", "entry_angle_deg",
                 "entry_speed_km_s"]].copy()
    out["compared"] = converged(out) & out["entry_reached"]
    exact_angle = out["entry_angle_deg"].to_numpy(dtype=float)
    exact_speed = 1e3 * out["entry_speed_km_s"].to_numpy(dtype=float)
    for name, reading, theta in (("printed", False, theta_fit), ("release", True, theta_fit),
                                 ("release_bvp", True, theta_bvp)):
        angle, speed, _ = paper_entry(r_op, L, theta, scenario.mu_earth_m3_s2, scenario.interface_radius,
                                      release_radius_reading=reading)
        angle_deg = np.degrees(angle)
        entry = np.isfinite(angle_deg)
        out[f"{name}_entry"] = entry
        out[f"{name}_angle_deg"] = angle_deg
        out[f"{name}_speed_km_s"] = speed / 1e3
        both = out["compared"].to_numpy() & entry
        out[f"{name}_angle_err_deg"] = np.where(both, angle_deg - exact_angle, np.nan)
        out[f"{name}_speed_err_m_s"] = np.where(out["compared"], speed - exact_speed, np.nan)
    return out


USABLE_ANGLE_ERROR_DEG = 0.05
"""A reading is usable if, inside the acceptable band -1.3..-1.8 deg, it always has an
entry and errs by at most a tenth of the band's 0.5 deg width."""
READINGS = {"printed": "printed (R_op in (7), (8) of 1.3)", "release": "release radius R_op - L",
            "release_bvp": "release radius, theta_max from the BVP"}


def verdict(table: pd.DataFrame) -> tuple[dict, list[str]]:
    """Per reading: usable or not, and where it fails, from :func:`analytic_table`'s errors."""
    cmp = table[table["compared"]]
    band = cmp[cmp["entry_angle_deg"].between(*ACCEPTABLE_BAND_DEG)]
    usable, lines = {}, []
    for name, text in READINGS.items():
        err = cmp[f"{name}_angle_err_deg"]
        missing = cmp[~cmp[f"{name}_entry"]]
        band_err = band[f"{name}_angle_err_deg"].abs()
        ok = (bool(band[f"{name}_entry"].all()) and len(band) > 0
              and float(band_err.max()) <= USABLE_ANGLE_ERROR_DEG)
        usable[name] = ok
        where = ""
        if err.notna().any():
            worst = cmp.loc[err.abs().idxmax()]
            where = (f"; largest |error| {abs(worst[f'{name}_angle_err_deg']):.3f} deg at "
                     f"{worst['altitude_km']:.0f} km, L = {worst['length_m'] / 1e3:.0f} km "
                     f"(exact {worst['entry_angle_deg']:.2f} deg)")
        lines.append(
            f"- {text}: {'USABLE' if ok else 'NOT usable'}. No entry (arccos argument > 1) in "
            f"{len(missing)} of {len(cmp)} compared cases"
            + (f" (altitudes {', '.join(f'{h:.0f}' for h in sorted(missing['altitude_km'].unique()))} km)"
               if len(missing) else "")
            + (f"; inside the band max |error| {band_err.max():.3f} deg" if band_err.notna().any() else "")
            + f"{where}; speed error {cmp[f'{name}_speed_err_m_s'].min():+.1f} .. "
            f"{cmp[f'{name}_speed_err_m_s'].max():+.1f} m/s.")
    return usable, lines


def _band_error(table: pd.DataFrame, name: str) -> float:
    """Largest |angle error| of reading ``name`` where the exact entry angle is inside the acceptable band."""
    cmp = table[table["compared"]]
    in_band = cmp["entry_angle_deg"].between(*ACCEPTABLE_BAND_DEG)
    return float(cmp.loc[in_band, f"{name}_angle_err_deg"].abs().max())


STYLES = {"printed": ":", "release": "-", "release_bvp": "--"}


def _figure(table: pd.DataFrame):
    """Angle and speed errors against L: colour per altitude, line style per reading; no-entry
    cases (exact chain, or the printed reading's arccos argument > 1) marked along the top."""
    fig, axes = figure(ncols=2, height=2.6)
    for name, ls in STYLES.items():
        for h, group in table.groupby("altitude_km"):
            for ax, col in zip(axes, (f"{name}_angle_err_deg", f"{name}_speed_err_m_s")):
                ax.plot(group["length_m"] / 1e3, group[col], ls, color=ALTITUDE_COLORS(h))
    for h in sorted(table["altitude_km"].unique()):
        axes[1].plot([], [], "-", color=ALTITUDE_COLORS(h), label=f"{h:.0f} km")
    for name, ls in STYLES.items():
        axes[1].plot([], [], ls, color="black", label=READINGS[name])
    exact_miss = table[converged(table) & ~table["entry_reached"].astype(bool)]
    formula_miss = table[table["compared"] & ~table["printed_entry"]]
    for ax in axes:
        mark_failed_at_floor(ax, table.loc[~converged(table), "length_m"] / 1e3)
        misses = pd.concat([exact_miss.assign(marker="o"), formula_miss.assign(marker="v")])
        y = stagger_at_top(ax, misses["altitude_km"])
        for marker, label in (("o", "exact chain: no entry"),
                              ("v", "printed reading: no entry\n(arccos argument > 1)")):
            mine = (misses["marker"] == marker).to_numpy()
            mark_no_entry(ax, misses["length_m"][mine] / 1e3, y[mine],
                          map(ALTITUDE_COLORS, misses["altitude_km"][mine]), label=label, marker=marker)
        ax.grid(alpha=0.3)
    for ax, unit, what in ((axes[0], "deg", "angle"), (axes[1], "m/s", "speed")):
        ax.set(xlabel=axis_label("length_m", "km"), ylabel=rf"formula $-$ exact ({unit})",
               title=f"Entry {what} error")
    legend_below(fig, axes[1:], ncols=3)
    return caption(fig, "The paper's analytic entry formulas under three readings minus the exact chain, "
                        "for the "
                        "entry angle and the entry speed, by tether length and orbit altitude; cases "
                        "without an "
                        "entry are marked along the top")


@study("analytic_chain", "Entry angle and speed: exact chain vs the paper's analytic formulas (10), (11)",
       "Ishkov & Sheynikov 2009, section 1.3 eqs. (7)-(9) and section 1.5 eqs. (8)-(11)",
       lowest_orbit_km=min(ALTITUDES_KM))
def analytic_chain(ctx: StudyContext) -> StudyOutput:
    alts, lens, _, _ = grids(ctx.quick, ctx.fine)
    check_grid(ctx.scenario, alts, lens)
    sweep = sweep_frame(ctx, alts, lens)
    table = analytic_table(sweep, ctx.scenario)
    fig = _figure(table)
    usable, lines = verdict(table)
    good = [READINGS[n] for n, ok in usable.items() if ok]
    summary = [
        status_line(sweep, "Sweep"), "",
        "Errors are formula minus exact chain (BVP, swing, cut, two-body flight), only where the exact "
        "case converged and reached the interface (column compared); theta_max from fit (7) unless said. "
        f"Usable means: always an entry and |angle error| <= {USABLE_ANGLE_ERROR_DEG} deg for exact "
        f"entry angles inside the band {ACCEPTABLE_BAND_DEG[0]}..{ACCEPTABLE_BAND_DEG[1]} deg.", *lines, "",
        "Verdict: " + ("usable reading(s): " + "; ".join(good) if good else "no reading is usable")
        + ". The errors of every reading grow towards the no-entry edge (short tethers on high orbits), "
        "where the entry is shallow.",
    ]
    band_err = {n: _band_error(table, n) for n in READINGS}
    line = "; ".join(f"{READINGS[n]}: {'usable' if ok else 'NOT usable'} (max |angle error| in the band "
                     f"{band_err[n]:.3f} deg)" for n, ok in usable.items())
    key_numbers = [(f"max angle error in the band, {n} reading", f"{band_err[n]:.3f} deg",
                    "none given (used as exact)") for n in ("printed", "release")]
    return StudyOutput(tables={"analytic_chain": table}, figures={"analytic_chain_errors": fig},
                       verdict=line, key_numbers=key_numbers,
                       cases=case_records(sweep, ["altitude_km", "length_m"]), summary="\n".join(summary))
