"""Direct multiple shooting and the structure analysis on textbook problems with closed forms.

1. Minimum-time double integrator x'' = u, |u| <= 1, (1, 0) -> (0, 0): bang-bang,
   u = -1 on [0, 1), u = +1 on [1, 2], t_f = 2; costates lambda = (1, 1 - t);
   H = lambda^T f = -1 = -d(phi)/d(t_f) for phi = t_f (Bryson & Ho 1975, sec. 7.3).
2. Singular arc: x' = u, |u| <= 1, x(0) = 1, minimise int_0^2 x^2 dt (written as a
   state J' = x^2): u = -1 on [0, 1), then the singular arc u = 0, x = 0; J* = 1/3;
   lambda_x = (1 - t)^2 on [0, 1], 0 after; lambda_J = 1; H = 0.
3. The double integrator with the path constraint v >= -1/2: accelerate to
   v = -1/2 (t = 0.5), coast, brake from t = 2: t_f = 2.5.
"""

import shutil
from functools import lru_cache

import casadi as ca
import numpy as np
import pytest

from ocp.problem import Guess, OptimalControlProblem, ProblemData
from ocp.shooting import ShootingOptions, multiple_shooting
from ocp.structure import analyse


@lru_cache(maxsize=None)
def double_integrator(path: bool = False) -> OptimalControlProblem:
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 0)
    f = ca.Function("double_integrator", [x, u, p], [ca.vertcat(x[1], u)], ["x", "u", "p"], ["xdot"])
    xf, tf, q = ca.SX.sym("xf", 2), ca.SX.sym("tf"), ca.SX.sym("q", 0)
    phi = ca.Function("min_time", [xf, tf, q], [tf])
    c = ca.Function("speed", [x, u, p], [x[1]]) if path else None
    return OptimalControlProblem(f, phi, path=c)


@lru_cache(maxsize=None)
def singular_problem() -> OptimalControlProblem:
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 0)
    f = ca.Function("singular", [x, u, p], [ca.vertcat(u, x[0] ** 2)], ["x", "u", "p"], ["xdot"])
    xf, tf, q = ca.SX.sym("xf", 2), ca.SX.sym("tf"), ca.SX.sym("q", 0)
    return OptimalControlProblem(f, ca.Function("cost", [xf, tf, q], [xf[1]]))


def di_data(tf_upper=10.0, path=False):
    extra = {"path_lower": -0.5, "path_upper": 0.5} if path else {}
    problem = double_integrator(True) if path else double_integrator()
    return ProblemData(problem, [], [1.0, 0.0], -1.0, 1.0, 0.1, tf_upper,
                       final_lower=[0, 0], final_upper=[0, 0], **extra)


DI_GUESS = Guess([0.0, 3.0], [[1.0, 0.0], [0.0, 0.0]], [[0.0]])


@pytest.mark.parametrize("integrator", ["rk4", "cvodes"])
def test_min_time_double_integrator_switch_and_costates(integrator):
    n = 40  # even: the switch at t = 1 = t_f / 2 falls on a node
    sol = multiple_shooting(double_integrator(), ShootingOptions(intervals=n, integrator=integrator)).solve(
        di_data(), DI_GUESS)
    assert sol.success, sol.status
    # RK4 is exact for piecewise-constant u on this polynomial system; the tolerance is Ipopt's
    assert sol.tf == pytest.approx(2.0, abs=1e-6)
    st = analyse(sol)
    assert st.sequence == ("lower", "upper"), st.describe()
    assert st.switch_times == pytest.approx([1.0], abs=1e-6)
    assert st.is_bang_bang_one_switch and st.sign_agrees
    if integrator == "rk4":  # L-BFGS multipliers (cvodes) are less accurate
        np.testing.assert_allclose(sol.costates[:, 0], 1.0, atol=1e-5)
        np.testing.assert_allclose(sol.costates[:, 1], 1.0 - sol.t, atol=1e-5)
        np.testing.assert_allclose(st.hamiltonian, -1.0, atol=1e-5)


def test_odd_grid_switch_read_from_the_impulse():
    """With N odd the switch falls inside an interval; reading it as an impulse-conserving
    switch recovers t = 1 to O(h^2) (h = 2/41, so 1e-2 is ample and still fails a grid snap of h/2)."""
    sol = multiple_shooting(double_integrator(), ShootingOptions(intervals=41)).solve(di_data(), DI_GUESS)
    st = analyse(sol)
    assert sol.success and st.sequence == ("lower", "upper")
    assert st.switch_times[0] == pytest.approx(1.0, abs=1e-2)
    assert sol.tf == pytest.approx(2.0, abs=2e-3)


