"""The head-pose product: parameters (:mod:`face_filter.pipeline.head_pose_settings`) →
:class:`HeadPoseSettings` → pose tracker; one measurement cloud → :class:`HeadPoseStep` →
landmarks CDR, head pose and transform messages + counters; a camera frame's faces →
:func:`process_frame` (one batched filter step, the same outputs as each face's own step).

``head_pose_node`` and ``face-filter replay`` (with a head_pose_node parameter file) build their
trackers here and call :meth:`HeadPoseStep.process` for each message, so they publish the same
bytes. Models: ``rigid_head_3d`` (input ``landmarks/measured``, x, y, z m) and ``rigid_head_2d``
(``landmarks/measured_2d``, u, v px); ``filter_type`` ekf or ukf (``core.pose.filters``).

Outputs (all with the measurement's header, stamp and frame, i.e. the camera frame):

- ``landmarks/filtered``: the landmarks reconstructed from the pose, R m_i + T (m), with the
  variances ``var_x, var_y, var_z`` = diag(J_i P J_iᵀ), J_i = [I, −[R m_i]×] on (δT, δθ) (m²), in
  the landmark filters' layout (``pipeline.landmarks.estimate_cdr``). NaN while the face is not
  initialised (too few landmarks seen so far).
- ``head_pose`` geometry_msgs/PoseWithCovarianceStamped: position T (m), orientation q as
  (x, y, z, w); covariance row-major 6×6 on (x, y, z, rotX, rotY, rotZ) = (δT, δθ) of the filter.
  The filter's rotation error is R = Exp(δθ) R̂ about the camera (parent) axes, which is the
  fixed-axis convention of geometry_msgs/PoseWithCovariance, so the block is copied unchanged (m²,
  m·rad, rad²).
- ``head_pose/transform`` geometry_msgs/TransformStamped: header.frame_id the camera frame,
  child_frame_id ``face_<id>`` (REP 155), translation T, rotation q: p_camera = R p_face + T.

Both pose messages are published only for an initialised face. ROS4HRI (``hri.*``,
:mod:`face_filter.pipeline.hri`): each pose also yields the REP-155 ``face_<id>`` / ``gaze_<id>``
transforms for /tf; ``hri.rep155_pose`` puts ``head_pose`` and the transform in ``face_<id>``'s
convention; ``hri.input`` reads hri_msgs/FacialLandmarks (:meth:`HeadPoseStep.process_hri`) with
the 70-point face model; a 70-point model and a known image size add the filtered
FacialLandmarks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped

from face_filter.core.pose import compiled as pose_compiled
from face_filter.core.pose.filters import PoseFilter, make_pose_filter
from face_filter.core.pose.tracking import EnrollingPoseTracker
from face_filter.core.robust.ransac import RansacPoseGate
from face_filter.core.tracker import LandmarkTracker, TrackOutcome
from face_filter.io.pointcloud import MalformedCloudError, cloud_stamp_ns
from face_filter.pipeline.common import FrameRule, decode_pixels, decode_points
from face_filter.pipeline.head_pose_settings import (  # noqa: F401 (the product's names, here too)
    CAMERA_INTRINSICS,
    DEFAULT_RANSAC_THRESHOLD_M,
    DEFAULT_RANSAC_THRESHOLD_PX,
    FACE_MODEL_SOURCES,
    INPUT_TOPICS,
    CameraSettings,
    FaceModelSettings,
    HeadPoseSettings,
    RansacSettings,
    face_model_line,
    head_pose_params,
    head_pose_settings,
    load_camera,
    load_face_model,
    sellion_m,
)
from face_filter.pipeline.hri import (
    N_HRI_LANDMARKS,
    facial_landmarks,
    pixels_from_landmarks,
    rep155_frames,
    rep155_pose,
)
from face_filter.pipeline.landmarks import estimate_cdr_of


def pose_with_covariance(pose_filter: PoseFilter, header: Any) -> PoseWithCovarianceStamped:
    """The filter's pose and its 6×6 covariance (module docstring) with ``header``."""
    msg = PoseWithCovarianceStamped()
    _copy_header(msg.header, header)
    T, (w, x, y, z) = pose_filter.position_m, pose_filter.quat
    position = msg.pose.pose.position
    position.x, position.y, position.z = (float(v) for v in T)
    orientation = msg.pose.pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = (
        float(x),
        float(y),
        float(z),
        float(w),
    )
    msg.pose.covariance = np.ascontiguousarray(pose_filter.pose_covariance, dtype=float).reshape(
        36
    )
    return msg


