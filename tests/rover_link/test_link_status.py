"""The link's status report, without a network: what it says, and that it is rebuilt only on change."""

from __future__ import annotations

import dataclasses

from backend.interface import BackendHealth, LinkState, SteeringCommand
from rover_link import RoverLinkBackend, RoverLinkConfig
from rover_link.rosbridge import ServerStatus
from rover_link.state import NOTE_KEYS, STATUS_LENGTH, LinkShared
from rover_link.status import StatusBuilder

URL = "ws://127.0.0.1:9"


def builder(**fields) -> tuple[LinkShared, StatusBuilder]:
    config = RoverLinkConfig.model_validate({"url": URL, **fields})
    return LinkShared(), StatusBuilder("rover", config, SteeringCommand.BODY_TWIST)


def status_line(n: int) -> ServerStatus:
    return ServerStatus(level="error" if n % 2 else "warning", msg=f"status {n}", id=f"publish:/t{n}", received=float(n))


def test_a_fresh_link_reports_every_field_with_the_notes_unset():
    shared, statuses = builder()
    status = statuses.build(shared)
    assert status.name == "rover" and status.link is LinkState.DISCONNECTED and status.requires_arming
    assert not status.healthy and not status.armed
    assert status.message == "not started" and status.telemetry_age is None
    assert status.steering is SteeringCommand.BODY_TWIST
    head = {"url": URL, "ros_version": 1, "estop_latched": False, "command_path": "twist", "server_statuses": []}
    assert status.diagnostics == {**head, **dict.fromkeys(NOTE_KEYS)}
    assert list(status.diagnostics) == [*head, *NOTE_KEYS]  # the order the report has always had


def test_unchanged_details_are_reused_and_a_change_makes_a_new_dict():
    shared, statuses = builder()
    first = statuses.build(shared).diagnostics
    assert statuses.build(shared).diagnostics is first
    shared.note(rtt_s=None)  # the same value: nothing changed
    assert statuses.build(shared).diagnostics is first
    shared.note(rtt_s=0.012)
    shared.count("telemetry", 3)
    second = statuses.build(shared).diagnostics
    assert second is not first and first["rtt_s"] is None and "telemetry" not in first
    assert second["rtt_s"] == 0.012 and second["telemetry"] == 3
    with shared.lock:
        shared.estop = True
    assert statuses.build(shared).diagnostics["estop_latched"] is True


def test_server_statuses_keep_the_newest_as_plain_dicts_and_count_each_level():
    shared, statuses = builder()
    for n in range(STATUS_LENGTH + 5):
        shared.add_server_status(status_line(n))
    details = statuses.build(shared).diagnostics
    assert details["server_statuses"] == [dataclasses.asdict(status_line(n)) for n in range(5, STATUS_LENGTH + 5)]
    assert details["server_error"] + details["server_warning"] == STATUS_LENGTH + 5
    held = details["server_statuses"]
    shared.add_server_status(status_line(99))
    assert held[-1]["msg"] == f"status {STATUS_LENGTH + 4}"  # a status handed out never changes
    assert statuses.build(shared).diagnostics["server_statuses"][-1]["msg"] == "status 99"


def test_a_refusal_makes_a_connected_link_unhealthy_and_joins_the_message():
    shared, statuses = builder()
    shared.set(LinkState.CONNECTED, "connected, disarmed")
    assert statuses.build(shared).healthy
    for note in ("command_refused", "mode_error", "servo_conflict"):
        shared.note(**{note: f"{note} text"})
        status = statuses.build(shared)
        assert not status.healthy, note
        shared.note(**{note: None})
    shared.note(mode_error="rover refused mode warp_drive", servo_conflict="another node publishes")
    status = statuses.build(shared)
    assert status.message == "connected, disarmed; rover refused mode warp_drive"  # the first refusal by weight
    shared.note(mode_error=None, servo_conflict=None)
    status = statuses.build(shared)
    assert status.healthy and status.message == "connected, disarmed"


def test_the_backends_status_is_the_builders_before_it_starts():
    backend = RoverLinkBackend(RoverLinkConfig(url=URL))
    status = backend.status()
    assert status.link is LinkState.DISCONNECTED and status.diagnostics["url"] == URL
    assert backend.status().diagnostics is status.diagnostics
    backend.close()
    assert backend.status().message == "closed"


def test_health_is_the_status_without_the_diagnostics_and_sees_a_refusal_at_once():
    shared, statuses = builder()
    shared.set(LinkState.CONNECTED, "connected, disarmed")
    health = statuses.health(shared)
    assert type(health) is BackendHealth and health.healthy and health.steering is SteeringCommand.BODY_TWIST
    shared.note(mode_error="rover refused mode warp_drive")
    health = statuses.health(shared)  # no build() in between: health rebuilds on the change itself
    assert not health.healthy and health.message == "connected, disarmed; rover refused mode warp_drive"
    status = statuses.build(shared)
    assert (status.name, status.link, status.healthy, status.message) == (health.name, health.link, health.healthy, health.message)
    assert status.diagnostics["mode_error"] == "rover refused mode warp_drive"
