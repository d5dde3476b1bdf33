"""The closed loop's nominal: a law's solution flown on the control grid, and the sample streams beside it.

The closed loop (:mod:`ocp.problems.closed_loop_chain`) flies the law of the solution
(:mod:`ocp.problems.laws`) stage by stage, each stage on K equal control steps of h = duration / K
(:func:`nominal`):

* a **payout** stage before the last: the brake holds the law's nominal tension program (the mean of the
  law's tension over each step of the nominal flight: the law sampled at the control rate); a stage the
  law ends on the length counter ends there (:meth:`Nominal.on_counter`; the open loop's switch led by the
  brake's delay), except that a feedback controller enters the last stage on the clock;
* a **hold** stage: the brake stops the reel and holds the line (the locked swing) for its time;
* the **last** stage: a payout stage flown until the reel stops under the brake (the lock, the paper's
  end condition), so the closed loop takes laws that bring the reel to rest at the lock (their conditions
  include V_r = 0: the relay, the ramp and the two-stage law, not the tabulated one).

The open loop measures only its length counter and its clock, so a law's tension that depends on the
length (the ramp) is flown as its nominal program in time: a named realisation, exact for laws whose
tension is constant per stage (the relay, the two-stage law).  The dispersion chain
(:mod:`ocp.problems.monte_carlo`) flies the law on the true state instead.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.elastic import frequency
from models.tether import R, reel_at_rest, rigid
from ocp.integrators import rk4
from ocp.problems import laws
from ocp.problems.monte_carlo import NOISE_SEGMENTS, SOURCES

_IDX = {k: v[0] for k, v in SOURCES.items()}
MAX_STRETCH = 3
"""A numeric controller's last stage may last up to this many times the nominal's (its lock time is free)."""
STEP_SIGMA = 1.0
"""The elastic plant's RK4 step rule: h sigma <= STEP_SIGMA (sigma = sqrt(E S M2 / r), the axial frequency at
the stage's shortest length; about 1 is converged, above 2.8 unstable)."""
BASE = ("mu", "e", "p_orbit", "base_mass", "capsule_mass", "T1", "r0", "Vr0", "nu0", "ts", "r_e", "t_lock")
"""The nominal's numbers ``c`` by name: the orbit (m^3/s^2, -, m), the masses (kg), the friction tension T1
(N), the start (m, m/s, rad), the swing ts (s), the interface radius (m) and the nominal lock time (s)."""


@dataclass(frozen=True)
class StagePlan:
    """How the closed loop flies one stage of the law: ``hold`` (the brake holds the line) or a payout;
    ``by_length`` (the law ends it on the counter, :meth:`Nominal.on_counter`); ``set_point`` (the brake
    set point whose bias and noise perturb it: ``T1`` or ``T2``)."""

    hold: bool
    by_length: bool
    set_point: str


@dataclass(frozen=True)
class Nominal:
    """A law's nominal run on the control grid (module doc): stages of ``durations[i]`` s, K steps of
    ``h[i]`` s, each ``substeps[i]`` RK4 steps of the plant; ``x`` (stages, K, nx) the plant's state at the
    start of each step, ``program`` (stages, K) the law's mean tension over each step (N), ``x_lock`` the
    state at the lock; ``c`` the numbers of :data:`BASE`; ``ends`` each stage's nominal end length (m, the
    BVP's own flight); ``internal`` the controllers' (rigid) problem, the plant's own when it is rigid;
    ``swing_steps`` RK4 steps of the locked swing."""

    problem: object
    solution: object
    c: np.ndarray
    tmax_N: float
    steps: int
    durations: tuple
    h: tuple
    x: np.ndarray
    x_lock: np.ndarray
    internal: object
    program: object
    ends: object
    plan: tuple
    substeps: tuple
    swing_steps: int = 0
    extra_params: object = None  # the plant's parameters beyond the rigid four (None: the problem's)

    @property
    def lock_time_s(self) -> float:
        return self.solution.deployment_time_s

    @property
    def stages(self) -> int:
        return len(self.plan)

    @property
    def readings(self) -> int:
        """Sensor samples a run may take: K per stage, MAX_STRETCH K in the last, one more at the cut."""
        return (self.stages - 1 + MAX_STRETCH) * self.steps + 1

    def on_counter(self, i: int, feedback: bool) -> bool:
        """Whether stage ``i`` ends when the length counter reads its end length: a stage the law ends by
        length, for the open loop; for a feedback controller only before the stage that enters its tracked
        last stage, which it enters on the clock (its reference is indexed by time)."""
        return self.plan[i].by_length and (not feedback or i + 2 < self.stages)

    @property
    def structure(self) -> tuple:
        """What a compiled closed loop depends on beyond its numbers."""
        return self.plan, self.steps, self.substeps, self.swing_steps


def _steps_for(problem, duration_s: float, shortest_m: float, least: int) -> int:
    """RK4 steps of the plant over ``duration_s``: ``least``, more if elastic (:data:`STEP_SIGMA`)."""
    if problem.model.name != "elastic":
        return least
    return max(least, int(np.ceil(duration_s * frequency(shortest_m, problem.scenario) / STEP_SIGMA)))


