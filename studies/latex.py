"""LaTeX tables that compile: escaped text, booktabs rules, caption, label, units row, page width.

One writer for every study's tables (:func:`latex_table`).  A wide table is split into
parts of at most :data:`MAX_COLUMNS` columns that repeat the key columns (altitude, length,
...); a long one becomes a ``longtable``.  The file needs, in the document's preamble::

    \\usepackage{booktabs, longtable, array}
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd

import studies.columns  # noqa: F401  (the column declarations)
from studies.registry import COLUMNS

UNIT_SUFFIXES = (("_km_s", "km/s"), ("_m_s2", "m/s^2"), ("_m_s", "m/s"), ("_km", "km"), ("_kg", "kg"),
                 ("_deg", "deg"), ("_rad", "rad"), ("_pct", "%"), ("_days", "d"), ("_h", "h"),
                 ("_s", "s"), ("_N", "N"), ("_m", "m"))
"""Column-name suffix -> unit, longest first (``entry_speed_km_s`` is km/s, not s)."""
MAX_COLUMNS = 8
"""Columns per part of a split table, at most."""
PAGE_WIDTH_PT = 330.0
"""Estimated width a part may take: a little under the 345 pt text width of LaTeX's article class."""
LONG_ROWS = 40
"""Tables with more rows than this are written as a longtable, which breaks across pages."""
TEXT_WIDTH_CM = 4.0
"""Width of a column of long texts (reasons), wrapped."""

_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
            "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
            "|": r"\textbar{}", "<": r"\textless{}", ">": r"\textgreater{}"}
_SPECIAL_RE = re.compile("|".join(re.escape(k) for k in _SPECIAL))


def escape(text) -> str:
    """``text`` with every LaTeX special character made literal."""
    return _SPECIAL_RE.sub(lambda m: _SPECIAL[m.group()], str(text))


def unit_of(name: str) -> str:
    """A column's unit: its declaration's, else its name's suffix's, else ''."""
    if name in COLUMNS:
        return COLUMNS[name].unit
    return next((unit for suffix, unit in UNIT_SUFFIXES if name.endswith(suffix)), "")


def _stem(name: str) -> str:
    """The column name without its unit suffix (the unit goes in its own row)."""
    for suffix, _ in UNIT_SUFFIXES:
        if name.endswith(suffix) and unit_of(name):
            return name[: -len(suffix)]
    return name


def format_column(values: pd.Series, digits: int) -> list[str]:
    """Cells of one column: ``digits`` significant digits on the column's largest value, the same
    decimals on every row, integers as integers, very small or large values in powers of ten,
    booleans as yes/no, missing values as a dash."""
    present = [v for v in values if not _missing(v)]
    if present and all(isinstance(v, (bool, np.bool_)) for v in present):
        return ["--" if _missing(v) else ("yes" if v else "no") for v in values]
    numbers = pd.to_numeric(values, errors="coerce")
    if not pd.api.types.is_numeric_dtype(values) and numbers.isna().sum() > values.isna().sum():
        return ["--" if _missing(v) else escape(v) for v in values]
    finite = numbers[np.isfinite(numbers)]
    if finite.empty:
        return ["--"] * len(values)
    top = float(finite.abs().max())
    integral = bool((finite == finite.round()).all()) and top < 1e9
    if not integral and (top >= 1e6 or top < 1e-3):
        return [_power_of_ten(v, digits) for v in numbers]
    decimals = 0 if integral else max(0, digits - 1 - math.floor(math.log10(top)))
    return ["--" if not np.isfinite(v) else _signed(f"{v + 0.0:.{decimals}f}") for v in numbers]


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


def _is_long_text(cells: list[str]) -> bool:
    return max((len(c) for c in cells), default=0) > 24


