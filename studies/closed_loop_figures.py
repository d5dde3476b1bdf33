"""Figures of the ``closed_loop`` study (a helper of :mod:`studies.closed_loop`, not a study).

Each takes the study's records: ``(group, altitude_km, controller) -> [chunk records]``.
"""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import MaxNLocator

from models.ishkov2009 import TABLE1
from ocp.problems.controllers import CONTROLLERS
from studies.runner.plotting import FAILED_STYLE, caption, figure, legend_outside

HIST_EDGES_DEG = np.linspace(-1.85, -1.05, 161)
HIST_TICKS_DEG = (-1.8, -1.5, -1.2)
"""Entry-angle ticks of the histograms (three fit a panel a fifth of the page wide)."""
LABELS = {"open_loop": "open loop (the law's program)", "tracking": "tracking (LQR, terminal design)",
          "tracking_entry": "tracking (LQR, entry-only design)", "nmpc_rti": "NMPC (real-time iteration)",
          "nmpc": "NMPC (Ipopt, reference)"}
COLORS = {name: f"C{i}" for i, name in enumerate(CONTROLLERS)}


def _cat(chunks, key):
    return np.concatenate([np.asarray(c.get(key, []), dtype=float) for c in chunks])


def histogram(records: dict, groups: list, corridor: tuple, tether: str, altitudes=tuple(TABLE1.altitude_km)):
    """Entry-angle histograms per case (Table 1's altitudes, km, or a mission's one) and group; a controller
    with fewer than 50 samples as ticks on the floor; a controller not run is left out of its panel."""
    labelled: set = set()
    fig, axes = figure(len(groups), len(altitudes), width=15 if len(altitudes) > 2 else 7, height=2.6)
    axes = np.asarray(axes).reshape(len(groups), len(altitudes))
    for gi, group in enumerate(groups):
        for ai, alt in enumerate(altitudes):
            ax, nominal = axes[gi, ai], np.nan
            for name in CONTROLLERS:
                chunks = records.get((group, float(alt), name), [])
                if not chunks:
                    continue
                if any(c.get("status") == "failed" for c in chunks):
                    ax.plot([np.mean(corridor)], [0], clip_on=False, **FAILED_STYLE)
                    continue
                nominal = chunks[0]["nominal_entry_angle_deg"]
                g = _cat(chunks, "entry_angle_deg")
                g = g[np.isfinite(g)]
                label = None if name in labelled else LABELS[name]
                if g.size >= 50:
                    clipped = np.clip(g, HIST_EDGES_DEG[0], HIST_EDGES_DEG[-1])
                    counts, _ = np.histogram(clipped, HIST_EDGES_DEG)
                    ax.step(0.5 * (HIST_EDGES_DEG[1:] + HIST_EDGES_DEG[:-1]), counts / g.size, where="mid",
                            color=COLORS[name], label=label)
                else:
                    ax.plot(g, np.zeros_like(g), "|", color=COLORS[name], markersize=14, markeredgewidth=2,
                            clip_on=False, label=None if label is None else f"{label} (each sample)")
                labelled.add(name)
            ax.axvline(nominal, color="k", lw=0.8, ls=":")
            for edge in corridor:
                ax.axvline(edge, color="k", lw=1, ls="--")
            ax.set_xlim(HIST_EDGES_DEG[0], HIST_EDGES_DEG[-1])
            ax.set_xticks(HIST_TICKS_DEG)
            ax.set_title(f"{group}, {alt:.0f} km")
            ax.grid(alpha=0.3)
            if ai == 0:
                ax.set_ylabel("fraction per 0.005 deg")
            if gi == len(groups) - 1:
                ax.set_xlabel("entry angle, deg")
    if labelled:  # none when every cell failed (the red crosses say so)
        fig.legend(loc="outside lower center", ncol=2)
    fig.suptitle(f"Entry angle under dispersions by controller, {tether} tether")
    return caption(fig, f"Entry angle under dispersions by controller and case, {tether} tether: "
                        "dotted the nominal, dashed the corridor, angles beyond the axes in the edge bins, a "
                        "red cross a case that failed")


