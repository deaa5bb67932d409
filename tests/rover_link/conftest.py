"""Fixtures and helpers for the rover-link tests (emulators and backends on 127.0.0.1 ephemeral
ports). Helpers reach the tests through the `kit` fixture."""

from __future__ import annotations

import threading
import time
import types
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numpy as np
import pytest

from backend.interface import LinkState, WheelCommand
from devtools.rover_emulator import EmulatorConfig, Received, RosbridgeEmulator
from rover_link import RoverLinkBackend, RoverLinkConfig

T = TypeVar("T")
#: Poll period while waiting for a condition [s].
POLL_S = 0.005
#: Bound on waiting for a condition [s]: liveness only, a healthy run meets it far sooner (the
#: longest waits are drives of a few seconds in real time, on two busy cores).
DEADLINE_S = 30.0
#: The real rover's own command timeout [s]: a test that checks what happens at it starts its
#: emulator with command_timeout_s=ROVER_TIMEOUT_S.
ROVER_TIMEOUT_S = 0.5
#: The emulated rover's command timeout unless a test names one [s]. A test that does not check
#: the rover's timeout must not be tripped by a stall of its own process or a busy machine: a
#: driving thread that misses a few ticks would stop the rover, and a command the emulator's
#: thread picks up late would count as stale motion.
PATIENT_ROVER_TIMEOUT_S = 3.0
#: The link's real-time limits unless a test names its own (merged field by field). Same
#: reason: none of these is met only by a quiet machine. Each stays ordered as the defaults are
#: (round trip and telemetry age go STALE before a missing pong or telemetry goes LOST).
PATIENT_SAFETY = {
    "stale_age_s": 2.0,
    "lost_age_s": 4.0,
    "command_max_age_s": 2.0,
    "max_rtt_s": 1.0,
    "motion_confirm_timeout_s": 3.0,
}


def wait_until(condition: Callable[[], T], timeout: float = DEADLINE_S, what: str = "condition") -> T:
    """Poll condition until it returns something truthy; fail with `what` at the deadline."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(POLL_S)


def wait_link(backend: RoverLinkBackend, state: LinkState, timeout: float = DEADLINE_S) -> None:
    wait_until(lambda: backend.status().link is state, timeout, f"link {state.value} (now {backend.status()})")


def wait_history(backend: RoverLinkBackend, state: LinkState, after: float, timeout: float = DEADLINE_S) -> Any:
    """The first link event into `state` after monotonic time `after`."""

    def find() -> Any:
        return next((e for e in backend.history() if e.link is state and e.t > after), None)

    return wait_until(find, timeout, f"a {state.value} event in {backend.history()}")


def twist_of(msg: Any) -> np.ndarray:
    """[vx, vy, wz] of a Twist or TwistStamped message dict."""
    twist = msg["twist"] if "twist" in msg else msg
    return np.array([twist["linear"]["x"], twist["linear"]["y"], twist["angular"]["z"]])


def moving_commands(emulator: RosbridgeEmulator) -> list[Received]:
    return [r for r in emulator.commands() if np.any(twist_of(r.msg))]


def stale_motion(emulator: RosbridgeEmulator, limit: float | None = None) -> list[Received]:
    """Motion commands that were older than limit [s] when the rover got them; by default the
    emulated rover's own command timeout, whatever the test started it with."""
    limit = emulator.config.command_timeout_s if limit is None else limit
    return [r for r in moving_commands(emulator) if r.age > limit]


def telemetry_count(emulator: RosbridgeEmulator) -> int:
    return len(emulator.sent("/Archimede/joint_states"))


def wait_telemetry(emulator: RosbridgeEmulator, n: int) -> None:
    """Let n more joint_states go out (a condition-based stand-in for 'some time passes')."""
    target = telemetry_count(emulator) + n
    wait_until(lambda: telemetry_count(emulator) >= target, DEADLINE_S, f"{n} more joint_states")


class Driver:
    """Stands in for the app's control loop: sends a fresh WheelCommand at `hz`."""

    def __init__(
        self,
        backend: RoverLinkBackend,
        twist=(0.2, 0.0, 0.0),
        mode: str | None = "general_ackermann",
        hz: float = 50.0,
        steer=(0.0, 0.0, 0.0, 0.0),
        speed=(0.0, 0.0, 0.0, 0.0),
    ) -> None:
        self.backend = backend
        # (steer, speed, twist, mode), replaced whole so no command mixes two settings.
        self._goal = (
            np.asarray(steer, dtype=float),
            np.asarray(speed, dtype=float),
            np.asarray(twist, dtype=float),
            mode,
        )
        self.period = 1.0 / hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def twist(self) -> np.ndarray:
        return self._goal[2]

    @property
    def mode(self) -> str | None:
        return self._goal[3]

    def set(self, twist, mode: str | None = None, steer=None, speed=None) -> None:
        """The next commands' twist (and mode, steering goals, wheel speeds where given)."""
        old_steer, old_speed, _, old_mode = self._goal
        self._goal = (
            old_steer if steer is None else np.asarray(steer, dtype=float),
            old_speed if speed is None else np.asarray(speed, dtype=float),
            np.asarray(twist, dtype=float),
            old_mode if mode is None else mode,
        )

    def _run(self) -> None:
        while not self._stop.is_set():
            steer, speed, twist, mode = self._goal
            self.backend.send(WheelCommand(steer, speed, twist, mode, time.monotonic()))
            self._stop.wait(self.period)  # the control loop's own rate

    def __enter__(self) -> Driver:
        self._thread.start()
        return self

    def __exit__(self, *_: Any) -> None:
        self._stop.set()
        self._thread.join(2.0)


