"""Every ``converged`` that combines several solves is False when any one of them fails.

The failures are forced by monkeypatching one solve at a time (the others run for real, or
as stand-ins where only the combination is under test), so each test shows that the
combined flag needs every part.
"""

import dataclasses
import itertools
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.problems import relay, relay_solution, tether_ocp
from ocp.roots import RootSolver
from studies import elastic_effect as elastic_study
from studies import table1

L = 31200.0


@pytest.fixture(scope="module")
def case400():
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    return problem, relay.solve_relay(problem, L)


def _optimal(problem, rel):
    return tether_ocp.solve_optimal(problem, L, relay_solution=rel,
                                    options=tether_ocp.TetherOCPOptions(intervals=30))


def test_free_optimum_needs_the_swing(case400, monkeypatch):
    problem, rel = case400
    assert _optimal(problem, rel).converged
    real = tether_ocp.swing_to_vertical

    def failed_swing(*args, **kwargs):
        return dataclasses.replace(real(*args, **kwargs), converged=False, reason="forced swing failure")
    monkeypatch.setattr(tether_ocp, "swing_to_vertical", failed_swing)
    opt = _optimal(problem, rel)
    assert opt.shooting.success and not opt.converged
    assert "forced swing failure" in opt.reason
    assert opt.summary()["status"] == "not_converged"


def test_free_optimum_needs_the_nlp(case400, monkeypatch):
    problem, rel = case400
    real = tether_ocp.multiple_shooting

    class Failing:
        def __init__(self, *args):
            self.solver = real(*args)

        def solve(self, *args, **kwargs):
            return dataclasses.replace(self.solver.solve(*args, **kwargs), success=False)
    monkeypatch.setattr(tether_ocp, "multiple_shooting", Failing)
    opt = _optimal(problem, rel)
    assert opt.release.converged and not opt.converged


def test_relay_needs_its_root_solve(case400, monkeypatch):
    problem, rel = case400
    assert rel.converged
    real = RootSolver.solve
    monkeypatch.setattr(RootSolver, "solve",
                        lambda self, *a, **k: dataclasses.replace(real(self, *a, **k), success=False))
    sol = relay.solve_relay(problem, L, guess=rel)
    assert not sol.converged and sol.summary()["status"] == "not_converged"


def test_relay_needs_its_swing_check(case400, monkeypatch):
    problem, rel = case400
    monkeypatch.setattr(relay_solution, "swing_reason", lambda theta: "forced: not the first return")
    sol = relay.solve_relay(problem, L, guess=rel)
    assert sol.solve.success and not sol.converged and sol.reason == "forced: not the first return"


def _record(ok: bool) -> dict:
    return {"status": "converged" if ok else "not_converged", "reason": "ok" if ok else "forced",
            "theta_K_deg": -57.0, "entry_angle_deg": -1.5, "entry_speed_km_s": 7.87}


_NO_CUT = SimpleNamespace(converged=False)  # a solution whose cut is not read (entry-reading columns NaN)


@pytest.mark.parametrize("at_l_ok, design_ok", [(True, True), (False, True), (True, False)])
def test_table1_row_needs_both_solves(monkeypatch, at_l_ok, design_ok):
    monkeypatch.setattr(table1, "deorbit_record",
                        lambda problem, length_m, **kw: (_record(at_l_ok if length_m else design_ok),
                                                         _NO_CUT))
    monkeypatch.setattr(table1, "calibrate", lambda *a: SimpleNamespace(
        success=True, T1_N=0.02, r0_m=3000.0, reason="converged",
        solve=SimpleNamespace(status="ok", iterations=3, residual_norm=0.0)))
    row = table1._table1_case(Scenario().to_dict(), {"altitude_km": 400.0, "length_m": L, "r_n_m": 26034.0,
                                                       "T2_N": 1.5037})
    assert (row["status"] == "converged") == (at_l_ok and design_ok)


def test_table1_calibration_row_needs_its_own_solve(monkeypatch):
    calls = iter([True, True, False])  # at L, design, then the row's own parameter set
    monkeypatch.setattr(table1, "deorbit_record", lambda *a, **kw: (_record(next(calls)), _NO_CUT))
    monkeypatch.setattr(table1, "calibrate", lambda *a: SimpleNamespace(
        success=True, T1_N=0.02, r0_m=3000.0, reason="converged",
        solve=SimpleNamespace(status="ok", iterations=3, residual_norm=0.0)))
    row = table1._table1_case(Scenario().to_dict(), {"altitude_km": 400.0, "length_m": L, "r_n_m": 26034.0,
                                                       "T2_N": 1.5037})
    assert row["calibration"]["status"] != "converged"


def _fake_solution(ok: bool):
    x = np.tile([0.0, 0.0, 3e4, 0.0, 0.0, 3e4 + 0.01, 0.0], (3, 1))
    return SimpleNamespace(converged=ok, reason="ok" if ok else "forced", theta_K=-1.0,
                           entry=SimpleNamespace(flight_path_angle_deg=-1.5),
                           trajectory={"x": x, "t": np.arange(3.0), "T": np.full(3, 0.1), "lock_index": 1},
                           summary=lambda: _record(ok),
                           timeseries_record=lambda: {"columns": {}, "units": {}})


@pytest.mark.parametrize("flags", list(itertools.product([True, False], repeat=3)))
def test_elastic_effect_needs_rigid_elastic_and_step_check(monkeypatch, flags):
    calls = iter(flags)  # rigid, elastic, elastic at half the steps
    monkeypatch.setattr(elastic_study, "solve_relay", lambda *a, **kw: _fake_solution(next(calls)))
    rec = elastic_study._elastic_case(Scenario().to_dict(), {"altitude_km": 400.0, "length_m": L})
    assert (rec["status"] == "converged") == all(flags)
    assert rec["step_check_converged"] == flags[2]


def test_calibration_needs_a_physical_answer():
    """A slower second stage (T2 = 0.8 N) at the 400 km row's r_n needs T1 = -0.025 N: a friction
    brake that pushes the capsule out is no tether.  The root solve converges; the calibration does not."""
    from ocp.problems.calibration import calibrate

    cal = calibrate(DeorbitProblem.circular(Scenario(), 400.0), L, 26034.0, 0.8)
    assert cal.solve.success and cal.T1_N < 0
    assert not cal.physical and not cal.success and "unphysical" in cal.reason


def test_elastic_effect_table_gives_no_numbers_from_a_solve_that_did_not_converge():
    """A row whose elastic solve did not converge keeps the rigid numbers and shows none of the elastic
    solve's last iterate (theta_K, the entry angle, their differences: NaN)."""
    from studies.runner.registry import StudyContext

    class _Engine:
        def map(self, study, fn, scenario, cases, desc=""):
            return [{**c, "status": "not_converged", "reason": "forced", "rigid": _record(True),
                     "elastic": _record(False)} for c in cases]

    out = elastic_study.elastic_effect(StudyContext(Scenario(), True, _Engine(), "elastic_effect"))
    row = out.tables["elastic_effect"].iloc[0]
    assert row.theta_K_rigid_deg == -57.0
    assert pd.isna(row.theta_K_elastic_deg) and pd.isna(row.d_entry_angle_elastic_deg)
