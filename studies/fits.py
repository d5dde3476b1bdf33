"""Study ``fits``: the paper's analytic fits (7), (12), (13) refitted from this package's numbers.

Ishkov & Sheynikov 2009, section 1.5: (7) theta_max = a L + b, (12) T = c2 k^2 + c1 k
+ c0 at 400 km and (13) T = c2 k^2 + c1 k + cR R_op + c0, refitted by least squares
(:mod:`ocp.fitting`) from the circular grid (:mod:`studies.sweep`), with standard
errors and maximum deviations beside the printed coefficients and claimed accuracies.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models.ishkov2009 import CLAIMED_ACCURACY, PRINTED_FITS, tension_fit_N, theta_max_fit_deg
from ocp.fitting import LinearFit, least_squares
from studies import sweep as grid
from studies.runner.plotting import (
    ALTITUDE_COLORS,
    axis_label,
    caption,
    figure,
    legend_on_top,
    mark_failed_at_floor,
)
from studies.runner.registry import StudyContext, StudyOutput, converged, study


def _fit(design: np.ndarray, y: np.ndarray, names) -> LinearFit:
    """:func:`ocp.fitting.least_squares` on the converged points; NaN coefficients and standard errors when
    they cannot determine the fit (too few points, or a term that does not vary: every case failed, say),
    so the tables show it (their ``n_points`` and ``n_failed_excluded`` say why)."""
    try:
        return least_squares(design, y, names)
    except ValueError:
        nan = np.full(len(names), np.nan)
        return LinearFit(tuple(names), nan, nan, np.full(len(y), np.nan))


def _fit7(frame):
    ok = frame[converged(frame)]
    L, th = ok["length_m"].to_numpy(), ok["theta_K_deg"].to_numpy()
    return _fit(np.column_stack([L, np.ones_like(L)]), th, ("a_deg_per_m", "b_deg")), L, th


def _design_k(k, h_km=None):
    cols = [k**2, k] + ([h_km] if h_km is not None else []) + [np.ones_like(k)]
    return np.column_stack(cols)


def _coef_rows(fit_name, family, fit: LinearFit, printed: dict):
    return [{"fit": fit_name, "family": family, "term": n, "printed": printed.get(n, np.nan),
             "fitted": c, "std_error": e}
            for n, c, e in zip(fit.names, fit.coefficients, fit.standard_errors)]


def _side_by_side(coef_table: pd.DataFrame, families) -> pd.DataFrame:
    """Fits (12) and (13) of every k family in adjacent columns: 'value +- standard error'."""
    out = coef_table.drop_duplicates(["fit", "term"])[["fit", "term", "printed"]].reset_index(drop=True)
    for key in families:
        part = coef_table[coef_table.family == key].set_index(["fit", "term"])
        out[f"fitted_{key.split('_')[0]}_family"] = [
            f"{part.fitted[(f, t)]:.4g} +- {part.std_error[(f, t)]:.2g}" if (f, t) in part.index else ""
            for f, t in zip(out.fit, out.term)]
    return out[out.fit != "7"].reset_index(drop=True)


FIT_UNIT = {"7": "deg", "12": "N", "13": "N"}
"""Unit of each fit's fitted quantity (theta_max, T2): its deviation columns carry it."""
ACCURACY_COLUMNS = ["fit", "family", "n_points", "n_failed_excluded",
                    *(f"{who}_max_dev_{side}_{unit}" for unit in ("deg", "N") for who in ("refit", "printed")
                      for side in ("plus", "minus")),
                    "refit_max_rel_dev_pct", "printed_max_rel_dev_pct", "claimed"]
"""fit_accuracy's columns: one unit per column (a row fills those of its fit's unit, NaN in the others)."""


def _extreme(reduce, values) -> float:
    """``reduce`` (np.max, np.min) of the values; NaN when there are none (no converged point)."""
    return float(reduce(values)) if len(values) else np.nan


