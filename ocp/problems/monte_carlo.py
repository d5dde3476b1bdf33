"""The perturbed open-loop chain: a law's nominal program flown by a system with errors.

For a solution of :mod:`ocp.problems.relay` the nominal program is its law's (:mod:`ocp.problems.laws`;
the relay: T1 until r_n, T2 until the reel comes to rest at L, cut after the swing ts), flown
unchanged by a system whose tensions, capsule mass, initial state and length counter deviate from the
nominal ones.  The open-loop realisation (a choice of this package; the paper gives only the nominal),
written for the relay law (any law: :func:`open_loop_chain`):

* **start** at ``(theta0 + d_theta0, d_V_theta0, r0 + d_r0, max(V_r0 + d_V_r0, 0), nu0)``:
  the libration left by the first (stabilisation) stage, the length and the rate;
* **T1 stage, passive brake**: a brake can only resist payout, so the reel cannot turn
  backwards: where ``V_r`` ends an RK4 step below zero it is set to 0 (the reel holds;
  the outward gravity-gradient pull starts it again), and a start moving inwards starts
  at rest (:func:`brake_step`);
* **length counter**: it is zeroed at the believed r0 and counts payout with a scale
  factor error ``k`` and a random walk ``W`` in the paid-out length, so it reads
  ``r + e(r)``, ``e(r) = -d_r0 + k (r - r0_true) + W(r - r0_true)`` (:func:`counter_error`);
  the walk has one Gaussian increment per tension-noise segment, scaled by the square root
  of the payout in it (within a segment by the square root of the payout so far: a
  continuous path with the walk's variance at every segment end);
* **switch** when the counter reads ``r_n``: two Newton steps in time on
  ``r + e(r) = r_n`` from the nominal switch time (``dt = (r_n - r - e) / ((1 + k) V_r)``,
  RK4, backwards when negative);
* **lock** (:data:`LOCK_RULES`): ``"rest"`` (default, the paper's end condition): T2 is
  held until the reel stops (``V_r = 0``, placed inside its step by a secant and a Newton
  step, :func:`passive_step`) and the lock holds it there; a reel still paying out after
  :data:`REST_STRETCH` times the nominal t2 is locked at once (its rate is an output).
  ``"clock"`` (a named variant, for comparison): the lock fires at the nominal clock time
  t1 + t2 and stops a still-moving reel at once (a snatch), or earlier where the reel
  stops by itself;
* **cut** the nominal swing time ts after the lock (clock: at t1 + t2 + ts), plus an error;
* **tensions** ``T = T_nom (1 + bias + noise_k)``: a per-sample relative bias of
  each stage, plus a relative noise that is piecewise constant on
  :data:`NOISE_SEGMENTS` equal segments of each deployment phase (the last segment's
  beyond the nominal phase), independent between segments and samples.

The brake here is ideal; :mod:`ocp.problems.closed_loop_chain` flies the relay program through the
lagged, rate-limited one.  The chain is one CasADi function, mapped over all samples; after the cut
the capsule flies a Kepler orbit to the interface (:func:`ocp.problems.release.cut_entry`).  The
1-sigma values (:class:`Dispersions`) and :class:`MonteCarlo` are documented choices, not data.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from models.deorbit import DeorbitProblem
from models.tether import V_R, R, TetherModel, reel_at_rest
from ocp.integrators import rk4
from ocp.problems import laws
from ocp.problems.release import cut_entry

NOISE_SEGMENTS = 4
"""Piecewise-constant tension-noise segments per deployment phase (also the counter walk's)."""
NEWTON_STEPS = 4  # RK4 steps of each switch-time correction (|dt| is seconds)
LOCK_RULES = ("rest", "clock")  # the deployment ends at rest under the brake (the paper's) or on the clock
REST_STRETCH = 2  # under the rest rule the T2 stage may last up to this many times its nominal duration
WALK_LENGTH_M = 1000.0
"""The counter walk's length unit: its sigma is per square root of this payout (1 km)."""

_RANGES = {  # field: (largest 1-sigma, why)
    "T1_bias": (0.3, "the tension must stay positive"), "T2_bias": (0.3, "the tension must stay positive"),
    "T_noise": (0.3, "the tension must stay positive"), "capsule_mass_kg": (10.0, "kg"),
    "r0_m": (1000.0, "m"), "Vr0_m_s": (5.0, "m/s"), "counter_scale": (0.05, "relative"),
    "counter_walk_m": (100.0, "m per sqrt(km)"), "cut_time_s": (60.0, "s"),
    "theta0_rad": (0.5, "rad"), "V_theta0_rad_s": (1e-3, "rad/s"),
}


@dataclass(frozen=True)
class Dispersions:
    """1-sigma of each error source (Gaussian, zero mean, independent), the one place for each.

    Relative errors are fractions (0.05 = 5 %) and say so; the others carry their unit in the name.
    Each must be finite, >= 0 and below the bound in :data:`_RANGES`.

    Parameters
    ----------
    T1_bias, T2_bias : float
        Relative tension bias of each stage, a fraction.  0.05: a calibrated friction or
        eddy-current brake holds its set point to a few percent.
    T_noise : float
        Relative tension noise per segment, a fraction.  0.05: reel friction fluctuates.
    capsule_mass_kg : float
        Capsule mass, kg.  0.1 kg (0.6 % of 15.85 kg): weighing.
    r0_m : float
        Length at the start of the controlled deployment, m.  50 m: the end of the first
        (stabilisation) stage; the counter is zeroed at the believed r0, so this is also
        the counter's offset.
    Vr0_m_s : float
        Initial deployment rate, m/s.  0.05 m/s: residual rate of the first stage.
    counter_scale : float
        The length counter's scale-factor error, a fraction.  0.002: a measuring wheel's
        effective diameter known to 0.2 % (46 m over the 23 km to the switch at 400 km).
    counter_walk_m : float
        The counter's random walk, m per sqrt(km) paid out.  10: slip of the tether on the
        wheel (48 m over the 23 km to the switch).
    cut_time_s : float
        Error of the cut time, s.  1 s: command timing.
    theta0_rad : float
        In-plane libration angle at the start, rad.  0.0175 (1 deg): what a first stage
        that deploys slowly along the vertical leaves.
    V_theta0_rad_s : float
        Libration rate at the start, rad/s.  3e-5: a 1 deg libration's rate amplitude
        (sqrt(3) omega times 1 deg at 400 km, omega = 1.13e-3 rad/s).
    """

    T1_bias: float = 0.05
    T2_bias: float = 0.05
    T_noise: float = 0.05
    capsule_mass_kg: float = 0.1
    r0_m: float = 50.0
    Vr0_m_s: float = 0.05
    counter_scale: float = 0.002
    counter_walk_m: float = 10.0
    cut_time_s: float = 1.0
    theta0_rad: float = 0.0175
    V_theta0_rad_s: float = 3e-5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            bound, why = _RANGES[f.name]
            if not (np.isfinite(value) and 0 <= value < bound):
                raise ValueError(f"Dispersions.{f.name} (1-sigma) must be in [0, {bound}) ({why}), "
                                 f"got {value}")

    def scaled(self, factor: float) -> "Dispersions":
        """Every 1-sigma times ``factor`` (the stress cases: 3)."""
        return Dispersions(*(factor * getattr(self, f.name) for f in fields(self)))

    def without_swing(self) -> "Dispersions":
        """The same errors with the initial libration (theta0, V_theta0) exact."""
        return Dispersions(*(0.0 if f.name in ("theta0_rad", "V_theta0_rad_s") else getattr(self, f.name)
                             for f in fields(self)))

    def sigma_vector(self) -> np.ndarray:
        """1-sigma of each entry of the perturbation vector (layout: :data:`SOURCES`)."""
        s = self
        return np.array([s.T1_bias, s.T2_bias, *[s.T_noise] * (2 * NOISE_SEGMENTS), s.capsule_mass_kg,
                         s.r0_m, s.Vr0_m_s, s.counter_scale, *[s.counter_walk_m] * (2 * NOISE_SEGMENTS),
                         s.cut_time_s, s.theta0_rad, s.V_theta0_rad_s])


@dataclass(frozen=True)
class MonteCarlo:
    """A Monte Carlo run's settings: the entry corridor (deg, steepest first), samples per case, seed."""

    corridor_deg: tuple = (-1.8, -1.3)
    samples: int = 2000
    seed: int = 20091

    def __post_init__(self) -> None:
        lo, hi = self.corridor_deg
        if not (np.isfinite(lo) and np.isfinite(hi) and -90 < lo < hi < 0):
            raise ValueError(f"MonteCarlo.corridor_deg must be an interval -90 < lo < hi < 0, got "
                             f"{self.corridor_deg}")
        if not 1 <= self.samples <= 10**6:
            raise ValueError(f"MonteCarlo.samples must be in [1, 1e6], got {self.samples}")
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"MonteCarlo.seed must be in [0, 2^32), got {self.seed}")


