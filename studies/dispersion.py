"""Entry-angle dispersion: the nominal relay program flown open loop by a perturbed system.

For each Table 1 case (Ishkov & Sheynikov 2009) the relay BVP gives the nominal
program, at the paper's length and at the design length (the L that gives the
-1.5 deg target, :func:`ocp.problems.relay.design_length`; the same samples for
both), and :mod:`ocp.problems.monte_carlo` flies it open loop on a system whose
tensions, capsule mass, initial state, switch length and cut time are perturbed
(the realisation is described there: the reel comes to rest under T2 and is locked when it
stops, the paper's end condition).  This study samples the perturbations with a seeded
generator, evaluates the chain over all samples at once, and reports the entry-angle
statistics, the corridor fraction, the reel reserve the late stops need and the
one-at-a-time error budget, with percentile-bootstrap 95 % intervals (:data:`BOOTSTRAP` resamples) on
the mean, the 1-sigma and the corridor fraction.  Its settings (corridor, samples, seed) are
:class:`ocp.problems.monte_carlo.MonteCarlo`'s, the 1-sigma values :class:`Dispersions`'.

``run dispersion --plant massive``: the same programs and the same seeded sample rows (the first
:data:`MASSIVE_SAMPLES` of each case's), flown on the massive tether plant
(:mod:`ocp.problems.massive_dispersion`, every drag and J2 on, 20 beads), at the paper's lengths only.
A massive flight costs about 0.2 s of processor time (a paper-plant sample microseconds), and each case
also flies its 47 one-at-a-time rows, so the sample count is what fits a study run, not the paper
plant's; a flight the massive plant could not fly (not a perigee above the interface) fails its case.
"""

from __future__ import annotations

import time
from dataclasses import astuple, fields

import numpy as np
import pandas as pd

from models.deorbit import DeorbitProblem
from models.ishkov2009 import CALIBRATION_ROW, TABLE1
from models.massive import PlantOptions
from models.scenario import Scenario
from ocp.problems import mission as missions
from ocp.problems.monte_carlo import (
    N_PERTURBATION,
    NOISE_SEGMENTS,
    SOURCES,
    Dispersions,
    MonteCarlo,
    evaluate,
    nominal_vector,
    run_chain,
    sample,
)
from ocp.problems.relay import RELAY, RelayOptions, design_length, solve_relay
from studies.dispersion_statistics import (
    CORRIDOR_DEG,
    HIST_EDGES_DEG,
    SEED,
    SETTINGS,
    STAT_KEYS,
    case_statistics,
    histogram_figure,
    mission_statistics,
)
from studies.runner.registry import StudyContext, StudyOutput, case_command, converged, study, time_histories

LENGTH_SETS = ("paper", "design")
"""Nominal lengths: Table 1's, and the design lengths for the -1.5 deg target (same samples)."""
CHUNK_SAMPLES = 500
"""Samples per engine case: a Table 1 case is split so that the cases balance over workers."""
MASSIVE_SAMPLES = 200
"""Samples per case on the massive plant (module doc; ``--quick``: 30 at 400 km, 8 beads): the five
cases' 5 x 247 flights take about the processor time their 5 x 87 did at 40 samples before the
faster massive step (0.2 against 0.66 s a flight, benchmarks/bench_massive.py)."""
PERIGEE_UP = "perigee is above the interface"
"""The massive flight's reason (:mod:`ocp.problems.massive_flight`) for a sample that does not enter."""


def check_plant(plant: str, law_name: str) -> None:
    """The massive plant flies the relay law only (:mod:`ocp.problems.massive_dispersion`)."""
    if plant == "massive" and law_name != "relay":
        raise ValueError(f"--plant massive flies the relay law only (the mission's law is {law_name!r})")


def chunk_cases(case: dict, chunk: int = CHUNK_SAMPLES) -> list[dict]:
    """The engine cases of one Monte Carlo case: sample rows ``first .. first + count``."""
    return [{**case, "first": first, "count": min(chunk, case["samples"] - first)}
            for first in range(0, case["samples"], chunk)]


