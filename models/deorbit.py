"""The tether deorbit problem: a scenario on a base orbit, as numbers for the solvers.

A :class:`DeorbitProblem` gathers what the methods in :mod:`ocp` need: the
dynamics (from :mod:`models.tether`), the initial state, the parameter vector,
the friction tension, the capsule's share of the tether length and the entry
interface.  It refuses, naming the value, geometries outside the model's
domain: a base orbit below the interface, or a tether too long for the capsule
to stay above the interface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models import tether
from models.entry import EntryConditions, entry_conditions
from models.orbits import KeplerOrbit
from models.scenario import Scenario


@dataclass(frozen=True)
class DeorbitProblem:
    """Scenario + base orbit + true anomaly at the start of deployment (rad)."""

    scenario: Scenario
    orbit: KeplerOrbit
    nu0: float = 0.0

    def __post_init__(self) -> None:
        s = self.scenario
        perigee_alt_km = (self.orbit.perigee_radius_m - s.earth_radius) / 1e3
        if not self.orbit.perigee_radius_m > s.interface_radius:
            raise ValueError(
                f"orbit perigee altitude {perigee_alt_km:.1f} km must be above the entry "
                f"interface ({s.interface_altitude_km:.1f} km)"
            )
        if not self.orbit.eccentricity < 1:
            raise ValueError(f"eccentricity must be < 1, got {self.orbit.eccentricity}")

    @classmethod
    def circular(cls, scenario: Scenario, altitude_km: float) -> "DeorbitProblem":
        """Circular base orbit at ``altitude_km`` above the scenario's Earth radius."""
        if not np.isfinite(altitude_km) or altitude_km <= scenario.interface_altitude_km:
            raise ValueError(
                f"altitude_km = {altitude_km} must be above the entry interface "
                f"({scenario.interface_altitude_km} km)"
            )
        radius = scenario.earth_radius + altitude_km * 1e3
        return cls(scenario, KeplerOrbit.circular(radius, scenario.mu_earth_m3_s2))

    # --- numbers handed to the solvers ---------------------------------------------
    @property
    def params(self) -> np.ndarray:
        """Parameter vector p = (mu, e, p_orbit, M2) of :mod:`models.tether`."""
        s = self.scenario
        return np.array([s.mu_earth_m3_s2, self.orbit.eccentricity, self.orbit.focal_parameter,
                         s.inverse_reduced_mass])

    @property
    def x0(self) -> np.ndarray:
        """Start of the controlled deployment: on the vertical, length r0, rate V_r0."""
        s = self.scenario
        return np.array([0.0, 0.0, s.r0_m, s.Vr0_m_s, self.nu0])

    @property
    def mean_motion(self) -> float:
        """Mean motion of the base orbit, rad/s: the time scale of the solvers."""
        return float(np.sqrt(self.scenario.mu_earth_m3_s2 / self.orbit.semi_major_axis**3))

    dynamics = staticmethod(tether.deployment_dynamics)
    locked_dynamics = staticmethod(tether.locked_dynamics)
    locked_tension = staticmethod(tether.locked_tension)
    capsule_inertial_state = staticmethod(tether.capsule_inertial_state)

    def release(self, x_cut) -> tuple[float, float, float, EntryConditions]:
        """Capsule cut at state ``x_cut``: (radius m, speed m/s, flight-path angle rad, entry).

        A state that is not finite or already at/below the interface (from a failed
        solve) gives :meth:`EntryConditions.missing` instead of an error.
        """
        s = self.scenario
        radius, speed, gamma = (float(v) for v in self.capsule_inertial_state(
            np.asarray(x_cut, dtype=float).tolist(), self.params.tolist(), s.capsule_fraction))
        if np.isfinite([radius, speed, gamma]).all() and radius > s.interface_radius:
            cond = entry_conditions(radius, speed, gamma, s.mu_earth_m3_s2, s.interface_radius)
        else:
            cond = EntryConditions.missing()
        return radius, speed, gamma, cond

    def max_length(self) -> float:
        """Longest tether whose capsule stays above the interface at perigee, m."""
        s = self.scenario
        return (self.orbit.perigee_radius_m - s.interface_radius) / s.capsule_fraction

    def check_length(self, length_m: float) -> None:
        """Refuse a tether length outside (r0, max_length), naming the range."""
        lo, hi = self.scenario.r0_m, self.max_length()
        if not (np.isfinite(length_m) and lo < length_m < hi):
            raise ValueError(
                f"length_m = {length_m} must lie between r0 ({lo:.0f} m) and the longest "
                f"tether this orbit allows above the interface ({hi:.0f} m)"
            )
