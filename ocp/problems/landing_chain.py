"""Cut -> interface -> ground for relay solutions: landing points, their footprint, a landing-point design.

The planar cut state of :mod:`ocp.problems.release` (the rigid tether's
``(theta, V_theta, r, V_r, nu)``) is put in space by
:class:`models.orientation.OrbitOrientation`: the capsule's angle ahead of the base's radius
vector is ``delta = atan2(-s r sin theta, R(nu) - s r cos theta)`` (the capsule at ``s rho``
from the centre of mass, :func:`models.tether.capsule_inertial_state`), its argument of latitude
``u0 + nu - nu0 + delta``, and the Earth has turned by omega t_cut since the start of deployment.
From there :func:`ocp.problems.descent_march.descend` marches every sample to the ground at once.

* :func:`land` : the landing of the nominal program and of any number of perturbed ones.  The
  perturbed cut states are the open-loop chain's of :mod:`ocp.problems.monte_carlo` (its law, lock
  rule and errors: one chain for the entry statistics and the footprint).
* :func:`design` : the tether length L (the relay BVP re-solved inside: unknowns T2, t1, t2, ts, L)
  or the cut time (the swing lengthened by dt) that puts the landing on a target, by the
  package's root finder (:class:`ocp.roots.RootSolver`) on the whole chain, the descent
  included (a fixed number of steps, :func:`ocp.problems.descent_march.chunk_function`).  The
  residual is the landing's along-track distance from the target, in 10 km.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from models import descent as dm
from models.orientation import OrbitOrientation
from models.tether import NU, THETA, R
from ocp.problems import descent_march as dd
from ocp.problems import monte_carlo as dp

ALONG_SCALE = 1e4
"""Unit of the design residual, m."""


@dataclass(frozen=True)
class LandingSetup:
    """Everything after the cut: capsule, atmosphere, Earth, the orbit's orientation, the march's steps."""

    capsule: dm.Capsule
    atmosphere: dm.Atmosphere = field(default_factory=dm.Atmosphere)
    earth: dm.EarthModel = field(default_factory=dm.EarthModel)
    orientation: OrbitOrientation = field(default_factory=OrbitOrientation)
    options: dd.DescentOptions = field(default_factory=dd.DescentOptions)
    drag_on_coast: bool = True
    mass_from_tether: bool = True
    """True: the body that descends is the one that hung on the tether (its mass from the tether's
    reduced mass, per sample); False: ``capsule.mass_kg`` (YES2 released Fotino, 6 kg, from MASS)."""

    @property
    def cd_table(self) -> tuple:
        return tuple(map(tuple, np.asarray(self.capsule.cd_table, dtype=float)))


def _check_rigid(problem) -> None:
    if problem.model.name != "rigid":
        raise ValueError(f"the landing chain takes the rigid tether, got {problem.model.name!r}")


@lru_cache(maxsize=None)
def cut_to_eci(orientation: OrbitOrientation) -> ca.Function:
    """``(x_cut, p, s, nu0) -> (r, v)`` in ECI of the capsule cut at tether state x_cut (rigid model)."""
    from models import tether

    x, p, s, nu0 = ca.SX.sym("x", 5), ca.SX.sym("p", 4), ca.SX.sym("s"), ca.SX.sym("nu0")
    radius, speed, gamma = tether.capsule_inertial_state(x, p, s)
    base = p[2] / (1 + p[1] * ca.cos(x[NU]))
    delta = ca.atan2(-s * x[R] * ca.sin(x[THETA]), base - s * x[R] * ca.cos(x[THETA]))
    u = orientation.argument_of_latitude + x[NU] - nu0 + delta
    return ca.Function("cut_to_eci", [x, p, s, nu0], [orientation.eci_expr(radius, speed, gamma, u)],
                       ["x", "p", "s", "nu0"], ["X"])


@dataclass(frozen=True)
class Landings:
    """Landings of a set of samples (row 0 the nominal when made by :func:`land`); SI, degrees at the edges.

    status : per sample, 'landed', 'max_steps', 'nonfinite' or 'no_entry' (perigee above the interface).
    """

    status: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    time_from_cut_s: np.ndarray
    downrange_km: np.ndarray
    peak_g: np.ndarray
    peak_heat_flux_W_m2: np.ndarray
    heat_load_J_m2: np.ndarray
    parachute_mach: np.ndarray
    parachute_altitude_m: np.ndarray
    parachute_peak_g: np.ndarray
    impact_speed_m_s: np.ndarray
    inertial_downrange_to_interface_deg: np.ndarray
    time_to_interface_s: np.ndarray
    cut_time_s: np.ndarray
    landing_ecef_m: np.ndarray
    steps: np.ndarray
    wall_time_s: float

    def record(self, i: int = 0) -> dict:
        """Sample i as a flat dict."""
        keys = ("status", "latitude_deg", "longitude_deg", "time_from_cut_s", "downrange_km", "peak_g",
                "peak_heat_flux_W_m2", "heat_load_J_m2", "parachute_mach", "parachute_altitude_m",
                "parachute_peak_g", "impact_speed_m_s", "cut_time_s")
        return {k: (str(getattr(self, k)[i]) if k == "status" else float(getattr(self, k)[i])) for k in keys}


def descent_parameters(setup: LandingSetup, mass_kg) -> np.ndarray:
    """Descent parameter rows (n x 11) for capsule masses ``mass_kg`` (array)."""
    base = dm.parameters(setup.earth, setup.capsule, 1.0 if setup.drag_on_coast else 0.0)
    p = np.tile(base, (np.size(mass_kg), 1))
    p[:, dm.PARAM_NAMES.index("mass")] = mass_kg
    return p


def land_cut_states(x_cut, p_tether, s, nu0, t_cut, setup: LandingSetup, *, native=True) -> Landings:
    """Descend from tether cut states (rows of x_cut, p_tether; arrays s, t_cut; scalar nu0)."""
    x_cut, p_tether = np.atleast_2d(x_cut), np.atleast_2d(p_tether)
    n = x_cut.shape[0]
    s, t_cut = np.broadcast_to(s, (n,)).astype(float), np.broadcast_to(t_cut, (n,)).astype(float)
    eci = np.asarray(cut_to_eci(setup.orientation).map(n)(x_cut.T, p_tether.T, s, np.full(n, nu0))).T
    mass = _capsule_mass(p_tether[:, 3], s) if setup.mass_from_tether else np.full(n, setup.capsule.mass_kg)
    return land_eci_states(eci, mass, t_cut, setup, native=native)


def land_eci_states(eci, mass_kg, t_cut, setup: LandingSetup, *, native=True) -> Landings:
    """Descend from ECI cut states (rows ``(r, v)``, m and m/s, in the frame of ``setup.orientation``) of
    capsules of ``mass_kg`` (array) cut ``t_cut`` (s, array) after the start of deployment."""
    result = dd.descend(eci, descent_parameters(setup, mass_kg), setup.capsule, setup.atmosphere,
                        setup.options, native=native)
    omega, o = setup.earth.rotation, setup.orientation
    t_land = t_cut + result.time_s
    ecef = o.to_ecef(result.x_land[:, dm.X_R], t_land, omega)
    cut_ecef = o.to_ecef(eci[:, :3], t_cut, omega)
    lon = o.longitude(result.x_land[:, dm.X_R], t_land, omega)
    cosang = _cosine(ecef, cut_ecef)
    cos_if = _cosine(result.x_interface[:, dm.X_R], eci[:, :3])
    v_rel = result.x_land[:, dm.X_V] - omega * np.cross([0.0, 0.0, 1.0], result.x_land[:, dm.X_R])
    return Landings(result.status, np.degrees(result.latitude), np.degrees(lon), result.time_s,
                    setup.earth.equatorial_radius * np.arccos(np.clip(cosang, -1, 1)) / 1e3, result.peak_g,
                    result.peak_heat_flux_W_m2, result.heat_load_J_m2, result.parachute_mach,
                    result.parachute_altitude_m, result.parachute_peak_g, np.linalg.norm(v_rel, axis=1),
                    np.degrees(np.arccos(np.clip(cos_if, -1, 1))), result.x_interface[:, dm.X_T], t_cut, ecef,
                    result.steps, result.wall_time_s)


def _cosine(a, b):
    """Cosine of the angle between rows of a and b."""
    return np.sum(a * b, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)


def _capsule_mass(inverse_reduced_mass, s):
    """Capsule mass from M2 = 1/m + 1/M and s = M / (M + m): m = 1 / (M2 s), kg."""
    return 1.0 / (np.asarray(inverse_reduced_mass) * np.asarray(s))


def land(problem, sol, setup: LandingSetup, perturbations=None, *, steps_per_phase: int = 60,
         native=True) -> Landings:
    """Landings of the nominal program (row 0) and of each perturbation row (``dispersion`` layout)."""
    _check_rigid(problem)
    if not sol.converged:
        raise ValueError(f"the relay solution did not converge ({sol.reason}): no cut state to land")
    d = np.zeros((1, dp.N_PERTURBATION))
    if perturbations is not None:
        d = np.vstack([d, np.atleast_2d(perturbations)])
    cut = _cut(problem, sol, d, steps_per_phase)
    landings = land_cut_states(cut["x_cut"], cut["p"], cut["s"], problem.nu0, cut["t_cut"], setup,
                               native=native)
    no_entry = cut["cos_gamma_e"] >= 1
    return _replace_status(landings, np.where(no_entry, "no_entry", landings.status))


def _cut(problem, sol, d: np.ndarray, steps_per_phase: int) -> dict:
    """The cut of every perturbation row: the dispersion chain's own (its law, its lock rule)."""
    return dp.run_chain(problem.model, d, dp.nominal_vector(problem, sol, steps_per_phase), steps_per_phase,
                        law=sol.law)


def ground_track(problem, sol, setup: LandingSetup, every: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Geodetic latitude and longitude (deg) of the nominal capsule from the cut to the ground."""
    cut = _cut(problem, sol, np.zeros((1, dp.N_PERTURBATION)), 60)
    x_cut, p, s, t_cut = (np.asarray(cut[k])[0] for k in ("x_cut", "p", "s", "t_cut"))
    eci = np.asarray(cut_to_eci(setup.orientation)(x_cut, p, s, problem.nu0)).ravel()
    p_d = descent_parameters(setup, _capsule_mass(p[3], s))[0]
    states = dd.trajectory(eci, p_d, setup.capsule, setup.atmosphere, setup.options, every)
    t = t_cut + states[:, dm.X_T]
    ecef = setup.orientation.to_ecef(states[:, dm.X_R], t, setup.earth.rotation)
    lat, _ = dm.geodetic(*ecef.T, setup.earth.equatorial_radius, setup.earth.flattening)
    return np.degrees(lat), np.degrees(np.arctan2(ecef[:, 1], ecef[:, 0]))


def _replace_status(landings: Landings, status) -> Landings:
    from dataclasses import replace
    return replace(landings, status=np.asarray(status))