def _accuracy_row(fit_name, family, fit: LinearFit, y, printed_pred, n_failed):
    dev_printed, unit = y - printed_pred, FIT_UNIT[fit_name]
    return {"fit": fit_name, "family": family, "n_points": len(y), "n_failed_excluded": n_failed,
            f"refit_max_dev_plus_{unit}": _extreme(np.max, fit.residuals),
            f"refit_max_dev_minus_{unit}": _extreme(np.min, fit.residuals),
            "refit_max_rel_dev_pct": _extreme(np.max, 100 * np.abs(fit.residuals / y)),
            f"printed_max_dev_plus_{unit}": _extreme(np.max, dev_printed),
            f"printed_max_dev_minus_{unit}": _extreme(np.min, dev_printed),
            "printed_max_rel_dev_pct": _extreme(np.max, 100 * np.abs(dev_printed / y)),
            "claimed": CLAIMED_ACCURACY[fit_name]}


FAMILY_WORDS = {"T1_N": "$T_1$ varied", "r0_m": "$r_0$ varied"}
"""How the legends name a k family."""


def _fits_figure(sweep, L7, fit7, th7, fig_data, side):
    """Fits (7), (12) by family and (13)'s residuals against the BVP, two panels a row at page width."""
    fig, axes = figure(2, 2, height=2.3)
    ok = sweep[converged(sweep)]
    for h, group in ok.groupby("altitude_km"):
        deviation = 100 * (theta_max_fit_deg(group["length_m"]) / group["theta_K_deg"] - 1)
        axes[0].plot(group["length_m"] / 1e3, deviation, marker=".", color=ALTITUDE_COLORS(h),
                     label=f"(7) at {h:.0f} km")
    axes[0].plot(L7 / 1e3, -100 * fit7.residuals / th7, "k.", ms=3, label="refit (7)")
    axes[0].axhspan(-0.5, 0.5, color="0.9", zorder=0, label="claimed 0.5 %")
    mark_failed_at_floor(axes[0], sweep.loc[~converged(sweep), "length_m"] / 1e3)
    axes[0].set(xlabel=axis_label("length_m", "km"), ylabel=r"fit $-$ BVP (% of $\theta_\mathrm{max}$)",
                title=r"(7) $\theta_\mathrm{max} = aL + b$")
    k_paper = np.linspace(0.77, 0.94, 60)  # the paper's k range for a converging BVP
    for j, (key, (k12, T12, fit12, k13, fit13)) in enumerate(fig_data.items()):
        ax = axes[1 + j]
        k = np.linspace(k12.min(), k12.max(), 60) if len(k12) else k12  # drawn only over its data
        c = side[side.fit == "12"].set_index("term")[f"fitted_{key.split('_')[0]}_family"]
        ax.plot(k12, T12, ".", color=f"C{j}", label=f"BVP, {FAMILY_WORDS.get(key, key)}")
        ax.plot(k, _design_k(k) @ fit12.coefficients, color=f"C{j}",
                label=f"refit, $c_2$ = {c['c2_N'].replace('+-', '±')}")
        ax.plot(k_paper, tension_fit_N(k_paper), "k", lw=1.5, alpha=0.5, label="printed (12), $c_2$ = 72.451")
        ax.set(xlabel=axis_label("k"), ylabel=axis_label("T2_N"),
               title=f"(12) at {grid.FIT12_ALTITUDE_KM:.0f} km, {FAMILY_WORDS.get(key, key)}")
        axes[-1].plot(k13, fit13.residuals, ".", color=f"C{j}", label=FAMILY_WORDS.get(key, key))
    axes[-1].axhspan(-0.06, 0.04, color="0.9", zorder=0, label="claimed +0.04/$-$0.06 N")
    axes[-1].set(xlabel=axis_label("k"), ylabel=r"BVP $-$ refit (N)", title="(13) residuals, all altitudes")
    for ax in (axes[0], axes[-1]):
        legend_on_top(ax)
    for ax in axes[1:-1]:
        ax.legend(loc="upper left")
    return caption(fig, "The paper's fits against the relay BVP: (7)'s deviation by tether length and "
                        "altitude, (12) refitted at 400 km on the two ways of varying k, and (13)'s "
                        "residuals at all altitudes, with the accuracy the paper claims shaded")


