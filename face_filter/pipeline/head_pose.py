"""The head-pose product: parameters → :class:`HeadPoseSettings` → pose tracker; one measurement
cloud → :class:`HeadPoseStep` → landmarks CDR, head pose and transform messages + counters.

``head_pose_node`` and ``face-filter replay`` (with a head_pose_node parameter file) build their
trackers here and call :meth:`HeadPoseStep.process` for each message, so they publish the same
bytes. Models: ``rigid_head_3d`` (input ``landmarks/measured``, x, y, z m) and ``rigid_head_2d``
(``landmarks/measured_2d``, u, v px); ``filter_type`` ekf or ukf (``core.pose_filters``).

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

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped

from face_filter.core.metrics import MM_PER_M
from face_filter.core.pose_filters import POSE_FILTER_KINDS, PoseFilter, make_pose_filter
from face_filter.core.pose_models import POSE_MODEL_NAMES, PoseFilterConfig
from face_filter.core.pose_tracking import EnrollingPoseTracker
from face_filter.core.ransac import DEFAULT_HYPOTHESES, RansacPoseGate
from face_filter.core.tracker import LandmarkTracker, TrackOutcome
from face_filter.io.pointcloud import MalformedCloudError, cloud_stamp_ns
from face_filter.pipeline.common import (
    DIAGNOSTICS_PARAMS,
    INPUT_PARAMS,
    QOS_PARAMS,
    TRACKER_PARAMS,
    FaceSettings,
    FrameRule,
    InputSettings,
    NodeSettings,
    TrackerTiming,
    decode_pixels,
    decode_points,
    face_params,
    shared_groups,
)
from face_filter.pipeline.hri import (
    N_HRI_LANDMARKS,
    HriSettings,
    check_hri,
    facial_landmarks,
    hri_params,
    pixels_from_landmarks,
    rep155_frames,
    rep155_pose,
)
from face_filter.pipeline.landmarks import estimate_cdr_of
from face_filter.pipeline.parameters import Param, SettingsError, grouped, resolve
from face_filter.pipeline.profiles import profile_param

FACE_MODEL_SOURCES = ("dataset", "estimated", "mean70")
# RANSAC inlier bounds: 8 sigma of the default measurement noise (1 mm, 1 px), about where a
# detector's mislabelled point starts to bias the pose; the robustness study measures them.
DEFAULT_RANSAC_THRESHOLD_M = 0.008
DEFAULT_RANSAC_THRESHOLD_PX = 8.0
CAMERA_INTRINSICS = ("camera.fx", "camera.fy", "camera.cx", "camera.cy")
CAMERA_INFO_TOPIC = "/camera/camera_info"
INPUT_TOPICS = {"rigid_head_3d": "landmarks/measured", "rigid_head_2d": "landmarks/measured_2d"}
_DEFAULTS = PoseFilterConfig()
_CAMERA_RULE = "all of camera.fx, fy, cx, cy > 0, or all 0"


def head_pose_params() -> tuple[Param, ...]:
    """Every parameter of ``head_pose_node``. Units: m, s, rad, px."""
    d = _DEFAULTS
    return (
        Param(
            "filter_type",
            "ekf",
            "Pose filter: 'ekf' or 'ukf' (error-state on the rotation manifold)",
            choices=POSE_FILTER_KINDS,
            read_only=True,
            field="filter_type",
        ),
        profile_param(),
        Param(
            "model",
            d.model,
            "rigid_head_3d (input landmarks/measured, m) or rigid_head_2d "
            "(landmarks/measured_2d, u v px; needs the camera); docs/results/POSE.md",
            choices=POSE_MODEL_NAMES,
            read_only=True,
            field="config.model",
        ),
        *TRACKER_PARAMS,
        Param(
            "dataset",
            "",
            "UPNA-layout root giving the face model (face_model.path empty) and "
            "Camera_parameters.mat (camera.path empty and camera.fx..cy 0); empty = the embedded "
            "synthetic database",
            read_only=True,
            field="face_model.dataset",
        ),
        Param(
            "user",
            1,
            "Whose face model in dataset (1-based)",
            low=1,
            high=99,
            read_only=True,
            field="face_model.user",
        ),
        Param(
            "face_model.source",
            "dataset",
            "'dataset' (face_model.path, or dataset/user), 'estimated' (generalized Procrustes "
            "over each face's first face_model.estimation_frames frames; rigid_head_3d only) or "
            "'mean70' (the 70-point mean face, n_landmarks 70: detect --layout ros4hri70)",
            choices=FACE_MODEL_SOURCES,
            read_only=True,
            field="face_model.source",
        ),
        Param(
            "face_model.path",
            "",
            "A 54x3 face model file, mm (UPNA user_XX_model3D.txt); empty = dataset/user's",
            read_only=True,
            field="face_model.path",
        ),
        Param(
            "face_model.estimation_frames",
            10,
            "face_model.source estimated: K frames collected (nothing published) before the "
            "model is estimated and the filter starts",
            low=2,
            high=10_000,
            read_only=True,
            field="face_model.estimation_frames",
        ),
        Param(
            "camera.info_topic",
            CAMERA_INFO_TOPIC,
            "rigid_head_2d: the camera's sensor_msgs/CameraInfo, whose K replaces the camera.* "
            "fallback (the detector's and a camera driver's /camera/camera_info)",
            read_only=True,
            field="camera.info_topic",
        ),
        Param(
            "camera.path",
            "",
            "rigid_head_2d: a Camera_parameters.mat; empty = dataset's",
            read_only=True,
            field="camera.path",
        ),
        Param(
            "camera.fx",
            0.0,
            "rigid_head_2d: focal length f_x, px; 0 (all four) = from camera.path",
            low=0.0,
            high=1.0e6,
            read_only=True,
            constraints=_CAMERA_RULE,
            field="camera.fx",
        ),
        Param(
            "camera.fy",
            0.0,
            "rigid_head_2d: focal length f_y, px",
            low=0.0,
            high=1.0e6,
            read_only=True,
            constraints=_CAMERA_RULE,
            field="camera.fy",
        ),
        Param(
            "camera.cx",
            0.0,
            "rigid_head_2d: principal point c_x, px",
            low=0.0,
            high=1.0e6,
            read_only=True,
            constraints=_CAMERA_RULE,
            field="camera.cx",
        ),
        Param(
            "camera.cy",
            0.0,
            "rigid_head_2d: principal point c_y, px",
            low=0.0,
            high=1.0e6,
            read_only=True,
            constraints=_CAMERA_RULE,
            field="camera.cy",
        ),
        Param(
            "pose.measurement_noise_std",
            d.measurement_noise_std,
            "rigid_head_3d: sigma_m of the 3D landmarks, m (R = sigma_m^2 I)",
            low=1.0e-6,
            high=1.0,
            field="config.measurement_noise_std",
        ),
        Param(
            "pose.pixel_noise_std",
            d.pixel_noise_std,
            "rigid_head_2d: sigma_px of the 2D landmarks, px (R = sigma_px^2 I)",
            low=1.0e-3,
            high=100.0,
            field="config.pixel_noise_std",
        ),
        Param(
            "pose.acceleration_noise_std",
            d.acceleration_noise_std,
            "sigma_a, white linear acceleration std, m/s^2",
            low=1.0e-6,
            high=1000.0,
            field="config.acceleration_noise_std",
        ),
        Param(
            "pose.angular_acceleration_noise_std",
            d.angular_acceleration_noise_std,
            "sigma_alpha, white angular acceleration std, rad/s^2",
            low=1.0e-6,
            high=1000.0,
            field="config.angular_acceleration_noise_std",
        ),
        Param(
            "pose.velocity_noise_std",
            d.velocity_noise_std,
            "sigma_v, prior std of the initial velocity, m/s (used at the next initialisation)",
            low=1.0e-6,
            high=100.0,
            field="config.velocity_noise_std",
        ),
        Param(
            "pose.angular_velocity_noise_std",
            d.angular_velocity_noise_std,
            "sigma_omega, prior std of the initial angular velocity, rad/s (next initialisation)",
            low=1.0e-6,
            high=100.0,
            field="config.angular_velocity_noise_std",
        ),
        Param(
            "pose.ukf.alpha",
            d.alpha,
            "Pose UKF: Merwe alpha (n = 12)",
            low=1.0e-6,
            high=1.0,
            field="config.alpha",
        ),
        Param(
            "pose.ukf.beta",
            d.beta,
            "Pose UKF: Merwe beta",
            low=0.0,
            high=10.0,
            field="config.beta",
        ),
        Param(
            "pose.ukf.kappa",
            d.kappa,
            "Pose UKF: Merwe kappa",
            low=-2.0,
            high=100.0,
            field="config.kappa",
        ),
        Param(
            "pose.ransac.enabled",
            False,
            "Rigid-head RANSAC of the face model before each update: landmarks it flags are "
            "left out of that update (counted in /diagnostics); docs/results/ROBUSTNESS.md",
            read_only=True,
            field="ransac.enabled",
        ),
        Param(
            "pose.ransac.threshold_m",
            DEFAULT_RANSAC_THRESHOLD_M,
            "rigid_head_3d: RANSAC inlier bound tau on a landmark's residual, m",
            low=1.0e-5,
            high=1.0,
            read_only=True,
            field="ransac.threshold_m",
        ),
        Param(
            "pose.ransac.threshold_px",
            DEFAULT_RANSAC_THRESHOLD_PX,
            "rigid_head_2d: RANSAC inlier bound tau on a landmark's reprojection residual, px",
            low=0.01,
            high=1000.0,
            read_only=True,
            field="ransac.threshold_px",
        ),
        Param(
            "pose.ransac.hypotheses",
            DEFAULT_HYPOTHESES,
            "RANSAC minimal sets tried per face and frame (3 points 3D, 4 points 2D)",
            low=1,
            high=10_000,
            read_only=True,
            field="ransac.hypotheses",
        ),
        *INPUT_PARAMS,
        *DIAGNOSTICS_PARAMS,
        *QOS_PARAMS,
        *face_params("landmarks/measured (or landmarks/measured_2d)", pose=True),
        *hri_params(),
    )


@dataclass(frozen=True)
class FaceModelSettings:
    """Where the face model comes from (``face_model.*``, ``dataset``, ``user``)."""

    source: str = "dataset"
    path: str = ""
    estimation_frames: int = 10
    dataset: str = ""
    user: int = 1


@dataclass(frozen=True)
class RansacSettings:
    """``pose.ransac.*``: the rigid-head RANSAC outlier rule (``core.ransac.RansacPoseGate``)."""

    enabled: bool = False
    threshold_m: float = DEFAULT_RANSAC_THRESHOLD_M
    threshold_px: float = DEFAULT_RANSAC_THRESHOLD_PX
    hypotheses: int = DEFAULT_HYPOTHESES

    def threshold(self, model: str) -> float:
        """τ in the measurement's unit: m for rigid_head_3d, px for rigid_head_2d."""
        return self.threshold_px if model == "rigid_head_2d" else self.threshold_m


