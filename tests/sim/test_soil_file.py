"""Soil files (sim.soil_file): `archimede soil show` round trip, every field checked by name,
and a soil file driving the simulation."""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.cli import main as archimede
from sim.soil_file import NUMBERS, SoilFileError, load_soil_file, parse_soil, soil_toml
from sim.soils import SOILS, Soil

GOOD = """
name = "sandbox"
label = "our sandbox"
deformable = true
contact_friction = 0.8
cohesion = 250
friction_angle_deg = 35.0
shear_modulus = 0.012
sinkage = 0.008
rolling_resistance = 0.04
strength_cv = 0.0
variability_length = 0.2
"""


def _without(key: str) -> str:
    return "\n".join(line for line in GOOD.splitlines() if not line.startswith(f"{key} "))


def _with(key: str, value: str) -> str:
    return "\n".join(f"{key} = {value}" if line.startswith(f"{key} ") else line for line in GOOD.splitlines())


@pytest.mark.parametrize("name", sorted(SOILS))
def test_soil_show_prints_a_file_that_loads_as_the_same_soil(name, tmp_path, capsys):
    assert archimede(["soil", "show", name]) == 0
    path = tmp_path / f"{name}.toml"
    path.write_text(capsys.readouterr().out)
    assert load_soil_file(path) == SOILS[name]  # every field, the sources too, bit for bit


def test_a_setup_shows_its_soil_and_names_its_wheels(capsys):
    assert archimede(["soil", "show", "B"]) == 0
    text = capsys.readouterr().out
    assert "high_grousers" in text.splitlines()[0] and parse_soil(text) == SOILS["eac1a"]


def test_the_friction_angle_may_be_given_in_degrees():
    soil = parse_soil(GOOD)
    assert soil.friction_angle == pytest.approx(math.radians(35.0), abs=1e-15)
    assert soil.cohesion == 250.0 and isinstance(soil.cohesion, float) and soil.label == "our sandbox"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GOOD + "\nporosity = 0.4\n", "unknown field(s) porosity"),
        (_without("sinkage"), "missing field(s) sinkage"),
        (_without("deformable"), "missing field(s) deformable"),
        (_with("shear_modulus", '"stiff"'), "shear_modulus must be a number, got str"),
        (_with("deformable", '"yes"'), "deformable must be true or false"),
        (_with("cohesion", "true"), "cohesion must be a number, got bool"),
        (_with("sinkage", "-0.001"), "sinkage must be in [0.0001, 0.5] m, got -0.001 m"),
        (_with("friction_angle_deg", "95"), "friction_angle must be in [1, 85] deg, got 95 deg"),
        (_with("friction_angle_deg", "90"), "friction_angle must be in [1, 85] deg, got 90 deg"),
        (_with("strength_cv", "0.7"), "strength_cv must be in [0, 0.5], got 0.7"),
        (_with("contact_friction", "0"), "contact_friction must be in [0.01, 2]"),
        # Values at which a term of the slip model goes non-finite (issue 20): refused by name.
        (_with("variability_length", "1e-310"), "variability_length must be in [0.001, 10] m, got 1e-310 m"),
        (_with("shear_modulus", "1e-310"), "shear_modulus must be in [0.0001, 1] m"),
        (_with("sinkage", "1e-300"), "sinkage must be in [0.0001, 0.5] m"),
        (_with("friction_angle_deg", "1e-300"), "friction_angle must be in [1, 85] deg"),
        (_with("rolling_resistance", "nan"), "rolling_resistance must be finite, got nan"),
        (_with("cohesion", "inf"), "cohesion must be finite, got inf"),
        (_with("friction_angle_deg", "inf"), "friction_angle_deg must be finite"),
        (GOOD + "\nfriction_angle = 0.6\n", "not both"),
        (_with("name", '"../etc"'), "name must be"),
        (GOOD + '\n[sources]\nsinkage = 3\n', "sources.sinkage must be a string"),
        (GOOD + '\n[sources]\nporosity = "measured"\n', "sources.porosity names no soil parameter"),
        ("name = [", "not valid TOML"),
    ],
)
def test_a_bad_file_is_refused_naming_the_field(text, message, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SoilFileError) as caught:
        load_soil_file(path)
    assert message in str(caught.value) and str(path) in str(caught.value)


def test_a_missing_file_is_a_value_error_naming_it(tmp_path):
    with pytest.raises(ValueError, match="cannot read soil file .*nothing.toml"):
        load_soil_file(tmp_path / "nothing.toml")


def test_soil_check_reports_the_bad_field_with_exit_code_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(_with("shear_modulus", "0"))
    assert archimede(["soil", "check", str(path)]) == 2
    assert "shear_modulus must be in [0.0001, 1] m, got 0 m" in capsys.readouterr().err


def test_rigid_ground_may_leave_the_slip_parameters_at_zero():
    text = soil_toml(SOILS["hard"])
    assert "shear_modulus = 0.0" in text and parse_soil(text) == SOILS["hard"]


_positive = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(
    contact_friction=st.floats(0.01, 2.0, **_positive),
    cohesion=st.floats(0.0, 1e6, **_positive),
    friction_angle=st.floats(0.0175, 1.48, **_positive),
    shear_modulus=st.floats(1e-4, 1.0, **_positive),
    sinkage=st.floats(1e-4, 0.09, **_positive),
    rolling_resistance=st.floats(0.0, 1.0, **_positive),
    strength_cv=st.floats(0.0, 0.5, **_positive),
    variability_length=st.floats(1e-3, 10.0, **_positive),
    label=st.text(max_size=40),
)
def test_any_valid_soil_round_trips_exactly(label, **values):
    soil = Soil(name="any", label=label, deformable=True, sources=MappingProxyType({"cohesion": label}), **values)
    back = parse_soil(soil_toml(soil))
    assert back == soil
    assert all(getattr(back, key) == getattr(soil, key) for key in NUMBERS)


def test_a_soil_file_soil_drives_the_simulation_as_its_values_say(tmp_path):
    from experiments.scenarios import run_scenario

    path = tmp_path / "strong.toml"
    path.write_text(soil_toml(dataclasses.replace(SOILS["tephra"], name="strong", friction_angle=math.radians(45.0))))
    strong = load_soil_file(path)
    weak = run_scenario("uphill", soil="tephra", slope_deg=15.0, duration=2.5)
    firm = run_scenario("uphill", soil=strong, slope_deg=15.0, duration=2.5)
    same = run_scenario("uphill", soil=load_soil_file(_show(tmp_path, "tephra")), slope_deg=15.0, duration=2.5)
    assert firm.config["soil"] == "strong"
    assert firm.metrics["slip_median_pct"] < weak.metrics["slip_median_pct"] - 3.0  # a stronger soil slips less
    assert same.metrics == weak.metrics  # the shown file is the built-in soil: the same run, bit for bit


def _show(tmp_path, name: str):
    path = tmp_path / f"shown_{name}.toml"
    path.write_text(soil_toml(SOILS[name]))
    return path
