"""Landmarks filtered in image coordinates and one shared depth (``coordinates: image_depth``).

A monocular face detector (MediaPipe's face mesh through ``face-filter detect``) measures where a
landmark is *in the image* far better than *how far* it is: the depth comes from a size prior
(the distance between the irises), and its noise, common to every landmark, has 26–29× the
lateral noise's second-difference power in metres on the clips of docs/results/REAL_VIDEO.md. A
filter on x, y, z per landmark smooths both with one setting. This one splits the measurement
into what is measured well and what is not, and filters each with its own model:

- image coordinates a_i = x_i / z_i, b_i = y_i / z_i (normalised: pixels over the focal length,
  no intrinsics needed), one constant-velocity Kalman filter per coordinate, white acceleration
  σ_ab (1/s²);
- one face depth Z (m), a constant-velocity Kalman filter (σ_Z, m/s²) fed by two measurements of
  it, fused by their variances: the mean of the measured depths, Z_m = mean_i (z_i − r̂_i), and the
  depth from the face's image size, Z_s = k / s with s = sqrt(mean_i((a_i − ā)² + (b_i − b̄)²
  + ((z_i − z̄) / z̄)²)) (the mesh's spread, head-turn invariant since it includes the relief) and
  k, the face's size in metres, the running mean of Z_m·s (time constant τ_k). The 54 points'
  spread is a less noisy size than two iris centres;
- the relief r_i = z_i − z̄ (m, the face's own shape), a constant-velocity filter with σ_r.

Measurement noise is estimated from the stream, so no camera needs tuning: per group (image
coordinates, each depth, relief) the variance σ² of white noise from the second differences
Δ²m of the last three measurements, σ̂² = (median |Δ²m| / 0.6745)² / 6 (Δ² of white noise has
variance 6σ²), the median over the group's channels, averaged over time with memory τ_n. The
published estimate is x̂_i = (â_i + ℓ·ȧ_i) Ẑ_i, ŷ_i = (b̂_i + ℓ·ḃ_i) Ẑ_i, Ẑ_i = Ẑ + r̂_i: ℓ
(``lead_s``) extrapolates the image coordinates along their estimated velocity to offset the
filter's delay (the depth is not extrapolated: its velocity is the noisier). Every model
is linear in these coordinates, so the EKF and the UKF are the same filter here.

Position variances (published): var z_i = c_z (P_Z + P_r,i); var x_i = Ẑ_i² c_ab P_a,i + â_i²
var z_i (and y alike). NIS per landmark: the innovations of a_i, b_i and of z_i (against
Ẑ + r̂_i) over their predicted variances times c_ab, c_z, 3 degrees of freedom. The factors are
the running mean NIS per degree of freedom of each group (memory τ_n): a detector's noise is not
white (MediaPipe's is correlated over frames), so the variances a white-noise model states are
off by a factor that the innovations measure; the calibration leaves the gains alone.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from face_filter.core.config_checks import ConfigFieldError
from face_filter.core.filters.base import visible_landmarks
from face_filter.core.filters.constant_velocity import ConstantVelocityChannels
from face_filter.core.filters.fixed_lag import FixedLagChannels
from face_filter.core.filters.rigid_image import RigidOffsetChannels
from face_filter.core.filters.still_moving import StillMovingChannels

MAD_TO_STD = 0.6745  # median |N(0, 1)|
_GROUPS = ("image", "depth", "relief")  # the ConstantVelocityChannels attributes
D2_VARIANCE = 6.0  # Var(Δ²w) / Var(w) for white w
IMAGE_MODELS = ("per_landmark", "rigid_offsets")


@dataclass(frozen=True)
class ImageDepthConfig:
    """Parameters of :class:`ImageDepthFilter` (SI units; module docstring for the symbols)."""

    image_acceleration_std: float = 0.5  # σ_ab, 1/s²
    depth_acceleration_std: float = 0.2  # σ_Z, m/s²
    relief_acceleration_std: float = 0.01  # σ_r, m/s²
    scale_time_constant_s: float = 3.0  # τ_k
    noise_time_constant_s: float = 3.0  # τ_n
    lead_s: float = 0.0  # ℓ
    image_model: str = "per_landmark"  # or "rigid_offsets" (core.filters.rigid_image)
    deformation_acceleration_std: float = 0.05  # σ_def, 1/s² (rigid_offsets only)
    moving_acceleration_std: float = 0.0  # σ_ab of the moving mode (core.filters.still_moving)
    mode_dwell_s: float = 1.0  # τ, the modes' mean dwell time
    mode_pooling: float = 1.0  # the pooled likelihood's divisor
    moving_depth_acceleration_std: float = 0.0  # σ_Z while moving (the IMM's mode); 0: σ_Z
    initial_image_noise_std: float = 1.0e-3  # σ before the stream gave one, 1 (≈ 1 px at f 1000)
    initial_depth_noise_std: float = 2.0e-3  # m

    def __post_init__(self) -> None:
        for name in (
            "image_acceleration_std",
            "depth_acceleration_std",
            "relief_acceleration_std",
            "deformation_acceleration_std",
            "initial_image_noise_std",
            "initial_depth_noise_std",
            "scale_time_constant_s",
            "noise_time_constant_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.lead_s >= 0:
            raise ValueError(f"lead_s must be >= 0, got {self.lead_s}")
        if self.image_model not in IMAGE_MODELS:
            raise ValueError(
                f"image_model must be one of {', '.join(IMAGE_MODELS)}, got {self.image_model!r}"
            )
        moving = self.moving_acceleration_std
        if moving and self.image_model != "per_landmark":
            raise ConfigFieldError(
                "moving_acceleration_std",
                moving,
                f"the still/moving IMM runs with image_model 'per_landmark', got "
                f"{self.image_model!r}",
            )
        if moving and not moving > self.image_acceleration_std:
            raise ConfigFieldError(
                "moving_acceleration_std",
                moving,
                "must be 0 (one model) or > image_acceleration_std "
                f"({self.image_acceleration_std})",
            )
        if not self.mode_dwell_s > 0 or not self.mode_pooling >= 1:
            raise ValueError(
                f"mode_dwell_s must be > 0 and mode_pooling >= 1, got {self.mode_dwell_s}, "
                f"{self.mode_pooling}"
            )

    def with_changes(self, **changes) -> ImageDepthConfig:
        return replace(self, **changes)


class StreamNoise:
    """White-noise variance of a group of channels from its measurements' second differences
    (module docstring): σ̂² = (median |Δ²m| / 0.6745)² / 6 per frame, averaged with memory
    τ_n (a frame's weight 1 − exp(−Δt/τ_n)); ``initial`` until the first three frames."""

    def __init__(self, initial_var: float, time_constant_s: float) -> None:
        self.var = float(initial_var)
        self.time_constant_s = float(time_constant_s)
        self.history: list[np.ndarray] = []
        self.frames = 0

    def add(self, m: np.ndarray, dt: float) -> None:
        self.history = [*self.history[-2:], np.asarray(m, dtype=float)]
        if len(self.history) < 3:
            return
        d2 = self.history[2] - 2 * self.history[1] + self.history[0]
        d2 = np.abs(d2[np.isfinite(d2)])
        if d2.size == 0:
            return
        frame_var = (np.median(d2) / MAD_TO_STD) ** 2 / D2_VARIANCE
        if not frame_var > 0:
            return
        self.frames += 1
        weight = max(1.0 - np.exp(-dt / self.time_constant_s), 1.0 / self.frames)
        self.var += weight * (frame_var - self.var)

    def forget(self) -> None:
        self.history = []


class ImageDepthFilter:
    """The filter of the module docstring behind the ``LandmarkFilterAPI``; ``kind`` is the
    filter_type it stands for (``ekf``, ``ukf``, ``hybrid``: the same linear filter)."""

    sqrt_fallbacks = 0  # no matrix square roots

    def __init__(
        self, config: ImageDepthConfig, n_landmarks: int, kind: str = "ukf", lag_frames: int = 0
    ) -> None:
        self.config = config
        self.n_landmarks = int(n_landmarks)
        self.kind = kind
        self.batch_shape: tuple[int, ...] = ()
        self.lag_frames = int(lag_frames)
        self.reset()

    def set_config(self, config: ImageDepthConfig) -> None:
        """A live parameter change: the noise memories and, with the still/moving IMM, its two
        σ², dwell time and pooling take the new values (the IMM itself is switched on or off
        only at a reset: ``moving_acceleration_std`` is read-only on the nodes)."""
        self.config = config
        self._estimate = None  # the lead may have changed
        for noise in (self.image_noise, self.depth_noise, self.size_noise, self.relief_noise):
            noise.time_constant_s = config.noise_time_constant_s
        if isinstance(self.image, StillMovingChannels) and config.moving_acceleration_std:
            self.image.q = (config.image_acceleration_std**2, config.moving_acceleration_std**2)
            self.image.dwell_s, self.image.pooling = config.mode_dwell_s, config.mode_pooling

    def reset(self) -> None:
        c, n = self.config, self.n_landmarks
        self.image = self._image_channels(2 * n)
        self.depth = ConstantVelocityChannels(1)
        self.relief = ConstantVelocityChannels(n)
        image_var, depth_var = c.initial_image_noise_std**2, c.initial_depth_noise_std**2
        self.image_noise = StreamNoise(image_var, c.noise_time_constant_s)
        self.depth_noise = StreamNoise(depth_var, c.noise_time_constant_s)
        self.size_noise = StreamNoise(depth_var, c.noise_time_constant_s)
        self.relief_noise = StreamNoise(depth_var / 4, c.noise_time_constant_s)
        self.size_m = np.nan  # k
        self.initialized = np.zeros(n, dtype=bool)
        self.dt_s = 0.0
        # the fixed-lag windows exist only with a lag: at L = 0 nobody reads them
        lag = self.lag_frames
        self.windows = {name: FixedLagChannels(lag) for name in _GROUPS} if lag else {}
        self._estimate: tuple[np.ndarray, np.ndarray] | None = None
        self.scale_ab = self.scale_z = 1.0  # variance calibration factors (_calibrated_nis)
        self.calibration_frames = 0

    def _depth_q(self) -> float:
        """σ_Z² of the face's depth: with the still/moving IMM and
        ``moving_depth_acceleration_std``, the mean over the image's modes,
        σ_Z² + μ_moving (σ_Z,moving² − σ_Z²) (the mode is the head's, and its image coordinates
        tell it better than its one noisy depth), else σ_Z²."""
        c = self.config
        still = c.depth_acceleration_std**2
        if not (c.moving_depth_acceleration_std and isinstance(self.image, StillMovingChannels)):
            return still
        moving = c.moving_depth_acceleration_std**2
        return still + self.image.moving_probability * (moving - still)

    def _image_channels(self, channels: int):
        """One constant-velocity model of the image coordinates, or the still/moving IMM when
        ``moving_acceleration_std`` is set (σ_ab the still mode's)."""
        c = self.config
        if c.image_model == "rigid_offsets":
            return RigidOffsetChannels(channels)
        if not c.moving_acceleration_std:
            return ConstantVelocityChannels(channels)
        return StillMovingChannels(
            channels,
            c.image_acceleration_std**2,
            c.moving_acceleration_std**2,
            c.mode_dwell_s,
            c.mode_pooling,
        )

    def initialize(self, z: np.ndarray, mask: np.ndarray | None = None) -> None:
        self.reset()
        self.update(z, mask)

    def predict(self, dt_s: float) -> None:
        c, dt = self.config, float(dt_s)
        self.dt_s = dt
        self._estimate = None
        if isinstance(self.image, RigidOffsetChannels):
            self.image.predict(dt, c.image_acceleration_std**2, c.deformation_acceleration_std**2)
        else:
            self.image.predict(dt, c.image_acceleration_std**2)
        self.depth.predict(dt, self._depth_q())
        self.relief.predict(dt, c.relief_acceleration_std**2)
        for name, window in self.windows.items():
            window.predicted(getattr(self, name), dt)

    # -- the measurement in the filter's coordinates ---------------------------------------------
    def _split(self, z: np.ndarray, visible: np.ndarray):
        """(a, b) (2N,), relief (N,), Z_m, Z_s (NaN: not measured this frame)."""
        zz = np.where(visible, z[:, 2], np.nan)
        ok = visible & (zz > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            a = np.where(ok, z[:, 0] / zz, np.nan)
            b = np.where(ok, z[:, 1] / zz, np.nan)
        if not ok.any():
            return np.concatenate([a, b]), np.full(self.n_landmarks, np.nan), np.nan, np.nan
        mean_z = float(np.mean(zz[ok]))
        relief = np.where(ok, zz - mean_z, np.nan)
        known = self.relief.started
        # the face's depth: the mean measured depth less the relief already known
        depth_m = float(np.mean(np.where(known[ok], zz[ok] - self.relief.p[ok], mean_z)))
        depth_s = np.nan
        if ok.all():
            spread = (a - a.mean()) ** 2 + (b - b.mean()) ** 2 + (relief / mean_z) ** 2
            s = float(np.sqrt(np.mean(spread)))
            if s > 0:
                k = mean_z * s
                if np.isfinite(self.size_m):
                    weight = 1.0 - np.exp(-self.dt_s / self.config.scale_time_constant_s)
                    self.size_m += weight * (k - self.size_m)
                else:
                    self.size_m = k
                depth_s = self.size_m / s
        return np.concatenate([a, b]), relief, depth_m, depth_s

    def update(self, z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Correct with z (N, 3) m; per-landmark NIS (N,) (module docstring), NaN if no update."""
        z = np.asarray(z, dtype=float)
        self._estimate = None
        visible = visible_landmarks(z, mask)
        ab, relief, depth_m, depth_s = self._split(z, visible)
        dt = self.dt_s if self.dt_s > 0 else 1.0 / 30
        self.image_noise.add(ab, dt)
        self.relief_noise.add(relief, dt)
        self.depth_noise.add(np.array([depth_m]), dt)
        self.size_noise.add(np.array([depth_s]), dt)
        r_ab, r_rel = self.image_noise.var, self.relief_noise.var
        depth, r_depth = self._fused_depth(depth_m, depth_s)
        seen_ab = np.isfinite(ab)
        old = np.concatenate([self.initialized, self.initialized]) & seen_ab
        z_prior = self.depth.p[0] + self.relief.p
        z_var_prior = self.depth.P00[0] + self.relief.P00
        if isinstance(self.image, RigidOffsetChannels):
            y_ab, s_ab = self.image.update(ab, r_ab, old, self._inverse_depths())
        else:
            y_ab, s_ab = self.image.update(ab, r_ab, old)
        y_rel, _ = self.relief.update(relief, r_rel, old[: self.n_landmarks])
        seen = seen_ab[: self.n_landmarks]
        nis = np.full(self.n_landmarks, np.nan)
        tracked = seen & self.initialized
        if self.depth.started[0] and np.isfinite(depth):
            y_z = np.where(tracked, z[:, 2] - z_prior, np.nan)
            nis_z = y_z**2 / (z_var_prior + self.depth_noise.var + r_rel)
            nis = self._calibrated_nis(y_ab**2 / s_ab, nis_z, dt)
            self.depth.update(np.array([depth]), r_depth, np.array([True]))
        new_ab = seen_ab & ~self.image.started
        velocity_var = (1.0 / dt) ** 2 * r_ab * 4
        self.image.start(new_ab, np.where(new_ab, ab, 0.0), r_ab, velocity_var)
        new_rel = seen & ~self.relief.started
        self.relief.start(new_rel, np.where(new_rel, relief, 0.0), r_rel, r_rel / dt**2)
        if not self.depth.started[0] and np.isfinite(depth):
            self.depth.start(np.array([True]), np.array([depth]), r_depth, r_depth / dt**2)
        self.initialized |= seen
        for name, window in self.windows.items():
            window.filtered(getattr(self, name))
        return np.where(tracked, nis, np.nan)

    def _inverse_depths(self) -> np.ndarray:
        """1 / (Ẑ + r̂_i) of the predicted state (N,), ones while the depth is unknown (the
        rigid span then has no parallax)."""
        z = self.depth.p[0] + np.where(self.relief.started, self.relief.p, 0.0)
        ok = self.depth.started[0] & (z > 0)
        return np.where(ok, 1.0 / np.where(ok, z, 1.0), 1.0)

    def _calibrated_nis(self, nis_ab: np.ndarray, nis_z: np.ndarray, dt: float) -> np.ndarray:
        """Per-landmark NIS (3 dof) with the innovation variances scaled by the calibration
        factors c_ab, c_z learnt so far; then c ← c + w (mean NIS per dof of the frame − c), the
        memory τ_n. The published variances carry the same factors, so the spread the filter
        states matches the innovations it sees (its gains are not changed)."""
        n = self.n_landmarks
        nis = (nis_ab[:n] + nis_ab[n:]) / self.scale_ab + nis_z / self.scale_z
        self.calibration_frames += 1
        weight = max(
            1.0 - np.exp(-dt / self.config.noise_time_constant_s), 1.0 / self.calibration_frames
        )
        frame_ab, frame_z = np.nanmean(nis_ab), np.nanmean(nis_z)
        if np.isfinite(frame_ab) and np.isfinite(frame_z):
            self.scale_ab += weight * (frame_ab - self.scale_ab)
            self.scale_z += weight * (frame_z - self.scale_z)
        return nis

    def _fused_depth(self, depth_m: float, depth_s: float) -> tuple[float, float]:
        """The two depth measurements fused by their variances: (Z, its variance)."""
        r_m, r_s = self.depth_noise.var, self.size_noise.var
        if not np.isfinite(depth_s):
            return depth_m, r_m
        if not np.isfinite(depth_m):
            return depth_s, r_s
        w_m, w_s = 1.0 / r_m, 1.0 / r_s
        return (w_m * depth_m + w_s * depth_s) / (w_m + w_s), 1.0 / (w_m + w_s)

    # -- outputs ---------------------------------------------------------------------------------
    def _cloud(self, image, depth, relief, lead: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) and their variances from the three groups' states (module
        docstring), NaN where not known."""
        n = self.n_landmarks
        ab = image.p + lead * image.v
        a, b = ab[:n], ab[n:]
        z = depth.p[0] + relief.p
        var_z = self.scale_z * (depth.P00[0] + relief.P00)
        var_a, var_b = self.scale_ab * image.P00[:n], self.scale_ab * image.P00[n:]
        positions = np.stack([a * z, b * z, z], axis=-1)
        variances = np.stack(
            [z**2 * var_a + a**2 * var_z, z**2 * var_b + b**2 * var_z, var_z], axis=-1
        )
        known = (self.initialized & self.depth.started[0])[:, None]
        return np.where(known, positions, np.nan), np.where(known, variances, np.nan)

    def _causal(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, variances) of x_t|t, built once per state (predict and update clear it):
        a node reads both for every message."""
        if self._estimate is None:
            self._estimate = self._cloud(self.image, self.depth, self.relief, self.config.lead_s)
        return self._estimate

    @property
    def positions(self) -> np.ndarray:
        """The causal estimate x_t|t (with the lead)."""
        return self._causal()[0]

    @property
    def position_variances(self) -> np.ndarray:
        return self._causal()[1]

    def lagged(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The fixed-lag answer x_{t−L}|t for the measurement ``lag_frames`` steps back
        (:mod:`face_filter.core.filters.fixed_lag`): (positions, variances), None until L steps
        exist;
        with L = 0 the causal estimate."""
        if not self.lag_frames:
            return self._causal()
        states = [self.windows[name].smoothed() for name in _GROUPS]
        if any(state is None for state in states):
            return None
        return self._cloud(*states, lead=0.0)

    @property
    def x(self) -> np.ndarray:
        return self.positions

    @property
    def P(self) -> np.ndarray:
        var = self.position_variances
        return var[..., :, None] * np.eye(3)
