"""Closed-loop deployment (ocp.problems.closed_loop_chain, ocp.problems.controllers): 400 km, L = 31200 m.

Reference answers: the open-loop chain of ocp.problems.monte_carlo (the same samples must
give the same entry angles: both are the same RK4 arithmetic, so to rounding), the
nominal relay solution (zero error must give its entry angle: only the grid's RK4
differs, 1e-8 deg; through the lagged brake the issue's 1e-4 deg), the filter's own
covariance (its consistency), and the free OCP posed directly (the NMPC's first solve).
"""

import dataclasses

import numpy as np
import pytest

from models.deorbit import DeorbitProblem
from models.elastic import frequency
from models.tether import THETA, V_R, V_THETA, R
from ocp.problems import closed_loop_chain as cl
from ocp.problems import closed_loop_compiled as cc
from ocp.problems import closed_loop_nominal as cln
from ocp.problems import controllers as co
from ocp.problems.controllers import Actuator, Sensors, entry_sensitivity, nmpc_problem
from ocp.problems.monte_carlo import (
    LOCK_RULES,
    N_PERTURBATION,
    SOURCES,
    Dispersions,
    nominal_vector,
    run_chain,
    sample,
)
from ocp.problems.relay import options_for, solve_relay
from ocp.problems.release import swing_to_vertical
from ocp.problems.tether_ocp import relay_guess, tether_data
from ocp.shooting import multiple_shooting
from studies.runner.cli import main

SEED = 20091


@pytest.fixture(scope="module")
def nom(problem_400, relay_400):
    return cln.nominal(problem_400, relay_400, 10.0)


def _zero(nom, n=1):
    width = cln.sensor_noise(1, 0, 0, Sensors(), nom).shape[1]
    return np.zeros((n, N_PERTURBATION)), np.zeros((n, width))


