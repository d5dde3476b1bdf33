"""Closed-loop deployment control under the dispersion study's errors: open loop, tracking, NMPC.

For each Table 1 case (Ishkov & Sheynikov 2009) the relay BVP at the case's length, and at its design length
(-1.5 deg, :func:`ocp.problems.relay.design_length`), is the nominal; :mod:`ocp.problems.closed_loop_chain`
flies it with the controllers of :mod:`ocp.problems.controllers` on the dispersion study's seeded samples
(same seed, same case index), with three times the 1-sigma errors at the Table 1 lengths (stress), and with
the clock lock as the named variant (clock). Every controller, the open loop included, flies through the same
lagged, rate-limited brake; every lock but the clock variant's comes when the reel has come to rest. Sensor
errors come from a stream of their own; the feedback controllers use the extended Kalman filter's estimate.

Lock loads: the peak tension of the lock transient is the larger of the brake's last true tension and the
locked tether's, plus the elastic snatch of a reel stopped at once while paying out
(:func:`models.elastic.snatch_tension`); it is judged against the brake's Tmax and, separately, against the
tether's breaking load (:class:`Settings`). "Bound violations" counts set points outside [T1, Tmax] only.

``--tether elastic`` (study and ``case closed-loop``) makes the true system the elastic tether of
:mod:`models.elastic`: the nominal is its own relay solution, which the open loop flies; the feedback
controllers keep the rigid tether as their internal model.
"""

from __future__ import annotations

from dataclasses import astuple
from functools import lru_cache

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.elastic import snatch_tension
from models.ishkov2009 import TABLE1
from models.scenario import Scenario
from ocp.problems import closed_loop_compiled as cc
from ocp.problems import closed_loop_nominal as cln
from ocp.problems import landing_chain as ld
from ocp.problems import landing_design as lg
from ocp.problems.controllers import CONTROLLERS, Actuator, Sensors
from ocp.problems.laws import TensionLaw, law_from_dict
from ocp.problems.mission import Descent, Orbit
from ocp.problems.monte_carlo import LOCK_RULES, RELAY, Dispersions, sample
from ocp.problems.relay import design_length, options_for, solve_relay
from studies import closed_loop_figures as figs
from studies.closed_loop_statistics import (
    CORRIDOR_DEG,
    PERIOD_S,
    SEED,
    SETTINGS,
    statistics,
    summary,
    targets,
)
from studies.runner.registry import StudyContext, StudyOutput, case_command, converged, records_table, study

CHUNK = 100
STEPS = 216
"""Control steps per phase for every case (a multiple of 4; h <= the period for phases up to 2160 s,
Table 1's longest is 2140 s): one grid, so each symbolic chain is built once per process."""
HISTORY_SAMPLES = 3
LAND_SAMPLES = 200
"""A mission's first samples per cell flown on to the ground (the descent costs about 15 ms a sample)."""
STUDIED = ("open_loop", "tracking", "tracking_entry", "nmpc_rti")
"""The default run's controllers: the NMPC is the compiled real-time iteration (:mod:`ocp.problems.nmpc_rti`);
``--fine`` adds the Ipopt NMPC (``nmpc``, marched in Python) at 400 km (nominal group) on
``SETTINGS.nmpc_samples`` as its reference."""
GROUPS = {  # group: (lengths, error multiple, lock rule, controllers)
    "nominal": ("table", 1.0, "rest", STUDIED),
    "design": ("design", 1.0, "rest", ("open_loop", "tracking")),
    "stress": ("table", 3.0, "rest", STUDIED),
    "clock": ("table", 1.0, "clock", ("open_loop", "tracking_entry")),
}


