"""Every printed number the package uses, against one literal copy of the papers.

The values below are typed from the papers (not from the package), with where they
stand.  Decimal commas of the Russian and Ukrainian prints are written as points.

[I] Ishkov S.A., Sheynikov I.V., Determination of the parameters of an orbital tether
    system for the descent of small capsules from orbit, Izvestiya of the Samara
    Scientific Center RAS, 2009.
[A] Avdeev V.V., Orbit height increase by low thrust in transversal direction,
    Kosmichna nauka i tekhnologiya 15(1), 2009.
"""

import numpy as np
import pytest

from models import avdeev2009, constants, ishkov2009
from models.scenario import Scenario

# [I] section 1.5, "Table 1. Parameters of the OTS": tether length L m, orbit altitude R_op km,
# switch length r_n m, tension after the switch T2 N, entry angle deg, entry speed km/s
TABLE1_PRINTED = [
    (32000, 250, 25500, 1.60050000, -1.51100, 7.7793),
    (29000, 300, 22993, 0.94242000, -1.51800, 7.8221),
    (29500, 350, 22416, 0.92293000, -1.51630, 7.8502),
    (31200, 400, 26034, 1.50370000, -1.50070, 7.8731),
    (36900, 500, 34750, 1.22620000, -1.50360, 7.9096),
]
# [I] section 1.5, eq. (7): theta_max = -0.0005887 L - 39.072 (deg, L in m)
FIT7 = (-0.0005887, -39.072)
# [I] section 1.5, eq. (12) at R_op = 400 km: T = 72.451 k^2 - 113.23 k + 45.217 (N)
FIT12 = (72.451, -113.23, 45.217)
# [I] section 1.5, eq. (13): T = 72.451 k^2 - 113.23 k - 0.000623 R_op + 45.45 (printed "- - 0,000623")
FIT13 = (72.451, -113.23, -0.000623, 45.45)
# [I] section 1.3: acceptable entry angles of small capsules "minus 1.3 - minus 1.8 degrees" (ref. [7])
BAND = (-1.8, -1.3)
# [A] text after eqs. (2)-(3): eps = 2.64796e25 m^5/s^2, mu = 3.986004e14 m^3/s^2
EPS_J2, MU = 2.64796e25, 3.986004e14
# not from the papers: standard gravity (ISO 80000-3, CGPM 1901), WGS-84 equatorial radius
G0, R_WGS84 = 9.80665, 6378137.0


def test_table1_is_the_printed_table():
    cols = ["length_m", "altitude_km", "r_n_m", "T2_N", "entry_angle_deg", "entry_speed_km_s"]
    assert list(ishkov2009.TABLE1.columns) == cols
    np.testing.assert_array_equal(ishkov2009.TABLE1.to_numpy(dtype=float), np.array(TABLE1_PRINTED))
    assert ishkov2009.TABLE1.iloc[ishkov2009.CALIBRATION_ROW]["altitude_km"] == 400


def test_fit_coefficients_are_the_printed_ones():
    f = ishkov2009.PRINTED_FITS
    assert (f["7"]["a_deg_per_m"], f["7"]["b_deg"]) == FIT7
    assert (f["12"]["c2_N"], f["12"]["c1_N"], f["12"]["c0_N"]) == FIT12
    assert (f["13"]["c2_N"], f["13"]["c1_N"], f["13"]["cR_N_per_km"], f["13"]["c0_N"]) == FIT13
    assert ishkov2009.ACCEPTABLE_BAND_DEG == BAND


@pytest.mark.parametrize("length_m", [25000.0, 31200.0, 37000.0])
def test_fit_functions_are_the_printed_formulas(length_m):
    assert ishkov2009.theta_max_fit_deg(length_m) == pytest.approx(FIT7[0] * length_m + FIT7[1], rel=1e-15)
    for k in (0.77, 0.85, 0.94):
        t12 = FIT12[0] * k**2 + FIT12[1] * k + FIT12[2]
        assert ishkov2009.tension_fit_N(k) == pytest.approx(t12, rel=1e-13)
        for alt in (250.0, 400.0, 550.0):
            t13 = FIT13[0] * k**2 + FIT13[1] * k + FIT13[2] * alt + FIT13[3]
            assert ishkov2009.tension_fit_N(k, alt) == pytest.approx(t13, rel=1e-13)


def test_constants_are_the_printed_ones():
    assert constants.MU_EARTH == MU and Scenario().mu_earth_m3_s2 == MU
    assert constants.J2_EPS == EPS_J2
    assert constants.G0 == G0
    assert constants.R_EARTH == R_WGS84 and Scenario().earth_radius_km * 1e3 == R_WGS84
    # geostationary radius: circular orbit of one sidereal day (86164.0905 s)
    assert constants.R_GEO == pytest.approx((MU * (86164.0905 / (2 * np.pi)) ** 2) ** (1 / 3), rel=1e-5)


def test_avdeev_estimates_are_the_printed_formulas():
    """[A] eqs. (5), (6), (8), (10) and the r(t) after (5), evaluated literally with the printed mu."""
    n, isp, r1, rt = 1e-4, 3000.0, R_WGS84 + 600e3, 42164.17e3
    rho = r1 / rt
    dv = np.sqrt(MU / r1) * (1 - np.sqrt(rho))                                   # (6)
    t_star = isp / n * (1 - np.exp(-np.sqrt(MU / r1) / (isp * G0) * (1 - np.sqrt(rho))))  # (5)
    assert avdeev2009.delta_v(r1, rt) == pytest.approx(dv, rel=1e-13)
    assert avdeev2009.duration(n, isp, r1, rt) == pytest.approx(t_star, rel=1e-13)
    assert -G0 * isp * np.log(1 - n * t_star / isp) == pytest.approx(dv, rel=1e-10)  # (6), first form
    assert avdeev2009.propellant_fraction(isp, r1, rt) == pytest.approx(n * t_star / isp, rel=1e-13)  # (10)
    assert avdeev2009.revolutions_constant_mass(n, r1, rt) == pytest.approx(
        MU / (8 * np.pi * n * G0 * r1**2) * (1 - rho**2), rel=1e-13)            # (8)
    t = 0.5 * t_star
    assert avdeev2009.radius_at_time(t, n, isp, r1) == pytest.approx(
        r1 / (1 + isp * G0 * np.sqrt(r1 / MU) * np.log(1 - n * t / isp)) ** 2, rel=1e-12)
    assert avdeev2009.radius_at_time(t_star, n, isp, r1) == pytest.approx(rt, rel=1e-10)


def test_avdeev_revolutions_is_the_printed_integral():
    """[A] eq. (9) (upper limit r*, see models/avdeev2009.py), by quadrature of the printed integrand."""
    from scipy.integrate import quad

    n, r1, rt = 1e-4, R_WGS84 + 600e3, 42164.17e3
    for isp in (300.0, 3000.0, 1e5):
        beta = np.sqrt(MU) / (isp * G0)
        integral, _ = quad(lambda r: np.exp(beta / np.sqrt(r) - beta / np.sqrt(r1)) / r**3, r1, rt,
                           epsabs=0, epsrel=1e-13, limit=200)
        printed = MU / (4 * np.pi * G0 * n) * integral
        assert avdeev2009.revolutions(n, isp, r1, rt) == pytest.approx(printed, rel=1e-10)
