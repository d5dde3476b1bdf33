"""The massive tether plant (models.massive, ocp.problems.massive_flight): limits, invariants, classics.

Each check is against physics the plant does not encode: an independent two-body formulation
(scipy DOP853, a rigid massless line), the conserved energy and angular momentum, the classical
libration frequencies and the gravity-gradient tension integrated along a hanging line.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from models import entry, massive
from models.deorbit import DeorbitProblem
from models.ishkov2009 import TABLE1
from models.massive import PlantOptions
from models.scenario import Scenario
from ocp.problems import massive_flight as mf
from ocp.problems.relay import solve_relay


def _two_body_rigid(scenario, radius, law):
    """Base and capsule on a massless rigid line in exact two-body gravity (DOP853, rtol 1e-11):
    the law T(r) while paying out, the lock where the payout rate reaches zero, the rigid swing,
    the cut where the chord passes the centre of mass's local vertical; the capsule at the cut."""
    mu, mb, mc, r0 = scenario.mu_earth_m3_s2, scenario.base_mass_kg, scenario.capsule_mass_kg, scenario.r0_m
    m2 = 1 / mb + 1 / mc
    rcm, vcm = np.array([radius, 0, 0.0]), np.array([0, np.sqrt(mu / radius), 0.0])
    base = rcm + np.array([1.0, 0, 0]) * mc * r0 / (mb + mc)
    cap = base - np.array([r0, 0, 0.0])
    w = np.array([0, 0, np.sqrt(mu / radius**3)])
    y0 = np.r_[base, cap, vcm + np.cross(w, base - rcm), vcm + np.cross(w, cap - rcm)]

    def g(r):
        return -mu * r / np.linalg.norm(r) ** 3

    def motion(tension_of):
        def f(t, y):
            rho = y[3:6] - y[:3]
            e = rho / np.linalg.norm(rho)
            tension = tension_of(y, rho)
            return np.r_[y[6:9], y[9:], g(y[:3]) + tension * e / mb, g(y[3:6]) - tension * e / mc]
        return f

    def rigid(y, rho):
        drho = y[9:] - y[6:9]
        return (drho @ drho + rho @ (g(y[3:6]) - g(y[:3]))) / (m2 * np.linalg.norm(rho))

    def rate(t, y):
        rho = y[3:6] - y[:3]
        return rho @ (y[9:] - y[6:9]) / np.linalg.norm(rho) if np.linalg.norm(rho) > r0 + 100 else 1.0

    def theta(t, y):
        r, v = (mb * y[:3] + mc * y[3:6]) / (mb + mc), (mb * y[6:9] + mc * y[9:]) / (mb + mc)
        xh = r / np.linalg.norm(r)
        yh = (v - xh * (v @ xh)) / np.linalg.norm(v - xh * (v @ xh))
        rho = y[3:6] - y[:3]
        return np.arctan2(-(rho @ yh), -(rho @ xh))

    rate.terminal, rate.direction, theta.terminal = True, -1, True
    s1 = solve_ivp(motion(lambda y, rho: law(np.linalg.norm(rho))), (0, 2e4), y0, "DOP853",
                   rtol=1e-11, atol=1e-6, events=rate)
    s2 = solve_ivp(motion(rigid), (s1.t[-1], s1.t[-1] + 4000), s1.y[:, -1], "DOP853", rtol=1e-11, atol=1e-6,
                   events=theta)
    yc = s2.y_events[0][0]
    r, v = np.linalg.norm(yc[3:6]), np.linalg.norm(yc[9:])
    return entry.entry_conditions(r, v, np.arcsin(yc[3:6] @ yc[9:] / (r * v)), mu, scenario.interface_radius)


@pytest.mark.parametrize("row", range(len(TABLE1)))
def test_massless_limit_is_the_exact_two_body_model(row):
    """lambda = 0, drag and J2 off, EA = 2e7 N: the entry angle of the rigid two-body model within 1e-4 deg
    (the elastic line's stretch under the swing load, 5 N / 2e7 N * 31 km = 8 mm, is the residual);
    the difference from eq. (1) (the package's relay solution) is printed, not asserted."""
    case = TABLE1.iloc[row]
    problem = DeorbitProblem.circular(Scenario(), float(case.altitude_km))
    sol = solve_relay(problem, float(case.length_m))
    sched = dataclasses.replace(mf.relay_schedule(sol), lock_time_s=float("inf"))
    flight = mf.fly(problem, sched, PlantOptions(n_beads=1, inclination_deg=0.0, axial_stiffness_N=2e7))
    t1, t2, rn = sched.q
    ref = _two_body_rigid(problem.scenario, problem.orbit.perigee_radius_m, lambda r: t2 if r >= rn else t1)
    assert flight.status == "converged"
    assert abs(flight.entry.flight_path_angle_deg - ref.flight_path_angle_deg) < 1e-4
    print(f"{case.altitude_km:.0f} km: two-body minus eq. (1) "
          f"{flight.entry.flight_path_angle_deg - sol.entry.flight_path_angle_deg:+.5f} deg")


