"""Free optimal tension control vs the relay law: relay_vs_optimal, mesh_convergence, case optimal.

Reference: Ishkov S.A., Sheynikov I.V. (2009), section 1.2 (the optimal program,
Hamiltonian (5), relay law (6)).  The free optimum is solved by direct multiple
shooting (:mod:`ocp.problems.tether_ocp`) without assuming the relay law, and its structure
is read off and checked against the minimum principle (:mod:`ocp.structure`).
"""

from __future__ import annotations

import dataclasses
import json
from functools import lru_cache

import numpy as np

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from models.tether import THETA, R
from ocp.problems import mission as missions
from ocp.problems.relay import solve_relay
from ocp.problems.tether_ocp import GUESSES, TetherOCPOptions, solve_optimal, tether_problem
from ocp.problems.tether_proof import REFINE_TOL
from ocp.refine import refine
from ocp.shooting import multiple_shooting
from studies.optimal_figures import error_figure, proof_figures, relay_curves
from studies.runner.registry import (
    StudyContext,
    StudyOutput,
    case_command,
    converged,
    records_table,
    study,
    time_histories,
)

ALTITUDE_KM = 400.0
LENGTH_M = 31200.0
TMAX_OVER_T2 = (1.0, 1.01, 1.1, 1.33, 2.5 / 1.5037)
MESH = (50, 100, 200, 400)
REFINE_STEPS = (256, 512, 1024, 4096)
"""RK4 steps of the refined solution's convergence (powers of two, as :func:`ocp.refine.step_counts`
rounds every phase's count to one); the last is the reference (2e-12 deg from 8192)."""
STUDY_GUESSES = ("relay", "naive")
"""Starts compared above T2 (the stop-and-go start is the min-max's: above T2 it ends at a worse local
solution, e.g. theta_K -52.8 deg at 1.01 T2 against -57.5, that the certificate rejects)."""
_CURVES = ("curves", "proof_curves")  # record keys that feed the figures only (not written to case files)


@lru_cache(maxsize=8)
def _relay(scenario_items: tuple, altitude_km: float, length_m: float):
    problem = DeorbitProblem.circular(Scenario(**dict(scenario_items)), altitude_km)
    return problem, solve_relay(problem, length_m)


@lru_cache(maxsize=8)
def _mission_relay(mission_json: str):
    mission = missions.from_dict(json.loads(mission_json))
    if mission.length_m is None:
        raise ValueError("the free optimum needs the mission's tether length (tether.length_m; design mode "
                         "has none)")
    problem = mission.problem()
    return problem, mission.length_m, solve_relay(problem, mission.length_m, law=mission.law)


def _setting(scenario: dict, case: dict):
    """(problem, L, the BVP of the case's law): a mission's (case key ``mission``: its orbit, tether length
    and tension law, which is then the guess "relay" and the baseline), else the paper's orbit at
    ``altitude_km`` with ``length_m`` and the relay law."""
    if "mission" in case:
        return _mission_relay(json.dumps(case["mission"], sort_keys=True))
    problem, rel = _relay(tuple(sorted(scenario.items())), case["altitude_km"], case["length_m"])
    return problem, case["length_m"], rel


def mission_base(mission) -> dict:
    """The case keys that place a study's cases: the paper's 400 km, L = 31200 m with the relay law (no
    mission, or the paper's mission and law), else the mission itself."""
    if mission is None or (mission.paper_grid and mission.law.name == "relay"):
        return {"altitude_km": ALTITUDE_KM, "length_m": LENGTH_M}
    return {"mission": mission.to_dict(), "altitude_km": mission.orbit.altitude_km,
            "length_m": mission.length_m}


def _where(base: dict) -> str:
    if "mission" in base:
        m = base["mission"]
        return f"mission {m['name']} (law {m['law']['name']}, L = {base['length_m']:.0f} m)"
    return f"{base['altitude_km']:.0f} km, L = {base['length_m']:.0f} m"


