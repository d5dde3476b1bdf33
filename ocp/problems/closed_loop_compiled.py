"""The closed loop compiled: one control step as a CasADi function, marched by ``mapaccum``, compiled to C.

:func:`ocp.problems.closed_loop_chain.simulate` writes the closed loop as a Python loop over the control
steps (symbolic: one unrolled expression; numeric: a march).  Here the same run is one step function
per stage (:func:`_step`: the filter's update, the controller, the brake, the plant's step, the filter's
prediction and the run's bookkeeping, the same calls in the same order as ``simulate``), repeated by
``mapaccum`` over the stage's control steps inside one function of a sample ``F(d, s, q)``
(:func:`sample_function`), compiled to C by :func:`ocp.jit.compiled` (disk-cached) and mapped over the
samples.  No Python runs per control step.  Controllers (``kind``): the open loop (the relay program; its
switch on the length counter between the stages), the tracking law (its reference and gains as per-step
inputs) and the RTI NMPC (:mod:`ocp.problems.nmpc_rti`: the plan carried from step to step, a re-plan
where :func:`~ocp.problems.nmpc_rti.schedule` says, short-circuited elsewhere).  The lock rule of
``simulate`` for a fixed-grid controller (the NMPC: ``"rest"`` only, its plan ends the T2 stage).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from models.tether import THETA, V_R, V_THETA, R, reel_at_rest
from ocp.jit import compiled
from ocp.problems import closed_loop_chain as cl
from ocp.problems import estimator as ekf
from ocp.problems import nmpc_rti as rti
from ocp.problems.closed_loop_nominal import BASE, plant_parameters, sensor_width
from ocp.problems.controllers import Actuator, Sensors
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

KINDS = {"open_loop": "open_loop", "tracking": "tracking", "tracking_entry": "tracking", "nmpc_rti": "rti"}
"""Controller name -> the step's law."""
SCALARS = ("tension", "set_prev", "stopped", "t", "last_tension", "max_set_point", "max_tension",
           "violations", "saturated", "min_rate", "solves", "failed")
NPLAN = rti.INTERVALS + 2
_IDX = {k: v[0] for k, v in SOURCES.items()}


def _carry_layout(nx: int, kind: str) -> dict:
    sizes = {"x": nx, "z": ekf.NZ, "P": ekf.NE**2, **{k: 1 for k in SCALARS}, "plan": NPLAN if kind == "rti"
             else 0}
    out, at = {}, 0
    for k, n in sizes.items():
        out[k], at = slice(at, at + n), at + n
    return out


