"""A single command takes solve's short way (scalars and one buffer to the kernel) once its
(mode, geometry, policy) have been seen; its results are those of the general way, exactly,
bad input is still named, and each Solution owns its arrays."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle

import numpy as np
import pytest

from kinematics import DRIVE_MODES, POLICIES, RoverGeometry, Solution, solve

FIELDS = ("twist", "icr_commanded", "icr", "steer", "wheel_speed", "admissible", "scale", "region")


def _commands() -> np.ndarray:
    rng = np.random.default_rng(12)
    random = rng.normal(size=(150, 3)) * (0.3, 0.3, 0.5)
    on_wheel = [[0.2215, -0.360, 1.0]]  # ICR on the front-left wheel centre: that wheel is still
    special = [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.3, 0.0], [0.2, 0.1, 1e-13], [5.0, 0.0, 3.0]]
    return np.vstack([random, on_wheel, special])


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("mode", DRIVE_MODES)
def test_the_short_way_gives_the_general_way_results_bit_for_bit(mode, policy):
    commands = _commands()
    rng = np.random.default_rng(5)
    steer = rng.uniform(-0.5, 0.5, size=(len(commands), 4))
    whole = solve(mode, commands, current_steer=steer, policy=policy)
    still = solve(mode, commands, policy=policy)
    for row, command in enumerate(commands):
        given = [
            (solve(mode, command, current_steer=steer[row], policy=policy), whole),
            (solve(mode, command.tolist(), current_steer=steer[row], policy=policy), whole),
            (solve(mode, command, policy=policy), still),
        ]
        for one, batch in given:
            assert len(one) == 1
            for field in FIELDS:
                got, expected = getattr(one, field), getattr(batch, field)[row:row + 1]
                assert got.dtype == expected.dtype and got.shape == expected.shape, field
                np.testing.assert_array_equal(got, expected, err_msg=f"{mode} {policy} row {row} {field}")


def test_integers_and_other_float_arrays_give_the_float_results():
    expected = solve("general_ackermann", np.array([1.0, 0.0, 1.0]))
    for twist in ([1, 0, 1], (1, 0.0, 1), np.array([1, 0, 1]), np.array([1.0, 0.0, 1.0], dtype=np.float32),
                  np.array([[1.0, 0.0, 1.0]])[:, ::-1][:, ::-1][0]):
        got = solve("general_ackermann", twist)
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(got, field), getattr(expected, field), err_msg=f"{twist!r} {field}")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"twist": np.array([0.1, math.nan, 0.0])}, "component vy is nan"),
        ({"twist": [math.inf, 0.0, 0.0]}, "component vx is inf"),
        ({"twist": [0.1, 0.0, 0.0], "current_steer": np.array([0.0, 0.0, math.nan, 0.0])}, "current_steer must be finite"),
        ({"twist": [0.1, 0.0, 0.0], "current_steer": np.zeros(3)}, "current_steer must have shape"),
        ({"twist": ["a", 0.0, 0.0]}, "twist must be numbers"),
        ({"twist": [0.1, 0.0, 0.0], "current_steer": "1234"}, "current_steer must have shape"),
    ],
)
def test_bad_input_is_named_after_the_same_arguments_were_solved(kwargs, message):
    solve("general_ackermann", [0.1, 0.0, 0.2], current_steer=np.zeros(4))  # prepared: the short way
    with pytest.raises(ValueError, match=message):
        solve("general_ackermann", **kwargs)


def test_every_call_returns_arrays_of_its_own():
    first = solve("general_ackermann", np.array([0.3, 0.0, 0.4]))
    steer, speed = first.steer.copy(), first.wheel_speed.copy()
    second = solve("general_ackermann", np.array([-0.2, 0.1, -0.3]))
    second.steer[:] = 9.0
    second.wheel_speed[:] = 9.0
    np.testing.assert_array_equal(first.steer, steer)
    np.testing.assert_array_equal(first.wheel_speed, speed)
    assert first.steer is first.steer  # a field is made once, then kept


def test_a_solution_behaves_as_the_dataclass_it_is():
    batch = solve("general_ackermann", _commands()[:5])
    one = batch.row(3)
    again = solve("general_ackermann", _commands()[3])
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(one, field), getattr(again, field))
    assert [f.name for f in dataclasses.fields(Solution)] == ["mode", "policy", *FIELDS]
    for other in (pickle.loads(pickle.dumps(again)), copy.deepcopy(again), dataclasses.replace(again)):
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(other, field), getattr(again, field))
    built = Solution(**{f.name: getattr(again, f.name) for f in dataclasses.fields(Solution)})
    assert built.mode == "general_ackermann" and built.policy == "paper" and len(built) == 1
    with pytest.raises(AttributeError, match="no attribute 'steering'"):
        again.steering  # noqa: B018
    with pytest.raises(dataclasses.FrozenInstanceError):
        again.steer = np.zeros((1, 4))


def test_another_geometry_is_not_solved_with_the_first_ones_table():
    command = np.array([0.3, 0.0, 0.5])
    wide = RoverGeometry.from_dimensions(wheelbase=1.2, track=0.9, wheel_radius=0.1)
    default = solve("general_ackermann", command)
    other = solve("general_ackermann", command, wide)
    assert not np.array_equal(default.steer, other.steer)
    np.testing.assert_array_equal(solve("general_ackermann", command, wide).steer, other.steer)
    np.testing.assert_array_equal(solve("general_ackermann", command).steer, default.steer)


def test_numbers_of_other_kinds_are_taken_as_numpy_takes_them():
    expected = solve("general_ackermann", [0.5, 0.0, 0.25])
    for twist in (["0.5", "0", "0.25"], np.array([True, False, False]) * 0.5 + np.array([0.0, 0.0, 0.25]),
                  [np.float32(0.5), np.int64(0), 0.25]):
        got = solve("general_ackermann", twist, current_steer=[0, 0, 0, 0])
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(got, field), getattr(expected, field), err_msg=f"{twist!r} {field}")
    # Three things that are rows, not numbers, are a batch of three, as before.
    rows = [[0.1, 0.0, 0.0], [0.2, 0.0, 0.1], [0.0, 0.0, 0.0]]
    for batch in (np.array(rows), rows, tuple(np.array(rows))):
        np.testing.assert_array_equal(solve("general_ackermann", batch).steer, solve("general_ackermann", np.array(rows)).steer)
    for twist in (np.float64(0.1), [0.1, 0.0], np.zeros(4)):
        with pytest.raises(ValueError, match="twist must have shape"):
            solve("general_ackermann", twist)