def pose_transform(pose_filter: PoseFilter, header: Any, child_frame_id: str) -> TransformStamped:
    """The filter's pose as the transform camera ← ``child_frame_id`` (module docstring)."""
    msg = TransformStamped()
    _copy_header(msg.header, header)
    msg.child_frame_id = child_frame_id
    T, (w, x, y, z) = pose_filter.position_m, pose_filter.quat
    translation = msg.transform.translation
    translation.x, translation.y, translation.z = (float(v) for v in T)
    rotation = msg.transform.rotation
    rotation.x, rotation.y, rotation.z, rotation.w = float(x), float(y), float(z), float(w)
    return msg


def _copy_header(target: Any, header: Any) -> None:
    """Stamp and frame of ``header`` (an rclpy Header or a parsed ``CdrHeader``) into
    ``target``."""
    target.stamp.sec, target.stamp.nanosec = header.stamp.sec, header.stamp.nanosec
    target.frame_id = header.frame_id


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _representable(positions: np.ndarray, variances: np.ndarray, P: np.ndarray) -> bool:
    """True when a filter's landmarks and their variances fit float32 and its P is finite (NaN or
    beyond: the filter diverged)."""
    # max is NaN when any element is, and NaN < x is False: the same as all(|x| < max)
    return bool(
        np.abs(positions).max() < _FLOAT32_MAX
        and np.abs(variances).max() < _FLOAT32_MAX
        and np.isfinite(P).all()
    )


@dataclass(frozen=True)
class PoseOutput:
    """What one measurement produced: the outcome and the messages to publish (None: nothing).
    ``frames`` are the REP-155 (face, gaze) transforms for /tf, ``hri_landmarks`` the filtered
    landmarks as hri_msgs/FacialLandmarks (:mod:`face_filter.pipeline.hri`).
    ``numerical_failure`` holds the error text when the filter failed and its tracker was reset;
    ``frame_mismatch`` the text of a frame mismatch under ``frame_check`` warn."""

    outcome: TrackOutcome | None
    landmarks: bytes | None = None
    pose: PoseWithCovarianceStamped | None = None
    transform: TransformStamped | None = None
    numerical_failure: str = ""
    frame_mismatch: str = ""
    frames: tuple[TransformStamped, TransformStamped] | None = None
    hri_landmarks: Any = None
    #: The face has a pose (whether or not its messages were built).
    has_pose: bool = False


@dataclass(frozen=True)
class Wanted:
    """Which outputs a step builds: a node asks for those with a subscriber; replay for all."""

    landmarks: bool = True
    pose: bool = True
    transform: bool = True
    frames: bool = True
    hri_landmarks: bool = True


EVERYTHING = Wanted()


@dataclass(frozen=True)
class Measurement:
    """A decoded message: z (N, d), its header, stamp (ns) and frame-check text."""

    z: np.ndarray
    header: Any
    stamp_ns: int
    frame_mismatch: str


