"""pipeline.hri without a ROS graph: FacialLandmarks → pixels (c = 0 unseen), CameraInfo →
intrinsics, the hri.* parameter rules, the filtered FacialLandmarks (clamped, behind the camera
unseen), and the REP-155 pose with its covariance at the sellion."""

from __future__ import annotations

import numpy as np
import pytest
from hri_msgs.msg import FacialLandmarks, NormalizedPointOfInterest2D
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from face_filter.core.geometry.rotations import exp_rotvec, hat
from face_filter.data.synthetic import CAMERA
from face_filter.pipeline.head_pose import head_pose_settings
from face_filter.pipeline.hri import (
    camera_from_info,
    facial_landmarks,
    pixels_from_landmarks,
    rep155_pose,
)
from face_filter.pipeline.parameters import SettingsError


def test_pixels_scale_by_the_image_size_and_c_zero_is_unseen():
    msg = FacialLandmarks(width=640, height=480)
    msg.landmarks = [NormalizedPointOfInterest2D() for _ in range(70)]
    msg.landmarks[30] = NormalizedPointOfInterest2D(x=0.5, y=0.25, c=0.8)
    msg.landmarks[68] = NormalizedPointOfInterest2D(x=0.125, y=1.0, c=0.1)
    px, size = pixels_from_landmarks(msg)
    assert size == (640, 480)
    np.testing.assert_array_equal(px[30], [320.0, 120.0])
    np.testing.assert_array_equal(px[68], [80.0, 480.0])
    assert np.isnan(np.delete(px, [30, 68], axis=0)).all()


def test_pixels_refuse_a_message_without_size_or_70_points():
    msg = FacialLandmarks()
    msg.landmarks = [NormalizedPointOfInterest2D() for _ in range(70)]
    with pytest.raises(ValueError, match="without image size"):
        pixels_from_landmarks(msg)
    msg.width, msg.height = 640, 480
    msg.landmarks = msg.landmarks[:69]
    with pytest.raises(ValueError, match="69 points"):
        pixels_from_landmarks(msg)


def test_camera_info_k_gives_the_intrinsics_and_an_unset_k_none():
    info = CameraInfo(k=[1010.0, 0.0, 640.0, 0.0, 1005.0, 360.0, 0.0, 0.0, 1.0])
    camera = camera_from_info(info)
    assert list(camera.focal_length) == [1010.0, 1005.0]
    assert list(camera.principal_point) == [640.0, 360.0]
    assert camera_from_info(CameraInfo()) is None


@pytest.mark.parametrize(
    "values, words",
    [
        ({"hri.input": True}, "'hri.input' = true"),
        (
            {"model": "rigid_head_2d", "hri.input": True, "hri.publish_tracked": True},
            "'hri.publish_tracked'",
        ),
        ({"hri.frame_prefix": "a b"}, "'hri.frame_prefix'"),
        ({"hri.landmarks_topic": "9x"}, "'hri.landmarks_topic'"),
    ],
)
def test_impossible_hri_combinations_are_one_line_errors(values, words):
    with pytest.raises(SettingsError, match=words):
        head_pose_settings(values)


def test_hri_input_reads_70_landmarks():
    s = head_pose_settings({"model": "rigid_head_2d", "hri.input": True})
    assert s.n_landmarks == 70 and s.hri.input


def test_filtered_landmarks_clamp_off_image_and_mark_behind_the_camera_unseen():
    points = np.tile([0.0, 0.0, 1.0], (70, 1))
    points[1] = [10.0, -10.0, 1.0]  # far off the image's right and top
    points[2] = [0.0, 0.0, -1.0]  # behind the camera
    header = Header(frame_id="cam")
    msg = facial_landmarks(points, CAMERA, (1280, 720), header)
    p = msg.landmarks
    assert (p[0].x, p[0].y, p[0].c) == (0.5, 0.5, 1.0)
    assert (p[1].x, p[1].y, p[1].c) == (1.0, 0.0, 1.0)
    assert p[2].c == 0.0
    assert (msg.width, msg.height, msg.header.frame_id) == (1280, 720, "cam")


def test_rep155_pose_moves_the_origin_and_the_covariance_to_the_sellion():
    rng = np.random.default_rng(3)
    R = exp_rotvec(np.array([0.2, -0.4, 0.1]))
    T = np.array([0.05, -0.02, 0.6])
    s = np.array([0.0, -0.015, -0.09])
    A = rng.normal(size=(6, 6))
    cov = A @ A.T * 1e-4
    msg = rep155_pose(R, T, cov, s, Header(frame_id="cam"))
    p = msg.pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], R @ s + T, atol=1e-15)
    J = np.eye(6)
    J[:3, 3:] = -hat(R @ s)
    np.testing.assert_allclose(np.reshape(msg.pose.covariance, (6, 6)), J @ cov @ J.T, atol=1e-15)
