"""kinematics.rotations: closed-form quaternions (w, x, y, z) and ZYX roll, pitch, yaw, against
viser.transforms and against rotation matrices written out here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser.transforms as vtf
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics.rotations import (
    body_up,
    from_xyzw,
    matrix_from_quat,
    quat_from_matrix,
    quat_from_rpy,
    quat_multiply,
    rpy_from_quat,
    to_xyzw,
)


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Oracle: R = Rz(yaw) Ry(pitch) Rx(roll), each written out."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


_ANGLE = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(_ANGLE, st.floats(-1.5, 1.5), _ANGLE)
def test_closed_form_rpy_quaternion_and_up_axis_match_viser_transforms(roll, pitch, yaw):
    # Oracle: viser.transforms (exp maps composed as yaw * pitch * roll).
    reference = vtf.SO3.from_rpy_radians(roll, pitch, yaw)
    wxyz = np.array(quat_from_rpy(roll, pitch, yaw))
    assert abs(float(np.dot(wxyz, reference.wxyz))) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(wxyz) == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(body_up(roll, pitch, yaw), reference.as_matrix()[:, 2], atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(_ANGLE, _ANGLE, _ANGLE, _ANGLE)
def test_quaternion_product_composes_rotations_like_so3(a_roll, a_yaw, b_pitch, b_yaw):
    a = vtf.SO3.from_rpy_radians(a_roll, 0.3, a_yaw)
    b = vtf.SO3.from_rpy_radians(0.2, b_pitch, b_yaw)
    product = np.array(quat_multiply(tuple(a.wxyz), tuple(b.wxyz)))
    assert np.allclose((a @ b).as_matrix(), vtf.SO3(product).as_matrix(), atol=1e-12)


def test_level_rover_rotation_is_a_pure_yaw():
    assert quat_from_rpy(0.0, 0.0, math.pi / 2) == pytest.approx((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))
    assert body_up(0.0, 0.0, 1.2) == pytest.approx((0.0, 0.0, 1.0))


@settings(max_examples=200, deadline=None)
@given(_ANGLE, st.floats(-1.5, 1.5), _ANGLE)
def test_the_matrix_of_an_rpy_quaternion_is_rz_ry_rx(roll, pitch, yaw):
    np.testing.assert_allclose(matrix_from_quat(quat_from_rpy(roll, pitch, yaw)), _rpy_matrix(roll, pitch, yaw), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(_ANGLE, st.floats(-math.pi / 2, math.pi / 2), _ANGLE)
def test_matrix_to_quaternion_round_trips_for_any_rotation(roll, pitch, yaw):
    rotation = _rpy_matrix(roll, pitch, yaw)
    q = quat_from_matrix(rotation)
    assert math.sqrt(sum(v * v for v in q)) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(matrix_from_quat(q), rotation, atol=1e-12)


@pytest.mark.parametrize(
    "rotation",
    [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])],
    ids=["identity_trace_branch", "half_turn_about_x", "half_turn_about_y", "half_turn_about_z"],
)
def test_each_branch_of_shepperds_method_gives_the_rotation(rotation):
    # A half turn has trace -1: the division runs through the x, y or z branch, not w.
    q = quat_from_matrix(rotation)
    np.testing.assert_allclose(matrix_from_quat(q), rotation, atol=1e-15)
    assert sorted(abs(v) for v in q) == pytest.approx([0.0, 0.0, 0.0, 1.0])


@settings(max_examples=200, deadline=None)
@given(_ANGLE, st.floats(-1.5, 1.5), _ANGLE, st.floats(0.1, 10.0))
def test_rpy_from_a_quaternion_of_any_length_inverts_quat_from_rpy(roll, pitch, yaw, length):
    q = tuple(length * v for v in quat_from_rpy(roll, pitch, yaw))
    np.testing.assert_allclose(_rpy_matrix(*rpy_from_quat(q)), _rpy_matrix(roll, pitch, yaw), atol=1e-9)
    assert rpy_from_quat(q)[1] == pytest.approx(pitch, abs=1e-9)


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)], ids=["zero", "nan"])
def test_a_quaternion_without_a_direction_has_no_rpy(q):
    with pytest.raises(ValueError, match="must have a length"):
        rpy_from_quat(q)


def test_pybullet_and_ros_order_puts_w_last():
    yaw = quat_from_rpy(0.0, 0.0, math.pi / 2)
    assert to_xyzw(yaw) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    assert from_xyzw(to_xyzw((0.1, 0.2, 0.3, 0.4))) == (0.1, 0.2, 0.3, 0.4)