class HeadPoseStep:
    """One face's pose filter: measurement cloud in, :class:`PoseOutput` out.

    The tracker is a ``LandmarkTracker`` of a pose filter, or, for ``face_model.source``
    estimated (``face_model_m`` None), an ``EnrollingPoseTracker`` whose filter is built from the
    step's settings when enrollment ends, so a face enrolled after a live change gets the new
    values. A malformed message raises MalformedCloudError before the tracker is touched. A
    numerical failure of the filter (a P that is no longer positive definite for the UKF's
    Cholesky factor, a singular information matrix, or a state that diverged beyond what the
    float32 messages carry, as absurd inputs can drive it) resets the tracker, which
    re-initialises from the next message, and answers nothing.

    ``face_id`` names the REP-155 frames (``<hri.frame_prefix>face_<id>``); ``image_size``
    (width, height) px, when known, enables the FacialLandmarks output.
    """

    def __init__(
        self,
        settings: HeadPoseSettings,
        face_model_m: np.ndarray | None,
        camera=None,
        child_frame_id: str = "face_0",
        tracker: LandmarkTracker | None = None,
        face_id: str | None = None,
    ) -> None:
        self.settings = settings
        self.camera = camera
        self.child_frame_id = child_frame_id
        self.face_id = face_id if face_id is not None else child_frame_id.removeprefix("face_")
        self.sellion_m = sellion_m(face_model_m)
        self.with_70 = face_model_m is not None and face_model_m.shape[0] == N_HRI_LANDMARKS
        self.image_size: tuple[int, int] | None = None
        self.frame_rule = FrameRule(settings.input)
        if tracker is not None:  # one built elsewhere (tests)
            self.tracker = tracker
        elif face_model_m is None:
            self.tracker = EnrollingPoseTracker(self._build, settings.face_model.estimation_frames)
        else:
            self.tracker = self._build(face_model_m)

    def _build(self, model_m: np.ndarray) -> LandmarkTracker:
        s = self.settings
        pose_filter = make_pose_filter(
            s.filter_type, s.config, model_m, self.camera, s.implementation
        )
        if s.ransac.enabled:
            pose_filter = RansacPoseGate(
                pose_filter, s.ransac.threshold(s.model), s.ransac.hypotheses
            )
        return s.timing.tracker(pose_filter)

    def _decode(self, msg: Any) -> np.ndarray:
        s = self.settings
        if s.model == "rigid_head_2d":
            return decode_pixels(msg, s.n_landmarks)
        return decode_points(msg, s.n_landmarks, s.input.max_abs_coordinate_m)

    def process(self, msg: Any, wanted: Wanted = EVERYTHING) -> PoseOutput:
        """One measurement cloud (``landmarks/measured`` or ``landmarks/measured_2d``)."""
        measurement = self.measure(msg)
        return self.finish(measurement, self.track(measurement), wanted)

    def process_hri(self, msg: Any, wanted: Wanted = EVERYTHING) -> PoseOutput:
        """One hri_msgs/FacialLandmarks (``hri.input``), as :meth:`process`."""
        measurement = self.measure_hri(msg)
        return self.finish(measurement, self.track(measurement), wanted)

    def measure(self, msg: Any) -> Measurement:
        """A cloud decoded and its frame checked; MalformedCloudError before any state changes."""
        z = self._decode(msg)
        frame_mismatch = self.frame_rule.check(msg.header.frame_id)
        return Measurement(z, msg.header, cloud_stamp_ns(msg), frame_mismatch)

    def measure_hri(self, msg: Any) -> Measurement:
        """One hri_msgs/FacialLandmarks: pixels from the normalised points, NaN for c = 0; its
        image size becomes the output's. MalformedCloudError (one line) for a message without
        image size or 70 points."""
        try:
            z, self.image_size = pixels_from_landmarks(msg)
        except ValueError as err:
            raise MalformedCloudError(str(err)) from None
        frame_mismatch = self.frame_rule.check(msg.header.frame_id)
        return Measurement(z, msg.header, cloud_stamp_ns(msg), frame_mismatch)

    def track(self, measurement: Measurement) -> TrackOutcome | str:
        """The tracker's step on a measurement; a numerical failure's text (the tracker reset)
        instead of an outcome."""
        try:
            return self.tracker.process(measurement.z, measurement.stamp_ns)
        except np.linalg.LinAlgError as err:
            self.tracker.reset()
            return str(err)

    def batch_key(self, measurement: Measurement) -> tuple | None:
        """What this face's step shares with the faces it can be batched with
        (:func:`process_frame`): Δt and ``pose.compiled.batch_key``; None when its tracker would
        not just predict and update (a start, a reset, a drop, RANSAC, enrollment, numpy)."""
        tracker = self.tracker
        if type(tracker) is not LandmarkTracker:
            return None
        key = pose_compiled.batch_key(tracker.filter)
        dt_s = tracker.next_dt(measurement.stamp_ns) if key is not None else None
        return None if dt_s is None else (dt_s, *key)

    def set_camera(self, camera) -> None:
        """New intrinsics (a CameraInfo) for this face's filter and the landmarks output."""
        self.camera = camera
        tracker = self.landmark_tracker()
        if tracker is not None and self.settings.model == "rigid_head_2d":
            tracker.filter.camera = camera
            tracker.filter.set_config(tracker.filter.config)

    def finish(
        self, measurement: Measurement, tracked: TrackOutcome | str, wanted: Wanted = EVERYTHING
    ) -> PoseOutput:
        """The outputs of a tracked measurement (those ``wanted``); the divergence check
        resets the tracker whatever is wanted, so the state does not depend on it."""
        header, frame_mismatch = measurement.header, measurement.frame_mismatch
        if isinstance(tracked, str):
            return PoseOutput(None, numerical_failure=tracked, frame_mismatch=frame_mismatch)
        outcome = tracked
        if not outcome.has_estimate:
            return PoseOutput(outcome, frame_mismatch=frame_mismatch)
        tracker = self.tracker
        pose_filter = tracker.filter
        positions, variances = pose_filter.positions, pose_filter.position_variances
        if pose_filter.initialized and not _representable(positions, variances, pose_filter.P):
            tracker.reset()
            return PoseOutput(
                None,
                numerical_failure="the pose diverged (landmarks or covariance not finite in "
                "float32)",
                frame_mismatch=frame_mismatch,
            )
        landmarks = estimate_cdr_of(positions, variances, header) if wanted.landmarks else None
        if not pose_filter.initialized:
            return PoseOutput(outcome, landmarks, frame_mismatch=frame_mismatch)
        hri = self.settings.hri
        frames = pose = transform = None
        if wanted.frames or (hri.rep155_pose and (wanted.transform or wanted.pose)):
            R, T = pose_filter.rotation, pose_filter.position_m
        if wanted.frames or (hri.rep155_pose and wanted.transform):
            frames = rep155_frames(R, T, self.sellion_m, header, self.face_id, hri.frame_prefix)
        if hri.rep155_pose:
            if wanted.pose:
                pose = rep155_pose(R, T, pose_filter.pose_covariance, self.sellion_m, header)
            transform = frames[0] if wanted.transform else None
        else:
            if wanted.pose:
                pose = pose_with_covariance(pose_filter, header)
            if wanted.transform:
                transform = pose_transform(pose_filter, header, self.child_frame_id)
        hri_landmarks = None
        if (
            wanted.hri_landmarks
            and self.with_70
            and self.image_size is not None
            and self.camera is not None
        ):
            hri_landmarks = facial_landmarks(positions, self.camera, self.image_size, header)
        return PoseOutput(
            outcome,
            landmarks,
            pose,
            transform,
            frame_mismatch=frame_mismatch,
            frames=frames if wanted.frames else None,
            hri_landmarks=hri_landmarks,
            has_pose=True,
        )

    def landmark_tracker(self) -> LandmarkTracker | None:
        """The built ``LandmarkTracker`` (None while a face is enrolling)."""
        tracker = self.tracker
        return tracker.tracker if isinstance(tracker, EnrollingPoseTracker) else tracker

    def update_settings(self, settings: HeadPoseSettings) -> None:
        """A live change: the new config and time rules into the running filter."""
        self.settings = settings
        tracker = self.landmark_tracker()
        if tracker is not None:
            tracker.filter.set_config(settings.config)
            settings.timing.apply(tracker)

    def counters(self) -> dict[str, str]:
        """``ransac_gated_landmarks``, the landmark-updates RANSAC left out, when
        ``pose.ransac.enabled`` (the pose filters keep no other counters beyond the tracker's)."""
        if not self.settings.ransac.enabled:
            return {}
        tracker = self.landmark_tracker()
        gated = tracker.filter.gated_total if tracker is not None else 0
        return {"ransac_gated_landmarks": str(gated)}


