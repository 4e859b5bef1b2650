"""ROS4HRI (REP-155) for the head-pose product: ``hri.*`` parameters, the hri_msgs input and the
REP-155 outputs, as messages built from numpy (no node here).

Input (``hri.input``): the faces listed on ``<faces_namespace>/tracked`` (hri_msgs/IdsList), each
read from ``<faces_namespace>/<id>/landmarks`` (hri_msgs/FacialLandmarks: 70 points, x, y
normalised to [0, 1] by the image width and height, confidence c). :func:`pixels_from_landmarks`
turns one message into (70, 2) px, u = x · width, v = y · height, NaN where c = 0 (a point the
detector did not give: hri_face_detect's YuNet path gives only the pupils 68, 69, the nose 30 and
the mouth corners 48, 54). The camera is the latest ``sensor_msgs/CameraInfo`` (K = [fx 0 cx;
0 fy cy; 0 0 1]), the ``camera.*`` parameters until one arrives.

Outputs (:func:`rep155_frames`, :func:`rep155_pose`), from the filter's p = R m + T through
:mod:`face_filter.core.geometry.rep155` (the one conversion):

- /tf: ``<prefix>face_<id>`` in the measurement's (camera) frame, origin at the sellion, x out of
  the face, z to the scalp, and ``<prefix>gaze_<id>`` in ``<prefix>face_<id>``, z along the gaze
  (the face's forward axis: no eye gaze is estimated);
- ``head_pose`` / ``head_pose/transform`` with ``hri.rep155_pose``: the ``face_<id>`` pose, its
  covariance J Σ Jᵀ with J = [[I, −[R s]×], [0, I]]
  (``core.geometry.rep155.face_pose_covariance``);
- ``<faces_namespace>/<id>/<hri.landmarks_topic>``: the filtered landmarks as
  hri_msgs/FacialLandmarks (:func:`facial_landmarks`), the model's 70 points R m + T projected
  through the camera, normalised by the image size and clamped to [0, 1] as hri_face_detect does,
  c = 1 for a point in the image, 0 for one behind the camera;
- ``<faces_namespace>/tracked`` (IdsList) with ``hri.publish_tracked``: the faces with a pose.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped

from face_filter.core.geometry import rep155
from face_filter.pipeline.parameters import Param, SettingsError

N_HRI_LANDMARKS = 70
TRACKED_TOPIC = "tracked"
LANDMARKS_TOPIC = "landmarks"


def hri_params() -> tuple[Param, ...]:
    """The ``hri.*`` rows of ``head_pose_node`` (module docstring)."""
    return (
        Param(
            "hri.input",
            False,
            "Read faces the ROS4HRI way: follow <faces_namespace>/tracked (hri_msgs/IdsList) and "
            "read <faces_namespace>/<id>/landmarks (hri_msgs/FacialLandmarks, c = 0 unseen); "
            "needs model rigid_head_2d; face model face_model.path (70 points) or the 70-point "
            "mean face; intrinsics from camera.info_topic (CameraInfo), camera.* until one comes",
            read_only=True,
            field="hri.input",
        ),
        Param(
            "hri.publish_tracked",
            False,
            "Publish <faces_namespace>/tracked (IdsList of the faces with a pose): face_filter "
            "is the face source (not with hri.input, which reads that topic)",
            read_only=True,
            field="hri.publish_tracked",
        ),
        Param(
            "hri.frame_prefix",
            "",
            "Prefix of the /tf child frames <prefix>face_<id>, <prefix>gaze_<id> (e.g. "
            "'filtered_' beside hri_face_detect, which broadcasts face_<id>)",
            read_only=True,
            field="hri.frame_prefix",
        ),
        Param(
            "hri.rep155_pose",
            False,
            "head_pose and head_pose/transform in REP-155's face_<id> convention (origin at the "
            "sellion, x out of the face, z up; covariance moved there); false: the face model's "
            "frame",
            read_only=True,
            field="hri.rep155_pose",
        ),
        Param(
            "hri.landmarks_topic",
            "landmarks_filtered",
            "Per-face topic <faces_namespace>/<id>/<this> of the filtered landmarks as "
            "hri_msgs/FacialLandmarks (70-point face model and a known image size); empty = off",
            read_only=True,
            field="hri.landmarks_topic",
        ),
    )


@dataclass(frozen=True)
class HriSettings:
    """The ``hri.*`` parameters (:func:`hri_params`)."""

    input: bool = False
    publish_tracked: bool = False
    frame_prefix: str = ""
    rep155_pose: bool = False
    landmarks_topic: str = "landmarks_filtered"


def check_hri(hri: HriSettings, model: str, face_source: str) -> None:
    """SettingsError (one line, naming the parameter) for an ``hri.*`` combination that cannot
    run."""
    if hri.input and model != "rigid_head_2d":
        raise SettingsError(
            f"invalid parameter 'hri.input' = true: hri_msgs/FacialLandmarks are 2D, set model "
            f"rigid_head_2d (got {model!r})"
        )
    if hri.input and face_source == "estimated":
        raise SettingsError(
            "invalid parameter 'face_model.source' = 'estimated' with hri.input: a monocular "
            "model would need structure from motion"
        )
    if hri.input and hri.publish_tracked:
        raise SettingsError(
            "invalid parameter 'hri.publish_tracked' = true with hri.input: the node reads "
            "<faces_namespace>/tracked from the detector"
        )
    if hri.landmarks_topic and not re.fullmatch(
        r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*", hri.landmarks_topic
    ):
        raise SettingsError(
            f"invalid parameter 'hri.landmarks_topic' = {hri.landmarks_topic!r}: a relative ROS "
            "name (tokens of letters, digits, _, not starting with a digit) or empty"
        )
    if hri.frame_prefix and not all(c.isalnum() or c in "_/" for c in hri.frame_prefix):
        raise SettingsError(
            f"invalid parameter 'hri.frame_prefix' = {hri.frame_prefix!r}: letters, digits, _ "
            "and / only"
        )


def tracked_topic(namespace: str) -> str:
    """``<faces_namespace>/tracked``, e.g. ``/humans/faces/tracked``."""
    return f"{namespace.rstrip('/')}/{TRACKED_TOPIC}"


# -- input ----------------------------------------------------------------------------------------
def pixels_from_landmarks(msg: Any) -> tuple[np.ndarray, tuple[int, int]]:
    """(70, 2) px and (width, height) of one hri_msgs/FacialLandmarks: u = x · width,
    v = y · height; NaN for c = 0 (not given) or a non-finite coordinate. ValueError (one line)
    for a message without image size or with a point count other than 70."""
    width, height = int(msg.width), int(msg.height)
    if width <= 0 or height <= 0:
        raise ValueError(f"FacialLandmarks without image size (width {width}, height {height})")
    points = msg.landmarks
    if len(points) != N_HRI_LANDMARKS:
        raise ValueError(f"FacialLandmarks with {len(points)} points, expected {N_HRI_LANDMARKS}")
    xyc = np.array([(p.x, p.y, p.c) for p in points], dtype=float)
    px = xyc[:, :2] * [width, height]
    unseen = ~(xyc[:, 2] > 0) | ~np.isfinite(px).all(axis=1)
    px[unseen] = np.nan
    return px, (width, height)


def camera_from_info(msg: Any):
    """Pinhole intrinsics (px) of a sensor_msgs/CameraInfo from K; None when K is unset (fx or
    fy ≤ 0), as a driver's uncalibrated CameraInfo is."""
    from face_filter.data.upna import CameraParameters

    k = [float(v) for v in msg.k]
    fx, cx, fy, cy = k[0], k[2], k[4], k[5]
    if not (fx > 0 and fy > 0 and np.isfinite([fx, fy, cx, cy]).all()):
        return None
    return CameraParameters(focal_length=np.array([fx, fy]), principal_point=np.array([cx, cy]))


