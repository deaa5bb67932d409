"""A real-time SimBackend whose rover is still rests: time and telemetry go on without physics
steps, and any command, reset or arm wakes it at once. The waits are on published telemetry or
the backend's own status, each with a deadline; nothing here times the thread.
"""

import time

import numpy as np
import pytest

from backend.interface import Telemetry, WheelCommand
from sim.backend import SimBackend

#: Longest a test waits for a condition [s of wall time]; a deadline, not a timing assertion.
DEADLINE = 60.0
#: A command lives this long [s]: longer than a loaded machine can stall this thread.
COMMAND_TIMEOUT = 5.0


def command(steer=(0.0, 0.0, 0.0, 0.0), wheel_speed=0.0) -> WheelCommand:
    speed = np.full(4, float(wheel_speed))
    return WheelCommand(
        steer=np.asarray(steer, dtype=float), wheel_speed=speed, twist=np.array([speed[0] * 0.085, 0.0, 0.0]),
        mode="parallel", stamp=time.monotonic(),
    )


def until(backend: SimBackend, condition, what: str) -> Telemetry:
    try:
        return backend.wait_for_telemetry(condition, DEADLINE)
    except TimeoutError:
        raise AssertionError(f"timed out waiting for {what}; status {backend.status()}") from None


def resting(backend: SimBackend) -> bool:
    return backend.status().diagnostics["resting"]


@pytest.fixture
def backend():
    instance = SimBackend(realtime=True, command_timeout=COMMAND_TIMEOUT)
    instance.start()
    until(instance, lambda t: resting(instance), "the still rover to rest")
    yield instance
    instance.close()


def test_a_resting_rover_keeps_its_clock_and_telemetry_and_stays_put(backend):
    first = backend.latest()
    steps = backend.status().diagnostics["step"]
    started = time.monotonic()
    later = until(backend, lambda t: t.stamp > first.stamp + 0.5, "half a second of simulated time")
    assert resting(backend)
    assert later.stamp <= first.stamp + (time.monotonic() - started) + 0.06  # never ahead of the wall clock
    assert backend.status().diagnostics["step"] > steps
    assert later.truth_pose.x == pytest.approx(first.truth_pose.x, abs=1e-9)
    assert np.array_equal(later.wheel_angle, first.wheel_angle)


def test_a_drive_command_wakes_it_and_the_rover_drives(backend):
    start = backend.latest().truth_pose.x
    backend.send(command(wheel_speed=2.0))
    moving = until(backend, lambda t: t.truth_pose.x > start + 0.1, "the rover to drive forward")
    assert not resting(backend)
    assert np.all(moving.wheel_rate > 1.0)


def test_a_steering_goal_alone_wakes_it_and_the_wheels_turn(backend):
    goal = (0.3, 0.3, -0.3, -0.3)
    backend.send(command(steer=goal))
    steered = until(backend, lambda t: np.allclose(t.steer, goal, atol=0.02), "the wheels to reach the goal")
    assert np.allclose(steered.steer, goal, atol=0.02)


def test_a_reset_wakes_it_and_moves_the_rover(backend):
    backend.reset((1.0, 0.5, 0.0))
    moved = until(backend, lambda t: abs(t.truth_pose.x - 1.0) < 0.01, "the rover at the reset pose")
    assert moved.truth_pose.y == pytest.approx(0.5, abs=0.01)
    assert backend.status().diagnostics["resets"] == 1
