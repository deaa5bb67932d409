"""The control loop in-process on the real PyBullet backend: faults, reset, e-stop latch (here and
in the backend), arming refusals, tick hooks, the mode its commands carry, re-steering a rover
that steers itself, and the pieces it is built from (lease, trace rings, ICR drive, settings).
The e-stop under concurrent requests is in test_control_races.py."""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np
import pytest
from pydantic import ValidationError

import sim
from app.api.models import RoverStateOut
from app.serialize import state_to_dict
from app.settings import Settings
from backend.interface import Backend, SteeringCommand
from backend.state import Phase, RoverState
from control import ArmRefused, ControlLoop, EStopLatched, twist_from_icr
from control.config import ControlConfig
from control.lease import Lease, LeaseError
from control.traces import TraceBuffer
from kinematics import RoverGeometry

DEADLINE = 20.0
GEOMETRY = RoverGeometry.archimede()


def wait_for(loop: ControlLoop, predicate, deadline: float = DEADLINE):
    end = time.monotonic() + deadline
    while True:
        state = loop.snapshot()
        if predicate(state):
            return state
        if time.monotonic() > end:
            raise AssertionError(f"condition not met within {deadline} s; last state: {state}")
        time.sleep(0.002)  # poll interval, not synchronisation


class FrozenLink(Backend):
    """The real simulation behind a link that can freeze: while frozen, latest() keeps
    returning the last telemetry it let through, as a stalled connection would. It logs the
    e-stop and arm calls and can refuse to arm, as the rover link does (the e-stop itself is
    the Backend default: stop). It journals (mode, moving) for every command, and reports the
    steering command `steering` in its status (the simulation applies joint goals either way)."""

    name = "sim"

    def __init__(self, inner: Backend) -> None:
        self.inner = inner
        self.frozen = False
        self._last = None
        self.calls: list[str] = []
        self.arm_refusal: str | None = None
        self.sent: list[tuple[str | None, bool]] = []
        self.steering = SteeringCommand.JOINT_GOALS

    def estop(self) -> None:
        self.calls.append("estop")
        super().estop()

    def release_estop(self) -> None:
        self.calls.append("release_estop")
        super().release_estop()

    def arm(self) -> None:
        self.calls.append("arm")
        if self.arm_refusal is not None:
            raise RuntimeError(self.arm_refusal)

    def start(self) -> None:
        self.inner.start()

    def send(self, command) -> None:
        self.sent.append((command.mode, bool(np.any(command.wheel_speed) or np.any(command.twist))))
        self.inner.send(command)

    def latest(self):
        if not self.frozen:
            self._last = self.inner.latest()
        return self._last

    def status(self):
        return dataclasses.replace(self.inner.status(), steering=self.steering)

    def reset(self, pose=None) -> None:
        self.inner.reset(pose)

    def close(self) -> None:
        self.inner.close()


@pytest.fixture
def backend():
    link = FrozenLink(sim.make_backend("flat"))
    link.start()
    yield link
    link.close()


@pytest.fixture
def loop(backend):
    control = ControlLoop(backend, GEOMETRY, ControlConfig())
    control.start()
    wait_for(control, lambda s: s.phase is Phase.IDLE)
    yield control
    control.stop()


def hold(loop: ControlLoop, twist, predicate, source: str = "test"):
    """Re-send a drive request every tick-ish until predicate(state) holds."""
    end = time.monotonic() + DEADLINE
    while True:
        loop.drive(np.asarray(twist, dtype=float), source)
        state = loop.snapshot()
        if predicate(state):
            return state
        if time.monotonic() > end:
            raise AssertionError(f"condition not met within {DEADLINE} s; last state: {state}")
        time.sleep(0.02)


def test_snapshot_serialises_to_the_api_model(loop):
    model = RoverStateOut.model_validate(state_to_dict(loop.snapshot()))
    assert model.phase == "idle" and model.backend.healthy


def test_backend_loss_stops_and_faults(loop, backend):
    hold(loop, [0.3, 0.0, 0.0], lambda s: s.phase is Phase.DRIVE and s.twist[0] > 0.1)
    backend.inner.close()  # the backend goes away mid-drive
    state = wait_for(loop, lambda s: s.phase is Phase.FAULT)
    assert "unhealthy" in state.message and state.twist == (0.0, 0.0, 0.0)
    assert all(w.speed_goal == 0.0 for w in state.wheels)


