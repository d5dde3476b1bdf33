"""Missions: everything that defines a user's case, in one validated TOML file.

A mission holds the base orbit, the scenario keys (capsule and base masses, T1, r0, Tmax, the
tether's stiffness, the entry interface: :class:`models.scenario.Scenario`), the tether length
(or design mode: the length for the target entry angle), the tension law
(:mod:`ocp.problems.laws`), the error model (:class:`ocp.problems.monte_carlo.Dispersions`) and the
Monte Carlo settings (corridor, samples, seed), with the source of every number.  Sections::

    name = "yes2"
    description = "..."
    [orbit]        altitude_km, or perigee_km and apogee_km; true_anomaly_deg, inclination_deg
    [scenario]     any scenario key (python -m studies list-keys; README "The scenario")
    [tether]       length_m, or design = true
    [law]          name = "relay" | "ramp" | "two_stage" | "tabulated" and the law's own keys
    [errors]       the 1-sigma of each error source (Dispersions' fields, units in their doc)
    [monte_carlo]  samples, seed, corridor_deg = [lo, hi]
    [descent]      after the cut: capsule_mass_kg (the body released, if not the one on the tether),
                   diameter_m, parachute, F10.7 and Ap, the orbit's node and start (ground geometry)
    [sources]      key = "where the number comes from" (or "chosen: why")

Two missions ship with the package (:data:`SHIPPED`): ``paper`` (the calibrated Table 1 scenario:
studies that sweep the paper's grid run it as before) and ``yes2`` (the YES2 flight on
Foton-M3, 2007).  A key that is not known, or out of its range, is refused (ValueError naming
the key and its valid range).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from models import descent as dm
from models.constants import G0
from models.deorbit import MAX_ALTITUDE_KM, DeorbitProblem
from models.orientation import OrbitOrientation
from models.scenario import Scenario
from ocp.problems.descent_march import DescentOptions
from ocp.problems.landing_chain import LandingSetup
from ocp.problems.laws import TensionLaw, law_from_dict
from ocp.problems.monte_carlo import Dispersions, MonteCarlo

MISSIONS_DIR = Path(__file__).resolve().parent / "missions"
SHIPPED = ("paper", "yes2")
"""The missions that ship with the package (``--mission NAME``); any other value is a file."""

CALIBRATED_MASS_KG = 15.8512
"""The capsule mass the scenario's T1_N and r0_m were calibrated for (study ``calibration``)."""


def _key(default, lo, hi, reason: str, unit: str):
    return field(default=default, metadata={"lo": lo, "hi": hi, "reason": reason, "unit": unit})


def _check(section: str, obj) -> None:
    """Every field of a mission section: a finite number within its range (None where allowed)."""
    for f in dataclasses.fields(obj):
        value, m = getattr(obj, f.name), f.metadata
        if "lo" not in m or (value is None and f.default is None):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or not m["lo"] <= value <= m["hi"]:
            raise ValueError(f"mission key '{section}.{f.name}' = {value!r} must be a number in "
                             f"[{m['lo']}, {m['hi']}] {m['unit']}".rstrip())


@dataclass(frozen=True)
class Orbit:
    """The base orbit: circular (``altitude_km``) or elliptic (``perigee_km``, ``apogee_km``), km above
    the scenario's Earth radius; the base's true anomaly at the start and the inclination, deg."""

    altitude_km: float | None = _key(None, 0.0, MAX_ALTITUDE_KM, "the circular orbit's altitude", "km")
    perigee_km: float | None = _key(None, 0.0, MAX_ALTITUDE_KM, "the elliptic orbit's perigee altitude", "km")
    apogee_km: float | None = _key(None, 0.0, MAX_ALTITUDE_KM, "the elliptic orbit's apogee altitude", "km")
    true_anomaly_deg: float = _key(0.0, -360.0, 360.0, "the paper starts at the perigee", "deg")
    inclination_deg: float = _key(0.0, 0.0, 180.0, "the paper gives none (the planar chain ignores it)",
                                  "deg")

    def __post_init__(self):
        _check("orbit", self)
        elliptic = self.perigee_km is not None or self.apogee_km is not None
        if (self.altitude_km is None) == (not elliptic) or (elliptic and None in (self.perigee_km,
                                                                                  self.apogee_km)):
            raise ValueError("mission [orbit]: give either altitude_km (circular) or both perigee_km and "
                             "apogee_km (elliptic)")
        if elliptic and self.apogee_km < self.perigee_km:
            raise ValueError(f"mission key 'orbit.apogee_km' = {self.apogee_km} must be >= 'orbit.perigee_km'"
                             f" = {self.perigee_km}")

    def problem(self, scenario: Scenario, tether: str = "rigid") -> DeorbitProblem:
        """The deorbit problem of this orbit under ``scenario``."""
        if self.altitude_km is not None:
            return DeorbitProblem.circular(scenario, self.altitude_km, tether=tether,
                                           true_anomaly_deg=self.true_anomaly_deg)
        return DeorbitProblem.elliptic(scenario, self.perigee_km, self.apogee_km, tether=tether,
                                       true_anomaly_deg=self.true_anomaly_deg)


