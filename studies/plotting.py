"""Figure helpers shared by the studies: one look, failed cases always visible."""

from __future__ import annotations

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
