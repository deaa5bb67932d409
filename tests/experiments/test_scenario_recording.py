"""`archimede scenario ... --record DIR`: each run as an MCAP recording in the app's format, that
the app's reader, `archimede report` and the reality gap take as they take a real session."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.cli import main as archimede
from description.terrain import InclineTerrain
from experiments.gap import reality_gap
from experiments.runs import RunSeries, compute_metrics
from experiments.scenario_recording import write_scenario_recording
from experiments.scenarios import run_scenario
from recording import list_recordings, read_recording
from sim.soil_file import load_soil_file, soil_toml, soil_values
from sim.soils import SOILS


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """An uphill run on a soil file, recorded through the CLI, with its report files."""
    base = tmp_path_factory.mktemp("scenario-recording")
    soil_file = base / "dune.toml"
    soil_file.write_text(soil_toml(SOILS["tephra"]).replace('name = "tephra"', 'name = "dune"'))
    code = archimede(["scenario", "uphill", "--soil-file", str(soil_file), "--slope", "12", "--duration", "2.5",
                      "--mode", "parallel", "--record", str(base / "rec"), "--out", str(base / "reports"), "--quiet"])
    assert code == 0
    return base, load_soil_file(soil_file)


def test_each_run_is_a_recording_with_what_was_simulated_in_its_metadata(recorded):
    base, soil = recorded
    (info,) = list_recordings(base / "rec")
    assert info.name == "uphill_dune_12deg_parallel.mcap" and info.complete and info.dropped == 0
    data = read_recording(base / "rec" / info.name)
    meta = data.meta
    assert meta["format"] == "archimede-recording/1" and meta["session"] == "sim" and meta["source"] == "scenario"
    assert meta["terrain"]["kind"] == "incline" and meta["slope_deg"] == pytest.approx(12.0)
    assert meta["soil"] == "dune" and meta["soil_values"] == soil_values(soil)
    assert meta["mode"] == "parallel" and meta["wheel_set"] == "low_grousers"
    assert data.wheel_radius == pytest.approx(0.085)
    assert set(data.mode) == {"parallel"} and "drive" in data.phase
    # The link channel reads as a live simulated session's: terrain and soil in its details.
    assert data.backend[0]["details"]["soil"] == "dune" and data.backend[0]["details"]["terrain"]["kind"] == "incline"


def test_the_recording_holds_the_run_tick_by_tick():
    result = run_scenario("uphill", soil="tephra", slope_deg=10.0, duration=2.0, keep_ticks=True)
    assert len(result.ticks) == len(result.series["t"])
    np.testing.assert_array_equal([tick.time for tick in result.ticks[1:]], result.series["t"][:-1])
    np.testing.assert_allclose([tick.truth_pose[:3] for tick in result.ticks[1:]],
                               np.column_stack([result.series[k] for k in ("world_x", "world_y", "world_z")])[:-1])


def test_the_app_reader_report_and_reality_gap_take_it(recorded, tmp_path, capsys):
    base, soil = recorded
    path = base / "rec" / "uphill_dune_12deg_parallel.mcap"
    data = read_recording(path)
    figures = compute_metrics(RunSeries.from_recording(data))
    assert 15.0 < figures["slip_mean_pct"] < 60.0  # the soil slips on 12 deg, and the recording shows it
    assert archimede(["report", "recording", str(path), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "uphill_dune_12deg_parallel_slip.png").is_file()
    report = json.loads((tmp_path / "uphill_dune_12deg_parallel_metrics.json").read_text())
    assert report["metrics"]["slip_samples"] == figures["slip_samples"] > 0
    # Its commands replayed on the same soil and slope retrace it (the replay starts from its
    # first pose, so the sub-millimetre difference is the settling of a fresh world).
    gap = reality_gap(data, soil=soil, terrain=InclineTerrain(math.radians(12.0)))
    assert gap.metrics["track_gap_end"] < 1e-3
    assert compute_metrics(gap.sim)["slip_mean_pct"] == pytest.approx(figures["slip_mean_pct"], abs=0.05)


def test_a_run_without_its_ticks_cannot_be_recorded(tmp_path):
    result = run_scenario("uphill", soil="hard", slope_deg=5.0, duration=1.5)
    with pytest.raises(ValueError, match="keep_ticks=True"):
        write_scenario_recording(result, tmp_path, "run")


def test_recording_floors_hold():
    """experiments may import recording, recording imports nothing of app or experiments (the
    import-linter layers, checked in tests/test_architecture.py, plus the modules themselves)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for module in (root / "recording").glob("*.py"):
        for node in ast.walk(ast.parse(module.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            assert not any(n.split(".")[0] in ("app", "experiments", "bench") for n in names), module
    source = (root / "experiments" / "scenario_recording.py").read_text()
    assert "from recording import SessionRecorder" in source  # the app's own writer
