"""Compare the CSV tables of two result folders: ``python -m studies.runner.compare BEFORE AFTER``.

For every study folder and CSV table present in either folder it reports tables
added or removed, columns added or removed, row counts, and for the columns both
have the largest difference: numbers relative to their size (``|a - b| / max(|a|,
|b|, 1e-300)``, with NaN equal to NaN), other values as the count of cells that
differ; numbers within ``--atol`` of each other (default 1e-12, in the column's unit: values that are zero
to rounding) agree.  Wall-time, rate and timing columns are skipped (``--skip`` adds patterns).
A column renamed is listed as one removed and one added unless ``--rename OLD=NEW``
names it; a boolean ``converged`` column before is compared with ``status ==
"converged"`` after (the one-status layout of the records).

Exit status: 0 when every common column agrees within ``--rtol`` (default 1e-8), 1
otherwise, 2 for a missing folder.
"""

from __future__ import annotations

import argparse
import fnmatch
import sys
from pathlib import Path

import numpy as np
import pandas as pd

TIMING = ("*wall_time*", "*time_s_median", "*time_s_max", "samples_per_s", "build_time_s", "compile_time_s",
          "run_time_s", "cpu_time_s", "retune_time_s", "native")
"""Columns that measure the machine, not the model: never compared."""


def _tables(folder: Path) -> dict[str, Path]:
    return {f"{p.parent.name}/{p.name}": p for p in sorted(folder.glob("*/*.csv"))}


def _numeric(series: pd.Series) -> pd.Series | None:
    converted = pd.to_numeric(series, errors="coerce")
    return converted if converted.notna().sum() == series.notna().sum() else None


def compare_tables(a: pd.DataFrame, b: pd.DataFrame, skip, renames: dict, atol: float = 0.0) -> tuple[
        dict, list[str], list[str]]:
    """(column -> (kind, worst difference)), columns only in a, columns only in b."""
    a = a.rename(columns=renames)
    if "converged" in a.columns and "converged" not in b.columns and "status" in b.columns:
        a = a.assign(status=np.where(a.pop("converged").astype(str).str.lower() == "true", "converged",
                                     "other"))
        b = b.assign(status=np.where(b["status"] == "converged", "converged", "other"))
    common = [c for c in a.columns if c in b.columns and not any(fnmatch.fnmatch(c, s) for s in skip)]
    diffs = {}
    n = min(len(a), len(b))
    for col in common:
        x, y = a[col].iloc[:n].reset_index(drop=True), b[col].iloc[:n].reset_index(drop=True)
        xn, yn = _numeric(x), _numeric(y)
        if xn is not None and yn is not None:
            xv, yv = xn.to_numpy(float), yn.to_numpy(float)
            both_nan = np.isnan(xv) & np.isnan(yv)
            scale = np.maximum(np.maximum(np.abs(xv), np.abs(yv)), 1e-300)
            rel = np.where(both_nan | (np.abs(xv - yv) <= atol), 0.0, np.abs(xv - yv) / scale)
            rel = np.where(np.isnan(rel), np.inf, rel)  # NaN on one side only
            diffs[col] = ("relative", float(rel.max(initial=0.0)))
        else:
            differ = ~((x.astype(str) == y.astype(str)) | (x.isna() & y.isna()))
            diffs[col] = ("cells differing", int(differ.sum()))
    only_a = [c for c in a.columns if c not in b.columns]
    only_b = [c for c in b.columns if c not in a.columns]
    return diffs, only_a, only_b


def main(argv: list[str] | None = None) -> int:
    """Print the comparison; the exit status says whether the common columns agree."""
    parser = argparse.ArgumentParser(prog="python -m studies.runner.compare",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance for numbers")
    parser.add_argument("--atol", type=float, default=1e-12, help="absolute tolerance, the column's unit")
    parser.add_argument("--skip", action="append", default=[], help="column pattern to skip (repeatable)")
    parser.add_argument("--rename", action="append", default=[], metavar="OLD=NEW",
                        help="a column renamed between the two (repeatable)")
    args = parser.parse_args(argv)
    for folder in (args.before, args.after):
        if not folder.is_dir():
            print(f"error: {folder} is not a results folder", file=sys.stderr)
            return 2
    skip = (*TIMING, *args.skip)
    renames = dict(item.split("=", 1) for item in args.rename)
    before, after = _tables(args.before), _tables(args.after)
    agree = True
    for name in sorted(set(before) | set(after)):
        if name not in after or name not in before:
            print(f"{name}: only in {'before' if name in before else 'after'}")
            continue
        a, b = pd.read_csv(before[name]), pd.read_csv(after[name])
        diffs, only_a, only_b = compare_tables(a, b, skip, renames, args.atol)
        bad = {c: d for c, d in diffs.items()
               if (d[0] == "relative" and d[1] > args.rtol) or (d[0] != "relative" and d[1] > 0)}
        worst = max((d[1] for d in diffs.values() if d[0] == "relative"), default=0.0)
        line = (f"{name}: {len(a)} vs {len(b)} rows, {len(diffs)} common columns, "
                f"max relative difference {worst:.1e}")
        if only_a:
            line += f"; only before: {', '.join(only_a)}"
        if only_b:
            line += f"; only after: {', '.join(only_b)}"
        print(line)
        for col, (kind, value) in bad.items():
            print(f"    {col}: {kind} {value:.3g}")
        agree &= not bad and len(a) == len(b)
    print("agree" if agree else "DIFFER", f"(rtol {args.rtol:g}, atol {args.atol:g}, timing columns skipped)")
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
