"""Elliptic base orbits and the elastic tether (models/elastic.py; studies/elliptic.py, elastic.py)."""

import casadi as ca
import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from models import elastic, tether
from models.deorbit import DeorbitProblem
from models.elastic import RS, VS
from models.orbits import KeplerOrbit
from models.scenario import Scenario
from models.tether import NU, THETA, V_R, V_THETA, R
from ocp.integrators import rk4
from ocp.problems.relay import base_at_lock_and_cut, design_length, options_for, solve_relay
from studies.elliptic import anomaly_path, dip_explanation, perigee_limit_km

ELASTIC_OPTIONS = options_for(elastic.elastic())

MU = Scenario().mu_earth_m3_s2
L400 = 31200.0  # Table 1's length at 400 km


@pytest.fixture(scope="module")
def scenario():
    return Scenario()


# --- e = 0 reproduces the circular orbit ------------------------------------------------


def test_equal_perigee_and_apogee_is_the_circular_case(scenario, relay_400):
    # e = 0 exactly: the start anomaly must not matter; agreement to the Newton tolerance
    problem = DeorbitProblem.elliptic(scenario, 400.0, 400.0, true_anomaly_deg=77.0)
    assert problem.orbit.eccentricity == 0.0
    sol = solve_relay(problem, L400)
    assert sol.converged, sol.reason
    assert np.degrees(sol.theta_K - relay_400.theta_K) == pytest.approx(0.0, abs=1e-8)
    assert sol.entry.flight_path_angle_deg == pytest.approx(relay_400.entry.flight_path_angle_deg, abs=1e-8)
    assert sol.T2_N == pytest.approx(relay_400.T2_N, rel=1e-9)


def test_small_eccentricity_tends_to_circular_linearly(scenario, relay_400):
    """Same semi-major axis, perigee/apogee 400 -/+ d km: the entry angle moves by O(e)."""
    diffs = []
    for d_km in (0.4, 0.2, 0.1):
        p = DeorbitProblem.elliptic(scenario, 400.0 - d_km, 400.0 + d_km, true_anomaly_deg=90.0)
        sol = solve_relay(p, L400)
        assert sol.converged, sol.reason
        diffs.append(sol.entry.flight_path_angle_deg - relay_400.entry.flight_path_angle_deg)
    # halving e halves the change (first order in e); 10 % allows the O(e^2) part
    assert diffs[0] / diffs[1] == pytest.approx(2.0, rel=0.1)
    assert diffs[1] / diffs[2] == pytest.approx(2.0, rel=0.1)
    assert abs(diffs[2]) > 0  # the eccentricity does act


# --- Kepler rates against Kepler's equation ------------------------------------------------


def _kepler_true_anomaly(t, e, a, nu0):
    """True anomaly at time t from Kepler's equation (independent of the model's rate equations)."""
    n = np.sqrt(MU / a**3)
    e_anom0 = 2 * np.arctan(np.sqrt((1 - e) / (1 + e)) * np.tan(nu0 / 2))
    m = e_anom0 - e * np.sin(e_anom0) + n * t
    k, m_red = divmod(m + np.pi, 2 * np.pi)
    e_anom = brentq(lambda x: x - e * np.sin(x) - (m_red - np.pi), -np.pi - 1, np.pi + 1, xtol=1e-15)
    return 2 * np.arctan(np.sqrt((1 + e) / (1 - e)) * np.tan(e_anom / 2)) + 2 * np.pi * k, e_anom


