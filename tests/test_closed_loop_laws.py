"""The closed loop flies the law object (ocp.problems.closed_loop_nominal): 400 km, L = 31200 m.

References: each law's own BVP solution (ocp.problems.relay).  At zero error the open loop through an ideal
brake flies it to the grid's RK4 (measured 6e-9 deg for the two-stage law; 1e-7 allowed), or, for a law
whose tension depends on the length (the ramp), flown as its program in time (closed_loop_nominal's named
realisation), to that realisation's 1e-5 deg (measured 9.9e-6; 2e-5 allowed); the tracking law through the
lagged brake to the issue's 1e-4 deg.  The compiled closed loop against the unrolled chain
(closed_loop_chain.simulate, independent code) to rounding.  The hold's physics: the held line's length
does not move.
"""

import numpy as np
import pytest

from ocp.problems import closed_loop_chain as cl
from ocp.problems import closed_loop_compiled as cc
from ocp.problems import closed_loop_nominal as cln
from ocp.problems.controllers import Actuator, Sensors
from ocp.problems.law_tabulated import Tabulated
from ocp.problems.laws import Ramp, TwoStage
from ocp.problems.monte_carlo import N_PERTURBATION, Dispersions, sample
from ocp.problems.relay import solve_relay
from studies.runner.cli import main

STEPS = 216  # the closed_loop study's grid, so the compiled functions are shared with its case command


@pytest.fixture(scope="module", params=[Ramp(2000.0), TwoStage(3400.0, 300.0)], ids=lambda law: law.name)
def law_nom(request, problem_400):
    sol = solve_relay(problem_400, 31200.0, law=request.param)
    assert sol.converged, sol.reason
    return cln.nominal(problem_400, sol, 10.0, steps=STEPS)


def _zero(nom):
    return np.zeros((1, N_PERTURBATION)), np.zeros((1, cln.sensor_width(nom)))


def test_zero_error_flies_the_law_own_solution(law_nom):
    nominal = law_nom.solution.entry.flight_path_angle_deg
    d, s = _zero(law_nom)
    ideal_tol = 2e-5 if law_nom.solution.law.name == "ramp" else 1e-7
    for name, actuator, tol in (("open_loop", Actuator.ideal(), ideal_tol), ("tracking", Actuator(), 1e-4)):
        row = cc.run(law_nom, name, actuator, d, s)[0]
        assert abs(row["entry_angle_deg"] - nominal) < tol, name
        assert row["lock_rate"] == 0.0 and row["violations"] == 0, name


def test_compiled_equals_the_unrolled_chain(law_nom):
    d = sample(5, 20091, 3, Dispersions())
    s = cln.sensor_noise(5, 20091, 3, Sensors(), law_nom)
    for name in ("open_loop", "tracking"):
        compiled = cc.evaluate(law_nom, name, Actuator(), d, s)
        unrolled = cl.evaluate(law_nom, cl.controller(name, law_nom), Actuator(), d, s)
        for key in ("entry_angle_deg", "lock_time", "max_tension", "lock_rate", "rate_bias_estimate",
                    "rate_bias_sigma"):
            np.testing.assert_allclose(compiled[key], unrolled[key], rtol=0, atol=1e-9,
                                       err_msg=f"{name} {key}")


@pytest.fixture(scope="module")
def two_stage_nom(problem_400):
    return cln.nominal(problem_400, solve_relay(problem_400, 31200.0, law=TwoStage(3400.0, 300.0)), 10.0,
                       steps=STEPS)


def test_the_hold_holds_the_line(two_stage_nom, problem_400):
    """The two-stage law's hold: the length stays where the counter stopped the first stage, the set point
    stays, and the held line's tension is the locked swing's radial balance on the circular orbit,
    M2 T = r ((w + theta')^2 + w^2 (3 cos^2 theta - 1)) (r'' = 0 in the radial equation)."""
    nom = two_stage_nom
    assert [p.hold for p in nom.plan] == [False, True, False, False]
    d = sample(3, 20091, 3, Dispersions())
    s = cln.sensor_noise(3, 20091, 3, Sensors(), nom)
    out = cc.evaluate(nom, "open_loop", Actuator(), d, s)
    K = nom.steps
    held = out["r"][K:2 * K + 1]  # the length at the switch, then at each hold step's end
    assert np.all(held == held[0])  # exactly: the locked swing has r' = 0
    assert np.all(np.abs(held[0] - 3400.0) < 400.0)  # the counter, with its errors, reads 3400 m there
    assert np.all(out["T"][K:2 * K] == out["T"][K - 1])
    w, m2 = problem_400.mean_motion, problem_400.scenario.inverse_reduced_mass
    theta, v_theta, r = nom.x[1, :, 0], nom.x[1, :, 1], nom.x[1, :, 2]
    balance = r * ((w + v_theta) ** 2 + w**2 * (3 * np.cos(theta) ** 2 - 1)) / m2
    np.testing.assert_allclose(nom.program[1], balance, rtol=1e-12)