# perturbation vector layout: source name -> indices
_NAMES = ["T1_bias", "T2_bias", *["T1_noise"] * NOISE_SEGMENTS, *["T2_noise"] * NOISE_SEGMENTS,
          "capsule_mass", "r0", "Vr0", "counter_scale", *["counter_walk"] * (2 * NOISE_SEGMENTS), "cut_time",
          "theta0", "V_theta0"]
SOURCES: dict = {}
for _i, _name in enumerate(_NAMES):
    SOURCES.setdefault(_name, []).append(_i)
N_PERTURBATION = len(_NAMES)
_IDX = {k: v[0] for k, v in SOURCES.items()}


def initial_state(d, r0, vr0, nu0):
    """The perturbed start (module doc): libration, length, and a rate that cannot point inwards."""
    return ca.vertcat(d[_IDX["theta0"]], d[_IDX["V_theta0"]], r0 + d[_IDX["r0"]],
                      ca.fmax(vr0 + d[_IDX["Vr0"]], 0), nu0)


class Counter:
    """The length counter's error along one run (module doc): ``e(r) = -d_r0 + k (r - r0_true) + W``.

    ``start_segment(r)`` closes the current walk segment at true length r and opens the next
    (2 NOISE_SEGMENTS in all); ``error(r)`` is e at true length r inside the open segment."""

    def __init__(self, d, r0_true):
        self.d, self.r0, self.walk, self.segment, self.start = d, r0_true, 0, 0, r0_true

    def _increment(self, r):
        return self.d[SOURCES["counter_walk"][self.segment]] * ca.sqrt(ca.fmax(r - self.start, 0)
                                                                         / WALK_LENGTH_M)

    def error(self, r):
        return -self.d[_IDX["r0"]] + self.d[_IDX["counter_scale"]] * (r - self.r0) + self.walk \
            + self._increment(r)

    def start_segment(self, r):
        if self.segment < 2 * NOISE_SEGMENTS - 1:
            self.walk, self.segment, self.start = self.walk + self._increment(r), self.segment + 1, r


