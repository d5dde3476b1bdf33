"""Eq. (1) (models/tether.py) against an independent Cartesian two-mass model, and its classical limit.

Independent formulation: base (mass M_s) and capsule (mass m_A) are point masses in the
inverse-square field, joined by a massless line that pulls both with tension T.  Their
centre of mass is on the Kepler orbit of the base (true anomaly nu, radius p / k), the
relative vector ``rho = capsule - base`` has inertial polar angle ``phi = nu + pi + theta``
(models/tether.py: rho = r (-cos theta, -sin theta) in the orbital frame), so

    rho'' = g(R_c) - g(R_b) - M2 T rho / r,   R_c = R + rho M_s / M,  R_b = R - rho m_A / M,

resolved along rho and across it: V_r' = r phi'^2 + a.e_rho, r phi'' + 2 V_r phi' = a.e_phi,
phi' = omega + V_theta.  Eq. (1) is this with the tidal field to first order in r / R, so the
two agree to O(r / R) of the tidal term; a wrong term (the 1/k of the gravity gradient, the
sign of the Euler term -omega_dot) is off by O(e) of it.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from models import elastic, orbits, tether
from models.scenario import Scenario
from models.tether import NU, THETA, V_R, V_THETA, R

MU = 3.986004418e14
M_BASE, M_CAP = 6500.0, 15.85
M2 = 1 / M_CAP + 1 / M_BASE


def gravity(pos):
    """Inverse-square field at the rows of pos (n x 2), m/s^2."""
    return -MU * pos / np.linalg.norm(pos, axis=-1, keepdims=True) ** 3


def cartesian_rates(x, tension, e, p_orbit, m_base=M_BASE, m_cap=M_CAP):
    """(dV_theta/dt, dV_r/dt, omega) of the two-mass model at the tether state x (see module doc)."""
    theta, v_theta, r, v_r, nu = x
    k = 1 + e * np.cos(nu)
    w = np.sqrt(MU / p_orbit**3) * k**2
    wdot = -2 * w**2 * e * np.sin(nu) / k
    big_r = p_orbit / k * np.array([np.cos(nu), np.sin(nu)])
    phi = nu + np.pi + theta
    e_rho, e_phi = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
    rho = r * e_rho
    m = m_base + m_cap
    acc = (gravity(big_r + rho * m_base / m) - gravity(big_r - rho * m_cap / m)
           - (1 / m_base + 1 / m_cap) * tension * e_rho)
    phidot = w + v_theta
    a_r = r * phidot**2 + acc @ e_rho
    a_theta = (acc @ e_phi - 2 * v_r * phidot) / r - wdot
    return a_theta, a_r, w


def model_rates(x, tension, e, p_orbit):
    xdot = np.asarray(tether.deployment_dynamics()(x, tension, [MU, e, p_orbit, M2])).ravel()
    return xdot[V_THETA], xdot[V_R], xdot[NU]


states = st.tuples(
    st.floats(-1.4, 1.4),            # theta, rad
    st.floats(-2e-3, 2e-3),          # V_theta, rad/s
    st.floats(200.0, 3000.0),        # r, m (r / R < 5e-4: the linearisation's error is below 1e-3)
    st.floats(-10.0, 10.0),          # V_r, m/s
    st.floats(-np.pi, np.pi),        # nu, rad: the base anywhere on its orbit
)


@settings(max_examples=300, deadline=None)
@given(x=states, e=st.floats(0.0, 0.3), perigee_km=st.floats(250.0, 1000.0), tension=st.floats(0.0, 3.0))
def test_accelerations_match_two_mass_model(x, e, perigee_km, tension):
    """At random states, e <= 0.3, any anomaly: eq. (1)'s accelerations are the Cartesian ones."""
    p_orbit = (6378137.0 + perigee_km * 1e3) * (1 + e)
    a_theta, a_r, w = cartesian_rates(x, tension, e, p_orbit)
    m_theta, m_r, m_w = model_rates(x, tension, e, p_orbit)
    r = x[R]
    tidal = 3 * w**2  # scale of the gravity-gradient angular acceleration, 1/s^2
    # tolerance: second-order tidal terms, 3 (r/R) of the first-order one, plus rounding of the
    # difference of two gravities at ~1e7 m (1e-16 * 10 m/s^2 / r)
    tol = tidal * 3 * r / (p_orbit / (1 + e)) + 3e-15 / r
    assert m_w == pytest.approx(w, rel=1e-14)
    assert abs(m_theta - a_theta) < tol, (m_theta, a_theta, tol)
    assert abs(m_r - a_r) < tol * r + 1e-14 * M2 * tension, (m_r, a_r)


