"""Release of the capsule: the locked swing back to the vertical, the cut, the flight to the interface.

Written once for every caller: the relay BVP (symbolic, inside its residual), the
free optimum (numeric: the swing from the deployment's end state, with a root solve
for the cut time) and the dispersion chain (symbolic, mapped over samples).

After the lock the tether's length is fixed and the capsule swings back under the
gravity gradient (``model.locked``); it is cut when it passes the local vertical,
theta = 0, for the first time.  The capsule then flies a Kepler orbit from its
inertial state at the cut (``model.capsule_state``, the centre of mass on the base
orbit and the capsule at ``s r`` from it, ``s = M_s / (M_s + m_A)``) to the entry
interface (:mod:`models.entry`).  The paper's pendulum speed at the cut is
``delta_v = s r |V_theta|``: the capsule's speed relative to the point of the tether
line co-rotating with the orbit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from models import entry
from models.tether import THETA, V_THETA, R, TetherModel
from ocp.integrators import rk4
from ocp.roots import RootResult, RootSolver

STEPS = 60
"""RK4 steps of the swing (the relay's default per phase: entry angle within 2e-8 deg of 1000 steps)."""


@lru_cache(maxsize=None)
def cut_entry(model: TetherModel) -> ca.Function:
    """``(x_cut, p, s, r_e) -> (radius, speed, gamma, cos_gamma_e, v_e)`` of the capsule cut at ``x_cut``.

    Radius m, speeds m/s, gamma rad (positive climbing) at the cut; ``cos_gamma_e`` of
    the flight-path angle at the interface radius ``r_e`` (m), above 1 when the
    perigee stays above it; ``v_e`` the speed there (energy integral), m/s.
    """
    x, p = ca.SX.sym("x", model.nx), ca.SX.sym("p", model.n_params)
    s, r_e = ca.SX.sym("s"), ca.SX.sym("r_e")
    radius, speed, gamma = model.capsule_state(x, p, s)
    mu = p[0]
    cos_e = entry.entry_cosine(radius, speed, gamma, mu, r_e)
    v_e = ca.sqrt(speed**2 - 2 * mu / radius + 2 * mu / r_e)
    return ca.Function(f"cut_entry_{model.name}", [x, p, s, r_e], [radius, speed, gamma, cos_e, v_e],
                       ["x", "p", "s", "r_e"], ["radius", "speed", "gamma", "cos_gamma_e", "v_e"])


@dataclass(frozen=True)
class Release:
    """The capsule at the cut and at the interface (SI, angles in rad).

    ``entry`` is :meth:`models.entry.EntryConditions.missing` when the cut state is
    not usable (not finite, or at or below the interface: a failed solve).
    """

    state: np.ndarray
    radius_m: float
    altitude_km: float
    speed_m_s: float
    flight_path_angle: float
    delta_v_m_s: float
    entry: entry.EntryConditions


def release(problem, x_cut, capsule=None) -> Release:
    """The capsule cut at state ``x_cut`` of ``problem``'s tether model, and its flight to the interface;
    ``capsule`` its (radius, speed, gamma) at the cut where already evaluated (by the relay's compiled
    function)."""
    s = problem.scenario
    x_cut = np.asarray(x_cut, dtype=float).ravel()
    radius, speed, gamma = (float(v) for v in (problem.model.capsule_state(x_cut, problem.params,
                                                                           s.capsule_fraction)
                                               if capsule is None else capsule))
    if math.isfinite(radius + speed + gamma) and radius > s.interface_radius:
        cond = entry.entry_conditions(radius, speed, gamma, s.mu_earth_m3_s2, s.interface_radius)
    else:
        cond = entry.EntryConditions.missing()
    return Release(x_cut, radius, (radius - s.earth_radius) / 1e3, speed, gamma,
                   float(s.capsule_fraction * x_cut[R] * abs(x_cut[V_THETA])), cond)


def swing_reason(theta_swing: np.ndarray) -> str | None:
    """Why a swing's cut is not valid (theta leaves its first sign before the end), or None."""
    theta = np.asarray(theta_swing)[:-1]
    if (np.sign(theta) != np.sign(theta[0])).any():
        return "the cut is not at the first return to the vertical"
    return None


def entry_reason(cut: Release) -> str | None:
    """What a converged case reports when the capsule never reaches the interface, or None."""
    if cut.entry.reaches:
        return None
    return "converged, but the released capsule's perigee is above the interface"


@lru_cache(maxsize=None)
def _swing_solver(model: TetherModel, steps: int) -> tuple[RootSolver, ca.Function]:
    """theta(ts) = 0 on the locked swing; unknown z = ts w, parameters (x_lock, p, w)."""
    nx, n_p = model.nx, model.n_params
    z, q = ca.SX.sym("z", 1), ca.SX.sym("q", nx + n_p + 1)
    x_cut, traj = rk4(model.locked, steps)(q[:nx], 0, q[nx:nx + n_p], z[0] / q[-1])
    residual = ca.Function(f"swing_residual_{model.name}", [z, q], [x_cut[THETA]], ["z", "q"], ["res"])
    chain = ca.Function(f"swing_chain_{model.name}", [z, q], [x_cut, traj], ["z", "q"], ["x_cut", "X"])
    return RootSolver(residual, [0.0], [np.inf], 1e-12, 30), chain


@dataclass(frozen=True)
class Swing:
    """Locked swing from the lock to the cut: duration, the release, the root solve and its verdict."""

    swing_time_s: float
    cut: Release
    solve: RootResult
    converged: bool
    reason: str


def swing_to_vertical(problem, x_lock, swing_time_guess_s: float, steps: int = STEPS) -> Swing:
    """Swing from ``x_lock`` back to the vertical (root solve for the cut time), cut, entry.

    Never raises on non-convergence: see ``converged`` and ``reason``.
    """
    solver, chain = _swing_solver(problem.model, steps)
    w = problem.mean_motion
    q = np.concatenate([np.asarray(x_lock, dtype=float).ravel(), problem.params, [w]])
    res = solver.solve([swing_time_guess_s * w], q)
    x_cut, traj = (np.asarray(v) for v in chain(res.z, q))
    if not res.success:
        ok, reason = False, f"swing to the vertical did not converge ({res.status})"
    else:
        bad = swing_reason(traj[THETA])
        ok, reason = bad is None, bad or "converged"
    cut = release(problem, x_cut)
    if ok:
        reason = entry_reason(cut) or reason
    return Swing(float(res.z[0] / w), cut, res, ok, reason)