def _dispersion_case(scenario: dict, case: dict) -> dict:
    """Monte Carlo chunk of one Table 1 case: entry angle and speed of its sample rows.

    The rows are ``first .. first + count`` (default: all) of the case's full seeded
    sample matrix, so a case's samples do not depend on how it is chunked.  The chunk
    with ``first = 0`` also carries the one-at-a-time effects.
    """
    scen = Scenario(**scenario)
    disp = Dispersions(*case["sigmas"])
    options = RelayOptions()
    if "mission" in case:  # a user's mission: its orbit, law and length (None: design mode)
        mission = missions.from_dict(case["mission"])
        problem, length, law = mission.problem(), mission.length_m, mission.law
    else:
        problem, law = DeorbitProblem.circular(scen, case["altitude_km"]), RELAY
        length = None if case.get("lengths") == "design" else case["length_m"]
    if length is None:
        sol = design_length(problem, law=law, options=options)
    else:
        sol = solve_relay(problem, length, law=law, options=options)
    if not sol.converged:
        raise RuntimeError(f"nominal relay solution not converged: {sol.reason}")
    c = nominal_vector(problem, sol, options.steps_per_phase)
    steps = options.steps_per_phase
    first = case.get("first", 0)
    rows = slice(first, first + case.get("count", case["samples"]))
    d = sample(case["samples"], case["seed"], case["case_index"], disp)[rows]
    start = time.perf_counter()
    massive = case.get("plant", "paper") == "massive"
    if massive:  # the relay program on the massive tether plant (its own release rule)
        from ocp.problems import massive_dispersion as mdp

        incl = missions.from_dict(case["mission"]).orbit.inclination_deg if "mission" in case else 63.0
        sig = disp.sigma_vector()
        oat = np.vstack([np.zeros(N_PERTURBATION), np.diag(sig), -np.diag(sig)]) if first == 0 else d[:0]
        beads = {"n_beads": case["n_beads"]} if "n_beads" in case else {}
        out = mdp.run(problem, sol, np.vstack([d, oat]), PlantOptions(**mdp.PLANT, inclination_deg=incl,
                                                                       **beads))
        flights_failed = [r for st, r in zip(out["status"], out["reason"]) if st != "converged"
                          and PERIGEE_UP not in r]
        g_all = out["entry_angle_deg"]
        out = {k: v[:len(d)] if isinstance(v, (np.ndarray, list)) else v for k, v in out.items()}
    else:
        out = run_chain(problem.model, d, c, steps, law=sol.law)
    gamma, speed = out["entry_angle_deg"], out["entry_speed_m_s"]
    wall = time.perf_counter() - start
    record = {
        "status": "converged", "reason": "converged", "altitude_km": case.get("altitude_km"),
        "length_m": sol.length_m, "first": first, "count": len(gamma),
        "nominal_entry_angle_deg": sol.entry.flight_path_angle_deg,
        "nominal_entry_speed_km_s": sol.entry.speed / 1e3,
        "entry_angle_deg": gamma.tolist(), "entry_speed_m_s": speed.tolist(),
        "lock_rate_m_s": out["lock_rate"].tolist(), "lock_length_m": out["lock_length"].tolist(),
        "samples_per_s": len(gamma) / wall, "mc_wall_time_s": wall,
        "solver_status": sol.solve.status, "iterations": sol.solve.iterations,
        "residual_norm": sol.solve.residual_norm, "plant": case.get("plant", "paper"),
    }
    unflown = len(flights_failed) if massive else int(np.sum(~np.isfinite(out["lock_length"])))
    if massive and unflown:
        record.update(status="not_converged", reason=f"{unflown} of {len(out['status'])} massive flights "
                      f"(samples and one-at-a-time rows) failed: {flights_failed[0]}")
    elif unflown:  # a sample the chain could not fly is not a sample whose perigee stays up
        record.update(status="not_converged", reason=f"{unflown} of {len(gamma)} samples not flown (a "
                      "non-finite state: a start at a non-positive length, or a reel stalled before a "
                      "switch)")
    if massive:
        record["flight_status"] = out["status"]
        if first == 0:
            plus, minus = g_all[len(d) + 1:len(d) + 1 + N_PERTURBATION], g_all[len(d) + 1 + N_PERTURBATION:]
            dev2 = 0.5 * ((plus - g_all[len(d)]) ** 2 + (minus - g_all[len(d)]) ** 2)
            record["chain_nominal_entry_angle_deg"] = float(g_all[len(d)])
            record["effects_deg"] = {name: float(np.sqrt(np.sum(dev2[ix]))) for name, ix in SOURCES.items()
                                     if name not in mdp.NOT_FLOWN}
    elif first == 0:
        # one-at-a-time: +-1 sigma of each entry alone; its effect is the RMS of the two deviations
        # from the nominal (the half difference would hide even effects: the cut sits at an extreme
        # of the swing, so the cut-time effect is quadratic); a source's effect is the RSS over its
        # entries
        sig = disp.sigma_vector()
        oat = np.vstack([np.zeros(N_PERTURBATION), np.diag(sig), -np.diag(sig)])
        g_oat, _ = evaluate(problem.model, oat, c, steps, law=sol.law)
        plus, minus = g_oat[1:1 + N_PERTURBATION], g_oat[1 + N_PERTURBATION:]
        dev2 = 0.5 * ((plus - g_oat[0]) ** 2 + (minus - g_oat[0]) ** 2)
        record["chain_nominal_entry_angle_deg"] = float(g_oat[0])
        record["effects_deg"] = {name: float(np.sqrt(np.sum(dev2[ix]))) for name, ix in SOURCES.items()}
    if first == 0:  # the nominal's time history: the law flown on the paper's model
        record["timeseries"] = time_histories(nominal=sol)
    return record