@dataclass(frozen=True)
class CameraSettings:
    """rigid_head_2d's intrinsics (px; all 0 = from ``path`` or the dataset's file), the fallback
    until a CameraInfo arrives on ``info_topic``."""

    info_topic: str = CAMERA_INFO_TOPIC
    path: str = ""
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0


@dataclass(frozen=True)
class HeadPoseSettings:
    """Everything ``head_pose_node`` runs with, typed (:func:`head_pose_params`); ``parameters``
    the resolved ``{name: value}`` for live changes (:meth:`changed`)."""

    filter_type: str
    implementation: str
    n_landmarks: int
    config: PoseFilterConfig
    timing: TrackerTiming
    face_model: FaceModelSettings
    camera: CameraSettings
    ransac: RansacSettings
    input: InputSettings
    node: NodeSettings
    faces: FaceSettings
    hri: HriSettings
    parameters: Mapping[str, Any] = field(repr=False)

    @property
    def model(self) -> str:
        return self.config.model

    @property
    def input_topic(self) -> str:
        """``landmarks/measured`` (3D) or ``landmarks/measured_2d`` (2D)."""
        return INPUT_TOPICS[self.config.model]

    def changed(self, changes: Mapping[str, Any]) -> HeadPoseSettings:
        """These settings with some parameters changed; SettingsError if invalid."""
        return head_pose_settings({**self.parameters, **changes})


