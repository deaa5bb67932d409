"""Campaigns on a soil file: `soil_file` in a spec or `--soil-file FILE` on the command line."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from experiments import campaign
from sim.soil_file import soil_toml
from sim.soils import SOILS


@pytest.fixture
def soil_file(tmp_path):
    path = tmp_path / "firm.toml"
    path.write_text(soil_toml(dataclasses.replace(SOILS["tephra"], name="firm", friction_angle=math.radians(46.0))))
    return path


def _spec(tmp_path, text: str):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_a_campaign_runs_on_the_soil_of_the_file(tmp_path, soil_file, capsys):
    spec = _spec(tmp_path, '[campaign]\nname = "firm"\nscenario = "uphill"\n[fixed]\nduration = 2.0\n'
                           '[axes]\nslope_deg = [12]\nsoil = ["tephra"]\n')
    out = tmp_path / "out"
    assert campaign.main([str(spec), "--workers", "1", "--out", str(out), "--quiet"]) == campaign.EXIT_OK
    built_in = json.loads((out / "results.json").read_text())["rows"][0]
    spec.write_text(spec.read_text().replace('soil = ["tephra"]\n', ""))
    assert campaign.main([str(spec), "--soil-file", str(soil_file), "--workers", "1", "--out", str(out), "--quiet"]) == 0
    (row,) = json.loads((out / "results.json").read_text())["rows"]
    assert row["error"] == "" and row["soil_name"] == "firm" and row["soil_file"] == str(soil_file)
    assert row["slip_median_pct"] < built_in["slip_median_pct"] - 2.0  # the firmer soil slips less


def test_a_spec_may_name_the_soil_file_and_a_bad_one_is_refused_by_field(tmp_path, soil_file):
    spec = campaign.load_spec(_spec(tmp_path, f'[campaign]\nscenario = "uphill"\n[fixed]\nsoil_file = "{soil_file}"\n'))
    assert spec.fixed["soil_file"] == str(soil_file)
    soil_file.write_text(soil_file.read_text().replace("strength_cv = 0.08", "strength_cv = 0.9"))
    with pytest.raises(campaign.SpecError, match="strength_cv must be in"):
        campaign.load_spec(tmp_path / "spec.toml")


def test_a_soil_file_and_a_soil_name_are_one_too_many(tmp_path, soil_file, capsys):
    both = _spec(tmp_path, f'[campaign]\nscenario = "uphill"\n[fixed]\nsoil = "A"\nsoil_file = "{soil_file}"\n')
    with pytest.raises(campaign.SpecError, match="both soil and soil_file"):
        campaign.load_spec(both)
    named = _spec(tmp_path, '[campaign]\nscenario = "uphill"\n[axes]\nsoil = ["A", "B"]\n')
    assert campaign.main([str(named), "--soil-file", str(soil_file), "--dry-run"]) == campaign.EXIT_BAD_INPUT
    assert "names its soil(s)" in capsys.readouterr().err
