"""Issue 15: the entry-angle readings and the fits that test them against Table 1."""

import numpy as np
import pytest

from models import entry
from models.scenario import Scenario
from studies.entry_hypotheses import _fit_case, gauss_newton

MU = 3.986004e14


def _cond():
    """A capsule released 40 km below a 400 km circular orbit at 8 % below circular speed."""
    r = 6378137.0 + 360e3
    return entry.entry_conditions(r, 0.985 * np.sqrt(MU / r), 0.0, MU, 6378137.0 + 120e3)


def test_default_reading_is_the_inertial_one():
    cond = _cond()
    angle, speed = entry.EntryReading.from_scenario(Scenario()).read(cond, 6378137.0 + 120e3)
    assert angle == pytest.approx(cond.flight_path_angle, abs=1e-15)
    assert speed == pytest.approx(cond.speed, abs=1e-9)


def test_rotating_atmosphere_equatorial_closed_form():
    """Equatorial prograde: the horizontal speed drops by omega r_e exactly; radial speed unchanged."""
    cond, r_e = _cond(), 6378137.0 + 120e3
    angle, speed = entry.EntryReading(entry.EARTH_ROTATION_RAD_S).read(cond, r_e)
    v_r, v_h = cond.speed * np.sin(cond.flight_path_angle), cond.speed * np.cos(cond.flight_path_angle)
    v_h_rel = v_h - entry.EARTH_ROTATION_RAD_S * r_e
    assert np.tan(angle) == pytest.approx(v_r / v_h_rel, rel=1e-12)
    assert speed == pytest.approx(np.hypot(v_r, v_h_rel), rel=1e-12)
    assert cond.speed - speed == pytest.approx(474.0, abs=5)  # the first estimate, ~474 m/s


def test_polar_orbit_at_the_pole_sees_no_wind():
    cond = _cond()
    reading = entry.EntryReading(entry.EARTH_ROTATION_RAD_S, np.pi / 2, np.pi / 2)
    angle, _ = reading.read(cond, 6378137.0 + 120e3)
    assert angle == pytest.approx(cond.flight_path_angle, abs=1e-12)


def test_latitude_beyond_inclination_is_refused():
    with pytest.raises(ValueError, match="not reached by an orbit"):
        entry.EntryReading(entry.EARTH_ROTATION_RAD_S, np.radians(30), np.radians(40))


def test_ellipsoid_and_geodetic_offsets():
    """WGS-84: polar radius a (1 - f); geodetic - geocentric latitude peaks near 45 deg at 0.1924 deg."""
    a, f = 6378137.0, entry.WGS84_FLATTENING
    assert entry.ellipsoid_radius(a, f, np.pi / 2) == pytest.approx(6356752.314, abs=1e-3)
    assert entry.ellipsoid_radius(a, 0.0, 0.7) == pytest.approx(a)
    lat = np.radians(np.linspace(0, 89, 891))
    d = np.degrees(entry.geodetic_minus_geocentric(f, lat))
    assert d.max() == pytest.approx(0.1924, abs=2e-4) and abs(np.degrees(lat[d.argmax()]) - 45) < 0.3


def test_geodetic_reading_steepens_toward_the_equator():
    cond = _cond()
    reading = entry.EntryReading(0.0, np.pi / 2, np.radians(45), entry.WGS84_FLATTENING, True)
    angle, speed = reading.read(cond, 6378137.0 + 120e3)
    d = entry.geodetic_minus_geocentric(entry.WGS84_FLATTENING, np.radians(45))
    assert angle == pytest.approx(cond.flight_path_angle - d, abs=1e-6) and speed == cond.speed


def test_gauss_newton_recovers_a_known_nonlinear_model():
    x_true = np.array([2.0, -0.5])
    t = np.linspace(0, 1, 12)

    def model(x):
        return x[0] * np.exp(x[1] * t)

    data = model(x_true) + 1e-3 * np.sin(37 * t)
    x, se, _, ok = gauss_newton(lambda x: model(x) - data, [1.0, 0.0], [0, -5], [10, 5], ["a", "b"])
    assert ok and np.allclose(x, x_true, atol=5e-3) and np.all(se < 5e-3)


@pytest.mark.parametrize("name, lo, hi", [("angle_offset", -0.085, -0.073), ("interface_altitude", 115, 130)])
def test_table1_fits(name, lo, hi):
    """The constant-offset yardstick finds the 0.07-0.09 deg steepening; the interface stays near 120 km."""
    rec = _fit_case(Scenario().to_dict(), {"hypothesis": name})
    value = float(rec["unknowns"].split("= ")[1].split()[0])
    assert rec["status"] == "converged" and lo < value < hi


def test_printed_speeds_are_inertial():
    """Fully relative equatorial reading misses the printed speeds by ~470 m/s; inertial within 2.3 m/s."""
    rel = _fit_case(Scenario().to_dict(), {"hypothesis": "rotating_equatorial"})
    ine = _fit_case(Scenario().to_dict(), {"hypothesis": "inertial"})
    printed = 1e3 * np.array([7.7793, 7.8221, 7.8502, 7.8731, 7.9096])
    assert np.all(np.abs(np.array(ine["speeds_m_s"]) - printed) < 2.5)
    assert np.all(np.abs(np.array(rel["speeds_m_s"]) - printed) > 400)
