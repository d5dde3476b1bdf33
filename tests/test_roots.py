"""RootSolver (ocp/roots.py): Newton, the Ipopt fallback, and honest failure."""

import shutil

import casadi as ca
import numpy as np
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


def test_answer_carries_its_jacobian_and_extra_outputs():
    """Residual, Jacobian and extra outputs all belong to the returned z (one evaluation)."""
    z, q = ca.SX.sym("z"), ca.SX.sym("q")
    fn = ca.Function("cubic_extra", [z, q], [z**3 - 2 * z + q, ca.vertcat(z**2, 2 * z)])
    res = RootSolver(fn, [-10.0], [10.0], tol=1e-12).solve([-1.77], [2.0])
    root = res.z[0]
    assert res.success and root == pytest.approx(ROOT, abs=1e-12)
    assert res.jacobian.shape == (1, 1) and res.jacobian[0, 0] == pytest.approx(3 * root**2 - 2, rel=1e-12)
    assert res.extra[0].shape == (2, 1)
    assert res.extra[0][:, 0] == pytest.approx([root**2, 2 * root], rel=1e-12)
    assert res.residual_norm == pytest.approx(abs(root**3 - 2 * root + 2), abs=1e-15)


def test_damped_newton_converges_where_full_steps_diverge():
    """atan(z - q) = 0: full Newton steps from |z - q| > 1.39 overshoot further each time;
    halving the step until |G| decreases brings it home without Ipopt."""
    z, q = ca.SX.sym("z"), ca.SX.sym("q")
    solver = RootSolver(ca.Function("atan", [z, q], [ca.atan(z - q)]), [-10.0], [10.0], tol=1e-12)
    res = solver.solve([3.5], [0.5], fallback=False)
    assert res.success and res.method == "newton" and res.z[0] == pytest.approx(0.5, abs=1e-12)


def test_compiled_newton_agrees_with_the_vm(tmp_path, monkeypatch):
    """native=True runs C code when a compiler exists (the VM otherwise) with the same answer."""
    monkeypatch.setenv("TLO_JIT_CACHE", str(tmp_path))
    z, q = ca.SX.sym("z", 2), ca.SX.sym("q", 2)
    fn = ca.Function("circle_line", [z, q], [ca.vertcat(z[0] ** 2 + z[1] ** 2 - q[0], z[0] - q[1] * z[1])])
    vm = RootSolver(fn, [-5, -5], [5, 5], tol=1e-13).solve([1.0, 0.5], [4.0, 2.0])
    compiled = RootSolver(fn, [-5, -5], [5, 5], tol=1e-13, native=True)
    assert compiled.native == (shutil.which("gcc") is not None)
    res = compiled.solve([1.0, 0.5], [4.0, 2.0])
    exact = [4 / np.sqrt(5), 2 / np.sqrt(5)]  # z0 = 2 z1 on the circle of radius 2
    assert res.success and vm.success and res.iterations == vm.iterations
    assert res.z == pytest.approx(exact, abs=1e-13) and vm.z == pytest.approx(exact, abs=1e-13)
    # rows are residuals, columns unknowns; exact Newton converges quadratically from here
    assert res.jacobian == pytest.approx(np.array([[2 * exact[0], 2 * exact[1]], [1.0, -2.0]]), rel=1e-12)
    assert res.iterations <= 5
