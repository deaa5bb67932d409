"""Analysis of a recording through the API of a real `archimede serve` (simulation): record a
straight drive of ~1 s, then read its figures of merit, one plot (PNG) and the tables (CSV), and
every refusal (status, then body). The analysis runs in the server's worker process: which
process that is, and what a killed worker gives, is read from /proc (Linux).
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
import pytest

from tests.app.conftest import DEADLINE

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: How far the drive goes [m]: a REST drive command of DRIVE_TIME at DRIVE_SPEED, less the ramps.
DRIVE_DISTANCE = 0.1
DRIVE_SPEED = 0.2  # [m/s]
DRIVE_TIME = 1.2  # [s]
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
    """Record a straight drive of DRIVE_DISTANCE; the recording's file name."""
    with server.client() as http:
        started = http.post("api/recordings/start")
        assert started.status_code == 201, started.text
        before = server.state()
        drive = http.post("api/command", json={"vx": DRIVE_SPEED, "duration": DRIVE_TIME})
        assert drive.status_code == 200, drive.text
        server.wait_state(lambda s: s["distance_travelled"] > before["distance_travelled"] + DRIVE_DISTANCE)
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


def test_analysis_gives_the_figures_of_merit_of_the_drive(analysis, name):
    assert analysis["recording"] == name
    m = analysis["metrics"]
    # The simulation has a truth, so the end-point error is formed; the drive went DRIVE_DISTANCE.
    assert m["path_length"] >= DRIVE_DISTANCE * 0.9
    assert isinstance(m["end_error_pct"], float) and math.isfinite(m["end_error_pct"]) and m["end_error_pct"] >= 0.0
    assert math.isfinite(m["end_error_m"]) and m["samples"] > 10
    # No nominal path for a free drive: the deviation is null (JSON-safe NaN), not a number or missing.
    assert "deviation_rms" in m and m["deviation_rms"] is None and m["deviation_max"] is None
    assert "slip_median_pct" in m
    assert set(m["residuals"]) == {"fl", "fr", "rl", "rr"}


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


def test_the_series_is_served_as_csv_with_a_row_per_sample(server, analysis):
    url = next(f["url"] for f in analysis["files"] if f["name"].endswith("_series.csv"))
    with server.client() as http:
        answer = http.get(url.lstrip("/"))
    assert answer.status_code == 200
    assert answer.headers["content-type"].startswith("text/csv")
    rows = list(csv.reader(io.StringIO(answer.text)))
    assert rows[0][:1] == ["t"] and "truth_x" in rows[0] and "odo_x" in rows[0]
    assert len(rows) - 1 == analysis["metrics"]["samples"]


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
        _changed(own_server.recording)
        lost = http.get(f"api/recordings/{name}/analysis")
        assert lost.status_code == 503, lost.text
        detail = lost.json()["detail"]
        assert "analysis worker process had died" in detail and name in detail and "try again" in detail
        again = http.get(f"api/recordings/{name}/analysis")
    assert again.status_code == 200, again.text
    assert again.json()["worker_pid"] not in (dead, own_server.proc.pid)
    assert again.json()["metrics"] == first.json()["metrics"]
