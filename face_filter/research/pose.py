"""Head-pose experiments: rigid-head EKF and UKF against a per-frame baseline, offline.

pose3d   z_k = R_k m_i + T_k + n,  n ~ N(0, σ² I), σ in mm;   baseline: Kabsch per frame
pose2d   z_k = π(R_k m_i + T_k) + n (pixels, Camera_parameters.mat), σ in px;   baseline: PnP
         per frame

Truth: the ``_groundtruth3D`` poses (R_k = Rz(roll)·Ry(yaw)·Rx(pitch), T_k) and the user's face
model. The 2D landmarks are the pinhole projections of the true 3D landmarks (on the synthetic
database they equal ``_groundtruth2D`` to its 1e-4 px rounding). Noise: the 3D stream of
``data.noise`` (the landmark cases' own) and, for pixels, its pixel stream; ε is drawn once per
(user, video, realization) at 30 fps and scaled by σ, so every frame rate and σ sees the same
draws.

Sweep: every (frame rate, σ) pair. A frame rate f keeps every (30/f)-th frame (30/f must be an
integer) and stamps them k/f; the filters' R matches the data's σ; their motion noise is fixed.
The per-frame baseline does not depend on the frame rate: it is solved once at 30 fps per σ.

Face model: ``dataset`` (the user's model) or ``estimated`` (``pose.baselines.estimate_face_model``
over the first K frames of noisy 3D landmarks: the measurements themselves in pose3d, an enrollment
with a 3D sensor at ``ENROLLMENT_NOISE_MM`` in pose2d, where a monocular model would need structure
from motion). An estimated model lives in its own frame; errors are taken after mapping poses into
the true model's frame with the rigid gauge (R_g, t_g) = Kabsch(m̂ → m): R = R̂ R_gᵀ, T = T̂ − R
t_g. Landmark MSE needs no gauge (R̂ m̂ + T̂ is in the camera frame).

Per frame: rot_err_deg = |Log(R R_kᵀ)|, trans_err_mm = |T − T_k|, and the landmark MSE (mm²).
Their statistics and the files written from them: :mod:`face_filter.research.pose_outputs`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.geometry.rotations import geodesic_distance_deg
from face_filter.core.metrics import MM_PER_M, mse_mm2
from face_filter.core.pose.baselines import (
    estimate_face_model,
    kabsch_pose,
    pnp_gauss_newton,
    umeyama,
)
from face_filter.core.pose.filters import POSE_FILTER_KINDS, make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig, camera_landmarks_m, project
from face_filter.core.tracker import LandmarkTracker, frame_stamps_ns
from face_filter.data.noise import gaussian_measurements, pixel_measurements
from face_filter.data.upna import UpnaDatabase
from face_filter.research.paper import VIDEO_CHUNK

POSE_CASES = ("pose3d", "pose2d")
MODEL_OF_CASE = {"pose3d": "rigid_head_3d", "pose2d": "rigid_head_2d"}
BASELINE_OF_CASE = {"pose3d": "kabsch", "pose2d": "pnp"}
NOISE_UNIT = {"pose3d": "mm", "pose2d": "px"}
DEFAULT_NOISE_STD = {"pose3d": 1.0, "pose2d": 1.0}
SWEEP_NOISE_STD = {"pose3d": (0.5, 1.0, 2.0, 5.0), "pose2d": (0.5, 1.0, 2.0, 3.0)}
SWEEP_FPS = (30.0, 15.0, 10.0, 5.0)
FACE_MODEL_SOURCES = ("dataset", "estimated")
ENROLLMENT_NOISE_MM = 1.0
RAW = "raw"


@dataclass(frozen=True)
class PoseCaseSetup:
    """One pose case: the filters' settings (their measurement σ is set per sweep point), the
    primary σ (mm or px) and the sweep, the face-model source and K, the source frame rate."""

    case: str
    filter_config: PoseFilterConfig
    noise_std: float
    sweep_fps: tuple[float, ...] = SWEEP_FPS
    sweep_noise_std: tuple[float, ...] = ()
    face_model: str = "dataset"
    model_frames: int = 10
    source_fps: float = 30.0

    def __post_init__(self) -> None:
        if self.case not in POSE_CASES:
            raise ValueError(f"case must be one of {POSE_CASES}, got {self.case!r}")
        if self.face_model not in FACE_MODEL_SOURCES:
            raise ValueError(
                f"face_model must be one of {FACE_MODEL_SOURCES}, got {self.face_model!r}"
            )
        for fps in self.sweep_fps:
            step = self.source_fps / fps if fps > 0 else 0.0
            if fps <= 0 or step < 1 or abs(step - round(step)) > 1e-9:
                raise ValueError(
                    f"--sweep-fps {fps:g} does not divide --fps {self.source_fps:g} "
                    "(each sweep rate keeps every (fps/rate)-th frame)"
                )
        if self.noise_std <= 0 or any(s <= 0 for s in self.sweep_noise_std):
            raise ValueError(
                f"--noise-std and --sweep-noise-std must be > 0 {NOISE_UNIT[self.case]}, got "
                f"{self.noise_std:g} and {','.join(f'{s:g}' for s in self.sweep_noise_std)}"
            )
        if self.model_frames < 2 and self.face_model == "estimated":
            raise ValueError(f"--model-frames must be >= 2, got {self.model_frames}")

    @property
    def points(self) -> list[tuple[float, float]]:
        """Every (fps, σ) of the sweep; the primary (source fps, ``noise_std``) is always first."""
        primary = (self.source_fps, self.noise_std)
        grid = [
            (f, s) for f in self.sweep_fps for s in (self.sweep_noise_std or (self.noise_std,))
        ]
        return [primary] + [p for p in grid if p != primary]

    def config_for(self, noise_std: float) -> PoseFilterConfig:
        """The filters' configuration with R matched to the data's σ."""
        if self.case == "pose3d":
            return self.filter_config.with_changes(measurement_noise_std=noise_std / MM_PER_M)
        return self.filter_config.with_changes(pixel_noise_std=noise_std)


def default_pose_setup(case: str, **changes) -> PoseCaseSetup:
    """The stated settings of a pose case (module docstring), with optional field changes."""
    if case not in POSE_CASES:
        raise ValueError(f"case must be one of {POSE_CASES}, got {case!r}")
    base = dict(
        case=case,
        filter_config=PoseFilterConfig(model=MODEL_OF_CASE[case]),
        noise_std=DEFAULT_NOISE_STD[case],
        sweep_noise_std=SWEEP_NOISE_STD[case],
    )
    return PoseCaseSetup(**(base | changes))


@dataclass
class PointResult:
    """Errors of one sweep point, per (estimator, user, video): arrays (realizations, frames), and
    the 30 fps frame index of each kept frame per (user, video)."""

    rot_err_deg: dict = field(default_factory=dict)
    trans_err_mm: dict = field(default_factory=dict)
    mse_mm2: dict = field(default_factory=dict)
    frames: dict = field(default_factory=dict)


@dataclass
class PoseExperimentResult:
    """All sweep points {(fps, σ): PointResult}, the time spent in each estimator (s) and the
    number of head-steps it ran, the wall time and the example tracks of the figures."""

    setup: PoseCaseSetup
    points: dict = field(default_factory=dict)
    busy_s: dict = field(default_factory=dict)
    head_steps: dict = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def primary(self) -> PointResult:
        return self.points[self.setup.points[0]]

    def estimators(self) -> list[str]:
        """ekf, ukf, the baseline, then raw (pose3d) — the order of every table."""
        names = {key[0] for key in self.primary.rot_err_deg} | {
            key[0] for key in self.primary.mse_mm2
        }
        order = list(POSE_FILTER_KINDS) + [BASELINE_OF_CASE[self.setup.case], RAW]
        return [n for n in order if n in names]


# -- one user
# --------------------------------------------------------------------------------------


@dataclass
class UserData:
    """The truth of a group of equal-length videos of one user (V videos, T frames at 30 fps)."""

    user: int
    videos: list[int]
    rotation: np.ndarray  # (V, T, 3, 3)
    position_m: np.ndarray  # (V, T, 3)
    landmarks_m: np.ndarray  # (V, T, N, 3)
    model_m: np.ndarray  # (N, 3)


def load_user_groups(db: UpnaDatabase, user: int, videos: Sequence[int] | None) -> list[UserData]:
    """The truth of a user's videos (default: all), one ``UserData`` per group of equal length."""
    poses = {v: db.pose(user, v) for v in (list(videos) if videos else db.videos(user))}
    model_m = db.face_model(user) / MM_PER_M
    groups: dict[int, list[int]] = {}
    for video, pose in poses.items():
        groups.setdefault(len(pose), []).append(video)
    out = []
    for group in groups.values():
        pose = np.stack([poses[v] for v in group])
        rotation = rotation_matrices(pose[..., 3], pose[..., 4], pose[..., 5])
        position_m = pose[..., :3] / MM_PER_M
        out.append(
            UserData(
                user,
                group,
                rotation,
                position_m,
                camera_landmarks_m(rotation, position_m, model_m),
                model_m,
            )
        )
    return out