def study_cases(plant: str, quick: bool) -> list[dict]:
    """The study's Monte Carlo cases: every Table 1 case at each of :data:`LENGTH_SETS` on the paper's
    plant; on the massive plant the paper's lengths only, :data:`MASSIVE_SAMPLES` samples (the first
    rows of the same seeded sample matrices: ``sample`` draws row by row), or 30 at 400 km with 8 beads
    for ``--quick``."""
    disp = Dispersions()
    massive = plant == "massive"
    n = (30 if quick else MASSIVE_SAMPLES) if massive else (200 if quick else SETTINGS.samples)
    rows = [*enumerate(TABLE1.itertuples())]
    if massive and quick:
        rows = [rows[CALIBRATION_ROW]]
    extra = {"plant": "massive", **({"n_beads": 8} if quick else {})} if massive else {}
    return [{"altitude_km": float(r.altitude_km), "length_m": float(r.length_m), "samples": n, "seed": SEED,
             "case_index": i, "sigmas": list(astuple(disp)), "lengths": lengths, **extra}
            for lengths in (("paper",) if massive else LENGTH_SETS) for i, r in rows]


@study("dispersion", "Entry-angle dispersion: nominal relay program open loop on a perturbed system",
       "Ishkov & Sheynikov 2009, Table 1 cases (a question the paper leaves open)",
       plants=("paper", "massive"),
       lowest_orbit_km=float(TABLE1.altitude_km.min()))
