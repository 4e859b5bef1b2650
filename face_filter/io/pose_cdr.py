"""geometry_msgs/PoseWithCovarianceStamped, TransformStamped and tf2_msgs/TFMessage written
straight to CDR bytes (the head-pose product's outputs; wire format: :mod:`face_filter.io.cdr`).

Layouts (every float64 8-aligned from the end of the encapsulation header):

- PoseWithCovarianceStamped: header; position x, y, z; orientation x, y, z, w; covariance[36];
- TransformStamped: header; child_frame_id; translation x, y, z; rotation x, y, z, w;
- TFMessage: uint32 count, then the TransformStamped bodies.

``header`` arguments are an rclpy Header or a parsed ``io.pointcloud_cdr.CdrHeader``
(``stamp.sec``, ``stamp.nanosec``, ``frame_id``). Tested against rclpy's ``serialize_message``
(``test_pose_cdr``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from face_filter.io.cdr import CdrWriter


class Transform(NamedTuple):
    """One TransformStamped's content: p_parent = R p_child + T; ``quat_xyzw`` as in
    geometry_msgs (x, y, z, w)."""

    header: Any
    child_frame_id: str
    translation: Sequence[float]
    quat_xyzw: Sequence[float]


def _header(writer: CdrWriter, header: Any) -> None:
    writer.header(header.stamp.sec, header.stamp.nanosec, header.frame_id)


def _transform_body(writer: CdrWriter, transform: Transform) -> None:
    _header(writer, transform.header)
    writer.string(transform.child_frame_id)
    writer.float64s((*transform.translation, *transform.quat_xyzw))


def pose_with_covariance_cdr(
    header: Any,
    position: Sequence[float],
    quat_xyzw: Sequence[float],
    covariance: np.ndarray,
) -> bytes:
    """The CDR bytes of a PoseWithCovarianceStamped: position (m), orientation (x, y, z, w),
    the 6×6 covariance row-major."""
    writer = CdrWriter()
    _header(writer, header)
    flat = np.ascontiguousarray(covariance, dtype="<f8").reshape(36)
    writer.float64s((*position, *quat_xyzw))
    writer.float64s(flat.tolist())
    return writer.bytes()


def transform_stamped_cdr(transform: Transform) -> bytes:
    """The CDR bytes of one TransformStamped."""
    writer = CdrWriter()
    _transform_body(writer, transform)
    return writer.bytes()


def tf_message_cdr(transforms: Sequence[Transform]) -> bytes:
    """The CDR bytes of a tf2_msgs/TFMessage holding ``transforms`` in order."""
    writer = CdrWriter()
    writer.uint32(len(transforms))
    for transform in transforms:
        _transform_body(writer, transform)
    return writer.bytes()
