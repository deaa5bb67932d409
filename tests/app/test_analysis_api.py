"""Analysis of a recording through the API of a real `archimede serve` (simulation): record a
straight drive of DRIVE_TIME at DRIVE_SPEED, then read its figures of merit, one plot (PNG) and
the tables (CSV), and every refusal (status, then body). The figures are checked against the
same recording's raw samples, computed here by hand (numpy, not analysis.metrics), and against
what the drive physically was. The analysis runs in the server's worker process: which process
that is, and what a killed worker gives, is read from /proc (Linux).
"""

from __future__ import annotations

import concurrent.futures
import csv
import io
import math
import os
import shutil
import signal
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.analysis_worker import WORKER_NICENESS
from experiments.metrics import SLIP_MIN_DISTANCE, SLIP_WINDOW
from experiments.runs import SLIP_SKIP
from recording import read_recording
from tests.app.conftest import DEADLINE, POLL_INTERVAL

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: The drive: one REST command, straight ahead at DRIVE_SPEED [m/s] for DRIVE_TIME [s] (long
#: enough for several slip windows after the start-up transient).
DRIVE_SPEED = 0.2
DRIVE_TIME = 2.0
#: Distance after which the drive counts as under way [m].
UNDER_WAY = 0.02
#: The drive's path against DRIVE_SPEED times the recorded time it was commanded, relative:
#: loose, for the speed ramps at either end.
PATH_TOLERANCE = 0.25
#: A straight drive: heading change [rad] and sideways offset (fraction of the path) at most.
STRAIGHT_HEADING = math.radians(1.0)
STRAIGHT_OFFSET = 0.01
#: On the simulator's default hard, flat ground the wheels barely slip: end-point error and
#: slip at most [%] (loose; both are far smaller).
HARD_GROUND_PCT = 2.0
#: The API's figures and the hand computation sum the same float64 samples (in another order
#: at most): they agree to rounding. The CSV keeps 10 significant digits (5e-10 relative).
SAME_SUMS = {"rel": 1e-9, "abs": 1e-12}
CSV_DIGITS = {"rel": 1e-9, "abs": 1e-12}
#: A wheel speed goal against v / r, relative (the inverse kinematics is a least-squares solve).
GOAL_TOLERANCE = 1e-6
PROC = Path("/proc")
needs_proc = pytest.mark.skipif(not (PROC / "self" / "maps").exists(), reason="reads processes from Linux /proc")


@pytest.fixture(scope="module")
def rec_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("analysis-recordings")


@pytest.fixture(scope="module")
def server(launch, rec_dir):
    server = launch(env={"ARCHIMEDE_RECORDINGS_DIR": str(rec_dir)})
    yield server
    server.stop()


@pytest.fixture(scope="module")
def name(server):
    """Record the straight drive, from rest to rest; the recording's file name."""
    with server.client() as http:
        started = http.post("api/recordings/start")
        assert started.status_code == 201, started.text
        before = server.state()
        drive = http.post("api/command", json={"vx": DRIVE_SPEED, "duration": DRIVE_TIME})
        assert drive.status_code == 200, drive.text
        server.wait_state(lambda s: s["distance_travelled"] > before["distance_travelled"] + UNDER_WAY)
        server.wait_state(lambda s: s["phase"] == "idle" and all(abs(w["speed"]) < 0.05 for w in s["wheels"]))
        stopped = http.post("api/recordings/stop")
        assert stopped.status_code == 200, stopped.text
    return stopped.json()["name"]


@pytest.fixture(scope="module")
def analysis(server, name):
    with server.client() as http:
        answer = http.get(f"api/recordings/{name}/analysis")
    assert answer.status_code == 200, answer.text
    return answer.json()


@pytest.fixture(scope="module")
def raw(rec_dir, name):
    """The recording's own samples (the file the server wrote, read back tick by tick)."""
    data = read_recording(rec_dir / name)
    assert np.all(np.isfinite(data.truth_pose)), "the simulation knows its truth at every tick"
    return data


def _drive_rows(raw) -> np.ndarray:
    """Indices of the ticks in the drive phase: one unbroken stretch, the single drive."""
    rows = np.flatnonzero(np.array(raw.phase) == "drive")
    assert rows.size > 0 and np.all(np.diff(rows) == 1), f"not one drive stretch: {rows}"
    return rows


def _hand_slip(raw, rows: np.ndarray) -> list[float]:
    """Slip 1 - d_true / d_odometry over consecutive SLIP_WINDOW windows of the drive stretch,
    from SLIP_SKIP into it; a window runs from the first tick at or after its start to the first
    at or after its end (the stretch's last tick at most), and counts if the odometry moved at
    least SLIP_MIN_DISTANCE."""
    t, first, last = raw.t, rows[0], rows[-1]
    samples = []
    start = t[first] + SLIP_SKIP
    while start + SLIP_WINDOW <= t[last]:
        i = first + int(np.argmax(t[first:] >= start))
        j = min(first + int(np.argmax(t[first:] >= start + SLIP_WINDOW)), last)
        odometry = math.dist(raw.odometry_pose[j, :2], raw.odometry_pose[i, :2])
        if j > i and odometry >= SLIP_MIN_DISTANCE:
            samples.append(1.0 - math.dist(raw.truth_pose[j, :3], raw.truth_pose[i, :3]) / odometry)
        start += SLIP_WINDOW
    return samples


def test_the_figures_of_merit_are_those_of_the_recorded_samples(analysis, name, raw):
    assert analysis["recording"] == name
    m = analysis["metrics"]
    x, y, yaw = raw.truth_pose[:, 0], raw.truth_pose[:, 1], raw.truth_pose[:, 5]
    odo_x, odo_y, odo_yaw = raw.odometry_pose.T
    path = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    end_error = math.hypot(odo_x[-1] - x[-1], odo_y[-1] - y[-1])
    assert m["samples"] == len(raw)
    assert m["duration"] == pytest.approx(raw.t[-1] - raw.t[0], **SAME_SUMS)
    assert m["path_length"] == pytest.approx(path, **SAME_SUMS)
    assert m["end_error_m"] == pytest.approx(end_error, **SAME_SUMS)
    assert m["end_error_pct"] == pytest.approx(100.0 * end_error / path, **SAME_SUMS)
    heading_error = math.degrees(math.remainder(odo_yaw[-1] - yaw[-1], 2.0 * math.pi))
    assert m["heading_error_deg"] == pytest.approx(heading_error, **SAME_SUMS)
    # No nominal path for a free drive: the deviation is null (JSON-safe NaN), not a number or missing.
    assert "deviation_rms" in m and m["deviation_rms"] is None and m["deviation_max"] is None

    slip = _hand_slip(raw, _drive_rows(raw))
    assert m["slip_samples"] == len(slip) >= 1
    assert m["slip_median_pct"] == pytest.approx(100.0 * float(np.median(slip)), **SAME_SUMS)
    assert m["slip_mean_pct"] == pytest.approx(100.0 * float(np.mean(slip)), **SAME_SUMS)


def test_the_wheel_figures_are_those_of_the_recorded_drive_ticks(analysis, raw):
    m = analysis["metrics"]
    rows = _drive_rows(raw)
    speed_error = raw.wheel_speed[rows] - raw.speed_goal[rows]
    steer_error = np.remainder(raw.steer[rows] - raw.steer_goal[rows] + math.pi, 2.0 * math.pi) - math.pi
    for k, wheel in enumerate(("fl", "fr", "rl", "rr")):
        residual = raw.residual[rows, k]
        assert m["residuals"][wheel]["n"] == rows.size
        assert m["residuals"][wheel]["rms"] == pytest.approx(math.sqrt(np.mean(residual**2)), **SAME_SUMS)
        assert m["residuals"][wheel]["max"] == pytest.approx(np.max(residual), **SAME_SUMS)
        speed = m["tracking"]["speed_rad_s"][wheel]
        assert speed["n"] == rows.size
        assert speed["mean"] == pytest.approx(np.mean(speed_error[:, k]), **SAME_SUMS)
        assert speed["rms"] == pytest.approx(math.sqrt(np.mean(speed_error[:, k] ** 2)), **SAME_SUMS)
        assert speed["max_abs"] == pytest.approx(np.max(np.abs(speed_error[:, k])), **SAME_SUMS)
        assert m["tracking"]["steer_rad"][wheel]["max_abs"] == pytest.approx(
            np.max(np.abs(steer_error[:, k])), **SAME_SUMS
        )
    # The speed goals are what a straight drive at DRIVE_SPEED asks of wheels of this radius.
    assert np.max(raw.speed_goal[rows]) == pytest.approx(DRIVE_SPEED / raw.wheel_radius, rel=GOAL_TOLERANCE)


def test_the_figures_are_those_of_a_straight_drive_on_hard_ground(analysis, raw):
    m = analysis["metrics"]
    commanded = np.flatnonzero(np.all(raw.command == (DRIVE_SPEED, 0.0, 0.0), axis=1))
    assert commanded.size > 0 and np.all(np.diff(commanded) == 1), f"not one drive command: {commanded}"
    # The simulation's time, as recorded (it may lag the wall clock the command's duration runs on).
    driven_for = raw.t[commanded[-1]] - raw.t[commanded[0]]
    assert m["path_length"] == pytest.approx(DRIVE_SPEED * driven_for, rel=PATH_TOLERANCE)
    start, end = raw.truth_pose[0], raw.truth_pose[-1]
    heading = np.array([math.cos(start[5]), math.sin(start[5])])
    moved = end[:2] - start[:2]
    assert abs(math.remainder(end[5] - start[5], 2.0 * math.pi)) < STRAIGHT_HEADING
    assert abs(moved[0] * heading[1] - moved[1] * heading[0]) < STRAIGHT_OFFSET * m["path_length"]
    assert float(moved @ heading) == pytest.approx(m["path_length"], rel=STRAIGHT_OFFSET)
    assert 0.0 <= m["end_error_pct"] < HARD_GROUND_PCT
    assert abs(m["slip_median_pct"]) < HARD_GROUND_PCT


def test_analysis_lists_its_plots_and_tables_by_url(analysis, name):
    stem = name.removesuffix(".mcap")
    files = {f["name"]: f for f in analysis["files"]}
    for suffix in ("_path.png", "_wheels.png", "_series.csv", "_wheels.csv"):
        entry = files[stem + suffix]
        assert entry["url"] == f"/api/recordings/{name}/analysis/{stem}{suffix}"
        assert entry["kind"] == suffix.rsplit(".", 1)[1]


def test_a_plot_is_served_as_png(server, analysis):
    url = next(f["url"] for f in analysis["files"] if f["name"].endswith("_path.png"))
    with server.client() as http:
        answer = http.get(url.lstrip("/"))
    assert answer.status_code == 200
    assert answer.headers["content-type"] == "image/png"
    assert answer.content.startswith(PNG_MAGIC) and len(answer.content) > 1000


def test_the_series_is_served_as_csv_with_a_row_per_sample(server, analysis, raw):
    url = next(f["url"] for f in analysis["files"] if f["name"].endswith("_series.csv"))
    with server.client() as http:
        answer = http.get(url.lstrip("/"))
    assert answer.status_code == 200
    assert answer.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(answer.text)))
    assert len(rows) == analysis["metrics"]["samples"] == len(raw)
    # Each row is that tick of the recording.
    for column, values in (("t", raw.t), ("truth_x", raw.truth_pose[:, 0]), ("odo_x", raw.odometry_pose[:, 0]),
                           ("rate_fl", raw.wheel_speed[:, 0])):
        assert [float(row[column]) for row in rows] == pytest.approx(values.tolist(), **CSV_DIGITS), column
    assert [row["driving"] for row in rows] == ["1" if p == "drive" else "0" for p in raw.phase]


