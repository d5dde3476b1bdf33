"""The dispersion study's statistics and its histogram figure (:mod:`studies.dispersion`).

Per Monte Carlo case: the entry angle's mean, 1-sigma and 1st/99th percentiles over the samples that
reach the interface, the corridor fraction over all samples (a no-entry sample is outside), the
one-at-a-time error budget, the reel reserve, and percentile-bootstrap 95 % intervals
(:func:`bootstrap_intervals`) on the mean, the 1-sigma and the corridor fraction.
"""

from __future__ import annotations

import numpy as np

from ocp.problems.monte_carlo import MonteCarlo
from studies.runner.plotting import ALTITUDE_COLORS, FAILED_STYLE, figure, legend_outside
from studies.runner.registry import converged

SETTINGS = MonteCarlo()
"""Corridor, samples per case (default resolution) and seed of the study."""
CORRIDOR_DEG = SETTINGS.corridor_deg
"""Entry corridor of the issue, deg (steepest, shallowest)."""
SEED = SETTINGS.seed  # fixed: the study is reproducible bit for bit
HIST_EDGES_DEG = np.linspace(-2.0, -1.0, 201)  # 0.005 deg bins; the 1-sigma spread is 0.01-0.05 deg
BOOTSTRAP = 1000
"""Resamples of the percentile-bootstrap 95 % intervals."""

def case_statistics(chunks: list[dict], corridor_deg=CORRIDOR_DEG) -> dict:
    """Statistics of one Monte Carlo case from its chunk records (all converged, first one first).

    No-entry samples (perigee above the interface) count as outside the corridor and
    are excluded from the angle and speed statistics; angles outside the histogram's
    range are counted in its edge bins (``outside_histogram`` says how many).
    """
    head = chunks[0]
    gamma = np.concatenate([np.asarray(c["entry_angle_deg"], dtype=float) for c in chunks])
    speed = np.concatenate([np.asarray(c["entry_speed_m_s"], dtype=float) for c in chunks])
    ok = np.isfinite(gamma)
    inside = ok & (gamma >= corridor_deg[0]) & (gamma <= corridor_deg[1])
    g = gamma[ok]
    counts, _ = np.histogram(np.clip(g, HIST_EDGES_DEG[0], HIST_EDGES_DEG[-1]), bins=HIST_EDGES_DEG)
    effects = head["effects_deg"]
    mc_wall = sum(c["mc_wall_time_s"] for c in chunks)
    lock_rate = np.concatenate([np.asarray(c["lock_rate_m_s"], dtype=float) for c in chunks])
    lock_length = np.concatenate([np.asarray(c["lock_length_m"], dtype=float) for c in chunks])
    stats = {
        "samples": int(gamma.size), "reached": int(ok.sum()), "no_entry": int((~ok).sum()),
        "nominal_entry_angle_deg": head["nominal_entry_angle_deg"],
        "nominal_entry_speed_km_s": head["nominal_entry_speed_km_s"],
        "chain_nominal_entry_angle_deg": head["chain_nominal_entry_angle_deg"],
        "corridor_fraction": float(inside.sum() / gamma.size),
        "linear_std_deg": float(np.sqrt(sum(v**2 for v in effects.values()))),
        "effects_deg": effects, "histogram": counts.tolist(),
        "outside_histogram": int(((g < HIST_EDGES_DEG[0]) | (g > HIST_EDGES_DEG[-1])).sum()),
        "samples_per_s": gamma.size / mc_wall, "mc_wall_time_s": mc_wall,
        # no-entry samples carry no lock numbers (NaN): the statistics are over the samples that have them
        "lock_rate_max_m_s": float(np.nanmax(lock_rate)) if np.isfinite(lock_rate).any() else float("nan"),
        "reserve_max_m": float(np.nanmax(lock_length) - head["length_m"]) if np.isfinite(lock_length).any()
        else float("nan"),
    }
    nan = float("nan")
    stats.update(bootstrap_intervals(gamma, corridor_deg))
    stats.update({
        "entry_angle_mean_deg": float(np.mean(g)) if g.size else nan,
        "entry_angle_std_deg": float(np.std(g)) if g.size else nan,
        "entry_angle_p01_deg": float(np.percentile(g, 1)) if g.size else nan,
        "entry_angle_p99_deg": float(np.percentile(g, 99)) if g.size else nan,
        "entry_speed_mean_km_s": float(np.mean(speed[ok]) / 1e3) if g.size else nan,
        "entry_speed_std_m_s": float(np.std(speed[ok])) if g.size else nan,
    })
    return stats


