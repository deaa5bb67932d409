"""The two ways of steering the Archimede, link and emulator, with WheelCommands handed to the
link directly (the control loop's side is in test_control_loop_paths.py).

twist path: the onboard kinematics node steers, homes the steering on zero twists, so a re-steer
creeps; a mode switch ramps down, stops, calls kinematic_mode, then moves in the new mode.
servo path: the app's own goals on cmd_vel_motors, steering held on every refusal, no twist and
no mode service, and a running onboard node is refused. Plus the emulator's servo model.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from backend.interface import LinkState, SteeringCommand, WheelCommand
from devtools.rover_emulator.emulator import EmulatorConfig, RosbridgeEmulator
from devtools.rover_emulator.emulator import _Bridge as Bridge
from devtools.rover_emulator.rover import FakeRover, OnboardKinematics, Servos
from kinematics import RoverGeometry, solve
from rover_link import ArmRefused

GEOMETRY = RoverGeometry.archimede()
#: The app's steering tolerance: a re-steer is done when every wheel is this close [rad].
STEER_TOLERANCE = 0.03
#: A re-steer of a twist-steered rover creeps at this fraction of the target twist.
CREEP = 0.1
#: Symmetric Ackermann left arc: ICR (0, 1 m) in the body frame.
ARC = np.array([0.2, 0.0, 0.2])
ARC_RADIUS = 1.0
#: Loose geometric tolerance on the rover's true path [m].
PATH_TOL = 0.03
SERVOS = {"command": {"path": "servos"}}


def steered(telemetry, goal: np.ndarray, tol: float = STEER_TOLERANCE) -> bool:
    return telemetry is not None and float(np.max(np.abs(telemetry.steer - goal))) <= tol


def on_circle(pose, centre, radius: float) -> float:
    """Distance of pose (x, y, yaw) from the circle [m]."""
    return abs(math.hypot(pose[0] - centre[0], pose[1] - centre[1]) - radius)


def servo_goals_of(msg) -> tuple[np.ndarray, np.ndarray]:
    """(steer, speed) FL, FR, RL, RR of a Dynamixel_parameters1 the link sent (motor order BR, FR, BL, FL)."""
    speed = [msg[f"{n}_Primary"] for n in ("Four", "Two", "Three", "One")]
    steer = [msg[f"{n}_Primary"] for n in ("Eight", "Six", "Seven", "Five")]
    return np.array(steer), np.array(speed)


# ---- the emulator's model -------------------------------------------------------------------


def test_servos_slew_at_the_rate_limit_and_stop_on_timeout_and_estop():
    limits = GEOMETRY.steer_limits
    servos = Servos(steer_rate=4.8, wheel_accel=None, timeout_s=0.5, limits=limits)
    servos.command(np.array([1.0, 1.0, -1.0, -1.0]), np.full(4, 2.0), t=0.0)
    servos.step(now=0.05, dt=0.05, halted=False)
    assert servos.steer == pytest.approx([0.24, 0.24, -0.24, -0.24])  # 4.8 rad/s for 0.05 s, not a jump
    assert servos.steer_velocity == pytest.approx([4.8, 4.8, -4.8, -4.8])
    assert servos.speed == pytest.approx([2.0] * 4)
    for k in range(2, 6):
        servos.step(now=0.05 * k, dt=0.05, halted=False)
    # Clamped into each wheel's range: FL and RR stop at +33.66 deg / -92 deg ... as the limits say.
    assert servos.steer == pytest.approx(np.clip([1.0, 1.0, -1.0, -1.0], limits[:, 0], limits[:, 1]))
    servos.step(now=0.6, dt=0.3, halted=False)
    assert not servos.speed.any()  # goals 0.6 s old: wheels stopped, steering held
    held = servos.steer.copy()
    servos.command(np.zeros(4), np.full(4, 1.0), t=0.6)
    servos.step(now=0.65, dt=0.05, halted=True)
    assert not servos.speed.any() and np.array_equal(servos.steer, held)  # e-stop: nothing moves


def test_servos_accelerate_the_wheels_at_their_limit():
    servos = Servos(steer_rate=4.8, wheel_accel=2.0, timeout_s=0.5, limits=GEOMETRY.steer_limits)
    servos.command(np.zeros(4), np.full(4, 1.0), t=0.0)
    servos.step(now=0.1, dt=0.1, halted=False)
    assert servos.speed == pytest.approx([0.2] * 4)


@pytest.mark.parametrize(
    ("mode", "homed"), [("symmetric_ackermann", True), ("parallel_ackermann", True), ("in_place_rotation", False)]
)
def test_onboard_node_homes_the_steering_on_a_zero_twist_except_in_place(mode, homed):
    node = OnboardKinematics(GEOMETRY, mode)
    twist = {"parallel_ackermann": [0.2, 0.07, 0.0], "in_place_rotation": [0.0, 0.0, 0.3]}.get(mode, ARC.tolist())
    node.update(np.array(twist))
    moving = node.steer_goal.copy()
    assert np.any(moving) and np.any(node.speed_goal)
    node.update(np.zeros(3))
    assert not node.speed_goal.any()
    if homed:
        assert not node.steer_goal.any()  # the authors' homing: a pause re-steers to 0
    else:
        assert node.steer_goal == pytest.approx(moving)  # in-place angles kept


def test_the_body_moves_by_the_actual_steering_not_the_goal():
    emulator = RosbridgeEmulator(EmulatorConfig(onboard_kinematics=False))  # not started: the model alone
    rover = FakeRover(emulator, Bridge(emulator))
    crab = math.radians(20.0)
    rover.servos.command(np.full(4, crab), np.full(4, 2.0), t=0.0)
    rover.step(now=0.01, dt=0.01)
    heading = math.atan2(rover.twist[1], rover.twist[0])
    assert heading == pytest.approx(4.8 * 0.01, abs=1e-6)  # where the wheels point now, not 20 deg
    # A mis-steered rover (one wheel off) turns: the least-squares body twist of the actual wheels.
    rover.servos.steer[:] = (0.3, 0.0, 0.0, 0.0)
    rover.servos.steer_goal[:] = rover.servos.steer
    rover.step(now=0.02, dt=0.01)
    assert rover.twist[2] != 0.0 and rover.twist[0] > 0.0


def test_emulated_steering_never_outruns_the_servo_rate(make_emulator, make_backend, kit):
    emulator = make_emulator(onboard_kinematics=False)
    backend = make_backend(emulator, **SERVOS)
    kit.connect_and_arm(backend)
    goal = solve("in_place", np.array([0.0, 0.0, 0.3]), GEOMETRY).steer[0]  # +-58.4 deg, about 1 rad
    track = kit.Track(emulator)
    with kit.Driver(backend, twist=(0.0, 0.0, 0.0), mode="in_place", steer=goal):
        track.until(kit, lambda s: np.allclose(s.steer, goal, atol=1e-9), "the wheels at the in-place angles")
    rate = EmulatorConfig().steer_rate
    for before, after in zip(track.snaps, track.snaps[1:], strict=False):
        step = np.max(np.abs(np.subtract(after.steer, before.steer)))
        assert step <= rate * (after.stepped_at - before.stepped_at) + 1e-9
    assert not any(s.moving for s in track.snaps)  # zero speeds: turned on the spot


# ---- twist path -----------------------------------------------------------------------------------


def test_twist_path_reports_body_twist_steering(emulator, make_backend):
    assert make_backend(emulator, start=False).status().steering is SteeringCommand.BODY_TWIST


def test_zero_twists_home_the_onboard_steering_so_a_resteer_must_creep(emulator, make_backend, kit):
    """The bug behind issue 9: the app's re-steer with zero twists is undone by the node."""
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    goal = solve("symmetric_ackermann", ARC, GEOMETRY).steer[0]
    with kit.Driver(backend, twist=ARC * CREEP, mode="symmetric_ackermann") as driver:
        kit.wait_until(lambda: steered(backend.latest(), goal), what="steered by the creep twist")
        driver.set(np.zeros(3))
        kit.wait_until(lambda: steered(backend.latest(), np.zeros(4), 1e-9), what="homed by zero twists")
    homing = [g for g in emulator.servo_goals("onboard") if not any(g.steer) and not any(g.wheel_speed)]
    assert homing  # the node itself asked for 0


