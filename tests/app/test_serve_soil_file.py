"""`archimede serve --soil-file FILE`: a soil file is the simulated ground; a bad one refuses
the start, naming the field, before anything could move."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import pytest

from sim.soil_file import soil_toml
from sim.soils import SOILS


def _serve(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", "serve", "--port", "0", *args],
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (("sinkage = 0.006", "sinkage = -1.0"), "sinkage must be in [0.0001, 0.5] m"),
        (("cohesion = 0.0", "cohesion = nan"), "cohesion must be finite"),
        (("deformable = true", "deformable = true\nporosity = 0.3"), "unknown field(s) porosity"),
        (("shear_modulus = 0.01", "shear_modulus = \"soft\""), "shear_modulus must be a number"),
        (("rolling_resistance = 0.05", ""), "missing field(s) rolling_resistance"),
    ],
)
def test_a_bad_soil_file_refuses_the_start_naming_the_field(tmp_path, edit, named):
    text = soil_toml(SOILS["tephra"])
    old, new = edit
    lines = [new if line.split("  #")[0] == old else line for line in text.splitlines()]
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines) + "\n")
    result = _serve("--soil-file", str(path))
    assert result.returncode == 2
    assert "refusing to start" in result.stderr and "soil_file" in result.stderr and named in result.stderr
    assert "http://" not in result.stdout + result.stderr  # no server, so no backend to move


def test_a_missing_soil_file_refuses_the_start(tmp_path):
    result = _serve("--soil-file", str(tmp_path / "absent.toml"))
    assert result.returncode == 2 and "cannot read soil file" in result.stderr and "absent.toml" in result.stderr


def test_a_soil_file_with_a_soil_name_too_refuses_the_start(tmp_path):
    path = tmp_path / "tephra.toml"
    path.write_text(soil_toml(SOILS["tephra"]))
    result = _serve("--soil", "B", "--soil-file", str(path))
    assert result.returncode == 2 and "give --soil or --soil-file, not both" in result.stderr
    assert "http://" not in result.stdout + result.stderr


def test_serve_simulates_the_soil_of_the_file(launch, tmp_path):
    soil = dataclasses.replace(SOILS["eac1a"], name="lab_regolith", friction_angle=math.radians(36.0))
    path = tmp_path / "lab.toml"
    path.write_text(soil_toml(soil))
    server = launch("--terrain", "incline", "--slope", "8", "--soil-file", str(path))
    try:
        details = server.state()["backend"]["details"]
        assert details["soil"] == "lab_regolith" and details["terrain"]["slope_deg"] == pytest.approx(8.0)
        with server.client() as http:  # a bare soil takes the low grousers unless --wheel-set says otherwise
            assert http.get("api/info").json()["geometry"]["wheel_radius_m"] == pytest.approx(0.085)
    finally:
        server.stop()
