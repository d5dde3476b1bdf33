"""Linear least squares with the coefficients' standard errors: the one fitting method of the package."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinearFit:
    """Ordinary least squares y ~ A c: coefficients, standard errors, residuals.

    Standard errors from cov = s^2 (A^T A)^-1 with s^2 = RSS / (n - p); ``residuals``
    are data minus fit.
    """

    names: tuple
    coefficients: np.ndarray
    standard_errors: np.ndarray
    residuals: np.ndarray

    def __post_init__(self) -> None:
        if not len(self.names) == len(self.coefficients) == len(self.standard_errors):
            raise ValueError("names, coefficients and standard_errors must have one entry per term")

    def as_dict(self) -> dict:
        """name -> coefficient."""
        return dict(zip(self.names, self.coefficients))


def least_squares(design: np.ndarray, y: np.ndarray, names) -> LinearFit:
    """Fit y ~ design @ c by numpy's lstsq, with the covariance of the coefficients.

    Parameters
    ----------
    design : (n, p) array
        Columns are the terms (regressors); needs n > p and full column rank.
    y : (n,) array
        Data.
    names : sequence of str
        One name per column.
    """
    design, y = np.asarray(design, dtype=float), np.asarray(y, dtype=float)
    n, p = design.shape
    if not n > p:
        raise ValueError(f"a fit of {p} terms needs more than {p} data points, got {n}")
    if not (np.all(np.isfinite(design)) and np.all(np.isfinite(y))):
        raise ValueError("the fit data must be finite (drop failed cases first)")
    coef, _, rank, _ = np.linalg.lstsq(design, y, rcond=None)
    if rank < p:
        raise ValueError(f"the design matrix has rank {rank} < {p} terms: a term does not vary")
    residuals = y - design @ coef
    s2 = float(residuals @ residuals) / (n - p)
    cov = s2 * np.linalg.inv(design.T @ design)
    return LinearFit(tuple(names), coef, np.sqrt(np.diag(cov)), residuals)
