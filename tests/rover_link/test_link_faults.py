"""Fault injection: freeze, drop, restart, latency, slow consumer, malformed and wrong messages.

In each: nothing stale reaches the rover (no motion command older than the rover's own
timeout when it arrives; the emulator stamps when each message left the client and when the
rover got it), the link state says what happened, and the rover stops.

The fixtures start the link and the emulated rover with patient limits (conftest.PATIENT_SAFETY,
PATIENT_ROVER_TIMEOUT_S), which a stalled test process or a busy machine does not reach: a
freeze, a drop, a restart or broken telemetry last until the test ends them, so any limit finds
them. A test that checks a limit names the limits it checks and injects a fault that exceeds
them whatever the scheduling (a delay longer than the limit can only be measured longer), or
asserts on what the limit means (the rover refused a late stamped command). Where the link gives a
connection up, the emulator's own socket shows that the client reset it (ECONNRESET), not
closed it in order: a reset is what makes the kernel drop the commands it still holds.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from backend.interface import LinkState
from devtools.rover_emulator import CORRUPTIONS
from rover_link.config import JointsConfig
from rover_link.messages import JointMap, MessageError

ESTOP = "/Archimede/estop"


def events_after(backend, t: float) -> list[LinkState]:
    """Link states entered after t, consecutive repeats (arming changes) collapsed."""
    states: list[LinkState] = []
    for event in backend.history():
        if event.t > t and (not states or states[-1] is not event.link):
            states.append(event.link)
    return states


def endings_after(emulator, t: float) -> list[str]:
    """How the client connections that ended after t ended, as the emulator's sockets saw it."""
    return [e.how for e in emulator.link.client_endings() if e.t > t]


def wait_ending(kit, emulator, t: float) -> str:
    """How the first client connection to end after t ended."""
    return kit.wait_until(lambda: endings_after(emulator, t), what="the client connection ending")[0]


