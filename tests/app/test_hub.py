"""The state hub's fan-out order and wake-up, on an event loop of the test's own, with a stand-in
for the control loop (the hub only snapshots it and listens to it).

No timing: each test steps the loop by zero sleeps, which run every ready callback in order.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json

from app.hub import StateHub
from backend.state import Phase, RoverState

#: Zero sleeps that let a woken hub broadcast and its clients' waits return (a handful is
#: plenty; none of them lets the 30 Hz period run out).
STEPS = 5


def _state(time: float) -> RoverState:
    return RoverState(
        time=time, mode="symmetric_ackermann", policy="paper", phase=Phase.IDLE, estop=False, lease_holder=None,
        command=(0.0, 0.0, 0.0), twist=(0.0, 0.0, 0.0), admissible=True, icr_commanded=None, icr=None,
        truth_pose=None, odometry_pose=(0.0, 0.0, 0.0), rover_odometry_pose=None, wheels=(),
        backend={"name": "fake"}, distance_travelled=0.0, odometry_error=None, trace_epoch=0,
    )


class FakeControl:
    """snapshot() gives the state of the latest tick(); tick(picked_up=True) tells the listeners,
    as the loop does after a tick that picked up a new drive request."""

    def __init__(self) -> None:
        self.state = _state(0.0)
        self.listeners = []

    def add_listener(self, callback) -> None:
        self.listeners.append(callback)

    def remove_listener(self, callback) -> None:
        self.listeners.remove(callback)

    def snapshot(self) -> RoverState:
        return self.state

    def tick(self, time: float) -> None:
        self.state = _state(time)
        for callback in self.listeners:
            callback()


async def _steps() -> None:
    for _ in range(STEPS):
        await asyncio.sleep(0)


def test_the_lease_holder_gets_each_state_before_the_viewers():
    async def scenario() -> list[str]:
        hub = StateHub(FakeControl(), rate_hz=30.0)
        clients = [hub.connect(can_drive=True) for _ in range(4)]
        clients[2].controlling = True  # connected third, served first
        order: list[str] = []

        async def receive(client) -> None:
            await client.frames()
            order.append(client.id)

        waiting = [asyncio.create_task(receive(c)) for c in clients]
        await asyncio.sleep(0)  # every client is waiting before the broadcast
        hub.start()
        await asyncio.gather(*waiting)
        await hub.stop()
        return order

    order = asyncio.run(scenario())
    assert order[0] == "ws:3" and sorted(order) == ["ws:1", "ws:2", "ws:3", "ws:4"]


def test_a_tick_that_picked_up_a_drive_request_is_sent_at_once():
    async def scenario() -> tuple[bool, list[float]]:
        control = FakeControl()
        hub = StateHub(control, rate_hz=30.0)
        client = hub.connect(can_drive=True)
        client.controlling = True  # the driver: its echo comes at once
        hub.start()
        await _steps()
        first = await client.frames()  # the broadcast at start
        waiting = asyncio.create_task(client.frames())
        control.tick(1.0)  # right after that broadcast: far less than a period has passed
        await _steps()
        sent_at_once = waiting.done()
        second = await waiting
        await hub.stop()
        return sent_at_once, [json.loads(frame)["time"] for frame in first + second]

    sent_at_once, times = asyncio.run(scenario())
    assert sent_at_once and times == [0.0, 1.0]


def test_a_viewer_gets_the_driver_s_echoes_at_the_period_but_news_at_once():
    """A drive wake goes to the lease holder alone (viewers keep their state_rate_hz frames); a
    state with news for all (a new e-stop) goes to every client at once."""
    async def scenario() -> tuple[bool, bool, bool]:
        control = FakeControl()
        hub = StateHub(control, rate_hz=1.0)  # a period far longer than the test
        driver, viewer = hub.connect(can_drive=True), hub.connect(can_drive=True)
        driver.controlling = True
        hub.start()
        await _steps()
        await driver.frames(), await viewer.frames()  # the broadcast at start
        to_driver, to_viewer = asyncio.create_task(driver.frames()), asyncio.create_task(viewer.frames())
        control.tick(1.0)  # a drive request picked up
        await _steps()
        echo_to_driver, echo_to_viewer = to_driver.done(), to_viewer.done()
        control.state = dataclasses.replace(_state(2.0), estop=True, estop_generation=1, phase=Phase.ESTOP)
        for callback in control.listeners:
            callback()
        await _steps()
        estop_to_viewer = to_viewer.done() and json.loads((await to_viewer)[-1])["estop"]
        await hub.stop()
        return echo_to_driver, echo_to_viewer, estop_to_viewer

    echo_to_driver, echo_to_viewer, estop_to_viewer = asyncio.run(scenario())
    assert echo_to_driver and not echo_to_viewer and estop_to_viewer
