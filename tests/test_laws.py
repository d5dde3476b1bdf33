"""Tension laws (ocp/problems/laws.py): every law through the BVP, limits between laws, a new law
defined here, bad laws refused."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from models.tether import THETA, V_R, V_THETA, R
from ocp.problems import laws
from ocp.problems.law_tabulated import Tabulated
from ocp.problems.laws import Ramp, Stage, TensionLaw, TwoStage, law_from_dict, relay_guess
from ocp.problems.relay import design_length, solve_relay


def _eq1(problem):
    """Eq. (1) of the paper for the rigid tether, written out here in numpy (circular orbit):
    theta'' = -2 (V_theta + w) V_r / r - 3 w^2 sin cos;
    r'' = r ((V_theta + w)^2 + w^2 (3 cos^2 - 1)) - M2 T."""
    w, m2 = problem.mean_motion, problem.scenario.inverse_reduced_mass

    def rhs(t, y, tension):
        th, vth, r, vr = y
        return [vth, -2 * (vth + w) * vr / r - 3 * w**2 * np.sin(th) * np.cos(th), vr,
                r * ((vth + w) ** 2 + w**2 * (3 * np.cos(th) ** 2 - 1)) - m2 * tension(t, y)]
    return rhs


def _fly(problem, pieces, y0):
    """DOP853 through (duration, tension(t, y)) pieces; a None tension is a hold (V_r := 0, r fixed)."""
    rhs, y = _eq1(problem), np.asarray(y0, float)
    for duration, tension in pieces:
        if tension is None:
            y = np.array([y[0], y[1], y[2], 0.0])
            locked = lambda t, s: [s[1], _eq1(problem)(t, [s[0], s[1], s[2], 0.0], lambda *_: 0)[1], 0, 0]  # noqa: E731
            y = solve_ivp(locked, (0, duration), y, method="DOP853", rtol=1e-11, atol=1e-9).y[:, -1]
            continue
        y = solve_ivp(lambda t, s: rhs(t, s, tension), (0, duration), y, method="DOP853", rtol=1e-11,
                      atol=1e-9).y[:, -1]
    return y


def test_relay_with_T2_equal_T1_is_one_constant_tension_flight(problem_400):
    """The relay's flight with T2 = T1 for t1 + t2 equals one constant-tension flight (DOP853 on eq. (1)
    written here); the tolerance is RK4's error at 60 steps a phase (about 1e-2 m in r)."""
    import casadi as ca

    from ocp.integrators import rk4
    from ocp.problems.relay import RELAY, layout, numbers, phases

    s = problem_400.scenario
    z = relay_guess(problem_400, 31200.0)
    z[0] = s.T1_N
    c = numbers(problem_400, 31200.0, None)
    ends, _, _ = phases(problem_400.model, ca.DM(z), ca.DM(c), 60, rk4, RELAY)
    lock = np.asarray(ends[1]).ravel()
    w = problem_400.mean_motion
    y = _fly(problem_400, [((z[1] + z[2]) / w, lambda t, y: s.T1_N)], problem_400.x0[:4])
    assert layout(problem_400.model)[1] == len(c)
    assert np.all(np.abs(lock[:4] - y) < [1e-7, 1e-9, 2e-2, 1e-4]), lock[:4] - y


def test_ramp_of_zero_length_is_the_relay_law(problem_400, relay_400):
    ramp = solve_relay(problem_400, 31200.0, law=Ramp(0.0))
    assert ramp.converged, ramp.reason
    assert ramp.entry.flight_path_angle_deg == pytest.approx(relay_400.entry.flight_path_angle_deg, abs=1e-9)
    assert ramp.T2_N == pytest.approx(relay_400.T2_N, rel=1e-12)


@pytest.mark.parametrize("law", [Ramp(2000.0), TwoStage(3400.0, 600.0)], ids=lambda law: law.name)
def test_law_solution_reflown_by_an_independent_integrator(problem_400, law):
    """Fly the solved program in DOP853 on eq. (1) written here: the lock meets r = L, V_r = 0 and
    V_theta = 0 to RK4's accuracy at 60 steps a stage, and theta_K agrees."""
    sol = solve_relay(problem_400, 31200.0, law=law)
    assert sol.converged, sol.reason
    s, t2 = problem_400.scenario, sol.T2_N
    if law.name == "ramp":
        r_n = sol.r_n_m
        share = lambda y: min(1.0, (y[2] - r_n) / law.ramp_length_m)  # noqa: E731
        pieces = [(sol.stage_times_s[0], lambda t, y: s.T1_N),
                  (sol.stage_times_s[1], lambda t, y: s.T1_N + (t2 - s.T1_N) * share(y))]
    else:
        pieces = [(sol.stage_times_s[0], lambda t, y: s.T1_N), (law.hold_s, None),
                  (sol.stage_times_s[2], lambda t, y: s.T1_N), (sol.stage_times_s[3], lambda t, y: t2)]
    y = _fly(problem_400, pieces, problem_400.x0[:4])
    assert y[R] == pytest.approx(31200.0, abs=0.5)
    assert abs(y[V_R]) < 2e-3 and abs(y[V_THETA]) < 1e-7
    assert y[THETA] == pytest.approx(sol.theta_K, abs=1e-5)


def test_two_stage_first_stage_ends_at_its_length(problem_400):
    sol = solve_relay(problem_400, 31200.0, law=TwoStage(3400.0, 600.0))
    n = 60
    assert sol.trajectory["x"][n, R] == pytest.approx(3400.0, abs=1e-6)
    assert np.all(sol.trajectory["x"][n + 1:2 * n + 1, V_R] == 0)  # held: the reel at rest


