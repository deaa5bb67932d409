"""SimBackend: its own thread, the command watchdog, queued requests, faults, close.

The watchdog's clock is a ManualClock the test moves by hand, so a command's age changes only
when the test says so: however slowly this thread runs next to the simulation, a held command
neither goes stale early nor drives on late. Waits are on published telemetry
(SimBackend.wait_for_telemetry) and spans of simulated time; DEADLINE is only there so a
broken backend fails the test instead of hanging it.
"""

import dataclasses
import math
import threading
import time

import numpy as np
import pytest

from backend.interface import (
    BackendHealth,
    BackendStatus,
    LinkState,
    Telemetry,
    TerrainInfo,
    WheelCommand,
)
from backend.report import published_details
from sim import make_backend
from sim.backend import SimBackend
from sim.world import SimConfig, SimulationDiverged, SimWorld

#: Longest a test waits for a condition [s of wall time]; a deadline, not a timing assertion.
DEADLINE = 30.0
#: The drive command's wheel speed [rad/s] and the body speed it gives [m/s] (r = 0.085 m).
SPEED = 2.0


class ManualClock:
    """A monotonic clock [s] that moves only when the test calls advance()."""

    def __init__(self, start: float = 1000.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        assert seconds >= 0.0
        self.now += seconds


def until(b: SimBackend, condition, what: str) -> Telemetry:
    """The first published telemetry for which condition(telemetry) holds."""
    try:
        return b.wait_for_telemetry(condition, DEADLINE)
    except TimeoutError:
        raise AssertionError(f"timed out waiting for {what}; status {b.status()}") from None


def state_is(b: SimBackend, state: str, what: str) -> Telemetry:
    return until(b, lambda t: b.status().diagnostics["command"] == state, what)


def after(b: SimBackend, seconds: float, start: Telemetry | None = None) -> Telemetry:
    """The first telemetry at least `seconds` of simulated time after `start` (default: now)."""
    begin = (start or b.latest()).stamp
    return until(b, lambda t: t.stamp >= begin + seconds, f"{seconds} s of simulation")


def poll(condition, what: str):
    """For conditions no publish announces (a fault stops publishing): poll with a deadline."""
    end = time.monotonic() + DEADLINE
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def drive(stamp: float, speed: float = SPEED) -> WheelCommand:
    return WheelCommand(
        steer=np.zeros(4), wheel_speed=np.full(4, speed), twist=np.array([speed * 0.085, 0.0, 0.0]), mode="parallel",
        stamp=stamp,
    )


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def backend(clock):
    created = []

    def factory(**kwargs) -> SimBackend:
        instance = SimBackend(**{"realtime": False, "clock": clock, **kwargs})
        created.append(instance)
        instance.start()
        return instance

    yield factory
    for instance in created:
        instance.close()


def test_starts_publishes_telemetry_and_reports_health(backend):
    b = backend()
    b.start()  # idempotent
    first = b.latest()
    assert first is not None and first.truth_pose is not None and first.steer.shape == (4,)
    after(b, 0.5, first)
    status = b.status()
    assert status.healthy and status.link == LinkState.CONNECTED and not status.requires_arming
    assert status.soil == "hard" and status.diagnostics["command"] == "none"
    assert status.terrain == TerrainInfo("flat")


def test_health_is_the_status_without_its_facts_and_the_details_keep_their_order(backend):
    b = backend()
    health, status = b.health(), b.status()
    assert type(health) is BackendHealth and isinstance(status, BackendStatus)
    head = {f.name: getattr(status, f.name) for f in dataclasses.fields(BackendHealth) if f.name != "telemetry_age"}
    assert {f.name: getattr(health, f.name) for f in dataclasses.fields(BackendHealth) if f.name != "telemetry_age"} == head
    assert health.telemetry_age is not None and health.telemetry_age >= 0
    # The published details as they always were: the terrain and soil, then the counters.
    assert list(published_details(status))[:5] == ["terrain", "soil", "wheel_set", "realtime", "step"]
    assert published_details(status)["terrain"] == {"kind": "flat"}


def test_fresh_commands_drive_the_rover(backend, clock):
    b = backend()
    b.send(drive(clock()))
    moving = until(b, lambda t: t.truth_pose.x > 0.2, "the rover to drive forward")
    assert b.status().diagnostics["command"] == "ok"
    assert np.all(moving.wheel_rate > 1.0)


def test_stop_brakes_the_rover_at_once(backend, clock):
    b = backend()
    b.send(drive(clock()))
    until(b, lambda t: t.truth_pose.x > 0.1, "motion")
    b.stop()
    stopped = until(b, lambda t: np.all(np.abs(t.wheel_rate) < 0.05), "the wheels to stop")
    assert b.status().diagnostics["command"] == "ok"  # a zero command on the backend's clock, not a refusal
    assert after(b, 0.5, stopped).truth_pose.x == pytest.approx(stopped.truth_pose.x, abs=0.002)


def test_a_stale_command_is_refused_and_the_wheels_stop(backend, clock):
    b = backend()
    b.send(drive(clock() - 2.0))
    refused = state_is(b, "stale", "the stale command to be refused")
    later = after(b, 1.0, refused)
    assert abs(later.truth_pose.x) < 0.005
    assert b.status().diagnostics["refused_commands"] == 1


def test_commands_that_stop_coming_time_out_and_the_rover_stops(backend, clock):
    b = backend(command_timeout=0.1)
    command = drive(clock())
    b.send(command)
    until(b, lambda t: t.truth_pose.x > 0.05, "motion")
    # The sender falls silent: the held command ages past the timeout.
    clock.advance(0.15)
    at_refusal = state_is(b, "stale", "the watchdog")
    stopped = until(b, lambda t: np.all(np.abs(t.wheel_rate) < 0.05), "the wheels to stop")
    later = after(b, 1.0, stopped)
    assert later.truth_pose.x == pytest.approx(stopped.truth_pose.x, abs=0.002)
    # It stopped where the watchdog fired, give or take the braking distance.
    assert later.truth_pose.x - at_refusal.truth_pose.x < 0.02
    # Sending the same old command again does not revive it...
    b.send(command)
    again = after(b, 0.5)
    assert b.status().diagnostics["command"] == "stale" and again.truth_pose.x == pytest.approx(later.truth_pose.x, abs=0.002)
    # ...a fresh one drives again.
    b.send(drive(clock()))
    until(b, lambda t: t.truth_pose.x > later.truth_pose.x + 0.05, "motion on a fresh command")


def test_a_silent_sender_times_out_even_with_stamps_ahead_of_the_backend_clock(backend, clock):
    b = backend(command_timeout=0.1)
    b.send(drive(clock() + 0.08))  # within the tolerance: accepted
    until(b, lambda t: t.truth_pose.x > 0.05, "motion")
    assert b.status().diagnostics["command"] == "ok"
    # 0.15 s after it arrived; by its stamp it would be only 0.07 s old.
    clock.advance(0.15)
    state_is(b, "stale", "the arrival-age watchdog")
    stopped = until(b, lambda t: np.all(np.abs(t.wheel_rate) < 0.05), "the wheels to stop")
    assert after(b, 0.5, stopped).truth_pose.x == pytest.approx(stopped.truth_pose.x, abs=0.002)


def test_a_command_stamped_on_another_clock_is_refused(backend, clock):
    b = backend(command_timeout=0.1)
    b.send(drive(clock() + 3600.0))  # e.g. a wall-clock (time.time) stamp against a monotonic backend
    refused = state_is(b, "future_stamp", "the refusal")
    assert abs(after(b, 0.5, refused).truth_pose.x) < 0.005
    assert b.status().diagnostics["refused_commands"] == 1


def test_non_finite_command_means_stop(backend, clock):
    b = backend()
    b.send(drive(clock(), speed=math.nan))
    refused = state_is(b, "non_finite", "the non-finite command to be refused")
    assert abs(after(b, 0.5, refused).truth_pose.x) < 0.005


def test_disarm_refuses_motion_until_armed(backend, clock):
    b = backend()
    b.disarm()
    assert not b.status().armed
    b.send(drive(clock()))
    refused = state_is(b, "disarmed", "the refusal")
    assert abs(after(b, 0.5, refused).truth_pose.x) < 0.005
    b.arm()
    until(b, lambda t: t.truth_pose.x > 0.05, "motion after arming")


def test_reset_puts_the_rover_at_the_pose_stopped(backend, clock):
    b = backend()
    b.send(drive(clock()))
    before = until(b, lambda t: t.truth_pose.x > 0.05, "motion")
    b.reset((1.0, 2.0, 0.5))
    until(b, lambda t: b.status().diagnostics["resets"] == 1, "the reset")
    after_reset = b.latest()
    pose = after_reset.truth_pose
    assert (pose.x, pose.y, pose.yaw) == pytest.approx((1.0, 2.0, 0.5), abs=0.01)
    # Time and encoder counts run on: no jump backwards for the consumer.
    assert after_reset.stamp > before.stamp
    assert np.all(after_reset.wheel_angle >= before.wheel_angle - 1e-9)
    assert b.status().diagnostics["command"] == "none"  # the old command was dropped
    later = after(b, 0.5, after_reset)
    assert later.truth_pose.x == pytest.approx(1.0, abs=0.01)
    with pytest.raises(ValueError, match="pose"):
        b.reset((0.0, math.nan, 0.0))


def test_realtime_pacing_never_runs_ahead_of_the_wall_clock():
    b = SimBackend(realtime=True)
    try:
        started = time.monotonic()
        b.start()
        telemetry = b.wait_for_telemetry(lambda t: t.stamp > 0.3, DEADLINE)
        assert telemetry.stamp <= time.monotonic() - started + 0.05
        assert b.status().diagnostics["realtime"] is True
    finally:
        b.close()


def test_wait_for_telemetry_times_out_and_ends_with_the_backend(backend):
    b = backend()
    with pytest.raises(TimeoutError, match="condition"):
        b.wait_for_telemetry(lambda t: False, 0.05)
    with pytest.raises(ValueError, match="timeout"):
        b.wait_for_telemetry(lambda t: True, math.nan)
    outcome = {}

    def waiter() -> None:
        try:
            b.wait_for_telemetry(lambda t: False, DEADLINE)
        except RuntimeError as error:
            outcome["error"] = error

    thread = threading.Thread(target=waiter)
    thread.start()
    b.close()
    thread.join(DEADLINE)
    assert not thread.is_alive() and "closed" in str(outcome["error"])


class _FaultingBackend(SimBackend):
    """Injects a physics fault after a few steps of the first world it builds."""

    def _make_world(self) -> SimWorld:
        world = super()._make_world()
        if getattr(self, "_injected", False):
            return world
        self._injected = True
        real_step = world.step
        count = {"n": 0}

        def step(steps: int = 1) -> None:
            count["n"] += 1
            if count["n"] == 50:
                raise SimulationDiverged("injected")
            real_step(steps)

        world.step = step
        return world


def test_a_physics_fault_makes_it_unhealthy_until_reset(clock):
    b = _FaultingBackend(realtime=False, clock=clock)
    try:
        b.start()
        poll(lambda: not b.status().healthy, "the fault")
        status = b.status()
        assert status.link == LinkState.LOST and "injected" in status.message
        b.send(drive(clock()))
        b.reset()
        recovered = until(b, lambda t: b.status().healthy, "recovery after reset")
        assert b.status().diagnostics["command"] == "none"  # the reset dropped the command sent while faulted
        assert abs(after(b, 0.2, recovered).truth_pose.x) < 0.005
    finally:
        b.close()


class _PoisonedBackend(SimBackend):
    """Its first world's per-wheel state turns NaN (as a soil that broke the slip model made it)
    when the test sets `poison`; the poisoning runs in the sim thread, between two steps."""

    poison = False

    def _make_world(self) -> SimWorld:
        world = super()._make_world()
        if getattr(self, "_injected", False):
            return world
        self._injected = True
        real_step = world.step

        def step(steps: int = 1) -> None:
            real_step(steps)
            if self.poison:
                world._encoder_angle[:] = math.nan
                world._slip = np.full(4, math.nan)
                world._normal_force[:] = [math.nan] * 4
                world._drive_force = math.nan

        world.step = step
        return world


def test_a_reset_brings_a_backend_that_went_non_finite_back_to_finite_readings(clock):
    b = _PoisonedBackend(SimConfig(soil="tephra"), realtime=False, clock=clock)
    try:
        b.start()
        b.poison = True
        until(b, lambda t: not np.all(np.isfinite(t.wheel_angle)), "non-finite wheel angles")
        b.poison = False
        b.reset()
        until(b, lambda t: b.status().diagnostics["resets"] == 1, "the reset")
        back = b.latest()
        assert np.all(np.isfinite(back.wheel_angle)) and b.status().healthy
        b.send(drive(clock()))
        moved = until(b, lambda t: t.truth_pose.x > 0.05, "motion after the reset")
        assert np.all(np.isfinite(moved.wheel_angle)) and np.all(moved.wheel_angle > back.wheel_angle)
    finally:
        b.close()


def test_a_reset_pose_beyond_the_terrain_is_refused_in_the_callers_thread(backend):
    b = backend()
    assert b.check_reset_pose((49.5, -50.0, 3.0)) == (49.5, -50.0, 3.0)
    with pytest.raises(ValueError, match="x must be within ±50 m, the terrain's extent, got 1000 m"):
        b.reset((1000.0, 0.0, 0.0))
    assert b.status().diagnostics["resets"] == 0  # nothing was queued


def test_close_joins_the_thread_and_is_idempotent():
    b = make_backend("incline", slope_deg=10.0, soil="B", realtime=False)
    b.start()
    assert b.latest() is not None
    threads = [t for t in threading.enumerate() if t.name == "sim-backend"]
    b.close()
    b.close()
    assert all(not t.is_alive() for t in threads)
    status = b.status()
    assert not status.healthy and status.link == LinkState.DISCONNECTED
    with pytest.raises(RuntimeError, match="closed"):
        b.start()


def test_bad_construction_is_refused_in_the_callers_thread():
    with pytest.raises(ValueError, match="command_timeout"):
        SimBackend(command_timeout=0.0)
    with pytest.raises(ValueError, match="clock"):
        SimBackend(clock=12.0)
    with pytest.raises(ValueError, match="soil"):
        make_backend(soil="mud")
    with pytest.raises(ValueError, match="WheelCommand"):
        SimBackend().send({"wheel_speed": [1, 1, 1, 1]})
    assert SimConfig().describe()["soil"] == "hard"