def test_singular_arc_found_with_its_costates():
    n = 40
    data = ProblemData(singular_problem(), [], [1.0, 0.0], -1.0, 1.0, 2.0, 2.0)
    guess = Guess([0.0, 2.0], [[1.0, 0.0], [0.0, 0.5]], [[0.0]])
    sol = multiple_shooting(singular_problem(), ShootingOptions(intervals=n, substeps=4)).solve(data, guess)
    assert sol.success, sol.status
    assert sol.objective == pytest.approx(1.0 / 3.0,
                                          abs=1e-6)  # RK4 with 4 substeps on a cubic: exact to 1e-8
    st = analyse(sol)
    assert st.sequence == ("lower", "interior"), st.describe()
    assert st.arcs[1].state_bounds == ()  # singular, not a state-constrained arc
    assert st.switch_times == pytest.approx([1.0], abs=1e-6)
    lam_x = np.where(sol.t < 1.0, (1.0 - sol.t) ** 2, 0.0)
    # discrete adjoint of RK4 vs the continuous costate: O(h^2) with h = 0.05
    np.testing.assert_allclose(sol.costates[:, 0], lam_x, atol=5e-3)
    np.testing.assert_allclose(sol.costates[:, 1], 1.0, atol=1e-6)
    assert st.sign_agrees
    assert np.max(np.abs(st.hamiltonian)) < 5e-3


def test_path_constraint_gives_a_coasting_arc():
    sol = multiple_shooting(double_integrator(True), ShootingOptions(intervals=50)).solve(
        di_data(path=True), DI_GUESS)
    assert sol.success, sol.status
    assert sol.tf == pytest.approx(2.5, abs=1e-6)
    st = analyse(sol)
    assert st.sequence == ("lower", "interior", "upper"), st.describe()
    assert st.switch_times == pytest.approx([0.5, 2.0], abs=1e-6)
    assert np.min(sol.x[:, 1]) >= -0.5 - 1e-7


def test_warm_start_and_resampled_guess():
    ms = multiple_shooting(double_integrator(), ShootingOptions(intervals=40))
    assert ms is multiple_shooting(double_integrator(), ShootingOptions(intervals=40))  # built once
    cold = ms.solve(di_data(), DI_GUESS)
    warm = ms.solve(di_data(), cold)
    assert warm.warm and warm.success and warm.iterations <= 2
    assert warm.tf == pytest.approx(cold.tf, abs=1e-9)
    other = multiple_shooting(double_integrator(), ShootingOptions(intervals=20)).solve(di_data(), cold)
    assert not other.warm and other.success and other.tf == pytest.approx(2.0, abs=1e-6)


def test_failures_are_flagged_not_reported_optimal():
    ms = multiple_shooting(double_integrator(), ShootingOptions(intervals=20))
    infeasible = ms.solve(di_data(tf_upper=1.0), DI_GUESS)  # needs t_f = 2
    assert not infeasible.success and infeasible.constraint_violation > 1e-3
    acceptable = multiple_shooting(double_integrator(), ShootingOptions(
        intervals=20, ipopt={"tol": 1e-30, "acceptable_tol": 1e-2, "acceptable_iter": 1})).solve(
        di_data(), DI_GUESS)
    assert acceptable.status == "Solved_To_Acceptable_Level"
    assert acceptable.acceptable_only and not acceptable.success


@pytest.mark.parametrize("kwargs, match", [
    ({"intervals": 1}, "intervals"), ({"integrator": "euler"}, "integrator"),
    ({"substeps": 0}, "substeps"), ({"cvodes_tol": 1.0}, "cvodes_tol"), ({"expand": 1.5}, "expand"),
    ({"native": True, "integrator": "cvodes"}, "native"), ({"native": "yes"}, "native")])
def test_bad_options_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ShootingOptions(**kwargs)


