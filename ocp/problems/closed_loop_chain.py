"""Closed-loop deployment: a controller flying the perturbed tether through sensors, an estimator and a brake.

The true system is the rigid tether (:mod:`models.tether`), or the elastic one
(:mod:`models.elastic`, 7 states), on the case's base orbit with the perturbations of
:mod:`ocp.problems.monte_carlo` (same vector, same seeded samples): capsule mass, initial
libration, r0, V_r0, tension bias and piecewise-constant noise (4 segments per phase), the
length counter's drift and the cut-time error.  One run:

* **grid**: the nominal of :mod:`ocp.problems.closed_loop_nominal` (the law's stages, each on K equal control
  steps; its tension program; holds); a step's tension noise is that of its stage's clock time.
* **sensors and estimate**: the exit-angle sensor and the rate sensor
  (:class:`~ocp.problems.controllers.Sensors`) sampled at each control step; the extended Kalman
  filter of :mod:`ocp.problems.estimator` estimates (theta, V_theta, r, V_r, b, c), b the stage's
  relative tension bias, c the rate sensor's bias.  The feedback controllers get the estimate; the
  open loop uses only the drifting length counter (for its switch).
* **brake** (:class:`~ocp.problems.controllers.Actuator`, the same for every controller):
  a set point, rate limited and clipped to [T1, Tmax]; the tension follows with a first-order
  lag; the true tension is the step's mean times ``1 + bias + noise``.  A feedback controller's
  demand is the mean tension it wants over the step, sent through the lag's inverse
  (:meth:`~ocp.problems.controllers.Actuator.lead`); the open loop sends its program and leads its
  switch by the brake's delay (:meth:`~ocp.problems.controllers.Actuator.impulse_lead_s`).
* **passive brake**: the reel cannot turn backwards (:func:`ocp.problems.monte_carlo.brake_step`); on
  the last stage it stops where V_r reaches zero (:func:`ocp.problems.monte_carlo.passive_step`); on a hold
  the brake holds the line (:func:`hold_step`).
* **lock** (:data:`~ocp.problems.monte_carlo.LOCK_RULES`): ``"rest"`` (default, the paper's):
  the controller's law (the open loop: T2) brakes the reel to rest and it is locked when it
  stops; a reel still moving after :data:`~ocp.problems.monte_carlo.REST_STRETCH` (NMPC:
  :data:`MAX_STRETCH`) times the nominal t2 is stopped at once.  ``"clock"`` (named variant): the
  open loop and the tracking law lock at the nominal clock time t1 + t2, the NMPC at its plan's
  end, stopping a moving reel at once (a snatch).
* **cut**: the open loop cuts the nominal swing time after the lock (clock: at t1 + t2 + ts), a
  feedback controller when its *estimated* swing returns to the vertical; plus the cut-time error.

:func:`simulate` is written once for symbolic runs (one unrolled expression mapped over the samples,
:func:`evaluate`: the reference of :mod:`ocp.problems.closed_loop_compiled`, which the studies run) and
numeric ones (the NMPC, step by step, :func:`march`).  The controllers' internal model is always the rigid
tether (with the elastic plant a model mismatch; the nominal is then the elastic relay solution).
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import casadi as ca
import numpy as np

from models.tether import THETA, V_R, V_THETA, R, TetherModel, reel_at_rest
from ocp.integrators import rk4
from ocp.problems import estimator as ekf
from ocp.problems import nmpc_rti as rti
from ocp.problems.closed_loop_nominal import BASE, MAX_STRETCH, Nominal, plant_parameters, sensor_width
from ocp.problems.controllers import (
    CONTROLLERS,
    NMPC,
    TRACKING_DESIGNS,
    Actuator,
    OpenLoop,
    Sensors,
    Tracking,
    cut_time,
    entry_sensitivity,
    lqr_gains,
)
from ocp.problems.monte_carlo import (
    N_PERTURBATION,
    NOISE_SEGMENTS,
    REST_STRETCH,
    SOURCES,
    Counter,
    brake_step,
    check_lock_rule,
    initial_state,
    passive_step,
    switch,
)
from ocp.problems.release import cut_entry
from ocp.problems.tether_ocp import relay_guess

_IDX = {k: v[0] for k, v in SOURCES.items()}
HISTORIES = ("t", "T", "r", "active", "theta_error", "theta_sigma", "V_theta_error", "V_theta_sigma")
CUT = ("x_cut", "p_cut", "s_cut", "t_cut")
"""The whole cut, for the flight to the ground (:func:`ocp.problems.landing_chain.land_cut_states`): the
state, the plant's four tether parameters, the capsule's share of the length and the time, s."""
OUTPUTS = ("cos_gamma_e", "v_e", "max_set_point", "violations", "saturated", "max_tension", "bias_estimate",
           "rate_bias_estimate", "rate_bias_sigma", "lock_rate", "min_rate", "lock_tension", "lock_time",
           *CUT, *HISTORIES)


@lru_cache(maxsize=None)
def hold_step(model: TetherModel, steps: int) -> ca.Function:
    """(x, p, h) -> (x, T): ``steps`` RK4 steps of the held line (the locked swing, reel at rest) over h s,
    and the line's tension at the end, N (what the brake holds)."""
    x, p, h = ca.SX.sym("x", model.nx), ca.SX.sym("p", model.n_params), ca.SX.sym("h")
    xf = rk4(model.locked, steps)(reel_at_rest(x), 0, p, h)[0]
    return ca.Function(f"hold_step_{model.name}_{steps}", [x, p, h], [xf, model.locked_tension(xf, p)],
                       ["x", "p", "h"], ["xf", "T"])