def bootstrap_intervals(gamma: np.ndarray, corridor_deg, seed: int = SEED,
                        resamples: int = BOOTSTRAP) -> dict:
    """Percentile-bootstrap 95 % intervals of the mean and the 1-sigma of the entry angle (over the
    samples that enter) and of the corridor fraction (over all; a no-entry sample, NaN, is outside),
    from the same ``resamples`` draws of the samples with replacement; NaN below 30 entering samples
    (no statistic on fewer)."""
    g = np.asarray(gamma, dtype=float)
    keys = ("entry_angle_mean_ci_low_deg", "entry_angle_mean_ci_high_deg", "entry_angle_std_ci_low_deg",
            "entry_angle_std_ci_high_deg", "corridor_fraction_ci_low", "corridor_fraction_ci_high")
    if np.isfinite(g).sum() < 30:
        return dict.fromkeys(keys, float("nan"))
    draws = g[np.random.default_rng(seed).integers(0, g.size, (resamples, g.size))]
    inside = np.mean((draws >= corridor_deg[0]) & (draws <= corridor_deg[1]), axis=1)
    out = []
    for values in (np.nanmean(draws, axis=1), np.nanstd(draws, axis=1), inside):
        out += [float(np.percentile(values, 2.5)), float(np.percentile(values, 97.5))]
    return dict(zip(keys, out))


STAT_KEYS = ("samples", "reached", "no_entry", "nominal_entry_angle_deg", "entry_angle_mean_deg",
              "entry_angle_mean_ci_low_deg", "entry_angle_mean_ci_high_deg", "entry_angle_std_deg",
              "entry_angle_std_ci_low_deg", "entry_angle_std_ci_high_deg", "entry_angle_p01_deg",
              "entry_angle_p99_deg", "linear_std_deg", "corridor_fraction", "corridor_fraction_ci_low",
              "corridor_fraction_ci_high", "outside_histogram", "nominal_entry_speed_km_s",
              "entry_speed_mean_km_s", "entry_speed_std_m_s", "lock_rate_max_m_s", "reserve_max_m",
              "samples_per_s")


def histogram_figure(cases, stats, n, lengths="paper"):
    """Histograms of the converged cases; no-entry samples and failed cases marked and counted."""
    centres = 0.5 * (HIST_EDGES_DEG[1:] + HIST_EDGES_DEG[:-1])
    fig, ax = figure(width=7)
    for case, st in zip(cases, stats):
        if "histogram" not in st:
            continue
        color = ALTITUDE_COLORS(case["altitude_km"])
        ax.step(centres, st["histogram"], where="mid", color=color, label=f"{case['altitude_km']:.0f} km"
                + (f", {st['no_entry']} no entry" if st["no_entry"] else ""))
        if st["no_entry"]:  # no angle: drawn beyond the shallow edge, height = count
            ax.plot([HIST_EDGES_DEG[-1]], [st["no_entry"]], marker=">", color=color, clip_on=False)
    if any(st.get("no_entry") for st in stats):
        ax.plot([], [], ">", color="k", label="no-entry samples (count,\nbeyond the shallow edge)")
    failed = [(case, st) for case, st in zip(cases, stats) if "histogram" not in st]
    if failed:
        ax.plot([c["nominal_entry_angle_deg"] for c, _ in failed], [0] * len(failed), clip_on=False,
                label="case failed: " + ", ".join(f"{c['altitude_km']:.0f} km" for c, _ in failed),
                **FAILED_STYLE)
    for edge in CORRIDOR_DEG:
        ax.axvline(edge, color="k", ls="--", lw=1)
    outside = sum(st.get("outside_histogram", 0) for st in stats)
    note = (f"; {outside} samples beyond {HIST_EDGES_DEG[0]:.1f}..{HIST_EDGES_DEG[-1]:.1f} deg "
            "in the edge bins") \
        if outside else ""
    ax.set(xlabel="entry angle at the interface, deg",
           ylabel=f"samples per {np.diff(HIST_EDGES_DEG)[0]:.3f} deg",
           title=f"Entry-angle dispersion at the {lengths} lengths, {n} samples per case "
                 f"(corridor dashed){note}")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    return fig


def mission_statistics(chunks: list[dict], case: dict) -> dict:
    """A mission's Monte Carlo statistics (the study's columns), or the failed chunk's status."""
    bad = [r for r in chunks if not converged(r)]
    if bad:
        return {"status": bad[0].get("status", "failed"), "reason": bad[0].get("reason", "failed")}
    st = case_statistics(chunks, case["corridor_deg"])
    return {**{k: st[k] for k in STAT_KEYS}, "length_m": chunks[0]["length_m"], "status": "converged",
            "reason": "converged", "effects_deg": st["effects_deg"], "histogram": st["histogram"]}
