"""The control loop under concurrent requests, against a recording backend (an ideal rover that
journals every command it receives and every e-stop and release).

The e-stop invariant: once estop() has returned, no command with a non-zero wheel speed or twist
reaches the backend until a release that began after it. "Began after" is pinned by the e-stop
generation: the releasing thread reads ControlLoop.estop_generation and passes it to
release_estop(), so the release clears only the e-stops that generation counts. The hammer test
runs estop / release / drive / mode / take_control from five threads for many rounds and checks
the invariant on every command; the other tests pin single interleavings deterministically.

No sleeps and no timing thresholds: threads wait on conditions (loop ticks, events, barriers)
with a deadline that only a stuck loop reaches; busy-waits only place a call at a random point
of a tick. The old loop (release on the caller's thread, unlatched after it; send outside any
lock; stop() joining with a timeout) breaks the hammer's invariant tens of times per run.
"""

from __future__ import annotations

import random
import sys
import threading
import time

import numpy as np
import pytest

from backend.interface import Backend, BackendStatus, LinkState, Telemetry
from control import ArmRefused, ControlLoop, EStopLatched
from control.config import ControlConfig
from control.lease import LeaseError
from kinematics import RoverGeometry

GEOMETRY = RoverGeometry.archimede()
#: Longest any wait on the loop may take before the test calls the loop stuck [s].
DEADLINE = 20.0
#: Hammer rounds: each has a release, a drive, an e-stop and a second release racing it, a
#: mode change or not and a lease grab, at random offsets against the loop's ticks.
ROUNDS = 400
MODES = ("symmetric_ackermann", "general_ackermann", "parallel")
#: The interpreter's thread switch interval during the hammer [s]: far below the default 5 ms,
#: so threads are preempted inside a tick, a release or an e-stop, not only between them.
SWITCH_INTERVAL = 1e-5


class Journal:
    """One ordered record of what the backend received and what the threads saw, under one lock."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.entries: list[list] = []

    def add(self, *entry) -> list:
        with self.lock:
            self.entries.append(list(entry))
            return self.entries[-1]


class RecordingBackend(Backend):
    """An ideal rover: its next reading has the steering at the last command's goals and the
    wheels at its speeds. Journals ("cmd", moving, mode) for every command, ("backend_estop",)
    and ("backend_release",), and the thread each release and arm ran on."""

    name = "recording"

    def __init__(self, journal: Journal, clock=time.monotonic) -> None:
        self.journal = journal
        self.clock = clock
        self.last = None
        self.threads: dict[str, list[str]] = {"release_estop": [], "arm": [], "estop": []}
        # While `block` is set, latest() announces itself on `blocked` and waits for `go`.
        self.block = threading.Event()
        self.blocked = threading.Event()
        self.go = threading.Event()

    def start(self) -> None:
        pass

    def send(self, command) -> None:
        moving = bool(np.any(command.wheel_speed) or np.any(command.twist))
        self.journal.add("cmd", moving, command.mode)
        self.last = command

    def latest(self):
        if self.block.is_set():
            self.block.clear()
            self.blocked.set()
            assert self.go.wait(DEADLINE), "the test never let the blocked tick go on"
        now = self.clock()
        last = self.last
        steer = last.steer if last is not None else np.zeros(4)
        rate = last.wheel_speed if last is not None else np.zeros(4)
        return Telemetry(stamp=now, received=now, steer=steer, wheel_angle=np.zeros(4), wheel_rate=rate)

    def status(self) -> BackendStatus:
        return BackendStatus(self.name, LinkState.CONNECTED, healthy=True, armed=True, requires_arming=False)

    def reset(self, pose=None) -> None:
        pass

    def estop(self) -> None:
        self.threads["estop"].append(threading.current_thread().name)
        self.journal.add("backend_estop")
        super().estop()

    def release_estop(self) -> None:
        self.threads["release_estop"].append(threading.current_thread().name)
        self.journal.add("backend_release")

    def arm(self) -> None:
        self.threads["arm"].append(threading.current_thread().name)

    def close(self) -> None:
        pass


class Ticks:
    """A tick hook that counts the loop's ticks, so a thread can wait for the loop to move on."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.count = 0

    def __call__(self, state) -> None:
        with self.cond:
            self.count += 1
            self.cond.notify_all()

    def now(self) -> int:
        with self.cond:
            return self.count

    def wait_past(self, count: int) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: self.count > count, DEADLINE):
                raise AssertionError(f"the control loop did not tick within {DEADLINE} s")