def test_stale_telemetry_faults_then_recovers_without_a_surprise_restart(loop, backend):
    hold(loop, [0.3, 0.0, 0.0], lambda s: s.phase is Phase.DRIVE)
    backend.frozen = True
    state = wait_for(loop, lambda s: s.phase is Phase.FAULT)
    assert "telemetry stale" in state.message
    assert all(w.speed_goal == 0.0 for w in state.wheels)
    # The link comes back while the operator still holds the key: stopped until neutral input.
    backend.frozen = False
    state = hold(loop, [0.3, 0.0, 0.0], lambda s: s.phase is Phase.IDLE and "release the drive controls" in s.message)
    assert state.twist == (0.0, 0.0, 0.0)
    wait_for(loop, lambda s: s.message == "")
    hold(loop, [0.3, 0.0, 0.0], lambda s: s.phase is Phase.DRIVE and s.twist[0] > 0.0)


def test_estop_latches_and_refuses_drive(loop, backend):
    hold(loop, [0.3, 0.0, 0.0], lambda s: s.phase is Phase.DRIVE)
    loop.estop("someone")
    state = wait_for(loop, lambda s: s.phase is Phase.ESTOP)
    assert state.estop and "someone" in state.message
    with pytest.raises(EStopLatched, match="e-stop latched"):
        loop.drive(np.array([0.3, 0.0, 0.0]), "test")
    wait_for(loop, lambda s: all(abs(w.speed) < 0.05 for w in s.wheels))
    loop.release_estop("test", state.estop_generation)
    wait_for(loop, lambda s: s.phase is Phase.IDLE and not s.estop and s.message == "")


def test_estop_and_release_go_through_the_backend(loop, backend):
    driving = hold(loop, [0.2, 0.0, 0.3], lambda s: s.phase is Phase.DRIVE and s.twist[0] > 0.1)
    assert driving.icr is not None
    loop.estop("someone")
    assert backend.calls == ["estop"]  # at once, not at the next tick
    state = wait_for(loop, lambda s: s.phase is Phase.ESTOP)
    assert state.twist == (0.0, 0.0, 0.0) and state.icr is None and state.icr_commanded is None
    assert [w.steer_goal for w in state.wheels] == [w.steer_goal for w in driving.wheels]  # steering held
    loop.release_estop("test", state.estop_generation)
    assert backend.calls == ["estop", "release_estop"]
    wait_for(loop, lambda s: s.phase is Phase.IDLE and not s.estop)
    hold(loop, [0.2, 0.0, 0.0], lambda s: s.phase is Phase.DRIVE and s.twist[0] > 0.0)


def test_arm_refusal_carries_the_backends_reason(loop, backend):
    loop.arm("test")
    backend.arm_refusal = "link is LOST (no telemetry for 2.0 s); arm once it is CONNECTED"
    with pytest.raises(ArmRefused, match="link is LOST"):
        loop.arm("test")
    loop.take_control("a")
    with pytest.raises(LeaseError):
        loop.arm("b")
    assert backend.calls == ["arm", "arm"]  # the lease refusal never reached the backend


def test_tick_hooks_get_each_tick_once_and_a_failing_hook_is_dropped(loop, caplog):
    seen: list[RoverState] = []
    broken_calls: list[RoverState] = []

    def broken(state: RoverState) -> None:
        broken_calls.append(state)
        raise RuntimeError("recorder bug")

    with pytest.raises(ValueError, match="callable"):
        loop.add_tick_hook("record")
    loop.add_tick_hook(seen.append)
    loop.add_tick_hook(seen.append)  # a second registration is ignored
    with caplog.at_level(logging.ERROR, logger="control"):
        loop.add_tick_hook(broken)
        hold(loop, [0.2, 0.0, 0.0], lambda s: s.phase is Phase.DRIVE and len(seen) > 50)
    assert len(broken_calls) == 1
    failures = [r for r in caplog.records if r.getMessage().startswith(f"tick hook {broken!r} failed; removed")]
    assert len(failures) == 1 and failures[0].exc_info is not None
    assert loop.remove_tick_hook(broken) is False  # already removed
    times = [state.time for state in seen]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))  # one call per tick, in order
    assert loop.diagnostics()["errors"] == 0 and loop.running

    assert loop.remove_tick_hook(seen.append) is True
    assert loop.remove_tick_hook(seen.append) is False
    count = len(seen)
    last = loop.snapshot().time
    wait_for(loop, lambda s: s.time > last + 10 * loop.period)
    assert len(seen) <= count + 1  # at most the call that was under way