def _video_chunks(data: UserData, size: int) -> list[UserData]:
    """``data`` split into consecutive batches of at most ``size`` videos."""
    return [
        UserData(
            data.user,
            data.videos[i : i + size],
            data.rotation[i : i + size],
            data.position_m[i : i + size],
            data.landmarks_m[i : i + size],
            data.model_m,
        )
        for i in range(0, len(data.videos), size)
    ]


def simulate_measurements(
    setup: PoseCaseSetup, data: UserData, camera, noise_std: float, realizations: int, seed: int
) -> np.ndarray:
    """z (V, R, T, N, d): 3D landmarks in m, or pixels."""
    r = range(realizations)
    if setup.case == "pose3d":
        return np.stack(
            [
                gaussian_measurements(
                    data.landmarks_m[i], noise_std / MM_PER_M, seed, data.user, v, r
                )
                for i, v in enumerate(data.videos)
            ]
        )
    pixels = project(data.landmarks_m, camera.focal_length, camera.principal_point)
    return np.stack(
        [
            pixel_measurements(pixels[i], noise_std, seed, data.user, v, r)
            for i, v in enumerate(data.videos)
        ]
    )


def _face_models(
    setup: PoseCaseSetup, data: UserData, z: np.ndarray, realizations: int, seed: int
):
    """The filters' face model ((N, 3) or (V, R, N, 3)) and the gauge (R_g, t_g) or None."""
    if setup.face_model == "dataset":
        return data.model_m, None
    K = setup.model_frames
    if setup.case == "pose3d":
        enrollment = z[:, :, :K]
    else:
        enrollment = np.stack(
            [
                gaussian_measurements(
                    data.landmarks_m[i, :K],
                    ENROLLMENT_NOISE_MM / MM_PER_M,
                    seed,
                    data.user,
                    v,
                    range(realizations),
                )
                for i, v in enumerate(data.videos)
            ]
        )
    model = estimate_face_model(enrollment)
    R_g, t_g, _ = umeyama(model, data.model_m)
    return model, (R_g, t_g)


