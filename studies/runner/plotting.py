"""Figure helpers shared by the studies: one look (``paper.mplstyle``), failed cases always visible.

Importing this module applies the style to every figure of the process: page widths (a single
column of :data:`SINGLE_COLUMN_IN`, a double one of :data:`DOUBLE_COLUMN_IN`), one font size
(8 pt), a colour-blind-safe colour cycle.  Axis labels come from the column declarations
(:func:`axis_label`: symbol and unit), and a figure's caption, a sentence, is set with
:func:`caption` (the report shows it under the figure).
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import matplotlib.colors
import matplotlib.style
import matplotlib.text
import matplotlib.ticker
import numpy as np
import PIL.Image
import PIL.PngImagePlugin
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from studies.runner.columns import axis_label  # noqa: F401  (re-exported: the studies label axes with it)

STYLE = Path(__file__).with_name("paper.mplstyle")
"""The style file, shipped as package data."""
matplotlib.style.use(STYLE)

SINGLE_COLUMN_IN = 3.5
"""Width of a figure that fills one column of a two-column page, inches."""
DOUBLE_COLUMN_IN = 7.0
"""Width of a figure across the page, inches."""
ROW_IN = (1.6, 3.2)
"""Smallest and largest height of one row of panels, inches."""


def figure(nrows: int = 1, ncols: int = 1, width: float | None = None, height: float | None = None):
    """A new (non-pyplot) figure and its axes, a column or the page wide.

    ``width`` (inches) picks the page width it is nearest to: up to 4.5 in a single column
    (:data:`SINGLE_COLUMN_IN`), beyond it the double column (:data:`DOUBLE_COLUMN_IN`); by default a
    single column for one panel a row, else the double.  ``height`` per row is scaled with the
    width and kept within :data:`ROW_IN` (default 2.4 in).
    """
    page = (SINGLE_COLUMN_IN if ncols == 1 else DOUBLE_COLUMN_IN) if width is None else (
        SINGLE_COLUMN_IN if width <= 4.5 else DOUBLE_COLUMN_IN)
    row = 2.4 if height is None else height * (page / width if width else 1.0)
    row = min(max(row, ROW_IN[0]), ROW_IN[1])
    fig = Figure(figsize=(page, row * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    flat = axes.ravel().tolist()
    return (fig, flat[0]) if len(flat) == 1 else (fig, flat)


def caption(fig, text: str):
    """Give ``fig`` its caption (a sentence, shown under it in the report); returns ``fig``."""
    fig.set_label(text)
    return fig


_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)+")


def bare_identifiers(fig) -> list[str]:
    """The axis labels of ``fig`` that are code names (``T2_N``, ``duration_5``) rather than words or
    symbols: a label, once its unit (``, unit`` or ``(unit)``) and math (``$...$``) are taken out, that
    is a single token with an underscore."""
    found = []
    for ax in fig.axes:
        for text in (ax.get_xlabel(), ax.get_ylabel()):
            plain = re.sub(r"\$[^$]*\$", "", text)
            plain = re.sub(r"\([^)]*\)\s*$|,[^,]*$", "", plain).strip()
            if any(_IDENTIFIER.fullmatch(line.strip()) for line in plain.splitlines() if line.strip()):
                found.append(text)
    return found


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


def save(fig: Figure, stem: Path) -> list[str]:
    """``stem.png`` (the style's dpi) and ``stem.pdf`` of ``fig``, cropped to the same tight box; the
    file names.  One draw per file: the PNG's on the full Agg canvas runs the constrained layout, and
    its renderer measures the tight box (padded by ``savefig.pad_inches``); the PNG is that canvas
    cropped to the box (drawn by savefig at the box instead where content passes the canvas's edge).
    The layout engine is then removed, so the PDF keeps those positions and savefig draws it once (with
    a layout engine, or ``bbox_inches="tight"``, savefig lays out and draws a figure twice per file)."""
    if not isinstance(fig, Figure):
        return [_savefig(fig, stem, suffix, "tight") for suffix in (".png", ".pdf")]
    dpi, pad = matplotlib.rcParams["savefig.dpi"], matplotlib.rcParams["savefig.pad_inches"]
    shown, canvas = fig.dpi, FigureCanvasAgg(fig)
    try:
        fig.set_dpi(dpi)
        canvas.draw()
        content = fig.get_tightbbox(canvas.get_renderer())
        pixels = np.asarray(canvas.buffer_rgba())
    finally:
        fig.set_dpi(shown)
    box = content.padded(pad)
    with matplotlib.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)  # keep the positions just computed: no layout pass in savefig
    width, height = fig.get_size_inches()
    if content.x0 >= 0 and content.y0 >= 0 and content.x1 <= width and content.y1 <= height:
        _write_png(stem.with_suffix(".png"), _crop(pixels, box, dpi, fig.get_facecolor()), dpi)
        png = stem.name + ".png"
    else:
        png = _savefig(fig, stem, ".png", box)
    return [png, _savefig(fig, stem, ".pdf", box)]


PNG_COMPRESS_LEVEL = 1
"""zlib level of the PNGs: 1 encodes about 1.4x faster than Pillow's default 6; stored as RGB where
opaque, the files stay smaller than RGBA at level 6 (this package's 33 figures: 2.78 against 2.95 MB)."""


def _write_png(path: Path, rgba: np.ndarray, dpi: float) -> None:
    """``rgba`` (rows from the top, uint8) as a PNG at ``dpi``: RGB where every pixel is opaque."""
    pixels = np.ascontiguousarray(rgba[..., :3]) if np.all(rgba[..., 3] == 255) else rgba
    info = PIL.PngImagePlugin.PngInfo()
    info.add_text("Software", f"Matplotlib version{matplotlib.__version__}")
    PIL.Image.fromarray(pixels).save(path, format="png", compress_level=PNG_COMPRESS_LEVEL,
                                     dpi=(dpi, dpi), pnginfo=info)


def _savefig(fig, stem: Path, suffix: str, box) -> str:
    fig.savefig(stem.with_suffix(suffix), bbox_inches=box)
    return stem.name + suffix


def _crop(pixels: np.ndarray, box, dpi: float, background) -> np.ndarray:
    """The RGBA canvas ``pixels`` (rows from the top) cut to ``box`` (inches from the bottom left); where
    the box passes the canvas's edge (the padding), the figure's background."""
    rows, cols = pixels.shape[:2]
    x0, x1 = int(np.floor(box.x0 * dpi)), int(np.ceil(box.x1 * dpi))
    top, bottom = int(np.floor(rows - box.y1 * dpi)), int(np.ceil(rows - box.y0 * dpi))
    out = np.empty((bottom - top, x1 - x0, 4), dtype=np.uint8)
    out[:] = np.round(np.asarray(matplotlib.colors.to_rgba(background)) * 255).astype(np.uint8)
    r0, c0 = max(top, 0), max(x0, 0)
    r1, c1 = min(bottom, rows), min(x1, cols)
    out[r0 - top:r1 - top, c0 - x0:c1 - x0] = pixels[r0:r1, c0:c1]
    return out


MIN_FONT_PT = 8.0
"""Smallest font of a saved figure, in points at its saved size (figures are saved unscaled)."""


def min_font(fig, size: float = MIN_FONT_PT) -> None:
    """Raise every text of ``fig`` (titles, labels, ticks, legends) smaller than ``size`` points to it."""
    for text in fig.findobj(matplotlib.text.Text):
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


def legend_below(fig, axes, ncols: int = 4, **kw) -> None:
    """One legend for all ``axes`` below them (each label once), clear of the data: the way to key a
    figure of several panels at a page's width."""
    handles, labels = {}, []
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels()):
            if label not in handles:
                handles[label] = h
                labels.append(label)
    if labels:
        fig.legend([handles[k] for k in labels], labels, loc="outside lower center",
                   ncols=min(ncols, len(labels)), **kw)


def _plain(value, _pos) -> str:
    return f"{value:g}"


def _plain_2_5(value, _pos) -> str:
    return f"{value:g}" if f"{value:g}"[0] in "25" else ""


def plain_log_ticks(axis) -> None:
    """A log axis numbered 50, 100, 200 (minor ticks at 2 and 5 of each decade) instead of 5 x 10^1.
    (Top-level formatters: figures are pickled to the writer process.)"""
    axis.set_major_formatter(matplotlib.ticker.FuncFormatter(_plain))
    axis.set_minor_formatter(matplotlib.ticker.FuncFormatter(_plain_2_5))


def legend_on_top(ax, ncols: int = 2, room: float = 0.45, **kw) -> None:
    """The legend in a strip added above the data (``room`` of the axes' height), so it covers nothing."""
    if not ax.get_legend_handles_labels()[0]:
        return
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + room / (1 - room) * (hi - lo))
    ax.legend(loc="upper center", ncols=ncols, **kw)


def off_scale(ax, x, y, lo: float, hi: float, label: str, color) -> None:
    """Points beyond [lo, hi] drawn as arrows at the edge they pass, with their value named once."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    below, above = y < lo, y > hi
    for mask, edge, marker in ((below, lo, "v"), (above, hi, "^")):
        if mask.any():
            ax.plot(x[mask], np.full(mask.sum(), edge), marker, color=color, clip_on=False, zorder=5)
            ax.annotate(f"{label}: {np.median(y[mask]):.0f} (off scale)", (x[mask][0], edge),
                        xytext=(4, 4 if marker == "v" else -10), textcoords="offset points", color=color)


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