def test_bad_data_are_refused():
    with pytest.raises(ValueError, match="control_lower"):
        ProblemData(double_integrator(), [], [1.0, 0.0], 1.0, -1.0, 0.1, 10.0)
    with pytest.raises(ValueError, match="final-time"):
        ProblemData(double_integrator(), [], [1.0, 0.0], -1.0, 1.0, 0.0, 10.0)
    with pytest.raises(ValueError, match="initial_state"):
        ProblemData(double_integrator(), [], [1.0], -1.0, 1.0, 0.1, 10.0)
    with pytest.raises(ValueError, match="state_scale"):
        ProblemData(double_integrator(), [], [1.0, 0.0], -1.0, 1.0, 0.1, 10.0, state_scale=[1.0, 0.0])


@lru_cache(maxsize=None)
def min_max_problem() -> OptimalControlProblem:
    """Double integrator with a static parameter s (the tail of p and q) and |u| <= s as a path
    constraint; minimise s."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 1)
    f = ca.Function("di_static", [x, u, p], [ca.vertcat(x[1], u)])
    xf, tf, q = ca.SX.sym("xf", 2), ca.SX.sym("tf"), ca.SX.sym("q", 1)
    c = ca.Function("within_s", [x, u, p], [ca.vertcat(u - p[0], u + p[0])])
    return OptimalControlProblem(f, ca.Function("s", [xf, tf, q], [q[0]]), path=c, n_static=1)


MIN_MAX_DATA = ProblemData(min_max_problem(), [3.0], [0.0, 0.0], -10.0, 10.0, 2.0, 2.0, q=[0.0],
                           final_lower=[1, 0], final_upper=[1, 0], path_lower=[-np.inf, 0],
                           path_upper=[0, np.inf], static_lower=[0.0], static_upper=[10.0])
MIN_MAX_GUESS = Guess([0.0, 2.0], [[0.0, 0.0], [1.0, 0.0]], [[0.0]])


def test_min_max_with_a_static_parameter():
    """Rest to rest over x = 1 in t_f = 2 with the least peak |u|: u = s on [0, 1), -s on [1, 2],
    so x(2) = s = 1 (Bryson & Ho 1975, the min-max problem as a Mayer problem in s)."""
    ms = multiple_shooting(min_max_problem(), ShootingOptions(intervals=40))
    sol = ms.solve(MIN_MAX_DATA, MIN_MAX_GUESS)
    assert sol.success, sol.status
    # RK4 is exact here and the switch at t = 1 falls on a node: Ipopt's tolerance
    assert sol.static == pytest.approx([1.0], abs=1e-6)
    assert sol.objective == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(sol.u[:20, 0], 1.0, atol=1e-5)


def test_expanded_unexpanded_and_compiled_nlps_agree(tmp_path, monkeypatch):
    """The same NLP as one MX graph over a map, expanded to SX, and with compiled derivatives
    (path constraints and a static parameter included): the same iterates, so the same answer
    to rounding and the same iteration count; the warm instance reuses the compiled functions."""
    monkeypatch.setenv("TLO_JIT_CACHE", str(tmp_path))
    assert ShootingOptions(intervals=12, substeps=3).expanded and not ShootingOptions(intervals=50).expanded
    assert ShootingOptions(intervals=50).compiled and not ShootingOptions(intervals=12, substeps=3).compiled
    assert not ShootingOptions(integrator="cvodes").compiled
    sols = [multiple_shooting(min_max_problem(), ShootingOptions(intervals=10, **kw)).solve(
        MIN_MAX_DATA, MIN_MAX_GUESS) for kw in ({"expand": False, "native": False}, {"expand": True},
                                                {"native": True}, {"expand": False})]
    for sol in sols:
        assert sol.success, sol.status
        assert sol.iterations == sols[0].iterations
        np.testing.assert_allclose(sol.w, sols[0].w, rtol=0, atol=1e-10)
        np.testing.assert_allclose(sol.costates, sols[0].costates, rtol=0, atol=1e-8)
    native = multiple_shooting(min_max_problem(), ShootingOptions(intervals=10, native=True))
    assert len(native.blocks.block_functions) == 2
    if shutil.which("gcc"):  # without a compiler the same functions run in the virtual machine
        assert all(f.is_a("External") for f in native.blocks.block_functions)
    assert multiple_shooting(min_max_problem(), ShootingOptions(intervals=10, expand=True)).blocks is None
    warm = native.solve(MIN_MAX_DATA, sols[2])
    assert warm.warm and warm.success and warm.iterations <= 2


@lru_cache(maxsize=None)
def quadratic_problem() -> OptimalControlProblem:
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 0)
    f = ca.Function("lq", [x, u, p], [ca.vertcat(u, x[0] ** 2 + u ** 2)])
    xf, tf, q = ca.SX.sym("xf", 2), ca.SX.sym("tf"), ca.SX.sym("q", 0)
    return OptimalControlProblem(f, ca.Function("J", [xf, tf, q], [xf[1]]))


def test_free_initial_state():
    """x' = u, min int_0^1 (x^2 + u^2) dt with x(1) = 1 and x(0) free: x'' = x with the
    transversality condition lambda(0) = 0, i.e. x'(0) = 0, so x = cosh t / cosh 1 and
    J = x(1) x'(1) = tanh 1."""
    data = ProblemData(quadratic_problem(), [], [0.0, 0.0], -10.0, 10.0, 1.0, 1.0,
                       initial_lower=[-5.0, 0.0], initial_upper=[5.0, 0.0],
                       final_lower=[1.0, -np.inf], final_upper=[1.0, np.inf])
    sol = multiple_shooting(quadratic_problem(), ShootingOptions(intervals=100, substeps=2)).solve(
        data, Guess([0.0, 1.0], [[0.0, 0.0], [1.0, 1.0]], [[1.0]]))
    assert sol.success, sol.status
    # piecewise-constant u on h = 0.01: errors O(h) in x(0), O(h^2) in J
    assert sol.x[0, 0] == pytest.approx(1 / np.cosh(1.0), abs=5e-3)
    assert sol.objective == pytest.approx(np.tanh(1.0), abs=1e-4)
    assert abs(sol.costates[0, 0]) < 1e-2  # transversality: lambda_x(0) = 0


