"""The app's control loop (control.ControlLoop) driving the emulated Archimede through the
rover link, on both command paths: an arc, a crab, an in-place rotation and a mode switch, each
checked on the rover's TRUE motion (the emulator's pose), not on what the app believes.

twist path: the onboard kinematics node steers and homes on zero twists, so the app re-steers
with a creep twist (BackendStatus.steering is BODY_TWIST) and the link switches modes only once
the rover is stopped. servo path: the app's own goals on cmd_vel_motors, re-steering on the spot.
"""

from __future__ import annotations

import math
import time
import types

import numpy as np
import pytest

from backend.interface import LinkState, SteeringCommand
from backend.state import Phase
from control import ControlLoop
from control.config import ControlConfig
from kinematics import RoverGeometry, solve

GEOMETRY = RoverGeometry.archimede()
SOURCE = "test"
#: How long a motion may take to happen at all [s] (a deadline, not a measurement).
DEADLINE = 20.0
#: Poll period of the stand-in operator [s].
POLL_S = 0.02
#: Symmetric Ackermann left arc: ICR (0, 1 m) in the body frame.
ARC = np.array([0.2, 0.0, 0.2])
ARC_RADIUS = 1.0
CRAB_HEADING = math.radians(20.0)
CRAB = 0.2 * np.array([math.cos(CRAB_HEADING), math.sin(CRAB_HEADING), 0.0])
SPIN = np.array([0.0, 0.0, 0.4])
#: Loose geometric tolerances on the true path: position [m], heading [rad].
PATH_TOL = 0.05
HEADING_TOL = math.radians(3.0)
#: What each path needs of the emulator and of the link.
PATHS = {
    "twist": ({}, {}),
    "servos": ({"onboard_kinematics": False}, {"command": {"path": "servos"}}),
}
#: These tests are about steering, not link faults: the fixtures' patient link and rover limits
#: (conftest.PATIENT_SAFETY, PATIENT_ROVER_TIMEOUT_S) and the loop's own telemetry timeout below
#: are not reached by a stall of the test process on a loaded machine; the fault behaviour has
#: its own tests. The app's settings: that patient telemetry timeout (the link's lost_age_s), and
#: a gentle ramp so the deceleration of a mode switch spans many link ticks [m/s^2].
LOOP_SETTINGS = {"telemetry_timeout_s": 4.0, "linear_accel": 0.25}
#: How long one drive request lives [s]: longer than a stall of the test thread.
REQUEST_S = 1.0


@pytest.fixture(params=sorted(PATHS))
def rig(request, make_emulator, make_backend, kit):
    emulator_fields, link_fields = PATHS[request.param]
    emulator = make_emulator(**emulator_fields)
    backend = make_backend(emulator, **link_fields)
    kit.wait_link(backend, LinkState.CONNECTED)
    loops: list[ControlLoop] = []

    def start(mode: str) -> ControlLoop:
        loop = ControlLoop(backend, GEOMETRY, ControlConfig(mode=mode, **LOOP_SETTINGS))
        loops.append(loop)
        loop.start()
        kit.wait_until(lambda: loop.snapshot().phase is Phase.IDLE, what="the loop idle")
        loop.arm(SOURCE)
        return loop

    yield types.SimpleNamespace(path=request.param, emulator=emulator, backend=backend, start=start)
    for loop in loops:
        loop.stop()


def drive_until(loop: ControlLoop, twist, condition, what: str) -> None:
    """Hold the drive request (the operator's key) until condition() holds."""
    end = time.monotonic() + DEADLINE
    while True:
        if loop.snapshot().message.startswith("release the drive controls"):
            loop.drive(np.zeros(3), SOURCE, duration=REQUEST_S)  # what an operator does after a fault
        else:
            loop.drive(np.asarray(twist, dtype=float), SOURCE, duration=REQUEST_S)
        if condition():
            return
        if time.monotonic() > end:
            state = loop.snapshot()
            raise AssertionError(
                f"no {what} within {DEADLINE} s; phase {state.phase.value}, message {state.message!r}, "
                f"link events {[(e.link.value, e.message) for e in loop._backend.history()[-4:]]}"
            )
        time.sleep(POLL_S)  # the operator's repeat rate, not synchronisation


def on_circle(pose, centre, radius: float) -> float:
    return abs(math.hypot(pose[0] - centre[0], pose[1] - centre[1]) - radius)


def test_status_says_how_each_path_steers(rig):
    expected = {"twist": SteeringCommand.BODY_TWIST, "servos": SteeringCommand.JOINT_GOALS}[rig.path]
    assert rig.backend.status().steering is expected


def test_symmetric_arc_turns_left_about_its_icr(rig, kit):
    loop = rig.start("symmetric_ackermann")
    track = kit.Track(rig.emulator)
    drive_until(loop, ARC, lambda: track.sample().pose[2] > 0.6, "0.6 rad along the arc")
    end = track.snaps[-1].pose
    assert end[1] > 0.0  # to the left
    assert all(on_circle(s.pose, (0.0, ARC_RADIUS), ARC_RADIUS) < PATH_TOL for s in track.snaps)
    assert end[2] == pytest.approx(math.atan2(end[0], ARC_RADIUS - end[1]), abs=HEADING_TOL)


