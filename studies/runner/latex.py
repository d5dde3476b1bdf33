"""LaTeX tables for papers: one table is one float, typeset headers, rounded numbers and lists.

One writer for every study's tables (:func:`latex_table`).  Headers are the columns' symbols
with their units, ``$\\theta_K$ (deg)`` (or the words of the name where no symbol is declared,
:func:`studies.runner.columns.label_of`); numbers and the numbers of list cells are rounded to the
column's significant digits.  The caption is the one given, written once.

A table wider than the text (:data:`TEXT_WIDTH_PT`, estimated from its cells) is fitted, in this
order of preference:

1. scaled down with ``\\resizebox`` to the text width, when that needs a factor of at least
   :data:`MIN_SCALE` (the print stays at 6 pt or more: ``\\footnotesize`` is 8 pt);
2. turned to a landscape page (``sidewaystable``; a ``longtable`` inside ``landscape``), scaled
   likewise if need be;
3. cut into parts that each repeat the key columns (altitude, length, ...), stacked in the same
   float (or in successive ``longtable`` parts), each part as wide as a landscape page allows.

More than :data:`LONG_ROWS` rows make a ``longtable``, which breaks across pages.  The file needs,
in the document's preamble::

    \\usepackage{booktabs, longtable, array, graphicx, rotating, pdflscape}
"""

from __future__ import annotations

import functools
import json
import math
import re

import numpy as np
import pandas as pd

from studies.runner.columns import label_of, unit_of
from studies.runner.registry import COLUMNS

__all__ = ["PREAMBLE", "escape", "format_column", "latex_table", "unit_of"]

PREAMBLE = r"\usepackage{booktabs, longtable, array, graphicx, rotating, pdflscape}"
"""What the document needs for every table this module writes."""
TEXT_WIDTH_PT = 345.0
"""Text width of LaTeX's article class (10 pt), the width a table must fit."""
TEXT_HEIGHT_PT = 550.0
"""Text height of the article class: the width of a landscape page, and the tallest float."""
MIN_SCALE = 0.75
"""Smallest ``\\resizebox`` factor: 8 pt scaled to 6 pt, still legible in print."""
ROW_PT = 10.5
"""Estimated height of a ``\\footnotesize`` row (9.5 pt baseline skip, booktabs padding)."""
LONG_ROWS = 40
"""Tables with more rows than this are written as a longtable, which breaks across pages."""
TEXT_WIDTH_CM = 4.0
"""Width of a column of long texts (reasons), wrapped."""
CHAR_PT = 4.6
"""Estimated width of one \\footnotesize character, points."""

_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
            "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
            "|": r"\textbar{}", "<": r"\textless{}", ">": r"\textgreater{}"}
_SPECIAL_RE = re.compile("|".join(re.escape(k) for k in _SPECIAL))


def escape(text) -> str:
    """``text`` with every LaTeX special character made literal."""
    return _SPECIAL_RE.sub(lambda m: _SPECIAL[m.group()], str(text))


def format_column(values: pd.Series, digits: int) -> list[str]:
    """Cells of one column: ``digits`` significant digits on the column's largest value, the same
    decimals on every row, integers as integers, very small or large values in powers of ten,
    booleans as yes/no, lists (or JSON arrays) with each number to ``digits`` significant digits,
    missing values as a dash."""
    present = [v for v in values if not _missing(v)]
    if present and all(isinstance(v, (bool, np.bool_)) for v in present):
        return ["--" if _missing(v) else ("yes" if v else "no") for v in values]
    lists = [_as_list(v) for v in values]
    if present and all(x is not None for x, v in zip(lists, values) if not _missing(v)):
        return _format_lists(lists, digits)
    numbers = pd.to_numeric(values, errors="coerce")
    if not pd.api.types.is_numeric_dtype(values) and numbers.isna().sum() > values.isna().sum():
        return ["--" if _missing(v) else escape(v) for v in values]
    return _format_numbers(numbers, digits)


def _format_numbers(numbers: pd.Series, digits: int) -> list[str]:
    finite = numbers[np.isfinite(numbers)]
    if finite.empty:
        return ["--"] * len(numbers)
    top = float(finite.abs().max())
    integral = bool((finite == finite.round()).all()) and top < 1e9
    if not integral and (top >= 1e6 or top < 1e-3):
        return [_power_of_ten(v, digits) for v in numbers]
    decimals = 0 if integral else max(0, digits - 1 - math.floor(math.log10(top)))
    return ["--" if not np.isfinite(v) else _signed(f"{v + 0.0:.{decimals}f}") for v in numbers]


