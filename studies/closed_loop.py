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

from dataclasses import astuple, dataclass
from functools import lru_cache

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.elastic import snatch_tension
from models.ishkov2009 import TABLE1
from models.scenario import Scenario
from ocp.problems import closed_loop_compiled as cc
from ocp.problems import closed_loop_nominal as cln
from ocp.problems.controllers import CONTROLLERS, TRACKING_DESIGNS, Actuator, Sensors
from ocp.problems.laws import TensionLaw, law_from_dict
from ocp.problems.mission import Orbit
from ocp.problems.monte_carlo import LOCK_RULES, RELAY, Dispersions, MonteCarlo, sample, std_interval
from ocp.problems.relay import design_length, options_for, solve_relay
from studies import closed_loop_figures as figs
from studies.runner.registry import StudyContext, StudyOutput, case_command, converged, records_table, study


@dataclass(frozen=True)
class Settings:
    """The study's settings.  ``monte_carlo``: corridor, samples per case at default resolution, seed
    (the dispersion study's); ``fine_samples``, ``quick_samples``; ``nmpc_samples`` (default: the 400 km
    nominal case only, a Python march of about 3 s a sample) and ``nmpc_fine_samples`` (every nominal
    case); ``period_s`` the control period; ``breaking_strength_Pa`` 3.0 GPa (Dyneema SK75 fibre, about
    3.5 GPa, less a braid's derating: a documented choice) and ``fibre_modulus_Pa`` 100 GPa (the
    scenario's E S is this modulus on the fibre's cross-section), so the breaking load is
    ``strength * E S / modulus``; ``bootstrap`` resamples of each sigma's 95 % interval;
    ``min_samples``: no statistic is stated on fewer."""

    monte_carlo: MonteCarlo = MonteCarlo(samples=200)
    fine_samples: int = 2000
    quick_samples: int = 30
    nmpc_samples: int = 30
    nmpc_fine_samples: int = 200
    period_s: float = 10.0
    breaking_strength_Pa: float = 3.0e9
    fibre_modulus_Pa: float = 1.0e11
    bootstrap: int = 1000
    min_samples: int = 30

    def breaking_load_N(self, scenario: Scenario) -> float:
        return self.breaking_strength_Pa * scenario.tether_axial_stiffness_N / self.fibre_modulus_Pa