def optimal_record(scenario: dict, case: dict) -> dict:
    """One free optimum (case keys: altitude_km and length_m, or mission; tmax_N or tmax_over_T2,
    intervals, guess, reel_in_limit) with the relay beside it and the curves for the figures."""
    problem, length_m, rel = _setting(scenario, case)
    tmax = case.get("tmax_N")
    if tmax is None:
        if not rel.converged:
            return {"status": "not_converged",
                    "reason": f"relay BVP failed, so Tmax = k T2 is undefined: {rel.reason}"}
        tmax = case["tmax_over_T2"] * rel.T2_N
    guess = case.get("guess", "relay")
    note = ""
    if guess == "relay" and not rel.converged:
        guess, note = "naive", f"; relay BVP failed ({rel.reason}), naive guess used"
    options = TetherOCPOptions(intervals=case.get("intervals", 200),
                               reel_in_limit=case.get("reel_in_limit", True))
    opt = solve_optimal(problem, length_m, tmax_N=tmax, options=options, guess=guess, relay_solution=rel)
    record = opt.summary()
    record["reason"] += note
    record["tmax_over_T2"] = tmax / rel.T2_N if rel.converged else float("nan")
    record["altitude_km"] = case["altitude_km"]
    record["build_time_s"] = multiple_shooting(tether_problem(problem.model), options.shooting()).build_time_s
    sh, st = opt.shooting, opt.structure
    record["curves"] = {"t": sh.t.tolist(), "T": sh.u[:, 0].tolist(), "r": sh.x[:, R].tolist(),
                        "theta": sh.x[:, THETA].tolist(),
                        "sigma": (st.switching_function / st.sigma_scale).tolist()}
    record["entry_gain_deg"] = record.get("entry_angle_deg_optimal", np.nan) - record.get(
        "entry_angle_deg_relay", np.nan)
    if case.get("histories", True):  # the optimum with its costates (pandas: not for 'case optimal')
        record["timeseries"] = time_histories(optimal=opt, relay=rel)
    ref, cert = opt.refined, opt.certificate
    if ref is not None and ref.success and cert is not None and cert.t.size:
        lam = cert.costates / np.maximum(np.max(np.abs(cert.costates), axis=0), 1e-300)
        record["proof_curves"] = {"t": (opt.initial_hold_s + cert.t).tolist(), "T": ref.controls().tolist(),
            "sigma_local": (cert.sigma * (tmax - problem.scenario.T1_N) / cert.hamiltonian_scale).tolist(),
            "H_local": (cert.hamiltonian / cert.hamiltonian_scale).tolist(), "costates": lam.T.tolist()}
        steps = case.get("refine_steps", ())
        start = ref.x[list(ref.offsets[1:-1])]  # the refined junctions: a few iterations per step count
        runs = [ref if n == ref.steps else refine(sh.data, ref.phases, steps=n, tol=REFINE_TOL,
                                                  junction_states=start) for n in steps]
        record["refine_convergence"] = {"steps": list(steps), "theta_K_deg": [
            float(np.degrees(r.objective)) if r.success else float("nan") for r in runs]}
    return record


_COLUMNS = ["tmax_N", "tmax_over_T2", "guess", "theta_K_deg_relay", "theta_K_deg_optimal", "gain_deg",
            "theta_K_deg_grid", "ocp_status", "certificate", "certificate_margin", "switch_times_s",
            "entry_angle_deg_relay", "entry_angle_deg_optimal", "entry_gain_deg", "entry_speed_km_s_relay",
            "entry_speed_km_s_optimal", "deployment_time_s_relay", "deployment_time_s_optimal",
            "T2_N_relay", "max_tension_N_optimal", "switch_count", "sequence", "initial_hold_s",
            "switch_lengths_m", "sign_agrees", "hamiltonian_spread", "duration_limit_active", "ipopt_status",
            "iterations", "wall_time_s", "constraint_violation", "status"]


def _fmt_list(values, digits=0) -> str:
    return ", ".join(f"{v:.{digits}f}" for v in values)


def _table(records: list[dict], columns):
    rows = [{c: r.get(c) for c in columns} | {"status": r.get("status", "failed")} for r in records]
    return records_table(rows, columns)[list(columns)]