@dataclass(frozen=True)
class Descent:
    """After the cut: the capsule that descends, its parachute, the atmosphere's solar and geomagnetic
    activity, and where the orbit lies (the planar chain's orbit placed in space)."""

    capsule_mass_kg: float | None = _key(None, 1e-3, 1e4, "None: the body on the tether descends", "kg")
    diameter_m: float = _key(0.4, 0.01, 10.0, "chosen: a 40 cm sphere like YES2's Fotino", "m")
    parachute_altitude_m: float = _key(5000.0, 0.0, 1e5, "YES2 planned its parachute at about 5 km", "m")
    parachute_cd_area_m2: float = _key(4.0, 0.0, 1e3, "chosen: about 8 m/s at sea level for 16 kg", "m^2")
    f107: float = _key(150.0, 50.0, 400.0, "chosen: a mid-cycle solar flux (NRLMSIS 2.0 input)", "sfu")
    ap: float = _key(15.0, 0.0, 400.0, "chosen: moderate geomagnetic activity", "")
    node_deg: float = _key(0.0, -360.0, 360.0, "chosen: the ascending node on the Greenwich meridian", "deg")
    argument_of_latitude_deg: float = _key(0.0, -360.0, 360.0, "chosen: deployment starts at the node",
                                           "deg")
    date: str = "2007-09-25T12:00"

    def __post_init__(self):
        _check("descent", self)

    def setup(self, inclination_deg: float):
        """The landing chain's setup (:class:`ocp.problems.landing_chain.LandingSetup`) for this orbit."""
        mass = self.capsule_mass_kg
        capsule = dm.Capsule(mass or 1.0, self.diameter_m, parachute_altitude_m=self.parachute_altitude_m,
                             parachute_cd_area_m2=self.parachute_cd_area_m2)
        atmosphere = dm.Atmosphere(f107=self.f107, f107a=self.f107, ap=self.ap, date=self.date)
        orientation = OrbitOrientation.from_deg(inclination_deg, self.node_deg, self.argument_of_latitude_deg)
        # under the canopy the drag's time constant is v_t / g (v_t: the sea-level terminal speed); RK4
        # needs h < 1.4 v_t / g to be stable: a quarter of it, at most the default 1 s
        cd_area = self.parachute_cd_area_m2 + 0.5 * capsule.area_m2
        v_t = np.sqrt(2 * (mass or 15.0) * G0 / (1.225 * cd_area)) if cd_area > 0 else np.inf
        options = DescentOptions(chute_step_s=float(min(1.0, 0.25 * v_t / G0)))
        return LandingSetup(capsule, atmosphere, orientation=orientation, options=options,
                            mass_from_tether=mass is None)


@dataclass(frozen=True)
class Mission:
    """One user's case (see module doc); ``length_m`` None is design mode.  ``paper_grid``: the
    studies that sweep the paper's cases (Table 1, its altitudes and lengths) run them."""

    name: str
    description: str
    orbit: Orbit
    scenario: Scenario
    length_m: float | None
    law: TensionLaw
    errors: Dispersions
    monte_carlo: MonteCarlo
    sources: dict
    set_keys: tuple = ()
    paper_grid: bool = False
    descent: Descent = field(default_factory=Descent)

    def problem(self, tether: str = "rigid") -> DeorbitProblem:
        """The deorbit problem of the mission's orbit and scenario."""
        return self.orbit.problem(self.scenario, tether)

    def warnings(self) -> list[str]:
        """What the user should know: calibrated keys inherited for another capsule mass."""
        s, inherited = self.scenario, [k for k in ("T1_N", "r0_m") if f"scenario.{k}" not in self.set_keys]
        if inherited and abs(s.capsule_mass_kg - CALIBRATED_MASS_KG) > 1e-9:
            return [f"{' and '.join(inherited)} were calibrated for a {CALIBRATED_MASS_KG} kg capsule, not "
                    f"{s.capsule_mass_kg:g} kg: state them, or re-solve them with --calibrate"]
        return []

    def to_dict(self) -> dict:
        """Every key, resolved (what a result echoes)."""
        return {"name": self.name, "description": self.description,
                "orbit": dataclasses.asdict(self.orbit), "scenario": self.scenario.to_dict(),
                "tether": {"length_m": self.length_m, "design": self.length_m is None},
                "law": self.law.to_dict(), "errors": dataclasses.asdict(self.errors),
                "monte_carlo": {**dataclasses.asdict(self.monte_carlo),
                                "corridor_deg": list(self.monte_carlo.corridor_deg)},
                "sources": dict(self.sources), "set_keys": list(self.set_keys), "paper_grid": self.paper_grid,
                "descent": dataclasses.asdict(self.descent)}

    def replace_scenario(self, scenario: Scenario, keys=()) -> "Mission":
        """The mission with another scenario; ``keys`` were set by the user."""
        return dataclasses.replace(self, scenario=scenario,
                                   set_keys=tuple(self.set_keys) + tuple(f"scenario.{k}" for k in keys))


