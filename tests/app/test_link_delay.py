"""A delayed link (backend.delay.DelayedBackend) and the predictive display (RoverState.predicted_pose).

The lockstep tests step everything on simulated time: a real PyBullet SimWorld, the
DelayedBackend pumped by hand and the real ControlLoop stepped by hand (ControlLoop.step), all on
one clock that is the simulation's. Nothing waits on the wall clock, so the run is the same on a
loaded machine as on an idle one. One more test runs `archimede serve --link-delay` for real and
checks the lead of the prediction in its published state, with a loose bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.settings import Settings
from backend.delay import DelayedBackend
from backend.interface import (
    Backend,
    BackendHealth,
    BackendStatus,
    LinkState,
    Telemetry,
    WheelCommand,
)
from control import ControlLoop
from control.config import ControlConfig
from sim.soil_file import soil_values
from sim.soils import SOILS
from sim.world import DT, SimConfig, SimWorld

#: Control ticks at 120 Hz: two physics steps each.
RATE_HZ = 120.0
STEPS_PER_TICK = 2
DELAY = 1.0
ARC = (0.2, 0.0, 0.25)  # symmetric Ackermann, ICR (0, 0.8 m)


class SimClock:
    """The lockstep clock [s]: the simulation's time plus a start offset (telemetry and command
    stamps on it, like time.monotonic() for the real backends)."""

    def __init__(self) -> None:
        self.world: SimWorld | None = None

    def __call__(self) -> float:
        return 100.0 + (0.0 if self.world is None else self.world.time)


class SteppedSim(Backend):
    """The real PyBullet world behind the Backend interface, stepped by the test: the held
    command goes to the servos at every step, telemetry is published every tick."""

    name = "stepped-sim"

    def __init__(self, clock: SimClock) -> None:
        self.world = SimWorld(SimConfig())
        clock.world = self.world
        self._clock = clock
        self._held: WheelCommand | None = None
        self._telemetry: Telemetry | None = None
        self.estops = 0
        self.received: list[WheelCommand] = []

    def start(self) -> None:
        self._publish()

    def send(self, command: WheelCommand) -> None:
        self._held = command
        self.received.append(command)

    def estop(self) -> None:
        self.estops += 1
        self.send(WheelCommand.stop(self.world.steer_goal, self._clock()))

    def advance(self, steps: int) -> None:
        for _ in range(steps):
            if self._held is None or not np.any(self._held.wheel_speed):
                steer = self._held.steer if self._held is not None else self.world.steer_goal
                self.world.command(steer, np.zeros(4))
            else:
                self.world.command(self._held.steer, self._held.wheel_speed)
            self.world.step()
        self._publish()

    def _publish(self) -> None:
        self._telemetry = self.world.telemetry(received=self._clock())

    def latest(self) -> Telemetry | None:
        return self._telemetry

    def status(self) -> BackendStatus:
        return BackendStatus(self.name, LinkState.CONNECTED, True, True, False)

    def health(self) -> BackendHealth:
        return BackendHealth(self.name, LinkState.CONNECTED, True, True, False)

    def reset(self, pose=None) -> None:
        self.world.reset(pose)

    def close(self) -> None:
        self.world.close()


class Lockstep:
    """The sim, the delayed link and the control loop, ticked together on simulated time."""

    def __init__(self, delay: float) -> None:
        self.clock = SimClock()
        self.sim = SteppedSim(self.clock)
        self.link = DelayedBackend(self.sim, delay, clock=self.clock, threaded=False)
        self.link.start()
        self.loop = ControlLoop(
            self.link, self.sim.world.geometry, ControlConfig(control_rate_hz=RATE_HZ), clock=self.clock
        )
        self.states = []
        self.clocks = []  # the clock at each tick [s]

    def tick(self) -> None:
        self.link.pump()  # telemetry published last tick, commands due now
        self.loop.step()
        self.link.pump()  # a command sent `delay` ago arrives now, before the physics steps
        self.states.append(self.loop.snapshot())
        self.clocks.append(self.clock())
        self.sim.advance(STEPS_PER_TICK)

    def run(self, seconds: float, twist=None) -> None:
        for k in range(int(round(seconds * RATE_HZ))):
            if twist is not None and k % 12 == 0:  # a client repeating its request at 10 Hz
                self.loop.drive(np.array(twist), source="test", duration=0.25)
            self.tick()

    def close(self) -> None:
        self.loop.stop()
        self.link.close()


@pytest.fixture
def lockstep():
    rig = Lockstep(DELAY)
    yield rig
    rig.close()


def test_predicted_pose_at_t_is_the_truth_read_at_t_plus_two_delays_on_a_constant_arc(lockstep):
    assert DT * STEPS_PER_TICK == pytest.approx(1.0 / RATE_HZ)
    lockstep.run(1.5)  # telemetry reaches the loop (after the delay); the rover stands
    lockstep.run(12.0, ARC)
    states = lockstep.states
    period = 1.0 / RATE_HZ
    by_tick = {round(s.time / period): s for s in states}
    assert states[-1].phase.value == "drive" and states[-1].truth_pose is not None
    # The arc is steady once the re-steer and the ramp are over, seen through the delay: compare
    # from 5 s after the first request until the end, every 0.25 s.
    errors = []
    first = states[0].time + 1.5 + 5.0
    for state in states:
        if state.time < first or round(state.time / period) % 30:
            continue
        later = by_tick.get(round((state.time + 2.0 * DELAY) / period))
        if later is None:
            break
        px, py, _ = state.predicted_pose
        errors.append(math.hypot(px - later.truth_pose[0], py - later.truth_pose[1]))
    assert len(errors) >= 16
    assert max(errors) < 0.05, f"prediction errors [m]: {np.round(errors, 4).tolist()}"
    print(f"prediction error over {len(errors)} samples: max {max(errors):.4f} m, mean {np.mean(errors):.4f} m")
    # It is a prediction: the delayed truth at t is well behind it (0.2 m/s over 2 s).
    s = states[-1 - int(4 * RATE_HZ)]
    lag = math.hypot(s.predicted_pose[0] - s.truth_pose[0], s.predicted_pose[1] - s.truth_pose[1])
    assert lag > 0.3


def test_commands_and_telemetry_take_the_delay_each_way(lockstep):
    lockstep.run(1.5)
    asked_at = lockstep.clock()
    lockstep.run(6.0, ARC)  # the re-steer waits for the measured steering: a round trip more
    moving = next(c for c in lockstep.sim.received if np.any(c.wheel_speed))
    # The first moving command reaches the rover a delay after the loop made it (re-stamped on
    # arrival), and the loop sees the rover move a further delay later.
    sent_at = next(t for t, s in zip(lockstep.clocks, lockstep.states, strict=False) if np.any([w.speed_goal for w in s.wheels]))
    assert sent_at >= asked_at
    assert moving.stamp == pytest.approx(sent_at + DELAY, abs=1e-9)
    seen_at = next(
        t for t, s in zip(lockstep.clocks, lockstep.states, strict=False) if s.truth_pose is not None and math.hypot(*s.truth_pose[:2]) > 1e-3
    )
    assert seen_at >= moving.stamp + DELAY
    assert lockstep.link.health().link_delay == DELAY


def test_an_estop_reaches_the_rover_after_what_was_in_flight_and_stops_it(lockstep):
    lockstep.run(1.5)
    lockstep.run(7.0, ARC)
    assert lockstep.states[-1].phase.value == "drive"
    pressed_at = lockstep.clock()
    sent_before = len(lockstep.sim.received)
    before = lockstep.sim.world.truth().pose
    lockstep.loop.estop("test")
    assert lockstep.sim.estops == 0, "the e-stop travels the link like every command"
    lockstep.run(DELAY - 0.05)
    # Meanwhile the rover executed what was in flight: 0.95 s of the arc at 0.2 m/s.
    moved = lockstep.sim.world.truth().pose
    assert math.hypot(moved.x - before.x, moved.y - before.y) > 0.15
    lockstep.run(1.0)
    assert lockstep.sim.estops == 1
    after = lockstep.sim.received[sent_before:]
    arrived = [c for c in after if c.stamp >= pressed_at + DELAY - 1e-9]
    assert arrived and not any(np.any(c.wheel_speed) for c in arrived), "nothing moving after the e-stop"
    assert np.linalg.norm(lockstep.sim.world.truth().twist_body[:2]) < 0.01
    assert lockstep.loop.snapshot().phase.value == "estop"


#: The live test checks the prediction's lead, not the loop's watchdogs: a drive input, a lease
#: and telemetry may go this long unrefreshed on a busy machine without the loop decelerating,
#: so a stalled test process cannot break the steady motion the lead is measured on.
PATIENT_LOOP = {"ARCHIMEDE_WATCHDOG_S": "1.0", "ARCHIMEDE_TELEMETRY_TIMEOUT_S": "3.0", "ARCHIMEDE_LEASE_TIMEOUT_S": "5.0"}


def test_serve_with_a_link_delay_predicts_ahead_of_the_delayed_rover(launch, teleop_factory):
    server = launch("--link-delay", "0.5", env=PATIENT_LOOP)
    try:
        state = server.wait_state(lambda s: s["phase"] == "idle" and s["truth_pose"] is not None)
        assert state["link_delay"] == 0.5 and state["backend"]["details"]["link_delay_s"] == 0.5
        teleop = teleop_factory(server)
        teleop.take_control()
        with teleop.hold(vx=0.3):
            # Driving straight at 0.3 m/s seen through 0.5 s each way: the prediction runs a round
            # trip (0.3 m) ahead of the delayed odometry once the motion is steady.
            state = teleop.wait_state(lambda s: s["phase"] == "drive" and s["odometry_pose"]["x"] > 0.3)
            lead = state["predicted_pose"]["x"] - state["odometry_pose"]["x"]
            assert lead == pytest.approx(0.3, abs=0.05)
    finally:
        server.stop()


def test_a_fitted_soil_reaches_a_simulator_behind_a_delayed_link(launch):
    """PUT /api/sim/soil is not link traffic: it goes to the simulation behind the delay."""
    server = launch("--link-delay", "0.2")
    try:
        with server.client() as http:
            answer = http.put("api/sim/soil", json={**soil_values(SOILS["eac1a"]), "name": "lab"})
            assert answer.status_code == 202, answer.text
        server.wait_state(lambda s: s["backend"]["details"].get("soil") == "lab")
    finally:
        server.stop()


def test_a_link_delay_is_for_the_simulator_only():
    with pytest.raises(ValueError, match="link_delay_s delays the link to the simulator"):
        Settings(backend="rover", link_delay_s=1.0)
    with pytest.raises(ValueError, match="link_delay_s"):
        Settings(link_delay_s=-0.5)
    assert Settings(link_delay_s=1.3).sim.link_delay_s == 1.3
