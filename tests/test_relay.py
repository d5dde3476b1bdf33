"""The relay-law BVP (ocp/relay.py): residuals, the calibrated default, design mode, methods."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from models import tether
from models.deorbit import DeorbitProblem
from models.ishkov2009 import theta_max_fit_deg
from models.scenario import Scenario
from models.tether import THETA, V_R, V_THETA, R
from ocp.problems import relay
from ocp.problems.relay import RelayOptions, cold_guess, design_length, solve_relay
from ocp.problems.release import release

# Table 1 of Ishkov & Sheynikov 2009, 400 km row: L, r_n (printed to 1 m), T2 (printed to 1e-5 N),
# entry speed (printed to 0.1 m/s).
TABLE1_400 = {"length_m": 31200.0, "r_n_m": 26034.0, "T2_N": 1.50370, "entry_speed_km_s": 7.8731}


def test_calibrated_default_reproduces_its_row(relay_400):
    assert relay_400.converged, relay_400.reason
    assert relay_400.r_n_m == pytest.approx(TABLE1_400["r_n_m"], abs=1.0)  # printed to 1 m
    assert relay_400.T2_N == pytest.approx(TABLE1_400["T2_N"], abs=5e-5)  # default rounded to 5 digits
    # fit (7) is what the default was calibrated on; the scenario's rounding moves it by < 0.01 deg
    assert np.degrees(relay_400.theta_K) == pytest.approx(theta_max_fit_deg(31200.0), abs=0.01)
    # entry speed is not calibrated: interface 120 km and two-body flight give it within 5 m/s
    assert relay_400.entry.speed / 1e3 == pytest.approx(TABLE1_400["entry_speed_km_s"], abs=5e-3)


def test_a_failed_sweep_point_holds_every_column_of_the_relay_summary(relay_400):
    """studies.sweep gives a failed path's points NaN in POINT_COLUMNS: they must be the summary's keys."""
    from studies.sweep import POINT_COLUMNS

    assert set(relay_400.summary()) <= set(POINT_COLUMNS)


def test_residuals_and_stats(relay_400):
    sol = relay_400.solve
    assert sol.success and sol.residual_norm < 1e-10 and sol.iterations >= 1 and sol.wall_time_s > 0
    x_end = relay_400.trajectory["x"]
    k = np.argmin(np.abs(relay_400.trajectory["t"] - relay_400.deployment_time_s))
    assert x_end[k, R] == pytest.approx(31200.0, abs=1e-4)
    assert abs(x_end[k, V_R]) < 1e-8 and abs(x_end[k, V_THETA]) < 1e-12


def test_relay_program_reproduced_by_independent_integrator(relay_400, problem_400):
    """Apply (T1, t1), (T2, t2) in scipy's DOP853: the tether stops at L at the swing's extreme."""
    f = tether.deployment_dynamics()
    p = problem_400.params
    x = problem_400.x0
    for tension, duration in ((problem_400.scenario.T1_N, relay_400.phase1_time_s),
                              (relay_400.T2_N, relay_400.phase2_time_s)):
        x = solve_ivp(lambda t, y: np.asarray(f(y, tension, p)).ravel(), (0, duration), x,
                      method="DOP853", rtol=1e-11, atol=1e-10).y[:, -1]
    # the default RK4 (60 steps a phase) against DOP853: agreement to centimetres and mm/s
    assert x[R] == pytest.approx(31200.0, abs=0.05)
    assert abs(x[V_R]) < 1e-3
    assert abs(x[V_THETA]) < 1e-7
    assert x[THETA] == pytest.approx(relay_400.theta_K, abs=1e-6)


def test_warm_start_reaches_same_answer_faster(relay_400, problem_400):
    warm = solve_relay(problem_400, 31200.0, guess=relay_400)
    assert warm.converged and warm.solve.iterations <= 2
    assert warm.T2_N == pytest.approx(relay_400.T2_N, abs=1e-10)


def test_hopeless_guess_reported_as_failure(problem_400):
    """Both methods fail from a wild guess: the result says so with the solver's status."""
    wild = cold_guess(problem_400, 31200.0) * np.array([3.0, 0.3, 5.0, 0.3])
    sol = solve_relay(problem_400, 31200.0, guess=wild)
    assert not sol.converged and "did not converge" in sol.reason and sol.solve.status
    assert not sol.entry.reaches


def test_design_mode_hits_target(problem_400):
    sol = design_length(problem_400)
    assert sol.converged, sol.reason
    assert sol.entry.flight_path_angle_deg == pytest.approx(-1.5, abs=1e-8)
    # steeper target needs a longer tether (more braking)
    steeper = design_length(problem_400, target_deg=-1.7, guess=sol)
    assert steeper.converged and steeper.length_m > sol.length_m


def test_longer_tether_steeper_entry():
    s = Scenario()
    problem = DeorbitProblem.circular(s, 400.0)
    angles = [solve_relay(problem, length).entry.flight_path_angle_deg for length in (28000.0, 31200.0,
                                                                                      34000.0)]
    assert angles[0] > angles[1] > angles[2]