def process_frame(
    items: Sequence[tuple[HeadPoseStep, Measurement]], wanted: Sequence[Wanted] | None = None
) -> list[PoseOutput]:
    """The faces of one camera frame: each (step, measurement) gives what ``step.finish(m,
    step.track(m))`` gives, in order, but the faces whose trackers just predict and update with
    the same Δt, kind and model (:meth:`HeadPoseStep.batch_key`) step together, one batched
    kernel call (``pose.compiled.step_filters``, bit for bit each face's own step). A face
    listed twice, or a batch whose kernel fails numerically, is stepped one face at a time."""
    tracked: list[TrackOutcome | str | None] = [None] * len(items)
    groups: dict[tuple, list[int]] = {}
    if len({id(step) for step, _ in items}) == len(items):
        for i, (step, measurement) in enumerate(items):
            key = step.batch_key(measurement)
            if key is not None:
                groups.setdefault(key, []).append(i)
    for key, members in groups.items():
        if len(members) < 2:
            continue
        trackers = [items[i][0].tracker for i in members]
        try:
            nis = pose_compiled.step_filters(
                [t.filter for t in trackers], key[0], [items[i][1].z for i in members]
            )
        except np.linalg.LinAlgError:
            continue  # stepped one at a time below, which resets the failing face
        for i, tracker, nis_i in zip(members, trackers, nis):
            tracked[i] = tracker.record_update(items[i][1].stamp_ns, key[0], nis_i)
    outputs = []
    for i, (step, measurement) in enumerate(items):
        result = tracked[i] if tracked[i] is not None else step.track(measurement)
        outputs.append(
            step.finish(measurement, result, EVERYTHING if wanted is None else wanted[i])
        )
    return outputs
