"""Entry-angle dispersion: the nominal relay program flown open loop by a perturbed system.

For each Table 1 case (Ishkov & Sheynikov 2009) the relay BVP gives the nominal
program: T1 until r_n (time t1), T2 until the lock at t1 + t2, cut after the
swing ts.  The program is then applied, unchanged, to a system whose tensions,
capsule mass and initial state deviate from the nominal ones.  The open-loop
realisation flown here (a choice of this package; the paper does not describe one):

* **switch** when the tether's length counter reads ``r_n + dr_switch``: the
  switch time is found inside the chain by two Newton steps on ``r(t) = r_n + dr``
  from the nominal switch time (``dt = (r_n + dr - r) / V_r``, integrated with
  RK4, backwards when negative); ``dr_switch`` is the counter's error;
* **lock** at the nominal lock time t1 + t2 (a clock, not a length): the brake
  stops the reel at once, so ``V_r`` is set to 0 at whatever length was reached;
* **cut** at the nominal cut time t1 + t2 + ts plus a timing error;
* **tensions** ``T = T_nom (1 + bias + noise_k)``: a per-sample relative bias of
  each stage, plus a relative noise that is piecewise constant on
  :data:`NOISE_SEGMENTS` equal segments of each deployment phase, independent
  between segments and samples.

The whole chain (perturbations in, entry cos(gamma) and speed out) is one CasADi
function, evaluated over all samples at once with ``Function.map``.  After the
cut the capsule flies a Kepler orbit to the interface (:func:`models.entry.entry_cosine`).
The 1-sigma values of :class:`Dispersions` are documented choices, not data from
the papers.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, fields
from functools import lru_cache

import casadi as ca
import numpy as np
import pandas as pd

from models import entry, tether
from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from models.tether import R, V_R
from ocp.integrators import rk4
from ocp.relay import RelayOptions, solve_relay
from studies.deorbit import TABLE1
from studies.plotting import FAILED_STYLE, figure
from studies.registry import StudyContext, StudyOutput, study

NOISE_SEGMENTS = 4
"""Piecewise-constant tension-noise segments per deployment phase."""
CORRIDOR_DEG = (-1.8, -1.3)
"""Entry corridor of the issue, deg (steepest, shallowest)."""
SEED = 20091  # fixed: the study is reproducible bit for bit
HIST_EDGES_DEG = np.linspace(-2.0, -1.0, 201)  # 0.005 deg bins; the 1-sigma spread is 0.01-0.05 deg
_NEWTON_STEPS = 4  # RK4 steps of each switch-time correction (|dt| is seconds)
CHUNK_SAMPLES = 500
"""Samples per engine case: a Table 1 case is split so that the cases balance over workers."""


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
def open_loop_chain(steps_per_phase: int) -> ca.Function:
    """F(d, c) -> (cos_gamma_e, v_e, release_radius): the perturbed open-loop chain.

    ``d``: perturbation vector (layout :data:`SOURCES`); ``c``: nominal numbers
    (mu m^3/s^2, e, p_orbit m, base mass kg, capsule mass kg, T1 N, T2 N, r0 m,
    Vr0 m/s, nu0 rad, t1 s, t2 s, ts s, r_n m, interface radius m).
    ``cos_gamma_e > 1`` means the capsule's perigee is above the interface.
    """
    if steps_per_phase % NOISE_SEGMENTS:
        raise ValueError(f"steps_per_phase must be a multiple of {NOISE_SEGMENTS}, got {steps_per_phase}")
    d, c = ca.SX.sym("d", N_PERTURBATION), ca.SX.sym("c", N_NOMINAL)
    mu, ecc, p_orbit, base_mass, m_capsule, T1, T2, r0, vr0, nu0, t1, t2, ts, r_n, r_e = ca.vertsplit(c)
    idx = {k: v[0] for k, v in SOURCES.items()}
    mass = m_capsule + d[idx["capsule_mass"]]
    p = ca.vertcat(mu, ecc, p_orbit, 1 / mass + 1 / base_mass)
    fraction = base_mass / (base_mass + mass)
    seg = rk4(tether.deployment_dynamics(), steps_per_phase // NOISE_SEGMENTS)
    newton = rk4(tether.deployment_dynamics(), _NEWTON_STEPS)
    swing = rk4(tether.locked_dynamics(), steps_per_phase)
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
    duration2 = t1 + t2 - t_switch  # the lock fires at the nominal clock time
    for tension in tension2:
        x = seg(x, tension, p, duration2 / NOISE_SEGMENTS)[0]
    x = ca.vertcat(x[0], x[1], x[2], 0, x[4])  # the brake stops the reel at once
    x = swing(x, 0, p, ts + d[idx["cut_time"]])[0]
    radius, speed, gamma = tether.capsule_inertial_state(x, p, fraction)
    cos_e = entry.entry_cosine(radius, speed, gamma, mu, r_e)
    v_e = ca.sqrt(speed**2 - 2 * mu / radius + 2 * mu / r_e)
    return ca.Function(f"dispersion_chain_{steps_per_phase}", [d, c], [cos_e, v_e, radius],
                       ["d", "c"], ["cos_gamma_e", "v_e", "release_radius"])


def nominal_vector(problem: DeorbitProblem, sol) -> np.ndarray:
    """The chain's nominal numbers ``c`` for a relay solution of ``problem``."""
    s, o = problem.scenario, problem.orbit
    return np.array([s.mu_earth_m3_s2, o.eccentricity, o.focal_parameter, s.base_mass_kg, s.capsule_mass_kg,
                     s.T1_N, sol.T2_N, s.r0_m, s.Vr0_m_s, problem.nu0, sol.phase1_time_s,
                     sol.phase2_time_s, sol.swing_time_s, sol.r_n_m, s.interface_radius])


