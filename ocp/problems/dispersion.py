"""The perturbed open-loop chain: the nominal relay program flown by a system with errors.

For a relay solution (:mod:`ocp.problems.relay`) the nominal program is: T1 until
r_n (time t1), T2 until the lock at t1 + t2, cut after the swing ts.  This chain
applies it, unchanged, to a system whose tensions, capsule mass and initial state
deviate from the nominal ones.  The open-loop realisation (a choice of this package;
the paper does not describe one):

* **switch** when the tether's length counter reads ``r_n + dr_switch``: the
  switch time is found inside the chain by two Newton steps on ``r(t) = r_n + dr``
  from the nominal switch time (``dt = (r_n + dr - r) / V_r``, integrated with
  RK4, backwards when negative); ``dr_switch`` is the counter's error;
* **lock** at the nominal lock time t1 + t2 (a clock, not a length): the brake
  stops the reel at once, so ``V_r`` is set to 0 at whatever length was reached;
  earlier if the reel stops by itself on the T2 stage (:func:`passive_step`: a brake
  cannot reel the tether in, so where ``V_r`` would turn negative the reel stops and
  the lock holds it);
* **cut** at the nominal cut time t1 + t2 + ts plus a timing error;
* **tensions** ``T = T_nom (1 + bias + noise_k)``: a per-sample relative bias of
  each stage, plus a relative noise that is piecewise constant on
  :data:`NOISE_SEGMENTS` equal segments of each deployment phase, independent
  between segments and samples.

The whole chain (perturbations in, entry cos(gamma) and speed out) is one CasADi
function, evaluated over all samples at once with ``Function.map``.  After the cut
the capsule flies a Kepler orbit to the interface (:func:`ocp.problems.release.cut_entry`).
The 1-sigma values of :class:`Dispersions` are documented choices, not data from
the papers.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from models.deorbit import DeorbitProblem
from models.tether import V_R, R, TetherModel, reel_at_rest
from ocp.integrators import rk4
from ocp.problems.release import cut_entry

NOISE_SEGMENTS = 4
"""Piecewise-constant tension-noise segments per deployment phase."""
NEWTON_STEPS = 4  # RK4 steps of each switch-time correction (|dt| is seconds)


@dataclass(frozen=True)
class Dispersions:
    """1-sigma of each error source (Gaussian, zero mean, independent).

    Parameters
    ----------
    T1_bias, T2_bias : float
        Relative tension bias of each stage, -.  5 %: a calibrated friction or
        eddy-current brake holds its set point to a few percent.
    T_noise : float
        Relative tension noise per segment, -.  5 %: reel friction fluctuates.
    capsule_mass_kg : float
        Capsule mass, kg.  0.1 kg (about 0.6 % of 15.85 kg): weighing and propellant-free capsule.
    r0_m : float
        Length at the start of the controlled deployment, m.  50 m: the end of the
        first (stabilisation) stage is known to the length counter's accuracy.
    Vr0_m_s : float
        Initial deployment rate, m/s.  0.05 m/s: residual rate of the first stage.
    switch_length_m : float
        Error of the length at which the T1 -> T2 switch fires, m.  100 m: counter drift over 25 km.
    cut_time_s : float
        Error of the cut time, s.  1 s: command timing.
    """

    T1_bias: float = 0.05
    T2_bias: float = 0.05
    T_noise: float = 0.05
    capsule_mass_kg: float = 0.1
    r0_m: float = 50.0
    Vr0_m_s: float = 0.05
    switch_length_m: float = 100.0
    cut_time_s: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"Dispersions.{f.name} must be finite and >= 0, got {value}")
        if self.T1_bias >= 0.3 or self.T2_bias >= 0.3 or self.T_noise >= 0.3:
            raise ValueError("relative tension sigmas must be < 0.3 (tension must stay positive)")

    def sigma_vector(self) -> np.ndarray:
        """1-sigma of each entry of the perturbation vector (layout: :data:`SOURCES`)."""
        s = self
        return np.array([s.T1_bias, s.T2_bias, *[s.T_noise] * (2 * NOISE_SEGMENTS), s.capsule_mass_kg,
                         s.r0_m, s.Vr0_m_s, s.switch_length_m, s.cut_time_s])


# perturbation vector layout: source name -> indices
SOURCES = {"T1_bias": [0], "T2_bias": [1],
           "T1_noise": list(range(2, 2 + NOISE_SEGMENTS)),
           "T2_noise": list(range(2 + NOISE_SEGMENTS, 2 + 2 * NOISE_SEGMENTS))}
SOURCES.update({name: [2 + 2 * NOISE_SEGMENTS + i] for i, name in
                enumerate(("capsule_mass", "r0", "Vr0", "switch_length", "cut_time"))})
N_PERTURBATION = 7 + 2 * NOISE_SEGMENTS
# nominal vector: mu, e, p_orbit, base mass, capsule mass, T1, T2, r0, Vr0, nu0, t1, t2, ts, r_n, r_interface
N_NOMINAL = 15


@lru_cache(maxsize=None)
def passive_step(model: TetherModel, steps: int) -> ca.Function:
    """(x, T, p, h, stopped) -> (x, stopped): ``steps`` RK4 steps of the deployment over h s under a brake
    that can only resist payout.  Where V_r would end the step below zero the reel has stopped: V_r := 0
    and the lock holds it (``stopped`` 1), and later steps are the locked swing's.  The stop is placed at
    the end of its step, so the length keeps the step's reel-in, at most (dV_r/dt) h^2 / 2 (0.2 m at 400
    km, 2 s steps)."""
    x, u, p, h, stopped = (ca.SX.sym("x", model.nx), ca.SX.sym("T"), ca.SX.sym("p", model.n_params),
                           ca.SX.sym("h"), ca.SX.sym("stopped"))
    deployed = rk4(model.deployment, steps)(x, u, p, h)[0]
    held = rk4(model.locked, steps)(x, 0, p, h)[0]
    stops = deployed[V_R] < 0
    x_next = ca.if_else(stopped, held, ca.if_else(stops, reel_at_rest(deployed), deployed))
    outputs = [x_next, ca.fmax(stopped, stops)]
    return ca.Function(f"passive_step_{model.name}_{steps}", [x, u, p, h, stopped], outputs,
                       ["x", "T", "p", "h", "stopped"], ["xf", "stopped_f"])


@lru_cache(maxsize=None)
def open_loop_chain(model: TetherModel, steps_per_phase: int) -> ca.Function:
    """F(d, c) -> (cos_gamma_e, v_e, release_radius): the perturbed open-loop chain.

    ``d``: perturbation vector (layout :data:`SOURCES`); ``c``: nominal numbers
    (mu m^3/s^2, e, p_orbit m, base mass kg, capsule mass kg, T1 N, T2 N, r0 m,
    Vr0 m/s, nu0 rad, t1 s, t2 s, ts s, r_n m, interface radius m).
    ``cos_gamma_e > 1`` means the capsule's perigee is above the interface.
    """
    if model.nx != 5:
        raise ValueError(f"the open-loop chain takes the rigid tether (5 states), got {model.name!r}")
    if steps_per_phase % NOISE_SEGMENTS:
        raise ValueError(f"steps_per_phase must be a multiple of {NOISE_SEGMENTS}, got {steps_per_phase}")
    d, c = ca.SX.sym("d", N_PERTURBATION), ca.SX.sym("c", N_NOMINAL)
    mu, ecc, p_orbit, base_mass, m_capsule, T1, T2, r0, vr0, nu0, t1, t2, ts, r_n, r_e = ca.vertsplit(c)
    idx = {k: v[0] for k, v in SOURCES.items()}
    mass = m_capsule + d[idx["capsule_mass"]]
    p = ca.vertcat(mu, ecc, p_orbit, 1 / mass + 1 / base_mass)
    fraction = base_mass / (base_mass + mass)
    seg = rk4(model.deployment, steps_per_phase // NOISE_SEGMENTS)
    newton = rk4(model.deployment, NEWTON_STEPS)
    swing = rk4(model.locked, steps_per_phase)
    tension1 = [T1 * (1 + d[idx["T1_bias"]] + d[i]) for i in SOURCES["T1_noise"]]
    tension2 = [T2 * (1 + d[idx["T2_bias"]] + d[i]) for i in SOURCES["T2_noise"]]
    x = ca.vertcat(0, 0, r0 + d[idx["r0"]], vr0 + d[idx["Vr0"]], nu0)
    for tension in tension1:
        x = seg(x, tension, p, t1 / NOISE_SEGMENTS)[0]
    t_switch = t1
    for _ in range(2):  # switch when the counter reads r_n + dr: Newton on r(t)
        dt = (r_n + d[idx["switch_length"]] - x[R]) / x[V_R]
        x = newton(x, tension1[-1], p, dt)[0]
        t_switch = t_switch + dt
    h2 = (t1 + t2 - t_switch) / steps_per_phase  # the lock fires at the nominal clock time
    step2, stopped = passive_step(model, 1), 0
    for tension in tension2:
        for _ in range(steps_per_phase // NOISE_SEGMENTS):
            x, stopped = step2(x, tension, p, h2, stopped)
    x = reel_at_rest(x)  # the brake stops the reel at once
    x = swing(x, 0, p, ts + d[idx["cut_time"]])[0]
    radius, _, _, cos_e, v_e = cut_entry(model)(x, p, fraction, r_e)
    return ca.Function(f"dispersion_chain_{model.name}_{steps_per_phase}", [d, c], [cos_e, v_e, radius],
                       ["d", "c"], ["cos_gamma_e", "v_e", "release_radius"])


def nominal_vector(problem: DeorbitProblem, sol) -> np.ndarray:
    """The chain's nominal numbers ``c`` for a relay solution of ``problem``."""
    s, o = problem.scenario, problem.orbit
    return np.array([s.mu_earth_m3_s2, o.eccentricity, o.focal_parameter, s.base_mass_kg, s.capsule_mass_kg,
                     s.T1_N, sol.T2_N, s.r0_m, s.Vr0_m_s, problem.nu0, sol.phase1_time_s,
                     sol.phase2_time_s, sol.swing_time_s, sol.r_n_m, s.interface_radius])


def evaluate(model: TetherModel, perturbations: np.ndarray, c: np.ndarray,
             steps_per_phase: int) -> tuple[np.ndarray, np.ndarray]:
    """Entry angle (deg, NaN where the perigee stays above the interface) and speed (m/s) per row.

    One mapped CasADi call over all rows of ``perturbations`` (n x N_PERTURBATION).
    """
    n = perturbations.shape[0]
    mapped = open_loop_chain(model, steps_per_phase).map(n)
    cos_e, v_e, _ = (np.asarray(v).ravel() for v in mapped(perturbations.T, np.tile(c[:, None], (1, n))))
    reached = cos_e < 1
    gamma = np.where(reached, -np.degrees(np.arccos(np.clip(cos_e, -1, 1))), np.nan)
    return gamma, np.where(reached, v_e, np.nan)


def sample(n: int, seed: int, case_index: int, disp: Dispersions) -> np.ndarray:
    """n x N_PERTURBATION Gaussian perturbations from a seeded numpy Generator."""
    rng = np.random.default_rng([seed, case_index])
    return rng.standard_normal((n, N_PERTURBATION)) * disp.sigma_vector()