def test_rate_equations_follow_keplers_equation():
    e, a = 0.3, 9.5e6
    orbit = KeplerOrbit(a * (1 - e), a * (1 + e), MU)
    p = np.array([MU, e, orbit.focal_parameter, 0.07])
    nu0 = np.radians(40.0)
    step = rk4(tether.locked_dynamics(), 4000)
    x0 = np.array([0.0, 0.0, 1.0, 0.0, nu0])
    _, traj = step(x0, 0.0, p, orbit.period)
    times = np.linspace(0, orbit.period, 4001)
    for i in (500, 1700, 2900, 4000):
        nu_ref, e_anom = _kepler_true_anomaly(times[i], e, a, nu0)
        # RK4 with 4000 steps on an e = 0.3 orbit: error ~1e-10 rad; 1e-8 leaves margin
        assert float(traj[NU, i]) == pytest.approx(nu_ref, abs=1e-8)
        # base state (tether length 0): vis-viva radius and speed, flight-path angle
        radius, speed, gamma = (float(v) for v in tether.capsule_inertial_state(
            [0.0, 0.0, 0.0, 0.0, nu_ref], p, 1.0))
        r_ref = a * (1 - e * np.cos(e_anom))
        assert radius == pytest.approx(r_ref, rel=1e-12)
        assert speed == pytest.approx(np.sqrt(MU * (2 / r_ref - 1 / a)), rel=1e-12)
        assert gamma == pytest.approx(np.arctan2(e * np.sin(nu_ref), 1 + e * np.cos(nu_ref)), abs=1e-12)
    # omega' = -2 omega^2 e sin(nu) / k against a central difference of omega(nu(t)) from Kepler
    nu_s = ca.SX.sym("nu")
    w = ca.Function("w", [nu_s], [tether.rates(ca.vertcat(0, 0, 0, 0, nu_s), p)[0]])
    wdot = ca.Function("wdot", [nu_s], [tether.rates(ca.vertcat(0, 0, 0, 0, nu_s), p)[1]])
    for t in (300.0, 2000.0, 5000.0):
        h = 0.5
        fd = (float(w(_kepler_true_anomaly(t + h, e, a, nu0)[0]))
              - float(w(_kepler_true_anomaly(t - h, e, a, nu0)[0]))) / (2 * h)
        assert float(wdot(_kepler_true_anomaly(t, e, a, nu0)[0])) == pytest.approx(fd, rel=1e-6)


# --- elastic tether: energy balance, slack, stiff limit --------------------------------------


def _elastic_rhs(fn, u, p):
    energy = elastic.energy_balance()

    def rhs(_, y):
        x = y[:7]
        xdot = np.asarray(fn(x, u, p)).ravel()
        _, d, pw = (float(v) for v in energy(x, p))
        return np.append(xdot, [-float(d) + float(pw), float(d)])
    return rhs


def _params(zeta, stiffness=2e4):
    s = Scenario(tether_axial_stiffness_N=stiffness, tether_damping_ratio=zeta)
    return s, DeorbitProblem.circular(s, 400.0, tether="elastic").params


@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_energy_balance_on_the_locked_swing(zeta):
    """E(t) - E(0) = -integral(D) with V_r = 0; zeta = 0 conserves E through slack episodes."""
    _, p = _params(zeta)
    # swing state at 30 km stretched 3.5 m: oscillation of about 3 m about ~0.7 m, so it goes slack
    x0 = np.array([np.radians(-50.0), 0.0, 30000.0, 0.0, 0.0, 30003.5, 0.0])
    sol = solve_ivp(_elastic_rhs(elastic.locked_dynamics(), 0.0, p), (0, 300.0), np.append(x0, [0, 0]),
                    method="DOP853", rtol=1e-11, atol=1e-9, max_step=0.5)
    e_fn = elastic.energy_balance()
    energy = np.array([float(e_fn(sol.y[:7, i], p)[0]) for i in range(sol.y.shape[1])])
    stretch = sol.y[RS] - sol.y[R]
    assert stretch.min() < 0 < stretch.max()  # the test does cross slack
    drift = energy - energy[0] - sol.y[7]
    # scale: the strain energy sigma^2 d^2 / 2 ~ 0.3 m^2/s^2; the balance holds to 1e-6 of it
    oscillation = 0.5 * elastic.frequency(30000.0, Scenario()) ** 2 * 3.5**2
    assert np.max(np.abs(drift)) < 1e-6 * oscillation
    dissipated = sol.y[8, -1]
    if zeta == 0:
        assert abs(dissipated) < 1e-12 * oscillation  # round-off of (M2 F - sigma^2 delta) only
    else:  # 300 s are 3 damping times 1/(zeta sigma): the energy about equilibrium (~60 %) is gone
        assert dissipated > 0.4 * oscillation


