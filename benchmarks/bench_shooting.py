"""Benchmark: the N = 200 tether OCP, ocp.shooting vs the same NLP written with casadi.Opti.

Same run, same machine, same NLP: variables scaled alike (x / x_scale, u / Tmax,
t_f w), one RK4 step per interval (ocp.integrators.rk4), the continuity constraints
divided by x_scale, the same bounds (Opti's bound constraints become variable bounds
with ``detect_simple_bounds``, as ocp.shooting poses them), Ipopt tol 1e-8, the relay
guess.  The peers: the most direct Opti code (a Python loop of ``subject_to`` over the
intervals, MX graph, not expanded), and the same with ``expand`` (the graph expanded to SX
before Ipopt sees it: what a specialist writes, the peer at its best setting).

Each variant runs in its own fresh process (imports and the relay BVP not timed):
build, first (cold) solve, and the fastest of ``REPEATS`` warm solves (primal and
dual of the cold solution, Ipopt's warm start; the warm instance built before).
``ocp.shooting`` by default compiles its two derivative blocks (ocp.blocks, ocp.jit) and
runs twice on a cache folder made for this run: the first run compiles (reported apart),
the second, a fresh process too, loads the cache.  ``vm`` is the same NLP with the blocks
in CasADi's virtual machine (``native=False``: a machine without a compiler).  Warm solves
are also reported in process CPU time, less disturbed than wall time by other load.
Opti's warm start takes the primal and the constraint multipliers but not the bound
multipliers (Opti has no initial value for lam_x), so it restarts them: its warm ratio is
not like for like.  Two warm re-solves are timed: from the case's own solution (a converged point:
the package's Ipopt accepts it at iteration 0, so this is the fixed cost of a call) and of a
neighbouring case, L + ``NEAR_M`` (a step of the fine L sweep), from the same solution (the
work of a warm start).  Targets (issue 16): build + first solve <= 1.0 s and <= Opti's; warm solve
<= 15 ms; (issue 28): warm re-solve <= 2 ms.
The ``ROW |`` lines (``python -m benchmarks``) compare the package's cached run with each Opti, in CPU time
of the process: build + first solve, and the two warm re-solves; and, in a last fresh process,
``solve_optimal`` with the proof (min-max bound, direct solve, swing, refinement, certificate; its
builds included, the compiled code cached) against each Opti's build + first solve, which proves
nothing (issue 28: at least 4x ahead).

``--split`` instead times, in one process, where a warm call of the package goes (n = ``SPLIT_N``
calls each, median and bootstrap 95 % interval, CPU): the whole ``solve``, the nlpsol call, the
NLP function evaluations inside it (CasADi's ``t_proc_nlp_*``), and so Python (solve - call) and
Ipopt with MUMPS (call - evaluations).

    python benchmarks/bench_shooting.py [--split]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

N = 200
L = 31200.0
TMAX = 2.5
NEAR_M = 500.0
REPEATS = 10
SPLIT_N = 30
VARIANTS = ("opti", "opti_sx", "vm", "default", "default", "optimal", "optimal")
"""Each a fresh process; the package's second run of a kind loads the code its first compiled."""


def opti_transcription(problem, guess, warm=False, expand=False, length=L):
    """The direct Opti version of the same NLP (scaled variables, RK4, bounds); ``expand``: SX-expanded."""
    import casadi as ca
    import numpy as np

    from models import tether
    from ocp.integrators import rk4
    from ocp.problems.tether_ocp import tether_data

    d = tether_data(problem, length, TMAX)
    xs, us, ts = d.state_scale, d.control_scale[0], d.time_scale
    step = rk4(tether.deployment_dynamics(), 1)
    opti = ca.Opti()
    X, U, tf = opti.variable(5, N + 1), opti.variable(1, N), opti.variable()
    p = opti.parameter(4)
    opti.set_value(p, d.params)
    opti.minimize(X[0, N])
    for k in range(N):
        xn = step(X[:, k] * xs, U[0, k] * us, p, tf * ts / N)[0]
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
    x_g, u_g = guess.on_grid(N)
    opti.set_initial(X, (x_g / xs).T)
    opti.set_initial(U, u_g.T / us)
    opti.set_initial(tf, guess.tf / ts)
    ipopt = {"tol": 1e-8, "max_iter": 500, "print_level": 0, "sb": "yes"}
    if warm:
        ipopt.update({"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
                      "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                      "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9})
    opti.solver("ipopt", {"print_time": False, "error_on_fail": False, "detect_simple_bounds": True,
                          "expand": expand}, ipopt)
    return opti, X


