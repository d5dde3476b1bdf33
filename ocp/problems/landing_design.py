"""Landing-point design: the tether length or the cut time that puts the capsule on a target.

Mode ``"length"``: unknowns z = (T2, t1 w, t2 w, ts w, L / 10 km), the relay BVP's four scaled
conditions (:func:`ocp.problems.relay.terminal_residuals`) and the landing's along-track
distance from the target; mode ``"cut_time"``: the relay solution at the given L is kept and the
cut is delayed by dt (the locked swing lasts ts + dt), one unknown dt w and one equation.  The
chain (phases, cut, ECI state, descent of a fixed number of steps, ground crossing) is one
CasADi function and :class:`ocp.roots.RootSolver` (Newton, Ipopt fallback) solves it.

Along- and cross-track directions: the locus of landings as the design variable changes is
found by a finite difference at the starting guess (L + 500 m or dt + 5 s); the target's
cross-track distance from the great circle through the guess's landing along that locus must
be at most ``max_cross_track_km`` (else ValueError: the target is off the ground track), and the
design variable the linear prediction asks for must lie in its range (L in (r0, longest), |dt|
below half the swing; else ValueError: out of reach).  Sensitivities are central differences of
the whole chain: km per 100 m of L (relay re-solved), per second of cut time and per 1 % of T2
(the open-loop program with that error, :mod:`ocp.problems.monte_carlo` layout).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from models import descent as dm
from ocp.integrators import rk4
from ocp.problems import descent_march as dd
from ocp.problems import landing_chain as ld
from ocp.problems import laws, relay
from ocp.problems import monte_carlo as dp
from ocp.problems.laws import condition_residuals
from ocp.problems.release import cut_entry
from ocp.roots import RootResult, RootSolver

AIM_RADIUS_KM = 50.0
"""Radius around the aim point (the nominal landing) whose share of the landings a footprint reports, km."""
N_K = len(dm.PARAM_NAMES) + len(dd.SETTINGS) + 6 + 1
"""Landing numbers k: descent p, settings q, target unit vector, along-track unit vector, Earth angle."""


@lru_cache(maxsize=None)
def _tail(setup: ld.LandingSetup, n_steps: int) -> ca.Function:
    """``(X0, t_cut, k) -> (along / 10 km, landed, ecef)`` after ``n_steps`` descent steps."""
    table = setup.cd_table
    x0, t_cut, k = ca.MX.sym("X0", 6), ca.MX.sym("t_cut"), ca.MX.sym("k", N_K)
    npd, nq = len(dm.PARAM_NAMES), len(dd.SETTINGS)
    p_d, q = k[:npd], k[npd:npd + nq]
    target, track, angle0 = k[npd + nq:npd + nq + 3], k[npd + nq + 3:npd + nq + 6], k[-1]
    alt, mach = dd.start_monitor(ca.vertcat(x0, 0, 0), p_d, setup.atmosphere, table)
    z0 = ca.vertcat(x0, 0, 0, dm.NOT_DEPLOYED, ca.DM.zeros(dd.NZ - 11), alt, mach)
    zf = dd.chunk_function(setup.atmosphere, table, n_steps)(z0, p_d, q)
    x_land = dd.locate_function(setup.atmosphere, table)(zf[dd.Z_XG], zf[dd.Z_TD], p_d, zf[dd.Z_HG], 0)[0]
    angle = angle0 + p_d[4] * (t_cut + x_land[dm.X_T])
    c, s = ca.cos(angle), ca.sin(angle)
    ecef = ca.vertcat(c * x_land[0] + s * x_land[1], -s * x_land[0] + c * x_land[1], x_land[2])
    along = ca.dot(ecef / ca.norm_2(ecef) - target, track) * p_d[1] / ld.ALONG_SCALE
    return ca.Function("landing_tail", [x0, t_cut, k], [along, zf[dd.Z_LANDED], ecef])


@lru_cache(maxsize=None)
def _solver(setup: ld.LandingSetup, mode: str, steps: int, n_steps: int,
            law_key: tuple = relay.RELAY.structure) -> RootSolver:
    from models.tether import rigid

    model = rigid()
    tail = _tail(setup, n_steps)
    to_eci = ld.cut_to_eci(setup.orientation)
    if mode in ("length", "both"):  # z = (the law's unknowns, L / 10 km[, dt w])
        law = laws.law_of(law_key)
        idx, nc = relay.layout(model, law)
        nz = len(law.unknowns)
        z, qv = ca.MX.sym("z", nz + (1 if mode == "length" else 2)), ca.MX.sym("q", nc + N_K + 1)
        c, k, nu0 = qv[:nc], qv[nc:nc + N_K], qv[-1]
        ends, _, _ = relay.phases(model, z, c, steps, law=law)
        w, p, s = c[idx["w_ref"]], c[idx["p"]], c[idx["s"]]
        res = condition_residuals(law, ends[-2], ends[-1], z[nz] * relay.LENGTH_SCALE, w)
        res += law.residuals(ends, law.values(z[:nz], c[idx["law"]], c[idx["T1"]]))
        t_cut = sum(laws.stage_duration(law, st, z[:nz], c[idx["law"]], w) for st in law.stages()) \
            + z[nz - 1] / w
        x3 = ends[-1]
        lo, hi = np.zeros(z.numel()), np.full(z.numel(), np.inf)
        if mode == "both":  # the cut delayed by dt off the vertical, and the entry angle on its target
            x3 = rk4(model.locked, steps)(x3, 0, p, z[nz + 1] / w)[0]
            t_cut += z[nz + 1] / w
            cos_e = cut_entry(model)(x3, p, s, c[idx["r_e"]])[3]
            res.append((cos_e - c[idx["cos_t"]]) / c[idx["sin_t"]])
            lo[-1] = -np.inf
        bounds = (lo, hi)
    else:  # cut_time: q = (x_lock, p, s, ts, t_lock, nu0, w, k)
        z, qv = ca.MX.sym("z", 1), ca.MX.sym("q", 5 + 4 + 5 + N_K)
        x_lock, p, s, ts, t_lock, nu0, w = qv[:5], qv[5:9], qv[9], qv[10], qv[11], qv[12], qv[13]
        k = qv[14:]
        x3 = rk4(model.locked, steps)(x_lock, 0, p, ts + z[0] / w)[0]
        res, t_cut = [], t_lock + ts + z[0] / w
        bounds = (np.full(1, -np.inf), np.full(1, np.inf))
    along, landed, ecef = tail(to_eci(x3, p, s, nu0), t_cut, k)
    fn = ca.Function(f"landing_design_{mode}", [z, qv], [ca.vertcat(*res, along), landed, ecef])
    return RootSolver(fn, *bounds, tol=1e-10, max_iter=20)


@dataclass(frozen=True)
class LandingDesign:
    """A landing design: the answer, the landing it gives, the miss, the solve and the sensitivities.

    ``sensitivities_km`` maps each error to its (along-track, cross-track) landing shift, km:
    ``per_100m_length``, ``per_1s_cut_time``, ``per_1pct_T2``.
    """

    mode: str
    length_m: float
    cut_delay_s: float
    landing: dict
    miss_along_km: float
    miss_cross_km: float
    solve: RootResult
    converged: bool
    reason: str
    sensitivities_km: dict

    def summary(self) -> dict:
        """Flat dict (JSON-ready)."""
        out = {"mode": self.mode, "length_m": self.length_m, "cut_delay_s": self.cut_delay_s,
               "miss_along_km": self.miss_along_km, "miss_cross_km": self.miss_cross_km,
               "status": "converged" if self.converged else "not_converged", "reason": self.reason,
               "solver_status": self.solve.status, "solver_method": self.solve.method,
               "iterations": self.solve.iterations, "residual_norm": self.solve.residual_norm,
               "wall_time_s": self.solve.wall_time_s}
        out.update({f"landing_{k}": v for k, v in self.landing.items()})
        for name, (a, c) in self.sensitivities_km.items():
            out[f"along_km_{name}"], out[f"cross_km_{name}"] = a, c
        return out


def unit(ecef) -> np.ndarray:
    """Unit vectors of ECEF rows."""
    ecef = np.atleast_2d(ecef)
    return ecef / np.linalg.norm(ecef, axis=1, keepdims=True)


def track_frame(p0, p1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(up, along, cross) unit vectors at ECEF p0, along the tangent toward p1 (a great circle)."""
    up = unit(p0)[0]
    along = unit(p1)[0] - up
    along = along - up * np.dot(along, up)
    along /= np.linalg.norm(along)
    return up, along, np.cross(up, along)