@study("fits", "The paper's analytic fits (7), (12), (13) refitted from this package's numbers",
       "Ishkov & Sheynikov 2009, section 1.5, eqs. (7), (12), (13)",
       lowest_orbit_km=min(grid.ALTITUDES_KM))
def fits(ctx: StudyContext) -> StudyOutput:
    alts, lens, fam_lens, families = grid.grids(ctx.quick, ctx.fine)
    sweep, family = grid.sweep_and_families(ctx, alts, lens, alts, fam_lens, families)

    fit7, L7, th7 = _fit7(sweep)
    coef = _coef_rows("7", "sweep", fit7, PRINTED_FITS["7"])
    acc = [_accuracy_row("7", "sweep", fit7, th7, theta_max_fit_deg(L7), int((~converged(sweep)).sum()))]
    fig_data = {}
    for key in families:
        sub = family[(family["family"] == key) & converged(family)]
        n_failed = int(((family["family"] == key) & ~converged(family)).sum())
        at = sub[sub["altitude_km"] == grid.FIT12_ALTITUDE_KM]
        k12, T12 = at["k"].to_numpy(), at["T2_N"].to_numpy()
        fit12 = _fit(_design_k(k12), T12, ("c2_N", "c1_N", "c0_N"))
        k13, h13, T13 = sub["k"].to_numpy(), sub["altitude_km"].to_numpy(), sub["T2_N"].to_numpy()
        fit13 = _fit(_design_k(k13, h13), T13, ("c2_N", "c1_N", "cR_N_per_km", "c0_N"))
        coef += _coef_rows("12", key, fit12, PRINTED_FITS["12"]) + _coef_rows("13", key, fit13,
                                                                              PRINTED_FITS["13"])
        acc += [_accuracy_row("12", key, fit12, T12, tension_fit_N(k12), n_failed),
                _accuracy_row("13", key, fit13, T13, tension_fit_N(k13, h13), n_failed)]
        fig_data[key] = (k12, T12, fit12, k13, fit13)
    coef_table, acc_table = pd.DataFrame(coef), pd.DataFrame(acc, columns=ACCURACY_COLUMNS)

    side = _side_by_side(coef_table, families)
    fig = _fits_figure(sweep, L7, fit7, th7, fig_data, side)

    c7 = fit7.as_dict()
    a7 = acc_table.iloc[0]
    lines = [
        grid.status_line(sweep, "Sweep"), grid.status_line(family, "k families"), "",
        f"(7): a = {c7['a_deg_per_m']:.4e} +/- {fit7.standard_errors[0]:.1e} deg/m (printed -5.887e-04), "
        f"b = {c7['b_deg']:.3f} +/- {fit7.standard_errors[1]:.3f} deg (printed -39.072); refit max deviation "
        f"{a7['refit_max_rel_dev_pct']:.2f} %, printed formula against these BVP results "
        f"{a7['printed_max_rel_dev_pct']:.2f} % (claimed 0.5 %).",
        "k variation: at fixed T1 and r0 the BVP has one solution per (altitude, L), so k is varied "
        "(a) by the friction tension T1 (family T1_N, r0 kept) and (b) by the first-stage length "
        "r0 = L_first (family r0_m, T1 kept), at the lengths "
        f"{', '.join(f'{L / 1e3:.0f}' for L in fam_lens)} km; each family is fitted on its own.",
    ]
    for key in families:
        f12 = coef_table[(coef_table["fit"] == "12") & (coef_table["family"] == key)]
        r13 = acc_table[(acc_table["fit"] == "13") & (acc_table["family"] == key)].iloc[0]
        c13 = coef_table[(coef_table["fit"] == "13") & (coef_table["family"] == key)].set_index("term")
        within = bool(np.all(np.abs(f12["fitted"] - f12["printed"]) <= 2 * f12["std_error"]))
        lines.append(
            f"family {key}: (12) c2, c1, c0 = " + ", ".join(
                f"{v:.2f} +/- {e:.2f}" for v, e in zip(f12["fitted"], f12["std_error"]))
            + f" (printed 72.451, -113.23, 45.217: {'all' if within else 'not all'} within 2 standard "
            f"errors); (13) cR = {c13.loc['cR_N_per_km', 'fitted']:.2e} "
            f"+/- {c13.loc['cR_N_per_km', 'std_error']:.1e} N/km (printed -6.23e-04), max deviation "
            f"+{r13['refit_max_dev_plus_N']:.3f} / {r13['refit_max_dev_minus_N']:.3f} N "
            "(claimed +0.04/-0.06 N).")
    c2 = coef_table[(coef_table.fit == "12") & (coef_table.term == "c2_N")].set_index("family")
    if len(c2) >= 2:
        (ka, a), (kb, b) = list(c2.iterrows())[:2]
        apart = abs(a.fitted - b.fitted) / np.hypot(a.std_error, b.std_error)
        lines.append(
            f"The refit depends on how k is varied: c2 = {a.fitted:.1f} +/- {a.std_error:.1f} N "
            f"(family {ka}) against {b.fitted:.1f} +/- {b.std_error:.1f} N (family {kb}), {apart:.1f} "
            "combined standard errors apart (table fit_12_13_by_family, figure panels 2-3). Any "
            "conclusion on (12) and (13), whether the printed coefficients are reproduced or not, "
            "depends on that choice, which the paper does not state.")
    lines += [
        "Units of R_op in (13): orbit altitude in km.  Only then do (12) and (13) agree at 400 km: "
        "45.45 - 0.000623 * 400 = 45.201 against 45.217 in (12) (radius in km would give "
        f"{45.45 - 0.000623 * (ctx.scenario.earth_radius_km + 400):.2f}).  The refitted slope cR is per km "
        "as well; it is the same whether altitude or radius is used, only c0 shifts.",
    ]
    c2_fit = coef_table[(coef_table.fit == "12") & (coef_table.term == "c2_N")]
    verdict = (f"(7) refit a = {c7['a_deg_per_m']:.4e} deg/m against the printed "
               f"{PRINTED_FITS['7']['a_deg_per_m']:.4e}, the printed (7) within "
               f"{a7['printed_max_rel_dev_pct']:.2f} % of the BVP (claimed {CLAIMED_ACCURACY['7']}); "
               "(12)'s c2 depends on how k is varied: " + ", ".join(
                   f"{r.fitted:.1f} +/- {r.std_error:.1f} N (vary {r.family})" for r in c2_fit.itertuples())
               + f" against the printed {PRINTED_FITS['12']['c2_N']}")
    key_numbers = [("(7) slope a", f"{c7['a_deg_per_m']:.4e} deg/m",
                    f"{PRINTED_FITS['7']['a_deg_per_m']:.4e} deg/m"),
                   ("(7) printed vs BVP, max", f"{a7['printed_max_rel_dev_pct']:.2f} %",
                    CLAIMED_ACCURACY["7"])]
    key_numbers += [(f"(12) c2, vary {r.family}", f"{r.fitted:.1f} N", f"{r.printed:g} N")
                    for r in c2_fit.itertuples()]
    return StudyOutput(
        verdict=verdict, key_numbers=key_numbers,
        tables={"fit_coefficients": coef_table, "fit_accuracy": acc_table,
                "fit_12_13_by_family": side,
                "k_families": family[grid.FAMILY_COLUMNS]},
        figures={"fits": fig},
        cases=grid.case_records(sweep, ["altitude_km", "length_m"])
        + grid.case_records(family, ["family", "family_value", "altitude_km", "length_m"]),
        summary="\n".join(lines),
    )
