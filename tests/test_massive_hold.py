"""The brake hold on the massive plant (ocp.problems.massive_step, ocp.problems.massive_flight).

(a) A one-stage relay law flies as before the hold existed: the pinned numbers of the plant without a
    hold, and a hold the line never reaches changes nothing.
(b) The two-stage law of the ``yes2`` mission (designed on eq. (1)): the reel is at rest at the deployer
    for the hold's duration while the swing goes on, then pays out; the final lock is in the last
    stage, at the passive stop, near the law's length.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from models import massive
from models.deorbit import DeorbitProblem
from models.massive import P, PlantOptions
from models.scenario import Scenario
from ocp.problems import massive_flight as mf
from ocp.problems import mission as missions
from ocp.problems.massive_step import AUX
from ocp.problems.relay import solve_relay

LINE = PlantOptions(n_beads=5, tether_linear_density_kg_m=0.19e-3)
"""5 beads of 0.19 g/m line, drag and J2 off (cheap; the hold's logic does not depend on the count)."""

BEFORE = {"entry_angle_deg": -1.3707878263852542, "lock_length_m": 30834.912245604657,
          "cut_time_s": 3434.599901854541, "deployment_time_s": 2394.5332167547153,
          "peak_tension_N": 13.170261455958691}
"""The 400 km, 31.2 km relay case on :data:`LINE`:
``fly(problem, relay_schedule(solve_relay(problem, 31200.0)), LINE).summary()`` with the leapfrog step
(ocp.problems.massive_step), paying out at the chain's own step (0.125 s on 5 beads) and locked at the
exit segment's actual length (ocp.problems.massive_locked).  At half, a quarter and an eighth of its
steps it gives -1.3707815, -1.3707734 and -1.3707757 deg: 1.3e-5 deg from those, mostly the rate
lock's timing on the pay-out step.  The leapfrog before it, at 0.080 s throughout (commit 781bc58), gave
-1.3707738706 deg; the RK4 step (commit b03540a) -1.3707474 deg."""


@pytest.fixture(scope="module")
def relay_400():
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    return problem, solve_relay(problem, 31200.0)


def test_a_one_stage_law_flies_as_before_the_hold(relay_400):
    """Within 1e-9 relative of the pinned numbers (the same compiled arithmetic: a law without a
    hold starts in its last stage; the bound only allows another compiler's rounding), and a hold the
    line never reaches (at 1000 km: the flight stays in the stage before it, whose rate lock is the last
    stage's) gives the same flight to the last bit."""
    problem, sol = relay_400
    sched = mf.relay_schedule(sol)
    assert not sched.has_hold
    flight = mf.fly(problem, sched, LINE)
    got = flight.summary()
    assert flight.status == "converged", flight.reason
    for key, value in BEFORE.items():
        assert got[key] == pytest.approx(value, rel=1e-9), key
    assert flight.hold == {} and "hold_start_s" not in got
    never = mf.fly(problem, dataclasses.replace(sched, hold_length_m=1e6, hold_s=180.0), LINE)
    assert never.hold["hold_start_s"] != never.hold["hold_start_s"]  # NaN: never held
    for key in BEFORE:
        assert never.summary()[key] == got[key], key


@pytest.fixture(scope="module")
def yes2_hold():
    mission = missions.load("yes2")
    problem = mission.problem()
    sol = solve_relay(problem, mission.length_m, law=mission.law)
    options = dataclasses.replace(LINE, inclination_deg=mission.orbit.inclination_deg)
    sched = mf.relay_schedule(sol)
    return mission, sol, sched, options, mf.fly(problem, sched, options, keep_history=True)


def _swing(n):
    x, k, locked = ca.SX.sym("x", 6 * (n + 2) + 1), ca.SX.sym("k"), ca.SX.sym("locked")
    p = ca.SX.sym("p", len(massive.PARAM_NAMES))
    return ca.Function("swing", [x, k, locked, p], [massive.swing_angle(n, x, k, locked, p)])


def test_the_reel_rests_for_the_hold_then_pays_out(yes2_hold):
    """The hold begins where the counter reaches the first stage's 3400 m (within 1 m: one step's payout,
    2.3 m/s x 0.15 s, and the line's stretch at the lock), lasts hold_s within one step, and every block
    end inside it has the line locked at that one length (l0' = 0, no bead born) while the chord's angle
    keeps changing (the swing goes on); after it the reel pays out again."""
    mission, sol, sched, options, flight = yes2_hold
    assert flight.status == "converged", flight.reason
    hold = flight.hold
    assert sched.has_hold and sched.hold_length_m == mission.law.first_stage_length_m
    assert hold["hold_length_m"] == pytest.approx(mission.law.first_stage_length_m, abs=1.0)
    assert hold["hold_rate_m_s"] > 0.5  # the brake stopped a moving line (a snatch)
    assert hold["hold_end_s"] - hold["hold_start_s"] == pytest.approx(mission.law.hold_s, abs=flight.step_s)
    X = flight.history["X"]
    n, nphys = options.n_beads, 6 * (options.n_beads + 2) + 1
    aux = {name: X[:, nphys + i] for i, name in enumerate(AUX)}
    p = massive.parameters(mission.problem().scenario, options, sched.length_m, 0.0)
    length = X[:, nphys - 1] + aux["k"] * p[P["l_seg"]]
    inside = (aux["t"] > hold["hold_start_s"]) & (aux["t"] < hold["hold_end_s"])
    assert inside.sum() >= 3
    assert np.all(aux["locked"][inside] == 1) and np.all(aux["stage"][inside] == 1)
    assert np.ptp(length[inside]) == 0.0 and length[inside][0] == hold["hold_length_m"]
    swing = _swing(n).map(int(inside.sum()))
    theta = np.asarray(swing(X[inside, :nphys].T, aux["k"][inside], 1.0, p)).ravel()
    assert np.ptp(theta) > 1e-3  # rad: the swing goes on
    after = aux["t"] > hold["hold_end_s"]
    assert aux["locked"][after][0] == 0 and aux["stage"][after][0] == 2
    assert length[after][5] > hold["hold_length_m"] + 10.0


def test_the_final_lock_is_in_the_last_stage_near_the_law_length(yes2_hold):
    """The line locks after the hold at the passive stop (|V_r| below 0.05 m/s: the first step with
    V_r <= 0) within 3 % of L.  Why not closer: the law is designed on eq. (1), where the hold stops the
    reel inelastically (V_r := 0) on a rigid massless line; here the brake stops an elastic line (the
    capsule rebounds, the second stage starts at another rate), the line stretches, and its own mass
    (5.7 kg at 30 km beside the 14 kg capsule) adds its gravity gradient and the momentum flux.  Measured:
    -0.2 % here, -0.6 % for a massless stiff line (1 bead, E S 2e7 N), +1.9 % with 20 beads and drag
    (study yes2)."""
    mission, sol, sched, options, flight = yes2_hold
    assert flight.deployment_time_s > flight.hold["hold_end_s"] + 600.0
    assert -0.05 < flight.lock_rate_m_s <= 0.0
    assert flight.lock_length_m == pytest.approx(mission.length_m, rel=0.03)
    assert flight.cut_time_s > flight.deployment_time_s


def test_no_cut_while_the_reel_is_held(yes2_hold):
    """A hold of 2000 s, longer than half a libration (about 1600 s at 270 km): the chord passes the
    vertical while the reel is held, and the cut still waits for the final lock after it."""
    mission, sol, sched, options, _ = yes2_hold
    problem = mission.problem()
    flight = mf.fly(problem, dataclasses.replace(sched, hold_s=2000.0), options, keep_history=True)
    assert flight.hold["hold_end_s"] < flight.deployment_time_s < flight.cut_time_s
    X = flight.history["X"]
    n, nphys = options.n_beads, 6 * (options.n_beads + 2) + 1
    aux = {name: X[:, nphys + i] for i, name in enumerate(AUX)}
    inside = (aux["t"] > flight.hold["hold_start_s"]) & (aux["t"] < flight.hold["hold_end_s"])
    p = massive.parameters(problem.scenario, options, sched.length_m, 0.0)
    swing = _swing(n).map(int(inside.sum()))
    theta = np.asarray(swing(X[inside, :nphys].T, aux["k"][inside], 1.0, p)).ravel()
    assert theta.min() < 0 < theta.max()  # the chord passed the vertical in the hold


def test_the_start_pays_out_at_vr0_on_the_elliptic_orbit():
    """yes2's start (260 x 300 km, at perigee, Vr0 = 3 m/s): the capsule moves out from the base at
    Vr0 along the line, and the centre of mass is at perigee with the vis-viva speed
    sqrt(mu (2 / r_p - 1 / a)), horizontal (to 1e-9 relative: rounding)."""
    mission = missions.load("yes2")
    problem = mission.problem()
    options = dataclasses.replace(LINE, inclination_deg=mission.orbit.inclination_deg)
    s, orbit = problem.scenario, problem.orbit
    p = massive.parameters(s, options, mission.length_m, 0.0)
    x0, k0 = mf.start_state(problem, p, options, s.r0_m, 0.0, s.Vr0_m_s, 0.0)
    n = options.n_beads
    pos, vel = x0[:3 * (n + 2)].reshape(n + 2, 3), x0[3 * (n + 2):6 * (n + 2)].reshape(n + 2, 3)
    line = (pos[-1] - pos[0]) / np.linalg.norm(pos[-1] - pos[0])
    assert (vel[-1] - vel[0]) @ line == pytest.approx(s.Vr0_m_s, rel=1e-9)
    m = np.asarray(massive.body_masses(n, ca.DM(x0), k0, 1.0, p)).ravel()
    r_cm, v_cm = m @ pos / m.sum(), m @ vel / m.sum()
    vis_viva = np.sqrt(s.mu_earth_m3_s2 * (2 / orbit.perigee_radius_m - 1 / orbit.semi_major_axis))
    assert np.linalg.norm(r_cm) == pytest.approx(orbit.perigee_radius_m, rel=1e-9)
    assert np.linalg.norm(v_cm) == pytest.approx(vis_viva, rel=1e-9)
    assert abs(r_cm @ v_cm) / (np.linalg.norm(r_cm) * np.linalg.norm(v_cm)) < 1e-9