@lru_cache(maxsize=None)
def _nominal(scenario: tuple, altitude_km: float, length: str | float, tether: str = "rigid", orbit=None,
             law: TensionLaw = RELAY):
    """The nominal run of one case (``length``: metres, or "design"; ``orbit``: a mission's Orbit fields, not
    ``altitude_km``) under ``law`` with the ``tether`` plant (its solve starts from the rigid one)."""
    def make(scen, kind):
        return Orbit(*orbit).problem(scen, kind) if orbit else DeorbitProblem.circular(scen, altitude_km,
                                                                                       tether=kind)
    problem = make(Scenario(**dict(scenario)), "rigid")
    sol = (design_length(problem, law=law) if length == "design"
           else solve_relay(problem, float(length), law=law))
    if tether != "rigid" and sol.converged:
        problem = make(problem.scenario, tether)
        options = options_for(problem.model)
        sol = (design_length(problem, guess=sol, options=options, law=law) if length == "design"
               else solve_relay(problem, float(length), guess=sol, options=options, law=law))
    own = 4 * int(np.ceil(max(sol.stage_times_s) / (4 * PERIOD_S))) if sol.converged else 4
    return cln.nominal(problem, sol, PERIOD_S, steps=max(STEPS, own))


def _closed_loop_case(scenario: dict, case: dict) -> dict:
    """Rows ``first .. first + count`` of one case's seeded samples under one controller."""
    key = (tuple(sorted(scenario.items())), case["altitude_km"], case["length"], case["tether"],
           tuple(case["orbit"]) if case.get("orbit") else None,
           law_from_dict(case["law"]) if case.get("law") else RELAY)
    nom = _nominal(*key)
    n, rows = case["samples"], slice(case["first"], case["first"] + case["count"])
    d = sample(n, case["seed"], case["case_index"], Dispersions(*case["sigmas"]))[rows]
    s = cln.sensor_noise(n, case["seed"], case["case_index"], Sensors(), nom)[rows]
    s = s * case["sensor_scale"]
    runs = cc.run(nom, case["controller"], Actuator(), d, s, PERIOD_S, case.get("lock_rate_max_m_s", 0.0),
                  case.get("lock_rule", "rest"), case["sensor_scale"])  # the filter assumes the errors drawn
    solves = [q for r in runs for q in r.get("solves", [])] if case["controller"] == "nmpc" else []
    count = len(solves) if solves else int(sum(r.get("solves", 0) for r in runs))  # compiled: per-run counts
    failed = (sum(not q["success"] for q in solves) if solves
              else int(sum(r.get("failed_solves", 0) for r in runs)))
    lock_length = [float(r["r"][-1]) for r in runs]
    snatch = snatch_tension([r["lock_rate"] for r in runs], lock_length, nom.problem.scenario)
    unflown = int(np.sum(~np.isfinite(lock_length)))  # not flown: a non-finite state, not a missed entry
    record = {
        "status": "not_converged" if failed or unflown else "converged",
        "reason": f"{failed} of {count} NMPC solves failed (the last plan was flown)" if failed
        else f"{unflown} of {len(runs)} samples not flown (a non-finite state)" if unflown else "converged",
        "nominal_entry_angle_deg": nom.solution.entry.flight_path_angle_deg,
        "length_m": nom.solution.length_m, "tmax_N": nom.tmax_N,
        "breaking_load_N": SETTINGS.breaking_load_N(nom.problem.scenario),
        "steps_per_phase": nom.steps, "control_step_s": list(nom.h),
        **{k: [float(r[k]) for r in runs] for k in ("entry_angle_deg", "max_set_point", "violations",
                                                    "saturated", "max_tension", "lock_rate", "min_rate",
                                                    "lock_tension")},
        "lock_length_m": lock_length, "snatch_tension": snatch.tolist(),
        "lock_peak_tension": (np.array([r["lock_tension"] for r in runs]) + snatch).tolist(),
        "solve_time_s": [q["wall_time_s"] for q in solves], "solves": count, "failed_solves": failed,
    }
    if case["controller"] != "open_loop":  # the open loop runs no estimator
        active = [np.asarray(r["active"]) > 0 for r in runs]
        for name in ("theta", "V_theta"):
            err = [np.asarray(r[f"{name}_error"])[a] for r, a in zip(runs, active)]
            sig = [np.asarray(r[f"{name}_sigma"])[a] for r, a in zip(runs, active)]
            record[f"{name}_error_at_lock"] = [float(e[-1]) if e.size else np.nan for e in err]
            record[f"{name}_within_3sigma"] = [int(np.sum(np.abs(e) <= 3 * s)) for e, s in zip(err, sig)]
            record["estimated_steps"] = [int(a.sum()) for a in active]
    if case.get("land_rows"):  # a mission's first samples flown on to the ground
        record.update(_footprint(key, tuple(case["descent"]), runs[:case["land_rows"]]))
    if case["first"] == 0:  # the first samples' histories to the lock: the figures, and timeseries/ files
        record["timeseries"] = {f"sample_{j}": cc.history(r, case["controller"] != "open_loop")
                                for j, r in enumerate(runs[:HISTORY_SAMPLES])}
    return record