def _plain_verdict(records: list[dict]) -> str:
    """One line per case: theta_K beside the relay, the arc structure, and whether it is
    bang-bang with one switch (decided from the record, not assumed)."""
    lines = []
    for r in records:
        if "theta_K_deg_optimal" not in r:
            lines.append(f"- case failed: {r.get('reason')}")
            continue
        tag = (f"Tmax = {r['tmax_N']:.4f} N ({r['tmax_over_T2']:.3f} T2): theta_K "
               f"{r['theta_K_deg_optimal']:.3f} deg "
               f"vs relay {r['theta_K_deg_relay']:.3f} deg (gain {r['gain_deg']:.3f} deg, "
               f"entry angle {r['entry_gain_deg']:+.4f} deg), "
               f"structure {r['sequence']} ({r['switch_count']} switches), {r['ocp_status']}, "
               f"certificate {r['certificate']}"
               + (f" (margin {r['certificate_margin']:.2e}, refined switches "
                  f"{_fmt_list(r['switch_times_s'], 3)} s)" if r["certificate"] == "certified"
                  else f" ({r['certificate_reason']})"))
        if not converged(r):
            tag += f"; NOT converged: {r['reason']}"
        tag += "; bang-bang with one switch" if r["relay_structure"] else "; not bang-bang with one switch"
        lines.append(f"- {tag}.")
    return "\n".join(lines)


def _reading(records: list[dict], theta_tol_deg: float = 1e-2) -> str:
    """What the cases show about the relay law as the optimum, from the records only.

    ``theta_tol_deg`` is the agreement taken as "the same theta_K as the relay law"
    (the discretisation error of theta_K at N = 100 is about 4e-3 deg).
    """
    done = [r for r in records if "theta_K_deg_optimal" in r]
    if not done:
        return "Reading: no case produced an optimum."
    out = []
    at_t2 = [r for r in done if abs(r["tmax_over_T2"] - 1.0) < 1e-6]
    for r in at_t2:
        same = abs(r["theta_K_deg_optimal"] - r["theta_K_deg_relay"]) <= theta_tol_deg
        out.append(
            f"At Tmax = T2 Ipopt {'converged' if r['ipopt_status'] == 'Solve_Succeeded' else 'failed'} "
            f"({r['ipopt_status']}, constraint violation {r['constraint_violation']:.1e}; OCP status "
            f"{r['ocp_status']}: {r['reason']}); the grid point it "
            f"returns is {'' if r['relay_structure'] else 'not '}bang-bang with one switch, its switching "
            f"function {'has' if r['sign_agrees'] else 'does not have'} the sign the minimum principle asks, "
            f"and theta_K is {'' if same else 'not '}the relay law's to {theta_tol_deg:g} deg "
            f"(difference {r['theta_K_deg_optimal'] - r['theta_K_deg_relay']:+.2e} deg).")
    above = [r for r in done if r["tmax_over_T2"] > 1.0 + 1e-6 and converged(r)]
    if above:
        relay_like = [r for r in above if r["relay_structure"]]
        better = [r for r in above if r["gain_deg"] > theta_tol_deg]
        bounded = [r for r in above if any("V_r" in a["state_bounds"] for a in r.get("arcs", []))]
        out.append(f"Above T2 ({len(above)} converged cases): {len(relay_like)} bang-bang with one switch, "
            f"{len(better)} beat the relay law by more than {theta_tol_deg:g} deg "
            f"(gains {_fmt_list([r['gain_deg'] for r in above], 3)} deg), "
            f"{len(bounded)} with a V_r = 0 boundary arc; sequences: "
            + "; ".join(sorted({r["sequence"] for r in above})) + ".")
        k, n = len(relay_like), len(above)
        out.append("So above T2 the optimum is " + ("not the relay law in any converged case." if k == 0 else
                   "the relay law in every converged case." if k == n else
                   f"the relay law in {k} of {n} converged cases."))
    failed = [r for r in done if r["tmax_over_T2"] > 1.0 + 1e-6 and not converged(r)]
    if failed:
        out.append(f"{len(failed)} case(s) above T2 did not converge (see reason).")
    return "Reading: " + " ".join(out)