def make_loop(backend: Backend, clock=time.monotonic) -> ControlLoop:
    # The fastest loop the settings allow, re-steers confirmed at once: more ticks per round.
    return ControlLoop(backend, GEOMETRY, ControlConfig(control_rate_hz=400.0, confirm_s=0.0), clock=clock)


def violations(entries: list[list]) -> list[str]:
    """Every command that breaks the e-stop invariant, and every command after stop() returned.

    need: the newest generation an e-stop that has returned counts (read after it returned);
    have: the newest generation a successful release had seen when it began. A moving command
    while need > have went out after an e-stop no later release had seen. The backend's own
    view is checked too: no moving command between its estop() and the next release_estop().
    """
    need = have = 0
    backend_latched = stopped = False
    found = []
    for index, entry in enumerate(entries):
        kind = entry[0]
        if kind == "estop_returned":
            need = max(need, entry[1])
        elif kind == "release_began" and entry[2] == "ok":
            have = max(have, entry[1])
        elif kind == "backend_estop":
            backend_latched = True
        elif kind == "backend_release":
            backend_latched = False
        elif kind == "stop_returned":
            stopped = True
        elif kind == "cmd":
            if stopped:
                found.append(f"#{index}: a command after stop() returned")
            elif entry[1] and need > have:
                found.append(f"#{index}: moving after e-stop generation {need}; releases had seen only {have}")
            elif entry[1] and backend_latched:
                found.append(f"#{index}: moving while the backend's e-stop was latched")
    return found


def release(loop: ControlLoop, journal: Journal, source: str = "op") -> None:
    """Release as the generation read now: journalled with it, marked ok when it succeeded."""
    with journal.lock:
        generation = loop.estop_generation
        record = ["release_began", generation, "pending"]
        journal.entries.append(record)
    try:
        loop.release_estop(source, generation=generation)
        record[2] = "ok"
    except (EStopLatched, LeaseError) as error:
        record[2] = f"refused: {error}"


def estop(loop: ControlLoop, journal: Journal, source: str = "panic") -> None:
    loop.estop(source)
    with journal.lock:
        journal.entries.append(["estop_returned", loop.estop_generation])


def spin(rng: random.Random, most: int = 2000) -> None:
    """Burn a random number of bytecodes before the next call."""
    for _ in range(rng.randrange(most)):
        pass


def at_random_point(ticks: Ticks, after: int, offset: float) -> None:
    """Let `after` loop ticks end, then busy-wait `offset` seconds (a fraction of a period): the
    next call lands at that point of a tick, in its reading, solving or sending."""
    ticks.wait_past(ticks.now() + after)
    until = time.perf_counter() + offset
    while time.perf_counter() < until:
        pass


@pytest.fixture
def preemptive():
    before = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    yield
    sys.setswitchinterval(before)


