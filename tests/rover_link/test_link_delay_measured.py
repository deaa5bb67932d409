"""The real rover's link delay is the measured one: half the round trip of the link's pings."""

from __future__ import annotations

import pytest

from backend.interface import SteeringCommand
from rover_link import RoverLinkConfig
from rover_link.state import LinkShared
from rover_link.status import StatusBuilder


def test_the_link_delay_is_half_the_measured_round_trip():
    shared = LinkShared()
    statuses = StatusBuilder("rover", RoverLinkConfig.model_validate({"url": "ws://127.0.0.1:9"}), SteeringCommand.BODY_TWIST)
    assert statuses.health(shared).link_delay is None, "nothing measured yet"
    shared.note(rtt_s=0.24)
    assert statuses.health(shared).link_delay == pytest.approx(0.12)
    assert statuses.build(shared).link_delay == pytest.approx(0.12)
    shared.note(rtt_s=2.6)  # a lunar round trip
    assert statuses.health(shared).link_delay == pytest.approx(1.3)