def _as_list(value) -> list | None:
    """A list cell (list, tuple, array or JSON array text) as a list; None otherwise."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return list(value)
    if isinstance(value, str) and value.startswith("["):
        try:
            parsed = json.loads(value)
        except ValueError:
            return None
        return parsed if isinstance(parsed, list) else None
    return None


def _format_lists(lists: list[list | None], digits: int) -> list[str]:
    """List cells, each number to ``digits`` significant digits (powers of ten when very small or
    large), texts escaped."""
    flat = [v for cell in lists if cell for v in cell]
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in flat):
        return ["--" if cell is None else "[" + ", ".join(_significant(v, digits) for v in cell) + "]"
                for cell in lists]
    return ["--" if cell is None else escape(", ".join(map(str, cell))) for cell in lists]


def _significant(value: float, digits: int) -> str:
    """One number to ``digits`` significant digits, trailing zeros dropped."""
    if not np.isfinite(value):
        return "--"
    if value != 0 and not 1e-4 <= abs(value) < 1e6:
        return _power_of_ten(value, digits)
    return _signed(f"{value + 0.0:.{digits}g}")


def _signed(text: str) -> str:
    """A math minus sign; a value that rounds to zero is shown without one."""
    if text.startswith("-"):
        return text[1:] if not text.strip("-0.") else "$-$" + text[1:]
    return text


def _missing(value) -> bool:
    return value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value))


def _power_of_ten(value: float, digits: int) -> str:
    if not np.isfinite(value):
        return "--"
    if value == 0:
        return "0"
    mantissa, exponent = f"{value:.{max(digits - 1, 0)}e}".split("e")
    return f"${mantissa}\\times 10^{{{int(exponent)}}}$"


@functools.lru_cache(maxsize=1 << 16)  # called for every cell several times while a table is laid out
def _visible(text: str) -> int:
    """Printed characters of a cell or header (math and commands counted roughly)."""
    text = re.sub(r"\\times 10\^\{(-?\d+)\}", r"x10\1", text)
    text = re.sub(r"\\(mathrm|textbackslash|textasciitilde|textasciicircum|textbar|textless|textgreater)", "",
                  text)
    text = re.sub(r"\\[a-zA-Z]+", "x", text)
    return len(re.sub(r"[${}_^\\]", "", text))


def _is_long_text(cells: list[str]) -> bool:
    return max((_visible(c) for c in cells), default=0) > 28


def _tex_text(text: str) -> str:
    """``text`` escaped outside its math (``$...$``), which is kept as LaTeX."""
    return "".join(part if part.startswith("$") else escape(part) for part in re.split(r"(\$[^$]*\$)", text))


def _header_lines(name: str) -> list[str]:
    """The header: the symbol (or words, broken at spaces into lines of about 10 characters), then
    the unit in parentheses on its own line."""
    label = label_of(name)
    if name in COLUMNS and COLUMNS[name].symbol:
        lines = [label]
    else:
        lines = []
        for word in re.findall(r"\$[^$]*\$|[^ ]+", label):
            if lines and _visible(lines[-1]) + 1 + _visible(word) <= 10:
                lines[-1] += " " + word
            else:
                lines.append(word)
    lines = [_tex_text(line) for line in lines]
    unit = unit_of(name)
    if unit:
        lines.append("(" + escape(unit).replace(r"\textasciicircum{}2", "$^2$") + ")")
    return lines


def _width_pt(name: str, cells: list[str]) -> float:
    """Estimated printed width of a column in \\footnotesize, padding included, in points."""
    if _is_long_text(cells):
        return TEXT_WIDTH_CM * 28.45 + 6
    header = max(_visible(line) for line in _header_lines(name))
    return CHAR_PT * max([header, *map(_visible, cells)]) + 6


def _align(cells: list[str]) -> str:
    """A wrapped paragraph column for long texts, left for other texts, right for numbers."""
    if _is_long_text(cells):
        return f">{{\\raggedright\\arraybackslash}}p{{{TEXT_WIDTH_CM}cm}}"
    return "r" if any(ch.isdigit() for ch in "".join(cells)) else "l"


def _parts(columns: list[str], widths: dict[str, float], budget_pt: float) -> list[list[str]]:
    """Column groups no wider than ``budget_pt``, each starting with the key columns."""
    keys = [c for c in columns if c in COLUMNS and COLUMNS[c].key] or columns[:1]
    rest = [c for c in columns if c not in keys]
    budget = budget_pt - sum(widths[k] for k in keys)
    parts, current, used = [], [], 0.0
    for c in rest:
        if current and used + widths[c] > budget:
            parts.append(current)
            current, used = [], 0.0
        current.append(c)
        used += widths[c]
    return [keys + p for p in parts + [current] if p] or [keys]


def _header(name: str) -> str:
    lines = _header_lines(name)
    if len(lines) == 1:
        return lines[0]
    return r"\begin{tabular}[b]{@{}c@{}}" + r"\\".join(lines) + r"\end{tabular}"


def _tabular(part: list[str], cells: dict[str, list[str]], rows: int) -> list[str]:
    spec = "".join(_align(cells[c]) for c in part)
    body = [" & ".join(cells[c][r] for c in part) + r" \\" for r in range(rows)]
    return [f"\\begin{{tabular}}{{{spec}}}", r"\toprule", " & ".join(map(_header, part)) + r" \\",
            r"\midrule", *body, r"\bottomrule", r"\end{tabular}"]


def layout(table: pd.DataFrame,
           cells: dict[str, list[str]] | None = None) -> tuple[str, float, list[list[str]], bool]:
    """How :func:`latex_table` fits ``table``: ('plain' | 'resize' | 'landscape' | 'landscape-resize' |
    'parts'), the scale factor (1 unless resized), the column parts (one unless split), and whether
    it is a longtable (more than :data:`LONG_ROWS` rows, or a float taller than its page).  ``cells``:
    the table's formatted cells, when the caller has them (else formatted here)."""
    cells = _cells(table) if cells is None else cells
    widths = {c: _width_pt(c, cells[c]) for c in table.columns}
    width = sum(widths.values())
    head = max(len(_header_lines(c)) for c in table.columns)
    columns = list(table.columns)
    for long in (len(table) > LONG_ROWS, True):
        if width <= TEXT_WIDTH_PT:
            how, scale, parts = "plain", 1.0, [columns]
        elif not long and width * MIN_SCALE <= TEXT_WIDTH_PT:
            how, scale, parts = "resize", TEXT_WIDTH_PT / width, [columns]
        elif width <= TEXT_HEIGHT_PT:
            how, scale, parts = "landscape", 1.0, [columns]
        elif not long and width * MIN_SCALE <= TEXT_HEIGHT_PT:
            how, scale, parts = "landscape-resize", TEXT_HEIGHT_PT / width, [columns]
        else:
            how, scale, parts = "parts", 1.0, _parts(columns, widths, TEXT_HEIGHT_PT)
        page = TEXT_HEIGHT_PT if how in ("plain", "resize") else TEXT_WIDTH_PT
        lines = sum(_text_lines({c: cells[c] for c in part}) + head + 1 for part in parts)
        height = 3 * ROW_PT + lines * ROW_PT * scale
        if long or height <= page:
            return how, scale, parts, long
    raise AssertionError("unreachable: the second pass is a longtable")