def lock_tension(records: dict, tether: str, altitude_km: float = 400.0):
    """Peak tension of the lock transient (fraction of samples at or below) per controller, at rest (nominal
    and stress errors) and on the clock variant, against Tmax; the breaking load named."""
    groups = [g for g in ("nominal", "stress", "clock")
              if any((g, altitude_km, n) in records for n in CONTROLLERS)]
    fig, axes = figure(1, len(groups), width=4.6 * len(groups), height=4.8)
    axes = np.atleast_1d(axes)
    for ax, group in zip(axes, groups):
        tmax = breaking = np.nan
        for name in CONTROLLERS:
            chunks = [c for c in records.get((group, altitude_km, name), []) if "lock_peak_tension" in c]
            if not chunks:
                continue
            tmax, breaking = chunks[0]["tmax_N"], chunks[0]["breaking_load_N"]
            v = np.sort(_cat(chunks, "lock_peak_tension"))
            ax.step(np.r_[0, v], np.arange(v.size + 1) / v.size, where="post", color=COLORS[name],
                    label=f"{LABELS[name]} (n = {v.size})")
        ax.axvline(tmax, color="k", lw=1, ls="--", label="Tmax")
        ax.set(xlabel="peak tension at the lock, N", xlim=(0, None), ylim=(0, 1.05),
               title=f"{group} errors, {altitude_km:.0f} km ({tether})")
        ax.text(0.97, 0.05, f"breaking load {breaking:.0f} N", transform=ax.transAxes, ha="right")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction at or below")
    entries = {label: handle for ax in axes for handle, label in zip(*ax.get_legend_handles_labels())}
    fig.legend(entries.values(), entries.keys(), loc="outside lower center", ncol=2)
    return fig


def histories(records: dict, tether: str, samples: int, altitude_km: float = 400.0):
    """Set point and length histories of the first samples, the nominal case at ``altitude_km`` (km)."""
    fig, (ax_t, ax_r) = figure(2, 1, width=8, height=3.2)
    for name in CONTROLLERS:
        chunks = records.get(("nominal", altitude_km, name), [])
        hist = [h["columns"] for c in chunks for h in c.get("timeseries", {}).values()][:samples]
        for j, h in enumerate(hist):
            ax_t.step(h["t_s"], h["T_set_N"], where="post", color=COLORS[name], lw=1, alpha=0.8,
                      label=LABELS[name] if j == 0 else None)
            ax_r.plot(h["t_s"], np.asarray(h["r_m"]) / 1e3, color=COLORS[name], lw=1, alpha=0.8)
    ax_t.set(ylabel="tension set point, N",
             title=f"{altitude_km:.0f} km, {tether} tether, first {samples} samples per controller")
    ax_r.set(xlabel="time from the start of deployment, s", ylabel="true tether length, km (to the lock)")
    for ax in (ax_t, ax_r):
        ax.grid(alpha=0.3)
    legend_outside(ax_t)
    return fig


def estimation(records: dict, tether: str, controller: str = "tracking", altitude_km: float = 400.0):
    """The filter's theta error and its 3-sigma bound along the first samples, nominal errors, the case at
    ``altitude_km`` (km)."""
    fig, ax = figure(width=8, height=3.4)
    chunks = records.get(("nominal", altitude_km, controller), [])
    hist = [h["columns"] for c in chunks for h in c.get("timeseries", {}).values()]
    for j, h in enumerate(hist):
        t, sigma = h["t_s"], 3 * np.degrees(h["theta_sigma_rad"])
        ax.plot(t, np.degrees(h["theta_error_rad"]), color=f"C{j}", lw=1,
                label=f"sample {j}: error" if j < 3 else None)
        ax.plot(t, sigma, color=f"C{j}", lw=0.8, ls="--", label="3-sigma bound (filter)" if j == 0 else None)
        ax.plot(t, -sigma, color=f"C{j}", lw=0.8, ls="--")
    ax.set(xlabel="time from the start of deployment, s", ylabel="theta estimate - truth, deg",
           title=f"Extended Kalman filter, exit-angle sensor, {altitude_km:.0f} km, {tether} tether "
                 f"({controller})")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    return fig


def footprint(records: dict, tether: str):
    """Landing points of the samples flown to the ground (a mission's closed loop): along- and cross-track
    offsets from the nominal landing, km, per controller, one panel per error group."""
    groups = list(dict.fromkeys(g for (g, _, _), chunks in records.items()
                                if any("along_km" in c for c in chunks)))
    fig, axes = figure(1, max(len(groups), 1), width=8, height=3.4)
    for ax, group in zip(np.atleast_1d(axes), groups):
        for (g, alt, name), chunks in records.items():
            if g == group and any("along_km" in c for c in chunks):
                ax.plot(_cat(chunks, "along_km"), _cat(chunks, "cross_km"), ".", ms=2.5, color=COLORS[name],
                        alpha=0.7, label=LABELS[name])
        ax.set(xlabel="along-track from the nominal landing, km", title=f"{group} errors ({tether})")
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("cross-track, km")
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, markerscale=3)
    return caption(fig, f"Landing points of a mission's closed loop, {tether} tether: each controller's "
                        "first samples flown from the cut to the ground, as along- and cross-track offsets "
                        "from the nominal's landing, at the mission's errors and at three times them")
