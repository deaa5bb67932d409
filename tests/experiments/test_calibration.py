"""`archimede calibrate` against a known answer: recordings made by the simulation on a soil the
test picks, a fit from another soil that must give back its slip against slope, at the recorded
slopes and at one that was not recorded; and the recordings it refuses, by name."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from app.cli import main as archimede
from experiments.calibration import CalibrationError, calibrate, recorded_run
from experiments.executor import Executor
from experiments.scenario_recording import scenario_meta, scenario_states
from experiments.scenarios import run_scenario
from recording import SessionRecorder
from sim.soil_file import load_soil_file, soil_toml
from sim.soils import SOILS

RECORDED_SLOPES = (5.0, 10.0, 20.0)
UNRECORDED_SLOPE = 15.0
DURATION = 3.0  # [s] of driving per run: enough slip windows, short enough for the suite
#: The hidden soil: tephra with a stronger friction angle and a softer shear modulus (not a built-in).
HIDDEN = dataclasses.replace(SOILS["tephra"], name="hidden", label="the test's soil",
                             friction_angle=math.radians(44.0), shear_modulus=0.016)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    base = tmp_path_factory.mktemp("calibration")
    soil_file = base / "hidden.toml"
    soil_file.write_text(soil_toml(HIDDEN))
    argv = ["scenario", "uphill", "--soil-file", str(soil_file), "--duration", str(DURATION),
            "--record", str(base / "rec"), "--out", str(base / "reports"), "--quiet"]
    for slope in RECORDED_SLOPES:
        argv += ["--slope", str(slope)]
    assert archimede(argv) == 0
    return base


@pytest.fixture(scope="module")
def fitted(recordings):
    """The CLI's fit from tephra on two local workers: its output directory."""
    out = recordings / "out"
    code = archimede(["calibrate", str(recordings / "rec"), "--start", "tephra", "--fit",
                      "friction_angle,shear_modulus", "--out", str(out), "--workers", "2", "--quiet"])
    assert code == 0
    return out


def _slip(soil, slope: float) -> float:
    return run_scenario("uphill", soil=soil, slope_deg=slope, duration=DURATION).metrics["slip_median_pct"]


def test_the_fit_gives_back_the_hidden_soils_slip_against_slope(fitted):
    soil = load_soil_file(fitted / "fitted_soil.toml")
    assert soil.name == "tephra_calibrated"
    for slope in (*RECORDED_SLOPES, UNRECORDED_SLOPE):
        hidden, calibrated, start = _slip(HIDDEN, slope), _slip(soil, slope), _slip(SOILS["tephra"], slope)
        assert abs(calibrated - hidden) < 2.0, (slope, hidden, calibrated)
        if slope >= 10.0:
            assert abs(start - hidden) > 2.0, (slope, start, hidden)  # the start soil did not already match
    # The parameters the test hid come back, and the ones not fitted stay the start's.
    assert math.degrees(soil.friction_angle) == pytest.approx(44.0, abs=0.5)
    assert soil.shear_modulus == pytest.approx(0.016, rel=0.05)
    assert (soil.cohesion, soil.sinkage, soil.strength_cv) == (0.0, SOILS["tephra"].sinkage, SOILS["tephra"].strength_cv)


def test_the_report_has_each_parameter_with_its_uncertainty_and_the_gap_before_and_after(fitted):
    report = json.loads((fitted / "calibration.json").read_text())
    assert [p["name"] for p in report["parameters"]] == ["friction_angle", "shear_modulus"]
    for parameter in report["parameters"]:
        assert parameter["lower"] < parameter["fitted"] < parameter["upper"] and not parameter["at_bound"]
        assert 0.0 < parameter["uncertainty"] < 0.1 * parameter["fitted"]
    assert len(report["correlation"]) == 2 and abs(report["correlation"][0][1]) <= 1.0
    runs = sorted(report["runs"], key=lambda run: run["slope_deg"])
    assert [run["slope_deg"] for run in runs] == pytest.approx(RECORDED_SLOPES)
    before = np.array([run["before"]["slip_gap_pp"] for run in runs])
    after = np.array([run["after"]["slip_gap_pp"] for run in runs])
    assert np.max(np.abs(before)) > 2.0 and np.max(np.abs(after)) < 0.5
    optimizer = report["optimizer"]
    assert optimizer["rms_after_pp"] < 0.1 * optimizer["rms_before_pp"]
    assert "least_squares" in optimizer["method"] and report["executor"] == {"kind": "local", "workers": 2}
    assert (fitted / "slip_vs_slope.png").stat().st_size > 10_000


def test_the_fit_is_the_same_in_this_process_as_on_workers(recordings, fitted):
    runs = [recorded_run(path) for path in sorted((recordings / "rec").glob("*.mcap"))]
    with Executor(1) as executor:
        result = calibrate(runs, SOILS["tephra"], ["friction_angle", "shear_modulus"], executor=executor)
    on_workers = load_soil_file(fitted / "fitted_soil.toml")
    assert (result.fitted.friction_angle, result.fitted.shear_modulus) == (
        on_workers.friction_angle, on_workers.shear_modulus)  # deterministic: bit for bit


def _rewrite(source, target_dir, *, meta_update=None, drop_terrain=False, still=False):
    """A copy of a scenario recording with its metadata or motion changed (a real session that
    says less, or one that never moved)."""
    result = run_scenario("uphill", soil=HIDDEN, slope_deg=source, duration=1.5, keep_ticks=True)
    states = scenario_states(result)
    if drop_terrain:
        states = [dataclasses.replace(s, backend={**s.backend, "details": {}}) for s in states]
    if still:
        first = states[0]
        states = [dataclasses.replace(first, time=first.time + k / 120.0) for k in range(200)]
    meta = scenario_meta(result)
    if drop_terrain:
        meta = {k: v for k, v in meta.items() if k not in ("terrain", "slope_deg", "heading_deg")}
    meta.update(meta_update or {})
    recorder = SessionRecorder(target_dir, queue_size=len(states) + 16, fsync=False)
    recorder.start(meta)
    for state in states:
        assert recorder.record(state)
    return target_dir / recorder.stop().name


def test_a_recording_that_does_not_say_its_slope_needs_slope(tmp_path, capsys):
    path = _rewrite(8.0, tmp_path, drop_terrain=True)
    with pytest.raises(CalibrationError, match="does not say the slope.*--slope"):
        recorded_run(path)
    assert recorded_run(path, slope_deg=8.0).slope_source == "--slope"
    code = archimede(["calibrate", str(path), "--start", "tephra", "--fit", "friction_angle", "--out", str(tmp_path / "o")])
    assert code == 2 and "does not say the slope" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_recording_without_motion_is_refused(tmp_path, capsys):
    path = _rewrite(8.0, tmp_path, still=True)
    code = archimede(["calibrate", str(path), "--start", "tephra", "--fit", "friction_angle", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "has no motion" in err and path.name in err


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (("--start", "tephra", "--fit", "porosity"), "cannot fit 'porosity'"),
        (("--start", "hard", "--fit", "friction_angle"), "rigid ground"),
        (("--start", "sand", "--fit", "friction_angle"), "--start must be one of"),
        (("--start", "tephra", "--fit", "friction_angle,friction_angle"), "named twice"),
    ],
)
def test_bad_arguments_are_refused_by_name(recordings, tmp_path, capsys, args, named):
    code = archimede(["calibrate", str(recordings / "rec"), *args, "--out", str(tmp_path / "o")])
    assert code == 2 and named in capsys.readouterr().err
