"""Test doubles of the ROS4HRI chain: a detector that publishes what hri_face_detect publishes
(``/humans/faces/tracked`` IdsList, ``/humans/faces/<id>/landmarks`` FacialLandmarks, a
``camera_info``) for synthetic faces, and a consumer that reads /tf the way libhri does (a
TFMessage subscription; ``face_<id>`` looked up in the camera frame, ``gaze_<id>`` through it).

Truth: the faces are the 70-point mean face moved by the synthetic database's poses and
projected through its camera; the true REP-155 axes come from the pose directly (forward = −R e_z,
left = R e_x, up = −R e_y of the face model frame), not from ``core.geometry.rep155``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from hri_msgs.msg import FacialLandmarks, IdsList, NormalizedPointOfInterest2D
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from tf2_msgs.msg import TFMessage

from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.geometry.rotations import matrix_from_quat
from face_filter.data.face_model_70 import SELLION, mean_face_model_70
from face_filter.data.synthetic import CAMERA, IMAGE_SIZE_PX, synthetic_pose
from face_filter.nodes.common import landmark_qos
from face_filter.nodes.faces import TF_QOS

#: The five points of hri_face_detect's YuNet path: pupils, nose tip, mouth corners.
YUNET_POINTS = (68, 69, 30, 48, 54)
CAMERA_FRAME = "camera_optical_frame"
T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
QOS = landmark_qos("reliable", 100)


@dataclass
class SyntheticFace:
    """One face: its truth per frame (R, T m) and which of the 70 points the detector gives."""

    face_id: str
    rotation: np.ndarray  # (T, 3, 3)
    position_m: np.ndarray  # (T, 3)
    points: tuple[int, ...] = tuple(range(70))
    model_m: np.ndarray = field(default_factory=lambda: mean_face_model_70() / 1000.0)

    @classmethod
    def from_database(cls, face_id: str, user: int, video: int, points=tuple(range(70))):
        pose = synthetic_pose(user, video)
        return cls(
            face_id,
            rotation_matrices(pose[:, 3], pose[:, 4], pose[:, 5]),
            pose[:, :3] / 1000.0,
            tuple(points),
        )

    def truth(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(origin (3,) m, axes (3, 3): columns forward, left, up) of face_<id> at frame k."""
        R, T = self.rotation[k], self.position_m[k]
        axes = np.column_stack([-R[:, 2], R[:, 0], -R[:, 1]])
        return R @ self.model_m[SELLION] + T, axes

    def landmarks(self, k: int, stamp_ns: int) -> FacialLandmarks:
        """What hri_face_detect publishes at frame k: x, y normalised by the image size, c > 0
        for the points it gives, 0 (and x = y = 0) for the others."""
        width, height = IMAGE_SIZE_PX
        p = self.model_m @ self.rotation[k].T + self.position_m[k]
        px = p[:, :2] / p[:, 2:] * CAMERA.focal_length + CAMERA.principal_point
        xy = np.clip(px / [width, height], 0.0, 1.0)
        msg = FacialLandmarks(width=width, height=height)
        msg.header.frame_id = CAMERA_FRAME
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.landmarks = [NormalizedPointOfInterest2D() for _ in range(70)]
        for i in self.points:
            msg.landmarks[i] = NormalizedPointOfInterest2D(
                x=float(xy[i, 0]), y=float(xy[i, 1]), c=0.9
            )
        return msg


def camera_info() -> CameraInfo:
    """The synthetic database's camera as a CameraInfo."""
    (fx, fy), (cx, cy) = CAMERA.focal_length, CAMERA.principal_point
    msg = CameraInfo(width=IMAGE_SIZE_PX[0], height=IMAGE_SIZE_PX[1])
    msg.header.frame_id = CAMERA_FRAME
    msg.k = [float(fx), 0.0, float(cx), 0.0, float(fy), float(cy), 0.0, 0.0, 1.0]
    return msg


class Detector(Node):
    """hri_face_detect's outputs for given faces (module docstring)."""

    def __init__(self, context, name: str = "fake_hri_face_detect") -> None:
        super().__init__(name, context=context)
        self.tracked_pub = self.create_publisher(IdsList, "/humans/faces/tracked", 10)
        self.info_pub = self.create_publisher(CameraInfo, "/camera/camera_info", 10)
        self.landmark_pubs: dict[str, object] = {}

    def publish_frame(self, faces: list[SyntheticFace], k: int, stamp_ns: int) -> None:
        """The tracked list, then each face's landmarks at frame k; publishers of faces no
        longer listed are destroyed (as hri_face_detect does)."""
        ids = [f.face_id for f in faces]
        for face_id in set(self.landmark_pubs) - set(ids):
            self.destroy_publisher(self.landmark_pubs.pop(face_id))
        msg = IdsList(ids=ids)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self.tracked_pub.publish(msg)
        for face in faces:
            pub = self.landmark_pubs.get(face.face_id)
            if pub is None:
                pub = self.landmark_pubs[face.face_id] = self.create_publisher(
                    FacialLandmarks, f"/humans/faces/{face.face_id}/landmarks", QOS
                )
            pub.publish(face.landmarks(k, stamp_ns))


class TfConsumer(Node):
    """/tf as libhri reads it: every TransformStamped kept by (child frame, stamp ns)."""

    def __init__(self, context, name: str = "tf_consumer") -> None:
        super().__init__(name, context=context)
        self.transforms: dict[tuple[str, int], object] = {}
        self.create_subscription(TFMessage, "/tf", self._on_tf, TF_QOS)

    def _on_tf(self, msg: TFMessage) -> None:
        for t in msg.transforms:
            stamp_ns = t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec
            self.transforms[(t.child_frame_id, stamp_ns)] = t

    def lookup(self, target: str, child: str, stamp_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(origin (3,), rotation (3, 3)) of ``child`` in ``target`` at ``stamp_ns``, chaining
        parents as tf2 does; KeyError if a link is missing."""
        origin, rotation = np.zeros(3), np.eye(3)
        frame = child
        while frame != target:
            t = self.transforms[(frame, stamp_ns)]
            r = t.transform.rotation
            R = matrix_from_quat(np.array([r.w, r.x, r.y, r.z]))
            v = t.transform.translation
            origin = R @ origin + [v.x, v.y, v.z]
            rotation = R @ rotation
            frame = t.header.frame_id
        return origin, rotation


def axes_error_deg(rotation: np.ndarray, axes: np.ndarray) -> float:
    """Largest angle between the columns of ``rotation`` and of ``axes``, degrees."""
    cosines = np.clip(np.sum(rotation * axes, axis=0), -1.0, 1.0)
    return float(np.degrees(np.arccos(cosines)).max())
