"""SessionRecorder and read_recording: what goes in comes back, Foxglove's standard decoders read
the standard channels, the control loop is never blocked, a killed writer leaves a readable file."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from backend.jsonable import plain
from kinematics import RoverGeometry, forward
from recording import (
    PROJECT_CHANNELS,
    STANDARD_CHANNELS,
    RecordingError,
    SessionRecorder,
    list_recordings,
    read_recording,
    recording_path,
)

REPO = Path(__file__).resolve().parents[2]
#: Pause between two reads of a file being written [s]: a poll interval, not a synchronisation.
POLL_S = 0.02


def _record(directory, states, meta=None, **options) -> Path:
    recorder = SessionRecorder(directory, fsync=False, **options)
    recorder.start(meta if meta is not None else {"session": "sim", "soil": "hard"})
    for state in states:
        assert recorder.record(state)
    info = recorder.stop()
    return Path(directory) / info.name


def _expected(state):
    """A state as it comes back: the backend dict in its JSON form."""
    return dataclasses.replace(state, backend=plain(state.backend))


def test_synthetic_session_reads_back_identically(tmp_path, make_state):
    states = [make_state(k) for k in range(400)]
    path = _record(tmp_path, states, meta={"session": "shadow", "soil": "A", "note": [1, 2]})

    data = read_recording(path)

    assert len(data) == 400 and not data.truncated and data.dropped == 0
    assert data.states() == [_expected(s) for s in states]
    assert data.meta["soil"] == "A" and data.meta["note"] == [1, 2] and data.meta["session"] == "shadow"
    assert data.wheel_radius == pytest.approx(0.085)
    np.testing.assert_array_equal(data.t, [s.time for s in states])
    assert np.isnan(data.truth_pose[1]).all() and data.truth_pose[0, 4] == states[0].truth_pose[4]
    # The shadow simulation's pose comes out of the backend details as its own series.
    np.testing.assert_array_equal(data.shadow_pose[1], states[1].backend["details"]["shadow"]["pose"])
    assert np.isnan(data.shadow_pose[0]).all()
    assert path.name.endswith("-shadow.mcap")


def test_residual_is_the_forward_kinematics_misfit(tmp_path, make_state):
    states = [make_state(k) for k in range(20)]
    data = read_recording(_record(tmp_path, states))
    # The oracle, apart from kinematics.forward: each wheel's contact velocity r w (cos d, sin d)
    # against the rigid body's (vx - wz y_i, vy + wz x_i), fitted by numpy's least squares.
    positions = RoverGeometry.archimede("low_grousers").wheel_positions
    design = np.zeros((8, 3))
    design[0::2, 0], design[0::2, 2] = 1.0, -positions[:, 1]
    design[1::2, 1], design[1::2, 2] = 1.0, positions[:, 0]
    for row, state in enumerate(states):
        steer = np.array([w.steer for w in state.wheels])
        velocity = data.wheel_radius * np.array([w.speed for w in state.wheels])
        measured = np.column_stack([velocity * np.cos(steer), velocity * np.sin(steer)]).reshape(8)
        twist = np.linalg.lstsq(design, measured, rcond=None)[0]
        misfit = np.linalg.norm((measured - design @ twist).reshape(4, 2), axis=1)
        np.testing.assert_allclose(data.twist_estimate[row], twist, rtol=0, atol=1e-12)
        np.testing.assert_allclose(data.residual[row], misfit, rtol=0, atol=1e-12)
    assert np.all(data.residual > 1e-4)  # the made-up wheels disagree with a rigid body


def test_listing_and_names(tmp_path, make_state):
    first = _record(tmp_path, [make_state(k) for k in range(30)])
    second = _record(tmp_path, [make_state(k) for k in range(10)], meta={"session": "rover"})
    (tmp_path / "notes.txt").write_text("not a recording")

    infos = {info.name: info for info in list_recordings(tmp_path)}

    assert set(infos) == {first.name, second.name}
    info = infos[first.name]
    assert info.complete and not info.active and info.dropped == 0
    assert info.duration_s == pytest.approx(29 * 0.01)
    assert info.messages > 30 * len(PROJECT_CHANNELS)
    assert info.meta["session"] == "sim" and info.size_bytes == first.stat().st_size
    assert recording_path(tmp_path, second.name) == second
    assert list_recordings(tmp_path / "missing") == []


@pytest.mark.parametrize("name", ["../etc.mcap", "a/b.mcap", "x.txt", "", ".hidden.mcap", "a..b.mcap", 5])
def test_recording_path_refuses_bad_names(tmp_path, name):
    with pytest.raises(ValueError, match="not valid"):
        recording_path(tmp_path, name)


def test_recording_path_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no recording named"):
        recording_path(tmp_path, "20260101-000000-sim.mcap")


def test_start_stop_rules(tmp_path, make_state):
    recorder = SessionRecorder(tmp_path, fsync=False)
    assert recorder.stop() is None
    assert not recorder.record(make_state(0))  # not recording: ignored
    info = recorder.start({"session": "sim"})
    assert info.active and recorder.active
    with pytest.raises(RecordingError, match="already running"):
        recorder.start()
    state = make_state(1)
    assert recorder.record(state)
    assert not recorder.record(state)  # the same tick twice is written once
    assert [i.name for i in recorder.recordings() if i.active] == [info.name]
    done = recorder.stop()
    assert done.complete and not recorder.active
    assert recorder.status()["written"] == 1
    again = recorder.start({"session": "sim"})
    recorder.stop()
    assert again.name != info.name
    assert len(read_recording(recorder.path_for(info.name))) == 1


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="JSON-ready"):
        SessionRecorder(tmp_path).start({"value": math.nan})
    with pytest.raises(ValueError, match="JSON-ready"):
        SessionRecorder(tmp_path).start({"value": object()})
    with pytest.raises(ValueError, match="queue_size"):
        SessionRecorder(tmp_path, queue_size=2)
    with pytest.raises(ValueError, match="flush_period"):
        SessionRecorder(tmp_path, flush_period=0.0)
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_bytes(b"definitely not mcap")
    with pytest.raises(RecordingError, match="not a readable MCAP"):
        read_recording(not_mcap)


class _Gate:
    """A backend detail whose text form blocks until released: it stalls the writer thread
    (which serialises the details) while the producer keeps recording."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()

    def __str__(self) -> str:
        self.entered.set()
        self.release.wait()
        return "gate"


