"""Standard errors of ocp.fitting.least_squares on a small sample, where the degrees of freedom matter.

For y = X c + N(0, sigma^2) with n points and p terms, RSS / (n - p) is an unbiased estimate
of sigma^2 (Gauss-Markov; RSS / sigma^2 is chi-square with n - p degrees of freedom), so the
squared standard errors average to sigma^2 diag((X^T X)^-1).  With n = 6, p = 4 dividing by
n instead would make them 3 times too small.
"""

import numpy as np

from ocp.fitting import least_squares


def test_squared_standard_errors_are_unbiased_for_six_points_and_four_terms():
    rng = np.random.default_rng(7)
    k = np.linspace(0.77, 0.94, 6)
    design = np.column_stack([k**3, k**2, k, np.ones_like(k)])
    sigma, draws = 0.05, 4000
    expected = sigma**2 * np.diag(np.linalg.inv(design.T @ design))
    se2 = np.array([least_squares(design, design @ [1.0, 2.0, 3.0, 4.0] + rng.normal(0, sigma, 6),
                                  "abcd").standard_errors ** 2 for _ in range(draws)])
    # the mean of a chi-square(2) / 2 sample of 4000 is within 4 sigma = 4 / sqrt(4000) = 6 %
    np.testing.assert_allclose(se2.mean(axis=0), expected, rtol=0.07)
