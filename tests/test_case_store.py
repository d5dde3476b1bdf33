"""The case store (studies/runner/engine.py): what may be reused and what must be recomputed.

A stored record may stand in for a computation only if every input of that computation
is the same: the study, every scenario key, every case input and the code.  Each test
runs a case function that returns exactly what it saw, so a reused record that belongs
to other inputs shows at once.
"""

import dataclasses
import json
import shutil
import sqlite3

import pytest

from models.scenario import Scenario
from studies.runner import codehash, engine
from studies.runner.engine import CaseEngine, CaseStore
from studies.runner.store import PACKED_FORMAT

CALLS = []


def echo(scenario: dict, case: dict) -> dict:
    """A case that records its inputs (runs in this process: jobs = 1)."""
    CALLS.append((dict(scenario), dict(case)))
    return {"status": "converged", "scenario": dict(scenario), "case": dict(case)}


CASE = {"altitude_km": 400.0, "length_m": 31200.0, "tether": "rigid", "nu0_deg": 90}


def _other_value(f: dataclasses.Field, value: float) -> float:
    """A valid value of scenario key ``f`` different from ``value``."""
    lo, hi = f.metadata["lo"], f.metadata["hi"]
    for candidate in (value * 1.001, value + 1e-3, 0.5 * (value + hi), 0.5 * (value + lo)):
        if candidate != value and lo < candidate < hi:
            try:
                Scenario().replace(**{f.name: candidate})
                return candidate
            except ValueError:
                continue
    raise AssertionError(f"no other valid value for {f.name}")


@pytest.fixture
def run(tmp_path):
    store = CaseStore(tmp_path / "cases.sqlite")

    def go(scenario, cases, study="echo"):
        CALLS.clear()
        with CaseEngine(store, jobs=1, quiet=True) as eng:
            return eng.map(study, echo, scenario, cases), len(CALLS)
    return go


def test_unchanged_rerun_reuses_every_case(run):
    first, n1 = run(Scenario(), [CASE, {**CASE, "length_m": 30000.0}])
    again, n2 = run(Scenario(), [CASE, {**CASE, "length_m": 30000.0}])
    assert (n1, n2) == (2, 0)
    assert again == first


@pytest.mark.parametrize("key", Scenario.keys())
def test_any_scenario_key_recomputes(run, key):
    base = Scenario()
    f = next(f for f in dataclasses.fields(Scenario) if f.name == key)
    other = base.replace(**{key: _other_value(f, getattr(base, key))})
    run(base, [CASE])
    (record,), n = run(other, [CASE])
    assert n == 1, f"changing {key} reused the stored case"
    assert record["scenario"] == other.to_dict()


@pytest.mark.parametrize("key, value", [("altitude_km", 400.5), ("length_m", 31201.0),
                                        ("tether", "elastic"), ("nu0_deg", 91), ("extra", 1.0)])
def test_any_case_input_recomputes(run, key, value):
    run(Scenario(), [CASE])
    (record,), n = run(Scenario(), [{**CASE, key: value}])
    assert n == 1 and record["case"][key] == value


def test_two_scenarios_in_one_store_never_mix(run):
    heavy, light = Scenario(), Scenario().replace(capsule_mass_kg=30.0)
    (a,), _ = run(heavy, [CASE])
    (b,), n = run(light, [CASE])
    assert n == 1 and b["scenario"]["capsule_mass_kg"] == 30.0
    (a2,), n_a = run(heavy, [CASE])
    (b2,), n_b = run(light, [CASE])
    assert (n_a, n_b) == (0, 0)
    assert a2 == a and b2 == b and a2["scenario"]["capsule_mass_kg"] == Scenario().capsule_mass_kg


def test_two_studies_in_one_store_never_mix(run):
    run(Scenario(), [CASE], study="table1")
    _, n = run(Scenario(), [CASE], study="circular")
    assert n == 1


@pytest.mark.parametrize("changed, recomputed", [("models/tether.py", 1), ("ocp/problems/release.py", 1),
                                                  ("studies/runner/plotting.py", 0),
                                                  ("studies/runner/latex.py", 0)])
