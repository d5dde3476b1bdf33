"""Fixed-step Runge-Kutta integrators built once as CasADi functions.

``rk4(f, steps)`` returns ``F(x0, u, p, duration) -> (xf, X)`` integrating
``xdot = f(x, u, p)`` over ``duration`` seconds with ``steps`` classical RK4
steps of equal length and a constant control; ``X`` holds the ``steps + 1``
states, columns in time order.  The duration is an input, so phase durations can
be unknowns of a root solve (no event detection needed), and the whole function
is differentiable.  Functions are cached by ``(f, steps)``: build once, call many
times.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca


@lru_cache(maxsize=None)
def rk4(f: ca.Function, steps: int) -> ca.Function:
    """RK4 over a variable duration with ``steps`` equal substeps (see module doc)."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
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