def _opti(problem, guess, expand: bool) -> dict:
    import numpy as np

    start, start_cpu = time.perf_counter(), time.process_time()
    opti, X = opti_transcription(problem, guess, expand=expand)
    build = time.perf_counter() - start
    start = time.perf_counter()
    sol = opti.solve_limited()
    cold, first_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    stats = opti.stats()
    out = {"build": build, "cold": cold, "first_cpu": first_cpu, "iterations": stats["iter_count"],
           "status": stats["return_status"], "theta_deg": float(np.degrees(sol.value(X[0, N]))),
           "compile": 0.0}
    for key, length in (("warm", L), ("near", L + NEAR_M)):
        opti_w, _ = opti_transcription(problem, guess, warm=True, expand=expand, length=length)  # built once
        wall, cpu = [], []
        for _ in range(REPEATS):
            opti_w.set_initial(sol.value_variables())
            opti_w.set_initial(opti_w.lam_g, sol.value(opti.lam_g))
            start, start_cpu = time.perf_counter(), time.process_time()
            opti_w.solve_limited()
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        st = opti_w.stats()
        out.update({key: min(wall), f"{key}_cpu": min(cpu), f"{key}_iterations": st["iter_count"],
                    f"{key}_status": st["return_status"]})
    return out


def _shooting(problem, guess, native: bool | None) -> dict:
    import numpy as np

    from ocp.problems.tether_ocp import TetherOCPOptions, tether_data, tether_problem
    from ocp.shooting import multiple_shooting

    options = TetherOCPOptions(intervals=N, native=native)
    data = tether_data(problem, L, TMAX, options)
    start, start_cpu = time.perf_counter(), time.process_time()
    ms = multiple_shooting(tether_problem(problem.model), options.shooting())
    build = time.perf_counter() - start
    start = time.perf_counter()
    cold = ms.solve(data, guess)
    cold_t, first_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    ms.solve(data, cold)  # builds the warm instance
    out = {"build": build - ms.compile_time_s, "cold": cold_t, "first_cpu": first_cpu,
           "iterations": cold.iterations, "status": cold.status,
           "theta_deg": float(np.degrees(cold.objective)), "compile": ms.compile_time_s}
    for key, d in (("warm", data), ("near", tether_data(problem, L + NEAR_M, TMAX, options))):
        wall, cpu = [], []
        for _ in range(REPEATS):
            start, start_cpu = time.perf_counter(), time.process_time()
            w = ms.solve(d, cold)
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        out.update({key: min(wall), f"{key}_cpu": min(cpu), f"{key}_iterations": w.iterations,
                    f"{key}_status": w.status, f"{key}_violation": w.constraint_violation})
    return out


