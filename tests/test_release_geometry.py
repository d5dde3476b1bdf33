"""The cut (models/tether.py capsule_inertial_state, ocp/problems/release.py) against the Cartesian picture.

Independent formulation: the centre of mass moves on the Kepler orbit, the base sits at
``-rho m_A / M`` and the capsule at ``+rho M_s / M`` from it (M = M_s + m_A; that is what a
centre of mass is), ``rho = r (cos phi, sin phi)`` with ``phi = nu + pi + theta``.  The
capsule's inertial velocity is the time derivative of that position (complex step, exact
to rounding), and its flight to the interface is integrated by scipy in the inverse-square
field until the radius is the interface's: gamma_e there is the entry angle.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from models.tether import NU, THETA, V_THETA, R
from ocp.problems.release import release, swing_to_vertical


def capsule_position(x, t, e, p_orbit, mu, m_base, m_cap):
    """Inertial capsule position at time t after state x (first order in t: enough for d/dt at t = 0)."""
    theta, v_theta, r, v_r, nu = x[:5]
    w = np.sqrt(mu / p_orbit**3) * (1 + e * np.cos(nu)) ** 2
    nu_t, theta_t, r_t = nu + w * t, theta + v_theta * t, r + v_r * t
    big_r = p_orbit / (1 + e * np.cos(nu_t))
    com = big_r * np.array([np.cos(nu_t), np.sin(nu_t)])
    phi = nu_t + np.pi + theta_t
    rho = r_t * np.array([np.cos(phi), np.sin(phi)])
    return com + rho * m_base / (m_base + m_cap)


def capsule_cartesian(problem, x):
    """(position, velocity) of the capsule at state x, from the positions alone."""
    s, o = problem.scenario, problem.orbit
    args = (o.eccentricity, o.focal_parameter, s.mu_earth_m3_s2, s.base_mass_kg, s.capsule_mass_kg)
    h = 1e-20
    pos = capsule_position(np.asarray(x, float), 0.0, *args)
    vel = np.imag(capsule_position(np.asarray(x, complex), 1j * h, *args)) / h
    return pos, vel


def entry_angle_by_integration(problem, x):
    """Flight-path angle at the interface radius, rad, from a scipy integration of the free flight."""
    s = problem.scenario
    pos, vel = capsule_cartesian(problem, x)
    mu, r_e = s.mu_earth_m3_s2, s.interface_radius

    def f(t, y):
        return np.concatenate([y[2:], -mu * y[:2] / np.linalg.norm(y[:2]) ** 3])

    def hit(t, y):
        return np.linalg.norm(y[:2]) - r_e
    hit.terminal, hit.direction = True, -1
    sol = solve_ivp(f, (0, 2e4), np.concatenate([pos, vel]), events=hit, rtol=1e-12, atol=1e-6,
                    method="DOP853")
    assert sol.status == 1, "the capsule never reached the interface"
    y = sol.y_events[0][0]
    return np.arcsin(y[:2] @ y[2:] / (np.linalg.norm(y[:2]) * np.linalg.norm(y[2:])))


def cut_state(problem, nu):
    """A cut on the vertical, swinging back at the 57 deg pendulum's speed, tether 31.2 km."""
    w = problem.mean_motion
    return np.array([0.0, np.sqrt(3) * w * np.sin(np.radians(57.0)), 31200.0, 0.0, nu])


PROBLEMS = {
    "circular 400": lambda s: DeorbitProblem.circular(s, 400.0),
    "300 x 700": lambda s: DeorbitProblem.elliptic(s, 300.0, 700.0),
}


@pytest.mark.parametrize("name", list(PROBLEMS))
@pytest.mark.parametrize("nu_deg", [0.0, 90.0, 180.0, 250.0])
@pytest.mark.parametrize("theta_deg", [0.0, -40.0])
def test_capsule_inertial_state_is_the_cartesian_one(name, nu_deg, theta_deg):
    problem = PROBLEMS[name](Scenario())
    x = cut_state(problem, np.radians(nu_deg))
    x[THETA], x[3] = np.radians(theta_deg), 1.7
    pos, vel = capsule_cartesian(problem, x)
    radius, speed, gamma = (float(v) for v in problem.model.capsule_state(x, problem.params,
                                                                          problem.scenario.capsule_fraction))
    assert radius == pytest.approx(np.linalg.norm(pos), rel=1e-14)
    assert speed == pytest.approx(np.linalg.norm(vel), rel=1e-12)
    assert gamma == pytest.approx(np.arcsin(pos @ vel / (radius * speed)), abs=1e-12)


@pytest.mark.parametrize("name, nu_deg", [("circular 400", 0.0), ("circular 400", 230.0),
                                          ("300 x 700", 150.0), ("300 x 700", 200.0)])