@study("relay_vs_optimal", "Relay law (6) vs the free optimal tension program, by Tmax",
       "Ishkov & Sheynikov 2009, sec. 1.2: the maximum principle's claim that the optimum is the relay law",
       lowest_orbit_km=ALTITUDE_KM)
def relay_vs_optimal(ctx: StudyContext) -> StudyOutput:
    import pandas as pd

    from studies.runner.plotting import figure, legend_outside, mark_failed
    factors = (1.0, 1.33) if ctx.quick else TMAX_OVER_T2
    intervals = 50 if ctx.quick else 200
    base = mission_base(ctx.mission)
    cases = [{**base, "tmax_over_T2": k, "intervals": intervals, "guess": g}
             for k in factors for g in STUDY_GUESSES]
    records = ctx.map(optimal_record, cases, desc="relay vs optimal")
    for r, c in zip(records, cases):
        r.setdefault("guess", c["guess"])
    main = [r for r in records if r.get("guess") == "relay"]
    naive = {round(r.get("tmax_over_T2", np.nan), 6): r for r in records if r.get("guess") == "naive"}
    for r in main:
        other = naive.get(round(r.get("tmax_over_T2", np.nan), 6))
        r["naive_minus_relay_guess_deg"] = (other["theta_K_deg_optimal"] - r["theta_K_deg_optimal"]
                                            if other and "theta_K_deg_optimal" in other
                                            and "theta_K_deg_optimal" in r
                                            else float("nan"))
    table = _table(records, _COLUMNS)
    guesses = _table(main, ["tmax_N", "theta_K_deg_optimal", "naive_minus_relay_guess_deg", "status"])
    arcs = records_table([{"tmax_N": r["tmax_N"], "guess": r["guess"], "arc": i, **a,
                          "state_bounds": list(a["state_bounds"]), "status": r["status"]}
                          for r in records if "arcs" in r for i, a in enumerate(r["arcs"])], ())
    rel = relay_curves(_setting(ctx.scenario.to_dict(), base)[2])
    fig, axes = figure(4, 1, width=7.0, height=2.4)
    axes[0].plot(rel["t"], rel["T"], "k--", lw=2, label="relay law")
    axes[1].plot(rel["t"], rel["r"] / 1e3, "k--", lw=2, label="relay law")
    axes[2].plot(rel["t"], np.degrees(rel["theta"]), "k--", lw=2, label="relay law")
    for r in main:
        if "curves" not in r:
            continue
        c = r["curves"]
        style = "-" if converged(r) else ":"
        label = f"optimal, Tmax = {r['tmax_N']:.3f} N" + ("" if converged(r) else " (not converged)")
        axes[0].step(c["t"][:-1], c["T"], style, where="post", label=label)
        axes[1].plot(c["t"], np.asarray(c["r"]) / 1e3, style)
        axes[2].plot(c["t"], np.degrees(c["theta"]), style)
        axes[3].plot(c["t"], c["sigma"], style, label=label)
    axes[3].axhline(0, color="grey", lw=0.8)
    for ax, lab in zip(axes, ("T, N", "r, km", "theta, deg", "sigma / max|sigma|")):
        ax.set_ylabel(lab)
    axes[3].set_xlabel("t, s")
    legend_outside(axes[0])
    axes[3].set_title("switching function -M2 psi_Vr (T = T1 where > 0, Tmax where < 0)", fontsize=8)
    gain_fig, ax = figure(1, 1)
    x = [r.get("tmax_N", np.nan) for r in main]
    y = [r.get("gain_deg", np.nan) for r in main]
    good = [converged(r) for r in main]
    ax.plot([v for v, g in zip(x, good) if g], [v for v, g in zip(y, good) if g], "o-", label="converged")
    mark_failed(ax, x, y, good)
    ax.set_xlabel("Tmax, N")
    ax.set_ylabel("|theta_K| gain over the relay law, deg")
    legend_outside(ax)
    summary = ("Free optimum of the tension program by direct multiple shooting "
               f"(N = {intervals}, h ~ {main[0].get('deployment_time_s_optimal', 0) / intervals:.0f} s) at "
               f"{_where(base)}, from the relay solution and from a naive "
               "constant-tension guess.\n\n" + _plain_verdict(main) + "\n\n"
               + _reading(main) + "\n\n"
               "Switch counts and sequences leave out an initial hold (initial_hold_s): on a circular "
               "orbit the start is an equilibrium under the holding tension and the problem is "
               "time-invariant, so a hold there changes nothing and the optimum is not unique in it. "
               "naive_minus_relay_guess_deg compares the two starts.")
    proven = [r for r in main if "proof_curves" in r]
    figures = {"relay_vs_optimal_curves": fig, "gain_vs_tmax": gain_fig}
    if proven:
        figures.update(proof_figures(proven))
    done = [r for r in main if converged(r) and "gain_deg" in r]
    verdict = (f"{len(done)}/{len(main)} free optima converged; bang-bang with one switch in "
               f"{sum(bool(r['relay_structure']) for r in done)}; gain over the relay law up to "
               f"{max((r['gain_deg'] for r in done), default=np.nan):.3f} deg in theta_K "
               "(the paper: the relay law is the optimum)")
    key_numbers = [(f"theta_K gain, Tmax = {r['tmax_over_T2']:.2f} T2", f"{r['gain_deg']:.3f} deg",
                    "0 (relay)") for r in done]
    optima = pd.DataFrame(next((r["min_max_optima"] for r in main if r.get("min_max_optima")), []))
    if len(optima):  # the min-max multi-start's local optima, side by side (ocp.problems.tether_minmax)
        summary += "\n\nMin-max local optima: " + "; ".join(
            f"{o.peak_N:.5g} N ({o.method}; theta_K {o.theta_K_deg:.3f} deg, entry "
            f"{o.entry_angle_deg:.4f} deg, from {', '.join(o.starts)})" for o in optima.itertuples()) + "."
        optima["starts"] = optima["starts"].map(", ".join)
    tables = {"relay_vs_optimal": table, "guess_agreement": guesses, "arcs": arcs, "min_max_optima": optima}
    return StudyOutput(tables=tables, verdict=verdict, key_numbers=key_numbers, figures=figures,
                       cases=[{k: v for k, v in r.items() if k not in _CURVES} for r in records],
                       summary=summary)