def test_record_never_blocks_and_counts_drops(tmp_path, make_state):
    gate = _Gate()
    recorder = SessionRecorder(tmp_path, queue_size=16, fsync=False)
    recorder.start({"session": "sim"})
    first = make_state(0)
    first = dataclasses.replace(first, backend={**first.backend, "details": {"gate": gate}})
    assert recorder.record(first)
    assert gate.entered.wait(10.0)  # the writer is now stuck inside tick 0
    accepted = [recorder.record(make_state(k)) for k in range(1, 41)]  # would hang if record() blocked
    assert accepted == [True] * 16 + [False] * 24
    assert recorder.status()["dropped"] == 24
    gate.release.set()
    info = recorder.stop()

    data = read_recording(tmp_path / info.name)
    assert len(data) == 17 and data.dropped == 24 and info.dropped == 24
    np.testing.assert_allclose(data.t, [make_state(k).time for k in range(17)])
    assert data.backend[0]["details"] == {"gate": "gate"}


def test_standard_channels_decode_as_ros2_messages(tmp_path, make_state):
    from mcap_ros2.decoder import DecoderFactory

    states = [make_state(k) for k in range(12)]
    path = _record(tmp_path, states)
    decoded: dict[str, list] = {}
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for schema, channel, _message, message in reader.iter_decoded_messages(topics=list(STANDARD_CHANNELS)):
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert schema.name == STANDARD_CHANNELS[channel.topic].replace("/", "/msg/")
            decoded.setdefault(channel.topic, []).append(message)

    truth_states = [s for s in states if s.truth_pose is not None]
    assert len(decoded["/archimede/pose/truth"]) == len(truth_states)
    for message, state in zip(decoded["/archimede/pose/truth"], truth_states, strict=False):
        x, y, z, roll, pitch, yaw = state.truth_pose
        p, q = message.pose.position, message.pose.orientation
        assert (p.x, p.y, p.z) == (x, y, z) and message.header.frame_id == "world"
        # Quaternion back to roll, pitch, yaw (ZYX).
        assert math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)) == pytest.approx(yaw, abs=1e-12)
        assert math.asin(2 * (q.w * q.y - q.z * q.x)) == pytest.approx(pitch, abs=1e-12)
        assert math.atan2(2 * (q.w * q.x + q.y * q.z), 1 - 2 * (q.x**2 + q.y**2)) == pytest.approx(roll, abs=1e-12)

    joints = decoded["/archimede/joint_states"][3]
    state = states[3]
    assert joints.name == [f"{w}_steer_joint" for w in ("fl", "fr", "rl", "rr")] + [
        f"{w}_wheel_joint" for w in ("fl", "fr", "rl", "rr")
    ]
    assert joints.position == [w.steer for w in state.wheels] + [w.angle for w in state.wheels]
    assert joints.velocity[4:] == [w.speed for w in state.wheels] and all(math.isnan(v) for v in joints.velocity[:4])
    goals = decoded["/archimede/joint_goals"][3]
    assert goals.position[:4] == [w.steer_goal for w in state.wheels]
    assert goals.velocity[4:] == [w.speed_goal for w in state.wheels]

    command = decoded["/archimede/cmd_vel"][5].twist
    assert (command.linear.x, command.linear.y, command.angular.z) == states[5].command
    achieved = decoded["/archimede/twist"][5].twist
    assert (achieved.linear.x, achieved.linear.y, achieved.angular.z) == states[5].twist

    odom = decoded["/archimede/odom"][7]
    assert odom.child_frame_id == "base_link" and len(odom.pose.covariance) == 36
    assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == states[7].odometry_pose[:2]
    twist, _ = forward([w.steer for w in states[7].wheels], [w.speed for w in states[7].wheels])
    assert odom.twist.twist.linear.x == pytest.approx(twist[0, 0], abs=1e-12)

    tf = decoded["/tf"][1]  # tick 1 has no truth: base_link follows the odometry
    assert [t.child_frame_id for t in tf.transforms] == ["base_link", "base_link_odometry"]
    assert tf.transforms[0].transform.translation.x == states[1].odometry_pose[0]
    tf = decoded["/tf"][2]  # tick 2 has a truth: base_link follows it
    assert tf.transforms[0].transform.translation.z == states[2].truth_pose[2]
    assert len(decoded["/archimede/pose/rover_odometry"]) == sum(s.rover_odometry_pose is not None for s in states)
    assert len(decoded["/archimede/pose/shadow"]) == sum(1 for k in range(12) if k % 4)
    # Log times follow the loop time, starting at the recording's wall-clock start.
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in decoded["/archimede/twist"]])
    assert np.all(np.abs(np.diff(stamps) - 10_000_000) <= 1)  # 10 ms apart [ns], to the nanosecond


