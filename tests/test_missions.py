"""Missions (ocp/problems/mission.py) and what the command line does with them: the shipped missions,
bad files refused with the key named, results that echo their inputs and re-run from them, keys a
command does not use refused, the calibration warning, the low-thrust part on the scenario's mu."""

import json
import math

import pytest

from models import lowthrust as lt
from models.constants import MU_EARTH
from ocp.problems import mission as missions
from ocp.problems.orbit_raising import raise_orbit
from studies.runner.cli import main


def _case(capsys, *argv):
    """(exit status, JSON on stdout or None, stderr) of ``python -m studies case ...`` in-process."""
    code = main(["case", *argv])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if out.strip() else None), err


def test_shipped_missions_load_and_every_yes2_number_has_a_source():
    paper, yes2 = missions.load("paper"), missions.load("yes2")
    assert paper.paper_grid and paper.length_m == 31200.0 and paper.law.name == "relay"
    assert yes2.law.name == "two_stage" and yes2.orbit.perigee_km < yes2.orbit.apogee_km
    data = missions.tomllib.loads((missions.MISSIONS_DIR / "yes2.toml").read_text())
    given = [f"{sec}.{k}" for sec in ("orbit", "scenario", "tether", "law", "descent") for k in data[sec]]
    missing = [k for k in given if k not in data["sources"]]
    assert not missing, f"yes2 numbers without a source: {missing}"


def test_the_paper_mission_is_the_paper_case(capsys):
    code, by_mission, _ = _case(capsys, "deorbit", "--mission", "paper")
    code2, by_flags, _ = _case(capsys, "deorbit", "--altitude-km", "400", "--length-m", "31200")
    assert code == code2 == 0
    for key in ("T2_N", "r_n_m", "theta_K_deg", "entry_angle_deg", "entry_speed_km_s"):
        assert by_mission[key] == by_flags[key]


def test_yes2_relay_case_converges_and_echoes_its_inputs(capsys):
    code, out, _ = _case(capsys, "deorbit", "--mission", "yes2")
    assert code == 0 and out["status"] == "converged" and out["law"] == "two_stage"
    echoed = out["inputs"]["mission"]
    assert echoed["name"] == "yes2" and echoed["law"]["first_stage_length_m"] == 3400.0
    assert echoed["scenario"]["capsule_mass_kg"] == 14.0 and "scenario.T1_N" in echoed["set_keys"]
    assert out["perigee_altitude_km"] == pytest.approx(260.0)
    assert out["apogee_altitude_km"] == pytest.approx(300.0)


def test_from_json_gives_the_same_numbers(capsys, tmp_path):
    code, first, _ = _case(capsys, "deorbit", "--mission", "yes2", "--set", "T1_N=0.04")
    assert code == 0
    path = tmp_path / "case.json"
    path.write_text(json.dumps(first))
    code, again, _ = _case(capsys, "deorbit", "--from-json", str(path))
    assert code == 0
    same = {k: v for k, v in first.items() if k not in ("inputs", "wall_time_s")}
    assert {k: again[k] for k in same} == same
    assert again["inputs"]["mission"]["scenario"]["T1_N"] == 0.04


def test_from_json_of_another_command_is_refused(capsys, tmp_path):
    path = tmp_path / "case.json"
    path.write_text(json.dumps({"inputs": {"command": "raise", "arguments": {}, "mission": {}}}))
    code, _, err = _case(capsys, "deorbit", "--from-json", str(path))
    assert code == 2 and "echoes 'case raise', not 'case deorbit'" in err


@pytest.mark.parametrize("mass, warned", [(6.0, True), (15.8512, False)])
def test_calibration_warning_for_another_capsule_mass(capsys, mass, warned):
    code, out, err = _case(capsys, "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set",
                           f"capsule_mass_kg={mass}")
    assert code == 0
    assert bool(out["warnings"]) == warned and ("calibrated for a 15.8512 kg capsule" in err) == warned


def test_calibrate_resolves_T1_and_r0_for_the_new_mass(capsys):
    """--calibrate keeps Table 1's 400 km deployment (r_n, and M2 T2): the dynamics see only M2 T, so
    T1 scales with 1/M2 and r0 stays; to the 5 digits the defaults are rounded to (their own solution
    gives r_n = 26033.99 m and T2 = 1.50370 N for the printed 26034 m and 1.5037 N)."""
    code, out, err = _case(capsys, "deorbit", "--altitude-km", "400", "--length-m", "31200", "--set",
                           "capsule_mass_kg=6", "--calibrate")
    assert code == 0 and not out["warnings"] and "warning" not in err
    scen = out["inputs"]["mission"]["scenario"]
    m2 = 1 / 6.0 + 1 / 6500.0
    m2_paper = 1 / 15.8512 + 1 / 6500.0
    assert scen["T1_N"] == pytest.approx(0.022134 * m2_paper / m2, rel=2e-5)
    assert scen["r0_m"] == pytest.approx(3055.71, abs=0.01)
    assert out["r_n_m"] == pytest.approx(26034.0, abs=1e-3)


