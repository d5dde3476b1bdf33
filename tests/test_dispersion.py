"""The perturbed open-loop chain (ocp.problems.monte_carlo): 400 km, L = 31200 m.

References: the relay solution itself (zero error: the same RK4 arithmetic, so to rounding),
scipy's DOP853 on the same rigid equations with an event at V_r = 0 (where the reel comes to
rest), the counter's own reading (the switch), and the issue's independent check of the
initial swing rate's effect (its own scipy model: -0.011 / +0.025 deg for +-1e-4 rad/s on the
clock lock, quoted to two digits).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from models.tether import V_R, R
from ocp.problems import monte_carlo as D
from ocp.problems.law_tabulated import Tabulated
from ocp.problems.laws import Ramp, TwoStage
from ocp.problems.relay import solve_relay


@pytest.fixture(scope="module")
def c(problem_400, relay_400):
    return D.nominal_vector(problem_400, relay_400)


def _only(**values):
    d = np.zeros((1, D.N_PERTURBATION))
    for name, v in values.items():
        d[0, D.SOURCES[name]] = v
    return d


@pytest.mark.parametrize("rule", D.LOCK_RULES)
def test_zero_error_flies_the_relay_solution(problem_400, relay_400, c, rule):
    out = D.run_chain(problem_400.model, np.zeros((1, D.N_PERTURBATION)), c, 60, rule)
    assert abs(out["entry_angle_deg"][0] - relay_400.entry.flight_path_angle_deg) < 1e-9
    assert out["lock_rate"][0] == 0.0 and out["lock_length"][0] == pytest.approx(31200.0, abs=1e-3)
    assert out["lock_time"][0] == pytest.approx(relay_400.deployment_time_s, abs=1e-6)


@pytest.mark.parametrize("law", [Ramp(2000.0), TwoStage(3400.0, 300.0)])
def test_every_law_flies_its_own_nominal(problem_400, law):
    """The chain takes the nominal program from the law object (ocp.problems.laws): at zero error a ramp
    and the two-stage scheme reproduce their own BVP solutions to 1e-9 deg (issue 22's agreement)."""
    sol = solve_relay(problem_400, 31200.0, law=law)
    assert sol.converged
    c = D.nominal_vector(problem_400, sol)
    out = D.run_chain(problem_400.model, np.zeros((1, D.N_PERTURBATION)), c, 60, law=law)
    assert abs(out["entry_angle_deg"][0] - sol.entry.flight_path_angle_deg) < 1e-9
    assert out["lock_rate"][0] == 0.0
    shifted = D.run_chain(problem_400.model, _only(T2_bias=0.05), c, 60, law=law)
    assert abs(shifted["entry_angle_deg"][0] - sol.entry.flight_path_angle_deg) > 1e-3  # T2 biased


@pytest.mark.parametrize("variable", ["t", "r"])
def test_a_tabulated_law_flies_its_own_nominal_and_locks_at_its_end(problem_400, relay_400, variable):
    """The relay's program sampled into a T(t) or a T(r) table: neither brings the reel to rest (T(r) locks
    it at 5.7 m/s), so under either lock rule the chain locks it at the table's nominal end, as its BVP
    does, and flies that solution to 1e-9 deg; the locked reel keeps no payout rate through the swing."""
    k = relay_400.trajectory["lock_index"]
    points = relay_400.trajectory["t" if variable == "t" else "x"][:k + 1]
    law = Tabulated(variable, tuple(points if variable == "t" else points[:, R]),
                    tuple(relay_400.trajectory["T"][:k + 1]))
    sol = solve_relay(problem_400, 31200.0, law=law)
    assert sol.converged, sol.reason
    assert np.all(sol.trajectory["x"][k + 1:, V_R] == 0.0)  # the swing after the lock
    c = D.nominal_vector(problem_400, sol)
    for rule in D.LOCK_RULES:
        out = D.run_chain(problem_400.model, np.zeros((1, D.N_PERTURBATION)), c, 60, rule, law=law)
        assert abs(out["entry_angle_deg"][0] - sol.entry.flight_path_angle_deg) < 1e-9, rule
        assert out["lock_rate"][0] == pytest.approx(sol.lock_miss["lock_miss_V_r_m_s"], abs=1e-9)
        assert out["lock_time"][0] == pytest.approx(sol.deployment_time_s, abs=1e-6)


def test_the_rest_rule_locks_where_scipy_finds_the_reel_at_rest(problem_400, relay_400, c):
    """+-10 % on T2: the reel comes to rest early or late; the lock is where V_r = 0 (DOP853 event at rtol
    1e-10; the chain's stop sits inside its 6.4 s step by a secant and a Newton step: 7e-5 s measured,
    the secant alone 0.013 s; the 3 mm length difference is the 60-step RK4's), with nothing left to
    snatch.  The clock variant stops the -10 % reel at once, still paying out at scipy's rate."""
    f, prm, sc = problem_400.model.deployment, problem_400.params, problem_400.scenario
    t1, t2 = relay_400.phase1_time_s, relay_400.phase2_time_s

    def rhs(tension):
        return lambda t, x: np.asarray(f(x, tension, prm)).ravel()

    x_switch = solve_ivp(rhs(sc.T1_N), (0, t1), np.asarray(problem_400.x0, dtype=float).ravel(),
                         method="DOP853", rtol=1e-10, atol=1e-9).y[:, -1]
    stops = lambda t, x: x[V_R]  # noqa: E731
    stops.terminal, stops.direction = True, -1
    d = np.vstack([_only(T2_bias=b) for b in (-0.10, 0.10)])
    rest = D.run_chain(problem_400.model, d, c, 60, "rest")
    clock = D.run_chain(problem_400.model, d, c, 60, "clock")
    for i, b in enumerate((-0.10, 0.10)):
        ref = solve_ivp(rhs((1 + b) * relay_400.T2_N), (0, 3 * t2), x_switch, method="DOP853", rtol=1e-10,
                        atol=1e-9, events=stops)
        t_stop, r_stop = ref.t_events[0][0], ref.y_events[0][0][R]
        assert rest["lock_rate"][i] == 0.0
        assert rest["lock_length"][i] == pytest.approx(r_stop, abs=0.01)
        assert rest["lock_time"][i] == pytest.approx(t1 + t_stop, abs=1e-3)
    assert abs(rest["lock_length"][0] - 31200.0) > 500  # the -10 % brake needs the reel's reserve
    late = solve_ivp(rhs(0.9 * relay_400.T2_N), (0, t2), x_switch, method="DOP853", rtol=1e-10, atol=1e-9)
    assert clock["lock_rate"][0] == pytest.approx(late.y[V_R, -1], abs=2e-3) and late.y[V_R, -1] > 1.0
    assert clock["lock_rate"][1] == 0.0  # the +10 % reel stopped before the clock: the lock held it


def test_the_switch_fires_where_the_counter_reads_r_n(problem_400, relay_400):
    """Offset (the r0 error), scale factor and walk together: after the two Newton steps the counter's
    reading r + e(r) equals r_n to a centimetre (the Newton derivative leaves out the walk's slope: 4 mm
    measured), and the true length is off r_n by e."""
    import casadi as ca

    d = _only(r0=40.0, counter_scale=0.003, counter_walk=12.0)[0]
    x0 = D.initial_state(ca.DM(d), problem_400.scenario.r0_m, 0.0, problem_400.nu0)
    counter = D.Counter(ca.DM(d), x0[R])
    x = x0
    step = D.brake_step(problem_400.model, 1)
    for k in range(60):
        x = step(x, problem_400.scenario.T1_N, problem_400.params, relay_400.phase1_time_s / 60)
        if (k + 1) % 15 == 0 and k < 59:
            counter.start_segment(x[R])
    x, _ = D.switch(problem_400.model, x, problem_400.scenario.T1_N, problem_400.params, counter,
                    relay_400.r_n_m)
    r = float(x[R])
    error = float(counter.error(r))
    assert r + error == pytest.approx(relay_400.r_n_m, abs=1e-2)
    expected = -40.0 + 0.003 * (r - float(x0[R]))  # plus the walk: 4 segments of 12 m per sqrt(km) each
    assert abs(error - expected) > 1.0 and abs(error - expected) < 12.0 * 4 * np.sqrt(6.0)


def test_the_passive_brake_holds_a_reel_that_starts_inwards(problem_400):
    """A start at -0.2 m/s: the brake cannot reel in, so the reel starts at rest (the rigid equations alone
    would reel 13 m in before the gravity gradient turns it)."""
    d = _only(Vr0=-0.2)
    x = D.initial_state(d[0], problem_400.scenario.r0_m, 0.0, problem_400.nu0)
    assert float(x[V_R]) == 0.0
    import casadi as ca

    x_in = ca.DM([0.0, 0.0, problem_400.scenario.r0_m, -0.2, problem_400.nu0])
    free = np.asarray(problem_400.model.deployment(x_in, problem_400.scenario.T1_N, problem_400.params))
    step = D.brake_step(problem_400.model, 1)(x_in, 100.0, problem_400.params, 1.0)  # a large T: decelerates
    assert free[V_R] > 0 and float(step[V_R]) == 0.0


def test_the_initial_swing_rate_moves_the_entry_as_the_independent_check(problem_400, relay_400, c):
    g = D.evaluate(problem_400.model, np.vstack([_only(V_theta0=v) for v in (1e-4, -1e-4)]), c, 60,
                   "clock")[0] - relay_400.entry.flight_path_angle_deg
    assert g[0] == pytest.approx(-0.011, abs=2e-3) and g[1] == pytest.approx(0.025, abs=2e-3)


@pytest.mark.parametrize("kwargs, match", [({"T2_bias": -0.01}, "T2_bias"),
                                           ({"theta0_rad": 1.0}, "theta0_rad"),
                                           ({"counter_scale": float("nan")}, "counter_scale")])
def test_bad_sigmas_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        D.Dispersions(**kwargs)


@pytest.mark.parametrize("kwargs, match", [({"corridor_deg": (-1.3, -1.8)}, "corridor"),
                                           ({"samples": 0}, "samples"), ({"seed": -1}, "seed")])
def test_bad_monte_carlo_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        D.MonteCarlo(**kwargs)


def test_bad_lock_rule_is_refused(problem_400):
    with pytest.raises(ValueError, match="lock_rule"):
        D.open_loop_chain(problem_400.model, 60, "whenever")


def test_massive_plant_rows_reproduce_the_plants_own_flights(problem_400, relay_400):
    """--plant massive (ocp.problems.massive_dispersion), 8 beads of 0.19 g/m: the zero row is
    massive_flight.fly of the relay schedule, and a +5 % T2 bias row is fly with T2 * 1.05 (the same
    compiled arithmetic, so to 1e-9 deg)."""
    import dataclasses

    from models.massive import PlantOptions
    from ocp.problems import massive_dispersion as mdp
    from ocp.problems import massive_flight as mf

    options = PlantOptions(n_beads=8, tether_linear_density_kg_m=0.19e-3)
    rows = np.vstack([_only(), _only(T2_bias=0.05)])
    out = mdp.run(problem_400, relay_400, rows, options)
    sched = mf.relay_schedule(relay_400)
    biased = dataclasses.replace(sched, q=sched.q * np.array([1, 1.05, 1]))
    for j, s in enumerate((sched, biased)):
        ref = mf.fly(problem_400, s, options)
        assert out["status"][j] == "converged"
        assert abs(out["entry_angle_deg"][j] - ref.entry.flight_path_angle_deg) < 1e-9


def test_a_sample_the_chain_cannot_fly_marks_its_chunk_not_converged():
    """A start too short for T1 to pay out (the reel stalls before its switch, whose counter Newton step
    then divides by V_r = 0) or at a negative length gives a non-finite state: the chunk says so instead
    of counting those samples as entries that stayed up (issue 22's yes2 file had 59 of 2000)."""
    from dataclasses import astuple

    from models.scenario import Scenario
    from studies.dispersion import _dispersion_case

    disp = D.Dispersions(r0_m=900.0)  # about 1 in 10 samples starts below 330 m, where T1 holds the reel
    case = {"altitude_km": 400.0, "length_m": 31200.0, "sigmas": list(astuple(disp)), "samples": 100,
            "seed": 1, "case_index": 0}
    rec = _dispersion_case(Scenario(r0_m=1500.0).to_dict(), case)
    unflown = ~np.isfinite(rec["lock_length_m"])
    assert rec["status"] == "not_converged" and f"{unflown.sum()} of 100 samples not flown" in rec["reason"]
    starts = 1500.0 + D.sample(100, 1, 0, disp)[:, D.SOURCES["r0"][0]]
    assert unflown.sum() >= 2 and np.all(starts[unflown] < 400.0) and np.all(starts[~unflown] > 400.0)