def along_cross_km(points, up, along, cross, radius) -> tuple[np.ndarray, np.ndarray]:
    """Along- and cross-track great-circle coordinates (km) of ECEF points in the frame (up, along, cross)."""
    u = unit(points)
    return (radius * np.arctan2(u @ along, u @ up) / 1e3, radius * np.arcsin(np.clip(u @ cross, -1, 1)) / 1e3)


def footprint_statistics(along, cross, radius_km: float = AIM_RADIUS_KM, seed: int = 0,
                         resamples: int = 1000) -> dict:
    """Means, 1- and 3-sigma (ddof 1) of the along- and cross-track offsets (km), their percentile-bootstrap
    95 % intervals (``resamples`` draws of ``seed``), their correlation and the fraction within
    ``radius_km`` of the aim point (the nominal landing)."""
    along, cross = np.asarray(along), np.asarray(cross)
    idx = np.random.default_rng(seed).integers(0, along.size, (resamples, along.size))
    out = {"landed": int(along.size), "radius_km": radius_km,
           "inside_radius_fraction": float(np.mean(np.hypot(along, cross) <= radius_km))}
    for name, v in (("along", along), ("cross", cross)):
        boot = v[idx].std(axis=1, ddof=1)
        sigma = float(v.std(ddof=1))
        out.update({f"{name}_mean_km": float(v.mean()), f"{name}_sigma_km": sigma,
                    f"{name}_sigma_lo_km": float(np.percentile(boot, 2.5)),
                    f"{name}_sigma_hi_km": float(np.percentile(boot, 97.5)), f"{name}_3sigma_km": 3 * sigma})
    out["along_cross_correlation"] = float(np.corrcoef(along, cross)[0, 1])
    return out