def head_pose_settings(values: Mapping[str, Any]) -> HeadPoseSettings:
    """The settings of :func:`head_pose_params` with ``values`` (unknown names ignored);
    SettingsError, one line naming the parameter, for any value or combination that builds no
    pose tracker. The files (face model, camera) are read later, by :func:`load_face_model` and
    :func:`load_camera`."""
    table = head_pose_params()
    resolved = resolve(table, values)
    face_model = FaceModelSettings(**grouped(table, resolved, "face_model"))
    camera = CameraSettings(**grouped(table, resolved, "camera"))
    if face_model.source == "estimated" and resolved["model"] == "rigid_head_2d":
        raise SettingsError(
            "invalid parameter 'face_model.source' = 'estimated': it needs 3D landmarks "
            "(rigid_head_3d): a monocular model would need structure from motion; give "
            "face_model.path or dataset/user"
        )
    n_landmarks = N_HRI_LANDMARKS if resolved["hri.input"] else resolved["n_landmarks"]
    if face_model.source == "mean70" and n_landmarks != N_HRI_LANDMARKS:
        raise SettingsError(
            f"invalid parameter 'face_model.source' = 'mean70': the mean face has "
            f"{N_HRI_LANDMARKS} points (ROS4HRI order), set n_landmarks {N_HRI_LANDMARKS} "
            f"(got {resolved['n_landmarks']})"
        )
    intrinsics = [camera.fx, camera.fy, camera.cx, camera.cy]
    if any(v > 0 for v in intrinsics) and not all(v > 0 for v in intrinsics):
        raise SettingsError(
            f"set all of {', '.join(CAMERA_INTRINSICS)} (> 0, px) or none (0: from a "
            f"Camera_parameters.mat), got {intrinsics}"
        )
    hri = HriSettings(**grouped(table, resolved, "hri"))
    check_hri(hri, resolved["model"], face_model.source)
    if resolved["filter_type"] == "ekf" and resolved["implementation"] == "reference":
        raise SettingsError(
            "invalid parameter 'implementation' = 'reference': the pose EKF has no filterpy "
            "reference (filterpy's EKF has no manifold update); use 'fast' or filter_type ukf"
        )
    return HeadPoseSettings(
        filter_type=resolved["filter_type"],
        implementation=resolved["implementation"],
        n_landmarks=n_landmarks,
        config=PoseFilterConfig(**grouped(table, resolved, "config")),
        face_model=face_model,
        camera=camera,
        ransac=RansacSettings(**grouped(table, resolved, "ransac")),
        hri=hri,
        parameters=resolved,
        **shared_groups(table, resolved),
    )