def test_tabulated_time_law_reports_its_lock_misses(problem_400, relay_400):
    """The relay program sampled into a T(t) table: its lock misses are reported, and tiny because
    the table resolves the switch within one RK4 step."""
    t, T = relay_400.trajectory["t"], relay_400.trajectory["T"]
    k = relay_400.trajectory["lock_index"]
    sol = solve_relay(problem_400, 31200.0, law=Tabulated("t", tuple(t[:k + 1]), tuple(T[:k + 1])))
    assert sol.converged, sol.reason
    assert set(sol.lock_miss) == {"lock_miss_r_m", "lock_miss_V_r_m_s", "lock_miss_V_theta_rad_s"}
    assert abs(sol.lock_miss["lock_miss_r_m"]) < 20 and abs(sol.lock_miss["lock_miss_V_r_m_s"]) < 0.05
    assert sol.entry.flight_path_angle_deg == pytest.approx(relay_400.entry.flight_path_angle_deg, abs=2e-3)


def test_design_mode_with_the_two_stage_law(problem_400):
    sol = design_length(problem_400, law=TwoStage(3400.0, 600.0))
    assert sol.converged, sol.reason
    assert sol.entry.flight_path_angle_deg == pytest.approx(-1.5, abs=1e-9)


@dataclass(frozen=True)
class _Decay(TensionLaw):
    """Defined here: T1 until r_n, then T2 (1 + decay (r - r_n) / 10 km): one module, one line to register."""

    decay: float = 0.1
    name: ClassVar[str] = "test_decay"
    unknowns: ClassVar[tuple] = ("T2_N", "t1", "t2", "ts")

    def stages(self):
        def brake(x, x0, tau, v):
            return v["T2_N"] * (1 + v["decay"] * (x[R] - x0[R]) / 1e4)
        return (Stage("T1", "t1", lambda x, x0, tau, v: v["T1"], "T1", by_length=True),
                Stage("T2", "t2", brake, "T2"))

    def guess(self, problem, length_m):
        return relay_guess(problem, length_m)


def test_a_law_defined_in_a_test_runs_through_the_bvp(problem_400, relay_400):
    laws.register_law(_Decay)
    try:
        law = law_from_dict({"name": "test_decay", "decay": 0.0})
        sol = solve_relay(problem_400, 31200.0, law=law)
        gamma = relay_400.entry.flight_path_angle_deg
        assert sol.entry.flight_path_angle_deg == pytest.approx(gamma, abs=1e-9)
        decayed = solve_relay(problem_400, 31200.0, law=law_from_dict({"name": "test_decay", "decay": 0.2}))
        assert decayed.converged, decayed.reason
        # the brake's last set point is the law's own: T2 (1 + 0.2 (L - r_n) / 10 km)
        expected = decayed.z[0] * (1 + 0.2 * (31200.0 - decayed.r_n_m) / 1e4)
        assert decayed.T2_N == pytest.approx(expected, rel=1e-12)
        # the same law through the dispersion chain: at zero error it flies the BVP's nominal
        from ocp.problems.monte_carlo import N_PERTURBATION, evaluate, nominal_vector

        gamma, _ = evaluate(problem_400.model, np.zeros((1, N_PERTURBATION)),
                            nominal_vector(problem_400, decayed), 60, law=decayed.law)
        assert gamma[0] == pytest.approx(decayed.entry.flight_path_angle_deg, abs=1e-9)
        # and through the closed loop (its open loop flies a length-dependent law as its program in time)
        from ocp.problems import closed_loop_compiled as cc
        from ocp.problems import closed_loop_nominal as cln
        from ocp.problems.controllers import Actuator

        nom = cln.nominal(problem_400, decayed, 10.0, steps=216)
        zero = np.zeros((1, N_PERTURBATION)), np.zeros((1, cln.sensor_width(nom)))
        for name, actuator, tol in (("open_loop", Actuator.ideal(), 2e-5), ("tracking", Actuator(), 1e-4)):
            row = cc.run(nom, name, actuator, *zero)[0]
            assert row["entry_angle_deg"] == pytest.approx(decayed.entry.flight_path_angle_deg, abs=tol), name
    finally:
        laws.LAWS.pop("test_decay")


@pytest.mark.parametrize("spec, message", [
    ({"name": "bang"}, "unknown name 'bang'"),
    ({"name": "ramp", "ramp_length_m": -1.0}, "ramp_length_m must be >= 0"),
    ({"name": "ramp", "length": 1.0}, "unknown key(s) length"),
    ({"name": "two_stage", "hold_s": "long"}, "hold_s must be a finite number"),
])
def test_bad_law_specs_refused(spec, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        law_from_dict(spec)


def test_stage_longer_than_the_tether_refused(problem_400):
    with pytest.raises(ValueError, match="first_stage_length_m = 40000 m must lie between"):
        solve_relay(problem_400, 31200.0, law=TwoStage(40000.0, 600.0))
    with pytest.raises(ValueError, match="ramp_length_m = 30000 m must be shorter"):
        solve_relay(problem_400, 31200.0, law=Ramp(30000.0))


def test_relay_set_point_above_tmax_is_not_converged(problem_400):
    """Tmax is the brake's limit: a solution whose T2 exceeds it is reported, not passed."""
    from models.deorbit import DeorbitProblem
    from ocp.problems.relay import RelayOptions

    tight = DeorbitProblem.circular(problem_400.scenario.replace(Tmax_N=1.0), 400.0)
    sol = solve_relay(tight, 31200.0)
    assert not sol.converged and "above Tmax_N = 1 N" in sol.reason
    # the paper's own BVP (its fig. 7 families) has no brake limit
    assert solve_relay(tight, 31200.0, options=RelayOptions(brake_limit=False)).converged
