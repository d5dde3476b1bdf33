"""Closed-loop deployment control under the dispersion study's errors: open loop, tracking, NMPC.

For each Table 1 case (Ishkov & Sheynikov 2009) the relay BVP at the case's length,
and at its design length (-1.5 deg, :func:`ocp.problems.relay.design_length`), is the
nominal; :mod:`ocp.problems.closed_loop` flies it with the three controllers of
:mod:`ocp.problems.controllers` on the dispersion study's seeded samples (same seed,
same case index, so the open loop reproduces that study), and with three times the
1-sigma errors at the Table 1 lengths (stress).  The open loop flies through an ideal
brake (as in the dispersion study); the feedback controllers through the rate-limited,
lagged one.  Sensor errors come from a stream of their own.

``run closed_loop --tether elastic`` (and ``case closed-loop --tether elastic``) makes the
true system the elastic tether of :mod:`models.elastic`: the nominal is then the elastic
relay solution (:func:`ocp.problems.relay.solve_relay` with the elastic model, warm-started
from the rigid one), which the open loop flies, while the feedback controllers keep the
rigid tether as their internal model (a model mismatch: they estimate, predict and plan
with five states; the plant has seven).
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
from ocp.problems import closed_loop as cl
from ocp.problems.controllers import CONTROLLERS, Actuator, Sensors
from ocp.problems.dispersion import Dispersions, sample
from ocp.problems.relay import design_length, options_for, solve_relay
from studies.plotting import FAILED_STYLE, figure, legend_outside
from studies.registry import StudyContext, StudyOutput, case_command, converged, study

CORRIDOR_DEG = (-1.8, -1.3)
"""Entry corridor, deg (the dispersion study's)."""
SEED = 20091  # the dispersion study's seed: the same samples
PERIOD_S = 10.0
"""Control period, s (the NMPC's re-solve period; the grid's step is at most this)."""
CHUNK = 500
REEL_IN_M_S = 1e-3
"""A payout rate below -REEL_IN_M_S counts as reeling in (m/s)."""
HISTORY_SAMPLES = 3
HIST_EDGES_DEG = np.linspace(-1.85, -1.05, 161)


def _actuator(controller: str) -> Actuator:
    return Actuator.ideal() if controller == "open_loop" else Actuator()


@lru_cache(maxsize=None)
def _nominal(scenario: tuple, altitude_km: float, length: str | float, tether: str = "rigid"):
    """The nominal run of one case (``length``: metres, or "design") with the ``tether`` plant; the
    elastic relay solve starts from the rigid one.  Cached per process."""
    problem = DeorbitProblem.circular(Scenario(**dict(scenario)), altitude_km)
    sol = design_length(problem) if length == "design" else solve_relay(problem, float(length))
    if tether != "rigid" and sol.converged:
        problem = DeorbitProblem.circular(problem.scenario, altitude_km, tether=tether)
        options = options_for(problem.model)
        sol = (design_length(problem, guess=sol, options=options) if length == "design"
               else solve_relay(problem, float(length), guess=sol, options=options))
    return cl.nominal(problem, sol, PERIOD_S)


def _closed_loop_case(scenario: dict, case: dict) -> dict:
    """Rows ``first .. first + count`` of one case's seeded samples under one controller."""
    nom = _nominal(tuple(sorted(scenario.items())), case["altitude_km"], case["length"], case["tether"])
    n, rows = case["samples"], slice(case["first"], case["first"] + case["count"])
    d = sample(n, case["seed"], case["case_index"], Dispersions(*case["sigmas"]))[rows]
    s = cl.sensor_noise(n, case["seed"], case["case_index"], Sensors(), nom.steps)[rows]
    s = s * case["sensor_scale"]
    runs = cl.run(nom, case["controller"], _actuator(case["controller"]), d, s, PERIOD_S,
                  case.get("lock_rate_max_m_s", 0.0))
    solves = [q for r in runs for q in r.get("solves", [])]
    failed = sum(not q["success"] for q in solves)
    record = {
        "status": "not_converged" if failed else "converged",
        "reason": f"{failed} of {len(solves)} NMPC solves failed (the last plan was flown)" if failed
        else "converged",
        "nominal_entry_angle_deg": nom.solution.entry.flight_path_angle_deg,
        "length_m": nom.solution.length_m, "tmax_N": nom.tmax_N,
        "steps_per_phase": nom.steps, "control_step_s": list(nom.h),
        **{k: [float(r[k]) for r in runs] for k in ("entry_angle_deg", "max_set_point", "violations",
                                                    "saturated", "max_tension", "lock_rate", "min_rate")},
        "snatch_tension": snatch_tension([r["lock_rate"] for r in runs], [r["r"][-1] for r in runs],
                                         nom.problem.scenario).tolist(),
        "solve_time_s": [q["wall_time_s"] for q in solves], "solves": len(solves), "failed_solves": failed,
    }
    if case["first"] == 0:
        record["histories"] = [{"t": r["t"][::2].tolist(), "T": r["T"][::2].tolist(),
                                "r": r["r"][:-1][::2].tolist()} for r in runs[:HISTORY_SAMPLES]]
    return record


def _cases(n_symbolic: int, n_nmpc: int, disp: Dispersions, tether: str) -> list[dict]:
    """Engine cases: every (group, Table 1 row, controller) split into sample chunks (NMPC: one each)."""
    stress = Dispersions(*(3 * v for v in astuple(disp)))
    groups = (("nominal", "table", disp, 1.0), ("design", "design", disp, 1.0),
              ("stress", "table", stress, 3.0))
    cases = []
    for group, length, sig, sensor_scale in groups:
        for i, row in enumerate(TABLE1.itertuples()):
            for name in CONTROLLERS:
                n = n_nmpc if name == "nmpc" else n_symbolic
                chunk = 1 if name == "nmpc" else CHUNK
                cases += [{"group": group, "altitude_km": float(row.altitude_km), "controller": name,
                           "length": float(row.length_m) if length == "table" else "design",
                           "samples": n_symbolic, "first": first, "count": min(chunk, n - first),
                           "seed": SEED, "case_index": i, "sigmas": list(astuple(sig)),
                           "sensor_scale": sensor_scale, "tether": tether} for first in range(0, n, chunk)]
    return cases


def _statistics(chunks: list[dict]) -> dict:
    cat = {k: np.concatenate([np.asarray(c[k], dtype=float) for c in chunks])
           for k in ("entry_angle_deg", "max_set_point", "violations", "saturated", "solve_time_s",
                     "lock_rate", "min_rate", "snatch_tension")}
    g = cat["entry_angle_deg"]
    ok = np.isfinite(g)
    times = cat["solve_time_s"]
    nan = float("nan")
    return {"samples": g.size, "no_entry": int((~ok).sum()),
            "entry_angle_mean_deg": float(np.mean(g[ok])) if ok.any() else nan,
            "entry_angle_std_deg": float(np.std(g[ok])) if ok.sum() > 1 else nan,  # as `dispersion`
            "corridor_fraction": float(np.mean(ok & (g >= CORRIDOR_DEG[0]) & (g <= CORRIDOR_DEG[1]))),
            "max_set_point_N": float(cat["max_set_point"].max()),
            "bound_violations": int(cat["violations"].sum()),
            "saturated_steps_mean": float(cat["saturated"].mean()),
            "lock_rate_max_m_s": float(np.abs(cat["lock_rate"]).max()),
            "snatch_tension_max_N": float(cat["snatch_tension"].max()),
            "snatch_over_tmax_fraction": float(np.mean(cat["snatch_tension"] > chunks[0]["tmax_N"])),
            "least_payout_rate_m_s": float(cat["min_rate"].min()),
            "reel_in_fraction": float(np.mean(cat["min_rate"] < -REEL_IN_M_S)),
            "solves": int(times.size), "failed_solves": int(sum(c.get("failed_solves", 0) for c in chunks)),
            "solve_time_s_median": float(np.median(times)) if times.size else nan,
            "solve_time_s_max": float(np.max(times)) if times.size else nan}


_LABELS = {"open_loop": "open loop (relay program)", "tracking": "tracking (LQR, phase 2)",
           "nmpc": "shrinking-horizon NMPC"}


def _histogram_figure(records: dict, table: pd.DataFrame, tether: str):
    """Entry-angle histograms per Table 1 case and group; NMPC (few samples) as ticks on the floor;
    a controller not run at this resolution is named in the panel."""
    groups = list(dict.fromkeys(table.group))
    labelled: set = set()  # each controller named once, in the first panel that draws it
    fig, axes = figure(len(groups), len(TABLE1), width=15, height=2.6)
    axes = np.asarray(axes).reshape(len(groups), len(TABLE1))
    for gi, group in enumerate(groups):
        for ai, alt in enumerate(TABLE1.altitude_km):
            ax = axes[gi, ai]
            missing, nominal = [], np.nan
            for ci, name in enumerate(CONTROLLERS):
                chunks = records.get((group, float(alt), name), [])
                color = f"C{ci}"
                if not chunks:
                    missing.append(name)
                    continue
                if any(c.get("status") == "failed" for c in chunks):
                    ax.plot([np.mean(CORRIDOR_DEG)], [0], clip_on=False, **FAILED_STYLE)
                    continue
                nominal = chunks[0]["nominal_entry_angle_deg"]
                g = np.concatenate([np.asarray(c["entry_angle_deg"], dtype=float) for c in chunks])
                g = g[np.isfinite(g)]
                if g.size >= 50:
                    counts, _ = np.histogram(np.clip(g, HIST_EDGES_DEG[0], HIST_EDGES_DEG[-1]),
                                             HIST_EDGES_DEG)
                    ax.step(0.5 * (HIST_EDGES_DEG[1:] + HIST_EDGES_DEG[:-1]), counts / g.size, where="mid",
                            color=color, label=None if name in labelled else _LABELS[name])
                else:
                    label = None if name in labelled else f"{_LABELS[name]} (each sample)"
                    ax.plot(g, np.zeros_like(g), "|", color=color, markersize=14, markeredgewidth=2,
                            clip_on=False, label=label)
                labelled.add(name)
            ax.axvline(nominal, color="k", lw=0.8, ls=":")
            for edge in CORRIDOR_DEG:
                ax.axvline(edge, color="k", lw=1, ls="--")
            if missing:
                ax.text(0.98, 0.95, "not run: " + ", ".join(missing), transform=ax.transAxes, ha="right",
                        va="top", fontsize=7)
            ax.set_xlim(HIST_EDGES_DEG[0], HIST_EDGES_DEG[-1])
            ax.set_title(f"{group}, {alt:.0f} km", fontsize=9)
            ax.grid(alpha=0.3)
            if ai == 0:
                ax.set_ylabel("fraction per 0.005 deg")
            if gi == len(groups) - 1:
                ax.set_xlabel("entry angle, deg")
    fig.legend(loc="outside lower center", ncol=3, fontsize=9)
    fig.suptitle(f"Entry angle under dispersions by controller, {tether} tether (dotted: nominal; dashed: "
                 "corridor; angles beyond the axes in the edge bins; red x: case failed)", fontsize=10)
    return fig


def _snatch_figure(records: dict, tether: str, altitude_km: float = 400.0):
    """Snatch tension at the lock per controller (fraction of samples at or below), nominal and stress
    errors at one Table 1 case, against Tmax; a stopped reel (no snatch) counts at 0 N."""
    groups = [g for g in ("nominal", "stress") if any((g, altitude_km, n) in records for n in CONTROLLERS)]
    fig, axes = figure(1, len(groups), width=5 * len(groups), height=3.4)
    axes = np.atleast_1d(axes)
    for ax, group in zip(axes, groups):
        tmax = np.nan
        for ci, name in enumerate(CONTROLLERS):
            chunks = [c for c in records.get((group, altitude_km, name), []) if "snatch_tension" in c]
            if not chunks:
                ax.text(0.98, 0.05 + 0.07 * ci, f"not run: {name}", transform=ax.transAxes, ha="right")
                continue
            tmax = chunks[0]["tmax_N"]
            v = np.sort(np.concatenate([c["snatch_tension"] for c in chunks]))
            ax.step(np.r_[0, v], np.arange(v.size + 1) / v.size, where="post", color=f"C{ci}",
                    label=f"{_LABELS[name]} ({v.size} sample{'s' * (v.size > 1)})")
        ax.axvline(tmax, color="k", lw=1, ls="--", label="Tmax")
        ax.set(xlabel="snatch tension at the lock, N", xlim=(0, None), ylim=(0, 1.05),
               title=f"{group} errors, {altitude_km:.0f} km ({tether})")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of samples at or below")
    entries = {label: handle for ax in axes for handle, label in zip(*ax.get_legend_handles_labels())}
    fig.legend(entries.values(), entries.keys(), loc="outside lower center", ncol=4, fontsize=9)
    return fig


def _history_figure(records: dict, tether: str):
    """Set point and length histories of the first samples, 400 km at the Table 1 length."""
    fig, (ax_t, ax_r) = figure(2, 1, width=8, height=3.2)
    for ci, name in enumerate(CONTROLLERS):
        chunks = records.get(("nominal", 400.0, name), [])
        histories = [h for c in chunks if "histories" in c for h in c["histories"]][:HISTORY_SAMPLES]
        for j, h in enumerate(histories):
            label = _LABELS[name] if j == 0 else None
            ax_t.step(h["t"], h["T"], where="post", color=f"C{ci}", lw=1, alpha=0.8, label=label)
            ax_r.plot(h["t"], np.asarray(h["r"]) / 1e3, color=f"C{ci}", lw=1, alpha=0.8,
                      label=label)
    ax_t.set(ylabel="tension set point, N",
             title=f"400 km, {tether} tether, first {HISTORY_SAMPLES} samples per controller")
    ax_r.set(xlabel="time from the start of deployment, s", ylabel="true tether length, km (to the lock)")
    for ax in (ax_t, ax_r):
        ax.grid(alpha=0.3)
    legend_outside(ax_t)
    return fig


@study("closed_loop", "Closed-loop deployment control under dispersions: tracking and NMPC vs open loop",
       "Ishkov & Sheynikov 2009, Table 1 cases (the closed loop the paper names as the next step)",
       tethers=("rigid", "elastic"))
def closed_loop(ctx: StudyContext) -> StudyOutput:
    disp = Dispersions()
    n_symbolic, n_nmpc = (2000, 2000) if ctx.fine else (50, 1) if ctx.quick else (500, 1)
    cases = _cases(n_symbolic, n_nmpc, disp, ctx.tether)
    if not ctx.fine:  # NMPC (~80 solves, ~2 s of CPU a march): one sample per Table 1 case, 400 km if quick
        cases = [c for c in cases if c["controller"] != "nmpc"
                 or (c["group"] == "nominal" and (not ctx.quick or c["altitude_km"] == 400.0))]
    results = ctx.map(_closed_loop_case, cases, desc="closed_loop")
    records: dict = {}
    for case, rec in zip(cases, results):
        records.setdefault((case["group"], case["altitude_km"], case["controller"]), []).append(rec)
    rows = []
    for (group, alt, name), chunks in records.items():
        base = {"group": group, "altitude_km": alt, "controller": name}
        bad = [c for c in chunks if c.get("status") == "failed" or "entry_angle_deg" not in c]
        if bad:
            rows.append({**base, "status": "failed", "reason": bad[0].get("reason", "failed")})
            continue
        status = "converged" if all(converged(c) for c in chunks) else "not_converged"
        rows.append({**base, "length_m": chunks[0]["length_m"],
                     "nominal_entry_angle_deg": chunks[0]["nominal_entry_angle_deg"], **_statistics(chunks),
                     "status": status, "reason": next((c["reason"] for c in chunks if not converged(c)),
                                                      "converged")})
    table = pd.DataFrame(rows)
    manifest = [{k: v for k, v in {**c, **r}.items() if not isinstance(v, list) or k in ("control_step_s",)}
                for c, r in zip(cases, results)]
    ok = table[table.status != "failed"]
    targets = _targets(ok)[0]
    verdict = targets.removeprefix("Targets: ").rstrip(".")
    nominal = ok[ok.group == "nominal"].set_index(["controller", "altitude_km"])
    key_numbers = [(f"entry-angle 1-sigma at 400 km, {name.replace('_', ' ')}",
                    f"{nominal.entry_angle_std_deg[(name, 400.0)]:.4f} deg", "not studied")
                   for name in CONTROLLERS if (name, 400.0) in nominal.index]
    return StudyOutput(tables={"closed_loop": table}, verdict=verdict, key_numbers=key_numbers,
                       figures={"closed_loop_histogram": _histogram_figure(records, table, ctx.tether),
                                "closed_loop_histories": _history_figure(records, ctx.tether),
                                "closed_loop_snatch": _snatch_figure(records, ctx.tether)},
                       cases=manifest, summary=_summary(table, n_symbolic, n_nmpc, ctx.tether))


def _summary(table: pd.DataFrame, n_symbolic: int, n_nmpc: int, tether: str) -> str:
    plant = ("True system: the rigid tether." if tether == "rigid" else
             f"True system: the {tether} tether (nominal: its own relay solution); the feedback controllers' "
             "internal model: the rigid tether.")
    lines = [plant + f" Samples per case: {n_symbolic} (open loop, tracking), {n_nmpc} (NMPC); seed {SEED} "
             f"(the "
             f"dispersion study's); control period {PERIOD_S:g} s; failed rows: "
             f"{int((table.status == 'failed').sum())}, not converged: "
             f"{int((table.status == 'not_converged').sum())}."]
    ok = table[table.status != "failed"]
    for (group, name), part in ok.groupby(["group", "controller"], sort=False):
        lines.append(f"{group}, {name}: corridor " + ", ".join(
            f"{a:.0f} km {f:.3f}" for a, f in zip(part.altitude_km, part.corridor_fraction))
            + "; sigma " + ", ".join(f"{s:.4f} deg" if np.isfinite(s) else "n/a (one sample)"
                                     for s in part.entry_angle_std_deg)
            + f"; bound violations {int(part.bound_violations.sum())}; payout rate at the lock up to "
            f"{part.lock_rate_max_m_s.max():.2f} m/s (snatch tension up to "
            f"{part.snatch_tension_max_N.max():.1f} N, above Tmax in "
            f"{part.snatch_over_tmax_fraction.max():.3f} of the samples at worst); least payout rate "
            f"{part.least_payout_rate_m_s.min():.2f} m/s")
    nmpc = ok[ok.controller == "nmpc"]
    if len(nmpc):
        lines.append(f"NMPC solve time per step: median {nmpc.solve_time_s_median.median():.3f} s, "
                     f"max {nmpc.solve_time_s_max.max():.3f} s (period {PERIOD_S:g} s).")
    return "\n".join(lines + _targets(ok))


def _targets(ok: pd.DataFrame) -> list[str]:
    """The issue's targets, each met / not met / not measured at this resolution."""
    def get(group, name, col):
        part = ok[(ok.group == group) & (ok.controller == name)]
        return part.set_index("altitude_km")[col] if col in part else pd.Series(dtype=float)

    def verdict(flag):
        return "not measured" if flag is None else "met" if flag else "NOT met"

    corridor = get("nominal", "nmpc", "corridor_fraction")
    sigma_ok = []
    for group in ("nominal", "stress"):
        ratio = (get(group, "nmpc", "entry_angle_std_deg")
                 / get(group, "open_loop", "entry_angle_std_deg")).dropna()
        sigma_ok.append(None if ratio.empty else bool((ratio <= 1 / 3).all()))
    times = ok.loc[ok.controller == "nmpc", "solve_time_s_max"].dropna()
    track = pd.concat([get(g, "tracking", "corridor_fraction") - get(g, "open_loop", "corridor_fraction")
                       for g in ("nominal", "design", "stress")]).dropna()
    return ["Targets: " + "; ".join([
        f"bound violations 0: {verdict(bool(ok.bound_violations.fillna(0).eq(0).all()))}",
        f"NMPC corridor 1.000 in the five Table 1 cases: "
        f"{verdict(None if len(corridor) < 5 else bool(corridor.eq(1.0).all()))}",
        f"NMPC sigma <= open loop / 3 (nominal, stress): {verdict(sigma_ok[0])}, {verdict(sigma_ok[1])}",
        "NMPC max solve time <= period / 10: "
        + verdict(None if times.empty else bool(times.max() <= PERIOD_S / 10)),
        "tracking corridor >= open loop in every case: "
        + verdict(None if track.empty else bool((track >= 0).all())),
    ]) + "."]


def _case_arguments(parser) -> None:
    parser.add_argument("--altitude-km", type=float, default=400.0, help="circular orbit altitude, km")
    parser.add_argument("--length-m", type=float, default=None,
                        help="tether length L, m (default: the design length for -1.5 deg)")
    parser.add_argument("--controller", choices=CONTROLLERS, default="nmpc", help="controller (default nmpc)")
    parser.add_argument("--seed", type=int, default=SEED, help="sample seed (default the dispersion study's)")
    parser.add_argument("--sample", type=int, default=0, help="sample row (default 0)")
    parser.add_argument("--stress", type=float, default=1.0,
                        help="multiple of the 1-sigma errors (default 1)")
    parser.add_argument("--tether", choices=("rigid", "elastic"), default="rigid",
                        help="tether model of the true system (default rigid; the controllers' is rigid)")
    parser.add_argument("--lock-rate-max", type=float, default=0.0,
                        help="NMPC: largest payout rate at its lock, m/s (default 0: at rest; above 0 it may "
                        "snatch-lock, as the open loop's clock does)")


def _table1_index(altitude_km: float) -> int:
    """The Table 1 row of this altitude (the study's sample stream), else 0."""
    rows = np.flatnonzero(np.isclose(TABLE1.altitude_km, altitude_km))
    return int(rows[0]) if rows.size else 0


@case_command("closed-loop", "one closed-loop deployment under dispersions (one sample)", _case_arguments)
def case_closed_loop(args, scenario: Scenario) -> dict:
    problem = DeorbitProblem.circular(scenario, args.altitude_km)
    if args.length_m is not None:
        problem.check_length(args.length_m)
    if not 0 <= args.stress <= 5 or args.sample < 0:
        raise ValueError(f"stress must be in [0, 5] and sample >= 0, got {args.stress}, {args.sample}")
    if not 0 <= args.lock_rate_max <= 100:
        raise ValueError(f"--lock-rate-max must be in [0, 100] m/s, got {args.lock_rate_max}")
    if args.lock_rate_max and args.controller != "nmpc":
        raise ValueError(f"--lock-rate-max is an NMPC setting; controller {args.controller!r} locks on the "
                         "clock")
    disp = Dispersions(*(args.stress * v for v in astuple(Dispersions())))
    rec = _closed_loop_case(scenario.to_dict(), {
        "altitude_km": args.altitude_km, "length": "design" if args.length_m is None else args.length_m,
        "controller": args.controller, "samples": args.sample + 1, "first": args.sample, "count": 1,
        "seed": args.seed, "case_index": _table1_index(args.altitude_km), "sigmas": list(astuple(disp)),
        "sensor_scale": args.stress, "tether": args.tether, "lock_rate_max_m_s": args.lock_rate_max})
    times = rec["solve_time_s"]
    gamma = rec["entry_angle_deg"][0]
    return {"status": rec["status"], "reason": rec["reason"], "converged": rec["status"] == "converged",
            "controller": args.controller, "tether": args.tether, "entry_angle_deg": gamma,
            "entry_reached": bool(np.isfinite(gamma)),
            "nominal_entry_angle_deg": rec["nominal_entry_angle_deg"], "length_m": rec["length_m"],
            "max_tension_N": rec["max_set_point"][0], "max_true_tension_N": rec["max_tension"][0],
            "bound_violations": int(rec["violations"][0]), "lock_rate_m_s": rec["lock_rate"][0],
            "least_payout_rate_m_s": rec["min_rate"][0], "snatch_tension_N": rec["snatch_tension"][0],
            "solves": rec["solves"],
            "solve_time_s_median": float(np.median(times)) if times else None,
            "solve_time_s_max": float(np.max(times)) if times else None, "control_period_s": PERIOD_S}
