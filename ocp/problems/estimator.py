"""The deployer's state estimate: an extended Kalman filter on the rigid tether model.

Sensors (:class:`~ocp.problems.controllers.Sensors`, one sample per control step):

* a **tether exit-angle sensor** at the deployer reads the in-plane angle of the tether
  leaving the reel against the local vertical, ``theta + noise`` (the base's attitude
  known from its own navigation; a straight taut tether makes the exit angle theta);
* the **rate sensor** reads ``V_r + bias + noise``;
* the **length counter** (:class:`ocp.problems.monte_carlo.Counter`) is *not* taken: zeroed at the
  believed r0 it measures payout, whose offset from the true length (the r0 error) no reading can
  reveal, and its drift (0.2 % scale, 10 m per sqrt(km)) is larger than the rate's integral (5 mm/s
  bias: 10 m over the deployment).  Treated as white, it made the filter overconfident in r and
  inconsistent in theta (tests/test_closed_loop.py); the length is predicted from the rate.

Filter state ``z = (theta, V_theta, r, V_r, nu, b, c)`` [rad, rad/s, m, m/s, rad, -, m/s], ``b``
the relative tension bias of the stage flown (the brake delivers ``(1 + b) T``), ``c`` the rate
sensor's bias (a per-run constant).  Prediction over a control step of h s: the model's RK4 step
(:mod:`models.tether`, nominal parameters) under the step's mean brake tension times ``1 + b``,
``b`` a random walk, ``c`` constant; covariance ``F P F^T + Q`` with ``F`` the CasADi Jacobian of
that step.  ``Q`` (per step, diagonal): ``b``'s walk :attr:`EstimatorSettings.bias_walk`; on V_r the
tension noise the model does not know, ``(M2 T sigma_T h)^2`` with ``sigma_T``
:attr:`EstimatorSettings.tension_sigma`; on V_theta ``(accel_theta_rad_s2 h)^2``; none on ``c``.
Update: the two readings ``y = h(z) + v``, ``h(z) = (theta, V_r + c)``, ``H`` its Jacobian (rows
theta and V_r + c: the rate row has the bias column), ``R = diag(sigma_angle^2, sigma_rate^2)`` (the
white noise only, :class:`~ocp.problems.controllers.Sensors`); ``S = H P H^T + R``,
``K = P H^T S^-1``, ``z := z + K (y - h(z))``, ``P := (I - K H) P``, symmetrised.
``b`` starts at 0 with the prior :attr:`EstimatorSettings.bias_prior` (on the T1 stage, 0.02 N, it
is barely observable) and is reset to it at the switch (the stages' biases are independent);
``c`` starts at 0 with the sensor's own bias sigma (``Sensors.rate_bias_m_s``) and is kept through
the switch (one sensor, one run).  On a hold and at the lock the brake holds the reel: V_r := 0,
known (:func:`at_rest`: P's V_r row and column zero, which the locked model's prediction keeps), so
the rate then reads ``c`` plus noise.  ``nu`` is not estimated (the base's orbit is known): it is
predicted with the state, and ``P`` (6 x 6) covers the other six, in the order of :data:`ESTIMATED`.
Under errors k times the 1-sigma ones the filter assumes them (:meth:`EstimatorSettings.scaled`,
``Sensors.scaled``): every covariance scales alike, so the gains and the estimates are the 1-sigma
filter's and only ``P`` follows the errors (at 3x, 60 samples at 400 km, tracking law: theta and V_theta
within 3 sigma in 99.9 % of the steps, against 71 % and 67 % when it assumed 1 sigma).
Every function is SX, built once, usable symbolically or on numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from models.tether import THETA, V_R, V_THETA, R, TetherModel, reel_at_rest
from ocp.integrators import rk4

NZ = 7
BIAS = 5
RATE_BIAS = 6
ESTIMATED = (THETA, V_THETA, R, V_R, BIAS, RATE_BIAS)
"""The entries of z that P covers, in its order."""
NE = len(ESTIMATED)


@dataclass(frozen=True)
class EstimatorSettings:
    """The filter's assumptions (1-sigma).  ``theta_prior_rad``, ``V_theta_prior_rad_s``: the initial
    libration it expects (the dispersion's theta0 and V_theta0 sigmas); ``r_prior_m``, ``V_r_prior_m_s``:
    the start's length and rate; ``bias_prior``, ``bias_walk``: the T2 stage's relative tension bias and
    its walk per step (fractions: 0.01 a step lets b follow the tension noise's 5 % jumps between its
    segments of about 50 steps); ``tension_sigma``: the relative tension noise the model does not carry
    (a fraction); ``accel_theta_rad_s2``: unmodelled angular acceleration.  The rate bias's prior is the
    sensor's (:meth:`prior`)."""

    theta_prior_rad: float = 0.0175
    V_theta_prior_rad_s: float = 3e-5
    r_prior_m: float = 50.0
    V_r_prior_m_s: float = 0.05
    bias_prior: float = 0.1
    bias_walk: float = 0.01
    tension_sigma: float = 0.07
    accel_theta_rad_s2: float = 1e-9

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"EstimatorSettings.{f.name} must be finite and >= 0, got {value}")

    def scaled(self, factor: float) -> "EstimatorSettings":
        """The assumptions for errors ``factor`` times the 1-sigma ones (the stress cases: 3): every sigma
        times ``factor`` (with the sensors' scaled alike every covariance is, so the Kalman gains, and the
        estimates, are those of the 1-sigma filter; its covariance is the one that matches the errors)."""
        return EstimatorSettings(*(factor * getattr(self, f.name) for f in fields(self)))

    def prior(self, sensors) -> np.ndarray:
        """The initial covariance, the rate bias's variance that of ``sensors`` (``rate_bias_m_s``)."""
        return np.diag([self.theta_prior_rad**2, self.V_theta_prior_rad_s**2, self.r_prior_m**2,
                        self.V_r_prior_m_s**2, self.bias_prior**2, sensors.rate_bias_m_s**2])


