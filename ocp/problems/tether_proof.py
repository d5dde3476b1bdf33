"""Proof of the tether optimum's structure: exact switch times, a certificate, the min-max bound.

* :func:`prove` refines the switch times of a direct optimum (:mod:`ocp.refine`:
  bang arcs at T1 or Tmax, the final hold on V_r = 0 by the locked tension) and
  certifies the result with the minimum principle (:mod:`ocp.certificate`).
* :func:`min_max_tension` solves the min-max problem: the smallest Tmax for which
  r(t_K) = L, V_r(t_K) = V_theta(t_K) = 0 can be reached, first directly (multiple
  shooting with Tmax a static parameter s and the path constraint T <= s, nothing
  assumed of the answer's shape), then refined on the direct answer's arc sequence
  (T1, then T = s).  At Tmax at or below that bound the feasible set has no
  interior: the relay law is the only feasible control, hence the optimum.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ocp.certificate import Certificate, certify, inconclusive
from ocp.problem import OptimalControlProblem
from ocp.refine import Phase, Refined, phases_from_structure, refine
from ocp.shooting import ShootingOptions, ShootingResult, multiple_shooting

REFINE_STEPS = 2000
"""RK4 steps over the whole deployment in the refinement (h ~ 1.2 s, w h ~ 1e-3: theta_K to 1e-10 deg)."""
DEGENERATE_RTOL = 1e-6
"""Tmax within this relative distance of the min-max bound counts as at the bound."""


def relay_phases(relay, free_value: bool = True) -> tuple:
    """The relay law as a candidate: T1, then the constant T2 (an unknown with ``free_value``)."""
    return (Phase("lower", relay.phase1_time_s),
            Phase("constant", relay.phase2_time_s, value=relay.T2_N, free_value=free_value))


def prove(opt, steps: int = REFINE_STEPS) -> tuple[Refined | None, Certificate]:
    """(refined solution, certificate) of an :class:`~ocp.problems.tether_ocp.OptimalDeployment`.

    The initial hold (an equilibrium: any hold is optimal) is left out; refined times
    then start at its end.  Never raises: a structure that cannot be posed gives
    ``(None, inconclusive)``.
    """
    if not opt.shooting.success:
        return None, inconclusive(f"the direct solve did not converge ({opt.shooting.status})")
    core = dataclasses.replace(opt.structure, arcs=opt.core_arcs)
    phases, why = phases_from_structure(core, opt.shooting)
    if phases is None:
        return None, inconclusive(why)
    ref = refine(opt.shooting.data, phases, steps=steps)
    return ref, certify(ref)


@lru_cache(maxsize=None)
def min_max_problem(dynamics: ca.Function) -> OptimalControlProblem:
    """min s subject to T <= s: the deployment with p extended by s (static), objective s."""
    nx, n_p = dynamics.size1_in(0), dynamics.size1_in(2)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u"), ca.SX.sym("p", n_p + 1)
    f = ca.Function("deployment_min_max", [x, u, p], [dynamics(x, u, p[:n_p])])
    xf, tf, q = ca.SX.sym("xf", nx), ca.SX.sym("tf"), ca.SX.sym("q", 1)
    return OptimalControlProblem(f, ca.Function("peak_tension", [xf, tf, q], [q[0]]),
                                 path=ca.Function("below_peak", [x, u, p], [u - p[n_p]]), n_static=1)


@dataclass(frozen=True)
class MinMax:
    """The smallest reachable Tmax, N: ``direct_N`` (grid), ``tmax_N`` (refined; nan if not)."""

    direct_N: float
    tmax_N: float
    direct: ShootingResult
    refined: Refined | None
    converged: bool
    reason: str


def min_max_tension(data, guess, intervals: int = 200) -> MinMax:
    """The min-max problem for the free-OCP ``data`` (its Tmax is only the search's upper bound)."""
    pr = min_max_problem(data.problem.dynamics)
    lo, hi = float(data.control_lower[0]), float(data.control_upper[0])
    d = dataclasses.replace(data, problem=pr, params=np.append(data.params, hi), q=[0.0],
                            path_lower=[-np.inf], path_upper=[0.0], path_scale=[hi], static_lower=[lo],
                            static_upper=[hi], static_scale=[hi], objective_scale=hi)
    direct = multiple_shooting(pr, ShootingOptions(intervals=intervals)).solve(d, guess)
    s = float(direct.static[0])
    if not direct.success:
        return MinMax(s, float("nan"), direct, None, False,
                      f"direct min-max did not converge ({direct.status})")
    # its arcs: T1 up to the first interval well above T1, then T = s
    k = int(np.argmax(direct.u[:, 0] > 0.5 * (lo + s)))
    t_switch = direct.t[k]
    phases = (Phase("lower", t_switch), Phase("constant", direct.tf - t_switch, value=s, free_value=True))
    ref = refine(data, phases, steps=REFINE_STEPS)
    value = ref.phases[1].value if ref.success else float("nan")
    return MinMax(s, value, direct, ref, ref.success,
                  "converged" if ref.success else f"min-max refinement did not converge ({ref.status})")


def is_degenerate(tmax_N: float, min_max: MinMax) -> bool:
    """Tmax at or below the min-max bound (relative tolerance :data:`DEGENERATE_RTOL`)."""
    return bool(min_max.converged and tmax_N <= min_max.tmax_N * (1 + DEGENERATE_RTOL))
