"""Output column declarations of the studies beyond the papers: missions and tension laws, the landing,
YES2 (the rest: :mod:`studies.runner.columns`)."""

from __future__ import annotations

from studies.runner.registry import Column, declare_columns, declare_study_meanings

C = Column

declare_columns(  # missions and tension laws (ocp.problems.mission, ocp.problems.laws)
    C("law", "", "the tension law flown (relay, ramp, two_stage, tabulated or a registered one)"),
    C("stage_times_s", "s", "duration of each stage of the law, in order (a JSON list)", digits=5),
    C("lock_miss_r_m", "m", "r - L at the lock, for a law that does not impose r = L", digits=3),
    C("lock_miss_V_r_m_s", "m/s", "payout rate at the lock, for a law that does not impose V_r = 0",
      digits=3),
    C("lock_miss_V_theta_rad_s", "rad/s", "swing rate at the lock, for a law that does not impose it",
      digits=3),
    C("semi_major_axis_altitude_km", "km", "base orbit's semi-major axis minus the Earth's radius", key=True),
    C("perigee_altitude_km", "km", "base orbit's perigee altitude"),
    C("apogee_altitude_km", "km", "base orbit's apogee altitude"),
)

# landing (issue 24: the Table 1 cases flown to the ground, studies/landing.py)
declare_columns(
    C("landing_latitude_deg", "deg", "geodetic latitude of the nominal landing (WGS-84)"),
    C("landing_longitude_deg", "deg", "east longitude of the nominal landing"),
    C("downrange_km", "km", "great-circle distance from the point under the cut to the landing, on the "
      "equatorial-radius sphere (Earth-fixed)", digits=5),
    C("time_from_cut_s", "s", "time from the cut to the landing", digits=5),
    C("peak_g", "g", "largest drag deceleration before the parachute's deployment (the entry's), in g0"),
    C("peak_heat_flux_W_m2", "W/m2", "largest Sutton-Graves stagnation heat flux (nose radius = the "
      "sphere's, 0.2 m)", digits=3),
    C("heat_load_J_m2", "J/m2", "Sutton-Graves heat flux integrated from the cut to the ground", digits=3),
    C("parachute_mach", "", "Mach number at the parachute's deployment", digits=3),
    C("parachute_altitude_m", "m", "geodetic altitude at the parachute's deployment", digits=4),
    C("parachute_peak_g", "g", "largest deceleration after the deployment (the opening), in g0", digits=3),
    C("impact_speed_m_s", "m/s", "speed relative to the ground at the landing", digits=3),
    *(C(f"{side}_km_{name}", "km", f"{side}-track shift of the landing {text} (central difference)",
        digits=3)
      for side in ("along", "cross")
      for name, text in (("per_100m_length", "per 100 m more tether (relay re-solved)"),
                         ("per_1s_cut_time", "per 1 s later cut"),
                         ("per_1pct_T2", "per 1 % more T2 (open-loop program)"))),
    C("landed", "", "samples that reached the ground", digits=5),
    C("not_landed", "", "samples that did not reach the ground within the step limit", digits=3),
    C("radius_km", "km", "radius around the aim point (the nominal landing)", digits=3),
    C("inside_radius_fraction", "", "fraction of the landed samples within radius_km of the aim", digits=3),
    *(C(f"{side}_{q}", "km", f"{side}-track offset from the aim: {text}", digits=3)
      for side in ("along", "cross")
      for q, text in (("mean_km", "mean"), ("sigma_km", "standard deviation (1-sigma)"),
                      ("sigma_lo_km", "1-sigma, bootstrap 95 % interval, lower end"),
                      ("sigma_hi_km", "1-sigma, bootstrap 95 % interval, upper end"),
                      ("3sigma_km", "3 x the standard deviation"))),
    C("along_cross_correlation", "", "correlation of the along- and cross-track offsets", digits=3),
)