@lru_cache(maxsize=None)
def held(model: TetherModel) -> TetherModel:
    """The model whose deployment is its locked swing: the filter's prediction through a hold."""
    return model._replace(name=f"{model.name}_held", deployment=model.locked)


def filter_predict(predict: ca.Function, settings: ekf.EstimatorSettings, z, P, tension, p_hat, dt):
    """The filter's prediction (z, P) over dt s (a control step, or a switch's time shift of either sign)
    under the mean tension ``tension``, N, with the process noise of
    :func:`ocp.problems.estimator.process_noise`."""
    qb = settings.bias_walk**2
    z, P = predict(z, P, tension, p_hat, dt, qb)
    return z, P + ekf.process_noise(settings, tension, p_hat[3], dt, qb)


def finish(nom: Nominal, x, z, P, d, s, last_tension, t, j: int, lock_rule: str, feedback: bool,
           sensors: Sensors) -> dict:
    """The end of a run from the state ``x`` and the estimate (z, P) at the end of the last stage, time t s,
    ``j`` readings taken: the lock (a reel still moving stopped at once), the cut (a feedback controller's
    when its estimated swing returns to the vertical, after one more reading) and the flight to the
    interface; the outputs of :data:`OUTPUTS` that it sets."""
    model = nom.problem.model
    base_mass, m_capsule, ts, r_e, t_lock = (nom.c[BASE.index(k)] for k in ("base_mass", "capsule_mass", "ts",
                                                                           "r_e", "t_lock"))
    p, p_hat = plant_parameters(nom, d)
    mass = m_capsule + d[_IDX["capsule_mass"]]
    c = ekf.ESTIMATED.index(ekf.RATE_BIAS)
    out = {"lock_rate": x[V_R], "lock_time": t, "bias_estimate": z[ekf.BIAS],
           "rate_bias_estimate": z[ekf.RATE_BIAS], "rate_bias_sigma": ca.sqrt(P[c, c])}
    x, (z, P) = reel_at_rest(x), ekf.at_rest(z, P)
    out["lock_tension"] = ca.fmax(last_tension, model.locked_tension(x, p))
    swing = ts if lock_rule == "rest" else t_lock + ts - t
    if feedback:
        m = nom.readings
        reading = ca.vertcat(x[THETA] + s[1 + m + j], x[V_R] + s[0] + s[1 + j])
        z = ekf.update()(z, P, reading, ca.DM(ekf.measurement_variances(sensors)))[0]
        swing = cut_time(nom.internal.model, z[:5], p_hat, swing, nom.steps)
    x = rk4(model.locked, nom.swing_steps)(x, 0, p, swing + d[_IDX["cut_time"]])[0]
    share = base_mass / (base_mass + mass)
    _, _, _, out["cos_gamma_e"], out["v_e"] = cut_entry(model)(x, p, share, r_e)
    out.update(x_cut=x, p_cut=p[:4], s_cut=share, t_cut=t + swing + d[_IDX["cut_time"]])
    return out


