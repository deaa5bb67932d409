"""Against a real Archimede (opt-in):

    ROVER_URL=ws://ROVER:9090 [ROVER_CONFIG=rover.toml] pytest -m real_rover tests/rover_link

Read-only by default: connects, checks telemetry, arms and disarms without moving. With
ROVER_ALLOW_MOTION=1 it also creeps forward at 0.05 m/s for up to 2 s in symmetric Ackermann
mode and e-stops; put the rover on blocks or in a clear area first.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from backend.interface import LinkState, WheelCommand
from rover_link import RoverLinkBackend, load_config

URL = os.environ.get("ROVER_URL")
pytestmark = [
    pytest.mark.real_rover,
    pytest.mark.skipif(not URL, reason="set ROVER_URL=ws://HOST:9090 to test a real rover"),
]
#: Creep speed [m/s] and how long to try it [s].
CREEP_SPEED = 0.05
CREEP_FOR_S = 2.0
#: Wheel rate that counts as turning / stopped [rad/s].
TURNING = 0.05


@pytest.fixture
def rover(kit):
    backend = RoverLinkBackend(load_config(os.environ.get("ROVER_CONFIG"), url=URL))
    backend.start()
    try:
        kit.wait_link(backend, LinkState.CONNECTED, timeout=15.0)
        yield backend
    finally:
        backend.close()


def test_real_rover_connects_with_complete_telemetry(rover, kit):
    telemetry = rover.latest()
    assert telemetry is not None
    for name in ("steer", "wheel_angle", "wheel_rate"):
        values = getattr(telemetry, name)
        assert values.shape == (4,) and np.all(np.isfinite(values)), name
    limits = np.radians([[-92.0, 33.66], [-33.66, 92.0], [-33.66, 92.0], [-92.0, 33.66]])
    assert np.all(telemetry.steer >= limits[:, 0] - 0.05) and np.all(telemetry.steer <= limits[:, 1] + 0.05), (
        f"steering {np.degrees(telemetry.steer).round(1)} deg is outside the Archimede ranges: check joint signs"
    )
    if rover.config.odom.topic is not None:
        kit.wait_until(lambda: rover.latest().rover_odometry is not None, 5.0, f"odometry on {rover.config.odom.topic}")
    status = rover.status()
    assert status.healthy and not status.armed, status.message
    assert status.diagnostics["rtt_s"] is not None and status.diagnostics["rtt_s"] < rover.config.safety.max_rtt_s
    rover.arm()
    assert rover.status().armed
    rover.disarm()
    assert not rover.status().armed


@pytest.mark.skipif(os.environ.get("ROVER_ALLOW_MOTION") != "1", reason="set ROVER_ALLOW_MOTION=1 to move the rover")
def test_real_rover_creeps_and_estops(rover, kit):
    rover.arm()
    deadline = time.monotonic() + CREEP_FOR_S
    turning = False
    while time.monotonic() < deadline and not turning:
        creep = [CREEP_SPEED, 0.0, 0.0]
        rover.send(WheelCommand(np.zeros(4), np.zeros(4), creep, "symmetric_ackermann", time.monotonic()))
        telemetry = rover.latest()
        turning = telemetry is not None and bool(np.all(telemetry.wheel_rate > TURNING))
        time.sleep(0.05)  # the stand-in control loop's period
    rover.estop()
    assert turning, f"wheels did not all turn forward: {rover.latest().wheel_rate} rad/s ({rover.status().message})"
    kit.wait_until(lambda: np.all(np.abs(rover.latest().wheel_rate) < TURNING), 3.0, "the wheels to stop after e-stop")
    rover.release_estop()