def test_energy_balance_during_deployment():
    """With the tether paying out under T the deployer's power P enters: E - E0 = integral(P - D)."""
    _, p = _params(0.05)
    x0 = np.array([0.0, 0.0, 5000.0, 5.0, 0.0, 5000.3, 5.2])
    sol = solve_ivp(_elastic_rhs(elastic.deployment_dynamics(), 0.5, p), (0, 200.0), np.append(x0, [0, 0]),
                    method="DOP853", rtol=1e-11, atol=1e-9, max_step=0.5)
    e_fn = elastic.energy_balance()
    drift = float(e_fn(sol.y[:7, -1], p)[0]) - float(e_fn(x0, p)[0]) - sol.y[7, -1]
    assert abs(sol.y[7, -1]) > 1.0  # the deployer's work is not negligible here (m^2/s^2)
    assert abs(drift) < 1e-7 * abs(sol.y[7, -1])


def test_tension_is_never_negative_and_zero_when_slack():
    _, p = _params(0.5)
    f = elastic.tension()
    assert float(f([0, 0, 1e4, 0, 0, 1e4 - 0.1, 3.0], p)) == 0.0  # slack, even when stretching fast
    assert float(f([0, 0, 1e4, 0, 0, 1e4 + 0.01, -5.0], p)) == 0.0  # damping cannot push
    taut = float(f([0, 0, 1e4, 0, 0, 1e4 + 1.0, 0.0], p))
    assert taut == pytest.approx(2e4 * 1.0 / 1e4, rel=1e-12)  # E S delta / r


def _simulate(problem, relay, model):
    """Apply the rigid relay program (T1, t1; T2, t2; locked ts) to ``model`` with Radau."""
    s = problem.scenario
    x = problem.x0
    deploy, locked = model
    phases = [(deploy, s.T1_N, relay.phase1_time_s), (deploy, relay.T2_N, relay.phase2_time_s),
              (locked, 0.0, relay.swing_time_s)]
    ends = []
    for fn, u, duration in phases:
        jac = fn.factory("dxdot_dx", ["x", "u", "p"], ["jac:xdot:x"])
        sol = solve_ivp(lambda _, y: np.asarray(fn(y, u, problem.params)).ravel(), (0, duration), x,
                        method="Radau", rtol=1e-10, atol=1e-8,
                        jac=lambda _, y: np.asarray(jac(y, u, problem.params)))
        x = sol.y[:, -1]
        ends.append(x)
    return ends


def test_stiff_limit_is_the_rigid_tether(relay_400, problem_400):
    """Same relay program, E S x10 each time: the state at the lock and the cut converges to the rigid one."""
    rigid = _simulate(problem_400, relay_400, (tether.deployment_dynamics(), tether.locked_dynamics()))
    errors = []
    for stiffness in (2e5, 2e6, 2e7):
        scen = problem_400.scenario.replace(tether_axial_stiffness_N=stiffness)
        ep = DeorbitProblem(scen, problem_400.orbit, elastic.elastic())
        ends = _simulate(ep, relay_400, (elastic.deployment_dynamics(), elastic.locked_dynamics()))
        err_lock = abs(ends[1][THETA] - rigid[1][THETA])
        err_cut = max(abs(ends[2][THETA] - rigid[2][THETA]), abs(ends[2][V_THETA] - rigid[2][V_THETA]) * 1e3)
        stretch = ends[2][RS] - ends[2][R]
        errors.append((err_lock, err_cut, stretch))
    for (l1, c1, s1), (l2, c2, s2) in zip(errors, errors[1:]):
        # static stretch F L / E S and the swing's change both scale as 1 / E S (x10 per step, +-50 %)
        assert s1 / s2 == pytest.approx(10.0, rel=0.5)
        assert 5.0 < l1 / l2 < 20.0
        assert c2 < c1
    assert np.degrees(errors[-1][0]) < 1e-5


def test_elastic_relay_bvp_default_tether(problem_400, relay_400):
    """The elastic model through the same relay BVP; a Dyneema tether changes the result by little."""
    ep = DeorbitProblem(problem_400.scenario, problem_400.orbit, elastic.elastic())
    sol = solve_relay(ep, L400, guess=relay_400, options=ELASTIC_OPTIONS)
    assert sol.converged, sol.reason
    assert sol.solve.residual_norm < 1e-10
    assert sol.trajectory["x"].shape[1] == 7
    # the stretch at the cut is F L / E S with the swing's tension at the vertical (static, damped out)
    x_cut = sol.trajectory["x"][-1]
    force = float(elastic.tension()(x_cut, ep.params))
    assert x_cut[RS] - x_cut[R] == pytest.approx(force * L400 / 2e4, rel=1e-3)
    assert abs(x_cut[VS] - x_cut[V_R]) < 1e-3  # axial oscillation damped by the cut (m/s)
    # effect bounded by the strain F / E S ~ 3e-4: theta_K within 0.01 deg, entry within 1e-3 deg
    assert 0 < abs(np.degrees(sol.theta_K - relay_400.theta_K)) < 0.01
    assert abs(sol.entry.flight_path_angle_deg - relay_400.entry.flight_path_angle_deg) < 1e-3


