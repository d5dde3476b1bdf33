"""Low-thrust spiral: this package (compiled RK4 march over L) against scipy's DOP853.

Case: n = 1e-5, I = 3000 s, perigee 600 km, e0 = 0.001, i = 51.6 deg, J2 and drag
on, to a semi-major axis of R_GEO: about 3080 revolutions.  Both integrate the
same equations, the Gauss equations in equinoctial elements over the true
longitude L: the package through its CasADi function, the baseline through a
plain-Python transcription (checked equal to the CasADi function at random
states before timing), with solve_ivp(DOP853) and a terminal event on a.
Accuracy of both (end time and end longitude at the event) is measured against
a tight reference, DOP853 at rtol = 1e-10 (about 1e-12 from rtol = 1e-12), in
the same run.  The baseline is timed at every rtol of a ladder; for each step
count of the package the ratio is printed against the tightest baseline still
*less* accurate than the package (the package at equal or better accuracy) and
against the loosest baseline at least as accurate.
Compilation (first build on this machine, into a fresh cache) is timed apart.

Run: python benchmarks/bench_lowthrust.py
"""

import math
import os
import statistics
import tempfile
import time

os.environ["TLO_JIT_CACHE"] = tempfile.mkdtemp(prefix="tlo_jit_bench_")  # measure a cold compile

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from models import lowthrust as lt  # noqa: E402
from models.atmosphere import _log_density_expr  # noqa: E402  (the model's own band sums)
from models.constants import G0, MU_EARTH, R_EARTH, R_GEO  # noqa: E402
from ocp.problems import orbit_raising  # noqa: E402

PROBLEM = lt.OrbitRaise(1e-5, 3000.0, 600e3, 0.001, math.radians(51.6))


def rhs(L, y, n, isp, b0, eps, drag_on):
    """dy/dL of y = (p, f, g, h, k, mu_m, t): models.lowthrust's equations in plain Python."""
    p, f, g, h, k, mass = y[:6]
    cl, sl = math.cos(L), math.sin(L)
    w = 1 + f * cl + g * sl
    s2 = 1 + h * h + k * k
    chi = h * sl - k * cl
    r = p / w
    sq = math.sqrt(p / MU_EARTH)
    si_su, si_cu, ci = 2 * chi / s2, 2 * (h * cl + k * sl) / s2, (1 - h * h - k * k) / s2
    e4 = eps / r**4
    v_r, v_t = (f * sl - g * cl) / sq, w / sq
    drag = drag_on * math.exp(_log_density_expr(r - R_EARTH)) * b0 / mass * math.hypot(v_r, v_t)
    S = e4 * (3 * si_su**2 - 1) - drag * v_r
    T = -2 * e4 * si_su * si_cu - drag * v_t + n * G0 / mass
    W = -2 * e4 * ci * si_su
    l_dot = math.sqrt(MU_EARTH * p) * (w / p) ** 2 + sq * chi * W / w
    return [2 * p / w * sq * T / l_dot,
            sq * (S * sl + ((w + 1) * cl + f) * T / w - g * chi * W / w) / l_dot,
            sq * (-S * cl + ((w + 1) * sl + g) * T / w + f * chi * W / w) / l_dot,
            sq * s2 * cl * W / (2 * w) / l_dot,
            sq * s2 * sl * W / (2 * w) / l_dot,
            -n / isp / l_dot,
            1 / l_dot]


def check_same_equations():
    rng = np.random.default_rng(1)
    f = lt.gauss_longitude()
    for _ in range(20):
        y = np.array([7e6 * (1 + rng.random()), *rng.uniform(-0.1, 0.1, 2), *rng.uniform(-0.5, 0.5, 2),
                      rng.uniform(0.5, 1), 0.0])
        L = rng.uniform(0, 50)
        ref = np.asarray(f(np.append(y, L), 1.0, PROBLEM.params)).ravel()[:7]
        np.testing.assert_allclose(rhs(L, y, *PROBLEM.params), ref, rtol=1e-12, atol=1e-300)


