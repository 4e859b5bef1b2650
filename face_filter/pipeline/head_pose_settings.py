"""The head-pose product's parameters and settings: :func:`head_pose_params` (the table of
``head_pose_node``, which ``face-filter replay`` reads from a parameter file too) →
:class:`HeadPoseSettings`; the face model (:func:`load_face_model`) and camera
(:func:`load_camera`) files those settings name. The step that runs on them:
:mod:`face_filter.pipeline.head_pose`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from face_filter.core.metrics import MM_PER_M
from face_filter.core.pose.filters import POSE_FILTER_KINDS
from face_filter.core.pose.models import NOISE_SCALES, POSE_MODEL_NAMES, PoseFilterConfig
from face_filter.core.robust.ransac import DEFAULT_HYPOTHESES
from face_filter.pipeline.common import (
    DIAGNOSTICS_PARAMS,
    INPUT_PARAMS,
    QOS_PARAMS,
    TRACKER_PARAMS,
    FaceSettings,
    InputSettings,
    NodeSettings,
    TrackerTiming,
    face_params,
    shared_groups,
)
from face_filter.pipeline.hri import N_HRI_LANDMARKS, HriSettings, check_hri, hri_params
from face_filter.pipeline.parameters import Param, SettingsError, grouped, resolve
from face_filter.pipeline.profiles import profile_param

FACE_MODEL_SOURCES = ("dataset", "estimated", "mean", "mean70")
#: n_landmarks the anthropometric mean face (``face_model.source`` mean) exists for.
MEAN_FACE_SIZES = (54, 70)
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
            "over each face's first face_model.estimation_frames frames; rigid_head_3d only), "
            "'mean' (the anthropometric mean face of n_landmarks 54 or 70: detect's upna54 or "
            "ros4hri70 layout; the real_faces profile's default) or 'mean70' (the 70-point mean "
            "face, n_landmarks 70)",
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
            "rigid_head_3d: sigma_m of the 3D landmarks (R = sigma_m^2 I; with noise_scale "
            "face_size the per-point part), m",
            low=1.0e-6,
            high=1.0,
            field="config.measurement_noise_std",
        ),
        Param(
            "pose.pixel_noise_std",
            d.pixel_noise_std,
            "rigid_head_2d: sigma_px of the 2D landmarks (R = sigma_px^2 I; with noise_scale "
            "face_size the size-independent floor), px",
            low=1.0e-3,
            high=100.0,
            field="config.pixel_noise_std",
        ),
        Param(
            "pose.noise_scale",
            d.noise_scale,
            "Measurement noise: 'fixed' (R from sigma_px / sigma_m, the paper's) or "
            "'face_size' (per frame from the measured face: 2D R = (sigma_px^2 + (k s)^2) I, s "
            "the landmarks' RMS radius in px, k = pose.relative_noise_std; 3D R = sigma_m^2 I + "
            "a common depth error of relative std pose.depth_noise_per_m x mean depth)",
            choices=NOISE_SCALES,
            field="config.noise_scale",
        ),
        Param(
            "pose.relative_noise_std",
            d.relative_noise_std,
            "rigid_head_2d, noise_scale face_size: k, the landmarks' misfit per px of the "
            "face's RMS radius, dimensionless",
            low=0.0,
            high=10.0,
            field="config.relative_noise_std",
        ),
        Param(
            "pose.depth_noise_per_m",
            d.depth_noise_per_m,
            "rigid_head_3d, noise_scale face_size: k_z, the relative depth error of the whole "
            "face per metre of depth (depth std k_z Z^2, Z in m; 1/m)",
            low=0.0,
            high=10.0,
            field="config.depth_noise_per_m",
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
    """``pose.ransac.*``: the rigid-head RANSAC outlier rule
    (``core.robust.ransac.RansacPoseGate``)."""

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
    if face_model.source == "mean" and n_landmarks not in MEAN_FACE_SIZES:
        raise SettingsError(
            f"invalid parameter 'face_model.source' = 'mean': the mean face has 54 (upna54) or "
            f"70 (ros4hri70) points, n_landmarks is {n_landmarks}; give face_model.path with "
            "face_model.source dataset"
        )
    if face_model.source == "mean" and face_model.path and not resolved["hri.input"]:
        raise SettingsError(
            f"invalid parameter 'face_model.path' = {face_model.path!r}: face_model.source is "
            "'mean' (the real_faces profile's default), set face_model.source 'dataset' to use "
            "the file"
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
    the embedded synthetic database) and ``user``; for ``mean`` the anthropometric mean face of
    ``n_landmarks`` points (54: ``data.face_model``, 70: ``data.face_model_70``, the same face);
    for ``mean70`` the 70-point mean face; None for ``estimated``. ValueError (or
    ``DatasetError``, OSError) naming the file."""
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
    if source.source == "mean":
        return _mean_face_model_m(settings.n_landmarks)
    if source.path:
        model_mm = read_table(source.path, 3)
    else:
        model_mm = open_database(source.dataset).face_model(source.user)
    if model_mm.shape[0] != settings.n_landmarks:
        raise ValueError(
            f"the face model has {model_mm.shape[0]} points, n_landmarks is {settings.n_landmarks}"
        )
    return model_mm / MM_PER_M


def _mean_face_model_m(n_landmarks: int) -> np.ndarray:
    """The anthropometric mean face, m: 54 points (UPNA order, ``data.face_model``, the points
    of detect's upna54 layout) or 70 (hri_msgs order, ``data.face_model_70``, built from the
    54-point one and equal to it on their 26 shared points)."""
    from face_filter.data.face_model import mean_face_model
    from face_filter.data.face_model_70 import mean_face_model_70

    model_mm = mean_face_model_70() if n_landmarks == N_HRI_LANDMARKS else mean_face_model()
    return model_mm / MM_PER_M


def face_model_line(settings: HeadPoseSettings) -> str:
    """The start-up line naming the face model in force (node and replay), e.g. ``face model:
    the 54-point mean face (face_model.source mean)``."""
    source = settings.face_model
    if settings.hri.input:
        what = source.path or f"the {N_HRI_LANDMARKS}-point mean face"
        return f"face model: {what} (hri.input)"
    if source.source == "estimated":
        what = f"estimated per face from its first {source.estimation_frames} frames"
    elif source.source in ("mean", "mean70"):
        what = f"the {settings.n_landmarks}-point mean face"
    elif source.path:
        what = source.path
    else:
        where = source.dataset or "the embedded synthetic database"
        what = f"user {source.user} of {where}"
    return f"face model: {what} (face_model.source {source.source})"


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