# yes2 (studies/yes2.py: the planned and the flown YES2 deployment to the ground)
declare_columns(
    C("case", "", "planned (the mission's length) or flown (the over-deployment to 31.7 km)", key=True),
    C("lock_V_theta_rad_s", "rad/s", "swing rate at the lock (0 when the law stops at the swing's extreme)",
      digits=3),
    C("latitude_deg", "deg", "geodetic latitude of the landing (WGS-84)"),
    C("longitude_deg", "deg", "east longitude of the landing"),
    C("solve_status", "", "the root solver's own return status"),
    C("shift_km", "km", "great-circle distance from the planned to the flown landing", digits=3),
    C("along_km", "km", "the flown landing's along-track offset from the planned one", digits=3),
    C("cross_km", "km", "the flown landing's cross-track offset from the planned one", digits=3),
    C("section", "", "the mission file's section ([orbit], [scenario], ...)", key=True),
    C("key", "", "a mission-file key of that section", key=True),
    C("value", "", "its value as the mission file gives it"),
    C("chosen", "", "True where no cited source gives the value: the package's choice, with its reason"),
    C("tether", "", "massless (the paper's eq. (1)) or massive (the lumped-mass plant, models.massive)",
      key=True),
    C("hold_start_s", "s", "massive plant: time from the start of deployment when the brake hold stopped "
      "the reel"),
    C("hold_end_s", "s", "massive plant: time from the start of deployment when the hold let the reel go"),
    C("hold_length_m", "m", "massive plant: deployed (unstretched) length held by the brake hold", digits=5),
    C("hold_rate_m_s", "m/s", "massive plant: payout rate the brake hold stopped (the snatch)", digits=3),
    C("d_landing_vs_eq1_km", "km",
      "great-circle distance from the landing on the massless tether (eq. (1)) to the massive plant's",
      digits=3),
)
declare_study_meanings("yes2", status="converged: the deployment solved (massless) or flown (massive plant) "
                                      "and landed; a shift row: both of its tether's deployments did",
                       source="where the mission file's value comes from ('chosen: ...' where none does)")
declare_study_meanings(
    "closed_loop", altitude_km="Table 1's circular altitude; on a mission, its semi-major axis's altitude",
    group="nominal (1-sigma errors; Table 1's lengths or the mission's), design (the design lengths), "
          "stress (3x the errors) or clock (the clock lock)")