SETTINGS = Settings()
CORRIDOR_DEG = SETTINGS.monte_carlo.corridor_deg
SEED = SETTINGS.monte_carlo.seed
PERIOD_S = SETTINGS.period_s
CHUNK = 100
STEPS = 216
"""Control steps per phase for every case (a multiple of 4; h <= the period for phases up to 2160 s,
Table 1's longest is 2140 s): one grid, so each symbolic chain is built once per process."""
LOCK_RATE_OK_M_S = 0.1
"""The issue's target: the payout rate at the lock at most this, m/s."""
HISTORY_SAMPLES = 3
GROUPS = {  # group: (lengths, error multiple, lock rule, controllers)
    "nominal": ("table", 1.0, "rest", CONTROLLERS),
    "design": ("design", 1.0, "rest", ("open_loop", "tracking")),
    "stress": ("table", 3.0, "rest", ("open_loop", "tracking", "tracking_entry", "nmpc")),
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
    law = law_from_dict(case["law"]) if case.get("law") else RELAY
    nom = _nominal(tuple(sorted(scenario.items())), case["altitude_km"], case["length"], case["tether"],
                   tuple(case["orbit"]) if case.get("orbit") else None, law)
    n, rows = case["samples"], slice(case["first"], case["first"] + case["count"])
    d = sample(n, case["seed"], case["case_index"], Dispersions(*case["sigmas"]))[rows]
    s = cln.sensor_noise(n, case["seed"], case["case_index"], Sensors(), nom)[rows]
    s = s * case["sensor_scale"]
    runs = cc.run(nom, case["controller"], Actuator(), d, s, PERIOD_S, case.get("lock_rate_max_m_s", 0.0),
                  case.get("lock_rule", "rest"))
    solves = [q for r in runs for q in r.get("solves", [])]
    failed = sum(not q["success"] for q in solves)
    lock_length = [float(r["r"][-1]) for r in runs]
    snatch = snatch_tension([r["lock_rate"] for r in runs], lock_length, nom.problem.scenario)
    unflown = int(np.sum(~np.isfinite(lock_length)))  # not flown: a non-finite state, not a missed entry
    record = {
        "status": "not_converged" if failed or unflown else "converged",
        "reason": f"{failed} of {len(solves)} NMPC solves failed (the last plan was flown)" if failed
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
        "solve_time_s": [q["wall_time_s"] for q in solves], "solves": len(solves), "failed_solves": failed,
    }
    if case["controller"] != "open_loop":  # the open loop runs no estimator
        active = [np.asarray(r["active"]) > 0 for r in runs]
        for name in ("theta", "V_theta"):
            err = [np.asarray(r[f"{name}_error"])[a] for r, a in zip(runs, active)]
            sig = [np.asarray(r[f"{name}_sigma"])[a] for r, a in zip(runs, active)]
            record[f"{name}_error_at_lock"] = [float(e[-1]) if e.size else np.nan for e in err]
            record[f"{name}_within_3sigma"] = [int(np.sum(np.abs(e) <= 3 * s)) for e, s in zip(err, sig)]
            record["estimated_steps"] = [int(a.sum()) for a in active]
    if case["first"] == 0:  # the first samples' histories to the lock: the figures, and timeseries/ files
        record["timeseries"] = {f"sample_{j}": cc.history(r, case["controller"] != "open_loop")
                                for j, r in enumerate(runs[:HISTORY_SAMPLES])}
    return record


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
            for name in names:
                count = n
                if name == "nmpc":  # numeric, step by step: few samples, the 400 km nominal case by default
                    if not (fine or (group == "nominal" and alt == 400.0)):
                        continue
                    count = 2 if quick else st.nmpc_fine_samples if fine else st.nmpc_samples
                chunk = 10 if name == "nmpc" else CHUNK
                cases += [{"group": group, "altitude_km": alt, "controller": name, "lock_rule": rule,
                           "length": float(row.length_m) if length == "table" else "design",
                           "samples": n, "first": first, "count": min(chunk, count - first),
                           "seed": st.monte_carlo.seed, "case_index": i, "sigmas": list(astuple(disp)),
                           "sensor_scale": scale, "tether": tether} for first in range(0, count, chunk)]
    return cases


def _statistics(chunks: list[dict]) -> dict:
    cat = {k: np.concatenate([np.asarray(c.get(k, []), dtype=float) for c in chunks])
           for k in ("entry_angle_deg", "max_set_point", "violations", "saturated", "solve_time_s",
                     "lock_rate", "min_rate", "snatch_tension", "lock_peak_tension", "lock_length_m",
                     "theta_error_at_lock", "V_theta_error_at_lock", "theta_within_3sigma",
                     "V_theta_within_3sigma", "estimated_steps")}
    g = cat["entry_angle_deg"]
    ok = np.isfinite(g)
    n, nan = g.size, float("nan")
    enough = ok.sum() >= SETTINGS.min_samples
    low, high = std_interval(g[ok], SEED, SETTINGS.bootstrap) if enough else (nan, nan)
    tmax, breaking = chunks[0]["tmax_N"], chunks[0]["breaking_load_N"]
    steps = cat["estimated_steps"].sum()
    return {"samples": n, "no_entry": int((~ok).sum()),
            "entry_angle_mean_deg": float(np.mean(g[ok])) if enough else nan,
            "entry_angle_std_deg": float(np.std(g[ok])) if enough else nan,
            "entry_angle_std_ci_low_deg": low, "entry_angle_std_ci_high_deg": high,
            "corridor_fraction": float(np.mean(ok & (g >= CORRIDOR_DEG[0]) & (g <= CORRIDOR_DEG[1]))),
            "max_set_point_N": float(cat["max_set_point"].max()),
            "bound_violations": int(cat["violations"].sum()),
            "saturated_steps_mean": float(cat["saturated"].mean()),
            "lock_rate_max_m_s": float(np.abs(cat["lock_rate"]).max()),
            "lock_rate_ok_fraction": float(np.mean(cat["lock_rate"] <= LOCK_RATE_OK_M_S)),
            "reserve_max_m": float(cat["lock_length_m"].max() - chunks[0]["length_m"]),
            "snatch_tension_max_N": float(cat["snatch_tension"].max()),
            "lock_peak_tension_max_N": float(cat["lock_peak_tension"].max()),
            "lock_peak_below_tmax_fraction": float(np.mean(cat["lock_peak_tension"] < tmax)),
            "lock_peak_below_breaking_fraction": float(np.mean(cat["lock_peak_tension"] < breaking)),
            "breaking_load_N": breaking,
            "least_payout_rate_m_s": float(cat["min_rate"].min()),
            "theta_error_at_lock_rms_deg":
                float(np.degrees(np.sqrt(np.mean(cat["theta_error_at_lock"] ** 2)))) if steps else nan,
            "theta_within_3sigma_fraction": float(cat["theta_within_3sigma"].sum() / steps) if steps else nan,
            "V_theta_within_3sigma_fraction":
                float(cat["V_theta_within_3sigma"].sum() / steps) if steps else nan,
            "solves": int(cat["solve_time_s"].size),
            "failed_solves": int(sum(c.get("failed_solves", 0) for c in chunks)),
            "solve_time_s_median": float(np.median(cat["solve_time_s"])) if cat["solve_time_s"].size else nan,
            "solve_time_s_max": float(np.max(cat["solve_time_s"])) if cat["solve_time_s"].size else nan}


@study("closed_loop", "Closed-loop deployment control under dispersions: tracking and NMPC vs open loop",
       "Ishkov & Sheynikov 2009, Table 1 cases (the closed loop the paper names as the next step)",
       tethers=("rigid", "elastic"))
def closed_loop(ctx: StudyContext) -> StudyOutput:
    cases = _cases(ctx.quick, ctx.fine, ctx.tether)
    results = ctx.map(_closed_loop_case, cases, desc="closed_loop")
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
                     "nominal_entry_angle_deg": chunks[0]["nominal_entry_angle_deg"], **_statistics(chunks),
                     "status": status, "reason": next((c["reason"] for c in chunks if not converged(c)),
                                                      "converged")})
    table = records_table(rows, [  # a failed row reads NaN in every statistic the summary reads
        "length_m", "samples", "entry_angle_std_deg", "entry_angle_std_ci_low_deg",
        "entry_angle_std_ci_high_deg", "corridor_fraction", "bound_violations", "lock_rate_max_m_s",
        "lock_rate_ok_fraction", "lock_peak_below_tmax_fraction", "lock_peak_below_breaking_fraction"])
    manifest = [{k: v for k, v in {**c, **r}.items() if not isinstance(v, list) or k in ("control_step_s",)}
                for c, r in zip(cases, results)]
    ok = table[table.status != "failed"]
    targets = _targets(ok)
    key_numbers = [(f"entry-angle 1-sigma at 400 km, {r.controller.replace('_', ' ')} (n = {r.samples})",
                    f"{r.entry_angle_std_deg:.4f} deg [{r.entry_angle_std_ci_low_deg:.4f}, "
                    f"{r.entry_angle_std_ci_high_deg:.4f}]", "not studied")
                   for r in ok[(ok.group == "nominal") & (ok.altitude_km == 400.0)].itertuples()
                   if np.isfinite(r.entry_angle_std_deg)]
    groups = list(dict.fromkeys(table.group))
    figures = {"closed_loop_histogram": figs.histogram(records, groups, CORRIDOR_DEG, ctx.tether),
               "closed_loop_histories": figs.histories(records, ctx.tether, HISTORY_SAMPLES),
               "closed_loop_lock_tension": figs.lock_tension(records, ctx.tether),
               "closed_loop_estimation": figs.estimation(records, ctx.tether)}
    return StudyOutput(tables={"closed_loop": table}, verdict=targets.removeprefix("Targets: ").rstrip("."),
                       key_numbers=key_numbers, figures=figures, cases=manifest,
                       summary=_summary(table, ctx.tether) + "\n" + targets)


