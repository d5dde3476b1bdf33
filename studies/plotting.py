"""Figure helpers shared by the studies: one look, failed cases always visible."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.figure import Figure


def figure(nrows: int = 1, ncols: int = 1, width: float = 6.0, height: float = 4.0):
    """A new (non-pyplot) figure and its axes, sized in inches per row."""
    fig = Figure(figsize=(width, height * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    flat = axes.ravel().tolist()
    return (fig, flat[0]) if len(flat) == 1 else (fig, flat)


FAILED_STYLE = dict(marker="x", color="red", linestyle="none", markersize=8, markeredgewidth=2)
"""How every figure shows a case that did not converge."""


def mark_failed(ax, x, y, converged, label: str = "not converged") -> None:
    """Overlay red crosses where ``converged`` is False (at y, or at the axis floor if y is NaN).

    Call it after the curves are drawn, so the floor is that of the final limits.
    """
    bad = ~np.asarray(converged, dtype=bool)
    if not bad.any():
        return
    x = np.asarray(x, dtype=float)[bad]
    y = np.asarray(y, dtype=float)[bad]
    floor = ax.get_ylim()[0]
    ax.plot(x, np.where(np.isfinite(y), y, floor), label=label, zorder=5, clip_on=False, **FAILED_STYLE)


def mark_failed_at_floor(ax, x, label: str = "not converged") -> None:
    """Red crosses on the axis floor at ``x``: failed cases whose values mean nothing."""
    x = np.asarray(x, dtype=float)
    mark_failed(ax, x, np.full(x.shape, np.nan), np.zeros(x.shape, dtype=bool), label)


MIN_FONT_PT = 8.0
"""Smallest font of a saved figure, in points at its saved size (figures are saved unscaled)."""


def min_font(fig, size: float = MIN_FONT_PT) -> None:
    """Raise every text of ``fig`` (titles, labels, ticks, legends) smaller than ``size`` points to it."""
    for text in fig.findobj(lambda a: hasattr(a, "get_fontsize") and hasattr(a, "set_fontsize")):
        if text.get_fontsize() < size:
            text.set_fontsize(size)


class ValueColors:
    """One fixed colour per value of a parameter (altitude, L, ...), the same in every figure.

    The colour is the colormap at the value's place in [lo, hi], so it depends on the value only,
    not on which values a figure shows, and a finer grid still gets distinct colours.
    """

    def __init__(self, lo: float, hi: float, cmap: str):
        self.lo, self.hi = lo, hi
        self.cmap = matplotlib.colormaps[cmap]

    def __call__(self, value: float):
        frac = (float(value) - self.lo) / (self.hi - self.lo)
        return self.cmap(0.05 + 0.85 * min(max(frac, 0.0), 1.0))


ALTITUDE_COLORS = ValueColors(250.0, 550.0, "viridis")
"""Orbit altitude (km) -> colour, for 250..550 km."""
LENGTH_COLORS = ValueColors(25.0, 37.0, "plasma")
"""Tether length L (km) -> colour, for 25..37 km."""


def legend_outside(ax, **kw) -> None:
    """The axes' legend to the right of the plot, clear of the data (constrained layout makes room)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=MIN_FONT_PT,
                  **kw)


NO_ENTRY_STYLE = dict(marker="o", markerfacecolor="none", linestyle="none", markersize=7, markeredgewidth=1.5)
"""How every figure shows a converged case whose capsule does not reach the interface (in its colour)."""


def mark_no_entry(ax, x, y, colors, label: str = "no entry (perigee above interface)",
                  marker: str = "o") -> None:
    """Hollow markers at (x, y) in the per-point ``colors``, and one black legend entry for them all."""
    if not len(x):
        return
    ax.scatter(x, y, s=45, marker=marker, facecolors="none", edgecolors=list(colors), linewidths=1.5,
               zorder=5, clip_on=False)
    ax.plot([], [], color="black", label=label, **{**NO_ENTRY_STYLE, "marker": marker})


def stagger_at_top(ax, values, step: float = 0.05):
    """y positions in a strip added above the data, one row per distinct value (so no marker hides
    another or a curve); call after the curves are drawn, once per axes."""
    lo, hi = ax.get_ylim()
    n = int(values.nunique())
    if n:
        ax.set_ylim(lo, hi + step * (hi - lo) * (n + 1))
        ax.axhline(hi, color="0.8", lw=0.8)
    return hi + step * (hi - lo) * (values.rank(method="dense").to_numpy())