def _width_pt(name: str, cells: list[str]) -> float:
    """Estimated printed width of a column in \\footnotesize, padding included, in points."""
    if _is_long_text(cells):
        return TEXT_WIDTH_CM * 28.45 + 6
    visible = [len(re.sub(r"\\times 10\^\{(-?\d+)\}", r"x10\1", c).replace("$", "").replace("\\", ""))
               for c in cells]
    header = max(len(line) for line in _header_lines(name))
    return 4.6 * max([header, *visible]) + 6


def _align(cells: list[str]) -> str:
    """A wrapped paragraph column for long texts, left for other texts, right for numbers."""
    if _is_long_text(cells):
        return f">{{\\raggedright\\arraybackslash}}p{{{TEXT_WIDTH_CM}cm}}"
    return "r" if any(ch.isdigit() for ch in "".join(cells)) else "l"


def _parts(columns: list[str], widths: dict[str, float]) -> list[list[str]]:
    """Column groups of at most MAX_COLUMNS and PAGE_WIDTH_PT, each starting with the key columns."""
    keys = [c for c in columns if c in COLUMNS and COLUMNS[c].key] or columns[:1]
    rest = [c for c in columns if c not in keys]
    budget = PAGE_WIDTH_PT - sum(widths[k] for k in keys)
    parts, current, used = [], [], 0.0
    for c in rest:
        if current and (used + widths[c] > budget or len(keys) + len(current) >= MAX_COLUMNS):
            parts.append(current)
            current, used = [], 0.0
        current.append(c)
        used += widths[c]
    return [keys + p for p in parts + [current] if p] or [keys]


def _header_lines(name: str, width: int = 9) -> list[str]:
    """The stem, broken at underscores into lines of about ``width`` characters."""
    lines: list[str] = []
    for word in _stem(name).split("_"):
        if lines and len(lines[-1]) + 1 + len(word) <= width:
            lines[-1] += "_" + word
        else:
            lines.append(word)
    return lines


def _header(name: str) -> str:
    """The stacked header lines, so that a header is about as narrow as its numbers."""
    return r"\begin{tabular}[b]{@{}c@{}}" + r"\\".join(map(escape, _header_lines(name))) + r"\end{tabular}"


def latex_table(table: pd.DataFrame, *, caption: str, label: str) -> str:
    """The LaTeX of one table: one ``table`` (or ``longtable``) per column part, caption and label each."""
    cells = {c: format_column(table[c], COLUMNS[c].digits if c in COLUMNS else 4) for c in table.columns}
    widths = {c: _width_pt(c, cells[c]) for c in table.columns}
    parts = _parts(list(table.columns), widths)
    long = len(table) > LONG_ROWS
    out = ["% Needs \\usepackage{booktabs, longtable, array}. Written by studies.latex."]
    for i, part in enumerate(parts, 1):
        of = f" (part {i} of {len(parts)})" if len(parts) > 1 else ""
        cap = escape(caption + of)
        lab = f"\\label{{{label}{f'-{i}' if len(parts) > 1 else ''}}}"
        spec = "".join(_align(cells[c]) for c in part)
        units = [" & ".join(escape(unit_of(c)) for c in part) + r" \\"] if any(map(unit_of, part)) else []
        head = [" & ".join(_header(c) for c in part) + r" \\", *units, r"\midrule"]
        body = [" & ".join(cells[c][r] for c in part) + r" \\" for r in range(len(table))]
        if long:
            out += [r"{\footnotesize\setlength{\tabcolsep}{3pt}", f"\\begin{{longtable}}{{{spec}}}",
                    f"\\caption{{{cap}}}{lab}\\\\", r"\toprule", *head, r"\endfirsthead", r"\toprule",
                    *head, r"\endhead", r"\bottomrule", r"\endlastfoot", *body, r"\end{longtable}}", ""]
        else:
            out += [r"\begin{table}[htbp]", r"\centering\footnotesize\setlength{\tabcolsep}{3pt}",
                    f"\\caption{{{cap}}}{lab}", f"\\begin{{tabular}}{{{spec}}}", r"\toprule", *head,
                    *body, r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return "\n".join(out)
