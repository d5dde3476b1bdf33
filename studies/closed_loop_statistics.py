"""The closed-loop study's settings and statistics: sigma with its bootstrap interval, lock loads, the
estimator's consistency, the summary and the issue's targets (:mod:`studies.closed_loop`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from models.scenario import Scenario
from ocp.problems.controllers import TRACKING_DESIGNS
from ocp.problems.monte_carlo import MonteCarlo, std_interval


@dataclass(frozen=True)
class Settings:
    """The study's settings.  ``monte_carlo``: corridor, samples per case at default resolution, seed
    (the dispersion study's); ``fine_samples``, ``quick_samples``; ``nmpc_samples``: the Ipopt NMPC's
    samples (``--fine`` only: the 400 km nominal case, the compiled NMPC's reference; a Python march of
    2-4 s a sample); ``period_s`` the control period; ``breaking_strength_Pa`` 3.0 GPa (Dyneema SK75 fibre,
    about 3.5 GPa, less a braid's derating: a documented choice) and ``fibre_modulus_Pa`` 100 GPa (the
    scenario's E S is this modulus on the fibre's cross-section), so the breaking load is
    ``strength * E S / modulus``; ``bootstrap`` resamples of each sigma's 95 % interval;
    ``min_samples``: no statistic is stated on fewer."""

    monte_carlo: MonteCarlo = MonteCarlo(samples=200)
    fine_samples: int = 2000
    quick_samples: int = 30
    nmpc_samples: int = 30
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
LOCK_RATE_OK_M_S = 0.1
"""The issue's target: the payout rate at the lock at most this, m/s."""


def _flown(reduce, values: np.ndarray) -> float:
    """``reduce`` over the samples that were flown (a sample not flown has no lock: NaN); NaN if none was.
    The fractions below count a sample not flown as failing its test."""
    flown = values[np.isfinite(values)]
    return float(reduce(flown)) if flown.size else float("nan")


def statistics(chunks: list[dict], corridor_deg: tuple = CORRIDOR_DEG) -> dict:
    """One cell's statistics over its chunks' samples; the corridor fraction within ``corridor_deg``."""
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
            "corridor_fraction": float(np.mean(ok & (g >= corridor_deg[0]) & (g <= corridor_deg[1]))),
            "max_set_point_N": float(cat["max_set_point"].max()),
            "bound_violations": int(cat["violations"].sum()),
            "saturated_steps_mean": float(cat["saturated"].mean()),
            "lock_rate_max_m_s": _flown(np.max, np.abs(cat["lock_rate"])),
            "lock_rate_ok_fraction": float(np.mean(cat["lock_rate"] <= LOCK_RATE_OK_M_S)),
            "reserve_max_m": _flown(np.max, cat["lock_length_m"]) - chunks[0]["length_m"],
            "snatch_tension_max_N": _flown(np.max, cat["snatch_tension"]),
            "lock_peak_tension_max_N": _flown(np.max, cat["lock_peak_tension"]),
            "lock_peak_below_tmax_fraction": float(np.mean(cat["lock_peak_tension"] < tmax)),
            "lock_peak_below_breaking_fraction": float(np.mean(cat["lock_peak_tension"] < breaking)),
            "breaking_load_N": breaking,
            "least_payout_rate_m_s": _flown(np.min, cat["min_rate"]),
            "theta_error_at_lock_rms_deg":
                float(np.degrees(np.sqrt(np.mean(cat["theta_error_at_lock"] ** 2)))) if steps else nan,
            "theta_within_3sigma_fraction": float(cat["theta_within_3sigma"].sum() / steps) if steps else nan,
            "V_theta_within_3sigma_fraction":
                float(cat["V_theta_within_3sigma"].sum() / steps) if steps else nan,
            "solves": int(sum(c.get("solves", 0) for c in chunks)),
            "failed_solves": int(sum(c.get("failed_solves", 0) for c in chunks)),
            "solve_time_s_median": float(np.median(cat["solve_time_s"])) if cat["solve_time_s"].size else nan,
            "solve_time_s_max": float(np.max(cat["solve_time_s"])) if cat["solve_time_s"].size else nan}


def summary(table: pd.DataFrame, tether: str, seed: str) -> str:
    """The study's summary lines; ``seed`` the seed and whose it is."""
    plant = ("True system: the rigid tether." if tether == "rigid" else
             f"True system: the {tether} tether (nominal: its own relay solution); the feedback controllers' "
             "internal model: the rigid tether.")
    lines = [plant + f" Seed {seed}; control period {PERIOD_S:g} s; lock at rest "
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


def targets(ok: pd.DataFrame, where: str = "every Table 1 case") -> str:
    """The issue's targets, each met / NOT met / not measured (fewer than min_samples, or not run); the
    feedback targets on the 1-sigma errors at rest (nominal and design groups; the stress rows are in the
    summary)."""
    enough = ok[ok.samples >= SETTINGS.min_samples]
    feedback = enough[enough.controller.isin(("tracking", "tracking_entry", "nmpc_rti", "nmpc"))
                      & enough.group.isin(("nominal", "design"))]

    def verdict(flag):
        return "not measured" if flag is None else "met" if flag else "NOT met"

    def ratio_ok(group):
        part = ok[(ok.group == group) & (ok.samples >= 200)].set_index(["controller", "altitude_km"])
        part = part[part.index.get_level_values(1).isin(
            ok[(ok.group == group) & (ok.controller == "nmpc_rti") & (ok.samples >= 200)].altitude_km)]
        if "nmpc_rti" not in part.index.get_level_values(0):
            return None
        r = (part.loc["nmpc_rti"].entry_angle_std_deg / part.loc["open_loop"].entry_angle_std_deg).dropna()
        return None if r.empty else bool((r <= 1 / 3).all())

    return "Targets: " + "; ".join([
        f"feedback corridor 1.000 in {where} (1-sigma errors): "
        f"{verdict(None if feedback.empty else bool(feedback.corridor_fraction.eq(1.0).all()))}",
        f"payout rate at the lock <= {LOCK_RATE_OK_M_S} m/s in 99 % of samples (feedback, 1-sigma): "
        f"{verdict(None if feedback.empty else bool(feedback.lock_rate_ok_fraction.ge(0.99).all()))}",
        "lock peak tension below Tmax in 99 % (feedback, 1-sigma): "
        f"{verdict(None if feedback.empty else bool(feedback.lock_peak_below_tmax_fraction.ge(0.99).all()))}",
        f"NMPC sigma <= open loop / 3 on >= 200 samples (nominal, stress): {verdict(ratio_ok('nominal'))}, "
        f"{verdict(ratio_ok('stress'))}",
        "set-point bound violations 0 (the set point only, not the lock's load): "
        f"{verdict(bool(enough.bound_violations.fillna(0).eq(0).all()))}"]) + "."