def test_changing_the_code_recomputes(run, tmp_path, monkeypatch, changed, recomputed):
    """The key hashes every source of models/ and ocp/ (with ocp/problems/), and of studies/ only
    what the case function reaches (here nothing: tests/test_case_key.py follows the studies).  A
    process reads the sources once (``codehash.SOURCES``); ``restart`` stands for the next process."""
    copy = tmp_path / "tree"
    for folder in ("models", "ocp", "studies"):
        shutil.copytree(codehash.ROOT / folder, copy / folder, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(codehash, "ROOT", copy)

    def restart():
        monkeypatch.setattr(codehash, "SOURCES", codehash._read_sources())
        codehash.source_hash.cache_clear()

    restart()
    try:
        assert engine.code_version() == engine.code_version()
        run(Scenario(), [CASE])
        _, n_same = run(Scenario(), [CASE])
        with open(copy / changed, "a") as fh:
            fh.write("\n# a change\n")
        _, n_unread = run(Scenario(), [CASE])  # the edit is not the code this process runs
        restart()
        _, n_changed = run(Scenario(), [CASE])
    finally:
        codehash.source_hash.cache_clear()  # the tree's hash leaves with the monkeypatch
    assert (n_same, n_unread, n_changed) == (0, 0, recomputed)


def test_fresh_recomputes_and_overwrites(tmp_path):
    store = CaseStore(tmp_path / "cases.sqlite")
    CALLS.clear()
    for fresh in (False, True, False):
        with CaseEngine(store, jobs=1, quiet=True, fresh=fresh) as eng:
            eng.map("echo", echo, Scenario(), [CASE])
    assert len(CALLS) == 2


# --- the stored form: long float lists packed as float64 bytes -------------------------------------
RECORD = {"status": "converged", "J": 0.1 + 0.2, "ints": list(range(40)), "short": [1.5, -0.0],
          "names": ["deploy"] * 20, "mixed": [1, 2.5] * 10, "nested": {"rows": [{"x": [0.0] * 16}]},
          "timeseries": {"columns": {"t_s": [i / 7 for i in range(50)],
                                     "r_m": [float("nan"), float("inf"), -float("inf"), -0.0, 5e-324,
                                             1.7976931348623157e308, *[31e3 + i / 3 for i in range(20)]]}}}


def _bits(value):
    """``value`` with every float as its exact bits (``float.hex``; NaN as 'nan'), so equality is bitwise."""
    if isinstance(value, float):
        return ("float", "nan" if value != value else value.hex())
    if isinstance(value, dict):
        return {k: _bits(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_bits(v) for v in value]
    return (type(value).__name__, value)


def _stored_text(path, key="k"):
    with sqlite3.connect(path) as db:
        return db.execute("SELECT record FROM cases WHERE key = ?", (key,)).fetchone()[0]


def test_a_record_reads_back_bit_for_bit_with_its_long_float_lists_packed(tmp_path):
    """Every float (NaN, infinities, -0.0, subnormal, largest) and every type (int lists stay ints, text,
    short float lists as JSON numbers) reads back as stored; the stored text is shorter than JSON numbers,
    and has no top-level ``status``, so older code, which reads records as plain JSON, recomputes the
    case instead of misreading packed lists."""
    store = CaseStore(tmp_path / "c.sqlite")
    store.put("k", "s", RECORD)
    assert _bits(store.get_many(["k"])["k"]) == _bits(RECORD)
    text = _stored_text(tmp_path / "c.sqlite")
    stored = json.loads(text)
    assert "status" not in stored and stored["format"] == PACKED_FORMAT
    assert stored["record"]["short"] == [1.5, -0.0] and stored["record"]["ints"] == list(range(40))
    assert len(text) < len(json.dumps(RECORD))


def test_a_record_of_the_older_unpacked_form_is_read_and_stored_again_packed(tmp_path):
    store = CaseStore(tmp_path / "c.sqlite")
    with sqlite3.connect(tmp_path / "c.sqlite") as db:
        db.execute("INSERT INTO cases VALUES (?, ?, ?)", ("k", "s", json.dumps(RECORD)))
    assert _bits(store.get_many(["k"])["k"]) == _bits(RECORD)
    assert "format" in json.loads(_stored_text(tmp_path / "c.sqlite"))
    assert _bits(CaseStore(tmp_path / "c.sqlite").get_many(["k"])["k"]) == _bits(RECORD)


def test_a_packed_record_that_cannot_be_decoded_is_recomputed(tmp_path):
    store = CaseStore(tmp_path / "c.sqlite")
    store.put("k", "s", RECORD)
    text = _stored_text(tmp_path / "c.sqlite")
    with sqlite3.connect(tmp_path / "c.sqlite") as db:
        db.execute("UPDATE cases SET record = ?", (text.replace('"__float64__": "', '"__float64__": "!', 1),))
    assert store.get_many(["k"]) == {}