def _summary(table: pd.DataFrame, tether: str) -> str:
    plant = ("True system: the rigid tether." if tether == "rigid" else
             f"True system: the {tether} tether (nominal: its own relay solution); the feedback controllers' "
             "internal model: the rigid tether.")
    lines = [plant + f" Seed {SEED} (the dispersion study's); control period {PERIOD_S:g} s; lock at rest "
             f"(the paper's rule) except in the clock group; no statistic on fewer than "
             f"{SETTINGS.min_samples} samples; sigma with its bootstrap 95 % interval. Failed rows: "
             f"{int((table.status == 'failed').sum())}, not converged: "
             f"{int((table.status == 'not_converged').sum())}. Tracking terminal weights (entry per rad^2, "
             "states, V_r, V_theta; scaled units of controllers.lqr_gains): tracking "
             f"{TRACKING_DESIGNS['terminal']}, tracking_entry {TRACKING_DESIGNS['entry']}."]
    ok = table[table.status != "failed"]
    for (group, name), part in ok.groupby(["group", "controller"], sort=False):
        sig = ", ".join(f"{a:.0f} km n={n} " + (f"{s:.4f} [{lo:.4f}, {hi:.4f}] deg" if np.isfinite(s) else
                                              f"no statistic (n < {SETTINGS.min_samples})")
                        for a, n, s, lo, hi in zip(part.altitude_km, part.samples, part.entry_angle_std_deg,
                                                   part.entry_angle_std_ci_low_deg,
                                                   part.entry_angle_std_ci_high_deg))
        enough = part[part.samples >= SETTINGS.min_samples]
        tail = "" if enough.empty else (
            f"; corridor at least {enough.corridor_fraction.min():.3f}; payout rate at the lock up to "
            f"{enough.lock_rate_max_m_s.max():.3f} m/s; lock peak tension up to "
            f"{enough.lock_peak_tension_max_N.max():.2f} N (below Tmax in at least "
            f"{enough.lock_peak_below_tmax_fraction.min():.3f} of the samples, below the breaking load "
            f"{enough.breaking_load_N.iloc[0]:.0f} N in "
            f"{enough.lock_peak_below_breaking_fraction.min():.3f}); "
            f"set-point bound violations {int(enough.bound_violations.sum())}")
        lines.append(f"{group}, {name}: sigma {sig}{tail}.")
    return "\n".join(lines)


