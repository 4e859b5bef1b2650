"""Rotation matrices, pose -> landmarks and pinhole projection
(face_filter.core.geometry.rigid_head)."""

import itertools

import numpy as np
import pytest

from face_filter.core.geometry.rigid_head import (
    landmarks_from_pose,
    project_pinhole,
    rotation_matrices,
    rotation_to_upna_angles,
)

ORDERS = ["".join(p) for p in itertools.permutations("xyz")]


@pytest.fixture
def angles_deg():
    return np.random.default_rng(7).uniform(-85.0, 85.0, size=(50, 3))


@pytest.mark.parametrize("order", ORDERS)
def test_rotations_are_orthonormal_with_det_one(angles_deg, order):
    rot = rotation_matrices(*angles_deg.T, order=order)
    assert rot.shape == (50, 3, 3)
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)


@pytest.mark.parametrize(
    "roll, yaw, pitch, vector, expected",
    [
        (90.0, 0.0, 0.0, [1, 0, 0], [0, 1, 0]),  # roll about z: x -> y
        (0.0, 90.0, 0.0, [0, 0, 1], [1, 0, 0]),  # yaw about y: z -> x
        (0.0, 0.0, 90.0, [0, 1, 0], [0, 0, 1]),  # pitch about x: y -> z
        (-90.0, 0.0, 0.0, [1, 0, 0], [0, -1, 0]),
        (0.0, 30.0, 0.0, [0, 0, 1], [0.5, 0, np.sqrt(3) / 2]),
    ],
)
def test_elementary_rotations_by_hand(roll, yaw, pitch, vector, expected):
    np.testing.assert_allclose(rotation_matrices(roll, yaw, pitch) @ vector, expected, atol=1e-15)


def test_default_order_is_rz_ry_rx():
    rz, ry = rotation_matrices(20.0, 0, 0), rotation_matrices(0, -35.0, 0)
    rx = rotation_matrices(0, 0, 50.0)
    combined = rotation_matrices(20.0, -35.0, 50.0)
    np.testing.assert_allclose(combined, rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(
        rotation_matrices(20.0, -35.0, 50.0, order="xyz"), rx @ ry @ rz, atol=1e-15
    )


def test_order_changes_the_result_only_for_combined_angles():
    zyx = rotation_matrices(20.0, -35.0, 50.0)
    yxz = rotation_matrices(20.0, -35.0, 50.0, order="yxz")
    assert np.abs(zyx - yxz).max() > 0.1
    np.testing.assert_allclose(
        rotation_matrices(0.0, 40.0, 0.0, order="yxz"),
        rotation_matrices(0.0, 40.0, 0.0),
        atol=1e-15,
    )


@pytest.mark.parametrize("order", ["xy", "xyy", "abc", "zyxz"])
def test_bad_order_is_rejected(order):
    with pytest.raises(ValueError, match="permutation"):
        rotation_matrices(1.0, 2.0, 3.0, order=order)


@pytest.mark.parametrize("order", ORDERS)
def test_angle_round_trip(angles_deg, order):
    rot = rotation_matrices(*angles_deg.T, order=order)
    np.testing.assert_allclose(rotation_to_upna_angles(rot, order=order), angles_deg, atol=1e-9)


def test_inverse_of_known_matrix():
    # Rz(90°): x -> y, y -> -x; roll 90, yaw 0, pitch 0.
    rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rotation_to_upna_angles(rz90), [90.0, 0.0, 0.0], atol=1e-12)


def test_landmarks_from_pose_rotates_then_translates():
    model = np.array([[0.0, 0.0, -100.0], [10.0, 0.0, 0.0]])
    pose = np.array([[1.0, 2.0, 600.0, 0.0, 0.0, 0.0], [1.0, 2.0, 600.0, 0.0, 90.0, 0.0]])
    points = landmarks_from_pose(model, pose)
    assert points.shape == (2, 2, 3)
    np.testing.assert_allclose(points[0], model + [1.0, 2.0, 600.0])
    # yaw 90°: (0, 0, -100) -> (-100, 0, 0); (10, 0, 0) -> (0, 0, -10)
    np.testing.assert_allclose(points[1], [[-99.0, 2.0, 600.0], [1.0, 2.0, 590.0]], atol=1e-12)


def test_landmarks_from_pose_matches_per_frame_loop():
    rng = np.random.default_rng(3)
    model = rng.normal(0.0, 50.0, size=(54, 3))
    pose = np.column_stack([rng.normal(0, 100, (20, 3)), rng.uniform(-30, 30, (20, 3))])
    loop = [rotation_matrices(*p[3:], order="xzy") @ model.T + p[:3, None] for p in pose]
    np.testing.assert_allclose(
        landmarks_from_pose(model, pose, order="xzy"),
        np.swapaxes(np.array(loop), 1, 2),
        atol=1e-10,
    )


def test_project_pinhole_by_hand():
    points = np.array([[[0.0, 0.0, 500.0], [100.0, -50.0, 500.0]]])
    pixels = project_pinhole(
        points, focal_length_px=(1000.0, 800.0), principal_point_px=(640.0, 360.0)
    )
    assert pixels.shape == (1, 2, 2)
    np.testing.assert_allclose(pixels[0], [[640.0, 360.0], [840.0, 280.0]])