def evaluate(perturbations: np.ndarray, c: np.ndarray, steps_per_phase: int) -> tuple[np.ndarray, np.ndarray]:
    """Entry angle (deg, NaN where the perigee stays above the interface) and speed (m/s) per row.

    One mapped CasADi call over all rows of ``perturbations`` (n x N_PERTURBATION).
    """
    n = perturbations.shape[0]
    mapped = open_loop_chain(steps_per_phase).map(n)
    cos_e, v_e, _ = (np.asarray(v).ravel() for v in mapped(perturbations.T, np.tile(c[:, None], (1, n))))
    reached = cos_e < 1
    gamma = np.where(reached, -np.degrees(np.arccos(np.clip(cos_e, -1, 1))), np.nan)
    return gamma, np.where(reached, v_e, np.nan)


def sample(n: int, seed: int, case_index: int, disp: Dispersions) -> np.ndarray:
    """n x N_PERTURBATION Gaussian perturbations from a seeded numpy Generator."""
    rng = np.random.default_rng([seed, case_index])
    return rng.standard_normal((n, N_PERTURBATION)) * disp.sigma_vector()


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
    import time

    scen = Scenario(**scenario)
    disp = Dispersions(*case["sigmas"])
    problem = DeorbitProblem.circular(scen, case["altitude_km"])
    options = RelayOptions()
    sol = solve_relay(problem, case["length_m"], options=options)
    if not sol.converged:
        raise RuntimeError(f"nominal relay solution not converged: {sol.reason}")
    c = nominal_vector(problem, sol)
    steps = options.steps_per_phase
    first = case.get("first", 0)
    d = sample(case["samples"], case["seed"], case["case_index"], disp)[first:first + case.get("count", case["samples"])]
    start = time.perf_counter()
    gamma, speed = evaluate(d, c, steps)
    wall = time.perf_counter() - start
    record = {
        "converged": True, "reason": "converged", "altitude_km": case["altitude_km"],
        "length_m": case["length_m"], "first": first, "count": len(gamma),
        "nominal_entry_angle_deg": sol.entry.flight_path_angle_deg,
        "nominal_entry_speed_km_s": sol.entry.speed / 1e3,
        "entry_angle_deg": gamma.tolist(), "entry_speed_m_s": speed.tolist(),
        "samples_per_s": len(gamma) / wall, "mc_wall_time_s": wall,
        "solver_status": sol.solve.status, "iterations": sol.solve.iterations,
        "residual_norm": sol.solve.residual_norm,
    }
    if first == 0:
        # one-at-a-time: +-1 sigma of each entry alone; its effect is the RMS of the two deviations
        # from the nominal (the half difference would hide even effects: the cut sits at an extreme
        # of the swing, so the cut-time effect is quadratic); a source's effect is the RSS over its
        # entries
        sig = disp.sigma_vector()
        oat = np.vstack([np.zeros(N_PERTURBATION), np.diag(sig), -np.diag(sig)])
        g_oat, _ = evaluate(oat, c, steps)
        dev2 = 0.5 * ((g_oat[1:1 + N_PERTURBATION] - g_oat[0]) ** 2 + (g_oat[1 + N_PERTURBATION:] - g_oat[0]) ** 2)
        record["chain_nominal_entry_angle_deg"] = float(g_oat[0])
        record["effects_deg"] = {name: float(np.sqrt(np.sum(dev2[ix]))) for name, ix in SOURCES.items()}
    return record