@pytest.mark.parametrize("rule", LOCK_RULES)
def test_open_loop_equals_the_dispersion_chain(nom, rule):
    """Through the ideal brake the closed loop's open loop is the dispersion chain (same samples, swing and
    counter errors included, same RK4 arithmetic): to rounding."""
    d = sample(40, SEED, 3, Dispersions())
    s = cln.sensor_noise(40, SEED, 3, Sensors(), nom)
    out = cl.evaluate(nom, cl.controller("open_loop", nom, actuator=Actuator.ideal()), Actuator.ideal(), d, s,
                      lock_rule=rule)
    c = nominal_vector(nom.problem, nom.solution)  # stage ends at the BVP's 60 steps: its r_n
    chain = run_chain(nom.problem.model, d, c, nom.steps, rule)
    assert np.isfinite(chain["entry_angle_deg"]).all() and np.std(chain["entry_angle_deg"]) > 0.01
    np.testing.assert_allclose(out["entry_angle_deg"], chain["entry_angle_deg"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(out["lock_rate"], chain["lock_rate"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["open_loop", "tracking", "tracking_entry"])
def test_zero_error_reproduces_the_nominal_entry_angle(nom, relay_400, name):
    """The issue's 1e-4 deg, every controller through the same lagged, rate-limited brake (the open loop
    leads its switch by the brake's delay: 3.6e-5 deg measured; the feedback laws 2e-6 and 1.7e-5)."""
    d, s = _zero(nom)
    out = cl.evaluate(nom, cl.controller(name, nom), Actuator(), d, s)
    assert abs(out["entry_angle_deg"][0] - relay_400.entry.flight_path_angle_deg) < 1e-4
    assert out["bias_estimate"][0] == 0.0  # the filter's model is the plant's: no innovation
    assert out["rate_bias_estimate"][0] == 0.0
    assert out["lock_rate"][0] == 0.0 and out["violations"][0] == 0


def test_the_compiled_rti_nmpc_with_zero_error_reproduces_the_nominal_entry_angle(nom, relay_400):
    """The issue's 1e-4 deg for the studies' NMPC (compiled, through the lagged brake), at rest, no failed
    re-plan."""
    d, s = _zero(nom)
    out = cc.evaluate(nom, "nmpc_rti", Actuator(), d, s)
    assert abs(out["entry_angle_deg"][0] - relay_400.entry.flight_path_angle_deg) < 1e-4
    assert out["lock_rate"][0] == 0.0 and out["violations"][0] == 0
    assert out["solves"][0] > 20 and out["failed_solves"][0] == 0


def test_the_open_loop_needs_its_switch_lead_through_the_brake(nom, relay_400):
    """Without the lead the lagged brake's missing impulse moves the entry angle by more than the issue's
    1e-4 deg (the lead is what the zero-error test above checks)."""
    d, s = _zero(nom)
    ctrl = dataclasses.replace(cl.controller("open_loop", nom), lead_m=np.zeros(nom.stages))
    out = cl.evaluate(nom, ctrl, Actuator(), d, s)
    assert abs(out["entry_angle_deg"][0] - relay_400.entry.flight_path_angle_deg) > 1e-4


def test_nmpc_with_zero_error_reproduces_the_nominal_entry_angle(nom, relay_400):
    """The issue's 1e-4 deg through the lagged brake; every solve converged."""
    d, s = _zero(nom)
    row = cc.run(nom, "nmpc", Actuator(), d, s)[0]
    assert all(q["success"] for q in row["solves"])
    assert abs(row["entry_angle_deg"] - relay_400.entry.flight_path_angle_deg) < 1e-4
    assert row["violations"] == 0 and row["lock_rate"] == 0.0
    # re-solves every hold period while the plan holds T1, every period from a lookahead before the switch
    ctrl = cl.controller("nmpc", nom)
    t = np.array([q["t_s"] for q in row["solves"]])
    switch = relay_400.phase1_time_s
    early, late = t[t < switch - ctrl.lookahead_s - ctrl.hold_period_s], t[t > switch]
    assert 20 < len(early) < 0.3 * (switch - ctrl.lookahead_s - ctrl.hold_period_s) / ctrl.period_s
    assert np.all(np.diff(early) >= 0.9 * ctrl.hold_period_s)
    assert np.sum((t > switch - 100.0) & (t <= switch)) >= 9  # every period before the switch
    assert np.all(np.diff(late) <= 1.1 * ctrl.period_s)
    assert late[-1] > switch + relay_400.phase2_time_s - ctrl.min_horizon_s - 2 * ctrl.period_s


def test_the_default_lock_rule_never_stops_a_moving_reel(nom):
    """3x the errors, 30 samples: at rest every controller locks with the reel stopped (at most 0.1 m/s,
    the issue's bound; measured 0); the clock variant stops reels still paying out at metres per second."""
    d = sample(30, SEED, 3, Dispersions().scaled(3))
    s = 3 * cln.sensor_noise(30, SEED, 3, Sensors(), nom)
    for name in ("open_loop", "tracking", "tracking_entry"):
        rest = cc.run(nom, name, Actuator(), d, s)
        assert max(r["lock_rate"] for r in rest) <= 0.1, name
        assert min(r["min_rate"] for r in rest) >= 0.0, name  # nor reeled in, on either stage
    clock = cc.run(nom, "open_loop", Actuator(), d, s, lock_rule="clock")
    assert max(r["lock_rate"] for r in clock) > 1.0


def test_the_filter_is_consistent_without_swing_errors(nom):
    """The issue's test: with theta0 = V_theta0 = 0 (the filter's prior still expects them), the estimate's
    theta and V_theta errors stay within the filter's 3-sigma in at least 99 % of the estimated steps
    (30 samples, every other error at its 1-sigma, tracking law)."""
    d = sample(30, SEED, 3, Dispersions().without_swing())
    s = cln.sensor_noise(30, SEED, 3, Sensors(), nom)
    out = cl.evaluate(nom, cl.controller("tracking", nom), Actuator(), d, s)
    active = out["active"] > 0
    for name in ("theta", "V_theta"):
        inside = np.abs(out[f"{name}_error"]) <= 3 * out[f"{name}_sigma"]
        assert inside[active].mean() >= 0.99, name
    assert np.degrees(np.abs(out["theta_error"][active])).max() < 1.0  # the sensor: 0.5 deg a sample


def test_the_filter_assuming_the_errors_drawn_is_consistent_at_3x(nom):
    """3x the errors, 30 samples, tracking law: the filter assuming the 1-sigma errors has its theta and
    V_theta errors within 3 sigma in only about 70 % of the steps; assuming the errors drawn (error_scale 3:
    its noises, priors and tension noise scaled alike) in at least 99 %.  Scaling every covariance alike
    leaves the Kalman gains, so the estimates and the entry angles are the same (to rounding)."""
    d = sample(30, SEED, 3, Dispersions().scaled(3))
    s = 3 * cln.sensor_noise(30, SEED, 3, Sensors(), nom)
    out = {k: cc.evaluate(nom, "tracking", Actuator(), d, s, error_scale=k) for k in (1.0, 3.0)}
    for k, low, high in ((1.0, 0.5, 0.9), (3.0, 0.99, 1.0)):
        active = out[k]["active"] > 0
        for name in ("theta", "V_theta"):
            inside = np.abs(out[k][f"{name}_error"]) <= 3 * out[k][f"{name}_sigma"]
            assert low <= inside[active].mean() <= high, (k, name)
    np.testing.assert_allclose(out[3.0]["entry_angle_deg"], out[1.0]["entry_angle_deg"], rtol=0, atol=1e-9)


def test_a_tension_bias_step_is_recovered_by_feedback(nom, relay_400):
    """+10 % on the T2 stage: a step of the brake's tension at the switch.  Open loop it moves the entry
    angle by 0.03 deg (at rest); the filter must recover the step and the tracking law bring the angle
    back to within a twentieth of that."""
    d, s = _zero(nom)
    d[0, SOURCES["T2_bias"][0]] = 0.10
    nominal = relay_400.entry.flight_path_angle_deg
    out = {name: cl.evaluate(nom, cl.controller(name, nom), Actuator(), d, s)
           for name in ("open_loop", "tracking")}
    miss = {name: o["entry_angle_deg"][0] - nominal for name, o in out.items()}
    assert abs(miss["open_loop"]) > 0.02
    assert abs(miss["tracking"]) < 0.05 * abs(miss["open_loop"])
    assert out["tracking"]["bias_estimate"][0] == pytest.approx(0.10, abs=5e-3)


def test_no_set_point_leaves_its_bounds_even_when_saturated(nom):
    d = sample(30, SEED, 3, Dispersions().scaled(3))
    s = 3 * cln.sensor_noise(30, SEED, 3, Sensors(), nom)
    out = cl.evaluate(nom, cl.controller("tracking", nom), Actuator(), d, s)
    assert out["saturated"].sum() > 0  # the law did ask for more than the brake can give
    assert out["violations"].sum() == 0
    T1, tmax = nom.problem.scenario.T1_N, nom.tmax_N
    assert out["T"].min() >= T1 and out["T"].max() <= tmax


def test_nmpc_first_solve_equals_the_free_ocp_with_its_objective(nom, problem_400, relay_400):
    """Zero error: the NMPC's first plan is the free OCP with V_r = 0 and r <= L + the reserve at a free
    lock, V_theta free, objective the linearised entry miss about the nominal lock (and, weakly, r - L),
    solved directly; it locks at L, and its lock state gives the nominal's entry angle through the exact
    swing and flight (release.swing_to_vertical)."""
    ctrl = cl.controller("nmpc", nom)
    x_hat = np.append(np.asarray(problem_400.x0, dtype=float), 0.0)  # the state, then the bias estimate
    first = ctrl.command(0, 0, 0.0, x_hat)
    plan = ctrl._plan
    options = ctrl.options
    base = tether_data(problem_400, 31200.0, nom.tmax_N, options)
    lower, upper = base.final_lower.copy(), base.final_upper.copy()
    lower[V_THETA], upper[V_THETA] = -np.inf, np.inf
    lower[R], upper[R] = base.state_lower[R], 31200.0 + co.LENGTH_RESERVE_M
    g = entry_sensitivity(problem_400, nom.x_lock, relay_400.swing_time_s)
    data = dataclasses.replace(base, problem=nmpc_problem(problem_400.model), objective_scale=1e-6,
                               final_lower=lower, final_upper=upper,
                               q=[*g, *nom.x_lock, relay_400.deployment_time_s, problem_400.mean_motion])
    direct = multiple_shooting(data.problem, options.shooting()).solve(data, relay_guess(relay_400))
    assert direct.success and plan.success
    np.testing.assert_allclose(plan.u, direct.u, atol=1e-6 * nom.tmax_N)
    np.testing.assert_allclose(plan.x, direct.x, rtol=1e-6, atol=1e-6)
    assert first == pytest.approx(direct.u[0, 0])
    end = direct.x[-1]
    assert end[R] == pytest.approx(31200.0, abs=2.0) and abs(end[V_R]) < 1e-8  # r = L costs nothing here
    cut = swing_to_vertical(problem_400, end, relay_400.swing_time_s)
    assert cut.converged
    nominal = relay_400.entry.flight_path_angle_deg
    assert cut.cut.entry.flight_path_angle_deg == pytest.approx(nominal, abs=1e-4)


def test_nmpc_objective_is_the_documented_sum(nom, problem_400):
    """phi = miss^2 + TIME_WEIGHT (w dt)^2 + SPIN_WEIGHT (V_theta / w)^2 + LENGTH_WEIGHT (dr / 10 km)^2 at a
    lock 500 m long, 30 s late and spinning, against the sum written out."""
    ctrl = cl.controller("nmpc", nom)
    w, t_nom = problem_400.mean_motion, ctrl.nominal_lock_s
    xf = ctrl.x_lock.copy()
    xf[R] += 500.0
    xf[V_THETA] = 0.1 * w
    phi = float(nmpc_problem(problem_400.model).objective(xf, t_nom + 30.0, [*ctrl.gradient, *ctrl.x_lock,
                                                                             t_nom, w]))
    miss = ctrl.gradient @ (xf - ctrl.x_lock)
    expected = (miss**2 + co.TIME_WEIGHT * (30.0 * w) ** 2 + co.SPIN_WEIGHT * 0.1**2
                + co.LENGTH_WEIGHT * (500.0 / 1e4) ** 2)
    assert phi == pytest.approx(expected, rel=1e-12)
    assert co.LENGTH_WEIGHT * (500.0 / 1e4) ** 2 > 1e-3 * expected  # the length term is not lost in it


def test_the_reel_reserve_keeps_a_late_replan_feasible(nom, problem_400, monkeypatch):
    """A state from which r = L with V_r = 0 cannot be reached under Tmax: the NMPC's estimate at t = 2021.7 s
    of sample 18 (400 km, 1 sigma), whose re-plan was infeasible while r = L was imposed (V_r 26.8 m/s,
    2.66 km short of L, 280 s before the nominal lock).  With the reserve the plan locks beyond L, within
    the reserve, and still hits the nominal entry angle; without it (reserve 0) the same solve fails."""
    ctrl = cl.controller("nmpc", nom)
    x_hat = np.array([-0.927591, -3.53816e-4, 28535.96, 26.77263, 2.287302, -0.0251128])
    plan = ctrl.solve_from(x_hat, 2021.716)
    assert plan.success
    assert 31200.0 < plan.x[-1, R] <= 31200.0 + co.LENGTH_RESERVE_M and abs(plan.x[-1, V_R]) < 1e-8
    assert abs(np.degrees(ctrl.gradient @ (plan.x[-1] - ctrl.x_lock))) < 1e-3
    monkeypatch.setattr(co, "LENGTH_RESERVE_M", 0.0)
    assert not cl.controller("nmpc", nom).solve_from(x_hat, 2021.716).success
    # at r = L a lock with the reel still paying out (a snatch, --lock-rate-max) is reachable again
    snatch = cl.controller("nmpc", nom, lock_rate_max_m_s=30.0).solve_from(x_hat, 2021.716)
    assert snatch.success and snatch.x[-1, R] == pytest.approx(31200.0) and 0.1 < snatch.x[-1, V_R] <= 30.0
    with pytest.raises(ValueError, match="lock_rate_max_m_s"):
        cl.controller("nmpc", nom, lock_rate_max_m_s=-1.0)


def test_entry_sensitivity_matches_finite_differences(nom, problem_400, relay_400):
    """The gradient that the NMPC and the LQR aim with, against central differences of the exact
    swing (root-solved cut) and flight."""
    g = entry_sensitivity(problem_400, nom.x_lock, relay_400.swing_time_s)

    def gamma(x):
        cut = swing_to_vertical(problem_400, x, relay_400.swing_time_s)
        return np.radians(cut.cut.entry.flight_path_angle_deg)

    for i, step, rel in ((THETA, 1e-4, 1e-3), (V_THETA, 1e-5, 1e-2), (R, 1.0, 1e-3)):
        dx = np.zeros(5)
        dx[i] = step
        fd = (gamma(nom.x_lock + dx) - gamma(nom.x_lock - dx)) / (2 * step)
        assert g[i] == pytest.approx(fd, rel=rel), i
    assert abs(g[THETA]) > 0 and g[V_R] == 0  # the lock zeroes V_r


def test_bad_controller_name_is_refused(nom):
    with pytest.raises(ValueError, match="controller must be one of"):
        cl.controller("pid", nom)


@pytest.fixture(scope="module")
def elastic_nom(problem_400, relay_400):
    """The elastic plant's nominal: its own relay solution at L = 31200 m, from the rigid one."""
    problem = DeorbitProblem.circular(problem_400.scenario, 400.0, tether="elastic")
    sol = solve_relay(problem, 31200.0, guess=relay_400, options=options_for(problem.model))
    assert sol.converged
    return cln.nominal(problem, sol, 10.0)


def test_elastic_plant_steps_follow_the_h_sigma_rule(elastic_nom):
    """h sigma <= STEP_SIGMA at each phase's shortest length and on the swing; phase 1 (h = 9.8 s at
    sigma = 0.64 rad/s) does need sub-steps."""
    nom, sc = elastic_nom, elastic_nom.problem.scenario
    shortest = (sc.r0_m, nom.solution.r_n_m)
    for phase in (0, 1):
        assert nom.h[phase] / nom.substeps[phase] * frequency(shortest[phase], sc) <= cln.STEP_SIGMA
    assert nom.solution.swing_time_s / nom.swing_steps * frequency(31200.0, sc) <= cln.STEP_SIGMA
    assert nom.substeps[0] > 1 and nom.x.shape[2] == 7 and nom.internal.model.nx == 5


def test_elastic_plant_with_zero_error_reproduces_the_elastic_nominal(elastic_nom, relay_400):
    """The elastic plant's nominal is its own relay solution (2e-4 deg from the rigid one, so the test
    tells them apart): the open loop flies it to rounding; the feedback controllers, whose model is the
    rigid tether, to the issue's 1e-4 deg (measured: tracking 2.5e-5, NMPC 8.4e-5, RTI 7e-5 deg)."""
    nom = elastic_nom
    nominal = nom.solution.entry.flight_path_angle_deg
    assert abs(nominal - relay_400.entry.flight_path_angle_deg) > 1.5e-4
    d, s = _zero(nom)
    for name, actuator, tol_deg in (("open_loop", Actuator.ideal(), 1e-8), ("tracking", Actuator(), 1e-4),
                                    ("nmpc", Actuator(), 1e-4), ("nmpc_rti", Actuator(), 1e-4)):
        row = cc.run(nom, name, actuator, d, s)[0]
        assert abs(row["entry_angle_deg"] - nominal) < tol_deg, name
        assert row["violations"] == 0
        assert (all(q["success"] for q in row["solves"]) if name == "nmpc"
                else row.get("failed_solves", 0) == 0)


def test_tether_elastic_is_refused_by_a_study_that_takes_the_rigid_tether_only(tmp_path, capsys):
    assert main(["run", "table1", "--tether", "elastic", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tether elastic" in err[0] and "closed_loop" in err[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("name, rule", [("open_loop", "rest"), ("open_loop", "clock"), ("tracking", "rest")])
def test_the_compiled_march_equals_the_unrolled_chain(nom, name, rule):
    """closed_loop_compiled (one step function, mapaccum, C) against closed_loop.simulate unrolled into one
    expression: the same arithmetic in the same order, so to rounding (measured 0.0 on 20 samples)."""
    d = sample(20, SEED, 3, Dispersions().scaled(3))
    s = 3 * cln.sensor_noise(20, SEED, 3, Sensors(), nom)
    new = cc.evaluate(nom, name, Actuator(), d, s, rule)
    ref = cl.evaluate(nom, cl.controller(name, nom), Actuator(), d, s, lock_rule=rule)
    for key in ("entry_angle_deg", "lock_rate", "lock_tension", "lock_time", "max_tension", "T", "r",
                "theta_error"):
        np.testing.assert_allclose(new[key], ref[key], rtol=0, atol=1e-9, err_msg=key)


def test_the_compiled_rti_nmpc_equals_its_python_march(nom):
    """The issue's 1e-6: the RTI NMPC compiled (plan carried through mapaccum, re-plans short-circuited)
    against the same algorithm marched in Python through closed_loop.simulate (the same CasADi functions
    called step by step); no re-plan failed."""
    d = sample(1, SEED, 3, Dispersions())
    s = cln.sensor_noise(1, SEED, 3, Sensors(), nom)
    new = cc.evaluate(nom, "nmpc_rti", Actuator(), d, s)
    ctrl = cl.controller("nmpc_rti", nom)
    ref = cl.march(nom, ctrl, Actuator(), d[0], s[0])
    assert len(ctrl.solves) == new["solves"][0] > 20
    assert all(q["success"] for q in ctrl.solves) and new["failed_solves"][0] == 0
    for key in ("lock_time", "lock_rate", "T", "r"):
        np.testing.assert_allclose(new[key].ravel(), np.ravel(ref[key]), rtol=1e-6, atol=1e-6, err_msg=key)
    assert np.nan_to_num(new["entry_angle_deg"][0]) == pytest.approx(np.nan_to_num(ref["entry_angle_deg"]),
                                                                      abs=1e-6)


def test_a_samples_time_history_is_its_flight_to_the_lock(nom):
    """The history a study writes (cc.history): time increasing, the set point within [T1, Tmax], the
    length at its last step within one step's payout of the lock length, and the filter's columns only
    for a controller that runs the filter."""
    d = sample(3, SEED, 3, Dispersions())
    s = cln.sensor_noise(3, SEED, 3, Sensors(), nom)
    for name in ("open_loop", "tracking"):
        for run in cc.run(nom, name, Actuator(), d, s):
            h = cc.history(run, name != "open_loop")["columns"]
            t, T, r = (np.asarray(h[k]) for k in ("t_s", "T_set_N", "r_m"))
            assert np.all(np.diff(t) > 0) and T.min() >= nom.problem.scenario.T1_N - 1e-12
            assert T.max() <= nom.tmax_N + 1e-9
            assert abs(r[-1] - run["r"][-1]) <= 50.0 * np.max(np.diff(t))  # payout well under 50 m/s
            assert ("theta_error_rad" in h) == (name != "open_loop")


def test_a_sample_not_flown_leaves_the_lock_maxima_over_the_flown_ones():
    """A cell with one sample not flown (no lock: NaN) reports the lock's maxima over the samples flown,
    not NaN, and counts that sample as failing the lock-rate test (39 of 40 pass)."""
    from studies.closed_loop_statistics import statistics

    rng = np.random.default_rng(0)
    rate = rng.uniform(0.0, 0.05, 40)
    rate[7] = np.nan
    chunk = {"entry_angle_deg": -1.5 + 0.01 * rng.standard_normal(40), "lock_rate": rate,
             "lock_peak_tension": np.where(np.isnan(rate), np.nan, 2.0), "lock_length_m": np.full(40, 3.0e4),
             "max_set_point": np.full(40, 1.5), "violations": np.zeros(40), "saturated": np.zeros(40),
             "min_rate": rate, "snatch_tension": np.full(40, 2.0), "tmax_N": 2.5, "breaking_load_N": 400.0,
             "length_m": 3.0e4}
    got = statistics([chunk])
    assert got["lock_rate_max_m_s"] == np.nanmax(rate) and got["lock_peak_tension_max_N"] == 2.0
    assert got["lock_rate_ok_fraction"] == 39 / 40 and got["lock_peak_below_tmax_fraction"] == 39 / 40
