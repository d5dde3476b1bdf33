"""The released capsule's flight to the entry interface, exact and as printed.

Exact: after the cut the capsule moves on a two-body (Kepler) orbit, so its
state at the interface radius follows in closed form from the energy and
angular-momentum integrals (no atmosphere above the interface):

.. math::

    h = r v \\cos\\gamma, \\quad \\varepsilon = v^2/2 - \\mu / r, \\quad
    v_e = \\sqrt{2 (\\varepsilon + \\mu / r_e)}, \\quad
    \\cos\\gamma_e = h / (r_e v_e), \\quad \\gamma_e < 0 .

Time and downrange to the interface come from Kepler's equation.  The paper's
analytic chain, eqs. (7)-(11) of Ishkov & Sheynikov 2009, is in
:mod:`models.ishkov2009` (:func:`~models.ishkov2009.paper_entry`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np


def entry_cosine(radius, speed, gamma, mu, interface_radius):
    """cos of the flight-path angle at the interface, h / (r_e v_e) (float or symbolic).

    A value above 1 means the orbit's perigee lies above the interface.
    """
    h = radius * speed * ca.cos(gamma)
    energy = 0.5 * speed**2 - mu / radius
    v_e = ca.sqrt(2 * (energy + mu / interface_radius))
    return h / (interface_radius * v_e)


@dataclass(frozen=True)
class EntryConditions:
    """Capsule at the entry interface after release (SI; angles in rad).

    ``reaches`` is False when the perigee is above the interface; then the
    interface quantities are NaN and ``perigee_radius`` says by how much it misses.
    """

    reaches: bool
    flight_path_angle: float
    speed: float
    time_to_interface: float
    downrange_angle: float
    perigee_radius: float
    apogee_radius: float

    @classmethod
    def missing(cls) -> "EntryConditions":
        """No usable release state (a failed solve): nothing reaches the interface."""
        nan = float("nan")
        return cls(False, nan, nan, nan, nan, nan, nan)

    @property
    def flight_path_angle_deg(self) -> float:
        """Flight-path angle at the interface, deg (negative: descending)."""
        return float(np.degrees(self.flight_path_angle))


def entry_conditions(radius, speed, gamma, mu, interface_radius) -> EntryConditions:
    """Two-body propagation of a released capsule to the interface radius.

    Parameters
    ----------
    radius : float
        Geocentric radius at release, m.
    speed : float
        Inertial speed at release, m/s.
    gamma : float
        Flight-path angle at release, rad (positive climbing).
    mu : float
        Gravitational parameter, m^3/s^2.
    interface_radius : float
        Radius of the entry interface, m (must be below the release radius).
    """
    if not interface_radius < radius:
        raise ValueError(
            f"the release radius ({radius:.1f} m) must be above the interface ({interface_radius:.1f} m)"
        )
    h = radius * speed * np.cos(gamma)
    energy = 0.5 * speed**2 - mu / radius
    p = h**2 / mu
    ecc = np.sqrt(max(0.0, 1.0 + 2.0 * energy * h**2 / mu**2))
    r_p = p / (1 + ecc)
    r_a = p / (1 - ecc) if ecc < 1 else np.inf
    if r_p >= interface_radius or ecc >= 1:
        missed = EntryConditions.missing()
        return EntryConditions(False, *dataclasses.astuple(missed)[1:5], float(r_p), float(r_a))
    v_e = np.sqrt(2 * (energy + mu / interface_radius))
    gamma_e = -np.arccos(min(1.0, h / (interface_radius * v_e)))
    # true anomalies: at release from the radial-speed sign, at entry on the descending branch
    f0 = np.arctan2(h * speed * np.sin(gamma) / mu, p / radius - 1)
    fe = 2 * np.pi - np.arccos(np.clip((p / interface_radius - 1) / ecc, -1.0, 1.0))
    f0 = np.mod(f0, 2 * np.pi)
    downrange = np.mod(fe - f0, 2 * np.pi)
    a = p / (1 - ecc**2)
    mean_motion = np.sqrt(mu / a**3)

    def mean_anomaly(f):
        ecc_anomaly = 2 * np.arctan2(np.sqrt(1 - ecc) * np.sin(f / 2), np.sqrt(1 + ecc) * np.cos(f / 2))
        return ecc_anomaly - ecc * np.sin(ecc_anomaly)

    dt = np.mod(mean_anomaly(fe) - mean_anomaly(f0), 2 * np.pi) / mean_motion
    return EntryConditions(True, float(gamma_e), float(v_e), float(dt), float(downrange), float(r_p),
                           float(r_a))