@study("mesh_convergence", "Objective, switch times and solve time of the free optimum vs the grid",
       "Shows the optimum's structure (sec. 1.2) is not an artefact of the grid",
       lowest_orbit_km=ALTITUDE_KM)
def mesh_convergence(ctx: StudyContext) -> StudyOutput:
    from studies.runner.plotting import figure, legend_outside
    meshes = (50, 100) if ctx.quick else MESH
    tmax = ctx.scenario.Tmax_N
    base = mission_base(ctx.mission)
    cases = [{**base, "tmax_N": tmax, "intervals": n,
              "guess": "relay", "refine_steps": REFINE_STEPS if n == max(meshes) else ()}
             for n in meshes][::-1]  # the longest (the finest grid and its refinements) first
    records = ctx.map(optimal_record, cases, desc="mesh convergence")[::-1]
    for r, c in zip(records, cases[::-1]):
        r["intervals"] = c["intervals"]
    table = _table(records, ["intervals", "theta_K_deg_grid", "theta_K_deg_optimal", "certificate",
                             "gain_deg", "switch_count", "sequence", "initial_hold_s", "switch_times_s",
                             "switch_lengths_m", "sign_agrees", "hamiltonian_spread",
                             "ipopt_status", "iterations", "wall_time_s", "build_time_s", "status"])
    fig, axes = figure(2, 1, width=7.0, height=2.6)
    for r in records:
        if "curves" in r:
            c = r["curves"]
            style = "-" if converged(r) else ":"
            label = f"N = {r['intervals']}" + ("" if converged(r) else " (not converged)")
            axes[0].step(c["t"][:-1], c["T"], style, where="post", label=label)
            axes[1].plot(c["t"], c["sigma"], style, label=label)
    axes[0].set_ylabel("T, N")
    axes[1].set_ylabel("sigma / max|sigma|")
    axes[1].set_xlabel("t, s")
    legend_outside(axes[0])
    ok = [r for r in records if converged(r)]
    error_fig, orders = error_figure(ok)
    theta = [r["theta_K_deg_grid"] for r in ok]
    spread = max(theta) - min(theta) if ok else np.nan
    same = len({r["sequence"] for r in ok}) == 1
    summary = (f"Tmax = {tmax} N, N = {', '.join(str(n) for n in meshes)}: theta_K varies by "
               f"{spread:.2e} deg "
               f"across the converged grids; the arc sequence is "
               f"{'the same on every grid' if same else 'not the same on every grid'} "
               f"({'; '.join(sorted({r['sequence'] for r in ok}))}). Switch times are read as "
               "impulse-conserving switches (ocp.structure). Solve times are cold, from the relay guess, "
               "with the NLP already built (build_time_s). " + orders)
    figures = {"mesh_convergence": fig}
    if error_fig is not None:
        figures["theta_K_error"] = error_fig
    verdict = (f"{len(ok)}/{len(records)} grids converged; theta_K varies by {spread:.1e} deg over N = "
               f"{', '.join(str(r['intervals']) for r in ok)}; the arc sequence is "
               f"{'the same' if same else 'not the same'} on every grid")
    key_numbers = [("theta_K spread over the grids", f"{spread:.1e} deg", "-"), ("arc sequences", "; ".join(
        sorted({r["sequence"] for r in ok})) or "-", "lower-upper (the relay law)")]
    return StudyOutput(tables={"mesh_convergence": table}, figures=figures, verdict=verdict,
                       key_numbers=key_numbers,
                       cases=[{k: v for k, v in r.items() if k not in _CURVES} for r in records],
                       summary=summary)


