"""The case store: finished cases in one SQLite file, and the faults of the environment.

Every finished case is recorded at once, keyed by study, scenario, case parameters and code
version (:meth:`CaseStore.key`), so an interrupted sweep resumes from what it computed; a record
that cannot be read is recomputed; a store that cannot be read stops the run naming its file.

A record is stored as JSON with its long float lists (time histories, samples) packed as base64 of
their float64 bytes (:data:`PACKED_FORMAT`): exact, and about 8 times faster to read back than JSON
numbers (a replot reads 100+ MB of them).  A record of the older, unpacked form is read as it is and
stored again packed; older code sees a packed record as unreadable, so it recomputes it, never misreads.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import sqlite3
from datetime import datetime
from pathlib import Path

import numpy as np


class EnvironmentFault(Exception):
    """An environment or I/O fault, not a case's outcome (exit 3); the message names the
    file, address or tool and the remedy."""


class CaseStore:
    """SQLite table of finished cases: key -> JSON record.

    WAL mode and a busy timeout of ``BUSY_TIMEOUT_S``: concurrent runs on one store wait
    for each other.  A file that is not this store (corrupted, foreign, unreadable)
    raises :class:`EnvironmentFault` naming it; with ``fresh=True`` it is moved aside to
    ``NAME.corrupt-<time>`` and a new store is begun.  A record that cannot be read is
    treated as absent (recomputed).
    """

    BUSY_TIMEOUT_S = 30.0
    REMEDY = "free disk space, check the folder is writable, or wait for the other run on this --out"
    COLUMNS = ["key", "study", "record"]

    def __init__(self, path: Path, fresh: bool = False):
        self.path, self.moved_aside = path, ""
        try:
            self._db = self._open()
        except sqlite3.OperationalError as exc:  # locked, disk full, unwritable: not the file's fault
            raise EnvironmentFault(self._fault(exc, self.REMEDY)) from None
        except sqlite3.DatabaseError as exc:  # not a database, malformed, foreign
            if not fresh or not path.is_file():
                raise EnvironmentFault(self._fault(exc, "run again with --fresh to move it aside")) from None
            aside = path.with_name(f"{path.name}.corrupt-{datetime.now():%Y%m%dT%H%M%S}")
            os.replace(path, aside)
            for suffix in ("-wal", "-shm"):
                Path(f"{path}{suffix}").unlink(missing_ok=True)
            self.moved_aside = f"case store {path} was unreadable ({exc}); moved aside to {aside.name}"
            self._db = self._open()

    def _open(self) -> sqlite3.Connection:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # created here with the mode the umask gives (SQLite's own is 0644 whatever the umask, so a group
        # could not resume a shared --out); its -wal and -shm files take the database file's mode
        os.close(os.open(self.path, os.O_CREAT | os.O_RDWR, 0o666))
        db = sqlite3.connect(str(self.path), timeout=self.BUSY_TIMEOUT_S)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            # WAL + NORMAL: a commit survives the process being killed (not a power cut)
            db.execute("PRAGMA synchronous=NORMAL")
            if db.execute("PRAGMA quick_check").fetchone()[0] != "ok":
                raise sqlite3.DatabaseError("integrity check failed")
            db.execute("CREATE TABLE IF NOT EXISTS cases (key TEXT PRIMARY KEY, study TEXT, record TEXT)")
            columns = [row[1] for row in db.execute("PRAGMA table_info(cases)")]
            if columns != self.COLUMNS:
                raise sqlite3.DatabaseError(f"not a case store (table 'cases' has columns {columns})")
            db.commit()
        except BaseException:
            db.close()
            raise
        return db

    def _fault(self, exc: Exception, remedy: str) -> str:
        return f"case store {self.path}: {exc}; {remedy}"

    @staticmethod
    def key(study: str, scenario: dict, case: dict, version: str) -> str:
        """Stable key of one case."""
        blob = json.dumps([study, scenario, case, version], sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def get_many(self, keys: list[str]) -> dict[str, dict]:
        """Stored records among ``keys``."""
        found = {}
        for i in range(0, len(keys), 500):
            chunk = keys[i:i + 500]
            try:
                rows = self._db.execute(
                    f"SELECT key, record FROM cases WHERE key IN ({','.join('?' * len(chunk))})", chunk
                ).fetchall()
            except sqlite3.Error as exc:
                raise EnvironmentFault(self._fault(exc, "run again with --fresh")) from None
            read = {k: read_record(r) for k, r in rows}
            found.update({k: r for k, (r, _) in read.items() if r is not None})
            self._put_many([(k, found[k]) for k, (r, packed) in read.items() if r is not None and not packed])
        return found

    def put(self, key: str, study: str, record: dict) -> None:
        """Store one finished case at once (committed)."""
        try:
            self._db.execute("INSERT OR REPLACE INTO cases VALUES (?, ?, ?)", (key, study, _packed(record)))
            self._db.commit()
        except sqlite3.Error as exc:
            raise EnvironmentFault(self._fault(exc, self.REMEDY)) from None

    def _put_many(self, records: list[tuple[str, dict]]) -> None:
        """Store records read in the unpacked form again, packed (one commit; their study unchanged).
        Best effort: where the store cannot be written now (locked), they stay as they are, still read."""
        if not records:
            return
        try:
            self._db.executemany("UPDATE cases SET record = ? WHERE key = ?",
                                 [(_packed(record), key) for key, record in records])
            self._db.commit()
        except sqlite3.Error:
            self._db.rollback()

    def close(self) -> None:
        """Close the database connection."""
        self._db.close()


PACKED_FORMAT = "float64-base64 1"
"""The stored form of a record: ``{"format": PACKED_FORMAT, "record": ...}`` where every list of at least
:data:`PACK_MIN` floats is ``{PACKED_KEY: base64 of its little-endian float64 bytes}``."""
PACKED_KEY = "__float64__"
PACK_MIN = 16
"""Shortest float list that is packed (a shorter one stays JSON numbers, readable in the store)."""


def _pack(value):
    """Plain JSON data (:func:`json_ready`) with every list of at least :data:`PACK_MIN` floats packed."""
    if isinstance(value, dict):
        return {k: _pack(v) for k, v in value.items()}
    if isinstance(value, list):
        if len(value) >= PACK_MIN and all(type(v) is float for v in value):
            return {PACKED_KEY: base64.b64encode(np.asarray(value, dtype="<f8").tobytes()).decode("ascii")}
        return [_pack(v) for v in value]
    return value


def _unpack(obj: dict):
    """A JSON object as read (``json.loads``'s object hook): a packed float list as the list of floats."""
    if len(obj) == 1 and PACKED_KEY in obj:
        return np.frombuffer(base64.b64decode(obj[PACKED_KEY], validate=True), dtype="<f8").tolist()
    return obj


def _packed(record: dict) -> str:
    """``record`` as stored: JSON (NaN and inf kept) in :data:`PACKED_FORMAT`."""
    return json.dumps({"format": PACKED_FORMAT, "record": _pack(json_ready(record, strict=False))})


def read_record(text) -> tuple[dict | None, bool]:
    """A stored record (None if it is not a JSON object with a status: then it is recomputed), and
    whether it was stored packed (:data:`PACKED_FORMAT`; else in the older form, JSON numbers)."""
    try:
        stored = json.loads(text, object_hook=_unpack)
    except (TypeError, ValueError):  # binascii.Error (bad base64) is a ValueError
        return None, False
    packed = isinstance(stored, dict) and stored.get("format") == PACKED_FORMAT
    record = stored.get("record") if packed else stored
    return (record if isinstance(record, dict) and "status" in record else None), packed


def json_ready(value, *, strict: bool = True):
    """Plain JSON data: numpy scalars to floats, other objects to strings.

    ``strict`` turns NaN and inf into None (strict JSON has neither: manifests,
    ``case`` output); otherwise they stay floats (the case store, read back by Python).
    """
    if isinstance(value, dict):
        return {str(k): json_ready(v, strict=strict) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v, strict=strict) for v in value]
    if isinstance(value, (bool, str)) or value is None:
        return value
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    if isinstance(value, int):
        return value
    return number if np.isfinite(number) or not strict else None