@lru_cache(maxsize=None)
def _aim(key: tuple, descent: tuple):
    """(the landing setup, the footprint's frame at the nominal's landing) of the nominal ``_nominal(*key)``
    on a mission's orbit (``key[4]``) with its ``descent`` (Descent's fields)."""
    nom = _nominal(*key)
    setup = Descent(*descent).setup(Orbit(*key[4]).inclination_deg)
    return setup, lg.aim_frame(nom.problem, nom.solution, setup)


def _footprint(key: tuple, descent: tuple, runs: list[dict]) -> dict:
    """The runs' cuts flown to the ground (:func:`ocp.problems.landing_chain.land_cut_states`): their
    status and along- and cross-track offsets from the nominal's landing, km (NaN where not landed)."""
    setup, frame = _aim(key, descent)
    nom = _nominal(*key)
    res = ld.land_cut_states(np.array([r["x_cut"] for r in runs]), np.array([r["p_cut"] for r in runs]),
                             np.array([r["s_cut"] for r in runs]), nom.problem.nu0,
                             np.array([r["t_cut"] for r in runs]), setup)
    along, cross = lg.along_cross_km(res.landing_ecef_m, *frame, setup.earth.equatorial_radius)
    landed = res.status == "landed"
    return {"landing_status": res.status.tolist(), "along_km": np.where(landed, along, np.nan).tolist(),
            "cross_km": np.where(landed, cross, np.nan).tolist()}


def _cases(quick: bool, fine: bool, tether: str) -> list[dict]:
    """Engine cases: every (group, Table 1 row, controller) split into sample chunks."""
    st = SETTINGS
    n = st.quick_samples if quick else st.fine_samples if fine else st.monte_carlo.samples
    cases = []
    for group, (length, scale, rule, names) in GROUPS.items():
        if quick and group not in ("nominal", "clock"):
            continue
        disp = Dispersions().scaled(scale)
        for i, row in enumerate(TABLE1.itertuples()):
            alt = float(row.altitude_km)
            if quick and alt != 400.0:
                continue
            reference = ("nmpc",) if fine and group == "nominal" and alt == 400.0 else ()
            for name in names + reference:
                count = st.nmpc_samples if name == "nmpc" else n  # the Ipopt NMPC: a Python march
                chunk = 10 if name == "nmpc" else CHUNK
                cases += [{"group": group, "altitude_km": alt, "controller": name, "lock_rule": rule,
                           "length": float(row.length_m) if length == "table" else "design",
                           "samples": n, "first": first, "count": min(chunk, count - first),
                           "seed": st.monte_carlo.seed, "case_index": i, "sigmas": list(astuple(disp)),
                           "sensor_scale": scale, "tether": tether} for first in range(0, count, chunk)]
    return cases


