"""The tension law's boundary value problem (Ishkov & Sheynikov 2009, sections 1.2-1.4).

Any law of :mod:`ocp.problems.laws` is solved here (``law=``), with its own unknowns and conditions;
the paper's relay law is the default and the description below is its case.

Relay law (6): ``T = T1`` while ``r < r_n``, ``T = T2`` after.  From the start
state x0 (theta = 0, r = r0, V_r = V_r0, V_theta = 0) the tether pays out with
T1 for a time t1 (so r_n = r(t1)), then with T2 for t2, and must stop exactly at
the extreme of the swing:

    r(t1 + t2) = L,   V_r(t1 + t2) = 0,   V_theta(t1 + t2) = 0.

It is then locked and swings back to the vertical for ts, where ``theta = 0``
and the tether is cut.  Phase durations are unknowns, so no event detection is
needed: the unknowns are ``z = (T2, t1, t2, ts)`` and, in design mode, also L,
with one more equation: the entry angle at the interface equals a target.  The
residual is scaled (lengths by 10 km, times by the mean motion) so the solver
sees numbers near 1.  Each phase is integrated by fixed-step RK4
(:mod:`ocp.integrators`) with the problem's tether model
(:class:`models.tether.TetherModel`: rigid or elastic); the swing, cut and entry are
those of :mod:`ocp.problems.release`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from models import elastic
from models.tether import TetherModel, reel_at_rest
from ocp.integrators import rk4, rk4_fold
from ocp.problems import laws
from ocp.problems.laws import LENGTH_SCALE, Relay, TensionLaw, condition_residuals, flight, stage_duration
from ocp.problems.relay_solution import RelaySolution, assemble, base_at_lock_and_cut  # noqa: F401
from ocp.problems.release import cut_entry
from ocp.roots import RootSolver
from ocp.tangent import TangentChain

UNROLLED_STEPS = 200
"""Up to this many RK4 steps a phase the phases are unrolled SX (fastest to solve in the VM); above it
Newton's function is a mapaccum of one step and its tangent (:mod:`ocp.tangent`), whose build does
not grow with the steps (the elastic tether's 1200 steps: ``python benchmarks/bench_relay.py``)."""

NATIVE_STEPS = 200
"""Up to this many RK4 steps a phase Newton's function (residual, Jacobian, trajectories) is
compiled to C (:mod:`ocp.jit`, about 2 s once per machine and code version, then a disk-cache
hit); above it, or without a compiler, it runs in CasADi's virtual machine."""

RELAY = Relay()
"""The paper's law (6), the default of every solver."""
laws.key(RELAY)


@lru_cache(maxsize=None)
def layout(model: TetherModel, law: TensionLaw = RELAY) -> tuple[dict, int]:
    """(index map, size) of the numbers ``c`` handed to the residual: p, x0, the scalars, the law's
    (cached: read it, do not change it)."""
    nx, n_p = model.nx, model.n_params
    c = {"p": slice(0, n_p), "x0": slice(n_p, n_p + nx)}  # then the scalars, then the law's numbers
    scalars = ("T1", "L", "s", "r_e", "cos_t", "sin_t", "w_ref")
    c.update({name: n_p + nx + i for i, name in enumerate(scalars)})
    start = n_p + nx + len(scalars)
    c["law"] = slice(start, start + len(law.params()))
    return c, start + len(law.params())


@dataclass(frozen=True)
class RelayOptions:
    """Method settings: RK4 steps per phase, residual tolerance, iteration limit; ``brake_limit``
    False solves the paper's BVP, which has none (its parametric families, fig. 7), instead of
    holding the set points to the scenario's Tmax_N."""

    steps_per_phase: int = 60
    tol: float = 1e-10
    max_iter: int = 30
    brake_limit: bool = True

    def __post_init__(self) -> None:
        if self.steps_per_phase < 4:
            raise ValueError(f"steps_per_phase must be >= 4, got {self.steps_per_phase}")
        if not 0 < self.tol < 1e-3:
            raise ValueError(f"tol must be in (0, 1e-3), got {self.tol}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {self.max_iter}")


def phases(model: TetherModel, z, c, steps: int, integrator=None, law: TensionLaw = RELAY):
    """Symbolic chain: (end states, trajectories, tensions) of the law's stages and, last, the swing from
    the lock, which stops the reel (a law locking it moving, T(t) or T(r), keeps no payout rate in it).

    ``z`` the law's scaled unknowns (``ts w`` last), ``c`` the numbers of :func:`layout`;
    ``integrator`` ``(f, steps) -> F(x0, u, p, duration) -> (xf, X)``, by default unrolled RK4 up
    to :data:`UNROLLED_STEPS` and folded above."""
    idx, _ = layout(model, law)
    p, w_ref = c[idx["p"]], c[idx["w_ref"]]
    integrator = integrator or (rk4 if steps <= UNROLLED_STEPS else rk4_fold)
    nz = len(law.unknowns)
    ends, trajs, tensions = flight(law, model, z[:nz], c[idx["law"]], c[idx["x0"]], p, c[idx["T1"]], w_ref,
                                   steps, integrator)
    x_cut, swing = integrator(model.locked, steps)(reel_at_rest(ends[-1]), 0, p, z[nz - 1] / w_ref)
    tensions.append(model.locked_tension.map(steps + 1)(swing, p))
    return ends + [x_cut], trajs + [swing], tensions


@lru_cache(maxsize=None)
def _residual(steps: int, design: bool, model: TetherModel, native: bool, law_key: tuple = RELAY.structure
              ) -> ca.Function:
    """residual(z, c) -> (res, X, T, C): the scaled conditions, the stages' and the swing's trajectories
    (stacked in time order) and tensions, the capsule's radius, speed and flight-path angle at the
    cut (C: the release, computed with the rest).  For compiling (``native``) and above
    :data:`UNROLLED_STEPS` it is Newton's function, (res, J, X, T, C) with J = d res/dz carried
    through the steps (:mod:`ocp.tangent`: a mapaccum of one RK4 step and its tangent, about 3 s to
    compile at any step count); otherwise the steps are unrolled SX (fastest in the VM)."""
    law = laws.law_of(law_key)
    idx, nc = layout(model, law)
    tangent = native or steps > UNROLLED_STEPS
    sym = ca.MX if tangent else ca.SX  # SX symbols would unroll the mapaccum
    nz = len(law.unknowns)
    z = sym.sym("z", nz + (1 if design else 0))
    c = sym.sym("c", nc)
    chain = TangentChain(z) if tangent else None
    ends, trajs, tensions = phases(model, z, c, steps, chain, law)
    length = z[nz] * LENGTH_SCALE if design else c[idx["L"]]
    res = condition_residuals(law, ends[-2], ends[-1], length, c[idx["w_ref"]])
    res += law.residuals(ends, law.values(z[:nz], c[idx["law"]], c[idx["T1"]]))
    if design:
        cos_e = cut_entry(model)(ends[-1], c[idx["p"]], c[idx["s"]], c[idx["r_e"]])[3]
        # (cos gamma_e - cos gamma_t) / sin|gamma_t| ~ gamma_e - gamma_t in rad near the target
        res.append((cos_e - c[idx["cos_t"]]) / c[idx["sin_t"]])
    name = f"relay_{law.tag}{model.name}_{'design' if design else 'fixed'}_{steps}" + ("_native" * native)
    res = ca.vertcat(*res)
    outs = [*_history(law, z, c, idx, steps, trajs, tensions),
            ca.vertcat(*model.capsule_state(ends[-1], c[idx["p"]], c[idx["s"]]))]
    names = ["X", "T", "t", "T_set", "C"]
    if tangent:
        return ca.Function(name, [z, c], chain.close([res, ca.densify(chain.derivative(res)), *outs]),
                           ["z", "c"], ["res", "J", *names])
    return ca.Function(name, [z, c], [res, *outs], ["z", "c"], ["res", *names])


def _history(law: TensionLaw, z, c, idx: dict, steps: int, trajs: list, tensions: list) -> list:
    """(X, T, t, T_set): the states and tensions of every stage and the swing in time order (a stage's
    first point, its predecessor's last, once: the lock's is the lock state), their times, the brake's
    highest set point."""
    w_ref, nz = c[idx["w_ref"]], len(law.unknowns)
    durations = [stage_duration(law, st, z[:nz], c[idx["law"]], w_ref) for st in law.stages()]
    start, times, fraction = 0, [0], ca.DM(np.arange(1, steps + 1) / steps).T
    for duration in durations + [z[nz - 1] / w_ref]:  # and the swing
        times.append(start + duration * fraction)
        start = start + duration
    set_points = [t for t, stage in zip(tensions, law.stages()) if stage.tension is not None]
    return [ca.horzcat(trajs[0], *(x[:, 1:] for x in trajs[1:])),
            ca.horzcat(tensions[0], *(t[:, 1:] for t in tensions[1:])), ca.horzcat(*times),
            ca.mmax(ca.horzcat(*set_points))]


@lru_cache(maxsize=None)
def _solver(options: RelayOptions, design: bool, model: TetherModel, law_key: tuple = RELAY.structure
            ) -> RootSolver:
    """Newton compiled to C up to :data:`NATIVE_STEPS` steps a phase; otherwise (or without a
    compiler) in the VM, unrolled SX up to :data:`UNROLLED_STEPS` and with the carried tangent above."""
    n = len(laws.law_of(law_key).unknowns) + (1 if design else 0)
    steps = options.steps_per_phase
    bounds = (np.zeros(n), np.full(n, np.inf), options.tol, options.max_iter)
    if steps <= NATIVE_STEPS:
        solver = RootSolver(_residual(steps, design, model, True, law_key), *bounds, native=True,
                            jacobian=True)
        if solver.native:
            return solver
    residual = _residual(steps, design, model, False, law_key)
    return RootSolver(residual, *bounds, jacobian=residual.name_out(1) == "J")


def numbers(problem, length_m, target_deg, law: TensionLaw = RELAY) -> np.ndarray:
    """The numbers ``c`` of the residual (:func:`layout`) for this problem, length and entry target."""
    s = problem.scenario
    idx, nc = layout(problem.model, law)
    c = np.zeros(nc)
    c[idx["p"]] = problem.params
    c[idx["x0"]] = problem.x0
    c[idx["T1"]] = s.T1_N
    c[idx["L"]] = length_m if length_m is not None else np.nan
    c[idx["s"]] = s.capsule_fraction
    c[idx["r_e"]] = s.interface_radius
    target = np.radians(s.entry_angle_target_deg if target_deg is None else target_deg)
    c[idx["cos_t"]], c[idx["sin_t"]] = np.cos(target), np.abs(np.sin(target))
    c[idx["w_ref"]] = problem.mean_motion
    c[idx["law"]] = list(law.params().values())
    return c


def cold_guess(problem, length_m: float, law: TensionLaw = RELAY) -> np.ndarray:
    return law.guess(problem, length_m)  # the law's own estimate (the relay's: laws.relay_guess)


def solve_relay(problem, length_m: float, *, guess=None, law: TensionLaw = RELAY,
                options: RelayOptions = RelayOptions()) -> RelaySolution:
    """The law's BVP for a given tether length L (m) (the relay law's T2 and r_n by default), then
    swing, cut and entry.

    ``guess`` is a previous solution (or its ``z``) to warm-start from; by default the law's
    :meth:`~ocp.problems.laws.TensionLaw.guess`.  A solution at another length is first moved along
    its tangent ``dz_dL`` (a first-order predictor: from 100 m away Newton then needs one step).
    Never raises on non-convergence: see ``converged``.  The elastic tether's steps follow its
    stiffness (:func:`models.elastic.steps_for`)."""
    problem.check_length(length_m)
    law.check(problem, length_m)
    options = _steps_for(options, problem)
    c = numbers(problem, length_m, None, law)
    z0 = _guess_z(guess, len(law.unknowns)) if guess is not None else cold_guess(problem, length_m, law)
    if isinstance(guess, RelaySolution) and "r" in law.conditions and np.all(np.isfinite(guess.dz_dL)):
        z0 = z0 + guess.dz_dL * (length_m - guess.length_m)
    res = _solver(options, False, problem.model, laws.key(law)).solve(z0, c)
    return assemble(problem, res, law, options.steps_per_phase, float(length_m), options.brake_limit)


def design_length(problem, *, target_deg: float | None = None, guess=None, law: TensionLaw = RELAY,
                  length_guess_m: float = 31000.0,
                  options: RelayOptions = RelayOptions()) -> RelaySolution:
    """Design mode: tether length L with the law's unknowns so that the entry angle hits a target.

    ``target_deg`` defaults to the scenario's target; a cold start solves L = ``length_guess_m`` first."""
    if "r" not in law.conditions:
        raise ValueError(f"design mode needs a law that imposes r = L; law {law.name!r} does not")
    law.check(problem, None)
    nz = len(law.unknowns)
    c = numbers(problem, None, target_deg, law)
    if guess is None:
        lo, hi = problem.scenario.r0_m, problem.max_length()
        if not lo < hi:  # bad input named as such, not as the guess the user never gave
            raise ValueError(f"design mode: no tether length fits this orbit: the longest above the "
                             f"interface ({hi:.0f} m) is below r0_m ({lo:.0f} m); raise the orbit")
        if not lo < length_guess_m < hi:  # a guess outside the orbit's range: start in its middle
            length_guess_m = 0.5 * (lo + hi)
        base = solve_relay(problem, length_guess_m, law=law, options=options)
        guess = np.append(base.z, length_guess_m / LENGTH_SCALE)
    options = _steps_for(options, problem)
    z0 = _guess_z(guess, nz + 1, length_guess_m)
    res = _solver(options, True, problem.model, laws.key(law)).solve(z0, c)
    return assemble(problem, res, law, options.steps_per_phase, res.z[nz] * LENGTH_SCALE, options.brake_limit)


def _steps_for(options: RelayOptions, problem) -> RelayOptions:
    """The options with the steps an elastic tether's stiffness needs (:func:`models.elastic.steps_for`)."""
    steps = elastic.steps_for(options.steps_per_phase, problem)
    return options if steps == options.steps_per_phase else replace(options, steps_per_phase=steps)


def _guess_z(guess, n: int, length_guess_m: float | None = None) -> np.ndarray:
    """Scaled unknowns from a solution or a vector; one short gets L appended for design mode."""
    z = np.asarray(guess.z if isinstance(guess, RelaySolution) else guess, dtype=float)
    if z.size == n - 1 and length_guess_m is not None:
        length = guess.length_m if isinstance(guess, RelaySolution) else length_guess_m
        z = np.append(z, length / LENGTH_SCALE)
    return z[:n]


ELASTIC_STEPS_PER_PHASE = 1200
"""RK4 steps for the elastic tether: h sigma <= about 1 at r0 (sigma = 0.64 rad/s for the default E S at
r0 = 3 km, phase 1 about 1900 s), 600 give theta_K to 1e-9 deg, 300 are unstable (h sigma > 2.8); a stiffer
line gets more (:func:`models.elastic.steps_for`)."""


def options_for(model: TetherModel) -> RelayOptions:
    """Relay method settings for a tether model: the elastic one needs fine steps."""
    return RelayOptions(ELASTIC_STEPS_PER_PHASE) if model.name == "elastic" else RelayOptions()