# -- outputs --------------------------------------------------------------------------------------
def _transform(header: Any, parent: str, child: str, frame: rep155.FrameTransform):
    msg = TransformStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = header.stamp.sec, header.stamp.nanosec
    msg.header.frame_id = parent
    msg.child_frame_id = child
    t = msg.transform.translation
    t.x, t.y, t.z = (float(v) for v in frame.translation_m)
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in frame.quat_xyzw)
    return msg


#: ``gaze_<id>`` in ``face_<id>`` is the same for every face and message.
_GAZE_IN_FACE = rep155.gaze_in_face()


def rep155_frames(
    rotation: np.ndarray,
    translation_m: np.ndarray,
    sellion_m: np.ndarray,
    header: Any,
    face_id: str,
    prefix: str = "",
) -> tuple[TransformStamped, TransformStamped]:
    """``<prefix>face_<id>`` in ``header.frame_id`` and ``<prefix>gaze_<id>`` in
    ``<prefix>face_<id>`` (module docstring), stamped with ``header.stamp``.

    Examples
    --------
    >>> from std_msgs.msg import Header
    >>> face, gaze = rep155_frames(np.eye(3), np.zeros(3), np.zeros(3), Header(), "7")
    >>> face.child_frame_id, gaze.header.frame_id, gaze.child_frame_id
    ('face_7', 'face_7', 'gaze_7')
    >>> [round(v, 3) for v in (face.transform.rotation.x, face.transform.rotation.y,
    ...                        face.transform.rotation.z, face.transform.rotation.w)]
    [0.5, 0.5, -0.5, 0.5]
    """
    face_frame = prefix + rep155.face_frame_id(face_id)
    face = rep155.face_frame(rotation, translation_m, sellion_m)
    return (
        _transform(header, header.frame_id, face_frame, face),
        _transform(header, face_frame, prefix + rep155.gaze_frame_id(face_id), _GAZE_IN_FACE),
    )