def test_step_refinement_converges():
    """RK4 is 4th order: halving the step changes T2 by ~1/16 of the previous change."""
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    t2 = [solve_relay(problem, 31200.0, options=RelayOptions(steps_per_phase=n)).T2_N for n in (25, 50, 100)]
    d1, d2 = abs(t2[1] - t2[0]), abs(t2[2] - t2[1])
    assert d2 < d1 / 8


@pytest.mark.parametrize("length", [1000.0, 2e6, float("nan")])
def test_length_outside_domain_refused(problem_400, length):
    with pytest.raises(ValueError, match="length_m"):
        solve_relay(problem_400, length)


def test_altitude_below_interface_refused():
    with pytest.raises(ValueError, match="altitude_km"):
        DeorbitProblem.circular(Scenario(), 100.0)


def test_unphysical_friction_reported_not_hidden():
    """T1 above the gravity-gradient pull at r0: no deployment; the result says so."""
    problem = DeorbitProblem.circular(Scenario().replace(T1_N=2.0), 400.0)
    sol = solve_relay(problem, 31200.0)
    assert not sol.converged and sol.reason


def test_tangent_predicts_the_neighbouring_length(relay_400, problem_400):
    """dz/dL from the Jacobian at 31.2 km matches the secant to 31.3 km to first order (the
    second-order remainder is below 1 % of the step), and a warm start along it needs one step."""
    far = solve_relay(problem_400, 31300.0)
    secant = (far.z - relay_400.z) / 100.0
    assert np.all(np.isfinite(relay_400.dz_dL))
    assert np.max(np.abs(secant - relay_400.dz_dL) / np.abs(secant)) < 1e-2
    warm = solve_relay(problem_400, 31300.0, guess=relay_400)
    plain = solve_relay(problem_400, 31300.0, guess=relay_400.z)
    assert warm.converged and warm.solve.iterations == 1 and plain.solve.iterations >= 2
    assert warm.T2_N == pytest.approx(far.T2_N, abs=1e-10)


def test_reported_residual_is_the_residual_at_the_answer(relay_400, problem_400):
    """The norm in the result is G at the returned z, re-evaluated here by the VM's unrolled SX."""
    vm = relay._residual(RelayOptions().steps_per_phase, False, problem_400.model, False)
    c = relay.numbers(problem_400, 31200.0, None)
    out = {name: np.asarray(v) for name, v in vm.call({"z": relay_400.z, "c": c}).items()}
    res, tension, capsule = out["res"], out["T"], out["C"]
    assert relay_400.solve.residual_norm == pytest.approx(np.max(np.abs(res)), abs=1e-13)
    assert relay_400.solve.residual_norm <= RelayOptions().tol
    assert relay_400.trajectory["T"][-1] == pytest.approx(tension[0, -1], rel=1e-12)
    # the release computed inside the function is the capsule's state at the cut, as release() computes it
    again = release(problem_400, relay_400.cut.state)
    assert capsule.ravel() == pytest.approx([again.radius_m, again.speed_m_s, again.flight_path_angle],
                                            rel=1e-12, abs=1e-15)
    assert relay_400.cut.entry.flight_path_angle_deg == pytest.approx(again.entry.flight_path_angle_deg,
                                                                      abs=1e-10)


def test_vm_without_compiler_gives_the_same_solution(relay_400, problem_400, monkeypatch):
    """The VM path (no compiler, or above NATIVE_STEPS) solves the same equations."""
    monkeypatch.setattr(relay, "NATIVE_STEPS", 0)
    relay._solver.cache_clear()
    try:
        vm = solve_relay(problem_400, 31200.0)
        native = relay._solver(RelayOptions(), False, problem_400.model).native
    finally:
        relay._solver.cache_clear()
    assert vm.converged and not native
    assert vm.T2_N == pytest.approx(relay_400.T2_N, abs=1e-10)
    assert vm.trajectory["x"] == pytest.approx(relay_400.trajectory["x"], rel=1e-8, abs=1e-8)


@pytest.mark.parametrize("design", [False, True])
def test_newton_jacobian_is_the_derivative_of_the_residual(problem_400, relay_400, design):
    """The Jacobian carried through the RK4 steps (ocp/tangent.py, the compiled Newton function) equals
    CasADi's AD of the VM's unrolled residual at the answer (the same discrete map: to rounding, 1e-9
    relative of the largest entry), in fixed-length and design mode."""
    import casadi as ca

    steps = RelayOptions().steps_per_phase
    vm = relay._residual(steps, design, problem_400.model, False)
    z = np.append(relay_400.z, 31200.0 / 1e4) if design else relay_400.z
    c = relay.numbers(problem_400, None if design else 31200.0, None)
    zs, cs = ca.SX.sym("z", z.size), ca.SX.sym("c", c.size)
    want = np.asarray(ca.Function("j", [zs, cs], [ca.jacobian(vm(zs, cs)[0], zs)])(z, c))
    got = relay._solver(RelayOptions(), design, problem_400.model)._fn(z, c)[1]  # compiled, if gcc is here
    assert np.asarray(got) == pytest.approx(want, abs=1e-9 * np.max(np.abs(want)))
