"""Atmospheric density: the piecewise-exponential table of Vallado's Table 8-4.

Avdeev (2009) names the drag term rho b V of the perturbing accelerations (1)
but not the density model.  This module uses the standard exponential model

.. math::

    \\rho(h) = \\rho_{0,k} \\exp\\bigl(-(h - h_{0,k}) / H_k\\bigr), \\qquad
    h_{0,k} \\le h < h_{0,k+1},

with base altitudes h0 (km), nominal densities rho0 (kg/m^3) and scale heights
H (km) from Vallado, *Fundamentals of Astrodynamics and Applications* (4th ed.,
2013), Table 8-4 (U.S. Standard Atmosphere 1976 at 0 km, CIRA-72 above,
exospheric temperature about 1000 K: moderate solar activity).  Above the last
base altitude (1000 km) the last band's scale height (268 km) continues; the
density there is below 5e-16 kg/m^3 and drag is negligible.

Altitude h is geometric height above a spherical Earth of radius
:data:`models.constants.R_EARTH`, m.  The model is used only at and above
:data:`FLOOR_ALTITUDE` (100 km, the von Karman line): below it a spacecraft is
re-entering, not in orbit, and orbit-raising inputs with a perigee there are
refused by :mod:`models.lowthrust`.  Only the bands from the floor up are kept.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

FLOOR_ALTITUDE = 100e3
"""Lowest altitude at which the model is used, m (von Karman line)."""

# (base altitude km, nominal density kg/m^3, scale height km), Vallado (2013) Table 8-4,
# from the floor (100 km) up.
_TABLE = np.array([
    (100, 5.297e-7, 5.877), (110, 9.661e-8, 7.263), (120, 2.438e-8, 9.473),
    (130, 8.484e-9, 12.636), (140, 3.845e-9, 16.149), (150, 2.070e-9, 22.523),
    (180, 5.464e-10, 29.740), (200, 2.789e-10, 37.105), (250, 7.248e-11, 45.546),
    (300, 2.418e-11, 53.628), (350, 9.518e-12, 53.298), (400, 3.725e-12, 58.515),
    (450, 1.585e-12, 60.828), (500, 6.967e-13, 63.822), (600, 1.454e-13, 71.835),
    (700, 3.614e-14, 88.667), (800, 1.170e-14, 124.64), (900, 5.245e-15, 181.05),
    (1000, 3.019e-15, 268.00),
])


def _log_density_expr(h):
    """ln rho(h) = A_k - h / H_k of the band containing h, as step sums (SX or float)."""
    base = _TABLE[:, 0] * 1e3
    scale = _TABLE[:, 2] * 1e3
    offset = np.log(_TABLE[:, 1]) + base / scale  # A_k
    slope = 1.0 / scale
    a, b = offset[0], slope[0]
    for k in range(1, len(base)):
        step = h >= base[k]
        a = a + step * (offset[k] - offset[k - 1])
        b = b + step * (slope[k] - slope[k - 1])
    return a - h * b


def density_expr(altitude):
    """Density rho(h), kg/m^3, as a CasADi expression of the altitude h (m)."""
    return ca.exp(_log_density_expr(altitude))


def density(altitude) -> np.ndarray:
    """Density, kg/m^3, at altitudes (m, array or float) at or above the floor.

    Raises
    ------
    ValueError
        If an altitude is below :data:`FLOOR_ALTITUDE` or not finite.
    """
    h = np.asarray(altitude, dtype=float)
    if not np.all(np.isfinite(h)) or np.any(h < FLOOR_ALTITUDE):
        raise ValueError(
            f"altitude must be finite and >= the atmosphere floor {FLOOR_ALTITUDE:.0f} m, "
            f"got min {np.min(h)}"
        )
    return np.exp(_log_density_expr(h))
