"""The printed data and formulas of Ishkov & Sheynikov (2009), in one place.

Table 1, the fits (7), (12) and (13) of section 1.5, the acceptable entry band of
section 1.3 and the analytic entry chain (7)-(11) of sections 1.3 and 1.5, as the
paper prints them (SI inside; the names say where a unit is not SI).  Studies
compare the package's exact results with these; nothing here is computed by the
package's solvers.

References
----------
Ishkov S.A., Sheynikov I.V. Determination of the parameters of an orbital tether
system for the descent of small capsules from orbit.  Izvestiya of the Samara
Scientific Center RAS, 2009.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

TABLE1 = pd.DataFrame(
    [(32000, 250, 25500, 1.60050, -1.51100, 7.7793),
     (29000, 300, 22993, 0.94242, -1.51800, 7.8221),
     (29500, 350, 22416, 0.92293, -1.51630, 7.8502),
     (31200, 400, 26034, 1.50370, -1.50070, 7.8731),
     (36900, 500, 34750, 1.22620, -1.50360, 7.9096)],
    columns=["length_m", "altitude_km", "r_n_m", "T2_N", "entry_angle_deg", "entry_speed_km_s"],
)
"""Table 1: (L m, orbit altitude km, r_n m, T2 N, entry angle deg, entry speed km/s)."""

CALIBRATION_ROW = 3
"""The 400 km row: the default scenario is calibrated on it (fits (12)-(13) centre on 400 km)."""

ACCEPTABLE_BAND_DEG = (-1.8, -1.3)
"""Acceptable entry angles for small capsules, deg (section 1.3)."""

PRINTED_FITS = {
    "7": {"a_deg_per_m": -0.0005887, "b_deg": -39.072},
    "12": {"c2_N": 72.451, "c1_N": -113.23, "c0_N": 45.217},
    "13": {"c2_N": 72.451, "c1_N": -113.23, "cR_N_per_km": -0.000623, "c0_N": 45.45},
}
"""The printed coefficients of section 1.5, eqs. (7), (12), (13); R_op in (13) read as altitude in km."""

CLAIMED_ACCURACY = {"7": "max 0.5 % of theta_max", "12": "not stated", "13": "+0.04 / -0.06 N"}
"""The accuracy each fit claims (section 1.5)."""


def theta_max_fit_deg(length_m):
    """Fit (7) of section 1.5: theta_max = a L + b, deg (L in m; coefficients :data:`PRINTED_FITS`).

    Claimed within 0.5 % of the boundary-value results for 250-550 km and L = 25-37 km.
    """
    c = PRINTED_FITS["7"]
    return c["a_deg_per_m"] * np.asarray(length_m, dtype=float) + c["b_deg"]


def tension_fit_N(k, altitude_km=None):
    """Fit (12) T2(k) at 400 km, or with ``altitude_km`` fit (13) T2(k, R_op), N (k dimensionless)."""
    k = np.asarray(k, dtype=float)
    if altitude_km is None:
        c = PRINTED_FITS["12"]
        return c["c2_N"] * k**2 + c["c1_N"] * k + c["c0_N"]
    c = PRINTED_FITS["13"]
    return c["c2_N"] * k**2 + c["c1_N"] * k + c["cR_N_per_km"] * np.asarray(altitude_km,
                                                                            dtype=float) + c["c0_N"]



def paper_entry(orbit_radius, length, theta_max, mu, interface_radius, *,
                release_radius_reading=False, theta_op=0.0):
    """Entry angle and speed from the paper's chain (7)-(11) of sections 1.3 and 1.5.

    Parameters
    ----------
    orbit_radius : float or array
        R_op, the base's orbit radius, m.
    length : float or array
        Tether length L, m.
    theta_max : float or array
        Tether deflection at the lock, rad (from the BVP or from fit (7)).
    mu, interface_radius : float
        m^3/s^2 and m.
    release_radius_reading : bool
        False: R_op in the speed (7) and angle (8) formulas, as printed.  True: the
        capsule's release radius R_op - L there instead (the capsule, not the base,
        is released; this reading matches Table 1's entry speeds).
    theta_op : float
        Flight-path angle of the base at the cut, rad (0 on a circular orbit).

    Returns
    -------
    (entry angle rad, entry speed m/s, delta_v m/s); the angle is NaN where the
    arccos argument exceeds 1 (the printed chain then has no entry).
    """
    r_op = np.asarray(orbit_radius, dtype=float)
    length = np.asarray(length, dtype=float)
    w = np.sqrt(mu / r_op**3)
    d2 = r_op**2 + length**2 - 2 * r_op * length * np.cos(theta_max)  # (8): squared distance at lock
    dv = np.sqrt(2 * mu * (1 / (r_op - length) - 1 / np.sqrt(d2)) + w**2 * ((r_op - length) ** 2 - d2))
    v_op = np.sqrt(mu / r_op) * (r_op - length) / r_op  # (11)
    v1 = np.sqrt(v_op**2 + dv**2 - 2 * v_op * dv * np.cos(-theta_op))
    theta_1 = theta_op - dv / v_op * np.sin(-theta_op)  # (9) of 1.3
    r_cut = r_op - length if release_radius_reading else r_op
    v_ex = np.sqrt(v1**2 + 2 * mu * (1 / interface_radius - 1 / r_cut))  # (7) of 1.3
    with np.errstate(invalid="ignore"):
        cosine = v1 * r_cut * np.cos(theta_1) / (v_ex * interface_radius)
        angle = -np.arccos(np.where(cosine <= 1, cosine, np.nan))  # (8) of 1.3, descending
    return angle, v_ex, dv
