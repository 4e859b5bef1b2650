"""Offline estimates of one face of a real video: smoothed landmarks and head pose, and what the
smoothing did (jitter and lag against the raw landmarks).

Settings: the ``real_faces`` profile of :mod:`face_filter.pipeline.profiles` (landmarks:
``landmark_settings`` of its ``landmarks`` values with its ``annotate`` values over them; head
pose: ``head_pose_settings`` of its ``head_pose`` values with ``face_model.source`` estimated,
i.e. ``rigid_head_3d`` on the measured 3D landmarks), nothing else; summary.json records them.

- **Landmarks**: the profile's landmark Kalman filter (fast, per coordinate), then ``smoother``:
  ``rts`` (``core.filters.smoother.rts_smooth``, the whole face track), ``fixed-lag``
  (``core.filters.smoother.fixed_lag_smooth``, the ``lag_frames`` frames after each frame) or
  ``none``
  (the filter). Variances m² of each coordinate come with them.
- **Head pose**: the face model is estimated by generalized Procrustes from up to
  ``MODEL_FRAMES`` frames spread over the track (offline, the whole track is known); with 54
  landmarks (upna54) it is turned onto the mean face of ``data.face_model`` (head frame = camera
  optical frame for a frontal head: x right, y down, z forward; origin near the head's rotation
  centre), so the angles are the head's, not relative to its first frame. The profile's pose
  filter runs over the track and ``core.pose.smoother`` smooths it on SO(3) the same way.
- **Span**: a face is estimated from its first to its last detection; the frames between that
  have no detection are predicted (and smoothed from both sides).

Jitter J = mean over frames and coordinates of (Δ²x̂)², divided by the same of the raw landmarks,
over the frames k with raw detections at k−1, k, k+1 (motion adds to both, so J is a ratio of
"roughness", not of noise). Lag (issue #23's and #24's definition) = the shift k (frames,
``LAG_RANGE``) maximising the mean over coordinates of the Pearson correlation of x̂(t + k) with
x(t), refined by a parabola through the peak and its neighbours; positive = the estimate comes
later than raw; in ms with the median frame period. ``lag_diff_ms`` is a second reading: the
shift maximising c(L) = Σ_k Δx̂_{k+L}·Δx_k over the first differences (a sharper peak, but one
that a single large raw step can dominate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from face_filter.core.filters import make_filter
from face_filter.core.filters.smoother import fixed_lag_smooth, forward_pass, rts_smooth
from face_filter.core.pose.baselines import estimate_face_model, kabsch_pose
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.smoother import (
    PoseTrack,
    angles_with_sigma_deg,
    filtered_track,
    pose_fixed_lag_smooth,
    pose_forward_pass,
    pose_rts_smooth,
)
from face_filter.core.robust.robust_filter import RobustFilter
from face_filter.pipeline.head_pose import head_pose_settings
from face_filter.pipeline.landmarks import landmark_settings
from face_filter.pipeline.profiles import profile_values

SMOOTHERS = ("rts", "fixed-lag", "none")
DEFAULT_LAG_FRAMES = 10
MODEL_FRAMES = 60
MAX_LAG = 15
LAG_RANGE = (-15, 30)
PROFILE = "real_faces"


def real_face_settings():
    """(landmark settings, head-pose settings) of the ``real_faces`` profile (module docstring)."""
    landmarks = landmark_settings(
        {**profile_values(PROFILE, "landmarks"), **profile_values(PROFILE, "annotate")}
    )
    pose = head_pose_settings(
        {**profile_values(PROFILE, "head_pose"), "face_model.source": "estimated"}
    )
    return landmarks, pose


@dataclass
class FaceEstimate:
    """One face's estimates over the recording's F frames (NaN outside ``first`` … ``last``):
    landmarks (F, N, 3) m and variances m², the pose track, angles [roll, yaw, pitch] (F, 3) deg
    and their 1-σ, the estimated face model (N, 3) m, and notes."""

    face_id: str
    first: int
    last: int
    landmarks_m: np.ndarray
    variances_m2: np.ndarray
    pose: PoseTrack
    angles_deg: np.ndarray
    angle_sigma_deg: np.ndarray
    face_model_m: np.ndarray
    notes: list[str] = field(default_factory=list)

    @property
    def labelled(self) -> np.ndarray:
        """(F,) frames with a label (the span)."""
        out = np.zeros(self.landmarks_m.shape[0], dtype=bool)
        out[self.first : self.last + 1] = True
        return out


def _landmark_filter(settings, n_landmarks: int):
    kind = settings.filter_type if settings.filter_type in ("ekf", "ukf") else "ekf"
    filt = make_filter(kind, settings.config, n_landmarks, "fast")
    return RobustFilter(filt, settings.robust) if settings.robust.enabled else filt


def smooth_landmarks(z_m, dt_s, smoother: str, lag_frames: int, settings):
    """Landmarks (T, N, 3) m and variances m² of z (T, N, 3) m (module docstring)."""
    filt = _landmark_filter(settings, z_m.shape[1])
    if smoother == "rts":
        return rts_smooth(filt, z_m, dt_s)
    if smoother == "fixed-lag":
        return fixed_lag_smooth(filt, z_m, dt_s, lag_frames)
    fw = forward_pass(filt, z_m, dt_s)
    x = np.array([xf[..., 0] for xf in fw.xf])
    var = np.array([Pf[..., 0, 0] for Pf in fw.Pf])
    hidden = ~fw.seen[..., None]
    return np.where(hidden, np.nan, x), np.where(hidden, np.nan, var)


def head_frame_model(z_m: np.ndarray) -> np.ndarray:
    """The face model (N, 3) m of a track z (T, N, 3) m (module docstring)."""
    from face_filter.data.face_model import N_LANDMARKS, mean_face_model

    seen = np.flatnonzero(np.isfinite(z_m).all(axis=-1).sum(axis=-1) >= 3)
    picks = seen[np.linspace(0, seen.size - 1, min(MODEL_FRAMES, seen.size)).round().astype(int)]
    model = estimate_face_model(z_m[picks])
    if model.shape[0] != N_LANDMARKS:
        return model
    R, T = kabsch_pose(mean_face_model() / 1000.0, model)  # model ≈ R mean + T
    return (model - T) @ R  # Rᵀ (m − T): the mean face's frame and origin


def smooth_pose(z_m, dt_s, smoother: str, lag_frames: int, settings, model_m) -> PoseTrack:
    """The pose track of z (T, N, 3) m with the face model ``model_m`` (module docstring)."""
    pose_filter = make_pose_filter(settings.filter_type, settings.config, model_m)
    fw = pose_forward_pass(pose_filter, z_m, dt_s)
    if smoother == "rts":
        return pose_rts_smooth(fw)
    if smoother == "fixed-lag":
        return pose_fixed_lag_smooth(fw, lag_frames)
    return filtered_track(fw)


def _nan_pose(n: int) -> PoseTrack:
    nan = lambda *shape: np.full((n, *shape), np.nan)  # noqa: E731
    return PoseTrack(nan(3), nan(4), nan(3), nan(3), nan(12, 12))


def estimate_face(
    face, stamps_ns: np.ndarray, smoother: str = "rts", lag_frames: int = DEFAULT_LAG_FRAMES
) -> FaceEstimate | None:
    """Estimates of one ``annotate_input.Face`` over the recording's frames; None if the face is
    never detected."""
    if smoother not in SMOOTHERS:
        raise ValueError(f"--smoother must be one of {', '.join(SMOOTHERS)}, got {smoother!r}")
    detected = np.flatnonzero(face.detected)
    if detected.size == 0:
        return None
    first, last = int(detected[0]), int(detected[-1])
    n_frames, n = face.z_m.shape[:2]
    z = face.z_m[first : last + 1]
    dt = np.diff(stamps_ns[first : last + 1]) / 1e9
    landmark_s, pose_s = real_face_settings()
    landmarks, variances = np.full((n_frames, n, 3), np.nan), np.full((n_frames, n, 3), np.nan)
    landmarks[first : last + 1], variances[first : last + 1] = smooth_landmarks(
        z, dt, smoother, lag_frames, landmark_s
    )
    fields, notes = vars(_nan_pose(n_frames)), []
    model = np.full((n, 3), np.nan)
    try:
        model = head_frame_model(z)
        track = smooth_pose(z, dt, smoother, lag_frames, pose_s, model)
        for name, values in fields.items():
            values[first : last + 1] = getattr(track, name)
    except np.linalg.LinAlgError as err:
        notes.append(f"head pose not estimated: the pose filter failed numerically ({err})")
    pose = PoseTrack(**fields)  # built once filled: its rotation is computed once
    ok = np.isfinite(pose.quat).all(axis=-1)
    angles, sigma = np.full((n_frames, 3), np.nan), np.full((n_frames, 3), np.nan)
    if ok.any():
        angles[ok], sigma[ok] = angles_with_sigma_deg(pose.rotation[ok], pose.P[ok, 3:6, 3:6])
    return FaceEstimate(
        face.face_id, first, last, landmarks, variances, pose, angles, sigma, model, notes
    )


# --- what the smoothing did ---------------------------------------------------------------------


def jitter(x: np.ndarray, frames: np.ndarray) -> float:
    """Mean of (Δ²x_k)² over the frames k of ``frames`` (bool (T,)) with k−1, k+1 also in it and
    over every coordinate of x (T, …); NaN if there is none."""
    triple = frames[:-2] & frames[1:-1] & frames[2:]
    second = x[2:] - 2 * x[1:-1] + x[:-2]
    values = second[triple]
    values = values[np.isfinite(values)]
    return float(np.mean(values**2)) if values.size else float("nan")


def lag_frames(est: np.ndarray, raw: np.ndarray, max_lag: int = MAX_LAG) -> float:
    """The shift of ``est`` against ``raw`` (T, …) maximising the correlation of their first
    differences (module docstring); NaN terms count 0; NaN for fewer than 3 frames."""
    if est.shape[0] < 3:
        return float("nan")
    e = np.nan_to_num(np.diff(est, axis=0).reshape(est.shape[0] - 1, -1), nan=0.0)
    r = np.nan_to_num(np.diff(raw, axis=0).reshape(raw.shape[0] - 1, -1), nan=0.0)
    n = e.shape[0]
    max_lag = min(max_lag, n - 1)
    c = np.array(
        [
            np.sum(e[max(L, 0) : n + min(L, 0)] * r[max(-L, 0) : n - max(L, 0)])
            for L in range(-max_lag, max_lag + 1)
        ]
    )
    i = int(np.argmax(c))
    if 0 < i < len(c) - 1:
        a, b, d = c[i - 1], c[i], c[i + 1]
        if a - 2 * b + d < 0:
            return i - max_lag + 0.5 * (a - d) / (a - 2 * b + d)
    return float(i - max_lag)


def pearson_lag_frames(est: np.ndarray, raw: np.ndarray, lags=LAG_RANGE) -> float:
    """The shift k maximising the mean over coordinates of the Pearson correlation of
    est(t + k) with raw(t) (module docstring), over the frames where both are finite;
    parabola-refined (by at most half a frame); NaN for fewer than 3 frames."""
    n = raw.shape[0]
    if n < 3:
        return float("nan")
    e, r = est.reshape(n, -1), raw.reshape(n, -1)
    ks = np.arange(max(lags[0], -(n - 3)), min(lags[1], n - 3) + 1)
    cc = np.full(ks.size, np.nan)
    for j, k in enumerate(ks):
        a, b = (e[k:], r[: n - k]) if k >= 0 else (e[: n + k], r[-k:])
        m = np.isfinite(a) & np.isfinite(b)
        count = m.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            da = np.where(m, a - np.where(m, a, 0).sum(0) / count, 0)
            db = np.where(m, b - np.where(m, b, 0).sum(0) / count, 0)
            rk = (da * db).sum(0) / np.sqrt((da**2).sum(0) * (db**2).sum(0))
        rk = np.where(count >= 3, rk, np.nan)
        if np.isfinite(rk).any():
            cc[j] = np.nanmean(rk)
    if not np.isfinite(cc).any():
        return float("nan")
    j = int(np.nanargmax(cc))
    delta = 0.0
    if 0 < j < ks.size - 1 and np.isfinite(cc[j - 1 : j + 2]).all():
        y0, y1, y2 = cc[j - 1 : j + 2]
        if y0 - 2 * y1 + y2 < 0:
            delta = float(np.clip(0.5 * (y0 - y2) / (y0 - 2 * y1 + y2), -0.5, 0.5))
    return float(ks[j] + delta)


def face_summary(face, estimate: FaceEstimate, stamps_ns: np.ndarray) -> dict:
    """summary.json's entry of one face: frames, jitter and lag against raw (module docstring)."""
    span = slice(estimate.first, estimate.last + 1)
    detected = face.detected[span]
    raw, est = face.z_m[span], estimate.landmarks_m[span]
    j_raw, j_est = jitter(raw, detected), jitter(est, detected)
    lag, lag_diff = pearson_lag_frames(est, raw), lag_frames(est, raw)
    period_ms = float(np.median(np.diff(stamps_ns))) / 1e6 if stamps_ns.size > 1 else float("nan")
    return {
        "face_id": estimate.face_id,
        "topic": face.topic,
        "first_frame": estimate.first,
        "last_frame": estimate.last,
        "frames": int(estimate.last - estimate.first + 1),
        "frames_detected": int(detected.sum()),
        "landmarks": {
            "jitter_raw_mm2": j_raw * 1e6,
            "jitter_smoothed_mm2": j_est * 1e6,
            "jitter_ratio": j_est / j_raw if j_raw > 0 else float("nan"),
            "lag_frames": lag,
            "lag_ms": lag * period_ms,
            "lag_diff_ms": lag_diff * period_ms,
        },
        "head_pose": {
            "frames": int(np.isfinite(estimate.angles_deg[span]).all(axis=-1).sum()),
            "median_angle_sigma_deg": dict(
                zip(
                    ("roll", "yaw", "pitch"),
                    np.nanmedian(estimate.angle_sigma_deg[span], axis=0).tolist()
                    if np.isfinite(estimate.angle_sigma_deg[span]).any()
                    else [float("nan")] * 3,
                )
            ),
        },
        "notes": estimate.notes,
    }