def switch(model: TetherModel, x, tension, p, counter: Counter, r_n, f: ca.Function | None = None):
    """Two Newton steps in time on ``r + e(r) = r_n`` (the counter reads r_n): (state, dt s); ``f`` the
    stage's dynamics (default the model's deployment, ``tension`` its control)."""
    newton, elapsed = rk4(model.deployment if f is None else f, NEWTON_STEPS), 0
    for _ in range(2):
        dt = (r_n - x[R] - counter.error(x[R])) / ((1 + counter.d[_IDX["counter_scale"]]) * x[V_R])
        x, elapsed = newton(x, tension, p, dt)[0], elapsed + dt
    return x, elapsed


@lru_cache(maxsize=None)
def brake_step(model: TetherModel, steps: int, f: ca.Function | None = None) -> ca.Function:
    """(x, T, p, h) -> x: ``steps`` RK4 steps of the T1 stage's deployment over h s under a brake that cannot
    reel in: a V_r below zero at the end is set to 0 (the reel holds; it keeps the step's reel-in, at most
    (dV_r/dt) h^2 / 2).  ``f``: a law stage's dynamics ``(x, u, p)`` instead of the model's (u then its
    input, not T; its state may carry the stage's clock after the tether's)."""
    f = model.deployment if f is None else f
    x, u, p, h = (ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("T", f.size1_in(1)),
                  ca.SX.sym("p", model.n_params), ca.SX.sym("h"))
    xf = rk4(f, steps)(x, u, p, h)[0]
    xf = ca.if_else(xf[V_R] < 0, reel_at_rest(xf), xf)
    return ca.Function(f"brake_step_{model.name}_{steps}", [x, u, p, h], [xf], ["x", "T", "p", "h"], ["xf"])