def _step(nom, kind: str, i: int, actuator: Actuator, settings: ekf.EstimatorSettings,
          first: bool = False) -> ca.Function:
    """One control step of stage ``i`` (module doc): (carry, h, mult, reading noise (2), x_ref (4), gain (4),
    re-plan flag, the stage's nominal tension, constants) -> (carry, history (8)).  ``mult`` the true
    tension's 1 + bias + noise of the step; the constants: the plant's and the model's parameters, T1, Tmax,
    the rate bias, the readings' variances, the NMPC's data."""
    model, internal = nom.problem.model, nom.internal.model
    hold, final = nom.plan[i].hold, i == nom.stages - 1
    lay, feedback = _carry_layout(model.nx, kind), kind != "open_loop"
    sym = ca.MX if kind == "rti" else ca.SX
    nc, npar = lay["plan"].stop, len(nom.problem.params)
    carry, h, mult, noise = sym.sym("carry", nc), sym.sym("h"), sym.sym("mult"), sym.sym("noise", 2)
    x_ref, gain, flag, T_nom = sym.sym("x_ref", 4), sym.sym("gain", 4), sym.sym("flag"), sym.sym("T_nom")
    const = sym.sym("const", npar + 9 + (rti.NQ if kind == "rti" else 0))
    p, p_hat = const[:npar], const[npar:npar + 4]
    T1, tmax, bias_v, variances = const[npar + 4], const[npar + 5], const[npar + 6], const[npar + 7:npar + 9]
    qn = const[npar + 9:]
    c = {k: carry[s] for k, s in lay.items()}
    x, z, P = c["x"], c["z"], ca.reshape(c["P"], ekf.NE, ekf.NE)
    stopped, t = c["stopped"], c["t"]
    if feedback:
        reading = ca.vertcat(x[THETA] + noise[0], x[V_R] + bias_v + noise[1])
        z_new, P_new, _ = ekf.update()(z, P, reading, variances)
        z, P = ca.if_else(stopped, z, z_new), ca.if_else(stopped, P, P_new)
    running = 1 - stopped
    hist = [running, z[THETA] - x[THETA], ca.sqrt(P[0, 0]), z[V_THETA] - x[V_THETA], ca.sqrt(P[1, 1])]
    plan, solves, failed = c["plan"], c["solves"], c["failed"]
    if hold:  # the brake holds the line: the set point stays, the line's tension is the locked swing's
        u = demand = c["set_prev"]
        tension, mean = c["tension"], 0
        x, true_tension = cl.hold_step(model, nom.substeps[i])(x, p, h)
        dt = h
    else:
        if kind == "open_loop":
            demand = T_nom
        elif kind == "tracking":
            demand = T_nom / (1 + z[ekf.BIAS]) + ca.dot(gain, z[:4] - x_ref)
        else:
            due = flag * running * (plan[-1] - t > rti.MIN_HORIZON_S)  # (no plan for a locked line)
            plan_z = z[:ekf.RATE_BIAS]  # the controllers' x_hat: the state and b (as simulate's)
            solved = rti.replan(internal, rti.FIRST_ITERATIONS if first else 1)(plan_z, plan, t, qn)
            new = ca.if_else(due, ca.vertcat(*solved), ca.vertcat(plan, 0), True)
            plan, solves, failed = new[:NPLAN], solves + due, failed + new[NPLAN]
            demand = rti.command(plan, t, qn)
        if feedback:
            demand = actuator.lead(demand, c["tension"], h)
        u = actuator.set_point(demand, c["set_prev"], h, T1, tmax)
        tension, mean = actuator.respond(c["tension"], u, h)
        true_tension = mean * mult
        if final:
            x, stopped, dt = passive_step(model, nom.substeps[i])(x, true_tension, p, h, stopped)
        else:
            x, dt = brake_step(model, nom.substeps[i])(x, true_tension, p, h), h
    if feedback:
        zf, Pf = cl.filter_predict(ekf.predict(cl.held(internal) if hold else internal), settings, z, P, mean,
                                   p_hat, dt)
        zf = ca.if_else(stopped, reel_at_rest(zf), zf)
        z, P = ca.if_else(running, zf, z), ca.if_else(running, Pf, P)
    keep = lambda key, value: ca.if_else(running, value, c[key])  # noqa: E731
    counts = 0 if hold else 1
    out = {"x": x, "z": z, "P": ca.vec(P), "tension": tension, "set_prev": u, "stopped": stopped, "t": t + dt,
           "last_tension": keep("last_tension", true_tension),
           "max_set_point": keep("max_set_point", ca.fmax(c["max_set_point"], u)),
           "max_tension": keep("max_tension", ca.fmax(c["max_tension"], true_tension)),
           "violations": c["violations"] + counts * running * ((u < T1 * (1 - 1e-12))
                                                               + (u > tmax * (1 + 1e-12))),
           "saturated": c["saturated"] + counts * running * ((demand < T1 * (1 - 1e-9))
                                                             + (demand > tmax * (1 + 1e-9))),
           "min_rate": ca.fmin(c["min_rate"], x[V_R]), "solves": solves, "failed": failed, "plan": plan}
    history = ca.vertcat(t, u, x[R], *hist)
    return ca.Function(f"closed_loop_step_{kind}_{model.name}_{i}{'_first' * first}",
                       [carry, h, mult, noise, x_ref, gain, flag, T_nom, const],
                       [ca.vertcat(*(out[k] for k in lay)), history])