@lru_cache(maxsize=None)
def nonlinear_problem() -> OptimalControlProblem:
    """A pendulum x0'' = s u - sin x0 with every kind of term nonlinear: a static gain s (the tail
    of p and q), objective x0(t_f)^2 + s t_f, terminal x0 x1 + s, path x1 u + s."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 2)
    f = ca.Function("pendulum", [x, u, p], [ca.vertcat(x[1], p[1] * u - p[0] * ca.sin(x[0]))])
    xf, tf, q = ca.SX.sym("xf", 2), ca.SX.sym("tf"), ca.SX.sym("q", 1)
    return OptimalControlProblem(
        f, ca.Function("phi", [xf, tf, q], [xf[0] ** 2 + q[0] * tf]), n_static=1,
        terminal=ca.Function("psi", [xf, tf, q], [xf[0] * xf[1] + q[0]]),
        path=ca.Function("c", [x, u, p], [x[1] * u + p[1]]))


@pytest.mark.parametrize("substeps, native", [(1, False), (3, False), (3, True)])
def test_block_derivatives_equal_casadis(substeps, native):
    """The block Jacobian and Hessian (ocp.blocks; in the VM and compiled) equal CasADi's own
    derivatives of the same NLP at a random point with random multipliers, scales included: same
    sparsity, values to rounding."""
    ms = multiple_shooting(nonlinear_problem(), ShootingOptions(intervals=7, substeps=substeps,
                                                                expand=False, native=native))
    data = ProblemData(nonlinear_problem(), [1.3, 0.7], [0.2, 0.1], -2.0, 2.0, 0.5, 5.0, q=[0.7],
                       terminal_scale=[3.0], path_scale=[0.5], state_scale=[2.0, 0.3], control_scale=[1.5],
                       time_scale=2.5, objective_scale=4.0, static_scale=[1.7], static_lower=[0.1],
                       static_upper=[3.0])
    reference = ca.nlpsol("reference", "ipopt", ms._nlp_ad, {"expand": False})  # CasADi's AD
    rng = np.random.default_rng(1)
    w, lam = rng.uniform(0.2, 1.2, ms.n_w), rng.normal(size=ms.n_g)
    par = data.nlp_parameters()
    for name, mine, args in (("nlp_jac_g", ms.blocks.jac_g, [w, par]),
                             ("nlp_hess_l", ms.blocks.hess_lag, [w, par, 0.8, lam])):
        ref, got = reference.get_function(name)(*args), mine(*args)
        ref, got = (ref[-1], got[-1]) if isinstance(ref, tuple) else (ref, got)
        assert got.sparsity() == ref.sparsity(), name
        np.testing.assert_allclose(got.nonzeros(), ref.nonzeros(), rtol=1e-12, atol=1e-12, err_msg=name)