@lru_cache(maxsize=None)
def passive_step(model: TetherModel, steps: int, f: ca.Function | None = None) -> ca.Function:
    """(x, T, p, h, stopped) -> (x, stopped, dt): ``steps`` RK4 steps of the T2 stage over h s under a brake
    that can only resist payout.  Where V_r would end the step below zero the reel stops: the stop time
    ``tau`` inside the step is a secant on V_r, refined by one Newton step, and the state there (V_r := 0)
    is returned with ``stopped`` 1 and ``dt = tau``; once stopped the state is held as it is (the lock:
    its swing is the caller's) and ``dt = 0``; otherwise ``dt = h``.  ``f`` as in :func:`brake_step`."""
    f = model.deployment if f is None else f
    x, u, p, h, stopped = (ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("T", f.size1_in(1)),
                           ca.SX.sym("p", model.n_params), ca.SX.sym("h"), ca.SX.sym("stopped"))
    flow = rk4(f, steps)
    deployed = flow(x, u, p, h)[0]
    v0, v1 = x[V_R], deployed[V_R]
    tau = ca.fmin(ca.fmax(h * v0 / ca.fmax(v0 - v1, 1e-12), 0), h)
    at = flow(x, u, p, tau)[0]
    tau = ca.fmin(ca.fmax(tau - at[V_R] / ca.fmin(f(at, u, p)[V_R], -1e-9), 0), h)
    rest = reel_at_rest(flow(x, u, p, tau)[0])
    stops = (v1 < 0) * (1 - stopped)
    x_next = ca.if_else(stopped, x, ca.if_else(stops, rest, deployed))
    dt = ca.if_else(stopped, 0, ca.if_else(stops, tau, h))
    return ca.Function(f"passive_step_{model.name}_{steps}", [x, u, p, h, stopped],
                       [x_next, ca.fmax(stopped, stops), dt], ["x", "T", "p", "h", "stopped"],
                       ["xf", "stopped_f", "dt"])


def check_lock_rule(lock_rule: str) -> None:
    if lock_rule not in LOCK_RULES:
        raise ValueError(f"lock_rule must be one of {LOCK_RULES}, got {lock_rule!r}")


CHAIN_OUTPUTS = ("cos_gamma_e", "v_e", "release_radius", "lock_rate", "lock_length", "lock_time",
                 "x_cut", "p", "s", "t_cut")  # the last four: the whole cut, for the flight to the ground


RELAY = laws.Relay()  # the paper's law (6), the chain's default
laws.key(RELAY)
N_BASE = 12  # mu, e, p_orbit, base mass, capsule mass, T1, r0, Vr0, nu0, ts, r_interface, w_ref


