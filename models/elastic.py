"""The elastic tether of eq. (1): the capsule on a stretchable, damped, slack-able tether.

Ishkov & Sheynikov (2009), eq. (1), lines 5-6.  The deployer pays out the
unstretched length ``r`` (line 4, driven by the commanded tension T, exactly as
in :mod:`models.tether`); the capsule is at the stretched distance ``rs`` and is
pulled by the tether's own tension.  Frame, angles and the base orbit are those
of :mod:`models.tether`; theta is the capsule's (and tether's) angle from the
local vertical.

State ``x = (theta, V_theta, r, V_r, nu, rs, Vs_r)`` [rad, rad/s, m, m/s, rad, m,
m/s] (the first five as in :mod:`models.tether`, so index constants are shared),
control ``u = T`` [N], parameters ``p = (mu, e, p_orbit, M2, ES, zeta)``
[m^3/s^2, -, m, 1/kg, N, -].  With ``omega``, ``k = 1 + e cos nu``,
``G(theta, V_theta) = (V_theta + omega)^2 + omega^2 (3 cos^2 theta - 1) / k``,
stretch ``delta = rs - r`` and stretch rate ``delta' = Vs_r - V_r``:

.. math::

    \\dot\\theta &= V_\\theta, \\qquad
    \\dot V_\\theta = -2 (V_\\theta + \\omega) V_{s} / r_s
                      - 3 \\omega^2 \\sin\\theta \\cos\\theta / k - \\dot\\omega \\\\
    \\dot r &= V_r, \\qquad \\dot V_r = r\\, G - M_2 T \\\\
    \\dot r_s &= V_s, \\qquad \\dot V_s = r_s\\, G - M_2 F \\\\
    F &= \\max\\!\\big(0,\\; ES\\, \\delta / r + 2 \\zeta \\sqrt{ES / (r M_2)}\\, \\delta'\\big)
        \\ \\text{if}\\ \\delta > 0, \\quad F = 0 \\ \\text{otherwise},

so ``M2 F = sigma^2 delta + 2 sigma zeta delta'`` with ``sigma^2 = ES M2 / r``
while taut.  Slack is an exact switch (``if_else``): no force when ``rs <= r``,
and a taut tether never pushes (the damping cannot make F negative).  The
relay solutions stay taut; :func:`tension` lets callers check.

Corrections of the print, one line each:

- the elastic line lacks the ``/ k`` of the gravity-gradient term that line 4 has
  (``mu / R^3 = omega^2 / k`` on an ellipse); restored.
- its damping term ``+ 2 sigma zeta Vs_r`` would pump energy in; damping must oppose
  the stretch rate, so it is ``- 2 sigma zeta (Vs_r - V_r)``.
- the printed ``sigma = sqrt(E S / (r M2))`` is not a frequency (its unit is kg/s);
  dimensionally ``sigma^2 = E S M2 / r`` (spring E S / r on the reduced mass 1/M2).

Modelling choice (not a typo): the theta equation uses the capsule's distance and
rate (rs, Vs_r), because it is the capsule's transverse momentum balance (the
tether pulls radially); the print keeps r, V_r there.  As E S grows, rs -> r and
Vs_r -> V_r, F -> T, and the model becomes :mod:`models.tether` (tested).

Energy (e = 0, per unit reduced mass; :func:`energy_balance`):
``E = C(theta, V_theta, rs, Vs_r) + sigma^2 delta_+^2 / 2`` with C the Jacobi
integral of :func:`models.tether.jacobi_integral` at the capsule, and

.. math::

    \\dot E = -D + P, \\quad D = (M_2 F - \\sigma^2 \\delta_+)\\, \\delta' \\ge 0, \\quad
    P = -M_2 F V_r - \\tfrac12 \\sigma^2 \\delta_+^2 V_r / r ,

D the damping's dissipation (``2 sigma zeta delta'^2`` unless clipped), P the
deployer's power (the work the paying-out tether takes, and the strain energy it
spreads over new length).  On the locked swing (V_r = 0) P = 0.

References
----------
Ishkov S.A., Sheynikov I.V. (2009), eq. (1); see the project's NOTES, part A.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from models import tether
from models.tether import NU, THETA, V_R, V_THETA, R

STATE_NAMES = tether.STATE_NAMES + ("rs", "Vs_r")
STATE_UNITS = tether.STATE_UNITS + ("m", "m/s")
PARAM_NAMES = tether.PARAM_NAMES + ("ES", "zeta")
RS, VS = 5, 6
NX, NP = 7, 6


def _capsule(x):
    """The 5-state view of :mod:`models.tether` at the capsule: (theta, V_theta, rs, Vs_r, nu)."""
    return ca.vertcat(x[THETA], x[V_THETA], x[RS], x[VS], x[NU])


def _deployer(x):
    """The 5-state view at the end of the unstretched tether: (theta, V_theta, r, V_r, nu)."""
    return ca.vertcat(x[THETA], x[V_THETA], x[R], x[V_R], x[NU])


def _force(x, p):
    """Tether tension F, N, and sigma^2 delta_+ (1/s^2 m): exact slack switch, never pushing."""
    m2, stiffness, zeta = p[3], p[4], p[5]
    delta, delta_rate = x[RS] - x[R], x[VS] - x[V_R]
    sigma = ca.sqrt(stiffness * m2 / x[R])
    taut = delta > 0
    force = ca.if_else(taut, ca.fmax(0, stiffness * delta / x[R] + 2 * zeta * sigma * delta_rate / m2), 0)
    spring = ca.if_else(taut, sigma**2 * delta, 0)
    return force, spring


def _xdot(x, tension_cmd, p, locked: bool):
    p_rigid = p[:4]
    if locked:  # the deployer holds r: V_r = 0
        x = tether.reel_at_rest(x)
    force, _ = _force(x, p)
    a_theta, a_s, w = tether.accelerations(_capsule(x), force, p_rigid)
    if locked:
        a_r = 0
    else:
        _, a_r, _ = tether.accelerations(_deployer(x), tension_cmd, p_rigid)
    return ca.vertcat(x[V_THETA], a_theta, x[V_R], a_r, w, x[VS], a_s)


@lru_cache(maxsize=None)
def deployment_dynamics() -> ca.Function:
    """f(x, u, p) -> xdot: deployment with commanded tension u = T, N (7 states, see module doc)."""
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", 1), ca.SX.sym("p", NP)
    return ca.Function("elastic_deployment", [x, u, p], [_xdot(x, u, p, False)], ["x", "u", "p"], ["xdot"])


@lru_cache(maxsize=None)
def locked_dynamics() -> ca.Function:
    """f(x, u, p) -> xdot: the locked swing, r fixed and V_r = 0; the capsule still stretches the tether."""
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", 1), ca.SX.sym("p", NP)
    return ca.Function("elastic_locked", [x, u, p], [_xdot(x, u, p, True)], ["x", "u", "p"], ["xdot"])


@lru_cache(maxsize=None)
def tension() -> ca.Function:
    """F(x, p): the tether's own tension, N (0 when slack)."""
    x, p = ca.SX.sym("x", NX), ca.SX.sym("p", NP)
    return ca.Function("elastic_tension", [x, p], [_force(x, p)[0]], ["x", "p"], ["T"])