def _locked_run(options, length_m, duration_s, damping=0.05):
    """A line locked at ``length_m`` from the start (zero law), flown ``duration_s`` without a cut."""
    scen = Scenario().replace(r0_m=length_m, tether_damping_ratio=damping)
    problem = DeorbitProblem.circular(scen, 400.0)
    law = ca.Function("zero_law", [ca.SX.sym(n) for n in "tlv"] + [ca.SX.sym("q", 1)], [ca.SX(0)])
    sched = mf.Schedule("zero", law, np.zeros(1), length_m, lock_time_s=1e-9)
    flight = mf.fly(problem, sched, options, omega_earth=0.0, keep_history=True, duration_s=duration_s)
    p = massive.parameters(scen, options, length_m, 0.0)
    return problem, flight, p


def _functions(n, p):
    x, k = ca.SX.sym("x", 6 * (n + 2) + 1), ca.SX.sym("k")
    energy, mom = massive.invariants(n, x, k, p)
    tension, _ = massive.tensions(n, x, k, 1.0, 0.0, p)
    return (ca.Function("inv", [x, k], [energy, mom]), ca.Function("ten", [x, k], [tension]),
            ca.Function("th", [x, k], [massive.swing_angle(n, x, k, 1.0, p)]))


def test_locked_line_conserves_energy_and_angular_momentum():
    """Drag off, no damping, a 5 km line of 0.19 g/m on 5 beads, 3000 s: relative drift of the total
    energy below 1e-10 and of |H| below 1e-11 (the leapfrog of an undamped line at omega h = 0.9 on the
    axial modes, ocp.problems.massive_step.H_OMEGA_UNDAMPED; |E| is the orbital energy, so the bounds
    watch the orbit and the swing)."""
    opts = PlantOptions(n_beads=5, inclination_deg=30.0, tether_linear_density_kg_m=0.19e-3,
                        in_plane_deg=10.0)
    problem, flight, p = _locked_run(opts, 5000.0, 3000.0, damping=0.0)
    inv, _, _ = _functions(5, p)
    X = flight.history["X"]
    nphys = 6 * 7 + 1
    e = [float(inv(x[:nphys], x[nphys + 1])[0]) for x in X]
    h = [np.linalg.norm(np.asarray(inv(x[:nphys], x[nphys + 1])[1])) for x in X]
    assert abs(e[-1] - e[1]) / abs(e[1]) < 1e-10
    assert abs(h[-1] - h[1]) / h[1] < 1e-11