def scipy_spiral(rtol):
    """(L_end, t_end, wall time, evaluations) of DOP853 at ``rtol`` to a = R_GEO."""
    y0 = PROBLEM.state0
    scale = np.array([y0[0], 1e-3, 1e-3, 1.0, 1.0, 1.0, 1e6])

    def target_event(L, y, *args):
        return y[0] / (1 - y[1] ** 2 - y[2] ** 2) - R_GEO
    target_event.terminal, target_event.direction = True, 1
    start = time.perf_counter()
    sol = solve_ivp(rhs, (PROBLEM.longitude0, PROBLEM.longitude0 + 2 * math.pi * 10000), y0,
                    method="DOP853", rtol=rtol, atol=rtol * scale, events=target_event,
                    args=tuple(PROBLEM.params))
    wall = time.perf_counter() - start
    assert sol.status == 1, sol.message
    return sol.t_events[0][0], sol.y_events[0][0][6], wall, sol.nfev


def main():
    check_same_equations()
    first = orbit_raising.raise_orbit(PROBLEM)
    print(f"compile (cold cache): {first.compile_time_s:.2f} s, native={first.native}; "
          f"first run {first.wall_time_s:.3f} s")
    L_ref, t_ref, wall_ref, nfev_ref = scipy_spiral(1e-10)
    print(f"reference DOP853 rtol=1e-10: t = {t_ref / 86400:.6f} d, L = {L_ref:.6f} rad, "
          f"{wall_ref:.1f} s, {nfev_ref} evaluations")

    print("\npackage (RK4 over L, compiled, functions reused):")
    ours = {}
    for k in (16, 24, 32, 48, 64):
        runs = [orbit_raising.raise_orbit(PROBLEM, steps_per_revolution=k) for _ in range(5)]
        wall = statistics.median(r.wall_time_s for r in runs)
        res = runs[0]
        err = max(abs(res.time / t_ref - 1), abs(res.final_state[7] - L_ref) / (2 * math.pi) / 3000)
        ours[k] = (wall, err)
        print(f"  {k:3d} steps/rev: {wall:.3f} s, {res.revolutions:.3f} rev, "
              f"rel err t {res.time / t_ref - 1:+.1e}, L {res.final_state[7] - L_ref:+.1e} rad")

    print("\nbaseline (solve_ivp DOP853, plain-Python right-hand side):")
    base = {}
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6):
        L_end, t_end, wall, nfev = scipy_spiral(rtol)
        err = max(abs(t_end / t_ref - 1), abs(L_end - L_ref) / (2 * math.pi) / 3000)
        base[rtol] = (wall, err)
        print(f"  rtol {rtol:.0e}: {wall:.2f} s, {nfev} evaluations, rel err t {t_end / t_ref - 1:+.1e}, "
              f"L {L_end - L_ref:+.1e} rad")

    print("\nratios (baseline wall time / package wall time):")
    for k, (wall, err) in ours.items():
        worse = [r for r, (_, e) in base.items() if e >= err]
        better = [r for r, (_, e) in base.items() if e <= err]
        cells = [f"{k:3d} steps/rev (err {err:.1e}):"]
        if worse:
            r = min(worse)
            cells.append(f"{base[r][0] / wall:5.0f}x vs rtol {r:.0e} (err {base[r][1]:.1e}, package "
                         "equal or better)")
        if better:
            r = max(better)
            cells.append(f"{base[r][0] / wall:5.0f}x vs rtol {r:.0e} (err {base[r][1]:.1e}, baseline "
                         "at least as accurate)")
        print("  " + "  ".join(cells))
    wall = ours[32][0]
    print(f"spiral wall time at the default 32 steps/rev: {wall:.3f} s (target < 0.5 s)")


if __name__ == "__main__":
    main()
