"""Synthetic RoverStates with every optional field exercised, and a short real session."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from backend.state import Phase, RoverState, WheelState
from kinematics import RoverGeometry

GEOMETRY = RoverGeometry.archimede("low_grousers")
PHASES = list(Phase)


def synthetic_state(k: int, dt: float = 0.01) -> RoverState:
    """Tick k of a made-up session: the values follow simple formulas of k, and the optional
    fields (ICRs, truth, rover odometry, lease, shadow) come and go."""
    t = 12.5 + k * dt
    limits = GEOMETRY.steer_limits
    wheels = tuple(
        WheelState(
            name=name,
            steer=0.1 * i + 0.001 * k,
            steer_goal=0.1 * i,
            speed=2.0 + 0.01 * k,
            speed_goal=2.0,
            angle=0.02 * k + i,
            steer_min=float(limits[i, 0]),
            steer_max=float(limits[i, 1]),
        )
        for i, name in enumerate(("fl", "fr", "rl", "rr"))
    )
    shadow = {"healthy": True, "message": "", "pose": [0.01 * k, 0.0, 0.1, 0.0, 0.0, 0.001 * k]} if k % 4 else None
    return RoverState(
        time=t,
        mode="symmetric_ackermann" if k % 50 < 25 else "general_ackermann",
        policy="paper",
        phase=PHASES[k % len(PHASES)],
        estop=k % 17 == 0,
        lease_holder=None if k % 5 == 0 else f"client-{k % 3}",
        command=(0.2, 0.01 * (k % 7), 0.1),
        twist=(0.2, 0.0, 0.1 * math.sin(0.1 * k)),
        admissible=k % 9 != 0,
        icr_commanded=None if k % 3 == 0 else (0.0, 2.0 + 0.001 * k),
        icr=None if k % 6 == 0 else (0.0, 2.0),
        truth_pose=None if k % 2 else (0.01 * k, 0.002 * k, 0.12, 0.001, 0.17, 0.003 * k),
        odometry_pose=(0.0101 * k, 0.002 * k, 0.003 * k),
        rover_odometry_pose=None if k % 10 < 5 else (0.0099 * k, 0.0, 0.0),
        wheels=wheels,
        backend={
            "name": "rover+shadow",
            "link": "CONNECTED" if k % 30 else "STALE",
            "healthy": True,
            "armed": k > 3,
            "requires_arming": True,
            "message": "" if k % 30 else "telemetry late",
            "telemetry_age": 0.001 * (k % 13),
            "details": {"step": k, "shadow": shadow, "nested": {"values": [1, 2.5, None]}},
        },
        distance_travelled=0.0101 * k,
        odometry_error=None if k % 2 else 0.0001 * k,
        trace_epoch=k // 100,
        message="" if k % 11 else "e-stop latched by test",
    )


@pytest.fixture
def make_state():
    return synthetic_state


def record_real_session(directory, drive_twist=(0.25, 0.0, 0.0), drive_seconds=1.2, meta=None):
    """Drive the real control loop over the real (PyBullet, real-time) simulator and record the
    states a sampler thread sees. Returns (RecordingInfo, recorded states)."""
    from control import ControlLoop
    from control.config import ControlConfig
    from recording import SessionRecorder
    from sim.backend import SimBackend
    from sim.world import SimConfig

    backend = SimBackend(SimConfig(), realtime=True)
    backend.start()
    control = ControlLoop(backend, GEOMETRY, ControlConfig())
    recorder = SessionRecorder(directory, geometry=GEOMETRY, fsync=False)
    recorded: list[RoverState] = []
    stop = threading.Event()

    def sample() -> None:
        # Samples at about 500 Hz; record() skips a state it has already seen.
        while not stop.wait(0.002):
            state = control.snapshot()
            if recorder.record(state):
                recorded.append(state)

    sampler = threading.Thread(target=sample, daemon=True)
    try:
        control.start()
        recorder.start(meta or {"session": "sim", "backend": "sim", "wheel_set": "low_grousers", "soil": "hard"})
        sampler.start()
        deadline = control.snapshot().time + 30.0
        while control.snapshot().distance_travelled < 0.02 and control.snapshot().time < deadline:
            control.drive(np.array(drive_twist), source="test", duration=0.25)
            stop.wait(0.05)
        end = control.snapshot().time + drive_seconds
        while control.snapshot().time < end:
            control.drive(np.array(drive_twist), source="test", duration=0.25)
            stop.wait(0.05)
        settle = control.snapshot().time + 0.6
        while control.snapshot().time < settle:
            stop.wait(0.05)
    finally:
        stop.set()
        if sampler.is_alive():
            sampler.join()
        info = recorder.stop()
        control.stop()
        backend.close()
    return info, recorded


@pytest.fixture(scope="module")
def real_session(tmp_path_factory):
    """(directory, RecordingInfo, recorded RoverStates) of a short real simulated session."""
    directory = tmp_path_factory.mktemp("real_session")
    info, states = record_real_session(directory)
    return directory, info, states
