"""Two-body entry to the interface against an independent numerical integration."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from models.entry import entry_conditions
from models.ishkov2009 import paper_entry, theta_max_fit_deg

MU = 3.986004e14
R_E = 6378137.0 + 120e3


def _integrate(radius, speed, gamma):
    """Cartesian two-body from (r, v, gamma) until r = R_E; returns angle, speed, time, downrange."""
    y0 = [radius, 0.0, speed * np.sin(gamma), speed * np.cos(gamma)]

    def rhs(t, y):
        r3 = np.hypot(y[0], y[1]) ** 3
        return [y[2], y[3], -MU * y[0] / r3, -MU * y[1] / r3]

    hit = lambda t, y: np.hypot(y[0], y[1]) - R_E  # noqa: E731
    hit.terminal, hit.direction = True, -1
    sol = solve_ivp(rhs, (0, 2e4), y0, method="DOP853", rtol=1e-12, atol=1e-6, events=hit)
    y = sol.y_events[0][0]
    r = np.hypot(y[0], y[1])
    v = np.hypot(y[2], y[3])
    angle = np.arcsin((y[0] * y[2] + y[1] * y[3]) / (r * v))
    return angle, v, sol.t_events[0][0], np.arctan2(y[1], y[0]) % (2 * np.pi)


@pytest.mark.parametrize("gamma_deg", [0.0, 0.3, -0.4])
def test_entry_matches_integration(gamma_deg):
    radius, speed, gamma = 6747e3, 7580.0, np.radians(gamma_deg)
    got = entry_conditions(radius, speed, gamma, MU, R_E)
    ang, v, t, dr = _integrate(radius, speed, gamma)
    assert got.reaches
    assert got.flight_path_angle == pytest.approx(ang, abs=1e-8)
    assert got.speed == pytest.approx(v, rel=1e-10)
    assert got.time_to_interface == pytest.approx(t, rel=1e-8)
    assert got.downrange_angle == pytest.approx(dr, abs=1e-8)


def test_perigee_above_interface_is_reported():
    radius = 6747e3
    got = entry_conditions(radius, np.sqrt(MU / radius), 0.0, MU, R_E)
    assert not got.reaches and np.isnan(got.flight_path_angle)
    assert got.perigee_radius == pytest.approx(radius, rel=1e-7)  # e ~ 1e-8: sqrt cancellation


def test_release_below_interface_refused():
    with pytest.raises(ValueError, match="release radius"):
        entry_conditions(R_E - 1.0, 7800.0, 0.0, MU, R_E)


def test_paper_chain_readings(relay_400):
    """Read literally (base radius R_op in (7), (8)) the printed chain is far off at 400 km and has
    no entry at 500 km; with the capsule's release radius it lands near the exact chain."""
    length = 31200.0
    theta = np.radians(theta_max_fit_deg(length))
    lit_angle, _, dv = paper_entry(6378137.0 + 400e3, length, theta, MU, R_E)
    rel_angle, rel_speed, _ = paper_entry(6378137.0 + 400e3, length, theta, MU, R_E,
                                          release_radius_reading=True)
    exact = relay_400.entry
    assert 45 < dv < 55  # the pendulum speed at the cut, m/s (exact chain: 51.4 m/s)
    assert abs(np.degrees(lit_angle) - exact.flight_path_angle_deg) > 0.5
    assert np.isnan(paper_entry(6378137.0 + 500e3, 36900.0, np.radians(theta_max_fit_deg(36900.0)),
                                MU, R_E)[0])
    # the approximations left (full-gravity energy integral, base at the centre of mass) cost
    # a few hundredths of a degree and about a metre per second
    assert np.degrees(rel_angle) == pytest.approx(exact.flight_path_angle_deg, abs=0.05)
    assert rel_speed == pytest.approx(exact.speed, abs=3.0)