def _in_true_frame(R: np.ndarray, T: np.ndarray, gauge) -> tuple[np.ndarray, np.ndarray]:
    """Poses (V, R, T', …) w.r.t. an estimated model, mapped to the true model's frame."""
    if gauge is None:
        return R, T
    R_g, t_g = (g[:, :, None] for g in gauge)
    R_true = R @ np.swapaxes(R_g, -1, -2)
    return R_true, T - (R_true @ t_g[..., None])[..., 0]


def _per_frame_baseline(setup: PoseCaseSetup, z: np.ndarray, model_m: np.ndarray, camera):
    """Kabsch or PnP on every frame of z (..., T, N, d) → (R, T, landmarks)."""
    if setup.case == "pose3d":
        R, T = kabsch_pose(model_m, z)
    else:
        R, T = pnp_gauss_newton(model_m, z, camera.focal_length, camera.principal_point)
    return R, T, camera_landmarks_m(R, T, model_m)


def _baseline_by_video(setup: PoseCaseSetup, z: np.ndarray, model_m: np.ndarray, camera):
    """``_per_frame_baseline`` on z (V, R, T, …) one video at a time (PnP's Jacobians of all V·R·T
    frames at once would take hundreds of MB)."""
    per_video = []
    for i in range(z.shape[0]):
        model = model_m[i][:, None] if model_m.ndim == 4 else model_m
        per_video.append(_per_frame_baseline(setup, z[i], model, camera))
    return tuple(np.stack(parts) for parts in zip(*per_video))