def check_law(law: laws.TensionLaw) -> None:
    """Refuse a law the closed loop cannot fly (ValueError naming the law and why)."""
    stages = law.stages()
    if "V_r" not in law.conditions or stages[-1].tension is None or any(st.uses_time for st in stages):
        raise ValueError(f"the closed loop locks when the reel stops under the brake, so it flies laws that "
                         f"bring the reel to rest at the lock (condition V_r = 0) with a payout stage last; "
                         f"law {law.name!r} does not")


def nominal(problem, solution, period_s: float = 10.0, steps: int | None = None) -> Nominal:
    """The nominal run for a converged solution of ``problem`` (rigid or elastic plant) under its law; K from
    ``period_s`` (the longest stage) unless ``steps`` is given.  The controllers' model is the rigid
    tether."""
    law = getattr(solution, "law", laws.Relay())
    if not solution.converged:
        keys = ("tether_axial_stiffness_N", "tether_damping_ratio") if problem.model.name == "elastic" else ()
        named = "".join(f", {k} = {getattr(problem.scenario, k):g}" for k in keys)
        raise RuntimeError(f"the nominal {law.name} solution ({problem.model.name} tether{named}) did "
                           f"not converge: {solution.reason}")  # a failed case, not bad input
    model, s = problem.model, problem.scenario
    check_law(law)
    stages, k_law = law.stages(), laws.key(law)
    nz = len(law.unknowns)
    z, q = np.asarray(solution.z[:nz], dtype=float), np.array(list(law.params().values()), dtype=float)
    durations = [float(laws.stage_duration(law, st, z, q, problem.mean_motion)) for st in stages]
    if steps is None:
        steps = NOISE_SEGMENTS * int(np.ceil(max(durations) / (NOISE_SEGMENTS * period_s)))
    if steps % NOISE_SEGMENTS or steps < NOISE_SEGMENTS:
        raise ValueError(f"steps must be a positive multiple of {NOISE_SEGMENTS}, got {steps}")
    h = tuple(d / steps for d in durations)
    per_stage = solution.trajectory["lock_index"] // len(stages)  # the BVP's steps per stage
    ends = np.array([solution.trajectory["x"][(i + 1) * per_stage, R] for i in range(len(stages))])
    x, p = np.asarray(problem.x0, dtype=float), problem.params
    xs, program, sub = np.zeros((len(stages), steps, model.nx)), np.zeros((len(stages), steps)), []
    for i, stage in enumerate(stages):
        sub.append(_steps_for(problem, h[i], s.r0_m if i == 0 else ends[i - 1], 1))
        if stage.tension is None:  # a hold: the locked line
            x = np.asarray(reel_at_rest(x)).ravel()
            step = rk4(model.locked, sub[i])
            for k in range(steps):
                xs[i, k], program[i, k] = x, float(model.locked_tension(x, p))
                x = np.asarray(step(x, 0, p, h[i])[0]).ravel()
            continue
        f, tension = laws.stage_dynamics(k_law, model, i)
        u, step = ca.vertcat(x, z, q, s.T1_N, 1), rk4(f, sub[i])
        for k in range(steps):
            xs[i, k] = x
            start = float(tension(x, u))
            x = np.asarray(step(x, u, p, h[i])[0]).ravel()
            program[i, k] = 0.5 * (start + float(tension(x, u)))  # the step's mean tension (trapezoid)
    internal = problem if model.nx == 5 else dataclasses.replace(problem, model=rigid())
    c = np.array([s.mu_earth_m3_s2, problem.orbit.eccentricity, problem.orbit.focal_parameter, s.base_mass_kg,
                  s.capsule_mass_kg, s.T1_N, s.r0_m, s.Vr0_m_s, problem.nu0, solution.swing_time_s,
                  s.interface_radius, solution.deployment_time_s])
    plan = tuple(StagePlan(st.tension is None, st.by_length, st.set_point) for st in stages)
    swing_steps = _steps_for(problem, solution.swing_time_s, solution.length_m, steps)
    return Nominal(problem, solution, c, float(s.Tmax_N), steps, tuple(durations), h, xs, x, internal,
                   program, ends, plan, tuple(sub), swing_steps)


def sensor_noise(n: int, seed: int, case_index: int, sensors, nom: Nominal) -> np.ndarray:
    """n x :func:`sensor_width` sensor errors: the rate bias; the rate and exit-angle noise per sample.
    A stream of its own (``[seed, case_index, 17]``), so the dispersion's samples are unchanged."""
    m = nom.readings
    z = np.random.default_rng([seed, case_index, 17]).standard_normal((n, 1 + 2 * m))
    sigma = np.concatenate([[sensors.rate_bias_m_s], np.full(m, sensors.rate_noise_m_s),
                            np.full(m, sensors.angle_noise_rad)])
    return z * sigma


def sensor_width(nom: Nominal) -> int:  # columns of sensor_noise: the rate bias, then rate and angle noise
    return 1 + 2 * nom.readings


def plant_parameters(nom: Nominal, d):
    """(the plant's parameters with the sample's capsule mass, the model's nominal ones)."""
    mu, ecc, p_orbit, base_mass, m_capsule = nom.c[:5]
    extra = nom.problem.params[4:] if nom.extra_params is None else nom.extra_params  # elastic: E S, zeta
    p = ca.vertcat(mu, ecc, p_orbit, 1 / (m_capsule + d[_IDX["capsule_mass"]]) + 1 / base_mass, extra)
    return p, ca.vertcat(mu, ecc, p_orbit, 1 / m_capsule + 1 / base_mass)
