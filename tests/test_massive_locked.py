"""The massive plant's locked block and its steps (ocp.problems.massive_locked, massive_step.step_size).

The locked block rewrites the plant's right-hand side for a fixed chain; it is checked against the
general step (models.massive.rhs through ocp.problems.massive_step) flying the same locked line, and the
pay-out step's bound against the bead chain's eigenvalues computed here.
"""

import casadi as ca
import numpy as np
import pytest

from models import massive
from models.deorbit import DeorbitProblem
from models.massive import PlantOptions
from models.scenario import Scenario
from ocp.problems import massive_flight as mf
from ocp.problems import massive_locked as ml
from ocp.problems import massive_step as ms


def _locked_line(n=6, r0_m=5000.0, length_m=10000.0):
    """A line of r0_m locked at the start (zero law) whose schedule length puts l_seg at length_m / (n + 1):
    some beads are out and some stowed; the step state after the lock, its parameters, the zero law."""
    scen = Scenario().replace(r0_m=r0_m)
    problem = DeorbitProblem.circular(scen, 400.0)
    law = ca.Function("zero_law", [ca.SX.sym(c) for c in "tlv"] + [ca.SX.sym("q", 1)], [ca.SX(0)])
    sched = mf.Schedule("zero", law, np.zeros(1), length_m, lock_time_s=1e-9)
    opts = PlantOptions(n_beads=n, inclination_deg=30.0, tether_linear_density_kg_m=0.19e-3,
                        in_plane_deg=20.0)
    n, p, h, X, pa, _, atm = mf._setup(problem, sched, opts, 0.0, 100.0)
    X = np.asarray(ms.block(n, law, atm)[0](X, pa)).ravel()  # locks in its first step, then stands still
    return n, X, pa, law, atm


def test_locked_block_step_is_the_plants_own_step_on_a_locked_line():
    """The locked step (fixed chain, constants once) and the general step (models.massive.rhs at locked =
    1, flown as a hold: stage 1, no release) from the same locked state with stowed beads, 200 steps of
    the same h: the same positions to 1e-12 relative (the chain's shape to 1e-6 m) and velocities to
    1e-6 m/s (only the order of the arithmetic differs: a rounding of the 6.8e6 m positions, 1e-9 m,
    moves a bead at the top axial frequency, 60 rad/s, by 6e-8 m/s)."""
    n, X, pa, law, atm = _locked_line()
    nphys, npl, nq = 6 * (n + 2) + 1, len(massive.PARAM_NAMES), 1
    aux = {a: nphys + i for i, a in enumerate(ms.AUX)}
    assert X[aux["locked"]] == 1 and X[aux["stage"]] == 2 and 0 < X[aux["k"]] < n  # stowed beads
    pa = pa.copy()
    pa[npl + nq + ms.EXTRA.index("h_locked")] = ms.step_size(pa[:npl], n, X[nphys - 1])
    X[aux["th_prev"]] = 1.0  # no cut
    general, lean = ms.functions(n, law, atm)[1], ml.step_function(n, nq)
    xs, ks, ps = ca.SX.sym("x", nphys), ca.SX.sym("k"), ca.SX.sym("p", npl)
    C = ca.Function("c", [xs, ks, ps], [ml._constants(n, xs, ks, ps)])(X[:nphys], X[aux["k"]], pa[:npl])
    held = X.copy()
    held[aux["stage"]], held[aux["hold_end"]] = 1.0, 1e30  # the general step flies a hold's locked line
    a, b = held, X
    for _ in range(200):
        a, b = np.asarray(general(a, pa)).ravel(), np.asarray(lean(b, C, pa)).ravel()
    assert a[aux["t"]] == b[aux["t"]] > 200 * 0.01
    pos_a, pos_b = (x[:3 * (n + 2)].reshape(n + 2, 3) for x in (a, b))
    np.testing.assert_allclose(pos_b, pos_a, rtol=1e-12)
    np.testing.assert_allclose(pos_b - pos_b[0], pos_a - pos_a[0], rtol=0, atol=1e-6)  # the chain, m
    np.testing.assert_allclose(b[3 * (n + 2):6 * (n + 2)], a[3 * (n + 2):6 * (n + 2)], rtol=0, atol=1e-6)
    assert abs(b[aux["peak_T"]] / a[aux["peak_T"]] - 1) < 1e-5  # the 4 mm stretch to 1e-9 m


def test_the_pay_out_step_bound_is_above_the_chains_top_axial_mode():
    """Paying out, the exit segment is the brake's rod: the chain of k beads (mass lambda l_seg; the head
    with half a segment plus the rod's lambda l0, l0 in [beta, 1 + beta] l_seg) and the capsule on springs
    EA / l_seg.  Its largest axial angular frequency (the eigenvalues of M^-1 K) stays below the bound
    2 c / l_seg of massive_step.step_size for every k and head mass."""
    lam, ea, lseg, m_a = 0.19e-3, 2e5, 1485.7, 15.85
    bound = 2 * np.sqrt(ea / lam) / lseg
    for k in (1, 2, 5, 20):
        for l0 in (0.25, 0.5, 1.25):
            m = np.full(k + 1, lam * lseg)
            m[0] = lam * lseg / 2 + lam * l0 * lseg  # the head
            m[-1] = m_a + lam * lseg / 2
            K = np.zeros((k + 1, k + 1))
            for i in range(k):
                K[i:i + 2, i:i + 2] += ea / lseg * np.array([[1, -1], [-1, 1]])
            top = np.sqrt(np.max(np.linalg.eigvals(K / m[:, None]).real))
            assert top < bound, (k, l0, top / bound)
    p = np.zeros(len(massive.PARAM_NAMES))
    for name, value in (("EA", ea), ("lambda", lam), ("l_seg", lseg), ("m_A", m_a), ("M_s", 6000.0),
                        ("zeta", 0.05), ("beta", 0.25), ("r0", 100.0)):
        p[massive.P[name]] = value
    limit = ms.stability_limit(np.sqrt(2) * 0.05)
    assert ms.step_size(p, 20) * bound == pytest.approx(ms.H_MARGIN * limit, rel=1e-9)


def test_the_steps_of_fewer_beads_fly_the_same_line(monkeypatch):
    """12 beads at 400 km (0.19 g/m, the relay law): flown with the steps of 3, 6 and 9 beads while few
    are out (massive_advance.levels) and with the 12-bead step alone, the same lock, cut and entry angle
    to rounding (the stowed beads only ride with the base; 1e-9 relative, 1e-8 deg)."""
    from ocp.problems import massive_advance
    from ocp.problems.relay import solve_relay

    problem = DeorbitProblem.circular(Scenario(), 400.0)
    sched = mf.relay_schedule(solve_relay(problem, 31200.0))
    opts = PlantOptions(n_beads=12, inclination_deg=63.0, tether_linear_density_kg_m=0.19e-3)
    assert massive_advance.levels(12) == (3, 6, 9, 12)
    levelled = mf.fly(problem, sched, opts).summary()
    monkeypatch.setattr(massive_advance, "levels", lambda n: (n,))
    full = mf.fly(problem, sched, opts).summary()
    assert levelled["status"] == full["status"] == "converged"
    assert abs(levelled["entry_angle_deg"] - full["entry_angle_deg"]) < 1e-8
    for key in ("lock_length_m", "deployment_time_s", "cut_time_s", "peak_tension_N", "beads_born"):
        assert levelled[key] == pytest.approx(full[key], rel=1e-9), key