def test_a_second_request_is_served_from_the_same_report(server, analysis, name, rec_dir):
    report_dir = rec_dir / ".analysis" / name.removesuffix(".mcap")
    made = {p.name: p.stat().st_mtime_ns for p in report_dir.iterdir()}
    with server.client() as http:
        again = http.get(f"api/recordings/{name}/analysis")
    assert again.status_code == 200 and again.json() == analysis
    assert {p.name: p.stat().st_mtime_ns for p in report_dir.iterdir()} == made
    # The cache is not itself listed as a recording.
    with server.client() as http:
        listed = [r["name"] for r in http.get("api/recordings").json()["recordings"]]
    assert listed == [name]


@pytest.mark.parametrize(
    ("path", "code", "words"),
    [
        ("api/recordings/..mcap/analysis", 400, "not valid"),
        ("api/recordings/notes.txt/analysis", 400, "not valid"),
        ("api/recordings/20000101-000000-sim.mcap/analysis", 404, "no recording named"),
        ("api/recordings/notes.txt/analysis/x.png", 400, "not valid"),
        ("api/recordings/20000101-000000-sim.mcap/analysis/x.png", 404, "no recording named"),
    ],
)
def test_bad_and_unknown_recording_names_are_refused(server, name, path, code, words):
    with server.client() as http:
        answer = http.get(path)
    assert answer.status_code == code, answer.text
    assert words in answer.json()["detail"]