def split() -> None:
    """Where the package's warm calls go (see the module doc), in this process."""
    import numpy as np

    from models.deorbit import DeorbitProblem
    from models.scenario import Scenario
    from ocp.problems.relay import solve_relay
    from ocp.problems.tether_ocp import TetherOCPOptions, relay_guess, tether_data, tether_problem
    from ocp.shooting import multiple_shooting

    problem = DeorbitProblem.circular(Scenario(), 400.0)
    guess = relay_guess(solve_relay(problem, L))
    rng = np.random.default_rng(0)

    def ci(v):
        low, high = 1e3 * np.quantile(np.median(rng.choice(v, (2000, len(v))), axis=1), [0.025, 0.975])
        return f"{1e3 * np.median(v):.2f} ms [{low:.2f}, {high:.2f}]"

    def evaluations(stats):
        return sum(v for k, v in stats.items() if k.startswith("t_proc_nlp"))  # over the buffer's calls

    print(f"N = {N} tether OCP, warm calls of the package, CPU time, median and bootstrap 95 % interval of "
          f"n = {SPLIT_N}; load average {os.getloadavg()[0]:.2f}; plain call: solver(**args) with numpy "
          "arrays, the others through the buffer")
    for native in (None, False):
        options = TetherOCPOptions(intervals=N, native=native)
        ms = multiple_shooting(tether_problem(problem.model), options.shooting())
        cold = ms.solve(tether_data(problem, L, TMAX, options), guess)
        solver = ms._solver(True)
        for name, length in (("own solution", L), (f"L + {NEAR_M:.0f} m", L + NEAR_M)):
            data = tether_data(problem, length, TMAX, options)
            lbx, ubx, lbg, ubg = ms._bounds(data)
            args = {"x0": cold.w, "p": data.nlp_parameters(), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg,
                    "lam_x0": cold.lam_x, "lam_g0": cold.lam_g}
            ms.solve(data, cold)
            rows = {"solve": [], "call": [], "plain call": [], "evaluations": []}
            for _ in range(SPLIT_N):
                start = time.process_time()
                result = ms.solve(data, cold)
                rows["solve"].append(time.process_time() - start)
                before = evaluations(solver(args)[1])
                start = time.process_time()
                _, stats, _ = solver(args)
                rows["call"].append(time.process_time() - start)
                rows["evaluations"].append(evaluations(stats) - before)
                start = time.process_time()
                solver.function(**args)
                rows["plain call"].append(time.process_time() - start)
            rows["python"] = np.subtract(rows["solve"], rows["call"])
            rows["ipopt and mumps"] = np.subtract(rows["call"], rows["evaluations"])
            print(f"  {'vm' if native is False else 'default'}, {name}: {result.iterations} it, "
                  f"{result.status}; " + "; ".join(f"{k} {ci(v)}" for k, v in rows.items()))

def _optimal(problem, rel) -> dict:
    """``solve_optimal`` with the proof (the min-max bound, the direct solve, the swing, the refinement
    and the certificate), first call in this process: its builds included, the compiled code cached."""
    from ocp.problems.tether_ocp import TetherOCPOptions, solve_optimal

    start, start_cpu = time.perf_counter(), time.process_time()
    opt = solve_optimal(problem, L, tmax_N=TMAX, relay_solution=rel, options=TetherOCPOptions(intervals=N))
    return {"wall": time.perf_counter() - start, "first_cpu": time.process_time() - start_cpu,
            "iterations": opt.shooting.iterations, "status": opt.ocp_status, "converged": opt.converged,
            "certificate": opt.certificate.verdict if opt.certificate is not None else "none"}