def _optimal_arguments(parser) -> None:
    parser.add_argument("--altitude-km", type=float, default=None,
                        help=f"circular orbit altitude, km (default: the mission's; paper {ALTITUDE_KM:g})")
    parser.add_argument("--length-m", type=float, default=None,
                        help=f"tether length L, m (default: the mission's; the paper's {LENGTH_M:g})")
    parser.add_argument("--tmax-N", dest="tmax_N", type=float, default=None,
                        help="upper tension bound, N (default: the scenario's Tmax_N)")
    parser.add_argument("--no-reel-in-limit", action="store_true", help="allow V_r < 0 (reeling in)")
    parser.add_argument("--intervals", type=int, default=200, help="control intervals N (default 200)")
    parser.add_argument("--guess", choices=GUESSES, default="relay",
                        help="initial guess (default relay: the mission's tension law, solved by its BVP)")


@case_command("optimal", "free optimal tension program for one case, beside the mission's tension law",
              _optimal_arguments)
def case_optimal(args, scenario: Scenario) -> dict:
    mission = args.mission
    if mission is not None and (args.altitude_km is not None or args.length_m is not None):
        orbit = mission.orbit if args.altitude_km is None else \
            missions.Orbit(altitude_km=args.altitude_km, inclination_deg=mission.orbit.inclination_deg)
        mission = dataclasses.replace(mission, orbit=orbit, length_m=args.length_m or mission.length_m)
    base = mission_base(mission)
    if "mission" in base:
        mission.problem().check_length(base["length_m"])  # bad input first
    else:
        base = {"altitude_km": args.altitude_km or ALTITUDE_KM, "length_m": args.length_m or LENGTH_M}
        DeorbitProblem.circular(scenario, base["altitude_km"]).check_length(base["length_m"])
    tmax = scenario.Tmax_N if args.tmax_N is None else args.tmax_N
    record = optimal_record(scenario.to_dict(), {
        **base, "tmax_N": tmax, "intervals": args.intervals, "guess": args.guess,
        "reel_in_limit": not args.no_reel_in_limit, "histories": False})
    for key in _CURVES:
        record.pop(key, None)
    return record
