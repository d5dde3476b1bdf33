"""Benchmark: the N = 200 tether OCP, ocp.shooting vs the same transcription written with casadi.Opti.

Same run, same machine, same NLP: variables scaled alike, one RK4 step per interval
(ocp.integrators.rk4), the same bounds and Ipopt tolerance, the relay guess.  The
baseline is the most direct Opti code: a Python loop of ``subject_to`` over the
intervals, MX graph, no expansion.  Printed: build time, cold solve, warm solve
(same case, primal + dual) and a sweep step (Tmax 2.5 -> 2.4 N, warm), with ratios.

    /tmp/venv/bin/python benchmarks/bench_shooting.py
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from models import tether
from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.integrators import rk4
from ocp.problems.relay import solve_relay
from ocp.problems.tether_ocp import TetherOCPOptions, relay_guess, tether_data, tether_problem
from ocp.shooting import multiple_shooting

N = 200
L = 31200.0
REPEATS = 3


def best(fn, repeats=REPEATS):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def opti_transcription(problem, tmax, guess_x, guess_u, guess_tf, warm=False):
    """The direct Opti version of the same NLP (scaled variables, RK4, bounds)."""
    d = tether_data(problem, L, tmax)
    xs, us, ts = d.state_scale, d.control_scale[0], d.time_scale
    step = rk4(tether.deployment_dynamics(), 1)
    opti = ca.Opti()
    X = opti.variable(5, N + 1)
    U = opti.variable(1, N)
    tf = opti.variable()
    p = opti.parameter(4)
    opti.set_value(p, d.params)
    opti.minimize(X[0, N])
    for k in range(N):
        xk = X[:, k] * xs
        xn = step(xk, U[0, k] * us, p, tf * ts / N)[0]
        opti.subject_to((xn - X[:, k + 1] * xs) / xs == 0)
        opti.subject_to(opti.bounded(d.control_lower[0] / us, U[0, k], d.control_upper[0] / us))
    opti.subject_to(X[:, 0] == d.initial_state / xs)
    for k in range(1, N + 1):
        lo = d.state_lower if k < N else np.maximum(d.state_lower, d.final_lower)
        hi = d.state_upper if k < N else np.minimum(d.state_upper, d.final_upper)
        for i in range(5):
            if np.isfinite(lo[i]) and lo[i] == hi[i]:
                opti.subject_to(X[i, k] == lo[i] / xs[i])
            else:
                if np.isfinite(lo[i]):
                    opti.subject_to(X[i, k] >= lo[i] / xs[i])
                if np.isfinite(hi[i]):
                    opti.subject_to(X[i, k] <= hi[i] / xs[i])
    opti.subject_to(opti.bounded(d.tf_lower / ts, tf, d.tf_upper / ts))
    opti.set_initial(X, (guess_x / xs).T)
    opti.set_initial(U, guess_u.T / us)
    opti.set_initial(tf, guess_tf / ts)
    ipopt = {"tol": 1e-8, "max_iter": 500, "print_level": 0, "sb": "yes"}
    if warm:
        ipopt.update({"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
                      "warm_start_mult_bound_push": 1e-9})
    opti.solver("ipopt", {"print_time": False, "error_on_fail": False}, ipopt)
    return opti, X, U, tf


def main() -> None:
    problem = DeorbitProblem.circular(Scenario(), 400.0)
    rel = solve_relay(problem, L)
    options = TetherOCPOptions(intervals=N)
    data = tether_data(problem, L, 2.5, options)
    guess = relay_guess(rel)

    start = time.perf_counter()
    ms = multiple_shooting(tether_problem(problem.model), options.shooting())
    build = time.perf_counter() - start
    cold_t, cold = best(lambda: ms.solve(data, guess))
    ms.solve(data, cold)  # builds the warm instance once
    warm_t, warm = best(lambda: ms.solve(data, cold))
    data_next = tether_data(problem, L, 2.4, options)
    sweep_t, sweep = best(lambda: ms.solve(data_next, cold))

    x_g, u_g = guess.on_grid(N)
    start = time.perf_counter()
    opti, X, U, tf = opti_transcription(problem, 2.5, x_g, u_g, guess.tf)
    obuild = time.perf_counter() - start
    start = time.perf_counter()
    sol = opti.solve_limited()
    ocold = time.perf_counter() - start
    ostats = opti.stats()
    otheta = float(sol.value(X[0, N]))
    # warm: an Opti built with warm-start options, primal and dual from the cold solution
    opti_w, Xw, Uw, tfw = opti_transcription(problem, 2.5, x_g, u_g, guess.tf, warm=True)
    opti_w.set_initial(sol.value_variables())
    opti_w.set_initial(opti_w.lam_g, sol.value(opti.lam_g))
    start = time.perf_counter()
    opti_w.solve_limited()
    owarm = time.perf_counter() - start

    print(f"N = {N} tether OCP (400 km, L = {L:.0f} m, Tmax = 2.5 N), best of {REPEATS} for ocp.shooting")
    print(f"  ocp.shooting: build {build:.3f} s, cold {cold_t:.3f} s ({cold.iterations} it, {cold.status}), "
          f"warm {warm_t:.3f} s ({warm.iterations} it), sweep step Tmax 2.4 N warm {sweep_t:.3f} s "
          f"({sweep.iterations} it, {sweep.status}); theta_K {np.degrees(cold.objective):.6f} deg")
    print(f"  casadi.Opti : build {obuild:.3f} s, cold {ocold:.3f} s ({ostats['iter_count']} it, "
          f"{ostats['return_status']}), warm {owarm:.3f} s; theta_K {np.degrees(otheta):.6f} deg")
    print(f"  ratios Opti / ocp.shooting: build {obuild / build:.2f}, cold solve {ocold / cold_t:.2f}, "
          f"warm solve {owarm / warm_t:.2f}, build+cold {(obuild + ocold) / (build + cold_t):.2f}")
    print(f"  targets: cold < 0.5 s: {'met' if cold_t < 0.5 else 'missed'}; "
          f"warm < 0.1 s: {'met' if warm_t < 0.1 else 'missed'} (sweep step {sweep_t:.3f} s)")


if __name__ == "__main__":
    main()