def child(variant: str) -> None:
    from models.deorbit import DeorbitProblem
    from models.scenario import Scenario
    from ocp.problems.relay import solve_relay
    from ocp.problems.tether_ocp import relay_guess

    problem = DeorbitProblem.circular(Scenario(), 400.0)
    rel = solve_relay(problem, L)
    guess = relay_guess(rel)
    out = (_optimal(problem, rel) if variant == "optimal"
           else _opti(problem, guess, variant == "opti_sx") if variant.startswith("opti")
           else _shooting(problem, guess, False if variant == "vm" else None))
    print(json.dumps(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])  # --help says what it times
    parser.add_argument("--split", action="store_true", help="where a warm call's time goes, in one process")
    if parser.parse_args().split:
        return split()
    runs = []
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]),  # this tree's code
           "TLO_JIT_CACHE": tempfile.mkdtemp(prefix="tlo_jit_bench_")}  # the first run compiles
    for variant in VARIANTS:
        proc = subprocess.run([sys.executable, __file__, "--child", variant], capture_output=True, text=True,
                              check=True, env=env)
        runs.append((variant, json.loads(proc.stdout.strip().splitlines()[-1])))
    peer = runs[0][1]
    print(f"N = {N} tether OCP (400 km, L = {L:.0f} m, Tmax = {TMAX} N), one fresh process each, "
          f"warm: fastest of {REPEATS}, from the solution at L (own) and for L + {NEAR_M:.0f} m (near); "
          f"load average {os.getloadavg()[0]:.2f}")
    optimal = runs[-1][1]  # the second: the proof's compiled code cached
    for name, r in runs[:-2]:
        first = r["build"] + r["cold"]
        extra = f", compiled in {r['compile']:.2f} s (not counted)" if r["compile"] > 0 else ""
        print(f"  {name:9s} build {r['build']:.3f} s + first solve {r['cold']:.3f} s = {first:.3f} s "
              f"({r['iterations']} it, {r['status']}); theta_K {r['theta_deg']:.9f} deg{extra}")
        for key in ("warm", "near"):
            print(f"            warm {'own' if key == 'warm' else 'near'}: {1e3 * r[key]:.1f} ms (cpu "
                  f"{1e3 * r[key + '_cpu']:.2f} ms), {r[key + '_iterations']} it, {r[key + '_status']}"
                  + (f", violation {r[key + '_violation']:.1e}" if key + "_violation" in r else ""))
        if not name.startswith("opti"):
            peer_first = peer["build"] + peer["cold"]
            met = ("met" if ok else "missed" for ok in (first <= min(1.0, peer_first), r["warm"] <= 0.015,
                                                          r["warm_cpu"] <= 0.002, r["near_cpu"] <= 0.002))
            print(f"            Opti / this: build + first solve {peer_first / first:.2f}x, warm own "
                  f"{peer['warm'] / r['warm']:.2f}x, near {peer['near'] / r['near']:.2f}x (Opti restarts "
                  f"lam_x); targets: first <= 1.0 s and <= Opti: {next(met)}, warm <= 15 ms: {next(met)}, "
                  f"warm <= 2 ms CPU: own {next(met)}, near {next(met)}")
    print(f"  solve_optimal with the proof, first call in a fresh process: {optimal['wall']:.3f} s wall, "
          f"{optimal['first_cpu']:.3f} s CPU ({optimal['iterations']} it, {optimal['status']}, certificate "
          f"{optimal['certificate']}); Opti SX / this, CPU: "
          f"{runs[1][1]['first_cpu'] / optimal['first_cpu']:.2f}x (target >= 4x)")
    ours = runs[-3][1]  # the package's second run: its compiled blocks loaded from the cache
    for name, r in runs[:2]:
        peer_name = f"casadi.Opti, {'SX expanded' if name == 'opti_sx' else 'MX'}, Ipopt"
        for what, key, it, unit in (("fresh process, build + first solve", "first_cpu", "iterations", "s"),
                                    ("warm re-solve, own solution", "warm_cpu", "warm_iterations", "ms"),
                                    (f"warm re-solve, L + {NEAR_M:.0f} m", "near_cpu", "near_iterations",
                                     "ms")):
            scale = 1.0 if unit == "s" else 1e3
            peer_cell = peer_name + " (lam_x not warm-started)" * (unit == "ms")
            print(f"ROW | free OCP, N = {N}, {what} | {scale * ours[key]:.3g} {unit} ({ours[it]} it) "
                  f"| {peer_cell} | {scale * r[key]:.3g} {unit} ({r[it]} it) | {r[key] / ours[key]:.1f}x |")
        print(f"ROW | free OCP, N = {N}, fresh process, solve_optimal with the proof (certificate "
              f"{optimal['certificate']}) | {optimal['first_cpu']:.3g} s ({optimal['iterations']} it) | "
              f"{peer_name} (no proof) | {r['first_cpu']:.3g} s ({r['iterations']} it) | "
              f"{r['first_cpu'] / optimal['first_cpu']:.1f}x |")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        child(sys.argv[2])
    else:
        main()
