"""`archimede campaign slope_sweep --ray ADDRESS` (and `archimede calibrate --ray ADDRESS`) on a real
Ray head, every service on loopback.

The head runs in a temporary HOME and temp dir with token authentication (a token generated for
it), started by the `ray` command line as a cluster operator would, and stopped by signalling its own
session only. Two facts from
STACK_NOTES.md make it loopback-only: RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 in the environment of
`ray start` and of the driver (else Ray swaps 127.0.0.1 for the machine's outward address), and
--node-ip-address=127.0.0.1.
"""

from __future__ import annotations

import csv
import dataclasses
import ipaddress
import json
import math
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from experiments import campaign
from experiments.calibration import calibrate, recorded_run
from experiments.scenario_recording import write_scenario_recording
from experiments.scenarios import run_scenario
from sim.soil_file import load_soil_file
from sim.soils import SOILS

#: How long `ray start` / `ray stop` may take on a loaded 2-core machine [s].
RAY_COMMAND_TIMEOUT = 120
#: The figures that must match between the Ray run and the local run of the same point.
COMPARED = ("path_length", "end_error_m", "slip_median_pct", "slip_iqr_pct", "resteers")
LOOPBACK = {"127.0.0.1", "::1"}


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _session_pids(session: int) -> list[int]:
    """The processes of one session (the head's: every Ray process it started), from /proc."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                # Fields after the command name, which may hold spaces: state, ppid, pgrp, session.
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue  # the process ended meanwhile
            if int(fields[3]) == session:
                pids.append(int(entry.name))
    return pids


def _socket_inodes(pids: list[int]) -> set[int]:
    inodes = set()
    for pid in pids:
        try:
            links = [os.readlink(fd) for fd in Path(f"/proc/{pid}/fd").iterdir()]
        except OSError:
            continue
        inodes.update(int(link[8:-1]) for link in links if link.startswith("socket:["))
    return inodes


def _listening(session: int) -> set[tuple[str, int]]:
    """(address, port) of every listening TCP socket that a process of `session` holds, from
    /proc/net/tcp{,6} matched to the processes' socket inodes: other processes of the machine
    do not count, and sockets opened at any time are seen when this is called."""
    owned = _socket_inodes(_session_pids(session))
    found = set()
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        for line in Path(table).read_text().splitlines()[1:]:
            columns = line.split()
            local, state, inode = columns[1], columns[3], int(columns[9])
            if state != "0A" or inode not in owned:  # 0A: TCP_LISTEN
                continue
            address_hex, port_hex = local.split(":")
            raw = bytes.fromhex(address_hex)
            # The kernel prints each 32-bit word in host (little-endian) byte order.
            words = b"".join(raw[i:i + 4][::-1] for i in range(0, width // 2, 4))
            address = ipaddress.ip_address(words)
            mapped = getattr(address, "ipv4_mapped", None)  # ::ffff:127.0.0.1 is 127.0.0.1
            found.add((str(mapped or address), int(port_hex, 16)))
    return found


@pytest.fixture(scope="module")
def ray_head():
    """A one-node Ray cluster on 127.0.0.1 with token auth; yields (address, env, a function
    giving the listening sockets of the head's processes now, the archimede command)."""
    ray_bin = Path(sys.executable).parent / "ray"
    archimede_bin = Path(sys.executable).parent / "archimede"
    # Ray's socket paths live under its temp dir and must stay short (AF_UNIX paths are <108 bytes).
    home = Path(tempfile.mkdtemp(prefix="rayh"))
    env = {
        **os.environ,
        "HOME": str(home),
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
        "RAY_USAGE_STATS_ENABLED": "0",
    }
    env.pop("RAY_ADDRESS", None)
    token = subprocess.run(
        [str(ray_bin), "get-auth-token", "--generate"], env=env, capture_output=True, text=True,
        timeout=RAY_COMMAND_TIMEOUT, check=True,
    )
    assert (home / ".ray" / "auth_token").is_file(), token.stderr
    port = _free_port()
    # In the foreground (--block) and in a session of its own, so that the teardown stops this
    # head's processes and no others: `ray stop --force` would stop every Ray process of the
    # user, a developer's own clusters included.
    head = subprocess.Popen(
        [str(ray_bin), "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
         "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={home / 't'}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )
    try:
        _wait_started(head)
        yield f"127.0.0.1:{port}", env, lambda: _listening(head.pid), archimede_bin
    finally:
        _stop_session(head)
        shutil.rmtree(home, ignore_errors=True)


def _wait_started(head: subprocess.Popen) -> None:
    """Read the head's output until it says its runtime started; fail with that output if it
    exits first or the deadline passes."""
    seen: list[str] = []
    lines: queue.Queue[str | None] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in head.stdout] + [lines.put(None)], daemon=True).start()
    end = time.monotonic() + RAY_COMMAND_TIMEOUT
    while True:
        try:
            line = lines.get(timeout=max(0.0, end - time.monotonic()))
        except queue.Empty:
            raise AssertionError("ray start --head did not start within the deadline:\n" + "".join(seen[-40:])) from None
        if line is None:
            raise AssertionError(f"ray start --head exited {head.wait()}:\n" + "".join(seen[-40:]))
        seen.append(line)
        if "Ray runtime started" in line:
            return


#: How long the head's session may take over SIGTERM before SIGKILL [s]. `ray start --block`
#: shuts down gracefully in about 33 s here; nothing of a throwaway test head needs saving.
STOP_GRACE = 3.0


def _stop_session(head: subprocess.Popen) -> None:
    """SIGTERM to the head's session (the `ray start` process and every Ray process it
    started), SIGKILL to all of it after STOP_GRACE."""
    for sig, grace in ((signal.SIGTERM, STOP_GRACE), (signal.SIGKILL, RAY_COMMAND_TIMEOUT)):
        try:
            os.killpg(head.pid, sig)
        except ProcessLookupError:
            break
        try:
            head.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            continue
    head.wait()
    try:  # what the head started may outlive it: the whole session goes
        os.killpg(head.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def test_the_ray_head_listens_on_loopback_only(ray_head):
    address, _, listening, _ = ray_head
    opened = listening()
    assert ("127.0.0.1", int(address.rsplit(":", 1)[1])) in opened
    assert {ip for ip, _ in opened} <= LOOPBACK, sorted(opened)


def test_slope_sweep_on_ray_matches_the_local_runs(ray_head, tmp_path):
    address, env, listening, archimede_bin = ray_head
    out = tmp_path / "ray"
    done = subprocess.run(
        [str(archimede_bin), "campaign", "slope_sweep", "--ray", address, "--out", str(out), "--quiet"],
        env=env, capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == campaign.EXIT_OK, done.stderr[-3000:]
    summary = json.loads(done.stdout.splitlines()[-1])
    assert summary["executor"] == "ray" and summary["runs"] == 16 and summary["failed"] == 0
    with (out / "results.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["run"]) for r in rows] == list(range(16))
    assert len({r["worker_pid"] for r in rows} - {str(os.getpid())}) >= 1

    # The same points run here, in this process: the simulation is deterministic, so the Ray
    # workers must give the same figures (the steepest and the gentlest slope of each soil).
    points = campaign.load_spec("slope_sweep").points()
    chosen = [p for p in points if p["wheel_speed"] == 1.5 and p["slope_deg"] in (5.0, 20.0)]
    assert len(chosen) == 4
    for point in chosen:
        local = campaign.run_point(point)
        remote = rows[point["run"]]
        assert (remote["soil"], float(remote["slope_deg"])) == (point["soil"], point["slope_deg"])
        for name in COMPARED:
            assert float(remote[name]) == pytest.approx(float(local[name]), rel=1e-9, abs=1e-12), (point, name)
    # Steeper is slippier on both soils, on the cluster as here.
    for soil in ("A", "B"):
        slips = [float(r["slip_median_pct"]) for r in rows if r["soil"] == soil and float(r["wheel_speed"]) == 1.5]
        assert slips == sorted(slips) and slips[-1] > slips[0]
    # The workers the campaign started listen on loopback too.
    assert {ip for ip, _ in listening()} <= LOOPBACK, sorted(listening())


def test_a_cluster_that_is_not_there_is_a_clear_error(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text("[campaign]\nscenario='uphill'\n[fixed]\nslope_deg=5.0\nduration=1.5\n")
    code = campaign.main([str(spec), "--ray", f"127.0.0.1:{_free_port()}", "--out", str(tmp_path / "out"), "--quiet"])
    assert code == campaign.EXIT_NO_RAY
    assert "cannot connect to the Ray cluster" in capsys.readouterr().err
    assert not (tmp_path / "out" / "results.csv").exists()


def test_a_calibration_on_ray_is_the_calibration_here(ray_head, tmp_path):
    """`archimede calibrate --ray ADDRESS`: the replays of each evaluation run on the cluster's
    workers (through the campaign executor), and the fit is the one made in this process."""
    address, env, _, archimede_bin = ray_head
    hidden = dataclasses.replace(SOILS["tephra"], name="hidden", friction_angle=math.radians(43.0))
    for slope in (6.0, 16.0):
        write_scenario_recording(run_scenario("uphill", soil=hidden, slope_deg=slope, duration=2.5, keep_ticks=True),
                                 tmp_path / "rec", f"uphill_{slope:g}deg")
    done = subprocess.run(
        [str(archimede_bin), "calibrate", str(tmp_path / "rec"), "--start", "tephra", "--fit", "friction_angle",
         "--out", str(tmp_path / "out"), "--ray", address, "--quiet"],
        env=env, capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((tmp_path / "out" / "calibration.json").read_text())
    assert report["executor"]["kind"] == "ray" and report["executor"]["workers"] >= 1
    here = calibrate([recorded_run(p) for p in sorted((tmp_path / "rec").glob("*.mcap"))], SOILS["tephra"],
                     ["friction_angle"])
    assert load_soil_file(tmp_path / "out" / "fitted_soil.toml").friction_angle == here.fitted.friction_angle
    assert math.degrees(here.fitted.friction_angle) == pytest.approx(43.0, abs=0.3)
