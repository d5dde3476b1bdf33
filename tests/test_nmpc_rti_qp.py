"""The RTI NMPC's QP solver (ocp.problems.soft_qp) against independent references.

References: numpy's pivoted dense solve (the LDL' written out in SX, any pivot order of a quasi-definite
matrix), and qpOASES (an active-set solver, CasADi's conic interface, numeric: its failure would only fail
this test) on the unnormalised QP of the module doc, posed directly, at every re-plan of one sample flown
with 3x the 1-sigma errors (400 km).  The objective (unit: a 1e-4 rad entry miss squared) may exceed
qpOASES's by 1e-5 (the interior point stops at its complementarity floor; 2.5e-6 here), the step may differ
by 1e-4 in its units (Tmax, 1 / w: 0.25 mN on a tension; 3.5e-5 here, where the objective is flat).
"""

import casadi as ca
import numpy as np
import pytest

from ocp.problems import closed_loop_chain as cl
from ocp.problems import closed_loop_nominal as cln
from ocp.problems import nmpc_rti as rti
from ocp.problems import soft_qp
from ocp.problems.controllers import Actuator, Sensors
from ocp.problems.monte_carlo import Dispersions, sample

SEED = 20091


def test_the_written_out_ldl_solves_a_quasi_definite_system_in_any_pivot_order():
    rng = np.random.default_rng(1)
    n1, n2 = 5, 4
    M = rng.normal(size=(n1, n1))
    A = rng.normal(size=(n2, n1))
    K = np.block([[M @ M.T + np.eye(n1), A.T], [A, -np.diag(rng.uniform(1e-3, 1, n2))]])
    S = ca.SX.sym("K", n1 + n2, n1 + n2)
    b = ca.SX.sym("b", n1 + n2)
    rhs = rng.normal(size=n1 + n2)
    for order in (list(range(n1 + n2)), [8, 2, 6, 0, 7, 1, 5, 3, 4]):
        solve = soft_qp.ldl_solver([[S[i, j] for j in range(n1 + n2)] for i in range(n1 + n2)], order)
        x = np.asarray(ca.Function("f", [S, b], [solve(ca.vertsplit(b))])(K, rhs)).ravel()
        np.testing.assert_allclose(x, np.linalg.solve(K, rhs), rtol=0, atol=1e-12)


def _reference(H, g, A, lower, upper, lbx, ubx):
    """(v, objective) of the QP of soft_qp's module doc, unnormalised, by qpOASES: v and one slack per row."""
    nv, m = H.shape[0], A.shape[0]
    lo, up = list(rti.LOWER_ROWS), list(rti.UPPER_ROWS)
    eye = np.eye(m)
    rows = np.vstack([np.hstack([A[lo], eye[lo]]), np.hstack([A[up], -eye[up]])])
    Hf = np.block([[H, np.zeros((nv, m))], [np.zeros((m, nv)), soft_qp.SLACK_QUADRATIC * eye]])
    gf = np.concatenate([g, soft_qp.SLACK_WEIGHT * np.ones(m)])
    inf = np.inf * np.ones(len(up))
    solver = ca.conic("ref", "qpoases", {"h": ca.DM(Hf).sparsity(), "a": ca.DM(rows).sparsity()},
                      {"printLevel": "none", "error_on_fail": True})
    sol = solver(h=Hf, g=gf, a=rows, lba=np.concatenate([lower[lo], -inf]),
                 uba=np.concatenate([np.inf * np.ones(len(lo)), upper[up]]),
                 lbx=np.concatenate([lbx, np.zeros(m)]), ubx=np.concatenate([ubx, np.inf * np.ones(m)]))
    return np.asarray(sol["x"]).ravel()[:nv], float(sol["cost"])


def _objective(v, H, g, A, lower, upper):
    """The QP's objective at v with the least slacks that make its rows hold."""
    lo, up = list(rti.LOWER_ROWS), list(rti.UPPER_ROWS)
    s = np.zeros(A.shape[0])
    s[lo] = np.maximum(0, lower[lo] - A[lo] @ v)
    s[up] = np.maximum(s[up], A[up] @ v - upper[up])
    return 0.5 * v @ H @ v + g @ v + soft_qp.SLACK_WEIGHT * s.sum() + 0.5 * soft_qp.SLACK_QUADRATIC * s @ s


@pytest.mark.slow
def test_the_interior_point_equals_qpoases_on_every_replan_of_a_sample_at_3x(problem_400, relay_400):
    nom = cln.nominal(problem_400, relay_400, 10.0)
    d = sample(1, SEED, 3, Dispersions().scaled(3.0))
    s = cln.sensor_noise(1, SEED, 3, Sensors(), nom) * 3.0
    ctrl = cl.controller("nmpc_rti", nom)
    seen, command = [], ctrl.command

    def recording(phase, k, t, x_hat, running):
        if ctrl.flags[phase][k] and float(running) and float(ctrl.plan[-1] - t) > rti.MIN_HORIZON_S:
            seen.append((np.asarray(x_hat, dtype=float).ravel(), ctrl.plan, float(t)))
        return command(phase, k, t, x_hat, running)

    ctrl.command = recording
    cl.march(nom, ctrl, Actuator(), d[0], s[0], "rest", 3.0)
    assert len(seen) > 30
    qp_data = rti._qp_data(problem_400.model)
    sym = [ca.MX.sym(f"a{i}", qp_data.sparsity_out(i)) for i in range(7)]
    ipm = ca.Function("ipm", sym, list(soft_qp.solve(*sym, rti.LOWER_ROWS, rti.UPPER_ROWS)))
    step, gap = 0.0, 0.0
    for z, plan, t in seen:
        shifted = rti._shift(plan, t)
        *data, finite = qp_data(z, shifted[:rti.INTERVALS], shifted[-1], t, ctrl.qn)
        assert float(finite) == 1
        v, ok = ipm(*data)
        assert float(ok) == 1
        v = np.asarray(v).ravel()
        data = [np.asarray(a, dtype=float).squeeze(axis=1) if a.shape[1] == 1 else np.asarray(a)
                for a in data]
        ref, cost = _reference(*data)
        assert np.all(v >= data[5]) and np.all(v <= data[6])
        step, gap = max(step, np.abs(v - ref).max()), max(gap, _objective(v, *data[:5]) - cost)
    assert gap < 1e-5 and step < 1e-4, (gap, step)