def test_a_stiff_elastic_line_gets_the_steps_it_needs_and_too_stiff_a_line_is_refused(problem_400, relay_400):
    """E S 1e6 N: the axial mode is 7x faster than at the default, so the relay BVP needs 7x the RK4
    steps (with the default 1200 the solve does not converge: 301 iterations); with them the entry is
    the rigid one (the strain F / E S ~ 1e-5, so within 1e-4 deg).  The default line keeps its steps
    (the elastic study's half-step check stays a half-step check).  1e7 N would need 26 600 steps a
    phase: refused, the key named."""
    assert elastic.steps_for(1200, problem_400) == 1200  # the rigid tether: its own
    default = DeorbitProblem(problem_400.scenario, problem_400.orbit, elastic.elastic())
    assert (elastic.steps_for(1200, default), elastic.steps_for(600, default)) == (1200, 600)
    stiff = problem_400.scenario.replace(tether_axial_stiffness_N=1e6)
    ep = DeorbitProblem(stiff, problem_400.orbit, elastic.elastic())
    assert elastic.steps_for(1200, ep) == pytest.approx(1200 * 7.07 * 0.643 / 0.65, abs=10)
    sol = solve_relay(ep, L400, guess=relay_400, options=ELASTIC_OPTIONS)
    assert sol.converged, sol.reason
    assert abs(sol.entry.flight_path_angle_deg - relay_400.entry.flight_path_angle_deg) < 1e-4
    too_stiff = DeorbitProblem(stiff.replace(tether_axial_stiffness_N=1e7), problem_400.orbit,
                               elastic.elastic())
    with pytest.raises(ValueError, match=r"tether_axial_stiffness_N = 1e\+07 N .* at most 2\.0\d?e\+06 N"):
        solve_relay(too_stiff, L400, guess=relay_400, options=ELASTIC_OPTIONS)
    # design mode from a cold start scales once (its first solve at the guessed length scales too)
    design = design_length(ep, options=ELASTIC_OPTIONS)
    assert design.converged, design.reason
    assert design.entry.flight_path_angle_deg == pytest.approx(-1.5, abs=1e-8)


def test_elastic_design_mode_close_to_the_rigid_design(problem_400):
    """Design mode with the elastic model hits the target; the length moves by little.

    The entry angles of the two models differ by < 1e-3 deg at fixed L (test above), and the
    angle changes by about -0.1 deg per km of L near 31 km, so the designs differ by < 20 m.
    """
    rigid = design_length(problem_400)
    elastic_sol = design_length(DeorbitProblem(problem_400.scenario, problem_400.orbit, elastic.elastic()),
                                guess=rigid, options=ELASTIC_OPTIONS)
    assert elastic_sol.converged, elastic_sol.reason
    assert elastic_sol.entry.flight_path_angle_deg == pytest.approx(-1.5, abs=1e-8)
    assert 0 < abs(elastic_sol.length_m - rigid.length_m) < 20.0


# --- elliptic orbits through the BVP, design mode, and fig. 9's dip --------------------------


def test_design_mode_on_the_elliptic_orbit(scenario):
    problem = DeorbitProblem.elliptic(scenario, 382.0, 400.0, true_anomaly_deg=180.0)
    sol = design_length(problem)
    assert sol.converged, sol.reason
    assert sol.entry.flight_path_angle_deg == pytest.approx(scenario.entry_angle_target_deg, abs=1e-6)
    cut = base_at_lock_and_cut(problem, sol)
    assert 382.0 - 1e-6 < cut["base_altitude_at_cut_km"] < 400.0 + 1e-6
    assert abs(cut["base_flight_path_angle_at_cut_deg"]) <= np.degrees(problem.orbit.eccentricity) + 1e-9


