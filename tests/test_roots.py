"""RootSolver (ocp/roots.py): Newton, the Ipopt fallback, and honest failure."""

import casadi as ca
import pytest

from ocp.roots import RootSolver

ROOT = -1.7692923542386314  # the real root of z^3 - 2 z + 2


def _cubic_solver():
    """z^3 - 2 z + q = 0 with a 3-iteration limit, so Newton from afar cannot finish."""
    z, q = ca.SX.sym("z"), ca.SX.sym("q")
    return RootSolver(ca.Function("cubic", [z, q], [z**3 - 2 * z + q]), [-10.0], [10.0], tol=1e-12,
                      max_iter=3)


def test_newton_converges_near_root():
    res = _cubic_solver().solve([-1.77], [2.0])
    assert res.success and res.method == "newton" and res.z[0] == pytest.approx(ROOT, abs=1e-12)


def test_ipopt_rescues_newton_at_its_limit():
    res = _cubic_solver().solve([8.0], [2.0])
    assert res.method == "ipopt" and res.success, res
    assert res.z[0] == pytest.approx(ROOT, abs=1e-10) and res.residual_norm <= 1e-12


def test_without_fallback_newton_failure_stands():
    res = _cubic_solver().solve([8.0], [2.0], fallback=False)
    assert not res.success and res.method == "newton" and res.status


def test_no_root_in_bounds_is_reported_as_failure():
    """z^3 - 2 z + 2000 = 0 has its only real root at -12.7, outside Ipopt's bounds [-10, 10]."""
    res = _cubic_solver().solve([5.0], [2000.0])
    assert not res.success and res.status and res.residual_norm > 1e-6