def dispersion(ctx: StudyContext) -> StudyOutput:
    if ctx.mission is not None and not ctx.mission.paper_grid:
        return _mission_dispersion(ctx)
    disp = Dispersions()
    cases = study_cases(ctx.plant, ctx.quick)
    n, length_sets = cases[0]["samples"], tuple(dict.fromkeys(c["lengths"] for c in cases))
    chunked = [chunk_cases(c) for c in cases]
    records = ctx.map(_dispersion_case, [ch for group in chunked for ch in group], desc="dispersion")
    rows, sens, stats, manifest_cases, at = [], [], [], [], 0
    for case, group in zip(cases, chunked):
        row = TABLE1.iloc[case["case_index"]]
        chunks, at = records[at:at + len(group)], at + len(group)
        manifest_cases += [{**{k: v for k, v in r.items() if k not in ("entry_angle_deg", "entry_speed_m_s")},
                            "altitude_km": case["altitude_km"], "first": ch["first"]}
                           for ch, r in zip(group, chunks)]
        base = {"plant": ctx.plant, "lengths": case["lengths"], "altitude_km": case["altitude_km"],
                "length_m": chunks[0].get("length_m", case["length_m"])}
        bad = [r for r in chunks if not converged(r)]
        if bad:
            rows.append({**base, "status": bad[0].get("status", "failed"), "reason": bad[0].get("reason",
                                                                                                "failed")})
            stats.append({"nominal_entry_angle_deg": float(row.entry_angle_deg)})  # Table 1, for the marker
            continue
        st = case_statistics(chunks)
        stats.append(st)
        rows.append({**base, **{k: st[k] for k in STAT_KEYS}, "status": "converged", "reason": "converged"})
        sens.append({**base, **{f"{k}_effect_deg": v for k, v in st["effects_deg"].items()}})
    stats_table = pd.DataFrame(rows)
    sensitivity = pd.DataFrame(sens)
    figures = {f"dispersion_histogram{'' if ls == 'paper' else '_' + ls}": histogram_figure(
        [{**c, **s} for c, s in zip(cases, stats) if c["lengths"] == ls],
        [s for c, s in zip(cases, stats) if c["lengths"] == ls], n, ls) for ls in length_sets}
    failed = int((~converged(stats_table)).sum())
    no_entry = int(stats_table.get("no_entry", pd.Series(dtype=float)).fillna(0).sum())
    outside = int(stats_table.get("outside_histogram", pd.Series(dtype=float)).fillna(0).sum())
    lines = [f"{n} samples per Table 1 case, seed {SEED}, plant {ctx.plant}; 1-sigma: " +
             ", ".join(f"{f.name} {getattr(disp, f.name)}" for f in fields(disp)) + ".",
             f"Cases not converged (nominal relay BVP): {failed} (red crosses in the histogram at their "
             f"Table 1 entry angle). Samples without entry (perigee above the interface): {no_entry} "
             "(outside the corridor; triangles beyond the shallow edge). Samples beyond the histogram's "
             f"{HIST_EDGES_DEG[0]:.1f}..{HIST_EDGES_DEG[-1]:.1f} deg: {outside} (counted in the edge bins)."]
    verdict, key_numbers = f"{failed} of {len(stats_table)} cases failed; no statistics", []
    if len(sensitivity):
        cols = [f"{k}_effect_deg" for k in SOURCES if f"{k}_effect_deg" in sensitivity]  # massive: fewer
        dominant = sensitivity[cols].mean().idxmax()
        ok = stats_table[converged(stats_table)]
        lines += [f"Corridor ({CORRIDOR_DEG[0]} to {CORRIDOR_DEG[1]} deg) fraction per case, "
                  f"{ls} lengths: " + ", ".join(
                      f"{a:.0f} km (L = {L:.0f} m, mean {m:.3f} deg, std {sd:.3f}) {f:.3f}"
                      for a, L, m, sd, f in zip(g.altitude_km, g.length_m, g.entry_angle_mean_deg,
                                                g.entry_angle_std_deg, g.corridor_fraction)) + "."
                  for ls, g in ok.groupby("lengths", sort=False)]
        worst = ok.groupby("lengths", sort=False).corridor_fraction.min()
        verdict = (f"{len(ok)}/{len(stats_table)} cases; smallest corridor fraction "
                   + ", ".join(f"{f:.3f} ({ls} lengths)" for ls, f in worst.items())
                   + f"; entry-angle 1-sigma at most {ok.entry_angle_std_deg.max():.3f} deg; dominant source "
                   f"{dominant.removesuffix('_effect_deg')}")
        key_numbers = [(f"smallest corridor fraction, {ls} lengths", f"{f:.3f}", "not studied")
                       for ls, f in worst.items()]
        key_numbers.append(("largest entry-angle 1-sigma", f"{ok.entry_angle_std_deg.max():.3f} deg",
                            "not studied"))
        lines += [f"Dominant error source (mean 1-sigma effect over the cases): {dominant} "
                  f"({sensitivity[dominant].mean():.3f} deg).",
                  _massive_realisation(records, cases[0].get("n_beads", PlantOptions().n_beads))
                  if ctx.plant == "massive" else
                  "Realisation: switch when the drifting length counter reads r_n, T2 held until the reel "
                  "comes to rest and locked there (a brake cannot reel in; T1 stage too), cut the nominal "
                  "swing time after the lock + error; tension noise piecewise constant on "
                  f"{NOISE_SEGMENTS} segments per phase. Reel reserve beyond L needed by the latest stop: "
                  f"up to {ok.reserve_max_m.max():.0f} m; payout rate at the lock at most "
                  f"{ok.lock_rate_max_m_s.max():.3f} m/s."]
    return StudyOutput(tables={"dispersion_stats": stats_table, "dispersion_sensitivity": sensitivity},
                       verdict=verdict, key_numbers=key_numbers,
                       figures=figures, cases=manifest_cases, summary="\n".join(lines))


def _massive_realisation(records: list[dict], n_beads: int) -> str:
    """The summary's line on how the massive plant flew the samples (ocp.problems.massive_dispersion)."""
    from ocp.problems.massive_dispersion import NOT_FLOWN
    from ocp.problems.massive_tune import STOP_RATE_M_S

    rate = np.concatenate([np.asarray(r.get("lock_rate_m_s", []), dtype=float) for r in records])
    reel = int(np.sum(rate > STOP_RATE_M_S))
    return (f"Realisation on the massive plant (ocp.problems.massive_dispersion; {n_beads} beads, every drag "
            "and J2): switch when the drifting counter reads r_n, the lock where the payout rate reaches "
            "zero or where the reel runs out (L + 10 %), the cut where the chord passes the vertical; not "
            f"flown: {', '.join(NOT_FLOWN)} (no effect on this plant). Samples whose line ran to the reel's "
            f"end (locked still paying out faster than {STOP_RATE_M_S} m/s: no stop, a snatch): {reel} of "
            f"{rate.size}.")