def _text_lines(cells: dict[str, list[str]]) -> int:
    """Printed lines of the body: a row is as tall as its longest wrapped paragraph cell."""
    per_line = TEXT_WIDTH_CM * 28.45 / CHAR_PT
    wrapped = [col for col in cells.values() if _is_long_text(col)]
    rows = len(next(iter(cells.values()), []))
    return sum(max([1, *(int(np.ceil(_visible(col[i]) / per_line)) for col in wrapped)]) for i in range(rows))


def _cells(table: pd.DataFrame) -> dict[str, list[str]]:
    return {c: format_column(table[c], COLUMNS[c].digits if c in COLUMNS else 4) for c in table.columns}


def latex_table(table: pd.DataFrame, *, caption: str, label: str) -> str:
    """The LaTeX of one table: one float (or one longtable), one caption, one label (see module doc)."""
    cells = _cells(table)
    how, scale, parts, long = layout(table, cells)
    landscape = how not in ("plain", "resize")
    cap, lab = escape(caption), f"\\label{{{label}}}"
    out = [f"% Needs {PREAMBLE}. Written by studies.runner.latex ({how}"
           + (f", scaled by {scale:.2f}" if scale < 1 else "") + ")."]
    if long:
        out += [r"\begin{landscape}"] if landscape else []
        for i, part in enumerate(parts):
            tab = _tabular(part, cells, len(table))
            spec, head = tab[0].replace("tabular", "longtable"), tab[1:4]
            first = [f"\\caption{{{cap}}}{lab}\\\\" if i == 0 else
                     f"\\caption*{{Table \\ref{{{label}}}, continued}}\\\\"]
            out += [r"{\footnotesize\setlength{\tabcolsep}{3pt}", spec, *first, *head, r"\endfirsthead",
                    *head, r"\endhead", r"\bottomrule", r"\endlastfoot", *tab[4:-2], r"\end{longtable}}"]
        out += [r"\end{landscape}"] if landscape else []
        return "\n".join(out + [""])
    env = "sidewaystable" if landscape else "table"
    out += [f"\\begin{{{env}}}" + ("" if landscape else "[htbp]"),
            r"\centering\footnotesize\setlength{\tabcolsep}{3pt}", f"\\caption{{{cap}}}{lab}"]
    for i, part in enumerate(parts):
        tab = _tabular(part, cells, len(table))
        if scale < 1:
            width = r"\textheight" if landscape else r"\textwidth"
            tab = [f"\\resizebox{{{width}}}{{!}}{{%", *tab, "}"]
        out += ([r"\par\medskip"] if i else []) + tab
    return "\n".join(out + [f"\\end{{{env}}}", ""])
