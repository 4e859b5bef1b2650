"""What both filter products share: the parameters of the tracker's time rules, QoS, diagnostics,
several faces and the input checks; and the decoding of one measurement cloud.

Rows (:class:`~face_filter.pipeline.parameters.Param`) are grouped as the settings hold them:
``timing.*`` (:class:`TrackerTiming`), ``faces.*`` (:class:`FaceSettings`), ``node.*``
(:class:`NodeSettings`) and ``input.*`` (:class:`InputSettings`).

Input contract of a measurement cloud (:func:`decode_points`): the layout checks of
:func:`face_filter.io.pointcloud.cloud_to_points` (count ``n_landmarks``), no padded rows
(data length = width·height·point_step), and, for metric clouds, every finite coordinate within
``max_abs_coordinate_m`` of the camera: a float32 cloud may carry 3e38 m, which no camera sees and
which drives a filter's covariance to overflow; and a header stamp whose ``nanosec`` is in [0, 1e9)
(:func:`face_filter.io.pointcloud.cloud_stamp_ns`, also for hri_msgs/FacialLandmarks). Such a
message is malformed: rejected, counted, state unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from face_filter.core.faces import FACE_ID_SOURCES, check_namespace_prefix
from face_filter.core.tracker import LandmarkTracker
from face_filter.io.pointcloud import MalformedCloudError, cloud_to_pixels, cloud_to_points
from face_filter.pipeline.parameters import Param, SettingsError, grouped

N_LANDMARKS = 54
MAX_QOS_DEPTH = 100_000
RELIABILITIES = ("reliable", "best_effort")
DEFAULT_MAX_ABS_COORDINATE_M = 100.0
FRAME_CHECKS = ("ignore", "warn", "reject")  # not "off": YAML reads an unquoted off as false

QOS_PARAMS = (
    Param(
        "qos_reliability",
        "reliable",
        "QoS reliability of the landmark topics: 'reliable' (a replay loses nothing) or "
        "'best_effort' (sensor-data style)",
        choices=RELIABILITIES,
        read_only=True,
        field="node.qos_reliability",
    ),
    Param(
        "qos_depth",
        100,
        "QoS KEEP_LAST history depth of the landmark topics, messages",
        low=1,
        high=MAX_QOS_DEPTH,
        read_only=True,
        field="node.qos_depth",
    ),
)

TRACKER_PARAMS = (
    Param(
        "implementation",
        "fast",
        "'fast' (batched per-landmark filters) or 'reference' (filterpy full state, slow)",
        choices=("fast", "reference"),
        read_only=True,
        field="implementation",
    ),
    Param(
        "n_landmarks",
        N_LANDMARKS,
        "Landmarks per message (points per cloud)",
        low=1,
        high=100_000,
        read_only=True,
        field="n_landmarks",
    ),
    Param(
        "dt",
        0.0,
        "Fixed time step, s; 0 = from header stamps",
        low=0.0,
        high=10.0,
        field="timing.dt_s",
    ),
    Param(
        "reset_jump_s",
        1.0,
        "A stamp older than the last one by more than this resets the filter, s",
        low=1.0e-3,
        high=1.0e6,
        field="timing.reset_jump_s",
    ),
    Param(
        "max_gap_s",
        0.0,
        "A stamp newer than the last one by more than this re-initialises the filter instead "
        "of extrapolating across the gap, s; 0 = never",
        low=0.0,
        high=1.0e6,
        field="timing.max_gap_s",
    ),
)

INPUT_PARAMS = (
    Param(
        "max_abs_coordinate_m",
        DEFAULT_MAX_ABS_COORDINATE_M,
        "A measurement with a finite coordinate beyond +-this is rejected as malformed, m; "
        "0 = no bound",
        low=0.0,
        high=1.0e9,
        read_only=True,
        field="input.max_abs_coordinate_m",
    ),
    Param(
        "frame_id",
        "",
        "The measurements' expected header.frame_id (the camera frame); '' = the first message's",
        read_only=True,
        field="input.frame_id",
    ),
    Param(
        "frame_check",
        "warn",
        "A measurement in another frame than frame_id: 'ignore' (accepted), 'warn' (accepted, "
        "throttled warning, counted), 'reject' (rejected as malformed, counted)",
        choices=FRAME_CHECKS,
        read_only=True,
        field="input.frame_check",
    ),
)

DIAGNOSTICS_PARAMS = (
    Param(
        "diagnostics_period_s",
        1.0,
        "Period of /diagnostics, s",
        low=0.05,
        high=60.0,
        read_only=True,
        field="node.diagnostics_period_s",
    ),
)


def face_params(input_topic: str, pose: bool) -> tuple[Param, ...]:
    """Several faces (``nodes.base`` documents the modes); ``broadcast_tf`` for the pose node."""
    rows = (
        Param(
            "face_id_source",
            "none",
            "Where a message's face id comes from: 'none' (one face, id face_id), 'frame_id' "
            "(the face_<id> suffix of header.frame_id), 'namespace' (topics "
            f"<faces_namespace>/<id>/{input_topic})",
            choices=FACE_ID_SOURCES,
            read_only=True,
            field="faces.source",
        ),
        Param(
            "face_id",
            "0",
            "The face id with face_id_source 'none'"
            + (": head_pose/transform's child frame is face_<face_id>" if pose else ""),
            read_only=True,
            field="faces.face_id",
        ),
        Param(
            "faces_namespace",
            "/humans/faces",
            "Absolute prefix of the per-face topics (ROS4HRI): inputs (namespace mode) and "
            "outputs of face <id> are <faces_namespace>/<id>/...",
            read_only=True,
            field="faces.namespace",
        ),
        Param(
            "face_timeout_s",
            2.0,
            "A face not heard from for this long is dropped (tracker, publishers), s",
            low=0.01,
            high=3600.0,
            read_only=True,
            field="faces.timeout_s",
        ),
        Param(
            "max_faces",
            64,
            "Most faces tracked at once; a new face beyond it is rejected (counted) until "
            "one times out",
            low=1,
            high=10_000,
            read_only=True,
            field="faces.max_faces",
        ),
        Param(
            "face_discovery_period_s",
            0.5,
            "Period of the topic discovery in namespace mode, s",
            low=0.01,
            high=60.0,
            read_only=True,
            field="faces.discovery_period_s",
        ),
        Param(
            "camera_frame_id",
            "camera_optical_frame",
            "Frame of the outputs when a frame_id-mode measurement's frame is only face_<id>",
            read_only=True,
            field="faces.camera_frame_id",
        ),
    )
    if not pose:
        return rows
    return rows + (
        Param(
            "broadcast_tf",
            True,
            "Broadcast each face's REP-155 frames face_<id>, gaze_<id> on /tf "
            "(tf2_msgs/TFMessage with tf2_ros's broadcaster QoS)",
            read_only=True,
            field="faces.broadcast_tf",
        ),
    )


@dataclass(frozen=True)
class TrackerTiming:
    """The tracker's time rules (``core.tracker.LandmarkTracker``): fixed ``dt_s`` (0 = stamps),
    ``reset_jump_s``, ``max_gap_s`` (s)."""

    dt_s: float = 0.0
    reset_jump_s: float = 1.0
    max_gap_s: float = 0.0

    def apply(self, tracker: LandmarkTracker) -> None:
        """Set these on a running tracker (live change)."""
        tracker.dt_s, tracker.reset_jump_s, tracker.max_gap_s = (
            float(self.dt_s),
            float(self.reset_jump_s),
            float(self.max_gap_s),
        )

    def tracker(self, landmark_filter: Any) -> LandmarkTracker:
        """``landmark_filter`` in a tracker with these rules."""
        return LandmarkTracker(
            landmark_filter,
            dt_s=float(self.dt_s),
            reset_jump_s=float(self.reset_jump_s),
            max_gap_s=float(self.max_gap_s),
        )


@dataclass(frozen=True)
class FaceSettings:
    """Several faces: the ``face_*`` parameters (:func:`face_params`)."""

    source: str = "none"
    face_id: str = "0"
    namespace: str = "/humans/faces"
    timeout_s: float = 2.0
    max_faces: int = 64
    discovery_period_s: float = 0.5
    camera_frame_id: str = "camera_optical_frame"
    broadcast_tf: bool = True


@dataclass(frozen=True)
class NodeSettings:
    """What only the node uses: QoS and the diagnostics period."""

    qos_reliability: str = "reliable"
    qos_depth: int = 100
    diagnostics_period_s: float = 1.0


@dataclass(frozen=True)
class InputSettings:
    """Input checks (module docstring): the coordinate bound (m, 0 = none) and the frame rule."""

    max_abs_coordinate_m: float = DEFAULT_MAX_ABS_COORDINATE_M
    frame_id: str = ""
    frame_check: str = "warn"


def shared_groups(table, values: Mapping[str, Any]) -> dict[str, Any]:
    """The shared settings objects built from resolved ``values``: ``timing``, ``faces``,
    ``node``, ``input``; SettingsError (naming the parameter) for a bad ``faces_namespace``."""
    faces = FaceSettings(**grouped(table, values, "faces"))
    if faces.source != "none":
        try:
            check_namespace_prefix(faces.namespace)
        except ValueError as err:
            raise SettingsError(f"invalid parameter 'faces_namespace': {err}") from None
    return {
        "timing": TrackerTiming(**grouped(table, values, "timing")),
        "faces": faces,
        "node": NodeSettings(**grouped(table, values, "node")),
        "input": InputSettings(**grouped(table, values, "input")),
    }


def require_unpadded(msg: Any) -> None:
    """A landmark message whose data length ≠ width·height·point_step is malformed. The generic
    decoder also reads padded rows (row_step > point_step·width, valid PointCloud2 from other
    tools, e.g. in bags); the filters' input contract does not."""
    expected = msg.width * msg.height * msg.point_step
    if len(msg.data) != expected:
        raise MalformedCloudError(
            f"data has {len(msg.data)} bytes, expected width·height·point_step = {expected} "
            f"(padded rows are not accepted on landmarks/measured)"
        )