def test_tick_hook_gets_the_published_snapshot(loop):
    seen: list[RoverState] = []
    loop.add_tick_hook(seen.append)
    wait_for(loop, lambda s: len(seen) > 5)
    loop.stop()
    assert seen[-1] is loop.snapshot()  # built once per tick and shared with snapshot()


def test_a_tick_hook_that_is_not_wanted_is_skipped(loop):
    seen: list[RoverState] = []
    wanted = [False]
    loop.add_tick_hook(seen.append, wanted=lambda: wanted[0])
    with pytest.raises(ValueError, match="wanted must be callable"):
        loop.add_tick_hook(print, wanted="yes")
    start = loop.snapshot().time
    wait_for(loop, lambda s: s.time > start + 10 * loop.period)
    assert seen == []  # the recorder between recordings: no call
    wanted[0] = True
    wait_for(loop, lambda s: len(seen) > 3)
    assert all(b.time > a.time for a, b in zip(seen, seen[1:], strict=False))


def test_commands_carry_the_mode_their_goals_belong_to(loop, backend):
    hold(loop, [0.2, 0.0, 0.0], lambda s: s.phase is Phase.DRIVE and s.twist[0] > 0.1)
    del backend.sent[:]
    loop.set_mode("lateral", source="test")
    hold(loop, [0.0, 0.1, 0.0], lambda s: s.phase is Phase.DRIVE and s.twist[1] > 0.05)
    modes = [mode for mode, _ in backend.sent]
    switch = modes.index("lateral")
    # The deceleration is still the old mode's; the new one starts with its first goals, stopped.
    assert set(modes[:switch]) == {"symmetric_ackermann"} and set(modes[switch:]) == {"lateral"}
    assert any(moving for _, moving in backend.sent[:switch]) and not backend.sent[switch - 1][1]


def test_a_twist_steered_backend_re_steers_at_creep_speed(loop, backend):
    backend.steering = SteeringCommand.BODY_TWIST
    states: list[RoverState] = []
    loop.add_tick_hook(states.append)
    # From straight to a left turn about (0, 1): a steering jump, so a re-steer.
    driving = hold(loop, [0.2, 0.0, 0.2], lambda s: s.phase is Phase.DRIVE and s.twist[0] > 0.15)
    loop.remove_tick_hook(states.append)
    states = states[: states.index(driving) + 1]  # up to there: later the watchdog may stop it
    creeping = [s for s in states if s.phase in (Phase.RESTEER, Phase.CONFIRM)]
    assert creeping
    creep_speed = ControlConfig().creep_speed
    for state in creeping:
        vx, vy, wz = state.twist
        assert (-vy / wz, vx / wz) == pytest.approx((0.0, 1.0), abs=1e-9)  # the target's ICR
        fastest = max(abs(w.speed_goal) for w in state.wheels) * GEOMETRY.wheel_radius
        assert fastest == pytest.approx(creep_speed, rel=1e-9)
    # From the first re-steer tick on, never a zero twist: the rover's node would home the wheels.
    first = states.index(creeping[0])
    assert all(s.twist != (0.0, 0.0, 0.0) for s in states[first:])


def test_watchdog_decelerates_along_the_same_arc(loop):
    state = hold(loop, [0.2, 0.0, 0.3], lambda s: s.phase is Phase.DRIVE and s.twist[0] > 0.15)
    icr = state.icr
    slowing = wait_for(loop, lambda s: 0.0 < s.twist[0] < 0.1)  # no more requests: the ramp runs down
    assert slowing.icr == pytest.approx(icr, abs=1e-6)  # same ICR on the way down
    assert slowing.wheels[0].steer_goal == state.wheels[0].steer_goal
    wait_for(loop, lambda s: s.phase is Phase.IDLE and s.twist == (0.0, 0.0, 0.0))


