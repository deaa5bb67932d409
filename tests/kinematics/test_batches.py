"""Large batches are solved in row slices on threads: the same answer, row for row, as solving
the rows in small batches on one thread."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from kinematics import DRIVE_MODES, solve

solve_module = sys.modules["kinematics.solve"]
FIELDS = ("twist", "icr_commanded", "icr", "steer", "wheel_speed", "admissible", "scale", "region")


@pytest.mark.parametrize("policy", ["paper", "twist"])
@pytest.mark.parametrize("per_row_steer", [False, True])
def test_a_threaded_batch_equals_the_rows_solved_in_small_batches(monkeypatch, policy, per_row_steer):
    # Three threads whatever the machine has, so the split (and its uneven last slice) runs.
    monkeypatch.setattr(solve_module, "_threads", lambda: 3)
    rows = solve_module.PARALLEL_ROWS + 7
    rng = np.random.default_rng(3)
    twists = rng.normal(size=(rows, 3)) * (0.3, 0.3, 0.5)
    twists[::97] = 0.0  # zero commands keep the steering they are given
    steer = rng.uniform(-0.5, 0.5, size=(rows, 4)) if per_row_steer else rng.uniform(-0.5, 0.5, size=4)
    for mode in DRIVE_MODES:
        whole = solve(mode, twists, current_steer=steer, policy=policy)
        pieces = [
            solve(mode, twists[lo:lo + 1000], current_steer=steer[lo:lo + 1000] if per_row_steer else steer, policy=policy)
            for lo in range(0, rows, 1000)
        ]
        for field in FIELDS:
            expected = np.concatenate([getattr(piece, field) for piece in pieces])
            np.testing.assert_array_equal(getattr(whole, field), expected, err_msg=f"{mode} {field}")
