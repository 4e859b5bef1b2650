"""io.pose_cdr (and hri's FacialLandmarks CDR) against rclpy's serializer and rosbags' codec: the
bytes the head-pose step publishes are the messages rclpy would have built."""

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage

from face_filter.io.pose_cdr import (
    Transform,
    pose_with_covariance_cdr,
    tf_message_cdr,
    transform_stamped_cdr,
)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
FRAMES = ["", "a", "abc", "camera_optical_frame"]  # every string length mod 4 (alignment)


def zero_padded(cdr: bytes, type_name: str) -> bytes:
    """rclpy's bytes re-serialized by rosbags, whose padding is zero (rclpy leaves it unset)."""
    return TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(cdr, type_name), type_name)


def header(frame_id: str) -> Header:
    h = Header(frame_id=frame_id)
    h.stamp.sec, h.stamp.nanosec = 1_700_000_000, 123_456_789
    return h


@pytest.mark.parametrize("frame_id", FRAMES)
def test_pose_with_covariance_is_rclpy_s_message(frame_id):
    rng = np.random.default_rng(len(frame_id))
    position, quat, cov = rng.normal(size=3), rng.normal(size=4), rng.normal(size=(6, 6))
    msg = PoseWithCovarianceStamped(header=header(frame_id))
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = position
    o.x, o.y, o.z, o.w = quat
    msg.pose.covariance = cov.reshape(36)
    cdr = pose_with_covariance_cdr(header(frame_id), position, quat, cov)
    type_name = "geometry_msgs/msg/PoseWithCovarianceStamped"
    assert cdr == zero_padded(serialize_message(msg), type_name)
    assert deserialize_message(cdr, PoseWithCovarianceStamped) == msg


@pytest.mark.parametrize("frame_id", FRAMES)
@pytest.mark.parametrize("child", FRAMES[1:])
def test_transforms_and_tf_messages_are_rclpy_s(frame_id, child):
    t = Transform(header(frame_id), child, (0.1, -0.2, 0.6), (0.5, 0.5, -0.5, 0.5))
    msg = TransformStamped(header=header(frame_id), child_frame_id=child)
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (
        0.1,
        -0.2,
        0.6,
    )
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = 0.5, 0.5, -0.5, 0.5
    assert transform_stamped_cdr(t) == zero_padded(
        serialize_message(msg), "geometry_msgs/msg/TransformStamped"
    )
    for count in (0, 1, 3):  # each body starts where the last ended: alignment across them
        tf = TFMessage(transforms=[msg] * count)
        cdr = tf_message_cdr([t] * count)
        assert cdr == zero_padded(serialize_message(tf), "tf2_msgs/msg/TFMessage")
        assert deserialize_message(cdr, TFMessage) == tf


def test_facial_landmarks_bytes_are_the_message():
    hri_msgs = pytest.importorskip("hri_msgs.msg")
    from face_filter.data.upna import CameraParameters
    from face_filter.pipeline.hri import facial_landmarks

    camera = CameraParameters(focal_length=np.array([1000.0, 990.0]), principal_point=[640, 360])
    points = np.random.default_rng(1).normal(0.0, 0.05, (70, 3)) + [0.0, 0.0, 0.6]
    points[3] = np.nan
    points[4, 2] = -0.5  # behind the camera: unseen
    msg = deserialize_message(
        facial_landmarks(points, camera, (1280, 720), header("abc")), hri_msgs.FacialLandmarks
    )
    px = points[:, :2] / points[:, 2:] * camera.focal_length + camera.principal_point
    seen = np.ones(70, bool)
    seen[[3, 4]] = False
    xy = np.array([(p.x, p.y) for p in msg.landmarks])
    expected = np.clip(px / [1280, 720], 0, 1)[seen].astype(np.float32)
    np.testing.assert_array_equal(xy[seen], expected)
    assert np.all(xy[~seen] == 0) and [p.c for p in msg.landmarks].count(1.0) == 68
    assert (msg.width, msg.height, msg.header) == (1280, 720, header("abc"))
