"""experiments.report, experiments.gap and `archimede report`: reports of scenario runs and
recordings, and the reality-gap twin."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from backend.state import Phase, RoverState, WheelState
from experiments import report, report_cli, runs
from experiments.gap import reality_gap, write_gap_report
from recording import SessionRecorder, read_recording

PNG = b"\x89PNG\r\n\x1a\n"


def _rows(path):
    with path.open() as handle:
        return list(csv.DictReader(handle))


def _is_png(path) -> bool:
    return path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def test_report_of_a_scenario_run(tmp_path):
    from experiments.scenarios import run_scenario

    result = run_scenario("quarter_circle", length_scale=0.2)
    run = runs.RunSeries.from_scenario(result)
    out = report.write_report(run, tmp_path, stem="arc")

    names = {f.name for f in out["files"]}
    assert names == {"arc_metrics.json", "arc_series.csv", "arc_path.png", "arc_slip.png"}
    saved = json.loads((tmp_path / "arc_metrics.json").read_text())
    assert saved["metrics"]["end_error_pct"] == pytest.approx(out["metrics"]["end_error_pct"])
    assert out["metrics"]["end_error_pct"] < 1.0  # hard flat ground: odometry follows the truth
    assert out["metrics"]["deviation_rms"] < 0.01 and out["metrics"]["path_length"] > 0.4
    assert abs(out["metrics"]["slip_median_pct"]) < 1.0
    assert [r["slope_deg"] for r in out["metrics"]["slip_by_slope"]] == [0.0]
    rows = _rows(tmp_path / "arc_series.csv")
    assert len(rows) == len(result.series["t"]) and float(rows[-1]["odo_x"]) == pytest.approx(result.series["odo_x"][-1])
    assert _is_png(tmp_path / "arc_path.png")


def _slope_recording(directory, slip=0.25, slope_deg=10.0):
    """Odometry at 0.2 m/s along a 10 deg slope, truth at 0.15 m/s in 3D (25 % slip), the RR
    wheel 10 % faster than the others (an odometry residual on RR only)."""
    recorder = SessionRecorder(directory, fsync=False)
    recorder.start({"session": "rover"})
    sigma = math.radians(slope_deg)
    s_odo = s_true = 0.0
    for k in range(600):
        t = 0.01 * k
        driving = 1.0 <= t < 5.0
        if driving:
            s_odo += 0.2 * 0.01
            s_true += 0.2 * (1.0 - slip) * 0.01
        speed = 0.2 / 0.085 if driving else 0.0
        wheels = tuple(
            WheelState(name, 0.0, 0.0, speed * (1.1 if name == "rr" else 1.0), speed, 0.0, -1.6, 1.6)
            for name in ("fl", "fr", "rl", "rr")
        )
        recorder.record(RoverState(
            time=t, mode="symmetric_ackermann", policy="paper", phase=Phase.DRIVE if driving else Phase.IDLE,
            estop=False, lease_holder=None, command=(0.2, 0.0, 0.0), twist=(0.2, 0.0, 0.0), admissible=True,
            icr_commanded=None, icr=None,
            truth_pose=(s_true * math.cos(sigma), 0.0, s_true * math.sin(sigma), 0.0, -sigma, 0.0),
            odometry_pose=(s_odo, 0.0, 0.0), rover_odometry_pose=None, wheels=wheels, backend={"name": "x"},
            distance_travelled=s_true, odometry_error=None, trace_epoch=0,
        ))
    info = recorder.stop()
    return directory / info.name


def test_report_of_a_recording_with_known_slip(tmp_path):
    data = read_recording(_slope_recording(tmp_path))
    run = runs.RunSeries.from_recording(data)
    out = report.write_report(run, tmp_path / "out", stem="slope")
    m = out["metrics"]

    # Slip per slope: the body tilt (10 deg) puts every window in the 10 deg bin, at 25 %.
    assert [(r["slope_deg"], round(r["median_pct"], 6)) for r in m["slip_by_slope"]] == [(10.0, 25.0)]
    assert m["slip_median_pct"] == pytest.approx(25.0) and m["slip_samples"] >= 10
    # End point: odometry 0.8 m along x; the truth 0.6 m up the slope, 0.6 cos(10 deg) in the plane.
    truth_x = 0.6 * math.cos(math.radians(10.0))
    assert m["end_error_m"] == pytest.approx(0.8 - truth_x, abs=1e-9)
    assert m["end_error_pct"] == pytest.approx(100 * (0.8 - truth_x) / truth_x, rel=1e-6)
    # The RR wheel turns 10 % faster than the rigid-body motion allows: its residual stands out.
    residuals = m["residuals"]
    assert max(residuals, key=lambda w: residuals[w]["rms"]) == "rr"
    assert m["tracking"]["speed_rad_s"]["rr"]["mean"] == pytest.approx(0.1 * 0.2 / 0.085)
    assert m["tracking"]["speed_rad_s"]["fl"]["rms"] == 0.0
    wheels = {row["wheel"]: row for row in _rows(tmp_path / "out" / "slope_wheels.csv")}
    assert float(wheels["rr"]["residual_rms"]) == pytest.approx(residuals["rr"]["rms"])
    for name in ("slope_path.png", "slope_wheels.png", "slope_slip.png"):
        assert _is_png(tmp_path / "out" / name)


def test_twin_of_a_simulated_session_reproduces_it(scripted_session, tmp_path):
    from description.terrain import InclineTerrain

    data = read_recording(scripted_session)
    same = reality_gap(data, soil="hard")
    m = same.metrics
    assert m["real_track"] == "truth" and m["real_path_length"] > 0.6
    # Same physics, same commands at the same steps: the twin drives the same path.
    assert m["track_gap_max"] < 1e-3 and m["odometry_gap_max"] < 1e-3
    np.testing.assert_allclose(same.sim.wheel_rate, same.real.wheel_rate, atol=0.05)

    loose = reality_gap(data, soil="A", terrain=InclineTerrain(math.radians(10.0)))
    g = loose.metrics
    # On loose gravel uphill the same commands fall short: a real gap, and slip in the twin only.
    assert g["track_gap_end"] > 0.05 and g["sim_path_length"] < 0.9 * g["real_path_length"]
    assert g["sim_slip_median_pct"] > 10.0 and abs(g["real_slip_median_pct"]) < 1.0
    assert g["odometry_gap_end"] < 0.05  # the wheels turned the same: the encoders agree

    out = write_gap_report(loose, tmp_path, stem="gap")
    saved = json.loads((tmp_path / "gap.json").read_text())
    assert saved["metrics"]["track_gap_end"] == pytest.approx(g["track_gap_end"])
    assert saved["simulation"]["soil"] == "A" and saved["simulation"]["terrain"]["kind"] == "incline"
    rows = _rows(tmp_path / "gap.csv")
    assert len(rows) == len(data) and {"real_truth_x", "sim_truth_x", "track_gap", "sim_rate_rr"} <= set(rows[0])
    assert _is_png(tmp_path / "gap.png") and len(out["files"]) == 3


def test_reports_of_a_live_session(sim_recording, tmp_path, capsys):
    data = read_recording(sim_recording)
    run = runs.RunSeries.from_recording(data)
    m = runs.compute_metrics(run)
    assert m["path_length"] > 0.2 and m["end_error_pct"] < 2.0  # hard flat ground
    assert all(m["residuals"][w]["n"] > 50 for w in ("fl", "fr", "rl", "rr"))
    gap = reality_gap(data, soil="hard")
    assert all(math.isfinite(gap.metrics[k]) for k in ("track_gap_rms", "track_gap_end", "odometry_gap_end"))

    assert report_cli.main(["recording", str(sim_recording), "--out", str(tmp_path)]) == 0
    files = json.loads(capsys.readouterr().out)["files"]
    assert any(f.endswith("_path.png") for f in files)
    assert report_cli.main(["gap", str(sim_recording), "--soil", "eac1a", "--out", str(tmp_path)]) == 0
    assert (tmp_path / f"{sim_recording.stem}_gap.png").is_file()
    capsys.readouterr()
    # Setup B means high grousers; the session ran on low ones: refused, with the way out.
    assert report_cli.main(["gap", str(sim_recording), "--soil", "B", "--out", str(tmp_path)]) == 2
    assert "eac1a" in capsys.readouterr().err
    assert report_cli.main(["recording", str(tmp_path / "missing.mcap")]) == 2
    assert "no recording" in capsys.readouterr().err


def test_reality_gap_needs_ticks(tmp_path):
    recorder = SessionRecorder(tmp_path, fsync=False)
    recorder.start({})
    info = recorder.stop()
    with pytest.raises(ValueError, match="at least 2"):
        reality_gap(read_recording(tmp_path / info.name))