def test_anomaly_sweep_dip_follows_the_base_at_the_cut(scenario):
    rows = anomaly_path(scenario, L400, [float(v) for v in range(0, 361, 30)])
    table = pd.DataFrame(rows)
    assert table.status.eq("converged").all()
    # 0 and 360 deg are the same start: the continued sweep must close on itself
    assert table.entry_angle_deg.iloc[0] == pytest.approx(table.entry_angle_deg.iloc[-1], abs=1e-8)
    d = dip_explanation(table)
    assert 120.0 <= d["dip_nu0_deg"] <= 210.0  # the paper: low angles near 180 deg (here 140-150)
    # the base's state at the cut explains the variation; a cut lower (nearer perigee, where the base
    # is faster than circular) gives a shallower entry, so the dip is where the cut falls near perigee
    assert d["r2"] > 0.99 and d["d_entry_deg_per_km"] < 0
    assert min(d["dip_nu_cut_deg"], 360 - d["dip_nu_cut_deg"]) < 60.0
    assert d["deployment_over_half_period"] < 0.9  # the deployment alone is shorter than half an orbit
    dip = table.loc[table.entry_angle_deg.idxmax()]
    assert d["deployment_and_swing_over_half_period"] == pytest.approx(
        (dip.deployment_time_s + dip.swing_time_s) / dip.half_period_s, rel=1e-12)


@pytest.mark.parametrize("e", [0.13, 0.30])
def test_perigee_limit_is_where_the_problem_starts_accepting(scenario, e):
    """The a-altitude the elliptic_sma summary quotes: perigee a (1 - e) at the interface radius."""
    limit = perigee_limit_km(scenario, e, scenario.interface_radius)

    def orbit(h_km):
        a = scenario.earth_radius + 1e3 * h_km
        return DeorbitProblem.elliptic(scenario, (a * (1 - e) - scenario.earth_radius) / 1e3,
                                       (a * (1 + e) - scenario.earth_radius) / 1e3)

    orbit(limit + 1.0)  # 1 km above: accepted
    with pytest.raises(ValueError, match="interface"):
        orbit(limit - 1.0)


# --- refusals ---------------------------------------------------------------------------


@pytest.mark.parametrize("make, match", [
    (lambda s: DeorbitProblem.elliptic(s, 400.0, 380.0), "apogee_km"),
    (lambda s: DeorbitProblem.elliptic(s, 300.0, np.inf), "apogee_km"),
    (lambda s: DeorbitProblem.elliptic(s, np.nan, 400.0), "perigee_km"),
    (lambda s: DeorbitProblem.circular(s, 400.0, true_anomaly_deg=np.nan), "true_anomaly_deg"),
    (lambda s: DeorbitProblem.circular(s, 400.0, true_anomaly_deg=400.0), "true_anomaly_deg"),
    (lambda s: DeorbitProblem.circular(s, 400.0, tether="spring"), "tether"),
    (lambda s: DeorbitProblem.elliptic(s, 100.0, 800.0), "interface"),
    (lambda s: DeorbitProblem.circular(s, np.inf), "altitude_km"),
])
def test_deorbit_problem_refuses(scenario, make, match):
    with pytest.raises(ValueError, match=match):
        make(scenario)


def test_scenario_refuses_bad_tether_keys():
    with pytest.raises(ValueError, match="tether_axial_stiffness_N"):
        Scenario(tether_axial_stiffness_N=0.0)
    with pytest.raises(ValueError, match="tether_damping_ratio"):
        Scenario(tether_damping_ratio=-0.1)


def test_elliptic_sma_runs_one_reading_of_fig8_e_when_asked():
    """The readings of fig. 8's e are selectable; an unknown reading is refused, naming the valid ones."""
    from studies.elliptic import elliptic_sma
    from studies.runner.engine import CaseEngine
    from studies.runner.registry import StudyContext

    ctx = StudyContext(Scenario(), True, CaseEngine(None, quiet=True), "elliptic_sma")
    with pytest.raises(ValueError, match="percent"):
        elliptic_sma(ctx, readings=("per mille",))
    out = elliptic_sma(ctx, readings=("percent",))
    table = out.tables["elliptic_sma"]
    assert set(table.e_reading) == {"percent"} and set(table.eccentricity) == {0.0013}
    assert "percent" in out.verdict and len(out.key_numbers) == 1