def stage_start_h(nom: Nominal, i: int, t, open_loop: bool, lock_rule: str):
    """The control step of stage ``i`` from time t s: its nominal one; under the clock rule the open loop's
    last stage spreads what is left of the nominal lock time over its K steps."""
    if open_loop and lock_rule == "clock" and i == nom.stages - 1:
        return (nom.c[BASE.index("t_lock")] - t) / nom.steps
    return nom.h[i]


def simulate(nom: Nominal, controller, d, s, actuator: Actuator, lock_rule: str = "rest",
             sensors: Sensors = Sensors(), settings: ekf.EstimatorSettings = ekf.EstimatorSettings()) -> dict:
    """One closed-loop run (module doc); ``d`` the perturbation vector, ``s`` the sensor errors.

    Symbolic (SX) or numeric inputs.  Returns the entries of :data:`OUTPUTS`: entry cos(gamma) (> 1: no
    entry) and speed m/s, largest set point N, set points outside [T1, Tmax], steps where the demand was
    clipped, largest true tension N, the final tension-bias estimate, the rate bias's (m/s) and its filter
    1-sigma, the payout rate the lock stopped at once (m/s; 0: at rest), the least payout rate at a step's
    end (m/s), the true tension at the lock (the larger of the brake's last and the locked tether's, N),
    the lock time s; per control step the set point's start time s and value N, the true length m (and at
    the lock), 1 while the reel still runs, the estimate's theta and V_theta errors (rad, rad/s) and their
    filter 1-sigma.
    """
    check_lock_rule(lock_rule)
    model, internal = nom.problem.model, nom.internal.model  # the plant; the estimate's (rigid) model
    T1, r0, vr0, nu0 = (nom.c[BASE.index(k)] for k in ("T1", "r0", "Vr0", "nu0"))
    K, tmax, numeric, last = nom.steps, nom.tmax_N, not controller.symbolic, nom.stages - 1
    p, p_hat = plant_parameters(nom, d)
    predict, held_predict, update = ekf.predict(internal), ekf.predict(held(internal)), ekf.update()
    variances = ca.DM(ekf.measurement_variances(sensors))
    m = nom.readings
    bias_v, noise_v, noise_a = s[0], s[1:1 + m], s[1 + m:1 + 2 * m]
    x = initial_state(d, r0, vr0, nu0)
    if model.nx == 7:  # elastic: static stretch under T1, the capsule moving with the payout (as x0)
        x = ca.vertcat(x, x[R] * (1 + T1 / p[4]), x[V_R])
    counter = Counter(d, x[R])

    def reading(x, j):  # what the filter takes: the exit angle and the rate (not the counter, ekf doc)
        return ca.vertcat(x[THETA] + noise_a[j], x[V_R] + bias_v + noise_v[j])

    z, P = ca.vertcat(0, 0, r0, vr0, nu0, 0, 0), ca.DM(settings.prior(sensors))  # the believed start
    tension = set_prev = mean = last_tension = T1
    stopped, t, t_end, j, set_point = 0, 0.0, 0.0, 0, "T1"
    out = {"max_set_point": T1, "violations": 0, "saturated": 0, "max_tension": 0, "min_rate": np.inf,
           **{k: [] for k in HISTORIES}}
    out["r"].append(x[R])
    seg = K // NOISE_SEGMENTS
    for i, stage in enumerate(nom.plan):
        final = i == last
        h = stage_start_h(nom, i, t, not controller.feedback, lock_rule) if i else nom.h[0]
        bias = d[_IDX[f"{stage.set_point}_bias"]]
        noise = [d[q] for q in SOURCES[f"{stage.set_point}_noise"]]
        if controller.feedback and not stage.hold and stage.set_point != set_point:  # b: this set point's
            z, P = ekf.switch_reset(z, P, settings)
        set_point = stage.set_point if not stage.hold else set_point
        if stage.hold:  # the brake stops the reel and holds the line
            x, (z, P) = reel_at_rest(x), ekf.at_rest(z, P)
            plant = hold_step(model, nom.substeps[i])
        else:
            plant = passive_step(model, nom.substeps[i]) if final else brake_step(model, nom.substeps[i])
        stretch = (MAX_STRETCH if numeric else REST_STRETCH if lock_rule == "rest" else 1) if final else 1
        for k in range(K * stretch):
            if numeric and final:  # a free lock time: a step ends on the plan's end
                left = controller.lock_time() - float(t)
                if lock_rule == "clock" and left < 1e-6:
                    break
                h = min(nom.h[i], left) if left > 1e-6 else nom.h[i]
            if controller.feedback:
                z_new, P_new, _ = update(z, P, reading(x, j), variances)
                z, P = ca.if_else(stopped, z, z_new), ca.if_else(stopped, P, P_new)
            running = 1 - stopped
            out["active"].append(running)
            for name, e in (("theta", THETA), ("V_theta", V_THETA)):
                out[f"{name}_error"].append(z[e] - x[e])
                out[f"{name}_sigma"].append(ca.sqrt(P[e, e]))
            if stage.hold:
                u = demand = set_prev
                x, true_tension = plant(x, p, h)
                mean, dt = 0, h
            else:
                demand = controller.command(i, k, t, z[:ekf.RATE_BIAS], running)  # the state and b
                if controller.feedback:  # a mean tension over the step: the set point that gives it
                    demand = actuator.lead(demand, tension, h)
                u = actuator.set_point(demand, set_prev, h, T1, tmax)
                tension, mean = actuator.respond(tension, u, h)
                true_tension = mean * (1 + bias + noise[min(k // seg, NOISE_SEGMENTS - 1)])
                if final:
                    x, stopped, dt = plant(x, true_tension, p, h, stopped)
                else:
                    x, dt = plant(x, true_tension, p, h), h
            if controller.feedback:  # over the time the reel ran: the deployer sees it stop
                zf, Pf = filter_predict(held_predict if stage.hold else predict, settings, z, P, mean, p_hat,
                                        dt)
                zf = ca.if_else(stopped, reel_at_rest(zf), zf)
                z, P = ca.if_else(running, zf, z), ca.if_else(running, Pf, P)
            last_tension = ca.if_else(running, true_tension, last_tension)
            for key, value in (("max_set_point", u), ("max_tension", true_tension)):
                out[key] = ca.if_else(running, ca.fmax(out[key], value), out[key])
            if not stage.hold:
                out["violations"] += running * ((u < T1 * (1 - 1e-12)) + (u > tmax * (1 + 1e-12)))
                out["saturated"] += running * ((demand < T1 * (1 - 1e-9)) + (demand > tmax * (1 + 1e-9)))
            out["t"].append(t)
            out["T"].append(u)
            out["r"].append(x[R])
            out["min_rate"] = ca.fmin(out["min_rate"], x[V_R])
            t, set_prev, j = t + dt, u, j + 1
            if k + 1 < K and (k + 1) % seg == 0:
                counter.start_segment(x[R])
            if numeric and final and float(stopped):
                break
        if final:
            break
        t_end = t_end + nom.durations[i]
        if nom.on_counter(i, controller.feedback):  # the stage ends when the counter reads its end
            lead = controller.lead_m[i] if not controller.feedback else 0
            x, dt = switch(model, x, true_tension, p, counter, nom.ends[i] - lead)
            if controller.feedback:  # the filter follows over dt at the brake's set point
                z, P = filter_predict(predict, settings, z, P, set_prev, p_hat, dt)
            t, out["r"][-1] = t_end + dt, x[R]  # the next stage starts at the switch
        counter.start_segment(x[R])
    out.update(finish(nom, x, z, P, d, s, last_tension, t, j, lock_rule, controller.feedback, sensors))
    for k in HISTORIES:
        out[k] = ca.vertcat(*out[k])
    return out


def _layout(nom: Nominal) -> dict:
    """The nominal numbers a symbolic chain takes as its input ``q``: name -> size."""
    n, K = nom.stages, nom.steps
    return {"c": len(nom.c), "durations": n, "tmax": 1, "lead": n, "ends": n,
            "extra": len(nom.problem.params) - 4, "program": n * K, "x_ref": 4 * n * K, "gains": 4 * n * K}


def chain_parameters(nom: Nominal, ctrl) -> np.ndarray:
    """``q`` for :func:`chain` (layout :func:`_layout`) of a symbolic controller built on ``nom``."""
    zeros = np.zeros(4 * nom.stages * nom.steps)
    x_ref = np.asarray(ctrl.nominal_x).ravel(order="F") if ctrl.feedback else zeros
    gains = np.asarray(ctrl.gains).ravel(order="F") if ctrl.feedback else zeros
    lead = np.asarray(getattr(ctrl, "lead_m", np.zeros(nom.stages)), dtype=float)
    return np.concatenate([nom.c, nom.durations, [nom.tmax_N], lead, nom.ends,
                           np.asarray(nom.problem.params[4:]).ravel(), nom.program.ravel(), x_ref, gains])


def symbolic_nominal(nom: Nominal, parts: dict) -> Nominal:
    """``nom`` with its numbers replaced by the symbols ``parts`` of :func:`_layout` (one function serves
    every nominal of the same structure)."""
    durations = ca.vertsplit(parts["durations"])
    return dataclasses.replace(nom, c=ca.vertsplit(parts["c"]), durations=tuple(durations),
                               h=tuple(d / nom.steps for d in durations), tmax_N=parts["tmax"],
                               ends=ca.vertsplit(parts["ends"]), program=parts["program"],
                               extra_params=parts["extra"])


def chain(nom: Nominal, controller, actuator: Actuator, lock_rule: str = "rest") -> ca.Function:
    """F(d, s, q) -> :data:`OUTPUTS` for a symbolic controller (open loop, tracking), ``q`` the nominal's
    numbers (:func:`chain_parameters`): one function for every nominal with the same structure, plant and
    controller type."""
    if not controller.symbolic:
        raise ValueError(f"controller {controller.name!r} is numeric: use march()")
    n, K = nom.stages, nom.steps
    d, s = ca.SX.sym("d", N_PERTURBATION), ca.SX.sym("s", sensor_width(nom))
    q = ca.SX.sym("q", sum(_layout(nom).values()))
    parts, at = {}, 0
    for name, size in _layout(nom).items():
        parts[name], at = q[at:at + size], at + size
    sym = symbolic_nominal(nom, parts)
    if controller.feedback:
        ctrl = dataclasses.replace(controller, nominal_x=ca.reshape(parts["x_ref"], 4, n * K),
                                   gains=ca.reshape(parts["gains"], 4, n * K), program=parts["program"])
    else:
        ctrl = dataclasses.replace(controller, program=parts["program"], lead_m=ca.vertsplit(parts["lead"]))
    out = simulate(sym, ctrl, d, s, actuator, lock_rule)
    return ca.Function(f"closed_loop_{controller.name}_{lock_rule}", [d, s, q], [out[k] for k in OUTPUTS],
                       ["d", "s", "q"], list(OUTPUTS))


def results(values: dict) -> dict:
    """Outputs as arrays; the entry angle in deg (NaN where the perigee stays above the interface)."""
    out = {k: np.asarray(v, dtype=float) for k, v in values.items()}
    cos_e = out.pop("cos_gamma_e").ravel()
    reached = cos_e < 1
    out["entry_reached"] = reached
    out["entry_angle_deg"] = np.where(reached, -np.degrees(np.arccos(np.clip(cos_e, -1, 1))), np.nan)
    out["v_e"] = np.where(reached, out["v_e"].ravel(), np.nan)
    for k in set(OUTPUTS) - set(HISTORIES) - {"cos_gamma_e", "v_e", "x_cut", "p_cut"}:
        out[k] = out[k].ravel()
    return out


def evaluate(nom: Nominal, controller, actuator: Actuator, d: np.ndarray, s: np.ndarray,
             function: ca.Function | None = None, lock_rule: str = "rest") -> dict:
    """All rows of ``d`` (n x N_PERTURBATION) and ``s`` through one mapped chain (``function``, else built
    here); per-row arrays (histories :data:`HISTORIES`: steps x n)."""
    function = function if function is not None else chain(nom, controller, actuator, lock_rule)
    q = chain_parameters(nom, controller)
    values = function.map(d.shape[0])(d.T, s.T, np.tile(q[:, None], (1, d.shape[0])))
    return results(dict(zip(OUTPUTS, values)))


def march(nom: Nominal, controller, actuator: Actuator, d: np.ndarray, s: np.ndarray,
          lock_rule: str = "rest", error_scale: float = 1.0) -> dict:
    """One run with numeric values, step by step (any controller; the NMPC needs it); the filter assumes
    ``error_scale`` times the 1-sigma errors."""
    out = simulate(nom, controller, ca.DM(d), ca.DM(s), actuator, lock_rule, Sensors().scaled(error_scale),
                   ekf.EstimatorSettings().scaled(error_scale))
    res = results({k: out[k] for k in OUTPUTS})
    return {k: (v.ravel() if k in HISTORIES or k in ("x_cut", "p_cut") else v[0]) for k, v in res.items()}


def controller(name: str, nom: Nominal, period_s: float = 10.0, lock_rate_max_m_s: float = 0.0,
               actuator: Actuator = Actuator()):
    """A fresh controller called ``name`` (one of :data:`~ocp.problems.controllers.CONTROLLERS`) for the
    nominal ``nom``; the NMPC re-solves every ``period_s`` s and may lock at up to ``lock_rate_max_m_s``
    (m/s); the open loop leads each switch of its program by ``actuator``'s delay.  A feedback controller's
    model is the rigid tether (``nom.internal``), its references the nominal's first five states (those of
    the rigid tether at the deployer for an elastic plant) and its tension program.  The NMPCs plan the
    relay law's two stages only."""
    problem, sol, K = nom.internal, nom.solution, nom.steps
    if name == "open_loop":  # each switch: the brake's delay times the nominal payout rate there
        leads = np.zeros(nom.stages)
        for i in range(nom.stages - 1):
            start, target = nom.program[i, -1], nom.program[i + 1, 0]
            if nom.plan[i].by_length and not nom.plan[i + 1].hold and target != start:
                lead_s = actuator.impulse_lead_s(start, target, nom.h[i + 1], problem.scenario.T1_N,
                                                 nom.tmax_N)
                leads[i] = float(nom.x[i + 1, 0, V_R]) * lead_s
        return OpenLoop(nom.program.ravel(), K, leads)
    x_ref, x_lock = nom.x[:, :, :5], nom.x_lock[:5]
    gradient = entry_sensitivity(problem, x_lock, sol.swing_time_s)
    if name in ("tracking", "tracking_entry"):
        entry, state, rate, spin = TRACKING_DESIGNS["terminal" if name == "tracking" else "entry"]
        gains = lqr_gains(problem.model, problem.params, x_ref, nom.program, nom.h, problem.mean_motion,
                          nom.tmax_N, gradient, entry, state, rate_weight=rate, spin_weight=spin)
        columns = lambda a: ca.DM(np.concatenate(a[:, :, :4]).T)  # noqa: E731  (4, stages K)
        return Tracking(columns(x_ref), nom.program.ravel(), columns(gains), K, name=name)
    if name in ("nmpc", "nmpc_rti") and (nom.stages != 2 or any(st.hold for st in nom.plan)):
        raise ValueError(f"controller {name!r} plans the relay law's two stages only; this law "
                         f"({nom.stages} stages) flies with open_loop, tracking or tracking_entry")
    tensions = (problem.scenario.T1_N, sol.T2_N)
    if name == "nmpc_rti":  # the RTI NMPC, marched in Python (the compiled one: closed_loop_compiled)
        return rti.RTI(problem.model, rti.data(nom, lock_rate_max_m_s), rti.nominal_plan(
            *tensions, sol.phase1_time_s, sol.phase2_time_s), rti.schedule(nom.h, nom.steps, REST_STRETCH,
                                                                           sol.phase1_time_s))
    if name == "nmpc":
        guess = relay_guess(sol)
        return NMPC(problem, sol.length_m, nom.tmax_N, gradient, x_lock, sol.deployment_time_s,
                    dataclasses.replace(guess, x=guess.x[:, :5]), period_s=period_s,
                    lock_rate_max_m_s=lock_rate_max_m_s)
    raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")
