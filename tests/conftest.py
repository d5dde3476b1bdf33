"""Shared fixtures: the default scenario's 400 km case, solved once per test session."""

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from models.deorbit import DeorbitProblem  # noqa: E402
from models.scenario import Scenario  # noqa: E402
from ocp.problems.relay import solve_relay  # noqa: E402


@pytest.fixture(scope="session")
def problem_400():
    """Default scenario on the 400 km circular orbit of Table 1."""
    return DeorbitProblem.circular(Scenario(), 400.0)


@pytest.fixture(scope="session")
def relay_400(problem_400):
    """Relay solution at the Table 1 length L = 31200 m."""
    return solve_relay(problem_400, 31200.0)