def sample_function(nom, name: str, actuator: Actuator, lock_rule: str = "rest",
                    error_scale: float = 1.0) -> ca.Function:
    """F(d, s, q) -> :data:`ocp.problems.closed_loop_chain.OUTPUTS` of one sample for controller
    ``name``; ``q``: :func:`parameters` (nominal numbers, so one function serves every case of the same
    structure).  The filter assumes the errors ``error_scale`` times the 1-sigma ones (its sensor noises,
    priors and tension noise: :meth:`Sensors.scaled`, :meth:`EstimatorSettings.scaled`), as the samples
    are drawn."""
    check_lock_rule(lock_rule)
    kind = KINDS[name]
    if kind == "rti" and lock_rule != "rest":
        raise ValueError("the compiled NMPC locks at rest only (lock_rule 'rest')")
    model, K, n = nom.problem.model, nom.steps, nom.stages
    d, s = ca.MX.sym("d", N_PERTURBATION), ca.MX.sym("s", sensor_width(nom))
    layout = {**cl._layout(nom), "qn": rti.NQ if kind == "rti" else 0,
              "flags": (1 + REST_STRETCH) * K if kind == "rti" else 0}
    q = ca.MX.sym("q", sum(layout.values()))
    parts, at = {}, 0
    for key, size in layout.items():
        parts[key], at = q[at:at + size], at + size
    sym = cl.symbolic_nominal(nom, parts)
    base = dict(zip(BASE, sym.c))
    T1, program, tmax, seg, m = base["T1"], parts["program"], parts["tmax"], K // NOISE_SEGMENTS, nom.readings
    p, p_hat = plant_parameters(sym, d)
    settings, sensors = ekf.EstimatorSettings().scaled(error_scale), Sensors().scaled(error_scale)
    x = initial_state(d, base["r0"], base["Vr0"], base["nu0"])
    if model.nx == 7:
        x = ca.vertcat(x, x[R] * (1 + T1 / p[4]), x[V_R])
    counter, lay = Counter(d, x[R]), _carry_layout(model.nx, kind)
    init = {"x": x, "z": ca.vertcat(0, 0, base["r0"], base["Vr0"], base["nu0"], 0, 0),
            "P": ca.vec(ca.DM(settings.prior(sensors))), "tension": T1, "set_prev": T1, "last_tension": T1,
            "max_set_point": T1, "stopped": 0, "t": 0, "max_tension": 0, "violations": 0, "saturated": 0,
            "min_rate": ca.inf, "solves": 0, "failed": 0,
            "plan": rti.nominal_plan(T1, program[K], *sym.durations) if kind == "rti" else ca.MX(0, 1)}
    carry = ca.vertcat(*(init[k] for k in lay))
    x_ref, gains = ca.reshape(parts["x_ref"], 4, n * K), ca.reshape(parts["gains"], 4, n * K)
    variances = ca.DM(ekf.measurement_variances(sensors))
    const = ca.vertcat(p, p_hat, T1, tmax, s[0], variances, parts["qn"])
    stretch = REST_STRETCH if lock_rule == "rest" else 1
    histories, j, t_end, set_point = [], 0, 0, "T1"
    for i, stage in enumerate(nom.plan):
        final = i == n - 1
        h = cl.stage_start_h(sym, i, carry[lay["t"]], kind == "open_loop", lock_rule) if i else sym.h[0]
        if kind != "open_loop" and not stage.hold and stage.set_point != set_point:  # b: this set point's
            z, P = ekf.switch_reset(carry[lay["z"]], ca.reshape(carry[lay["P"]], ekf.NE, ekf.NE), settings)
            carry[lay["z"]], carry[lay["P"]] = z, ca.vec(P)
        set_point = stage.set_point if not stage.hold else set_point
        if stage.hold:
            z, P = ekf.at_rest(carry[lay["z"]], ca.reshape(carry[lay["P"]], ekf.NE, ekf.NE))
            carry[lay["x"]], carry[lay["z"]], carry[lay["P"]] = reel_at_rest(carry[lay["x"]]), z, ca.vec(P)
        steps = K * (stretch if final else 1)
        bias = d[_IDX[f"{stage.set_point}_bias"]]
        noise = [d[e] for e in SOURCES[f"{stage.set_point}_noise"]]
        mults = ca.horzcat(*[1 + bias + noise[min(k // seg, NOISE_SEGMENTS - 1)] for k in range(steps)])
        readings = ca.vertcat(s[1 + m + j:1 + m + j + steps].T, s[1 + j:1 + j + steps].T)
        cols = [ca.horzcat(a[:, i * K:(i + 1) * K], ca.MX.zeros(4, steps - K)) for a in (x_ref, gains)]
        tensions = ca.horzcat(program[i * K:(i + 1) * K].T, ca.repmat(program[(i + 1) * K - 1], 1, steps - K))
        flag = parts["flags"][j:j + steps].T if kind == "rti" else ca.DM.zeros(1, steps)
        args = [ca.repmat(h, 1, steps), mults, readings, cols[0], cols[1], flag, tensions,
                ca.repmat(const, 1, steps)]
        first = 1 if kind == "rti" and i == 0 else 0
        if first:
            carry, hist0 = _step(nom, kind, i, actuator, settings, True)(carry, *(a[:, 0] for a in args))
            histories.append(hist0)
        carries, hist = _step(nom, kind, i, actuator, settings).mapaccum(steps - first)(carry, *(a[:, first:]
                                                                                      for a in args))
        carry = carries[:, -1]
        histories.append(hist)
        j += steps
        if final:
            break
        t_end = t_end + sym.durations[i]
        if kind == "rti":  # it flies the relay law: no switch on the counter
            continue
        r_hist = hist[2, :]  # the counter's walk segments as the chain's; a switch on the counter
        for b in range(1, NOISE_SEGMENTS):
            counter.start_segment(r_hist[b * seg - 1])
        if nom.on_counter(i, kind != "open_loop"):
            xs, dt = switch(model, carry[lay["x"]], carry[lay["last_tension"]], p, counter,
                            sym.ends[i] - parts["lead"][i])
            carry[lay["x"]], carry[lay["t"]] = xs, t_end + dt
            if kind != "open_loop":
                z, P = cl.filter_predict(ekf.predict(nom.internal.model), settings, carry[lay["z"]],
                                         ca.reshape(carry[lay["P"]], ekf.NE, ekf.NE), carry[lay["set_prev"]],
                                         p_hat, dt)
                carry[lay["z"]], carry[lay["P"]] = z, ca.vec(P)
            histories[-1][2, -1] = xs[R]
        counter.start_segment(carry[lay["x"]][R])
    c = {k: carry[sl] for k, sl in lay.items()}
    hist = ca.horzcat(*histories)
    out = {key: c[key] for key in ("max_set_point", "violations", "saturated", "max_tension", "min_rate")}
    out.update({k: hist[i, :].T for i, k in enumerate(("t", "T", "r", "active", "theta_error", "theta_sigma",
                                                         "V_theta_error", "V_theta_sigma"))})
    out["r"] = ca.vertcat(x[R], out["r"])
    out.update(cl.finish(sym, c["x"], c["z"], ca.reshape(c["P"], ekf.NE, ekf.NE), d, s, c["last_tension"],
                         c["t"], j, lock_rule, kind != "open_loop", sensors))
    names = list(cl.OUTPUTS) + (["solves", "failed_solves"] if kind == "rti" else [])
    out["solves"], out["failed_solves"] = c["solves"], c["failed"]
    scale = "" if error_scale == 1 else f"_x{error_scale:g}".replace(".", "p")
    return ca.Function(f"closed_loop_{name}_{model.name}_{K}_{lock_rule}{scale}", [d, s, q],
                       [out[k] for k in names],
                       ["d", "s", "q"], names)


def parameters(nom, name: str, actuator: Actuator, lock_rate_max_m_s: float = 0.0) -> np.ndarray:
    """``q`` of :func:`sample_function` for controller ``name`` on the nominal ``nom`` (the open loop leads
    its switch by ``actuator``'s delay; the NMPC's data and its re-plan flags per control step, numbers, so
    one compiled function serves every case of the structure).  Computed once per process and key (the
    tracking law's gains and the entry gradient cost about 40 ms)."""
    key = (id(nom), name, actuator, lock_rate_max_m_s)
    if key not in _PARAMETERS:
        if KINDS[name] != "rti":
            q = cl.chain_parameters(nom, cl.controller(name, nom, actuator=actuator))
        else:
            flags = rti.schedule(nom.h, nom.steps, REST_STRETCH, nom.solution.phase1_time_s)
            q = np.concatenate([cl.chain_parameters(nom, cl.controller("open_loop", nom)),
                                rti.data(nom, lock_rate_max_m_s), *flags])
        _PARAMETERS[key] = nom, q  # (nom kept: its id stays its own)
    return _PARAMETERS[key][1]


_PARAMETERS: dict = {}  # (id(nominal), controller, actuator, lock rate) -> (nominal, q)
_FUNCTIONS: dict = {}  # (plant, grid, controller, actuator, lock rule, scale) -> compiled sample function
_MAPPED: dict = {}  # (id(a compiled sample function), rows) -> it mapped over the rows


def function(nom, name: str, actuator: Actuator, lock_rule: str = "rest",
             error_scale: float = 1.0) -> ca.Function:
    """The compiled :func:`sample_function` (built and compiled once per process and key; the library is
    cached on disk, :mod:`ocp.jit`)."""
    key = (nom.problem.model.name, nom.structure, KINDS[name], actuator, lock_rule, error_scale)
    if key not in _FUNCTIONS:
        _FUNCTIONS[key] = compiled(sample_function(nom, name, actuator, lock_rule, error_scale)).function
    return _FUNCTIONS[key]


def evaluate(nom, name: str, actuator: Actuator, d: np.ndarray, s: np.ndarray, lock_rule: str = "rest",
             lock_rate_max_m_s: float = 0.0, error_scale: float = 1.0) -> dict:
    """All rows of ``d`` and ``s`` through the compiled sample function (its filter assuming
    ``error_scale`` times the 1-sigma errors), mapped; per-row arrays (histories: steps x n), as
    :func:`ocp.problems.closed_loop_chain.evaluate`."""
    f = function(nom, name, actuator, lock_rule, error_scale)
    q = parameters(nom, name, actuator, lock_rate_max_m_s)
    mapped = (id(f), d.shape[0])  # (a map costs about 20 ms to build)
    if mapped not in _MAPPED:
        _MAPPED[mapped] = f.map(d.shape[0])
    values = _MAPPED[mapped](d.T, s.T, np.tile(q[:, None], (1, d.shape[0])))
    names = [f.name_out(i) for i in range(f.n_out())]
    out = dict(zip(names, values))
    extra = {k: np.asarray(out.pop(k)).ravel() for k in ("solves", "failed_solves") if k in out}
    return {**cl.results(out), **extra}


def run(nom, name: str, actuator: Actuator, d: np.ndarray, s: np.ndarray, period_s: float = 10.0,
        lock_rate_max_m_s: float = 0.0, lock_rule: str = "rest", error_scale: float = 1.0) -> list[dict]:
    """Closed-loop runs of rows of ``d`` and ``s``, one dict per row: compiled (:func:`evaluate`) for every
    controller but ``nmpc``, the Ipopt NMPC, marched in Python (:func:`ocp.problems.closed_loop_chain.march`,
    with its ``solves``; re-plans every ``period_s``, locks at up to ``lock_rate_max_m_s``)."""
    if name != "nmpc":
        out = evaluate(nom, name, actuator, d, s, lock_rule, lock_rate_max_m_s, error_scale)
        return [{k: (v[:, i] if v.ndim == 2 else v[i]) for k, v in out.items()} for i in range(d.shape[0])]
    rows = []
    for i in range(d.shape[0]):
        ctrl = cl.controller(name, nom, period_s, lock_rate_max_m_s, actuator)
        run = cl.march(nom, ctrl, actuator, d[i], s[i], lock_rule, error_scale)
        rows.append({**run, "solves": ctrl.solves})
    return rows


HISTORY_UNITS = {"t_s": "s", "T_set_N": "N", "r_m": "m", "theta_error_rad": "rad", "theta_sigma_rad": "rad"}
"""Columns of a sample's history: time from the start of deployment, the tension set point, the true
deployed length, the filter's theta estimate minus the truth and its 1-sigma bound."""


def history(run: dict, estimated: bool = True) -> dict:
    """One sample's history to the lock (the steps it ran) as a time-history record (the layout of
    :meth:`ocp.problems.results.TimeHistory.timeseries_record`, columns :data:`HISTORY_UNITS`; the filter's
    two only where ``estimated``: the open loop runs no estimator)."""
    on = np.asarray(run["active"]) > 0
    columns = {"t_s": run["t"], "T_set_N": run["T"], "r_m": np.asarray(run["r"])[:-1]}
    if estimated:
        columns.update(theta_error_rad=run["theta_error"], theta_sigma_rad=run["theta_sigma"])
    return {"columns": {k: np.asarray(v, dtype=float)[on].tolist() for k, v in columns.items()},
            "units": {k: HISTORY_UNITS[k] for k in columns}}