SECTIONS = ("name", "description", "orbit", "scenario", "tether", "law", "errors", "monte_carlo", "descent",
            "sources", "paper_grid", "set_keys")
"""A mission file's sections and top-level keys (``set_keys``: only in a result's echo)."""


def from_dict(data: dict, base: Path | None = None, origin: str = "mission") -> Mission:
    """A mission from its parsed TOML (``base``: the folder a law's table is relative to)."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ValueError(f"{origin}: unknown section(s) or key(s) {', '.join(unknown)}; valid: "
                         f"{', '.join(SECTIONS)}")
    tables = {k: data.get(k, {}) for k in ("orbit", "scenario", "tether", "law", "errors", "monte_carlo",
                                           "descent", "sources")}
    for k, v in tables.items():
        if not isinstance(v, dict):
            raise ValueError(f"{origin}: [{k}] must be a table of key = value lines")
    orbit = _section("orbit", Orbit, tables["orbit"])
    scenario = Scenario().replace(**tables["scenario"])
    tether = dict(tables["tether"])
    design = tether.pop("design", False)
    length = tether.pop("length_m", None)
    if tether:
        raise ValueError(f"mission [tether]: unknown key(s) {', '.join(sorted(tether))}; valid: length_m, "
                         "design (the tether's material keys are scenario keys)")
    if (length is None) != bool(design):
        raise ValueError("mission [tether]: give length_m (m) or design = true, not both")
    law = law_from_dict(tables["law"] or {"name": "relay"}, base)
    errors = _section("errors", Dispersions, tables["errors"])
    mc = _section("monte_carlo", MonteCarlo, {k: tuple(v) if isinstance(v, list) else v
                                              for k, v in tables["monte_carlo"].items()})
    descent = _section("descent", Descent, tables["descent"])
    set_keys = tuple(data["set_keys"]) if "set_keys" in data else tuple(
        f"{sec}.{k}" for sec in ("orbit", "scenario", "errors", "monte_carlo", "descent")
        for k in tables[sec])
    mission = Mission(str(data.get("name", origin)), str(data.get("description", "")), orbit, scenario,
                      None if design else length, law, errors, mc, dict(tables["sources"]), set_keys,
                      bool(data.get("paper_grid", False)), descent)
    for key, what in (("r0_m", "start length"), ("capsule_mass_kg", "capsule mass")):
        sigma, value = getattr(errors, key), getattr(scenario, key)
        if 4 * sigma >= value:
            raise ValueError(f"mission key 'errors.{key}' = {sigma:g} must be below a quarter of "
                             f"'scenario.{key}' = {value:g}: a 4-sigma sample would have a non-positive "
                             f"{what}")
    problem = mission.problem()
    if length is not None:
        if isinstance(length, bool) or not isinstance(length, (int, float)):
            raise ValueError(f"mission key 'tether.length_m' must be a number, got {length!r}")
        problem.check_length(float(length))
    law.check(problem, mission.length_m)
    return mission


def _section(name: str, cls, values: dict):
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(valid))
    if unknown:
        raise ValueError(f"mission [{name}]: unknown key(s) {', '.join(unknown)}; "
                         f"valid keys: {', '.join(valid)}")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        message = str(exc)
        prefix = "" if message.startswith("mission") else f"mission [{name}]: "
        raise ValueError(prefix + message) from None


def load(name_or_path: str) -> Mission:
    """A shipped mission by name (:data:`SHIPPED`) or a mission file's path."""
    if name_or_path in SHIPPED:
        path = MISSIONS_DIR / f"{name_or_path}.toml"
    else:
        path = Path(name_or_path)
        if not str(name_or_path).strip() or not path.is_file():
            raise ValueError(f"--mission {name_or_path!r} is neither a shipped mission "
                             f"({', '.join(SHIPPED)}) nor a mission file")
    try:
        data = tomllib.loads(path.read_text())
    except UnicodeDecodeError:
        raise ValueError(f"mission file {str(path)!r} is not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"mission file {str(path)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ValueError(f"mission file {str(path)!r} cannot be read: {exc.strerror}") from None
    return from_dict(data, path.parent, origin=f"mission {os.path.basename(path)}")
