"""The open-loop dispersion chain (:mod:`ocp.problems.monte_carlo`) flown on the massive tether plant.

``--plant massive``: the same seeded perturbation rows (:func:`ocp.problems.monte_carlo.sample`), the
relay law's nominal program, flown by :func:`ocp.problems.massive_flight.fly_batch` (one mapped
compiled call over all rows) with the plant's release rule (the lock where the payout rate reaches
zero, the cut where the chord passes the vertical).  How each error source enters:

* tensions ``T = T_nom (1 + bias + noise_k)``, ``noise_k`` piecewise constant on NOISE_SEGMENTS equal
  segments of each phase, phase 2's counted from the *nominal* switch time (the paper plant's chain
  counts from the sample's own switch);
* the length counter ``l + e(l)``, ``e(l) = -d_r0 + k (l - r0_true)`` (scale and offset), switching
  at ``r_n``;
* capsule mass, r0 (the line out at the start), Vr0 (every line element moving out at it) and the
  initial libration (theta0, V_theta0: the chord turning about the base), the centre of mass kept on
  its circular orbit.

Not flown here (no effect on this plant, so absent from ``effects_deg``): the counter's random walk
and the cut-time error (the massive plant cuts at the vertical, not on a clock).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from models import massive
from models.massive import P, PlantOptions
from ocp.problems import massive_flight as mf
from ocp.problems import monte_carlo as dp

PLANT = {"tether_material_density_kg_m3": 970.0, "tether_drag": True, "capsule_drag": True, "base_drag": True,
         "j2": True}
"""``--plant massive``: a 0.5 mm Dyneema line (970 kg/m^3: 0.19 g/m) with every drag and J2 on, the
plant of ``case deorbit --plant massive`` and ``case dispersion --plant massive`` (study ``fidelity``
takes them one at a time); :class:`models.massive.PlantOptions` at the mission's inclination."""

NOT_FLOWN = ("counter_walk", "cut_time")
"""Perturbation sources the massive plant does not fly (module doc)."""

SEG = dp.NOISE_SEGMENTS


@lru_cache(maxsize=None)
def perturbed_relay_law() -> ca.Function:
    """T(t, l, v, q), q = (T1, T2, r_n, t1_nom, t2_nom, b1, b2, k, d_r0, r0_true, n1 (SEG), n2 (SEG))."""
    t, length, v, q = ca.SX.sym("t"), ca.SX.sym("l"), ca.SX.sym("v"), ca.SX.sym("q", 10 + 2 * SEG)
    t1, t2, r_n, d1, d2, b1, b2, k, d_r0, r0 = (q[i] for i in range(10))
    reading = length - d_r0 + k * (length - r0)

    def noise(tau, duration, first):
        seg = ca.fmin(ca.fmax(ca.floor(SEG * tau / duration), 0), SEG - 1)
        return sum(q[first + i] * (ca.fabs(seg - i) < 0.5) for i in range(SEG))

    tension = ca.if_else(reading >= r_n, t2 * (1 + b2 + noise(t - d1, d2, 10 + SEG)),
                         t1 * (1 + b1 + noise(t, d1, 10)))
    return ca.Function("perturbed_relay", [t, length, v, q], [tension],
                       ["t_s", "deployed_length_m", "payout_rate_m_s", "q"], ["T_N"])


def _start(problem, p, options: PlantOptions, d) -> tuple[np.ndarray, int]:
    """The perturbed start (module doc): length r0 + d_r0, in-plane angle theta0, and the relative
    velocities of Vr0 (along the line) and V_theta0 (turning), less their mass-weighted mean."""
    s, ix = problem.scenario, dp.SOURCES
    return mf.start_state(problem, p, options, s.r0_m + d[ix["r0"][0]], d[ix["theta0"][0]],
                          max(s.Vr0_m_s + d[ix["Vr0"][0]], 0.0), d[ix["V_theta0"][0]])


def run(problem, sol, perturbations: np.ndarray, options: PlantOptions = PlantOptions(),
        threads: int = 2) -> dict:
    """Entry angle (deg, NaN where no entry) and speed (m/s), lock rate and length, status per row."""
    s, ix = problem.scenario, dp.SOURCES
    d = np.atleast_2d(perturbations)
    base = mf.relay_schedule(sol)
    t1_nom = sol.phase1_time_s
    q = np.array([[base.q[0], sol.T2_N, sol.r_n_m, t1_nom, sol.phase2_time_s, r[ix["T1_bias"][0]],
                   r[ix["T2_bias"][0]], r[ix["counter_scale"][0]], r[ix["r0"][0]], s.r0_m + r[ix["r0"][0]],
                   *r[ix["T1_noise"]], *r[ix["T2_noise"]]] for r in d])
    sched = mf.Schedule("perturbed_relay", perturbed_relay_law(), q[0], sol.length_m)
    p = massive.parameters(s, options, sol.length_m, 0.0)
    columns = {"m_A": s.capsule_mass_kg + d[:, ix["capsule_mass"][0]], "r0": s.r0_m + d[:, ix["r0"][0]]}
    starts = []
    for j, r in enumerate(d):
        pj = p.copy()
        pj[P["m_A"]], pj[P["r0"]] = columns["m_A"][j], columns["r0"][j]
        starts.append(_start(problem, pj, options, r))
    flights = mf.fly_batch(problem, sched, q, options, threads=threads, starts=starts, plant_columns=columns)
    ok = np.array([f.status == "converged" for f in flights])
    return {"entry_angle_deg": np.where(ok, [f.entry.flight_path_angle_deg for f in flights], np.nan),
            "entry_speed_m_s": np.where(ok, [f.entry.speed for f in flights], np.nan),
            "lock_rate": np.array([f.lock_rate_m_s for f in flights]),
            "lock_length": np.array([f.lock_length_m for f in flights]),
            "status": [f.status for f in flights], "reason": [f.reason for f in flights],
            "cpu_time_s_per_sample": flights[0].cpu_time_s}