def test_reset_moves_the_rover_and_reseeds_the_odometry(loop):
    hold(loop, [0.3, 0.0, 0.0], lambda s: s.distance_travelled > 0.1)
    epoch = loop.snapshot().trace_epoch
    loop.reset((2.0, 1.0, math.pi / 2))
    state = wait_for(
        loop,
        lambda s: s.truth_pose is not None and abs(s.truth_pose[0] - 2.0) < 0.01 and abs(s.odometry_pose[0] - 2.0) < 1e-6,
    )
    assert state.trace_epoch == epoch + 1
    assert state.odometry_pose == pytest.approx((2.0, 1.0, math.pi / 2), abs=1e-3)
    assert state.distance_travelled < 0.01
    # Driving forward now goes along +y in the world, in truth and in odometry.
    moved = hold(loop, [0.3, 0.0, 0.0], lambda s: s.truth_pose[1] > 1.2)
    assert moved.odometry_pose[1] == pytest.approx(moved.truth_pose[1], abs=0.02)
    assert abs(moved.truth_pose[0] - 2.0) < 0.02


def test_drive_refuses_bad_numbers_without_moving(loop):
    for twist, named in (([math.nan, 0, 0], "finite"), ([2.0, 0, 0], "out of range"), ([0.1, 0], "values")):
        with pytest.raises(ValueError, match=named):
            loop.drive(np.array(twist, dtype=float), "test")
    with pytest.raises(ValueError, match="duration"):
        loop.drive(np.array([0.1, 0.0, 0.0]), "test", duration=11.0)
    with pytest.raises(ValueError, match="unknown drive mode"):
        loop.set_mode("warp")
    assert loop.snapshot().command == (0.0, 0.0, 0.0)


def test_drive_respects_the_lease(loop):
    loop.take_control("a")
    with pytest.raises(LeaseError, match="'a' holds control"):
        loop.drive(np.array([0.1, 0.0, 0.0]), "b")
    with pytest.raises(LeaseError):
        loop.set_mode("in_place", source="b")
    loop.release_control("a")
    loop.drive(np.array([0.1, 0.0, 0.0]), "b")
    assert loop.lease_holder() == "b"


# -- building blocks ---------------------------------------------------------------------------


def test_lease_times_out_and_refuses_others():
    lease = Lease(1.0)
    lease.acquire("a", now=0.0)
    with pytest.raises(LeaseError):
        lease.acquire("b", now=0.5)
    lease.check("a", now=0.9, action="x")  # the holder's activity extends it
    assert lease.holder(1.5) == "a"
    assert lease.holder(1.95) is None
    lease.acquire("b", now=2.0, hold_s=5.0)
    assert lease.holder(6.5) == "b" and lease.holder(7.1) is None
    assert lease.release("a") is False


def test_trace_buffer_is_a_bounded_ring():
    ring = TraceBuffer(4)
    for i in range(6):
        ring.append(float(i), i * 10.0, -i)
    samples = ring.since()
    assert samples[:, 0].tolist() == [2.0, 3.0, 4.0, 5.0]
    assert ring.since(3.0)[:, 0].tolist() == [4.0, 5.0]
    ring.clear()
    assert len(ring) == 0 and ring.since().shape == (0, 3)


@pytest.mark.parametrize(
    ("icr", "speed", "expected"),
    [
        ((0.0, 1.0), 0.2, (0.2, 0.0, 0.2)),  # left turn forwards: CCW
        ((0.0, -1.0), 0.2, (0.2, 0.0, -0.2)),  # right turn forwards: CW
        ((0.0, 2.0), -0.2, (-0.2, 0.0, -0.1)),  # reverse
        ((1.0, 0.0), 0.2, (0.0, -0.2, 0.2)),  # ICR ahead: CCW, body origin moves right
    ],
)
def test_twist_from_icr(icr, speed, expected):
    twist = twist_from_icr(*icr, speed, GEOMETRY)
    assert twist == pytest.approx(expected)
    if icr != (0.0, 0.0):
        assert (-twist[1] / twist[2], twist[0] / twist[2]) == pytest.approx(icr)