def case_statistics(chunks: list[dict]) -> dict:
    """Statistics of one Monte Carlo case from its chunk records (all converged, first one first).

    No-entry samples (perigee above the interface) count as outside the corridor and
    are excluded from the angle and speed statistics; angles outside the histogram's
    range are counted in its edge bins (``outside_histogram`` says how many).
    """
    head = chunks[0]
    gamma = np.concatenate([np.asarray(c["entry_angle_deg"], dtype=float) for c in chunks])
    speed = np.concatenate([np.asarray(c["entry_speed_m_s"], dtype=float) for c in chunks])
    ok = np.isfinite(gamma)
    inside = ok & (gamma >= CORRIDOR_DEG[0]) & (gamma <= CORRIDOR_DEG[1])
    g = gamma[ok]
    counts, _ = np.histogram(np.clip(g, HIST_EDGES_DEG[0], HIST_EDGES_DEG[-1]), bins=HIST_EDGES_DEG)
    effects = head["effects_deg"]
    mc_wall = sum(c["mc_wall_time_s"] for c in chunks)
    stats = {
        "samples": int(gamma.size), "reached": int(ok.sum()), "no_entry": int((~ok).sum()),
        "nominal_entry_angle_deg": head["nominal_entry_angle_deg"],
        "nominal_entry_speed_km_s": head["nominal_entry_speed_km_s"],
        "chain_nominal_entry_angle_deg": head["chain_nominal_entry_angle_deg"],
        "corridor_fraction": float(inside.sum() / gamma.size),
        "linear_std_deg": float(np.sqrt(sum(v**2 for v in effects.values()))),
        "effects_deg": effects, "histogram": counts.tolist(),
        "outside_histogram": int(((g < HIST_EDGES_DEG[0]) | (g > HIST_EDGES_DEG[-1])).sum()),
        "samples_per_s": gamma.size / mc_wall, "mc_wall_time_s": mc_wall,
    }
    nan = float("nan")
    stats.update({
        "entry_angle_mean_deg": float(np.mean(g)) if g.size else nan,
        "entry_angle_std_deg": float(np.std(g)) if g.size else nan,
        "entry_angle_p01_deg": float(np.percentile(g, 1)) if g.size else nan,
        "entry_angle_p99_deg": float(np.percentile(g, 99)) if g.size else nan,
        "entry_speed_mean_km_s": float(np.mean(speed[ok]) / 1e3) if g.size else nan,
        "entry_speed_std_m_s": float(np.std(speed[ok])) if g.size else nan,
    })
    return stats


_STAT_KEYS = ("samples", "reached", "no_entry", "nominal_entry_angle_deg", "entry_angle_mean_deg",
              "entry_angle_std_deg", "entry_angle_p01_deg", "entry_angle_p99_deg", "linear_std_deg",
              "corridor_fraction", "outside_histogram", "nominal_entry_speed_km_s", "entry_speed_mean_km_s",
              "entry_speed_std_m_s", "samples_per_s")


