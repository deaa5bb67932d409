"""backend.delay.DelayedBackend against a recording stand-in backend, on a clock the test moves."""

import math

import numpy as np
import pytest

from backend.delay import MAX_DELAY, DelayedBackend
from backend.interface import (
    Backend,
    BackendHealth,
    BackendStatus,
    LinkState,
    Telemetry,
    WheelCommand,
)


class Clock:
    def __init__(self) -> None:
        self.now = 50.0

    def __call__(self) -> float:
        return self.now


class Recorder(Backend):
    """Records what reaches it, in order; publishes the telemetry the test gives it."""

    name = "recorder"

    def __init__(self) -> None:
        self.events: list[tuple[str, object]] = []
        self.telemetry: Telemetry | None = None
        self.closed = False

    def start(self) -> None:
        pass

    def send(self, command) -> None:
        self.events.append(("send", command))

    def stop(self) -> None:
        self.events.append(("stop", None))

    def estop(self) -> None:
        self.events.append(("estop", None))

    def release_estop(self) -> None:
        self.events.append(("release", None))

    def latest(self):
        return self.telemetry

    def status(self) -> BackendStatus:
        return BackendStatus(self.name, LinkState.CONNECTED, True, True, False, diagnostics={"x": 1})

    def health(self) -> BackendHealth:
        return BackendHealth(self.name, LinkState.CONNECTED, True, True, False)

    def reset(self, pose=None) -> None:
        self.events.append(("reset", pose))

    def close(self) -> None:
        self.closed = True


def command(speed: float, stamp: float) -> WheelCommand:
    return WheelCommand(np.zeros(4), np.full(4, speed), np.array([speed * 0.085, 0.0, 0.0]), "parallel", stamp)


def sample(stamp: float, received: float) -> Telemetry:
    return Telemetry(stamp, received, np.zeros(4), np.full(4, stamp), np.zeros(4))


@pytest.fixture
def rig():
    clock, inner = Clock(), Recorder()
    link = DelayedBackend(inner, 1.0, clock=clock, threaded=False)
    link.start()
    yield clock, inner, link
    link.close()


def test_commands_arrive_a_delay_later_in_order_and_re_stamped(rig):
    clock, inner, link = rig
    link.send(command(1.0, clock.now))
    clock.now += 0.5
    link.send(command(2.0, clock.now))
    link.pump()
    assert inner.events == []
    clock.now += 0.5  # the first is due
    link.pump()
    assert [e[1].wheel_speed[0] for e in inner.events] == [1.0]
    assert inner.events[0][1].stamp == clock.now, "stamped on arrival"
    clock.now += 0.5
    link.pump()
    assert [e[1].wheel_speed[0] for e in inner.events] == [1.0, 2.0]


def test_telemetry_reaches_the_app_a_delay_after_it_was_published(rig):
    clock, inner, link = rig
    inner.telemetry = sample(1.0, clock.now)
    link.pump()
    assert link.latest() is None
    clock.now += 0.99
    link.pump()
    assert link.latest() is None
    clock.now += 0.01
    link.pump()
    assert link.latest().stamp == 1.0 and link.latest().received == pytest.approx(clock.now)
    clock.now += 0.3
    assert link.health().telemetry_age == pytest.approx(0.3)
    assert link.health().link_delay == 1.0 and link.status().link_delay == 1.0
    assert link.status().diagnostics["link_delay_s"] == 1.0 and link.status().diagnostics["x"] == 1


def test_the_estop_comes_after_what_was_in_flight_and_before_what_came_after(rig):
    clock, inner, link = rig
    link.send(command(3.0, clock.now))
    clock.now += 0.1
    link.estop()
    clock.now += 0.1
    link.send(command(0.0, clock.now))
    link.release_estop()
    clock.now += 0.95
    link.pump()
    assert [kind for kind, _ in inner.events] == ["send", "estop"]
    clock.now += 0.1
    link.pump()
    assert [kind for kind, _ in inner.events] == ["send", "estop", "send", "release"]


def test_reset_goes_at_once_and_drops_the_telemetry_in_flight(rig):
    clock, inner, link = rig
    inner.telemetry = sample(1.0, clock.now)
    link.pump()
    link.reset((1.0, 2.0, 0.5))
    assert inner.events == [("reset", (1.0, 2.0, 0.5))]
    clock.now += 2.0
    link.pump()
    assert link.latest() is None, "the sample from before the reset never arrives"


def test_reset_drops_the_drive_commands_in_flight_but_not_an_estop(rig):
    """The app puts the rover back stopped: a drive sent before the reset must not move it."""
    clock, inner, link = rig
    link.send(command(3.0, clock.now))
    link.estop()
    clock.now += 0.5
    link.reset(None)
    clock.now += 0.6
    link.pump()
    assert [kind for kind, _ in inner.events] == ["reset", "estop"]


class Refusing(Recorder):
    def send(self, command) -> None:
        raise RuntimeError("the servo bus is down")


def test_a_refused_command_does_not_lose_the_estop_behind_it():
    clock, inner = Clock(), Refusing()
    link = DelayedBackend(inner, 1.0, clock=clock, threaded=False)
    link.start()
    link.send(command(1.0, clock.now))
    link.estop()
    clock.now += 1.1
    link.pump()
    assert [kind for kind, _ in inner.events] == ["estop"]
    link.close()


def test_close_drops_the_traffic_in_flight_and_closes_the_inner_backend(rig):
    clock, inner, link = rig
    link.send(command(1.0, clock.now))
    link.close()
    clock.now += 2.0
    assert link.pump() is None
    assert inner.events == [] and inner.closed
    link.send(command(1.0, clock.now))  # after close: dropped, no error
    assert link.pump() is None


@pytest.mark.parametrize("delay", [0.0, -1.0, MAX_DELAY + 0.1, math.nan, math.inf, "1"])
def test_bad_delays_are_refused_by_name(delay):
    with pytest.raises(ValueError, match="delay"):
        DelayedBackend(Recorder(), delay)


def test_the_thread_delivers_on_the_wall_clock():
    inner = Recorder()
    link = DelayedBackend(inner, 0.05)
    link.start()
    try:
        import time

        link.send(command(1.0, time.monotonic()))
        end = time.monotonic() + 10.0
        while not inner.events and time.monotonic() < end:
            time.sleep(0.005)
        assert inner.events and inner.events[0][0] == "send"
    finally:
        link.close()