def test_mutations_of_single_terms_are_visible():
    """The test above can see the errors it is for: dropping 1/k or flipping -omega_dot is >> tol."""
    e, p_orbit, x = 0.2, 6.9e6 * 1.2, (0.4, 1e-4, 1000.0, 1.0, 0.9)
    a_theta, _, w = cartesian_rates(x, 0.0, e, p_orbit)
    k = 1 + e * np.cos(x[NU])
    wdot = -2 * w**2 * e * np.sin(x[NU]) / k
    no_k = -3 * w**2 * np.sin(x[0]) * np.cos(x[0]) * (1 - 1 / k)
    tol = 3 * w**2 * 3 * x[R] / (p_orbit / (1 + e))
    assert abs(no_k) > 30 * tol and abs(2 * wdot) > 30 * tol
    assert abs(model_rates(x, 0.0, e, p_orbit)[0] - a_theta) < tol


def _two_mass_ode(t, y, tension):
    """Base and capsule positions and velocities (8 states), the line pulling with `tension`."""
    pb, pc, vb, vc = y[0:2], y[2:4], y[4:6], y[6:8]
    d = pc - pb
    u = d / np.linalg.norm(d)
    ab = gravity(pb) + tension / M_BASE * u
    ac = gravity(pc) - tension / M_CAP * u
    return np.concatenate([vb, vc, ab, ac])


def _tether_state(y, nu_com):
    """(theta, V_theta, r, V_r) of the tether from the two-mass state; nu_com the CoM's polar angle."""
    pb, pc, vb, vc = y[0:2], y[2:4], y[4:6], y[6:8]
    d, dv = pc - pb, vc - vb
    r = np.linalg.norm(d)
    phi = np.arctan2(d[1], d[0])
    phidot = (d[0] * dv[1] - d[1] * dv[0]) / r**2
    theta = np.angle(np.exp(1j * (phi - nu_com - np.pi)))
    return theta, phidot, r, d @ dv / r


