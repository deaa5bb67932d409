"""ROS message conversion: the authors' joint names, order and signs -> FL, FR, RL, RR; time and
type spellings of both ROS generations; malformed messages refused whole."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rover_link.config import JointsConfig
from rover_link.messages import (
    JointMap,
    MessageError,
    parse_odometry,
    parse_pose_stamped,
    parse_servo_goals,
    quaternion_to_rpy,
    same_type,
    sec_to_time,
    servo_goals_msg,
    time_to_sec,
    twist_stamped_msg,
)

# What the authors' rover publishes: motor order BR, FR, BL, FL, right-side drive joints inverted.
AUTHORS_ORDER = ["br", "fr", "bl", "fl"]
OURS = {"fl": 0, "fr": 1, "bl": 2, "br": 3}


def authors_joint_states(steer, wheel_angle, wheel_rate, stamp=None) -> dict:
    names, position, velocity = [], [], []
    for wheel in AUTHORS_ORDER:
        i = OURS[wheel]
        sign = -1.0 if wheel in ("fr", "br") else 1.0
        names += [f"Archimede_{wheel}_drive_joint", f"Archimede_{wheel}_steer_joint"]
        position += [sign * wheel_angle[i], steer[i]]
        velocity += [sign * wheel_rate[i], 0.0]
    return {
        "header": {"stamp": stamp or {"secs": 12, "nsecs": 500_000_000}, "frame_id": ""},
        "name": names,
        "position": position,
        "velocity": velocity,
        "effort": [],
    }


@pytest.fixture
def joints() -> JointMap:
    return JointMap(JointsConfig().wheels)


def test_authors_order_and_signs_become_fl_fr_rl_rr(joints):
    steer = [0.3, 0.2, -0.3, -0.2]
    angle = [1.0, 2.0, 3.0, 4.0]
    rate = [0.5, 0.6, 0.7, 0.8]
    sample = joints.parse(authors_joint_states(steer, angle, rate))
    assert sample.stamp == pytest.approx(12.5)
    assert sample.steer.tolist() == steer
    assert sample.wheel_angle.tolist() == angle
    assert sample.wheel_rate.tolist() == rate


def test_steer_offset_and_sign_convert_both_ways():
    fl = {**JointsConfig().fl.model_dump(), "steer_sign": -1, "steer_offset_rad": 0.1}
    cfg = JointsConfig.model_validate({"fl": fl})
    joints = JointMap(cfg.wheels)
    sample = joints.parse(authors_joint_states([0.3, 0, 0, 0], [0] * 4, [0] * 4))
    assert sample.steer[0] == pytest.approx(-0.3 + 0.1)
    assert joints.steer_to_rover(sample.steer)[0] == pytest.approx(0.3)
    assert joints.drive_to_rover(np.array([1.0, 1.0, 1.0, 1.0])).tolist() == [1.0, -1.0, 1.0, -1.0]


def test_missing_velocities_give_no_rates(joints):
    msg = authors_joint_states([0] * 4, [0] * 4, [0] * 4)
    msg["velocity"] = []
    assert joints.parse(msg).wheel_rate is None


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda m: m["position"].__setitem__(1, math.nan), "non-finite"),
        (lambda m: m["position"].pop(), "values for 8 joint names"),
        (lambda m: m["name"].__setitem__(0, "Archimede_br_wheel_joint"), "missing from joint_states"),
        (lambda m: m["name"].__setitem__(0, m["name"][2]), "repeat"),
        (lambda m: m["position"].__setitem__(0, "1.0"), "number"),
        (lambda m: m.__setitem__("header", {"stamp": {"sec": 1.5}}), "integers"),
        (lambda m: m.__setitem__("header", {}), "header.stamp"),
    ],
)
def test_malformed_joint_states_are_refused(joints, change, needle):
    msg = authors_joint_states([0] * 4, [0] * 4, [0] * 4)
    change(msg)
    with pytest.raises(MessageError, match=needle):
        joints.parse(msg)


def test_both_time_spellings_parse_and_format():
    assert time_to_sec({"secs": 3, "nsecs": 250_000_000}) == pytest.approx(3.25)
    assert time_to_sec({"sec": 3, "nanosec": 250_000_000}) == pytest.approx(3.25)
    assert sec_to_time(3.25, 1) == {"secs": 3, "nsecs": 250_000_000}
    assert sec_to_time(3.25, 2) == {"sec": 3, "nanosec": 250_000_000}
    with pytest.raises(MessageError, match="neither"):
        time_to_sec({"seconds": 3})
    with pytest.raises(ValueError, match="finite"):
        sec_to_time(math.inf, 1)
    assert "seq" in twist_stamped_msg(np.zeros(3), 1.0, "base_link", 1)["header"]
    assert "seq" not in twist_stamped_msg(np.zeros(3), 1.0, "base_link", 2)["header"]


def test_type_spellings_compare_equal():
    assert same_type("geometry_msgs/Twist", "geometry_msgs/msg/Twist")
    assert same_type("robot4ws_msgs/kinematic_mode", "robot4ws_msgs/srv/kinematic_mode")
    assert not same_type("geometry_msgs/Twist", "geometry_msgs/TwistStamped")
    with pytest.raises(ValueError, match="pkg/Type"):
        same_type("Twist", "geometry_msgs/Twist")


def test_quaternion_yaw_pitch_roll():
    half = math.radians(30) / 2
    s, c = math.sin(half), math.cos(half)
    assert quaternion_to_rpy(np.array([0, 0, s, c])) == pytest.approx((0, 0, math.radians(30)))
    assert quaternion_to_rpy(np.array([s, 0, 0, c])) == pytest.approx((math.radians(30), 0, 0))
    with pytest.raises(MessageError, match="zero length"):
        quaternion_to_rpy(np.zeros(4))


def _old_quaternion_to_rpy(q: np.ndarray) -> tuple[float, float, float]:
    """Oracle: the link's own formula before it used kinematics.rotations, (x, y, z, w) in."""
    x, y, z, w = q / np.linalg.norm(q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def test_quaternion_to_rpy_on_random_quaternions_matches_the_old_formula():
    rng = np.random.default_rng(11)
    for q in rng.normal(size=(500, 4)) * rng.uniform(0.01, 10.0, size=(500, 1)):
        # The length is now taken with math rather than numpy: equal to a few ulp, not to the bit.
        assert quaternion_to_rpy(q) == pytest.approx(_old_quaternion_to_rpy(q), rel=1e-12, abs=1e-12)


def test_odometry_and_pose_stamped():
    pose = {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    odom = {
        "header": {"stamp": {"sec": 5, "nanosec": 0}},
        "pose": {"pose": pose},
        "twist": {"twist": {"linear": {"x": 0.1, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.2}}},
    }
    sample = parse_odometry(odom)
    assert (sample.stamp, sample.pose.x, sample.pose.y) == (5.0, 1.0, 2.0)
    assert sample.twist.tolist() == [0.1, 0.0, 0.0, 0.0, 0.0, 0.2]
    stamp, truth = parse_pose_stamped({"header": {"stamp": {"secs": 1, "nsecs": 0}}, "pose": pose})
    assert stamp == 1.0 and truth.yaw == 0.0
    odom["twist"]["twist"]["linear"]["x"] = math.inf
    with pytest.raises(MessageError, match="non-finite"):
        parse_odometry(odom)


def test_servo_goals_go_out_in_motor_order_br_fr_bl_fl_with_our_signs():
    steer = np.array([0.1, 0.2, -0.3, -0.4])  # FL, FR, RL, RR [rad]
    speed = np.array([1.0, 2.0, 3.0, 4.0])  # [rad/s], positive along the steering direction
    msg = servo_goals_msg(steer, speed, 12.5, "archimede_teleop", 1)
    # One..Four: wheel speeds BR, FR, BL, FL; Five..Eight: steering BR, FR, BL, FL; no sign change.
    assert [msg[f"{n}_Primary"] for n in ("One", "Two", "Three", "Four")] == [4.0, 2.0, 3.0, 1.0]
    assert [msg[f"{n}_Primary"] for n in ("Five", "Six", "Seven", "Eight")] == [-0.4, 0.2, -0.3, 0.1]
    assert all(v == 0.0 for k, v in msg.items() if k.endswith("_Secondary")) and len(msg) == 17
    assert msg["header"]["stamp"] == {"secs": 12, "nsecs": 500_000_000}
    assert msg["header"]["frame_id"] == "archimede_teleop"
    sample = parse_servo_goals(msg)
    assert np.array_equal(sample.steer, steer) and np.array_equal(sample.wheel_speed, speed)
    assert sample.frame_id == "archimede_teleop" and sample.stamp == 12.5


def test_servo_goals_refuse_wrong_shapes_and_malformed_messages():
    with pytest.raises(ValueError, match="4 values"):
        servo_goals_msg(np.zeros(3), np.zeros(4), 0.0, "x", 2)
    msg = servo_goals_msg(np.zeros(4), np.zeros(4), 0.0, "x", 2)
    assert set(msg["header"]["stamp"]) == {"sec", "nanosec"}
    del msg["Six_Primary"]
    with pytest.raises(MessageError, match="Six_Primary"):
        parse_servo_goals(msg)