def test_nmpc_and_the_tabulated_law_are_refused_with_the_reason(two_stage_nom):
    for name in ("nmpc", "nmpc_rti"):
        with pytest.raises(ValueError, match="plans the relay law's two stages only"):
            cl.controller(name, two_stage_nom)
    with pytest.raises(ValueError, match="bring the reel to rest at the lock"):
        cln.check_law(Tabulated("t", (0.0, 100.0), (0.1, 0.2)))


def test_case_closed_loop_flies_the_mission_law(capsys):
    """yes2's two-stage law through `case closed-loop` (its statistics on 30 samples), and the NMPC refused
    on it with exit 2 and one line naming the controller and the law."""
    args = ["case", "closed-loop", "--mission", "yes2", "--controller", "open_loop", "--samples", "30"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert '"samples": 30' in out and '"status": "converged"' in out
    assert main(["case", "closed-loop", "--mission", "yes2", "--controller", "nmpc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nmpc" in err[0] and "two_stage" in err[0]


def test_the_closed_loop_study_runs_a_users_mission(tmp_path):
    """`run closed_loop --mission yes2`: the mission's own case under its law, errors and seed, at 1x and
    3x errors, through every controller that flies the law (the NMPCs plan the relay law only)."""
    import pandas as pd

    assert main(["run", "closed_loop", "--mission", "yes2", "--quick", "--out", str(tmp_path)]) == 0
    table = pd.read_csv(tmp_path / "closed_loop" / "closed_loop.csv")
    assert set(zip(table.group, table.controller)) == {(g, c) for g in ("nominal", "stress")
                                                       for c in ("open_loop", "tracking", "tracking_entry")}
    assert table.status.eq("converged").all() and table.samples.eq(30).all()
    assert table.altitude_km.nunique() == 1 and table.length_m.eq(30000.0).all()
    stress = table.set_index(["group", "controller"]).entry_angle_std_deg
    assert (stress.loc["stress"] > 2 * stress.loc["nominal"]).all()  # 3x the errors: a wider spread
    summary = (tmp_path / "closed_loop" / "README.md").read_text()
    assert "Seed 20091 (the mission's)" in summary and "in mission yes2" in summary
    footprint = pd.read_csv(tmp_path / "closed_loop" / "closed_loop_footprint.csv")
    assert len(footprint) == 6 and footprint.landed.eq(30).all() and footprint.status.eq("converged").all()
    assert (footprint.along_sigma_lo_km <= footprint.along_sigma_km).all()
    assert (footprint.along_sigma_km <= footprint.along_sigma_hi_km).all()
    assert np.allclose(footprint.cross_3sigma_km, 3 * footprint.cross_sigma_km)
    assert footprint.inside_radius_fraction.between(0, 1).all() and footprint.radius_km.eq(50.0).all()
    assert (tmp_path / "closed_loop" / "closed_loop_footprint.png").exists()


def test_a_zero_error_cut_lands_on_the_nominal_landing(two_stage_nom):
    """The closed loop's cut (state, tether parameters, share, time) flown to the ground: at zero error, the
    open loop through an ideal brake lands where the law's own solution does (its entry agrees to 6e-9 deg;
    a 1 s error in the cut time alone would move the landing by about 0.5 km on the turning Earth)."""
    from ocp.problems import landing_chain as ld
    from ocp.problems import landing_design as lg
    from ocp.problems.mission import Descent

    nom, setup = two_stage_nom, Descent().setup(63.0)
    row = cc.run(nom, "open_loop", Actuator.ideal(), *_zero(nom))[0]
    res = ld.land_cut_states(row["x_cut"][None], row["p_cut"][None], [row["s_cut"]], nom.problem.nu0,
                             [row["t_cut"]], setup)
    along, cross = lg.along_cross_km(res.landing_ecef_m, *lg.aim_frame(nom.problem, nom.solution, setup),
                                     setup.earth.equatorial_radius)
    assert res.status[0] == "landed" and abs(along[0]) < 0.05 and abs(cross[0]) < 0.05
