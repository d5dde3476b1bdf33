"""The YES2 mission's flight to the ground (studies/yes2.py): the over-deployment model and the descent
of a light capsule under its parachute."""

import dataclasses

import numpy as np
import pytest

from models.constants import G0
from ocp.problems import landing_chain as ld
from ocp.problems import mission as missions
from ocp.problems.relay import solve_relay


@pytest.fixture(scope="module")
def yes2():
    mission = missions.load("yes2")
    problem = mission.problem()
    return mission, problem, solve_relay(problem, mission.length_m, law=mission.law)


def test_the_program_flown_with_its_own_switch_is_the_planned_one(yes2):
    """TwoStage(switch_length_m = r_n) at the planned L is the planned solution (T2, entry to 1e-9)."""
    mission, problem, planned = yes2
    law = dataclasses.replace(mission.law, switch_length_m=planned.r_n_m)
    same = solve_relay(problem, mission.length_m, law=law)
    assert same.converged, same.reason
    assert same.entry.flight_path_angle_deg == pytest.approx(planned.entry.flight_path_angle_deg, abs=1e-9)
    assert same.T2_N == pytest.approx(planned.T2_N, rel=1e-9)
    assert abs(same.lock_miss["lock_miss_V_theta_rad_s"]) < 1e-10


def test_the_over_deployment_needs_a_weaker_brake_and_stops_off_the_extreme(yes2):
    mission, problem, planned = yes2
    flown = solve_relay(problem, 31700.0, law=dataclasses.replace(mission.law, switch_length_m=planned.r_n_m))
    assert flown.converged, flown.reason
    assert flown.r_n_m == pytest.approx(planned.r_n_m, abs=1e-6)  # the same program
    assert flown.T2_N < planned.T2_N  # the brake let 1.7 km more line out
    k = flown.trajectory["lock_index"]
    assert abs(flown.trajectory["x"][k, 3]) < 1e-8  # locked at rest
    assert abs(flown.lock_miss["lock_miss_V_theta_rad_s"]) > 1e-5  # not at the swing's extreme


def test_a_light_capsule_lands_at_its_terminal_speed(yes2):
    """Fotino (6 kg) under its 4 m^2 canopy: the ground speed is the sea-level terminal speed
    sqrt(2 m g / (rho0 C_D A)) with the sphere's subsonic C_D = 0.47 added, within 2 % (the wind of
    the rotating atmosphere and the altitude of the last step).  The default 1 s step under the canopy
    is unstable for it (RK4 needs h < 1.4 v_t / g = 0.7 s): the mission's setup shortens it."""
    mission, problem, planned = yes2
    setup = mission.descent.setup(mission.orbit.inclination_deg)
    x_cut, t_cut = planned.trajectory["x"][-1], planned.trajectory["t"][-1]
    cut = (x_cut, problem.params, problem.scenario.capsule_fraction, problem.nu0, t_cut)
    res = ld.land_cut_states(*cut, setup)
    assert res.status[0] == "landed"
    cap = setup.capsule
    v_t = np.sqrt(2 * cap.mass_kg * G0 / (1.225 * (cap.parachute_cd_area_m2 + 0.47 * cap.area_m2)))
    assert res.impact_speed_m_s[0] == pytest.approx(v_t, rel=0.02)
    unstable = dataclasses.replace(setup, options=dataclasses.replace(setup.options, chute_step_s=1.0))
    bad = ld.land_cut_states(*cut, unstable)
    assert bad.status[0] != "landed"


MASSLESS_BEFORE = {"planned": {"entry_angle_deg": -1.2847225082555012, "latitude_deg": 56.21194439049069,
                               "longitude_deg": 22.71074676840232, "downrange_km": 10375.030997344813},
                   "flown": {"entry_angle_deg": -1.3414735240813964, "latitude_deg": 56.260864730329324,
                             "longitude_deg": 22.82710341972897, "downrange_km": 9942.502326378488}}
"""The study's massless rows at commit b03540a (before the massive rows): ``studies run yes2``'s
yes2_cases.csv; its shift was 9.06157242902317 km."""


def test_the_study_flies_both_tethers_and_keeps_the_massless_rows():
    """studies.yes2's case: the massless rows as before the massive ones existed (1e-9 relative: the same
    chain), and a massive row per deployment, flown through the hold to the ground, with its shift."""
    from studies.yes2 import FLOWN_LENGTH_M, _yes2_case

    mission = missions.load("yes2")
    rec = _yes2_case({}, {"mission": mission.to_dict(), "flown_length_m": FLOWN_LENGTH_M})
    assert rec["status"] == "converged", rec["reason"]
    for row in rec["rows"]:
        for key, value in MASSLESS_BEFORE[row["case"]].items():
            assert row[key] == pytest.approx(value, rel=1e-9), (row["case"], key)
    assert rec["shift_km"] == pytest.approx(9.06157242902317, rel=1e-9)
    heavy = rec["massive_rows"]
    assert [r["case"] for r in heavy] == ["planned", "flown"]
    for row in heavy:
        assert row["status"] == "converged", row["reason"]
        assert row["hold_end_s"] - row["hold_start_s"] == pytest.approx(mission.law.hold_s, abs=row["step_s"])
        assert row["deployment_time_s"] > row["hold_end_s"]
        assert np.isfinite([row["latitude_deg"], row["longitude_deg"], row["downrange_km"],
                            row["entry_angle_deg"]]).all()
    shift = rec["massive_shift"]
    assert shift["shift_km"] == pytest.approx(np.hypot(shift["along_km"], shift["cross_km"]), rel=1e-12)
