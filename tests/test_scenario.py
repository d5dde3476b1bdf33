"""Scenario validation, files and overrides (models/scenario.py)."""

import pytest

from models.scenario import Scenario


def test_defaults_valid_and_documented():
    s = Scenario()
    assert set(Scenario.reasons()) == set(Scenario.keys())
    assert all(len(r) > 20 for r in Scenario.reasons().values())
    assert s.interface_radius == pytest.approx((6378.137 + 120.0) * 1e3)


@pytest.mark.parametrize("key,value,match", [
    ("capsule_mass_kg", -1.0, "capsule_mass_kg.*valid range"),
    ("base_mass_kg", 0.0, "base_mass_kg"),
    ("Tmax_N", 0.01, "Tmax_N.*T1_N"),
    ("earth_radius_km", float("nan"), "earth_radius_km"),
    ("entry_angle_target_deg", 1.0, "entry_angle_target_deg"),
])
def test_bad_values_refused(key, value, match):
    with pytest.raises(ValueError, match=match):
        Scenario().replace(**{key: value})


def test_unknown_key_refused():
    with pytest.raises(ValueError, match="unknown scenario key.*bogus"):
        Scenario().replace(bogus=1.0)


def test_toml_and_assignments(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("capsule_mass_kg = 20.0\nT1_N = 0.05\n")
    s = Scenario.from_toml(f).with_assignments(["r0_m=4000"])
    assert (s.capsule_mass_kg, s.T1_N, s.r0_m) == (20.0, 0.05, 4000.0)
    with pytest.raises(ValueError, match="key=value"):
        s.with_assignments(["r0_m"])
    with pytest.raises(ValueError, match="not a number"):
        s.with_assignments(["r0_m=abc"])
    with pytest.raises(ValueError, match="does not exist"):
        Scenario.from_toml(tmp_path / "missing.toml")
    f.write_text("capsule_mass_kg = \n")
    with pytest.raises(ValueError, match="not valid TOML"):
        Scenario.from_toml(f)