@lru_cache(maxsize=None)
def predict(model: TetherModel) -> ca.Function:
    """(z, P, T, p, h, q_bias) -> (z, P): one step's prediction (module doc); ``q_bias`` b's variance per
    step, ``p`` the model's nominal parameters (M2 = p[3])."""
    z, P = ca.SX.sym("z", NZ), ca.SX.sym("P", NE, NE)
    u, p, h, qb = ca.SX.sym("T"), ca.SX.sym("p", model.n_params), ca.SX.sym("h"), ca.SX.sym("qb")
    p_b = ca.vertcat(p[0], p[1], p[2], p[3] * (1 + z[BIAS]))
    zf = ca.vertcat(rk4(model.deployment, 1)(z[:5], u, p_b, h)[0], z[BIAS], z[RATE_BIAS])
    e = list(ESTIMATED)
    F = ca.jacobian(zf[e], z)[:, e]
    return ca.Function(f"ekf_predict_{model.name}", [z, P, u, p, h, qb], [zf, F @ P @ F.T],
                       ["z", "P", "T", "p", "h", "qb"], ["zf", "Pf"])


def process_noise(settings: EstimatorSettings, tension, m2, h, qb):
    """Q of one step (module doc), symbolic or numeric."""
    q = [0, (settings.accel_theta_rad_s2 * h) ** 2, 0, (m2 * tension * settings.tension_sigma * h) ** 2, qb,
         0]
    return ca.diag(ca.vertcat(*q))


def readings(z):
    """h(z): what the exit-angle and rate sensors read without their noise, (theta, V_r + c) (module doc)."""
    return ca.vertcat(z[THETA], z[V_R] + z[RATE_BIAS])


@lru_cache(maxsize=None)
def update() -> ca.Function:
    """(z, P, y, R) -> (z, P, innovation): the update on y, the (theta, V_r) readings, R their white noise's
    variances (module doc)."""
    z, P, y, Rv = ca.SX.sym("z", NZ), ca.SX.sym("P", NE, NE), ca.SX.sym("y", 2), ca.SX.sym("R", 2)
    H = ca.jacobian(readings(z), z)[:, list(ESTIMATED)]
    S = H @ P @ H.T + ca.diag(Rv)
    K = P @ H.T @ ca.inv(S)
    nu = y - readings(z)
    P_new = P - K @ H @ P
    dz = ca.SX.zeros(NZ)
    dz[list(ESTIMATED)] = K @ nu
    return ca.Function("ekf_update", [z, P, y, Rv], [z + dz, 0.5 * (P_new + P_new.T), nu],
                       ["z", "P", "y", "R"], ["z_f", "P_f", "innovation"])


def switch_reset(z, P, settings: EstimatorSettings):
    """At the T1 -> T2 switch: b := 0 with the prior variance, uncorrelated with the rest; the rate bias c
    and its correlations kept (the same sensor)."""
    b = ESTIMATED.index(BIAS)
    keep = ca.DM.eye(NE)
    keep[b, b] = 0
    P = keep @ P @ keep
    P[b, b] = settings.bias_prior**2
    return ca.vertcat(z[:BIAS], 0, z[BIAS + 1:]), P


def at_rest(z, P):
    """The reel held or locked: V_r = 0, known (its row and column of P zero; the locked model keeps them
    so), so that the rate reading then measures c alone."""
    v = ESTIMATED.index(V_R)
    keep = ca.DM.eye(NE)
    keep[v, v] = 0
    return reel_at_rest(z), keep @ P @ keep


def measurement_variances(sensors) -> np.ndarray:
    """R's diagonal for (theta, V_r): the readings' white noise (module doc; the rate bias is the state c)."""
    return np.array([sensors.angle_noise_rad**2, sensors.rate_noise_m_s**2])
