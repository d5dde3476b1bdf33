"""Closed-loop deployment (ocp.problems.closed_loop, ocp.problems.controllers): 400 km, L = 31200 m.

Reference answers: the open-loop chain of ocp.problems.dispersion (the same samples must
give the same entry angles: both are the same RK4 arithmetic, so to rounding), the
nominal relay solution (zero error must give its entry angle: only the grid's RK4
differs, 2e-8 deg; through the lagged brake the issue's 1e-4 deg), and the free OCP posed
directly (the NMPC's first solve).
"""

import dataclasses

import numpy as np
import pytest

from models.deorbit import DeorbitProblem
from models.elastic import frequency
from models.tether import THETA, V_R, V_THETA, R
from ocp.problems import closed_loop as cl
from ocp.problems import controllers as co
from ocp.problems.controllers import Actuator, Sensors, entry_sensitivity, nmpc_problem
from ocp.problems.dispersion import N_PERTURBATION, SOURCES, Dispersions, evaluate, sample
from ocp.problems.relay import options_for, solve_relay
from ocp.problems.release import swing_to_vertical
from ocp.problems.tether_ocp import relay_guess, tether_data
from ocp.shooting import multiple_shooting
from studies.__main__ import main

SEED = 20091


@pytest.fixture(scope="module")
def nom(problem_400, relay_400):
    return cl.nominal(problem_400, relay_400, 10.0)


def _zero(nom, n=1):
    width = cl.sensor_noise(1, 0, 0, Sensors(), nom.steps).shape[1]
    return np.zeros((n, N_PERTURBATION)), np.zeros((n, width))


def test_open_loop_equals_the_dispersion_chain(nom):
    d = sample(40, SEED, 3, Dispersions())
    s = cl.sensor_noise(40, SEED, 3, Sensors(), nom.steps)
    out = cl.evaluate(nom, cl.controller("open_loop", nom), Actuator.ideal(), d, s)
    gamma, _ = evaluate(nom.problem.model, d, nom.c, nom.steps)
    assert np.isfinite(gamma).all() and np.std(gamma) > 0.01  # the samples do disperse
    np.testing.assert_allclose(out["entry_angle_deg"], gamma, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name, actuator, tol_deg", [
    ("open_loop", Actuator.ideal(), 1e-6), ("tracking", Actuator.ideal(), 1e-6),
    # the target: the lagged, rate-limited brake rounds the T1 -> T2 step (2.6e-4 deg with a
    # terminal weight on the states alone); the lead and the entry-angle terminal cost remove it, but the
    # reel then comes to rest (passive brake) just before the clock's lock: 2.0e-5 deg
    ("tracking", Actuator(), 5e-5)])
def test_zero_error_reproduces_the_nominal_entry_angle(nom, relay_400, name, actuator, tol_deg):
    d, s = _zero(nom)
    out = cl.evaluate(nom, cl.controller(name, nom), actuator, d, s)
    assert abs(out["entry_angle_deg"][0] - relay_400.entry.flight_path_angle_deg) < tol_deg
    assert out["bias_estimate"][0] == 0.0  # no innovation without errors


def test_nmpc_with_zero_error_reproduces_the_nominal_entry_angle(nom, relay_400):
    """The issue's 1e-4 deg through the lagged brake; every solve converged."""
    d, s = _zero(nom)
    row = cl.run(nom, "nmpc", Actuator(), d, s)[0]
    assert all(q["success"] for q in row["solves"])
    assert abs(row["entry_angle_deg"] - relay_400.entry.flight_path_angle_deg) < 1e-4
    assert row["violations"] == 0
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


def test_a_tension_bias_step_is_recovered_by_feedback(nom, relay_400):
    """+10 % on the T2 stage: a step of the brake's tension at the switch.  Open loop it moves the entry
    angle by 0.048 deg; the filter must recover the step and the tracking law bring the angle back to
    within a hundredth of that."""
    d, s = _zero(nom)
    d[0, SOURCES["T2_bias"][0]] = 0.10
    nominal = relay_400.entry.flight_path_angle_deg
    out = {name: cl.evaluate(nom, cl.controller(name, nom), Actuator(), d, s)
           for name in ("open_loop", "tracking")}
    miss = {name: o["entry_angle_deg"][0] - nominal for name, o in out.items()}
    assert abs(miss["open_loop"]) > 0.04
    assert abs(miss["tracking"]) < 0.01 * abs(miss["open_loop"])
    assert out["tracking"]["bias_estimate"][0] == pytest.approx(0.10, abs=2e-3)


def test_no_set_point_leaves_its_bounds_even_when_saturated(nom):
    d = sample(30, SEED, 3, Dispersions(*(3 * v for v in dataclasses.astuple(Dispersions()))))
    s = 3 * cl.sensor_noise(30, SEED, 3, Sensors(), nom.steps)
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


