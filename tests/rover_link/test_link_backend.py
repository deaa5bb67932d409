"""RoverLinkBackend against the emulator: states, arming, modes, e-stop, telemetry conversion."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from backend.interface import LinkState, WheelCommand
from kinematics import DRIVE_MODES
from rover_link import ArmRefused, RoverLinkBackend, RoverLinkConfig

ESTOP = "/Archimede/estop"


def command(twist, mode="general_ackermann", stamp=None, steer=None, speed=None) -> WheelCommand:
    return WheelCommand(
        steer=np.zeros(4) if steer is None else steer,
        wheel_speed=np.zeros(4) if speed is None else speed,
        twist=twist,
        mode=mode,
        stamp=time.monotonic() if stamp is None else stamp,
    )


def test_connects_disarmed_and_sends_nothing_until_armed(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.wait_link(backend, LinkState.CONNECTED)
    status = backend.status()
    assert status.healthy and not status.armed and status.requires_arming
    states = [e.link for e in backend.history()][:3]
    assert states == [LinkState.DISCONNECTED, LinkState.CONNECTING, LinkState.CONNECTED]
    with kit.Driver(backend):
        kit.wait_telemetry(emulator, 10)
    assert emulator.commands() == []
    assert not emulator.rover().moving


def test_arm_before_connecting_is_refused_with_the_reason(emulator, make_backend):
    backend = make_backend(emulator, start=False)
    with pytest.raises(ArmRefused, match="DISCONNECTED"):
        backend.arm()


def test_armed_twist_reaches_the_rover_after_the_mode_is_confirmed(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend, twist=(0.2, 0.0, 0.1), mode="symmetric_ackermann"):
        kit.wait_rover_moving(emulator)
    calls = emulator.received("call_service", "kinematic_mode")
    assert [c.msg for c in calls] == [{"requested_kinematic_mode": "symmetric_ackermann"}]
    first_motion = kit.moving_commands(emulator)[0]
    assert first_motion.delivered > calls[0].delivered  # zeros until the rover confirmed the mode
    assert np.allclose(kit.twist_of(first_motion.msg), (0.2, 0.0, 0.1))
    assert emulator.rover().mode == "symmetric_ackermann"
    assert backend.status().diagnostics["mode_confirmed"] == "symmetric_ackermann"


def test_each_mode_change_calls_the_service_with_the_rovers_name(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend, twist=(0.1, 0.0, 0.05), mode=next(iter(DRIVE_MODES))) as driver:
        for name, mode in DRIVE_MODES.items():
            driver.set({"in_place": (0.0, 0.0, 0.2), "lateral": (0.0, 0.1, 0.0)}.get(name, (0.1, 0.0, 0.05)), name)
            kit.wait_until(lambda mode=mode: emulator.rover().mode == mode.ros_name, what=f"rover in {mode.ros_name}")
    names = [c.msg["requested_kinematic_mode"] for c in emulator.received("call_service")]
    assert names == [m.ros_name for m in DRIVE_MODES.values()]


def test_refused_mode_keeps_zeros_and_says_why(emulator, make_backend, kit):
    backend = make_backend(emulator, mode_service={"names": {"general_ackermann": "warp_drive"}})
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_until(lambda: backend.status().diagnostics["mode_error"], what="a mode error")
        kit.wait_telemetry(emulator, 5)
    status = backend.status()
    assert not status.healthy and "warp_drive" in status.message
    assert kit.moving_commands(emulator) == []


def test_old_non_finite_and_pre_arming_commands_send_zeros(emulator, make_backend, kit):
    # The limit under test, at its default; a command only ages, so no stall makes one younger.
    backend = make_backend(emulator, mode_service={"enabled": False}, safety={"command_max_age_s": 0.3})
    kit.wait_link(backend, LinkState.CONNECTED)
    backend.send(command((0.3, 0.0, 0.0)))  # made before arming: must never move the rover
    backend.arm()
    armed_at = time.monotonic()
    kit.wait_until(lambda: "older than the arming" in (backend.status().diagnostics["refusal"] or ""), what="pre-arming")
    kit.wait_until(lambda: len(emulator.commands()) >= 3, what="zeros while the command predates arming")
    kit.fresh_telemetry(backend, after=armed_at + 0.4)  # let the arming age past command_max_age_s
    backend.send(command((0.3, 0.0, 0.0), stamp=time.monotonic() - 0.35))  # after arming, but too old
    kit.wait_until(lambda: "s old >" in (backend.status().diagnostics["refusal"] or ""), what="old-command refusal")
    backend.send(command((math.nan, 0.0, 0.0)))
    kit.wait_until(lambda: backend.status().diagnostics["refusal"] == "non-finite command", what="non-finite refusal")
    assert kit.moving_commands(emulator) == []
    assert backend.status().diagnostics["zeros_sent"] >= 3


def test_unknown_mode_raises_and_stops(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with pytest.raises(ValueError, match="unknown drive mode 'warp'"):
        backend.send(command((0.2, 0.0, 0.0), mode="warp"))
    kit.wait_until(lambda: backend.status().diagnostics["refusal"] == "no command", what="no command after the bad one")


def test_disarm_sends_a_zero_burst_then_nothing(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        backend.disarm()
        kit.wait_until(lambda: not backend.status().armed, what="disarmed")
        kit.wait_rover_stopped(emulator)
        count = len(emulator.commands())
        kit.wait_telemetry(emulator, 10)
        assert len(emulator.commands()) == count
    last = emulator.commands()[-5:]
    assert all(not np.any(kit.twist_of(r.msg)) for r in last)


def test_stop_bursts_zeros_and_forgets_the_command(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
    backend.stop()
    kit.wait_rover_stopped(emulator)
    assert backend.status().armed  # stop is not disarm
    kit.wait_until(lambda: backend.status().diagnostics["refusal"] == "no command", what="the command forgotten")
    assert backend.status().diagnostics["zero_bursts"] >= 1


def test_estop_latches_publishes_the_topic_and_refuses_arming(make_emulator, make_backend, kit):
    emulator = make_emulator(estop_topic=ESTOP)
    backend = make_backend(emulator, estop={"topic": ESTOP})
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        backend.estop()
        kit.wait_until(lambda: emulator.rover().estopped, what="the rover's e-stop")
        kit.wait_rover_stopped(emulator)
        with pytest.raises(ArmRefused, match="e-stop"):
            backend.arm()
        kit.wait_telemetry(emulator, 5)
        estopped_at = emulator.received("publish", ESTOP)[0].delivered
        assert all(not np.any(kit.twist_of(r.msg)) for r in emulator.commands() if r.delivered > estopped_at)
        backend.release_estop()
        kit.wait_until(lambda: not emulator.rover().estopped, what="e-stop released on the rover")
        assert not backend.status().armed  # release does not arm
        backend.arm()
        kit.wait_rover_moving(emulator)
    flags = [r.msg["data"] for r in emulator.received("publish", ESTOP)]
    assert flags[:5] == [True] * 5 and flags[-1] is False


def test_telemetry_is_in_the_projects_order_and_signs(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend, twist=(0.15, 0.0, 0.2), mode="general_ackermann"):
        kit.wait_until(lambda: emulator.rover().wheel_angle[0] > 0.5, what="wheels turning")
        truth = emulator.rover()
        telemetry = kit.fresh_telemetry(backend, after=truth.t)
    assert np.allclose(telemetry.steer, truth.steer, atol=1e-9)
    assert np.allclose(telemetry.wheel_rate, truth.wheel_speed, atol=1e-9)
    assert np.all(telemetry.wheel_rate > 0)  # every wheel rolls forward in the project's convention
    assert telemetry.steer[0] > 0 and telemetry.steer[2] < 0  # left turn: front toes left, rear right
    assert telemetry.rover_odometry is not None and telemetry.rover_odometry[0] > 0
    assert telemetry.truth_pose is None  # no motion capture configured


def test_mocap_truth_and_rebased_rover_odometry(make_emulator, make_backend, kit):
    emulator = make_emulator(mocap_topic="/mocap/archimede/pose")
    emulator.set_rover_pose(1.0, 2.0, 0.5)
    backend = make_backend(emulator, mocap={"topic": "/mocap/archimede/pose", "type": "geometry_msgs/PoseStamped"})
    kit.wait_link(backend, LinkState.CONNECTED)
    telemetry = kit.wait_until(
        lambda: (t := backend.latest()) is not None and t.truth_pose is not None and t.rover_odometry is not None and t,
        what="truth and rover odometry",
    )
    assert (telemetry.truth_pose.x, telemetry.truth_pose.y) == pytest.approx((1.0, 2.0))
    assert telemetry.truth_pose.yaw == pytest.approx(0.5)
    assert telemetry.rover_odometry == pytest.approx((1.0, 2.0, 0.5))
    backend.reset((0.0, 0.0, 0.0))
    after = time.monotonic()
    telemetry = kit.fresh_telemetry(backend, after=after)
    assert telemetry.rover_odometry == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert telemetry.truth_pose.x == pytest.approx(1.0)  # a real rover does not teleport


@pytest.mark.parametrize("ros_version", [1, 2])
def test_stamped_commands_in_either_ros_generation(make_emulator, make_backend, kit, ros_version):
    spell = "geometry_msgs/msg/TwistStamped" if ros_version == 2 else "geometry_msgs/TwistStamped"
    emulator = make_emulator(ros_version=ros_version, cmd_vel_type=spell)
    backend = make_backend(
        emulator,
        ros_version=ros_version,
        command={"stamped": True, "stamped_type": spell},
        joint_states={"type": "sensor_msgs/msg/JointState" if ros_version == 2 else "sensor_msgs/JointState"},
    )
    kit.connect_and_arm(backend)
    with kit.Driver(backend, twist=(0.2, 0.0, 0.0)):
        kit.wait_rover_moving(emulator)
    stamp = kit.moving_commands(emulator)[-1].msg["header"]["stamp"]
    assert set(stamp) == ({"secs", "nsecs"} if ros_version == 1 else {"sec", "nanosec"})
    assert all(u.accepted for u in emulator.command_uses())
    assert emulator.statuses() == []


def test_rover_refusing_the_command_type_is_unhealthy_and_never_moves(emulator, make_backend, kit):
    backend = make_backend(emulator, command={"type": "geometry_msgs/TwistStamped"})
    kit.wait_until(lambda: backend.status().diagnostics["command_refused"], what="the refusal")
    status = backend.status()
    assert not status.healthy and "already established with type geometry_msgs/Twist" in status.message
    with pytest.raises(ArmRefused, match="refuses"):
        backend.arm()
    assert emulator.command_uses() == []


def test_refused_subscription_is_reported_and_the_link_given_up(emulator, make_backend, kit):
    backend = make_backend(emulator, joint_states={"topic": "/Archimede/joint_states", "type": "sensor_msgs/Imu"})
    event = kit.wait_history(backend, LinkState.LOST, after=0.0)
    assert "no valid telemetry" in event.message and "Unable to import msg class Imu" in event.message


def test_close_sends_zeros_unadvertises_and_is_idempotent(emulator, make_backend, kit):
    backend = make_backend(emulator)
    kit.connect_and_arm(backend)
    with kit.Driver(backend):
        kit.wait_rover_moving(emulator)
        backend.close()
    assert backend.status().link is LinkState.DISCONNECTED
    assert emulator.received("unadvertise", "/Archimede/cmd_vel")
    assert not np.any(kit.twist_of(emulator.commands()[-1].msg))
    kit.wait_until(lambda: emulator.connections() == 0, what="the socket closed")
    # An orderly close (everything sent was meant to arrive), as the emulator's socket saw it.
    endings = kit.wait_until(lambda: [e.how for e in emulator.link.client_endings()], what="the connection ending")
    assert endings == ["eof"]
    backend.close()


def test_from_args_builds_the_cli_backend(tmp_path):
    path = tmp_path / "rover.toml"
    path.write_text('[command]\nrate_hz = 10\n')
    backend = RoverLinkBackend.from_args(url="ws://127.0.0.1:9", config_path=path)
    assert backend.config.url == "ws://127.0.0.1:9" and backend.config.command.rate_hz == 10
    assert RoverLinkBackend(RoverLinkConfig(), url="ws://127.0.0.1:8").config.url == "ws://127.0.0.1:8"
