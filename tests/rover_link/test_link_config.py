"""RoverLinkConfig: Archimede defaults, file loading, and refusal of unsafe or malformed values."""

from __future__ import annotations

import json

import pytest

from rover_link import EXAMPLE_CONFIG_PATH, RoverLinkConfig, load_config


def test_defaults_describe_the_archimede():
    cfg = RoverLinkConfig()
    command = (cfg.command.topic, cfg.command.type, cfg.command.rate_hz)
    assert command == ("/Archimede/cmd_vel", "geometry_msgs/Twist", 20.0)
    assert (cfg.mode_service.name, cfg.mode_service.type) == ("kinematic_mode", "robot4ws_msgs/kinematic_mode")
    assert (cfg.mode_service.request_field, cfg.mode_service.response_field) == ("requested_kinematic_mode", "flag")
    assert (cfg.odom.topic, cfg.odom.type) == ("/Archimede/odom", "nav_msgs/Odometry")
    assert (cfg.joint_states.topic, cfg.joint_states.type) == ("/Archimede/joint_states", "sensor_msgs/JointState")
    assert [w.steer_joint for w in cfg.joints.wheels] == [
        "Archimede_fl_steer_joint", "Archimede_fr_steer_joint", "Archimede_bl_steer_joint", "Archimede_br_steer_joint"
    ]
    assert [w.drive_sign for w in cfg.joints.wheels] == [1, -1, 1, -1]
    assert (cfg.safety.stale_age_s, cfg.safety.lost_age_s) == (0.5, 1.0)
    assert (cfg.connection.backoff_min_s, cfg.connection.backoff_max_s) == (0.2, 3.0)
    assert cfg.mocap.topic is None and cfg.estop.topic is None
    assert cfg.command.path == "twist"
    assert (cfg.servo_goals.topic, cfg.servo_goals.type) == ("cmd_vel_motors", "robot4ws_msgs/Dynamixel_parameters1")


def test_example_file_is_exactly_the_defaults():
    assert load_config(EXAMPLE_CONFIG_PATH) == RoverLinkConfig()


def test_partial_toml_merges_onto_the_defaults_and_url_overrides(tmp_path):
    path = tmp_path / "rover.toml"
    path.write_text(
        'url = "ws://127.0.0.1:1"\nros_version = 2\n[joints.fr]\nsteer_sign = -1\n'
        '[mocap]\ntopic = "/vrpn/archimede/pose"\n'
    )
    cfg = load_config(path, url="ws://127.0.0.1:9090")
    assert cfg.url == "ws://127.0.0.1:9090" and cfg.ros_version == 2
    assert cfg.joints.fr.steer_sign == -1 and cfg.joints.fr.steer_joint == "Archimede_fr_steer_joint"
    assert cfg.mocap.topic == "/vrpn/archimede/pose" and cfg.mocap.type == "geometry_msgs/PoseStamped"


def test_json_files_load_too(tmp_path):
    path = tmp_path / "rover.json"
    path.write_text(json.dumps({"command": {"stamped": True}, "estop": {"topic": "/Archimede/estop"}}))
    cfg = load_config(path)
    assert cfg.command.effective_type == "geometry_msgs/TwistStamped" and cfg.estop.topic == "/Archimede/estop"


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"speed": 3}, "speed"),
        ({"url": "http://127.0.0.1:9090"}, "ws://HOST:9090"),
        ({"url": "ws://127.0.0.1:99999"}, "port"),
        ({"safety": {"stale_age_s": 1.0, "lost_age_s": 0.5}}, "must exceed stale_age_s"),
        ({"odom": {"type": "nav_msgs/msg/Odometry"}}, "ROS 1 rosbridge wants pkg/Type"),
        ({"command": {"type": "Twist"}}, "pkg/Type"),
        ({"command": {"topic": "cmd vel"}}, "ROS graph name"),
        ({"command": {"rate_hz": 0}}, "rate_hz"),
        ({"joints": {"fr": {"drive_joint": "Archimede_fl_drive_joint"}}}, "unique"),
        ({"joints": {"fl": {"drive_sign": 2}}}, "drive_sign"),
        ({"command": {"path": "joints"}}, "steer_command_topic"),
        ({"command": {"path": "wheels"}}, "command.path"),
        ({"joint_commands": {"enabled": True}}, 'command.path = "joints"'),
        ({"servo_goals": {"type": "Dynamixel_parameters1"}}, "pkg/Type"),
        ({"servo_goals": {"frame_id": ""}}, "frame_id"),
        ({"mode_service": {"stopped_wheel_rate": 0.0}}, "stopped_wheel_rate"),
        ({"joint_states": {"topic": None}}, "joint_states.topic is required"),
        ({"connection": {"backoff_min_s": 5.0, "backoff_max_s": 1.0}}, "backoff_max_s"),
    ],
)
def test_bad_values_are_refused_naming_the_field(tmp_path, data, needle):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="invalid rover config") as info:
        load_config(path)
    assert needle in str(info.value)


def test_ros2_accepts_both_type_spellings():
    cfg = RoverLinkConfig.model_validate({"ros_version": 2, "odom": {"type": "nav_msgs/msg/Odometry"}})
    assert cfg.odom.type == "nav_msgs/msg/Odometry"


@pytest.mark.parametrize(
    ("name", "content", "needle"),
    [
        ("rover.yaml", "url: x", "must end in .toml or .json"),
        ("rover.toml", "url = ", "not valid TOML"),
        ("rover.json", "[1]", "table/object"),
    ],
)
def test_unreadable_files_say_why(tmp_path, name, content, needle):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(ValueError, match=needle):
        load_config(path)
    with pytest.raises(ValueError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