def rep155_pose(
    rotation: np.ndarray,
    translation_m: np.ndarray,
    covariance: np.ndarray,
    sellion_m: np.ndarray,
    header: Any,
) -> PoseWithCovarianceStamped:
    """The ``face_<id>`` pose in ``header.frame_id`` with its 6 × 6 covariance (module
    docstring)."""
    face = rep155.face_frame(rotation, translation_m, sellion_m)
    msg = PoseWithCovarianceStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = header.stamp.sec, header.stamp.nanosec
    msg.header.frame_id = header.frame_id
    p = msg.pose.pose.position
    p.x, p.y, p.z = (float(v) for v in face.translation_m)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in face.quat_xyzw)
    sigma = rep155.face_pose_covariance(covariance, rotation, sellion_m)
    msg.pose.covariance = np.ascontiguousarray(sigma, dtype=float).reshape(36)
    return msg


def facial_landmarks(points_m: np.ndarray, camera, size: tuple[int, int], header: Any):
    """hri_msgs/FacialLandmarks of 70 camera-frame points (m) seen through ``camera`` in an image
    of ``size`` = (width, height) px (module docstring)."""
    from hri_msgs.msg import FacialLandmarks, NormalizedPointOfInterest2D

    width, height = size
    points_m = np.asarray(points_m, dtype=float)
    z = points_m[:, 2]
    in_front = np.isfinite(points_m).all(axis=1) & (z > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        px = points_m[:, :2] / z[:, None] * camera.focal_length + camera.principal_point
    xy = np.clip(px / [width, height], 0.0, 1.0)
    msg = FacialLandmarks()
    msg.header.stamp.sec, msg.header.stamp.nanosec = header.stamp.sec, header.stamp.nanosec
    msg.header.frame_id = header.frame_id
    msg.width, msg.height = int(width), int(height)
    msg.landmarks = [
        NormalizedPointOfInterest2D(x=float(x), y=float(y), c=1.0)
        if seen
        else NormalizedPointOfInterest2D()
        for (x, y), seen in zip(xy, in_front)
    ]
    return msg
