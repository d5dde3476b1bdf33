"""ocp/tangent.py: RK4 carrying its forward sensitivities, and the chain hook built on it."""

import casadi as ca
import numpy as np
import pytest

from ocp.integrators import rk4
from ocp.tangent import TangentChain, rk4_tangent

STEPS = 40


def _pendulum() -> ca.Function:
    """theta'' = -(g/l) sin theta - u theta' (u a damping rate, 1/s); p = g/l in 1/s^2."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 2), ca.SX.sym("p")
    return ca.Function("pendulum", [x, u, p], [ca.vertcat(x[1], -p * ca.sin(x[0]) - u[0] * x[1])])


def _chain(integrator, z):
    """Two stages: damping z[1] for z[0] s, then none for 1 + z[2]^2 s from the first's end with its rate
    halved (algebra between the stages); the outputs: the last state, and theta at the first's end."""
    f = _pendulum()
    x1, _ = integrator(f, STEPS)(ca.vertcat(0.3, 0.0), ca.vertcat(z[1], 7.0), 9.81, z[0])
    x2, traj = integrator(f, STEPS)(ca.vertcat(x1[0], 0.5 * x1[1]), 0, 9.81, 1 + z[2] ** 2)
    return ca.vertcat(x2, x1[0]), traj


Z = np.array([0.8, 0.2, 0.5])


def test_chain_derivative_equals_casadis_jacobian_of_the_plain_chain():
    """The carried tangent is the derivative of the same discrete RK4 map: equal to CasADi's AD of the
    unrolled chain to rounding (1e-12 relative), and so are the values and the trajectory."""
    z = ca.MX.sym("z", 3)
    plain, traj = _chain(rk4, z)
    reference = ca.Function("ref", [z], [plain, ca.jacobian(plain, z), traj])
    chain = TangentChain(z)
    out, traj_t = _chain(chain, z)
    carried = ca.Function("tangent", [z], chain.close([out, chain.derivative(out), traj_t]))
    for got, want in zip(carried(Z), reference(Z)):
        got, want = np.asarray(ca.densify(got)), np.asarray(ca.densify(want))
        assert got == pytest.approx(want, rel=1e-12, abs=1e-14)


def test_the_duration_tangent_is_the_state_rate_to_rk4_accuracy():
    """Independent of AD: d x(T)/dT is the right-hand side at the end, up to RK4's error (relative
    O((h w)^4) = 1.6e-5 for h = 0.02 s, w = 3.1 rad/s; 6.5e-7 measured), and a stage that depends on
    z[0] alone carries one column."""
    f = _pendulum()
    seed = ca.Sparsity.triplet(1, 3, [0], [0])  # d(duration)/dz = (1, 0, 0)
    F, pattern = rk4_tangent(f, STEPS, (2, 3, (0, 0, 0, 0), ()), (2, 3, (0, 0, 0, 0), ()),
                             (1, 3, tuple(seed.colind()), tuple(seed.row())))
    xf, Sf, _ = F([0.3, 0.0], ca.DM(2, 3), [0.2, 7.0], ca.DM(2, 3), 9.81, Z[0], ca.DM(seed, 1.0))
    rate = np.asarray(f(xf, [0.2, 7.0], 9.81)).ravel()
    assert np.asarray(ca.densify(Sf))[:, 0] == pytest.approx(rate, rel=1e-5)
    assert ca.Sparsity(*pattern[:2], list(pattern[2]), list(pattern[3])).get_col() == [0, 0]  # column 0 only


def test_placeholders_are_replaced_once_each():
    """close() keeps one call per integration (no copies of earlier stages inside later ones)."""
    z = ca.MX.sym("z", 3)
    chain = TangentChain(z)
    out, traj = _chain(chain, z)
    fn = ca.Function("tangent", [z], chain.close([out, chain.derivative(out), traj]))
    calls = [fn.instruction_MX(k) for k in range(fn.n_instructions()) if fn.instruction_id(k) == ca.OP_CALL]
    assert len(calls) == 2