@pytest.mark.parametrize("file", ["nothing.png", "manifest.json", "..secret.csv"])
def test_files_the_report_did_not_make_are_not_served(server, name, file):
    with server.client() as http:
        answer = http.get(f"api/recordings/{name}/analysis/{file}")
    assert answer.status_code == 404, answer.text
    assert "no report file" in answer.json()["detail"]


def test_a_file_that_is_not_a_recording_cannot_be_analysed(server, name, rec_dir):
    junk = rec_dir / "20000101-000000-junk.mcap"
    junk.write_bytes(b"not an MCAP file at all")
    try:
        with server.client() as http:
            answer = http.get(f"api/recordings/{junk.name}/analysis")
    finally:
        junk.unlink()
    assert answer.status_code == 422, answer.text
    assert "cannot be analysed" in answer.json()["detail"] and junk.name in answer.json()["detail"]


def _proc_status(pid: int) -> dict[str, str]:
    lines = (PROC / str(pid) / "status").read_text().splitlines()
    return dict(line.split(":\t", 1) for line in lines if ":\t" in line)


@needs_proc
def test_the_analysis_runs_in_a_spawned_worker_process_without_the_simulator(server, analysis):
    pid = analysis["worker_pid"]
    assert isinstance(pid, int) and pid != server.proc.pid
    # The worker is the server's child, spawned (a fresh interpreter, not a fork of the server).
    assert int(_proc_status(pid)["PPid"]) == server.proc.pid
    assert b"multiprocessing.spawn" in (PROC / str(pid) / "cmdline").read_bytes()
    # It never loaded PyBullet (the server has): spawning it stays cheap.
    assert "pybullet" in (PROC / str(server.proc.pid) / "maps").read_text()
    assert "pybullet" not in (PROC / str(pid) / "maps").read_text()
    # It runs below the server's priority, so the control loop gets the cores first.
    assert os.getpriority(os.PRIO_PROCESS, pid) == os.getpriority(os.PRIO_PROCESS, server.proc.pid) + WORKER_NICENESS


