"""Study ``landing``: the Table 1 cases to the ground, their landing footprint and sensitivities.

For each Table 1 row (Ishkov & Sheynikov 2009) at the paper's length: the relay solution's cut,
the 3-DOF descent of :mod:`models.descent` (WGS-84, J2, rotating NRLMSIS 2.0 / USSA 1976
atmosphere, a sphere's Cd(Mach), a parachute at 5 km) to the ground, the landing point and the
loads; the footprint of the open-loop dispersion samples (the errors of
:class:`ocp.problems.monte_carlo.Dispersions`, flown to the ground by
:func:`ocp.problems.landing_chain.land`); the landing's sensitivity to the length, the cut time and T2
(:func:`ocp.problems.landing_design.sensitivities`).  The paper gives no orbit orientation, capsule
size or parachute: :data:`ORIENTATION_DEG`, :data:`DIAMETER_M` and the parachute defaults of
:class:`models.descent.Capsule` are choices, stated in the README.  Time histories per landed case:
``deployment`` (the relay solution, :mod:`ocp.problems.results`) and ``descent`` (the nominal capsule
from the cut to the ground, :func:`descent_history`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from models import descent as dm
from models.deorbit import DeorbitProblem
from models.ishkov2009 import TABLE1
from models.orientation import OrbitOrientation
from models.scenario import Scenario
from ocp.problems import descent_march as dd
from ocp.problems import landing_chain as ld
from ocp.problems import landing_design as lg
from ocp.problems import mission as missions
from ocp.problems import monte_carlo as dp
from ocp.problems.relay import RELAY, design_length, solve_relay
from studies.runner.plotting import FAILED_STYLE, figure
from studies.runner.registry import StudyContext, StudyOutput, case_command, converged, study, time_histories

SEED = 20092
"""Seed of the footprint samples (the study is reproducible bit for bit)."""
ORIENTATION_DEG = (62.9, 0.0, 0.0, 0.0)
"""(inclination, node, argument of latitude at the start of deployment, Earth angle then), deg: a
choice (about Foton-M3's inclination; the rest zero)."""
DIAMETER_M = 0.4
"""Capsule diameter, m: a choice (YES2's Fotino sphere); the mass is the scenario's."""
RADIUS_KM = lg.AIM_RADIUS_KM  # the footprints' radius around the aim point (the nominal landing), km
BOOTSTRAP = 1000
"""Bootstrap resamples of the sigmas' 95 % intervals."""


def setup_for(scen: Scenario, orientation_deg=ORIENTATION_DEG, diameter_m=DIAMETER_M,
              parachute_altitude_m=5000.0, f107=150.0, ap=15.0) -> ld.LandingSetup:
    """The study's landing setup for a scenario (its capsule mass; the choices above by default)."""
    capsule = dm.Capsule(scen.capsule_mass_kg, diameter_m, parachute_altitude_m=parachute_altitude_m)
    return ld.LandingSetup(capsule,
                           atmosphere=dm.Atmosphere(f107=f107, f107a=f107, ap=ap),
                           orientation=OrbitOrientation.from_deg(*orientation_deg))


def _landing_case(scenario: dict, case: dict) -> dict:
    """One Table 1 row, or a user's mission (``case["mission"]``: its orbit, law, length or design,
    errors and descent): nominal landing, footprint samples (along, cross km), sensitivities."""
    if "mission" in case:
        mission = missions.from_dict(case["mission"])
        problem, law, errors = mission.problem(), mission.law, mission.errors
        setup = mission.descent.setup(mission.orbit.inclination_deg)
        length = mission.length_m
    else:
        scen = Scenario(**scenario)
        problem, law, errors, setup = DeorbitProblem.circular(scen, case["altitude_km"]), RELAY, \
            dp.Dispersions(), setup_for(scen)
        length = case["length_m"]
    sol = design_length(problem, law=law) if length is None else solve_relay(problem, length, law=law)
    if not sol.converged:
        return {**case, "status": "not_converged", "reason": f"relay BVP: {sol.reason}"}
    d = dp.sample(case["samples"], case["seed"], case["case_index"], errors)
    res = ld.land(problem, sol, setup, d)
    nominal = res.record(0)
    if nominal["status"] != "landed":
        return {**case, "status": "not_converged", "reason": f"nominal descent: {nominal['status']}"}
    probe = ld.land(problem, solve_relay(problem, sol.length_m + 500.0, guess=sol, law=law), setup)
    frame = lg.track_frame(res.landing_ecef_m[0], probe.landing_ecef_m[0])
    along, cross = lg.along_cross_km(res.landing_ecef_m[1:], *frame, setup.earth.equatorial_radius)
    sens = lg.sensitivities(problem, sol, setup, frame)
    return {**case, "status": "converged", "reason": "converged", "nominal": nominal,
            "altitude_km": case.get("altitude_km", (problem.orbit.semi_major_axis
                                                    - problem.scenario.earth_radius) / 1e3),
            "length_m": sol.length_m,
            "sample_status": res.status[1:].tolist(), "along_km": along.tolist(), "cross_km": cross.tolist(),
            "latitude_deg": res.latitude_deg[1:].tolist(), "longitude_deg": res.longitude_deg[1:].tolist(),
            "frame": [v.tolist() for v in frame],
            "sensitivities_km": {k: [float(x) for x in v] for k, v in sens.items()},
            "timeseries": {**time_histories(deployment=sol), "descent": descent_history(problem, sol, setup)},
            "entry_angle_deg": sol.entry.flight_path_angle_deg, "descent_wall_time_s":
                res.wall_time_s, "solver_status": sol.solve.status, "iterations": sol.solve.iterations,
            "residual_norm": sol.solve.residual_norm}


DESCENT_UNITS = {"t_s": "s", "altitude_m": "m", "latitude_deg": "deg", "longitude_deg": "deg",
                 "air_speed_m_s": "m/s", "heat_load_J_m2": "J/m^2"}
"""Columns of a nominal descent's time history and their units."""


def descent_history(problem, sol, setup: ld.LandingSetup, every: int = 20) -> dict:
    """The nominal capsule from the cut to the ground as a time-history record (:data:`DESCENT_UNITS`):
    the cut of the open-loop chain (:func:`ocp.problems.monte_carlo.run_chain`, unperturbed: the cut
    that :func:`ocp.problems.landing_chain.land` lands) marched by
    :func:`ocp.problems.descent_march.trajectory`, every ``every``-th step (about one row per 200 s on
    the coast, denser below the interface; the last row one chunk before the ground).  ``t_s`` from
    the start of deployment; the geodetic altitude and latitude and the east longitude on the
    ellipsoid; the speed relative to the co-rotating atmosphere ``|v - omega e_z x r|``; the
    Sutton-Graves heat load.  The descending mass is the tether's capsule (1 / (M2 s)) unless the setup
    says otherwise, as in :func:`ocp.problems.landing_chain.land_cut_states`."""
    cut = dp.run_chain(problem.model, np.zeros((1, dp.N_PERTURBATION)), dp.nominal_vector(problem, sol, 60),
                       60, law=sol.law)
    x_cut, p, s, t_cut = (np.asarray(cut[k])[0] for k in ("x_cut", "p", "s", "t_cut"))
    eci0 = np.asarray(ld.cut_to_eci(setup.orientation)(x_cut, p, s, problem.nu0)).ravel()
    mass = 1.0 / (p[3] * s) if setup.mass_from_tether else setup.capsule.mass_kg
    eci = dd.trajectory(eci0, ld.descent_parameters(setup, mass)[0], setup.capsule, setup.atmosphere,
                        setup.options, every)
    earth, t = setup.earth, t_cut + eci[:, dm.X_T]
    ecef = setup.orientation.to_ecef(eci[:, dm.X_R], t, earth.rotation)
    lat, alt = dm.geodetic(*ecef.T, earth.equatorial_radius, earth.flattening)
    air = eci[:, dm.X_V] - earth.rotation * np.cross([0.0, 0.0, 1.0], eci[:, dm.X_R])
    columns = {"t_s": t, "altitude_m": alt, "latitude_deg": np.degrees(lat),
               "longitude_deg": np.degrees(np.arctan2(ecef[:, 1], ecef[:, 0])),
               "air_speed_m_s": np.linalg.norm(air, axis=1), "heat_load_J_m2": eci[:, dm.X_Q]}
    return {"columns": {k: np.asarray(v, dtype=float).tolist() for k, v in columns.items()},
            "units": DESCENT_UNITS}


NOMINAL_KEYS = ("latitude_deg", "longitude_deg", "downrange_km", "time_from_cut_s", "peak_g",
                "peak_heat_flux_W_m2", "heat_load_J_m2", "parachute_mach", "parachute_altitude_m",
                "parachute_peak_g", "impact_speed_m_s")


def _ellipse(rec, st, scale):
    """Lon/lat (deg) of the ``scale``-sigma covariance ellipse of the samples around their mean."""
    along, cross = np.asarray(rec["along_km"]), np.asarray(rec["cross_km"])
    cov = np.cov(np.vstack([along, cross]))
    vals, vecs = np.linalg.eigh(cov)
    phi = np.linspace(0, 2 * np.pi, 181)
    pts = (vecs @ (np.sqrt(vals)[:, None] * np.vstack([np.cos(phi), np.sin(phi)]))) * scale
    pts += np.array([[st["along_mean_km"]], [st["cross_mean_km"]]])
    up, al, cr = (np.asarray(v) for v in rec["frame"])
    radius = dm.WGS84_A / 1e3
    a, c = pts[0] / radius, pts[1] / radius
    u = np.cos(a)[:, None] * np.cos(c)[:, None] * up + np.sin(a)[:, None] * al + np.sin(c)[:, None] * cr
    lat, _ = dm.geodetic(*(dm.WGS84_A * u.T), dm.WGS84_A, dm.WGS84_F)  # geodetic, as the landings
    return np.degrees(np.arctan2(u[:, 1], u[:, 0])), np.degrees(lat)


def _ellipse_km(rec, st, scale):
    """Along/cross (km) of the ``scale``-sigma covariance ellipse around the samples' mean."""
    cov = np.cov(np.vstack([rec["along_km"], rec["cross_km"]]))
    vals, vecs = np.linalg.eigh(cov)
    phi = np.linspace(0, 2 * np.pi, 181)
    pts = (vecs @ (np.sqrt(vals)[:, None] * np.vstack([np.cos(phi), np.sin(phi)]))) * scale
    return pts[0] + st["along_mean_km"], pts[1] + st["cross_mean_km"]


def _title(rec: dict) -> str:
    """A panel's title: the case's orbit altitude and length (a design case's length once solved)."""
    length = rec.get("length_m")
    altitude = rec.get("altitude_km", float("nan"))
    return f"{altitude:.0f} km, " + (f"L = {length:.0f} m" if length else "L designed")


def _panels(n: int):
    """A figure of ``n`` case panels and one for the legend, three to a row."""
    rows, cols = -(-(n + 1) // 3), min(n + 1, 3)
    return figure(rows, cols, width=13 * cols / 3, height=2.1 * rows)


def _figure_km(records, stats):
    """Along- and cross-track offsets from the aim point, km (the cross-track axis magnified)."""
    fig, flat = _panels(len(records))
    for ax, rec, st in zip(flat, records, stats):
        title = _title(rec)
        if not converged(rec):
            ax.plot([0.5], [0.5], transform=ax.transAxes, **FAILED_STYLE)
            ax.set_title(f"{title}: {rec['status']}")
            continue
        ax.plot(rec["along_km"], rec["cross_km"], ".", ms=2, color="tab:blue", label="landings")
        for scale, style in ((1, "-"), (3, "--")):
            ax.plot(*_ellipse_km(rec, st, scale), style, color="k", lw=1, label=f"{scale}-sigma ellipse")
        circle = np.linspace(0, 2 * np.pi, 181)
        ax.plot(RADIUS_KM * np.cos(circle), RADIUS_KM * np.sin(circle), color="tab:green", lw=1,
                label=f"{RADIUS_KM:.0f} km of the aim")
        ax.plot([0], [0], "*", color="tab:red", ms=10, label="aim (nominal)")
        ax.set(xlabel="along-track, km", ylabel="cross-track, km",
               title=f"{title}\n{st['inside_radius_fraction']:.2f} within {RADIUS_KM:.0f} km")
        ax.grid(alpha=0.3)
    handles, labels = flat[0].get_legend_handles_labels()
    for ax in flat[len(records):]:
        ax.axis("off")
    if handles:
        flat[-1].legend(handles, labels, loc="center")
    return fig


def _figure(records, stats):
    fig, flat = _panels(len(records))
    for ax, rec, st in zip(flat, records, stats):
        title = _title(rec)
        if not converged(rec):
            ax.plot([0.5], [0.5], transform=ax.transAxes, **FAILED_STYLE)
            ax.set_title(f"{title}: {rec['status']}")
            continue
        track = rec["timeseries"]["descent"]["columns"]
        ax.plot(track["longitude_deg"], track["latitude_deg"], color="0.5", lw=4, alpha=0.4,
                label="nominal ground track")
        ax.plot(rec["longitude_deg"], rec["latitude_deg"], ".", ms=2, color="tab:blue",
                label=f"landings ({st['landed']})")
        for scale, style in ((1, "-"), (3, "--")):
            lon, lat = _ellipse(rec, st, scale)
            ax.plot(lon, lat, style, color="k", lw=1, label=f"{scale}-sigma ellipse")
        nom = rec["nominal"]
        ax.plot(nom["longitude_deg"], nom["latitude_deg"], "*", color="tab:red", ms=10, label="nominal")
        lon = np.asarray(rec["longitude_deg"])
        lat = np.asarray(rec["latitude_deg"])
        ax.set_xlim(np.nanmin(lon) - 1, np.nanmax(lon) + 1)
        ax.set_ylim(np.nanmin(lat) - 1, np.nanmax(lat) + 1)
        ax.set(xlabel="longitude, deg", ylabel="geodetic latitude, deg", title=title)
        ax.grid(alpha=0.3)
    handles, labels = flat[0].get_legend_handles_labels()
    for ax in flat[len(records):]:
        ax.axis("off")
    if handles:
        flat[-1].legend(handles, labels, loc="center")
    return fig


@study("landing", "To the ground: landing point, loads, footprint and sensitivities of the Table 1 cases",
       "Ishkov & Sheynikov 2009, Table 1 cases flown to the ground (beyond the paper)",
       lowest_orbit_km=float(TABLE1.altitude_km.min()))
def landing(ctx: StudyContext) -> StudyOutput:
    n = 200 if ctx.quick else 1000
    if ctx.mission is not None and not ctx.mission.paper_grid:  # the user's mission, its own setup
        m = ctx.mission
        cases = [{"mission": m.to_dict(), "samples": min(n, m.monte_carlo.samples),
                  "seed": m.monte_carlo.seed, "case_index": 0}]
    else:
        cases = [{"altitude_km": float(r.altitude_km), "length_m": float(r.length_m), "samples": n,
                  "seed": SEED, "case_index": i} for i, r in enumerate(TABLE1.itertuples())]
    records = ctx.map(_landing_case, cases, desc="landing")
    rows, foot, stats = [], [], []
    for case, rec in zip(cases, records):
        base = {"altitude_km": rec.get("altitude_km", case.get("altitude_km")),
                "length_m": rec.get("length_m", case.get("length_m"))}
        if not converged(rec):
            outcome = {"status": rec.get("status", "failed"), "reason": rec.get("reason", "failed")}
            rows.append({**base, **outcome})
            foot.append({**base, **outcome})
            stats.append({})
            continue
        ok = np.asarray(rec["sample_status"]) == "landed"
        st = lg.footprint_statistics(np.asarray(rec["along_km"])[ok], np.asarray(rec["cross_km"])[ok],
                                     seed=SEED, resamples=BOOTSTRAP)
        stats.append(st)
        sens = {f"{side}_km_{k}": v[j] for k, v in rec["sensitivities_km"].items()
                for j, side in enumerate(("along", "cross"))}
        rows.append({**base, "entry_angle_deg": rec["entry_angle_deg"],
                     **{f"landing_{k}" if k in ("latitude_deg", "longitude_deg") else k: rec["nominal"][k]
                        for k in NOMINAL_KEYS}, **sens, "status": "converged", "reason": "converged"})
        foot.append({**base, "samples": rec["samples"], **st, "not_landed": int((~ok).sum()),
                     "status": "converged", "reason": "converged"})
    table, footprint = pd.DataFrame(rows), pd.DataFrame(foot)
    good = footprint[converged(footprint)]
    if ctx.mission is not None and not ctx.mission.paper_grid:
        m = ctx.mission
        lines = [f"Mission {m.name!r} (law {m.law.name}): its orbit (inclination "
                 f"{m.orbit.inclination_deg} deg), length, errors and descent section ({m.descent}); "
                 "WGS-84 with J2, rotating NRLMSIS 2.0 over USSA 1976, sphere Cd(Mach), Sutton-Graves."]
    else:
        lines = ["Descent: WGS-84 with J2, rotating NRLMSIS 2.0 (F10.7 = 150, Ap = 15, 2007-09-26) over "
                 f"USSA 1976; capsule of the scenario's mass, diameter {DIAMETER_M} m (a choice), sphere "
                 "Cd(Mach), Sutton-Graves at the sphere's radius, parachute C_D A = 4 m^2 at 5 km (choices); "
                 f"orbit inclination {ORIENTATION_DEG[0]} deg, node, argument of latitude and Earth angle at "
                 "the start 0 (choices)."]
    lines += [f"Footprint: {cases[0]['samples']} open-loop dispersion samples per case (1-sigma errors "
             f"{'of the mission' if 'mission' in cases[0] else 'of ocp.problems.monte_carlo'}, seed "
             f"{cases[0]['seed']}); along- and cross-track great-circle offsets from the nominal landing, "
             f"95 % bootstrap intervals on the sigmas ({BOOTSTRAP} resamples); fraction within "
             f"{RADIUS_KM:.0f} km of the aim."]
    verdict, key_numbers = f"{len(good)}/{len(footprint)} cases landed", []
    if len(good):
        worst = good.loc[good.along_sigma_km.idxmax()]
        lines.append("Along-track 1-sigma per case: " + ", ".join(
            f"{a:.0f} km: {s:.0f} km [{lo:.0f}, {hi:.0f}], cross {c:.2f} km" for a, s, lo, hi, c in
            zip(good.altitude_km, good.along_sigma_km, good.along_sigma_lo_km, good.along_sigma_hi_km,
                good.cross_sigma_km)) + ".")
        ok = table[converged(table)]
        def listed(values, fmt=".1f"):
            return ", ".join(f"{v:{fmt}}" for v in values)

        lines.append(f"Nominal peak deceleration {listed(ok.peak_g, '.2f')} g; along-track landing shift "
                     f"per 100 m of L {listed(ok.along_km_per_100m_length)} km; per 1 s of cut time "
                     f"{listed(ok.along_km_per_1s_cut_time)} km; per 1 % of T2 "
                     f"{listed(ok.along_km_per_1pct_T2)} km.")
        verdict = (f"{len(good)}/{len(footprint)} cases landed; along-track 1-sigma "
                   f"{good.along_sigma_km.min():.0f}-{good.along_sigma_km.max():.0f} km, cross-track at most "
                   f"{good.cross_sigma_km.max():.2f} km; within {RADIUS_KM:.0f} km: "
                   f"{good.inside_radius_fraction.min():.3f}-{good.inside_radius_fraction.max():.3f}")
        key_numbers = [("largest along-track 1-sigma", f"{worst.along_sigma_km:.0f} km "
                        f"({worst.altitude_km:.0f} km orbit)", "not studied"),
                       ("largest nominal peak deceleration", f"{ok.peak_g.max():.2f} g", "not studied")]
    bulky = ("along_km", "cross_km", "latitude_deg", "longitude_deg", "sample_status", "frame")
    manifest = [{k: v for k, v in r.items() if k not in bulky} for r in records]
    return StudyOutput(tables={"landing": table, "landing_footprint": footprint},
                       figures={"landing_footprint": _figure(records, stats),
                                "landing_footprint_km": _figure_km(records, stats)}, cases=manifest,
                       summary="\n".join(lines), verdict=verdict, key_numbers=key_numbers)


def _landing_arguments(parser) -> None:
    parser.add_argument("--altitude-km", type=float, required=True, help="circular orbit altitude, km")
    parser.add_argument("--length-m", type=float, required=True,
                        help="tether length L, m (the start of the design with a target)")
    parser.add_argument("--target-lat-deg", type=float, help="design: target geodetic latitude, deg")
    parser.add_argument("--target-lon-deg", type=float, help="design: target longitude, deg")
    parser.add_argument("--mode", choices=lg.MODES, default="length",
                        help="design: solve for the tether length (default), the cut delay, or both "
                             "(then the entry angle is held on the scenario's target too)")
    parser.add_argument("--inclination-deg", type=float, default=ORIENTATION_DEG[0])
    parser.add_argument("--node-deg", type=float, default=0.0, help="longitude of the ascending node, deg")
    parser.add_argument("--argument-of-latitude-deg", type=float, default=0.0,
                        help="the base's argument of latitude at the start of deployment, deg")
    parser.add_argument("--earth-angle-deg", type=float, default=0.0,
                        help="Earth rotation angle at the start of deployment, deg")
    parser.add_argument("--diameter-m", type=float, default=DIAMETER_M, help="capsule diameter, m")
    parser.add_argument("--parachute-altitude-m", type=float, default=5000.0)
    parser.add_argument("--f107", type=float, default=150.0, help="F10.7 (daily and 81-day mean), sfu")
    parser.add_argument("--ap", type=float, default=15.0, help="daily Ap")


@case_command("landing", "relay solution, cut, descent to the ground; with a target, the landing design",
              _landing_arguments)
def case_landing(args, scenario: Scenario) -> dict:
    if (args.target_lat_deg is None) != (args.target_lon_deg is None):
        raise ValueError("give both --target-lat-deg and --target-lon-deg, or neither")
    problem = DeorbitProblem.circular(scenario, args.altitude_km)
    problem.check_length(args.length_m)
    setup = setup_for(scenario, (args.inclination_deg, args.node_deg, args.argument_of_latitude_deg,
                                 args.earth_angle_deg), args.diameter_m, args.parachute_altitude_m,
                      args.f107, args.ap)
    if args.target_lat_deg is not None:
        return lg.design(problem, setup, args.target_lat_deg, args.target_lon_deg, mode=args.mode,
                         length_m=args.length_m).summary()
    sol = solve_relay(problem, args.length_m)
    if not sol.converged:
        return {"status": "not_converged", "reason": f"relay BVP: {sol.reason}"}
    rec = ld.land(problem, sol, setup).record(0)
    landed = rec.pop("status")
    return {**rec, "landing": landed, "status": "converged" if landed == "landed" else "not_converged",
            "reason": "converged" if landed == "landed" else f"the descent did not land ({landed})",
            "length_m": sol.length_m, "entry_angle_deg": sol.entry.flight_path_angle_deg}