def test_in_place_zero_twists_keep_the_in_place_angles(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    goal = solve("in_place", np.array([0.0, 0.0, 0.3]), GEOMETRY).steer[0]
    with kit.Driver(backend, twist=(0.0, 0.0, 0.03), mode="in_place") as driver:
        kit.wait_until(lambda: steered(backend.latest(), goal, 1e-9), what="in-place angles")
        driver.set(np.zeros(3))
        kit.wait_until(lambda: backend.status().diagnostics["zeros_sent"] >= 10, what="ten zero twists")
        kit.wait_telemetry(emulator, 5)
    assert steered(backend.latest(), goal, 1e-9)


def test_twist_path_resteers_with_a_creep_twist_then_drives_the_arc(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    goal = solve("symmetric_ackermann", ARC, GEOMETRY)
    track = kit.Track(emulator)
    with kit.Driver(backend, twist=ARC * CREEP, mode="symmetric_ackermann") as driver:
        kit.wait_until(lambda: track.sample() and steered(backend.latest(), goal.steer[0]), what="re-steered")
        crept = len(track.snaps)
        driver.set(ARC)
        track.until(kit, lambda s: s.pose[2] > 0.6, "0.6 rad along the arc")
    # No driving off: at creep speed while the wheels turn (mis-steered wheels mid-slew give a
    # least-squares speed a little off the creep, never near the target's).
    creep_speed = math.hypot(*ARC[:2]) * CREEP
    assert max(math.hypot(*s.twist[:2]) for s in track.snaps[:crept]) <= 1.5 * creep_speed
    end = track.snaps[-1].pose
    assert on_circle(end, (0.0, ARC_RADIUS), ARC_RADIUS) < PATH_TOL
    assert all(on_circle(s.pose, (0.0, ARC_RADIUS), ARC_RADIUS) < PATH_TOL for s in track.snaps)
    assert end[2] == pytest.approx(math.atan2(end[0], ARC_RADIUS - end[1]), abs=0.05)  # heading along the arc


def test_mode_switch_ramps_down_stops_calls_the_service_then_moves_in_the_new_mode(make_emulator, make_backend, kit):
    # Wheels that take time to stop, so a service call while moving would show.
    emulator = make_emulator(wheel_accel=3.0)
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    ramp = (1.0, 0.75, 0.5, 0.25)
    with kit.Driver(backend, twist=ARC, mode="symmetric_ackermann") as driver:
        kit.wait_until(
            lambda: (r := emulator.rover()).moving and np.allclose(r.wheel_speed, r.speed_goal), what="full speed"
        )
        for scale in ramp[1:]:  # the old mode's deceleration, as the control loop sends it
            driver.set(ARC * scale)
            kit.wait_until(
                lambda scale=scale: np.allclose(kit.twist_of(emulator.commands()[-1].msg), ARC * scale),
                what=f"ramp {scale}",
            )
        at_switch = emulator.rover()
        driver.set((0.0, 0.0, 0.3), mode="in_place")  # the first goals of the new mode, rover still rolling
        kit.wait_until(lambda: emulator.rover().twist[2] > 0.2 and emulator.rover().mode == "in_place_rotation",
                       what="turning in place")
    call = next(c for c in emulator.mode_calls() if c.requested == "in_place_rotation")
    assert call.flag and max(map(abs, call.wheel_speed)) < backend.config.mode_service.stopped_wheel_rate
    assert all(max(map(abs, c.wheel_speed)) < 0.05 for c in emulator.mode_calls())  # never while moving
    commands = emulator.commands()
    before = [kit.twist_of(r.msg) for r in commands if r.delivered < call.t]
    after = [kit.twist_of(r.msg) for r in commands if r.delivered > call.t]
    motion = [t for t in before if np.any(t)]
    seen = [s for s in ramp if any(np.allclose(t, ARC * s) for t in motion)]
    assert seen == list(ramp)  # the ramp down reached the rover ...
    assert all(np.allclose(t / np.linalg.norm(t), ARC / np.linalg.norm(ARC)) for t in motion)  # ... in the old mode
    last_motion = max(i for i, t in enumerate(before) if np.any(t))
    assert last_motion < len(before) - 1 and not any(np.any(t) for t in before[last_motion + 1 :])  # then zeros
    new_motion = [t for t in after if np.any(t)]
    assert new_motion and all(t[0] == 0.0 and t[1] == 0.0 and t[2] > 0.0 for t in new_motion)  # only in-place
    # The rover was still rolling when the new mode's first command came: the link waited.
    assert max(map(abs, at_switch.wheel_speed)) > 0.2


# ---- servo path -----------------------------------------------------------------------------------


def test_servo_path_resteers_on_the_spot_then_drives_the_arc_with_the_apps_goals(make_emulator, make_backend, kit):
    emulator = make_emulator(onboard_kinematics=False)
    backend = make_backend(emulator, **SERVOS)
    assert backend.status().steering is SteeringCommand.JOINT_GOALS
    kit.connect_and_arm(backend)
    goal = solve("symmetric_ackermann", ARC, GEOMETRY)
    steer, speed = goal.steer[0], goal.wheel_speed[0]
    track = kit.Track(emulator)
    with kit.Driver(backend, twist=np.zeros(3), mode="symmetric_ackermann", steer=steer) as driver:
        kit.wait_until(lambda: track.sample() and steered(backend.latest(), steer), what="re-steered")
        resteer = list(track.snaps)
        driver.set(ARC, steer=steer, speed=speed)
        track.until(kit, lambda s: s.pose[2] > 0.6, "0.6 rad along the arc")
    assert not any(s.moving for s in resteer)  # zero speeds: the wheels turned on the spot
    end = track.snaps[-1].pose
    assert all(on_circle(s.pose, (0.0, ARC_RADIUS), ARC_RADIUS) < PATH_TOL for s in track.snaps)
    assert end[2] == pytest.approx(math.atan2(end[0], ARC_RADIUS - end[1]), abs=0.05)
    assert emulator.commands() == [] and emulator.received("call_service") == []  # no twist, no mode service
    sent = [servo_goals_of(r.msg) for r in emulator.servo_commands()]
    assert any(np.allclose(s, steer) and np.allclose(w, speed) for s, w in sent)  # motor order undone exactly
    assert backend.status().diagnostics["mode_confirmed"] is None


def test_servo_path_holds_the_measured_steering_whenever_it_refuses_motion(make_emulator, make_backend, kit):
    emulator = make_emulator(onboard_kinematics=False, estop_topic="/Archimede/estop")
    backend = make_backend(emulator, estop={"topic": "/Archimede/estop"}, **SERVOS)
    kit.connect_and_arm(backend)
    crab = solve("parallel", np.array([0.2, 0.2 * math.tan(math.radians(20.0)), 0.0]), GEOMETRY)
    with kit.Driver(backend, twist=crab.twist[0], mode="parallel", steer=crab.steer[0], speed=crab.wheel_speed[0]):
        kit.wait_until(lambda: steered(backend.latest(), crab.steer[0], 1e-9) and emulator.rover().moving, what="crab")
        crabbing_at = time.monotonic()
    # The command stops coming: refused as too old, zero speeds, steering held where it is.
    kit.wait_until(lambda: "s old >" in (backend.status().diagnostics["refusal"] or ""), what="the stale refusal")
    kit.wait_rover_stopped(emulator)
    backend.send(WheelCommand(crab.steer[0], crab.wheel_speed[0], crab.twist[0], "parallel", math.nan))
    kit.wait_until(lambda: backend.status().diagnostics["refusal"] == "non-finite command", what="the non-finite refusal")
    backend.estop()
    kit.wait_until(lambda: emulator.rover().estopped, what="the rover's e-stop")
    kit.wait_telemetry(emulator, 3)
    refused = [r for r in emulator.servo_commands() if r.ingress > crabbing_at and not any(servo_goals_of(r.msg)[1])]
    assert len(refused) >= backend.config.estop.burst
    for record in refused:
        steer, _ = servo_goals_of(record.msg)
        assert np.allclose(steer, crab.steer[0], atol=1e-6)  # held, never homed to 0
    assert np.allclose(emulator.rover().steer, crab.steer[0])
    assert emulator.commands() == []


def test_servo_path_refuses_to_drive_while_the_onboard_node_publishes(emulator, make_backend, kit):
    backend = make_backend(emulator, **SERVOS)  # the emulator's onboard node runs
    kit.wait_link(backend, LinkState.CONNECTED)  # the telemetry is fine ...
    kit.wait_until(lambda: backend.status().diagnostics["servo_conflict"], what="the conflict")
    status = backend.status()  # ... but someone else commands the servos
    assert not status.healthy and "stop the onboard kinematics node" in status.message
    with pytest.raises(ArmRefused, match="another node publishes servo goals"):
        backend.arm()
    assert backend.status().diagnostics["servo_goals_from_others"] > 0


def test_joint_path_sends_per_joint_goals_in_the_rovers_convention_and_no_twist(emulator, make_backend, kit):
    topics = {
        wheel: {
            "steer_command_topic": f"/Archimede/{wheel}_steer/command",
            "drive_command_topic": f"/Archimede/{wheel}_drive/command",
        }
        for wheel in ("fl", "fr", "rl", "rr")
    }
    backend = make_backend(emulator, command={"path": "joints"}, joints=topics)
    assert backend.status().steering is SteeringCommand.JOINT_GOALS
    kit.connect_and_arm(backend)
    steer, speed = np.array([0.1, 0.2, -0.1, -0.2]), np.array([1.0, 2.0, 3.0, 4.0])
    last_rr_drive = topics["rr"]["drive_command_topic"]

    def goals_sent() -> bool:
        sent = emulator.received("publish", last_rr_drive)
        return bool(sent) and sent[-1].msg["data"] != 0.0

    with kit.Driver(backend, twist=(0.1, 0.0, 0.0), steer=steer, speed=speed):
        kit.wait_until(goals_sent, what="joint goals")
        got_steer = [emulator.received("publish", topics[w]["steer_command_topic"])[-1].msg["data"] for w in topics]
        got_speed = [emulator.received("publish", topics[w]["drive_command_topic"])[-1].msg["data"] for w in topics]
    assert got_steer == pytest.approx(steer.tolist())
    assert got_speed == pytest.approx([1.0, -2.0, 3.0, -4.0])  # right-side drive joints inverted
    assert emulator.commands() == [] and emulator.received("call_service") == []