def test_twist_from_icr_on_the_spot_and_bad_input():
    assert twist_from_icr(0.0, 0.0, 0.1, GEOMETRY)[2] == pytest.approx(0.1 / GEOMETRY.wheel_centre_radius)
    with pytest.raises(ValueError, match="finite"):
        twist_from_icr(math.inf, 0.0, 0.1, GEOMETRY)


def test_settings_refuse_unsafe_configurations(monkeypatch, tmp_path):
    with pytest.raises(ValidationError, match="not loopback"):
        Settings(host="0.0.0.0")
    with pytest.raises(ValidationError, match="not loopback"):
        Settings(host="rover.local")
    assert Settings(host="0.0.0.0", token="long-enough-token").server.token_value == "long-enough-token"
    with pytest.raises(ValidationError, match="at least 8"):
        Settings(token="short")
    with pytest.raises(ValidationError, match="watchdog_s"):
        Settings(watchdog_s=1.0, lease_timeout_s=1.0)
    with pytest.raises(ValidationError, match="unknown drive mode"):
        Settings(mode="warp")
    with pytest.raises(ValidationError, match="control_rate_hz"):
        Settings(control_rate_hz=20.0)


def test_settings_precedence_file_then_env_then_flags(monkeypatch, tmp_path):
    config = tmp_path / "archimede.toml"
    config.write_text('port = 9001\nmode = "in_place"\nwatchdog_s = 0.2\n')
    monkeypatch.setenv("ARCHIMEDE_PORT", "9002")
    settings = Settings(config_file=config, mode="lateral")
    assert (settings.server.port, settings.control.mode, settings.control.watchdog_s) == (9002, "lateral", 0.2)
    with pytest.raises(ValueError, match="does not exist"):
        Settings(config_file=tmp_path / "missing.toml")


def test_the_tick_that_latches_an_e_stop_wakes_the_state_stream(backend):
    """The state hub sends a state at once after a tick that calls the listeners: a viewer sees
    an e-stop within a tick, not up to a 30 Hz period later (issue 20)."""
    control = ControlLoop(backend, GEOMETRY, ControlConfig())
    woken: list[bool] = []
    control.add_listener(lambda: woken.append(control.snapshot().estop))
    for _ in range(3):
        control.step()  # nothing new: nobody is woken
    assert woken == []
    control.estop("test")
    control.step()
    assert woken and all(woken)
    seen = len(woken)
    control.step()  # the same e-stop, still latched: not news
    assert len(woken) == seen
    control.stop()


def test_an_e_stop_is_published_on_the_callers_thread_before_the_next_tick(backend):
    """The state after estop() returns shows the latch and zero wheel goals, and the listeners
    (the state stream) are told at once: a viewer need not wait for the loop's next tick."""
    control = ControlLoop(backend, GEOMETRY, ControlConfig(confirm_s=0.0))
    woken: list[RoverState] = []
    control.add_listener(lambda: woken.append(control.snapshot()))
    control.drive([0.2, 0.0, 0.0], "driver")
    for _ in range(200):
        control.step()
        if any(w.speed_goal != 0.0 for w in control.snapshot().wheels):
            break
    moving = control.snapshot()
    assert moving.phase is Phase.DRIVE and any(w.speed_goal != 0.0 for w in moving.wheels)
    woken.clear()
    ticks = control.diagnostics()["ticks"]
    control.estop("test")
    state = control.snapshot()  # no tick since
    assert control.diagnostics()["ticks"] == ticks  # a publication, not a tick
    assert state.estop and state.phase is Phase.ESTOP and state.estop_generation == moving.estop_generation + 1
    assert all(w.speed_goal == 0.0 for w in state.wheels) and state.twist == (0.0, 0.0, 0.0)
    assert woken and woken[0].estop
    control.step()
    assert control.snapshot().estop and all(w.speed_goal == 0.0 for w in control.snapshot().wheels)
    control.stop()