def load_face_model(settings: HeadPoseSettings) -> np.ndarray | None:
    """The face model (N, 3) m for ``face_model.source`` ``dataset``: the 54×3 mm file
    ``face_model.path``, or (path empty) ``ROOT/User_XX/user_XX_model3D.txt`` of ``dataset`` ('' =
    the embedded synthetic database) and ``user``; for ``mean70`` the 70-point mean face
    (``data.face_model_70``); None for ``estimated``. ValueError (or ``DatasetError``, OSError)
    naming the file."""
    # scipy.io comes with data.sequence: only the pose product pays for its import.
    from face_filter.data.sequence import open_database
    from face_filter.data.upna import read_table

    source = settings.face_model
    if source.source == "estimated":
        return None
    if settings.hri.input:
        return _hri_face_model_m(source.path)
    if source.source == "mean70":
        return _hri_face_model_m("")
    if source.path:
        model_mm = read_table(source.path, 3)
    else:
        model_mm = open_database(source.dataset).face_model(source.user)
    if model_mm.shape[0] != settings.n_landmarks:
        raise ValueError(
            f"the face model has {model_mm.shape[0]} points, n_landmarks is {settings.n_landmarks}"
        )
    return model_mm / MM_PER_M


def _hri_face_model_m(path: str) -> np.ndarray:
    """hri.input's face model, m: the 70×3 mm file ``path`` (hri_msgs FacialLandmarks order), or
    the 70-point mean face (``data.face_model_70``) when ``path`` is empty."""
    from face_filter.data.face_model_70 import mean_face_model_70
    from face_filter.data.upna import read_table

    model_mm = read_table(path, 3) if path else mean_face_model_70()
    if model_mm.shape[0] != N_HRI_LANDMARKS:
        raise ValueError(
            f"hri.input needs a {N_HRI_LANDMARKS}-point face model, {path} has {model_mm.shape[0]}"
        )
    return model_mm / MM_PER_M