def wait_status(emulator: RosbridgeEmulator, text: str, timeout: float = DEADLINE_S) -> Any:
    """The first status the emulator sent whose text contains `text`."""

    def find() -> Any:
        return next((s for s in emulator.statuses() if text in s.msg), None)

    return wait_until(find, timeout, f"a status containing {text!r} in {emulator.statuses()}")


def fresh_telemetry(backend: RoverLinkBackend, after: float, timeout: float = DEADLINE_S) -> Any:
    """The first telemetry received after monotonic time `after`."""

    def find() -> Any:
        telemetry = backend.latest()
        return telemetry if telemetry is not None and telemetry.received > after else None

    return wait_until(find, timeout, "fresh telemetry")


def connect_and_arm(backend: RoverLinkBackend) -> None:
    wait_link(backend, LinkState.CONNECTED)
    backend.arm()


def wait_rover_moving(emulator: RosbridgeEmulator, timeout: float = DEADLINE_S) -> None:
    wait_until(lambda: emulator.rover().moving, timeout, "the rover to move")


def wait_rover_stopped(emulator: RosbridgeEmulator, timeout: float = DEADLINE_S) -> None:
    wait_until(lambda: not emulator.rover().moving, timeout, "the rover to stop")



class Track:
    """Emulator snapshots collected while waiting (the rover's true path)."""

    def __init__(self, emulator: RosbridgeEmulator) -> None:
        self.emulator = emulator
        self.snaps: list = []

    def sample(self):
        snap = self.emulator.rover()
        if not self.snaps or snap.stepped_at != self.snaps[-1].stepped_at:
            self.snaps.append(snap)
        return snap

    def until(self, kit, condition, what: str):
        return kit.wait_until(lambda: condition(self.sample()), what=what)


@pytest.fixture
def make_emulator() -> Iterator[Callable[..., RosbridgeEmulator]]:
    started: list[RosbridgeEmulator] = []

    def make(**fields: Any) -> RosbridgeEmulator:
        fields.setdefault("command_timeout_s", PATIENT_ROVER_TIMEOUT_S)
        emulator = RosbridgeEmulator(EmulatorConfig(**fields)).start()
        started.append(emulator)
        return emulator

    yield make
    for emulator in started:
        emulator.stop()


@pytest.fixture
def emulator(make_emulator: Callable[..., RosbridgeEmulator]) -> RosbridgeEmulator:
    return make_emulator()


@pytest.fixture
def make_backend() -> Iterator[Callable[..., RoverLinkBackend]]:
    made: list[RoverLinkBackend] = []

    def make(emulator: RosbridgeEmulator, start: bool = True, **fields: Any) -> RoverLinkBackend:
        safety = {**PATIENT_SAFETY, **fields.pop("safety", {})}
        config = RoverLinkConfig.model_validate({"url": emulator.url, "safety": safety, **fields})
        backend = RoverLinkBackend(config)
        made.append(backend)
        if start:
            backend.start()
        return backend

    yield make
    for backend in made:
        backend.close()


@pytest.fixture
def kit() -> types.SimpleNamespace:
    """The helpers above, for the tests (pytest does not put this folder on sys.path)."""
    return types.SimpleNamespace(
        POLL_S=POLL_S,
        ROVER_TIMEOUT_S=ROVER_TIMEOUT_S,
        PATIENT_SAFETY=PATIENT_SAFETY,
        wait_until=wait_until,
        wait_link=wait_link,
        wait_history=wait_history,
        twist_of=twist_of,
        moving_commands=moving_commands,
        stale_motion=stale_motion,
        telemetry_count=telemetry_count,
        wait_telemetry=wait_telemetry,
        wait_status=wait_status,
        fresh_telemetry=fresh_telemetry,
        Driver=Driver,
        connect_and_arm=connect_and_arm,
        wait_rover_moving=wait_rover_moving,
        wait_rover_stopped=wait_rover_stopped,
        Track=Track,
    )