def test_parallel_crab_goes_at_20_degrees_without_turning(rig, kit):
    loop = rig.start("parallel")
    track = kit.Track(rig.emulator)
    drive_until(loop, CRAB, lambda: math.hypot(*track.sample().pose[:2]) > 0.3, "0.3 m of crab")
    x, y, yaw = track.snaps[-1].pose
    assert math.atan2(y, x) == pytest.approx(CRAB_HEADING, abs=HEADING_TOL)
    assert abs(yaw) < HEADING_TOL


def test_in_place_rotation_turns_on_the_spot(rig, kit):
    loop = rig.start("in_place")
    track = kit.Track(rig.emulator)
    drive_until(loop, SPIN, lambda: track.sample().pose[2] > 0.8, "0.8 rad of rotation")
    assert all(math.hypot(*s.pose[:2]) < PATH_TOL for s in track.snaps)


def test_mode_switch_ramps_down_stops_switches_then_turns_in_place(rig, kit):
    emulator, backend = rig.emulator, rig.backend
    loop = rig.start("symmetric_ackermann")
    track = kit.Track(emulator)
    full = solve("symmetric_ackermann", ARC, GEOMETRY)
    def on_the_arc() -> bool:
        snap = track.sample()
        return np.allclose(snap.twist, ARC, atol=1e-3) and snap.pose[2] > 0.1

    drive_until(loop, ARC, on_the_arc, "full speed on the arc")
    switched_at = time.monotonic()
    loop.set_mode("in_place", SOURCE)
    # Same key held: in-place mode projects it onto a pure rotation at the same yaw rate.
    def spinning() -> bool:
        snap = track.sample()
        return loop.snapshot().phase is Phase.DRIVE and abs(snap.twist[0]) < 1e-6 and snap.twist[2] > 0.1

    drive_until(loop, ARC, spinning, "rotation in place")
    spin_start = track.snaps[-1].pose
    drive_until(loop, ARC, lambda: track.sample().pose[2] > spin_start[2] + 0.3, "0.3 rad turned in place")
    assert math.hypot(track.snaps[-1].pose[0] - spin_start[0], track.snaps[-1].pose[1] - spin_start[1]) < 1e-6

    if rig.path == "twist":
        # The cmd_vel log: the ramp down in the old mode, zeros, the call (rover stopped), in-place motion.
        call = next(c for c in emulator.mode_calls() if c.requested == "in_place_rotation")
        assert call.flag and max(map(abs, call.wheel_speed)) < backend.config.mode_service.stopped_wheel_rate
        assert all(max(map(abs, c.wheel_speed)) < 0.05 for c in emulator.mode_calls())  # never while moving
        sent = [(r.delivered, kit.twist_of(r.msg)) for r in emulator.commands() if r.ingress > switched_at]
        before = [t for when, t in sent if when < call.t]
        after = [t for when, t in sent if when > call.t]
        ramp = [t for t in before if np.any(t)]
        direction = ARC / np.linalg.norm(ARC)
        assert all(np.allclose(t / np.linalg.norm(t), direction) for t in ramp)  # all in the old mode
        speeds = [float(np.linalg.norm(t)) for t in ramp]
        assert any(0.0 < s < np.linalg.norm(ARC) - 1e-6 for s in speeds)  # the deceleration reached the rover
        assert speeds == sorted(speeds, reverse=True)  # and only slowed down
        assert before and not np.any(before[-1])  # zeros right before the call
        motion = [t for t in after if np.any(t)]
        assert motion and all(t[0] == 0.0 and t[1] == 0.0 and t[2] > 0.0 for t in motion)  # in place only
    else:
        # The servo log: the old goals ramp down with their steering held, the wheels turn on the
        # spot to the in-place angles, then roll.
        spin = solve("in_place", np.array([0.0, 0.0, 0.2]), GEOMETRY).steer[0]
        goals = [g for g in emulator.servo_goals("client") if g.t > switched_at]
        old = [g for g in goals if np.allclose(g.steer, full.steer[0])]
        new = [g for g in goals if np.allclose(g.steer, spin)]
        assert old and new and old[-1].t < new[0].t
        ramp = [float(np.max(np.abs(g.wheel_speed))) for g in old]
        assert any(0.0 < s < float(np.max(np.abs(full.wheel_speed[0]))) - 1e-6 for s in ramp)
        assert ramp == sorted(ramp, reverse=True)
        assert not any(new[0].wheel_speed)  # the new steering starts with the wheels stopped
        resteer_end = next(g.t for g in new if any(g.wheel_speed))
        resteer = [s for s in track.snaps if new[0].t < s.stepped_at < resteer_end]
        assert resteer and not any(s.moving for s in resteer)  # turned its wheels without moving
        assert emulator.commands() == [] and emulator.mode_calls() == []
