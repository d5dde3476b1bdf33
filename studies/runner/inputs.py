"""A command's inputs: the mission, the scenario keys given on the command line, ``--law``,
``--calibrate`` and ``--from-json`` (the ``case`` JSON's echo, re-run).

A scenario key a command does not use is refused, naming the key and the keys it uses; a capsule
mass other than the one T1 and r0 were calibrated for, with T1 and r0 not stated, is warned about; an
entry interface not below every base orbit the studies fly is refused before any study runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from models.scenario import Scenario


def scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every run and case command takes: the mission, its law, the scenario keys."""
    parser.add_argument("--mission", metavar="NAME|FILE", default=None,
                        help="the case: a shipped mission (paper, yes2) or a mission TOML file "
                             "(default paper)")
    parser.add_argument("--law", metavar="NAME", default=None,
                        help="replace the mission's tension law by this one, with its defaults (relay, ramp, "
                             "two_stage)")
    parser.add_argument("--calibrate", action="store_true",
                        help="re-solve T1_N and r0_m for the mission's capsule mass (Table 1's 400 km row)")
    parser.add_argument("--scenario", metavar="FILE", help="TOML file of scenario keys")
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the traceback of an error")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        help="override one scenario key (repeatable)")


def resolve_mission(args, keys: frozenset, user: str):
    """The mission of ``--mission`` with ``--scenario`` and ``--set`` applied (and ``--calibrate``);
    a scenario key that ``user`` (the command) does not use is refused, naming both."""
    from ocp.problems import mission as missions

    mission = missions.load(args.mission or "paper")
    changes = {}
    if args.scenario is not None:
        from_file = Scenario.from_toml(args.scenario, option="--scenario")
        changes = {k: v for k, v in from_file.to_dict().items() if v != getattr(Scenario(), k)}
    scenario = mission.scenario.replace(**changes).with_assignments(args.set)
    given = set(changes) | {item.partition("=")[0].strip() for item in args.set}
    unused = sorted(given - keys)
    if unused:
        raise ValueError(f"scenario key(s) {', '.join(unused)} not used by {user} (it uses: "
                         f"{', '.join(sorted(keys))})")
    mission = mission.replace_scenario(scenario, sorted(given))
    if args.law:
        from ocp.problems.laws import law_from_dict

        mission = dataclasses.replace(mission, law=law_from_dict({"name": args.law}),
                                      set_keys=mission.set_keys + ("law.name",))
    if args.calibrate:
        from ocp.problems.calibration import for_capsule_mass

        cal = for_capsule_mass(mission.scenario)
        if not cal.success:
            raise ValueError(f"--calibrate: no physical T1_N and r0_m for capsule_mass_kg = "
                             f"{scenario.capsule_mass_kg:g}: {cal.reason}")
        mission = mission.replace_scenario(scenario.replace(T1_N=cal.T1_N, r0_m=cal.r0_m), ["T1_N", "r0_m"])
    for line in mission.warnings():
        print(f"warning: {line}", file=sys.stderr)
    return mission


def check_interface(studies, mission) -> None:
    """Refuse, before any study runs, an entry interface that is not below every base orbit the studies
    fly: a study's paper grid (:attr:`Study.lowest_orbit_km`) or, for a user's mission, its own orbit."""
    if not mission.paper_grid and any(not st.paper_only and st.keys for st in studies):
        mission.problem()  # the mission's orbit against its interface: a ValueError naming both keys
    grids = [st for st in studies if st.lowest_orbit_km is not None and (mission.paper_grid or st.paper_only)]
    interface_km = mission.scenario.interface_altitude_km
    low = [st for st in grids if not interface_km < st.lowest_orbit_km]
    if low:
        lowest = min(st.lowest_orbit_km for st in low)
        raise ValueError(f"scenario key interface_altitude_km = {interface_km:g} km must be below the lowest "
                         f"base orbit the studies fly ({lowest:g} km: "
                         f"{', '.join(f'{st.name} {st.lowest_orbit_km:g} km' for st in low)}); valid range "
                         f"0 < interface_altitude_km < {lowest:g} km, or run studies with higher grids")


def from_json(args):
    """The arguments and mission that a ``case`` JSON file echoes (its ``inputs``), for a re-run."""
    from ocp.problems import mission as missions

    path = args.from_json
    try:
        inputs = json.loads(Path(path).read_text())["inputs"]
        stored, mission = dict(inputs["arguments"]), inputs["mission"]
    except OSError as exc:
        raise ValueError(f"--from-json {path!r} cannot be read: {exc.strerror}") from None
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"--from-json {path!r} is not the JSON of a 'case' command (no 'inputs' with "
                         "'arguments' and 'mission')") from None
    if inputs.get("command") != args.case_name:
        raise ValueError(f"--from-json {path!r} echoes 'case {inputs.get('command')}', "
                         f"not 'case {args.case_name}'")
    resolved = argparse.Namespace(**{**stored, "case_name": args.case_name, "command": "case"})
    resolved.mission = missions.from_dict(mission, origin=f"--from-json {path}")
    resolved.inputs = {"command": args.case_name, "arguments": stored, "from_json": str(path)}
    return resolved