@pytest.mark.parametrize("nu0_deg", [0.0, 90.0, 200.0])
def test_trajectory_matches_two_mass_model(nu0_deg):
    """A 300 x 2000 km orbit (e = 0.12), 2500 s of deployment at constant tension from nu0:
    theta, V_theta, r, V_r of eq. (1) follow the integrated two-mass system."""
    rp, ra = 6378137.0 + 300e3, 6378137.0 + 2000e3
    orbit = orbits.KeplerOrbit(rp, ra, MU)
    e, p_orbit = orbit.eccentricity, orbit.focal_parameter
    nu0, tension, t_end = np.radians(nu0_deg), 0.02, 2500.0
    x0 = np.array([0.0, 0.0, 1000.0, 2.0, nu0])
    f = tether.deployment_dynamics()
    params = [MU, e, p_orbit, M2]
    sol = solve_ivp(lambda t, x: np.asarray(f(x, tension, params)).ravel(), (0, t_end), x0,
                    method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    # the same start in Cartesian form: CoM on the orbit, rho and its inertial rate
    big_r = float(orbits.radius(nu0, e, p_orbit))
    w = float(orbits.orbital_rate(nu0, e, p_orbit, MU))
    e_r, e_t = np.array([np.cos(nu0), np.sin(nu0)]), np.array([-np.sin(nu0), np.cos(nu0)])
    com = big_r * e_r
    vcom = float(orbits.radial_speed(nu0, e, p_orbit, MU)) * e_r + big_r * w * e_t
    phi = nu0 + np.pi + x0[THETA]
    e_rho, e_phi = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
    rho = x0[R] * e_rho
    drho = x0[V_R] * e_rho + x0[R] * (x0[V_THETA] + w) * e_phi
    m = M_BASE + M_CAP
    y0 = np.concatenate([com - rho * M_CAP / m, com + rho * M_BASE / m,
                         vcom - drho * M_CAP / m, vcom + drho * M_BASE / m])
    ref = solve_ivp(_two_mass_ode, (0, t_end), y0, args=(tension,), method="DOP853",
                    rtol=1e-12, atol=1e-9, dense_output=True)
    for t in np.linspace(0, t_end, 11)[1:]:
        y = ref.sol(t)
        com_t = (M_BASE * y[0:2] + M_CAP * y[2:4]) / m
        theta, v_theta_abs, r, v_r = _tether_state(y, np.arctan2(com_t[1], com_t[0]))
        x = sol.sol(t)
        w_t = float(orbits.orbital_rate(x[NU], e, p_orbit, MU))
        # r grows to ~ 8 km (r / R ~ 1e-3): the first-order tidal field is good to a few 1e-3
        assert abs(x[THETA] - theta) < 2e-3 * max(1.0, abs(theta)), (t, x[THETA], theta)
        assert x[R] == pytest.approx(r, rel=2e-3)
        assert x[V_THETA] + w_t == pytest.approx(v_theta_abs, abs=2e-3 * w_t)
        assert x[V_R] == pytest.approx(v_r, abs=2e-3 * max(1.0, abs(v_r)))


@settings(max_examples=200, deadline=None)
@given(theta=st.floats(-1.5, 1.5), v_theta=st.floats(-3e-3, 3e-3), nu=st.floats(-np.pi, np.pi),
       e=st.floats(0.0, 0.3))
def test_locked_swing_is_the_classical_libration_equation(theta, v_theta, nu, e):
    """r = const: the in-plane pitch libration of a dumbbell on an elliptic orbit,
    (1 + e cos nu) theta'' - 2 e sin nu (theta' + 1) + 3 sin theta cos theta = 0, ' = d/dnu
    (Beletsky, Motion of an artificial satellite about its centre of mass, 1965, ch. 2;
    Modi & Brereton, AIAA J. 7 (1969) 1465, eq. 1)."""
    p_orbit = 7.0e6
    params = [MU, e, p_orbit, M2]
    x = np.array([theta, v_theta, 20e3, 0.0, nu])
    xdot = np.asarray(tether.locked_dynamics()(x, 0.0, params)).ravel()
    w = xdot[NU]
    k = 1 + e * np.cos(nu)
    wdot = -2 * w**2 * e * np.sin(nu) / k
    d1 = v_theta / w                             # theta'
    d2 = (xdot[V_THETA] - d1 * wdot) / w**2      # theta'' = (theta_tt - theta' omega_dot) / omega^2
    residual = k * d2 - 2 * e * np.sin(nu) * (d1 + 1) + 3 * np.sin(theta) * np.cos(theta)
    assert abs(residual) < 1e-9 * (1 + abs(d1))


def test_stiff_elastic_tether_is_the_rigid_one():
    """E S -> infinity: the elastic model's deployment on an elliptic orbit follows the rigid one."""
    orbit = orbits.KeplerOrbit(6378137.0 + 300e3, 6378137.0 + 1500e3, MU)
    e, p_orbit = orbit.eccentricity, orbit.focal_parameter
    tension, t_end = 0.03, 2000.0
    x0 = np.array([0.1, 1e-4, 2000.0, 3.0, 1.0])
    rigid = solve_ivp(lambda t, x: np.asarray(tether.deployment_dynamics()(x, tension, [MU, e, p_orbit, M2])
                                              ).ravel(), (0, t_end), x0, method="DOP853", rtol=1e-10,
                      atol=1e-10)
    stiffness = 1e9  # N: axial frequency sqrt(ES M2 / r) ~ 200 rad/s, stretch T / ES ~ 1e-11 r
    rs0 = x0[R] * (1 + tension / stiffness)
    xe0 = np.append(x0, [rs0, x0[V_R]])
    pe = [MU, e, p_orbit, M2, stiffness, 1.0]
    f = elastic.deployment_dynamics()
    el = solve_ivp(lambda t, x: np.asarray(f(x, tension, pe)).ravel(), (0, t_end), xe0, method="LSODA",
                   rtol=1e-10, atol=1e-10)
    xr, xe = rigid.y[:, -1], el.y[:, -1]
    assert xe[THETA] == pytest.approx(xr[THETA], abs=1e-6)
    assert xe[V_THETA] == pytest.approx(xr[V_THETA], abs=1e-9)
    assert xe[elastic.RS] == pytest.approx(xr[R], abs=1e-3)
    assert xe[elastic.VS] == pytest.approx(xr[V_R], abs=1e-5)


@pytest.mark.parametrize("base_kg", [6500.0, 300.0])
def test_scenario_parameters_are_the_two_body_ones(base_kg):
    """p = (mu, e, p_orbit, M2) of a scenario: with a light base the reduced mass matters (5 %)."""
    s = Scenario().replace(base_mass_kg=base_kg)
    orbit = orbits.KeplerOrbit(s.earth_radius + 300e3, s.earth_radius + 1200e3, s.mu_earth_m3_s2)
    p = tether.rigid_parameters(s, orbit)
    assert tuple(p[:3]) == (s.mu_earth_m3_s2, orbit.eccentricity, orbit.focal_parameter)
    x, tension = (0.3, 2e-4, 2000.0, 1.5, 2.0), 1.0
    xdot = np.asarray(tether.deployment_dynamics()(x, tension, p)).ravel()
    a_theta, a_r, w = cartesian_rates(x, tension, p[1], p[2], base_kg, s.capsule_mass_kg)
    tol = 3 * w**2 * 3 * x[R] / orbit.perigee_radius_m  # the linearisation, as above
    assert abs(xdot[V_THETA] - a_theta) < tol
    # the base's share of the tension term, T / M_s, is 25 to 600 times this tolerance
    assert abs(xdot[V_R] - a_r) < tol * x[R] < 0.04 * tension / base_kg
