"""A short real session (control loop + real-time PyBullet simulator) recorded to MCAP."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from kinematics import RoverGeometry


def _record_session(directory, twist, drive_seconds: float):
    from control import ControlLoop
    from control.config import ControlConfig
    from recording import SessionRecorder
    from sim.backend import SimBackend
    from sim.world import SimConfig

    geometry = RoverGeometry.archimede("low_grousers")
    backend = SimBackend(SimConfig(soil="hard"), realtime=True)
    backend.start()
    control = ControlLoop(backend, geometry, ControlConfig())
    recorder = SessionRecorder(directory, geometry=geometry, fsync=False)
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(0.002):  # ~500 Hz sampler; each control tick is recorded once
            recorder.record(control.snapshot())

    sampler = threading.Thread(target=sample, daemon=True)
    try:
        control.start()
        recorder.start({"session": "sim", "backend": "sim", "wheel_set": "low_grousers", "soil": "hard"})
        sampler.start()
        # A teleop client: keep-alive drive requests at 20 Hz until the rover has driven long enough.
        deadline = control.snapshot().time + 30.0
        while control.snapshot().phase.value != "drive" and control.snapshot().time < deadline:
            control.drive(np.array(twist), source="test", duration=0.25)
            stop.wait(0.05)
        end = control.snapshot().time + drive_seconds
        while control.snapshot().time < end:
            control.drive(np.array(twist), source="test", duration=0.25)
            stop.wait(0.05)
        settle = control.snapshot().time + 0.8
        while control.snapshot().time < settle:
            stop.wait(0.05)
    finally:
        stop.set()
        if sampler.is_alive():
            sampler.join()
        info = recorder.stop()
        control.stop()
        backend.close()
    return directory / info.name


@pytest.fixture(scope="session")
def sim_recording(tmp_path_factory):
    """Path of a recorded session: a left arc (vx 0.25 m/s, wz 0.15 rad/s) for 2 s on hard ground."""
    return _record_session(tmp_path_factory.mktemp("sim_session"), (0.25, 0.0, 0.15), 2.0)


def scripted_recording(directory, segments, config=None):
    """Record a session made by stepping a SimWorld directly with scripted wheel goals, one
    control tick every 10 ms, the way the reality-gap twin steps (so the same conditions give
    the same run). segments: [(duration [s], steer (4,) [rad], wheel speed (4,) [rad/s])]."""
    from backend.state import Phase, RoverState, WheelState
    from kinematics import Odometry
    from recording import SessionRecorder
    from sim.world import DT, SimConfig, SimWorld

    config = config if config is not None else SimConfig()
    recorder = SessionRecorder(directory, fsync=False)
    recorder.start({"session": "rover", "wheel_set": "low_grousers"})
    with SimWorld(config) as world:
        odometry = Odometry(world.geometry)
        limits = world.geometry.steer_limits
        k = 0
        for duration, steer, speed in segments:
            steer, speed = np.asarray(steer, float), np.asarray(speed, float)
            for _ in range(int(round(duration / 0.01))):
                reading = world.sensors()
                pose = odometry.update(reading.steer, reading.wheel_angle).pose
                wheels = tuple(
                    WheelState(name, float(reading.steer[i]), float(steer[i]), float(reading.wheel_rate[i]),
                               float(speed[i]), float(reading.wheel_angle[i]), float(limits[i, 0]), float(limits[i, 1]))
                    for i, name in enumerate(("fl", "fr", "rl", "rr"))
                )
                truth = tuple(float(v) for v in world.truth().pose.as_array())
                recorder.record(RoverState(
                    time=0.01 * k, mode="general_ackermann", policy="paper",
                    phase=Phase.DRIVE if np.any(speed) else Phase.IDLE, estop=False, lease_holder="script",
                    command=(0.0, 0.0, 0.0), twist=(0.0, 0.0, 0.0), admissible=True, icr_commanded=None, icr=None,
                    truth_pose=truth, odometry_pose=pose, rover_odometry_pose=None, wheels=wheels,
                    backend={"name": "script", "link": "CONNECTED", "healthy": True}, distance_travelled=0.0,
                    odometry_error=None, trace_epoch=0,
                ))
                world.command(steer, speed)
                world.step(int(round(0.01 * (k + 1) / DT)) - world.step_index)
                k += 1
    info = recorder.stop()
    return directory / info.name


@pytest.fixture(scope="session")
def scripted_session(tmp_path_factory):
    """A scripted session on flat hard ground: re-steer, a straight 1.5 s at 3 rad/s, a left arc, stop."""
    from kinematics import solve

    arc = solve("symmetric_ackermann", np.array([0.2, 0.0, 0.25]))
    straight = np.zeros(4)
    segments = [
        (0.3, straight, np.zeros(4)),
        (1.5, straight, np.full(4, 3.0)),
        (0.6, arc.steer[0], np.zeros(4)),
        (1.5, arc.steer[0], arc.wheel_speed[0]),
        (0.5, arc.steer[0], np.zeros(4)),
    ]
    return scripted_recording(tmp_path_factory.mktemp("scripted"), segments)