def run_pose_filter(
    kind: str,
    config: PoseFilterConfig,
    z: np.ndarray,
    stamps_ns: np.ndarray,
    model_m: np.ndarray,
    camera=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Filter measurements (..., T, N, d) frame by frame through ``LandmarkTracker``, exactly as
    the node will; the leading axes are one batch. Returns R (..., T, 3, 3), T (..., T, 3),
    landmarks (..., T, N, 3) after each frame's update."""
    frames_first = np.moveaxis(z, -3, 0)
    filt = make_pose_filter(kind, config, model_m, camera, batch_shape=frames_first.shape[1:-2])
    tracker = LandmarkTracker(filt)
    R, T, points = [], [], []
    for k in range(len(frames_first)):
        tracker.process(frames_first[k], stamps_ns[k])
        R.append(filt.rotation)
        T.append(filt.position_m)
        points.append(filt.positions)
    return tuple(np.moveaxis(np.stack(a), 0, z.ndim - 3) for a in (R, T, points))


def _record(
    point: PointResult, name: str, data: UserData, frames: np.ndarray, R, T, points, gauge
) -> None:
    R, T = _in_true_frame(R, T, gauge)
    truth_R, truth_T = data.rotation[:, None, frames], data.position_m[:, None, frames]
    rot = geodesic_distance_deg(R, truth_R)
    trans = np.linalg.norm(T - truth_T, axis=-1) * MM_PER_M
    mse = mse_mm2(points, data.landmarks_m[:, None, frames])
    for i, video in enumerate(data.videos):
        key = (name, data.user, video)
        point.rot_err_deg[key], point.trans_err_mm[key], point.mse_mm2[key] = (
            rot[i],
            trans[i],
            mse[i],
        )
        point.frames[(data.user, video)] = frames


def _run_group(
    result: PoseExperimentResult,
    data: UserData,
    camera,
    realizations: int,
    seed: int,
    filters: Sequence[str],
) -> None:
    setup = result.setup
    baseline = BASELINE_OF_CASE[setup.case]
    for noise_std in dict.fromkeys(s for _, s in setup.points):
        z = simulate_measurements(setup, data, camera, noise_std, realizations, seed)
        model_m, gauge = _face_models(setup, data, z, realizations, seed)
        started = time.perf_counter()
        base = _baseline_by_video(setup, z, model_m, camera)
        _tally(result, baseline, started, z.shape[:3])
        for fps in (f for f, s in setup.points if s == noise_std):
            step = int(round(setup.source_fps / fps))
            frames = np.arange(0, z.shape[2], step)
            point = result.points.setdefault((fps, noise_std), PointResult())
            _record(point, baseline, data, frames, *(b[:, :, frames] for b in base), gauge)
            if setup.case == "pose3d":
                _record_raw(point, data, frames, z[:, :, frames])
            stamps = frame_stamps_ns(len(frames), fps)
            for kind in filters:
                started = time.perf_counter()
                out = run_pose_filter(
                    kind, setup.config_for(noise_std), z[:, :, frames], stamps, model_m, camera
                )
                _tally(result, kind, started, z[:, :, frames].shape[:3])
                _record(point, kind, data, frames, *out, gauge)


def _record_raw(point: PointResult, data: UserData, frames: np.ndarray, z: np.ndarray) -> None:
    mse = mse_mm2(z, data.landmarks_m[:, None, frames])
    for i, video in enumerate(data.videos):
        point.mse_mm2[(RAW, data.user, video)] = mse[i]


def _tally(
    result: PoseExperimentResult, name: str, started: float, shape: tuple[int, ...]
) -> None:
    result.busy_s[name] = result.busy_s.get(name, 0.0) + time.perf_counter() - started
    result.head_steps[name] = result.head_steps.get(name, 0) + int(np.prod(shape))


def run_pose_experiment(
    setup: PoseCaseSetup,
    db: UpnaDatabase,
    users: Sequence[int],
    videos: Sequence[int] | None,
    realizations: int,
    seed: int,
    filters: Sequence[str] = POSE_FILTER_KINDS,
    progress: Callable | None = None,
) -> PoseExperimentResult:
    """Every sweep point over users × videos × realizations, in batches of up to
    ``VIDEO_CHUNK`` equal-length videos of one user. ``progress(n)`` is called with the number of
    videos of each batch as it finishes."""
    if realizations < 1:
        raise ValueError(f"realizations must be >= 1, got {realizations}")
    result = PoseExperimentResult(setup)
    camera = db.camera()
    started = time.perf_counter()
    for user in users:
        for group in load_user_groups(db, user, videos):
            for data in _video_chunks(group, VIDEO_CHUNK):
                _run_group(result, data, camera, realizations, seed, filters)
                if progress:
                    progress(len(data.videos))
    result.wall_s = time.perf_counter() - started
    return result


# -- timing
# ----------------------------------------------------------------------------------------


def measure_step_us(
    setup: PoseCaseSetup,
    db: UpnaDatabase,
    user: int = 1,
    video: int = 1,
    steps: int = 150,
    reference_steps: int = 15,
    seed: int = 0,
) -> dict:
    """Wall time of one predict + update of a single head (the node's case), µs, per estimator:
    the fast EKF and UKF over ``steps`` frames, filterpy's UKF over ``reference_steps``, and the
    per-frame baseline on one frame (median of ``steps`` calls); a short video caps the counts."""
    data = next(d for d in load_user_groups(db, user, [video]))
    camera = db.camera()
    z = simulate_measurements(setup, data, camera, setup.noise_std, 1, seed)[0, 0]
    config = setup.config_for(setup.noise_std)
    steps, reference_steps = min(steps, len(z) - 1), min(reference_steps, len(z) - 1)
    out = {}
    for name, kind, impl, n in (
        ("ekf", "ekf", "fast", steps),
        ("ukf", "ukf", "fast", steps),
        ("ukf_filterpy", "ukf", "reference", reference_steps),
    ):
        filt = make_pose_filter(kind, config, data.model_m, camera, impl)
        filt.initialize(z[0])
        started = time.perf_counter()
        for k in range(1, n + 1):
            filt.predict(1.0 / setup.source_fps)
            filt.update(z[k])
        out[name] = (time.perf_counter() - started) / n * 1e6
    durations = []
    for k in range(steps):
        started = time.perf_counter()
        _per_frame_baseline(setup, z[k], data.model_m, camera)
        durations.append(time.perf_counter() - started)
    out[BASELINE_OF_CASE[setup.case]] = float(np.median(durations)) * 1e6
    return out