@lru_cache(maxsize=None)
def locked_tension() -> ca.Function:
    """T(x, p): the tension on the locked swing (the elastic tension at V_r = 0), N."""
    x, p = ca.SX.sym("x", NX), ca.SX.sym("p", NP)
    x_locked = tether.reel_at_rest(x)
    return ca.Function("elastic_locked_tension", [x, p], [_force(x_locked, p)[0]], ["x", "p"], ["T"])


@lru_cache(maxsize=None)
def energy_balance() -> ca.Function:
    """(E, D, P)(x, p): energy, dissipation rate and deployer power per unit reduced mass (e = 0).

    E in m^2/s^2, D and P in m^2/s^3, with dE/dt = -D + P (module doc).  Valid for
    a circular base orbit only (the Jacobi integral needs a uniformly rotating frame).
    """
    x, p = ca.SX.sym("x", NX), ca.SX.sym("p", NP)
    force, spring = _force(x, p)
    delta = ca.fmax(x[RS] - x[R], 0)
    jacobi = tether.jacobi_integral()(_capsule(x), p[:4])
    energy = jacobi + 0.5 * spring * delta
    dissipation = (p[3] * force - spring) * (x[VS] - x[V_R])
    power = -p[3] * force * x[V_R] - 0.5 * spring * delta * x[V_R] / x[R]
    return ca.Function("elastic_energy", [x, p], [energy, dissipation, power], ["x", "p"], ["E", "D", "P"])


