"""Fixed-step Runge-Kutta integrators built once as CasADi functions.

``rk4(f, steps)`` returns ``F(x0, u, p, duration) -> (xf, X)`` integrating
``xdot = f(x, u, p)`` over ``duration`` seconds with ``steps`` classical RK4
steps of equal length and a constant control; ``X`` holds the ``steps + 1``
states, columns in time order.  The duration is an input, so phase durations can
be unknowns of a root solve (no event detection needed), and the whole function
is differentiable.  Functions are cached by ``(f, steps)``: build once, call many
times.

``rk4`` unrolls the steps into one SX expression: cheapest to evaluate and to
differentiate for a few dozen steps, but its build (and its Jacobian's) grows with
the step count.  ``rk4_fold(f, steps)`` has the same inputs and outputs, built as a
CasADi ``mapaccum`` of one RK4 step: its build cost does not depend on ``steps``,
for long fine-step integrations (stiff elastic tethers, thousands of steps).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca


def _check(steps: int) -> None:
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")


@lru_cache(maxsize=None)
def rk4(f: ca.Function, steps: int) -> ca.Function:
    """RK4 over a variable duration with ``steps`` equal substeps (see module doc)."""
    _check(steps)
    nx, nu, n_p = (f.size1_in(i) for i in range(3))
    x0, u, p = ca.SX.sym("x0", nx), ca.SX.sym("u", nu), ca.SX.sym("p", n_p)
    duration = ca.SX.sym("duration")
    h = duration / steps
    x, states = x0, [x0]
    for _ in range(steps):
        k1 = f(x, u, p)
        k2 = f(x + h / 2 * k1, u, p)
        k3 = f(x + h / 2 * k2, u, p)
        k4 = f(x + h * k3, u, p)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        states.append(x)
    return ca.Function(
        f"rk4_{f.name()}_{steps}",
        [x0, u, p, duration],
        [x, ca.horzcat(*states)],
        ["x0", "u", "p", "duration"],
        ["xf", "X"],
    )


BLOCK_STEPS = 20
"""Most RK4 steps unrolled into the one block that :func:`rk4_fold` repeats (fewer, heavier calls)."""


@lru_cache(maxsize=None)
def rk4_fold(f: ca.Function, steps: int) -> ca.Function:
    """``rk4(f, steps)`` as a mapaccum of a block of a few unrolled steps: same
    ``(x0, u, p, duration) -> (xf, X)``; the block is the largest divisor of ``steps`` up to
    :data:`BLOCK_STEPS`, so the build cost does not grow with ``steps``."""
    _check(steps)
    block = max(b for b in range(1, min(BLOCK_STEPS, steps) + 1) if steps % b == 0)
    one = rk4(f, 1)
    x, u, p, h = (ca.SX.sym(n, one.sparsity_in(i)) for i, n in enumerate(("x", "u", "p", "h")))
    path = [x]
    for _ in range(block):
        path.append(one(path[-1], u, p, h)[0])
    step = ca.Function(f"rk4_block_{f.name()}_{block}", [x, u, p, h], [path[-1], ca.horzcat(*path[1:])])
    calls = steps // block
    chain = step.mapaccum(f"rk4_chain_{f.name()}_{steps}", calls)
    x0, u, p, duration = (ca.MX.sym(n, one.sparsity_in(i)) for i, n in enumerate(("x0", "u", "p", "d")))
    _, X = chain(x0, *(ca.repmat(v, 1, calls) for v in (u, p, duration / steps)))
    return ca.Function(
        f"rk4_fold_{f.name()}_{steps}",
        [x0, u, p, duration],
        [X[:, -1], ca.horzcat(x0, X)],
        ["x0", "u", "p", "duration"],
        ["xf", "X"],
    )
