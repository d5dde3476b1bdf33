"""Warm re-solves of the N = 200 tether OCP (ocp.shooting, Ipopt's warm_start_init_point).

1. From its own solution: the cold solve's answer.  The point is a KKT point to tol, and the warm
   start keeps its multipliers (``WARM_MULT_PUSH``), so Ipopt accepts it at iteration 0: objective to
   1e-9 relative, states to 1e-6 of their scales.  (With the former push of 1e-9 one barrier step
   to mu = 9e-10 moved the objective by 3e-7: two answers within tol, not the same one.)
2. From a neighbouring case (L + 500 m, the fine L sweep's step): converged, Solve_Succeeded, its
   constraint violation within tol, fewer iterations than cold, and the cold solve's answer of that
   case to the barrier offset: both stop at tol 1e-8 but at different barrier parameters (the cold
   solve at mu 3e-9, the warm one at 9e-10), which moves this bang-bang optimum's objective by about
   3e-7 relative (measured), so the bound is 2e-6; t_f to 1e-5, the states to 2e-3 of their scales
   (measured 4e-4 in V_r) and the controls to 1e-3 of Tmax but on the two intervals of the switch,
   where the control is interior and weakly determined (3e-3 of Tmax there, measured).
3. From the same solution to a case with no feasible deployment (Tmax 5 % above the friction T1):
   not converged, the status says why, the violation is reported, and the next call's status is its own
   (the buffered call's stats are per call).
4. The buffered call (ocp.buffered) gives the plain ``solver(**args)`` numbers exactly and refuses a
   vector of the wrong size.
"""

import casadi as ca
import numpy as np
import pytest

from ocp.buffered import Buffered
from ocp.problems.tether_ocp import TetherOCPOptions, relay_guess, tether_data, tether_problem
from ocp.shooting import multiple_shooting

L = 31200.0
TMAX = 2.5
TOL = 1e-8  # the shooting default


@pytest.fixture(scope="module")
def case(problem_400, relay_400):
    options = TetherOCPOptions(intervals=200, ipopt=(("max_iter", 60),))  # 21 cold iterations are needed
    ms = multiple_shooting(tether_problem(problem_400.model), options.shooting())
    data = tether_data(problem_400, L, TMAX, options)
    cold = ms.solve(data, relay_guess(relay_400))
    assert cold.success and not cold.warm
    return problem_400, options, ms, data, cold


def test_warm_from_its_own_solution_is_the_cold_answer(case):
    _, _, ms, data, cold = case
    warm = ms.solve(data, cold)
    assert warm.warm and warm.success and warm.status == "Solve_Succeeded"
    assert warm.iterations == 0 and warm.constraint_violation <= TOL
    assert warm.objective == pytest.approx(cold.objective, rel=1e-9, abs=0)
    np.testing.assert_allclose(warm.x / data.state_scale, cold.x / data.state_scale, rtol=0, atol=1e-6)
    assert warm.tf == pytest.approx(cold.tf, rel=1e-6)
    stats = warm.stats()
    assert {"ipopt_status", "iterations", "constraint_violation", "wall_time_s"} <= set(stats)
    assert stats["warm_start"] and stats["wall_time_s"] > 0


def test_warm_start_from_a_neighbouring_case_converges_to_its_cold_answer(case, relay_400):
    problem, options, ms, _, cold = case
    near = tether_data(problem, L + 500.0, TMAX, options)
    warm = ms.solve(near, cold)
    reference = ms.solve(near, relay_guess(relay_400))
    assert reference.success and not reference.warm
    assert warm.warm and warm.success and warm.status == "Solve_Succeeded"
    assert warm.constraint_violation <= TOL and 0 < warm.iterations < reference.iterations
    assert warm.objective == pytest.approx(reference.objective, rel=2e-6, abs=0)
    assert warm.x[-1, 2] == pytest.approx(L + 500.0, abs=1e-3)  # r(t_K) = the new L, m
    assert warm.tf == pytest.approx(reference.tf, rel=1e-5)
    np.testing.assert_allclose(warm.x / near.state_scale, reference.x / near.state_scale, rtol=0, atol=2e-3)
    assert np.sum(np.abs(warm.u - reference.u) > 1e-3 * TMAX) <= 2  # the switch's intervals: u interior


def test_warm_start_to_an_infeasible_case_reports_failure(case):
    problem, options, ms, data, cold = case
    hopeless = tether_data(problem, L, 1.05 * problem.scenario.T1_N, options)
    warm = ms.solve(hopeless, cold)
    assert warm.warm and not warm.success and warm.status != "Solve_Succeeded"
    assert warm.constraint_violation > 1e3 * TOL
    again = ms.solve(data, cold)  # the same buffered solver: the status is this call's
    assert again.success and again.status == "Solve_Succeeded" and again.iterations == 0


def test_buffered_call_equals_the_plain_call(case):
    _, _, ms, data, cold = case
    lbx, ubx, lbg, ubg = ms._bounds(data)
    args = {"x0": cold.w, "p": data.nlp_parameters(), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg,
            "lam_x0": cold.lam_x, "lam_g0": cold.lam_g}
    buffered = ms._solver(True)
    got, stats, wall = buffered(args)
    plain = buffered.function(**args)
    assert stats["return_status"] == buffered.function.stats()["return_status"] and wall > 0
    for name in ("x", "f", "g", "lam_x", "lam_g"):
        np.testing.assert_array_equal(got[name], np.asarray(plain[name]).ravel(), err_msg=name)
    with pytest.raises(ValueError, match="lbx has 3 numbers, multiple_shooting_warm takes"):
        buffered({**args, "lbx": np.zeros(3)})
    assert isinstance(buffered, Buffered)


def test_a_missing_buffered_input_is_casadis_default():
    """An nlpsol's omitted lbx/ubx are -inf/+inf (CasADi's defaults), not zeros: min (x - 2)^2 is x = 2."""
    x = ca.SX.sym("x")
    solver = ca.nlpsol("h28_default", "ipopt", {"x": x, "f": (x - 2) ** 2},
                       {"ipopt.print_level": 0, "print_time": False})
    got, stats, _ = Buffered(solver)({"x0": 0.0})
    assert stats["success"] and got["x"][0] == pytest.approx(2.0, abs=1e-8)