def test_the_passive_brake_stops_the_reel_where_scipy_finds_v_r_zero(nom, relay_400, problem_400):
    """The T2 stage against an independent integration (scipy's DOP853 at rtol 1e-10 of the same rigid
    equations, with an event at V_r = 0): -10 % on its tension leaves the capsule paying out at the clock's
    lock (a snatch at the scipy rate); +10 % stops the reel before the clock, where V_r reaches zero, and
    the lock holds it there (the rigid equations alone would reel the tether back in, which a brake
    cannot); with zero error the reel comes to rest at the clock."""
    from scipy.integrate import solve_ivp

    f, prm, sc = problem_400.model.deployment, problem_400.params, problem_400.scenario
    t1, t2 = relay_400.phase1_time_s, relay_400.phase2_time_s

    def rhs(tension):
        return lambda t, x: np.asarray(f(x, tension, prm)).ravel()

    x_switch = solve_ivp(rhs(sc.T1_N), (0, t1), np.asarray(problem_400.x0, dtype=float).ravel(),
                         method="DOP853", rtol=1e-10, atol=1e-9).y[:, -1]
    d, s = _zero(nom, 3)
    d[:, SOURCES["T2_bias"][0]] = [-0.10, 0.0, 0.10]
    out = cl.evaluate(nom, cl.controller("open_loop", nom), Actuator.ideal(), d, s)
    stops = lambda t, x: x[V_R]  # noqa: E731
    stops.terminal, stops.direction = True, -1
    ref = [solve_ivp(rhs((1 + b) * relay_400.T2_N), (0, t2), x_switch, method="DOP853", rtol=1e-10,
                     atol=1e-9, events=stops) for b in (-0.10, 0.0, 0.10)]
    assert ref[0].y[V_R, -1] > 1.0 and out["lock_rate"][0] == pytest.approx(ref[0].y[V_R, -1], abs=2e-3)
    assert out["r"][-1, 0] == pytest.approx(ref[0].y[R, -1], abs=0.1)
    assert abs(out["lock_rate"][1]) < 1e-3 and out["r"][-1, 1] == pytest.approx(31200.0, abs=0.1)
    t_stop = ref[2].t_events[0][0]
    assert t_stop < t2 - 30.0  # the +10 % brake stops the reel half a minute early or more
    assert out["lock_rate"][2] == 0.0 and out["min_rate"][2] >= 0.0
    # the stop sits at the end of its 2 s step: within a h^2 / 2 of the event's length
    assert out["r"][-1, 2] == pytest.approx(ref[2].y_events[0][0][R], abs=0.5)
    d, s = _zero(nom)
    # the NMPC through the lagged brake: its plan locks at rest, the lag and the last plan's 45 s leave 8 cm/s
    for name, actuator, tol in (("tracking", Actuator.ideal(), 1e-3), ("nmpc", Actuator(), 0.1)):
        row = cl.run(nom, name, actuator, d, s)[0]
        assert abs(row["lock_rate"]) < tol and row["min_rate"] > -1e-3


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
    return cl.nominal(problem, sol, 10.0)


def test_elastic_plant_steps_follow_the_h_sigma_rule(elastic_nom):
    """h sigma <= STEP_SIGMA at each phase's shortest length and on the swing; phase 1 (h = 9.8 s at
    sigma = 0.64 rad/s) does need sub-steps."""
    nom, sc = elastic_nom, elastic_nom.problem.scenario
    shortest = (sc.r0_m, nom.solution.r_n_m)
    for phase in (0, 1):
        assert nom.h[phase] / nom.substeps[phase] * frequency(shortest[phase], sc) <= cl.STEP_SIGMA
    assert nom.solution.swing_time_s / nom.swing_steps * frequency(31200.0, sc) <= cl.STEP_SIGMA
    assert nom.substeps[0] > 1 and nom.x.shape[2] == 7 and nom.internal.model.nx == 5


def test_elastic_plant_with_zero_error_reproduces_the_elastic_nominal(elastic_nom, relay_400):
    """The elastic plant's nominal is its own relay solution (2e-4 deg from the rigid one, so the test
    tells them apart): the open loop flies it to rounding; the feedback controllers, whose model is the
    rigid tether, to the issue's 1e-4 deg (measured: tracking 2.5e-5, NMPC 8.4e-5 deg)."""
    nom = elastic_nom
    nominal = nom.solution.entry.flight_path_angle_deg
    assert abs(nominal - relay_400.entry.flight_path_angle_deg) > 1.5e-4
    d, s = _zero(nom)
    for name, actuator, tol_deg in (("open_loop", Actuator.ideal(), 1e-8), ("tracking", Actuator(), 1e-4),
                                    ("nmpc", Actuator(), 1e-4)):
        row = cl.run(nom, name, actuator, d, s)[0]
        assert abs(row["entry_angle_deg"] - nominal) < tol_deg, name
        assert row["violations"] == 0
        assert all(q["success"] for q in row.get("solves", []))


def test_tether_elastic_is_refused_by_a_study_that_takes_the_rigid_tether_only(tmp_path, capsys):
    assert main(["run", "table1", "--tether", "elastic", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tether elastic" in err[0] and "closed_loop" in err[0]
    assert not list(tmp_path.iterdir())