def frequency(length_m, scenario) -> float:
    """Axial natural frequency sigma = sqrt(E S M2 / r) of the taut tether at length r, rad/s."""
    return float(np.sqrt(scenario.tether_axial_stiffness_N * scenario.inverse_reduced_mass / length_m))


DESIGN_SIGMA_RAD_S = 0.65
"""The axial frequency at r0 that fixed-step counts for this model are chosen for, rad/s (the default
E S, 2e4 N, gives 0.643 rad/s: the relay's 1200 RK4 steps over phase 1's 1900 s are h sigma ~ 1)."""
MAX_STEPS = 12000
"""Most fixed steps a phase :func:`steps_for` gives (about 5 s a relay solve): E S up to about 2e6 N with
the default capsule and r0.  A line that stiff is rigid: at 1e6 N (8400 steps) the elastic and rigid
400 km entry angles differ by 4e-6 deg."""


def steps_for(steps: int, problem) -> int:
    """``steps`` fixed steps a phase, chosen for :data:`DESIGN_SIGMA_RAD_S`, scaled by sigma / that on a
    stiffer line (sigma = :func:`frequency` at r0), so h sigma stays what they were chosen for: RK4 is
    unstable past h sigma = 2.8 (the relay at 1e6 N with 1200 steps does not converge).  Unchanged for
    another tether model; ValueError naming ``tether_axial_stiffness_N`` past :data:`MAX_STEPS`."""
    if problem.model.name != "elastic":
        return steps
    s = problem.scenario
    sigma = frequency(s.r0_m, s)
    needed = int(np.ceil(steps * sigma / DESIGN_SIGMA_RAD_S)) if sigma > DESIGN_SIGMA_RAD_S else steps
    if needed > MAX_STEPS:
        stiffest = s.tether_axial_stiffness_N * (MAX_STEPS / needed) ** 2
        raise ValueError(
            f"tether_axial_stiffness_N = {s.tether_axial_stiffness_N:g} N is too stiff for the elastic "
            f"tether: its axial mode (sigma = {sigma:.3g} rad/s at r0_m) needs {needed} steps a phase, "
            f"more than {MAX_STEPS}; with this capsule and r0_m the elastic model takes at most "
            f"{stiffest:.3g} N, and a line that stiff is rigid: use --tether rigid")
    return needed


def snatch_tension(rate_m_s, length_m, scenario):
    """Peak tension when a reel paying out at ``rate_m_s`` is stopped at once at length r, N (array-wise):
    the capsule's reduced mass 1/M2 arrested by the tether's spring E S / r, undamped and without the
    taut tension already carried, ``v sqrt(E S / (r M2)) = v E S / (r sigma)``; 0 for a reel at rest."""
    stiffness = scenario.tether_axial_stiffness_N / np.asarray(length_m, dtype=float)
    rate = np.maximum(np.asarray(rate_m_s, dtype=float), 0.0)
    return rate * np.sqrt(stiffness / scenario.inverse_reduced_mass)


def elastic_parameters(scenario, orbit) -> np.ndarray:
    """p = (mu, e, p_orbit, M2, ES, zeta) of one case."""
    return np.append(tether.rigid_parameters(scenario, orbit),
                     [scenario.tether_axial_stiffness_N, scenario.tether_damping_ratio])


def elastic_initial_state(scenario, nu0: float) -> np.ndarray:
    """Start of the controlled deployment in static equilibrium: stretched by the friction
    tension, ``rs0 = r0 (1 + T1 / E S)``, the capsule moving with the payout, ``Vs_r0 = V_r0``."""
    rs0 = scenario.r0_m * (1 + scenario.T1_N / scenario.tether_axial_stiffness_N)
    return np.append(tether.rigid_initial_state(scenario, nu0), [rs0, scenario.Vr0_m_s])


@lru_cache(maxsize=None)
def elastic() -> tether.TetherModel:
    """The elastic tether of this module as a :class:`models.tether.TetherModel`."""
    return tether.TetherModel("elastic", STATE_NAMES, STATE_UNITS, PARAM_NAMES, deployment_dynamics(),
                              locked_dynamics(), locked_tension(),
                              tether.capsule_state_function(_capsule, NX, NP, "elastic_capsule_state"),
                              elastic_parameters, elastic_initial_state)
