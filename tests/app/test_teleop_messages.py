"""The teleop message tags have one home, the pydantic models' `type` Literals: the union, the
refusal of an unknown tag and the protocol's documentation all follow them."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from app.api.models import TELEOP_MESSAGES, TELEOP_TYPES
from app.api.routes import teleop
from kinematics import DRIVE_MODES


def refusal(frame: dict) -> str:
    try:
        teleop._MESSAGES.validate_json(json.dumps(frame))
    except ValidationError as error:
        return teleop.describe(error)
    raise AssertionError(f"{frame} was accepted")


def test_every_message_model_is_in_the_union_under_its_own_tag():
    assert len(set(TELEOP_TYPES)) == len(TELEOP_MESSAGES)
    required = {"vx": 0.0, "vy": 0.0, "wz": 0.0, "mode": next(iter(DRIVE_MODES)), "generation": 0}
    for model, tag in zip(TELEOP_MESSAGES, TELEOP_TYPES, strict=True):
        frame = {"type": tag, **{name: required[name] for name in model.model_fields if name in required}}
        assert type(teleop._MESSAGES.validate_json(json.dumps(frame))) is model


@pytest.mark.parametrize("frame", [{"type": "warp"}, {"vx": 1.0}])
def test_an_unknown_or_missing_tag_is_refused_naming_every_tag(frame):
    message = refusal(frame)
    assert all(tag in message for tag in TELEOP_TYPES), message


def test_every_tag_is_documented_in_the_protocol():
    assert all(f'{{"type": "{tag}"' in (teleop.__doc__ or "") for tag in TELEOP_TYPES)


def test_only_the_e_stop_and_giving_the_lease_up_need_no_token():
    free = {
        tag
        for model, tag in zip(TELEOP_MESSAGES, TELEOP_TYPES, strict=True)
        if not model.needs_token
    }
    assert free == {"estop", "release_control"}