def _landing(problem, sol, setup, d=None):
    return ld.land(problem, sol, setup, d)


def aim_frame(problem, sol, setup) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The footprint's frame (:func:`track_frame`): at the nominal landing of ``sol``, along-track toward
    the landing of a 500 m longer tether (its law re-solved)."""
    probe = relay.solve_relay(problem, sol.length_m + 500.0, guess=sol, law=sol.law)
    return track_frame(_landing(problem, sol, setup).landing_ecef_m[0],
                       _landing(problem, probe, setup).landing_ecef_m[0])


def sensitivities(problem, sol, setup, frame) -> dict:
    """(along, cross) km of the landing per 100 m of L, per 1 s of cut time, per 1 % of T2 (central
    differences)."""
    up, along, cross = frame
    radius = setup.earth.equatorial_radius
    d = np.zeros((4, dp.N_PERTURBATION))
    d[0, dp.SOURCES["cut_time"][0]], d[1, dp.SOURCES["cut_time"][0]] = 0.5, -0.5
    d[2, dp.SOURCES["T2_bias"][0]], d[3, dp.SOURCES["T2_bias"][0]] = 0.005, -0.005
    pts = _landing(problem, sol, setup, d).landing_ecef_m[1:]
    plus, minus = (relay.solve_relay(problem, sol.length_m + sign * 50.0, guess=sol, law=sol.law)
                   for sign in (1, -1))
    pts = np.vstack([pts, _landing(problem, plus, setup).landing_ecef_m[:1],
                     _landing(problem, minus, setup).landing_ecef_m[:1]])
    a, c = along_cross_km(pts, up, along, cross, radius)
    return {"per_1s_cut_time": (a[0] - a[1], c[0] - c[1]), "per_1pct_T2": (a[2] - a[3], c[2] - c[3]),
            "per_100m_length": (a[4] - a[5], c[4] - c[5])}


MODES = ("length", "cut_time", "both")
"""Design variables: the tether length, the cut delay, or both (landing and entry angle on target)."""


def design(problem, setup: ld.LandingSetup, target_latitude_deg: float, target_longitude_deg: float, *,
           mode: str = "length", length_m: float = 31200.0, law: laws.TensionLaw = relay.RELAY,
           entry_target_deg: float | None = None, max_cross_track_km: float = 20.0, steps: int = 60,
           with_sensitivities: bool = True) -> LandingDesign:
    """Solve for L (``mode="length"``, from ``length_m``), the cut delay (``"cut_time"``, at ``length_m``),
    or both (``"both"``: L and the delay, so that the capsule lands on the target and enters at
    ``entry_target_deg``, default the scenario's target; started from the design-mode L of that angle).

    ``law`` is the tension law flown (its unknowns are solved with L). Refuses (ValueError) a target off
    the ground track or out of reach (module doc); a solve that does not converge is returned with
    ``converged`` False and the reason.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not (-90 <= target_latitude_deg <= 90 and np.isfinite(target_longitude_deg)):
        raise ValueError(f"target latitude must be in [-90, 90] deg and longitude finite, got "
                         f"{target_latitude_deg}, {target_longitude_deg}")
    sol = relay.solve_relay(problem, length_m, law=law)
    if not sol.converged:
        raise ValueError(f"the relay BVP at length_m = {length_m} does not converge ({sol.reason})")
    if mode == "both":
        sol = relay.design_length(problem, target_deg=entry_target_deg, guess=sol, law=law)
        if not sol.converged:
            raise ValueError(f"no tether length gives the entry target ({sol.reason})")
        length_m = sol.length_m
    nominal = _landing(problem, sol, setup)
    if nominal.status[0] != "landed":
        raise ValueError(f"the capsule cut at length_m = {length_m:.0f} does not land ({nominal.status[0]})")
    if mode == "length":
        delta = 500.0
        probe = _landing(problem, relay.solve_relay(problem, length_m + delta, guess=sol, law=law), setup)
    else:
        delta, d = 5.0, np.zeros((1, dp.N_PERTURBATION))
        d[0, dp.SOURCES["cut_time"][0]] = delta
        probe = _landing(problem, sol, setup, d)
    p0, p1 = nominal.landing_ecef_m[0], probe.landing_ecef_m[-1]
    frame = track_frame(p0, p1)
    radius = setup.earth.equatorial_radius
    target = dm.geodetic_to_ecef(np.radians(target_latitude_deg), np.radians(target_longitude_deg), 0.0,
                                 radius, setup.earth.flattening)
    t_along, t_cross = (float(v[0]) for v in along_cross_km(target, *frame, radius))
    variable = "length" if mode == "length" else "cut time"
    if abs(t_cross) > max_cross_track_km:
        raise ValueError(f"target is {t_cross:.1f} km off the ground track of the landings (at most "
                         f"{max_cross_track_km} km); it cannot be reached by changing the {variable}")
    slope = float(along_cross_km(p1, *frame, radius)[0][0]) / delta  # km per m (or per s)
    change = t_along / slope
    if mode == "length":
        lo, hi = problem.scenario.r0_m, problem.max_length()
        if not lo < length_m + change < hi:
            raise ValueError(f"target out of reach: it needs L = {length_m + change:.0f} m, outside "
                             f"({lo:.0f}, {hi:.0f}) m")
    elif abs(change) > 0.5 * sol.swing_time_s:
        raise ValueError(f"target out of reach: it needs a cut delay of {change:.0f} s, beyond half the "
                         f"swing ({0.5 * sol.swing_time_s:.0f} s)")
    n_steps = int(1.3 * nominal.steps[0]) + 200
    k = np.concatenate([dm.parameters(setup.earth, setup.capsule, 1.0 if setup.drag_on_coast else 0.0),
                        setup.options.settings(setup.capsule), unit(target)[0], frame[1],
                        [setup.orientation.earth_angle]])
    k[dm.PARAM_NAMES.index("mass")] = problem.scenario.capsule_mass_kg
    w, nz = problem.mean_motion, len(law.unknowns)
    solver = _solver(setup, mode, steps, n_steps, laws.key(law))
    if mode == "cut_time":
        x_lock = sol.trajectory["x"][sol.trajectory["lock_index"]]
        qv = np.concatenate([x_lock, problem.params, [problem.scenario.capsule_fraction, sol.swing_time_s,
                                                      sol.deployment_time_s, problem.nu0, w], k])
        res = solver.solve([change * w], qv)
        new_length, delay = length_m, float(res.z[0] / w)
    else:
        z0 = (np.append(sol.z[:nz] + sol.dz_dL[:nz] * change, (length_m + change) / relay.LENGTH_SCALE)
              if mode == "length" else np.append(sol.z[:nz], [length_m / relay.LENGTH_SCALE, change * w]))
        numbers = relay.numbers(problem, None, entry_target_deg, law)
        res = solver.solve(z0, np.concatenate([numbers, k, [problem.nu0]]))
        new_length = float(res.z[nz] * relay.LENGTH_SCALE)
        delay = float(res.z[nz + 1] / w) if mode == "both" else 0.0
    landed = bool(res.extra[0].ravel()[0] > 0)
    ok, reason = res.success and landed, "converged"
    if not res.success:
        reason = f"root solve did not converge ({res.method}: {res.status}, |res| = {res.residual_norm:.2e})"
    elif not landed:
        reason = f"the capsule does not land within {n_steps} descent steps"
    final = sol if mode == "cut_time" else relay.solve_relay(problem, new_length, guess=sol, law=law)
    if mode != "cut_time":
        ok, reason = (ok and final.converged, reason if final.converged else final.reason)
    d = np.zeros((1, dp.N_PERTURBATION))
    d[0, dp.SOURCES["cut_time"][0]] = delay
    result = _landing(problem, final, setup, d)  # row 0 the cut at the vertical, row 1 delayed
    record, point = result.record(1), result.landing_ecef_m[1]
    up_t, along_t, cross_t = track_frame(target[None, :], target[None, :] + frame[1] * 1e3)
    miss_a, miss_c = (float(v[0]) for v in along_cross_km(point, up_t, along_t, cross_t, radius))
    sens = sensitivities(problem, final, setup, frame) if with_sensitivities and ok else {}
    return LandingDesign(mode, new_length, delay, record, miss_a, miss_c, res, ok, reason, sens)