# --- one user's mission ------------------------------------------------------------------------
def mission_case(mission, samples: int | None = None, seed: int | None = None) -> dict:
    """The engine case of a mission's Monte Carlo (its errors, samples, seed and corridor)."""
    mc = mission.monte_carlo
    return {"mission": mission.to_dict(), "samples": samples or mc.samples,
            "seed": mc.seed if seed is None else seed, "case_index": 0,
            "sigmas": list(astuple(mission.errors)), "corridor_deg": list(mc.corridor_deg)}


def _mission_dispersion(ctx: StudyContext) -> StudyOutput:
    m = ctx.mission
    check_plant(ctx.plant, m.law.name)
    if ctx.plant == "massive":  # the study's massive sample count (module doc), not the mission's
        case = {**mission_case(m, 30 if ctx.quick else MASSIVE_SAMPLES), "plant": "massive"}
    else:
        case = mission_case(m, 200 if ctx.quick else None)
    chunks = ctx.map(_dispersion_case, chunk_cases(case), desc=f"dispersion ({m.name})")
    st = mission_statistics(chunks, case)
    row = {"mission": m.name, "law": m.law.name, "plant": ctx.plant, **{k: v for k, v in st.items()
                                                     if k not in ("effects_deg", "histogram")}}
    table = pd.DataFrame([row])
    if st["status"] != "converged":
        return StudyOutput(tables={"dispersion_stats": table}, cases=chunks,
                           verdict=f"{m.name}: not converged ({st['reason']})", summary=st["reason"])
    sens = pd.DataFrame([{"mission": m.name, **{f"{k}_effect_deg": v for k, v in st["effects_deg"].items()}}])
    lo, hi = case["corridor_deg"]
    summary = (f"Mission {m.name} ({m.law.name} law, L = {st['length_m']:.0f} m, plant {ctx.plant}): "
               f"{st['samples']} samples, "
               f"seed {case['seed']}; entry angle {st['entry_angle_mean_deg']:.3f} +- "
               f"{st['entry_angle_std_deg']:.4f} deg (1-sigma), nominal {st['nominal_entry_angle_deg']:.3f} "
               f"deg; corridor ({lo} to {hi} deg) fraction {st['corridor_fraction']:.3f}; reel reserve up to "
               f"{st['reserve_max_m']:.0f} m.")
    fig = histogram_figure([{"altitude_km": m.problem().orbit_altitudes_km()["semi_major_axis_altitude_km"],
                              "nominal_entry_angle_deg": st["nominal_entry_angle_deg"]}],
                            [{**st, "no_entry": st["no_entry"]}], st["samples"], m.name)
    return StudyOutput(tables={"dispersion_stats": table, "dispersion_sensitivity": sens},
                       figures={"dispersion_histogram": fig}, cases=[{k: v for k, v in c.items()
                                                                       if k not in ("entry_angle_deg",
                                                                                    "entry_speed_m_s")}
                                                                      for c in chunks],
                       summary=summary, verdict=f"{m.name}: corridor fraction {st['corridor_fraction']:.3f}, "
                                                f"1-sigma {st['entry_angle_std_deg']:.4f} deg")


def _dispersion_arguments(parser) -> None:
    parser.add_argument("--plant", choices=("paper", "massive"), default="paper",
                        help="the system that flies the program: the paper's massless tether (default) or "
                             "the massive plant (models.massive; the relay law only)")
    parser.add_argument("--samples", type=int, default=None, help="samples (default: the mission's)")
    parser.add_argument("--seed", type=int, default=None, help="seed (default: the mission's)")


@case_command("dispersion", "one mission's open-loop Monte Carlo: entry-angle statistics as JSON",
              _dispersion_arguments)
def case_dispersion(args, scenario: Scenario) -> dict:
    if args.samples is not None and not 1 <= args.samples <= 10**6:
        raise ValueError(f"--samples must be in [1, 1e6], got {args.samples}")
    check_plant(args.plant, args.mission.law.name)
    case = {**mission_case(args.mission, args.samples, args.seed), "plant": args.plant}
    MonteCarlo(tuple(case["corridor_deg"]), case["samples"], case["seed"])  # the seed's range, named
    chunks = [_dispersion_case(scenario.to_dict(), ch) for ch in chunk_cases(case)]
    st = mission_statistics(chunks, case)
    st.pop("histogram", None)
    return {**st, "mission": args.mission.name, "law": args.mission.law.name, "plant": args.plant,
            "seed": case["seed"],
            "corridor_deg": case["corridor_deg"]}
