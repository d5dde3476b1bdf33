"""In-plane dynamics of a capsule on a massless, inextensible, taut tether.

Frame (Ishkov & Sheynikov 2009, fig. 2): origin at the base, x along the
geocentric radius of the system's centre of mass, y along the transversal
(direction of flight), z along the orbit normal.  The capsule hangs below the
base at distance r; theta is the tether's angle from the local vertical, with
theta < 0 when the capsule is ahead of the base (where Coriolis pushes it during
deployment).  The capsule relative to the base is
``rho = r (-cos theta, -sin theta)``.

State ``x = (theta, V_theta, r, V_r, nu)`` [rad, rad/s, m, m/s, rad], control
``u = T`` [N], parameters ``p = (mu, e, p_orbit, M2)`` [m^3/s^2, -, m, 1/kg].
Equations (1) of the paper, with omega = d(nu)/dt and k = 1 + e cos nu:

.. math::

    \\dot\\theta &= V_\\theta \\\\
    \\dot V_\\theta &= -2 (V_\\theta + \\omega) V_r / r - 3 \\omega^2 \\sin\\theta\\cos\\theta / k
                      - \\dot\\omega \\\\
    \\dot r &= V_r \\\\
    \\dot V_r &= r [(V_\\theta + \\omega)^2 + \\omega^2 (3\\cos^2\\theta - 1) / k] - M_2 T \\\\
    \\dot\\nu &= \\omega = \\sqrt{\\mu / p^3} k^2, \\qquad
    \\dot\\omega = -2 \\omega^2 e \\sin\\nu / k

Corrections of the print: the tension term is ``M2 T`` with the paper's own
inverse reduced mass ``M2 = 1/m_A + 1/M_s`` (the print's ``T/m_A`` is its limit
for an infinitely heavy base, and the relative motion of two bodies obeys the
reduced mass); omega is carried as the function of nu it is, not as a state.
The elastic variant of eq. (1) is :mod:`models.elastic`.  :func:`rigid` bundles
this model's functions into the :class:`TetherModel` every solver takes.

Jacobi integral (circular orbit, e = 0, per unit reduced mass; Hill's equations
in polar form):

.. math::

    C = \\tfrac12 (V_r^2 + r^2 V_\\theta^2) - \\tfrac32 \\omega^2 r^2 \\cos^2\\theta,
    \\qquad \\dot C = -M_2 T V_r ,

so C is conserved on the locked swing (V_r = 0), and C plus the tension's work
is conserved during deployment.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable, NamedTuple

import casadi as ca
import numpy as np

from models import orbits

STATE_NAMES = ("theta", "V_theta", "r", "V_r", "nu")
STATE_UNITS = ("rad", "rad/s", "m", "m/s", "rad")
PARAM_NAMES = ("mu", "e", "p_orbit", "M2")
THETA, V_THETA, R, V_R, NU = range(5)


def reel_at_rest(x):
    """The state with the reel stopped, V_r = 0 (a tether state of this module or one that extends it)."""
    return ca.vertcat(x[:V_R], 0, x[V_R + 1:])


def rates(x, p):
    """omega, d(omega)/dt and k = 1 + e cos nu for state x and parameters p."""
    mu, e, p_orbit = p[0], p[1], p[2]
    nu = x[NU]
    k = 1 + e * ca.cos(nu)
    w = orbits.orbital_rate(nu, e, p_orbit, mu)
    wdot = -2 * w**2 * e * ca.sin(nu) / k
    return w, wdot, k


def accelerations(x, tension, p):
    """(dV_theta/dt, dV_r/dt, omega) of eq. (1) for tension in N."""
    theta, v_theta, r, v_r = x[THETA], x[V_THETA], x[R], x[V_R]
    w, wdot, k = rates(x, p)
    a_theta = -2 * (v_theta + w) * v_r / r - 3 * w**2 * ca.sin(theta) * ca.cos(theta) / k - wdot
    a_r = r * ((v_theta + w) ** 2 + w**2 * (3 * ca.cos(theta) ** 2 - 1) / k) - p[3] * tension
    return a_theta, a_r, w


@lru_cache(maxsize=None)
def deployment_dynamics() -> ca.Function:
    """f(x, u, p) -> xdot: deployment with tension u = T, N (eq. 1)."""
    x, u, p = ca.SX.sym("x", 5), ca.SX.sym("u", 1), ca.SX.sym("p", 4)
    a_theta, a_r, w = accelerations(x, u, p)
    xdot = ca.vertcat(x[V_THETA], a_theta, x[V_R], a_r, w)
    return ca.Function("tether_deployment", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])


@lru_cache(maxsize=None)
def locked_dynamics() -> ca.Function:
    """f(x, u, p) -> xdot: the locked swing, r fixed and V_r = 0 (u is unused).

    The tether holds whatever tension keeps r fixed; :func:`locked_tension` gives it.
    """
    x, u, p = ca.SX.sym("x", 5), ca.SX.sym("u", 1), ca.SX.sym("p", 4)
    x_locked = reel_at_rest(x)
    a_theta, _, w = accelerations(x_locked, 0, p)
    xdot = ca.vertcat(x[V_THETA], a_theta, 0, 0, w)
    return ca.Function("tether_locked", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])


@lru_cache(maxsize=None)
def locked_tension() -> ca.Function:
    """T(x, p): tension that keeps the tether length fixed (dV_r/dt = 0), N."""
    x, p = ca.SX.sym("x", 5), ca.SX.sym("p", 4)
    x_locked = reel_at_rest(x)
    _, a_r_free, _ = accelerations(x_locked, 0, p)
    return ca.Function("tether_locked_tension", [x, p], [a_r_free / p[3]], ["x", "p"], ["T"])


@lru_cache(maxsize=None)
def jacobi_integral() -> ca.Function:
    """C(x, p): Jacobi integral per unit reduced mass for a circular orbit, m^2/s^2."""
    x, p = ca.SX.sym("x", 5), ca.SX.sym("p", 4)
    w, _, _ = rates(x, p)
    theta, v_theta, r, v_r = x[THETA], x[V_THETA], x[R], x[V_R]
    c = 0.5 * (v_r**2 + r**2 * v_theta**2) - 1.5 * w**2 * r**2 * ca.cos(theta) ** 2
    return ca.Function("tether_jacobi", [x, p], [c], ["x", "p"], ["C"])


def capsule_inertial_state(x, p, capsule_fraction):
    """Capsule's geocentric radius, speed and flight-path angle at state x.

    The centre of mass is on the Kepler orbit of ``p``; the capsule is at
    ``capsule_fraction * rho`` from it (``capsule_fraction = M_s / (M_s + m_A)``).
    Velocities are inertial, resolved in the orbital frame at that instant.

    Returns
    -------
    (radius m, speed m/s, flight-path angle rad, positive climbing)
    """
    mu, e, p_orbit = p[0], p[1], p[2]
    nu = x[NU]
    w = orbits.orbital_rate(nu, e, p_orbit, mu)
    big_r = orbits.radius(nu, e, p_orbit)
    big_rdot = orbits.radial_speed(nu, e, p_orbit, mu)
    theta, v_theta, r, v_r = x[THETA], x[V_THETA], x[R], x[V_R]
    # rho = r (cos a, sin a) with a = pi + theta; its inertial rate is V_r along rho
    # plus r (V_theta + omega) along (sin theta, -cos theta).
    rho_x, rho_y = -r * ca.cos(theta), -r * ca.sin(theta)
    drho_x = -v_r * ca.cos(theta) + r * (v_theta + w) * ca.sin(theta)
    drho_y = -v_r * ca.sin(theta) - r * (v_theta + w) * ca.cos(theta)
    s = capsule_fraction
    pos_x, pos_y = big_r + s * rho_x, s * rho_y
    vel_x, vel_y = big_rdot + s * drho_x, big_r * w + s * drho_y
    radius = ca.sqrt(pos_x**2 + pos_y**2)
    speed = ca.sqrt(vel_x**2 + vel_y**2)
    gamma = ca.asin((pos_x * vel_x + pos_y * vel_y) / (radius * speed))
    return radius, speed, gamma


class TetherModel(NamedTuple):
    """A tether model as every solver takes it: its CasADi functions, sizes and names.

    deployment, locked : ``f(x, u, p) -> xdot``, the paying-out tether under the
        commanded tension ``u = T`` (N) and the locked swing (u unused).
    locked_tension : ``T(x, p)``, the tension on the locked swing, N.
    capsule_state : ``(x, p, s) -> (radius m, speed m/s, flight-path angle rad)`` of
        the capsule, ``s = M_s / (M_s + m_A)`` its share of the tether length.
    parameters : ``(scenario, orbit) -> p``, the parameter vector of one case.
    initial_state : ``(scenario, nu0) -> x0``, the start of the controlled deployment.

    Indices 0-4 of every model's state are (theta, V_theta, r, V_r, nu).
    """

    name: str
    state_names: tuple
    state_units: tuple
    param_names: tuple
    deployment: ca.Function
    locked: ca.Function
    locked_tension: ca.Function
    capsule_state: ca.Function
    parameters: Callable
    initial_state: Callable

    @property
    def nx(self) -> int:
        """Number of states."""
        return self.deployment.size1_in(0)

    @property
    def n_params(self) -> int:
        """Number of parameters."""
        return self.deployment.size1_in(2)


def capsule_state_function(capsule_view: Callable, nx: int, n_params: int, name: str) -> ca.Function:
    """``(x, p, s) -> (radius, speed, gamma)`` of :func:`capsule_inertial_state` at ``capsule_view(x)``."""
    x, p, s = ca.SX.sym("x", nx), ca.SX.sym("p", n_params), ca.SX.sym("s")
    radius, speed, gamma = capsule_inertial_state(capsule_view(x), p, s)
    return ca.Function(name, [x, p, s], [radius, speed, gamma], ["x", "p", "s"], ["radius", "speed", "gamma"])


def rigid_parameters(scenario, orbit) -> np.ndarray:
    """p = (mu, e, p_orbit, M2) of one case [m^3/s^2, -, m, 1/kg]."""
    return np.array([scenario.mu_earth_m3_s2, orbit.eccentricity, orbit.focal_parameter,
                     scenario.inverse_reduced_mass])


def rigid_initial_state(scenario, nu0: float) -> np.ndarray:
    """Start of the controlled deployment: on the vertical, length r0, rate V_r0, anomaly nu0."""
    return np.array([0.0, 0.0, scenario.r0_m, scenario.Vr0_m_s, nu0])


@lru_cache(maxsize=None)
def rigid() -> TetherModel:
    """The rigid (inextensible) tether of this module as a :class:`TetherModel`."""
    return TetherModel("rigid", STATE_NAMES, STATE_UNITS, PARAM_NAMES, deployment_dynamics(),
                       locked_dynamics(), locked_tension(),
                       capsule_state_function(lambda x: x, 5, 4, "tether_capsule_state"),
                       rigid_parameters, rigid_initial_state)
