"""The LaTeX writer (studies.latex): escaping, numbers, units, page-wide parts, longtable; compiled."""

import numpy as np
import pandas as pd
from tools import compile_tex

from studies.latex import LONG_ROWS, MAX_COLUMNS, escape, format_column, latex_table, unit_of


def test_escape_makes_every_special_character_literal():
    assert escape("a_b 5% R&D #1 $x$ {y} ~ ^ \\ |") == (
        r"a\_b 5\% R\&D \#1 \$x\$ \{y\} \textasciitilde{} \textasciicircum{} \textbackslash{} \textbar{}")


def test_units_from_declarations_and_suffixes_longest_first():
    assert unit_of("entry_speed_km_s") == "km/s"
    assert unit_of("d_entry_speed_m_s") == "m/s"
    assert unit_of("altitude_km") == "km" and unit_of("T2_N") == "N" and unit_of("theta_K_deg") == "deg"
    assert unit_of("mystery_kg") == "kg" and unit_of("status") == ""


def test_numbers_rounded_to_significant_digits_on_the_column():
    assert format_column(pd.Series([400.0, 550.0]), 4) == ["400", "550"]
    assert format_column(pd.Series([1.50371, -0.2]), 4) == ["1.504", "$-$0.200"]
    assert format_column(pd.Series([1.2e-11, np.nan]), 2) == [r"$1.2\times 10^{-11}$", "--"]
    assert format_column(pd.Series([True, False]), 4) == ["yes", "no"]
    assert format_column(pd.Series(["a_b", None]), 4) == [r"a\_b", "--"]
    assert format_column(pd.Series([True, np.nan], dtype=object), 4) == ["yes", "--"]


def _wide(rows: int) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    cols = {"altitude_km": np.linspace(250, 550, rows), "length_m": np.full(rows, 31200.0)}
    cols.update({f"quantity_{i}_with_a_long_name_deg": rng.normal(size=rows) for i in range(14)})
    cols["reason"] = ["did not converge: 100% of 3 starts & more_text #2 ~ {x}"] * rows
    cols["status"] = ["converged"] * rows
    return pd.DataFrame(cols)


def test_a_wide_table_splits_into_parts_that_repeat_the_keys_and_compile(tmp_path):
    text = latex_table(_wide(5), caption="Study_x: 50% & more", label="tab:x:wide")
    parts = text.count(r"\begin{table}")
    assert parts >= 3 and text.count(r"\toprule") == parts and text.count(r"\label{tab:x:wide-") == parts
    for part in text.split(r"\begin{table}")[1:]:
        header = part.split("\\toprule\n")[1].split("\n")[0]
        assert header.count("&") + 1 <= MAX_COLUMNS and "altitude" in header and "length" in header
    assert "deg &" in text or "& deg" in text  # the units row
    (tmp_path / "wide.tex").write_text(text)
    compile_tex(tmp_path / "wide.tex", tmp_path)


def test_a_long_table_is_a_longtable_and_compiles(tmp_path):
    text = latex_table(_wide(LONG_ROWS + 60), caption="long", label="tab:x:long")
    assert r"\begin{longtable}" in text and r"\endhead" in text and r"\begin{table}" not in text
    (tmp_path / "long.tex").write_text(text)
    compile_tex(tmp_path / "long.tex", tmp_path)
