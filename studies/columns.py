"""Output column declarations: one per column (name, unit, meaning), for every study's glossary.

A study README's glossary and the LaTeX units row are generated from these
(:mod:`studies.output`, :mod:`studies.latex`); an undeclared column shows the unit
its name's suffix gives and "not declared".  Units are those of the CSV values.
"""

from __future__ import annotations

from studies.registry import Column, declare_columns

C = Column

declare_columns(
    # what every case table carries: the outcome of the solve
    C("status", "", "converged | not_converged | refused | failed (one per row)"),
    C("reason", "", "why the case has its status, in words"),
    C("solver_status", "", "the solver's own return status"),
    C("solver_method", "", "which root finder or NLP solver produced the result"),
    C("method", "", "which root finder or NLP solver produced the result"),
    C("iterations", "", "Newton or Ipopt iterations of the final solve", digits=3),
    C("residual_norm", "", "norm of the equations' residual at the solution (scaled units)", digits=2),
    C("start", "", "where the solve started: continued from a neighbour or a cold guess"),
    C("attempts", "", "solves tried before this result (1: no retry)", digits=2),
    C("wall_time_s", "s", "wall time of the final solve", digits=2),
    C("case_wall_time_s", "s", "wall time of the case, all attempts included", digits=2),
    # grid
    C("altitude_km", "km", "circular orbit altitude above the Earth's radius", key=True),
    C("length_m", "m", "tether length L", digits=5, key=True),
    C("L_m", "m", "tether length L (the paper's Table 1 value)", digits=5, key=True),
    C("L_paper_m", "m", "tether length L printed in Table 1", digits=5, key=True),
    C("L_design_m", "m", "tether length that gives the target entry angle (design mode)", digits=5),
    C("d_L_m", "m", "L_design_m - L_paper_m", digits=3),
    C("family", "", "which parameter a k family varies (T1_N or r0_m)", key=True),
    C("family_value", "", "that parameter's value (N for T1_N, m for r0_m)", key=True),
    # relay solution and entry
    C("r_n_m", "m", "deployed length at the switch from T1 to T2", digits=5),
    C("r_n_paper_m", "m", "r_n printed in Table 1", digits=5),
    C("d_r_n_m", "m", "r_n_m - r_n_paper_m", digits=3),
    C("T2_N", "N", "second-stage braking tension"),
    C("T2_paper_N", "N", "T2 printed in Table 1"),
    C("d_T2_N", "N", "T2_N - T2_paper_N", digits=3),
    C("T1_N", "N", "first-stage braking tension"),
    C("r0_m", "m", "first-stage length L_first, deployed at tension T1", digits=5),
    C("k", "", "(r_n - L_first) / (L - L_first)", digits=3),
    C("theta_K_deg", "deg", "tether deflection from the local vertical at the end of deployment"),
    C("theta_max_fit7_deg", "deg", "theta_max of the paper's fit (7) at this L"),
    C("entry_reached", "", "whether the released capsule reaches the interface altitude"),
    C("entry_angle_deg", "deg", "flight-path angle at the interface (negative: descending)"),
    C("entry_angle_paper_deg", "deg", "entry angle printed in Table 1"),
    C("d_entry_angle_deg", "deg", "entry_angle_deg - entry_angle_paper_deg", digits=3),
    C("entry_speed_km_s", "km/s", "speed at the interface", digits=5),
    C("entry_speed_paper_km_s", "km/s", "entry speed printed in Table 1", digits=5),
    C("d_entry_speed_m_s", "m/s", "entry speed minus the printed one", digits=3),
    C("d_r_n_pct", "%", "(r_n_m - r_n_paper_m) / r_n_paper_m, percent", digits=3),
    C("d_T2_pct", "%", "(T2_N - T2_paper_N) / T2_paper_N, percent", digits=3),
    C("entry_angle_read_deg", "deg", "entry angle under the scenario's reading (models.entry.EntryReading; "
      "the inertial angle unless a reading key is set)"),
    C("d_entry_angle_read_deg", "deg", "entry_angle_read_deg minus the printed angle", digits=3),
    C("d_entry_speed_read_m_s", "m/s", "entry speed under the scenario's reading minus the printed one",
      digits=3),
    C("deployment_time_s", "s", "duration of the deployment (both relay stages)"),
    C("max_deploy_tension_N", "N", "largest tension during deployment, max(T1, T2)"),
    C("max_tension_N", "N", "largest tension including the locked swing before the cut"),
    C("delta_v_m_s", "m/s", "capsule speed change relative to the base orbit at the cut", digits=3),
    C("release_altitude_km", "km", "capsule altitude at the cut"),
    # calibration
    C("start_mass_kg", "kg", "capsule mass the calibration starts from", digits=3),
    C("start_T1_N", "N", "T1 the calibration starts from", digits=3),
    C("start_r0_m", "m", "r0 the calibration starts from", digits=4),
    C("capsule_mass_kg", "kg", "capsule mass found by the calibration"),
    C("check_r_n_m", "m", "r_n of a fresh relay solve with the calibrated values", digits=5),
    C("check_T2_N", "N", "T2 of a fresh relay solve with the calibrated values", digits=5),
    C("check_theta_K_deg", "deg", "theta_K of a fresh relay solve with the calibrated values"),
    C("check_entry_angle_deg", "deg", "entry angle of the fresh relay solve with the calibrated values "
      "(not a calibration target)"),
    C("check_entry_speed_km_s", "km/s", "entry speed of that solve (not a calibration target)", digits=5),
    C("quantity", "", "the calibrated quantity (a column name, with its unit suffix)"),
    C("target", "", "its target value, in the unit of the quantity's name", digits=5),
    C("source", "", "where the target comes from in the paper"),
    C("default_scenario", "", "what the default scenario gives, in the unit of the quantity's name",
      digits=5),
    # analytic chain: three readings of the paper's formulas
    C("compared", "", "exact case converged and reached the interface, so errors are computed"),
    *(C(f"{r}_{what}", unit, f"{text} ({meaning})", digits=d)
      for r, meaning in (("printed", "R_op in (7), (8) of 1.3, fit (7)"),
                         ("release", "release radius R_op - L, fit (7)"),
                         ("release_bvp", "release radius, theta_max of the BVP"))
      for what, unit, text, d in (("entry", "", "the formula gives an entry (arccos argument <= 1)", 4),
                                  ("angle_deg", "deg", "entry angle of the formula", 4),
                                  ("speed_km_s", "km/s", "entry speed of the formula", 5),
                                  ("angle_err_deg", "deg", "formula minus exact entry angle", 3),
                                  ("speed_err_m_s", "m/s", "formula minus exact entry speed", 3))),
)