def _old_quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> tuple:
    """Oracle: the recorder's own ZYX formula before it used kinematics.rotations, (x, y, z, w)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def test_pose_orientations_on_random_angles_are_the_old_formulas_to_the_bit(tmp_path, make_state):
    from mcap_ros2.decoder import DecoderFactory

    rng = np.random.default_rng(7)
    angles = rng.uniform([-math.pi, -0.5 * math.pi, -math.pi], [math.pi, 0.5 * math.pi, math.pi], size=(40, 3))
    base = make_state(0)
    states = [
        dataclasses.replace(base, time=base.time + 0.01 * k, truth_pose=(0.1 * k, 0.0, 0.12, *map(float, rpy)))
        for k, rpy in enumerate(angles)
    ]
    path = _record(tmp_path, states)
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        poses = [m for *_, m in reader.iter_decoded_messages(topics=["/archimede/pose/truth"])]
    assert len(poses) == len(states)
    for message, rpy in zip(poses, angles, strict=False):
        q = message.pose.orientation
        assert (q.x, q.y, q.z, q.w) == _old_quaternion_from_rpy(*map(float, rpy))


def test_project_channels_follow_their_json_schemas(tmp_path, make_state):
    import jsonschema

    path = _record(tmp_path, [make_state(k) for k in range(40)])
    counts: dict[str, int] = {}
    with path.open("rb") as handle:
        for schema, channel, message in make_reader(handle).iter_messages(topics=list(PROJECT_CHANNELS)):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert schema.name == PROJECT_CHANNELS[channel.topic][0]
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {topic: 40 for topic in PROJECT_CHANNELS}


_CHILD = textwrap.dedent(
    """
    import sys, threading, time
    sys.path.insert(0, {tests!r})
    from conftest import synthetic_state
    from recording import SessionRecorder

    # Chunks so large that only the time-based flush can put data on disk.
    recorder = SessionRecorder({directory!r}, flush_period=0.2, chunk_bytes=64 * 1024 * 1024)
    info = recorder.start({{"session": "sim"}})
    print(info.name, flush=True)
    pace = threading.Event()
    k = 0
    next_tick = time.monotonic()
    while True:  # a 100 Hz control loop that never stops on its own
        recorder.record(synthetic_state(k))
        k += 1
        next_tick += 0.01
        pace.wait(max(0.0, next_tick - time.monotonic()))
    """
)


def test_killed_writer_leaves_a_readable_file(tmp_path):
    script = _CHILD.format(tests=str(Path(__file__).parent), directory=str(tmp_path))
    child = subprocess.Popen([sys.executable, "-c", script], cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        name = child.stdout.readline().strip()
        path = tmp_path / name
        seen = 0
        deadline = time.monotonic() + 60.0
        while seen < 60 and time.monotonic() < deadline and child.poll() is None:
            seen = len(read_recording(path))  # the file is being written: read what is complete
            time.sleep(POLL_S)  # a poll interval inside the deadline loop, not a wait
        assert seen >= 60, f"only {seen} ticks reached the disk while recording"
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10.0)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10.0)
        child.stdout.close()

    data = read_recording(path)
    assert data.truncated and data.dropped is None
    assert len(data) >= seen
    # Exactly the first ticks, in order, nothing torn or out of place.
    np.testing.assert_allclose(data.t, [12.5 + 0.01 * k for k in range(len(data))], rtol=0, atol=1e-9)
    np.testing.assert_allclose(data.odometry_pose[:, 0], [0.0101 * k for k in range(len(data))], rtol=0, atol=1e-12)
    info = {i.name: i for i in list_recordings(tmp_path)}[name]
    assert not info.complete and info.duration_s is None


def test_real_control_loop_session_round_trips(real_session):
    directory, info, states = real_session
    data = read_recording(Path(directory) / info.name)

    assert len(data) == len(states) > 50 and data.dropped == 0
    assert data.states() == [_expected(s) for s in states]
    assert data.has_truth and data.distance_travelled[-1] > 0.1
    assert "drive" in data.phase and {b["link"] for b in data.backend} == {"CONNECTED"}
    # Real wheels on hard ground agree with a rigid body: small residuals while driving.
    driving = np.array([p == "drive" for p in data.phase])
    assert np.median(data.residual[driving]) < 0.01
    # A replay shows the ground the session was driven on.
    from app.replay import Replay
    from backend.interface import TerrainInfo

    assert Replay(data).terrain == TerrainInfo("flat")
