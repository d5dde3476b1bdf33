"""Keplerian base orbits and two-body helpers.

The tether system's centre of mass moves on an unperturbed Kepler orbit
(Ishkov & Sheynikov 2009, section 1.1).  The orbit is given by its perigee and
apogee radii; a circular orbit has both equal.  With the focal parameter
``p = a (1 - e^2)`` and ``k = 1 + e cos(nu)``:

.. math::

    R = p / k, \\qquad \\dot R = \\sqrt{\\mu / p}\\, e \\sin\\nu, \\qquad
    \\omega = \\dot\\nu = \\sqrt{\\mu / p^3}\\, k^2, \\qquad
    \\mu / R^3 = \\omega^2 / k .

All functions accept floats or CasADi symbols (they use only ``casadi`` math).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class KeplerOrbit:
    """Base (centre-of-mass) orbit, SI.

    Parameters
    ----------
    perigee_radius_m, apogee_radius_m : float
        Radii of perigee and apogee, m; equal for a circular orbit.
    mu : float
        Gravitational parameter, m^3/s^2.
    """

    perigee_radius_m: float
    apogee_radius_m: float
    mu: float

    def __post_init__(self) -> None:
        if not self.mu > 0:
            raise ValueError(f"mu must be > 0 m^3/s^2, got {self.mu}")
        if not self.perigee_radius_m > 0:
            raise ValueError(f"perigee radius must be > 0 m, got {self.perigee_radius_m}")
        if self.apogee_radius_m < self.perigee_radius_m:
            raise ValueError(
                f"apogee radius ({self.apogee_radius_m} m) must be >= perigee radius "
                f"({self.perigee_radius_m} m)"
            )

    @classmethod
    def circular(cls, radius_m: float, mu: float) -> "KeplerOrbit":
        """Circular orbit of the given radius, m."""
        return cls(radius_m, radius_m, mu)

    @property
    def semi_major_axis(self) -> float:
        """Semi-major axis a, m."""
        return 0.5 * (self.perigee_radius_m + self.apogee_radius_m)

    @property
    def eccentricity(self) -> float:
        """Eccentricity e, 0 <= e < 1."""
        return (self.apogee_radius_m - self.perigee_radius_m) / (
            self.apogee_radius_m + self.perigee_radius_m
        )

    @property
    def focal_parameter(self) -> float:
        """Focal parameter (semi-latus rectum) p = a (1 - e^2), m."""
        return 2.0 * self.perigee_radius_m * self.apogee_radius_m / (
            self.perigee_radius_m + self.apogee_radius_m
        )

    @property
    def period(self) -> float:
        """Orbital period, s."""
        return 2.0 * np.pi * np.sqrt(self.semi_major_axis**3 / self.mu)


def radius(nu, e, p):
    """Orbit radius R(nu) = p / (1 + e cos nu), m."""
    return p / (1 + e * ca.cos(nu))


def orbital_rate(nu, e, p, mu):
    """Angular rate omega = d(nu)/dt = sqrt(mu/p^3) (1 + e cos nu)^2, rad/s."""
    return ca.sqrt(mu / p**3) * (1 + e * ca.cos(nu)) ** 2


def radial_speed(nu, e, p, mu):
    """Radial speed dR/dt = sqrt(mu/p) e sin nu, m/s."""
    return ca.sqrt(mu / p) * e * ca.sin(nu)