def _histogram_figure(cases, stats, n):
    """Histograms of the converged cases; no-entry samples and failed cases marked and counted."""
    centres = 0.5 * (HIST_EDGES_DEG[1:] + HIST_EDGES_DEG[:-1])
    fig, ax = figure(width=7)
    for case, st in zip(cases, stats):
        if "histogram" not in st:
            continue
        line = ax.step(centres, st["histogram"], where="mid",
                       label=f"{case['altitude_km']:.0f} km" + (f", {st['no_entry']} no entry" if st["no_entry"] else ""))[0]
        if st["no_entry"]:  # no angle: drawn beyond the shallow edge, height = count
            ax.plot([HIST_EDGES_DEG[-1]], [st["no_entry"]], marker=">", color=line.get_color(), clip_on=False)
    failed = [(case, st) for case, st in zip(cases, stats) if "histogram" not in st]
    if failed:
        ax.plot([c["nominal_entry_angle_deg"] for c, _ in failed], [0] * len(failed), clip_on=False,
                label="case failed: " + ", ".join(f"{c['altitude_km']:.0f} km" for c, _ in failed),
                **FAILED_STYLE)
    for edge in CORRIDOR_DEG:
        ax.axvline(edge, color="k", ls="--", lw=1)
    outside = sum(st.get("outside_histogram", 0) for st in stats)
    note = f"; {outside} samples beyond {HIST_EDGES_DEG[0]:.1f}..{HIST_EDGES_DEG[-1]:.1f} deg in the edge bins" \
        if outside else ""
    ax.set(xlabel="entry angle at the interface, deg", ylabel=f"samples per {np.diff(HIST_EDGES_DEG)[0]:.3f} deg",
           title=f"Entry-angle dispersion, {n} samples per case (corridor dashed){note}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


@study("dispersion", "Entry-angle dispersion: nominal relay program open loop on a perturbed system",
       "Ishkov & Sheynikov 2009, Table 1 cases (a question the paper leaves open)")
def dispersion(ctx: StudyContext) -> StudyOutput:
    disp = Dispersions()
    n = 200 if ctx.quick else 2000
    cases = [{"altitude_km": float(r.altitude_km), "length_m": float(r.length_m), "samples": n,
              "seed": SEED, "case_index": i, "sigmas": list(astuple(disp))}
             for i, r in enumerate(TABLE1.itertuples())]
    chunked = [chunk_cases(c) for c in cases]
    records = ctx.map(_dispersion_case, [ch for group in chunked for ch in group], desc="dispersion")
    rows, sens, stats, manifest_cases, at = [], [], [], [], 0
    for case, group, row in zip(cases, chunked, TABLE1.itertuples()):
        chunks, at = records[at:at + len(group)], at + len(group)
        manifest_cases += [{**{k: v for k, v in r.items() if k not in ("entry_angle_deg", "entry_speed_m_s")},
                            "altitude_km": case["altitude_km"], "first": ch["first"]}
                           for ch, r in zip(group, chunks)]
        base = {"altitude_km": case["altitude_km"], "L_m": case["length_m"]}
        bad = [r for r in chunks if not r.get("converged")]
        if bad:
            rows.append({**base, "converged": False, "reason": bad[0].get("reason", "failed")})
            stats.append({"nominal_entry_angle_deg": float(row.entry_angle_deg)})  # Table 1, for the marker
            continue
        st = case_statistics(chunks)
        stats.append(st)
        rows.append({**base, **{k: st[k] for k in _STAT_KEYS}, "converged": True, "reason": "converged"})
        sens.append({**base, **st["effects_deg"]})
    stats_table = pd.DataFrame(rows)
    sensitivity = pd.DataFrame(sens)
    fig = _histogram_figure([{**c, **s} for c, s in zip(cases, stats)], stats, n)
    failed = int((~stats_table.converged.astype(bool)).sum())
    no_entry = int(stats_table.get("no_entry", pd.Series(dtype=float)).fillna(0).sum())
    outside = int(stats_table.get("outside_histogram", pd.Series(dtype=float)).fillna(0).sum())
    lines = [f"{n} samples per Table 1 case, seed {SEED}; 1-sigma: " +
             ", ".join(f"{f.name} {getattr(disp, f.name)}" for f in fields(disp)) + ".",
             f"Cases not converged (nominal relay BVP): {failed} (red crosses in the histogram at their "
             f"Table 1 entry angle). Samples without entry (perigee above the interface): {no_entry} "
             "(outside the corridor; triangles beyond the shallow edge). Samples beyond the histogram's "
             f"{HIST_EDGES_DEG[0]:.1f}..{HIST_EDGES_DEG[-1]:.1f} deg: {outside} (counted in the edge bins)."]
    if len(sensitivity):
        cols = list(SOURCES)
        dominant = sensitivity[cols].mean().idxmax()
        ok = stats_table[stats_table.converged.astype(bool)]
        lines += [f"Corridor ({CORRIDOR_DEG[0]} to {CORRIDOR_DEG[1]} deg) fraction per case: " +
                  ", ".join(f"{a:.0f} km {f:.3f}" for a, f in zip(ok.altitude_km, ok.corridor_fraction)) + ".",
                  f"Dominant error source (mean 1-sigma effect over the cases): {dominant} "
                  f"({sensitivity[dominant].mean():.3f} deg).",
                  "Realisation: switch on the length counter (r_n + error), lock at the nominal clock time, "
                  "cut at the nominal time + error; tension noise piecewise constant on "
                  f"{NOISE_SEGMENTS} segments per phase."]
    return StudyOutput(tables={"dispersion_stats": stats_table, "dispersion_sensitivity": sensitivity},
                       figures={"dispersion_histogram": fig}, cases=manifest_cases, summary="\n".join(lines))
