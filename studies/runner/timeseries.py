"""A study's time histories as files: ``timeseries/case_NNN[_name].parquet`` (and ``.csv`` when small).

:func:`write_timeseries` writes the tables of the case records (see :mod:`ocp.problems.results`) for
:func:`studies.runner.output.write_study` and names them in the manifest; a table unchanged since the
previous write of the folder (the same digest) is hard-linked from it, so a replot rewrites none.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

CSV_CELLS = 20_000
"""A time history with at most this many cells is also written as CSV (Parquet always)."""


def write_timeseries(folder: Path, cases: list[dict],
                     previous: Path | None = None) -> tuple[list[dict], list[dict]]:
    """Write each case's time history (a record's ``timeseries``: one table or a dict of named ones,
    each a DataFrame or :meth:`ocp.problems.results.TimeHistory.timeseries_record`'s dict) to
    ``timeseries/case_NNN[_name].parquet`` (and ``.csv`` when small); the records with the file names
    in place of the tables, and the manifest's entries (case, name, files, rows, column units, digest).

    Written by pyarrow and :func:`write_csv` from the columns, with no DataFrame in between (a study
    may write a thousand of them; pandas' writers cost 4 times as much per small table).  A table whose
    digest (:func:`series_digest`) is the one the ``previous`` folder's manifest gives for the same file
    is hard-linked from there instead of written again (the same bytes: a replot rewrites nothing)."""
    import pyarrow
    import pyarrow.parquet

    before = _previous_digests(previous)
    out, entries = [], []
    for i, record in enumerate(cases):
        found = record.get("timeseries") if isinstance(record, dict) else None
        if found is None:
            out.append(record)
            continue
        named = {"": found} if isinstance(found, pd.DataFrame) or "columns" in found else found
        written = {}
        for name, data in named.items():
            columns, units = _series_columns(data)
            stem = f"timeseries/case_{i:03d}" + (f"_{name}" if name else "")
            (folder / "timeseries").mkdir(exist_ok=True)
            rows = len(next(iter(columns.values()), []))
            entry = {"case": i, "name": name, "parquet": f"{stem}.parquet", "rows": rows, "units": units,
                     "digest": series_digest(columns, units)}
            if rows * len(columns) <= CSV_CELLS:
                entry["csv"] = f"{stem}.csv"
            if not _link_previous(previous, folder, entry, before.get(entry["parquet"])):
                pyarrow.parquet.write_table(pyarrow.table(columns), folder / entry["parquet"])
                if "csv" in entry:
                    write_csv(folder / entry["csv"], columns)
            entries.append(entry)
            written[name or "table"] = entry["parquet"]
        out.append({**record, "timeseries": written})
    return out, entries


SERIES_FORMAT = "parquet+csv 1"
"""Part of every time history's digest: change it when the files' format changes, so none is reused."""


def series_digest(columns: dict, units: dict) -> str:
    """Hash of a time history as written: :data:`SERIES_FORMAT`, pyarrow's version, the column names,
    units, dtypes and values."""
    import pyarrow

    digest = hashlib.blake2b(f"{SERIES_FORMAT} {pyarrow.__version__} {json.dumps(units)}".encode(),
                             digest_size=16)
    for name, values in columns.items():
        values = np.asarray(values)
        digest.update(f"{name} {values.dtype.str} {len(values)}".encode())
        digest.update(values.tobytes() if values.dtype.kind in "biuf"
                      else json.dumps(values.tolist(), default=repr).encode())  # text, None, numpy scalars
    return digest.hexdigest()


def _previous_digests(previous: Path | None) -> dict:
    """Parquet file -> (digest, csv file) of the time histories the ``previous`` folder's manifest lists."""
    try:
        manifest = json.loads((previous / "manifest.json").read_text())
        return {e["parquet"]: (e["digest"], e.get("csv")) for e in manifest.get("timeseries", [])}
    except (TypeError, OSError, ValueError, KeyError, AttributeError):  # no previous folder, or older format
        return {}


def _link_previous(previous: Path | None, folder: Path, entry: dict, before) -> bool:
    """Hard-link the entry's files from ``previous`` when its digest and files are those listed there."""
    if before is None or before != (entry["digest"], entry.get("csv")):
        return False
    files = [entry["parquet"], *([entry["csv"]] if "csv" in entry else [])]
    try:
        for f in files:
            os.link(previous / f, folder / f)
    except OSError:  # gone, or a file system without hard links: write them
        for f in files:
            (folder / f).unlink(missing_ok=True)
        return False
    return True


def _series_columns(data) -> tuple[dict, dict]:
    if isinstance(data, pd.DataFrame):
        return {c: data[c].to_numpy() for c in data.columns}, dict(data.attrs.get("units", {}))
    return {c: np.asarray(v) for c, v in data["columns"].items()}, dict(data.get("units", {}))


def write_csv(path: Path, columns: dict) -> None:
    """The columns (name -> 1-D array) as the CSV ``DataFrame(columns).to_csv(path, index=False)``
    writes: floats in their shortest round-trip form (``repr``), a missing value empty, text quoted only
    where it needs it (tests/test_exports.py checks the two agree byte for byte)."""
    cells = []
    for values in columns.values():
        values = np.asarray(values)
        if values.dtype.kind == "f":
            cells.append(["" if v != v else repr(v) for v in values.tolist()])
        else:
            cells.append(["" if v is None or v != v else str(v) for v in values.tolist()])
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        writer.writerows(zip(*cells))
