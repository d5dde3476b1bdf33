"""``case deorbit``: one orbit, one tether length (or design mode) and the mission's tension law.

The case's orbit and length come from the command line, or from the mission (``--mission``) where
none is given; ``--plant massive`` flies the paper-designed relay program on the massive tether too
(:mod:`ocp.problems.massive_flight`) and reports it beside the paper model's numbers.
"""

from __future__ import annotations

from models.deorbit import DeorbitProblem
from models.scenario import Scenario
from ocp.problems.relay import RelaySolution, base_at_lock_and_cut, design_length, options_for, solve_relay
from studies.runner.registry import case_command


def _deorbit_arguments(parser) -> None:
    orbit = parser.add_argument_group("base orbit (default: the mission's): --altitude-km, or --perigee-km "
                                      "with --apogee-km")
    orbit.add_argument("--altitude-km", type=float, help="circular orbit altitude, km")
    orbit.add_argument("--perigee-km", type=float, help="elliptic orbit perigee altitude, km")
    orbit.add_argument("--apogee-km", type=float, help="elliptic orbit apogee altitude, km")
    orbit.add_argument("--true-anomaly-deg", type=float, default=None,
                       help="true anomaly of the base at the start of deployment, deg "
                            "(default the mission's)")
    parser.add_argument("--tether", choices=("rigid", "elastic"), default="rigid",
                        help="rigid (default) or elastic tether of eq. (1)")
    parser.add_argument("--plant", choices=("paper", "massive"), default="paper",
                        help="what flies the law: the paper's model (default) or the massive tether "
                             "(0.5 mm Dyneema, drag, J2; the law stays designed on the paper's model)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--length-m", type=float, help="tether length L, m (default the mission's)")
    group.add_argument("--design", action="store_true",
                       help="solve for L that gives the scenario's target entry angle")


def mission_problem(args, scenario: Scenario) -> tuple[DeorbitProblem, float | None]:
    """The problem and length (None: design mode) of a case command: its orbit and length options,
    or the mission's (``args.mission``) where none is given on the command line."""
    mission = args.mission
    elliptic = args.perigee_km is not None or args.apogee_km is not None
    if args.altitude_km is not None and elliptic or (elliptic and None in (args.perigee_km, args.apogee_km)):
        raise ValueError("give either --altitude-km (circular orbit) or both --perigee-km and --apogee-km")
    anomaly = mission.orbit.true_anomaly_deg if args.true_anomaly_deg is None else args.true_anomaly_deg
    if elliptic:
        problem = DeorbitProblem.elliptic(scenario, args.perigee_km, args.apogee_km,
                                          true_anomaly_deg=anomaly, tether=args.tether)
    elif args.altitude_km is not None:
        problem = DeorbitProblem.circular(scenario, args.altitude_km, tether=args.tether,
                                          true_anomaly_deg=anomaly)
    else:
        problem = mission.orbit.problem(scenario, args.tether)
    given = args.design or args.length_m is not None
    return problem, (None if args.design else args.length_m) if given else mission.length_m


@case_command("deorbit", "the tension law's BVP, swing, cut and entry for one orbit and tether length",
              _deorbit_arguments)
def case_deorbit(args, scenario: Scenario) -> dict:
    problem, length_m = mission_problem(args, scenario)
    law = args.mission.law
    if length_m is None:
        sol = design_length(problem, law=law, options=options_for(problem.model))
    else:
        sol = solve_relay(problem, length_m, law=law, options=options_for(problem.model))
    record = {**sol.summary(), **problem.orbit_altitudes_km(), **base_at_lock_and_cut(problem, sol),
              "tether": args.tether, "law": law.name, "plant": args.plant}
    return record | (_on_massive_plant(problem, sol, args.mission) if args.plant == "massive" else {})




def _on_massive_plant(problem: DeorbitProblem, sol: RelaySolution, mission) -> dict:
    """The paper-designed relay program flown on the massive plant: its numbers as ``plant_*`` keys, and
    the case's status only if both flights converged."""
    from models.massive import PlantOptions
    from ocp.problems.massive_dispersion import PLANT
    from ocp.problems.massive_flight import fly, relay_schedule

    if sol.law.name not in ("relay", "two_stage"):
        raise ValueError(f"--plant massive flies the relay and the two-stage law (T1 to r_n then T2, with "
                         f"one brake hold at most), got law {sol.law.name!r}")
    if not sol.converged:
        return {"plant_status": "not_converged", "plant_reason": "the paper-model solution did not converge"}
    flight = fly(problem, relay_schedule(sol), PlantOptions(**PLANT,
                                                             inclination_deg=mission.orbit.inclination_deg))
    out = {f"plant_{k}": v for k, v in flight.summary().items()}
    out["plant_d_entry_angle_deg"] = out["plant_entry_angle_deg"] - sol.entry.flight_path_angle_deg
    if flight.status != "converged":
        out.update(status="not_converged", reason=f"massive plant: {flight.reason}")
    return out