def test_entry_angle_moves_with_base_mass_as_two_body_geometry_says(name, nu_deg):
    """A heavy and a light base: each entry angle is the integrated one, so the shift is too."""
    angles, predicted = [], []
    for base_kg in (6500.0, 400.0):
        problem = PROBLEMS[name](Scenario().replace(base_mass_kg=base_kg))
        x = cut_state(problem, np.radians(nu_deg))
        cut = release(problem, x)
        assert cut.entry.reaches
        angles.append(cut.entry.flight_path_angle)
        predicted.append(entry_angle_by_integration(problem, x))
        # the pendulum speed of the paper is the capsule's share of r V_theta
        s = base_kg / (base_kg + problem.scenario.capsule_mass_kg)
        assert cut.delta_v_m_s == pytest.approx(s * x[R] * abs(x[V_THETA]), rel=1e-14)
    assert angles == pytest.approx(predicted, abs=2e-8)
    shift = np.degrees(angles[1] - angles[0])
    assert abs(shift) > 0.01  # the light base's capsule sits further from the orbit: a visible move
    assert shift == pytest.approx(np.degrees(predicted[1] - predicted[0]), abs=1e-6)


def test_swing_cut_is_mass_independent_and_entry_follows_base_mass():
    """The locked swing sees no mass (eq. 1 with V_r = 0): same cut state for every base mass;
    the entry then differs only through the centre-of-mass offset."""
    cuts = []
    for base_kg in (6500.0, 400.0):
        problem = DeorbitProblem.elliptic(Scenario().replace(base_mass_kg=base_kg), 300.0, 700.0)
        x_lock = np.array([np.radians(-50.0), 0.0, 30000.0, 0.0, np.radians(60.0)])
        swing = swing_to_vertical(problem, x_lock, 1300.0)
        assert swing.converged, swing.reason
        assert swing.cut.state[THETA] == pytest.approx(0.0, abs=1e-10)
        cuts.append((swing.cut.state, swing.cut.entry.flight_path_angle,
                     entry_angle_by_integration(problem, swing.cut.state)))
    np.testing.assert_allclose(cuts[0][0], cuts[1][0], rtol=1e-12, atol=1e-12)
    assert cuts[0][0][NU] > np.radians(60.0)
    for _, angle, predicted in cuts:
        assert angle == pytest.approx(predicted, abs=1e-7)


@pytest.mark.parametrize("nu_deg", [0.0, 60.0, 180.0, 290.0])
def test_elliptic_base_orbit_and_its_state(nu_deg):
    """The 300 x 700 km orbit: perigee and apogee where asked; the base's radius and flight-path
    angle at nu are the Kepler ones, tan(gamma) = e sin nu / (1 + e cos nu)."""
    s = Scenario()
    problem = DeorbitProblem.elliptic(s, 300.0, 700.0)
    rp, ra = s.earth_radius + 300e3, s.earth_radius + 700e3
    assert (problem.orbit.perigee_radius_m, problem.orbit.apogee_radius_m) == (rp, ra)
    e, nu = (ra - rp) / (ra + rp), np.radians(nu_deg)
    state = problem.base_state(nu)
    p = 2 * rp * ra / (rp + ra)
    assert state["radius_km"] == pytest.approx(p / (1 + e * np.cos(nu)) / 1e3, rel=1e-14)
    assert state["flight_path_angle_deg"] == pytest.approx(
        np.degrees(np.arctan(e * np.sin(nu) / (1 + e * np.cos(nu)))), abs=1e-12)
    assert problem.mean_motion == pytest.approx(np.sqrt(s.mu_earth_m3_s2 / (0.5 * (rp + ra)) ** 3), rel=1e-14)


def test_cut_at_a_later_return_to_the_vertical_is_refused():
    """Guess the swing time at three quarter periods of the gravity-gradient pendulum,
    K(sin^2 theta_K) / (sqrt 3 w) each: the root is the third crossing of the vertical, which is
    not the cut the paper makes; the swing reports it, and only the first crossing converges."""
    from scipy.special import ellipk

    problem = DeorbitProblem.circular(Scenario(), 400.0)
    theta_k = np.radians(-50.0)
    x_lock = np.array([theta_k, 0.0, 30000.0, 0.0, 0.0])
    quarter = ellipk(np.sin(theta_k) ** 2) / (np.sqrt(3) * problem.mean_motion)
    first = swing_to_vertical(problem, x_lock, quarter)
    assert first.converged and first.swing_time_s == pytest.approx(quarter, rel=1e-6)
    third = swing_to_vertical(problem, x_lock, 3 * quarter)
    assert third.solve.success and third.swing_time_s == pytest.approx(3 * quarter, rel=1e-3)
    assert not third.converged and "first return" in third.reason