declare_columns(
    # fidelity (the massive tether plant, studies/fidelity.py)
    C("row", "", "which idealisation of the paper is dropped (study fidelity: ROWS)", key=True),
    C("n_beads", "", "beads of the lumped-mass tether", digits=3, key=True),
    C("axial_stiffness_N", "N", "segment axial stiffness E S", digits=3, key=True),
    C("table", "", "which convergence table the row belongs to"),
    C("entry_angle_eq1_deg", "deg", "entry angle of the relay solution on eq. (1)"),
    C("entry_speed_eq1_km_s", "km/s", "entry speed of the relay solution on eq. (1)", digits=5),
    C("d_entry_angle_vs_eq1_deg", "deg", "entry angle on the massive plant minus eq. (1)'s", digits=3),
    C("d_entry_speed_vs_eq1_m_s", "m/s", "entry speed on the massive plant minus eq. (1)'s", digits=3),
    C("d_entry_angle_vs_two_body_deg", "deg",
      "entry angle minus the massless rigid two-body limit's (row two_body_rigid)", digits=3),
    C("d_entry_angle_vs_two_body_elastic_deg", "deg",
      "entry angle minus the massless elastic line's (row two_body, the rows' own stiffness)", digits=3),
    C("deployment_time_eq1_s", "s", "deployment time of the relay solution on eq. (1)"),
    C("lock_length_m", "m", "deployed length when the line locked", digits=5),
    C("lock_rate_m_s", "m/s", "payout rate at the lock (> 0: the clock locked a moving line)", digits=3),
    C("cut_time_s", "s", "time of the cut from the start of deployment"),
    C("peak_tension_N", "N", "largest line tension of the flight (segments and just outside the deployer)"),
    C("beads_born", "", "beads active at the end", digits=3),
    C("downrange_deg", "deg", "downrange angle from the cut to the interface"),
    C("downrange_shift_km", "km",
      "interface point on the massive plant minus eq. (1)'s, along track at the interface radius (inertial)"),
    C("step_s", "s", "leapfrog step of the massive plant while the line pays out (the largest of a flight)",
      digits=3),
    C("run_time_s", "s", "wall time of the flight (compiled)", digits=2),
    C("cpu_time_s", "s", "processor time of the flight (compiled; wall time under a shared load is longer)",
      digits=2),
    C("atmosphere", "", "density model that flew: NRLMSIS 2.0 (pymsis) or the fallback table"),
    C("native", "", "the flight ran compiled C (else CasADi's virtual machine)"),
    C("swing_rate_at_lock_rad_s", "rad/s",
      "in-plane swing rate of the chord at the lock (0: the swing's extreme)", digits=3),
    C("retune", "", "the row re-tunes the relay law on the massive plant (table fidelity_retuned)", key=True),
    C("retune_status", "", "re-tune on the massive plant: converged when the scaled residual norm < 0.1"),
    C("scan", "", "the row traces the stop curve where the re-tune failed (table fidelity_retune_stop_curve)",
      key=True),
    C("paper_T2_N", "N", "T2 of the paper-tuned relay law (eq. (1))", digits=5),
    C("paper_r_n_m", "m", "switch length r_n of the paper-tuned relay law (eq. (1))", digits=5),
    C("paper_length_m", "m", "design length L of the paper-tuned relay law", digits=5),
    C("paper_law_entry_angle_deg", "deg",
      "entry angle of the paper-tuned law flown on the massive plant (row all)"),
    C("paper_law_miss_deg", "deg", "the paper-tuned law on the massive plant minus its eq. (1) entry angle",
      digits=3),
    C("retuned_T2_N", "N", "T2 re-tuned on the massive plant", digits=5),
    C("retuned_r_n_m", "m", "switch length r_n re-tuned on the massive plant", digits=5),
    C("retuned_lock_length_m", "m", "where the re-tuned law's line stops (free; the paper's L is not held)",
      digits=5),
    C("retuned_entry_angle_deg", "deg", "entry angle of the re-tuned law on the massive plant"),
    C("retuned_lock_rate_m_s", "m/s",
      "payout rate where the re-tuned law's line locked (|V_r| > 0.5 m/s: the reel's end, not a stop)",
      digits=3),
    C("retuned_swing_rate_at_lock_rad_s", "rad/s",
      "re-tune residual R_1: the chord's swing rate at the stop (0: the swing's extreme)", digits=3),
    C("retuned_entry_angle_miss_deg", "deg",
      "re-tune residual R_2: the re-tuned law's entry angle minus the target (eq. (1)'s)", digits=3),
    C("entry_angle_miss_deg", "deg", "entry angle on the massive plant minus the target (eq. (1)'s)",
      digits=3),
    C("stop_curve", "", "a point of the stop curve theta' = 0 (T2 solved for its r_n), or why it is not one"),
    C("retune_residual", "",
      "scaled residual norm of the re-tune (swing rate / 1e-5 rad/s, angle / 0.01 deg)", digits=2),
    C("retune_iterations", "", "Newton iterations of the re-tune", digits=3),
    C("retune_flights", "", "massive-plant flights the re-tune flew", digits=3),
    C("retune_time_s", "s", "wall time of the re-tune", digits=2),
    # dispersion --plant (issue 23)
    C("plant", "", "the system that flew: paper (eq. (1)) or massive (models.massive)", key=True),
    *(C(f"entry_angle_mean_ci_{end}_deg", "deg",
        f"bootstrap 95 % interval of the entry-angle mean, {end} end", digits=3) for end in ("low", "high")),
    *(C(f"corridor_fraction_ci_{end}", "", f"bootstrap 95 % interval of the corridor fraction, {end} end",
        digits=3) for end in ("low", "high")),
)