@pytest.fixture(scope="module")
def own_server(launch, tmp_path_factory, rec_dir, name):
    """A server of its own (its worker gets killed) with a copy of the drive's recording."""
    directory = tmp_path_factory.mktemp("analysis-crash")
    shutil.copy2(rec_dir / name, directory / name)
    server = launch(env={"ARCHIMEDE_RECORDINGS_DIR": str(directory)})
    server.recording = directory / name
    yield server
    server.stop()


def _changed(path) -> None:
    """Move the recording's mtime on: its cached report is stale, the next analysis rebuilds it."""
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))


def test_concurrent_requests_for_a_changed_recording_get_the_same_new_report(own_server, name):
    _changed(own_server.recording)
    url = own_server.url + f"api/recordings/{name}/analysis"
    with concurrent.futures.ThreadPoolExecutor(max_workers=3) as pool:
        answers = list(pool.map(lambda _: httpx.get(url, timeout=DEADLINE), range(3)))
    assert [a.status_code for a in answers] == [200, 200, 200], [a.text for a in answers]
    assert answers[0].json() == answers[1].json() == answers[2].json()


@needs_proc
def test_a_killed_worker_gives_503_once_then_a_new_worker_analyses(own_server, name):
    with own_server.client() as http:
        first = http.get(f"api/recordings/{name}/analysis")
        assert first.status_code == 200, first.text
        dead = first.json()["worker_pid"]
        os.kill(dead, signal.SIGKILL)
        # The server reaps its child once it has marked the worker lost (a condition, not a delay).
        end = time.monotonic() + DEADLINE
        while (PROC / str(dead)).exists():
            assert time.monotonic() < end, f"the server did not reap the killed worker {dead}"
            time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop, not a wait
        _changed(own_server.recording)
        lost = http.get(f"api/recordings/{name}/analysis")
        assert lost.status_code == 503, lost.text
        detail = lost.json()["detail"]
        assert "analysis worker process had died" in detail and name in detail and "try again" in detail
        again = http.get(f"api/recordings/{name}/analysis")
    assert again.status_code == 200, again.text
    assert again.json()["worker_pid"] not in (dead, own_server.proc.pid)
    assert again.json()["metrics"] == first.json()["metrics"]