def _mission_cases(mission, quick: bool, tether: str) -> list[dict]:
    """Engine cases of a mission's own closed loop: its orbit, law, length (or design), errors, seed and
    samples, at its 1-sigma errors (nominal) and three times them (stress), every controller that flies its
    law (the NMPC: the relay law only)."""
    mc, alt = mission.monte_carlo, mission.problem().orbit_altitudes_km()["semi_major_axis_altitude_km"]
    n = SETTINGS.quick_samples if quick else mc.samples
    land = min(n, LAND_SAMPLES)
    cases = []
    for group, scale in (("nominal", 1.0), ("stress", 3.0)):
        for name in (c for c in STUDIED if c != "nmpc_rti" or mission.law.name == "relay"):
            count, chunk = n, CHUNK
            cases += [{"group": group, "altitude_km": alt, "controller": name, "lock_rule": "rest",
                       "length": "design" if mission.length_m is None else mission.length_m,
                       "orbit": list(astuple(mission.orbit)), "law": mission.law.to_dict(), "samples": n,
                       "first": first, "count": min(chunk, count - first), "seed": mc.seed, "case_index": 0,
                       "sigmas": list(astuple(mission.errors.scaled(scale))), "sensor_scale": scale,
                       "tether": tether, "descent": list(astuple(mission.descent)),
                       "land_rows": max(0, min(chunk, count - first, land - first)) * (tether == "rigid")}
                      for first in range(0, count, chunk)]
    return cases


def _table(cases: list[dict], results: list[dict], corridor_deg: tuple) -> tuple:
    """(records by (group, altitude, controller), the study's table: one row per cell)."""
    records: dict = {}
    for case, rec in zip(cases, results):
        records.setdefault((case["group"], case["altitude_km"], case["controller"]), []).append(rec)
    rows = []
    for (group, alt, name), chunks in records.items():
        base = {"group": group, "altitude_km": alt, "controller": name, "lock_rule": GROUPS[group][2]}
        bad = [c for c in chunks if c.get("status") == "failed" or "entry_angle_deg" not in c]
        if bad:
            rows.append({**base, "status": "failed", "reason": bad[0].get("reason", "failed")})
            continue
        status = "converged" if all(converged(c) for c in chunks) else "not_converged"
        rows.append({**base, "length_m": chunks[0]["length_m"],
                     "nominal_entry_angle_deg": chunks[0]["nominal_entry_angle_deg"],
                     **statistics(chunks, corridor_deg), "status": status,
                     "reason": next((c["reason"] for c in chunks if not converged(c)), "converged")})
    return records, records_table(rows, [  # a failed row reads NaN in every statistic the summary reads
        "length_m", "samples", "entry_angle_std_deg", "entry_angle_std_ci_low_deg",
        "entry_angle_std_ci_high_deg", "corridor_fraction", "bound_violations", "lock_rate_max_m_s",
        "lock_rate_ok_fraction", "lock_peak_below_tmax_fraction", "lock_peak_below_breaking_fraction"])


def _footprint_table(records: dict) -> pd.DataFrame:
    """Per cell whose samples were flown to the ground: landed of flown, and the footprint of the landings
    (:func:`ocp.problems.landing_design.footprint_statistics`; none on fewer than SETTINGS.min_samples)."""
    rows = []
    for (group, alt, name), chunks in records.items():
        flown = [c for c in chunks if "along_km" in c]
        if not flown:
            continue
        along, cross = (np.concatenate([np.asarray(c[k], dtype=float) for c in flown])
                        for k in ("along_km", "cross_km"))
        ok = np.isfinite(along)
        row = {"group": group, "altitude_km": alt, "controller": name, "samples": along.size,
               "landed": int(ok.sum()), "status": "converged" if ok.all() else "not_converged",
               "reason": "converged" if ok.all() else f"{int((~ok).sum())} of {along.size} did not land"}
        if ok.sum() >= SETTINGS.min_samples:
            row.update(lg.footprint_statistics(along[ok], cross[ok], seed=SEED, resamples=SETTINGS.bootstrap))
        rows.append(row)
    return pd.DataFrame(rows)


@study("closed_loop", "Closed-loop deployment control under dispersions: tracking and NMPC vs open loop",
       "Ishkov & Sheynikov 2009, Table 1 cases (the closed loop the paper names as the next step)",
       tethers=("rigid", "elastic"),
       lowest_orbit_km=float(TABLE1.altitude_km.min()))
