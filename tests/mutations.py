"""Mutation run: single-line errors in models/, ocp/ and the case engine, each against its guard tests.

Usage (from the repository root)::

    python tests/mutations.py            # all mutations, one at a time
    python tests/mutations.py 3 7 12     # only these (numbers as in the table)
    python tests/mutations.py --list     # the list, nothing run

Each mutation replaces one exact text (found exactly once) in one file of a copy of the
tree (models/, ocp/, studies/, tests/, pyproject.toml) in a temporary folder, runs
``pytest -x -q -p no:cacheprovider -n 0`` on the test files that guard that module, from
that folder, and reports the mutant killed (a test failed) or survived (all passed).  The
working tree is never touched.  Exit code 0 when every mutant is killed, 1 otherwise.
Not collected by pytest (no ``test_`` prefix).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parent.parent
COPY = ("models", "ocp", "studies", "tests", "pyproject.toml")


class Mutation(NamedTuple):
    path: str
    old: str
    new: str
    what: str
    tests: tuple


def m(path, old, new, what, *tests):
    return Mutation(path, old, new, what, tuple(f"tests/test_{t}.py" for t in tests))


MUTATIONS = [
    # models/tether.py: eq. (1) and the capsule's inertial state
    m("models/tether.py", "ca.cos(theta) / k - wdot", "ca.cos(theta) - wdot",
      "gravity-gradient torque without 1/k", "tether_cartesian"),
    m("models/tether.py", "ca.cos(theta) / k - wdot", "ca.cos(theta) / k + wdot",
      "Euler term -omega_dot with the wrong sign", "tether_cartesian"),
    m("models/tether.py", "(3 * ca.cos(theta) ** 2 - 1) / k)", "(3 * ca.cos(theta) ** 2 - 1))",
      "radial tidal term without 1/k", "tether_cartesian"),
    m("models/tether.py", "-2 * (v_theta + w) * v_r / r", "-(v_theta + w) * v_r / r",
      "Coriolis term halved", "tether_cartesian"),
    m("models/tether.py", "r * (v_theta + w) * ca.sin(theta)", "r * v_theta * ca.sin(theta)",
      "capsule velocity without the frame's rotation", "release_geometry"),
    # models/elastic.py
    m("models/elastic.py", "+ 2 * zeta * sigma * delta_rate / m2", "- 2 * zeta * sigma * delta_rate / m2",
      "damping pumps energy in", "elliptic"),
    m("models/elastic.py", "a_theta, a_s, w = tether.accelerations(_capsule(x), force, p_rigid)",
      "a_theta, a_s, w = tether.accelerations(_capsule(x), 2 * force, p_rigid)",
      "capsule pulled by twice the tether tension", "tether_cartesian", "elliptic"),
    # models/orbits.py
    m("models/orbits.py", "ca.sqrt(mu / p) * e * ca.sin(nu)", "ca.sqrt(mu / p) * e * ca.cos(nu)",
      "radial speed of the base with cos for sin", "release_geometry"),
    m("models/orbits.py", "(1 + e * ca.cos(nu)) ** 2", "(1 + e * ca.cos(nu)) ** 1.5",
      "orbital rate with the wrong power of k", "tether_cartesian"),
    # models/entry.py
    m("models/entry.py", "gamma_e = -np.arccos(min(1.0, h / (interface_radius * v_e)))",
      "gamma_e = -np.arccos(min(1.0, h / (radius * v_e)))", "entry angle at the release radius",
      "release_geometry", "entry"),
    m("models/entry.py", "v_e = ca.sqrt(2 * (energy + mu / interface_radius))",
      "v_e = ca.sqrt(2 * (energy + mu / radius))", "symbolic entry cosine at the release radius",
      "relay"),
    # models/scenario.py
    m("models/scenario.py", "return self.base_mass_kg / (self.base_mass_kg + self.capsule_mass_kg)",
      "return 1.0", "capsule at the full tether length from the centre of mass", "release_geometry"),
    m("models/scenario.py", "return 1.0 / self.capsule_mass_kg + 1.0 / self.base_mass_kg",
      "return 1.0 / self.capsule_mass_kg", "reduced mass without the base", "tether_cartesian"),
    # models/deorbit.py
    m("models/deorbit.py", "scenario.earth_radius + 1e3 * apogee_km,",
      "scenario.earth_radius + 1e3 * perigee_km,", "elliptic orbit built circular", "release_geometry"),
    # models/atmosphere.py
    m("models/atmosphere.py", "scale = _TABLE[:, 2] * 1e3", "scale = _TABLE[:, 2] * 1.1e3",
      "scale heights 10 % too long", "lowthrust_monitors"),
    m("models/atmosphere.py", "step = h >= base[k]", "step = h >= base[k] + 1e3",
      "bands switch 1 km late", "lowthrust_monitors"),
    # models/lowthrust.py
    m("models/lowthrust.py", "a * (1 + e2 / 2)", "a * (1 + e2)", "wrong mean radius", "lowthrust_monitors"),
    m("models/lowthrust.py", "-u[0] * n / isp,", "-u[0] * n / isp / 2,", "half the mass flow",
      "lowthrust_monitors"),
    m("models/lowthrust.py", "S = e4 * (3 * si_su**2 - 1) - drag * v_r",
      "S = e4 * (3 * si_su**2 - 1) + drag * v_r",
      "radial drag with the wrong sign", "lowthrust"),
    # models/avdeev2009.py
    m("models/avdeev2009.py", "return np.sqrt(mu / r1) * (1 - np.sqrt(r1 / rt))",
      "return np.sqrt(mu / r1) * (1 - r1 / rt)", "eq. (6) without the square root", "paper_data"),
    m("models/avdeev2009.py", "(8 * np.pi * n * G0 * r1**2)", "(4 * np.pi * n * G0 * r1**2)",
      "eq. (8) twice too many revolutions", "paper_data"),
    # models/ishkov2009.py
    m("models/ishkov2009.py", "(29000, 300, 22993, 0.94242, -1.51800, 7.8221)",
      "(29000, 300, 22993, 0.94242, -1.51600, 7.8221)", "Table 1: wrong entry angle at 300 km", "paper_data"),
    m("models/ishkov2009.py", '"cR_N_per_km": -0.000623', '"cR_N_per_km": 0.000623',
      "fit (13): altitude term's sign", "paper_data"),
    # models/constants.py
    m("models/constants.py", "J2_EPS = 2.64796e25", "J2_EPS = 2.6333e25", "J2 constant not the printed one",
      "paper_data"),
    m("models/constants.py", "G0 = 9.80665", "G0 = 9.81", "standard gravity rounded", "paper_data"),
    # ocp/integrators.py
    m("ocp/integrators.py", "k3 = f(x + h / 2 * k2, u, p)", "k3 = f(x + h / 2 * k1, u, p)",
      "RK4 stage 3 from k1", "tether_physics"),
    # ocp/roots.py
    m("ocp/roots.py", 'RootResult(polished.z, bool(stats["success"]) and polished.residual_norm <= self.tol,',
      "RootResult(polished.z, True,", "Ipopt fallback always reports success", "roots"),
    m("ocp/roots.py", "if np.linalg.norm(r) <= (1 - 1e-4 * alpha) * merit:", "if True:",
      "Newton never damps its step", "roots"),
    # ocp/propagate.py
    m("ocp/propagate.py", "x_end = np.asarray(rk_step(f, method)(x, u, p, theta * step)).ravel()",
      "x_end = np.asarray(rk_step(f, method)(x, u, p, step)).ravel()", "event not located inside the step",
      "lowthrust_monitors"),
    m("ocp/propagate.py", "out = (M >= upper) | (M <= lower)", "out = M >= upper",
      "lower bounds never end the march", "lowthrust_monitors"),
    m("ocp/propagate.py", "xn = rk_step(f, method)(x, u, p, theta * h)",
      "xn = rk_step(f, \"rk4\")(x, u, p, theta * h)",
      "crossing located with RK4 inside a step of another method", "integrators"),
    # ocp/integrators.py, the tableaux
    m("ocp/integrators.py", "[9 / 180, 0, 0, 0, 0, 0, 0, 49 / 180, 64 / 180, 49 / 180, 9 / 180]",
      "[9 / 180, 0, 0, 0, 0, 0, 0, 49 / 180, 64 / 180, 48 / 180, 10 / 180]", "rk8 weights off",
      "integrators"),
    m("ocp/integrators.py", "[0, 9 / 8, -3 / 8, -3 / 4, 1 / 2]",
      "[0, 9 / 8, -3 / 8, -3 / 4 + 1e-3, 1 / 2 - 1e-3]", "rk6 stage 6 off (row sum kept)", "integrators"),
    # models/lowthrust.py
    m("models/lowthrust.py", "    return 0.5 * (2 / y)", "    return 0.5 * (2.000001 / y)",
      "reciprocal of the factored rates off by 5e-7", "lowthrust"),
    # ocp/problems/orbit_raising.py
    m("ocp/problems/orbit_raising.py", "z[0] / (1 + e)", "z[0] / (1 - e)", "perigee monitor reads the apogee",
      "lowthrust_monitors"),
    m("ocp/problems/orbit_raising.py", "delta_v=float(G0 * problem.isp_s * -np.log(z[5]))",
      "delta_v=float(problem.isp_s * -np.log(z[5]))", "delta_v without g", "lowthrust_monitors"),
    # ocp/jit.py
    m("ocp/jit.py", '(source + " ".join(FLAGS) + compiler)', '(" ".join(FLAGS) + compiler)',
      "compile cache ignores the source", "jit_cache"),
    # ocp/shooting.py
    m("ocp/shooting.py", "lo_nodes[0], hi_nodes[0] = d.initial_lower, d.initial_upper",
      "hi_nodes[0] = d.initial_upper",
      "initial state pinned only from above", "shooting"),
    # ocp/problem.py
    m("ocp/problem.py", "if not (0 < self.tf_lower <= self.tf_upper",
      "if not (0 <= self.tf_lower <= self.tf_upper",
      "a zero final time accepted", "shooting"),
    # ocp/structure.py
    m("ocp/structure.py", "control_tol: float = 5e-3", "control_tol: float = 5e-2",
      "bound band ten times wider",
      "structure_band"),
    m("ocp/structure.py", 'checks.append("agrees" if 0.5 * (a + b) >= -sigma_tol else "disagrees")',
      'checks.append("agrees" if 0.5 * (a + b) <= sigma_tol else "disagrees")',
      "lower arc's sign check inverted", "shooting"),
    # ocp/continuation.py
    m("ocp/continuation.py", "left = next((s for s in reversed(solutions[:i]) if s is not None), None) "
      "if continuation else None", "left = None", "continuation never warm-starts", "circular"),
    # ocp/fitting.py
    m("ocp/fitting.py", "s2 = float(residuals @ residuals) / (n - p)",
      "s2 = float(residuals @ residuals) / n",
      "standard errors without the degrees of freedom", "fit_errors"),
    # ocp/problems/calibration.py
    m("ocp/problems/calibration.py", "physical = bool(t1_n >= 0 and r0_s > 0 and mass > 0)",
      "physical = bool(r0_s > 0 and mass > 0)", "negative friction tension called physical",
      "converged_flags"),
    # ocp/problems/monte_carlo.py
    m("ocp/problems/monte_carlo.py", "fraction = base_mass / (base_mass + mass)", "fraction = 1.0",
      "dispersion chain without the centre-of-mass offset", "engine"),
    m("ocp/problems/monte_carlo.py", "stops = (v1 < 0) * (1 - stopped)",
      "stops = (v1 < -1e9) * (1 - stopped)",
      "the brake reels the tether in", "dispersion"),
    m("ocp/problems/controllers.py", "lower[R], upper[R] = base.state_lower[R], length_m + LENGTH_RESERVE_M",
      "lower[R], upper[R] = length_m, length_m", "NMPC without the reel's reserve", "closed_loop"),
    # ocp/problems/relay.py
    m("ocp/problems/relay_solution.py", "    if not res.success:\n        return False, (f\"root solve",
      "    if False:\n        return False, (f\"root solve", "relay ignores its root solve",
      "converged_flags"),
    m("ocp/problems/relay.py", "z0 = z0 + guess.dz_dL", "z0 = z0 - guess.dz_dL",
      "warm start moved backwards along the tangent", "relay"),
    # ocp/problems/release.py
    m("ocp/problems/release.py", "float(s.capsule_fraction * x_cut[R] * abs(x_cut[V_THETA]))",
      "float(x_cut[R] * abs(x_cut[V_THETA]))", "pendulum speed of the tether end, not the capsule",
      "release_geometry"),
    m("ocp/problems/release.py", "theta = np.asarray(theta_swing)[:-1]",
      "theta = np.asarray(theta_swing)[:1]",
      "swing check sees only the first node", "release_geometry"),
    # ocp/problems/tether_ocp.py
    m("ocp/problems/tether_ocp.py", "converged = result.success and release.converged",
      "converged = result.success", "free optimum ignores the swing", "converged_flags"),
    # studies/runner/engine.py
    m("studies/runner/store.py", "json.dumps([study, scenario, case, version]",
      "json.dumps([study, case, version]",
      "case key ignores the scenario", "case_store"),
    m("studies/runner/codehash.py", 'LIBRARY = ("models", "ocp")', 'LIBRARY = ("models",)',
      "code version ignores ocp/", "case_store"),
    m("studies/runner/engine.py", "done = {} if (self.store is None or self.fresh) else",
      "done = {} if (self.store is None) else", "fresh=True reuses the store", "case_store"),
]


def run(index: int, mut: Mutation) -> tuple[bool, float, str]:
    """(killed, seconds, first failing test or '') of one mutation on a copy of the tree."""
    with tempfile.TemporaryDirectory(prefix="mutation-") as tmp:
        tree = Path(tmp)
        for name in COPY:
            src = ROOT / name
            if src.is_dir():
                shutil.copytree(src, tree / name, ignore=shutil.ignore_patterns("__pycache__", ".hypothesis"))
            else:
                shutil.copy2(src, tree / name)
        target = tree / mut.path
        text = target.read_text()
        if text.count(mut.old) != 1:
            raise SystemExit(f"mutation {index}: {mut.old!r} occurs {text.count(mut.old)} times "
                             f"in {mut.path}")
        target.write_text(text.replace(mut.old, mut.new))
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                               "-n", "0", *mut.tests], cwd=tree, capture_output=True, text=True, timeout=900)
        failed = next((line.split()[1] for line in proc.stdout.splitlines() if line.startswith("FAILED")), "")
        return proc.returncode not in (0, 5), time.perf_counter() - start, failed


def main(argv: list[str]) -> int:
    chosen = [int(a) for a in argv if a.isdigit()] or list(range(1, len(MUTATIONS) + 1))
    if "--list" in argv:
        for i, mut in enumerate(MUTATIONS, 1):
            print(f"{i:3d}  {mut.path:32s} {mut.what}")
        return 0
    survivors = 0
    print(f"{'#':>3}  {'module':32s} {'mutation':52s} {'result':9s} {'s':>5}  guard")
    for i in chosen:
        mut = MUTATIONS[i - 1]
        killed, seconds, failed = run(i, mut)
        survivors += not killed
        guard = failed.split("::", 1)[-1] if failed else ", ".join(t[6:-3] for t in mut.tests)
        print(f"{i:3d}  {mut.path:32s} {mut.what[:52]:52s} {'killed' if killed else 'SURVIVED':9s} "
              f"{seconds:5.0f}  {guard}", flush=True)
    print(f"{len(chosen) - survivors} of {len(chosen)} killed, {survivors} survived")
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