@lru_cache(maxsize=None)
def open_loop_chain(model: TetherModel, steps_per_phase: int, lock_rule: str = "rest",
                    law_key: tuple = RELAY.structure) -> ca.Function:
    """F(d, c) -> :data:`CHAIN_OUTPUTS`: the perturbed open-loop chain of a law under ``lock_rule``.

    The program is the law's (:mod:`ocp.problems.laws`, remembered by its ``law_key``): each payout
    stage flies the law's own stage dynamics (its tension inside, times ``1 + bias + noise`` of its set
    point) for its nominal duration in ``steps_per_phase`` RK4 steps; a stage that the law ends on the
    length counter ends when the counter reads its nominal end length (:func:`switch`); a hold stage
    holds the locked line for its time; the last stage ends by ``lock_rule`` (module doc), or, for a law
    that does not bring the reel to rest (no V_r = 0 among its conditions: the tabulated law), at its
    nominal end as its BVP does (a moving reel locked at once).  A stage on its own clock (T(t)) carries
    it as one more state.  ``d``: perturbation vector (layout :data:`SOURCES`); ``c``: :func:`nominal_vector`.
    ``cos_gamma_e > 1`` means the capsule's perigee is above the interface; ``lock_rate`` the
    payout rate the lock stopped at once (m/s; 0 at rest), ``lock_length`` m, ``lock_time`` s.
    """
    if model.nx != 5:
        raise ValueError(f"the open-loop chain takes the rigid tether (5 states), got {model.name!r}")
    if steps_per_phase % NOISE_SEGMENTS:
        raise ValueError(f"steps_per_phase must be a multiple of {NOISE_SEGMENTS}, got {steps_per_phase}")
    check_lock_rule(lock_rule)
    law = laws.law_of(law_key)
    stages = law.stages()
    if any(st.uses_time and st.by_length for st in stages) or stages[-1].tension is None:
        raise ValueError(f"the open-loop chain flies laws that end in a payout stage, none ending by length "
                         f"on its own clock; law {law.name!r} does not")
    rule = lock_rule if "V_r" in law.conditions else "clock"  # a law not flown to rest locks at its end
    nz, nq = len(law.unknowns), len(law.params())
    d, c = ca.SX.sym("d", N_PERTURBATION), ca.SX.sym("c", N_BASE + nz + nq + len(stages))
    mu, ecc, p_orbit, base_mass, m_capsule, T1, r0, vr0, nu0, ts, r_e, w_ref = ca.vertsplit(c[:N_BASE])
    z, q, ends_r = c[N_BASE:N_BASE + nz], c[N_BASE + nz:N_BASE + nz + nq], c[N_BASE + nz + nq:]
    mass = m_capsule + d[_IDX["capsule_mass"]]
    p = ca.vertcat(mu, ecc, p_orbit, 1 / mass + 1 / base_mass)
    fraction = base_mass / (base_mass + mass)
    per_segment = steps_per_phase // NOISE_SEGMENTS
    x = initial_state(d, r0, vr0, nu0)
    counter = Counter(d, x[R])
    t, t_nominal = 0, 0
    for i, stage in enumerate(stages):
        duration = laws.stage_duration(law, stage, z, q, w_ref)
        t_nominal = t_nominal + duration
        if stage.tension is None:  # a hold: the brake holds the locked line
            x, t = rk4(model.locked, steps_per_phase)(reel_at_rest(x), 0, p, duration)[0], t + duration
            continue
        f = laws.stage_dynamics(law_key, model, i)[0]  # the law's one discretisation of this stage
        mults = [1 + d[_IDX[f"{stage.set_point}_bias"]] + d[j] for j in SOURCES[f"{stage.set_point}_noise"]]
        x_start = x
        x = ca.vertcat(x, 0) if stage.uses_time else x  # the stage's clock, from 0

        def control(k):
            return ca.vertcat(x_start, z, q, T1, mults[min(k // per_segment, NOISE_SEGMENTS - 1)])

        if i < len(stages) - 1:
            step = brake_step(model, 1, f)
            for k in range(steps_per_phase):
                x = step(x, control(k), p, duration / steps_per_phase)
                if (k + 1) % per_segment == 0 and k + 1 < steps_per_phase:
                    counter.start_segment(x[R])
            t, x = t + duration, x[:model.nx]
            if stage.by_length:  # ends when the counter reads the stage's nominal end length
                x, dt = switch(model, x, control(steps_per_phase - 1), p, counter, ends_r[i], f)
                t = t + dt
            counter.start_segment(x[R])
            continue
        h = duration / steps_per_phase if rule == "rest" else (t_nominal - t) / steps_per_phase
        step, stopped = passive_step(model, 1, f), 0
        for k in range((REST_STRETCH if rule == "rest" else 1) * steps_per_phase):
            x, stopped, dt = step(x, control(k), p, h, stopped)
            t = t + dt
        x = x[:model.nx]
    lock_rate = x[V_R]
    x = reel_at_rest(x)  # a reel still moving is stopped at once
    swing = ts + d[_IDX["cut_time"]] + (0 if rule == "rest" else t_nominal - t)
    x_lock_r = x[R]
    x = rk4(model.locked, steps_per_phase)(x, 0, p, swing)[0]
    radius, _, _, cos_e, v_e = cut_entry(model)(x, p, fraction, r_e)
    name = f"dispersion_chain_{model.name}_{steps_per_phase}_{lock_rule}_{law.name}"
    return ca.Function(name, [d, c], [cos_e, v_e, radius, lock_rate, x_lock_r, t, x, p, fraction, t + swing],
                       ["d", "c"], list(CHAIN_OUTPUTS))


def nominal_vector(problem: DeorbitProblem, sol, steps_per_phase: int = 60) -> np.ndarray:
    """The chain's nominal numbers ``c`` for a solution of ``problem`` under its law (``sol.law``):
    the base numbers (:data:`N_BASE`), the law's scaled unknowns and its numbers, and each stage's
    nominal end length (the law's flight, :func:`ocp.problems.laws.flight`)."""
    s, o, law = problem.scenario, problem.orbit, getattr(sol, "law", RELAY)
    nz = len(law.unknowns)
    z, q = np.asarray(sol.z[:nz], dtype=float), np.array(list(law.params().values()), dtype=float)
    ends, _, _ = laws.flight(law, problem.model, ca.DM(z), ca.DM(q), ca.DM(problem.x0), ca.DM(problem.params),
                             s.T1_N, problem.mean_motion, steps_per_phase, rk4)
    return np.concatenate([[s.mu_earth_m3_s2, o.eccentricity, o.focal_parameter, s.base_mass_kg,
                            s.capsule_mass_kg, s.T1_N, s.r0_m, s.Vr0_m_s, problem.nu0, sol.swing_time_s,
                            s.interface_radius, problem.mean_motion], z, q,
                           [float(e[R]) for e in ends]])


def run_chain(model: TetherModel, perturbations: np.ndarray, c: np.ndarray, steps_per_phase: int,
              lock_rule: str = "rest", law: laws.TensionLaw | None = None) -> dict:
    """Every output of :data:`CHAIN_OUTPUTS` per row (a vector one, ``x_cut`` or ``p``, as rows), plus
    ``entry_angle_deg`` (NaN where the perigee stays above the interface) and ``entry_speed_m_s``: one
    mapped CasADi call over all rows of ``perturbations`` (n x N_PERTURBATION)."""
    n = perturbations.shape[0]
    mapped = open_loop_chain(model, steps_per_phase, lock_rule, laws.key(law or RELAY)).map(n)
    values = (np.asarray(v) for v in mapped(perturbations.T, np.tile(c[:, None], (1, n))))
    out = {k: v.ravel() if v.shape[0] == 1 else v.T for k, v in zip(CHAIN_OUTPUTS, values)}
    reached = out["cos_gamma_e"] < 1
    out["entry_angle_deg"] = np.where(reached, -np.degrees(np.arccos(np.clip(out["cos_gamma_e"], -1, 1))),
                                      np.nan)
    out["entry_speed_m_s"] = np.where(reached, out["v_e"], np.nan)
    return out


def evaluate(model: TetherModel, perturbations: np.ndarray, c: np.ndarray, steps_per_phase: int,
             lock_rule: str = "rest", law: laws.TensionLaw | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Entry angle (deg, NaN where the perigee stays above the interface) and speed (m/s) per row
    (:func:`run_chain`)."""
    out = run_chain(model, perturbations, c, steps_per_phase, lock_rule, law)
    return out["entry_angle_deg"], out["entry_speed_m_s"]


def sample(n: int, seed: int, case_index: int, disp: Dispersions) -> np.ndarray:
    """n x N_PERTURBATION Gaussian perturbations from a seeded numpy Generator."""
    rng = np.random.default_rng([seed, case_index])
    return rng.standard_normal((n, N_PERTURBATION)) * disp.sigma_vector()


def std_interval(g: np.ndarray, seed: int, resamples: int = 1000) -> tuple[float, float]:
    """The 95 % percentile-bootstrap interval of the standard deviation of ``g`` (``resamples`` draws)."""
    stds = g[np.random.default_rng(seed).integers(0, g.size, (resamples, g.size))].std(axis=1)
    return float(np.percentile(stds, 2.5)), float(np.percentile(stds, 97.5))
