"""Structure detection: chattering (Fuller), state bounds relative to each state, arcs and units.

Fuller's problem x1' = x2, x2' = u, |u| <= 1, min int x1^2 dt from (1, 0): the optimal
control switches infinitely often before reaching the origin, the arc lengths shrinking by
Fuller's ratio 0.2421 (Fuller 1963; Zelikin & Borisov 1994, ch. 2).
"""

import dataclasses
from functools import lru_cache

import casadi as ca
import numpy as np
import pytest

from ocp.problem import Guess, OptimalControlProblem, ProblemData
from ocp.shooting import ShootingOptions, multiple_shooting
from ocp.structure import analyse
from tests.test_shooting import DI_GUESS, di_data, double_integrator

FULLER_RATIO = 0.2421


@lru_cache(maxsize=None)
def fuller_problem() -> OptimalControlProblem:
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u"), ca.SX.sym("p", 0)
    f = ca.Function("fuller", [x, u, p], [ca.vertcat(x[1], u, x[0] ** 2)])
    xf, tf, q = ca.SX.sym("xf", 3), ca.SX.sym("tf"), ca.SX.sym("q", 0)
    return OptimalControlProblem(f, ca.Function("J", [xf, tf, q], [xf[2]]))


@lru_cache(maxsize=None)
def fuller_solution(n=400):
    data = ProblemData(fuller_problem(), [], [1.0, 0.0, 0.0], -1.0, 1.0, 6.0, 6.0)
    opts = ShootingOptions(intervals=n, substeps=2, ipopt={"tol": 1e-10})
    return multiple_shooting(fuller_problem(), opts).solve(data, Guess([0, 6], np.zeros((2, 3)), [[0.0]]))


def test_fuller_chattering_is_detected_with_its_ratio():
    sol = fuller_solution()
    assert sol.success, sol.status
    st = analyse(sol)
    c = st.chattering
    assert c is not None, st.describe()
    # the ratio of the two best resolved arcs; h = 0.015 against arcs of 1.28 and 0.31: 1 % is ample
    assert c.ratio == pytest.approx(FULLER_RATIO, rel=0.02)
    assert c.resolved_arcs >= 3 and c.start == pytest.approx(1.03, abs=0.02)
    assert 2.6 < c.accumulation < 2.8 and "chattering" in st.describe()


def test_bang_bang_without_shrinking_arcs_is_not_chattering():
    sol = multiple_shooting(double_integrator(), ShootingOptions(intervals=40)).solve(di_data(), DI_GUESS)
    st = analyse(sol)
    assert st.chattering is None
    assert st.describe() == "lower 0-1 | upper 1-2"  # dimensionless: no unit
    timed = analyse(dataclasses.replace(sol, data=dataclasses.replace(sol.data, time_unit="s")))
    assert timed.describe() == "lower 0-1 s | upper 1-2 s"


def test_no_zero_length_arcs():
    sol = fuller_solution()
    assert all(a.end_s - a.start_s > 1e-9 for a in analyse(sol).arcs)


def test_state_bound_tolerance_is_relative_to_the_states_excursion():
    """The double integrator with the state bound v >= -1/2 (a coasting arc): shifted 4e-4
    above the bound, as Goddard's mass sits when the fuel runs out, the arc is still a
    boundary arc (the excursion of v is 1/2, so the tolerance is 5e-3)."""
    data = dataclasses.replace(di_data(), state_lower=[-np.inf, -0.5])
    sol = multiple_shooting(double_integrator(), ShootingOptions(intervals=50)).solve(data, DI_GUESS)
    assert sol.success and sol.tf == pytest.approx(2.5, abs=1e-6)
    assert analyse(sol).arcs[1].state_bounds == (1,)
    lifted = sol.x.copy()
    lifted[:, 1] = np.where(np.abs(lifted[:, 1] + 0.5) < 1e-6, lifted[:, 1] + 4e-4, lifted[:, 1])
    st = analyse(dataclasses.replace(sol, x=lifted))
    assert [a.state_bounds for a in st.arcs] == [(), (1,), ()], st.describe()
