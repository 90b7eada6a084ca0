"""Frames and quaternion orders (PROTOCOL.md section 1), checked against hand values."""
import math

import numpy as np
import pytest

from dbfly.geometry import (body_to_world, matrix_to_quat, normalize_quaternion, path_length, quat_to_matrix,
                            quat_to_yaw, world_to_body, wxyz_to_xyzw, xyzw_to_wxyz, yaw_to_quat)


def test_identity_and_yaw_90_east():
    np.testing.assert_allclose(quat_to_matrix([0, 0, 0, 1]), np.eye(3))
    # yaw +90deg about NED down: body forward points east (world +y), body right points south (-x)
    R = quat_to_matrix([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(yaw_to_quat(math.pi / 2), [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)], atol=1e-12)
    assert quat_to_yaw(yaw_to_quat(1.234)) == pytest.approx(1.234)


def test_pitch_down_points_forward_axis_down():
    # pitch -90deg (nose down in FRD: positive pitch is nose up) maps body x to world +z (down)
    R = quat_to_matrix(yaw_to_quat(0.0, pitch=-math.pi / 2))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, 1], atol=1e-12)


def test_quaternion_orders():
    wxyz = np.array([0.6788007020950317, 0.0, 0.0, 0.7343225479125977])  # a record of map_spawnarea_info.json
    xyzw = wxyz_to_xyzw(wxyz)
    np.testing.assert_array_equal(xyzw, [0.0, 0.0, 0.7343225479125977, 0.6788007020950317])
    np.testing.assert_array_equal(xyzw_to_wxyz(xyzw), wxyz)
    # that record is a pure yaw of 2*atan2(z, w)
    assert quat_to_yaw(xyzw) == pytest.approx(2 * math.atan2(0.7343225479125977, 0.6788007020950317))


def test_zero_and_nan_quaternions_rejected():
    with pytest.raises(ValueError, match="zero norm"):
        normalize_quaternion([0, 0, 0, 0])
    with pytest.raises(ValueError):
        quat_to_matrix([np.nan, 0, 0, 1])


def test_body_world_offsets_are_not_increments():
    q = yaw_to_quat(math.pi / 2)
    p = np.array([10.0, 5.0, -20.0])
    w = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    np.testing.assert_allclose(body_to_world(w, p, q), [[10, 6, -20], [10, 7, -20]], atol=1e-12)
    np.testing.assert_allclose(world_to_body([[10, 7, -20]], p, q), [[2, 0, 0]], atol=1e-12)


def test_matrix_to_quat_round_trip_batched():
    rng = np.random.default_rng(3)
    q = normalize_quaternion(rng.normal(size=(50, 4)))
    q2 = matrix_to_quat(quat_to_matrix(q))
    np.testing.assert_allclose(np.abs(np.sum(q * q2, axis=-1)), 1.0, atol=1e-12)


def test_path_length():
    assert path_length(np.array([[0, 0, 0], [3, 4, 0], [3, 4, 12]])) == pytest.approx(17.0)
    assert path_length(np.zeros((1, 3))) == 0.0
