"""REP-155 face_<id> / gaze_<id> frames and the head-pose covariance from a filter's (R, T)."""

import numerics
import numpy as np
import pytest

from face_filter.core.geometry import rep155
from face_filter.core.geometry.rotations import exp_rotvec, matrix_from_quat

SELLION_M = np.array([0.0, -0.015, -0.090])
T_M = np.array([0.05, -0.02, 0.80])
DEG = np.pi / 180


def xyzw_to_matrix(q):
    x, y, z, w = q
    return matrix_from_quat(np.array([w, x, y, z]))


def test_frontal_face_in_an_optical_frame():
    face = rep155.face_frame(np.eye(3), T_M, SELLION_M)
    np.testing.assert_allclose(face.quat_xyzw, [0.5, 0.5, -0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(face.translation_m, T_M + SELLION_M, atol=1e-15)
    # x out of the face toward the camera, y to the face's left (image right), z up (image up)
    np.testing.assert_allclose(face.rotation.T, [[0, 0, -1], [1, 0, 0], [0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(xyzw_to_matrix(face.quat_xyzw), face.rotation, atol=1e-12)


def test_frontal_gaze_looks_back_at_the_camera():
    gaze = rep155.gaze_frame(rep155.face_frame(np.eye(3), T_M, SELLION_M))
    np.testing.assert_allclose(gaze.quat_xyzw, [0.0, 1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(gaze.rotation[:, 2], [0, 0, -1], atol=1e-15)


def test_gaze_in_face_is_hri_face_detect_rotation():
    # hri_face_detect: quaternion_from_euler(-pi/2, 0, -pi/2), static axes: Rz(-pi/2) Rx(-pi/2)
    expected = exp_rotvec(np.array([0, 0, -np.pi / 2])) @ exp_rotvec(np.array([-np.pi / 2, 0, 0]))
    g = rep155.gaze_in_face()
    np.testing.assert_allclose(g.rotation, expected, atol=1e-12)
    np.testing.assert_allclose(g.quat_xyzw, [-0.5, 0.5, -0.5, 0.5], atol=1e-12)
    np.testing.assert_array_equal(g.translation_m, 0.0)


@pytest.mark.parametrize("angle_deg", [-40.0, 15.0, 30.0])
def test_yaw_to_the_subjects_left(angle_deg):
    """Turning to the subject's left (image right) is +yaw about face z (up)."""
    a = angle_deg * DEG
    # in the camera: rotation about up = -y_cam
    R = exp_rotvec(np.array([0.0, -a, 0.0]))
    face = rep155.face_frame(R, T_M, SELLION_M)
    np.testing.assert_allclose(face.rotation[:, 0], [np.sin(a), 0, -np.cos(a)], atol=1e-12)
    np.testing.assert_allclose(face.rotation[:, 2], [0, -1, 0], atol=1e-12)
    frontal = rep155.face_frame(np.eye(3), T_M, SELLION_M).rotation
    np.testing.assert_allclose(
        face.rotation, frontal @ exp_rotvec(np.array([0, 0, a])), atol=1e-12
    )


@pytest.mark.parametrize("angle_deg", [-25.0, 20.0])
def test_pitch_nose_down_is_positive_about_face_y(angle_deg):
    b = angle_deg * DEG
    R = exp_rotvec(np.array([b, 0.0, 0.0]))  # about x_cam, the subject's left
    face = rep155.face_frame(R, T_M, SELLION_M)
    # forward tips toward image down (+y_cam) for b > 0
    np.testing.assert_allclose(face.rotation[:, 0], [0, np.sin(b), -np.cos(b)], atol=1e-12)
    frontal = rep155.face_frame(np.eye(3), T_M, SELLION_M).rotation
    np.testing.assert_allclose(
        face.rotation, frontal @ exp_rotvec(np.array([0, b, 0])), atol=1e-12
    )


@pytest.mark.parametrize("angle_deg", [-30.0, 10.0])
def test_roll_about_the_forward_axis(angle_deg):
    c = angle_deg * DEG
    R = exp_rotvec(np.array([0.0, 0.0, -c]))  # about forward = -z_cam
    face = rep155.face_frame(R, T_M, SELLION_M)
    # up tilts toward the subject's right (image left, -x_cam) for c > 0
    np.testing.assert_allclose(face.rotation[:, 2], [-np.sin(c), -np.cos(c), 0], atol=1e-12)
    np.testing.assert_allclose(face.rotation[:, 0], [0, 0, -1], atol=1e-12)


def test_gaze_z_is_face_x_for_any_pose():
    rng = np.random.default_rng(7)
    R = exp_rotvec(rng.normal(0, 0.6, size=(20, 3)))
    T = rng.normal(0, 0.3, size=(20, 3)) + [0, 0, 1]
    face = rep155.face_frame(R, T, SELLION_M)
    gaze = rep155.gaze_frame(face)
    np.testing.assert_allclose(gaze.rotation[..., 2], face.rotation[..., 0], atol=1e-12)
    np.testing.assert_allclose(gaze.rotation[..., 0], -face.rotation[..., 1], atol=1e-12)
    np.testing.assert_allclose(gaze.translation_m, face.translation_m)
    # the sellion, mapped by the pose, is the face origin
    np.testing.assert_allclose(face.translation_m, R @ SELLION_M + T, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(face.rotation), 1.0, atol=1e-12)
    q = face.quat_xyzw
    assert q.shape == (20, 4) and (q[:, 3] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


def test_frame_ids():
    assert rep155.face_frame_id("f00001") == "face_f00001"
    assert rep155.gaze_frame_id("abcde") == "gaze_abcde"


def test_covariance_by_monte_carlo():
    """J Σ Jᵀ matches the sample covariance of face poses drawn from the filter's error model."""
    rng = np.random.default_rng(3)
    R = exp_rotvec(np.array([0.2, -0.4, 0.1]))
    A = rng.normal(size=(6, 6))
    D = np.diag(np.r_[[1e-3] * 3, [1e-2] * 3])  # mm-level position, ~0.6° rotation spread
    P = D @ (A @ A.T / 6) @ D
    cov = rep155.face_pose_covariance(P, R, SELLION_M)
    n = 20000
    d = rng.multivariate_normal(np.zeros(6), P, size=n)
    Rs = exp_rotvec(d[:, 3:]) @ R
    faces = rep155.face_frame(Rs, T_M + d[:, :3], SELLION_M)
    mean_face = rep155.face_frame(R, T_M, SELLION_M)
    dt = faces.translation_m - mean_face.translation_m
    # left rotation error of the face frame, about the parent's axes
    dR = faces.rotation @ mean_face.rotation.T
    dtheta = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0],
                       dR[:, 1, 0] - dR[:, 0, 1]], axis=1) / 2  # fmt: skip
    sample = np.cov(np.hstack([dt, dtheta]).T)
    scale = np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    assert np.abs(sample - cov).max() / scale.max() < 0.05
    # the lever arm matters: without it the position block is off by more than sampling noise
    assert (
        np.abs(sample[:3, :3] - P[:3, :3]).max() > 5 * np.abs(sample[:3, :3] - cov[:3, :3]).max()
    )


def test_covariance_rotated_into_another_parent():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6))
    P = A @ A.T
    R = exp_rotvec(np.array([0.1, 0.3, -0.2]))
    # camera_link (x forward, y left, z up) from the optical frame
    B = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    optical = rep155.face_pose_covariance(P, R, SELLION_M)
    in_b = rep155.face_pose_covariance(P, R, SELLION_M, parent_rotation=B)
    np.testing.assert_allclose(in_b[0, 0], optical[2, 2])  # B's x is the optical z
    np.testing.assert_allclose(in_b[1, 1], optical[0, 0])  # B's y is −optical x
    np.testing.assert_allclose(in_b[3, 3], optical[5, 5])  # rotation about B's x = optical z
    np.testing.assert_allclose(in_b[4, 4], optical[3, 3])
    np.testing.assert_allclose(in_b[5, 5], optical[4, 4])  # B's z is −optical y
    np.testing.assert_allclose(in_b[0, 1], -optical[2, 0])
    # a symmetric eigensolver's eigenvalues carry n·eps·‖A‖ absolute error (Weyl; LAPACK's dsyevd)
    atol = numerics.rounding_tolerance(np.linalg.norm(optical, 2), n_ops=6 * 16)
    np.testing.assert_allclose(
        np.linalg.eigvalsh(in_b), np.linalg.eigvalsh(optical), rtol=0, atol=atol
    )
    np.testing.assert_allclose(in_b, in_b.T)
