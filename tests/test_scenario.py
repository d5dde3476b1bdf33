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


@pytest.mark.parametrize("text,match", [
    ("Vr0_m_s = true", "'Vr0_m_s' must be a number, got bool"),
    ("capsule_mass_kg = true", "'capsule_mass_kg' must be a number, got bool"),
    ('capsule_mass_kg = "15.8"', "'capsule_mass_kg' must be a number, got str"),
    ("T1_N = [0.02]", "'T1_N' must be a number, got list"),
    ("r0_m = {value = 3000}", "'r0_m' must be a number, got dict"),
    ("capsule_mass_kg = 0", "'capsule_mass_kg' = 0.0 is outside.*masses below 1 g"),
    ("base_mass_kg = 5e-324", "'base_mass_kg' = 5e-324 is outside.*masses below 1 g"),
    ("r0_m = 1e-300", "'r0_m' = 1e-300 is outside.*lengths below 1 m"),
    ("r0_m = 1" + "0" * 400, "'r0_m' = .* beyond any valid range"),
])
def test_toml_values_are_strict_numbers_with_physical_lower_bounds(tmp_path, text, match):
    f = tmp_path / "s.toml"
    f.write_text(text + "\n")
    with pytest.raises((TypeError, ValueError), match=match):
        Scenario.from_toml(f)


def test_scenario_path_must_be_a_regular_file(tmp_path):
    with pytest.raises(ValueError, match="empty string"):
        Scenario.from_toml("")
    with pytest.raises(ValueError, match="is a directory"):
        Scenario.from_toml(tmp_path)
    with pytest.raises(ValueError, match="--scenario .* does not exist"):
        Scenario.from_toml(tmp_path / "missing.toml", option="--scenario")
    with pytest.raises(ValueError, match="not a number"):
        Scenario().with_assignments(["capsule_mass_kg=true"])
