"""Invariants and closed-form limits of the tether model (models/tether.py)."""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import ellipk

from models import tether
from models.tether import THETA, V_R, V_THETA, R
from ocp.integrators import rk4


def test_jacobi_integral_conserved_on_locked_swing(problem_400):
    """Locked swing (V_r = 0): C = (r^2 V_theta^2)/2 - 3/2 w^2 r^2 cos^2 theta is constant."""
    p = problem_400.params
    x0 = np.array([np.radians(-57.0), 0.0, 31200.0, 0.0, 0.0])
    _, traj = rk4(tether.locked_dynamics(), 400)(x0, 0, p, 2000.0)
    c = np.asarray(tether.jacobi_integral().map(401)(traj, p)).ravel()
    # RK4 at h = 5 s on a 5000 s pendulum: relative drift far below 1e-9
    assert np.max(np.abs(c - c[0])) / abs(c[0]) < 1e-9, f"Jacobi drift {np.ptp(c) / abs(c[0]):.2e}"


def test_deployment_energy_balance(problem_400):
    """With constant tension T: C + M2 T (r - r0) is conserved (dC/dt = -M2 T V_r)."""
    p = problem_400.params
    tension = 0.5
    x0 = np.array([0.0, 0.0, 3000.0, 2.0, 0.0])
    _, traj = rk4(tether.deployment_dynamics(), 1600)(x0, tension, p, 1500.0)
    traj = np.asarray(traj)
    c = np.asarray(tether.jacobi_integral().map(1601)(traj, p)).ravel()
    balance = c + p[3] * tension * (traj[R] - x0[R])
    scale = np.max(np.abs(c))
    # the drift is RK4's (it falls 16x per halving of the step); 1600 steps leave < 1e-9
    assert np.max(np.abs(balance - balance[0])) / scale < 1e-8


def test_swing_delta_v_and_time_closed_form(relay_400, problem_400):
    """Gravity-gradient pendulum: theta'(0) = sqrt(3) w sin|theta_K|,
    quarter period K(sin^2 theta_K)/(sqrt3 w)."""
    w = problem_400.mean_motion
    s = problem_400.scenario.capsule_fraction
    theta_k = abs(relay_400.theta_K)
    dv_closed = s * 31200.0 * np.sqrt(3) * w * np.sin(theta_k)
    t_closed = ellipk(np.sin(theta_k) ** 2) / (np.sqrt(3) * w)
    assert relay_400.cut.delta_v_m_s == pytest.approx(dv_closed, rel=1e-7)
    assert relay_400.swing_time_s == pytest.approx(t_closed, rel=1e-7)


def test_coriolis_pushes_capsule_ahead(relay_400):
    """During deployment theta < 0 (capsule ahead of the base), returning to 0 at the cut."""
    theta = relay_400.trajectory["x"][:, THETA]
    assert theta.max() <= 1e-9 and theta[-1] == pytest.approx(0.0, abs=1e-9)
    assert relay_400.theta_K < np.radians(-30)


def test_rk4_against_dop853(problem_400):
    """The package's RK4 (150 steps a phase) against scipy DOP853 at rtol 1e-12 on one phase."""
    p = problem_400.params
    f = tether.deployment_dynamics()
    x0 = np.array([0.0, 0.0, 3055.7, 0.0, 0.0])
    xf = np.asarray(rk4(f, 150)(x0, 0.0221, p, 2000.0)[0]).ravel()
    ref = solve_ivp(lambda t, x: np.asarray(f(x, 0.0221, p)).ravel(), (0, 2000.0), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    assert abs(xf[R] - ref[R]) < 1e-3  # 1 mm over ~25 km
    assert abs(xf[V_R] - ref[V_R]) < 1e-5
    assert abs(xf[V_THETA] - ref[V_THETA]) < 1e-10


def test_inertial_state_of_capsule_on_vertical():
    """At theta = 0, at rest in the frame: the capsule co-rotates, speed w (R - sL), gamma = 0."""
    mu, radius, length, s = 3.986004e14, 6778137.0, 30000.0, 0.998
    w = np.sqrt(mu / radius**3)
    x = ca.DM([0.0, 0.0, length, 0.0, 0.0])
    r, v, g = (float(q) for q in tether.capsule_inertial_state(x, [mu, 0.0, radius, 1.0], s))
    assert r == pytest.approx(radius - s * length, rel=1e-14)
    assert v == pytest.approx(w * (radius - s * length), rel=1e-14)
    assert g == pytest.approx(0.0, abs=1e-15)


def test_snatch_tension_is_the_elastic_arrest_of_a_moving_capsule():
    """A reel stopped at once while the capsule pays out at 5 m/s on the 31.2 km undamped elastic tether: the
    peak of the elastic model's own tension over the first half period (DOP853 of eq. (1) on the locked
    reel) against v sqrt(E S / (r M2)).  The state is chosen with no radial pull (V_theta = -omega,
    3 cos^2 theta = 1 on a circular orbit), so the spring alone arrests the capsule; the slow swing terms
    move the peak by under 0.5 %."""
    from models.deorbit import DeorbitProblem
    from models.elastic import locked_tension, snatch_tension
    from models.scenario import Scenario

    problem = DeorbitProblem.circular(Scenario(tether_damping_ratio=0.0), 400.0, tether="elastic")
    sc, p, f = problem.scenario, problem.params, problem.model.locked
    length, v = 31200.0, 5.0
    x0 = np.array([np.arccos(1 / np.sqrt(3)), -problem.mean_motion, length, 0.0, 0.0, length, v])
    sigma = np.sqrt(sc.tether_axial_stiffness_N * sc.inverse_reduced_mass / length)
    sol = solve_ivp(lambda t, x: np.asarray(f(x, 0.0, p)).ravel(), (0, np.pi / sigma), x0, method="DOP853",
                    rtol=1e-10, atol=1e-9, dense_output=True)
    t = np.linspace(0, np.pi / sigma, 2001)
    peak = max(float(locked_tension()(sol.sol(ti), p)) for ti in t)
    assert peak == pytest.approx(float(snatch_tension(v, length, sc)), rel=5e-3)
    assert snatch_tension(-1.0, length, sc) == 0.0  # a reel at rest or stopped by itself: no snatch
