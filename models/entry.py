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


# --- how a printed entry angle may have been measured (issue 15; all readings off by default) ----
WGS84_FLATTENING = 1.0 / 298.257223563
"""WGS-84 flattening f = (a - b) / a."""

EARTH_ROTATION_RAD_S = 7.292115e-5
"""Earth's sidereal rotation rate, rad/s (WGS-84)."""


def ellipsoid_radius(equatorial_radius, flattening, latitude):
    """Geocentric radius of the ellipsoid (a, f) at geocentric latitude ``latitude`` (rad), m.

    r = a b / sqrt((b cos phi)^2 + (a sin phi)^2), b = a (1 - f); f = 0 is the sphere.
    """
    a = equatorial_radius
    b = a * (1.0 - flattening)
    return a * b / np.sqrt((b * np.cos(latitude)) ** 2 + (a * np.sin(latitude)) ** 2)


def geodetic_minus_geocentric(flattening, latitude):
    """Geodetic minus geocentric latitude at geocentric latitude ``latitude`` (rad), rad.

    tan(phi_d) = tan(phi_c) / (1 - f)^2 on the ellipsoid's surface; at most 0.192 deg (WGS-84, 45 deg).
    """
    return np.arctan(np.tan(latitude) / (1.0 - flattening) ** 2) - latitude


@dataclass(frozen=True)
class EntryReading:
    """How an entry angle and speed are read off the capsule's inertial state at the interface.

    The default (all zero) is the package's reading: inertial flight-path angle and speed,
    geocentric horizontal, spherical interface ``interface_altitude`` above the equatorial radius.

    earth_rotation : rad/s
        Rate of the atmosphere's rotation; the angle and speed relative to it use
        v_rel = v - omega x r.  On an orbit of inclination i, at geocentric latitude phi, the
        atmosphere moves omega r cos(i) along track and omega r sqrt(cos^2 phi - cos^2 i) across.
    inclination, latitude : rad
        The orbit's inclination and the entry point's geocentric latitude (|phi| <= min(i, pi - i)).
    flattening :
        Earth's flattening: the interface lies ``interface_altitude`` above the ellipsoid at ``latitude``.
    geodetic :
        Angle measured from the ellipsoid's horizontal (tilted by phi_d - phi_c), heading toward the
        equator (the branch that steepens the angle): sin g_d = sin g cos d - cos g |cos A| sin d,
        with the heading's meridian share |cos A| = sqrt(1 - (cos i / cos phi)^2).
    """

    earth_rotation: float = 0.0
    inclination: float = 0.0
    latitude: float = 0.0
    flattening: float = 0.0
    geodetic: bool = False

    def __post_init__(self) -> None:
        if self.earth_rotation or self.geodetic:
            if np.cos(self.latitude) ** 2 < np.cos(self.inclination) ** 2 - 1e-12:
                raise ValueError(
                    f"entry latitude {np.degrees(self.latitude):.3f} deg is not reached by an orbit of "
                    f"inclination {np.degrees(self.inclination):.3f} deg")

    @classmethod
    def from_scenario(cls, scenario) -> "EntryReading":
        """The reading a :class:`models.scenario.Scenario` selects (its entry-reading keys)."""
        return cls(scenario.earth_rotation_rad_s, np.radians(scenario.orbit_inclination_deg),
                   np.radians(scenario.entry_latitude_deg), scenario.earth_flattening,
                   bool(scenario.entry_angle_geodetic))

    def interface_radius(self, equatorial_radius: float, interface_altitude: float) -> float:
        """Geocentric radius of the interface at the entry latitude, m."""
        return float(ellipsoid_radius(equatorial_radius, self.flattening, self.latitude) + interface_altitude)

    def _cross_share(self) -> float:
        """sqrt(cos^2 phi - cos^2 i): the across-track share of the ground's rotation (and of the heading)."""
        return float(np.sqrt(max(0.0, np.cos(self.latitude) ** 2 - np.cos(self.inclination) ** 2)))

    def read(self, cond: EntryConditions, interface_radius: float) -> tuple[float, float]:
        """(flight-path angle rad, speed m/s) of ``cond`` under this reading (NaN if it does not reach)."""
        if not cond.reaches:
            return float("nan"), float("nan")
        v, g = cond.speed, cond.flight_path_angle
        v_r, v_h = v * np.sin(g), v * np.cos(g)
        ground = self.earth_rotation * interface_radius
        along, across = v_h - ground * np.cos(self.inclination), ground * self._cross_share()
        h_rel = np.hypot(along, across)
        gamma, speed = np.arctan2(v_r, h_rel), np.hypot(v_r, h_rel)
        if self.geodetic:
            d = geodetic_minus_geocentric(self.flattening, self.latitude)
            meridian = self._cross_share() / max(np.cos(self.latitude), 1e-12)
            gamma = np.arcsin(np.sin(gamma) * np.cos(d) - np.cos(gamma) * meridian * abs(np.sin(d)))
        return float(gamma), float(speed)