def decode_points(msg: Any, n_landmarks: int, max_abs_coordinate_m: float) -> np.ndarray:
    """(N, 3) m of a measurement cloud under the input contract (module docstring);
    MalformedCloudError otherwise, before anything is changed."""
    z_m = cloud_to_points(msg, expected_count=n_landmarks)
    require_unpadded(msg)
    check_plausible(z_m, max_abs_coordinate_m)
    return z_m


def decode_pixels(msg: Any, n_landmarks: int) -> np.ndarray:
    """(N, 2) px (u, v) of a 2D measurement cloud; MalformedCloudError as :func:`decode_points`
    (no metric bound: pixels are not metres)."""
    z_px = cloud_to_pixels(msg, n_landmarks)
    require_unpadded(msg)
    return z_px


def check_plausible(z_m: np.ndarray, max_abs_coordinate_m: float) -> None:
    """MalformedCloudError if a finite coordinate of ``z_m`` is beyond ±``max_abs_coordinate_m``
    (0 = no bound); NaN (an occluded landmark) passes."""
    if not max_abs_coordinate_m:
        return
    with np.errstate(invalid="ignore"):
        beyond = np.abs(z_m) > max_abs_coordinate_m
    if beyond.any():
        worst = float(np.nanmax(np.where(beyond, np.abs(z_m), np.nan)))
        raise MalformedCloudError(
            f"a coordinate of {worst:.3g} m is beyond max_abs_coordinate_m = "
            f"{max_abs_coordinate_m} m"
        )


class FrameRule:
    """The measurements' frame check (``frame_id``, ``frame_check``): the expected frame is
    ``frame_id``, or ("") the first checked message's ``header.frame_id`` ("" included).
    :meth:`check` returns "" for a message in that frame, else the mismatch's text (``warn``), or
    raises MalformedCloudError (``reject``); ``ignore`` accepts any frame."""

    def __init__(self, settings: InputSettings) -> None:
        self.mode = settings.frame_check
        self.expected: str | None = settings.frame_id or None

    def check(self, frame_id: str) -> str:
        if self.mode == "ignore":
            return ""
        if self.expected is None:
            self.expected = frame_id
            return ""
        if frame_id == self.expected:
            return ""
        text = (
            f"header.frame_id {frame_id!r} is not the measurements' frame {self.expected!r} "
            f"(frame_check {self.mode})"
        )
        if self.mode == "reject":
            raise MalformedCloudError(text)
        return text
