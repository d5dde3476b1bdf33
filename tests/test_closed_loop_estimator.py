"""The closed loop's extended Kalman filter (ocp.problems.estimator) on the yes2 mission: its rate-bias state.

The rate sensor's bias is a per-run constant (Sensors.rate_bias_m_s, 5 mm/s); treated as white noise in R
the filter's theta error was within its 3-sigma in 91 % (third stage) and 75 % (last) of the steps.  As a
state observed through the rate reading, references: the filter's own covariance (consistency), the
sampled true bias (convergence) and a known answer, the batch estimate of a constant from the hold's
readings.

Samples: the first 200 of the closed_loop study's yes2 cell (its seed, case 0, the mission's own errors;
sample rows do not depend on n), tracking law, compiled loop.  200 samples give about 43 000 estimated
steps per stage (216 a sample); the steps within a sample are correlated, so the sample is the unit:
on 1000 samples every stage's fraction is 0.9969 or above (bootstrap 95 % lower bounds 0.994 and above),
and these 200, the worst fraction 0.9921 (theta, last stage), are the study's own.
"""

import numpy as np
import pytest

from ocp.problems import closed_loop_compiled as cc
from ocp.problems import closed_loop_nominal as cln
from ocp.problems import mission as missions
from ocp.problems.controllers import Actuator, Sensors
from ocp.problems.monte_carlo import sample
from ocp.problems.relay import solve_relay

STEPS = 216  # the closed_loop study's grid (its compiled function is shared)
N = 200


@pytest.fixture(scope="module")
def yes2_run():
    mission = missions.load("yes2")
    problem = mission.problem()
    sol = solve_relay(problem, mission.length_m, law=mission.law)
    assert sol.converged, sol.reason
    nom = cln.nominal(problem, sol, 10.0, steps=STEPS)
    d = sample(N, mission.monte_carlo.seed, 0, mission.errors)
    s = cln.sensor_noise(N, mission.monte_carlo.seed, 0, Sensors(), nom)
    return nom, s, cc.evaluate(nom, "tracking", Actuator(), d, s)


def test_the_filter_is_consistent_on_yes2_in_every_stage(yes2_run):
    """theta and V_theta errors within the filter's 3-sigma in at least 99 % of each stage's estimated steps
    (measured: 0.9921 to 0.9979 for theta, 0.9976 to 1 for V_theta)."""
    nom, _, out = yes2_run
    K, active = nom.steps, out["active"] > 0
    for name in ("theta", "V_theta"):
        inside = np.abs(out[f"{name}_error"]) <= 3 * out[f"{name}_sigma"]
        for i in range(nom.stages):
            rows = slice(i * K, (i + 1) * K if i < nom.stages - 1 else None)
            assert inside[rows][active[rows]].mean() >= 0.99, (name, i)


def test_the_rate_bias_estimate_converges_to_the_runs_bias(yes2_run):
    """At the lock the estimate's error is within its 3-sigma in 99 % of the samples (measured 100 %), its
    spread is the filter's sigma (rms error / rms sigma measured 1.04; 0.8 to 1.25 allowed, the rms of 200
    samples is good to about 5 %), and the sigma is at most the known answer for the hold: there the reel is
    held (V_r = 0, known) and the K rate readings are c plus white noise, so a constant with the sensor's
    prior sigma_c and K readings of sigma_n has the posterior 1 / sqrt(1 / sigma_c^2 + K / sigma_n^2)
    (0.674 mm/s; more readings only shrink it; measured 0.651 mm/s at the lock).  With the bias as white
    noise in R the sigma exceeds that bound, without H's bias column it stays at the prior."""
    nom, s, out = yes2_run
    sensors = Sensors()
    err, sigma = out["rate_bias_estimate"] - s[:, 0], out["rate_bias_sigma"]
    assert np.std(s[:, 0]) > 0.8 * sensors.rate_bias_m_s  # the runs do carry a bias
    assert np.mean(np.abs(err) <= 3 * sigma) >= 0.99
    assert 0.8 <= np.sqrt(np.mean(err**2) / np.mean(sigma**2)) <= 1.25
    hold = [i for i, stage in enumerate(nom.plan) if stage.hold]
    assert len(hold) == 1
    bound = (1 / sensors.rate_bias_m_s**2 + nom.steps / sensors.rate_noise_m_s**2) ** -0.5
    assert sigma.max() <= bound


def test_the_update_is_the_kalman_update_with_the_bias_column():
    """Against the textbook update written out here: H = [[1 0 0 0 0 0], [0 0 0 1 0 1]] on (theta, V_theta,
    r, V_r, b, c), R the white noise only; a switch keeps c and its correlations, a hold zeroes V_r's."""
    from ocp.problems import estimator as ekf

    rng = np.random.default_rng(3)
    a = rng.standard_normal((ekf.NE, ekf.NE))
    P = a @ a.T + 0.1 * np.eye(ekf.NE)
    z, y = rng.standard_normal(ekf.NZ), rng.standard_normal(2)
    R = ekf.measurement_variances(Sensors())
    assert np.allclose(R, [Sensors().angle_noise_rad**2, Sensors().rate_noise_m_s**2], rtol=0, atol=0)
    H = np.array([[1.0, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 1]])
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.diag(R))
    zf, Pf, nu = (np.asarray(v) for v in ekf.update()(z, P, y, R))
    np.testing.assert_allclose(nu.ravel(), y - [z[0], z[3] + z[6]], rtol=0, atol=1e-14)
    expected = z.copy()
    expected[[0, 1, 2, 3, 5, 6]] += K @ (y - [z[0], z[3] + z[6]])
    np.testing.assert_allclose(zf.ravel(), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Pf, (np.eye(ekf.NE) - K @ H) @ P, rtol=1e-10, atol=1e-12)
    zs, Ps = (np.asarray(v) for v in ekf.switch_reset(z, P, ekf.EstimatorSettings()))
    rest = [0, 1, 2, 3, 5]  # P's rows but b's (4)
    assert zs[5, 0] == 0 and zs[6, 0] == z[6] and Ps[4, 4] == ekf.EstimatorSettings().bias_prior**2
    assert not Ps[4, rest].any() and not Ps[rest, 4].any()
    np.testing.assert_array_equal(Ps[np.ix_(rest, rest)], P[np.ix_(rest, rest)])
    zh, Ph = (np.asarray(v) for v in ekf.at_rest(z, P))
    assert zh[3, 0] == 0 and not Ph[3].any() and not Ph[:, 3].any() and Ph[5, 5] == P[5, 5]