def sellion_m(face_model_m: np.ndarray | None) -> np.ndarray:
    """The origin of REP-155's ``face_<id>`` in face model coordinates, m: point 27 of a 70-point
    model, else the 70-point mean face's sellion (the 54-point model shares its frame; an
    estimated model's frame is its own, so there the origin is approximate)."""
    from face_filter.data.face_model_70 import SELLION, sellion_mm

    if face_model_m is not None and face_model_m.shape[0] == N_HRI_LANDMARKS:
        return np.array(face_model_m[SELLION], dtype=float)
    return sellion_mm() / MM_PER_M


def load_camera(settings: HeadPoseSettings):
    """rigid_head_2d's pinhole intrinsics (px): ``camera.fx``, ``fy``, ``cx``, ``cy`` when all are
    > 0; else ``camera.path`` (a Camera_parameters.mat) or, path empty, ``dataset``'s
    ``ROOT/Camera_parameters.mat``. None for rigid_head_3d."""
    from face_filter.data.sequence import open_database
    from face_filter.data.upna import CameraParameters, read_camera

    if settings.model != "rigid_head_2d":
        return None
    c = settings.camera
    if c.fx > 0:
        return CameraParameters(focal_length=[c.fx, c.fy], principal_point=[c.cx, c.cy])
    if c.path:
        return read_camera(c.path)
    return open_database(settings.face_model.dataset).camera()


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
    return bool(
        np.all(np.abs(positions) < _FLOAT32_MAX)
        and np.all(np.abs(variances) < _FLOAT32_MAX)
        and np.all(np.isfinite(P))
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

    def process(self, msg: Any) -> PoseOutput:
        """One measurement cloud (``landmarks/measured`` or ``landmarks/measured_2d``)."""
        z = self._decode(msg)
        frame_mismatch = self.frame_rule.check(msg.header.frame_id)
        return self._run(z, msg.header, cloud_stamp_ns(msg), frame_mismatch)

    def process_hri(self, msg: Any) -> PoseOutput:
        """One hri_msgs/FacialLandmarks (``hri.input``): pixels from the normalised points, NaN
        for c = 0; its image size becomes the output's. MalformedCloudError (one line) for a
        message without image size or 70 points."""
        try:
            z, self.image_size = pixels_from_landmarks(msg)
        except ValueError as err:
            raise MalformedCloudError(str(err)) from None
        frame_mismatch = self.frame_rule.check(msg.header.frame_id)
        return self._run(z, msg.header, cloud_stamp_ns(msg), frame_mismatch)

    def set_camera(self, camera) -> None:
        """New intrinsics (a CameraInfo) for this face's filter and the landmarks output."""
        self.camera = camera
        tracker = self.landmark_tracker()
        if tracker is not None and self.settings.model == "rigid_head_2d":
            tracker.filter.camera = camera
            tracker.filter.set_config(tracker.filter.config)

    def _run(self, z: np.ndarray, header: Any, stamp_ns: int, frame_mismatch: str) -> PoseOutput:
        tracker = self.tracker
        try:
            outcome = tracker.process(z, stamp_ns)
        except np.linalg.LinAlgError as err:
            tracker.reset()
            return PoseOutput(None, numerical_failure=str(err), frame_mismatch=frame_mismatch)
        if not outcome.has_estimate:
            return PoseOutput(outcome, frame_mismatch=frame_mismatch)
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
        landmarks = estimate_cdr_of(positions, variances, header)
        if not pose_filter.initialized:
            return PoseOutput(outcome, landmarks, frame_mismatch=frame_mismatch)
        hri = self.settings.hri
        R, T = pose_filter.rotation, pose_filter.position_m
        frames = rep155_frames(R, T, self.sellion_m, header, self.face_id, hri.frame_prefix)
        if hri.rep155_pose:
            pose = rep155_pose(R, T, pose_filter.pose_covariance, self.sellion_m, header)
            transform = frames[0]
        else:
            pose = pose_with_covariance(pose_filter, header)
            transform = pose_transform(pose_filter, header, self.child_frame_id)
        hri_landmarks = None
        if self.with_70 and self.image_size is not None and self.camera is not None:
            hri_landmarks = facial_landmarks(positions, self.camera, self.image_size, header)
        return PoseOutput(
            outcome,
            landmarks,
            pose,
            transform,
            frame_mismatch=frame_mismatch,
            frames=frames,
            hri_landmarks=hri_landmarks,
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