def test_freeze_while_driving_resets_the_link_and_the_held_commands_never_arrive(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        frozen_at = time.monotonic()
        emulator.freeze()
        lost = kit.wait_history(backend, LinkState.LOST, after=frozen_at)
        # The partition holds the commands in flight; only a reset from the client drops them.
        assert wait_ending(kit, emulator, frozen_at) == "reset"
        kit.wait_rover_stopped(emulator)  # its own timeout: nothing reaches it during the freeze
        emulator.unfreeze()
        kit.wait_link(backend, LinkState.CONNECTED)
        kit.wait_telemetry(emulator, 10)  # the held bytes had their chance to arrive
    assert events_after(backend, frozen_at)[:2] == [LinkState.STALE, LinkState.LOST]
    assert "not confirmed delivered" in lost.message or "no pong" in lost.message
    assert not backend.status().armed
    assert kit.stale_motion(emulator) == []
    assert not [r for r in kit.moving_commands(emulator) if r.delivered > frozen_at]


def test_freeze_while_standing_goes_stale_then_lost_on_telemetry_age(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend, twist=(0.0, 0.0, 0.0)):
        kit.wait_telemetry(emulator, 5)
        frozen_at = time.monotonic()
        emulator.freeze()
        lost = kit.wait_history(backend, LinkState.LOST, after=frozen_at)
        assert wait_ending(kit, emulator, frozen_at) == "reset"
        emulator.unfreeze()
        kit.wait_link(backend, LinkState.CONNECTED)
    assert events_after(backend, frozen_at)[:2] == [LinkState.STALE, LinkState.LOST]
    assert "telemetry" in lost.message or "no pong" in lost.message
    assert not backend.status().armed


def test_drop_reconnects_disarmed_and_sends_no_command_from_the_outage(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend):  # the control loop keeps commanding throughout the outage
        kit.wait_rover_moving(emulator)
        dropped_at = time.monotonic()
        emulator.drop()
        lost = kit.wait_history(backend, LinkState.LOST, after=dropped_at)
        kit.wait_link(backend, LinkState.CONNECTED)
        kit.wait_telemetry(emulator, 10)
        assert not backend.status().armed
        assert not [r for r in kit.moving_commands(emulator) if r.delivered > dropped_at]
        kit.wait_rover_stopped(emulator)
        armed_at = time.monotonic()
        backend.arm()
        kit.wait_rover_moving(emulator)
    assert "connection" in lost.message
    after = [r for r in kit.moving_commands(emulator) if r.delivered > dropped_at]
    assert after and min(r.ingress for r in after) > armed_at
    assert kit.stale_motion(emulator) == []


def test_restart_with_a_rover_reboot_reasserts_the_latched_estop(make_emulator, make_backend, kit):
    emulator = make_emulator(estop_topic=ESTOP)
    backend = make_backend(emulator, estop={"topic": ESTOP})
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        backend.estop()
        kit.wait_until(lambda: emulator.rover().estopped, what="e-stop on the rover")
        restarted_at = time.monotonic()
        emulator.restart(down_for=0.3, reboot_rover=True)  # the reboot forgets the rover's latch
        kit.wait_history(backend, LinkState.LOST, after=restarted_at)
        kit.wait_until(lambda: emulator.rover().estopped, what="the link to re-assert the e-stop")
        kit.wait_link(backend, LinkState.CONNECTED)
    reasserted = [r for r in emulator.received("publish", ESTOP) if r.delivered > restarted_at]
    zeros = [r for r in emulator.commands() if r.delivered > restarted_at]
    assert reasserted and all(r.msg["data"] is True for r in reasserted)
    assert zeros and not any(np.any(kit.twist_of(r.msg)) for r in zeros)
    assert backend.estopped and not backend.status().armed


def test_added_latency_sends_zeros_and_recovers_when_it_goes(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        slowed_at = time.monotonic()
        emulator.set_delay(0.6)  # round trip 1.2 s > max_rtt_s 1.0 s; a late pong only adds to it
        stale = kit.wait_history(backend, LinkState.STALE, after=slowed_at)
        kit.wait_rover_stopped(emulator)
        assert backend.status().link is LinkState.STALE
        emulator.set_delay(0.0)
        kit.wait_link(backend, LinkState.CONNECTED)
        kit.wait_rover_moving(emulator)  # still armed: STALE is not LOST
    assert "round trip" in stale.message
    assert LinkState.LOST not in events_after(backend, slowed_at)
    assert kit.stale_motion(emulator) == []


def test_long_latency_with_stamped_commands_lets_the_rover_drop_late_ones(make_emulator, make_backend, kit):
    # The rover's real timeout: the stamped commands it refuses are judged against it.
    emulator = make_emulator(cmd_vel_type="geometry_msgs/TwistStamped", command_timeout_s=kit.ROVER_TIMEOUT_S)
    backend = make_backend(emulator, command={"stamped": True})
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        slowed_at = time.monotonic()
        # Longer than the rover's timeout: in-flight commands arrive stale. The round trip (4 s)
        # exceeds motion_confirm_timeout_s (3 s), so the link resets it, however late it runs.
        emulator.set_delay(2.0)
        kit.wait_history(backend, LinkState.LOST, after=slowed_at)
        assert wait_ending(kit, emulator, slowed_at) == "reset"
        kit.wait_until(lambda: kit.stale_motion(emulator), what="late commands reaching the rover")
        kit.wait_rover_stopped(emulator)
        emulator.set_delay(0.0)
        kit.wait_link(backend, LinkState.CONNECTED)
    used = {u.delivered for u in emulator.command_uses() if u.accepted}
    refused = [u for u in emulator.command_uses() if not u.accepted]
    assert not [r for r in kit.stale_motion(emulator) if r.delivered in used]
    assert refused and all("stamp" in u.reason for u in refused)


#: The slow-consumer test checks that the link's own limits keep every motion command younger
#: than the rover's timeout on arrival. It runs the real limits' scenario SLOW times slower
#: (every period and limit of the link and the rover times SLOW, the consumer's rate divided by
#: it; the messages keep their size), so a stall of a few tenths of a second is a small part of
#: each margin instead of nearly all of it.
SLOW = 4.0
SLOW_SAFETY = {
    "max_rtt_s": 0.2 * SLOW,
    "motion_confirm_timeout_s": 0.4 * SLOW,
    "ping_interval_s": 0.1 * SLOW,
}


def test_slow_consumer_goes_stale_without_late_motion_and_recovers(make_emulator, make_backend, kit):
    emulator = make_emulator(command_timeout_s=kit.ROVER_TIMEOUT_S * SLOW)
    backend = make_backend(emulator, safety=SLOW_SAFETY, command={"rate_hz": 20.0 / SLOW})
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        slowed_at = time.monotonic()
        emulator.set_slow_consumer(1000.0 / SLOW)  # the rover reads a third of what the link would send
        stale = kit.wait_history(backend, LinkState.STALE, after=slowed_at)
        kit.wait_rover_stopped(emulator)
        emulator.set_slow_consumer(None)
        kit.wait_link(backend, LinkState.CONNECTED)
        # If a command also missed its delivery deadline the link escalated to LOST (and so
        # came back disarmed); otherwise STALE kept the arming. Either is safe; check which.
        escalated = LinkState.LOST in events_after(backend, slowed_at)
        assert backend.status().armed is not escalated
        if escalated:
            backend.arm()
        kit.wait_rover_moving(emulator)
    assert "round trip" in stale.message
    # Commands were skipped rather than queued behind the ones the rover had not read yet.
    assert backend.status().diagnostics["ticks_skipped_unconfirmed"] > 0
    assert kit.stale_motion(emulator) == []


def test_stalled_consumer_with_stamped_commands_lets_the_rover_drop_late_ones(make_emulator, make_backend, kit):
    emulator = make_emulator(cmd_vel_type="geometry_msgs/TwistStamped", command_timeout_s=kit.ROVER_TIMEOUT_S)
    backend = make_backend(emulator, command={"stamped": True})
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        stalled_at = time.monotonic()
        emulator.set_slow_consumer(100.0)  # one command every ~1.5 s: each arrives stale (> 0.5 s)
        kit.wait_history(backend, LinkState.LOST, after=stalled_at)
        kit.wait_until(lambda: kit.stale_motion(emulator), what="a late command reaching the rover")
        kit.wait_rover_stopped(emulator)
        emulator.set_slow_consumer(None)
        kit.wait_link(backend, LinkState.CONNECTED)
    used = {u.delivered for u in emulator.command_uses() if u.accepted}
    assert not [r for r in kit.stale_motion(emulator) if r.delivered in used]


def test_malformed_telemetry_goes_stale_then_lost_and_the_rover_stops(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        broken_at = time.monotonic()
        emulator.corrupt_telemetry("missing_joint")
        lost = kit.wait_history(backend, LinkState.LOST, after=broken_at)
        kit.wait_rover_stopped(emulator)
        emulator.corrupt_telemetry(None)
        kit.wait_link(backend, LinkState.CONNECTED)
    assert events_after(backend, broken_at)[:2] == [LinkState.STALE, LinkState.LOST]
    assert "telemetry" in lost.message
    details = backend.status().diagnostics
    assert details["malformed"] > 0 and "missing from joint_states" in details["last_malformed"]
    assert not backend.status().armed
    assert kit.stale_motion(emulator) == []


@pytest.mark.parametrize("kind", CORRUPTIONS)
def test_every_corruption_is_refused_whole(emulator, kind):
    joints = JointMap(JointsConfig().wheels)
    joints.parse(emulator.joint_states_message())  # the healthy message parses
    emulator.corrupt_telemetry(kind)
    with pytest.raises(MessageError):
        joints.parse(emulator.joint_states_message())


def test_garbage_frames_and_wrong_messages_are_counted_not_fatal(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.wait_link(backend, LinkState.CONNECTED)
    frames = [
        "not json {",
        '{"no_op": 1}',
        '{"op": "frobnicate"}',
        '{"op": "publish", "topic": "/not/subscribed", "msg": {}}',
        '{"op": "service_response", "id": "call_service:none:1", "values": {}, "result": true}',
    ]
    for frame in frames:
        emulator.inject(frame)
    kit.wait_until(lambda: backend.status().diagnostics.get("bad_frames", 0) >= 4, what="bad frames counted")

    def wrong_messages_counted() -> bool:
        # Throttled subscriptions keep only the newest message (queue_length 1), so the rover's
        # next good one may replace ours before it is sent: offer them until both got through.
        emulator.publish_as_rover("/Archimede/odom", {"pose": "garbage"})
        emulator.publish_as_rover("/Archimede/joint_states", {"header": {"stamp": {"secs": "x"}}, "name": []})
        details = backend.status().diagnostics
        return bool(details.get("malformed /Archimede/odom") and details.get("malformed /Archimede/joint_states"))

    kit.wait_until(wrong_messages_counted, what="malformed messages on both topics counted")
    before = backend.latest().received
    kit.wait_until(lambda: backend.latest().received > before, what="telemetry still flowing")
    assert backend.status().link is LinkState.CONNECTED
    assert "disconnects" not in backend.status().diagnostics
