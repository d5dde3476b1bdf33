"""Structure detection (ocp/structure.py analyse): how far from a bound a control is "at" it.

A control held 2 % of its range away from a bound is interior (a singular or boundary
arc), one held 0.1 % away is at the bound (the grid's and Ipopt's rounding).  The
default band (0.5 % of the range) lies between; a band ten times wider would call the
2 % control bang.
"""

import dataclasses

import numpy as np
import pytest

from ocp.shooting import ShootingOptions, multiple_shooting
from ocp.structure import analyse
from tests.test_shooting import DI_GUESS, di_data, double_integrator


@pytest.fixture(scope="module")
def solution():
    sol = multiple_shooting(double_integrator(), ShootingOptions(intervals=40)).solve(di_data(), DI_GUESS)
    assert sol.success
    return sol


def _held(sol, first, second):
    """The solution with u at `first` on the first half of the intervals and `second` on the rest."""
    n = len(sol.u)
    u = np.where(np.arange(n)[:, None] < n // 2, first, second).astype(float)
    return dataclasses.replace(sol, u=u)


@pytest.mark.parametrize("offset, kind", [(0.02, "interior"), (0.001, None), (0.0, None)])
def test_offset_from_either_bound(solution, offset, kind):
    lo, hi = solution.data.control_lower[0], solution.data.control_upper[0]
    span = hi - lo
    st = analyse(_held(solution, lo + offset * span, hi - offset * span))
    assert st.sequence == ((kind,) if kind else ("lower", "upper")), st.describe()
    assert set(st.interval_kind) == ({kind} if kind else {"lower", "upper"})


def test_interior_arc_next_to_a_bang_arc(solution):
    lo, hi = solution.data.control_lower[0], solution.data.control_upper[0]
    st = analyse(_held(solution, lo + 0.02 * (hi - lo), hi - 0.001 * (hi - lo)))
    assert st.sequence == ("interior", "upper")
    assert st.switch_times == pytest.approx([solution.t[len(solution.u) // 2]])