def closed_loop(ctx: StudyContext) -> StudyOutput:
    mission = ctx.mission if ctx.mission is not None and not ctx.mission.paper_grid else None
    if mission:  # a user's mission: its own case, law, errors, seed, samples and corridor
        cases, corridor = _mission_cases(mission, ctx.quick, ctx.tether), mission.monte_carlo.corridor_deg
        where, seed = f"mission {mission.name}", f"{mission.monte_carlo.seed} (the mission's)"
    else:
        cases, corridor = _cases(ctx.quick, ctx.fine, ctx.tether), CORRIDOR_DEG
        where, seed = "every Table 1 case", f"{SEED} (the dispersion study's)"
    results = ctx.map(_closed_loop_case, cases, desc="closed_loop")
    records, table = _table(cases, results, corridor)
    manifest = [{k: v for k, v in {**c, **r}.items() if not isinstance(v, list) or k in ("control_step_s",)}
                for c, r in zip(cases, results)]
    ok = table[table.status != "failed"]
    verdicts = targets(ok, where)
    key_cells = ok[(ok.group == "nominal") & ((ok.altitude_km == 400.0) | (mission is not None))]
    key_numbers = [(f"entry-angle 1-sigma at {r.altitude_km:.0f} km, {r.controller.replace('_', ' ')} "
                    f"(n = {r.samples})", f"{r.entry_angle_std_deg:.4f} deg "
                    f"[{r.entry_angle_std_ci_low_deg:.4f}, {r.entry_angle_std_ci_high_deg:.4f}]",
                    "not studied")
                   for r in key_cells.itertuples() if np.isfinite(r.entry_angle_std_deg)]
    groups = list(dict.fromkeys(table.group))
    alts = tuple(dict.fromkeys(c["altitude_km"] for c in cases))  # Table 1's, or the mission's one
    at = alts[0] if mission else 400.0
    figures = {"closed_loop_histogram": figs.histogram(records, groups, corridor, ctx.tether, alts),
               "closed_loop_histories": figs.histories(records, ctx.tether, HISTORY_SAMPLES, at),
               "closed_loop_lock_tension": figs.lock_tension(records, ctx.tether, at),
               "closed_loop_estimation": figs.estimation(records, ctx.tether, altitude_km=at)}
    footprint = _footprint_table(records)
    tables = {"closed_loop": table, **({"closed_loop_footprint": footprint} if len(footprint) else {})}
    if len(footprint):
        figures["closed_loop_footprint"] = figs.footprint(records, ctx.tether)
    return StudyOutput(tables=tables, verdict=verdicts.removeprefix("Targets: ").rstrip("."),
                       key_numbers=key_numbers, figures=figures, cases=manifest,
                       summary=summary(table, ctx.tether, seed) + "\n" + verdicts)


def _case_arguments(parser) -> None:
    parser.add_argument("--altitude-km", type=float, help="circular orbit altitude, km (default 400)")
    parser.add_argument("--length-m", type=float, help="tether length L, m (default: the design length)")
    parser.add_argument("--controller", choices=CONTROLLERS, default="nmpc_rti",
                        help="controller (default nmpc_rti, the compiled NMPC; nmpc: the Ipopt NMPC)")
    parser.add_argument("--seed", type=int, help="sample seed (default: the mission's)")
    parser.add_argument("--sample", type=int, default=0, help="sample row (default 0)")
    parser.add_argument("--samples", type=int, help="rows 0 .. N-1: their statistics (n, sigma, interval)")
    parser.add_argument("--stress", type=float, default=1.0, help="multiple of the 1-sigma errors")
    parser.add_argument("--tether", choices=("rigid", "elastic"), default="rigid",
                        help="tether model of the true system (default rigid; the controllers' is rigid)")
    parser.add_argument("--lock-rule", choices=LOCK_RULES, default="rest",
                        help="rest (default: lock when the reel has stopped) or clock (the named variant)")
    parser.add_argument("--lock-rate-max", type=float, default=0.0,
                        help="NMPC: largest payout rate at its planned lock, m/s (default 0: at rest)")


def _table1_index(altitude_km: float) -> int:
    """The Table 1 row of this altitude (the study's sample stream), else 0."""
    rows = np.flatnonzero(np.isclose(TABLE1.altitude_km, altitude_km))
    return int(rows[0]) if rows.size else 0


