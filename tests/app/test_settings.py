"""The nested settings: every field keeps one flat name (keyword, ARCHIMEDE_<NAME>, top-level
TOML key) besides its group's table; the controller's config comes from the control group; the
`archimede serve` options are generated from the fields marked with a Flag."""

from __future__ import annotations

import argparse
import typing

import pytest
from pydantic import ValidationError

from app import cli
from app.settings import GROUP_OF, GROUPS, Settings, flag_of, nest
from app.settings import fields as settings_fields
from description.robot import WHEEL_SETS
from description.terrain import TERRAIN_KINDS
from kinematics import ControllerConfig
from sim.soils import GROUNDS


def serve_parser() -> argparse.ArgumentParser:
    return cli._serve_parser(argparse.ArgumentParser().add_subparsers())


def test_every_field_name_is_unique_across_the_groups():
    names = [name for model in GROUPS.values() for name in model.model_fields]
    assert len(names) == len(set(names)) == len(GROUP_OF)
    assert "config_file" not in GROUP_OF


def test_a_toml_file_takes_flat_keys_and_group_tables(tmp_path, monkeypatch):
    config = tmp_path / "archimede.toml"
    config.write_text('port = 9001\n[control]\nwatchdog_s = 0.2\nmode = "in_place"\n[sim]\nsoil = "B"\n')
    monkeypatch.setenv("ARCHIMEDE_MODE", "parallel")
    settings = Settings(config_file=config, lease_timeout_s=2.0)
    assert (settings.server.port, settings.control.watchdog_s, settings.control.lease_timeout_s) == (9001, 0.2, 2.0)
    assert settings.control.mode == "parallel"  # the variable overrides the file's table
    assert (settings.sim.soil, settings.rover.wheel_set) == ("B", "high_grousers")


def test_a_group_given_as_a_table_or_a_model_keeps_the_other_sources(monkeypatch):
    monkeypatch.setenv("ARCHIMEDE_PORT", "9003")
    settings = Settings(server={"host": "localhost"}, control={"watchdog_s": 0.25})
    assert (settings.server.host, settings.server.port, settings.control.watchdog_s) == ("localhost", 9003, 0.25)
    again = Settings(server=settings.server, max_yaw_rate=0.5)
    assert again.server == settings.server and again.control.max_yaw_rate == 0.5


def test_a_setting_given_twice_in_one_source_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"port given twice, flat and in \[server\]"):
        Settings(port=9001, server={"port": 9002})
    config = tmp_path / "twice.toml"
    config.write_text("watchdog_s = 0.2\n[control]\nwatchdog_s = 0.25\n")
    with pytest.raises(ValueError, match=r"watchdog_s given twice"):
        Settings(config_file=config)


def test_unknown_keys_are_named_flat_or_in_a_group():
    with pytest.raises(ValidationError, match="warp"):
        Settings(warp=9)
    with pytest.raises(ValidationError, match=r"control\.warp"):
        Settings(control={"warp": 9})
    assert nest({"warp": 9, "port": 1}) == {"warp": 9, "server": {"port": 1}}


def test_the_policy_is_checked_by_kinematics():
    assert Settings(policy="twist").control.policy == "twist"
    with pytest.raises(ValidationError, match=r"unknown projection policy 'nearest'; expected one of paper, twist"):
        Settings(policy="nearest")


def test_controller_config_maps_the_control_group():
    control = Settings(linear_accel=0.5, yaw_accel=2.0, steer_tolerance=0.05, confirm_s=0.0,
                       stopped_wheel_rate=0.1, creep_speed=0.02).control
    assert control.controller_config() == ControllerConfig(
        linear_accel=0.5, yaw_accel=2.0, steer_tolerance=0.05, confirm_time=0.0, stopped_wheel_rate=0.1,
        creep_speed=0.02,
    )
    assert Settings().control.controller_config() == ControllerConfig()


def test_the_serve_options_are_the_flagged_fields_with_their_choices():
    options = {action.dest: action for action in serve_parser()._actions}
    flagged = [(group, name, field) for group, name, field in settings_fields() if flag_of(name, field) is not None]
    assert {name for _, name, _ in flagged} | {"help", "log_level"} == set(options)
    for _, name, field in flagged:
        action = options[name]
        assert action.option_strings == [flag_of(name, field).name] and action.default is None
        assert field.description in action.help
        literal = [arg for arg in typing.get_args(field.annotation) if typing.get_origin(arg) is typing.Literal]
        kind = literal[0] if literal else field.annotation
        if typing.get_origin(kind) is typing.Literal:
            assert tuple(action.choices) == typing.get_args(kind)
    assert options["port"].type is int and options["slope_deg"].type is float
    assert "0..30" in options["slope_deg"].help and "ARCHIMEDE_SLOPE_DEG" in options["slope_deg"].help
    assert options["allowed_hosts"].metavar == "HOST[:PORT]" and "repeatable" in options["allowed_hosts"].help
    assert "policy" not in options  # a setting without a Flag has no option


def test_the_serve_choices_are_the_one_lists_of_wheel_sets_terrains_and_grounds_in_their_order():
    options = {action.dest: action for action in serve_parser()._actions}
    assert tuple(options["wheel_set"].choices) == WHEEL_SETS == ("low_grousers", "high_grousers")
    assert tuple(options["terrain"].choices) == TERRAIN_KINDS == ("flat", "incline", "heightfield")
    assert tuple(options["soil"].choices) == GROUNDS == ("hard", "A", "B", "tephra", "eac1a")
