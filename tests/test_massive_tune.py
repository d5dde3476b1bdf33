"""The relay law re-tuned on the massive plant (:mod:`ocp.problems.massive_tune`, issue 23): a lock at
the reel's end is no stop, a start there is moved to one that stops, and the re-tuned law meets both
conditions when flown again, as the stop curve (a different method: a 1-D root in T2) confirms."""

from types import SimpleNamespace

import numpy as np
import pytest

from models.deorbit import DeorbitProblem
from models.ishkov2009 import TABLE1
from models.massive import PlantOptions
from models.scenario import Scenario
from ocp.problems import massive_flight as mf
from ocp.problems import massive_tune as mt
from ocp.problems.massive_step import REEL_RESERVE
from ocp.problems.relay import solve_relay
from studies.fidelity import ROWS


def _flight(lock_rate_m_s, status="converged"):
    return SimpleNamespace(status=status, reason="x", lock_rate_m_s=lock_rate_m_s, lock_length_m=35200.0,
                           swing_rate_at_lock_rad_s=3e-6,
                           entry=SimpleNamespace(flight_path_angle_deg=-1.43))


def test_a_lock_at_the_reels_end_is_no_stop_and_has_no_residual():
    """The rate lock fires at V_r <= 0; the reel's end locks the line still paying out (13.6 m/s for the
    paper-tuned law at 250 km): that flight did not meet V_r = 0, so it has no residual."""
    assert np.all(np.isnan(mt.residuals(_flight(13.6), -1.44)))
    assert np.all(np.isnan(mt.residuals(_flight(-0.003, "not_converged"), -1.44)))
    np.testing.assert_allclose(mt.residuals(_flight(-0.003), -1.44), [0.3, 1.0])


@pytest.fixture(scope="module")
def all_effects_250():
    """The 250 km Table 1 case on the all-effects plant (study fidelity's row 'all'), 8 beads."""
    row = TABLE1[TABLE1.altitude_km == 250].iloc[0]
    problem = DeorbitProblem.circular(Scenario(), 250.0)
    sol = solve_relay(problem, float(row.length_m))
    options = PlantOptions(n_beads=8, inclination_deg=63.0, **ROWS["all"][0])
    return problem, sol, options


def test_the_retune_at_250_km_starts_where_the_line_stops_and_meets_both_conditions(all_effects_250):
    problem, sol, options = all_effects_250
    target = sol.entry.flight_path_angle_deg
    paper = mf.fly(problem, mf.relay_schedule(sol), options)
    assert paper.status == "converged" and not mt.stopped(paper)  # runs to the reel's end
    assert paper.lock_length_m == pytest.approx((1 + REEL_RESERVE) * sol.length_m, rel=1e-3)
    tuned = mt.retune_relay(problem, sol, target, options)
    assert tuned.status == "converged", tuned.reason
    assert "started at T2 x" in tuned.reason
    again = mf.fly(problem, mt.retuned_schedule(sol, tuned), options)  # flown again, by fly()
    assert mt.stopped(again) and again.lock_length_m < (1 + REEL_RESERVE) * sol.length_m
    assert abs(again.swing_rate_at_lock_rad_s) < 1e-6
    assert abs(again.entry.flight_path_angle_deg - target) < 1e-3
    # the stop curve at the re-tuned r_n: T2 found by a 1-D root on the swing rate alone
    point, = mt.stop_curve(problem, sol, target, options, r_n_m=np.array([tuned.r_n_m]),
                           t2_bracket_N=(0.8 * tuned.T2_N, 1.25 * tuned.T2_N))
    assert point["stop_curve"] == mt.ON_CURVE, point
    assert point["T2_N"] == pytest.approx(tuned.T2_N, rel=5e-3)  # R_1's jitter: 5e-7 rad/s
    assert abs(point["entry_angle_miss_deg"]) < 1e-3


def test_curve_start_interpolates_the_first_sign_change_of_the_miss():
    """Where Newton stalls, the re-tune restarts at the stop curve's crossing: linear in r_n between the
    two points whose entry-angle misses have opposite signs; none where the miss keeps one sign."""
    def point(r_n, t2, miss, curve=mt.ON_CURVE):
        return {"r_n_m": r_n, "T2_N": t2, "entry_angle_miss_deg": miss, "stop_curve": curve}

    rows = [point(30000.0, 2.8, -0.1), point(29000.0, 2.4, 0.3), point(28000.0, 2.2, 0.05),
            point(29500.0, np.nan, np.nan, "the stop jumps")]
    t2, r_n = mt.curve_start(rows)
    assert r_n == pytest.approx(29750.0) and t2 == pytest.approx(2.7)
    assert mt.curve_start([point(1.0, 2.0, 0.2), point(2.0, 2.1, 0.1)]) is None


def test_a_restarted_retune_keeps_the_first_attempts_cost_and_outcome():
    from studies.fidelity import _restarted

    first = {"retune_iterations": 4, "retune_flights": 27, "retune_time_s": 200.0, "reason": "stalled"}
    again = {"retune_iterations": 1, "retune_flights": 4, "retune_time_s": 9.0, "reason": "converged",
             "status": "converged", "start": [2.457, 29055.0]}
    out = _restarted(first, again)
    assert (out["retune_iterations"], out["retune_flights"], out["retune_time_s"]) == (5, 31, 209.0)
    assert out["status"] == "converged" and "stalled" in out["reason"] and "29055" in out["reason"]