def test_hammered_estop_is_never_outrun_by_a_command(preemptive):
    journal = Journal()
    backend = RecordingBackend(journal)
    loop = make_loop(backend)
    ticks = Ticks()
    loop.add_tick_hook(ticks)
    loop.start()
    barrier = threading.Barrier(5, timeout=DEADLINE)
    estopped = threading.Event()
    failures: list[BaseException] = []
    hits = {"moving": 0}

    def worker(seed: int, step) -> None:
        rng = random.Random(seed)
        try:
            for round_index in range(ROUNDS):
                barrier.wait()
                step(rng, round_index)
                barrier.wait()
                if seed == 0:
                    estopped.clear()
        except BaseException as error:  # reported by the main thread (a broken barrier too)
            failures.append(error)
            barrier.abort()

    def plan(round_index):
        """This round's e-stop: after how many ticks and where in a tick (shared by the racers)."""
        rng = random.Random(round_index)
        return rng.randrange(1, 4), rng.uniform(0.0, loop.period)

    def releaser(rng, round_index):
        release(loop, journal)  # the previous round's e-stop
        after, offset = plan(round_index)
        at_random_point(ticks, after, offset * rng.uniform(0.8, 1.2))
        release(loop, journal)  # races this round's e-stop

    def driver(rng, _):
        try:
            loop.drive(np.zeros(3), "op")  # neutral input, so the rover may move once released
        except (EStopLatched, LeaseError):
            pass
        ticks.wait_past(ticks.now())
        twist = np.array([0.3, 0.0, rng.uniform(-0.5, 0.5)])
        while not estopped.is_set() and not barrier.broken:
            try:
                loop.drive(twist, "op")
            except (EStopLatched, LeaseError):
                pass
            spin(rng, 200)

    def stopper(rng, round_index):
        at_random_point(ticks, *plan(round_index))
        with journal.lock:
            last = next((e for e in reversed(journal.entries) if e[0] == "cmd"), None)
        hits["moving"] += bool(last is not None and last[1])
        estop(loop, journal)
        estopped.set()

    def moder(rng, _):
        spin(rng, 6000)
        if rng.random() < 0.2:
            try:
                loop.set_mode(rng.choice(MODES), source="op")
            except LeaseError:
                pass

    def intruder(rng, _):
        spin(rng, 6000)
        try:
            loop.take_control("intruder")
            loop.release_control("intruder")
        except LeaseError:
            pass

    steps = (stopper, releaser, driver, moder, intruder)
    threads = [threading.Thread(target=worker, args=(i, step), name=step.__name__) for i, step in enumerate(steps)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(DEADLINE * ROUNDS)
    loop.stop()
    journal.add("stop_returned")
    assert not failures, failures
    assert not any(thread.is_alive() for thread in threads)

    found = violations(journal.entries)
    assert not found, f"{len(found)} commands broke the e-stop latch, first: {found[:5]}"
    # Not vacuous: the rover was moving when e-stops came, and releases both
    # succeeded and were refused for an e-stop pressed after they began.
    assert hits["moving"] > 0
    outcomes = [e[2] for e in journal.entries if e[0] == "release_began"]
    assert "ok" in outcomes
    assert any(o.startswith("refused: e-stop pressed again") for o in outcomes)


@pytest.mark.parametrize("running", [False, True], ids=["caller_thread", "running_loop"])
def test_a_release_under_way_does_not_clear_an_estop_pressed_meanwhile(running):
    """The release reads the clock (for the lease) after it began; an e-stop pressed right then,
    on another client's behalf, must stay latched: applied on the caller's thread (no loop
    running) and on the running loop's."""
    journal = Journal()
    press = threading.Event()
    loop: ControlLoop | None = None

    def clock() -> float:
        if press.is_set() and threading.current_thread() is threading.main_thread():
            press.clear()
            estop(loop, journal, "other")
        return time.monotonic()

    backend = RecordingBackend(journal, clock)
    loop = make_loop(backend, clock)
    if running:
        loop.start()
    try:
        loop.estop("first")
        press.set()
        with pytest.raises(EStopLatched, match="pressed again by 'other'"):
            loop.release_estop("op", generation=1)  # the press the operator saw
        assert loop.estop_latched
        loop.release_estop("op", generation=loop.estop_generation)  # one that has seen both clears them
        assert not loop.estop_latched
    finally:
        loop.stop()
    assert not violations(journal.entries)


#: Rounds of one e-stop racing one release that names the press before it.
PRESS_RACES = 200
#: Most bytecode loops either racer burns before its call (see spin()).
RACE_SPREAD = 40000


@pytest.mark.parametrize("running", [False, True], ids=["caller_thread", "running_loop"])
def test_a_release_naming_the_earlier_press_never_clears_a_press_racing_it(preemptive, running):
    """An operator releases the press they saw while someone presses again: started together
    (a barrier), in either order, the new press stays latched in the loop and in the backend."""
    journal = Journal()
    loop = make_loop(RecordingBackend(journal))
    if running:
        loop.start()
    barrier = threading.Barrier(2, timeout=DEADLINE)
    outcomes: list[str] = []
    lost: list[int] = []

    def press(rng: random.Random) -> None:
        barrier.wait()
        # A random head start for one or the other, wider than the barrier's wake-up of the
        # thread that did not arrive last (about 0.1 ms): either may come first.
        spin(rng, RACE_SPREAD)
        loop.estop("other")

    def release(rng: random.Random, seen: int) -> None:
        barrier.wait()
        spin(rng, RACE_SPREAD)
        try:
            loop.release_estop("op", seen)
            outcomes.append("released before the press")
        except EStopLatched:
            outcomes.append("refused")

    try:
        loop.estop("first")
        for round_index in range(PRESS_RACES):
            seen = loop.estop_generation  # the press on the operator's screen
            threads = [
                threading.Thread(target=press, args=(random.Random(2 * round_index),)),
                threading.Thread(target=release, args=(random.Random(2 * round_index + 1), seen)),
            ]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join(DEADLINE)
            assert not any(thread.is_alive() for thread in threads), "a racer is stuck"
            with journal.lock:
                backend_last = next(e[0] for e in reversed(journal.entries) if e[0].startswith("backend_"))
            if not (loop.estop_latched and loop.estop_generation == seen + 1 and backend_last == "backend_estop"):
                lost.append(round_index)
    finally:
        loop.stop()
    assert len(outcomes) == PRESS_RACES
    assert lost == [], f"{len(lost)} of {PRESS_RACES} presses cleared by a release that named the one before"
    # Not vacuous: in some rounds the press came before the release or while it was on its
    # way (a running loop applies a release at its next tick, so there it nearly always does).
    assert outcomes.count("refused") > 0, outcomes


def test_release_and_arm_run_on_the_loop_thread_and_the_estop_on_the_callers():
    journal = Journal()
    backend = RecordingBackend(journal)
    loop = make_loop(backend)
    loop.start()
    try:
        loop.estop("op")
        loop.release_estop("op", loop.estop_generation)
        loop.arm("op")
    finally:
        loop.stop()
    assert backend.threads == {"estop": ["MainThread"], "release_estop": ["control-loop"], "arm": ["control-loop"]}


def test_release_and_arm_without_a_running_loop_apply_on_the_callers_thread():
    journal = Journal()
    backend = RecordingBackend(journal)
    loop = make_loop(backend)
    loop.estop("op")
    assert loop.estop_latched and loop.estop_generation == 1
    loop.release_estop("op", 1)
    loop.arm("op")
    assert not loop.estop_latched
    assert backend.threads == {"estop": ["MainThread"], "release_estop": ["MainThread"], "arm": ["MainThread"]}


def test_a_release_refused_by_the_backend_keeps_the_latch_and_arm_refusals_carry_the_reason():
    journal = Journal()

    class Refusing(RecordingBackend):
        def release_estop(self) -> None:
            raise RuntimeError("e-stop topic not acknowledged")

        def arm(self) -> None:
            raise RuntimeError("link is LOST; arm once it is CONNECTED")

    loop = make_loop(Refusing(journal))
    loop.start()
    try:
        loop.estop("op")
        with pytest.raises(RuntimeError, match="not acknowledged"):
            loop.release_estop("op", loop.estop_generation)
        assert loop.estop_latched
        with pytest.raises(ArmRefused, match="link is LOST"):
            loop.arm("op")
        assert loop.running  # the refusals did not hurt the loop
    finally:
        loop.stop()


def test_release_generation_is_checked():
    loop = make_loop(RecordingBackend(Journal()))
    loop.estop("op")
    with pytest.raises(ValueError, match="generation is required"):
        loop.release_estop("op", None)
    assert loop.estop_latched
    for bad in (-1, 2, 1.0, True, "1"):
        with pytest.raises(ValueError, match="generation"):
            loop.release_estop("op", generation=bad)
    with pytest.raises(EStopLatched, match="pressed again"):
        loop.release_estop("op", generation=0)  # the caller had not seen this e-stop
    assert loop.estop_latched
    loop.release_estop("op", generation=1)
    assert not loop.estop_latched


def test_stop_returns_only_when_no_tick_can_send_any_more():
    journal = Journal()
    backend = RecordingBackend(journal)
    loop = make_loop(backend)
    ticks = Ticks()
    loop.add_tick_hook(ticks)
    loop.start()
    ticks.wait_past(ticks.now())
    backend.block.set()  # the next tick blocks reading the backend, before it sends
    assert backend.blocked.wait(DEADLINE)
    ticked = ticks.now()
    loop.stop(timeout=0.0)  # does not wait for the blocked tick
    journal.add("stop_returned")
    backend.go.set()
    ticks.wait_past(ticked)  # the blocked tick ran to its end (its hooks run after the send)
    assert not violations(journal.entries)
    assert journal.entries[-1] == ["stop_returned"]


def test_a_release_the_loop_cannot_take_is_withdrawn_and_refused(monkeypatch):
    monkeypatch.setattr("control.mailbox.REQUEST_DEADLINE", 0.05)
    journal = Journal()
    backend = RecordingBackend(journal)
    loop = make_loop(backend)
    ticks = Ticks()
    loop.add_tick_hook(ticks)
    loop.start()
    try:
        loop.estop("op")
        backend.block.set()  # the loop is stuck in its next tick
        assert backend.blocked.wait(DEADLINE)
        with pytest.raises(EStopLatched, match="did not take the e-stop release .* stays latched"):
            loop.release_estop("op", loop.estop_generation)
        with pytest.raises(ArmRefused, match="did not take the arm request"):
            loop.arm("op")
        backend.go.set()
        ticks.wait_past(ticks.now() + 2)
        assert loop.estop_latched and backend.threads["release_estop"] == [] and backend.threads["arm"] == []
    finally:
        loop.stop()