def _targets(ok: pd.DataFrame) -> str:
    """The issue's targets, each met / NOT met / not measured (fewer than min_samples, or not run); the
    feedback targets on the 1-sigma errors at rest (nominal and design groups; the stress rows are in the
    summary)."""
    enough = ok[ok.samples >= SETTINGS.min_samples]
    feedback = enough[enough.controller.isin(("tracking", "tracking_entry", "nmpc"))
                      & enough.group.isin(("nominal", "design"))]

    def verdict(flag):
        return "not measured" if flag is None else "met" if flag else "NOT met"

    def ratio_ok(group):
        part = ok[(ok.group == group) & (ok.samples >= 200)].set_index(["controller", "altitude_km"])
        part = part[part.index.get_level_values(1).isin(
            ok[(ok.group == group) & (ok.controller == "nmpc") & (ok.samples >= 200)].altitude_km)]
        if "nmpc" not in part.index.get_level_values(0):
            return None
        r = (part.loc["nmpc"].entry_angle_std_deg / part.loc["open_loop"].entry_angle_std_deg).dropna()
        return None if r.empty else bool((r <= 1 / 3).all())

    return "Targets: " + "; ".join([
        f"feedback corridor 1.000 in every Table 1 case (1-sigma errors): "
        f"{verdict(None if feedback.empty else bool(feedback.corridor_fraction.eq(1.0).all()))}",
        f"payout rate at the lock <= {LOCK_RATE_OK_M_S} m/s in 99 % of samples (feedback, 1-sigma): "
        f"{verdict(None if feedback.empty else bool(feedback.lock_rate_ok_fraction.ge(0.99).all()))}",
        "lock peak tension below Tmax in 99 % (feedback, 1-sigma): "
        f"{verdict(None if feedback.empty else bool(feedback.lock_peak_below_tmax_fraction.ge(0.99).all()))}",
        f"NMPC sigma <= open loop / 3 on >= 200 samples (nominal, stress): {verdict(ratio_ok('nominal'))}, "
        f"{verdict(ratio_ok('stress'))}",
        "set-point bound violations 0 (the set point only, not the lock's load): "
        f"{verdict(bool(enough.bound_violations.fillna(0).eq(0).all()))}"]) + "."


def _case_arguments(parser) -> None:
    parser.add_argument("--altitude-km", type=float, help="circular orbit altitude, km (default 400)")
    parser.add_argument("--length-m", type=float, help="tether length L, m (default: the design length)")
    parser.add_argument("--controller", choices=CONTROLLERS, default="nmpc", help="controller (default nmpc)")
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
    if args.lock_rate_max and args.controller != "nmpc":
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
                **{k: rec[k] for k in ("nominal_entry_angle_deg", "length_m")}, **_statistics([rec])}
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