def _crossings(t, y):
    """Times where y changes sign (linear interpolation)."""
    i = np.nonzero(np.sign(y[1:]) != np.sign(y[:-1]))[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def test_small_libration_frequencies():
    """A 5 km massive line (0.19 g/m, 5 beads), 2 deg in plane and 2 deg out of it: the in-plane
    libration at sqrt(3) n and the out-of-plane one at 2 n, each within 1 % (classical rigid results;
    mass distribution does not enter a straight line's frequencies)."""
    opts = PlantOptions(n_beads=5, inclination_deg=0.0, tether_linear_density_kg_m=0.19e-3,
                        in_plane_deg=2.0, out_of_plane_deg=2.0)
    problem, flight, p = _locked_run(opts, 5000.0, 9000.0)
    _, _, th = _functions(5, p)
    X = flight.history["X"]
    nphys = 6 * 7 + 1
    t = X[:, nphys]
    theta = np.array([float(th(x[:nphys], x[nphys + 1])) for x in X])
    pos = X[:, :nphys - 1][:, :21].reshape(-1, 7, 3)
    rho = pos[:, -1] - pos[:, 0]
    phi = rho[:, 2] / np.linalg.norm(rho, axis=1)
    n = problem.mean_motion
    for y, expected in ((theta, np.sqrt(3) * n), (phi, 2 * n)):
        c = _crossings(t, y)
        omega = np.pi / np.mean(np.diff(c))
        assert abs(omega / expected - 1) < 0.01, (omega / n, expected / n)


def test_hanging_line_tension_is_the_integrated_gravity_gradient():
    """A 10 km line of 1 g/m on 10 beads hanging on the vertical, heavily damped (zeta = 1): after
    1500 s each segment's tension equals m_A (mu / r_A^2 - w^2 r_A) + lambda [mu (1/r_A - 1/r)
    - w^2 (r^2 - r_A^2) / 2] at its midpoint radius r within 1 % (w the orbit rate)."""
    scen = Scenario().replace(tether_damping_ratio=1.0, r0_m=10000.0)
    problem = DeorbitProblem.circular(scen, 400.0)
    opts = PlantOptions(n_beads=10, inclination_deg=0.0, tether_linear_density_kg_m=1e-3)
    law = ca.Function("zero_law", [ca.SX.sym(n) for n in "tlv"] + [ca.SX.sym("q", 1)], [ca.SX(0)])
    sched = mf.Schedule("zero", law, np.zeros(1), 10000.0, lock_time_s=1e-9)
    flight = mf.fly(problem, sched, opts, omega_earth=0.0, keep_history=True, duration_s=1500.0)
    p = massive.parameters(scen, opts, 10000.0, 0.0)
    _, ten, _ = _functions(10, p)
    nphys = 6 * 12 + 1
    x = flight.history["X"][-1]
    tension = np.asarray(ten(x[:nphys], x[nphys + 1])).ravel()
    pos = x[:36].reshape(12, 3)
    r = np.linalg.norm(pos, axis=1)
    mid = 0.5 * (r[1:] + r[:-1])
    mu, lam, w2 = scen.mu_earth_m3_s2, 1e-3, problem.mean_motion**2
    ra = r[-1]
    closed = (scen.capsule_mass_kg * (mu / ra**2 - w2 * ra)
              + lam * (mu * (1 / ra - 1 / mid) - w2 * (mid**2 - ra**2) / 2))
    on = tension > 0
    assert on.sum() == 11
    np.testing.assert_allclose(tension[on], closed[on], rtol=0.01)


@pytest.mark.parametrize("changes, key", [
    ({"tether_linear_density_kg_m": -1e-4}, "tether_linear_density_kg_m"),
    ({"n_beads": 0}, "n_beads"),
    ({"tether_material_density_kg_m3": 970.0, "tether_diameter_m": 0.0}, "tether_diameter_m"),
    ({"atmosphere": "cira"}, "atmosphere"),
])
def test_bad_plant_options_are_refused_naming_the_key(changes, key):
    with pytest.raises(ValueError, match=key):
        PlantOptions(**changes)


def test_line_density_from_diameter_and_material():
    """0.5 mm Dyneema at 970 kg/m^3: 0.19 g/m (the issue's paper scale)."""
    assert PlantOptions(tether_material_density_kg_m3=970.0).line_density == pytest.approx(1.905e-4, rel=1e-3)


def _relay_400(n_beads, **plant):
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    sol = solve_relay(problem, 31200.0)
    options = PlantOptions(n_beads=n_beads, tether_linear_density_kg_m=0.19e-3, inclination_deg=63.0, **plant)
    return problem, sol, options


def test_bead_doubling_converges_at_the_defaults():
    """The paper's 400 km relay law on a 0.19 g/m line (E S 2e5 N, the rate lock): 20 and 40 beads give
    entry angles within 1e-3 deg (the issue's check; 2.1e-4 measured).  Lumping the exit segment's line
    on its head instead of the sliding rod (the _paying_head term zeroed) gives 4.4e-3 deg."""
    angles = []
    for n in (20, 40):
        problem, sol, options = _relay_400(n)
        flight = mf.fly(problem, mf.relay_schedule(sol), options)
        assert flight.status == "converged"
        angles.append(flight.entry.flight_path_angle_deg)
    assert abs(angles[1] - angles[0]) < 1e-3, angles


def test_retuned_relay_meets_its_conditions_when_flown_again():
    """The re-tuned law (8 beads, line mass only), flown again by fly(): the swing rate at the lock
    within 2e-6 rad/s of zero (the extreme) and the entry angle within 1e-3 deg of eq. (1)'s."""
    from ocp.problems.massive_tune import retune_relay

    problem, sol, options = _relay_400(8)
    target = sol.entry.flight_path_angle_deg
    tuned = retune_relay(problem, sol, target, options)
    assert tuned.status == "converged", tuned.summary()
    q = mf.relay_schedule(sol).q.copy()
    q[1:] = tuned.T2_N, tuned.r_n_m
    flight = mf.fly(problem, dataclasses.replace(mf.relay_schedule(sol), q=q), options)
    assert abs(flight.swing_rate_at_lock_rad_s) < 2e-6
    assert abs(flight.entry.flight_path_angle_deg - target) < 1e-3
