"""The shadow-sim pair passes the e-stop latch to the real rover's link first."""

import pytest

from app.backends import ShadowedBackend
from sim.backend import SimBackend


class LatchingSim(SimBackend):
    """A real simulation backend that also keeps an e-stop latch, as the rover link does, and
    writes each latch call into a journal shared with the other backend of the pair, so the
    test sees the order in which the pair reached them."""

    def __init__(
        self, name: str, journal: list[tuple[str, str]], fail_estop: bool = False, **kwargs
    ):
        super().__init__(**kwargs)
        self.name, self.journal, self.fail_estop = name, journal, fail_estop
        self.latched = False

    def estop(self) -> None:
        self.journal.append((self.name, "estop"))
        if self.fail_estop:
            raise ConnectionError(f"{self.name} unreachable")
        self.latched = True
        self.stop()

    def release_estop(self) -> None:
        self.journal.append((self.name, "release"))
        self.latched = False


def make_pair(fail_primary: bool = False):
    journal: list[tuple[str, str]] = []
    primary = LatchingSim("primary", journal, fail_estop=fail_primary, realtime=False)
    shadow = LatchingSim("shadow", journal, realtime=False)
    return ShadowedBackend(primary, shadow), primary, shadow, journal


def test_estop_and_release_reach_both_backends():
    pair, primary, shadow, journal = make_pair()
    try:
        pair.estop()
        assert primary.latched and shadow.latched
        # The real rover (the primary) is latched before the shadow simulator is touched.
        assert journal == [("primary", "estop"), ("shadow", "estop")]
        pair.release_estop()
        assert not primary.latched and not shadow.latched
        assert sorted(journal[2:]) == [("primary", "release"), ("shadow", "release")]
    finally:
        pair.close()


def test_estop_still_latches_the_shadow_when_the_rover_link_fails():
    pair, _, shadow, journal = make_pair(fail_primary=True)
    try:
        with pytest.raises(ConnectionError, match="primary unreachable"):
            pair.estop()
        assert journal == [("primary", "estop"), ("shadow", "estop")]
        assert shadow.latched
    finally:
        pair.close()