@pytest.mark.parametrize("argv, message", [
    (["raise", "--thrust-to-weight", "1e-4", "--isp-s", "3000", "--altitude-km", "600", "--set",
      "capsule_mass_kg=6"], "scenario key(s) capsule_mass_kg not used by case raise"),
    (["deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "earth_rotation_rad_s=7e-5"],
     "scenario key(s) earth_rotation_rad_s not used by case deorbit"),
    (["deorbit", "--altitude-km", "400", "--length-m", "31200", "--set", "tether_damping_ratio=0.1"],
     "scenario key(s) tether_damping_ratio not used by case deorbit"),
    (["raise", "--thrust-to-weight", "1e-4", "--isp-s", "3000", "--altitude-km", "600", "--mission", "yes2"],
     "case raise (a tether mission means nothing to orbit raising"),
])
def test_keys_and_missions_a_command_does_not_use_are_refused(capsys, argv, message):
    code, _, err = _case(capsys, *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_the_elastic_tether_uses_its_keys(capsys):
    code, out, _ = _case(capsys, "deorbit", "--altitude-km", "400", "--length-m", "31200", "--tether",
                         "elastic", "--set", "tether_damping_ratio=0.1")
    assert code == 0 and out["inputs"]["mission"]["scenario"]["tether_damping_ratio"] == 0.1


def test_study_of_the_paper_grid_refuses_another_mission(capsys):
    assert main(["run", "table1", "--mission", "yes2", "--out", "/nonexistent/never"]) == 2
    assert "table1 (compares with Table 1's printed rows)" in capsys.readouterr().err


_BAD = """
name = "bad"
[orbit]
altitude_km = 400.0
[tether]
length_m = 31200.0
{extra}
"""


@pytest.mark.parametrize("extra, message", [
    ('[law]\nname = "bang"', "law: unknown name 'bang'; valid laws: relay, ramp, two_stage, tabulated"),
    ('[law]\nname = "two_stage"\nfirst_stage_length_m = 35000.0', "first_stage_length_m = 35000 m must lie "
                                                                 "between r0"),
    ("[errors]\nT2_bias = -0.05", "Dispersions.T2_bias (1-sigma) must be in [0, 0.3)"),
    ("[monte_carlo]\ncorridor_deg = [-1.3, -1.8]",
     "mission [monte_carlo]: MonteCarlo.corridor_deg must be an interval -90 < lo < hi < 0"),
    ("[monte_carlo]\nsamples = 0", "mission [monte_carlo]: MonteCarlo.samples must be in [1, 1e6], got 0"),
    ("[orbit2]\nx = 1", "unknown section(s) or key(s) orbit2"),
    ("[scenario]\nr0_m = 400.0\n[errors]\nr0_m = 100.0",
     "mission key 'errors.r0_m' = 100 must be below a quarter of 'scenario.r0_m' = 400"),
    ("[scenario]\ncapsule_mass_kg = -1.0",
     "scenario key 'capsule_mass_kg' = -1.0 is outside its valid range"),
])
def test_bad_mission_files_exit_2_naming_the_key(capsys, tmp_path, extra, message):
    path = tmp_path / "bad.toml"
    path.write_text(_BAD.format(extra=extra))
    code, out, err = _case(capsys, "deorbit", "--mission", str(path))
    assert code == 2 and out is None
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_mission_orbit_perigee_inside_the_earth_refused(tmp_path):
    path = tmp_path / "low.toml"
    path.write_text('[orbit]\nperigee_km = -10.0\napogee_km = 300.0\n[tether]\nlength_m = 30000.0\n')
    with pytest.raises(ValueError, match=r"'orbit.perigee_km' = -10.0 must be a number in \[0.0, "):
        missions.load(str(path))


def test_low_thrust_follows_the_scenario_mu():
    """Eq. (6) dV = sqrt(mu/r1) (1 - sqrt(r1/r*)): with mu 5 % larger the integrated spiral's delta-V
    grows by sqrt(1.05) within 0.1 % (the spiral's small drag and J2 losses barely depend on mu)."""
    kwargs = dict(drag=False, target_radius_km=8000.0)
    base = raise_orbit(lt.OrbitRaise.from_km_deg(1e-4, 3000.0, 600.0, **kwargs)).to_record()
    heavier = lt.OrbitRaise.from_km_deg(1e-4, 3000.0, 600.0, mu=1.05 * MU_EARTH, **kwargs)
    heavy = raise_orbit(heavier).to_record()
    assert base["status"] == heavy["status"] == "converged"
    assert heavy["delta_v_km_s"] / base["delta_v_km_s"] == pytest.approx(math.sqrt(1.05), rel=1e-3)
    est = heavier.estimates("semi_major_axis")
    assert est.delta_v / 1e3 == pytest.approx(heavy["delta_v_km_s"], rel=2e-3)


def test_plant_massive_flies_the_paper_designed_relay_law(capsys):
    """--plant massive: the relay program designed on eq. (1) flown on the massive, dragged tether; both
    results are in the record, the change is reported (a fraction of a degree at 400 km), and a law the
    plant cannot fly (a ramp) is refused; the two-stage law, its brake hold included, flies."""
    code, out, _ = _case(capsys, "deorbit", "--altitude-km", "400", "--length-m", "31200", "--plant",
                         "massive")
    assert code == 0 and out["plant_status"] == "converged", out.get("plant_reason")
    change = out["plant_entry_angle_deg"] - out["entry_angle_deg"]
    assert out["plant_d_entry_angle_deg"] == pytest.approx(change)
    assert 1e-3 < abs(out["plant_d_entry_angle_deg"]) < 1.0
    code, _, err = _case(capsys, "deorbit", "--altitude-km", "400", "--length-m", "31200", "--law", "ramp",
                         "--plant", "massive")
    assert code == 2 and "flies the relay and the two-stage law" in err and "'ramp'" in err
    code, out, _ = _case(capsys, "deorbit", "--mission", "yes2", "--plant", "massive")
    assert code == 0 and out["plant_status"] == "converged", out.get("plant_reason")
    assert out["plant_hold_end_s"] - out["plant_hold_start_s"] == pytest.approx(180.0, abs=1.0)


def test_readme_mission_example_runs_and_prints_what_it_says(capsys):
    """The README's mission block runs as printed, and its comment's numbers are the ones printed."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    section = readme.split("### Missions and tension laws", 1)[1].split("\n### ", 1)[0]
    [block] = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    exec(compile(block, "README.md: missions", "exec"), {})
    t2, dispersion, loop = (float(v) for v in capsys.readouterr().out.split())
    said = re.search(r"# ([\d.]+) N, ([\d.]+) deg, ([\d.]+) deg", block)
    assert (f"{t2:.3f}", f"{dispersion:.4f}", f"{loop:.4f}") == said.groups()


def test_case_dispersion_runs_the_missions_monte_carlo(capsys):
    """case dispersion --mission yes2: the two-stage law's own Monte Carlo (its errors, seed, corridor),
    the chain's zero-error nominal equal to the BVP's, statistics on the n samples asked for."""
    code, out, _ = _case(capsys, "dispersion", "--mission", "yes2", "--samples", "200")
    assert code == 0 and out["status"] == "converged" and out["law"] == "two_stage"
    assert out["samples"] == 200 and out["reached"] + out["no_entry"] == 200
    assert out["nominal_entry_angle_deg"] == pytest.approx(-1.2847225, abs=1e-6)  # case deorbit, yes2
    assert 0.005 < out["entry_angle_std_deg"] < 0.05 and 0 <= out["corridor_fraction"] <= 1
    assert out["corridor_deg"] == [-1.8, -1.3] and out["seed"] == 20091


def test_case_closed_loop_runs_the_missions_monte_carlo_under_another_law(capsys):
    """case closed-loop --mission: the mission's orbit, length, errors and seed; --law replaces its law
    (here the relay from 3.4 km at rest: YES2's second stage); --samples N prints n with the interval."""
    code, out, _ = _case(capsys, "closed-loop", "--mission", "yes2", "--law", "relay", "--set", "r0_m=3400",
                         "--set", "Vr0_m_s=0", "--controller", "tracking", "--samples", "30")
    assert code == 0 and out["samples"] == 30 and out["length_m"] == 30000.0 and out["seed"] == 20091
    low, sigma, high = (out[f"entry_angle_std{k}_deg"] for k in ("_ci_low", "", "_ci_high"))
    assert low <= sigma <= high
    assert out["inputs"]["mission"]["law"] == {"name": "relay"}


def test_entry_hypotheses_reads_a_users_mission_in_every_frame():
    """``run entry_hypotheses --mission yes2``: no printed angles to fit, so each reading at the mission's
    own geometry; the inertial reading is the BVP's own entry angle, and the geodetic angle on WGS-84 is
    steeper (the ellipsoid's normal tilts the horizon at 62.9 deg inclination)."""
    from ocp.problems.relay import solve_relay
    from studies.entry_hypotheses import _mission_case

    m = missions.load("yes2")
    rec = _mission_case({}, {"mission": m.to_dict()})
    assert rec["status"] == "converged", rec.get("reason")
    by = {r["reading"]: r for r in rec["readings"]}
    own = solve_relay(m.problem(), m.length_m, law=m.law).entry
    assert by["inertial"]["entry_angle_deg"] == pytest.approx(own.flight_path_angle_deg, abs=1e-9)
    assert by["inertial"]["entry_speed_m_s"] == pytest.approx(own.speed, abs=1e-6)
    assert by["wgs84_geodetic"]["entry_angle_deg"] < by["inertial"]["entry_angle_deg"] - 0.05