@case_command("closed-loop", "one closed-loop deployment under dispersions (or --samples N)", _case_arguments)
def case_closed_loop(args, scenario: Scenario) -> dict:
    mission = args.mission
    own = not mission.paper_grid and args.altitude_km is None  # the mission's own orbit, length, errors
    if own:
        cln.check_law(mission.law)
        if args.controller in ("nmpc", "nmpc_rti") and mission.law.name != "relay":
            raise ValueError(f"--controller {args.controller} plans the relay law only; mission "
                             f"{mission.name!r} has law {mission.law.name!r} (--law relay replaces it)")
    altitude_km = 400.0 if args.altitude_km is None else args.altitude_km
    length = args.length_m if args.length_m is not None or not own else mission.length_m
    if length is not None:
        (mission.problem() if own else DeorbitProblem.circular(scenario, altitude_km)).check_length(length)
    if not 0 <= args.stress <= 5 or args.sample < 0 or not 1 <= (args.samples or 1) <= 10**4:
        raise ValueError(f"--stress must be in [0, 5], --sample >= 0 and --samples in [1, 10000], got "
                         f"{args.stress}, {args.sample}, {args.samples}")
    if not 0 <= args.lock_rate_max <= 100:
        raise ValueError(f"--lock-rate-max must be in [0, 100] m/s, got {args.lock_rate_max}")
    if args.lock_rate_max and args.controller not in ("nmpc", "nmpc_rti"):
        raise ValueError(f"--lock-rate-max is an NMPC setting; controller {args.controller!r} plans no lock")
    disp = (mission.errors if own else Dispersions()).scaled(args.stress)
    seed = args.seed if args.seed is not None else mission.monte_carlo.seed if own else SEED
    first, count = (0, args.samples) if args.samples else (args.sample, 1)
    rec = _closed_loop_case(scenario.to_dict(), {
        "altitude_km": altitude_km, "length": "design" if length is None else length,
        "orbit": list(astuple(mission.orbit)) if own else None, "law": mission.law.to_dict() if own else None,
        "controller": args.controller, "samples": first + count, "first": first, "count": count,
        "seed": seed, "case_index": 0 if own else _table1_index(altitude_km), "sigmas": list(astuple(disp)),
        "sensor_scale": args.stress, "tether": args.tether, "lock_rate_max_m_s": args.lock_rate_max,
        "lock_rule": args.lock_rule})
    if args.samples:  # the mission's Monte Carlo: its statistics (none stated on fewer than 30 samples)
        return {"status": rec["status"], "reason": rec["reason"], "controller": args.controller, "seed": seed,
                **{k: rec[k] for k in ("nominal_entry_angle_deg", "length_m")},
                **statistics([rec], mission.monte_carlo.corridor_deg if own else CORRIDOR_DEG)}
    times = rec["solve_time_s"]
    gamma = rec["entry_angle_deg"][0]
    return {"status": rec["status"], "reason": rec["reason"], "converged": rec["status"] == "converged",
            "controller": args.controller, "tether": args.tether, "lock_rule": args.lock_rule,
            "entry_angle_deg": gamma, "entry_reached": bool(np.isfinite(gamma)),
            "nominal_entry_angle_deg": rec["nominal_entry_angle_deg"], "length_m": rec["length_m"],
            "max_tension_N": rec["max_set_point"][0], "max_true_tension_N": rec["max_tension"][0],
            "bound_violations": int(rec["violations"][0]), "lock_rate_m_s": rec["lock_rate"][0],
            "lock_length_m": rec["lock_length_m"][0], "least_payout_rate_m_s": rec["min_rate"][0],
            "snatch_tension_N": rec["snatch_tension"][0], "lock_peak_tension_N": rec["lock_peak_tension"][0],
            "breaking_load_N": rec["breaking_load_N"], "solves": rec["solves"],
            "solve_time_s_median": float(np.median(times)) if times else None,
            "solve_time_s_max": float(np.max(times)) if times else None, "control_period_s": PERIOD_S}
